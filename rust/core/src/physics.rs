//! The rapier2d simulation of one forearm push.
//!
//! Top-down, zero gravity. The objects are dynamic disks, the robot base a fixed disk at
//! the origin, and the pusher a kinematic position-based cuboid moved along the planned
//! sweep ([`crate::push::PushPlan`]) at a constant speed, then held at the sweep's end while
//! the world settles. Rapier computes in `f32`; positions cross the boundary as `f64`.
//!
//! # Table friction
//!
//! Coulomb friction between each disk and the table is a joint from a fixed table body to
//! the disk with three velocity motors (target 0), solved with the contacts:
//! * at rest, rigid motors along and across the push, capped at `mu m g`: true *static*
//!   friction, a disk pressed by less than that stays put (the cap is per axis, a square:
//!   up to `sqrt 2` more holding force diagonally);
//! * sliding at speed `s`, the axes turn with the velocity: along it a rigid motor capped
//!   at `mu m g` (kinetic friction opposite the sliding, stopping the disk exactly), across
//!   it the damper `mu m g / s` that Coulomb friction linearises to (a sideways velocity
//!   `w` turns the friction by `w / s`) — isotropic, unlike a fixed square, which held a
//!   disk grazed by the pusher's corner sideways and let the corner carry it 50 cm;
//! * spin: a rigid motor capped at `(2/3) mu m g R`, the friction moment of a uniformly
//!   loaded disk.
//!
//! An explicit force opposing last step's velocity instead cannot hold a disk still: a
//! pressed disk starts each step from rest without friction and creeps at a speed
//! proportional to the step, which made pushes of several disks depend on the step by
//! centimetres.
//!
//! # Speed
//!
//! Only what can move is simulated, and nothing is left to rapier's sleeping (a sleeping
//! body the kinematic pusher fails to wake gets thrown):
//! * an object enters the world when the pusher, or something moving, comes within
//!   [`ACTIVATION_GAP`] (plus what it can travel in a step) of it; until then it stands
//!   where it is, which is what the physics says of an object nothing touches;
//! * a body at rest that nothing moving is within [`DEACTIVATION_GAP`] of leaves the world,
//!   keeping its place;
//! * a *rider*, a disk on the pusher's face moving rigidly with it, is in neutral
//!   equilibrium there: with nothing but other riders within [`DEACTIVATION_GAP`], it leaves
//!   the world and is carried along with the pusher until something comes near;
//! * when nothing in the world moves but the pusher, the sweep jumps whole steps ahead to
//!   where the pusher or a carried rider comes near something.
//!
//! Both shortcuts stop two steps before the sweep's end, where riders let go of the pusher
//! and coast. They replay the physics of an equilibrium, so they change results only by
//! rounding, which a chaotic push (a disk pushed nearly head-on through another, say) can
//! amplify like any other rounding.
//!
//! # Determinism
//!
//! Every push starts from a freshly built world (the pipeline's scratch buffers aside),
//! bodies enter and leave in a fixed order, and nothing depends on time or hash order, so
//! the same inputs give bit-identical outputs, on a reused [`PushSim`] or a new one. Across
//! machines too: rapier's `enhanced-determinism` feature does its float functions in
//! software (libm) and its vector math without SIMD, and the core calls `libm` for its own
//! (sin, cos, atan2, hypot, ...), so nothing depends on the platform's libm, which picks
//! its routines by CPU (FMA or not) and changes between versions; `+ - * / sqrt` are
//! IEEE-exact, and Rust never fuses them into FMAs.

use crate::config::{Config, PushConfig};
use crate::footprint::{local_bounds, to_local, Footprint};
use crate::push::{PushPlan, PusherRect};
use crate::robot::trajectory::{Path, Segment};
use crate::robot::Ur5;
use rapier2d::prelude::*;

/// Gap (m) between the pusher or a moving object and an object out of the world at which
/// the latter enters it: above rapier's contact prediction distance (2 cm), so their
/// contact exists, speculatively, before the two can touch.
pub const ACTIVATION_GAP: f64 = 0.025;

/// Gap (m) to anything moving beyond which a body at rest leaves the world (for a rider:
/// to anything but riders); larger than [`ACTIVATION_GAP`], so bodies don't flicker.
pub const DEACTIVATION_GAP: f64 = 0.035;

/// Speed (m/s; a disk's spin counts as its rim speed) under which a body is at rest, or,
/// as its speed relative to the pusher, rides with it.
pub const QUIET_SPEED: f64 = 2e-4;

/// Displacement (m) past which an object counts as moved by a push.
pub const MOVED_THRESHOLD: f64 = 1e-4;

/// Distance (m) within which a disk touches the pusher's face, for riders: above the
/// contact penetration the solver leaves under load.
const FACE_CONTACT: f64 = 1e-3;

/// Table-friction torque on a spinning disk, as a multiple of `mu m g R`: the integral of
/// the friction moment over a uniformly loaded disk is `(2/3) mu m g R`.
const SPIN_FRICTION_ARM: f64 = 2.0 / 3.0;

/// Sliding speed (m/s) under which the sideways friction damper stops growing, `mu m g`
/// over this.
const MIN_SLIDING_SPEED: f32 = 1e-3;

/// Damping of the friction motors: large enough to make them rigid velocity constraints
/// (their compliance `1 / (dt damping)` is then negligible); the force cap does the rest.
const MOTOR_DAMPING: f32 = 1e6;

/// What a simulated push did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushOutcome {
    /// Physics steps of the sweep.
    pub sweep_steps: usize,
    /// Sweep steps jumped over while nothing but the pusher moved (see the module docs).
    pub skipped_steps: usize,
    /// Physics steps of the settling phase after the sweep.
    pub settle_steps: usize,
    /// Deepest overlap between the pusher and any object after any step (m, exact
    /// rectangle-disk geometry; 0 if they never overlapped).
    pub max_penetration: f64,
    /// Bit `i` is set when object `i` ended more than [`MOVED_THRESHOLD`] from its start.
    pub moved: u64,
    /// Whether every speed fell below `physics.settle_speed` within `physics.settle_time`.
    pub settled: bool,
    /// What of the table the result depends on.
    pub influence: Influence,
}

/// What a push's result read of the table, for [`crate::push_memo`]: the objects that
/// entered the world, and a zone holding every point at which a standing object could have
/// turned a test of the simulation (an activation, a rider's neighbours, a free-travel
/// jump). Any other object was read only as far from everything.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Influence {
    /// Bit `i` is set when object `i` entered the world.
    pub entered: u64,
    /// `[u_min, u_max, v_min, v_max]` in the frame at the sweep's start, `u` along its
    /// direction, `v` that turned +90 degrees (empty while `u_min > u_max`).
    pub zone: [f64; 4],
}

impl Influence {
    const NONE: Influence = Influence {
        entered: 0,
        zone: [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ],
    };

    /// Whether object `i` entered the world.
    pub fn entered(&self, i: usize) -> bool {
        i < 64 && self.entered >> i & 1 == 1
    }

    /// Whether `p` is in the zone of the push `plan`, widened by `slack` (m).
    pub fn zone_holds(&self, p: [f64; 2], plan: &PushPlan, slack: f64) -> bool {
        let [u, v] = to_local(p, plan.start, plan.dir);
        let [u0, u1, v0, v1] = self.zone;
        u >= u0 - slack && u <= u1 + slack && v >= v0 - slack && v <= v1 + slack
    }

    /// Widens the zone to the local box `b` grown by `radius`.
    fn note_box(&mut self, b: [f64; 4], radius: f64) {
        let z = &mut self.zone;
        *z = [
            z[0].min(b[0] - radius),
            z[1].max(b[1] + radius),
            z[2].min(b[2] - radius),
            z[3].max(b[3] + radius),
        ];
    }
}

impl PushOutcome {
    /// Physics steps taken, sweep and settling.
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

/// The pusher's geometry at one step: the block, or the arm's footprint.
enum Pusher {
    /// The paper's block.
    Rect(PusherRect),
    /// The arm's band-clipped footprint (world frame).
    Arm(Footprint),
}

impl Pusher {
    /// The signed distance from `p` if it is at most `limit` (m); `None` only if it is
    /// more ([`Footprint::signed_distance_within`]: the arm skips the slices out of reach;
    /// the block is always measured).
    fn signed_distance_within(&self, p: [f64; 2], limit: f64) -> Option<f64> {
        match self {
            Pusher::Rect(r) => Some(r.signed_distance(p)),
            Pusher::Arm(f) => f.signed_distance_within(p, limit),
        }
    }
}

/// The arm's side of an arm push: its sweep, the robot, and one kinematic body per
/// collision shape, carrying that shape's slice of the footprint.
struct ArmPusher<'a> {
    robot: &'a Ur5,
    sweep: &'a Segment,
    band: f64,
    /// The physics step (s).
    dt: f64,
}

/// Margin (m) around the footprints at a sweep's IK samples that bounds the footprint
/// between them, for the jumps of [`PushSim::free_travel`]: the tool strays from the
/// straight line by millimetres between samples.
const ARM_BOUND_MARGIN: f64 = 0.01;

/// Largest change (m) of a link slice's vertices in its body's frame that keeps the old
/// collider shape.
const SHAPE_TOLERANCE: f32 = 5e-4;

/// A reusable rapier2d push simulator, built once from the config.
pub struct PushSim {
    world: PhysicsWorld,
    pusher: RigidBodyHandle,
    /// Arm pushes: each collision shape's body and collider.
    links: Vec<(RigidBodyHandle, ColliderHandle)>,
    /// Arm pushes: each link collider's polygon now (in its body's frame), if enabled.
    link_hulls: Vec<Option<Vec<Vector>>>,
    /// Arm pushes: the bounds `[u0, u1, v0, v1]` about the tool, along and across the push,
    /// of the footprint anywhere along the sweep (widened by [`ARM_BOUND_MARGIN`]).
    arm_bounds: Option<[f64; 4]>,
    /// The fixed body the friction joints hold on to.
    table: RigidBodyHandle,
    /// Each object's rapier body while it is in the world.
    handles: Vec<Option<RigidBodyHandle>>,
    /// Each object's table-friction joint while it is in the world.
    joints: Vec<Option<ImpulseJointHandle>>,
    /// Where each object stands while it is out of the world and not carried.
    rest: Vec<[f64; 2]>,
    /// Bit `i` set while the pusher carries object `i` (out of the world).
    carried: u64,
    /// A carried object's centre relative to the pusher's.
    offsets: Vec<[f64; 2]>,
    /// The objects in the world, in the order they entered.
    active: Vec<usize>,
    /// The pusher's centre now.
    at: [f64; 2],
    /// The push direction.
    dir: [f64; 2],
    /// The pusher's speed (0 once the sweep has ended).
    speed: f64,
    /// The sweep's start, the origin of the influence zone's frame.
    origin: [f64; 2],
    /// What the push has read of the table so far.
    influence: Influence,
    push: PushConfig,
    radius: f64,
    mass: f64,
    base_radius: f64,
    friction: f32,
    restitution: f32,
    /// Table-friction force cap `mu m g` (N).
    friction_force: f32,
    /// Table-friction torque cap (N m).
    friction_torque: f32,
    settle_speed: f64,
    max_settle_steps: usize,
}

impl PushSim {
    /// A simulator for the scene, push and physics settings of `config`.
    pub fn new(config: &Config) -> Self {
        let ph = &config.physics;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let params = &mut world.integration_parameters;
        params.dt = ph.dt as f32;
        // Rapier's iterations are substeps, each with its own position update.
        params.num_solver_iterations = ph.solver_iterations;
        // Recycled contacts keep their points for up to 5 cm of relative motion: far too
        // stale for 3 cm disks rolling along each other.
        params.contact_recycling = false;
        // Nothing here is fast enough to tunnel.
        params.max_ccd_substeps = 0;
        let r = config.scene.object_radius;
        let m = config.scene.object_mass;
        let friction_force = ph.table_friction * m * ph.gravity;
        PushSim {
            world,
            pusher: RigidBodyHandle::invalid(),
            links: Vec::new(),
            link_hulls: Vec::new(),
            arm_bounds: None,
            table: RigidBodyHandle::invalid(),
            handles: Vec::new(),
            joints: Vec::new(),
            rest: Vec::new(),
            carried: 0,
            offsets: Vec::new(),
            active: Vec::new(),
            at: [0.0; 2],
            dir: [1.0, 0.0],
            speed: 0.0,
            origin: [0.0; 2],
            influence: Influence::NONE,
            push: config.push.clone(),
            radius: r,
            mass: m,
            base_radius: config.robot.base_radius,
            friction: ph.friction as f32,
            restitution: ph.restitution as f32,
            friction_force: friction_force as f32,
            friction_torque: (SPIN_FRICTION_ARM * friction_force * r) as f32,
            settle_speed: ph.settle_speed,
            max_settle_steps: (ph.settle_time / ph.dt).ceil() as usize,
        }
    }

    /// Simulates the push `plan` of the objects at `positions` (disk centres, m), the pusher
    /// moving at `speed` (m/s), and writes the final centres to `out` (same order).
    ///
    /// # Panics
    /// If there are more than 64 objects, or `speed` is not positive and finite.
    pub fn simulate(
        &mut self,
        positions: &[[f64; 2]],
        plan: &PushPlan,
        speed: f64,
        out: &mut Vec<[f64; 2]>,
    ) -> PushOutcome {
        let length = plan.length();
        let step_length = speed * self.world.integration_parameters.dt as f64;
        let steps = (length / step_length).ceil() as usize;
        let drive = Drive::Block {
            plan,
            length,
            step_length,
            angle: libm::atan2(plan.dir[1], plan.dir[0]) as f32,
        };
        self.run(positions, plan, speed, &drive, steps, out)
    }

    /// Simulates the arm's push (`push.model = "arm"`): the pusher is the footprint
    /// ([`Footprint`], band `[0, band]`) of `robot` along the timed sweep segment `sweep`,
    /// whose tool follows `plan`'s line at up to `speed` (m/s), one kinematic body per
    /// collision shape re-posed and re-shaped each step from the configuration at that
    /// instant ([`Segment::config_at`], as the 3D engine poses its links). Riders are not
    /// carried: a disk on a link's round side is not in the neutral equilibrium a flat face
    /// gives it.
    ///
    /// # Panics
    /// As [`PushSim::simulate`].
    #[allow(clippy::too_many_arguments)]
    pub fn simulate_arm(
        &mut self,
        positions: &[[f64; 2]],
        plan: &PushPlan,
        sweep: &Segment,
        robot: &Ur5,
        band: f64,
        speed: f64,
        out: &mut Vec<[f64; 2]>,
    ) -> PushOutcome {
        let dt = self.world.integration_parameters.dt as f64;
        let steps = (sweep.duration / dt).ceil() as usize;
        let arm = ArmPusher {
            robot,
            sweep,
            band,
            dt,
        };
        self.run(positions, plan, speed, &Drive::Arm(arm), steps, out)
    }

    /// The sweep of `steps` physics steps driven by `drive`, then the settling.
    fn run(
        &mut self,
        positions: &[[f64; 2]],
        plan: &PushPlan,
        speed: f64,
        drive: &Drive,
        steps: usize,
        out: &mut Vec<[f64; 2]>,
    ) -> PushOutcome {
        assert!(positions.len() <= 64, "at most 64 objects");
        assert!(
            speed > 0.0 && speed.is_finite(),
            "the pusher speed must be positive"
        );
        self.reset(positions, plan, speed);
        self.insert_pusher(drive, plan);
        let step_length = speed * self.world.integration_parameters.dt as f64;
        let mut outcome = PushOutcome {
            sweep_steps: 0,
            skipped_steps: 0,
            settle_steps: 0,
            max_penetration: 0.0,
            moved: 0,
            settled: false,
            influence: Influence::NONE,
        };
        let mut k = 0;
        // The arm's links can outpace the tool (its joints turn as it moves): the reach of a
        // step is how far the footprint grows beyond the last one.
        let mut last = matches!(drive, Drive::Arm(_)).then(|| drive.stage(0, &self.push));
        while k < steps {
            k += 1;
            let shortcuts = k + 2 < steps;
            let stage = drive.stage(k, &self.push);
            let travel = match (&last, &stage.pusher) {
                (Some(prev), Pusher::Arm(next)) => match &prev.pusher {
                    Pusher::Arm(before) => next.reach_beyond(before, step_length),
                    Pusher::Rect(_) => step_length,
                },
                _ => step_length,
            };
            self.advance(&stage, travel, shortcuts, &mut outcome);
            outcome.sweep_steps += 1;
            if last.is_some() {
                last = Some(stage);
            }
            if !shortcuts {
                continue;
            }
            // A jump of `steps - 2 - k` or more is cut there: what lies further never counts.
            let limit = (steps - 1 - k) as f64 * step_length;
            let Some(free) = self.free_travel(limit) else {
                continue;
            };
            let jump = ((free / step_length).floor() as usize).min(steps - 2 - k);
            if jump >= 2 {
                k += jump;
                let stage = drive.jump(k, &self.push);
                self.place(&stage, true);
                self.at = stage.centre;
                outcome.skipped_steps += jump;
                if last.is_some() {
                    last = Some(stage);
                }
            }
        }

        let end = drive.end(&self.push);
        self.speed = 0.0;
        while outcome.settle_steps < self.max_settle_steps && self.max_speed() >= self.settle_speed
        {
            self.advance(&end, 0.0, false, &mut outcome);
            outcome.settle_steps += 1;
        }
        outcome.settled = self.max_speed() < self.settle_speed;
        outcome.influence = self.influence;

        out.clear();
        for (i, &p) in positions.iter().enumerate() {
            let q = self.centre(i);
            // An object that never moved keeps its exact f64 centre.
            let q = if to_vec(q) == to_vec(p) { p } else { q };
            if dist(q, p) > MOVED_THRESHOLD {
                outcome.moved |= 1 << i;
            }
            out.push(q);
        }
        outcome
    }

    /// Puts the pusher into the freshly reset world at the sweep's start: the block, or one
    /// body per arm collision shape (and the bounds of the footprint along the sweep).
    fn insert_pusher(&mut self, drive: &Drive, plan: &PushPlan) {
        let angle = libm::atan2(plan.dir[1], plan.dir[0]) as f32;
        self.links.clear();
        self.arm_bounds = None;
        match drive {
            Drive::Block { .. } => {
                let (pusher, _) = self.world.insert(
                    RigidBodyBuilder::kinematic_position_based()
                        .pose(Pose::new(to_vec(plan.start), angle))
                        .can_sleep(false),
                    ColliderBuilder::cuboid(
                        (self.push.pusher_width / 2.0) as f32,
                        (self.push.pusher_length / 2.0) as f32,
                    )
                    .friction(self.friction)
                    .restitution(self.restitution),
                );
                self.pusher = pusher;
            }
            Drive::Arm(arm) => {
                let start = drive.stage(0, &self.push);
                for _ in arm.robot.collision().shapes() {
                    let (body, collider) = self.world.insert(
                        RigidBodyBuilder::kinematic_position_based()
                            .pose(start.pose)
                            .can_sleep(false),
                        ColliderBuilder::ball(0.01)
                            .enabled(false)
                            .friction(self.friction)
                            .restitution(self.restitution),
                    );
                    self.links.push((body, collider));
                }
                self.link_hulls.clear();
                self.link_hulls.resize(self.links.len(), None);
                self.place(&start, true);
                self.at = start.centre;
                self.arm_bounds = arm.bounds(plan.dir);
            }
        }
    }

    /// Moves the pusher to `stage`: teleported, or as the kinematic target of the next step.
    /// An arm's link bodies take their new slices (a link without one stops colliding).
    fn place(&mut self, stage: &Stage, teleport: bool) {
        let set = |body: &mut RigidBody| {
            if teleport {
                body.set_position(stage.pose, true);
            } else {
                body.set_next_kinematic_position(stage.pose);
            }
        };
        let Pusher::Arm(footprint) = &stage.pusher else {
            set(&mut self.world.bodies[self.pusher]);
            return;
        };
        let dir = self.dir;
        let angle = libm::atan2(dir[1], dir[0]) as f32;
        let mut next = footprint.slices.iter().peekable();
        for (k, &(body, collider)) in self.links.iter().enumerate() {
            // Each body follows its own shape's centre, so its velocity is the link's, and
            // its slice changes in its frame only as the band cuts it differently.
            let origin = stage.centres[k];
            let pose = Pose::new(to_vec(origin), angle);
            let b = &mut self.world.bodies[body];
            if teleport {
                b.set_position(pose, true);
            } else {
                b.set_next_kinematic_position(pose);
            }
            let slice = next.next_if(|s| s.shape == k);
            let local: Option<Vec<Vector>> = slice.map(|s| {
                let mut pts: Vec<Vector> = s
                    .hull
                    .iter()
                    .map(|&p| {
                        let [u, v] = to_local(p, origin, dir);
                        Vector::new(u as f32, v as f32)
                    })
                    .collect();
                // Rounding to f32 can merge neighbours, which have no edge normal.
                pts.dedup();
                while pts.len() > 1 && pts.first() == pts.last() {
                    pts.pop();
                }
                pts
            });
            // A slice that moved with its body keeps its collider, contacts and all: a
            // new shape every step would restart every contact from scratch.
            let same = match (&local, &self.link_hulls[k]) {
                (Some(a), Some(b)) => {
                    a.len() == b.len()
                        && a.iter().zip(b).all(|(p, q)| {
                            (p.x - q.x).abs() <= SHAPE_TOLERANCE
                                && (p.y - q.y).abs() <= SHAPE_TOLERANCE
                        })
                }
                _ => false,
            };
            if same {
                continue;
            }
            // Unmodified: parry's clean-up drops every vertex whose edges turn by less than
            // 1.5 degrees, which cuts the round parts of a slice by millimetres.
            let shape = local
                .clone()
                .and_then(SharedShape::convex_polyline_unmodified);
            let c = &mut self.world.colliders[collider];
            match shape {
                Some(shape) => {
                    c.set_shape(shape);
                    c.set_enabled(true);
                    self.link_hulls[k] = local;
                }
                None => {
                    c.set_enabled(false);
                    self.link_hulls[k] = None;
                }
            }
        }
    }

    /// Rebuilds the world with only the base and the table (keeping the pipeline's scratch
    /// memory), every object out of it, the pusher at the start of `plan`.
    fn reset(&mut self, positions: &[[f64; 2]], plan: &PushPlan, speed: f64) {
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
        self.table = w.insert_body(RigidBodyBuilder::fixed());
        self.handles.clear();
        self.handles.resize(positions.len(), None);
        self.joints.clear();
        self.joints.resize(positions.len(), None);
        self.rest.clear();
        self.rest.extend_from_slice(positions);
        self.carried = 0;
        self.offsets.clear();
        self.offsets.resize(positions.len(), [0.0; 2]);
        self.active.clear();
        self.at = plan.start;
        self.dir = plan.dir;
        self.speed = speed;
        self.origin = plan.start;
        self.influence = Influence::NONE;
    }

    /// One physics step with the pusher moving to `stage`, `travel` from where it is:
    /// objects enter the world, the world steps, the pusher's overlap is recorded, bodies at
    /// rest leave the world and, with `shortcuts`, lone riders on the block are carried out
    /// of it (without, all carried riders come back).
    fn advance(&mut self, stage: &Stage, travel: f64, shortcuts: bool, outcome: &mut PushOutcome) {
        let pusher = &stage.pusher;
        let carrying = shortcuts && matches!(pusher, Pusher::Rect(_));
        self.activate_near(pusher, travel, carrying);
        self.align_friction();
        self.place(stage, false);
        self.world.step();
        self.at = stage.centre;
        let r = self.radius;
        for i in 0..self.handles.len() {
            if self.handles[i].is_some() || self.is_carried(i) {
                // Only a distance under `r - max_penetration` can deepen the overlap.
                let limit = r - outcome.max_penetration;
                if let Some(d) = pusher.signed_distance_within(self.centre(i), limit) {
                    outcome.max_penetration = outcome.max_penetration.max(r - d);
                }
            }
        }
        self.deactivate_resting(pusher);
        if let (true, Pusher::Rect(rect)) = (carrying, pusher) {
            self.carry_riders(*rect);
        }
    }

    fn is_carried(&self, i: usize) -> bool {
        self.carried >> i & 1 == 1
    }

    /// Object `i`'s centre: its body's if it is in the world, where the pusher carries it,
    /// or where it stands.
    fn centre(&self, i: usize) -> [f64; 2] {
        match self.handles[i] {
            Some(h) => {
                let t = self.world.bodies[h].translation();
                [t.x as f64, t.y as f64]
            }
            None if self.is_carried(i) => add(self.at, self.offsets[i]),
            None => self.rest[i],
        }
    }

    fn body(&self, i: usize) -> &RigidBody {
        &self.world.bodies[self.handles[i].expect("object in the world")]
    }

    /// If object `m` moves (in the world and not at rest, or carried by a pusher moving
    /// `travel` a step), how far it can get within a step, doubled for safety (m).
    fn reach_of(&self, m: usize, travel: f64) -> Option<f64> {
        if self.handles[m].is_some() {
            let body = self.body(m);
            let dt = self.world.integration_parameters.dt as f64;
            (!is_at_rest(body, self.radius)).then(|| 2.0 * body.linvel().length() as f64 * dt)
        } else {
            self.is_carried(m).then_some(2.0 * travel)
        }
    }

    /// Puts into the world every object the pusher (at its next pose `pusher`, `travel`
    /// ahead) or a moving object could reach within the next step, and every carried rider
    /// something not carried comes near (every carried rider, unless `carrying`).
    fn activate_near(&mut self, pusher: &Pusher, travel: f64, carrying: bool) {
        let r = self.radius;
        let reach = 2.0 * r + ACTIVATION_GAP;
        let n = self.handles.len();
        self.note_pusher(pusher, r + ACTIVATION_GAP + travel);
        // An object entering can bring others in: repeat until nothing changes.
        let mut changed = true;
        while changed {
            changed = false;
            // Every pass starts with what moves as the last pass left it: one mover's
            // state before and after it entered are both noted.
            for m in 0..n {
                if let Some(extra) = self.reach_of(m, travel) {
                    self.note(self.centre(m), reach + extra);
                }
            }
            for j in 0..n {
                if self.handles[j].is_some() {
                    continue;
                }
                let p = self.centre(j);
                let enter = if self.is_carried(j) {
                    !carrying
                        || (0..n).any(|m| {
                            m != j
                                && !self.is_carried(m)
                                && dist(self.centre(m), p) < reach + 2.0 * travel
                        })
                } else {
                    pusher
                        .signed_distance_within(p, r + ACTIVATION_GAP + travel)
                        .is_some_and(|d| d - r < ACTIVATION_GAP + travel)
                        || (0..n).any(|m| {
                            self.reach_of(m, travel)
                                .is_some_and(|extra| dist(self.centre(m), p) < reach + extra)
                        })
                };
                if enter {
                    self.insert(j);
                    changed = true;
                }
            }
        }
    }

    /// Puts object `j` into the world where it stands (a carried rider where the pusher
    /// carries it, moving with it), with its table-friction joint.
    fn insert(&mut self, j: usize) {
        self.influence.entered |= 1 << j;
        let p = self.centre(j);
        let v = if self.is_carried(j) {
            to_vec([self.speed * self.dir[0], self.speed * self.dir[1]])
        } else {
            Vector::ZERO
        };
        self.carried &= !(1 << j);
        let (handle, _) = self.world.insert(
            RigidBodyBuilder::dynamic()
                .translation(to_vec(p))
                .linvel(v)
                .can_sleep(false),
            ColliderBuilder::ball(self.radius as f32)
                .mass(self.mass as f32)
                .friction(self.friction)
                .restitution(self.restitution),
        );
        // Motor axes along and across the push, where most sliding happens.
        let frame = Pose::rotation(libm::atan2(self.dir[1], self.dir[0]) as f32);
        let mut joint = GenericJointBuilder::new(JointAxesMask::empty()).local_frame1(frame);
        for (axis, cap) in [
            (JointAxis::LinX, self.friction_force),
            (JointAxis::LinY, self.friction_force),
            (JointAxis::AngX, self.friction_torque),
        ] {
            joint = joint
                .motor_model(axis, MotorModel::ForceBased)
                .motor_velocity(axis, 0.0, MOTOR_DAMPING)
                .motor_max_force(axis, cap);
        }
        let joint = self
            .world
            .impulse_joints
            .insert(self.table, handle, joint.build(), true);
        self.joints[j] = Some(joint);
        self.handles[j] = Some(handle);
        self.active.push(j);
    }

    /// Points each sliding body's friction motors along and across its velocity: along it,
    /// rigid with the `mu m g` cap, kinetic friction opposite the sliding; across it, the
    /// damper Coulomb friction linearises to. A body at rest gets rigid motors along and
    /// across the push: static friction, capped per axis.
    fn align_friction(&mut self) {
        let push_angle = libm::atan2(self.dir[1], self.dir[0]) as f32;
        for &i in &self.active {
            let v = self.world.bodies[self.handles[i].expect("in the world")].linvel();
            let speed = v.length();
            let sliding = speed as f64 > QUIET_SPEED;
            let angle = if sliding {
                libm::atan2f(v.y, v.x)
            } else {
                push_angle
            };
            // Sliding at speed s, a sideways velocity w turns Coulomb friction by w / s: a
            // sideways drag of mu m g w / s, a damper.
            let damping = if sliding {
                self.friction_force / speed.max(MIN_SLIDING_SPEED)
            } else {
                MOTOR_DAMPING
            };
            let joint = self
                .world
                .impulse_joints
                .get_mut(self.joints[i].expect("in the world"), false)
                .expect("joint exists");
            joint.data.set_local_frame1(Pose::rotation(angle));
            joint.data.set_motor_velocity(JointAxis::LinY, 0.0, damping);
        }
    }

    /// Takes the `k`-th object in the world out of it (the caller records where it is).
    fn remove(&mut self, k: usize) {
        let i = self.active.remove(k);
        let handle = self.handles[i].take().expect("object in the world");
        self.joints[i] = None;
        self.world.remove_body(handle);
    }

    /// Takes out of the world every body at rest that nothing moving (the pusher at
    /// `pusher`, or a moving object) is within [`DEACTIVATION_GAP`] of.
    fn deactivate_resting(&mut self, pusher: &Pusher) {
        let r = self.radius;
        let mut k = 0;
        while k < self.active.len() {
            let i = self.active[k];
            let p = self.centre(i);
            let resting = is_at_rest(self.body(i), r)
                && pusher
                    .signed_distance_within(p, r + DEACTIVATION_GAP)
                    .is_none_or(|d| d - r > DEACTIVATION_GAP)
                && (0..self.handles.len()).all(|m| {
                    m == i
                        || self.reach_of(m, 0.0).is_none()
                        || dist(self.centre(m), p) > 2.0 * r + DEACTIVATION_GAP
                });
            if resting {
                self.rest[i] = p;
                self.remove(k);
            } else {
                k += 1;
            }
        }
    }

    /// Carries out of the world every rider (a disk on the pusher's face moving rigidly
    /// with it) that nothing but riders is within [`DEACTIVATION_GAP`] of.
    fn carry_riders(&mut self, pusher: PusherRect) {
        let r = self.radius;
        let mut riders = 0u64;
        for &i in &self.active {
            let body = self.body(i);
            let v = body.linvel();
            let slip = libm::hypot(
                v.x as f64 - self.speed * self.dir[0],
                v.y as f64 - self.speed * self.dir[1],
            );
            if slip > QUIET_SPEED || body.angvel().abs() as f64 * r > QUIET_SPEED {
                continue;
            }
            // Only a disk on the pushing face is in neutral equilibrium: one pushed through
            // another, or by a corner, can slip off at any time.
            let [u, v] = pusher.to_local(self.centre(i));
            if (u - pusher.half_width - r).abs() <= FACE_CONTACT && v.abs() <= pusher.half_length {
                riders |= 1 << i;
            }
        }
        let alone = |i: usize| {
            let p = self.centre(i);
            dist(p, [0.0, 0.0]) > r + self.base_radius + DEACTIVATION_GAP
                && (0..self.handles.len()).all(|m| {
                    m == i
                        || riders >> m & 1 == 1
                        || self.is_carried(m)
                        || dist(self.centre(m), p) > 2.0 * r + DEACTIVATION_GAP
                })
        };
        let carry = (0..self.handles.len())
            .filter(|&i| riders >> i & 1 == 1 && alone(i))
            .fold(0u64, |mask, i| mask | 1 << i);
        for i in (0..self.handles.len()).filter(|&i| riders >> i & 1 == 1) {
            self.note(self.centre(i), 2.0 * r + DEACTIVATION_GAP);
        }
        let mut k = 0;
        while k < self.active.len() {
            let i = self.active[k];
            if carry >> i & 1 == 1 {
                self.offsets[i] = sub(self.centre(i), self.at);
                self.remove(k);
                self.carried |= 1 << i;
            } else {
                k += 1;
            }
        }
    }

    /// If nothing in the world moves but the pusher, how far the pusher and its carried
    /// riders can go before one of them comes within [`ACTIVATION_GAP`] of something
    /// standing still (a rider also of the robot base); distances past `limit` may come
    /// out as any other past it.
    fn free_travel(&mut self, limit: f64) -> Option<f64> {
        if self.active.iter().any(|&i| self.reach_of(i, 0.0).is_some()) {
            return None;
        }
        let r = self.radius;
        let d = self.dir;
        let n = self.handles.len();
        let pusher = match self.arm_bounds {
            None => PusherRect::new(self.at, d, &self.push),
            // A rectangle holding the arm's footprint wherever the sweep takes it.
            Some([u0, u1, v0, v1]) => {
                let (uc, vc) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
                PusherRect {
                    centre: add(self.at, [uc * d[0] - vc * d[1], uc * d[1] + vc * d[0]]),
                    dir: d,
                    half_width: 0.5 * (u1 - u0),
                    half_length: 0.5 * (v1 - v0),
                }
            }
        };
        let ahead = PusherRect {
            centre: add(pusher.centre, [limit * d[0], limit * d[1]]),
            ..pusher
        };
        for rect in [pusher, ahead] {
            self.note_pusher(&Pusher::Rect(rect), r + ACTIVATION_GAP);
        }
        for i in 0..n {
            if self.is_carried(i) {
                let c = self.centre(i);
                for p in [c, add(c, [limit * d[0], limit * d[1]])] {
                    self.note(p, 2.0 * r + ACTIVATION_GAP);
                }
            }
        }
        let mut free = f64::INFINITY;
        for j in (0..n).filter(|&j| !self.is_carried(j)) {
            let q = self.centre(j);
            if let Some(s) = pusher.travel_until_within(q, r + ACTIVATION_GAP) {
                free = free.min(s);
            }
            for i in (0..n).filter(|&i| self.is_carried(i)) {
                free = free.min(ray_travel(self.centre(i), q, d, 2.0 * r + ACTIVATION_GAP));
            }
        }
        for i in (0..n).filter(|&i| self.is_carried(i)) {
            let reach = r + self.base_radius + ACTIVATION_GAP;
            free = free.min(ray_travel(self.centre(i), [0.0, 0.0], d, reach));
        }
        Some(free)
    }

    /// Widens the influence zone to the disk of `radius` about `p`.
    fn note(&mut self, p: [f64; 2], radius: f64) {
        let [u, v] = to_local(p, self.origin, self.dir);
        self.influence.note_box([u, u, v, v], radius);
    }

    /// Widens the influence zone to the pusher grown by `radius`.
    fn note_pusher(&mut self, pusher: &Pusher, radius: f64) {
        let bounds = match pusher {
            Pusher::Rect(rect) => local_bounds(&rect.corners(), self.origin, self.dir),
            Pusher::Arm(footprint) => footprint.bounds(self.origin, self.dir),
        };
        if let Some(b) = bounds {
            self.influence.note_box(b, radius);
        }
    }

    /// Largest speed in the world, a disk's spin counted as its rim speed (m/s).
    fn max_speed(&self) -> f64 {
        self.active
            .iter()
            .map(|&i| speed_of(self.body(i), self.radius))
            .fold(0.0, f64::max)
    }
}

/// Where the pusher is at one physics step.
struct Stage {
    /// The tool's (the block's) centre.
    centre: [f64; 2],
    /// The block's pose: at the centre, turned to the push direction (for the arm, where
    /// its bodies enter the world before they take their shapes' centres).
    pose: Pose,
    /// The pusher's geometry.
    pusher: Pusher,
    /// Arm pushes: each collision shape's centre, projected (empty for the block).
    centres: Vec<[f64; 2]>,
}

/// What moves the pusher: the block along its line, or the arm along its timed sweep.
enum Drive<'a> {
    Block {
        plan: &'a PushPlan,
        length: f64,
        step_length: f64,
        angle: f32,
    },
    Arm(ArmPusher<'a>),
}

impl Drive<'_> {
    /// The pusher after `k` sweep steps.
    fn stage(&self, k: usize, push: &PushConfig) -> Stage {
        match self {
            Drive::Block {
                length,
                step_length,
                ..
            } => self.block_at((k as f64 * step_length).min(*length), push),
            Drive::Arm(arm) => arm.stage_at((k as f64 * arm.dt).min(arm.sweep.duration)),
        }
    }

    /// The pusher after a jump to step `k` (the block's line unclamped, as it always was).
    fn jump(&self, k: usize, push: &PushConfig) -> Stage {
        match self {
            Drive::Block { step_length, .. } => self.block_at(k as f64 * step_length, push),
            Drive::Arm(_) => self.stage(k, push),
        }
    }

    /// The pusher at the end of the sweep, where it holds while the world settles.
    fn end(&self, push: &PushConfig) -> Stage {
        match self {
            Drive::Block {
                plan,
                length,
                angle,
                ..
            } => Stage {
                centre: plan.end,
                pose: Pose::new(to_vec(plan.centre_at(*length)), *angle),
                pusher: Pusher::Rect(PusherRect::new(plan.end, plan.dir, push)),
                centres: Vec::new(),
            },
            Drive::Arm(arm) => arm.stage_at(arm.sweep.duration),
        }
    }

    fn block_at(&self, s: f64, push: &PushConfig) -> Stage {
        let Drive::Block { plan, angle, .. } = self else {
            unreachable!("block stages come from a block drive")
        };
        let centre = plan.centre_at(s);
        Stage {
            centre,
            pose: Pose::new(to_vec(centre), *angle),
            pusher: Pusher::Rect(PusherRect::new(centre, plan.dir, push)),
            centres: Vec::new(),
        }
    }
}

impl ArmPusher<'_> {
    /// The arm `t` seconds into the sweep: the tool's projection and the footprint.
    fn stage_at(&self, t: f64) -> Stage {
        let q = self.sweep.config_at(t);
        let tool = self.robot.fk(&q).translation.vector;
        let centre = [tool.x, tool.y];
        let poses = self.robot.shape_poses(&q);
        let shapes = self.robot.collision().shapes();
        Stage {
            centre,
            pose: Pose::new(to_vec(centre), 0.0),
            pusher: Pusher::Arm(Footprint::at_poses(shapes, &poses, self.band)),
            centres: poses
                .iter()
                .map(|p| [p.translation.vector.x, p.translation.vector.y])
                .collect(),
        }
    }

    /// The footprint's bounds about the tool along and across `dir` over the sweep's IK
    /// samples, widened by [`ARM_BOUND_MARGIN`]; `None` if it never reaches the band.
    fn bounds(&self, dir: [f64; 2]) -> Option<[f64; 4]> {
        let Path::Cartesian { samples, .. } = &self.sweep.path else {
            return None;
        };
        let mut out: Option<[f64; 4]> = None;
        for q in samples {
            let tool = self.robot.fk(q).translation.vector;
            let fp = Footprint::of(self.robot, q, self.band);
            if let Some(b) = fp.bounds([tool.x, tool.y], dir) {
                let e = out.get_or_insert(b);
                *e = [
                    e[0].min(b[0]),
                    e[1].max(b[1]),
                    e[2].min(b[2]),
                    e[3].max(b[3]),
                ];
            }
        }
        out.map(|b| {
            let m = ARM_BOUND_MARGIN;
            [b[0] - m, b[1] + m, b[2] - m, b[3] + m]
        })
    }
}

/// A body's speed, its spin counted as the rim speed of a disk of radius `r` (m/s).
fn speed_of(body: &RigidBody, r: f64) -> f64 {
    (body.linvel().length() as f64).max(body.angvel().abs() as f64 * r)
}

fn is_at_rest(body: &RigidBody, r: f64) -> bool {
    speed_of(body, r) <= QUIET_SPEED
}

/// How far a point at `p` moving along the unit vector `d` travels before it comes within
/// `reach` of `q` (0 if it already is, infinite if it never does).
fn ray_travel(p: [f64; 2], q: [f64; 2], d: [f64; 2], reach: f64) -> f64 {
    let w = sub(q, p);
    let dist2 = w[0] * w[0] + w[1] * w[1];
    if dist2 <= reach * reach {
        return 0.0;
    }
    let along = w[0] * d[0] + w[1] * d[1];
    let across2 = dist2 - along * along;
    if along <= 0.0 || across2 >= reach * reach {
        return f64::INFINITY;
    }
    along - (reach * reach - across2).sqrt()
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::hypot(a[0] - b[0], a[1] - b[1])
}

fn to_vec(p: [f64; 2]) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32)
}
