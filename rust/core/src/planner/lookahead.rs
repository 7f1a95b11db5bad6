//! Beam lookahead over action sequences, minimising the estimated completion time.

use super::Planner;
use crate::task::{ActionKind, Status, Task};

/// Lookahead cost of ending in failure (s): more than any real completion time.
const FAILURE_COST: f64 = 1e6;
/// Lookahead cost of each object left with no valid action (s).
const STRANDED_COST: f64 = 1e4;

/// Deepest lookahead: a decision steps up to depth x beam x 2N tasks.
pub const MAX_DEPTH: usize = 6;
/// Widest lookahead beam.
pub const MAX_BEAM: usize = 32;

impl Planner {
    /// Beam search: each node is a state reached by a sequence of actions; its cost is the
    /// time spent plus an estimate of the time left (each unsorted object one pick at the
    /// root's cheapest pick duration). The first action of the cheapest node at the last
    /// level (or of a node that has finished) wins.
    pub(super) fn lookahead(&mut self, depth: usize, beam: usize) -> Option<usize> {
        let root = self.task.get_state();
        let root_actions = self.valid_actions(&[ActionKind::Pick, ActionKind::Push]);
        if root_actions.is_empty() {
            return None;
        }
        let mut pick_time = f64::INFINITY;
        for &a in &root_actions {
            if a.kind == ActionKind::Pick {
                pick_time = pick_time.min(
                    self.task
                        .plan(a)
                        .map(|p| p.duration())
                        .unwrap_or(f64::INFINITY),
                );
            }
        }
        if !pick_time.is_finite() {
            pick_time = 0.0;
        }
        let estimate = |task: &Task| (task.scene().len() - task.sorted_count()) as f64 * pick_time;
        // (first action index, state, cost so far)
        let mut frontier = vec![(None, root.clone(), 0.0)];
        let mut best: Option<(f64, usize)> = None;
        for _ in 0..depth {
            let mut children = Vec::new();
            for (first, state, spent) in &frontier {
                self.task.restore(state.clone());
                let valid = self.valid_actions(&[ActionKind::Pick, ActionKind::Push]);
                // The children's pushes simulate in parallel; each child then steps its own.
                for outcome in self.task.predict_all(&valid) {
                    self.task.restore(state.clone());
                    let idx = self.index(outcome.action);
                    let r = self.task.step_predicted(outcome);
                    let cost = spent + r.outcome.duration;
                    let first = first.unwrap_or(idx);
                    match r.status {
                        Status::Running => {
                            let total = cost + estimate(&self.task);
                            children.push((Some(first), self.task.get_state(), cost, total));
                        }
                        Status::Success => consider(&mut best, cost, first),
                        // Failures are never chosen while anything else is possible.
                        _ => consider(&mut best, cost + FAILURE_COST, first),
                    }
                }
            }
            if children.is_empty() {
                break;
            }
            children.sort_by(|a, b| a.3.total_cmp(&b.3).then(a.0.cmp(&b.0)));
            children.truncate(beam);
            frontier = children.into_iter().map(|(f, s, c, _)| (f, s, c)).collect();
        }
        for (first, state, spent) in &frontier {
            if let Some(first) = first {
                self.task.restore(state.clone());
                // An object no action can move any more (pushed against the base, say)
                // dooms the episode, however cheap the way there.
                let stranded = self.task.stranded_count() as f64 * STRANDED_COST;
                consider(&mut best, spent + estimate(&self.task) + stranded, *first);
            }
        }
        self.task.restore(root);
        best.map(|(_, a)| a)
    }
}

fn consider(best: &mut Option<(f64, usize)>, cost: f64, action: usize) {
    let better = match *best {
        None => true,
        Some((c, a)) => cost < c || (cost == c && action < a),
    };
    if better {
        *best = Some((cost, action));
    }
}
