//! The rapier2d simulation of one forearm push.
//!
//! Top-down, zero gravity. The objects are dynamic disks, the robot base a fixed disk at
//! the origin, and the pusher a kinematic position-based cuboid moved along the planned
//! sweep ([`crate::push::PushPlan`]) at a constant speed, then held at the sweep's end while
//! the world settles. Table friction is Coulomb friction applied explicitly each step.
//!
//! # Speed
//!
//! A body is only put into the world once something can reach it: the pusher comes within
//! [`ACTIVATION_GAP`] of it, or a body already in the world does (with its possible travel
//! over the next step added). Until then it stands exactly where it was, which is what the
//! physics says of an object nothing touches: at rest, and held by static table friction.
//! Nothing sleeps (a sleeping body the kinematic pusher fails to wake gets thrown), so
//! what is in the world is simulated every step.
//!
//! # Determinism
//!
//! Every push starts from a freshly built world (the pipeline's scratch buffers aside),
//! bodies are inserted in a fixed order, and nothing depends on time or hash order, so the
//! same inputs give bit-identical outputs, on a reused [`PushSim`] or a new one.

use crate::config::{Config, PushConfig};
use crate::push::{PushPlan, PusherRect};
use rapier2d::prelude::*;

/// Gap (m) between the pusher or a moving body and an object outside the world at which
/// the object is put in: a margin above rapier's contact prediction distance, so the
/// contact is there, speculatively, before the two can touch.
pub const ACTIVATION_GAP: f64 = 0.03;

/// Displacement (m) past which an object counts as moved by a push.
pub const MOVED_THRESHOLD: f64 = 1e-4;

/// TEMP
const QUIET_SPEED: f64 = 2e-4;
/// TEMP
const JUMP_GAP: f64 = 0.04;

/// Table-friction torque on a spinning disk, as a multiple of `mu m g R`: the integral of
/// the friction moment over a uniformly loaded disk is `(2/3) mu m g R`.
const SPIN_FRICTION_ARM: f64 = 2.0 / 3.0;

/// What a simulated push did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushOutcome {
    /// Physics steps of the sweep.
    pub sweep_steps: usize,
    /// Physics steps of the settling phase after the sweep.
    pub settle_steps: usize,
    /// Deepest overlap seen between the pusher and any object, after any step (m, exact
    /// rectangle-disk geometry; 0 if they never overlapped).
    pub max_penetration: f64,
    /// Bit `i` is set when object `i` ended more than [`MOVED_THRESHOLD`] from its start.
    pub moved: u64,
    /// Whether every speed fell below `physics.settle_speed` within `physics.settle_time`.
    pub settled: bool,
    /// TEMP
    pub body_steps: usize,
    /// Sweep steps jumped over.
    pub skipped_steps: usize,
}

impl PushOutcome {
    /// Total physics steps.
    pub fn steps(&self) -> usize {
        self.sweep_steps + self.settle_steps
    }

    /// Whether object `i` moved.
    pub fn is_moved(&self, i: usize) -> bool {
        i < 64 && self.moved >> i & 1 == 1
    }

    /// How many objects moved.
    pub fn moved_count(&self) -> usize {
        self.moved.count_ones() as usize
    }
}

/// A reusable rapier2d push simulator, built once from the config.
pub struct PushSim {
    world: PhysicsWorld,
    pusher: RigidBodyHandle,
    /// The rapier body of each object, once it is in the world.
    handles: Vec<Option<RigidBodyHandle>>,
    /// Indices of the objects in the world, in insertion order.
    active: Vec<usize>,
    push: PushConfig,
    radius: f64,
    mass: f64,
    base_radius: f64,
    friction: f32,
    restitution: f32,
    /// Table-friction deceleration `mu g` (m/s^2).
    table_decel: f64,
    /// Table-friction angular deceleration of a disk (rad/s^2).
    spin_decel: f64,
    settle_speed: f64,
    settle_steps: usize,
    table: RigidBodyHandle,
    motor: bool,
    jump: bool,
}

impl PushSim {
    /// A simulator for the scene, push and physics settings of `config`.
    pub fn new(config: &Config) -> Self {
        let ph = &config.physics;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let params = &mut world.integration_parameters;
        params.dt = ph.dt as f32;
        params.num_solver_iterations = ph.solver_iterations;
        // Recycled contacts keep their points for up to 5 cm of relative motion: far too
        // stale for 3 cm disks rolling along each other.
        params.contact_recycling = false;
        if let Ok(v) = std::env::var("STAB") { params.num_internal_stabilization_iterations = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("PGS") { params.num_internal_pgs_iterations = v.parse().unwrap(); }
        if std::env::var("FRICBIAS").is_ok() { params.friction_in_bias_pass = true; }
        if std::env::var("WSJ").is_ok() { params.warmstart_joints = true; }
        if let Ok(v) = std::env::var("PRED") { params.normalized_prediction_distance = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("CHZ") { params.contact_softness.natural_frequency = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("CZETA") { params.contact_softness.damping_ratio = v.parse().unwrap(); }
        let r = config.scene.object_radius;
        let mu_g = ph.table_friction * ph.gravity;
        let dt = ph.dt;
        let mut sim = PushSim {
            world,
            pusher: RigidBodyHandle::invalid(),
            handles: Vec::new(),
            active: Vec::new(),
            push: config.push.clone(),
            radius: r,
            mass: config.scene.object_mass,
            base_radius: config.robot.base_radius,
            friction: ph.friction as f32,
            restitution: ph.restitution as f32,
            table_decel: mu_g,
            // torque (2/3) mu m g R over inertia m R^2 / 2.
            spin_decel: SPIN_FRICTION_ARM * mu_g * r / (0.5 * r * r),
            settle_speed: ph.settle_speed,
            settle_steps: (ph.settle_time / dt).ceil() as usize,
            table: RigidBodyHandle::invalid(),
            motor: std::env::var("MOTOR").is_ok(),
            jump: std::env::var("JUMP").is_ok(),
        };
        sim.reset();
        sim
    }

    /// Rebuilds the world with only the base and the pusher, keeping the pipeline's
    /// scratch memory.
    fn reset(&mut self) {
        let w = &mut self.world;
        w.islands = IslandManager::new();
        w.broad_phase = DefaultBroadPhase::default();
        w.narrow_phase = NarrowPhase::new();
        w.bodies = RigidBodySet::new();
        w.colliders = ColliderSet::new();
        w.impulse_joints = ImpulseJointSet::new();
        w.multibody_joints = MultibodyJointSet::new();
        w.soft_bodies = SoftBodySet::new();
        w.insert(
            RigidBodyBuilder::fixed(),
            ColliderBuilder::ball(self.base_radius as f32)
                .friction(self.friction)
                .restitution(self.restitution),
        );
        let (pusher, _) = w.insert(
            RigidBodyBuilder::kinematic_position_based().can_sleep(false),
            ColliderBuilder::cuboid(
                (self.push.pusher_width / 2.0) as f32,
                (self.push.pusher_length / 2.0) as f32,
            )
            .friction(self.friction)
            .restitution(self.restitution),
        );
        self.pusher = pusher;
        self.table = w.insert_body(RigidBodyBuilder::fixed());
        self.handles.clear();
        self.active.clear();
    }

    /// Simulates the push `plan` of the objects at `positions` (disk centres, m), the pusher
    /// moving at `speed` (m/s), and writes the final centres to `out` (same order).
    ///
    /// # Panics
    /// If there are more than 64 objects, or `speed` is not positive.
    pub fn simulate(
        &mut self,
        positions: &[[f64; 2]],
        plan: &PushPlan,
        speed: f64,
        out: &mut Vec<[f64; 2]>,
    ) -> PushOutcome {
        assert!(positions.len() <= 64, "at most 64 objects");
        assert!(speed > 0.0, "the pusher speed must be positive");
        self.reset();
        self.handles.resize(positions.len(), None);
        out.clear();
        out.extend_from_slice(positions);

        let dt = self.world.integration_parameters.dt as f64;
        let angle = plan.dir[1].atan2(plan.dir[0]) as f32;
        let pose_at = |c: [f64; 2]| Pose::new(to_vec(c), angle);
        self.world.bodies[self.pusher].set_position(pose_at(plan.start), true);

        let length = plan.length();
        let step_length = speed * dt;
        let sweep_steps = (length / step_length).ceil() as usize;
        let mut outcome = PushOutcome {
            sweep_steps,
            settle_steps: 0,
            max_penetration: 0.0,
            moved: 0,
            settled: false,
            body_steps: 0,
            skipped_steps: 0,
        };
        let mut k = 0;
        while k < sweep_steps {
            k += 1;
            let s = (k as f64 * step_length).min(length);
            let centre = plan.centre_at(s);
            self.activate_near(positions, PusherRect::new(centre, plan.dir, &self.push), step_length);
            self.world.bodies[self.pusher].set_next_kinematic_position(pose_at(centre));
            self.step(&mut outcome, PusherRect::new(centre, plan.dir, &self.push));
            if self.jump && k + 2 < sweep_steps {
                let free = self.free_travel(positions, PusherRect::new(centre, plan.dir, &self.push), speed);
                if let Some(free) = free {
                    // Whole steps, ending at least two steps before the sweep does.
                    let m = ((free / step_length).floor() as usize).min(sweep_steps - k - 2);
                    if m >= 2 {
                        let shift = m as f64 * step_length;
                        let to = plan.centre_at(s + shift);
                        self.world.bodies[self.pusher].set_position(pose_at(to), true);
                        let dv = [plan.dir[0] * shift, plan.dir[1] * shift];
                        for &i in &self.active {
                            let body = &mut self.world.bodies[self.handles[i].expect("active")];
                            if (body.linvel().length() as f64) > QUIET_SPEED {
                                let t = body.translation();
                                body.set_translation(Vector::new(t.x + dv[0] as f32, t.y + dv[1] as f32), true);
                            }
                        }
                        k += m;
                        outcome.skipped_steps += m;
                        outcome.sweep_steps -= m;
                    }
                }
            }
        }
        let end = PusherRect::new(plan.end, plan.dir, &self.push);
        while self.max_speed() >= self.settle_speed {
            if outcome.settle_steps == self.settle_steps {
                break;
            }
            self.activate_near(positions, end, 0.0);
            self.world.bodies[self.pusher].set_next_kinematic_position(pose_at(plan.end));
            self.step(&mut outcome, end);
            outcome.settle_steps += 1;
        }
        outcome.settled = self.max_speed() < self.settle_speed;

        for &i in &self.active {
            let handle = self.handles[i].expect("active objects have bodies");
            let t = self.world.bodies[handle].translation();
            // An object that never moved keeps its exact f64 centre.
            if t != to_vec(positions[i]) {
                out[i] = [t.x as f64, t.y as f64];
            }
            let [dx, dy] = [out[i][0] - positions[i][0], out[i][1] - positions[i][1]];
            if dx.hypot(dy) > MOVED_THRESHOLD {
                outcome.moved |= 1 << i;
            }
        }
        outcome
    }

    /// Puts into the world every object the pusher (at its next pose) or a body already in
    /// the world could reach within the next step.
    fn activate_near(&mut self, positions: &[[f64; 2]], pusher: PusherRect, pusher_travel: f64) {
        let dt = self.world.integration_parameters.dt as f64;
        let r = self.radius;
        for j in 0..positions.len() {
            if self.handles[j].is_some() {
                continue;
            }
            let p = positions[j];
            let mut near = pusher.signed_distance(p) - r < ACTIVATION_GAP + pusher_travel;
            for &m in &self.active {
                if near {
                    break;
                }
                let body = &self.world.bodies[self.handles[m].expect("active")];
                let t = body.translation();
                let reach = 2.0 * r + ACTIVATION_GAP + 2.0 * body.linvel().length() as f64 * dt;
                near = (t.x as f64 - p[0]).hypot(t.y as f64 - p[1]) < reach;
            }
            if near {
                let (handle, _) = self.world.insert(
                    RigidBodyBuilder::dynamic()
                        .translation(to_vec(p))
                        .can_sleep(false),
                    ColliderBuilder::ball(r as f32)
                        .mass(self.mass as f32)
                        .friction(self.friction)
                        .restitution(self.restitution),
                );
                if self.motor {
                    let f = (self.mass * self.table_decel) as f32;
                    let inertia = 0.5 * self.mass * r * r;
                    let t = (inertia * self.spin_decel) as f32;
                    let d = 1e6;
                    let joint = GenericJointBuilder::new(JointAxesMask::empty())
                        .local_anchor1(to_vec(p))
                        .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                        .motor_model(JointAxis::LinY, MotorModel::ForceBased)
                        .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                        .motor_velocity(JointAxis::LinX, 0.0, d)
                        .motor_velocity(JointAxis::LinY, 0.0, d)
                        .motor_velocity(JointAxis::AngX, 0.0, d)
                        .motor_max_force(JointAxis::LinX, f)
                        .motor_max_force(JointAxis::LinY, f)
                        .motor_max_force(JointAxis::AngX, t)
                        .build();
                    self.world.impulse_joints.insert(self.table, handle, joint, true);
                }
                self.handles[j] = Some(handle);
                self.active.push(j);
            }
        }
    }

    /// Applies table friction, steps the world once and records the pusher's overlap.
    fn step(&mut self, outcome: &mut PushOutcome, pusher: PusherRect) {
        let dt = self.world.integration_parameters.dt as f64;
        for &i in &self.active {
            if self.motor { break; }
            let body = &mut self.world.bodies[self.handles[i].expect("active")];
            body.reset_forces(false);
            body.reset_torques(false);
            // Coulomb friction opposing the velocity the step starts with, clamped so its
            // impulse over the step can at most stop the body, never reverse it.
            let v = body.linvel();
            let speed = v.length() as f64;
            if speed > 0.0 {
                let decel = self.table_decel.min(speed / dt);
                body.add_force(-v * (self.mass * decel / speed) as f32, false);
            }
            let w = body.angvel() as f64;
            if w != 0.0 {
                let decel = self.spin_decel.min(w.abs() / dt);
                let inertia = 0.5 * self.mass * self.radius * self.radius;
                body.add_torque((-w.signum() * inertia * decel) as f32, false);
            }
        }
        self.world.step();
        outcome.body_steps += self.active.len();
        for &i in &self.active {
            let t = self.world.bodies[self.handles[i].expect("active")].translation();
            let depth = pusher.disk_penetration([t.x as f64, t.y as f64], self.radius);
            outcome.max_penetration = outcome.max_penetration.max(depth);
        }
    }

    /// If the world is quiet — every body in it either at rest or riding rigidly with the
    /// pusher at `speed` along its direction, none spinning — how far the pusher and its
    /// riders can move before one of them comes within [`JUMP_GAP`] of something at rest.
    fn free_travel(&self, positions: &[[f64; 2]], pusher: PusherRect, speed: f64) -> Option<f64> {
        let d = pusher.dir;
        let r = self.radius;
        let mut free = f64::INFINITY;
        // Riders, then the resting bodies, each as a disk: (centre, radius, moving).
        let mut riders = 0usize;
        for &i in &self.active {
            let body = &self.world.bodies[self.handles[i].expect("active")];
            let v = body.linvel();
            let (vx, vy) = (v.x as f64, v.y as f64);
            if body.angvel().abs() as f64 * r > QUIET_SPEED {
                if std::env::var("DBG").is_ok() { eprintln!("  body {i} spins {}", body.angvel()); }
                return None;
            }
            let rest = vx.hypot(vy) <= QUIET_SPEED;
            let ride = (vx - speed * d[0]).hypot(vy - speed * d[1]) <= QUIET_SPEED;
            if !rest && !ride {
                if std::env::var("DBG").is_ok() {
                    eprintln!("  body {i} v=({vx:.5},{vy:.5}) w={:.4} ride_dev={:.2e}", body.angvel(), (vx - speed * d[0]).hypot(vy - speed * d[1]));
                }
                return None;
            }
            if ride {
                riders |= 1 << i;
            }
        }
        let centre_of = |j: usize| -> [f64; 2] {
            match self.handles[j] {
                Some(h) => {
                    let t = self.world.bodies[h].translation();
                    [t.x as f64, t.y as f64]
                }
                None => positions[j],
            }
        };
        for j in 0..positions.len() {
            if riders >> j & 1 == 1 {
                continue;
            }
            let q = centre_of(j);
            if let Some(s) = pusher.travel_until_within(q, r + JUMP_GAP) {
                free = free.min(s);
            }
            for i in 0..positions.len() {
                if riders >> i & 1 == 1 {
                    free = free.min(disk_travel(centre_of(i), q, d, 2.0 * r + JUMP_GAP));
                }
            }
        }
        for i in 0..positions.len() {
            if riders >> i & 1 == 1 {
                free = free.min(disk_travel(centre_of(i), [0.0, 0.0], d, r + self.base_radius + JUMP_GAP));
            }
        }
        Some(free)
    }

    /// Largest speed in the world, counting a disk's spin as its rim speed (m/s).
    fn max_speed(&self) -> f64 {
        self.active
            .iter()
            .map(|&i| {
                let body = &self.world.bodies[self.handles[i].expect("active")];
                let rim = body.angvel().abs() as f64 * self.radius;
                (body.linvel().length() as f64).max(rim)
            })
            .fold(0.0, f64::max)
    }
}

/// How far a point at `p` moving along the unit vector `d` travels before it comes within
/// `reach` of `q` (0 if it already is, infinite if it never does).
fn disk_travel(p: [f64; 2], q: [f64; 2], d: [f64; 2], reach: f64) -> f64 {
    let w = [q[0] - p[0], q[1] - p[1]];
    let along = w[0] * d[0] + w[1] * d[1];
    let across2 = w[0] * w[0] + w[1] * w[1] - along * along;
    let dist2 = w[0] * w[0] + w[1] * w[1];
    if dist2 <= reach * reach {
        return 0.0;
    }
    if along <= 0.0 || across2 >= reach * reach {
        return f64::INFINITY;
    }
    along - (reach * reach - across2).sqrt()
}

fn to_vec(p: [f64; 2]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32)
}
