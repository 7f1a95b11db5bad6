//! The paper's one-step planners: greedy on the heuristic, its time-aware variant, and the
//! pick&place and random baselines.

use super::Planner;
use crate::scene::dist;
use crate::task::{ActionKind, Outcome, Task};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Moved objects ending closer than this to the base axis are checked for reachability (m).
const STRAND_CHECK_RADIUS: f64 = 0.25;
/// Heuristic cost of an object left where the arm cannot pick it (m): more than any table.
const STRANDED_HEURISTIC: f64 = 100.0;

/// The heuristic after an outcome, the picked object counting 0 as in the paper.
///
/// Beyond the paper: an object the push leaves where the arm cannot pick it (pinned near the
/// base, say) costs [`STRANDED_HEURISTIC`], since no later action may move it either. Only
/// moved objects near the base are checked, so the cost is one IK check in rare cases.
pub(super) fn score(task: &Task, outcome: &Outcome) -> f64 {
    let scene = task.scene();
    let goal_radius = task.model().config.scene.goal_radius;
    let h: f64 = outcome
        .positions
        .iter()
        .enumerate()
        .filter(|&(i, _)| !(outcome.action.kind == ActionKind::Pick && i == outcome.action.object))
        .map(|(i, &p)| dist(p, scene.goal_of(i)))
        .sum();
    let stranded = outcome
        .moved
        .iter()
        .filter(|&&j| {
            let p = outcome.positions[j];
            let goal = scene.goal_of(j);
            dist(p, [0.0, 0.0]) < STRAND_CHECK_RADIUS
                && dist(p, goal) > goal_radius
                && task.model().timing.pick(p, goal).is_err()
        })
        .count();
    h + stranded as f64 * STRANDED_HEURISTIC
}

impl Planner {
    /// The valid action of highest `value`; ties go to the lowest action index.
    pub(super) fn best(
        &mut self,
        kinds: &[ActionKind],
        value: impl Fn(&Task, &Outcome) -> f64,
    ) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        let valid = self.valid_actions(kinds);
        for outcome in self.task.predict_all(&valid) {
            let v = value(&self.task, &outcome);
            let idx = self.index(outcome.action);
            let better = match best {
                None => true,
                Some((bi, bv)) => v > bv || (v == bv && idx < bi),
            };
            if better {
                best = Some((idx, v));
            }
        }
        best.map(|(i, _)| i)
    }

    pub(super) fn random_valid(&mut self, rng: &mut ChaCha8Rng, picks_only: bool) -> Option<usize> {
        let kinds: &[ActionKind] = if picks_only {
            &[ActionKind::Pick]
        } else {
            &[ActionKind::Pick, ActionKind::Push]
        };
        let valid = self.valid_actions(kinds);
        if valid.is_empty() {
            return None;
        }
        let a = valid[rng.random_range(0..valid.len())];
        Some(self.index(a))
    }
}
