//! One 3D push execution (rapier3d, the arm along its whole trajectory: approach, descent,
//! sweep, lift, return) at n = 10 objects. Each iteration executes the next of 16 pushes of
//! seeded reset tables, so the time is the mean over that mix. Run with
//! `cargo bench -p forearm-push-core --bench execute3d`.

use criterion::{criterion_group, criterion_main, Criterion};
use forearm_push_core::config::Config;
use forearm_push_core::execute::Engine;
use forearm_push_core::physics3d::Spatial;
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::Scene;
use forearm_push_core::task::{Action, ActionKind, Model, Plan, Task};
use std::hint::black_box;
use std::sync::Arc;

/// Pushes timed.
const PUSHES: usize = 16;

fn bench_execute3d(c: &mut Criterion) {
    let config =
        Config::from_toml_str("[physics]\nexecution = \"3d\"\n[scene]\nn_objects = [10, 10]\n")
            .unwrap();
    let robot = Ur5::from_config(&config.robot).unwrap();
    let timing = Timing::new(robot, config.timing.clone()).unwrap();
    let model = Arc::new(Model { config, timing });
    let mut task = Task::new(model.clone());
    let mut pushes: Vec<(Scene, Action, Plan)> = Vec::new();
    let mut seed = 0;
    while pushes.len() < PUSHES {
        task.reset(Some(seed)).unwrap();
        seed += 1;
        // The first feasible push of each table.
        for object in 0..task.scene().len() {
            let a = Action {
                kind: ActionKind::Push,
                object,
            };
            if let Ok(plan) = task.plan(a) {
                pushes.push((task.scene().clone(), a, plan));
                break;
            }
        }
    }
    let mut engine = Spatial::new(&model.config, model.timing.robot());
    let mut next = 0;
    c.bench_function("execute3d/push/10", |b| {
        b.iter(|| {
            let (scene, action, plan) = &pushes[next % PUSHES];
            next += 1;
            black_box(engine.execute(scene, *action, plan))
        })
    });
}

criterion_group!(benches, bench_execute3d);
criterion_main!(benches);
