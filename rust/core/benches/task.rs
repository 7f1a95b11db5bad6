//! Env steps and planner decisions at n = 3, 6, 10 objects: one cold decision (nothing
//! remembered from an earlier one), and the mean decision along whole episodes.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use forearm_push_core::config::Config;
use forearm_push_core::planner::{MctsParams, Planner, PlannerKind};
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::task::{Model, Status, Task};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn model(n: usize) -> Arc<Model> {
    model_with(n, true)
}

/// The model with the collision check on or off: both are measured in the same run, so
/// their ratio holds on a loaded machine.
fn model_with(n: usize, check_collisions: bool) -> Arc<Model> {
    let mut config = Config::default();
    config.scene.n_objects = [n, n];
    config.timing.check_collisions = check_collisions;
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

/// A task reset to a scene where both the first pick and the first push are valid, its
/// plans not yet computed (reset plans only until it finds one valid action).
fn task(n: usize) -> Task {
    let mut task = Task::new(model(n));
    for seed in 0.. {
        task.reset(Some(seed)).unwrap();
        let masks = task.action_masks();
        if masks[0] && masks[task.slots()] {
            task.reset(Some(seed)).unwrap();
            return task;
        }
    }
    unreachable!()
}

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    for n in [3, 6, 10] {
        let mut t = task(n);
        let state = t.get_state();
        let push = t.slots() as i64;
        group.bench_with_input(BenchmarkId::new("pick", n), &n, |b, _| {
            b.iter(|| {
                t.set_state(state.clone()).unwrap();
                black_box(t.step(0).unwrap())
            })
        });
        group.bench_with_input(BenchmarkId::new("push", n), &n, |b, _| {
            b.iter(|| {
                t.set_state(state.clone()).unwrap();
                black_box(t.step(push).unwrap())
            })
        });
        // A table's masks from scratch, the arm timings of earlier iterations forgotten.
        group.bench_with_input(BenchmarkId::new("masks", n), &n, |b, _| {
            b.iter(|| {
                t.set_state(state.clone()).unwrap();
                t.clear_arm_memo();
                black_box(t.action_masks())
            })
        });
        let mut unchecked = Task::new(model_with(n, false));
        group.bench_with_input(BenchmarkId::new("masks_unchecked", n), &n, |b, _| {
            b.iter(|| {
                unchecked.set_state(state.clone()).unwrap();
                unchecked.clear_arm_memo();
                black_box(unchecked.action_masks())
            })
        });
    }
    group.finish();
}

/// Time of `iters` decisions on `obs`, the memo emptied (untimed) before each.
fn cold(planner: &mut Planner, obs: &[f32], iters: u64) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        planner.clear_memo();
        let start = Instant::now();
        black_box(planner.decide(obs).unwrap());
        total += start.elapsed();
    }
    total
}

fn decisions(c: &mut Criterion) {
    let mut group = c.benchmark_group("decision");
    group.sample_size(20);
    for n in [3, 6, 10] {
        let t = task(n);
        let mut obs = vec![0.0f32; t.obs_len()];
        t.write_obs(&mut obs);
        for (name, kind) in [
            ("greedy", PlannerKind::Greedy),
            (
                "lookahead_d2_b3",
                PlannerKind::Lookahead { depth: 2, beam: 3 },
            ),
            // The default budget (100 simulations).
            ("mcts", PlannerKind::Mcts(MctsParams::default())),
        ] {
            // Cold: the memo of push outcomes is emptied before every decision, so the same
            // observation decided again costs what a first one does.
            let mut planner = Planner::new(model(n), kind, 0).unwrap();
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter_custom(|iters| cold(&mut planner, &obs, iters))
            });
            // The same without the memo: the parallel simulations alone.
            let mut forgetful = Planner::new(model(n), kind, 0).unwrap();
            forgetful.set_memo(false);
            let label = format!("{name}_nomemo");
            group.bench_with_input(BenchmarkId::new(label, n), &n, |b, _| {
                b.iter_custom(|iters| cold(&mut forgetful, &obs, iters))
            });
            let mut unchecked = Planner::new(model_with(n, false), kind, 0).unwrap();
            let label = format!("{name}_unchecked");
            group.bench_with_input(BenchmarkId::new(label, n), &n, |b, _| {
                b.iter_custom(|iters| cold(&mut unchecked, &obs, iters))
            });
        }
    }
    group.finish();
}

/// Episodes benchmarked per object count, cycled over.
const EPISODE_SEEDS: u64 = 4;

/// The mean decision along a whole episode (what a user of the planner sees): each
/// iteration plays one episode (seeds cycled over [`EPISODE_SEEDS`]) with a fresh memo and
/// counts only the time spent deciding, divided by the episode's decisions.
fn episodes(c: &mut Criterion) {
    let mut group = c.benchmark_group("episode");
    group.sample_size(10);
    for n in [3, 6, 10] {
        for (name, kind) in [
            ("greedy", PlannerKind::Greedy),
            (
                "lookahead_d2_b3",
                PlannerKind::Lookahead { depth: 2, beam: 3 },
            ),
        ] {
            let mut env = Task::new(model(n));
            let mut planner = Planner::new(model(n), kind, 0).unwrap();
            let mut obs = vec![0.0f32; env.obs_len()];
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for i in 0..iters {
                        env.reset(Some(i % EPISODE_SEEDS)).unwrap();
                        planner.clear_memo();
                        let (mut spent, mut decisions) = (Duration::ZERO, 0u32);
                        loop {
                            env.write_obs(&mut obs);
                            let start = Instant::now();
                            let action = planner.decide(&obs).unwrap();
                            spent += start.elapsed();
                            decisions += 1;
                            let Some(action) = action else { break };
                            let r = env.step(action as i64).unwrap();
                            if r.status != Status::Running || r.truncated {
                                break;
                            }
                        }
                        total += spent / decisions;
                    }
                    total
                })
            });
        }
    }
    group.finish();
}

fn durations(c: &mut Criterion) {
    let timing = Timing::new(Ur5::embedded(), Config::default().timing).unwrap();
    let mut cfg = Config::default().timing;
    cfg.check_collisions = false;
    let unchecked = Timing::new(Ur5::embedded(), cfg).unwrap();
    for (suffix, timing) in [("", &timing), ("_unchecked", &unchecked)] {
        c.bench_function(&format!("pick_duration{suffix}"), |b| {
            b.iter(|| black_box(timing.pick(black_box([-0.45, 0.12]), black_box([-0.32, -0.2]))))
        });
        c.bench_function(&format!("push_duration{suffix}"), |b| {
            b.iter(|| black_box(timing.push(black_box([-0.5, 0.1]), black_box([-0.3, -0.1]))))
        });
    }
    // The collision check's share of those: the whole trajectory, every configuration.
    let pick = timing.pick([-0.45, 0.12], [-0.32, -0.2]).unwrap();
    c.bench_function("pick_collision_check", |b| {
        b.iter(|| black_box(timing.check(black_box(&pick))))
    });
    let push = timing.push([-0.5, 0.1], [-0.3, -0.1]).unwrap();
    c.bench_function("push_collision_check", |b| {
        b.iter(|| black_box(timing.check(black_box(&push))))
    });
}

criterion_group!(benches, durations, steps, decisions, episodes);
criterion_main!(benches);
