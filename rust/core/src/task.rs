//! The sorting task: state, the 2N high-level actions, their outcomes, masks and rewards.
//!
//! Action `a < N` is pick(a), `a >= N` is push(a - N), with N = `scene.max_objects`.
//! Every action's plan (placement point, sweep, timing) is a pure function of the state:
//! placements draw from a generator seeded by (episode seed, step, object), so computing a
//! plan early (for a mask) or late (for a step) gives the same answer.

use crate::config::{Config, InvalidAction, StateLayout};
use crate::physics::PushSim;
use crate::push::{self, PushPlan};
use crate::render::{Overlay, Renderer};
use crate::robot::timing::{ActionTiming, Infeasible, Timing};
use crate::scene::{dist, on_table, Color, Scene, SceneError};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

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

/// Why an action is masked out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Invalid {
    /// The slot holds no object.
    #[error("slot {0} holds no object")]
    NoObject(usize),
    /// The object is already in its goal.
    #[error("object {0} is already sorted")]
    Sorted(usize),
    /// No collision-free place point was found in the goal region.
    #[error("no free place point in the goal region of object {0}")]
    NoPlacement(usize),
    /// The sweep's geometry has no valid start or end.
    #[error("no sweep for object {object}: {reason}")]
    NoSweep {
        /// The object.
        object: usize,
        /// The geometric reason.
        reason: push::PushInfeasible,
    },
    /// The sweep ends before the pusher reaches its own object (it would stop at the
    /// robot base first), so the push would move nothing it was meant to.
    #[error("the sweep of object {0} stops before reaching it")]
    SweepMissesObject(usize),
    /// The arm cannot execute it.
    #[error("object {object}: {reason}")]
    Infeasible {
        /// The object.
        object: usize,
        /// The kinematic reason.
        reason: Infeasible,
    },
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
    /// The episode has ended: call reset.
    #[error("the episode has ended: call reset() before step()")]
    EpisodeOver,
    /// A given scene is invalid.
    #[error("invalid scene: {0}")]
    Scene(#[from] SceneError),
}

/// The planned execution of one action.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// Place the object here.
    Pick {
        /// Place point.
        place: [f64; 2],
        /// The arm's motions.
        timing: ActionTiming,
    },
    /// Sweep the pusher along this line.
    Push {
        /// The sweep.
        sweep: PushPlan,
        /// The arm's motions.
        timing: ActionTiming,
    },
}

impl Plan {
    /// The action's duration (s).
    pub fn duration(&self) -> f64 {
        match self {
            Plan::Pick { timing, .. } | Plan::Push { timing, .. } => timing.total(),
        }
    }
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
}

impl Outcome {
    /// True when the action was executable.
    pub fn valid(&self) -> bool {
        self.plan.is_ok()
    }
}

/// How the episode stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Still running.
    Running,
    /// Every object sorted.
    Success,
    /// An object left the table.
    Fallen,
    /// Objects remain unsorted but no action is valid.
    Stuck,
}

/// The result of a step, as the environment reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// What the action did.
    pub outcome: Outcome,
    /// Reward: minus the duration, plus the optional terms.
    pub reward: f64,
    /// Episode status after the step.
    pub status: Status,
    /// The step limit was reached.
    pub truncated: bool,
}

/// Everything that defines the task's future: snapshot it to branch.
#[derive(Debug, Clone)]
pub struct TaskState {
    scene: Scene,
    /// Seeds successive episodes.
    stream: ChaCha8Rng,
    /// Seeds this episode's place points.
    episode_seed: u64,
    /// The last valid action, drawn by [`Task::draw`].
    last: Overlay,
    /// Slots of the task that took the snapshot.
    slots: usize,
    steps: usize,
    elapsed: f64,
    status: Status,
    plans: Vec<Option<Result<Plan, Invalid>>>,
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
    sim: PushSim,
    state: TaskState,
}

/// Sum of each object's distance to its goal centre (m): the paper's heuristic.
pub fn heuristic(scene: &Scene, positions: &[[f64; 2]]) -> f64 {
    positions
        .iter()
        .enumerate()
        .map(|(i, &p)| dist(p, scene.goal_of(i)))
        .sum()
}

/// Place points stay this far inside the goal circle, so rounding never leaves a placed
/// object a hair outside it (m).
const PLACE_INSET: f64 = 1e-6;

/// Spacing of the fallback grid of place points (m).
const PLACEMENT_GRID: f64 = 0.005;
/// Free grid points tried for reachability before a pick is declared infeasible.
const PLACEMENT_GRID_TRIES: usize = 64;

/// How far past first contact a sweep must carry its object to count (m).
const CONTACT_MARGIN: f64 = 0.005;

/// Sampled tables tried before reset gives up on a config where no action is ever valid.
const RESET_ATTEMPTS: usize = 100;

/// Margin around the table in the observation bounds (m).
const OBS_MARGIN: f64 = 0.5;

/// splitmix64: decorrelates the per-(step, object) placement seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Task {
    /// A task with an empty table; call [`Task::reset`] before stepping.
    pub fn new(model: Arc<Model>) -> Task {
        let sim = PushSim::new(&model.config);
        let state = TaskState {
            scene: Scene {
                positions: Vec::new(),
                colors: Vec::new(),
                goals: [[0.0; 2]; 2],
            },
            stream: ChaCha8Rng::seed_from_u64(0),
            episode_seed: 0,
            last: Overlay::None,
            slots: model.config.scene.max_objects,
            steps: 0,
            elapsed: 0.0,
            status: Status::Running,
            plans: Vec::new(),
        };
        Task { model, sim, state }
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

    /// Floats per slot in the state observation (4 or 8, by `task.state_layout`).
    pub fn slot_len(&self) -> usize {
        self.config().task.state_layout.slot_len()
    }

    /// Length of the state observation: [`Task::slot_len`] per slot, 3 per goal.
    pub fn obs_len(&self) -> usize {
        self.slot_len() * self.slots() + 6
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

    /// A snapshot of the whole state, generator included.
    pub fn get_state(&self) -> TaskState {
        self.state.clone()
    }

    /// Restores a snapshot from [`Task::get_state`] of a task with as many slots.
    pub fn set_state(&mut self, state: TaskState) -> Result<(), TaskError> {
        if state.slots != self.slots() {
            return Err(TaskError::StateMismatch {
                state: state.slots,
                task: self.slots(),
            });
        }
        self.restore(state);
        Ok(())
    }

    /// Restores a snapshot this task took itself.
    pub(crate) fn restore(&mut self, state: TaskState) {
        self.state = state;
    }

    /// Starts an episode: a random object count and scene, as configured. `Some(seed)`
    /// restarts the task's seed stream; `None` draws the episode from where it stands, so
    /// a run of resets is a pure function of the last seed given. A sampled table on which
    /// no action is valid is drawn again.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(), TaskError> {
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

    /// Starts an episode from a given table; the seed stream (as in [`Task::reset`]) drives
    /// the place points. A table that is invalid, already sorted, or on which no action is
    /// valid is rejected and leaves the task as it was.
    pub fn reset_to(&mut self, scene: Scene, seed: Option<u64>) -> Result<(), TaskError> {
        scene.validate(&self.config().scene, self.config().robot.base_radius)?;
        let before = self.state.clone();
        let rng = self.episode_rng(seed);
        self.start(scene, rng);
        let rejected = match self.state.status {
            Status::Running => return Ok(()),
            Status::Success => SceneError::AlreadySorted,
            Status::Fallen | Status::Stuck => SceneError::Unplayable,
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

    /// Rebuilds the table from a state observation (as [`Task::write_obs`] writes it),
    /// unvalidated: observed tables may hold disks a hair closer than 2 r after a push.
    /// `seed` drives the place points.
    pub fn load_observation(&mut self, obs: &[f32], seed: u64) {
        let slots = self.slots();
        let mut scene = Scene {
            positions: Vec::with_capacity(slots),
            colors: Vec::with_capacity(slots),
            goals: [[0.0; 2]; 2],
        };
        let stride = self.slot_len();
        for o in obs[..stride * slots].chunks_exact(stride) {
            let color = if o[2] > 0.5 {
                Color::Red
            } else if o[3] > 0.5 {
                Color::Blue
            } else {
                continue;
            };
            scene.positions.push([f64::from(o[0]), f64::from(o[1])]);
            scene.colors.push(color);
        }
        for (g, o) in obs[stride * slots..].chunks_exact(3).take(2).enumerate() {
            scene.goals[g] = [f64::from(o[0]), f64::from(o[1])];
        }
        self.start(scene, ChaCha8Rng::seed_from_u64(seed));
    }

    /// The heuristic of the current table (m).
    pub fn heuristic(&self) -> f64 {
        heuristic(&self.state.scene, &self.state.scene.positions)
    }

    fn start(&mut self, scene: Scene, mut rng: ChaCha8Rng) {
        let episode_seed = rng.random();
        let n = scene.len();
        self.state = TaskState {
            scene,
            stream: self.state.stream.clone(),
            episode_seed,
            last: Overlay::None,
            slots: self.slots(),
            steps: 0,
            elapsed: 0.0,
            status: Status::Running,
            plans: vec![None; 2 * n],
        };
        self.state.status = self.status_now();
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

    /// The plan of `action` in the current state, or why it is masked (cached).
    pub fn plan(&mut self, action: Action) -> Result<Plan, Invalid> {
        let i = action.object;
        let n = self.state.scene.len();
        if i >= n {
            return Err(Invalid::NoObject(i));
        }
        if self.is_sorted(i) {
            return Err(Invalid::Sorted(i));
        }
        let slot = i + if action.kind == ActionKind::Push {
            n
        } else {
            0
        };
        if let Some(plan) = &self.state.plans[slot] {
            return plan.clone();
        }
        let plan = match action.kind {
            ActionKind::Pick => self.plan_pick(i),
            ActionKind::Push => self.plan_push(i),
        };
        self.state.plans[slot] = Some(plan.clone());
        plan
    }

    fn plan_pick(&self, i: usize) -> Result<Plan, Invalid> {
        let cfg = self.config();
        let s = &self.state.scene;
        let goal = s.goal_of(i);
        let r = cfg.scene.object_radius;
        let clearance = 2.0 * r + cfg.pick.padding;
        let seed = mix(self.state.episode_seed ^ mix(((self.state.steps as u64) << 32) | i as u64));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let radius = cfg.scene.goal_radius;
        let free = |q: [f64; 2]| {
            s.positions
                .iter()
                .enumerate()
                .all(|(j, &p)| j == i || dist(p, q) >= clearance)
                && dist(q, [0.0, 0.0]) >= cfg.robot.base_radius + r
                && on_table(&cfg.scene, q)
        };
        let mut unreachable = None;
        let mut try_place = |q: [f64; 2]| match self.model.timing.pick(s.positions[i], q) {
            Ok(timing) => Some(Plan::Pick { place: q, timing }),
            // A free point the arm cannot reach (near the base, say) is not the end: the
            // next free point may be reachable.
            Err(reason) => {
                unreachable = Some(reason);
                None
            }
        };
        for _ in 0..cfg.pick.placement_attempts {
            // Uniform in the disk: the square root keeps the density even.
            let rho = (radius - PLACE_INSET) * rng.random::<f64>().sqrt();
            let phi = std::f64::consts::TAU * rng.random::<f64>();
            let q = [goal[0] + rho * phi.cos(), goal[1] + rho * phi.sin()];
            if free(q) {
                if let Some(plan) = try_place(q) {
                    return Ok(plan);
                }
            }
        }
        // A crowded goal can have free room that random draws keep missing: scan a grid.
        let step = PLACEMENT_GRID;
        let cells = (radius / step).floor() as i64;
        let mut grid: Vec<[f64; 2]> = (-cells..=cells)
            .flat_map(|a| (-cells..=cells).map(move |b| [a as f64 * step, b as f64 * step]))
            .filter(|o| o[0].hypot(o[1]) <= radius - PLACE_INSET)
            .map(|o| [goal[0] + o[0], goal[1] + o[1]])
            .filter(|&q| free(q))
            .collect();
        for k in 0..grid.len().min(PLACEMENT_GRID_TRIES) {
            let pick = rng.random_range(k..grid.len());
            grid.swap(k, pick);
            if let Some(plan) = try_place(grid[k]) {
                return Ok(plan);
            }
        }
        Err(match unreachable {
            Some(reason) => Invalid::Infeasible { object: i, reason },
            None => Invalid::NoPlacement(i),
        })
    }

    fn plan_push(&self, i: usize) -> Result<Plan, Invalid> {
        let cfg = self.config();
        let s = &self.state.scene;
        let sweep = push::plan_push(
            &s.positions,
            i,
            s.goal_of(i),
            cfg.scene.object_radius,
            cfg.robot.base_radius,
            &cfg.push,
        )
        .map_err(|reason| Invalid::NoSweep { object: i, reason })?;
        let p = s.positions[i];
        let reach = (p[0] - sweep.start[0]) * sweep.dir[0] + (p[1] - sweep.start[1]) * sweep.dir[1]
            - (0.5 * cfg.push.pusher_width + cfg.scene.object_radius);
        if sweep.length() <= reach + CONTACT_MARGIN {
            return Err(Invalid::SweepMissesObject(i));
        }
        let timing = self
            .model
            .timing
            .push(sweep.start, sweep.end)
            .map_err(|reason| Invalid::Infeasible { object: i, reason })?;
        Ok(Plan::Push { sweep, timing })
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
        let before = &self.state.scene.positions;
        let mut positions = before.clone();
        match &plan {
            Ok(Plan::Pick { place, .. }) => positions[action.object] = *place,
            Ok(Plan::Push { sweep, .. }) => {
                self.sim.simulate(
                    before,
                    sweep,
                    self.model.config.timing.cartesian_speed,
                    &mut positions,
                );
            }
            Err(_) => {}
        }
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
            if let Err(reason) = self.plan(decoded) {
                return Err(TaskError::InvalidAction {
                    action: decoded.object
                        + if decoded.kind == ActionKind::Push {
                            self.slots()
                        } else {
                            0
                        },
                    reason,
                });
            }
        }
        Ok(decoded)
    }

    /// Executes the action with index `action`.
    pub fn step(&mut self, action: i64) -> Result<StepResult, TaskError> {
        let decoded = self.check(action)?;
        let outcome = self.predict(decoded);
        let model = Arc::clone(&self.model);
        let task = &model.config.task;
        let h_before = heuristic(&self.state.scene, &self.state.scene.positions);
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
        self.state.steps += 1;
        self.state.elapsed += outcome.duration;
        if changed {
            self.state.plans.iter_mut().for_each(|p| *p = None);
        }
        self.state.status = self.status_now();
        if self.state.status == Status::Success {
            reward += task.success_bonus;
        }
        Ok(StepResult {
            outcome,
            reward,
            status: self.state.status,
            truncated: self.state.status == Status::Running && self.state.steps >= task.max_steps,
        })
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

    /// Bounds of coordinates in observations: the table, a margin around it, and the
    /// origin (empty slots are zeros).
    fn coordinate_bounds(&self) -> [[f32; 2]; 2] {
        let s = &self.config().scene;
        let b = |r: [f64; 2]| {
            [
                (r[0] - OBS_MARGIN).min(0.0) as f32,
                (r[1] + OBS_MARGIN).max(0.0) as f32,
            ]
        };
        [b(s.table_x), b(s.table_y)]
    }

    /// Observation bounds (low, high), each of length [`Task::obs_len`].
    pub fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let [bx, by] = self.coordinate_bounds();
        let radius = self.config().scene.goal_radius as f32;
        let mut low = Vec::with_capacity(self.obs_len());
        let mut high = Vec::with_capacity(self.obs_len());
        let (span_x, span_y) = (bx[1] - bx[0], by[1] - by[0]);
        for _ in 0..self.slots() {
            low.extend([bx[0], by[0], 0.0, 0.0]);
            high.extend([bx[1], by[1], 1.0, 1.0]);
            if self.config().task.state_layout == StateLayout::GoalRelative {
                low.extend([-span_x, -span_y, 0.0, 0.0]);
                high.extend([span_x, span_y, span_x.hypot(span_y), 1.0]);
            }
        }
        for _ in 0..2 {
            low.extend([bx[0], by[0], 0.0]);
            high.extend([bx[1], by[1], radius]);
        }
        (low, high)
    }

    /// Draws the table, the arm at home and the last action into `out` (RGB bytes).
    pub fn draw(&self, renderer: &mut Renderer, out: &mut Vec<u8>) {
        let arm = self
            .model
            .timing
            .robot()
            .link_poses(&self.model.timing.home());
        renderer.render_rgb(&self.state.scene, &arm, &self.state.last, out);
    }

    /// Frames of `action` for an animation, without changing the task: `frames` RGB images
    /// of its sweep, pusher drawn where it is, the last one the executed outcome (a pick or
    /// an invalid action gives that one image). Frame k shows the sweep cut at fraction
    /// k / frames and settled: objects stop within millimetres once contact ends, so it
    /// stands for the table mid-sweep.
    pub fn animate(
        &mut self,
        action: Action,
        frames: usize,
        renderer: &mut Renderer,
    ) -> Vec<Vec<u8>> {
        let frames = frames.max(1);
        let outcome = self.predict(action);
        let arm = self
            .model
            .timing
            .robot()
            .link_poses(&self.model.timing.home());
        let mut table = self.state.scene.clone();
        let mut image = |table: &Scene, overlay: Overlay| {
            let mut out = Vec::new();
            renderer.render_rgb(table, &arm, &overlay, &mut out);
            out
        };
        let Ok(Plan::Push { sweep, .. }) = outcome.plan else {
            let overlay = match outcome.plan {
                Ok(Plan::Pick { place, .. }) => Overlay::Pick {
                    from: table.positions[action.object],
                    to: place,
                },
                _ => Overlay::None,
            };
            table.positions = outcome.positions;
            return vec![image(&table, overlay)];
        };
        let speed = self.model.config.timing.cartesian_speed;
        let mut positions = Vec::new();
        (1..=frames)
            .map(|k| {
                let cut = PushPlan {
                    end: sweep.centre_at(k as f64 / frames as f64 * sweep.length()),
                    ..sweep
                };
                if k == frames {
                    positions.clone_from(&outcome.positions);
                } else {
                    self.sim
                        .simulate(&self.state.scene.positions, &cut, speed, &mut positions);
                }
                table.positions.clone_from(&positions);
                let overlay = Overlay::Push {
                    start: sweep.start,
                    end: sweep.end,
                    dir: sweep.dir,
                    pusher: Some(cut.end),
                };
                image(&table, overlay)
            })
            .collect()
    }

    /// Writes the state observation into `out` (length [`Task::obs_len`]): per slot
    /// (x, y, is_red, is_blue), with the goal-relative layout followed by the offset from
    /// the object's own goal centre (dx, dy = object - goal), its length and is_sorted; zeros
    /// for empty slots; then per goal (x, y, radius). Coordinates are clipped to
    /// [`Task::obs_bounds`] (only fallen objects reach them) and the offset is taken from
    /// the clipped ones; is_sorted from the true position.
    pub fn write_obs(&self, out: &mut [f32]) {
        out.fill(0.0);
        let s = &self.state.scene;
        let [bx, by] = self.coordinate_bounds();
        let stride = self.slot_len();
        for (i, (p, c)) in s.positions.iter().zip(&s.colors).enumerate() {
            let o = &mut out[stride * i..stride * (i + 1)];
            o[0] = (p[0] as f32).clamp(bx[0], bx[1]);
            o[1] = (p[1] as f32).clamp(by[0], by[1]);
            o[2 + c.index()] = 1.0;
            if stride > 4 {
                let goal = s.goal_of(i);
                o[4] = o[0] - goal[0] as f32;
                o[5] = o[1] - goal[1] as f32;
                o[6] = o[4].hypot(o[5]);
                o[7] = f32::from(u8::from(self.is_sorted(i)));
            }
        }
        let base = stride * self.slots();
        for (g, goal) in s.goals.iter().enumerate() {
            let o = &mut out[base + 3 * g..base + 3 * g + 3];
            o[0] = goal[0] as f32;
            o[1] = goal[1] as f32;
            o[2] = self.config().scene.goal_radius as f32;
        }
    }
}
