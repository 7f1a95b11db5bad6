//! Planners over the high-level actions: the paper's greedy search, its pick&place baseline,
//! three planners beyond the paper (time-aware greedy, beam lookahead, MCTS), and the
//! exhaustive search of an episode's best plan that measures what any of them could gain.
//!
//! A planner needs only what an observation holds: it rebuilds the table from it, so it
//! works through any wrapper. Random choices draw from a generator seeded by the planner's
//! seed and the observation, so a decision is a pure function of (seed, observation):
//! single and batched calls agree.

mod greedy;
mod lookahead;
mod mcts;
mod optimum;

pub use lookahead::{MAX_BEAM, MAX_DEPTH};
pub use mcts::{Evaluator, MctsParams, Uniform, MAX_ROLLOUT, MAX_SIMULATIONS};
pub use optimum::{optimum, Optimum, OptimumError, MAX_OPTIMUM_NODES};

use crate::task::{Action, ActionKind, Model, Status, Task};
use greedy::score;
use rand::SeedableRng;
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
    /// Monte Carlo tree search (PUCT) over completion time.
    Mcts(MctsParams),
}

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
    /// The MCTS simulation budget is zero or too large.
    #[error("mcts simulations = {value} is out of range: in [1, {max}]", max = MAX_SIMULATIONS)]
    Simulations {
        /// The value given.
        value: usize,
    },
    /// The MCTS rollout is longer than [`MAX_ROLLOUT`].
    #[error("mcts rollout = {value} is out of range: in [0, {max}]", max = MAX_ROLLOUT)]
    Rollout {
        /// The value given.
        value: usize,
    },
    /// Action costs were asked of a planner that has none (only the lookahead has).
    #[error("only the lookahead planner has action costs, not {0:?}")]
    NoCosts(PlannerKind),
    /// An MCTS constant is negative or not finite.
    #[error("mcts {name} = {value} is out of range: a finite number >= 0")]
    MctsConstant {
        /// `exploration` or `fpu_reduction`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
}

/// A planner bound to a model; reusable across decisions.
pub struct Planner {
    kind: PlannerKind,
    seed: u64,
    task: Task,
    /// MCTS's priors and leaf values.
    evaluator: Box<dyn Evaluator>,
}

/// FNV-1a over the observation's bits, mixed with the seed.
fn obs_seed(seed: u64, obs: &[f32]) -> u64 {
    obs.iter().fold(0xcbf2_9ce4_8422_2325 ^ seed, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Planner {
    /// A planner of `kind` for tasks of `model`; `seed` drives its random choices. MCTS
    /// searches with a uniform prior and the pick&place estimate ([`Uniform`]).
    pub fn new(model: Arc<Model>, kind: PlannerKind, seed: u64) -> Result<Planner, PlannerError> {
        Planner::with_evaluator(model, kind, seed, Box::new(Uniform))
    }

    /// A planner whose MCTS takes its priors and leaf values from `evaluator` (a learned
    /// model, say); other kinds ignore it.
    pub fn with_evaluator(
        model: Arc<Model>,
        kind: PlannerKind,
        seed: u64,
        evaluator: Box<dyn Evaluator>,
    ) -> Result<Planner, PlannerError> {
        match kind {
            PlannerKind::Lookahead { depth, beam } => {
                for (name, value, max) in [("depth", depth, MAX_DEPTH), ("beam", beam, MAX_BEAM)] {
                    if !(1..=max).contains(&value) {
                        return Err(PlannerError::LookaheadRange { name, value, max });
                    }
                }
            }
            PlannerKind::Mcts(p) => {
                if !(1..=MAX_SIMULATIONS).contains(&p.simulations) {
                    return Err(PlannerError::Simulations {
                        value: p.simulations,
                    });
                }
                if p.rollout > MAX_ROLLOUT {
                    return Err(PlannerError::Rollout { value: p.rollout });
                }
                for (name, value) in [
                    ("exploration", p.exploration),
                    ("fpu_reduction", p.fpu_reduction),
                ] {
                    if !(value.is_finite() && value >= 0.0) {
                        return Err(PlannerError::MctsConstant { name, value });
                    }
                }
            }
            _ => {}
        }
        // Lookahead and MCTS step this task: they predict in 2D, as the planners always do.
        let mut task = Task::planar(model);
        task.set_push_memo(true);
        Ok(Planner {
            kind,
            seed,
            task,
            evaluator,
        })
    }

    /// Turns the memo of push outcomes, kept across decisions, on (the default; empty) or
    /// off. Decisions are bit-identical either way ([`crate::push_memo`]); it only saves
    /// simulations.
    pub fn set_memo(&mut self, on: bool) {
        self.task.set_push_memo(on);
    }

    /// Forgets every remembered push outcome and arm timing: the next decision costs what a
    /// first one does.
    pub fn clear_memo(&mut self) {
        self.task.clear_push_memo();
        self.task.clear_arm_memo();
    }

    /// Pushes answered from the memo and pushes simulated since it was last emptied; `None`
    /// while it is off.
    pub fn memo_stats(&self) -> Option<(u64, u64)> {
        self.task.push_memo_stats()
    }

    /// The planner's kind.
    pub fn kind(&self) -> PlannerKind {
        self.kind
    }

    /// Actions of the space its decisions and costs index (2 N).
    pub fn n_actions(&self) -> usize {
        self.task.n_actions()
    }

    /// Length of the state observations it decides on.
    pub fn obs_len(&self) -> usize {
        self.task.obs_len()
    }

    /// Loads the table in `obs` into the planner's task; the seed of its random choices, or
    /// `None` when its episode is over (an object off the table, every object sorted, or no
    /// action valid): no action can be taken there, so no planner searches it.
    fn load(&mut self, obs: &[f32]) -> Result<Option<u64>, PlannerError> {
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
        Ok((self.task.status() == Status::Running).then_some(seed))
    }

    /// [`Planner::decide`]'s action for the table in `obs`, with the lookahead's estimated
    /// completion time (s) through each action, indexed as the action space and infinite
    /// for invalid actions: the least cost of its search's leaves through that action, where
    /// a node the beam dropped is a leaf at its estimate then, but never below the chosen
    /// action's cost, which is the least. Only the lookahead has such costs. A finished
    /// table has no action and every cost infinite.
    pub fn decide_with_costs(
        &mut self,
        obs: &[f32],
    ) -> Result<(Option<usize>, Vec<f64>), PlannerError> {
        let PlannerKind::Lookahead { depth, beam } = self.kind else {
            return Err(PlannerError::NoCosts(self.kind));
        };
        if self.load(obs)?.is_none() {
            return Ok((None, vec![f64::INFINITY; self.n_actions()]));
        }
        Ok(self.lookahead(depth, beam))
    }

    /// The action for the table in `obs`, or `None` when no action is valid (as on a table
    /// whose episode is over: the final observation of a failed episode, say).
    pub fn decide(&mut self, obs: &[f32]) -> Result<Option<usize>, PlannerError> {
        let Some(seed) = self.load(obs)? else {
            return Ok(None);
        };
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
            PlannerKind::Lookahead { depth, beam } => self.lookahead(depth, beam).0,
            PlannerKind::Mcts(params) => {
                // Taken out for the search, which borrows the planner.
                let mut evaluator = std::mem::replace(&mut self.evaluator, Box::new(Uniform));
                let choice = self.mcts(params, evaluator.as_mut(), rng);
                self.evaluator = evaluator;
                choice
            }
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
        self.task.index(a)
    }
}
