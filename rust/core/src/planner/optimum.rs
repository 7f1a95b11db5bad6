//! The best plan of an episode over sequences of valid actions, by depth-first branch and
//! bound on the deterministic task: a measurement of how much any planner over the
//! high-level actions could gain, not a policy.
//!
//! The search steps the task it is given, so its model is that task's: the table, its
//! episode seed (which fixes every pick's place point, drawn per valid step and object)
//! and its engine. On a task that executes in 2D it is the episode's own model, and the
//! optimum over its action sequences is exact; the place points are not searched, they are
//! what the seed draws. A plan's cost is its time plus the failure penalty if it fails
//! (as MCTS counts it). Plans must end within `task.max_steps` steps, where the env
//! truncates.
//!
//! Children are tried cheapest first by the cost so far plus finishing by pick&place from
//! there (MCTS's estimate), so a good plan is found early. A child is pruned when its
//! lower bound, the cost so far plus its cheapest valid action's duration (any plan from a
//! running state takes one of them next), is no better than the best plan found. The
//! search is exhaustive (`closed`) unless the node budget runs out; then the best plan is
//! an upper bound and the least lower bound of the children left is a lower bound.

use super::mcts::pick_finish;
use crate::task::{Action, ActionKind, Status, Task};

/// Most nodes one search may expand.
pub const MAX_OPTIMUM_NODES: usize = 100_000_000;

/// Why an optimum search could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimumError {
    /// The node budget is zero or too large.
    #[error("max_nodes = {value} is out of range: in [1, {max}]", max = MAX_OPTIMUM_NODES)]
    Nodes {
        /// The value given.
        value: usize,
    },
    /// The episode has ended: there is nothing to plan.
    #[error("the episode has ended: there is no plan to search")]
    EpisodeOver,
}

/// What a search found.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// The best plan's action indices (pick i at i, push i at N + i), from the task's state;
    /// empty if none was found (none ends within the step limit, or the budget ran out
    /// first).
    pub plan: Vec<usize>,
    /// Its cost from the task's state (s): time, plus the failure penalty if it fails;
    /// infinite if none was found.
    pub cost: f64,
    /// How its episode ends (`Running` if none was found).
    pub status: Status,
    /// No plan from the task's state costs less (s): `cost` when `closed`.
    pub lower_bound: f64,
    /// Every plan was accounted for, so `cost` is the optimum.
    pub closed: bool,
    /// Nodes expanded (states whose valid actions were all stepped).
    pub nodes: usize,
}

/// The best plan from `task`'s state within `max_nodes` expanded nodes; the task is left as
/// it was (its push memo aside, which changes no outcome).
pub fn optimum(task: &mut Task, max_nodes: usize) -> Result<Optimum, OptimumError> {
    if !(1..=MAX_OPTIMUM_NODES).contains(&max_nodes) {
        return Err(OptimumError::Nodes { value: max_nodes });
    }
    if task.status() != Status::Running {
        return Err(OptimumError::EpisodeOver);
    }
    let root = task.get_state();
    let mut search = Search {
        task,
        max_nodes,
        nodes: 0,
        path: Vec::new(),
        best: None,
        open: f64::INFINITY,
    };
    search.expand(0.0);
    let (open, nodes, best) = (search.open, search.nodes, search.best);
    task.restore(root);
    let (plan, cost, status) = best.unwrap_or((Vec::new(), f64::INFINITY, Status::Running));
    Ok(Optimum {
        plan,
        cost,
        status,
        lower_bound: open.min(cost),
        closed: open == f64::INFINITY,
        nodes,
    })
}

/// A child of an expanded node, stepped.
struct Child {
    action: usize,
    /// Cost from the root (s).
    spent: f64,
    /// `spent` plus the cheapest valid action's duration: no plan through it costs less.
    bound: f64,
    /// `spent` plus finishing by pick&place: the order children are tried in.
    estimate: f64,
    state: crate::task::TaskState,
}

struct Search<'a> {
    task: &'a mut Task,
    max_nodes: usize,
    nodes: usize,
    /// Actions from the root to the node being expanded.
    path: Vec<usize>,
    /// The best plan found: its actions, cost and end.
    best: Option<(Vec<usize>, f64, Status)>,
    /// Least lower bound of the children the budget left unexpanded (s).
    open: f64,
}

impl Search<'_> {
    fn best_cost(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |b| b.1)
    }

    /// Steps every valid action of the task's (running) state, `spent` seconds from the
    /// root, records the plans that end, and searches the children that may beat the best.
    fn expand(&mut self, spent: f64) {
        self.nodes += 1;
        let state = self.task.get_state();
        let masks = self.task.action_masks();
        let mut children = Vec::new();
        for action in (0..masks.len()).filter(|&a| masks[a]) {
            self.task.restore(state.clone());
            let r = self
                .task
                .step(action as i64)
                .expect("a valid action of a running state steps");
            let cost = spent + r.outcome.duration + r.penalty;
            if r.status != Status::Running {
                if cost < self.best_cost() {
                    let mut plan = self.path.clone();
                    plan.push(action);
                    self.best = Some((plan, cost, r.status));
                }
            } else if !r.truncated {
                children.push(Child {
                    action,
                    spent: cost,
                    bound: cost + cheapest_action(self.task),
                    estimate: cost + pick_finish(self.task),
                    state: self.task.get_state(),
                });
            }
        }
        children.sort_by(|a, b| a.estimate.total_cmp(&b.estimate));
        for child in children {
            if child.bound >= self.best_cost() {
                continue;
            }
            if self.nodes >= self.max_nodes {
                self.open = self.open.min(child.bound);
                continue;
            }
            self.task.restore(child.state);
            self.path.push(child.action);
            self.expand(child.spent);
            self.path.pop();
        }
    }
}

/// The shortest duration of a valid action in the task's state (s; infinite if none).
fn cheapest_action(task: &mut Task) -> f64 {
    let mut cheapest = f64::INFINITY;
    for object in 0..task.scene().len() {
        for kind in [ActionKind::Pick, ActionKind::Push] {
            if let Ok(p) = task.plan(Action { kind, object }) {
                cheapest = cheapest.min(p.duration());
            }
        }
    }
    cheapest
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::mcts::tests::{mcts, model, table};
    use crate::planner::{PickOrder, Planner, PlannerKind};

    /// Every sequence of valid actions from the task's state up to `depth` actions, stepped
    /// one by one: the least cost of those that end the episode, and the least cost so far
    /// of those still running after `depth` actions.
    fn enumerate(task: &mut Task, spent: f64, depth: usize) -> (f64, f64) {
        if depth == 0 {
            return (f64::INFINITY, spent);
        }
        let state = task.get_state();
        let (mut ended, mut running) = (f64::INFINITY, f64::INFINITY);
        for a in 0..task.n_actions() {
            task.restore(state.clone());
            if !task.action_masks()[a] {
                continue;
            }
            let r = task.step(a as i64).unwrap();
            let cost = spent + r.outcome.duration + r.penalty;
            if r.status == Status::Running {
                let (e, u) = enumerate(task, cost, depth - 1);
                ended = ended.min(e);
                running = running.min(u);
            } else {
                ended = ended.min(cost);
            }
        }
        task.restore(state);
        (ended, running)
    }

    /// The cost of the episode `kind` plays from the task's state (left as it was).
    fn play(task: &mut Task, kind: PlannerKind) -> f64 {
        let start = task.get_state();
        let mut planner = Planner::new(task.model().clone(), kind, 7).unwrap();
        let mut obs = vec![0.0; task.obs_len()];
        let mut cost = 0.0;
        loop {
            task.write_obs(&mut obs);
            let a = planner.decide(&obs).unwrap().unwrap();
            let r = task.step(a as i64).unwrap();
            cost += r.outcome.duration + r.penalty;
            if r.status != Status::Running {
                break;
            }
        }
        task.restore(start);
        cost
    }

    #[test]
    fn equals_the_brute_force_optimum() {
        let tables = (0..4).map(|s| (2, s, 5)).chain((0..8).map(|s| (3, s, 4)));
        for (n, seed, depth) in tables.chain((0..3).map(|s| (4, s, 4))) {
            let (mut task, _) = table(&model(n), seed);
            let found = optimum(&mut task, MAX_OPTIMUM_NODES).unwrap();
            assert!(found.closed, "n = {n}, seed {seed}: not closed");
            assert_eq!(found.lower_bound, found.cost);
            let (ended, running) = enumerate(&mut task, 0.0, depth);
            // Every longer plan already costs more than the best: the enumeration is complete.
            assert!(
                running > ended,
                "n = {n}, seed {seed}: depth {depth} is too shallow"
            );
            assert_eq!(found.cost, ended, "n = {n}, seed {seed}");
            assert!(found.plan.len() <= depth);
        }
    }

    #[test]
    fn its_plan_replays_at_its_cost_and_no_planner_beats_it() {
        for seed in 0..3 {
            let (mut task, _) = table(&model(3), 10 + seed);
            let before = task.get_state().to_bytes();
            let found = optimum(&mut task, MAX_OPTIMUM_NODES).unwrap();
            assert_eq!(task.get_state().to_bytes(), before, "the task changed");
            assert_eq!(found.status, Status::Success);
            for kind in [
                PlannerKind::PickPlace(PickOrder::Random),
                PlannerKind::Greedy,
                PlannerKind::Lookahead { depth: 2, beam: 3 },
                mcts(50),
            ] {
                let cost = play(&mut task, kind);
                assert!(cost >= found.cost, "seed {seed}: {kind:?} took {cost} s");
            }
            let mut elapsed = 0.0;
            for (k, &a) in found.plan.iter().enumerate() {
                let r = task.step(a as i64).unwrap();
                elapsed += r.outcome.duration;
                let last = k + 1 == found.plan.len();
                assert_eq!(r.status == Status::Success, last, "seed {seed}: step {k}");
            }
            assert_eq!(elapsed, found.cost, "seed {seed}");
        }
    }

    #[test]
    fn a_spent_budget_brackets_the_optimum() {
        let (mut task, _) = table(&model(6), 4);
        let exact = optimum(&mut task, MAX_OPTIMUM_NODES).unwrap();
        assert!(exact.nodes > 2, "{exact:?}");
        let cut = optimum(&mut task, 2).unwrap();
        assert_eq!(cut.nodes, 2);
        assert!(!cut.closed);
        assert!(
            cut.lower_bound < exact.cost && exact.cost <= cut.cost,
            "{cut:?}"
        );
    }

    #[test]
    fn bad_budgets_and_ended_episodes_are_refused() {
        let (mut task, _) = table(&model(2), 0);
        for value in [0, MAX_OPTIMUM_NODES + 1] {
            let e = optimum(&mut task, value).unwrap_err();
            assert_eq!(e, OptimumError::Nodes { value });
            assert!(
                e.to_string().contains(&format!("max_nodes = {value}")),
                "{e}"
            );
        }
        let found = optimum(&mut task, MAX_OPTIMUM_NODES).unwrap();
        for &a in &found.plan {
            task.step(a as i64).unwrap();
        }
        assert_eq!(optimum(&mut task, 1), Err(OptimumError::EpisodeOver));
    }
}
