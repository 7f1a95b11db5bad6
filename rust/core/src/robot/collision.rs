//! The arm's collision geometry: every `<collision>` primitive of the URDF's chain links,
//! posed by forward kinematics, and the two clearances the feasibility model checks.
//!
//! * **Table:** the lowest point of each shape moved by the shoulder lift or a later joint
//!   (the base and the shoulder sit at the mount's height whatever the joints do), in closed
//!   form, against the table plane z = 0.
//! * **Base:** each shape moved by the elbow or a later joint against the base cluster, the
//!   shapes that never leave the mount (moved by at most the shoulder pan: `base_link_inertia`
//!   and `shoulder_link` on the UR5). Distances are parry's (GJK on the primitives), behind a
//!   bounding spheres and enclosing capsules (closed form) that skip the far pairs, which are
//!   nearly all. The upper arm is
//!   left out: it turns in a plane 0.136 m off the base axis, so its clearance to the base is
//!   a constant of the mount (7 mm on the UR5), not of the motion.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape};
use std::sync::Arc;

use super::fk::FkChain;
use super::urdf::Chain;
use super::{Joints, RobotError};

/// A collision primitive in its own frame, URDF conventions: a cylinder or capsule runs
/// along its z axis, centred on the origin; a box is centred on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometry {
    /// A box.
    Box {
        /// Half its size along x, y, z (m).
        half: [f64; 3],
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half its length (m).
        half_length: f64,
    },
    /// A capsule along z: a cylinder with hemispherical caps.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half the length of its cylindrical part (m).
        half_length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
}

impl Geometry {
    /// The lowest height of the shape at `pose` (closed form: the support point along -z).
    pub fn lowest_z(&self, pose: &Isometry3<f64>) -> f64 {
        let q = pose.rotation.quaternion();
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        // The rotation matrix's last row: the world z component of each body axis.
        let row = [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ];
        let c = pose.translation.vector.z;
        match *self {
            Geometry::Box { half } => {
                c - row.iter().zip(&half).map(|(r, h)| r.abs() * h).sum::<f64>()
            }
            Geometry::Cylinder {
                radius,
                half_length,
            } => {
                let az = row[2].clamp(-1.0, 1.0);
                c - half_length * az.abs() - radius * (1.0 - az * az).sqrt()
            }
            Geometry::Capsule {
                radius,
                half_length,
            } => c - half_length * row[2].abs() - radius,
            Geometry::Sphere { radius } => c - radius,
        }
    }

    /// A capsule about the shape's z axis that holds it: (half length of its segment,
    /// radius).
    pub(crate) fn enclosing_capsule(&self) -> (f64, f64) {
        match *self {
            Geometry::Cylinder {
                radius,
                half_length,
            }
            | Geometry::Capsule {
                radius,
                half_length,
            } => (half_length, radius),
            Geometry::Box { .. } | Geometry::Sphere { .. } => (0.0, self.bounding_radius()),
        }
    }

    /// The radius of a sphere about the shape's origin that holds it.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Geometry::Box { half } => Vector3::from(half).norm(),
            Geometry::Cylinder {
                radius,
                half_length,
            } => radius.hypot(half_length),
            Geometry::Capsule {
                radius,
                half_length,
            } => radius + half_length,
            Geometry::Sphere { radius } => radius,
        }
    }

    /// The rotation from parry's frame of this shape to the URDF's (parry's and rapier's
    /// cylinders run along y).
    pub fn to_parry(&self) -> UnitQuaternion<f64> {
        match self {
            // Turns parry's y onto the URDF's z.
            Geometry::Cylinder { .. } => {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
            }
            _ => UnitQuaternion::identity(),
        }
    }

    /// Calls `f` with the parry shape (built on the stack: they are a few numbers).
    fn with_parry<R>(&self, f: impl FnOnce(&dyn Shape) -> R) -> R {
        match *self {
            Geometry::Box { half } => f(&Cuboid::new(Vector::new(half[0], half[1], half[2]))),
            Geometry::Cylinder {
                radius,
                half_length,
            } => f(&Cylinder::new(half_length, radius)),
            Geometry::Capsule {
                radius,
                half_length,
            } => f(&Capsule::new_z(half_length, radius)),
            Geometry::Sphere { radius } => f(&Ball::new(radius)),
        }
    }

    /// From a URDF `<geometry>`; a mesh is not supported (`link` names the error).
    fn from_urdf(g: &urdf_rs::Geometry, link: &str) -> Result<Geometry, RobotError> {
        let geometry = match *g {
            urdf_rs::Geometry::Box { ref size } => Geometry::Box {
                half: [0.5 * size[0], 0.5 * size[1], 0.5 * size[2]],
            },
            urdf_rs::Geometry::Cylinder { radius, length } => Geometry::Cylinder {
                radius,
                half_length: 0.5 * length,
            },
            urdf_rs::Geometry::Capsule { radius, length } => Geometry::Capsule {
                radius,
                half_length: 0.5 * length,
            },
            urdf_rs::Geometry::Sphere { radius } => Geometry::Sphere { radius },
            urdf_rs::Geometry::Mesh { ref filename, .. } => {
                return Err(RobotError::Collision {
                    link: link.to_owned(),
                    reason: format!(
                        "mesh `{filename}` is not supported: give primitive shapes (box, \
                         cylinder, capsule, sphere)"
                    ),
                })
            }
        };
        let sizes: &[f64] = match &geometry {
            Geometry::Box { half } => half,
            Geometry::Cylinder {
                radius,
                half_length,
            }
            | Geometry::Capsule {
                radius,
                half_length,
            } => &[*radius, *half_length],
            Geometry::Sphere { radius } => std::slice::from_ref(radius),
        };
        if sizes.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(RobotError::Collision {
                link: link.to_owned(),
                reason: format!("{geometry:?} has a negative or non-finite size"),
            });
        }
        Ok(geometry)
    }
}

/// Joints above a shape from which it can reach the table: the shoulder lift's.
const TABLE_FROM_JOINT: usize = 2;
/// Joints above a shape from which it is checked against the base: the elbow's.
const BASE_FROM_JOINT: usize = 3;
/// Joints above a shape of the base cluster, at most: the shoulder pan's.
const BASE_UP_TO_JOINT: usize = 1;

/// One collision primitive of the arm.
#[derive(Debug, Clone)]
pub struct LinkShape {
    /// The link it belongs to.
    pub link: Arc<str>,
    /// How many revolute joints lie above it (0: fixed to the base).
    pub joint: usize,
    /// Its frame in that joint's rotated frame ([`FkChain::joint_frames`]), or in the base
    /// frame when `joint` is 0.
    pub offset: Isometry3<f64>,
    /// Its shape.
    pub geometry: Geometry,
    to_parry: UnitQuaternion<f64>,
    /// Its enclosing capsule: (half length along z, radius).
    capsule: (f64, f64),
    /// Its bounding sphere's radius, about its origin.
    bound: f64,
}

/// What a link came too near.
#[derive(Debug, Clone, PartialEq)]
pub enum Obstacle {
    /// The table plane z = 0.
    Table,
    /// A shape of the base cluster, by link.
    Base(Arc<str>),
}

impl std::fmt::Display for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Obstacle::Table => write!(f, "the table"),
            Obstacle::Base(link) => write!(f, "the base (`{link}`)"),
        }
    }
}

/// A link closer to an obstacle than the margin.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// The link.
    pub link: Arc<str>,
    /// What it came near.
    pub obstacle: Obstacle,
    /// Its clearance (m): the height of its lowest point for the table (negative below it),
    /// the distance for the base (0 when touching or overlapping).
    pub clearance: f64,
}

/// One link's clearances at a configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkClearance {
    /// The link.
    pub link: Arc<str>,
    /// Height of its lowest point above the table (m); `None` for a link the table check
    /// leaves out (fixed to the mount's height).
    pub table: Option<f64>,
    /// Distance to the base cluster (m); `None` for a link the base check leaves out.
    pub base: Option<f64>,
}

/// The collision shapes of the arm's chain links, with the checks of the feasibility model.
#[derive(Debug, Clone)]
pub struct ArmShapes {
    shapes: Vec<LinkShape>,
}

impl ArmShapes {
    /// The `<collision>` elements of every link on `chain`, from the parsed URDF.
    pub fn from_urdf(
        robot: &urdf_rs::Robot,
        chain: &Chain,
        fk: &FkChain,
    ) -> Result<ArmShapes, RobotError> {
        let mut shapes = Vec::new();
        let names = std::iter::once(&chain.base).chain(chain.joints.iter().map(|j| &j.child));
        for name in names {
            let Some(link) = robot.links.iter().find(|l| &l.name == name) else {
                return Err(RobotError::MissingLink(name.clone()));
            };
            let (joint, anchor) = fk
                .anchor(name)
                .ok_or_else(|| RobotError::MissingLink(name.clone()))?;
            let link_name: Arc<str> = name.as_str().into();
            for c in &link.collision {
                let (xyz, rpy) = (c.origin.xyz.0, c.origin.rpy.0);
                if !xyz.iter().chain(&rpy).all(|v| v.is_finite()) {
                    return Err(RobotError::Collision {
                        link: name.clone(),
                        reason: "a collision origin is not finite".into(),
                    });
                }
                let origin = Isometry3::from_parts(
                    Translation3::new(xyz[0], xyz[1], xyz[2]),
                    UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                );
                let geometry = Geometry::from_urdf(&c.geometry, name)?;
                shapes.push(LinkShape::new(
                    link_name.clone(),
                    joint,
                    anchor * origin,
                    geometry,
                ));
            }
        }
        Ok(ArmShapes { shapes })
    }

    /// Adds a shape to a link of the chain at `pose` in that link's frame (a gripper at
    /// the flange, say), named `name`.
    pub fn attach(
        &mut self,
        fk: &FkChain,
        name: &str,
        parent: &str,
        pose: Isometry3<f64>,
        geometry: Geometry,
    ) -> Result<(), RobotError> {
        let (joint, anchor) = fk
            .anchor(parent)
            .ok_or_else(|| RobotError::MissingLink(parent.to_owned()))?;
        self.shapes
            .push(LinkShape::new(name.into(), joint, anchor * pose, geometry));
        Ok(())
    }

    /// The shapes, in chain order.
    pub fn shapes(&self) -> &[LinkShape] {
        &self.shapes
    }

    /// Every shape's pose in the base frame at `q`, in the order of [`ArmShapes::shapes`].
    pub fn poses(&self, fk: &FkChain, q: &Joints) -> Vec<Isometry3<f64>> {
        let frames = fk.joint_frames(q);
        self.shapes.iter().map(|s| s.pose(&frames)).collect()
    }

    /// The first shape (in chain order) closer than `margin` to the table or the base at
    /// `q` (touching the base counts, whatever the margin), or `None` when every one clears
    /// it. Allocation-free.
    pub fn first_contact(&self, fk: &FkChain, q: &Joints, margin: f64) -> Option<Contact> {
        self.first_contact_at(&fk.joint_frames(q), margin)
    }

    /// The first contact along the straight joint-space line from `a` to `b`, checked at
    /// `steps` evenly spaced configurations after `a` (`b` the last, exactly). Each joint's
    /// half-angle sine and cosine advance by a rotation per step instead of a sine: their
    /// rounding drifts by about 1e-16 a step.
    pub fn first_contact_along(
        &self,
        fk: &FkChain,
        a: &Joints,
        b: &Joints,
        steps: usize,
        margin: f64,
    ) -> Option<Contact> {
        let mut half = a.map(|v| libm::sincos(0.5 * v));
        let delta: [(f64, f64); 6] =
            std::array::from_fn(|j| libm::sincos(0.5 * (b[j] - a[j]) / steps as f64));
        for i in 1..=steps {
            let frames = if i == steps {
                fk.joint_frames(b)
            } else {
                for (h, d) in half.iter_mut().zip(&delta) {
                    *h = (h.0 * d.1 + h.1 * d.0, h.1 * d.1 - h.0 * d.0);
                }
                fk.joint_frames_half(&half)
            };
            if let Some(c) = self.first_contact_at(&frames, margin) {
                return Some(c);
            }
        }
        None
    }

    /// [`ArmShapes::first_contact`] at the joint frames of a configuration.
    fn first_contact_at(&self, frames: &[Isometry3<f64>; 6], margin: f64) -> Option<Contact> {
        let frames = *frames;
        // The base cluster's poses, computed once: at most a few shapes.
        let mut base = [(Isometry3::identity(), 0usize); MAX_BASE_SHAPES];
        let mut n_base = 0;
        for (i, s) in self.shapes.iter().enumerate() {
            if s.joint <= BASE_UP_TO_JOINT && n_base < MAX_BASE_SHAPES {
                base[n_base] = (s.pose(&frames), i);
                n_base += 1;
            }
        }
        for s in &self.shapes {
            if s.joint < TABLE_FROM_JOINT {
                continue;
            }
            let pose = s.pose(&frames);
            let low = s.geometry.lowest_z(&pose);
            if low < margin {
                return Some(Contact {
                    link: s.link.clone(),
                    obstacle: Obstacle::Table,
                    clearance: low,
                });
            }
            if s.joint < BASE_FROM_JOINT {
                continue;
            }
            for &(bpose, bi) in &base[..n_base] {
                let b = &self.shapes[bi];
                // The bounding spheres, then the enclosing capsules: if those are apart, so
                // are the shapes.
                let centres = (pose.translation.vector - bpose.translation.vector).norm();
                if centres - s.bound - b.bound >= margin
                    || s.capsule_gap(&pose, b, &bpose) >= margin
                {
                    continue;
                }
                let d = s.distance(&pose, b, &bpose);
                // parry's 0 is touching or overlapping: a contact even with no margin.
                if d < margin || d <= 0.0 {
                    return Some(Contact {
                        link: s.link.clone(),
                        obstacle: Obstacle::Base(b.link.clone()),
                        clearance: d,
                    });
                }
            }
        }
        None
    }

    /// Each link's smallest clearances at `q`, links in chain order (a link with several
    /// shapes gets the smallest of each).
    pub fn clearances(&self, fk: &FkChain, q: &Joints) -> Vec<LinkClearance> {
        let poses = self.poses(fk, q);
        let base: Vec<usize> = (0..self.shapes.len())
            .filter(|&i| self.shapes[i].joint <= BASE_UP_TO_JOINT)
            .collect();
        let mut out: Vec<LinkClearance> = Vec::new();
        for (s, pose) in self.shapes.iter().zip(&poses) {
            let table = (s.joint >= TABLE_FROM_JOINT).then(|| s.geometry.lowest_z(pose));
            let to_base = (s.joint >= BASE_FROM_JOINT).then(|| {
                base.iter()
                    .map(|&b| s.distance(pose, &self.shapes[b], &poses[b]))
                    .fold(f64::INFINITY, f64::min)
            });
            let min = |a: Option<f64>, b: Option<f64>| match (a, b) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            match out.iter_mut().find(|c| c.link == s.link) {
                Some(c) => {
                    c.table = min(c.table, table);
                    c.base = min(c.base, to_base);
                }
                None => out.push(LinkClearance {
                    link: s.link.clone(),
                    table,
                    base: to_base,
                }),
            }
        }
        out
    }
}

/// Shapes of the base cluster the allocation-free check holds (the UR5 has two).
const MAX_BASE_SHAPES: usize = 8;

impl LinkShape {
    fn new(link: Arc<str>, joint: usize, offset: Isometry3<f64>, geometry: Geometry) -> Self {
        LinkShape {
            link,
            joint,
            offset,
            geometry,
            to_parry: geometry.to_parry(),
            capsule: geometry.enclosing_capsule(),
            bound: geometry.bounding_radius(),
        }
    }

    fn pose(&self, frames: &[Isometry3<f64>; 6]) -> Isometry3<f64> {
        match self.joint {
            0 => self.offset,
            k => frames[k - 1] * self.offset,
        }
    }

    /// The distance between the enclosing capsules of this shape at `pose` and `other` at
    /// `other_pose`: at most the shapes' distance, and far cheaper than it.
    fn capsule_gap(
        &self,
        pose: &Isometry3<f64>,
        other: &LinkShape,
        other_pose: &Isometry3<f64>,
    ) -> f64 {
        let segment = |p: &Isometry3<f64>, h: f64| {
            let axis = p.rotation * Vector3::new(0.0, 0.0, h);
            (p.translation.vector - axis, p.translation.vector + axis)
        };
        let (a0, a1) = segment(pose, self.capsule.0);
        let (b0, b1) = segment(other_pose, other.capsule.0);
        segment_distance(a0, a1, b0, b1) - self.capsule.1 - other.capsule.1
    }

    /// The distance between this shape at `pose` and `other` at `other_pose` (0 when they
    /// touch or overlap).
    fn distance(
        &self,
        pose: &Isometry3<f64>,
        other: &LinkShape,
        other_pose: &Isometry3<f64>,
    ) -> f64 {
        let a = to_pose(&(pose * self.to_parry));
        let b = to_pose(&(other_pose * other.to_parry));
        // Every pair of these primitives is supported: all are convex support maps.
        self.geometry.with_parry(|sa| {
            other.geometry.with_parry(|sb| {
                parry3d_f64::query::distance(&a, sa, &b, sb)
                    .map(|d| d.distance)
                    .unwrap_or(0.0)
            })
        })
    }
}

/// The distance between segments [p0, p1] and [q0, q1] (either may be a point): the
/// closest points by clamping the parameters of the lines' closest points.
pub(crate) fn segment_distance(
    p0: Vector3<f64>,
    p1: Vector3<f64>,
    q0: Vector3<f64>,
    q1: Vector3<f64>,
) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    const TINY: f64 = 1e-18;
    let (s, t) = if a <= TINY && e <= TINY {
        (0.0, 0.0)
    } else if a <= TINY {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= TINY {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            // Parallel lines: any s; take 0 and clamp t from it.
            let mut s = if denom > TINY {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    ((p0 + d1 * s) - (q0 + d2 * t)).norm()
}

/// nalgebra to parry's glam pose.
fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let r = p.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x, t.y, t.z),
        Rotation::from_xyzw(r.i, r.j, r.k, r.w),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Ur5;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn at(p: [f64; 3], roll: f64, pitch: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(roll, pitch, 0.0),
        )
    }

    #[test]
    fn lowest_points_have_their_closed_forms() {
        let cyl = Geometry::Cylinder {
            radius: 0.04,
            half_length: 0.2,
        };
        // Upright: the bottom face; lying: the rim; tilted by a: h cos a + r sin a.
        assert!((cyl.lowest_z(&at([0.0, 0.0, 1.0], 0.0, 0.0)) - 0.8).abs() < 1e-12);
        assert!((cyl.lowest_z(&at([0.0, 0.0, 1.0], FRAC_PI_2, 0.0)) - 0.96).abs() < 1e-12);
        let a: f64 = 0.3;
        let want = 1.0 - 0.2 * a.cos() - 0.04 * a.sin();
        assert!((cyl.lowest_z(&at([0.0, 0.0, 1.0], 0.0, a)) - want).abs() < 1e-12);
        let cube = Geometry::Box {
            half: [0.1, 0.1, 0.1],
        };
        // A cube on its edge: its half diagonal below the centre.
        let edge = at([0.0, 0.0, 1.0], PI / 4.0, 0.0);
        assert!((cube.lowest_z(&edge) - (1.0 - 0.1 * 2f64.sqrt())).abs() < 1e-12);
        let cap = Geometry::Capsule {
            radius: 0.05,
            half_length: 0.1,
        };
        assert!((cap.lowest_z(&at([0.0, 0.0, 1.0], 0.0, 0.0)) - 0.85).abs() < 1e-12);
    }

    #[test]
    fn lowest_points_match_a_dense_sampling_of_the_surface() {
        // Points on the cylinder's rims, in any pose: none below the closed form, one at it.
        let cyl = Geometry::Cylinder {
            radius: 0.054,
            half_length: 0.2125,
        };
        for (roll, pitch) in [(0.1, 0.2), (1.0, -0.4), (2.5, 1.2), (-0.7, 3.0)] {
            let pose = at([0.1, -0.2, 0.3], roll, pitch);
            let low = cyl.lowest_z(&pose);
            let mut sampled = f64::INFINITY;
            for k in 0..20_000 {
                let phi = std::f64::consts::TAU * k as f64 / 20_000.0;
                for h in [-0.2125, 0.2125] {
                    let p = pose * nalgebra::Point3::new(0.054 * phi.cos(), 0.054 * phi.sin(), h);
                    sampled = sampled.min(p.z);
                }
            }
            assert!(
                sampled >= low - 1e-12 && sampled - low < 1e-7,
                "{sampled} {low}"
            );
        }
    }

    #[test]
    fn the_embedded_arm_has_its_urdf_cylinders() {
        let ur5 = Ur5::embedded();
        let shapes = ur5.collision().shapes();
        let links: Vec<&str> = shapes.iter().map(|s| &*s.link).collect();
        assert_eq!(
            links,
            [
                "base_link_inertia",
                "shoulder_link",
                "upper_arm_link",
                "forearm_link",
                "wrist_1_link",
                "wrist_2_link",
                "wrist_3_link"
            ]
        );
        assert_eq!(
            shapes[3].geometry,
            Geometry::Cylinder {
                radius: 0.04,
                half_length: 0.196125
            }
        );
        let joints: Vec<usize> = shapes.iter().map(|s| s.joint).collect();
        assert_eq!(joints, [0, 1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn posed_shapes_follow_the_link_poses() {
        let ur5 = Ur5::embedded();
        let q = [0.3, -1.2, 1.9, -0.4, 1.1, 2.0];
        let links = ur5.link_poses(&q);
        let poses = ur5.collision_poses(&q);
        // The forearm tube's centre is its origin in the forearm's link frame.
        let forearm = &links.iter().find(|(n, _)| n == "forearm_link").unwrap().1;
        let want = forearm * nalgebra::Point3::new(-0.196125, 0.0, 0.01615);
        let got = poses[3].1.translation.vector;
        assert!((got - want.coords).norm() < 1e-12, "{got} {want}");
        // Its axis is the link's x (rpy 0 pi/2 0 turns z onto -x... or x): along the tube.
        let axis = poses[3].1.rotation * Vector3::z();
        let x = forearm.rotation * Vector3::x();
        assert!((axis.dot(&x).abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_elbow_under_the_table_is_a_table_contact() {
        let ur5 = Ur5::embedded();
        // Shoulder lift turned down past the horizontal: the upper arm dips under z = 0.
        let q = [0.0, 0.6, -1.5, 0.0, 0.0, 0.0];
        let c = ur5.first_contact(&q, 0.0).expect("under the table");
        assert_eq!(c.obstacle, Obstacle::Table);
        assert_eq!(&*c.link, "upper_arm_link");
        assert!(c.clearance < 0.0);
        let table = |name: &str| {
            ur5.clearances(&q)
                .into_iter()
                .find(|c| &*c.link == name)
                .unwrap()
                .table
                .unwrap()
        };
        assert_eq!(table("upper_arm_link"), c.clearance);
        // The arm straight up clears everything by far.
        let up = [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0];
        assert!(ur5.first_contact(&up, 0.05).is_none());
    }

    #[test]
    fn the_folded_arm_hits_its_base() {
        let ur5 = Ur5::embedded();
        // Upper arm up, elbow folded fully back: the forearm runs down beside the upper
        // arm, its wrist at the shoulder.
        let q = [0.0, -FRAC_PI_2, 3.0, 0.0, 0.0, 0.0];
        let c = ur5.first_contact(&q, 0.0).expect("folded into the base");
        assert_eq!(&*c.link, "forearm_link");
        assert_eq!(c.obstacle, Obstacle::Base("shoulder_link".into()));
        assert!(matches!(c.obstacle, Obstacle::Base(_)), "{c:?}");
        // The distance reported by the clearances agrees with the contact's.
        let all = ur5.clearances(&q);
        let link = all.iter().find(|l| l.link == c.link).unwrap();
        assert_eq!(link.base, Some(c.clearance));
        // Base and shoulder are never checked: they sit at the mount's height.
        assert_eq!((all[0].table, all[0].base), (None, None));
        assert_eq!((all[1].table, all[1].base), (None, None));
        assert_eq!(
            all[2].base, None,
            "the upper arm is not checked against the base"
        );
    }

    #[test]
    fn base_distances_agree_with_a_sampled_surface() {
        // The forearm against the base cylinder (radius 0.075, z in [0, 0.09]): the distance
        // from points on the forearm's rims bounds parry's from above, and comes close.
        let ur5 = Ur5::embedded();
        let shapes = ur5.collision().shapes();
        for q in [
            [0.0, -0.3, 2.6, 0.0, 0.0, 0.0],
            [1.0, -0.2, 2.8, 0.5, 0.0, 0.0],
            [0.0, -FRAC_PI_2, 2.9, 0.0, 0.0, 0.0],
        ] {
            let poses = ur5.collision_poses(&q);
            let (forearm, base) = (&shapes[3], &shapes[0]);
            let exact = forearm.distance(&poses[3].1, base, &poses[0].1);
            let to_base = |p: nalgebra::Point3<f64>| {
                let dr = (p.x.hypot(p.y) - 0.075).max(0.0);
                let dz = (-p.z).max(p.z - 0.09).max(0.0);
                dr.hypot(dz)
            };
            let mut sampled = f64::INFINITY;
            for i in 0..=200 {
                let h = -0.196125 + 0.39225 * i as f64 / 200.0;
                for k in 0..200 {
                    let phi = std::f64::consts::TAU * k as f64 / 200.0;
                    for r in [0.04, 0.02, 0.0] {
                        let local = nalgebra::Point3::new(r * phi.cos(), r * phi.sin(), h);
                        sampled = sampled.min(to_base(poses[3].1 * local));
                    }
                }
            }
            assert!(exact <= sampled + 1e-9, "{exact} > sampled {sampled}");
            assert!(sampled - exact < 2e-3, "{exact} vs sampled {sampled}");
        }
    }

    #[test]
    fn segment_distances_match_a_dense_sampling() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut v = || {
            Vector3::new(
                rng.random::<f64>(),
                rng.random::<f64>(),
                rng.random::<f64>(),
            )
        };
        for k in 0..200 {
            let (p0, q0) = (v(), v());
            // Some degenerate (a point) and some parallel segments.
            let p1 = if k % 7 == 0 { p0 } else { v() };
            let q1 = if k % 5 == 0 {
                q0 + (p1 - p0) * 0.5
            } else {
                v()
            };
            let got = segment_distance(p0, p1, q0, q1);
            let n = 400;
            let mut sampled = f64::INFINITY;
            for i in 0..=n {
                let a = p0 + (p1 - p0) * (i as f64 / n as f64);
                for j in 0..=n {
                    let b = q0 + (q1 - q0) * (j as f64 / n as f64);
                    sampled = sampled.min((a - b).norm());
                }
            }
            assert!(
                got <= sampled + 1e-12 && sampled - got < 5e-3,
                "{k}: {got} vs {sampled}"
            );
        }
    }

    #[test]
    fn enclosing_capsules_never_overestimate_the_distance() {
        let ur5 = Ur5::embedded();
        let shapes = ur5.collision().shapes();
        let mut rng = {
            use rand::SeedableRng;
            rand_chacha::ChaCha8Rng::seed_from_u64(3)
        };
        for _ in 0..300 {
            use rand::RngExt;
            let q: Joints = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
            let poses = ur5.collision_poses(&q);
            for i in 3..shapes.len() {
                for j in 0..2 {
                    let gap = shapes[i].capsule_gap(&poses[i].1, &shapes[j], &poses[j].1);
                    let d = shapes[i].distance(&poses[i].1, &shapes[j], &poses[j].1);
                    assert!(gap <= d + 1e-9, "{gap} > {d}");
                }
            }
        }
    }

    #[test]
    fn stepping_along_a_line_finds_what_pointwise_checks_find() {
        let ur5 = Ur5::embedded();
        let fk = &ur5.fk;
        let shapes = ur5.collision();
        let a = [0.0, -0.3, 0.0, 0.0, 0.0, 0.0];
        let b = [0.4, -2.8 + std::f64::consts::TAU, 1.0, 0.5, -0.3, 2.0];
        let steps = 300;
        let along = shapes.first_contact_along(fk, &a, &b, steps, 0.01);
        let pointwise = (1..=steps).find_map(|i| {
            let f = i as f64 / steps as f64;
            let q: Joints = std::array::from_fn(|j| a[j] + (b[j] - a[j]) * f);
            shapes.first_contact(fk, &q, 0.01)
        });
        let (x, y) = (along.unwrap(), pointwise.unwrap());
        assert_eq!((x.link, x.obstacle), (y.link, y.obstacle));
        assert!((x.clearance - y.clearance).abs() < 1e-12);
        assert!(shapes.first_contact_along(fk, &a, &a, 5, 0.01).is_none());
    }

    #[test]
    fn the_upper_arm_keeps_its_mount_clearance_to_the_base() {
        // Why it is not checked: whatever the shoulder lift, the upper arm's tube stays
        // 0.13585 - 0.054 - 0.075 = 6.85 mm from the base cylinder, or farther.
        let ur5 = Ur5::embedded();
        let shapes = ur5.collision().shapes();
        let mut least = f64::INFINITY;
        for k in 0..=72 {
            let q2 = -PI + std::f64::consts::TAU * k as f64 / 72.0;
            let poses = ur5.collision_poses(&[0.0, q2, 0.0, 0.0, 0.0, 0.0]);
            least = least.min(shapes[2].distance(&poses[2].1, &shapes[0], &poses[0].1));
        }
        assert!((least - 0.00685).abs() < 1e-4, "{least}");
    }

    #[test]
    fn meshes_and_bad_sizes_are_rejected_by_link() {
        let mesh = crate::robot::UR5_URDF.replacen(
            r#"<cylinder radius="0.04" length="0.39225"/>
      </geometry>
    </collision>"#,
            r#"<mesh filename="forearm.stl"/>
      </geometry>
    </collision>"#,
            1,
        );
        assert_ne!(mesh, crate::robot::UR5_URDF);
        match Ur5::from_urdf_str(&mesh) {
            Err(RobotError::Collision { link, reason }) => {
                assert_eq!(link, "forearm_link");
                assert!(reason.contains("forearm.stl"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        let negative = crate::robot::UR5_URDF.replacen(
            r#"<collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.15"/>"#,
            r#"<collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="-0.06" length="0.15"/>"#,
            1,
        );
        assert_ne!(negative, crate::robot::UR5_URDF);
        match Ur5::from_urdf_str(&negative) {
            Err(RobotError::Collision { link, .. }) => assert_eq!(link, "shoulder_link"),
            other => panic!("{other:?}"),
        }
    }
}
