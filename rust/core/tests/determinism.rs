//! Plans are pure functions of the state: observing a task (masks, predictions, snapshots)
//! never changes its future, single or batched, and neither does what a task remembers of
//! earlier tables.

use forearm_push_core::batch::{Autoreset, Batch};
use forearm_push_core::config::Config;
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::task::{Model, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn model() -> Arc<Model> {
    let config = Config::default();
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

/// Calls, at random, everything that reads a task without stepping it.
fn observe(task: &mut Task, rng: &mut ChaCha8Rng) {
    for _ in 0..rng.random_range(0..4) {
        match rng.random_range(0..5) {
            0 => {
                task.action_masks();
            }
            1 => {
                let a = task
                    .decode(rng.random_range(0..task.n_actions() as i64))
                    .unwrap();
                task.predict(a);
            }
            2 => {
                let snapshot = task.get_state();
                task.set_state(snapshot).unwrap();
            }
            3 => {
                task.stranded_count();
            }
            _ => {
                task.heuristic();
            }
        }
    }
}

/// Bits of everything a step reports, and of the table after it.
fn record(out: &mut Vec<u64>, task: &Task, reward: f64, ended: bool) {
    out.push(reward.to_bits());
    out.push(u64::from(ended));
    out.extend(task.scene().positions.iter().flatten().map(|v| v.to_bits()));
}

/// `steps` random actions, valid and invalid alike (most slots are empty or sorted), from
/// `seed`, resetting finished episodes; with `observer`, observed at random between steps.
fn rollout(seed: u64, steps: usize, observer: Option<u64>) -> Vec<u64> {
    let mut task = Task::new(model());
    task.reset(Some(seed)).unwrap();
    let mut actions = ChaCha8Rng::seed_from_u64(seed);
    let mut watcher = observer.map(ChaCha8Rng::seed_from_u64);
    let mut out = Vec::new();
    for _ in 0..steps {
        if let Some(w) = watcher.as_mut() {
            observe(&mut task, w);
        }
        let a = actions.random_range(0..task.n_actions() as i64);
        let r = task.step(a).unwrap();
        let ended = r.status != forearm_push_core::task::Status::Running || r.truncated;
        record(&mut out, &task, r.reward, ended);
        if ended {
            task.reset(None).unwrap();
        }
    }
    out
}

#[test]
fn masks_before_an_invalid_step_do_not_move_the_next_place_point() {
    // The case that exposed the defect: an invalid push of an empty slot, then a pick.
    let place = |masks: bool| {
        let mut task = Task::new(model());
        task.reset(Some(0)).unwrap();
        if masks {
            task.action_masks();
        }
        assert!(!task.step(19).unwrap().outcome.valid());
        assert!(task.step(1).unwrap().outcome.valid());
        task.scene().positions[1]
    };
    assert_eq!(place(true), place(false));
}

#[test]
fn observers_never_change_a_rollout() {
    for seed in 0..4 {
        let plain = rollout(seed, 80, None);
        for observer in 0..3 {
            assert_eq!(
                plain,
                rollout(seed, 80, Some(100 + observer)),
                "seed {seed}, observer {observer}"
            );
        }
    }
}

/// Batched rollouts of random actions, masks asked at random between steps.
fn batch_rollout(threads: usize, observer: Option<u64>) -> Vec<u64> {
    let n_envs = 4;
    let mut batch = Batch::new(model(), n_envs, threads, Autoreset::NextStep).unwrap();
    batch
        .reset(&(0..n_envs as u64).map(Some).collect::<Vec<_>>())
        .unwrap();
    let n_actions = batch.tasks()[0].n_actions() as i64;
    let mut actions = ChaCha8Rng::seed_from_u64(7);
    let mut watcher = observer.map(ChaCha8Rng::seed_from_u64);
    let mut out = Vec::new();
    for _ in 0..60 {
        if let Some(w) = watcher.as_mut() {
            if w.random_bool(0.5) {
                batch.masks();
            }
        }
        let a: Vec<i64> = (0..n_envs)
            .map(|_| actions.random_range(0..n_actions))
            .collect();
        batch.step(&a).unwrap();
        let b = batch.buffers();
        out.extend(b.obs.iter().map(|v| u64::from(v.to_bits())));
        out.extend(b.rewards.iter().map(|v| v.to_bits()));
        out.extend(b.terminated.iter().map(|&v| u64::from(v)));
    }
    out
}

#[test]
fn batch_masks_never_change_a_rollout() {
    let plain = batch_rollout(1, None);
    assert_eq!(plain, batch_rollout(2, Some(1)));
    assert_eq!(plain, batch_rollout(1, Some(2)));
}

/// Masks and steps of random valid actions, Sort-v0 or Sort-v1 at n = 6, with the arm
/// timings and plans of earlier tables remembered or forgotten before every call.
fn valid_rollout(v1: bool, seed: u64, forget: bool) -> Vec<u64> {
    let mut config = if v1 {
        Config::from_toml_str(include_str!("../../../configs/v1.toml")).unwrap()
    } else {
        Config::default()
    };
    config.scene.n_objects = [6, 6];
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    let mut task = Task::new(Arc::new(Model { config, timing }));
    task.reset(Some(seed)).unwrap();
    let mut actions = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for _ in 0..12 {
        if forget {
            task.clear_arm_memo();
        }
        let masks = task.action_masks();
        out.extend(masks.iter().map(|&m| u64::from(m)));
        let valid: Vec<usize> = (0..masks.len()).filter(|&i| masks[i]).collect();
        if valid.is_empty() {
            break;
        }
        if forget {
            task.clear_arm_memo();
        }
        let r = task
            .step(valid[actions.random_range(0..valid.len())] as i64)
            .unwrap();
        let ended = r.status != forearm_push_core::task::Status::Running || r.truncated;
        record(&mut out, &task, r.reward, ended);
        if ended {
            break;
        }
    }
    out
}

#[test]
fn the_arm_memo_never_changes_masks_or_steps() {
    for v1 in [false, true] {
        for seed in 0..2 {
            assert_eq!(
                valid_rollout(v1, seed, false),
                valid_rollout(v1, seed, true),
                "v1 {v1}, seed {seed}"
            );
        }
    }
}
