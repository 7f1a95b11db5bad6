//! The UR5 model against an independent oracle (the published DH closed form) and
//! against itself (IK round trips), plus its error reporting.

use forearm_push_core::robot::{Joints, RobotError, Ur5, UR5_URDF};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Standard DH of the UR5 (REFERENCE.md): the oracle, used nowhere but here.
const DH_D: [f64; 6] = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823];
const DH_A: [f64; 6] = [0.0, -0.42500, -0.39225, 0.0, 0.0, 0.0];
const DH_ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];

fn dh_link(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    #[rustfmt::skip]
    let m = Matrix4::new(
        ct, -st * ca,  st * sa, a * ct,
        st,  ct * ca, -ct * sa, a * st,
        0.0,      sa,       ca,      d,
        0.0,     0.0,      0.0,    1.0,
    );
    m
}

/// tool0 in base_link by the DH oracle. base_link -> DH base is base_link_inertia, a turn of
/// pi about z. DH frame 6 -> tool0 is the identity: in the ROS 2 chain wrist_3_link is
/// DH frame 6, and flange (rpy 0 -pi/2 -pi/2) then tool0 (rpy pi/2 0 pi/2) compose to the
/// identity rotation (Rz(-pi/2) Ry(-pi/2) Rz(pi/2) Rx(pi/2) = I).
fn dh_oracle(q: &Joints) -> Matrix4<f64> {
    let base = Rotation3::from_axis_angle(&Vector3::z_axis(), PI).to_homogeneous();
    let tool = Matrix4::identity();
    let mut t = base;
    for i in 0..6 {
        t *= dh_link(q[i], DH_D[i], DH_A[i], DH_ALPHA[i]);
    }
    t * tool
}

/// Rotation angle between two rotation matrices, from the Frobenius norm of their
/// difference: ||Ra - Rb|| = 2 sqrt(2) sin(angle / 2), accurate at tiny angles.
fn matrix_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    2.0 * ((a - b).norm() / (2.0 * 2f64.sqrt())).min(1.0).asin()
}

/// (position error m, rotation angle of R_a^T R_b rad).
fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

fn random_q(rng: &mut ChaCha8Rng, ur5: &Ur5) -> Joints {
    let limits = ur5.joint_limits();
    std::array::from_fn(|i| rng.random_range(limits[i].0..limits[i].1))
}

/// Largest difference between two joint vectors, each joint compared modulo 2 pi.
fn angular_distance(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = (x - y).rem_euclid(TAU);
            d.min(TAU - d)
        })
        .fold(0.0, f64::max)
}

fn max_abs_diff(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn pose(x: f64, y: f64, z: f64, rotation: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), rotation)
}

/// Tool z pointing down (-z of base_link).
fn down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
}

/// The embedded URDF with `from` replaced by `to` in joint `joint`'s element only.
fn edit_joint(joint: &str, from: &str, to: &str) -> String {
    let start = UR5_URDF
        .find(&format!(r#"<joint name="{joint}""#))
        .expect("joint exists");
    let end = start + UR5_URDF[start..].find("</joint>").expect("joint closes");
    let body = UR5_URDF[start..end].replacen(from, to, 1);
    assert_ne!(body, UR5_URDF[start..end], "{from} not found in {joint}");
    format!("{}{}{}", &UR5_URDF[..start], body, &UR5_URDF[end..])
}

#[test]
fn embedded_and_file_load_the_same_robot() {
    let ur5 = Ur5::embedded();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/ur5.urdf");
    let from_file = Ur5::from_urdf_file(&path).unwrap();
    assert_eq!(
        ur5.joint_names(),
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint"
        ]
    );
    assert_eq!(from_file.joint_names(), ur5.joint_names());
    let (tau, pi) = (TAU, PI);
    assert_eq!(
        ur5.joint_limits(),
        [
            (-tau, tau),
            (-tau, tau),
            (-pi, pi),
            (-tau, tau),
            (-tau, tau),
            (-tau, tau)
        ]
    );
    assert_eq!(ur5.velocity_limits(), [PI; 6]);
}

#[test]
fn fk_matches_the_published_dh_closed_form() {
    let ur5 = Ur5::embedded();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
    for k in 0..2000 {
        let q = if k == 0 {
            [0.0; 6]
        } else {
            random_q(&mut rng, &ur5)
        };
        let urdf = ur5.fk(&q).to_homogeneous();
        let oracle = dh_oracle(&q);
        let dp = (urdf.fixed_view::<3, 1>(0, 3) - oracle.fixed_view::<3, 1>(0, 3)).norm();
        let dr = matrix_angle(
            &urdf.fixed_view::<3, 3>(0, 0).into_owned(),
            &oracle.fixed_view::<3, 3>(0, 0).into_owned(),
        );
        worst_p = worst_p.max(dp);
        worst_r = worst_r.max(dr);
    }
    assert!(worst_p < 1e-9, "position error {worst_p:e} m");
    assert!(worst_r < 1e-9, "rotation error {worst_r:e} rad");

    // Convention-free: at zero angles the tool is 0.8394 m from the base axis, 5.5 mm down.
    let t = ur5.fk(&[0.0; 6]).translation.vector;
    assert!((t.x.hypot(t.y) - 0.8394).abs() < 1e-4, "{t:?}");
    assert!((t.z - -0.0055).abs() < 1e-4, "{t:?}");
    // And in base_link (not base_link_inertia) it reaches along +x.
    assert!(
        (t - Vector3::new(0.81725, 0.19145, -0.005491)).norm() < 1e-9,
        "{t:?}"
    );
}

#[test]
fn link_poses_run_from_base_link_to_tool0() {
    let ur5 = Ur5::embedded();
    let q = [0.1, -1.0, 1.2, -0.4, 0.7, -2.0];
    let poses = ur5.link_poses(&q);
    let names: Vec<_> = poses.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "base_link",
            "base_link_inertia",
            "shoulder_link",
            "upper_arm_link",
            "forearm_link",
            "wrist_1_link",
            "wrist_2_link",
            "wrist_3_link",
            "flange",
            "tool0"
        ]
    );
    assert_eq!(poses[0].1, Isometry3::identity());
    let (dp, dr) = pose_error(&poses[9].1, &ur5.fk(&q));
    assert!(dp < 1e-15 && dr < 1e-15);
    // The shoulder sits d1 above the base; the forearm is 0.39225 m joint to joint.
    assert!((poses[2].1.translation.vector.z - 0.089159).abs() < 1e-12);
    let forearm = poses[5].1.translation.vector - poses[4].1.translation.vector;
    assert!((forearm.norm() - 0.39225f64.hypot(0.10915)).abs() < 1e-12);
}

/// Round trip over 10,000 random configurations within the limits.
///
/// Every configuration must come back from IK with FK residuals below 1e-9 m and rad, and
/// ik_nearest(FK(q), q) must return a solution at least as good. The stronger claims,
/// "one solution equals q modulo 2 pi" and "ik_nearest returns q itself", are skipped
/// within 1e-3 of a singularity (sin q5 = 0: wrist; sin q3 = 0: elbow; the wrist point at
/// distance |d4| from the base axis: shoulder). There two branches merge and the joint
/// values are ill-conditioned: a rounding error e in the pose moves them by about
/// e / distance (or sqrt(e) at the elbow), and at the wrist singularity only q4 + q6 (or
/// q4 - q6) is defined at all, so recovering q to 1e-6 is not a meaningful demand.
#[test]
fn ik_round_trips_10000_random_configurations() {
    let ur5 = Ur5::embedded();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (d4, d6) = (0.10915, 0.0823);
    let mut skipped = 0;
    let mut total_solutions = 0;
    for _ in 0..10_000 {
        let q = random_q(&mut rng, &ur5);
        let target = ur5.fk(&q);
        let solutions = ur5.ik(&target);
        assert!(!solutions.is_empty() && solutions.len() <= 8, "{q:?}");
        total_solutions += solutions.len();
        for s in &solutions {
            assert!(s.iter().all(|v| v.is_finite()), "{s:?}");
            let limits = ur5.joint_limits();
            assert!(s
                .iter()
                .zip(limits)
                .all(|(v, (lo, hi))| lo <= *v && *v <= hi));
            let (dp, dr) = pose_error(&ur5.fk(s), &target);
            assert!(
                dp < 1e-9 && dr < 1e-9,
                "{q:?} -> {s:?}: {dp:e} m {dr:e} rad"
            );
        }
        let nearest = ur5.ik_nearest(&target, &q).expect("reachable");
        let (dp, dr) = pose_error(&ur5.fk(&nearest), &target);
        assert!(dp < 1e-9 && dr < 1e-9);

        let tool = target.translation.vector;
        let wrist = tool - target.rotation * Vector3::z() * d6;
        let shoulder_margin = (wrist.x * wrist.x + wrist.y * wrist.y - d4 * d4)
            .max(0.0)
            .sqrt();
        if q[4].sin().abs() < 1e-3 || q[2].sin().abs() < 1e-3 || shoulder_margin < 1e-3 {
            skipped += 1;
            continue;
        }
        let closest = solutions
            .iter()
            .map(|s| angular_distance(s, &q))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest < 1e-6,
            "{q:?}: nearest solution {closest:e} rad away"
        );
        assert!(max_abs_diff(&nearest, &q) < 1e-6, "{q:?} -> {nearest:?}");
    }
    // Random configurations are rarely near-singular.
    assert!(skipped < 200, "skipped {skipped}");
    println!("{skipped} near-singular, {total_solutions} solutions in all");
}

#[test]
fn ik_nearest_is_no_farther_than_any_ik_solution() {
    let ur5 = Ur5::embedded();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..2000 {
        let target = ur5.fk(&random_q(&mut rng, &ur5));
        let q_ref = random_q(&mut rng, &ur5);
        let nearest = ur5.ik_nearest(&target, &q_ref).unwrap();
        let best = max_abs_diff(&nearest, &q_ref);
        for s in ur5.ik(&target) {
            assert!(best <= max_abs_diff(&s, &q_ref) + 1e-12);
        }
    }
}

#[test]
fn ik_nearest_prefers_the_representative_near_the_reference() {
    let ur5 = Ur5::embedded();
    let q = [5.0, -1.2, 1.3, -5.5, 1.0, 6.0];
    let target = ur5.fk(&q);
    // ik keeps each joint nearest 0 ...
    let wrapped = [5.0 - TAU, -1.2, 1.3, -5.5 + TAU, 1.0, 6.0 - TAU];
    assert!(ur5
        .ik(&target)
        .iter()
        .any(|s| max_abs_diff(s, &wrapped) < 1e-9));
    // ... ik_nearest takes the other representative when the reference is nearer to it.
    assert!(max_abs_diff(&ur5.ik_nearest(&target, &q).unwrap(), &q) < 1e-9);
}

#[test]
fn exact_singularities_still_solve() {
    let ur5 = Ur5::embedded();
    for q in [
        [0.3, -1.0, 1.5, -0.5, 0.0, 0.7],             // wrist: sin q5 = 0
        [0.3, -1.0, 1.5, -0.5, PI, 0.7],              // wrist, flipped
        [0.3, -1.0, 0.0, -0.5, 1.0, 0.7],             // elbow straight
        [0.0, -FRAC_PI_2, 0.0, -FRAC_PI_2, 0.0, 0.0], // arm straight up, wrist singular
        // Wrist singular with the elbow nearly straight: q6 = 0 would put the wrist out of
        // reach, so the free q6 must be chosen within the reachable arc.
        [2.2992, -5.7475, 0.10489, 4.5284, 0.0, 0.9256],
    ] {
        let target = ur5.fk(&q);
        let solutions = ur5.ik(&target);
        assert!(!solutions.is_empty(), "{q:?}");
        for s in &solutions {
            let (dp, dr) = pose_error(&ur5.fk(s), &target);
            assert!(dp < 1e-9 && dr < 1e-9, "{q:?} -> {s:?}");
        }
        // At the wrist singularity q6 is kept at the reference, so q itself comes back.
        let nearest = ur5.ik_nearest(&target, &q).unwrap();
        assert!(max_abs_diff(&nearest, &q) < 1e-6, "{q:?} -> {nearest:?}");
        let from_zero = ur5.ik_nearest(&target, &[0.0; 6]).expect("reachable");
        let (dp, dr) = pose_error(&ur5.fk(&from_zero), &target);
        assert!(dp < 1e-9 && dr < 1e-9, "{q:?} -> {from_zero:?}");
    }
    // With no reference, the free q6 is 0. (At this singularity axes 2, 3, 4 and 6 are all
    // parallel, so q6 = 0 also moves q2, q3, q4: a one-parameter family, not just q4 + q6.)
    let target = ur5.fk(&[0.3, -1.0, 1.5, -0.5, 0.0, 0.7]);
    let singular: Vec<_> = ur5
        .ik(&target)
        .into_iter()
        .filter(|s| s[4].sin().abs() < 1e-9)
        .collect();
    assert!(
        !singular.is_empty() && singular.iter().all(|s| s[5] == 0.0),
        "{singular:?}"
    );
}

/// Approaching the wrist and elbow singularities (1e-2 .. 1e-15 rad away) every pose still
/// solves to the 1e-9 FK bound, including the exact-singular handling below
/// |sin q5| = 1e-12 (where q6 must be chosen so that the arm can still reach). The
/// recovered joints are ill-conditioned there (measured: 1e-5 rad off at 1e-8 from the
/// wrist singularity, 1e-2 at 1e-11, for pose rounding errors of 1e-16), so closeness to q
/// is asserted only down to 1e-6, where it is still below 1e-7 rad.
#[test]
fn near_singular_configurations_still_solve() {
    let ur5 = Ur5::embedded();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for k in 2..=15 {
        let eps = 10f64.powi(-k);
        for _ in 0..50 {
            let mut wrist = random_q(&mut rng, &ur5);
            wrist[4] = if rng.random_range(0.0..1.0) < 0.5 {
                eps
            } else {
                PI - eps
            };
            let mut elbow = random_q(&mut rng, &ur5);
            elbow[2] = if rng.random_range(0.0..1.0) < 0.5 {
                eps
            } else {
                -eps
            };
            for q in [wrist, elbow] {
                let target = ur5.fk(&q);
                assert!(!ur5.ik(&target).is_empty(), "{q:?}");
                let nearest = ur5.ik_nearest(&target, &q).expect("reachable");
                let (dp, dr) = pose_error(&ur5.fk(&nearest), &target);
                assert!(dp < 1e-9 && dr < 1e-9, "{q:?}: {dp:e} m {dr:e} rad");
                if eps >= 1e-6 {
                    assert!(max_abs_diff(&nearest, &q) < 1e-6, "{q:?} -> {nearest:?}");
                }
            }
        }
    }
}

#[test]
fn unreachable_poses_give_nothing_and_never_nan() {
    let ur5 = Ur5::embedded();
    let far = pose(2.0, 0.0, 0.3, down());
    assert!(ur5.ik(&far).is_empty());
    assert_eq!(ur5.ik_nearest(&far, &[0.0; 6]), None);
    // Tool pointing down right above the base: the wrist point is on the base axis,
    // inside the |d4| cylinder no configuration reaches.
    let above_base = pose(0.0, 0.0, 0.5, down());
    assert!(ur5.ik(&above_base).is_empty());
    let nan = pose(f64::NAN, 0.0, 0.3, down());
    assert!(ur5.ik(&nan).is_empty());
    assert_eq!(
        ur5.ik_nearest(&pose(-0.4, 0.1, 0.2, down()), &[f64::NAN; 6]),
        None
    );

    // Random poses over a box well beyond the reach (about 0.85 m): solutions are finite and
    // exact, or absent.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut reached = 0;
    for _ in 0..5000 {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let rotation = UnitQuaternion::from_scaled_axis(axis * rng.random_range(0.0..PI));
        let target = pose(
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.2..1.2),
            rotation,
        );
        let solutions = ur5.ik(&target);
        reached += usize::from(!solutions.is_empty());
        for s in solutions {
            assert!(s.iter().all(|v| v.is_finite()));
            let (dp, dr) = pose_error(&ur5.fk(&s), &target);
            assert!(dp < 1e-9 && dr < 1e-9);
        }
        if let Some(s) = ur5.ik_nearest(&target, &[0.0; 6]) {
            assert!(s.iter().all(|v| v.is_finite()));
        }
    }
    assert!(reached > 100 && reached < 4000, "reached {reached}");
}

#[test]
fn the_paper_home_pose_is_reachable_pointing_down() {
    // The DESIGN home: tool 0.50 m above (-0.40, 0.10), pointing down.
    let ur5 = Ur5::embedded();
    let home = pose(-0.40, 0.10, 0.50, down());
    let solutions = ur5.ik(&home);
    assert!(solutions.len() >= 4, "{solutions:?}");
    let q = solutions[0];
    let z = ur5.fk(&q).rotation * Vector3::z();
    assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
}

#[test]
fn missing_file_is_file_not_found() {
    let path = std::path::Path::new("/nonexistent/ur5.urdf");
    match Ur5::from_urdf_file(path) {
        Err(RobotError::FileNotFound(p)) => assert_eq!(p, path),
        other => panic!("{other:?}"),
    }
}

#[test]
fn malformed_xml_is_malformed() {
    let e = Ur5::from_urdf_str("<robot name=\"x\"><link name=").unwrap_err();
    assert!(matches!(e, RobotError::Malformed(_)), "{e}");
    let xml = edit_joint("shoulder_pan_joint", "0.089159", "abc");
    let e = Ur5::from_urdf_str(&xml).unwrap_err();
    assert!(matches!(e, RobotError::Malformed(_)), "{e}");
}

#[test]
fn a_tilted_axis_is_a_geometry_error_naming_the_joint() {
    let cases = [
        // Elbow axis across the arm: joints 2, 3, 4 are no longer parallel.
        (
            "elbow_joint",
            edit_joint("elbow_joint", r#"xyz="0 0 1""#, r#"xyz="1 0 0""#),
        ),
        // Wrist 1 frame tilted by 0.01 rad: its axis leaves the plane of joints 2, 3.
        (
            "wrist_1_joint",
            edit_joint("wrist_1_joint", r#"rpy="0 0 0""#, r#"rpy="0.01 0 0""#),
        ),
        // Wrist 3 offset sideways: axes 5 and 6 no longer meet.
        (
            "wrist_3_joint",
            edit_joint(
                "wrist_3_joint",
                r#"xyz="0 0.0823 0""#,
                r#"xyz="0.01 0.0823 0""#,
            ),
        ),
        // Shoulder lift not at a right angle to the pan axis.
        (
            "shoulder_lift_joint",
            edit_joint(
                "shoulder_lift_joint",
                r#"rpy="1.5707963267948966 0 0""#,
                r#"rpy="1.4 0 0""#,
            ),
        ),
    ];
    for (joint, xml) in cases {
        match Ur5::from_urdf_str(&xml) {
            Err(RobotError::Geometry { joint: j, reason }) => {
                assert_eq!(j, joint, "{reason}");
                assert!(!reason.is_empty());
            }
            other => panic!("{joint}: {other:?}"),
        }
    }
}

#[test]
fn a_missing_tool0_is_a_missing_link() {
    let xml = UR5_URDF.replacen(r#"<link name="tool0"/>"#, "", 1);
    match Ur5::from_urdf_str(&xml) {
        Err(RobotError::MissingLink(name)) => assert_eq!(name, "tool0"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn five_revolute_joints_are_not_a_ur_arm() {
    let xml = edit_joint("wrist_3_joint", r#"type="revolute""#, r#"type="fixed""#);
    let e = Ur5::from_urdf_str(&xml).unwrap_err();
    assert!(
        matches!(e, RobotError::NotSixRevolute(ref m) if m.contains('5')),
        "{e}"
    );
}

#[test]
fn a_flipped_base_still_validates() {
    // Any fixed transform before the arm or after the flange is absorbed by the model.
    let xml = edit_joint(
        "base_link-base_link_inertia",
        r#"xyz="0 0 0" rpy="0 0 3.141592653589793""#,
        r#"xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 1.0""#,
    );
    let ur5 = Ur5::from_urdf_str(&xml).unwrap();
    let q = [0.4, -1.1, 1.9, -2.2, -1.3, 0.5];
    let target = ur5.fk(&q);
    let nearest = ur5.ik_nearest(&target, &q).unwrap();
    assert!(max_abs_diff(&nearest, &q) < 1e-9, "{nearest:?}");
}
