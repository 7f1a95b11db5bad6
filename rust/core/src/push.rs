//! The geometry of a forearm push: pure 2-D geometry, no physics.
//!
//! # Frames
//!
//! Everything is in the world (robot base) frame seen from above, in metres. A push of
//! object `i` toward its goal centre `g` moves the pusher along the unit direction
//! `d = normalize(g - p_i)`. The pusher is the forearm's footprint, a rectangle of
//! `pusher_length` across `d` by `pusher_width` along `d`, described by its centre `c` and
//! `d`; its local frame has `u` along `d` and `v` along `n = (-d_y, d_x)` (d rotated
//! +90 degrees). The face that does the pushing is the one at `u = +pusher_width / 2`.
//!
//! # Plan
//!
//! * **Start**: `c = p_i - k * backoff_step * d` for the smallest `k = 0, 1, 2, ...` at
//!   which the pusher scaled by `clearance_scale` about `c` overlaps no object disk and not
//!   the base disk (radius `base_radius` at the origin). Giving up past [`MAX_BACKOFF`].
//! * **End**: `c = start + s_end * d` with `s_end` the first point of the sweep where the
//!   centre is `stop_distance` from `g` (the sweep line passes through `g`, so
//!   `s_end = |g - start| - stop_distance`), or earlier the point where the unscaled
//!   pusher first touches the base disk.
//!
//! The start is collision-free by construction; the sweep between start and end is what
//! the physics ([`crate::physics`]) simulates.

use crate::config::PushConfig;

/// Longest back-off searched for a collision-free start (m): well beyond the pusher's
/// own width plus a few object diameters, so a start this far back means the corridor
/// behind the object is crowded with objects or the base.
pub const MAX_BACKOFF: f64 = 0.6;

/// Shortest sweep worth simulating (m): a start at or past the end is infeasible.
pub const MIN_SWEEP: f64 = 1e-6;

/// Why a push has no plan.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PushInfeasible {
    /// The pushed object's index is not one of the given positions.
    #[error("object {index} does not exist (there are {count})")]
    NoSuchObject {
        /// The index asked for.
        index: usize,
        /// How many objects there are.
        count: usize,
    },
    /// The object's centre coincides with its goal centre: there is no push direction.
    #[error("object {index} is at its goal centre: no push direction")]
    AtGoal {
        /// The pushed object.
        index: usize,
    },
    /// No collision-free start within [`MAX_BACKOFF`] behind the object.
    #[error("no collision-free pusher start within {MAX_BACKOFF} m behind object {index}")]
    NoFreeStart {
        /// The pushed object.
        index: usize,
    },
    /// The arm's footprint (`push.model = "arm"`) at the start is empty: no link reaches
    /// into the object-height band there.
    #[error(
        "no link of the arm reaches the object band at the start of the push of object {index}"
    )]
    NoContact {
        /// The pushed object.
        index: usize,
    },
    /// The free start is already at or past the end of the sweep (the stop point near
    /// the goal, or contact with the robot base).
    #[error("the sweep of object {index} has no length ({length} m)")]
    NoSweep {
        /// The pushed object.
        index: usize,
        /// The sweep length from start to end, `<= MIN_SWEEP` (negative: start past end).
        length: f64,
    },
}

/// A planned sweep: the pusher's centre moves in a straight line from `start` to `end`
/// with its long side across `dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushPlan {
    /// Unit push direction `d` (from the object toward its goal).
    pub dir: [f64; 2],
    /// Pusher centre at the start of the sweep.
    pub start: [f64; 2],
    /// Pusher centre at the end of the sweep (`start + length * dir`).
    pub end: [f64; 2],
}

impl PushPlan {
    /// Distance swept by the pusher centre (m).
    pub fn length(&self) -> f64 {
        norm(sub(self.end, self.start))
    }

    /// Pusher centre after sweeping `s` metres from the start (not clamped).
    pub fn centre_at(&self, s: f64) -> [f64; 2] {
        add(self.start, scale(self.dir, s))
    }
}

/// The pusher rectangle at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PusherRect {
    /// Centre (m).
    pub centre: [f64; 2],
    /// Unit push direction `d`; the rectangle's short side is along it.
    pub dir: [f64; 2],
    /// Half extent along `dir`: `pusher_width / 2` (m).
    pub half_width: f64,
    /// Half extent across `dir`: `pusher_length / 2` (m).
    pub half_length: f64,
}

impl PusherRect {
    /// The configured pusher at `centre`, pushing along the unit vector `dir`.
    pub fn new(centre: [f64; 2], dir: [f64; 2], push: &PushConfig) -> Self {
        PusherRect {
            centre,
            dir,
            half_width: push.pusher_width / 2.0,
            half_length: push.pusher_length / 2.0,
        }
    }

    /// The same rectangle scaled by `factor` about its centre.
    pub fn scaled(self, factor: f64) -> Self {
        PusherRect {
            half_width: self.half_width * factor,
            half_length: self.half_length * factor,
            ..self
        }
    }

    /// `p` in the rectangle's frame: `(u, v)` along `dir` and along `dir` rotated +90 deg.
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        let r = sub(p, self.centre);
        let [dx, dy] = self.dir;
        [r[0] * dx + r[1] * dy, -r[0] * dy + r[1] * dx]
    }

    /// Signed distance from `p` to the rectangle (m): positive outside, negative inside
    /// (minus the distance to the nearest side).
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        let [u, v] = self.to_local(p);
        let qu = u.abs() - self.half_width;
        let qv = v.abs() - self.half_length;
        let outside = norm([qu.max(0.0), qv.max(0.0)]);
        outside + qu.max(qv).min(0.0)
    }

    /// How deep a disk of radius `radius` at `p` overlaps the rectangle (m): positive when
    /// they overlap, zero when touching, negative (minus the gap) when apart.
    pub fn disk_penetration(&self, p: [f64; 2], radius: f64) -> f64 {
        radius - self.signed_distance(p)
    }

    /// Whether a disk of radius `radius` at `p` overlaps the rectangle (touching is not
    /// overlapping).
    pub fn overlaps_disk(&self, p: [f64; 2], radius: f64) -> bool {
        self.disk_penetration(p, radius) > 0.0
    }

    /// The four corners, counter-clockwise, starting at the front-left one (`+u`, `+v`).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let along = scale(self.dir, self.half_width);
        let across = scale([-self.dir[1], self.dir[0]], self.half_length);
        let c = self.centre;
        [
            add(add(c, along), across),
            add(sub(c, along), across),
            sub(sub(c, along), across),
            sub(add(c, along), across),
        ]
    }

    /// How far the rectangle can translate along `dir` before its distance to the point
    /// `p` drops to `clearance` (m). `None` if it never does (the point is behind, or
    /// passes beside it), `Some(0.0)` if it already has.
    pub fn travel_until_within(&self, p: [f64; 2], clearance: f64) -> Option<f64> {
        let [u, v] = self.to_local(p);
        let side_gap = (v.abs() - self.half_length).max(0.0);
        if side_gap >= clearance {
            return None;
        }
        // Within the band |v| < half_length + clearance the distance reaches `clearance`
        // when |u| = half_width + reach.
        let reach = (clearance * clearance - side_gap * side_gap).sqrt();
        let front = self.half_width + reach;
        if u > front {
            Some(u - front)
        } else if u >= -front {
            Some(0.0)
        } else {
            None
        }
    }
}

/// The corners of the configured pusher at `centre` pushing along the unit vector `dir`,
/// counter-clockwise from the front-left one (for rendering).
pub fn pusher_corners(centre: [f64; 2], dir: [f64; 2], push: &PushConfig) -> [[f64; 2]; 4] {
    PusherRect::new(centre, dir, push).corners()
}

/// Plans the push of object `index` (centres `positions`, all of radius `object_radius`)
/// toward `goal`, with the robot base a disk of radius `base_radius` at the origin. See
/// the module docs for the geometry.
pub fn plan_push(
    positions: &[[f64; 2]],
    index: usize,
    goal: [f64; 2],
    object_radius: f64,
    base_radius: f64,
    push: &PushConfig,
) -> Result<PushPlan, PushInfeasible> {
    let (p, dir) = direction(positions, index, goal)?;
    let steps = (MAX_BACKOFF / push.backoff_step).floor() as usize;
    let start = (0..=steps)
        .map(|k| sub(p, scale(dir, k as f64 * push.backoff_step)))
        .find(|&c| {
            let copy = PusherRect::new(c, dir, push).scaled(push.clearance_scale);
            !copy.overlaps_disk([0.0, 0.0], base_radius)
                && positions
                    .iter()
                    .all(|&q| !copy.overlaps_disk(q, object_radius))
        })
        .ok_or(PushInfeasible::NoFreeStart { index })?;

    // The sweep line passes through the goal centre, so the stop point is exact.
    let mut length = norm(sub(goal, start)) - push.stop_distance;
    let pusher = PusherRect::new(start, dir, push);
    if let Some(s) = pusher.travel_until_within([0.0, 0.0], base_radius) {
        length = length.min(s);
    }
    if length <= MIN_SWEEP {
        return Err(PushInfeasible::NoSweep { index, length });
    }
    Ok(PushPlan {
        dir,
        start,
        end: add(start, scale(dir, length)),
    })
}

/// Object `index`'s centre and the unit push direction from it toward `goal`.
pub fn direction(
    positions: &[[f64; 2]],
    index: usize,
    goal: [f64; 2],
) -> Result<([f64; 2], [f64; 2]), PushInfeasible> {
    let Some(&p) = positions.get(index) else {
        return Err(PushInfeasible::NoSuchObject {
            index,
            count: positions.len(),
        });
    };
    let to_goal = sub(goal, p);
    let distance = norm(to_goal);
    if distance <= 1e-12 {
        return Err(PushInfeasible::AtGoal { index });
    }
    Ok((p, scale(to_goal, 1.0 / distance)))
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn scale(a: [f64; 2], k: f64) -> [f64; 2] {
    [a[0] * k, a[1] * k]
}

fn norm(a: [f64; 2]) -> f64 {
    libm::hypot(a[0], a[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn signed_distance_inside_outside_corner() {
        let push = Config::default().push;
        let r = PusherRect::new([1.0, 2.0], [0.0, 1.0], &push);
        // dir = +y: half_width 0.04 along y, half_length 0.16 along x.
        assert!((r.signed_distance([1.0, 2.0]) + 0.04).abs() < 1e-12);
        assert!((r.signed_distance([1.0, 2.1]) - 0.06).abs() < 1e-12);
        assert!((r.signed_distance([1.2, 2.0]) - 0.04).abs() < 1e-12);
        assert!((r.signed_distance([1.19, 2.08]) - 0.05).abs() < 1e-12);
        let c = r.corners();
        assert!((c[0][0] - 0.84).abs() < 1e-12 && (c[0][1] - 2.04).abs() < 1e-12);
    }

    #[test]
    fn travel_until_within_matches_distance() {
        let push = Config::default().push;
        let dir = [0.6, 0.8];
        let r = PusherRect::new([0.0, 0.0], dir, &push);
        // Ahead of the face, then ahead of a corner (0.02 m beside the face's end).
        for p in [[0.5, 0.5], [0.564, 0.452]] {
            let s = r.travel_until_within(p, 0.03).unwrap();
            let moved = PusherRect::new(scale(dir, s), dir, &push);
            assert!((moved.signed_distance(p) - 0.03).abs() < 1e-12);
        }
        assert_eq!(r.travel_until_within([-0.5, -0.5], 0.03), None);
    }
}
