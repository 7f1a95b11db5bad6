//! Planners over the high-level actions: the paper's greedy search, its pick&place baseline,
//! and two planners beyond the paper (time-aware greedy, beam lookahead).
//!
//! A planner needs only what an observation holds: it rebuilds the table from it, so it
//! works through any wrapper. Random choices draw from a generator seeded by the planner's
//! seed and the observation, so a decision is a pure function of (seed, observation):
//! single and batched calls agree.

use crate::scene::dist;
use crate::task::{Action, ActionKind, Model, Outcome, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Order of a pick&place-only planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickOrder {
    /// Any unsorted object, uniformly (the paper's baseline).
    Random,
    /// The pick that lowers the heuristic most.
    Greedy,
}

/// Which planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlannerKind {
    /// The paper's: lowest predicted heuristic over every valid pick and push.
    Greedy,
    /// Largest predicted heuristic decrease per second of duration.
    TimeAwareGreedy,
    /// Picks only.
    PickPlace(PickOrder),
    /// A uniformly random valid action.
    Random,
    /// Beam search over action sequences minimising the estimated completion time.
    Lookahead {
        /// Actions deep (>= 1).
        depth: usize,
        /// States kept per level (>= 1).
        beam: usize,
    },
}

/// Moved objects ending closer than this to the base axis are checked for reachability (m).
const STRAND_CHECK_RADIUS: f64 = 0.25;
/// Heuristic cost of an object left where the arm cannot pick it (m): more than any table.
const STRANDED_HEURISTIC: f64 = 100.0;

/// Lookahead cost of ending in failure (s): more than any real completion time.
const FAILURE_COST: f64 = 1e6;
/// Lookahead cost of each object left with no valid action (s).
const STRANDED_COST: f64 = 1e4;

/// Deepest lookahead: a decision steps up to depth x beam x 2N tasks.
pub const MAX_DEPTH: usize = 6;
/// Widest lookahead beam.
pub const MAX_BEAM: usize = 32;

/// Why a planner could not be built or asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlannerError {
    /// The observation length does not match the config's slots.
    #[error("observation has {got} entries, expected {expected}")]
    ObservationLength {
        /// Entries given.
        got: usize,
        /// 4 N + 6.
        expected: usize,
    },
    /// The observation holds a non-finite value.
    #[error("observation entry {0} is not finite")]
    NotFinite(usize),
    /// A lookahead parameter is zero or too large (the search would run for minutes).
    #[error("lookahead {name} = {value} is out of range: in [1, {max}]")]
    LookaheadRange {
        /// `depth` or `beam`.
        name: &'static str,
        /// The value given.
        value: usize,
        /// The largest allowed.
        max: usize,
    },
}

/// A planner bound to a model; reusable across decisions.
pub struct Planner {
    kind: PlannerKind,
    seed: u64,
    task: Task,
}

/// The heuristic after an outcome, the picked object counting 0 as in the paper.
///
/// Beyond the paper: an object the push leaves where the arm cannot pick it (pinned near the
/// base, say) costs [`STRANDED_HEURISTIC`], since no later action may move it either. Only
/// moved objects near the base are checked, so the cost is one IK check in rare cases.
fn score(task: &Task, outcome: &Outcome) -> f64 {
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

/// FNV-1a over the observation's bits, mixed with the seed.
fn obs_seed(seed: u64, obs: &[f32]) -> u64 {
    obs.iter().fold(0xcbf2_9ce4_8422_2325 ^ seed, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Planner {
    /// A planner of `kind` for tasks of `model`; `seed` drives its random choices.
    pub fn new(model: Arc<Model>, kind: PlannerKind, seed: u64) -> Result<Planner, PlannerError> {
        if let PlannerKind::Lookahead { depth, beam } = kind {
            for (name, value, max) in [("depth", depth, MAX_DEPTH), ("beam", beam, MAX_BEAM)] {
                if !(1..=max).contains(&value) {
                    return Err(PlannerError::LookaheadRange { name, value, max });
                }
            }
        }
        Ok(Planner {
            kind,
            seed,
            // Lookahead steps this task: they predict in 2D, as the planners always do.
            task: Task::planar(model),
        })
    }

    /// The planner's kind.
    pub fn kind(&self) -> PlannerKind {
        self.kind
    }

    /// Length of the state observations it decides on.
    pub fn obs_len(&self) -> usize {
        self.task.obs_len()
    }

    /// The action for the table in `obs`, or `None` when no action is valid.
    pub fn decide(&mut self, obs: &[f32]) -> Result<Option<usize>, PlannerError> {
        let expected = self.task.obs_len();
        if obs.len() != expected {
            return Err(PlannerError::ObservationLength {
                got: obs.len(),
                expected,
            });
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(PlannerError::NotFinite(i));
        }
        let seed = obs_seed(self.seed, obs);
        self.task.load_observation(obs, seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok(match self.kind {
            PlannerKind::Greedy => {
                self.best(&[ActionKind::Pick, ActionKind::Push], |t, o| -score(t, o))
            }
            PlannerKind::TimeAwareGreedy => {
                let h0 = self.task.heuristic();
                self.best(&[ActionKind::Pick, ActionKind::Push], |t, o| {
                    (h0 - score(t, o)) / o.duration.max(1e-9)
                })
            }
            PlannerKind::PickPlace(PickOrder::Greedy) => {
                self.best(&[ActionKind::Pick], |t, o| -score(t, o))
            }
            PlannerKind::PickPlace(PickOrder::Random) => self.random_valid(&mut rng, true),
            PlannerKind::Random => self.random_valid(&mut rng, false),
            PlannerKind::Lookahead { depth, beam } => self.lookahead(depth, beam),
        })
    }

    fn valid_actions(&mut self, kinds: &[ActionKind]) -> Vec<Action> {
        let n = self.task.scene().len();
        let mut out = Vec::with_capacity(2 * n);
        for &kind in kinds {
            for object in 0..n {
                let a = Action { kind, object };
                if self.task.plan(a).is_ok() {
                    out.push(a);
                }
            }
        }
        out
    }

    fn index(&self, a: Action) -> usize {
        a.object
            + if a.kind == ActionKind::Push {
                self.task.slots()
            } else {
                0
            }
    }

    /// The valid action of highest `value`; ties go to the lowest action index.
    fn best(
        &mut self,
        kinds: &[ActionKind],
        value: impl Fn(&Task, &Outcome) -> f64,
    ) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for a in self.valid_actions(kinds) {
            let outcome = self.task.predict(a);
            let v = value(&self.task, &outcome);
            let idx = self.index(a);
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

    fn random_valid(&mut self, rng: &mut ChaCha8Rng, picks_only: bool) -> Option<usize> {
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

    /// Beam search: each node is a state reached by a sequence of actions; its cost is the
    /// time spent plus an estimate of the time left (each unsorted object one pick at the
    /// root's cheapest pick duration). The first action of the cheapest node at the last
    /// level (or of a node that has finished) wins.
    fn lookahead(&mut self, depth: usize, beam: usize) -> Option<usize> {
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
                for a in self.valid_actions(&[ActionKind::Pick, ActionKind::Push]) {
                    self.task.restore(state.clone());
                    let idx = self.index(a);
                    let r = self.task.step(idx as i64).expect("a valid action steps");
                    let cost = spent + r.outcome.duration;
                    let first = first.unwrap_or(idx);
                    match r.status {
                        crate::task::Status::Running => {
                            let total = cost + estimate(&self.task);
                            children.push((Some(first), self.task.get_state(), cost, total));
                        }
                        crate::task::Status::Success => consider(&mut best, cost, first),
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
