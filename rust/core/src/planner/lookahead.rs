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
    ///
    /// Also returns each action's cost (indexed as the action space, infinite for invalid
    /// actions): the least cost of the search's leaves through it, where a node the beam
    /// dropped is a leaf at its cost then, but never below the winner's, which has the least.
    pub(super) fn lookahead(&mut self, depth: usize, beam: usize) -> (Option<usize>, Vec<f64>) {
        let mut costs = vec![f64::INFINITY; self.task.n_actions()];
        let root = self.task.get_state();
        let root_actions = self.valid_actions(&[ActionKind::Pick, ActionKind::Push]);
        if root_actions.is_empty() {
            return (None, costs);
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
                            children.push((first, self.task.get_state(), cost, total));
                        }
                        Status::Success => consider(&mut best, &mut costs, cost, first),
                        // Failures are never chosen while anything else is possible.
                        _ => consider(&mut best, &mut costs, cost + FAILURE_COST, first),
                    }
                }
            }
            if children.is_empty() {
                break;
            }
            children.sort_by(|a, b| a.3.total_cmp(&b.3).then(a.0.cmp(&b.0)));
            for &(first, _, _, total) in children.iter().skip(beam) {
                costs[first] = costs[first].min(total);
            }
            children.truncate(beam);
            frontier = children
                .into_iter()
                .map(|(f, s, c, _)| (Some(f), s, c))
                .collect();
        }
        for (first, state, spent) in &frontier {
            if let Some(first) = first {
                self.task.restore(state.clone());
                // An object no action can move any more (pushed against the base, say)
                // dooms the episode, however cheap the way there.
                let stranded = self.task.stranded_count() as f64 * STRANDED_COST;
                let cost = spent + estimate(&self.task) + stranded;
                consider(&mut best, &mut costs, cost, *first);
            }
        }
        self.task.restore(root);
        if let Some((least, _)) = best {
            costs.iter_mut().for_each(|c| *c = c.max(least));
        }
        (best.map(|(_, a)| a), costs)
    }
}

/// Keeps the cheapest (cost, action) in `best`, ties to the lower action, and the cheapest
/// cost per action in `costs`.
fn consider(best: &mut Option<(f64, usize)>, costs: &mut [f64], cost: f64, action: usize) {
    costs[action] = costs[action].min(cost);
    let better = match *best {
        None => true,
        Some((c, a)) => cost < c || (cost == c && action < a),
    };
    if better {
        *best = Some((cost, action));
    }
}

#[cfg(test)]
mod tests {
    use crate::planner::mcts::tests::{model, table};
    use crate::planner::{Planner, PlannerError, PlannerKind};

    fn lookahead(depth: usize, beam: usize) -> PlannerKind {
        PlannerKind::Lookahead { depth, beam }
    }

    #[test]
    fn the_chosen_action_costs_least_and_invalid_ones_are_infinite() {
        for n in [3, 6, 9] {
            let m = model(n);
            let mut planner = Planner::new(m.clone(), lookahead(2, 3), 0).unwrap();
            for seed in 0..3 {
                let (mut task, obs) = table(&m, seed);
                let (chosen, costs) = planner.decide_with_costs(&obs).unwrap();
                let chosen = chosen.unwrap();
                assert_eq!(planner.decide(&obs).unwrap(), Some(chosen));
                let masks = task.action_masks();
                assert_eq!(costs.len(), masks.len());
                for (a, (&c, &valid)) in costs.iter().zip(&masks).enumerate() {
                    assert_eq!(valid, c.is_finite(), "n {n} seed {seed} action {a}: {c}");
                    assert!(c >= costs[chosen], "n {n} seed {seed}: {a} below {chosen}");
                }
                // A pick's cost is at least its own duration: costs are times, not ranks.
                assert!(costs[chosen] > 5.0, "{costs:?}");
                let dearer = costs.iter().any(|&c| c.is_finite() && c > costs[chosen]);
                assert!(
                    dearer,
                    "n {n} seed {seed}: every valid action ties: {costs:?}"
                );
            }
        }
    }

    #[test]
    fn a_node_the_beam_drops_costs_its_estimate_then() {
        // One level deep, the kept nodes cost their estimate plus the stranded penalty and
        // the dropped ones their estimate: equal when nothing is stranded, whatever the beam.
        let m = model(5);
        let mut narrow = Planner::new(m.clone(), lookahead(1, 1), 0).unwrap();
        let mut wide = Planner::new(m.clone(), lookahead(1, 32), 0).unwrap();
        for seed in 0..4 {
            let (_, obs) = table(&m, seed);
            let a = narrow.decide_with_costs(&obs).unwrap();
            assert_eq!(a, wide.decide_with_costs(&obs).unwrap(), "seed {seed}");
        }
    }

    #[test]
    fn only_the_lookahead_has_costs() {
        let m = model(3);
        let (_, obs) = table(&m, 0);
        let mut greedy = Planner::new(m, PlannerKind::Greedy, 0).unwrap();
        assert_eq!(
            greedy.decide_with_costs(&obs),
            Err(PlannerError::NoCosts(PlannerKind::Greedy))
        );
    }
}
