//! A batch call that fails leaves every env and every buffer as it was: here autoresets fail
//! (a quarter of the sampled tables cannot hold their objects) after other envs have stepped.

use forearm_push_core::batch::{Autoreset, Batch, BatchError};
use forearm_push_core::config::Config;
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::SceneError;
use forearm_push_core::task::{Model, TaskError};
use std::sync::Arc;

/// Every step ends its episode, and many resets find no table.
fn model() -> Arc<Model> {
    let config = Config::from_toml_str(
        "[scene]\nmax_objects = 12\nn_objects = [3, 10]\nobject_radius = 0.09\n\
         [task]\nmax_steps = 1\nobs_mode = \"state+pixels\"\n",
    )
    .unwrap();
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

/// Everything a failed call must leave untouched.
fn snapshot(
    batch: &Batch,
) -> (
    Vec<Vec<u8>>,
    forearm_push_core::batch::Buffers,
    Vec<u8>,
    Vec<u8>,
) {
    let states = batch
        .tasks()
        .iter()
        .map(|t| t.get_state().to_bytes())
        .collect();
    let (mut pixels, mut finals) = (Vec::new(), Vec::new());
    assert!(batch.write_pixels(false, &mut pixels));
    batch.write_pixels(true, &mut finals);
    (states, batch.buffers().clone(), pixels, finals)
}

fn sampling_failed(e: &BatchError) -> bool {
    matches!(
        e,
        BatchError::Env {
            error: TaskError::Scene(SceneError::SamplingFailed(_)),
            ..
        }
    )
}

/// Resets env i with seed `base + i`, moving `base` on until every env finds a table.
fn reset_from(batch: &mut Batch, base: &mut u64) {
    let n = batch.len() as u64;
    while batch
        .reset(&(0..n).map(|i| Some(*base + i)).collect::<Vec<_>>())
        .is_err()
    {
        *base += n;
    }
}

fn failed_calls_change_nothing(autoreset: Autoreset) {
    let n_envs = 3;
    let mut batch = Batch::new(model(), n_envs, 2, autoreset).unwrap();
    let mut base = 0;
    reset_from(&mut batch, &mut base);
    let (mut failures, mut steps) = (0, 0);
    for _ in 0..16 {
        let before = snapshot(&batch);
        match batch.step(&vec![0; n_envs]) {
            Ok(()) => steps += 1,
            Err(e) => {
                assert!(sampling_failed(&e), "{e}");
                failures += 1;
                assert!(
                    snapshot(&batch) == before,
                    "a failed step changed something"
                );
                // The same call fails the same way: the failing env's stream was rolled back.
                assert_eq!(batch.step(&vec![0; n_envs]).unwrap_err(), e);
                assert!(snapshot(&batch) == before);
                let before = snapshot(&batch);
                let seeds = vec![None; n_envs];
                if let Err(e) = batch.reset(&seeds) {
                    assert!(sampling_failed(&e), "{e}");
                    assert!(
                        snapshot(&batch) == before,
                        "a failed reset changed something"
                    );
                }
                base += 100;
                reset_from(&mut batch, &mut base);
            }
        }
    }
    assert!(
        failures >= 2 && steps >= 2,
        "{failures} failures, {steps} steps"
    );
}

#[test]
fn a_failed_next_step_autoreset_changes_nothing() {
    failed_calls_change_nothing(Autoreset::NextStep);
}

#[test]
fn a_failed_same_step_autoreset_changes_nothing() {
    failed_calls_change_nothing(Autoreset::SameStep);
}
