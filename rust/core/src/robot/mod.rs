//! The UR5 kinematic model (loaded from a URDF) and the action timing model.
//!
//! [`Ur5`] is built from a URDF: [`urdf`] extracts the serial chain `base_link -> tool0`,
//! [`fk`] composes it, and [`ik`] derives the closed-form UR inverse kinematics from that
//! same chain (never from hard-coded DH numbers) and checks, at load time, that the closed
//! form reproduces the URDF.

pub mod collision;
pub mod fk;
pub mod ik;
pub mod sweep_search;
pub mod timing;
pub mod trajectory;
pub mod urdf;

use nalgebra::{Isometry3, Translation3};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use collision::{ArmShapes, Contact, Geometry, LinkClearance};
use fk::{FkChain, FkMemo};
use ik::{IkSolutions, UrGeometry, UrParams};

/// A joint configuration, in the URDF's joint order (shoulder pan first), radians.
pub type Joints = [f64; 6];

/// The default UR5 URDF, embedded in the binary.
pub const UR5_URDF: &str = include_str!("../../assets/ur5.urdf");

/// Name of the chain's root link: poses are expressed in this frame.
pub const BASE_LINK: &str = "base_link";
/// Name of the chain's tip link: [`Ur5::fk`] returns its pose.
pub const TIP_LINK: &str = "tool0";
/// Name of the configured gripper box in the collision model.
pub const GRIPPER_LINK: &str = "gripper";

/// Why a URDF could not become a [`Ur5`], or why an input was rejected.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF file does not exist.
    #[error("URDF file not found: {0}")]
    FileNotFound(PathBuf),
    /// The URDF file exists but could not be read.
    #[error("cannot read URDF file {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// Not a valid URDF: bad XML, a missing required attribute, a NaN or a zero axis
    /// (the message is urdf-rs's, or says which element).
    #[error("malformed URDF: {0}")]
    Malformed(String),
    /// A link the chain needs (`base_link`, `tool0`, or a joint's parent or child) is not
    /// declared.
    #[error("URDF has no link named `{0}`")]
    MissingLink(String),
    /// No joint has this link as its child, so the chain `base_link -> tool0` is broken there.
    #[error("URDF has no joint whose child is `{0}`: `tool0` is not connected to `base_link`")]
    MissingJoint(String),
    /// The chain `base_link -> tool0` is not six revolute joints plus fixed joints (the
    /// message says what was found).
    #[error("not a 6-revolute serial chain from base_link to tool0: {0}")]
    NotSixRevolute(String),
    /// A joint's position or velocity limit is unusable (lower > upper, velocity not a
    /// positive finite number).
    #[error("joint `{joint}` has an invalid limit: {reason}")]
    InvalidLimit {
        /// The joint.
        joint: String,
        /// What is wrong with its limit.
        reason: String,
    },
    /// The chain's geometry breaks an assumption of the closed-form UR inverse kinematics
    /// (joints 2, 3, 4 parallel, joint 1 perpendicular to and intersecting joint 2, joints
    /// 4-5 and 5-6 perpendicular and intersecting), or the closed form does not reproduce
    /// the URDF's forward kinematics.
    #[error("joint `{joint}`: geometry unsupported by the closed-form UR IK: {reason}")]
    Geometry {
        /// The joint whose axis (or origin) breaks the assumption.
        joint: String,
        /// Which assumption, and by how much.
        reason: String,
    },
    /// A link's `<collision>` element is unusable: a mesh (only primitives are supported),
    /// a negative or non-finite size, or a non-finite origin.
    #[error("link `{link}` has an unusable collision shape: {reason}")]
    Collision {
        /// The link.
        link: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The configured gripper box is unusable (a negative or non-finite size, or only some
    /// sizes zero).
    #[error("gripper size {0:?} is not a box: give three positive sizes, or zeros for none")]
    Gripper([f64; 3]),
    /// A joint vector or pose given as input contains NaN or an infinity.
    #[error("{0} is not finite")]
    NonFinite(String),
}

/// The UR5 kinematic model: forward and closed-form inverse kinematics of the URDF chain
/// `base_link -> tool0`, with the URDF's joint and velocity limits.
///
/// Immutable after loading, so it can be shared across threads.
#[derive(Debug, Clone)]
pub struct Ur5 {
    fk: FkChain,
    collision: ArmShapes,
    geometry: UrGeometry,
    names: [String; 6],
    limits: [(f64, f64); 6],
    velocity: [f64; 6],
}

impl Ur5 {
    /// The default UR5 (the embedded `assets/ur5.urdf`).
    ///
    /// # Panics
    /// Only if the embedded file is broken, which a test rules out.
    pub fn embedded() -> Ur5 {
        Self::from_urdf_str(UR5_URDF).expect("the embedded UR5 URDF is valid")
    }

    /// Loads a UR-type arm from URDF text: the chain `base_link -> tool0` must be six
    /// revolute joints (plus any fixed joints) whose geometry the closed-form UR IK
    /// supports; that is verified here, against the URDF's own forward kinematics.
    pub fn from_urdf_str(xml: &str) -> Result<Ur5, RobotError> {
        let robot =
            urdf_rs::read_from_string(xml).map_err(|e| RobotError::Malformed(e.to_string()))?;
        let fk = FkChain::new(urdf::extract_chain(&robot, BASE_LINK, TIP_LINK)?)?;
        let revolute: Vec<_> = fk
            .chain()
            .joints
            .iter()
            .filter_map(|j| j.revolute.as_ref().map(|r| (&j.name, r)))
            .collect();
        let names: [String; 6] = std::array::from_fn(|i| revolute[i].0.clone());
        let limits = std::array::from_fn(|i| (revolute[i].1.lower, revolute[i].1.upper));
        let velocity = std::array::from_fn(|i| revolute[i].1.velocity);
        let geometry = UrGeometry::derive(&fk, &names)?;
        let collision = ArmShapes::from_urdf(&robot, fk.chain(), &fk)?;
        Ok(Ur5 {
            fk,
            collision,
            geometry,
            names,
            limits,
            velocity,
        })
    }

    /// The robot a `[robot]` config names: its `urdf` file, or the embedded UR5 when empty,
    /// with its `gripper` box when the sizes are not zero.
    pub fn from_config(robot: &crate::config::RobotConfig) -> Result<Ur5, RobotError> {
        let ur5 = if robot.urdf.is_empty() {
            Ur5::embedded()
        } else {
            Ur5::from_urdf_file(Path::new(&robot.urdf))?
        };
        if robot.gripper == [0.0; 3] {
            Ok(ur5)
        } else {
            ur5.with_gripper(robot.gripper)
        }
    }

    /// This arm with a gripper: a box of `size` (x, y, z in `tool0`'s frame, m) reaching
    /// `size[2]` out of the flange along tool z, centred on the tool axis. It is a link
    /// named `gripper` of the collision model, checked like the others.
    pub fn with_gripper(mut self, size: [f64; 3]) -> Result<Ur5, RobotError> {
        if !size.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(RobotError::Gripper(size));
        }
        let pose = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.5 * size[2]),
            Default::default(),
        );
        let half = size.map(|v| 0.5 * v);
        self.collision.attach(
            &self.fk,
            GRIPPER_LINK,
            TIP_LINK,
            pose,
            Geometry::Box { half },
        )?;
        Ok(self)
    }

    /// Loads a URDF file, as [`Ur5::from_urdf_str`]; a missing file is
    /// [`RobotError::FileNotFound`].
    pub fn from_urdf_file(path: &Path) -> Result<Ur5, RobotError> {
        let xml = std::fs::read_to_string(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => RobotError::FileNotFound(path.to_path_buf()),
            _ => RobotError::Io {
                path: path.to_path_buf(),
                message: e.to_string(),
            },
        })?;
        Self::from_urdf_str(&xml)
    }

    /// Pose of `tool0` in `base_link` at `q` (no allocation). `tool0`'s z axis points out of
    /// the flange. A non-finite `q` gives a non-finite pose.
    pub fn fk(&self, q: &Joints) -> Isometry3<f64> {
        self.fk.tool(q)
    }

    /// Pose in `base_link` of every link of the chain at `q`, in chain order, from
    /// `base_link` (identity) to `tool0`, fixed-joint links included.
    pub fn link_poses(&self, q: &Joints) -> Vec<(String, Isometry3<f64>)> {
        self.fk.link_poses(q)
    }

    /// The collision model: every `<collision>` primitive of the chain's links (and the
    /// gripper, if any).
    pub fn collision(&self) -> &ArmShapes {
        &self.collision
    }

    /// Every collision shape's link and pose in `base_link` at `q`, in the order of
    /// [`ArmShapes::shapes`].
    pub fn collision_poses(&self, q: &Joints) -> Vec<(Arc<str>, Isometry3<f64>)> {
        let poses = self.collision.poses(&self.fk, q);
        self.collision
            .shapes()
            .iter()
            .zip(poses)
            .map(|(s, p)| (s.link.clone(), p))
            .collect()
    }

    /// Every collision shape's pose in `base_link` at `q`, in the order of
    /// [`ArmShapes::shapes`] (no link names: the 3D engine's per-step form).
    pub fn shape_poses(&self, q: &Joints) -> Vec<Isometry3<f64>> {
        self.collision.poses(&self.fk, q)
    }

    /// The first link (in chain order) closer than `margin` to the table plane or the base
    /// at `q`, or `None` if every link clears both. Allocation-free.
    pub fn first_contact(&self, q: &Joints, margin: f64) -> Option<Contact> {
        self.collision.first_contact(&self.fk, q, margin)
    }

    /// [`Ur5::first_contact`] along the straight joint-space line from `a` to `b`, at
    /// `steps` evenly spaced configurations after `a` ([`ArmShapes::first_contact_along`]).
    pub fn first_contact_along(
        &self,
        a: &Joints,
        b: &Joints,
        steps: usize,
        margin: f64,
    ) -> Option<Contact> {
        self.collision
            .first_contact_along(&self.fk, a, b, steps, margin)
    }

    /// Each link's clearance to the table and to the base at `q`.
    pub fn clearances(&self, q: &Joints) -> Vec<LinkClearance> {
        self.collision.clearances(&self.fk, q)
    }

    /// Every inverse-kinematics solution for a `tool0` pose, at most 8 (2 shoulder x 2 wrist
    /// x 2 elbow branches), in a fixed branch order (shoulder, then wrist, then elbow).
    ///
    /// Each joint is the representative modulo 2 pi nearest 0 within the joint's limits;
    /// a solution with a joint that fits no representative is dropped, as is one whose
    /// forward kinematics misses `target` by 1e-9 m or 1e-9 rad. Coincident branches (at a
    /// singularity) appear once. At the wrist singularity (sin q5 = 0), where axes 2, 3, 4
    /// and 6 are parallel and a one-parameter family of configurations reaches the pose, q6
    /// is 0 if the arm reaches the pose with it, else the nearest value with which it does.
    /// An unreachable or non-finite pose gives an empty vector. See [`Ur5::ik_solutions`] for
    /// the allocation-free form.
    pub fn ik(&self, target: &Isometry3<f64>) -> Vec<Joints> {
        self.ik_solutions(target).as_slice().to_vec()
    }

    /// [`Ur5::ik`] without allocating: the solutions in a fixed-capacity array.
    pub fn ik_solutions(&self, target: &Isometry3<f64>) -> IkSolutions {
        let raw = self.geometry.solve(target, 0.0);
        let mut out = IkSolutions::default();
        // The FK check runs on the unwrapped values (FK is 2 pi-periodic; wrapping changes
        // the pose by rounding only), where branches share exact q1 and (q5, q6) values.
        let mut fk = FkMemo::new(&self.fk);
        for q in raw.as_slice() {
            let Some(wrapped) = self.wrap_toward(q, &[0.0; 6]) else {
                continue;
            };
            if ik::pose_close(&fk.tool(q), target, IK_TOLERANCE)
                && !out.as_slice().iter().any(|s| same(s, &wrapped))
            {
                out.push(wrapped);
            }
        }
        out
    }

    /// The inverse-kinematics solution closest to `q_ref`, or `None` if `target` is
    /// unreachable within the joint limits (or `target` or `q_ref` is not finite).
    ///
    /// Distance is the largest absolute joint difference, because a synchronised move's
    /// duration grows with its largest joint travel (all UR5 joints share velocity and
    /// acceleration limits); ties go to the smaller sum of squared differences, then to
    /// the earlier branch of [`Ur5::ik`]. Each joint takes its representative modulo 2 pi
    /// nearest `q_ref` within its limits (a +-2 pi joint has two or three to choose from),
    /// and at the wrist singularity q6 is kept at `q_ref[5]` (or the nearest value with which
    /// the arm reaches the pose). Allocation-free.
    pub fn ik_nearest(&self, target: &Isometry3<f64>, q_ref: &Joints) -> Option<Joints> {
        if !q_ref.iter().all(|v| v.is_finite()) {
            return None;
        }
        let raw = self.geometry.solve(target, q_ref[5]);
        // (max-abs distance, squared distance, branch index): a unique, total order.
        let mut cands = [((0.0, 0.0, 0), [0.0; 6]); ik::MAX_SOLUTIONS];
        let mut n = 0;
        for (branch, q) in raw.as_slice().iter().enumerate() {
            if let Some(q) = self.wrap_toward(q, q_ref) {
                let (max_abs, sum_sq) = distance(&q, q_ref);
                cands[n] = ((max_abs, sum_sq, branch), q);
                n += 1;
            }
        }
        // FK-check nearest first: usually the first candidate passes.
        while n > 0 {
            let best = (1..n).fold(0, |b, j| if cands[j].0 < cands[b].0 { j } else { b });
            if self.reaches(&cands[best].1, target) {
                return Some(cands[best].1);
            }
            n -= 1;
            cands[best] = cands[n];
        }
        None
    }

    /// Position limits `(lower, upper)` of the six joints, radians, from the URDF.
    pub fn joint_limits(&self) -> [(f64, f64); 6] {
        self.limits
    }

    /// Velocity limits of the six joints, rad/s, from the URDF.
    pub fn velocity_limits(&self) -> [f64; 6] {
        self.velocity
    }

    /// Names of the six revolute joints, in chain order (the order of [`Joints`]).
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// The closed-form parameters derived from the URDF (the DH numbers d1 .. d6 and the
    /// fixed transforms between the URDF frames and the DH frames).
    pub fn ur_params(&self) -> &UrParams {
        self.geometry.params()
    }

    /// Each joint of `q` moved by a multiple of 2 pi to the representative nearest
    /// `toward`'s within its limits, or `None` if a joint has none.
    fn wrap_toward(&self, q: &Joints, toward: &Joints) -> Option<Joints> {
        let mut out = [0.0; 6];
        for i in 0..6 {
            let (lo, hi) = self.limits[i];
            out[i] = wrap_near(q[i], toward[i], lo, hi)?;
        }
        Some(out)
    }

    /// Whether FK(q) matches `target` to 1e-9 m and 1e-9 rad.
    fn reaches(&self, q: &Joints, target: &Isometry3<f64>) -> bool {
        ik::pose_close(&self.fk(q), target, IK_TOLERANCE)
    }
}

/// FK residual (metres and radians) above which an IK solution is dropped.
const IK_TOLERANCE: f64 = 1e-9;

/// Slack at a joint limit: rounding may put an exact-limit solution a few ulps outside.
const LIMIT_SLACK: f64 = 1e-12;

/// Two solutions closer than this (max-abs, rad) are the same solution.
const SAME_SOLUTION: f64 = 1e-9;

/// The value of `q + 2 pi k` within `[lo, hi]` nearest `toward`, if any (NaN gives `None`).
fn wrap_near(q: f64, toward: f64, lo: f64, hi: f64) -> Option<f64> {
    use std::f64::consts::{PI, TAU};
    let fit = |c: f64| {
        if c >= lo - LIMIT_SLACK && c <= hi + LIMIT_SLACK {
            Some(c.clamp(lo, hi))
        } else {
            None
        }
    };
    if q >= lo && q <= hi && (q - toward).abs() <= PI {
        return Some(q); // the common case, no rounding needed: no other value is nearer
    }
    let turns = (toward - q) / TAU;
    if turns.is_nan() || turns.abs() >= 1e15 {
        return None; // NaN, or too far for whole turns to be representable
    }
    let c = q + TAU * round(turns);
    // |c - toward| is convex in k: if the nearest is out of range, the best is the one
    // just inside the violated limit.
    if c < lo {
        fit(q + TAU * ((lo - LIMIT_SLACK - q) / TAU).ceil())
    } else if c > hi {
        fit(q + TAU * ((hi + LIMIT_SLACK - q) / TAU).floor())
    } else {
        fit(c)
    }
}

/// `x.round()` for |x| < 2^52, without the libm call that `round` is on baseline x86-64:
/// wrapping is on the IK hot path.
fn round(x: f64) -> f64 {
    (x + 0.5f64.copysign(x)) as i64 as f64
}

/// (max-abs, sum of squares) joint distance: compared lexicographically.
fn distance(a: &Joints, b: &Joints) -> (f64, f64) {
    a.iter().zip(b).fold((0.0, 0.0), |(m, s), (x, y)| {
        let d = (x - y).abs();
        (if d > m { d } else { m }, s + d * d)
    })
}

/// Same configuration: every joint equal modulo 2 pi (q5 = pi and -pi are one pose).
fn same(a: &Joints, b: &Joints) -> bool {
    same_configuration(a, b, SAME_SOLUTION)
}

/// Whether `a` and `b` put the arm in the same place: every joint within `tolerance` (rad)
/// modulo 2 pi. Joints wrapped within their limits differ by less than 4 pi, so three
/// multiples suffice.
pub fn same_configuration(a: &Joints, b: &Joints, tolerance: f64) -> bool {
    use std::f64::consts::TAU;
    a.iter().zip(b).all(|(x, y)| {
        let d = (x - y).abs();
        d < tolerance || (d - TAU).abs() < tolerance || (d - 2.0 * TAU).abs() < tolerance
    })
}

/// Rejects a joint vector holding NaN or an infinity; `what` names it in the error.
pub fn validate_joints(what: &str, q: &Joints) -> Result<(), RobotError> {
    match q.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(RobotError::NonFinite(format!("{what}[{i}] = {}", q[i]))),
    }
}

/// Rejects a pose whose translation or rotation holds NaN or an infinity; `what` names it.
pub fn validate_pose(what: &str, pose: &Isometry3<f64>) -> Result<(), RobotError> {
    let finite = pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(RobotError::NonFinite(format!("pose {what}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    #[test]
    fn wrap_picks_the_nearest_representative_inside_the_limits() {
        assert_eq!(wrap_near(0.5, 0.0, -TAU, TAU), Some(0.5));
        // 0.5 + 2 pi would be nearer 6.0, but is outside +-2 pi.
        assert_eq!(wrap_near(0.5, 6.0, -TAU, TAU), Some(0.5));
        assert!((wrap_near(0.5, 6.0, -TAU, 2.0 * TAU).unwrap() - (0.5 + TAU)).abs() < 1e-12);
        assert!((wrap_near(1.0, -5.0, -TAU, TAU).unwrap() - (1.0 - TAU)).abs() < 1e-12);
        assert!((wrap_near(-3.0, 3.0, -PI, PI).unwrap() - (-3.0)).abs() < 1e-12);
        assert!((wrap_near(4.0, 0.0, -PI, PI).unwrap() - (4.0 - TAU)).abs() < 1e-12);
        assert_eq!(wrap_near(1.0, 0.0, 2.0, 3.0), None);
        assert_eq!(wrap_near(f64::NAN, 0.0, -PI, PI), None);
        assert_eq!(wrap_near(1.0, f64::NAN, -PI, PI), None);
        // A few ulps outside a limit snaps onto it.
        assert_eq!(wrap_near(PI + 1e-15, 3.0, -PI, PI), Some(PI));
    }

    #[test]
    fn validators_name_the_bad_input() {
        assert!(validate_joints("q", &[0.0; 6]).is_ok());
        let e = validate_joints("q_ref", &[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("q_ref[2]"), "{e}");
        let mut p = Isometry3::identity();
        assert!(validate_pose("target", &p).is_ok());
        p.translation.vector.x = f64::INFINITY;
        assert!(matches!(
            validate_pose("target", &p),
            Err(RobotError::NonFinite(_))
        ));
    }
}
