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
use std::sync::LazyLock;

/// Surface lines sampled on a cylinder (and points on a disc).
pub const GENERATORS: usize = 24;

/// Shapes below this many revolute joints are not part of the pusher: the base, the
/// shoulder and the upper arm stay at the mount (their band parts lie within 0.2 m of the
/// base axis, on the UR5), which the 2D world models as the base obstacle
/// (`robot.base_radius`). The pusher is what the elbow and the later joints carry: the
/// forearm, the wrist and any gripper (the shapes the base check also tests,
/// [`crate::robot::collision`]).
pub const PUSHING_FROM_JOINT: usize = 3;

/// Margin (m) by which a slice's bounding box must be farther than a distance for the
/// slice to be skipped: far above how much the rounding of the two distances can differ
/// (about 1e-16 m at the table's scale).
const BOUND_SLACK: f64 = 1e-9;

/// One primitive's part of the footprint.
#[derive(Debug, Clone, PartialEq)]
pub struct Slice {
    /// The primitive's index in [`crate::robot::collision::ArmShapes::shapes`].
    pub shape: usize,
    /// Its band-clipped projection: a convex polygon, counter-clockwise (m, world frame).
    pub hull: Vec<[f64; 2]>,
    /// The hull's bounding box `[x_min, x_max, y_min, y_max]` (m).
    bounds: [f64; 4],
}

impl Slice {
    fn new(shape: usize, hull: Vec<[f64; 2]>) -> Slice {
        let bounds = hull.iter().fold(
            [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, p| {
                [
                    b[0].min(p[0]),
                    b[1].max(p[0]),
                    b[2].min(p[1]),
                    b[3].max(p[1]),
                ]
            },
        );
        Slice {
            shape,
            hull,
            bounds,
        }
    }

    /// Whether `p` is within `d` (m) of the hull by more than any rounding of the distance:
    /// nearer than `d (1 - 1e-9)` to one of its edges by squared length (no `hypot` taken),
    /// or inside it. The edges about vertex `hint` are tried first: when the hull is a
    /// slightly moved copy of the one `p` is a vertex of, at rank `hint`, its nearest point
    /// is usually there.
    fn surely_within(&self, p: [f64; 2], d: f64, hint: usize) -> bool {
        let n = self.hull.len();
        let margin = d * (1.0 - 1e-9);
        // Below zero for `d = 0`, so that an underflowing squared length proves nothing.
        let bound = margin * margin - 1e-300;
        let near = |k: usize| square(edge_offset(&self.hull, k % n, p)) <= bound;
        near(hint + n - 1) || near(hint) || polygon_contains(&self.hull, p) || (0..n).any(near)
    }

    /// Signed distance from `p` to the bounding box: no more than the distance to the hull,
    /// which the box holds.
    fn box_distance(&self, p: [f64; 2]) -> f64 {
        let [x0, x1, y0, y1] = self.bounds;
        let qx = (x0 - p[0]).max(p[0] - x1);
        let qy = (y0 - p[1]).max(p[1] - y1);
        let (ox, oy) = (qx.max(0.0), qy.max(0.0));
        (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0)
    }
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
                (hull.len() >= 3).then(|| Slice::new(k, hull))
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
        self.min_distance(p, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// [`Footprint::signed_distance`] if it is at most `limit` (m), `None` if it is more
    /// than `limit` by over 1e-9 m (in between, either): a caller comparing the
    /// distance with `limit` decides as on the distance itself, without measuring the slices
    /// whose boxes are beyond `limit`.
    pub fn signed_distance_within(&self, p: [f64; 2], limit: f64) -> Option<f64> {
        let limit = limit + BOUND_SLACK;
        let d = self.min_distance(p, f64::NEG_INFINITY, limit);
        (d <= limit).then_some(d)
    }

    /// The smallest of the slices' signed distances from `p`, measuring as few slices as
    /// that takes: the nearest box's first, then those whose boxes could hold something
    /// nearer, stopping at one within `floor`. It is exact when at most `limit` and above
    /// `floor`, at most `floor` when the exact one is, and more than `limit` (infinite if
    /// no slice is measured) when the exact one is.
    fn min_distance(&self, p: [f64; 2], floor: f64, limit: f64) -> f64 {
        let nearest_box = (0..self.slices.len())
            .map(|k| (k, self.slices[k].box_distance(p)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((first, _)) = nearest_box else {
            return f64::INFINITY;
        };
        let order = std::iter::once(first).chain((0..self.slices.len()).filter(|&k| k != first));
        let mut best = f64::INFINITY;
        for s in order.map(|k| &self.slices[k]) {
            // The box is no farther than the slice (but for rounding): a box beyond what is
            // wanted hides no nearer slice.
            if s.box_distance(p) - BOUND_SLACK > best.min(limit) {
                continue;
            }
            // Inside a slice the distance is negative: within any floor from 0 up.
            if floor >= 0.0 && polygon_contains(&s.hull, p) {
                return floor;
            }
            best = best.min(polygon_signed_distance(&s.hull, p));
            if best <= floor {
                break;
            }
        }
        best
    }

    /// How deep a disk of radius `radius` at `p` overlaps the footprint (m): positive when
    /// they overlap, negative (minus the gap) when apart.
    pub fn disk_penetration(&self, p: [f64; 2], radius: f64) -> f64 {
        radius - self.signed_distance(p)
    }

    /// The larger of `floor` (m) and how far this footprint reaches outside `before` (m):
    /// the largest distance from a vertex of its slices to `before`, 0 when every vertex is
    /// inside it. Vertices within `floor` of `before` are not measured exactly.
    pub fn reach_beyond(&self, before: &Footprint, floor: f64) -> f64 {
        let mut reach = floor.max(0.0);
        for s in &self.slices {
            // The same shape a step before holds, or nearly holds, most of its vertices: a
            // vertex surely within `reach` of it cannot raise the reach.
            let own = before.slices.iter().find(|b| b.shape == s.shape);
            for (k, &p) in s.hull.iter().enumerate() {
                if !own.is_some_and(|o| o.surely_within(p, reach, k)) {
                    reach = reach.max(before.min_distance(p, reach, f64::INFINITY));
                }
            }
        }
        reach
    }

    /// The bounds `[u_min, u_max, v_min, v_max]` of the footprint in the frame at `origin`
    /// with `u` along the unit vector `dir` and `v` along `dir` rotated +90 degrees; `None`
    /// for an empty footprint.
    pub fn bounds(&self, origin: [f64; 2], dir: [f64; 2]) -> Option<[f64; 4]> {
        local_bounds(self.slices.iter().flat_map(|s| &s.hull), origin, dir)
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
                .map(|s| Slice::new(s.shape, s.hull.iter().map(|&p| f(p)).collect()))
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

/// What a candidate start of [`plan_arm_push`] first met: the base disk, or the object at
/// that index and position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Blocker {
    /// The base disk.
    Base,
    /// An object, by index, at its position then.
    Object(usize, [f64; 2]),
}

/// What a plan of [`plan_arm_push`] read of the table besides the pushed object and its
/// goal: the obstacle that ruled out each candidate start it passed over, and the clearance
/// copy of the start it took (if any). Everything else it computes is a function of the
/// object's position, the goal and the reference configuration alone.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ArmPlanReads {
    blockers: Vec<Blocker>,
    taken: Option<Footprint>,
}

impl ArmPlanReads {
    /// Whether [`plan_arm_push`] on `positions`, of the same object at the same position,
    /// toward the same goal from the same reference, gives the same result as the plan that
    /// read this: every start it passed over still blocked by the same obstacle, and the
    /// start it took still clear.
    pub fn hold_for(&self, positions: &[[f64; 2]], config: &Config) -> bool {
        let unmoved = |j: usize, o: [f64; 2]| {
            positions
                .get(j)
                .is_some_and(|p| p.map(f64::to_bits) == o.map(f64::to_bits))
        };
        self.blockers.iter().all(|b| match *b {
            Blocker::Base => true,
            Blocker::Object(j, o) => unmoved(j, o),
        }) && self
            .taken
            .as_ref()
            .is_none_or(|copy| first_blocker(copy, positions, config).is_none())
    }
}

/// The first obstacle, the base disk then the objects in order, that the clearance copy
/// `copy` of a candidate start does not clear by the object radius (the base radius for the
/// base); `None` if it clears them all.
fn first_blocker(copy: &Footprint, positions: &[[f64; 2]], config: &Config) -> Option<Blocker> {
    let (object_radius, base_radius) = (config.scene.object_radius, config.robot.base_radius);
    let clear = |o: [f64; 2], gap: f64| copy.signed_distance_within(o, gap).is_none_or(|d| d > gap);
    if !clear([0.0, 0.0], base_radius) {
        return Some(Blocker::Base);
    }
    let j = positions.iter().position(|&o| !clear(o, object_radius))?;
    Some(Blocker::Object(j, positions[j]))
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
    let mut reads = ArmPlanReads::default();
    plan_arm_push_reading(
        positions, index, goal, config, timing, reference, &mut reads,
    )
}

/// [`plan_arm_push`], and what it read of the table, in `reads` (emptied first).
pub fn plan_arm_push_reading(
    positions: &[[f64; 2]],
    index: usize,
    goal: [f64; 2],
    config: &Config,
    timing: &Timing,
    reference: &Joints,
    reads: &mut ArmPlanReads,
) -> Result<ArmPlan, PushInfeasible> {
    *reads = ArmPlanReads::default();
    let push = &config.push;
    let base_radius = config.robot.base_radius;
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
        if let Some(blocker) = first_blocker(&copy, positions, config) {
            // Mostly the pushed object, start after start: once is enough to recheck.
            if reads.blockers.last() != Some(&blocker) {
                reads.blockers.push(blocker);
            }
        } else {
            reads.taken = Some(copy);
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

/// The bounds `[u0, u1, v0, v1]` of `points` in the frame of [`to_local`]; `None` if there
/// are none.
pub fn local_bounds<'a>(
    points: impl IntoIterator<Item = &'a [f64; 2]>,
    origin: [f64; 2],
    dir: [f64; 2],
) -> Option<[f64; 4]> {
    let mut b: Option<[f64; 4]> = None;
    for p in points {
        let [u, v] = to_local(*p, origin, dir);
        let e = b.get_or_insert([u, u, v, v]);
        *e = [e[0].min(u), e[1].max(u), e[2].min(v), e[3].max(v)];
    }
    b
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
        let (sin, cos) = generator_angles()[k];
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
        let (sin, cos) = generator_angles()[k];
        out.push([c.x + rho * cos, c.y + rho * sin]);
    }
}

/// The sine and cosine of the angle of each of the [`GENERATORS`] points around a circle,
/// computed once (every footprint needs them).
fn generator_angles() -> &'static [(f64, f64); GENERATORS] {
    static ANGLES: LazyLock<[(f64, f64); GENERATORS]> = LazyLock::new(|| {
        std::array::from_fn(|k| libm::sincos(std::f64::consts::TAU * k as f64 / GENERATORS as f64))
    });
    &ANGLES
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
    // Points equal in this order are equal bit for bit, so an unstable sort gives the same
    // hull (and needs no scratch buffer).
    points.sort_unstable_by(|p, q| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1])));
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

/// Whether `p` is inside (or on) the convex counter-clockwise polygon `hull`: on no edge's
/// outer side.
pub fn polygon_contains(hull: &[[f64; 2]], p: [f64; 2]) -> bool {
    (0..hull.len()).all(|k| {
        let (e, w) = polygon_edge(hull, k, p);
        // The sign of `side` is the cross product's, known without the square root.
        let cross = w[0] * e[1] - w[1] * e[0];
        !(cross > 0.0 && side(e, w) > 0.0)
    })
}

/// Signed distance from `p` to the convex counter-clockwise polygon `hull`.
///
/// Inside, minus the distance to the nearest edge's line; outside, the distance to the
/// nearest edge, whose length (a `hypot`, the costly part) is taken only for the edges
/// whose squared length could make it the nearest.
pub fn polygon_signed_distance(hull: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = hull.len();
    if polygon_contains(hull, p) {
        let depth = (0..n)
            .map(|k| {
                let (e, w) = polygon_edge(hull, k, p);
                -side(e, w)
            })
            .fold(f64::INFINITY, f64::min);
        return -depth;
    }
    let offset = |k: usize| edge_offset(hull, k, p);
    let least = (0..n)
        .map(|k| square(offset(k)))
        .fold(f64::INFINITY, f64::min);
    // A squared length this much above the least (with room for underflow) belongs to an
    // edge whose `hypot` exceeds the least one's, whatever the rounding.
    let candidate = least * (1.0 + 1e-9) + 1e-300;
    (0..n)
        .map(offset)
        .filter(|&v| square(v) <= candidate)
        .map(|v| libm::hypot(v[0], v[1]))
        .fold(f64::INFINITY, f64::min)
}

/// `p` less the nearest point of edge `k` of `hull`.
fn edge_offset(hull: &[[f64; 2]], k: usize, p: [f64; 2]) -> [f64; 2] {
    let (e, w) = polygon_edge(hull, k, p);
    let len2 = e[0] * e[0] + e[1] * e[1];
    let t = ((w[0] * e[0] + w[1] * e[1]) / len2).clamp(0.0, 1.0);
    [w[0] - e[0] * t, w[1] - e[1] * t]
}

/// The squared length of `v`.
fn square(v: [f64; 2]) -> f64 {
    v[0] * v[0] + v[1] * v[1]
}

/// Edge `k` of `hull` (to the next vertex), and `p` from its start.
fn polygon_edge(hull: &[[f64; 2]], k: usize, p: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
    ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]])
}

/// How far `w` (a point from an edge's start) lies along the outward normal of the
/// counter-clockwise edge `e` (`e` rotated -90 degrees).
fn side(e: [f64; 2], w: [f64; 2]) -> f64 {
    (w[0] * e[1] - w[1] * e[0]) / (e[0] * e[0] + e[1] * e[1]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The signed distance measured edge by edge, every edge's `hypot` taken: what
    /// [`polygon_signed_distance`] must equal bit for bit.
    fn plain_distance(hull: &[[f64; 2]], p: [f64; 2]) -> f64 {
        let n = hull.len();
        let (mut inside, mut nearest, mut depth) = (true, f64::INFINITY, f64::INFINITY);
        for k in 0..n {
            let (a, b) = (hull[k], hull[(k + 1) % n]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let w = [p[0] - a[0], p[1] - a[1]];
            let len2 = e[0] * e[0] + e[1] * e[1];
            let t = ((w[0] * e[0] + w[1] * e[1]) / len2).clamp(0.0, 1.0);
            nearest = nearest.min(libm::hypot(w[0] - e[0] * t, w[1] - e[1] * t));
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

    /// The v1 arm's footprint at the tool pose of a sweep at `c` along `dir`.
    fn arm_footprint(c: [f64; 2], dir: [f64; 2]) -> Footprint {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/v1.toml");
        let config = Config::from_file(&path).unwrap();
        let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
        let q = timing.sweep_config(c, dir, &timing.home()).unwrap();
        let fp = Footprint::of(timing.robot(), &q, config.scene.object_height);
        assert!(fp.slices.len() >= 2, "{} slices", fp.slices.len());
        fp
    }

    /// Points around and inside `fp`, and on its vertices and edges.
    fn probes(fp: &Footprint, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
        let mut out: Vec<[f64; 2]> = fp.slices.iter().flat_map(|s| s.hull.clone()).collect();
        for s in &fp.slices {
            for k in 0..s.hull.len() {
                let (a, b) = (s.hull[k], s.hull[(k + 1) % s.hull.len()]);
                let t: f64 = rng.random();
                out.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
            }
        }
        let [x0, x1, y0, y1] = fp.bounds([0.0, 0.0], [1.0, 0.0]).unwrap();
        for _ in 0..2000 {
            let (u, v): (f64, f64) = (rng.random(), rng.random());
            out.push([
                x0 - 0.1 + u * (x1 - x0 + 0.2),
                y0 - 0.1 + v * (y1 - y0 + 0.2),
            ]);
        }
        out
    }

    #[test]
    fn distances_are_bit_identical_to_measuring_every_edge_and_slice() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for c in [[-0.55, -0.2], [-0.55, 0.05]] {
            let dir = [0.0, 1.0];
            let fp = arm_footprint(c, dir);
            for p in probes(&fp, &mut rng) {
                let plain = fp
                    .slices
                    .iter()
                    .map(|s| plain_distance(&s.hull, p))
                    .fold(f64::INFINITY, f64::min);
                for s in &fp.slices {
                    let d = polygon_signed_distance(&s.hull, p);
                    assert_eq!(d.to_bits(), plain_distance(&s.hull, p).to_bits(), "{p:?}");
                    // Inside, minus a depth; outside, a distance.
                    let sign = if polygon_contains(&s.hull, p) {
                        -1.0
                    } else {
                        1.0
                    };
                    assert!(sign * d >= 0.0, "{p:?}");
                }
                assert_eq!(fp.signed_distance(p), plain, "{p:?}");
                for limit in [-0.01, 0.0, 0.03, 0.06, plain, plain - 1e-12] {
                    match fp.signed_distance_within(p, limit) {
                        Some(d) => assert!(d == plain && plain <= limit + BOUND_SLACK),
                        None => assert!(plain > limit, "{p:?} {limit}"),
                    }
                }
            }
        }
    }

    #[test]
    fn reach_beyond_with_a_floor_is_the_larger_of_both() {
        let cases = [
            ([-0.55, -0.1], [0.0, 1.0]),
            ([-0.5, 0.1], [0.6, -0.8]),
            ([-0.45, -0.25], [-0.8, 0.6]),
        ];
        for (c, dir) in cases {
            let before = arm_footprint(c, dir);
            for step in [0.0005, 0.002, 0.02] {
                let next = arm_footprint([c[0] + step * dir[0], c[1] + step * dir[1]], dir);
                let plain = next
                    .slices
                    .iter()
                    .flat_map(|s| &s.hull)
                    .map(|&p| before.signed_distance(p).max(0.0))
                    .fold(0.0, f64::max);
                assert!(plain > 0.0);
                for floor in [0.0, 0.5 * plain, plain, 2.0 * plain] {
                    assert_eq!(next.reach_beyond(&before, floor), plain.max(floor));
                }
            }
        }
    }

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
