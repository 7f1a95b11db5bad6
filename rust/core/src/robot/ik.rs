//! Closed-form inverse kinematics of a UR-type arm, derived from the URDF chain.
//!
//! The arm is put in the standard DH form of the UR family (Hawkins 2013),
//! alpha = [pi/2, 0, 0, pi/2, -pi/2, 0], a = [0, a2, a3, 0, 0, 0], d = [d1, 0, 0, d4, d5, d6],
//! and the URDF's forward kinematics is `base * DH(theta) * tool` with
//! `theta_i = sign_i * q_i + offset_i`. Nothing of that is hard-coded: the DH frames are
//! built from the URDF's joint axes at zero angles, the geometry the closed form needs is
//! checked (joints 2, 3, 4 parallel; 1 perpendicular to and meeting 2; 4-5 and 5-6
//! perpendicular and meeting), and the identity is verified numerically at load time.
//!
//! The solution, in the DH base frame, for a tool pose with axes n, o, a and origin p:
//! - q1: the wrist point p5 = p - d6 a lies at distance d4 from the plane of joints 2-4,
//!   i.e. p5 . z1 = d4 with z1 = (sin t1, -cos t1, 0): two solutions (shoulder).
//! - q5: z1 is frame 4's y axis, so a . z1 = cos t5 and |sin t5| = |(n . z1, o . z1)|: two
//!   solutions (wrist).
//! - q6: n . z1 = sin t5 cos t6, o . z1 = -sin t5 sin t6 (free when sin t5 = 0: then
//!   chosen, nearest a preferred value, among those that keep the wrist within reach).
//! - q2, q3, q4: frame 4's z axis is -(sin t6 n + cos t6 o), which gives the wrist-1 point
//!   and t2 + t3 + t4; then a planar 2R problem: two solutions (elbow).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

use super::fk::FkChain;
use super::{Joints, RobotError};

/// At most this many closed-form solutions (2 shoulder x 2 wrist x 2 elbow).
pub const MAX_SOLUTIONS: usize = 8;

/// Tolerance of the load-time geometry checks and of the closed-form-vs-URDF check
/// (metres, radians, cosines).
const GEOMETRY_TOLERANCE: f64 = 1e-9;

/// Configurations at which the closed form is checked against the URDF at load time.
const VALIDATION_SAMPLES: usize = 48;

/// Below this |sin q5| the wrist is singular and q6 is chosen (see `singular_theta6`): the
/// pose error that any q6 then causes is of order |sin q5| times the link lengths, far below
/// 1e-9, while the atan2 for q6 would be mostly rounding noise.
const WRIST_SINGULAR: f64 = 1e-12;

/// Rounding can push a cosine (or a squared distance ratio) just past its domain at a
/// boundary of the workspace: this much is clamped, beyond it the pose is unreachable.
const DOMAIN_SLACK: f64 = 1e-10;

/// Up to [`MAX_SOLUTIONS`] joint vectors in a fixed-capacity array (no allocation).
#[derive(Debug, Clone, Copy, Default)]
pub struct IkSolutions {
    q: [Joints; MAX_SOLUTIONS],
    len: usize,
}

impl IkSolutions {
    /// The solutions, in branch order.
    pub fn as_slice(&self) -> &[Joints] {
        &self.q[..self.len]
    }

    /// Number of solutions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No solution.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub(crate) fn push(&mut self, q: Joints) {
        self.q[self.len] = q;
        self.len += 1;
    }
}

/// The closed-form parameters of a UR-type arm, derived from its URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct UrParams {
    /// DH d1: height of joint 2's axis above the base frame along joint 1's axis, m.
    pub d1: f64,
    /// DH a2: upper-arm length (signed; negative for the UR convention), m.
    pub a2: f64,
    /// DH a3: forearm length (signed), m.
    pub a3: f64,
    /// DH d4: offset along the parallel axes 2-4 from joint 2 to joint 5's axis, m.
    pub d4: f64,
    /// DH d5: offset along joint 5's axis from joint 4's axis to joint 6's, m.
    pub d5: f64,
    /// DH d6: offset along joint 6's axis from joint 5's axis to the tool frame's origin, m.
    pub d6: f64,
    /// The DH base frame in the URDF base frame.
    pub base: Isometry3<f64>,
    /// The URDF tip frame in the DH tool frame.
    pub tool: Isometry3<f64>,
    /// Per joint, +1 or -1: the DH angle is `sign * q + offset` (-1 where the URDF axis
    /// points against the DH z axis).
    pub sign: [f64; 6],
    /// Per joint, the DH angle at q = 0, rad.
    pub offset: [f64; 6],
}

/// [`UrParams`] plus what solving needs precomputed.
#[derive(Debug, Clone)]
pub(crate) struct UrGeometry {
    params: UrParams,
    base_inv: Isometry3<f64>,
    tool_inv: Isometry3<f64>,
}

/// A joint axis as a line: a point on it and a unit direction.
#[derive(Clone, Copy)]
struct Line {
    p: Vector3<f64>,
    u: Vector3<f64>,
}

impl Line {
    /// The point of `self` closest to `other` (the lines must not be parallel).
    fn closest_to(&self, other: &Line) -> Vector3<f64> {
        let w = other.p - self.p;
        let b = self.u.dot(&other.u);
        let t = (self.u.dot(&w) - b * other.u.dot(&w)) / (1.0 - b * b);
        self.p + self.u * t
    }

    /// Distance to a non-parallel line.
    fn distance(&self, other: &Line) -> f64 {
        let n = self.u.cross(&other.u);
        (other.p - self.p).dot(&n).abs() / n.norm()
    }

    /// Orthogonal projection of a point onto the line.
    fn project(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.p + self.u * (x - self.p).dot(&self.u)
    }
}

/// The signed angle turning `from` into `to` about `axis` (all perpendicular to `axis`).
fn angle_about(from: &Vector3<f64>, to: &Vector3<f64>, axis: &Vector3<f64>) -> f64 {
    libm::atan2(from.cross(to).dot(axis), from.dot(to))
}

/// A frame from its x and z axes (orthonormal) and origin.
fn frame(x: Vector3<f64>, z: Vector3<f64>, origin: Vector3<f64>) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, z.cross(&x), z]));
    Isometry3::from_parts(
        Translation3::from(origin),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Whether two poses agree to `tol` metres and `tol` radians. The angle test uses the
/// vector part of the relative quaternion, sin(angle / 2), which stays accurate at tiny
/// angles (unlike the trace of R_a^T R_b). NaN never passes.
pub(crate) fn pose_close(a: &Isometry3<f64>, b: &Isometry3<f64>, tol: f64) -> bool {
    let dp = (a.translation.vector - b.translation.vector).norm_squared();
    let half_sin = (a.rotation.inverse() * b.rotation).imag().norm_squared();
    let max_half_sin = libm::sin(0.5 * tol);
    dp < tol * tol && half_sin < max_half_sin * max_half_sin
}

fn geometry_error(joint: &str, reason: String) -> RobotError {
    RobotError::Geometry {
        joint: joint.to_owned(),
        reason,
    }
}

/// Fails unless joint `k`'s axis is parallel to joint `k - 1`'s.
fn check_parallel(lines: &[Line; 6], names: &[String; 6], k: usize) -> Result<(), RobotError> {
    let sin = lines[k].u.cross(&lines[k - 1].u).norm();
    if sin > GEOMETRY_TOLERANCE {
        return Err(geometry_error(
            &names[k],
            format!(
                "its axis must be parallel to `{}`'s (the closed form needs joints 2, 3 and 4 \
                 parallel), but they are {:.3e} rad apart",
                names[k - 1],
                libm::asin(sin)
            ),
        ));
    }
    Ok(())
}

/// Fails unless joint `k`'s axis is perpendicular to joint `k - 1`'s and meets it.
fn check_meets_at_right_angle(
    lines: &[Line; 6],
    names: &[String; 6],
    k: usize,
) -> Result<(), RobotError> {
    let (a, b) = (&lines[k - 1], &lines[k]);
    let cos = a.u.dot(&b.u);
    if cos.abs() > GEOMETRY_TOLERANCE {
        return Err(geometry_error(
            &names[k],
            format!(
                "its axis must be perpendicular to `{}`'s, but the angle between them is {:.9} rad",
                names[k - 1],
                libm::acos(cos)
            ),
        ));
    }
    let gap = a.distance(b);
    if gap > GEOMETRY_TOLERANCE {
        return Err(geometry_error(
            &names[k],
            format!(
                "its axis must intersect `{}`'s, but they pass {gap:.3e} m apart",
                names[k - 1]
            ),
        ));
    }
    Ok(())
}

/// A DH link transform Rz(theta) Tz(d) Tx(a) Rx(alpha).
fn dh(theta: f64, d: f64, a: f64, alpha: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, d),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    ) * Isometry3::from_parts(
        Translation3::new(a, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    )
}

impl UrGeometry {
    /// Derives the closed form from the chain's geometry at zero angles, checks the
    /// assumptions, and verifies `fk == base * DH * tool` at [`VALIDATION_SAMPLES`]
    /// deterministic configurations.
    pub(crate) fn derive(fk: &FkChain, names: &[String; 6]) -> Result<UrGeometry, RobotError> {
        let zero = [0.0; 6];
        let lines = fk.axis_lines(&zero).map(|(p, u)| Line { p, u: *u });
        check_parallel(&lines, names, 2)?;
        check_parallel(&lines, names, 3)?;
        check_meets_at_right_angle(&lines, names, 1)?;
        check_meets_at_right_angle(&lines, names, 4)?;
        check_meets_at_right_angle(&lines, names, 5)?;
        let [l1, l2, l3, l4, l5, l6] = lines;

        // DH frame i has z along joint i+1's axis; joint signs flip axes 3 and 4 if the URDF
        // points them against axis 2 (alpha2 = alpha3 = 0, not pi).
        let mut sign = [1.0; 6];
        let z0 = l1.u;
        let z1 = l2.u;
        let x1 = z0.cross(&z1).normalize(); // alpha1 = +pi/2
        let o1 = l2.closest_to(&l1);
        let o0 = l1.project(&Vector3::zeros()); // on axis 1, nearest the URDF base origin
        let d1 = (o1 - o0).dot(&z0);
        let base = frame(x1, z0, o0); // x0 = x1 at zero angles: offset1 = 0

        // The parallel joints: d2 = d3 = 0 by taking each origin level with the previous one.
        let mut planar = |line: &Line, k: usize, o_prev: &Vector3<f64>, x_prev: &Vector3<f64>| {
            sign[k] = line.u.dot(&z1).signum();
            let o = line.project(o_prev);
            let v = o - o_prev;
            let len = v.norm();
            if len <= GEOMETRY_TOLERANCE {
                return Err(geometry_error(
                    &names[k],
                    format!(
                        "its axis coincides with `{}`'s: no link length",
                        names[k - 1]
                    ),
                ));
            }
            // Of the two directions along the link, the one nearer x_prev (the UR choice
            // keeps offsets 0 and the lengths negative for the ROS zero pose).
            let x = if v.dot(x_prev) >= 0.0 {
                v / len
            } else {
                -v / len
            };
            Ok((o, x, v.dot(&x)))
        };
        let (o2, x2, a2) = planar(&l3, 2, &o1, &x1)?;
        let (o3, x3, a3) = planar(&l4, 3, &o2, &x2)?;
        let z4 = l5.u;
        let x4 = z1.cross(&z4).normalize(); // alpha4 = +pi/2
        let o4 = l5.closest_to(&l4);
        let d4 = (o4 - o3).dot(&z1);
        let z5 = l6.u;
        let x5 = z5.cross(&z4).normalize(); // alpha5 = -pi/2
        let o5 = l6.closest_to(&l5);
        let d5 = (o5 - o4).dot(&z4);
        let tip = fk.tool(&zero);
        let o6 = l6.project(&tip.translation.vector);
        let d6 = (o6 - o5).dot(&z5);
        let tool = frame(x5, z5, o6).inverse() * tip; // x6 = x5: offset6 = 0
        let offset = [
            0.0,
            angle_about(&x1, &x2, &z1),
            angle_about(&x2, &x3, &z1),
            angle_about(&x3, &x4, &z1),
            angle_about(&x4, &x5, &z4),
            0.0,
        ];
        let params = UrParams {
            d1,
            a2,
            a3,
            d4,
            d5,
            d6,
            base,
            tool,
            sign,
            offset,
        };
        let geometry = UrGeometry {
            base_inv: params.base.inverse(),
            tool_inv: params.tool.inverse(),
            params,
        };
        geometry.validate(fk, names)?;
        Ok(geometry)
    }

    /// The derived parameters.
    pub(crate) fn params(&self) -> &UrParams {
        &self.params
    }

    /// Forward kinematics through the closed form: `base * DH(theta(q)) * tool`.
    fn fk_closed_form(&self, q: &Joints) -> Isometry3<f64> {
        let p = &self.params;
        let d = [p.d1, 0.0, 0.0, p.d4, p.d5, p.d6];
        let a = [0.0, p.a2, p.a3, 0.0, 0.0, 0.0];
        let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let mut t = p.base;
        for i in 0..6 {
            t *= dh(p.sign[i] * q[i] + p.offset[i], d[i], a[i], alpha[i]);
        }
        t * p.tool
    }

    /// Checks the closed form against the URDF chain on a low-discrepancy set of
    /// configurations (a Weyl sequence: deterministic and spread over every joint).
    fn validate(&self, fk: &FkChain, names: &[String; 6]) -> Result<(), RobotError> {
        // Fractional parts of sqrt(2), sqrt(3), sqrt(5), sqrt(7), sqrt(11), sqrt(13).
        const STEP: [f64; 6] = [
            0.414_213_562_373,
            0.732_050_807_569,
            0.236_067_977_500,
            0.645_751_311_065,
            0.316_624_790_355,
            0.605_551_275_464,
        ];
        for k in 0..VALIDATION_SAMPLES {
            let q: Joints = std::array::from_fn(|i| {
                let u = (k as f64 * STEP[i]).fract();
                std::f64::consts::TAU * (u - 0.5)
            });
            let (urdf, closed) = (fk.tool(&q), self.fk_closed_form(&q));
            if !pose_close(&urdf, &closed, GEOMETRY_TOLERANCE) {
                let dp = (urdf.translation.vector - closed.translation.vector).norm();
                let da = urdf.rotation.angle_to(&closed.rotation);
                return Err(geometry_error(
                    &format!("{}..{}", names[0], names[5]),
                    format!(
                        "the closed form misses the URDF's forward kinematics by {dp:.3e} m, \
                         {da:.3e} rad at q = {q:?}"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// All closed-form branches for a tip pose, as joint values before wrapping into the
    /// limits and before the FK check (so some may be inaccurate near the workspace
    /// boundary). `q6_free` is used for q6 where the wrist is singular. Never NaN: a
    /// non-finite target or an out-of-domain branch gives no solution.
    pub(crate) fn solve(&self, target: &Isometry3<f64>, q6_free: f64) -> IkSolutions {
        let mut out = IkSolutions::default();
        let t = self.base_inv * target * self.tool_inv;
        let p = &self.params;
        let r = t.rotation.to_rotation_matrix();
        let m = r.matrix();
        let (n, o, a) = (
            m.column(0).into_owned(),
            m.column(1).into_owned(),
            m.column(2).into_owned(),
        );
        let pos = t.translation.vector;
        if !(pos.iter().chain(m.iter()).all(|v| v.is_finite()) && q6_free.is_finite()) {
            return out;
        }
        let p5 = pos - a * p.d6;
        let r2 = p5.x * p5.x + p5.y * p5.y;
        let d4_sq = p.d4 * p.d4;
        let disc = r2 - d4_sq;
        if disc < -DOMAIN_SLACK * (r2 + d4_sq) {
            return out; // the wrist point is inside the cylinder of radius |d4| about axis 1
        }
        let root = disc.max(0.0).sqrt();
        let phi = libm::atan2(p5.y, p5.x);
        // The second branch of each pair is the first mirrored, so it reuses its atan2 (the
        // hot spot): atan2(d4, -r) = pi - atan2(d4, r), atan2(-s, c) = -atan2(s, c), and
        // atan2(-y, -x) = atan2(y, x) + pi.
        let alpha = libm::atan2(p.d4, root);
        for t1 in [phi + alpha, phi + PI - alpha] {
            let (s1, c1) = libm::sincos(t1);
            let z1 = Vector3::new(s1, -c1, 0.0);
            let x1 = Vector3::new(c1, s1, 0.0);
            let (nz, oz, az) = (n.dot(&z1), o.dot(&z1), a.dot(&z1));
            let s5_abs = (nz * nz + oz * oz).sqrt();
            let t5_up = libm::atan2(s5_abs, az);
            // Joint 2's origin is (0, 0, d1); axis 2 is z1, so the arm plane is (x1, base z).
            let arm_point = p5 - z1 * p.d4 - Vector3::new(0.0, 0.0, p.d1);
            let singular = s5_abs < WRIST_SINGULAR;
            let t6_up = if singular {
                let preferred = p.sign[5] * q6_free + p.offset[5];
                self.singular_theta6(&n, &o, &arm_point, &x1, preferred)
            } else {
                libm::atan2(-oz, nz)
            };
            let (s6, c6) = libm::sincos(t6_up);
            let z4_up = -(n * s6 + o * c6);
            let x4_up = z1.cross(&z4_up);
            let t234_up = libm::atan2(x4_up.z, x4_up.dot(&x1)); // y1 = base z
            for wrist_up in [true, false] {
                // Flipping the wrist turns theta6, hence frame 4, by pi (not when singular:
                // theta6 is chosen, the same for both).
                let flip = !wrist_up && !singular;
                let t5 = if wrist_up { t5_up } else { -t5_up };
                let (t6, z4, t234) = if flip {
                    (t6_up + PI, -z4_up, t234_up + PI)
                } else {
                    (t6_up, z4_up, t234_up)
                };
                // Wrist-1 point, relative to joint 2, in the arm plane.
                let w = arm_point - z4 * p.d5;
                let (x, y) = (w.dot(&x1), w.z);
                let c3 = (x * x + y * y - p.a2 * p.a2 - p.a3 * p.a3) / (2.0 * p.a2 * p.a3);
                if c3.abs() > 1.0 + DOMAIN_SLACK {
                    continue; // out of reach of the upper arm and forearm
                }
                let c3 = c3.clamp(-1.0, 1.0);
                let s3_abs = (1.0 - c3 * c3).sqrt();
                let t3_up = libm::atan2(s3_abs, c3);
                for elbow in [1.0, -1.0] {
                    let (s3, t3) = (elbow * s3_abs, elbow * t3_up);
                    // t2 = arg(x + iy) - arg(a2 + a3 e^(i t3)), as one atan2.
                    let (re, im) = (p.a2 + p.a3 * c3, p.a3 * s3);
                    let t2 = libm::atan2(y * re - x * im, x * re + y * im);
                    let theta = [t1, t2, t3, t234 - t2 - t3, t5, t6];
                    out.push(std::array::from_fn(|i| {
                        p.sign[i] * (theta[i] - p.offset[i])
                    }));
                }
            }
        }
        out
    }

    /// The DH angle theta6 at the wrist singularity, nearest `preferred` among those the arm
    /// can reach. There axes 2, 3, 4 and 6 are parallel and a one-parameter family solves
    /// the pose: turning theta6 swings the wrist-1 point (`arm_point + d5 (sin t6 n + cos t6
    /// o)`, relative to joint 2) round a circle of radius |d5| in the arm plane, and only the
    /// arc inside the annulus the upper arm and forearm reach is feasible. If none is, the
    /// result is the nearest miss and the elbow's domain check rejects it.
    fn singular_theta6(
        &self,
        n: &Vector3<f64>,
        o: &Vector3<f64>,
        arm_point: &Vector3<f64>,
        x1: &Vector3<f64>,
        preferred: f64,
    ) -> f64 {
        let p = &self.params;
        // In-plane coordinates; n and o lie in the arm plane at the singularity.
        let plane = |v: &Vector3<f64>| (v.dot(x1), v.z);
        let (wx, wy) = plane(arm_point);
        let ((nx, ny), (ox, oy)) = (plane(n), plane(o));
        let (a, b) = (wx * nx + wy * ny, wx * ox + wy * oy);
        // |wrist-1 point|^2 = k + span cos(t6 - psi).
        let k = wx * wx + wy * wy + p.d5 * p.d5;
        let mut span = 2.0 * p.d5 * libm::hypot(a, b);
        let mut psi = libm::atan2(a, b);
        if span < 0.0 {
            span = -span;
            psi += PI;
        }
        let (l2, l3) = (p.a2.abs(), p.a3.abs());
        let (r_min_sq, r_max_sq) = ((l2 - l3).powi(2), (l2 + l3).powi(2));
        if span < 1e-15 {
            return preferred; // the circle is a point: every theta6 is equally (in)feasible
        }
        // Feasible: |phi| in [lo, hi], phi = t6 - psi.
        let lo = libm::acos(((r_max_sq - k) / span).clamp(-1.0, 1.0));
        let hi = libm::acos(((r_min_sq - k) / span).clamp(-1.0, 1.0));
        let tau = std::f64::consts::TAU;
        let phi = preferred - psi;
        let phi = phi - tau * (phi / tau).round();
        // max/min, not clamp: never panics, even on NaN.
        psi + phi.abs().max(lo).min(hi).copysign(phi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Ur5;

    #[test]
    fn embedded_params_are_the_published_dh_numbers() {
        let p = Ur5::embedded().ur_params().clone();
        let published = [0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823];
        for (got, want) in [p.d1, p.a2, p.a3, p.d4, p.d5, p.d6].iter().zip(published) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        assert_eq!(p.sign, [1.0; 6]);
        assert!(p.offset.iter().all(|o| o.abs() < 1e-12), "{:?}", p.offset);
        // The DH base is base_link_inertia (pi about z); tool0 coincides with DH frame 6.
        let pi_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        assert!(pose_close(
            &p.base,
            &Isometry3::from_parts(Translation3::identity(), pi_z),
            1e-12
        ));
        assert!(pose_close(&p.tool, &Isometry3::identity(), 1e-12));
    }

    #[test]
    fn pose_close_resolves_nanoradians() {
        let a = Isometry3::identity();
        let turn = |angle| {
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle),
            )
        };
        assert!(pose_close(&a, &turn(0.9e-9), 1e-9));
        assert!(!pose_close(&a, &turn(1.1e-9), 1e-9));
        assert!(!pose_close(&a, &turn(std::f64::consts::PI), 1e-9));
        let mut nan = a;
        nan.translation.vector.x = f64::NAN;
        assert!(!pose_close(&a, &nan, 1e-9));
    }

    #[test]
    fn flipped_parallel_axes_become_joint_signs() {
        // Point the elbow axis the other way: same arm, elbow angle negated.
        let xml = crate::robot::UR5_URDF.replacen(
            r#"<origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>"#,
            r#"<origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>"#,
            1,
        );
        assert_ne!(xml, crate::robot::UR5_URDF);
        let flipped = Ur5::from_urdf_str(&xml).unwrap();
        assert_eq!(flipped.ur_params().sign, [1.0, 1.0, -1.0, 1.0, 1.0, 1.0]);
        let normal = Ur5::embedded();
        let q = [0.3, -1.2, 1.1, -0.7, 0.9, 2.0];
        let q_flip = [0.3, -1.2, -1.1, -0.7, 0.9, 2.0];
        assert!(pose_close(&normal.fk(&q), &flipped.fk(&q_flip), 1e-12));
        let back = flipped.ik_nearest(&flipped.fk(&q_flip), &q_flip).unwrap();
        assert!(
            back.iter().zip(q_flip).all(|(a, b)| (a - b).abs() < 1e-9),
            "{back:?}"
        );
    }
}
