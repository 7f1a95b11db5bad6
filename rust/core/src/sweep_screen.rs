//! The sweep-pose search's 3D screen: how often a candidate pose's pushes, executed by the
//! arm in the 3D engine, topple an object or drop one off the table.
//!
//! The kinematic search ([`crate::robot::sweep_search`]) measures how much of the arm a pose
//! puts into the objects' height band; it cannot see that a link which meets a cylinder
//! above its tipping height (radius over table friction) tips it over instead of sliding it. The
//! screen executes every valid push of a few reset scenes under the candidate's pose (the
//! arm's footprint, `push.model = "arm"`) in [`crate::physics3d`] and counts the pushes that
//! left an object toppled or fallen.

use crate::config::{Config, PushModel};
use crate::physics3d::Spatial;
use crate::robot::sweep_search::Candidate;
use crate::robot::timing::{Timing, TimingError};
use crate::robot::Ur5;
use crate::task::{Action, ActionKind, Model, Plan, Task, TaskError};
use rayon::prelude::*;
use std::sync::Arc;

/// A candidate's pushes in 3D.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Screen {
    /// Valid pushes executed (each from its scene's reset state).
    pub pushes: usize,
    /// Pushes after which an object stood tilted past `physics3d.topple_angle`.
    pub toppled: usize,
    /// Pushes after which an object had fallen off the table.
    pub fallen: usize,
    /// Pushes after which an object had toppled or fallen (a push can do both).
    pub failed: usize,
}

impl Screen {
    /// The fraction of the pushes that toppled or dropped an object; `None` with no push
    /// (a pose that touches nothing has no valid push to judge it by).
    pub fn failure_rate(&self) -> Option<f64> {
        (self.pushes > 0).then(|| self.failed as f64 / self.pushes as f64)
    }
}

/// Why the screen could not run.
#[derive(Debug, thiserror::Error)]
pub enum ScreenError {
    /// The candidate's timing settings are refused.
    #[error(transparent)]
    Timing(#[from] TimingError),
    /// A scene could not be reset.
    #[error(transparent)]
    Task(#[from] TaskError),
}

/// Screens every candidate (in parallel; the order of `candidates` is kept) on the reset
/// scenes of seeds `0..scenes` of `config`, with `robot` and `config`'s scene and physics.
pub fn screen(
    config: &Config,
    robot: &Ur5,
    candidates: &[Candidate],
    scenes: u64,
) -> Result<Vec<Screen>, ScreenError> {
    crate::pool::install(|| {
        candidates
            .par_iter()
            .map(|&c| screen_one(config, robot, c, scenes))
            .collect()
    })
}

fn screen_one(
    config: &Config,
    robot: &Ur5,
    candidate: Candidate,
    scenes: u64,
) -> Result<Screen, ScreenError> {
    let mut config = config.clone();
    config.push.model = PushModel::Arm;
    config.timing.push_height = candidate.push_height;
    config.timing.sweep_roll = candidate.roll;
    config.timing.sweep_tilt = candidate.tilt;
    let timing = Timing::new(robot.clone(), config.timing.clone())?;
    let mut engine = Spatial::new(&config, robot);
    let mut task = Task::new(Arc::new(Model { config, timing }));
    let mut out = Vec::new();
    let mut score = Screen::default();
    for seed in 0..scenes {
        task.reset(Some(seed))?;
        for object in 0..task.scene().len() {
            let action = Action {
                kind: ActionKind::Push,
                object,
            };
            let Ok(Plan::Push { timing, .. }) = task.plan(action) else {
                continue;
            };
            let report = engine.run(&task.scene().positions, &timing, None, &mut out);
            score.pushes += 1;
            let toppled = !report.toppled.is_empty();
            let fallen = !report.fallen.is_empty();
            score.toppled += toppled as usize;
            score.fallen += fallen as usize;
            score.failed += (toppled || fallen) as usize;
        }
    }
    Ok(score)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn screened(c: Candidate) -> Screen {
        let config = Config::from_toml_str("[scene]\nn_objects = [6, 6]\n").unwrap();
        let robot = Ur5::from_config(&config.robot).unwrap();
        screen(&config, &robot, &[c], 2).unwrap()[0]
    }

    #[test]
    fn the_upright_wrist_pushes_without_toppling_and_the_slanted_forearm_topples() {
        let upright = screened(Candidate {
            push_height: 0.07,
            roll: 0.0,
            tilt: 0.0,
        });
        assert!(upright.pushes >= 8, "{upright:?}");
        assert_eq!(upright.failure_rate(), Some(0.0), "{upright:?}");
        // Tool 3 cm up, rolled -135 and tilted 60 degrees: the forearm in the band.
        let slanted = screened(Candidate {
            push_height: 0.03,
            roll: -135f64.to_radians(),
            tilt: 60f64.to_radians(),
        });
        assert!(slanted.pushes >= 8, "{slanted:?}");
        assert!(slanted.failure_rate() > Some(0.2), "{slanted:?}");
        assert!(slanted.toppled > 0, "{slanted:?}");
    }
}
