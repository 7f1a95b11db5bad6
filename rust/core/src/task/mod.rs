//! The sorting task: state, the 2N high-level actions, their outcomes, masks and rewards.
//!
//! Action `a < N` is pick(a), `a >= N` is push(a - N), with N = `scene.max_objects`.
//! Every action's plan (placement point, sweep, timing) is a pure function of the state:
//! placements draw from a generator seeded by (episode seed, valid steps so far, object), so
//! computing a plan early (for a mask or a prediction) or late (for a step), or not at all,
//! gives the same answer, and an invalid step, which changes nothing on the table, changes
//! no plan either.

mod animate;
mod obs;
mod plan;
mod state;

pub use animate::MAX_FRAMES;
use plan::PlanCache;
pub use plan::{Invalid, Plan};
pub use state::{SnapshotError, TaskState};

use crate::arm_memo::ArmMemo;
use crate::config::{Config, ExecutionMode, FailurePenalty, InvalidAction};
use crate::execute::{Engine, Planar, PlanarPool};
use crate::physics::Influence;
use crate::physics3d::{Report, Spatial};
use crate::push_memo::PushMemo;
use crate::render::Overlay;
use crate::robot::timing::Timing;
use crate::scene::{dist, on_table, Scene, SceneError};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

/// The two kinds of high-level action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionKind {
    /// Grasp the object and place it in its goal region.
    Pick,
    /// Sweep the forearm through the object toward its goal.
    Push,
}

/// A decoded action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Action {
    /// Pick or push.
    pub kind: ActionKind,
    /// The object slot.
    pub object: usize,
}

/// Why a task call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    /// The action index is outside `0..2N`.
    #[error("action {action} is outside the action space [0, {n_actions})")]
    ActionOutOfRange {
        /// The index given.
        action: i64,
        /// 2N.
        n_actions: usize,
    },
    /// A masked action under `invalid_action = "raise"`.
    #[error("invalid action {action}: {reason}")]
    InvalidAction {
        /// The index given.
        action: usize,
        /// Why it is masked.
        reason: Invalid,
    },
    /// A snapshot from a task with another slot count.
    #[error("the state comes from an env with {state} slots, this one has {task}")]
    StateMismatch {
        /// Slots of the snapshot's task.
        state: usize,
        /// Slots of this task.
        task: usize,
    },
    /// An animation of no frames, or of more than [`MAX_FRAMES`].
    #[error("frames = {0} is out of range: in [1, {MAX_FRAMES}]")]
    FrameCount(usize),
    /// The episode has ended: call reset.
    #[error("the episode has ended: call reset() before step()")]
    EpisodeOver,
    /// A given scene is invalid.
    #[error("invalid scene: {0}")]
    Scene(#[from] SceneError),
}

/// What an action does to the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The action.
    pub action: Action,
    /// Its plan, or why it is masked.
    pub plan: Result<Plan, Invalid>,
    /// Object centres afterwards (unchanged for an invalid action).
    pub positions: Vec<[f64; 2]>,
    /// Seconds the action costs: its duration, or the invalid-action penalty.
    pub duration: f64,
    /// Objects whose centre moved by more than 0.1 mm.
    pub moved: Vec<usize>,
    /// What the 3D execution saw, for a step executed in 3D (`physics.execution = "3d"`);
    /// `None` for a prediction, a 2D step or an invalid action.
    pub report: Option<Report>,
}

impl Outcome {
    /// True when the action was executable.
    pub fn valid(&self) -> bool {
        self.plan.is_ok()
    }
}

/// How the episode stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Status {
    /// Still running.
    Running,
    /// Every object sorted.
    Success,
    /// An object left the table.
    Fallen,
    /// Objects remain unsorted but no action is valid.
    Stuck,
    /// An object ended tipped over in the 3D execution.
    Toppled,
}

impl Status {
    /// True when the episode ended without sorting everything.
    pub fn is_failure(self) -> bool {
        match self {
            Status::Running | Status::Success => false,
            Status::Fallen | Status::Stuck | Status::Toppled => true,
        }
    }
}

/// The result of a step, as the environment reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// What the action did.
    pub outcome: Outcome,
    /// Reward: minus the duration, plus the optional terms, minus the failure penalty if
    /// the step failed the episode.
    pub reward: f64,
    /// Episode status after the step.
    pub status: Status,
    /// The failure penalty charged (s, in `reward`): 0 unless the step failed the episode.
    pub penalty: f64,
    /// The step limit was reached.
    pub truncated: bool,
}

/// The static parts shared by every env of one config.
#[derive(Debug)]
pub struct Model {
    /// The configuration.
    pub config: Config,
    /// The robot timing model.
    pub timing: Timing,
}

/// One sorting environment.
pub struct Task {
    model: Arc<Model>,
    planar: Planar,
    /// The engine of `step` under `physics.execution = "3d"`.
    spatial: Option<Box<Spatial>>,
    state: TaskState,
    /// Set by [`Task::panic_next_step`].
    test_panic: bool,
    /// More 2D engines, for [`Task::predict_all`].
    spares: PlanarPool,
    /// Remembered push outcomes, if on ([`Task::set_push_memo`]); not part of the state,
    /// since every entry holds for any state it matches.
    memo: Option<PushMemo>,
    /// Remembered arm timings and push plans ([`crate::arm_memo`]): like `memo`, not part of
    /// the state. Behind a lock because plans are made through a shared borrow of the task,
    /// which the binding's classes must be able to share between threads (never contended).
    arm: Mutex<ArmMemo>,
}

/// Sum of each object's distance to its goal centre (m): the paper's heuristic.
pub fn heuristic(scene: &Scene, positions: &[[f64; 2]]) -> f64 {
    positions
        .iter()
        .enumerate()
        .map(|(i, &p)| dist(p, scene.goal_of(i)))
        .sum()
}

/// Entries per object slot in each generation of the arm memo: a table's pick and push of each
/// object, and room for the branches the arm's push plans retry.
const ARM_MEMO_PER_SLOT: usize = 4;

/// Sampled tables tried before reset gives up on a config where no action is ever valid.
const RESET_ATTEMPTS: usize = 100;

impl Task {
    /// A task with an empty table; call [`Task::reset`] before stepping. Its steps execute
    /// with the engine `physics.execution` names.
    pub fn new(model: Arc<Model>) -> Task {
        let spatial = model.config.physics.execution == ExecutionMode::Spatial;
        Task::with_engine(model, spatial)
    }

    /// A task whose steps execute with the 2D model whatever `physics.execution` says: the
    /// planners' lookahead, which predicts as the paper's planner did.
    pub fn planar(model: Arc<Model>) -> Task {
        Task::with_engine(model, false)
    }

    fn with_engine(model: Arc<Model>, spatial: bool) -> Task {
        let planar = Planar::new(&model.config, model.timing.robot());
        let slots = model.config.scene.max_objects;
        let spatial = spatial.then(|| Box::new(Spatial::new(&model.config, model.timing.robot())));
        let state = TaskState {
            scene: Scene {
                positions: Vec::new(),
                colors: Vec::new(),
                goals: [[0.0; 2]; 2],
            },
            stream: ChaCha8Rng::seed_from_u64(0),
            episode_seed: 0,
            last: Overlay::None,
            slots,
            steps: 0,
            moves: 0,
            elapsed: 0.0,
            status: Status::Running,
            plans: PlanCache::default(),
        };
        Task {
            model,
            planar,
            spatial,
            state,
            test_panic: false,
            spares: PlanarPool::default(),
            memo: None,
            arm: Mutex::new(ArmMemo::new(ARM_MEMO_PER_SLOT * slots)),
        }
    }

    /// Turns the memo of push outcomes on (empty) or off. Predictions and steps come out
    /// bit-identical either way: the memo only answers for tables on which the simulation
    /// would have run the same ([`crate::push_memo`]).
    pub fn set_push_memo(&mut self, on: bool) {
        self.memo = on.then(PushMemo::new);
    }

    /// Forgets every remembered push outcome (the memo stays on if it was).
    pub fn clear_push_memo(&mut self) {
        if let Some(memo) = &mut self.memo {
            *memo = PushMemo::new();
        }
    }

    /// Forgets every remembered arm timing and push plan ([`crate::arm_memo`]), which is
    /// always on: plans come out bit-identical either way, so this only makes the next masks
    /// cost what a first table's do.
    pub fn clear_arm_memo(&mut self) {
        self.arm
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner)
            .clear();
    }

    /// The arm memo. A panic while it was held (caught at the binding) left every entry
    /// whole, since an entry is inserted only once computed, so poisoning is ignored.
    fn arm_memo(&self) -> MutexGuard<'_, ArmMemo> {
        self.arm.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Pushes answered from the memo and pushes simulated since it was turned on or
    /// cleared; `None` while it is off.
    pub fn push_memo_stats(&self) -> Option<(u64, u64)> {
        self.memo.as_ref().map(PushMemo::stats)
    }

    /// A test hook: the next [`Task::step`] panics halfway, its table changed and its
    /// counters not, as a bug would leave it. The tests of the Python binding use it to
    /// check that panics surface as exceptions and leave no half-stepped env in use.
    pub fn panic_next_step(&mut self) {
        self.test_panic = true;
    }

    /// The shared model.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    fn config(&self) -> &Config {
        &self.model.config
    }

    /// Slots N.
    pub fn slots(&self) -> usize {
        self.config().scene.max_objects
    }

    /// Actions 2N.
    pub fn n_actions(&self) -> usize {
        2 * self.slots()
    }

    /// The current table.
    pub fn scene(&self) -> &Scene {
        &self.state.scene
    }

    /// Steps taken this episode.
    pub fn steps(&self) -> usize {
        self.state.steps
    }

    /// Seconds spent this episode.
    pub fn elapsed(&self) -> f64 {
        self.state.elapsed
    }

    /// Episode status.
    pub fn status(&self) -> Status {
        self.state.status
    }

    /// Starts an episode: a random object count and scene, as configured. `Some(seed)`
    /// restarts the task's seed stream; `None` draws the episode from where it stands, so
    /// a run of resets is a pure function of the last seed given. A sampled table on which
    /// no action is valid is drawn again. On an error (no table could be sampled, or none
    /// was playable) the task is left as it was, its seed stream included.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(), TaskError> {
        let before = self.checkpoint();
        let drawn = self.draw_episode(seed);
        if drawn.is_err() {
            self.restore(before);
        }
        drawn
    }

    fn draw_episode(&mut self, seed: Option<u64>) -> Result<(), TaskError> {
        let mut rng = self.episode_rng(seed);
        for _ in 0..RESET_ATTEMPTS {
            let [lo, hi] = self.config().scene.n_objects;
            let n = rng.random_range(lo..=hi);
            let scene = Scene::sample(&self.config().scene, n, &mut rng)?;
            self.start(scene, rng);
            if self.state.status == Status::Running {
                return Ok(());
            }
            rng = self.episode_rng(None);
        }
        Err(SceneError::Unplayable.into())
    }

    /// Starts an episode from a given table, its coordinates rounded to float32 (see
    /// [`crate::scene::observable`]); the seed stream (as in [`Task::reset`]) drives the place
    /// points. A table that is invalid, already sorted, or on which no action is
    /// valid is rejected and leaves the task as it was.
    pub fn reset_to(&mut self, scene: Scene, seed: Option<u64>) -> Result<(), TaskError> {
        let scene = scene.observable();
        scene.validate(&self.config().scene, self.config().robot.base_radius)?;
        let before = self.state.clone();
        let rng = self.episode_rng(seed);
        self.start(scene, rng);
        let rejected = match self.state.status {
            Status::Running => return Ok(()),
            Status::Success => SceneError::AlreadySorted,
            Status::Fallen | Status::Stuck | Status::Toppled => SceneError::Unplayable,
        };
        self.state = before;
        Err(rejected.into())
    }

    fn episode_rng(&mut self, seed: Option<u64>) -> ChaCha8Rng {
        if let Some(seed) = seed {
            self.state.stream = ChaCha8Rng::seed_from_u64(seed);
        }
        ChaCha8Rng::seed_from_u64(self.state.stream.random())
    }

    /// The heuristic of the current table (m).
    pub fn heuristic(&self) -> f64 {
        heuristic(&self.state.scene, &self.state.scene.positions)
    }

    fn start(&mut self, scene: Scene, mut rng: ChaCha8Rng) {
        let episode_seed = rng.random();
        self.state = TaskState {
            scene,
            stream: self.state.stream.clone(),
            episode_seed,
            last: Overlay::None,
            slots: self.slots(),
            steps: 0,
            moves: 0,
            elapsed: 0.0,
            status: Status::Running,
            plans: PlanCache::default(),
        };
        self.state.status = self.status_now();
    }

    /// Seconds a failed episode costs per object (`task.failure_penalty`): by default the
    /// bound on any pick&place ([`Timing::pick_time_bound`]).
    pub fn failure_penalty_per_object(&self) -> f64 {
        match self.config().task.failure_penalty {
            FailurePenalty::Auto => self.model.timing.pick_time_bound(),
            FailurePenalty::Seconds(s) => s,
        }
    }

    /// Objects not in their goal.
    fn unsorted_count(&self) -> usize {
        self.state.scene.len() - self.sorted_count()
    }

    /// True when object `i` is inside its goal region.
    pub fn is_sorted(&self, i: usize) -> bool {
        let s = &self.state.scene;
        dist(s.positions[i], s.goal_of(i)) <= self.config().scene.goal_radius
    }

    /// Number of sorted objects.
    pub fn sorted_count(&self) -> usize {
        (0..self.state.scene.len())
            .filter(|&i| self.is_sorted(i))
            .count()
    }

    /// Decodes an action index.
    pub fn decode(&self, action: i64) -> Result<Action, TaskError> {
        let slots = self.slots();
        let out = || TaskError::ActionOutOfRange {
            action,
            n_actions: 2 * slots,
        };
        let a = usize::try_from(action).map_err(|_| out())?;
        match a {
            a if a < slots => Ok(Action {
                kind: ActionKind::Pick,
                object: a,
            }),
            a if a < 2 * slots => Ok(Action {
                kind: ActionKind::Push,
                object: a - slots,
            }),
            _ => Err(out()),
        }
    }

    /// Unsorted objects that neither a pick nor a push can move now.
    pub fn stranded_count(&mut self) -> usize {
        (0..self.state.scene.len())
            .filter(|&i| {
                !self.is_sorted(i)
                    && [ActionKind::Pick, ActionKind::Push]
                        .into_iter()
                        .all(|kind| self.plan(Action { kind, object: i }).is_err())
            })
            .count()
    }

    /// The action mask: `true` where the action is valid now.
    pub fn action_masks(&mut self) -> Vec<bool> {
        let mut out = vec![false; self.n_actions()];
        self.write_masks(&mut out);
        out
    }

    /// Writes the action mask into `out` (length 2N).
    pub fn write_masks(&mut self, out: &mut [bool]) {
        let slots = self.slots();
        out.fill(false);
        if self.state.status != Status::Running {
            return;
        }
        for i in 0..self.state.scene.len() {
            for (kind, offset) in [(ActionKind::Pick, 0), (ActionKind::Push, slots)] {
                out[i + offset] = self.plan(Action { kind, object: i }).is_ok();
            }
        }
    }

    /// What `action` would do, without changing the task (plans are cached).
    pub fn predict(&mut self, action: Action) -> Outcome {
        let plan = self.plan(action);
        let positions = match &plan {
            Ok(p) => match self.recall(p) {
                Some(positions) => positions,
                None => {
                    let (positions, read) =
                        self.planar.execute_traced(&self.state.scene, action, p);
                    self.remember(p, &positions, read);
                    positions
                }
            },
            Err(_) => self.state.scene.positions.clone(),
        };
        self.outcome(action, plan, positions)
    }

    /// What each of `actions` would do, as [`Task::predict`] says one by one: the plans
    /// made in order here, the simulations not in the memo run in parallel, each on an
    /// engine of its own, and remembered in order, so nothing depends on the threads.
    pub fn predict_all(&mut self, actions: &[Action]) -> Vec<Outcome> {
        let plans: Vec<_> = actions.iter().map(|&a| self.plan(a)).collect();
        let recalled: Vec<_> = plans
            .iter()
            .map(|p| p.as_ref().ok().and_then(|p| self.recall(p)))
            .collect();
        let (scene, model, spares) = (&self.state.scene, &*self.model, &self.spares);
        let simulated: Vec<_> = crate::pool::install(|| {
            actions
                .par_iter()
                .zip(&plans)
                .zip(&recalled)
                .map(|((&a, plan), recalled)| match (plan, recalled) {
                    (Ok(p), None) => Some(spares.with(model, |e| e.execute_traced(scene, a, p))),
                    _ => None,
                })
                .collect()
        });
        let mut out = Vec::with_capacity(actions.len());
        for (((&a, plan), recalled), simulated) in
            actions.iter().zip(plans).zip(recalled).zip(simulated)
        {
            let positions = match (recalled, simulated, &plan) {
                (Some(positions), _, _) => positions,
                (None, Some((positions, read)), Ok(p)) => {
                    self.remember(p, &positions, read);
                    positions
                }
                _ => self.state.scene.positions.clone(),
            };
            out.push(self.outcome(a, plan, positions));
        }
        out
    }

    /// The table after the push `plan`, if the memo holds it.
    fn recall(&mut self, plan: &Plan) -> Option<Vec<[f64; 2]>> {
        match (plan, &mut self.memo) {
            (Plan::Push { sweep, .. }, Some(memo)) => memo.get(&self.state.scene.positions, sweep),
            _ => None,
        }
    }

    /// Records a push simulated on the current table, if the memo is on.
    fn remember(&mut self, plan: &Plan, after: &[[f64; 2]], read: Option<Influence>) {
        if let (Plan::Push { sweep, .. }, Some(memo), Some(read)) = (plan, &mut self.memo, read) {
            memo.insert(sweep, &self.state.scene.positions, after, read);
        }
    }

    /// The outcome of `action` (planned as `plan`) ending with the objects at `positions`.
    fn outcome(
        &self,
        action: Action,
        plan: Result<Plan, Invalid>,
        positions: Vec<[f64; 2]>,
    ) -> Outcome {
        let before = &self.state.scene.positions;
        let moved = (0..positions.len())
            .filter(|&j| dist(positions[j], before[j]) > 1e-4)
            .collect();
        let duration = match &plan {
            Ok(p) => p.duration(),
            Err(_) => self.config().task.invalid_action_penalty,
        };
        Outcome {
            action,
            plan,
            positions,
            duration,
            moved,
            report: None,
        }
    }

    /// Decodes `action` and checks that stepping it would not fail: in range, the episode
    /// running, and valid unless masked actions are penalised.
    pub fn check(&mut self, action: i64) -> Result<Action, TaskError> {
        let decoded = self.decode(action)?;
        if self.state.status != Status::Running {
            return Err(TaskError::EpisodeOver);
        }
        if self.config().task.invalid_action == InvalidAction::Raise {
            self.valid_plan(decoded)?;
        }
        Ok(decoded)
    }

    /// The plan of `decoded`, or [`TaskError::InvalidAction`] saying why it is masked.
    fn valid_plan(&mut self, decoded: Action) -> Result<Plan, TaskError> {
        self.plan(decoded)
            .map_err(|reason| TaskError::InvalidAction {
                action: self.index(decoded),
                reason,
            })
    }

    /// The index of an action: its object, plus N for a push.
    pub fn index(&self, a: Action) -> usize {
        a.object
            + if a.kind == ActionKind::Push {
                self.slots()
            } else {
                0
            }
    }

    /// The decoded action with index `action` and its plan (whose timing carries the joint
    /// trajectory the 3D engine executes), whatever `task.invalid_action`: an invalid
    /// action is [`TaskError::InvalidAction`].
    pub fn planned(&mut self, action: i64) -> Result<(Action, Plan), TaskError> {
        let decoded = self.decode(action)?;
        Ok((decoded, self.valid_plan(decoded)?))
    }

    /// Executes the action with index `action`.
    pub fn step(&mut self, action: i64) -> Result<StepResult, TaskError> {
        let decoded = self.check(action)?;
        let outcome = self.predict(decoded);
        Ok(self.apply(outcome))
    }

    /// Steps an outcome [`Task::predict_all`] gave for a valid action in the current,
    /// running state: what [`Task::step`] of that action does, without predicting again.
    pub(crate) fn step_predicted(&mut self, outcome: Outcome) -> StepResult {
        debug_assert!(self.state.status == Status::Running && outcome.valid());
        self.apply(outcome)
    }

    /// The step whose predicted outcome is `outcome`: executed by the 3D engine if the task
    /// has one, then the table, counters, status and reward.
    fn apply(&mut self, mut outcome: Outcome) -> StepResult {
        let decoded = outcome.action;
        if let (Some(engine), Ok(plan)) = (self.spatial.as_deref_mut(), &outcome.plan) {
            let executed = engine.execute(&self.state.scene, decoded, plan);
            let before = &self.state.scene.positions;
            outcome.moved = (0..before.len())
                .filter(|&j| dist(executed.positions[j], before[j]) > 1e-4)
                .collect();
            outcome.positions = executed.positions;
            outcome.report = executed.report;
        }
        let model = Arc::clone(&self.model);
        let task = &model.config.task;
        let h_before = heuristic(&self.state.scene, &self.state.scene.positions);
        let unsorted_before = self.unsorted_count();
        let h_after = heuristic(&self.state.scene, &outcome.positions);
        let mut reward = -outcome.duration + task.progress_weight * (h_before - h_after);
        let changed = outcome.valid();
        match &outcome.plan {
            Ok(Plan::Pick { place, .. }) => {
                self.state.last = Overlay::Pick {
                    from: self.state.scene.positions[decoded.object],
                    to: *place,
                }
            }
            Ok(Plan::Push { sweep, .. }) => {
                self.state.last = Overlay::Push {
                    start: sweep.start,
                    end: sweep.end,
                    dir: sweep.dir,
                    pusher: None,
                }
            }
            Err(_) => {}
        }
        self.state.scene.positions.clone_from(&outcome.positions);
        if std::mem::take(&mut self.test_panic) {
            panic!("test panic: Task::panic_next_step() was called");
        }
        self.state.steps += 1;
        self.state.elapsed += outcome.duration;
        if changed {
            self.state.moves += 1;
            self.state.plans.clear();
        }
        self.state.status = match &outcome.report {
            Some(r) if !r.fallen.is_empty() => Status::Fallen,
            Some(r) if !r.toppled.is_empty() => Status::Toppled,
            _ => self.status_now(),
        };
        if self.state.status == Status::Success {
            reward += task.success_bonus;
        }
        // Charged for every object unsorted before or after the step, whichever are more:
        // with the default per-object bound, the failing step then returns less than
        // finishing by pick&place from where it was chosen, and less than finishing from
        // where it ended.
        let penalty = if self.state.status.is_failure() {
            let unsorted = unsorted_before.max(self.unsorted_count());
            unsorted as f64 * self.failure_penalty_per_object()
        } else {
            0.0
        };
        reward -= penalty;
        StepResult {
            outcome,
            reward,
            status: self.state.status,
            penalty,
            truncated: self.state.status == Status::Running && self.state.steps >= task.max_steps,
        }
    }

    fn status_now(&mut self) -> Status {
        let cfg = &self.model.config.scene;
        let s = &self.state.scene;
        if s.positions.iter().any(|&p| !on_table(cfg, p)) {
            return Status::Fallen;
        }
        if self.sorted_count() == s.len() {
            return Status::Success;
        }
        // plan() is only asked once the episode counts as running.
        self.state.status = Status::Running;
        let any_valid = (0..s.len()).any(|i| {
            [ActionKind::Pick, ActionKind::Push]
                .into_iter()
                .any(|kind| self.plan(Action { kind, object: i }).is_ok())
        });
        if any_valid {
            Status::Running
        } else {
            Status::Stuck
        }
    }
}
