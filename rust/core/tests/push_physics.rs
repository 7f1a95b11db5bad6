//! The push geometry (`push.rs`) and its rapier2d simulation (`physics.rs`), held to
//! DESIGN.md's bars: objects end where the pusher leaves them, nothing overlaps the pusher
//! by more than 1 mm, and final positions stay within 2 mm (mean) of the same push at a
//! 10x finer step. Run with `--nocapture` to see the fidelity distribution.

use forearm_push_core::config::Config;
use forearm_push_core::physics::PushSim;
use forearm_push_core::push::{plan_push, PushInfeasible, PushPlan, PusherRect, MAX_BACKOFF};
use forearm_push_core::scene::Scene;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::{dist, quantile, Errors};

/// A push of a scene: centres, the pushed object, its goal and the plan.
struct Push {
    positions: Vec<[f64; 2]>,
    index: usize,
    goal: [f64; 2],
    plan: PushPlan,
}

/// Samples a scene as the env does (`n` objects, half red and half blue, none closer than
/// 2 r to another nor inside its own goal; goals at least `goal_min_separation` apart) and
/// the push of a random object toward its goal, resampling until it is feasible.
fn sample_push(rng: &mut ChaCha8Rng, config: &Config, n: usize) -> Push {
    loop {
        let scene = Scene::sample(&config.scene, n, rng).expect("the default workspace fits");
        let index = rng.random_range(0..n);
        let goal = scene.goal_of(index);
        if let Ok(plan) = plan_push(
            &scene.positions,
            index,
            goal,
            config.scene.object_radius,
            config.robot.base_radius,
            &config.push,
        ) {
            return Push {
                positions: scene.positions,
                index,
                goal,
                plan,
            };
        }
    }
}

fn plan(config: &Config, positions: &[[f64; 2]], index: usize, goal: [f64; 2]) -> PushPlan {
    plan_push(
        positions,
        index,
        goal,
        config.scene.object_radius,
        config.robot.base_radius,
        &config.push,
    )
    .expect("a feasible push")
}

#[test]
fn head_on_push_leaves_the_object_at_the_pushers_face() {
    let config = Config::default();
    let speed = config.timing.cartesian_speed;
    let r = config.scene.object_radius;
    let mut sim = PushSim::new(&config);
    let mut out = Vec::new();
    // Along an axis and diagonally to it: table friction must not depend on the direction.
    for (start, goal) in [
        ([-0.40, -0.10], [-0.40, 0.20]),
        ([-0.50, -0.20], [-0.30, 0.05]),
    ] {
        let positions = [start];
        let plan = plan(&config, &positions, 0, goal);
        let outcome = sim.simulate(&positions, &plan, speed, &mut out);
        let face = config.push.pusher_width / 2.0 + r;
        let expected = [
            plan.end[0] + face * plan.dir[0],
            plan.end[1] + face * plan.dir[1],
        ];
        let error = dist(out[0], expected);
        println!(
            "head-on push to {goal:?}: {:.2} mm from the face, {outcome:?}",
            error * 1e3
        );
        assert!(error < 0.01, "ended {error} m from where the face left it");
        assert!(outcome.is_moved(0) && outcome.settled);
    }
}

#[test]
fn three_objects_side_by_side_all_move_toward_the_goal() {
    let config = Config::default();
    let mut sim = PushSim::new(&config);
    let goal = [-0.45, 0.20];
    // Across the sweep, all within the pusher's 0.32 m length.
    let positions = [[-0.54, -0.15], [-0.45, -0.15], [-0.36, -0.15]];
    let plan = plan(&config, &positions, 1, goal);
    let mut out = Vec::new();
    let outcome = sim.simulate(&positions, &plan, config.timing.cartesian_speed, &mut out);
    assert_eq!(outcome.moved_count(), 3, "{outcome:?}");
    for (before, after) in positions.iter().zip(&out) {
        let (d0, d1) = (dist(*before, goal), dist(*after, goal));
        assert!(
            d0 - d1 > 0.2,
            "{before:?} -> {after:?}: {d0} m -> {d1} m from the goal"
        );
    }
}

#[test]
fn no_object_overlaps_the_pusher_by_more_than_a_millimetre() {
    let config = Config::default();
    let speed = config.timing.cartesian_speed;
    let mut sim = PushSim::new(&config);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut out = Vec::new();
    let mut worst: f64 = 0.0;
    for k in 0..200 {
        let n = 3 + k % 8;
        let push = sample_push(&mut rng, &config, n);
        let outcome = sim.simulate(&push.positions, &push.plan, speed, &mut out);
        assert!(
            outcome.max_penetration < 1e-3,
            "scene {k}: {} mm overlap",
            outcome.max_penetration * 1e3
        );
        worst = worst.max(outcome.max_penetration);
        // After the sweep too, checked here with the same exact geometry.
        let end = PusherRect::new(push.plan.end, push.plan.dir, &config.push);
        for p in &out {
            assert!(end.disk_penetration(*p, config.scene.object_radius) < 1e-3);
        }
    }
    println!(
        "deepest pusher-object overlap over 200 scenes: {:.3} mm",
        worst * 1e3
    );
}

/// Final positions against the same push at a 10x smaller step, over random scenes.
///
/// Most objects agree to well under a millimetre. A few pushes diverge by centimetres:
/// they pass a tipping point — a disk driven nearly head-on into another, which is
/// squeezed out to the left or to the right, or a disk grazed by the pusher's corner,
/// which slides off it or not — where a sub-millimetre difference picks the branch. Which
/// branch a step size takes is as arbitrary as the rounding that decides it (the finer
/// step is no more right than the coarser one there), so those outliers are reported, not
/// hidden, and bounded only through the mean.
#[test]
fn final_positions_match_a_ten_times_finer_step() {
    let config = Config::default();
    let mut fine_config = config.clone();
    fine_config.physics.dt /= 10.0;
    let speed = config.timing.cartesian_speed;
    let mut sim = PushSim::new(&config);
    let mut fine = PushSim::new(&fine_config);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut out, mut fine_out) = (Vec::new(), Vec::new());
    let mut errors = Errors::default();
    for k in 0..80 {
        let push = sample_push(&mut rng, &config, 3 + k % 8);
        sim.simulate(&push.positions, &push.plan, speed, &mut out);
        fine.simulate(&push.positions, &push.plan, speed, &mut fine_out);
        errors.add(&out, &fine_out, push.index);
    }
    let mean = errors.mean();
    println!(
        "dt {:.4} s vs {:.5} s, 80 pushes, {}",
        config.physics.dt,
        fine_config.physics.dt,
        errors.summary()
    );
    assert!(mean < 2e-3, "mean error {} mm", mean * 1e3);
    assert!(quantile(&mut errors.all, 0.5) < 1e-3);
    assert!(quantile(&mut errors.pushed, 0.5) < 1.5e-3);
}

#[test]
fn objects_away_from_the_sweep_stay_exactly_put() {
    let config = Config::default();
    let mut sim = PushSim::new(&config);
    // A push along +y at x = -0.45: the pusher spans x in [-0.61, -0.29]; the others stand
    // 4 cm and more beside it.
    let positions = [[-0.45, -0.20], [-0.20, -0.25], [-0.21, 0.10], [-0.22, 0.28]];
    let plan = plan(&config, &positions, 0, [-0.45, 0.20]);
    let mut out = Vec::new();
    let outcome = sim.simulate(&positions, &plan, config.timing.cartesian_speed, &mut out);
    assert!(outcome.is_moved(0));
    for i in 1..positions.len() {
        assert_eq!(out[i], positions[i], "object {i} moved");
        assert!(!outcome.is_moved(i));
    }
}

#[test]
fn the_same_push_gives_bit_identical_results() {
    let config = Config::default();
    let speed = config.timing.cartesian_speed;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let pushes: Vec<Push> = (0..6).map(|_| sample_push(&mut rng, &config, 10)).collect();
    let mut reused = PushSim::new(&config);
    let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
    for (k, push) in pushes.iter().enumerate() {
        let first = reused.simulate(&push.positions, &push.plan, speed, &mut a);
        // Another push in between, so the reused simulator has state to forget.
        let other = &pushes[(k + 1) % pushes.len()];
        reused.simulate(&other.positions, &other.plan, speed, &mut c);
        let again = reused.simulate(&push.positions, &push.plan, speed, &mut b);
        assert_eq!(first, again);
        assert_eq!(a, b, "push {k} differs on a reused simulator");
        let fresh = PushSim::new(&config).simulate(&push.positions, &push.plan, speed, &mut b);
        assert_eq!(first, fresh);
        assert_eq!(a, b, "push {k} differs on a fresh simulator");
    }
}

#[test]
fn the_plan_starts_clear_and_ends_at_the_stop_distance_or_the_base() {
    let config = Config::default();
    let p = &config.push;
    let r = config.scene.object_radius;
    let base = config.robot.base_radius;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut at_stop, mut at_base) = (0, 0);
    for k in 0..500 {
        let push = sample_push(&mut rng, &config, 3 + k % 8);
        let plan = push.plan;
        let start = PusherRect::new(plan.start, plan.dir, p).scaled(p.clearance_scale);
        assert!(
            !start.overlaps_disk([0.0, 0.0], base),
            "scene {k}: start overlaps the base"
        );
        for q in &push.positions {
            assert!(
                !start.overlaps_disk(*q, r),
                "scene {k}: start overlaps an object"
            );
        }
        // Backed off from the object along -d, in whole back-off steps.
        let pushed = push.positions[push.index];
        let back = dist(pushed, plan.start);
        let steps = back / p.backoff_step;
        assert!((steps - steps.round()).abs() < 1e-6 && back <= MAX_BACKOFF + 1e-9);
        let along =
            (pushed[0] - plan.start[0]) * plan.dir[0] + (pushed[1] - plan.start[1]) * plan.dir[1];
        assert!(
            (along - back).abs() < 1e-9,
            "scene {k}: not backed off along -d"
        );
        // The end: stop_distance from the goal, or short of it where the pusher meets the base.
        let end = PusherRect::new(plan.end, plan.dir, p);
        let to_base = end.signed_distance([0.0, 0.0]);
        assert!(
            to_base >= base - 1e-9,
            "scene {k}: the end overlaps the base"
        );
        let to_goal = dist(plan.end, push.goal);
        if (to_goal - p.stop_distance).abs() < 1e-9 {
            at_stop += 1;
        } else {
            assert!(
                to_goal > p.stop_distance,
                "scene {k}: swept past the stop point"
            );
            assert!(
                (to_base - base).abs() < 1e-9,
                "scene {k}: stopped short for no reason"
            );
            at_base += 1;
        }
    }
    println!("{at_stop} sweeps end at the stop distance, {at_base} at the robot base");
    assert!(at_stop > 0);
}

#[test]
fn the_plan_stops_at_the_base_and_refuses_degenerate_pushes() {
    let config = Config::default();
    let (r, base) = (config.scene.object_radius, config.robot.base_radius);
    // A push straight at the robot base: the sweep stops where the pusher touches it.
    let positions = [[-0.40, 0.0]];
    let plan = plan(&config, &positions, 0, [0.05, 0.0]);
    let end = PusherRect::new(plan.end, plan.dir, &config.push);
    assert!((end.signed_distance([0.0, 0.0]) - base).abs() < 1e-9);
    assert!(dist(plan.end, [0.05, 0.0]) > config.push.stop_distance);
    // An object at its goal has no push direction.
    let err = plan_push(&positions, 0, positions[0], r, base, &config.push).unwrap_err();
    assert_eq!(err, PushInfeasible::AtGoal { index: 0 });
    // A goal a hair ahead: the stop point is where the free start already is.
    let err = plan_push(&positions, 0, [-0.40 + 5e-7, 0.0], r, base, &config.push).unwrap_err();
    assert!(
        matches!(err, PushInfeasible::NoSweep { index: 0, .. }),
        "{err}"
    );
    let err = plan_push(&positions, 3, [-0.3, 0.0], r, base, &config.push).unwrap_err();
    assert_eq!(err, PushInfeasible::NoSuchObject { index: 3, count: 1 });
}
