//! Time-parameterised joint trajectories: where the arm is at every instant of an action.
//!
//! An action is a sequence of [`Segment`]s, each a [`Path`] the joints follow for the
//! segment's duration:
//! * a joint-space move runs along the straight line in joint space between its ends, all
//!   joints together, with the slowest joint's time-optimal trapezoidal profile
//!   ([`Trapezoid`]): `q(t) = a + (b - a) s(t)`;
//! * a Cartesian segment (descend, lift, sweep) passes through its IK samples at the times
//!   the timing model gives them, linearly interpolated in joint space between samples;
//! * a gripper motion holds the arm still.
//!
//! The 3D engine poses the links by forward kinematics of this trajectory, and the
//! feasibility check samples it.

use super::timing::Motion;
use super::Joints;

/// A rest-to-rest time-optimal velocity profile over a distance: accelerate at `a`, cruise
/// at `v`, decelerate at `a`, or a triangle when the distance is too short to reach `v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    dist: f64,
    v: f64,
    a: f64,
}

impl Trapezoid {
    /// The profile over `dist` (its sign is ignored) under velocity `v` and acceleration `a`.
    pub fn new(dist: f64, v: f64, a: f64) -> Trapezoid {
        Trapezoid {
            dist: dist.abs(),
            v,
            a,
        }
    }

    /// Its duration (s).
    pub fn duration(&self) -> f64 {
        if self.dist * self.a >= self.v * self.v {
            self.dist / self.v + self.v / self.a
        } else {
            2.0 * (self.dist / self.a).sqrt()
        }
    }

    /// The fraction of the distance covered `t` seconds after the start, clamped to [0, 1]
    /// (1 for a zero distance).
    pub fn fraction(&self, t: f64) -> f64 {
        if self.dist <= 0.0 {
            return 1.0;
        }
        let total = self.duration();
        let t = t.clamp(0.0, total);
        // The profile is symmetric: the end mirrors the start.
        let ramp = (self.v / self.a).min(0.5 * total);
        let covered = if t <= ramp {
            0.5 * self.a * t * t
        } else if t >= total - ramp {
            self.dist - 0.5 * self.a * (total - t) * (total - t)
        } else {
            0.5 * self.a * ramp * ramp + self.v * (t - ramp)
        };
        (covered / self.dist).clamp(0.0, 1.0)
    }
}

/// How the joints move during one segment.
#[derive(Debug, Clone, PartialEq)]
pub enum Path {
    /// A synchronised joint-space move from `from` to `to` with the slowest joint's profile.
    Joint {
        /// Start configuration.
        from: Joints,
        /// End configuration.
        to: Joints,
        /// The slowest joint's profile, which every joint follows scaled to its own travel.
        profile: Trapezoid,
    },
    /// A Cartesian segment: IK configurations at evenly spaced points of the tool path,
    /// the first at the segment's start, reached at `times` (s from the segment's start,
    /// increasing, the first 0, the last the segment's duration).
    Cartesian {
        /// The IK samples, in order.
        samples: Vec<Joints>,
        /// When each sample is reached.
        times: Vec<f64>,
    },
    /// The arm holds still (the gripper closing or opening).
    Hold(Joints),
}

/// A timed motion and the joint path it follows.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// What the arm does.
    pub motion: Motion,
    /// How long it takes (s).
    pub duration: f64,
    /// Where the joints are during it.
    pub path: Path,
}

impl Segment {
    /// The configuration `t` seconds into the segment (clamped to the segment).
    pub fn config_at(&self, t: f64) -> Joints {
        match &self.path {
            Path::Joint { from, to, profile } => lerp(from, to, profile.fraction(t)),
            Path::Cartesian { samples, times } => {
                let k = times.partition_point(|&tk| tk <= t);
                if k == 0 {
                    return samples[0];
                }
                if k >= samples.len() {
                    return samples[samples.len() - 1];
                }
                let span = times[k] - times[k - 1];
                let f = if span > 0.0 {
                    (t - times[k - 1]) / span
                } else {
                    1.0
                };
                lerp(&samples[k - 1], &samples[k], f)
            }
            Path::Hold(q) => *q,
        }
    }

    /// A Cartesian segment's first `t` seconds (clamped to the segment) as a segment of its
    /// own: its samples up to `t`, ending at [`Segment::config_at`]`(t)`; `None` for a joint
    /// move or a hold.
    pub fn cartesian_until(&self, t: f64) -> Option<Segment> {
        let Path::Cartesian { samples, times } = &self.path else {
            return None;
        };
        let t = t.clamp(0.0, self.duration);
        if t >= self.duration {
            return Some(self.clone());
        }
        let k = times.partition_point(|&tk| tk < t);
        let mut cut_samples = samples[..k].to_vec();
        let mut cut_times = times[..k].to_vec();
        cut_samples.push(self.config_at(t));
        cut_times.push(t);
        Some(Segment {
            motion: self.motion,
            duration: t,
            path: Path::Cartesian {
                samples: cut_samples,
                times: cut_times,
            },
        })
    }

    /// The configuration at the segment's start.
    pub fn start(&self) -> Joints {
        match &self.path {
            Path::Joint { from, .. } => *from,
            Path::Cartesian { samples, .. } => samples[0],
            Path::Hold(q) => *q,
        }
    }

    /// The configuration at the segment's end.
    pub fn end(&self) -> Joints {
        match &self.path {
            Path::Joint { to, .. } => *to,
            Path::Cartesian { samples, .. } => samples[samples.len() - 1],
            Path::Hold(q) => *q,
        }
    }
}

/// `a + (b - a) f`, joint by joint; exactly `b` at `f = 1`, so segments join exactly.
fn lerp(a: &Joints, b: &Joints, f: f64) -> Joints {
    if f >= 1.0 {
        return *b;
    }
    std::array::from_fn(|j| a[j] + (b[j] - a[j]) * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_fraction_runs_from_zero_to_one_with_the_right_speeds() {
        for (dist, v, a) in [(2.0, 1.5, 2.5), (0.3, 1.5, 2.5)] {
            let p = Trapezoid::new(dist, v, a);
            let total = p.duration();
            assert_eq!(p.fraction(0.0), 0.0);
            assert_eq!(p.fraction(total), 1.0);
            assert!((p.fraction(0.5 * total) - 0.5).abs() < 1e-12, "symmetric");
            // Monotone, and never faster than v.
            let n = 1000;
            let mut last = 0.0;
            for k in 1..=n {
                let f = p.fraction(total * k as f64 / n as f64);
                assert!(f >= last);
                assert!((f - last) * dist <= v * total / n as f64 + 1e-12);
                last = f;
            }
            // Starts with acceleration a.
            let t = 1e-3;
            assert!((p.fraction(t) * dist - 0.5 * a * t * t).abs() < 1e-12);
        }
        assert_eq!(Trapezoid::new(0.0, 1.0, 1.0).fraction(0.0), 1.0);
    }

    #[test]
    fn cartesian_paths_pass_through_their_samples() {
        let a = [0.0; 6];
        let b = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let c = [0.2; 6];
        let seg = Segment {
            motion: Motion::Sweep,
            duration: 3.0,
            path: Path::Cartesian {
                samples: vec![a, b, c],
                times: vec![0.0, 1.0, 3.0],
            },
        };
        assert_eq!(seg.config_at(-1.0), a);
        assert_eq!(seg.config_at(1.0), b);
        assert_eq!(seg.config_at(5.0), c);
        let mid = seg.config_at(2.0);
        assert!((mid[0] - 0.15).abs() < 1e-12 && (mid[5] - 0.4).abs() < 1e-12);
        assert_eq!((seg.start(), seg.end()), (a, c));
    }
}
