//! The timing model: how long each high-level action takes the arm, or why it cannot do it.
//!
//! Joint-space moves follow a synchronised time-optimal trapezoidal profile: every joint
//! starts and stops together, so the move lasts as long as its slowest joint would alone.
//! Cartesian segments (descend, lift, sweep) run at a fixed tool speed, checked by IK at
//! evenly spaced samples, with the branch followed from sample to sample. Each action's
//! timing carries its joint trajectory ([`super::trajectory`]).

use super::collision::Obstacle;
use super::trajectory::{Path, Segment, Trapezoid};
use super::{Joints, Ur5};
use crate::config::TimingConfig;
use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::sync::Arc;

/// One motion of an action, in execution order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Joint-space move from home to above the object or the sweep start.
    ToApproach,
    /// Vertical Cartesian descent to the grasp or sweep height.
    Descend,
    /// Gripper closing.
    Close,
    /// Vertical Cartesian lift back to the approach height.
    Lift,
    /// Joint-space move from above the object to above the place point.
    Transfer,
    /// Gripper opening.
    Open,
    /// The Cartesian forearm sweep.
    Sweep,
    /// Joint-space move back to the home pose.
    ToHome,
}

/// The segments of a pick&place that depend on the grasp alone (to, descend, close, lift):
/// a pick whose collision lies in them collides at every place point.
pub const GRASP_SEGMENTS: usize = 4;

/// A feasible action's timing: its segments in order, each with its joint path.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ActionTiming {
    /// The motions, in execution order.
    pub segments: Vec<Segment>,
}

/// The grasp side of a pick on its nearest branches ([`Timing::grasp`]): the move above the
/// object and the descent, and whether those with the gripper's close and the lift clear the
/// collision margin.
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    p: [f64; 2],
    to: Segment,
    down: Segment,
    checked: Result<(), Infeasible>,
}

impl ActionTiming {
    /// The whole action's duration (s).
    pub fn total(&self) -> f64 {
        self.segments.iter().map(|s| s.duration).sum()
    }

    /// The segment running `t` seconds after the action's start and the time into it (the
    /// last segment's end past the end, the first's start before the start); `None` for an
    /// action without segments.
    pub fn segment_at(&self, t: f64) -> Option<(usize, f64)> {
        let mut start = 0.0;
        for (k, seg) in self.segments.iter().enumerate() {
            if t < start + seg.duration || k + 1 == self.segments.len() {
                return Some((k, t - start));
            }
            start += seg.duration;
        }
        None
    }

    /// The push's Cartesian sweep; `None` for a pick&place.
    pub fn sweep(&self) -> Option<&Segment> {
        self.segments.iter().find(|s| s.motion == Motion::Sweep)
    }

    /// The configuration `t` seconds after the action's start (clamped to the action);
    /// `None` for an action without segments.
    pub fn config_at(&self, t: f64) -> Option<Joints> {
        self.segment_at(t)
            .map(|(k, local)| self.segments[k].config_at(local))
    }

    /// Steps of `dt` seconds that cover the action (at least 1): the 3D engine's steps.
    pub fn steps(&self, dt: f64) -> usize {
        (self.total() / dt).ceil().max(1.0) as usize
    }

    /// The time of step `k` of `dt` seconds (s from the start, clamped to the action's end).
    pub fn step_time(&self, k: usize, dt: f64) -> f64 {
        (k as f64 * dt).min(self.total())
    }

    /// The joint trajectory sampled at the 3D engine's steps of `dt` seconds: the times (from
    /// 0, the start, to the end) and the configuration at each; `None` for an action
    /// without segments.
    pub fn sample(&self, dt: f64) -> Option<(Vec<f64>, Vec<Joints>)> {
        let times: Vec<f64> = (0..=self.steps(dt))
            .map(|k| self.step_time(k, dt))
            .collect();
        let q = times
            .iter()
            .map(|&t| self.config_at(t))
            .collect::<Option<Vec<Joints>>>()?;
        Some((times, q))
    }
}

/// A waypoint of an action, named in infeasibility reasons.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waypoint {
    /// Above the object to pick, or above the sweep start.
    Approach,
    /// At the grasp or sweep height.
    Contact,
    /// Above the place point.
    AbovePlace,
    /// At the place height.
    Place,
    /// A sample along the sweep.
    Sweep,
}

/// Why an action cannot be executed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Infeasible {
    /// No IK solution within joint limits at this waypoint.
    #[error("no IK solution at the {0:?} waypoint")]
    Unreachable(Waypoint),
    /// The IK branch changes along a Cartesian segment (a joint would jump).
    #[error("IK branch flips during the {0:?} motion")]
    BranchFlip(Motion),
    /// The sweep has no length, or its direction is undefined.
    #[error("degenerate sweep (zero length or direction)")]
    DegenerateSweep,
    /// A link's collision shape comes nearer the table or the base than the margin at some
    /// configuration of a segment, on every IK branch tried.
    #[error(
        "link `{link}` comes within {clearance:.4} m of {obstacle} (margin {margin} m) in \
         segment {segment} ({motion:?})"
    )]
    Collision {
        /// The link.
        link: Arc<str>,
        /// What it comes near.
        obstacle: Obstacle,
        /// Its clearance there (m): negative below the table.
        clearance: f64,
        /// The margin it breaks (m).
        margin: f64,
        /// The segment's index in the action, from 0.
        segment: usize,
        /// The segment's motion.
        motion: Motion,
    },
}

/// Why the timing model could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    /// The configured home pose has no elbow-up IK solution.
    #[error("home pose {0:?} (tool pointing down) is unreachable")]
    HomeUnreachable([f64; 3]),
    /// The URDF has no link whose height tells elbow up from elbow down.
    #[error("the URDF has no `forearm_link` to choose the elbow-up home configuration")]
    NoElbowLink,
    /// A joint's speed limit is below [`MIN_JOINT_SPEED`].
    #[error(
        "joint {joint} turns at most {speed} rad/s (`timing.max_joint_velocity`, capped by the \
         URDF's limit, times `timing.velocity_scaling`): out of range, >= {MIN_JOINT_SPEED} \
         rad/s, since a joint move's duration sets how long the 3D execution steps"
    )]
    JointSpeed {
        /// The joint's index.
        joint: usize,
        /// Its speed limit (rad/s).
        speed: f64,
    },
    /// The joints' acceleration limit is below [`MIN_JOINT_ACCELERATION`].
    #[error(
        "the joints accelerate at most {0} rad/s^2 (`timing.max_joint_acceleration` times \
         `timing.velocity_scaling`): out of range, >= {MIN_JOINT_ACCELERATION} rad/s^2, since \
         a joint move's duration sets how long the 3D execution steps"
    )]
    JointAcceleration(f64),
}

/// Least speed limit of any joint, `timing.max_joint_velocity` (capped by the URDF's)
/// times `timing.velocity_scaling` (rad/s): a joint turns its whole 4 pi range in at most
/// about 250 s.
pub const MIN_JOINT_SPEED: f64 = 0.05;

/// Least joint acceleration limit, `timing.max_joint_acceleration` times
/// `timing.velocity_scaling` (rad/s^2).
pub const MIN_JOINT_ACCELERATION: f64 = 0.05;

/// The timing model of one robot under one [`TimingConfig`].
#[derive(Debug, Clone)]
pub struct Timing {
    robot: Ur5,
    cfg: TimingConfig,
    home: Joints,
    vmax: [f64; 6],
    amax: f64,
}

/// Tool pointing down (tool z = -world z), its x axis along the horizontal angle `yaw`.
pub fn down_pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    let (sin, cos) = libm::sincos(yaw);
    let tool_x = Vector3::new(cos, sin, 0.0);
    let tool_z = Vector3::new(0.0, 0.0, -1.0);
    frame(Vector3::new(x, y, z), tool_x, tool_z)
}

/// The orientation held fixed through a sweep along the push direction `d`: tool z = d
/// and tool x down (the paper's), then turned by `roll` about d and tilted by `tilt`, tool z
/// pitched below the horizontal about the horizontal axis across d.
pub fn sweep_pose(x: f64, y: f64, z: f64, d: [f64; 2], roll: f64, tilt: f64) -> Isometry3<f64> {
    let tool_x = Vector3::new(0.0, 0.0, -1.0);
    let tool_z = Vector3::new(d[0], d[1], 0.0);
    let mut pose = frame(Vector3::new(x, y, z), tool_x, tool_z);
    // Skipped at zero so the paper's pose stays the bit-exact frame above.
    if roll != 0.0 {
        pose.rotation *= turn(Vector3::z(), roll);
    }
    if tilt != 0.0 {
        pose.rotation = turn(Vector3::new(-d[1], d[0], 0.0), tilt) * pose.rotation;
    }
    pose
}

/// The rotation by `angle` about the unit `axis` (libm's sincos, for determinism).
fn turn(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    let (sin, cos) = libm::sincos(0.5 * angle);
    UnitQuaternion::new_unchecked(Quaternion::new(
        cos,
        axis.x * sin,
        axis.y * sin,
        axis.z * sin,
    ))
}

fn frame(p: Vector3<f64>, x: Vector3<f64>, z: Vector3<f64>) -> Isometry3<f64> {
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

impl Timing {
    /// Builds the model; the home configuration is the elbow-up IK solution of the
    /// configured home pose.
    pub fn new(robot: Ur5, cfg: TimingConfig) -> Result<Timing, TimingError> {
        let s = cfg.velocity_scaling;
        let urdf_v = robot.velocity_limits();
        let vmax = std::array::from_fn(|j| cfg.max_joint_velocity.min(urdf_v[j]) * s);
        let amax = cfg.max_joint_acceleration * s;
        if let Some(joint) = (0..6).find(|&j| vmax[j] < MIN_JOINT_SPEED) {
            return Err(TimingError::JointSpeed {
                joint,
                speed: vmax[joint],
            });
        }
        if amax < MIN_JOINT_ACCELERATION {
            return Err(TimingError::JointAcceleration(amax));
        }
        let [hx, hy, hz] = cfg.home;
        let pose = down_pose(hx, hy, hz, libm::atan2(hy, hx));
        let home =
            elbow_up(&robot, &robot.ik(&pose))?.ok_or(TimingError::HomeUnreachable(cfg.home))?;
        Ok(Timing {
            robot,
            cfg,
            home,
            vmax,
            amax,
        })
    }

    /// The home configuration.
    pub fn home(&self) -> Joints {
        self.home
    }

    /// The robot model.
    pub fn robot(&self) -> &Ur5 {
        &self.robot
    }

    /// The config this model was built from.
    pub fn config(&self) -> &TimingConfig {
        &self.cfg
    }

    /// The arm with the tool in the sweep pose at `c` on the table (push direction `d`), on
    /// the IK branch nearest `reference` (home, or where a timed sweep started): where a
    /// sweep starting there puts the arm, as far as a plan needs it before the sweep is
    /// timed; `None` if the pose is unreachable.
    pub fn sweep_config(&self, c: [f64; 2], d: [f64; 2], reference: &Joints) -> Option<Joints> {
        let t = &self.cfg;
        let pose = sweep_pose(c[0], c[1], t.push_height, d, t.sweep_roll, t.sweep_tilt);
        self.robot.ik_nearest(&pose, reference)
    }

    /// Duration of a synchronised joint-space move from `a` to `b` (s).
    pub fn move_time(&self, a: &Joints, b: &Joints) -> f64 {
        self.slowest_profile(a, b).duration()
    }

    /// The profile of the joint whose move from `a` to `b` takes longest: the synchronised
    /// move's.
    fn slowest_profile(&self, a: &Joints, b: &Joints) -> Trapezoid {
        (0..6)
            .map(|j| Trapezoid::new(b[j] - a[j], self.vmax[j], self.amax))
            .fold(Trapezoid::new(0.0, 1.0, 1.0), |slowest, p| {
                if p.duration() > slowest.duration() {
                    p
                } else {
                    slowest
                }
            })
    }

    /// The synchronised joint-space move from `a` to `b`.
    pub fn joint_move(&self, motion: Motion, a: &Joints, b: &Joints) -> Segment {
        let profile = self.slowest_profile(a, b);
        Segment {
            motion,
            duration: profile.duration(),
            path: Path::Joint {
                from: *a,
                to: *b,
                profile,
            },
        }
    }

    /// Follows a straight Cartesian segment at fixed orientation from configuration `q0`
    /// (already at the first pose) through `n` evenly spaced samples; each sample is
    /// reached at the tool speed, or slower where a joint's velocity limit binds.
    fn cartesian(
        &self,
        q0: Joints,
        pose_at: impl Fn(f64) -> Isometry3<f64>,
        length: f64,
        n: usize,
        motion: Motion,
        waypoint: Waypoint,
    ) -> Result<Segment, Infeasible> {
        let mut q = q0;
        let mut t = 0.0;
        let mut samples = Vec::with_capacity(n);
        let mut times = Vec::with_capacity(n);
        samples.push(q0);
        times.push(0.0);
        let step_len = length / (n - 1) as f64;
        for k in 1..n {
            let pose = pose_at(k as f64 / (n - 1) as f64);
            let next = self
                .robot
                .ik_nearest(&pose, &q)
                .ok_or(Infeasible::Unreachable(waypoint))?;
            let mut joint_time: f64 = 0.0;
            for j in 0..6 {
                let dq = (next[j] - q[j]).abs();
                if dq > self.cfg.max_joint_step {
                    return Err(Infeasible::BranchFlip(motion));
                }
                joint_time = joint_time.max(dq / self.vmax[j]);
            }
            t += (step_len / self.cfg.cartesian_speed).max(joint_time);
            q = next;
            samples.push(q);
            times.push(t);
        }
        Ok(Segment {
            motion,
            duration: t,
            path: Path::Cartesian { samples, times },
        })
    }

    /// The vertical descent by the approach height from `q_above`, at `above`.
    fn descend(
        &self,
        q_above: Joints,
        above: Isometry3<f64>,
        contact_wp: Waypoint,
    ) -> Result<Segment, Infeasible> {
        let h = self.cfg.approach_height;
        self.cartesian(
            q_above,
            |s| {
                let mut p = above;
                p.translation.vector.z -= h * s;
                p
            },
            h,
            self.cfg.approach_samples,
            Motion::Descend,
            contact_wp,
        )
    }

    /// Reaches `above` from `from` by a joint move, then descends vertically by the approach
    /// height; returns the two segments.
    fn approach(
        &self,
        from: &Joints,
        motion: Motion,
        above: Isometry3<f64>,
        above_wp: Waypoint,
        contact_wp: Waypoint,
    ) -> Result<[Segment; 2], Infeasible> {
        let descend = |q_above: Joints| self.descend(q_above, above, contact_wp);
        let nearest = self
            .robot
            .ik_nearest(&above, from)
            .ok_or(Infeasible::Unreachable(above_wp))?;
        let (q_above, down) = match descend(nearest) {
            Ok(down) => (nearest, down),
            // Near a singularity the nearest branch may flip on the way down while another
            // branch descends smoothly: try the others, nearest first.
            Err(first) => {
                let mut others = self.robot.ik(&above);
                others.sort_by(|a, b| max_abs_diff(a, from).total_cmp(&max_abs_diff(b, from)));
                others
                    .into_iter()
                    .find_map(|q| descend(q).ok().map(|down| (q, down)))
                    .ok_or(first)?
            }
        };
        Ok([self.joint_move(motion, from, &q_above), down])
    }

    /// An upper bound on the duration of any feasible pick&place ([`Timing::pick`]), from
    /// the limits alone (s). Each of its three joint moves turns every joint by at most its
    /// range (the limits, a few ulps of slack; 4 pi for a continuous joint, whose IK values
    /// are wrapped within pi of home or of the previous waypoint), and a synchronised move
    /// lasts as long as its slowest joint's trapezoid, which grows with the distance. Each
    /// of its four vertical Cartesian segments takes, per sample step, the step at the tool
    /// speed or the largest joint step a segment allows (`max_joint_step`) at the slowest
    /// joint's velocity, whichever is longer. Then the gripper's two times.
    pub fn pick_time_bound(&self) -> f64 {
        let limits = self.robot.joint_limits();
        let joint_move = (0..6)
            .map(|j| {
                let (lo, hi) = limits[j];
                let range = if (hi - lo).is_finite() {
                    hi - lo + 1e-9
                } else {
                    4.0 * std::f64::consts::PI
                };
                Trapezoid::new(range, self.vmax[j], self.amax).duration()
            })
            .fold(0.0, f64::max);
        let c = &self.cfg;
        let steps = (c.approach_samples - 1) as f64;
        let slowest = self.vmax.iter().copied().fold(f64::INFINITY, f64::min);
        let vertical =
            steps * (c.approach_height / steps / c.cartesian_speed).max(c.max_joint_step / slowest);
        3.0 * joint_move + 4.0 * vertical + c.gripper_close + c.gripper_open
    }

    /// Timing of pick(object at `p`) and place at `q`, both on the table plane.
    /// home -> above p -> descend -> close -> lift -> above q -> descend -> open -> lift -> home.
    ///
    /// The IK branches are the nearest ones (as [`Ur5::ik_nearest`]); when that trajectory
    /// collides ([`Timing::check`]), the other branches above the object and above the
    /// place point are tried, nearest first, and the first collision-free one is taken. If
    /// none is, the collision reported lies in the first [`GRASP_SEGMENTS`] segments only
    /// when no branch above the object is free. The same as [`Timing::place`] after
    /// [`Timing::grasp`].
    pub fn pick(&self, p: [f64; 2], q: [f64; 2]) -> Result<ActionTiming, Infeasible> {
        self.place(&self.grasp(p)?, q)
    }

    /// The grasp side of a pick of the object at `p` on its nearest branches, checked: what
    /// every place point's [`Timing::place`] shares, so a caller trying several place
    /// points, or the same object again, computes it once.
    pub fn grasp(&self, p: [f64; 2]) -> Result<Grasp, Infeasible> {
        let [to, down] = self.approach(
            &self.home,
            Motion::ToApproach,
            self.grasp_pose(p),
            Waypoint::Approach,
            Waypoint::Contact,
        )?;
        let [close, lift] = self.hold_and_lift(&down, Motion::Close, self.cfg.gripper_close);
        let checked = self.check_segments(&[to.clone(), down.clone(), close, lift], 0);
        Ok(Grasp {
            p,
            to,
            down,
            checked,
        })
    }

    /// [`Timing::pick`] of the grasped object, placed at `q`.
    pub fn place(&self, grasp: &Grasp, q: [f64; 2]) -> Result<ActionTiming, Infeasible> {
        let place = self.grasp_pose(q);
        let place_part = |from: &Joints| {
            self.approach(
                from,
                Motion::Transfer,
                place,
                Waypoint::AbovePlace,
                Waypoint::Place,
            )
        };
        let g0 = grasp.to.end();
        let [transfer, down2] = place_part(&g0)?;
        let first = self.pick_timing(grasp.to.clone(), grasp.down.clone(), transfer, down2);
        // The check of the whole trajectory, in segment order: the grasp side's, then the rest.
        let checked = grasp
            .checked
            .clone()
            .and_then(|()| self.check_segments(&first.segments[GRASP_SEGMENTS..], GRASP_SEGMENTS));
        let Err(collision) = checked else {
            return Ok(first);
        };
        // The grasp side's segments (to, down, close, lift) depend on the grasp branch
        // only; the rest on both. The first grasp branch again, with the other place
        // branches, then the other grasp branches.
        let grasp_pose = self.grasp_pose(grasp.p);
        let others = self.branches(&grasp_pose, &self.home);
        let mut place_side = None;
        for g in std::iter::once(g0).chain(others.into_iter().filter(|g| *g != g0)) {
            if !self.free(&g) {
                continue;
            }
            let to = self.joint_move(Motion::ToApproach, &self.home, &g);
            let Ok(down) = self.descend(g, grasp_pose, Waypoint::Contact) else {
                continue;
            };
            if self.check_segments(&[to.clone(), down.clone()], 0).is_err() {
                continue;
            }
            let nearest = place_part(&g)
                .map_err(|e| place_side.get_or_insert(e).clone())
                .ok();
            let others = self.branches(&place, &g).into_iter().filter_map(|b| {
                if !self.free(&b) {
                    return None;
                }
                let down2 = self.descend(b, place, Waypoint::Place).ok()?;
                Some([self.joint_move(Motion::Transfer, &g, &b), down2])
            });
            for [transfer, down2] in nearest.into_iter().chain(others) {
                let timing = self.pick_timing(to.clone(), down.clone(), transfer, down2);
                match self.check(&timing) {
                    Ok(()) => return Ok(timing),
                    Err(e) => {
                        place_side.get_or_insert(e);
                    }
                }
            }
        }
        // A collision in the grasp side ([`GRASP_SEGMENTS`]) means no branch above the object
        // is free, whatever the place point.
        Err(place_side.unwrap_or(collision))
    }

    /// The tool pose above a point of the table from which a pick descends to grasp or
    /// place, its approach turned toward the base.
    fn grasp_pose(&self, p: [f64; 2]) -> Isometry3<f64> {
        let c = &self.cfg;
        down_pose(
            p[0],
            p[1],
            c.grasp_height + c.approach_height,
            libm::atan2(p[1], p[0]),
        )
    }

    /// A descent's hold at its bottom (the gripper closing or opening) and the lift that
    /// retraces it.
    fn hold_and_lift(&self, down: &Segment, motion: Motion, duration: f64) -> [Segment; 2] {
        let hold = Segment {
            motion,
            duration,
            path: Path::Hold(down.end()),
        };
        [hold, retrace(down)]
    }

    /// The pick&place from its four chosen segments: the gripper holds, the lifts retracing
    /// the descents and the move home added.
    fn pick_timing(
        &self,
        to: Segment,
        down: Segment,
        transfer: Segment,
        down2: Segment,
    ) -> ActionTiming {
        let c = &self.cfg;
        let [close, lift] = self.hold_and_lift(&down, Motion::Close, c.gripper_close);
        let [open, lift2] = self.hold_and_lift(&down2, Motion::Open, c.gripper_open);
        let home = self.joint_move(Motion::ToHome, &down2.start(), &self.home);
        ActionTiming {
            segments: vec![to, down, close, lift, transfer, down2, open, lift2, home],
        }
    }

    /// Every IK solution at `pose` but the nearest to `from` (which the first try took),
    /// each joint wrapped nearest `from`, nearest first.
    fn branches(&self, pose: &Isometry3<f64>, from: &Joints) -> Vec<Joints> {
        let nearest = self.robot.ik_nearest(pose, from);
        let mut out: Vec<Joints> = self
            .robot
            .ik(pose)
            .iter()
            .filter_map(|q| self.robot.wrap_toward(q, from))
            .filter(|q| Some(*q) != nearest)
            .collect();
        out.sort_by(|a, b| max_abs_diff(a, from).total_cmp(&max_abs_diff(b, from)));
        out
    }

    /// Whether the arm at `q` clears the collision margin (true with the check off).
    fn free(&self, q: &Joints) -> bool {
        !self.cfg.check_collisions
            || self
                .robot
                .first_contact(q, self.cfg.collision_margin)
                .is_none()
    }

    /// Whether every configuration of the action keeps every link's collision shape
    /// `collision_margin` from the table and the base: the ends and IK samples of each
    /// segment, and between them, along the joint-space line the trajectory follows, at
    /// most `collision_step` apart (largest joint change). Always true with
    /// `check_collisions` off.
    pub fn check(&self, timing: &ActionTiming) -> Result<(), Infeasible> {
        self.check_segments(&timing.segments, 0)
    }

    /// [`Timing::check`] of `segments`, the first being segment `first` of its action.
    fn check_segments(&self, segments: &[Segment], first: usize) -> Result<(), Infeasible> {
        if !self.cfg.check_collisions {
            return Ok(());
        }
        let margin = self.cfg.collision_margin;
        for (k, seg) in segments.iter().enumerate() {
            let collision = |c: super::collision::Contact| Infeasible::Collision {
                link: c.link,
                obstacle: c.obstacle,
                clearance: c.clearance,
                margin,
                segment: first + k,
                motion: seg.motion,
            };
            let vertices: &[Joints] = match &seg.path {
                Path::Joint { from, to, .. } => &[*from, *to],
                Path::Cartesian { samples, .. } => samples,
                Path::Hold(q) => std::slice::from_ref(q),
            };
            if let Some(c) = self.robot.first_contact(&vertices[0], margin) {
                return Err(collision(c));
            }
            for pair in vertices.windows(2) {
                let (a, b) = (&pair[0], &pair[1]);
                let steps = (max_abs_diff(a, b) / self.cfg.collision_step)
                    .ceil()
                    .max(1.0) as usize;
                if let Some(c) = self.robot.first_contact_along(a, b, steps, margin) {
                    return Err(collision(c));
                }
            }
        }
        Ok(())
    }

    /// Timing of a forearm sweep of the tool from `s` to `e` on the table plane.
    /// home -> above s -> descend -> sweep -> lift -> home.
    ///
    /// The branch above `s` is the nearest one; when that trajectory collides
    /// ([`Timing::check`]), the other branches are tried, nearest first, and the first
    /// collision-free one is taken.
    pub fn push(&self, s: [f64; 2], e: [f64; 2]) -> Result<ActionTiming, Infeasible> {
        let c = &self.cfg;
        let (dx, dy) = (e[0] - s[0], e[1] - s[1]);
        let length = libm::hypot(dx, dy);
        if length.is_nan() || length <= 1e-9 {
            return Err(Infeasible::DegenerateSweep);
        }
        let d = [dx / length, dy / length];
        let pose = |x: f64, y: f64, z: f64| sweep_pose(x, y, z, d, c.sweep_roll, c.sweep_tilt);
        let above = pose(s[0], s[1], c.push_height + c.approach_height);
        let [to, down] = self.approach(
            &self.home,
            Motion::ToApproach,
            above,
            Waypoint::Approach,
            Waypoint::Contact,
        )?;
        let rest = |to: Segment, down: Segment| -> Result<ActionTiming, Infeasible> {
            let sweep = self.cartesian(
                down.end(),
                |t| pose(s[0] + dx * t, s[1] + dy * t, c.push_height),
                length,
                c.sweep_samples,
                Motion::Sweep,
                Waypoint::Sweep,
            )?;
            let h = c.approach_height;
            let end = pose(e[0], e[1], c.push_height);
            let lift = self.cartesian(
                sweep.end(),
                |t| {
                    let mut p = end;
                    p.translation.vector.z += h * t;
                    p
                },
                h,
                c.approach_samples,
                Motion::Lift,
                Waypoint::Approach,
            )?;
            let home = self.joint_move(Motion::ToHome, &lift.end(), &self.home);
            Ok(ActionTiming {
                segments: vec![to, down, sweep, lift, home],
            })
        };
        let first = rest(to, down)?;
        let Err(collision) = self.check(&first) else {
            return Ok(first);
        };
        for q in self.branches(&above, &self.home) {
            if !self.free(&q) {
                continue; // colliding already above the start: skip building the sweep
            }
            let to = self.joint_move(Motion::ToApproach, &self.home, &q);
            let Ok(timing) = self
                .descend(q, above, Waypoint::Contact)
                .and_then(|down| rest(to, down))
            else {
                continue;
            };
            if self.check(&timing).is_ok() {
                return Ok(timing);
            }
        }
        Err(collision)
    }
}

/// A lift that retraces the descent `down` backwards, in the same time.
fn retrace(down: &Segment) -> Segment {
    let path = match &down.path {
        Path::Cartesian { samples, times } => Path::Cartesian {
            samples: samples.iter().rev().copied().collect(),
            times: times.iter().rev().map(|t| down.duration - t).collect(),
        },
        other => other.clone(),
    };
    Segment {
        motion: Motion::Lift,
        duration: down.duration,
        path,
    }
}

fn max_abs_diff(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Picks the elbow-up solution: highest elbow, then highest wrist, then smallest joint angles.
fn elbow_up(robot: &Ur5, solutions: &[Joints]) -> Result<Option<Joints>, TimingError> {
    let height = |q: &Joints, link: &str| {
        robot
            .link_poses(q)
            .into_iter()
            .find(|(name, _)| name == link)
            .map(|(_, pose)| pose.translation.vector.z)
    };
    let mut best: Option<(Joints, [f64; 3])> = None;
    for q in solutions {
        let elbow = height(q, "forearm_link").ok_or(TimingError::NoElbowLink)?;
        let wrist = height(q, "wrist_2_link").unwrap_or(0.0);
        let key = [elbow, wrist, -q.iter().map(|a| a.abs()).sum::<f64>()];
        let better = match &best {
            None => true,
            Some((_, k)) => key
                .iter()
                .zip(k)
                .map(|(a, b)| (a - b, 1e-9))
                .find(|(diff, tol)| diff.abs() > *tol)
                .is_some_and(|(diff, _)| diff > 0.0),
        };
        if better {
            best = Some((*q, key));
        }
    }
    Ok(best.map(|(q, _)| q))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn model() -> Timing {
        Timing::new(Ur5::embedded(), Config::default().timing).unwrap()
    }

    #[test]
    fn joints_too_slow_for_a_bounded_move_are_refused() {
        let slow = |edit: fn(&mut TimingConfig)| {
            let mut cfg = Config::default().timing;
            edit(&mut cfg);
            Timing::new(Ur5::embedded(), cfg).unwrap_err()
        };
        assert!(matches!(
            slow(|c| c.velocity_scaling = 1e-6),
            TimingError::JointSpeed { joint: 0, .. }
        ));
        assert!(matches!(
            slow(|c| c.max_joint_velocity = 0.01),
            TimingError::JointSpeed { .. }
        ));
        assert!(matches!(
            slow(|c| c.max_joint_acceleration = 0.01),
            TimingError::JointAcceleration(_)
        ));
        // Just above the least allowed, the default's joints scaled down, it builds.
        let mut cfg = Config::default().timing;
        cfg.velocity_scaling = 1.001 * MIN_JOINT_SPEED / cfg.max_joint_velocity;
        cfg.max_joint_acceleration = 1.001 * MIN_JOINT_ACCELERATION / cfg.velocity_scaling;
        assert!(Timing::new(Ur5::embedded(), cfg).is_ok());
    }

    #[test]
    fn trapezoid_and_triangle_match_their_formulas() {
        // v = pi/2, a = 2.5: the cruise phase exists above v^2 / a = 0.987 rad.
        let (v, a) = (std::f64::consts::FRAC_PI_2, 2.5);
        let long = 2.0;
        let time = |dist| Trapezoid::new(dist, v, a).duration();
        assert!((time(long) - (long / v + v / a)).abs() < 1e-12);
        let short = 0.5;
        assert!((time(short) - 2.0 * (short / a).sqrt()).abs() < 1e-12);
        // The two branches meet where the cruise phase vanishes.
        let edge = v * v / a;
        assert!((time(edge) - 2.0 * v / a).abs() < 1e-12);
    }

    #[test]
    fn single_joint_move_is_the_trapezoid() {
        let m = model();
        let a = m.home();
        let mut b = a;
        b[0] += 1.5;
        let (v, acc) = (std::f64::consts::PI * 0.5, 5.0 * 0.5);
        assert!((m.move_time(&a, &b) - (1.5 / v + v / acc)).abs() < 1e-12);
        let mut c = a;
        c[2] -= 0.3;
        assert!((m.move_time(&a, &c) - 2.0 * (0.3 / acc).sqrt()).abs() < 1e-12);
        // Synchronised: the slowest joint sets the duration.
        let mut both = b;
        both[2] -= 0.3;
        assert_eq!(m.move_time(&a, &both), m.move_time(&a, &b));
    }

    #[test]
    fn home_is_the_configured_pose() {
        let m = model();
        let pose = m.robot().fk(&m.home());
        let p = pose.translation.vector;
        assert!((p - Vector3::new(-0.40, 0.10, 0.50)).norm() < 1e-9);
        let z = pose.rotation * Vector3::z();
        assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
    }

    #[test]
    fn durations_are_positive_and_grow_with_distance() {
        let m = model();
        let near = m.pick([-0.40, 0.05], [-0.40, 0.0]).unwrap();
        let far = m.pick([-0.40, 0.05], [-0.40, -0.28]).unwrap();
        assert!(
            near.total() > 2.0,
            "two gripper seconds at least: {}",
            near.total()
        );
        assert!(far.total() > near.total());
        let short = m.push([-0.30, 0.0], [-0.30, 0.05]).unwrap();
        let long = m.push([-0.30, 0.0], [-0.30, 0.25]).unwrap();
        assert!(short.total() > 0.0);
        assert!(long.total() > short.total());
        // The sweep runs at the tool speed.
        let sweep = long
            .segments
            .iter()
            .find(|s| s.motion == Motion::Sweep)
            .unwrap();
        assert!(sweep.duration >= 0.25 / 0.1 - 1e-9);
    }

    #[test]
    fn trajectories_are_continuous_and_follow_the_tool_path() {
        let m = model();
        let (s, e) = ([-0.45, 0.10], [-0.30, -0.05]);
        for timing in [m.pick(s, e).unwrap(), m.push(s, e).unwrap()] {
            let segs = &timing.segments;
            assert_eq!(segs[0].start(), m.home());
            assert_eq!(segs[segs.len() - 1].end(), m.home());
            for pair in segs.windows(2) {
                assert_eq!(pair[0].end(), pair[1].start(), "{:?}", pair[1].motion);
            }
            // config_at walks the segments in order, ends included.
            let close = |a: Joints, b: Joints| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9);
            let mut t = 0.0;
            for seg in segs {
                let q = timing.config_at(t + 0.25 * seg.duration).unwrap();
                assert!(
                    close(q, seg.config_at(0.25 * seg.duration)),
                    "{:?}",
                    seg.motion
                );
                t += seg.duration;
            }
            assert_eq!(timing.config_at(t + 1.0), Some(m.home()));
        }
        // Mid-sweep the tool is on the straight line from s to e at the sweep height.
        let push = m.push(s, e).unwrap();
        let sweep = push
            .segments
            .iter()
            .find(|g| g.motion == Motion::Sweep)
            .unwrap();
        for k in 0..=10 {
            let p = m
                .robot()
                .fk(&sweep.config_at(sweep.duration * k as f64 / 10.0));
            let p = p.translation.vector;
            let (ux, uy) = (e[0] - s[0], e[1] - s[1]);
            let across = ((p.x - s[0]) * uy - (p.y - s[1]) * ux) / ux.hypot(uy);
            assert!(across.abs() < 2e-3, "{across}");
            assert!((p.z - m.config().push_height).abs() < 2e-3, "{}", p.z);
        }
    }

    #[test]
    fn samples_cover_the_action_at_the_engines_steps() {
        let m = model();
        let push = m.push([-0.45, 0.10], [-0.30, -0.05]).unwrap();
        let dt = Config::default().physics3d.time_step;
        let (times, q) = push.sample(dt).unwrap();
        let steps = push.steps(dt);
        assert_eq!((times.len(), q.len()), (steps + 1, steps + 1));
        assert_eq!((times[0], times[steps]), (0.0, push.total()));
        assert!(times.windows(2).all(|w| w[1] > w[0]));
        assert!(times[steps - 1] < push.total() && push.total() <= steps as f64 * dt);
        assert_eq!((q[0], q[steps]), (m.home(), m.home()));
        for k in [1, steps / 2, steps - 1] {
            assert_eq!(times[k], push.step_time(k, dt));
            assert_eq!(Some(q[k]), push.config_at(times[k]));
        }
        assert_eq!(ActionTiming::default().sample(dt), None);
    }

    #[test]
    fn the_pick_bound_bounds_every_pick_on_the_table() {
        use rand::{RngExt, SeedableRng};
        let m = model();
        let bound = m.pick_time_bound();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut point = || [rng.random_range(-1.0..0.0), rng.random_range(-0.8..0.8)];
        let (mut feasible, mut longest) = (0, 0.0f64);
        for _ in 0..3000 {
            if let Ok(t) = m.pick(point(), point()) {
                feasible += 1;
                longest = longest.max(t.total());
            }
        }
        assert!(feasible > 500, "{feasible} feasible picks");
        assert!(longest < bound, "{longest} s >= the bound {bound} s");
        // Loose, as a bound from the limits alone is, but the same order as a real pick.
        assert!(bound < 5.0 * longest, "{bound} s against {longest} s");
    }

    #[test]
    fn collisions_are_found_and_replanned_or_named() {
        use rand::{RngExt, SeedableRng};
        let on = model();
        let mut cfg = Config::default().timing;
        cfg.check_collisions = false;
        let off = Timing::new(Ur5::embedded(), cfg).unwrap();
        assert!(on.robot().first_contact(&on.home(), 0.05).is_none());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut point = || [rng.random_range(-0.6..-0.2), rng.random_range(-0.35..0.35)];
        let (mut same, mut replanned, mut rejected) = (0, 0, 0);
        for _ in 0..1500 {
            let (s, e) = (point(), point());
            let Ok(plain) = off.push(s, e) else {
                assert!(on.push(s, e).is_err(), "the check only removes actions");
                continue;
            };
            match (on.check(&plain), on.push(s, e)) {
                // Collision-free: exactly the same trajectory.
                (Ok(()), checked) => {
                    assert_eq!(checked.unwrap(), plain);
                    same += 1;
                }
                (Err(_), Ok(other)) => {
                    assert_ne!(other, plain);
                    assert!(on.check(&other).is_ok());
                    replanned += 1;
                }
                (Err(first), Err(reason)) => {
                    // The first branch's collision is the one reported.
                    assert_eq!(first, reason);
                    let Infeasible::Collision {
                        ref link,
                        segment,
                        motion,
                        clearance,
                        margin,
                        ..
                    } = reason
                    else {
                        panic!("{reason}")
                    };
                    assert_eq!(plain.segments[segment].motion, motion);
                    assert!(clearance < margin);
                    let text = reason.to_string();
                    assert!(text.contains(&format!("`{link}`")), "{text}");
                    assert!(
                        text.contains(&format!("segment {segment} ({motion:?})")),
                        "{text}"
                    );
                    rejected += 1;
                }
            }
        }
        assert!(
            same > 500 && rejected + replanned > 0,
            "{same} {replanned} {rejected}"
        );
    }

    #[test]
    fn joint_moves_are_checked_between_their_ends() {
        // Two poses of the arm above the table, the shoulder lift at -0.3 and at -2.8 rad
        // (leaning over the base the other way). The straight joint line between them
        // swings the arm up and over; the one to -2.8 + 2 pi (the same pose) swings it down
        // through the table.
        let m = model();
        let robot = m.robot();
        let a = [0.0, -0.3, 0.0, 0.0, 0.0, 0.0];
        let over = [0.0, -2.8, 0.0, 0.0, 0.0, 0.0];
        let under = [0.0, -2.8 + std::f64::consts::TAU, 0.0, 0.0, 0.0, 0.0];
        for q in [a, over, under] {
            assert!(robot.first_contact(&q, 0.01).is_none(), "{q:?}");
        }
        let path = |b: &Joints| ActionTiming {
            segments: vec![
                m.joint_move(Motion::ToApproach, &m.home(), &a),
                m.joint_move(Motion::ToHome, &a, b),
            ],
        };
        assert!(m.check(&path(&over)).is_ok());
        match m.check(&path(&under)) {
            Err(Infeasible::Collision {
                segment: 1,
                motion: Motion::ToHome,
                obstacle: Obstacle::Table,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn unreachable_actions_say_where() {
        let m = model();
        assert_eq!(
            m.pick([-2.0, 0.0], [-0.4, 0.0]),
            Err(Infeasible::Unreachable(Waypoint::Approach))
        );
        assert_eq!(
            m.push([-0.3, 0.0], [-0.3, 0.0]),
            Err(Infeasible::DegenerateSweep)
        );
    }
}
