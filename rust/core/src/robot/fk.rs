//! Forward kinematics of a URDF chain: the product of joint origins and of rotations about
//! the joint axes.

use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};

use super::urdf::Chain;
use super::{Joints, RobotError};

/// A [`Chain`] with exactly six revolute joints, precomputed for fast forward kinematics:
/// runs of fixed transforms are folded into one isometry per gap between joints.
#[derive(Debug, Clone)]
pub struct FkChain {
    /// `fixed[0]`: base to joint 1's frame; `fixed[i]`: joint i's (rotated) frame to joint
    /// i+1's; `fixed[6]`: joint 6's frame to the tip.
    fixed: [Isometry3<f64>; 7],
    axes: [Unit<Vector3<f64>>; 6],
    chain: Chain,
}

impl FkChain {
    /// Precomputes `chain`; fails unless it has exactly six revolute joints.
    pub fn new(chain: Chain) -> Result<FkChain, RobotError> {
        let count = chain.joints.iter().filter(|j| j.revolute.is_some()).count();
        if count != 6 {
            let tip = chain.joints.last().map_or(chain.base.as_str(), |j| &j.child);
            return Err(RobotError::NotSixRevolute(format!(
                "found {count} revolute joints between `{}` and `{tip}`",
                chain.base
            )));
        }
        let mut fixed = [Isometry3::identity(); 7];
        let mut axes = [Vector3::z_axis(); 6];
        let mut k = 0;
        for joint in &chain.joints {
            fixed[k] *= joint.origin;
            if let Some(rev) = &joint.revolute {
                axes[k] = rev.axis;
                k += 1;
            }
        }
        Ok(FkChain { fixed, axes, chain })
    }

    /// The chain this was built from.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Pose of the tip link in the base frame at `q` (no allocation).
    pub fn tool(&self, q: &Joints) -> Isometry3<f64> {
        let mut t = self.fixed[0];
        for i in 0..6 {
            t *= UnitQuaternion::from_axis_angle(&self.axes[i], q[i]);
            t *= self.fixed[i + 1];
        }
        t
    }

    /// Every joint's axis at `q` as a line in the base frame: (a point on it, direction).
    pub fn axis_lines(&self, q: &Joints) -> [(Vector3<f64>, Unit<Vector3<f64>>); 6] {
        let mut lines = [(Vector3::zeros(), Vector3::z_axis()); 6];
        let mut t = Isometry3::identity();
        for i in 0..6 {
            t *= self.fixed[i];
            lines[i] = (t.translation.vector, t.rotation * self.axes[i]);
            t *= UnitQuaternion::from_axis_angle(&self.axes[i], q[i]);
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
