//! One frame at 256x256 and 84x84: n = 10 objects, the arm at home, a push overlay with
//! the pusher mid-sweep.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forearm_push_core::config::Config;
use forearm_push_core::push::plan_push;
use forearm_push_core::render::{Overlay, Renderer};
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::Scene;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// A 10-object scene and the overlay of its first feasible push, pusher halfway.
fn scene_and_push(config: &Config) -> (Scene, Overlay) {
    for seed in 0.. {
        let scene = Scene::sample(&config.scene, 10, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
        let plan = (0..scene.len()).find_map(|i| {
            plan_push(
                &scene.positions,
                i,
                scene.goal_of(i),
                config.scene.object_radius,
                config.robot.base_radius,
                &config.push,
            )
            .ok()
        });
        if let Some(plan) = plan {
            let overlay = Overlay::Push {
                start: plan.start,
                end: plan.end,
                dir: plan.dir,
                pusher: Some(plan.centre_at(plan.length() / 2.0)),
            };
            return (scene, overlay);
        }
    }
    unreachable!()
}

fn frames(c: &mut Criterion) {
    let config = Config::default();
    let ur5 = Ur5::embedded();
    let timing = Timing::new(ur5.clone(), config.timing.clone()).unwrap();
    let arm = ur5.link_poses(&timing.home());
    let (scene, overlay) = scene_and_push(&config);
    let mut group = c.benchmark_group("render");
    for size in [256u32, 84] {
        let mut renderer = Renderer::new(size, size, &config).unwrap();
        let mut out = Vec::new();
        group.bench_with_input(BenchmarkId::new("rgb", size), &size, |b, _| {
            b.iter(|| {
                renderer.render_rgb(
                    black_box(&scene),
                    black_box(&arm),
                    black_box(&overlay),
                    &mut out,
                );
                black_box(&out);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, frames);
criterion_main!(benches);
