//! The 3D execution engine: an action executed by the arm itself, in rapier3d.
//!
//! The table is a fixed cuboid with its top at z = 0 and the configured extent, so an
//! object pushed past its edge falls. The objects are dynamic upright cylinders (the
//! scene's radius, `scene.object_height`, `scene.object_mass`, their edges rounded by 2 mm)
//! under gravity. Each of the
//! arm's collision shapes ([`crate::robot::collision`], the URDF's `<collision>` primitives
//! and the optional gripper box) is a kinematic position-based body, posed every step by
//! forward kinematics of the action's time-parameterised joint trajectory
//! ([`crate::robot::timing::ActionTiming::config_at`]): the trapezoidal joint moves and the
//! Cartesian segments through their IK samples. The whole action runs, approach to return.
//!
//! A pick grasps as the paper's Gazebo runs did: when the gripper closes, the object is
//! attached to `tool0` (a kinematic body carried at its pose relative to the tool then)
//! and it is released, dynamic again, when the gripper opens at the place point. The
//! picked object never collides with the arm during its own pick (the fingers around it are
//! not modelled; without this the flange would sit inside it at the grasp), but it does
//! with the other objects, as the approach, lift and transit links do.
//!
//! Friction: between objects and with the arm, `physics.friction` (the 2D contact value);
//! with the table, `physics.table_friction` (the table's collider takes the minimum).
//!
//! # Speed
//!
//! Only stretches where something can happen are simulated:
//! * an object is out of the world, standing where it is, until a link's sweep (or a moving
//!   object's AABB, or the carried object's) comes within [`ACTIVATION_GAP`] of it: a link
//!   is near when its swept AABB is and the enclosing capsules of the link and the object are
//!   (the AABB of a slanted forearm holds far more than the forearm);
//! * an upright object at rest that neither the arm nor anything moving is within
//!   [`ACTIVATION_GAP`] of leaves the world, standing where it is;
//! * while every object in the world is at rest and every link (and the carried object) is
//!   more than [`ACTIVATION_GAP`] from every object, time runs on without physics, and the
//!   kinematic bodies are teleported to where the trajectory is when physics resumes.
//!
//! A contact pair of an arm shape and an object, or of two objects, whose enclosing capsules
//! are beyond rapier's prediction distance is dropped before its narrow phase (a slanted
//! link's AABB overlaps objects far from it).
//!
//! An object that touched nothing but the table keeps its exact centre: a resting
//! cylinder's table contact drifts it by tenths of a millimetre over seconds, solver noise
//! that would otherwise count as a move.
//!
//! # No tunnelling
//!
//! rapier's CCD does not sweep kinematic bodies, so a step is split into substeps whenever
//! a shape (or the carried object) would travel (its centre's displacement plus its
//! rotation times its bounding radius) more than half of the object radius plus its own
//! smallest half extent: neither a link nor a carried object can jump over an object within
//! a substep.
//!
//! # Determinism
//!
//! Each execution starts from a freshly built world; bodies enter in a fixed order; nothing
//! depends on time or hash order; rapier's `enhanced-determinism` does its float functions
//! in software. The same inputs give bit-identical outputs.

use crate::config::Config;
use crate::robot::collision::{segment_distance, Geometry};
use crate::robot::timing::{ActionTiming, Motion};
use crate::robot::Ur5;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use std::sync::Arc;

/// Gap (m) between AABBs under which an object enters the world, or physics runs: above
/// rapier's contact prediction distance (2 cm), so contacts exist before anything touches.
pub const ACTIVATION_GAP: f64 = 0.03;

/// Speed (m/s; spin as rim speed) under which a body is at rest.
pub const QUIET_SPEED: f64 = 2e-4;

/// Depth (m) under the table top past which a falling object has left it: it is taken out
/// of the world where it is.
const FALL_DEPTH: f64 = 0.05;

/// A contact closer than this (m) counts as touching (rapier also keeps speculative
/// contacts up to its prediction distance apart).
const TOUCH: f32 = 1e-3;

/// The z component of the axis of an upright object, at least: cos 0.5 degrees. Only an
/// upright object leaves the world at rest, so it comes back as it was.
const UPRIGHT: f32 = 0.999_96;

/// The name contacts give the object a pick carries (or has just placed), for its contacts
/// with the others.
pub const PICKED_LINK: &str = "picked_object";

/// Whether a contact pair touches (within [`TOUCH`]).
fn touching(pair: &ContactPair) -> bool {
    pair.find_deepest_contact()
        .is_some_and(|(_, c)| c.dist <= TOUCH)
}

/// Most substeps a physics step is split into to keep the arm's travel per substep short.
const MAX_SUBSTEPS: usize = 64;

/// Collision groups: the table, the objects, the arm, and the object being picked (which
/// ignores the arm).
const TABLE: Group = Group::GROUP_1;
const OBJECT: Group = Group::GROUP_2;
const ARM: Group = Group::GROUP_3;
const PICKED: Group = Group::GROUP_4;

/// Collider roles, in `user_data`: the kind in the high half, the index in the low.
const ROLE_TABLE: u128 = 0;
const ROLE_SHAPE: u128 = 1;
const ROLE_OBJECT: u128 = 2;

/// A link touching an object during one segment of the action.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmContact {
    /// The link (or `gripper`, or [`PICKED_LINK`] for the object a pick carries).
    pub link: Arc<str>,
    /// The object.
    pub object: usize,
    /// The index of the segment (motion) in the action, from 0.
    pub segment: usize,
    /// Its motion.
    pub motion: Motion,
    /// When the contact began, seconds from the action's start.
    pub time: f64,
}

/// What a 3D execution saw, besides the final positions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    /// Every (link, object, segment) that touched, in the order the contacts began.
    pub contacts: Vec<ArmContact>,
    /// Objects whose axis ended tilted past `physics3d.topple_angle`.
    pub toppled: Vec<usize>,
    /// Objects that fell off the table's edge.
    pub fallen: Vec<usize>,
    /// Whether the pick's gripper closed with its object away from the tool axis (by more
    /// than the object radius), so nothing was grasped.
    pub missed_grasp: bool,
    /// Physics steps simulated (substeps counted).
    pub steps: usize,
    /// Steps of the trajectory passed over without physics.
    pub skipped: usize,
    /// The largest travel of an arm shape (or the carried object) in one simulated substep,
    /// as a fraction of its allowance (half of the object radius plus its own smallest half
    /// extent): at most 1 (unless a step needed more than 64 substeps).
    pub max_travel: f64,
    /// The deepest overlap rapier reported between an arm shape and an object (m).
    pub max_penetration: f64,
    /// Whether every object was at rest when the settling ended.
    pub settled: bool,
}

/// One arm collision shape as a kinematic body.
struct ShapeBody {
    link: Arc<str>,
    body: RigidBodyHandle,
    /// The shape's frame to its collider's (rapier's cylinders run along y).
    to_rapier: UnitQuaternion<f64>,
    /// Its bounding radius (m).
    bound: f64,
    /// Travel per substep allowed (m).
    max_travel: f64,
    /// Its enclosing capsule about its z axis: (half length of the segment, radius).
    capsule: (f64, f64),
}

/// The 3D engine: a reusable rapier3d world for one config's arm and objects.
pub struct Spatial {
    world: PhysicsWorld,
    robot: Ur5,
    shapes: Vec<ShapeBody>,
    objects: Vec<Option<RigidBodyHandle>>,
    rest: Vec<[f64; 2]>,
    out: Vec<bool>,
    /// Whether each object has touched anything but the table.
    disturbed: Vec<bool>,
    /// The picked object of the running pick.
    picked: Option<usize>,
    radius: f64,
    half_height: f64,
    /// `physics3d.edge_rounding` (m).
    edge_rounding: f64,
    mass: f32,
    friction: f32,
    restitution: f32,
    table_friction: f32,
    table_x: [f64; 2],
    table_y: [f64; 2],
    dt: f64,
    cos_topple: f64,
    settle_speed: f64,
    settle_steps: usize,
    grasp_height: f64,
}

/// A configuration's arm poses: each shape's pose in the world, and tool0's.
#[derive(Clone)]
struct ArmPose {
    shapes: Vec<Isometry3<f64>>,
    tool: Isometry3<f64>,
    /// Each shape's world AABB (left empty for the interpolated poses of substeps).
    aabbs: Vec<Aabb>,
    /// Each shape's enclosing capsule's segment in the world (left empty like `aabbs`).
    segments: Vec<Segment>,
}

/// A segment's ends (m).
type Segment = (Vector3<f64>, Vector3<f64>);

/// The segment of a capsule of half length `h` about the z axis of `pose`.
fn axis_segment(pose: &Isometry3<f64>, h: f64) -> Segment {
    let c = pose.translation.vector;
    let axis = pose.rotation * Vector3::new(0.0, 0.0, h);
    (c - axis, c + axis)
}

/// One arm shape's sweep over a step.
struct ShapeSweep {
    /// The AABBs at both ends, merged and widened by [`ACTIVATION_GAP`].
    aabb: Aabb,
    /// Its enclosing capsule's segment at both ends.
    from: Segment,
    to: Segment,
    /// The capsule's radius (m).
    radius: f64,
    /// How far any of its points travels in the step at most (m).
    travel: f64,
}

/// What the arm (and the carried object) sweeps in a step.
struct Sweep {
    shapes: Vec<ShapeSweep>,
    /// The carried object's AABB, widened by [`ACTIVATION_GAP`].
    carried: Option<Aabb>,
}

impl Sweep {
    /// Whether the sweep comes within [`ACTIVATION_GAP`] of an object with AABB `aabb` and
    /// enclosing capsule `capsule` (segment, radius), which may move `extra` (m) in the step.
    /// A shape's AABB is a first, cheap test; then the capsules' gap, at most the shapes' own:
    /// at a fraction f of the step it is at least gap_from - f travel and gap_to - (1 - f)
    /// travel, so at least (gap_from + gap_to - travel) / 2 all along.
    fn near(&self, aabb: &Aabb, capsule: (Segment, f64), extra: f64) -> bool {
        let ((p, q), r) = capsule;
        let gap = |s: &Segment, radius: f64| segment_distance(s.0, s.1, p, q) - radius - r;
        self.carried.is_some_and(|c| c.intersects(aabb))
            || self.shapes.iter().any(|s| {
                s.aabb.intersects(aabb)
                    && 0.5 * (gap(&s.from, s.radius) + gap(&s.to, s.radius) - s.travel) - extra
                        < ACTIVATION_GAP
            })
    }
}

/// The carried object of a pick: which, and its pose in tool0's frame.
#[derive(Clone, Copy)]
struct Grip {
    object: usize,
    offset: Isometry3<f64>,
}

impl Spatial {
    /// An engine for `config`'s scene and physics, with `robot`'s collision shapes.
    pub fn new(config: &Config, robot: &Ur5) -> Spatial {
        let ph = &config.physics;
        let p3 = &config.physics3d;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -ph.gravity as f32);
        let params = &mut world.integration_parameters;
        params.dt = p3.time_step as f32;
        params.num_solver_iterations = p3.solver_substeps;
        // Recycled contacts keep their points for centimetres of motion: too stale for
        // 3 cm cylinders rolling along each other.
        params.contact_recycling = false;
        let radius = config.scene.object_radius;
        let mut engine = Spatial {
            world,
            robot: robot.clone(),
            shapes: Vec::new(),
            objects: Vec::new(),
            rest: Vec::new(),
            out: Vec::new(),
            disturbed: Vec::new(),
            picked: None,
            radius,
            half_height: 0.5 * config.scene.object_height,
            edge_rounding: p3.edge_rounding,
            mass: config.scene.object_mass as f32,
            friction: ph.friction as f32,
            restitution: ph.restitution as f32,
            table_friction: ph.table_friction as f32,
            table_x: config.scene.table_x,
            table_y: config.scene.table_y,
            dt: p3.time_step,
            cos_topple: libm::cos(p3.topple_angle.to_radians()),
            settle_speed: ph.settle_speed,
            settle_steps: (ph.settle_time / p3.time_step).ceil() as usize,
            grasp_height: config.timing.grasp_height,
        };
        engine.clear();
        engine
    }

    /// Empties the world (keeping the pipeline's scratch memory), then adds the table and
    /// the arm at its home pose.
    fn clear(&mut self) {
        let w = &mut self.world;
        w.islands = IslandManager::new();
        w.broad_phase = DefaultBroadPhase::default();
        w.narrow_phase = NarrowPhase::new();
        w.bodies = RigidBodySet::new();
        w.colliders = ColliderSet::new();
        w.impulse_joints = ImpulseJointSet::new();
        w.multibody_joints = MultibodyJointSet::new();
        w.soft_bodies = SoftBodySet::new();
        let (x, y) = (self.table_x, self.table_y);
        let half = 0.5;
        w.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(
                (0.5 * (x[0] + x[1])) as f32,
                (0.5 * (y[0] + y[1])) as f32,
                -half,
            )),
            ColliderBuilder::cuboid(
                (0.5 * (x[1] - x[0])) as f32,
                (0.5 * (y[1] - y[0])) as f32,
                half,
            )
            .friction(self.table_friction)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .restitution(self.restitution)
            .collision_groups(InteractionGroups::new(
                TABLE,
                OBJECT | PICKED,
                InteractionTestMode::And,
            ))
            .user_data(ROLE_TABLE << 64),
        );
        self.shapes.clear();
        let shapes = self.robot.collision().shapes().to_vec();
        for (k, s) in shapes.iter().enumerate() {
            let builder = shape_collider(&s.geometry);
            let (body, _) = w.insert(
                RigidBodyBuilder::kinematic_position_based().can_sleep(false),
                builder
                    .friction(self.friction)
                    .restitution(self.restitution)
                    .collision_groups(InteractionGroups::new(
                        ARM,
                        OBJECT,
                        InteractionTestMode::And,
                    ))
                    .user_data((ROLE_SHAPE << 64) | k as u128),
            );
            self.shapes.push(ShapeBody {
                link: s.link.clone(),
                body,
                to_rapier: s.geometry.to_parry(),
                bound: s.geometry.bounding_radius(),
                max_travel: allowance(self.radius, &s.geometry),
                capsule: s.geometry.enclosing_capsule(),
            });
        }
    }

    /// The arm at configuration `q`.
    fn arm_pose(&self, q: &crate::robot::Joints) -> ArmPose {
        let shapes = self.robot.shape_poses(q);
        let aabbs = self
            .robot
            .collision()
            .shapes()
            .iter()
            .zip(&shapes)
            .map(|(s, p)| aabb_of(&s.geometry, p))
            .collect();
        let segments = self
            .shapes
            .iter()
            .zip(&shapes)
            .map(|(s, p)| axis_segment(p, s.capsule.0))
            .collect();
        ArmPose {
            shapes,
            tool: self.robot.fk(q),
            aabbs,
            segments,
        }
    }

    /// Executes the action of `timing` on objects standing at `positions`; `pick` names the
    /// object a pick grasps (at its `Close` segment) and releases (at its `Open`). Writes the
    /// final centres, projected onto the table, into `out`.
    ///
    /// # Panics
    /// If `timing` has no segments.
    pub fn run(
        &mut self,
        positions: &[[f64; 2]],
        timing: &ActionTiming,
        pick: Option<usize>,
        out: &mut Vec<[f64; 2]>,
    ) -> Report {
        assert!(!timing.segments.is_empty(), "an action has segments");
        self.clear();
        let n = positions.len();
        self.objects.clear();
        self.objects.resize(n, None);
        self.rest.clear();
        self.rest.extend_from_slice(positions);
        self.out.clear();
        self.out.resize(n, false);
        self.disturbed.clear();
        self.disturbed.resize(n, false);
        self.picked = pick;
        let mut report = Report::default();
        let starts: Vec<f64> = timing
            .segments
            .iter()
            .scan(0.0, |t, s| {
                let start = *t;
                *t += s.duration;
                Some(start)
            })
            .collect();
        let close = pick.and_then(|_| {
            timing
                .segments
                .iter()
                .position(|s| s.motion == Motion::Close)
        });
        let open = pick.and_then(|_| {
            timing
                .segments
                .iter()
                .position(|s| s.motion == Motion::Open)
        });
        if let Some(i) = pick {
            self.insert(i, true);
        }
        let steps = timing.steps(self.dt);
        let mut now = self.arm_pose(&timing.segments[0].start());
        self.place_arm(&now, None, true);
        let mut grip: Option<Grip> = None;
        let mut grasped = false;
        // True when the kinematic bodies lag the trajectory (after a stretch without physics).
        let mut stale = false;
        let mut touching: Vec<(usize, usize, usize)> = Vec::new();
        let far = FarPairs {
            prediction: self.world.integration_parameters.prediction_distance() as f64,
        };
        for k in 1..=steps + self.settle_steps {
            let t = timing.step_time(k, self.dt);
            let (segment, _) = timing.segment_at(t).expect("segments");
            // The grasp and the release happen at the first step inside their segments.
            if let (Some(i), Some(c)) = (pick, close) {
                if segment >= c && !grasped {
                    grasped = true;
                    grip = self.grasp(i, &now, &mut report);
                }
            }
            if let (Some(g), Some(o)) = (grip, open) {
                if segment >= o {
                    self.release(g, &now);
                    grip = None;
                }
            }
            let settling = k > steps;
            if settling && self.max_speed() < self.settle_speed {
                break;
            }
            let next = self.arm_pose(&timing.config_at(t).expect("segments"));
            let swept = self.swept(&now, &next, grip);
            self.activate(&swept);
            if !settling && self.max_speed() < QUIET_SPEED && !self.anything_near(&swept, grip) {
                report.skipped += 1;
                stale = true;
                now = next;
                continue;
            }
            if stale {
                self.place_arm(&now, grip, true);
                stale = false;
            }
            let substeps = self.substeps(&now, &next, grip);
            self.world.integration_parameters.dt = (self.dt / substeps as f64) as f32;
            let mut prev = now.clone();
            for s in 1..=substeps {
                let target = if s == substeps {
                    next.clone()
                } else {
                    interpolate(&now, &next, s as f64 / substeps as f64)
                };
                report.max_travel = report.max_travel.max(self.travel(&prev, &target, grip));
                self.place_arm(&target, grip, false);
                self.world.step_with_events(&far, &());
                report.steps += 1;
                self.record_contacts(timing, &starts, t, &mut touching, &mut report);
                self.drop_fallen(&mut report);
                prev = target;
            }
            self.deactivate(&swept, pick);
            now = next;
        }
        report.settled = self.max_speed() < self.settle_speed;
        out.clear();
        for (i, &p) in positions.iter().enumerate() {
            let q = match self.objects[i] {
                Some(h) => {
                    let body = &self.world.bodies[h];
                    let up = body.rotation() * Vector::Z;
                    if (up.z as f64) < self.cos_topple {
                        report.toppled.push(i);
                    }
                    let c = body.translation();
                    [c.x as f64, c.y as f64]
                }
                None => self.rest[i],
            };
            // An object that touched nothing but the table stands where it stood (a resting
            // body's contact with the table drifts it by a few tenths of a millimetre over
            // seconds: solver noise, not physics).
            let same = q[0] as f32 == p[0] as f32 && q[1] as f32 == p[1] as f32;
            let undisturbed = !self.disturbed[i] && pick != Some(i);
            out.push(if same || undisturbed { p } else { q });
        }
        report
    }

    /// An object's collider, along its y axis (rapier's cylinders run along y), its edges
    /// rounded by `physics3d.edge_rounding`: the shallow contacts of a round cylinder (resting
    /// on the table, against a neighbour) are found by GJK on its core, where a sharp-edged
    /// one's overlaps need EPA, which was a tenth of a 3D push's time.
    fn object_collider(&self) -> ColliderBuilder {
        let edge = self.edge_rounding;
        if edge == 0.0 {
            return ColliderBuilder::cylinder(self.half_height as f32, self.radius as f32);
        }
        ColliderBuilder::round_cylinder(
            (self.half_height - edge) as f32,
            (self.radius - edge) as f32,
            edge as f32,
        )
    }

    /// Puts object `i` into the world standing upright where it rests (`picked`: it ignores
    /// the arm).
    fn insert(&mut self, i: usize, picked: bool) {
        if self.objects[i].is_some() || self.out[i] {
            return;
        }
        let p = self.rest[i];
        let groups = if picked {
            InteractionGroups::new(PICKED, TABLE | OBJECT, InteractionTestMode::And)
        } else {
            InteractionGroups::new(
                OBJECT,
                TABLE | OBJECT | ARM | PICKED,
                InteractionTestMode::And,
            )
        };
        // The body's z is the cylinder's axis: rapier's cylinder runs along y.
        let (body, _) = self.world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(
                    p[0] as f32,
                    p[1] as f32,
                    self.half_height as f32,
                ))
                .can_sleep(false),
            self.object_collider()
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .mass(self.mass)
                .friction(self.friction)
                .restitution(self.restitution)
                .collision_groups(groups)
                .active_hooks(ActiveHooks::FILTER_CONTACT_PAIRS)
                .user_data((ROLE_OBJECT << 64) | i as u128),
        );
        self.objects[i] = Some(body);
    }

    /// The pick's gripper closes with the arm at `arm`: object `i` is attached to the tool
    /// at its pose relative to it now, if its axis is within the object radius of the tool's.
    fn grasp(&mut self, i: usize, arm: &ArmPose, report: &mut Report) -> Option<Grip> {
        let h = self.objects[i]?;
        let body = &mut self.world.bodies[h];
        let pose = to_iso(body.position());
        let tool = arm.tool.translation.vector;
        let c = pose.translation.vector;
        if libm::hypot(c.x - tool.x, c.y - tool.y) > self.radius
            || (c.z - self.grasp_height).abs() > self.half_height
        {
            report.missed_grasp = true;
            return None;
        }
        body.set_body_type(RigidBodyType::KinematicPositionBased, true);
        Some(Grip {
            object: i,
            offset: arm.tool.inverse() * pose,
        })
    }

    /// The gripper opens with the arm at `arm`: the carried object is dynamic again, at rest
    /// where the tool holds it (the physics may have been idle since the last step).
    fn release(&mut self, grip: Grip, arm: &ArmPose) {
        if let Some(h) = self.objects[grip.object] {
            let body = &mut self.world.bodies[h];
            body.set_position(to_pose(&(arm.tool * grip.offset)), true);
            body.set_body_type(RigidBodyType::Dynamic, true);
            body.set_linvel(Vector::ZERO, true);
            body.set_angvel(Vector::ZERO, true);
        }
    }

    /// Moves the arm's bodies (and the carried object) to `arm`: teleported with `jump`,
    /// else as the kinematic target of the next step.
    fn place_arm(&mut self, arm: &ArmPose, grip: Option<Grip>, jump: bool) {
        let mut set = |h: RigidBodyHandle, pose: Pose| {
            let body = &mut self.world.bodies[h];
            if jump {
                body.set_position(pose, true);
            }
            body.set_next_kinematic_position(pose);
        };
        for (s, p) in self.shapes.iter().zip(&arm.shapes) {
            set(s.body, to_pose(&(p * s.to_rapier)));
        }
        if let Some(g) = grip {
            if let Some(h) = self.objects[g.object] {
                set(h, to_pose(&(arm.tool * g.offset)));
            }
        }
    }

    /// Object `i`'s AABB: its body's in the world (grown by twice its travel in a step when
    /// it moves), its upright cylinder where it rests otherwise.
    fn object_aabb(&self, i: usize) -> Aabb {
        match self.objects[i] {
            Some(h) => {
                let body = &self.world.bodies[h];
                let extra = self.step_reach(body);
                // In closed form: parry's AABB of a cylinder takes six support points.
                let cylinder = Geometry::Cylinder {
                    radius: self.radius,
                    half_length: self.half_height,
                };
                widen(aabb_of(&cylinder, &to_iso(body.position())), extra)
            }
            None => {
                let (p, r) = (self.rest[i], self.radius as f32);
                let c = Vector::new(p[0] as f32, p[1] as f32, 0.0);
                Aabb::new(
                    c - Vector::new(r, r, 0.0),
                    c + Vector::new(r, r, 2.0 * self.half_height as f32),
                )
            }
        }
    }

    /// What the arm sweeps from `a` to `b`, and the carried object.
    fn swept(&self, a: &ArmPose, b: &ArmPose, grip: Option<Grip>) -> Sweep {
        Sweep {
            shapes: (0..self.shapes.len())
                .map(|k| ShapeSweep {
                    aabb: widen(a.aabbs[k].merged(&b.aabbs[k]), ACTIVATION_GAP),
                    from: a.segments[k],
                    to: b.segments[k],
                    radius: self.shapes[k].capsule.1,
                    travel: shape_travel(&a.shapes[k], &b.shapes[k], self.shapes[k].bound),
                })
                .collect(),
            carried: grip.map(|g| widen(self.object_aabb(g.object), ACTIVATION_GAP)),
        }
    }

    /// How far an object's body may move in a step (m): twice its speed's worth, for the
    /// near tests of [`Spatial::object_aabb`] and [`Spatial::object_capsule`].
    fn step_reach(&self, body: &RigidBody) -> f64 {
        2.0 * speed_of(body, self.radius) * self.dt
    }

    /// Object `i`'s enclosing capsule (segment, radius), and how far it may move in a step
    /// (m), as [`Spatial::object_aabb`] has it.
    fn object_capsule(&self, i: usize) -> ((Segment, f64), f64) {
        let (pose, extra) = match self.objects[i] {
            Some(h) => {
                let body = &self.world.bodies[h];
                (to_iso(body.position()), self.step_reach(body))
            }
            None => {
                let p = self.rest[i];
                (Isometry3::translation(p[0], p[1], self.half_height), 0.0)
            }
        };
        ((axis_segment(&pose, self.half_height), self.radius), extra)
    }

    /// Whether `sweep` comes within [`ACTIVATION_GAP`] of object `i`.
    fn sweep_near(&self, sweep: &Sweep, i: usize) -> bool {
        let (capsule, extra) = self.object_capsule(i);
        sweep.near(&self.object_aabb(i), capsule, extra)
    }

    /// Puts into the world every object the arm, the carried object or a moving object
    /// comes within [`ACTIVATION_GAP`] of in a step: `arm`, from [`Spatial::swept`].
    fn activate(&mut self, arm: &Sweep) {
        let n = self.objects.len();
        // An object entering can bring others in: repeat until nothing changes.
        let mut changed = true;
        while changed {
            changed = false;
            for j in 0..n {
                if self.objects[j].is_some() || self.out[j] {
                    continue;
                }
                let bj = self.object_aabb(j);
                let near_arm = self.sweep_near(arm, j);
                let near_moving = !near_arm
                    && (0..n).any(|m| {
                        self.objects[m].is_some_and(|h| {
                            !is_at_rest(&self.world.bodies[h], self.radius)
                                && widen(self.object_aabb(m), ACTIVATION_GAP).intersects(&bj)
                        })
                    });
                if near_arm || near_moving {
                    self.insert(j, false);
                    changed = true;
                }
            }
        }
    }

    /// Whether the arm (or the carried object) comes within [`ACTIVATION_GAP`] of any
    /// object in a step: `arm`, from [`Spatial::swept`].
    fn anything_near(&self, arm: &Sweep, grip: Option<Grip>) -> bool {
        (0..self.objects.len())
            .any(|i| !self.out[i] && grip.is_none_or(|g| g.object != i) && self.sweep_near(arm, i))
    }

    /// How far arm shapes (and the object `grip` carries) travel from `a` to `b`, as a
    /// fraction of each one's allowance, the largest over them.
    fn travel(&self, a: &ArmPose, b: &ArmPose, grip: Option<Grip>) -> f64 {
        let carried = grip.map_or(0.0, |g| {
            let shape = self.object_geometry();
            let travel = shape_travel(
                &(a.tool * g.offset),
                &(b.tool * g.offset),
                shape.bounding_radius(),
            );
            travel / allowance(self.radius, &shape)
        });
        self.shapes
            .iter()
            .enumerate()
            .map(|(k, s)| shape_travel(&a.shapes[k], &b.shapes[k], s.bound) / s.max_travel)
            .fold(carried, f64::max)
    }

    /// An object's shape, about its axis.
    fn object_geometry(&self) -> Geometry {
        Geometry::Cylinder {
            radius: self.radius,
            half_length: self.half_height,
        }
    }

    /// Substeps the step from `a` to `b` needs so that no arm shape, nor the object `grip`
    /// carries, travels more than its allowance within one.
    fn substeps(&self, a: &ArmPose, b: &ArmPose, grip: Option<Grip>) -> usize {
        (self.travel(a, b, grip).ceil() as usize).clamp(1, MAX_SUBSTEPS)
    }

    /// Records each new touching (shape's link, object, segment) of the last step at time
    /// `t`, and the deepest arm-object overlap.
    fn record_contacts(
        &mut self,
        timing: &ActionTiming,
        starts: &[f64],
        t: f64,
        seen: &mut Vec<(usize, usize, usize)>,
        report: &mut Report,
    ) {
        let (segment, _) = timing.segment_at(t).expect("segments");
        for pair in self.world.narrow_phase.contact_pairs() {
            let (a, b) = (
                self.world.colliders[pair.collider1].user_data,
                self.world.colliders[pair.collider2].user_data,
            );
            let index = |d: u128| d as u64 as usize;
            // (the arm shape, or None for the picked object; the other object)
            let (shape, object) = match (a >> 64, b >> 64) {
                (ROLE_SHAPE, ROLE_OBJECT) => (Some(index(a)), index(b)),
                (ROLE_OBJECT, ROLE_SHAPE) => (Some(index(b)), index(a)),
                (ROLE_OBJECT, ROLE_OBJECT) => {
                    let (i, j) = (index(a), index(b));
                    if !touching(pair) {
                        continue;
                    }
                    self.disturbed[i] = true;
                    self.disturbed[j] = true;
                    match self.picked {
                        Some(p) if p == i => (None, j),
                        Some(p) if p == j => (None, i),
                        _ => continue,
                    }
                }
                _ => continue,
            };
            let Some((_, deepest)) = pair.find_deepest_contact() else {
                continue;
            };
            if deepest.dist > TOUCH {
                continue;
            }
            self.disturbed[object] = true;
            let link = match shape {
                Some(k) => {
                    report.max_penetration = report.max_penetration.max(-deepest.dist as f64);
                    self.shapes[k].link.clone()
                }
                None => PICKED_LINK.into(),
            };
            // Links with several shapes are reported once per object and segment.
            let key = (
                shape.map_or(usize::MAX, |k| {
                    self.shapes.iter().position(|s| s.link == link).unwrap_or(k)
                }),
                object,
                segment,
            );
            if !seen.contains(&key) {
                seen.push(key);
                report.contacts.push(ArmContact {
                    link,
                    object,
                    segment,
                    motion: timing.segments[segment].motion,
                    time: t.max(starts[segment]),
                });
            }
        }
    }

    /// Takes out of the world, standing where it is, each object at rest and upright that
    /// neither the arm (`arm`, from [`Spatial::swept`]) nor anything moving comes within
    /// [`ACTIVATION_GAP`] of; never `keep` (the picked object, which ignores the arm).
    fn deactivate(&mut self, arm: &Sweep, keep: Option<usize>) {
        let n = self.objects.len();
        let mut moving = Vec::new();
        for m in 0..n {
            if let Some(h) = self.objects[m] {
                let body = &self.world.bodies[h];
                if !body.is_dynamic() || !is_at_rest(body, self.radius) {
                    moving.push(widen(self.object_aabb(m), ACTIVATION_GAP));
                }
            }
        }
        for i in 0..n {
            let Some(h) = self.objects[i] else { continue };
            let body = &self.world.bodies[h];
            let upright = (body.rotation() * Vector::Z).z > UPRIGHT;
            if keep == Some(i) || !body.is_dynamic() || !is_at_rest(body, self.radius) || !upright {
                continue;
            }
            let bi = self.object_aabb(i);
            if self.sweep_near(arm, i) || moving.iter().any(|x| x.intersects(&bi)) {
                continue;
            }
            let c = body.translation();
            self.rest[i] = [c.x as f64, c.y as f64];
            self.world.remove_body_with_colliders(h, true);
            self.objects[i] = None;
        }
    }

    /// Takes out of the world each object that fell past the table's edge, where it is.
    fn drop_fallen(&mut self, report: &mut Report) {
        for i in 0..self.objects.len() {
            let Some(h) = self.objects[i] else { continue };
            let c = self.world.bodies[h].translation();
            if (c.z as f64) < -FALL_DEPTH {
                self.rest[i] = [c.x as f64, c.y as f64];
                self.world.remove_body_with_colliders(h, true);
                self.objects[i] = None;
                self.out[i] = true;
                report.fallen.push(i);
            }
        }
    }

    /// The fastest dynamic object's speed (m/s, spin as rim speed); 0 with none.
    fn max_speed(&self) -> f64 {
        self.objects
            .iter()
            .flatten()
            .map(|&h| &self.world.bodies[h])
            .filter(|b| b.is_dynamic())
            .map(|b| speed_of(b, self.radius))
            .fold(0.0, f64::max)
    }
}

/// How far a moving `geometry` may travel in a substep (m): half of the object radius plus
/// its own smallest half extent, so it cannot jump over an object.
fn allowance(object_radius: f64, geometry: &Geometry) -> f64 {
    let thinnest = match *geometry {
        Geometry::Box { half } => half.iter().copied().fold(f64::INFINITY, f64::min),
        Geometry::Cylinder {
            radius,
            half_length,
        } => radius.min(half_length),
        Geometry::Capsule { radius, .. } | Geometry::Sphere { radius } => radius,
    };
    0.5 * (object_radius + thinnest)
}

/// A collider for an arm shape, in its parry frame ([`Geometry::to_parry`]).
fn shape_collider(geometry: &Geometry) -> ColliderBuilder {
    match *geometry {
        Geometry::Box { half } => {
            ColliderBuilder::cuboid(half[0] as f32, half[1] as f32, half[2] as f32)
        }
        Geometry::Cylinder {
            radius,
            half_length,
        } => ColliderBuilder::cylinder(half_length as f32, radius as f32),
        Geometry::Capsule {
            radius,
            half_length,
        } => ColliderBuilder::capsule_z(half_length as f32, radius as f32),
        Geometry::Sphere { radius } => ColliderBuilder::ball(radius as f32),
    }
}

/// Drops each contact pair of two round shapes (cylinders, capsules, balls) whose enclosing
/// capsules are farther apart than rapier's prediction distance, so it would get no contact:
/// an inclined link's AABB overlaps objects it is far from, and these pairs' GJK runs were a
/// third of the narrow phase.
struct FarPairs {
    /// rapier's contact prediction distance (m).
    prediction: f64,
}

impl PhysicsHooks for FarPairs {
    fn filter_contact_pair(&self, cx: &PairFilterContext) -> Option<SolverFlags> {
        let (a, b) = (&cx.colliders[cx.collider1], &cx.colliders[cx.collider2]);
        (!farther_than(a, b, self.prediction)).then(SolverFlags::default)
    }
}

/// Whether colliders `a` and `b` are round shapes whose enclosing capsules are more than `d`
/// (m) apart.
fn farther_than(a: &Collider, b: &Collider, d: f64) -> bool {
    match (enclosing_capsule(a), enclosing_capsule(b)) {
        (Some(((p0, p1), r1)), Some(((q0, q1), r2))) => {
            segment_distance(p0, p1, q0, q1) - r1 - r2 > d
        }
        _ => false,
    }
}

/// A capsule enclosing a collider's shape, in the world: its segment and radius, for the
/// round shapes only.
fn enclosing_capsule(c: &Collider) -> Option<(Segment, f64)> {
    let shape = c.shape();
    let v = |p: Vector| Vector3::new(p.x as f64, p.y as f64, p.z as f64);
    let ((a, b), radius) = if let Some(cyl) = shape.as_cylinder() {
        // rapier's cylinders run along y.
        let h = Vector3::new(0.0, cyl.half_height as f64, 0.0);
        ((-h, h), cyl.radius)
    } else if let Some(rc) = shape.as_round_cylinder() {
        let h = Vector3::new(0.0, rc.inner_shape.half_height as f64, 0.0);
        ((-h, h), rc.inner_shape.radius + rc.border_radius)
    } else if let Some(cap) = shape.as_capsule() {
        ((v(cap.segment.a), v(cap.segment.b)), cap.radius)
    } else {
        (Default::default(), shape.as_ball()?.radius)
    };
    let pose = to_iso(c.position());
    Some((
        (
            pose.transform_point(&a.into()).coords,
            pose.transform_point(&b.into()).coords,
        ),
        radius as f64,
    ))
}

/// The arm poses a fraction `f` of the way from `a` to `b` (each shape's translation
/// interpolated linearly, its rotation spherically).
fn interpolate(a: &ArmPose, b: &ArmPose, f: f64) -> ArmPose {
    let lerp = |p: &Isometry3<f64>, q: &Isometry3<f64>| p.lerp_slerp(q, f);
    ArmPose {
        shapes: a
            .shapes
            .iter()
            .zip(&b.shapes)
            .map(|(p, q)| lerp(p, q))
            .collect(),
        tool: lerp(&a.tool, &b.tool),
        aabbs: Vec::new(),
        segments: Vec::new(),
    }
}

/// How far any point within `bound` of a shape's origin moves from `a` to `b` at most (m).
fn shape_travel(a: &Isometry3<f64>, b: &Isometry3<f64>, bound: f64) -> f64 {
    let d = (b.translation.vector - a.translation.vector).norm();
    d + a.rotation.angle_to(&b.rotation) * bound
}

fn speed_of(body: &RigidBody, r: f64) -> f64 {
    (body.linvel().length() as f64).max(body.angvel().length() as f64 * r)
}

fn is_at_rest(body: &RigidBody, r: f64) -> bool {
    speed_of(body, r) < QUIET_SPEED
}

/// The world AABB of `geometry` at `pose`, in closed form.
fn aabb_of(geometry: &Geometry, pose: &Isometry3<f64>) -> Aabb {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let half: [f64; 3] = match *geometry {
        Geometry::Box { half } => {
            std::array::from_fn(|i| (0..3).map(|j| m[(i, j)].abs() * half[j]).sum())
        }
        // Along z (URDF): the axis's i-th component a gives h |a| + r sqrt(1 - a^2) for a
        // cylinder, h |a| + r for a capsule.
        Geometry::Cylinder {
            radius,
            half_length,
        } => std::array::from_fn(|i| {
            let a = m[(i, 2)].clamp(-1.0, 1.0);
            half_length * a.abs() + radius * (1.0 - a * a).sqrt()
        }),
        Geometry::Capsule {
            radius,
            half_length,
        } => std::array::from_fn(|i| half_length * m[(i, 2)].abs() + radius),
        Geometry::Sphere { radius } => [radius; 3],
    };
    let c = pose.translation.vector;
    Aabb::new(
        Vector::new(
            (c.x - half[0]) as f32,
            (c.y - half[1]) as f32,
            (c.z - half[2]) as f32,
        ),
        Vector::new(
            (c.x + half[0]) as f32,
            (c.y + half[1]) as f32,
            (c.z + half[2]) as f32,
        ),
    )
}

fn widen(b: Aabb, gap: f64) -> Aabb {
    let g = Vector::splat(gap as f32);
    Aabb::new(b.mins - g, b.maxs + g)
}

/// nalgebra (f64) to rapier's pose (f32).
fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let r = p.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(r.i as f32, r.j as f32, r.k as f32, r.w as f32).normalize(),
    )
}

/// rapier's pose (f32) to nalgebra (f64).
fn to_iso(p: &Pose) -> Isometry3<f64> {
    let (t, r) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Joints;
    use rand::{RngExt, SeedableRng};

    /// The pair filter drops only pairs that have no contact: for every arm shape at random
    /// configurations and an object placed at random near the tool, parry finds no contact
    /// within the prediction distance whenever [`farther_than`] says the two are farther apart.
    #[test]
    fn the_pair_filter_drops_only_pairs_without_contacts() {
        let config = Config::default();
        let robot = Ur5::embedded();
        let engine = Spatial::new(&config, &robot);
        let prediction = engine.world.integration_parameters.prediction_distance();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut dropped, mut kept, mut touching) = (0, 0, 0);
        for _ in 0..300 {
            let q: Joints = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            let arm = engine.arm_pose(&q);
            let c = arm.tool.translation.vector;
            let spot = Isometry3::translation(
                c.x + rng.random_range(-0.2..0.2),
                c.y + rng.random_range(-0.2..0.2),
                c.z + rng.random_range(-0.2..0.2),
            ) * UnitQuaternion::from_euler_angles(
                std::f64::consts::FRAC_PI_2 + rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                0.0,
            );
            let object = engine.object_collider().position(to_pose(&spot)).build();
            for (s, pose) in robot.collision().shapes().iter().zip(&arm.shapes) {
                let link = shape_collider(&s.geometry)
                    .position(to_pose(&(pose * s.geometry.to_parry())))
                    .build();
                let contact = rapier3d::parry::query::contact(
                    link.position(),
                    link.shape(),
                    object.position(),
                    object.shape(),
                    prediction,
                )
                .unwrap();
                if farther_than(&link, &object, prediction as f64) {
                    assert!(contact.is_none(), "{} dropped with {contact:?}", s.link);
                    dropped += 1;
                } else {
                    kept += 1;
                    touching += usize::from(contact.is_some_and(|c| c.dist <= 0.0));
                }
            }
        }
        // All three cases occur, so the test says something.
        assert!(
            dropped > 100 && kept > 100 && touching > 10,
            "{dropped} dropped, {kept} kept, {touching} overlapping"
        );
    }

    /// The capsule test of a sweep never says "far" of an object that some arm shape's capsule
    /// comes within the gap of, anywhere along the step (poses interpolated as substeps are).
    #[test]
    fn a_sweep_is_near_whatever_a_capsule_passes_within_the_gap_of() {
        let config = Config::default();
        let robot = Ur5::embedded();
        let engine = Spatial::new(&config, &robot);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let everywhere = Aabb::new(Vector::splat(-1e3), Vector::splat(1e3));
        let (mut near, mut far) = (0, 0);
        for _ in 0..400 {
            let qa: Joints = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            let qb: Joints = std::array::from_fn(|k| qa[k] + rng.random_range(-0.05..0.05));
            let (a, b) = (engine.arm_pose(&qa), engine.arm_pose(&qb));
            let mut sweep = engine.swept(&a, &b, None);
            // Only the capsules decide.
            for s in &mut sweep.shapes {
                s.aabb = everywhere;
            }
            let c = a.tool.translation.vector;
            let centre = Isometry3::translation(
                c.x + rng.random_range(-0.15..0.15),
                c.y + rng.random_range(-0.15..0.15),
                c.z + rng.random_range(-0.15..0.15),
            );
            let (h, r) = (engine.half_height, engine.radius);
            let object = axis_segment(&centre, h);
            let said = sweep.near(&everywhere, (object, r), 0.0);
            let closest = (0..=20)
                .map(|k| interpolate(&a, &b, k as f64 / 20.0))
                .flat_map(|pose| {
                    engine
                        .shapes
                        .iter()
                        .zip(&pose.shapes)
                        .map(|(s, p)| {
                            let (p0, p1) = axis_segment(p, s.capsule.0);
                            segment_distance(p0, p1, object.0, object.1) - s.capsule.1 - r
                        })
                        .collect::<Vec<_>>()
                })
                .fold(f64::INFINITY, f64::min);
            if closest < ACTIVATION_GAP {
                assert!(said, "a capsule passes {closest} m from the object");
            }
            if said {
                near += 1;
            } else {
                far += 1;
            }
        }
        // Both answers occur, so the test says something.
        assert!(near > 20 && far > 20, "{near} near, {far} far");
    }
}
