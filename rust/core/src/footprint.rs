//! The v1 pusher (`push.model = "arm"`): the arm's own collision shapes inside the
//! object-height band `0 <= z <= band`, projected onto the table, at one configuration.
//!
//! Each collision primitive ([`crate::robot::collision`]) is cut by the band and projected:
//! the result is convex (a convex body cut by a slab, then projected), one polygon per
//! primitive that reaches the band, counter-clockwise, in the world frame seen from above.
//! A cylinder's points are its [`GENERATORS`] surface lines clipped to the band, plus where
//! its two rims cross the band's planes; a box's, its twelve edges clipped; a sphere's or a
//! capsule cap's, the disc it cuts from the band, as a [`GENERATORS`]-gon. The polygon
//! inscribed in a cylinder's section misses at most `r (1 - cos(pi / GENERATORS))` of it
//! (0.3 mm for the 4 cm forearm).
//!
//! Everything here is a pure function of the configuration: the same `q` gives the same
//! polygons, bit for bit (libm for the transcendental calls).

use crate::config::Config;
use crate::push::{PushInfeasible, PushPlan, MAX_BACKOFF, MIN_SWEEP};
use crate::robot::collision::{Geometry, LinkShape};
use crate::robot::timing::Timing;
use crate::robot::{Joints, Ur5};
use nalgebra::{Isometry3, Point3, Vector3};

/// Surface lines sampled on a cylinder (and points on a disc).
pub const GENERATORS: usize = 24;

/// Shapes below this many revolute joints are not part of the pusher: the base, the
/// shoulder and the upper arm stay at the mount (their band parts lie within 0.2 m of the
/// base axis, on the UR5), which the 2D world models as the base obstacle
/// (`robot.base_radius`). The pusher is what the elbow and the later joints carry: the
/// forearm, the wrist and any gripper (the shapes the base check also tests,
/// [`crate::robot::collision`]).
pub const PUSHING_FROM_JOINT: usize = 3;

/// One primitive's part of the footprint.
#[derive(Debug, Clone, PartialEq)]
pub struct Slice {
    /// The primitive's index in [`crate::robot::collision::ArmShapes::shapes`].
    pub shape: usize,
    /// Its band-clipped projection: a convex polygon, counter-clockwise (m, world frame).
    pub hull: Vec<[f64; 2]>,
}

/// The arm's footprint on the table at one configuration: one convex slice per primitive
/// that reaches into the band (none when the arm is above it).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Footprint {
    /// The slices, in the order of the shapes.
    pub slices: Vec<Slice>,
}

impl Footprint {
    /// The footprint of `robot` at `q` in the band `[0, band]`.
    pub fn of(robot: &Ur5, q: &Joints, band: f64) -> Footprint {
        Footprint::at_poses(robot.collision().shapes(), &robot.shape_poses(q), band)
    }

    /// The footprint of the collision `shapes` at `poses` (as [`Ur5::shape_poses`] gives
    /// them) in the band `[0, band]`.
    pub fn at_poses(shapes: &[LinkShape], poses: &[Isometry3<f64>], band: f64) -> Footprint {
        let mut points = Vec::with_capacity(4 * GENERATORS);
        let slices = shapes
            .iter()
            .zip(poses)
            .enumerate()
            .filter(|(_, (shape, _))| shape.joint >= PUSHING_FROM_JOINT)
            .filter_map(|(k, (shape, pose))| {
                points.clear();
                clip_points(&shape.geometry, pose, band, &mut points);
                let hull = convex_hull(&mut points);
                (hull.len() >= 3).then_some(Slice { shape: k, hull })
            })
            .collect();
        Footprint { slices }
    }

    /// Whether no primitive reaches into the band.
    pub fn is_empty(&self) -> bool {
        self.slices.is_empty()
    }

    /// Signed distance from `p` to the footprint (m): positive outside every slice, negative
    /// inside one (minus the depth); infinite for an empty footprint.
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        self.slices
            .iter()
            .map(|s| polygon_signed_distance(&s.hull, p))
            .fold(f64::INFINITY, f64::min)
    }

    /// How deep a disk of radius `radius` at `p` overlaps the footprint (m): positive when
    /// they overlap, negative (minus the gap) when apart.
    pub fn disk_penetration(&self, p: [f64; 2], radius: f64) -> f64 {
        radius - self.signed_distance(p)
    }

    /// How far this footprint reaches outside `before` (m): the largest distance from a
    /// vertex of its slices to `before`, 0 when every vertex is inside it.
    pub fn reach_beyond(&self, before: &Footprint) -> f64 {
        self.slices
            .iter()
            .flat_map(|s| &s.hull)
            .map(|&p| before.signed_distance(p).max(0.0))
            .fold(0.0, f64::max)
    }

    /// The bounds `[u_min, u_max, v_min, v_max]` of the footprint in the frame at `origin`
    /// with `u` along the unit vector `dir` and `v` along `dir` rotated +90 degrees; `None`
    /// for an empty footprint.
    pub fn bounds(&self, origin: [f64; 2], dir: [f64; 2]) -> Option<[f64; 4]> {
        let mut b: Option<[f64; 4]> = None;
        for p in self.slices.iter().flat_map(|s| &s.hull) {
            let [u, v] = to_local(*p, origin, dir);
            let e = b.get_or_insert([u, u, v, v]);
            *e = [e[0].min(u), e[1].max(u), e[2].min(v), e[3].max(v)];
        }
        b
    }

    /// The footprint translated by `offset`.
    pub fn translated(&self, offset: [f64; 2]) -> Footprint {
        self.map(|p| [p[0] + offset[0], p[1] + offset[1]])
    }

    /// The footprint scaled by `factor` about `centre`.
    pub fn scaled(&self, centre: [f64; 2], factor: f64) -> Footprint {
        self.map(|p| {
            [
                centre[0] + (p[0] - centre[0]) * factor,
                centre[1] + (p[1] - centre[1]) * factor,
            ]
        })
    }

    fn map(&self, f: impl Fn([f64; 2]) -> [f64; 2]) -> Footprint {
        Footprint {
            slices: self
                .slices
                .iter()
                .map(|s| Slice {
                    shape: s.shape,
                    hull: s.hull.iter().map(|&p| f(p)).collect(),
                })
                .collect(),
        }
    }
}

/// A planned arm sweep: the tool's line, and the arm and its footprint at its start.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    /// The tool's straight line (its `start` and `end` are tool positions).
    pub sweep: PushPlan,
    /// The arm's configuration with the tool at the start.
    pub config: Joints,
    /// The footprint there.
    pub start: Footprint,
}

/// Plans the push of object `index` toward `goal` with the arm's footprint as the pusher
/// (`push.model = "arm"`) of the arm timed by `timing`, in the band
/// `[0, scene.object_height]`, by the rules of [`crate::push`] with the footprint in place
/// of the block:
/// * **Start**: the tool at `p_i - k backoff_step d` for the smallest `k` at which the arm
///   (on the IK branch nearest `reference`, [`Timing::sweep_config`]) has a footprint, and
///   that footprint scaled by `clearance_scale` about its centre (the middle of its bounds
///   along and across `d`) overlaps no object and not the base disk.
/// * **End**: where the footprint's centre, carried along `d`, is `stop_distance` short of
///   the goal along `d`, or earlier where the footprint (as at the start) would come
///   within `base_radius` of the origin, searched in `backoff_step` strides.
pub fn plan_arm_push(
    positions: &[[f64; 2]],
    index: usize,
    goal: [f64; 2],
    config: &Config,
    timing: &Timing,
    reference: &Joints,
) -> Result<ArmPlan, PushInfeasible> {
    let push = &config.push;
    let (object_radius, base_radius) = (config.scene.object_radius, config.robot.base_radius);
    let band = config.scene.object_height;
    let (p, dir) = crate::push::direction(positions, index, goal)?;
    let steps = (MAX_BACKOFF / push.backoff_step).floor() as usize;
    let mut empty = false;
    let mut found = None;
    for k in 0..=steps {
        let back = k as f64 * push.backoff_step;
        let c = [p[0] - back * dir[0], p[1] - back * dir[1]];
        let Some(q) = timing.sweep_config(c, dir, reference) else {
            continue;
        };
        let fp = Footprint::of(timing.robot(), &q, band);
        let Some([u0, u1, v0, v1]) = fp.bounds(c, dir) else {
            empty = true;
            continue;
        };
        let (uc, vc) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
        let centre = [
            c[0] + uc * dir[0] - vc * dir[1],
            c[1] + uc * dir[1] + vc * dir[0],
        ];
        let copy = fp.scaled(centre, push.clearance_scale);
        let free = copy.signed_distance([0.0, 0.0]) > base_radius
            && positions
                .iter()
                .all(|&o| copy.signed_distance(o) > object_radius);
        if free {
            found = Some((c, q, fp, uc));
            break;
        }
    }
    let Some((start, q, fp, uc)) = found else {
        return Err(if empty {
            PushInfeasible::NoContact { index }
        } else {
            PushInfeasible::NoFreeStart { index }
        });
    };
    let to_goal = (goal[0] - start[0]) * dir[0] + (goal[1] - start[1]) * dir[1];
    let mut length = to_goal - uc - push.stop_distance;
    let mut s = push.backoff_step;
    while s < length {
        let moved = fp.translated([s * dir[0], s * dir[1]]);
        if moved.signed_distance([0.0, 0.0]) <= base_radius {
            length = s - push.backoff_step;
            break;
        }
        s += push.backoff_step;
    }
    if length <= MIN_SWEEP {
        return Err(PushInfeasible::NoSweep { index, length });
    }
    Ok(ArmPlan {
        sweep: PushPlan {
            dir,
            start,
            end: [start[0] + length * dir[0], start[1] + length * dir[1]],
        },
        config: q,
        start: fp,
    })
}

/// `p` in the frame at `origin` with `u` along `dir` and `v` along `dir` rotated +90 deg.
pub fn to_local(p: [f64; 2], origin: [f64; 2], dir: [f64; 2]) -> [f64; 2] {
    let r = [p[0] - origin[0], p[1] - origin[1]];
    [
        r[0] * dir[0] + r[1] * dir[1],
        -r[0] * dir[1] + r[1] * dir[0],
    ]
}

/// Pushes the xy of the points of `geometry` at `pose` whose convex hull is the
/// band-clipped projection (module docs).
fn clip_points(geometry: &Geometry, pose: &Isometry3<f64>, band: f64, out: &mut Vec<[f64; 2]>) {
    let axis = pose.rotation * Vector3::z();
    let c = pose.translation.vector;
    match *geometry {
        Geometry::Cylinder {
            radius,
            half_length,
        } => cylinder_points(c, axis, radius, half_length, pose, band, out),
        Geometry::Capsule {
            radius,
            half_length,
        } => {
            cylinder_points(c, axis, radius, half_length, pose, band, out);
            for end in [c - axis * half_length, c + axis * half_length] {
                disc_points(end, radius, band, out);
            }
        }
        Geometry::Sphere { radius } => disc_points(c, radius, band, out),
        Geometry::Box { half } => {
            let corner = |k: usize| {
                let s = |bit: usize| if k >> bit & 1 == 1 { 1.0 } else { -1.0 };
                pose * Point3::new(s(0) * half[0], s(1) * half[1], s(2) * half[2])
            };
            for a in 0..8 {
                for bit in 0..3 {
                    let b = a | 1 << bit;
                    if b != a {
                        clip_segment(corner(a).coords, corner(b).coords, band, out);
                    }
                }
            }
        }
    }
}

/// A cylinder's clipped surface lines and the points where its rims cross z = 0 and
/// z = `band`.
fn cylinder_points(
    c: Vector3<f64>,
    axis: Vector3<f64>,
    radius: f64,
    half_length: f64,
    pose: &Isometry3<f64>,
    band: f64,
    out: &mut Vec<[f64; 2]>,
) {
    let e1 = pose.rotation * Vector3::x();
    let e2 = pose.rotation * Vector3::y();
    let (a, b) = (c - axis * half_length, c + axis * half_length);
    for k in 0..GENERATORS {
        let (sin, cos) = libm::sincos(std::f64::consts::TAU * k as f64 / GENERATORS as f64);
        let o = (e1 * cos + e2 * sin) * radius;
        clip_segment(a + o, b + o, band, out);
    }
    // A rim centre m + r (cos t e1 + sin t e2) is at height h where
    // r (e1z cos t + e2z sin t) = h - mz: A cos t + B sin t = C.
    let (ca, cb) = (radius * e1.z, radius * e2.z);
    let amp = libm::hypot(ca, cb);
    for m in [a, b] {
        for h in [0.0, band] {
            let rhs = h - m.z;
            if amp <= 1e-12 || rhs.abs() > amp {
                continue;
            }
            let phase = libm::atan2(cb, ca);
            let spread = libm::acos(rhs / amp);
            for t in [phase + spread, phase - spread] {
                let (sin, cos) = libm::sincos(t);
                let p = m + (e1 * cos + e2 * sin) * radius;
                out.push([p.x, p.y]);
            }
        }
    }
}

/// The disc a sphere at `c` of radius `radius` cuts from the band, as points on its rim.
fn disc_points(c: Vector3<f64>, radius: f64, band: f64, out: &mut Vec<[f64; 2]>) {
    let dz = if c.z < 0.0 {
        -c.z
    } else if c.z > band {
        c.z - band
    } else {
        0.0
    };
    if dz >= radius {
        return;
    }
    let rho = (radius * radius - dz * dz).sqrt();
    for k in 0..GENERATORS {
        let (sin, cos) = libm::sincos(std::f64::consts::TAU * k as f64 / GENERATORS as f64);
        out.push([c.x + rho * cos, c.y + rho * sin]);
    }
}

/// Pushes the xy of the ends of the part of segment `a`-`b` with `0 <= z <= band`.
fn clip_segment(a: Vector3<f64>, b: Vector3<f64>, band: f64, out: &mut Vec<[f64; 2]>) {
    let dz = b.z - a.z;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    if dz.abs() <= 1e-15 {
        if a.z < 0.0 || a.z > band {
            return;
        }
    } else {
        let (lo, hi) = ((0.0 - a.z) / dz, (band - a.z) / dz);
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        t0 = t0.max(lo);
        t1 = t1.min(hi);
        if t0 > t1 {
            return;
        }
    }
    for t in [t0, t1] {
        let p = a + (b - a) * t;
        out.push([p.x, p.y]);
    }
}

/// The convex hull of `points`, counter-clockwise, without collinear points (Andrew's
/// monotone chain; sorts `points`).
pub fn convex_hull(points: &mut [[f64; 2]]) -> Vec<[f64; 2]> {
    points.sort_by(|p, q| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let push = |p: [f64; 2], hull: &mut Vec<[f64; 2]>| {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        };
        if pass == 0 {
            points.iter().for_each(|&p| push(p, &mut hull));
        } else {
            points.iter().rev().for_each(|&p| push(p, &mut hull));
        }
        hull.pop();
    }
    hull
}

/// Signed distance from `p` to the convex counter-clockwise polygon `hull`.
pub fn polygon_signed_distance(hull: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = hull.len();
    let mut inside = true;
    let mut nearest = f64::INFINITY;
    let mut depth = f64::INFINITY;
    for k in 0..n {
        let (a, b) = (hull[k], hull[(k + 1) % n]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let w = [p[0] - a[0], p[1] - a[1]];
        let len2 = e[0] * e[0] + e[1] * e[1];
        let t = ((w[0] * e[0] + w[1] * e[1]) / len2).clamp(0.0, 1.0);
        nearest = nearest.min(libm::hypot(w[0] - e[0] * t, w[1] - e[1] * t));
        // Outward normal of a counter-clockwise edge: e rotated -90 degrees.
        let side = (w[0] * e[1] - w[1] * e[0]) / len2.sqrt();
        if side > 0.0 {
            inside = false;
        }
        depth = depth.min(-side);
    }
    if inside {
        -depth
    } else {
        nearest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_and_distance_of_a_square() {
        let mut pts = vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [0.5, 0.5],
            [0.5, 0.0],
        ];
        let hull = convex_hull(&mut pts);
        assert_eq!(hull, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
        assert!((polygon_signed_distance(&hull, [0.5, 0.5]) + 0.5).abs() < 1e-12);
        assert!((polygon_signed_distance(&hull, [2.0, 0.5]) - 1.0).abs() < 1e-12);
        assert!((polygon_signed_distance(&hull, [2.0, 2.0]) - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn an_upright_cylinder_cut_by_the_band_is_its_disc() {
        let g = Geometry::Cylinder {
            radius: 0.04,
            half_length: 0.1,
        };
        let pose = Isometry3::translation(0.3, -0.2, 0.05);
        let mut pts = Vec::new();
        clip_points(&g, &pose, 0.1, &mut pts);
        let hull = convex_hull(&mut pts);
        assert_eq!(hull.len(), GENERATORS);
        for p in &hull {
            assert!((libm::hypot(p[0] - 0.3, p[1] + 0.2) - 0.04).abs() < 1e-12);
        }
        // Above the band: nothing.
        let high = Isometry3::translation(0.3, -0.2, 0.25);
        pts.clear();
        clip_points(&g, &high, 0.1, &mut pts);
        assert!(pts.is_empty());
    }

    #[test]
    fn a_lying_cylinder_half_in_the_band_projects_to_its_lower_part() {
        // Axis along x at z = 0.12, radius 0.04: the band [0, 0.1] keeps |y| <= 0.04 sin
        // acos(0.02 / 0.04) = 0.0346.
        let g = Geometry::Cylinder {
            radius: 0.04,
            half_length: 0.2,
        };
        let pose = Isometry3::new(
            Vector3::new(0.0, 0.0, 0.12),
            Vector3::y() * std::f64::consts::FRAC_PI_2,
        );
        let mut pts = Vec::new();
        clip_points(&g, &pose, 0.1, &mut pts);
        let hull = convex_hull(&mut pts);
        let half = 0.04 * (1.0 - 0.25f64).sqrt();
        let ymax = hull.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
        let xmax = hull.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
        assert!((ymax - half).abs() < 1e-9, "{ymax} {half}");
        assert!((xmax - 0.2).abs() < 1e-9, "{xmax}");
    }
}
