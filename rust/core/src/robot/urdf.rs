//! Reading a URDF (with `urdf-rs`) into the serial chain between two links.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::RobotError;

/// The serial chain from a root link to a tip link, in order from the root.
#[derive(Debug, Clone)]
pub struct Chain {
    /// The root link (the frame everything is expressed in).
    pub base: String,
    /// The joints from the root to the tip: fixed and revolute, root first.
    pub joints: Vec<ChainJoint>,
}

/// One joint of a [`Chain`].
#[derive(Debug, Clone)]
pub struct ChainJoint {
    /// The joint's name.
    pub name: String,
    /// The link it moves (its child).
    pub child: String,
    /// The joint frame in the parent link's frame (URDF `<origin xyz rpy>`).
    pub origin: Isometry3<f64>,
    /// `None` for a fixed joint.
    pub revolute: Option<Revolute>,
}

/// The motion of a revolute (or continuous) joint.
#[derive(Debug, Clone)]
pub struct Revolute {
    /// Rotation axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit, rad (negative infinity for a continuous joint).
    pub lower: f64,
    /// Upper position limit, rad (infinity for a continuous joint).
    pub upper: f64,
    /// Velocity limit, rad/s.
    pub velocity: f64,
}

/// Parses URDF text and extracts the chain from `base` to `tip`.
pub fn parse_chain(xml: &str, base: &str, tip: &str) -> Result<Chain, RobotError> {
    let robot = urdf_rs::read_from_string(xml).map_err(|e| RobotError::Malformed(e.to_string()))?;
    extract_chain(&robot, base, tip)
}

/// The chain from `base` to `tip` of a parsed URDF. Only fixed, revolute and continuous
/// joints may lie on it; the joint count is checked by the caller.
pub fn extract_chain(robot: &urdf_rs::Robot, base: &str, tip: &str) -> Result<Chain, RobotError> {
    let has_link = |name: &str| robot.links.iter().any(|l| l.name == name);
    for name in [base, tip] {
        if !has_link(name) {
            return Err(RobotError::MissingLink(name.to_owned()));
        }
    }
    // Walk up from the tip: in a tree every link but the root has exactly one parent joint.
    let mut joints = Vec::new();
    let mut link = tip;
    while link != base {
        let mut parents = robot.joints.iter().filter(|j| j.child.link == link);
        let joint = parents
            .next()
            .ok_or_else(|| RobotError::MissingJoint(link.to_owned()))?;
        if parents.next().is_some() {
            return Err(RobotError::Malformed(format!(
                "link `{link}` is the child of more than one joint"
            )));
        }
        if joints.len() == robot.joints.len() {
            return Err(RobotError::Malformed(format!(
                "the joints above `{tip}` form a cycle"
            )));
        }
        if !has_link(&joint.parent.link) {
            return Err(RobotError::MissingLink(joint.parent.link.clone()));
        }
        joints.push(convert(joint)?);
        link = &joint.parent.link;
    }
    joints.reverse();
    Ok(Chain {
        base: base.to_owned(),
        joints,
    })
}

fn convert(joint: &urdf_rs::Joint) -> Result<ChainJoint, RobotError> {
    let name = &joint.name;
    let (xyz, rpy) = (joint.origin.xyz.0, joint.origin.rpy.0);
    if !xyz.iter().chain(&rpy).all(|v| v.is_finite()) {
        return Err(RobotError::Malformed(format!(
            "joint `{name}` has a non-finite origin"
        )));
    }
    let origin = Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    );
    let limit = &joint.limit;
    let (lower, upper) = match joint.joint_type {
        urdf_rs::JointType::Fixed => {
            return Ok(ChainJoint {
                name: name.clone(),
                child: joint.child.link.clone(),
                origin,
                revolute: None,
            })
        }
        urdf_rs::JointType::Revolute => (limit.lower, limit.upper),
        urdf_rs::JointType::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        ref other => {
            return Err(RobotError::NotSixRevolute(format!(
                "joint `{name}` is {other:?}, only fixed and revolute joints are supported"
            )))
        }
    };
    let invalid = |reason: String| RobotError::InvalidLimit {
        joint: name.clone(),
        reason,
    };
    if lower.is_nan() || upper.is_nan() || lower >= upper {
        return Err(invalid(format!(
            "lower {lower} is not below upper {upper}, so the joint cannot move"
        )));
    }
    let velocity = limit.velocity;
    if !velocity.is_finite() || velocity <= 0.0 {
        return Err(invalid(format!(
            "velocity {velocity} is not a positive finite number"
        )));
    }
    let axis = Vector3::from(joint.axis.xyz.0);
    let axis = match Unit::try_new(axis, 1e-12) {
        Some(axis) if axis.iter().all(|v| v.is_finite()) => axis,
        _ => {
            return Err(RobotError::Malformed(format!(
                "joint `{name}` has axis {axis:?}, not a non-zero finite vector"
            )))
        }
    };
    Ok(ChainJoint {
        name: name.clone(),
        child: joint.child.link.clone(),
        origin,
        revolute: Some(Revolute {
            axis,
            lower,
            upper,
            velocity,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::UR5_URDF;

    #[test]
    fn embedded_chain_has_the_ros2_layout() {
        let chain = parse_chain(UR5_URDF, "base_link", "tool0").unwrap();
        let names: Vec<_> = chain.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "base_link-base_link_inertia",
                "shoulder_pan_joint",
                "shoulder_lift_joint",
                "elbow_joint",
                "wrist_1_joint",
                "wrist_2_joint",
                "wrist_3_joint",
                "wrist_3-flange",
                "flange-tool0",
            ]
        );
        let elbow = chain.joints[3].revolute.as_ref().unwrap();
        assert_eq!(
            (elbow.lower, elbow.upper),
            (-std::f64::consts::PI, std::f64::consts::PI)
        );
        assert_eq!(elbow.velocity, std::f64::consts::PI);
        assert_eq!(chain.joints[3].origin.translation.vector.x, -0.425);
    }

    #[test]
    fn bad_joints_are_rejected_by_name() {
        let prismatic = UR5_URDF.replacen(
            r#"name="elbow_joint" type="revolute""#,
            r#"name="elbow_joint" type="prismatic""#,
            1,
        );
        let e = parse_chain(&prismatic, "base_link", "tool0").unwrap_err();
        assert!(
            matches!(e, RobotError::NotSixRevolute(ref m) if m.contains("elbow_joint")),
            "{e}"
        );

        let zero_axis = UR5_URDF.replacen(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#, 1);
        let e = parse_chain(&zero_axis, "base_link", "tool0").unwrap_err();
        assert!(
            matches!(e, RobotError::Malformed(ref m) if m.contains("shoulder_pan_joint")),
            "{e}"
        );

        let no_speed = UR5_URDF.replacen(
            r#"effort="28.0" velocity="3.141592653589793""#,
            r#"effort="28.0" velocity="0""#,
            1,
        );
        let e = parse_chain(&no_speed, "base_link", "tool0").unwrap_err();
        assert!(
            matches!(e, RobotError::InvalidLimit { ref joint, .. } if joint == "wrist_1_joint"),
            "{e}"
        );
    }

    #[test]
    fn a_broken_chain_names_the_orphan_link() {
        // Re-parent flange-tool0 onto a link that does not exist.
        let orphan = UR5_URDF.replacen(
            r#"<parent link="flange"/>"#,
            r#"<parent link="nowhere"/>"#,
            1,
        );
        let e = parse_chain(&orphan, "base_link", "tool0").unwrap_err();
        assert!(
            matches!(e, RobotError::MissingLink(ref l) if l == "nowhere"),
            "{e}"
        );
    }
}
