//! One push prediction (plan + rapier2d simulation) at n = 3, 6 and 10 objects.
//!
//! Scenes are sampled as DESIGN.md says (seeded, so every run times the same pushes); each
//! benchmark iteration pushes the next of 16 scenes, so the reported time is the mean push
//! over that mix. Run with `cargo bench -p forearm-push-core --bench push`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forearm_push_core::config::Config;
use forearm_push_core::physics::PushSim;
use forearm_push_core::push::{plan_push, PushPlan};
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

criterion_group!(benches, bench_push);
criterion_main!(benches);
