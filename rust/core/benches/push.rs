//! One push prediction (the rapier2d simulation of a planned push) at n = 3, 6 and 10
//! objects with the paper's block (`push/n`), and at n = 10 with the arm's footprint along
//! its timed sweep (`push_arm/10`, Sort-v1's model), on the same scenes.
//!
//! Scenes are sampled as DESIGN.md says (seeded, so every run times the same pushes); each
//! benchmark iteration pushes the next of 16 scenes, so the reported time is the mean push
//! over that mix. Run with `cargo bench -p forearm-push-core --bench push`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forearm_push_core::config::{Config, PushModel};
use forearm_push_core::footprint::plan_arm_push;
use forearm_push_core::physics::PushSim;
use forearm_push_core::push::{plan_push, PushPlan};
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::trajectory::Segment;
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::Scene;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Scenes timed per object count.
const SCENES: usize = 16;

/// A scene with a feasible push: centres, the push plan.
struct Push {
    positions: Vec<[f64; 2]>,
    plan: PushPlan,
}

/// Samples a scene with `n` objects as the env does and plans the push of a random object
/// toward its goal; retries until the push is feasible.
fn sample_push(rng: &mut ChaCha8Rng, config: &Config, n: usize) -> Push {
    loop {
        let scene = Scene::sample(&config.scene, n, rng).expect("the default workspace fits");
        let i = rng.random_range(0..n);
        if let Ok(plan) = plan_push(
            &scene.positions,
            i,
            scene.goal_of(i),
            config.scene.object_radius,
            config.robot.base_radius,
            &config.push,
        ) {
            return Push {
                positions: scene.positions,
                plan,
            };
        }
    }
}

fn bench_push(c: &mut Criterion) {
    let config = Config::default();
    let speed = config.timing.cartesian_speed;
    let mut sim = PushSim::new(&config);
    let mut out = Vec::new();
    let mut group = c.benchmark_group("push");
    for n in [3, 6, 10] {
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let pushes: Vec<Push> = (0..SCENES)
            .map(|_| sample_push(&mut rng, &config, n))
            .collect();
        let mut next = 0;
        group.bench_with_input(BenchmarkId::from_parameter(n), &pushes, |b, pushes| {
            b.iter(|| {
                let push = &pushes[next % pushes.len()];
                next += 1;
                black_box(sim.simulate(&push.positions, &push.plan, speed, &mut out))
            })
        });
    }
    group.finish();
}

/// A scene with a feasible arm push: centres, the tool's line and the timed sweep.
struct ArmPush {
    positions: Vec<[f64; 2]>,
    plan: PushPlan,
    sweep: Segment,
}

/// As [`sample_push`], planned with the arm's footprint and timed (the sweep segment is the
/// pusher's path).
fn sample_arm_push(rng: &mut ChaCha8Rng, config: &Config, timing: &Timing, n: usize) -> ArmPush {
    loop {
        let scene = Scene::sample(&config.scene, n, rng).expect("the default workspace fits");
        let i = rng.random_range(0..n);
        let Ok(plan) = plan_arm_push(
            &scene.positions,
            i,
            scene.goal_of(i),
            config,
            timing,
            &timing.home(),
        ) else {
            continue;
        };
        let Ok(t) = timing.push(plan.sweep.start, plan.sweep.end) else {
            continue;
        };
        let sweep = t.sweep().expect("a push has a sweep").clone();
        return ArmPush {
            positions: scene.positions,
            plan: plan.sweep,
            sweep,
        };
    }
}

fn bench_arm_push(c: &mut Criterion) {
    // Sort-v1's config: the arm's footprint in the chosen sweep pose.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/v1.toml");
    let config = Config::from_file(&path).expect("configs/v1.toml is valid");
    assert_eq!(config.push.model, PushModel::Arm);
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).expect("home reachable");
    let speed = config.timing.cartesian_speed;
    let band = config.scene.object_height;
    let mut sim = PushSim::new(&config);
    let mut out = Vec::new();
    let mut group = c.benchmark_group("push_arm");
    let n = 10;
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let pushes: Vec<ArmPush> = (0..SCENES)
        .map(|_| sample_arm_push(&mut rng, &config, &timing, n))
        .collect();
    let mut next = 0;
    group.bench_with_input(BenchmarkId::from_parameter(n), &pushes, |b, pushes| {
        b.iter(|| {
            let push = &pushes[next % pushes.len()];
            next += 1;
            black_box(sim.simulate_arm(
                &push.positions,
                &push.plan,
                &push.sweep,
                timing.robot(),
                band,
                speed,
                &mut out,
            ))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_push, bench_arm_push);
criterion_main!(benches);
