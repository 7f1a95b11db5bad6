//! Forward kinematics of a URDF chain: the product of joint origins and of rotations about
//! the joint axes.

use nalgebra::{Isometry3, Quaternion, Unit, UnitQuaternion, Vector3};

use super::urdf::Chain;
use super::{Joints, RobotError};
use std::f64::consts::PI;

/// A [`Chain`] with exactly six revolute joints, precomputed for fast forward kinematics:
/// runs of fixed transforms are folded into one isometry per gap between joints, and each
/// joint frame is turned so that its axis is its z axis (a rotation about z is the cheapest
/// quaternion product).
#[derive(Debug, Clone)]
pub struct FkChain {
    /// `fixed[0]`: base to joint 1's (z-aligned) frame; `fixed[i]`: joint i's rotated frame
    /// to joint i+1's; `fixed[6]`: joint 6's rotated frame to the tip.
    fixed: [Isometry3<f64>; 7],
    /// Each link of the chain (root included): its name, how many revolute joints lie
    /// above it, and its pose in the last of them's rotated frame (in the base frame when
    /// none does).
    anchors: Vec<(String, usize, Isometry3<f64>)>,
    chain: Chain,
}

impl FkChain {
    /// Precomputes `chain`; fails unless it has exactly six revolute joints.
    pub fn new(chain: Chain) -> Result<FkChain, RobotError> {
        let count = chain.joints.iter().filter(|j| j.revolute.is_some()).count();
        if count != 6 {
            let tip = chain
                .joints
                .last()
                .map_or(chain.base.as_str(), |j| &j.child);
            return Err(RobotError::NotSixRevolute(format!(
                "found {count} revolute joints between `{}` and `{tip}`",
                chain.base
            )));
        }
        let mut fixed = [Isometry3::identity(); 7];
        let mut anchors = vec![(chain.base.clone(), 0, Isometry3::identity())];
        let mut link = Isometry3::identity();
        let mut k = 0;
        for joint in &chain.joints {
            fixed[k] *= joint.origin;
            link *= joint.origin;
            if let Some(rev) = &joint.revolute {
                // Rot(axis, q) = C Rz(q) C^-1 with C turning z onto the axis.
                let c = UnitQuaternion::rotation_between_axis(&Vector3::z_axis(), &rev.axis)
                    .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
                fixed[k] *= c;
                fixed[k + 1] = c.inverse() * fixed[k + 1];
                link = Isometry3::from_parts(Default::default(), c.inverse());
                k += 1;
            }
            anchors.push((joint.child.clone(), k, link));
        }
        Ok(FkChain {
            fixed,
            anchors,
            chain,
        })
    }

    /// The chain this was built from.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Pose of the tip link in the base frame at `q` (no allocation).
    pub fn tool(&self, q: &Joints) -> Isometry3<f64> {
        let mut t = self.fixed[0];
        for (qi, fi) in q.iter().zip(&self.fixed[1..]) {
            rotate_z(&mut t, *qi);
            t *= fi;
        }
        t
    }

    /// Joint k's rotated frame at `q`, for k = 1 .. 6 at index k - 1: the frame whose z is
    /// the joint's axis, turned by `q[k - 1]` (no allocation).
    pub fn joint_frames(&self, q: &Joints) -> [Isometry3<f64>; 6] {
        self.joint_frames_half(&q.map(|v| libm::sincos(0.5 * v)))
    }

    /// [`FkChain::joint_frames`] from each joint's (sin, cos) of half its angle: a caller
    /// stepping along a line in joint space can advance them by a product, not a sine.
    pub fn joint_frames_half(&self, half: &[(f64, f64); 6]) -> [Isometry3<f64>; 6] {
        let mut frames = [Isometry3::identity(); 6];
        let mut t = self.fixed[0];
        for i in 0..6 {
            rotate_z_half(&mut t, half[i]);
            frames[i] = t;
            t *= self.fixed[i + 1];
        }
        frames
    }

    /// Where link `name` hangs: the count k of revolute joints above it and its pose in
    /// joint k's rotated frame ([`FkChain::joint_frames`]), or in the base frame for k = 0;
    /// `None` for a link off the chain.
    pub fn anchor(&self, name: &str) -> Option<(usize, Isometry3<f64>)> {
        self.anchors
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|&(_, k, pose)| (k, pose))
    }

    /// Every joint's axis at `q` as a line in the base frame: (a point on it, direction).
    pub fn axis_lines(&self, q: &Joints) -> [(Vector3<f64>, Unit<Vector3<f64>>); 6] {
        let mut lines = [(Vector3::zeros(), Vector3::z_axis()); 6];
        let mut t = Isometry3::identity();
        for i in 0..6 {
            t *= self.fixed[i];
            lines[i] = (t.translation.vector, t.rotation * Vector3::z_axis());
            rotate_z(&mut t, q[i]);
        }
        lines
    }

    /// Pose in the base frame of every link of the chain at `q`, root (identity) first.
    pub fn link_poses(&self, q: &Joints) -> Vec<(String, Isometry3<f64>)> {
        let mut out = Vec::with_capacity(self.chain.joints.len() + 1);
        let mut t = Isometry3::identity();
        out.push((self.chain.base.clone(), t));
        let mut k = 0;
        for joint in &self.chain.joints {
            t *= joint.origin;
            if let Some(rev) = &joint.revolute {
                t *= UnitQuaternion::from_axis_angle(&rev.axis, q[k]);
                k += 1;
            }
            out.push((joint.child.clone(), t));
        }
        out
    }
}

/// Forward kinematics of a run of configurations that often share q1 or (q5, q6), as the IK
/// branches do (4 share each q1, pairs share q5 and q6): `tool = head(q1) * middle(q2, q3,
/// q4) * tail(q5, q6)`, with the last head and tail reused when their joints are equal.
/// Cuts a full IK check from 48 to 34 sin/cos and 96 to 76 products.
#[derive(Debug)]
pub(crate) struct FkMemo<'a> {
    chain: &'a FkChain,
    head: Option<(f64, Isometry3<f64>)>,
    tail: Option<([f64; 2], Isometry3<f64>)>,
}

impl<'a> FkMemo<'a> {
    pub(crate) fn new(chain: &'a FkChain) -> Self {
        FkMemo {
            chain,
            head: None,
            tail: None,
        }
    }

    /// Same as [`FkChain::tool`] (up to rounding).
    pub(crate) fn tool(&mut self, q: &Joints) -> Isometry3<f64> {
        let f = &self.chain.fixed;
        let mut t = match self.head {
            Some((q1, head)) if q1 == q[0] => head,
            _ => {
                let mut head = f[0];
                rotate_z(&mut head, q[0]);
                head *= f[1];
                self.head = Some((q[0], head));
                head
            }
        };
        for (qi, fi) in q[1..4].iter().zip(&f[2..5]) {
            rotate_z(&mut t, *qi);
            t *= fi;
        }
        let tail = match self.tail {
            Some((q56, tail)) if q56 == [q[4], q[5]] => tail,
            _ => {
                let mut tail = Isometry3::identity();
                rotate_z(&mut tail, q[4]);
                tail *= f[5];
                rotate_z(&mut tail, q[5]);
                tail *= f[6];
                self.tail = Some(([q[4], q[5]], tail));
                tail
            }
        };
        t * tail
    }
}

/// `t = t * Rz(angle)`: the quaternion product with (cos, 0, 0, sin) of the half angle.
fn rotate_z(t: &mut Isometry3<f64>, angle: f64) {
    rotate_z_half(t, libm::sincos(0.5 * angle));
}

/// [`rotate_z`] from the (sin, cos) of half the angle.
fn rotate_z_half(t: &mut Isometry3<f64>, (s, c): (f64, f64)) {
    let r = t.rotation.quaternion();
    let (w, x, y, z) = (r.w, r.i, r.j, r.k);
    t.rotation = UnitQuaternion::new_unchecked(Quaternion::new(
        w * c - z * s,
        x * c + y * s,
        y * c - x * s,
        z * c + w * s,
    ));
}
