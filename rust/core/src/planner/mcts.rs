//! Monte Carlo tree search (PUCT) over the high-level actions, minimising the completion time.
//!
//! Each node is a snapshot of the planner's task after a sequence of valid actions; its edges
//! are the node's valid actions. A simulation descends by the PUCT rule, expands one new
//! child by stepping its action, evaluates it, and backs the result up. A node's value is
//! the time spent from the root plus an estimate of the time left: by default the cost of
//! finishing by pick&place from there (each unsorted object's pick as planned at the node; the
//! picks that follow draw their place points afresh, so it estimates a plan's cost rather
//! than bounding it), or what an [`Evaluator`] says. Terminal nodes are
//! exact: success costs the time spent, failure also its failure penalty
//! (`task.failure_penalty`, as the env charges it).
//!
//! The model is deterministic, so every backed-up value is the cost of a plan the search
//! could follow: a node keeps the best (lowest) one found below it, and PUCT ranks children
//! by that, normalised between the cost of finishing by pick&place from the root (0) and
//! the best plan found (1). A subtree whose leaves are all terminal is closed and never
//! visited again, and the search stops early once the whole tree is (pushes can undo each
//! other, so on most tables it never is).
//! The decision is the root child of the best plan (ties: more visits, then the node's
//! shuffled order). Ties in selection go to a per-node order shuffled by the decision's
//! generator, so the search is a pure function of (seed, observation).

use super::greedy::score;
use super::Planner;
use crate::task::{ActionKind, Status, Task, TaskState};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Most simulations per decision: minutes of search at n = 10.
pub const MAX_SIMULATIONS: usize = 100_000;

/// Longest greedy rollout from a leaf (steps): more than any episode of greedy needs.
pub const MAX_ROLLOUT: usize = 64;

/// Normalised value below which a plan counts no worse (failures, say), so one disaster does
/// not squash the spread of the others.
const VALUE_FLOOR: f64 = -1.0;

/// Smallest normalisation span, as a share of the pick&place cost from the root: before the
/// search finds anything better than pick&place, values still spread.
const MIN_SPAN: f64 = 0.05;

/// Search parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MctsParams {
    /// Simulations per decision, each expanding one node (in `1..=MAX_SIMULATIONS`).
    pub simulations: usize,
    /// PUCT exploration constant `c` on normalised values (finite, >= 0).
    pub exploration: f64,
    /// First-play urgency: an unvisited child is valued as its parent's best minus this
    /// (normalised; finite, >= 0). Larger values search deeper before wider.
    pub fpu_reduction: f64,
    /// Steps of the paper's greedy planner run from each new node before finishing by
    /// pick&place, to value it (0: pick&place alone; at most [`MAX_ROLLOUT`]).
    pub rollout: usize,
}

impl Default for MctsParams {
    fn default() -> MctsParams {
        MctsParams {
            simulations: 100,
            exploration: 4.0,
            fpu_reduction: 0.25,
            rollout: 0,
        }
    }
}

/// What guides the search at a new node: a prior over its valid actions and, optionally,
/// an estimate of the seconds left. The hook for a learned model (PUCT's policy and value
/// heads); it must be deterministic for decisions to stay pure, and `Sync` so planners can
/// live in a shared binding object.
pub trait Evaluator: Send + Sync {
    /// Writes a non-negative weight per valid action (`valid[k]` is an action index, pick i
    /// at i, push i at N + i; weights are normalised by the search, all zeros means uniform)
    /// into `priors`, and returns the seconds it estimates finishing takes from `task`'s
    /// state, or `None` for the built-in pick&place estimate. `task` is the node's state
    /// (`Task::write_obs` gives its observation); leave it as it is.
    fn evaluate(&mut self, task: &Task, valid: &[usize], priors: &mut [f64]) -> Option<f64>;
}

/// The default guide: a uniform prior and the pick&place estimate.
#[derive(Debug, Clone, Copy, Default)]
pub struct Uniform;

impl Evaluator for Uniform {
    fn evaluate(&mut self, _: &Task, _: &[usize], priors: &mut [f64]) -> Option<f64> {
        priors.fill(1.0);
        None
    }
}

struct Node {
    /// The state after the action (with its plans cached); `None` when terminal.
    state: Option<TaskState>,
    /// Seconds from the root to here, failure penalty included.
    spent: f64,
    /// Valid actions, in the node's tie-break order.
    actions: Vec<usize>,
    /// Normalised prior per action.
    priors: Vec<f64>,
    children: Vec<Option<usize>>,
    visits: u32,
    /// Lowest plan cost found through this node (s).
    best: f64,
    /// Every leaf below is terminal: nothing left to search.
    closed: bool,
}

/// The search of one decision.
struct Search<'a> {
    planner: &'a mut Planner,
    evaluator: &'a mut dyn Evaluator,
    params: MctsParams,
    rng: ChaCha8Rng,
    nodes: Vec<Node>,
    /// The root's estimate of the time left (s; by default finishing by pick&place):
    /// normalised value 0.
    reference: f64,
    /// Lowest plan cost found (s): normalised value 1.
    best: f64,
}

impl Planner {
    /// The first action of the best plan MCTS finds from the loaded observation, or `None`
    /// when no action is valid.
    pub(super) fn mcts(
        &mut self,
        params: MctsParams,
        evaluator: &mut dyn Evaluator,
        rng: ChaCha8Rng,
    ) -> Option<usize> {
        let root_state = self.task.get_state();
        let mut search = Search {
            planner: self,
            evaluator,
            params,
            rng,
            nodes: Vec::new(),
            reference: 0.0,
            best: f64::INFINITY,
        };
        let choice = search.run();
        self.task.restore(root_state);
        choice
    }
}

impl Search<'_> {
    fn run(&mut self) -> Option<usize> {
        let (root, estimate) = self.open(0.0);
        if self.nodes[root].actions.is_empty() {
            return None;
        }
        self.reference = estimate;
        self.best = estimate;
        if self.nodes[root].actions.len() == 1 {
            return Some(self.nodes[root].actions[0]);
        }
        for _ in 0..self.params.simulations {
            if self.nodes[root].closed || !self.simulate(root) {
                break;
            }
        }
        let node = &self.nodes[root];
        let mut choice: Option<(f64, u32, usize)> = None;
        for (k, child) in node.children.iter().enumerate() {
            let Some(c) = *child else { continue };
            let (best, visits) = (self.nodes[c].best, self.nodes[c].visits);
            let better = match choice {
                None => true,
                Some((b, v, _)) => best < b || (best == b && visits > v),
            };
            if better {
                choice = Some((best, visits, k));
            }
        }
        choice.map(|(_, _, k)| node.actions[k])
    }

    /// A node for the task's current (running) state, `spent` seconds from the root, with
    /// its valid actions, priors and estimate of the time left.
    fn open(&mut self, spent: f64) -> (usize, f64) {
        let valid = self
            .planner
            .valid_actions(&[ActionKind::Pick, ActionKind::Push]);
        let mut actions: Vec<usize> = valid.into_iter().map(|a| self.planner.index(a)).collect();
        actions.shuffle(&mut self.rng);
        let task = &mut self.planner.task;
        let mut priors = vec![0.0; actions.len()];
        let value = self.evaluator.evaluate(task, &actions, &mut priors);
        normalise(&mut priors);
        let state = task.get_state();
        let estimate = match value.filter(|v| v.is_finite()) {
            Some(v) => v,
            None => {
                let finish = pick_finish(task);
                let rolled = self.rollout();
                finish.min(rolled)
            }
        };
        let k = actions.len();
        self.nodes.push(Node {
            state: Some(state),
            spent,
            actions,
            priors,
            children: vec![None; k],
            visits: 0,
            best: spent + estimate,
            closed: k == 0,
        });
        (self.nodes.len() - 1, estimate)
    }

    /// Seconds to finish from the task's state by the paper's greedy for up to
    /// `rollout` steps, then by pick&place; leaves the task wherever the rollout ended.
    fn rollout(&mut self) -> f64 {
        let mut cost = 0.0;
        for _ in 0..self.params.rollout {
            let Some(a) = self
                .planner
                .best(&[ActionKind::Pick, ActionKind::Push], |t, o| -score(t, o))
            else {
                break;
            };
            let r = self
                .planner
                .task
                .step(a as i64)
                .expect("a valid action of a running state steps");
            cost += r.outcome.duration + r.penalty;
            if r.status != Status::Running {
                return cost;
            }
        }
        cost + pick_finish(&mut self.planner.task)
    }

    /// The normalised value of a plan costing `cost`.
    fn value(&self, cost: f64) -> f64 {
        let span = (self.reference - self.best).max(MIN_SPAN * self.reference.max(1e-9));
        ((self.reference - cost) / span).max(VALUE_FLOOR)
    }

    /// One simulation from `root`: false when nothing is left to expand.
    fn simulate(&mut self, root: usize) -> bool {
        'descend: loop {
            if self.nodes[root].closed {
                return false;
            }
            let mut path = vec![root];
            let mut node = root;
            let leaf_cost = loop {
                let Some(k) = self.select(node) else {
                    // Every child is closed, so this node is too: descend again. Each
                    // retry closes a node, so the loop ends.
                    self.nodes[node].closed = true;
                    continue 'descend;
                };
                match self.nodes[node].children[k] {
                    Some(child) => {
                        node = child;
                        path.push(node);
                    }
                    None => {
                        let (child, cost) = self.expand(node, k);
                        path.push(child);
                        break cost;
                    }
                }
            };
            self.best = self.best.min(leaf_cost);
            let mut closing = true;
            for &i in path.iter().rev() {
                let all_closed = closing
                    && self.nodes[i]
                        .children
                        .iter()
                        .all(|c| c.is_some_and(|c| self.nodes[c].closed));
                let n = &mut self.nodes[i];
                n.visits += 1;
                n.best = n.best.min(leaf_cost);
                // Finished subtrees close bottom-up.
                closing = n.closed || all_closed;
                n.closed = closing;
            }
            return true;
        }
    }

    /// The child slot PUCT picks at `node`, skipping closed subtrees; ties go to the lowest
    /// slot (the node's shuffled order).
    fn select(&self, node: usize) -> Option<usize> {
        let n = &self.nodes[node];
        let sqrt_visits = f64::from(n.visits).sqrt();
        let first_play = self.value(n.best) - self.params.fpu_reduction;
        let mut best: Option<(f64, usize)> = None;
        for (k, child) in n.children.iter().enumerate() {
            let (q, visits) = match *child {
                Some(c) if self.nodes[c].closed => continue,
                Some(c) => (self.value(self.nodes[c].best), self.nodes[c].visits),
                None => (first_play, 0),
            };
            let score =
                q + self.params.exploration * n.priors[k] * sqrt_visits / f64::from(1 + visits);
            if best.is_none_or(|(s, _)| score > s) {
                best = Some((score, k));
            }
        }
        best.map(|(_, k)| k)
    }

    /// Steps action slot `k` of `node` and adds the child: its id and the cost of the plan
    /// through it (time spent plus the estimate left).
    fn expand(&mut self, node: usize, k: usize) -> (usize, f64) {
        let parent = &self.nodes[node];
        let action = parent.actions[k];
        let spent = parent.spent;
        let state = parent.state.clone().expect("an expanded node is running");
        let task = &mut self.planner.task;
        task.restore(state);
        let r = task
            .step(action as i64)
            .expect("a valid action of a running state steps");
        let spent = spent + r.outcome.duration + r.penalty;
        let (child, cost) = if r.status == Status::Running {
            let (child, estimate) = self.open(spent);
            (child, spent + estimate)
        } else {
            self.nodes.push(Node {
                state: None,
                spent,
                actions: Vec::new(),
                priors: Vec::new(),
                children: Vec::new(),
                visits: 0,
                best: spent,
                closed: true,
            });
            (self.nodes.len() - 1, spent)
        };
        self.nodes[node].children[k] = Some(child);
        (child, cost)
    }
}

/// Seconds to finish the task by pick&place from its state: each unsorted object's pick as
/// planned in this state (an estimate: executed one after another, each pick draws its place
/// point afresh). An object that cannot be picked now (its
/// goal crowded, say) costs the bound on any pick, and one no action moves at all is as good
/// as failed and also costs its failure penalty.
pub(super) fn pick_finish(task: &mut Task) -> f64 {
    let mut finish = 0.0;
    for i in 0..task.scene().len() {
        if task.is_sorted(i) {
            continue;
        }
        match task.plan(pick(i)) {
            Ok(p) => finish += p.duration(),
            Err(_) => {
                finish += task.model().timing.pick_time_bound();
                if task.plan(push(i)).is_err() {
                    finish += task.failure_penalty_per_object();
                }
            }
        }
    }
    finish
}

fn pick(object: usize) -> crate::task::Action {
    crate::task::Action {
        kind: ActionKind::Pick,
        object,
    }
}

fn push(object: usize) -> crate::task::Action {
    crate::task::Action {
        kind: ActionKind::Push,
        object,
    }
}

/// Scales weights to sum 1; negative or non-finite weights count 0, and no weight at all
/// means uniform.
fn normalise(priors: &mut [f64]) {
    for p in priors.iter_mut() {
        if !(p.is_finite() && *p > 0.0) {
            *p = 0.0;
        }
    }
    let total: f64 = priors.iter().sum();
    if total > 0.0 && total.is_finite() {
        priors.iter_mut().for_each(|p| *p /= total);
    } else {
        let k = priors.len().max(1) as f64;
        priors.fill(1.0 / k);
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::config::Config;
    use crate::planner::{PlannerError, PlannerKind};
    use crate::robot::timing::Timing;
    use crate::robot::Ur5;
    use crate::task::Model;
    use rayon::prelude::*;
    use std::sync::Arc;

    /// The default model at `n` objects.
    pub(in crate::planner) fn model(n: usize) -> Arc<Model> {
        let mut config = Config::default();
        config.scene.n_objects = [n, n];
        let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
        Arc::new(Model { config, timing })
    }

    /// MCTS at `simulations` per decision, the other parameters their defaults.
    pub(in crate::planner) fn mcts(simulations: usize) -> PlannerKind {
        PlannerKind::Mcts(MctsParams {
            simulations,
            ..MctsParams::default()
        })
    }

    /// A task reset with `seed` and its observation.
    pub(in crate::planner) fn table(model: &Arc<Model>, seed: u64) -> (Task, Vec<f32>) {
        let mut task = Task::new(model.clone());
        task.reset(Some(seed)).unwrap();
        let mut obs = vec![0.0; task.obs_len()];
        task.write_obs(&mut obs);
        (task, obs)
    }

    #[test]
    fn no_planner_searches_a_finished_table() {
        let m = model(4);
        let (_, obs) = table(&m, 0);
        // Object 0 off the table, as in the last observation of a "fallen" episode.
        let mut fallen = obs.clone();
        fallen[0] = -1.5;
        let kinds = [
            mcts(10),
            PlannerKind::Greedy,
            PlannerKind::Lookahead { depth: 2, beam: 3 },
            PlannerKind::Random,
        ];
        for kind in kinds {
            let mut planner = Planner::new(m.clone(), kind, 0).unwrap();
            assert_eq!(planner.decide(&fallen).unwrap(), None, "{kind:?}");
            assert!(planner.decide(&obs).unwrap().is_some(), "{kind:?}");
        }
        let mut lookahead =
            Planner::new(m, PlannerKind::Lookahead { depth: 2, beam: 3 }, 0).unwrap();
        let (action, costs) = lookahead.decide_with_costs(&fallen).unwrap();
        assert_eq!(action, None);
        assert!(costs.iter().all(|c| c.is_infinite()));
    }

    #[test]
    fn decisions_are_valid_pure_and_seeded() {
        let m = model(6);
        let mut planner = Planner::new(m.clone(), mcts(40), 3).unwrap();
        for seed in 0..4 {
            let (mut task, obs) = table(&m, seed);
            let before = task.get_state().to_bytes();
            let a = planner.decide(&obs).unwrap().unwrap();
            assert!(task.action_masks()[a], "seed {seed}: masked action {a}");
            assert_eq!(task.get_state().to_bytes(), before);
            // A fresh planner of the same seed, and this one after other decisions, agree.
            let mut fresh = Planner::new(m.clone(), mcts(40), 3).unwrap();
            assert_eq!(fresh.decide(&obs).unwrap(), Some(a));
            assert_eq!(planner.decide(&obs).unwrap(), Some(a));
        }
    }

    #[test]
    fn parallel_decisions_match_sequential_ones() {
        let m = model(8);
        let observations: Vec<Vec<f32>> = (0..6).map(|s| table(&m, s).1).collect();
        let mut one = Planner::new(m.clone(), mcts(25), 1).unwrap();
        let sequential: Vec<_> = observations
            .iter()
            .map(|o| one.decide(o).unwrap())
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let parallel: Vec<_> = pool.install(|| {
            observations
                .par_iter()
                .map(|o| {
                    let mut p = Planner::new(m.clone(), mcts(25), 1).unwrap();
                    p.decide(o).unwrap()
                })
                .collect()
        });
        assert_eq!(parallel, sequential);
    }

    #[test]
    fn bad_parameters_are_named() {
        let m = model(3);
        let with = |f: &dyn Fn(&mut MctsParams)| {
            let mut p = MctsParams::default();
            f(&mut p);
            Planner::new(m.clone(), PlannerKind::Mcts(p), 0).err()
        };
        for value in [0, MAX_SIMULATIONS + 1] {
            let e = with(&|p| p.simulations = value).unwrap();
            assert_eq!(e, PlannerError::Simulations { value });
            assert!(e.to_string().contains(&format!("simulations = {value}")));
        }
        let e = with(&|p| p.exploration = f64::NAN).unwrap();
        assert!(e.to_string().contains("exploration = NaN"), "{e}");
        let e = with(&|p| p.fpu_reduction = -1.0).unwrap();
        assert!(e.to_string().contains("fpu_reduction = -1"), "{e}");
        let e = with(&|p| p.rollout = MAX_ROLLOUT + 1).unwrap();
        assert_eq!(e, PlannerError::Rollout { value: 65 });
        assert!(with(&|p| p.simulations = MAX_SIMULATIONS).is_none());
    }

    /// Values a state 0 s from done once object 0 is sorted, and 1000 s otherwise; counts
    /// its calls; gives a prior of all zeros (uniform) or NaN.
    struct WantsObjectZero {
        calls: usize,
        nan_priors: bool,
    }

    impl Evaluator for WantsObjectZero {
        fn evaluate(&mut self, task: &Task, _: &[usize], priors: &mut [f64]) -> Option<f64> {
            self.calls += 1;
            priors.fill(if self.nan_priors { f64::NAN } else { 0.0 });
            Some(if task.is_sorted(0) { 0.0 } else { 1000.0 })
        }
    }

    #[test]
    fn the_evaluator_guides_the_search() {
        let m = model(5);
        for (seed, nan_priors) in [(0, false), (1, true), (2, false)] {
            let (mut task, obs) = table(&m, seed);
            let evaluator = WantsObjectZero {
                calls: 0,
                nan_priors,
            };
            let mut planner =
                Planner::with_evaluator(m.clone(), mcts(30), 0, Box::new(evaluator)).unwrap();
            let a = planner.decide(&obs).unwrap().unwrap();
            task.step(a as i64).unwrap();
            assert!(
                task.is_sorted(0),
                "seed {seed}: action {a} leaves object 0 unsorted"
            );
        }
    }

    #[test]
    fn each_simulation_evaluates_at_most_one_node() {
        struct Count(Arc<std::sync::atomic::AtomicUsize>);
        impl Evaluator for Count {
            fn evaluate(&mut self, _: &Task, _: &[usize], priors: &mut [f64]) -> Option<f64> {
                self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                priors.fill(1.0);
                None
            }
        }
        let m = model(7);
        let (_, obs) = table(&m, 4);
        let calls = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let evaluator = Box::new(Count(calls.clone()));
        let mut planner = Planner::with_evaluator(m, mcts(50), 0, evaluator).unwrap();
        planner.decide(&obs).unwrap().unwrap();
        let calls = calls.load(std::sync::atomic::Ordering::Relaxed);
        // The root, then one node per simulation that did not end the episode.
        assert!((10..=51).contains(&calls), "{calls} evaluations");
    }

    #[test]
    fn a_table_one_action_finishes_is_finished_with_it() {
        // Three red objects in a row behind the red goal: one sweep sorts them all (the
        // case of the Python test of greedy); the search must find it.
        let m = model(3);
        let mut task = Task::new(m.clone());
        let scene = crate::scene::Scene {
            positions: vec![[-0.52, -0.07], [-0.52, 0.0], [-0.52, 0.07]],
            colors: vec![crate::scene::Color::Red; 3],
            goals: [[-0.30, 0.0], [-0.45, -0.35]],
        };
        task.reset_to(scene, Some(0)).unwrap();
        let mut obs = vec![0.0; task.obs_len()];
        task.write_obs(&mut obs);
        let mut planner = Planner::new(m, mcts(60), 0).unwrap();
        let a = planner.decide(&obs).unwrap().unwrap();
        let r = task.step(a as i64).unwrap();
        assert_eq!(r.status, Status::Success, "action {a} did not finish");
    }
}
