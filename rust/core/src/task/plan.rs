//! Action plans: where a pick places its object, the sweep of a push, and the arm's timing,
//! or why the action is masked. A plan is a pure function of the state (the table, the
//! episode seed and the count of valid steps), cached per state.

use super::{Action, ActionKind, Task};
use crate::config::PushModel;
use crate::footprint::to_local;
use crate::push::{self, PushPlan};
use crate::robot::same_configuration;
use crate::robot::timing::{ActionTiming, Infeasible, GRASP_SEGMENTS};
use crate::scene::{dist, observable, on_table};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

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
    /// Under `push.model = "arm"`: the timed sweep keeps starting on another IK branch than
    /// the one its footprint was planned on.
    #[error("the arm's sweep of object {0} does not start on the IK branch it was planned on")]
    BranchMismatch(usize),
    /// The arm cannot execute it.
    #[error("object {object}: {reason}")]
    Infeasible {
        /// The object.
        object: usize,
        /// The kinematic reason.
        reason: Infeasible,
    },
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

/// Place points stay this far inside the goal circle, so rounding never leaves a placed
/// object a hair outside it (m).
const PLACE_INSET: f64 = 1e-6;

/// Spacing of the fallback grid of place points (m).
const PLACEMENT_GRID: f64 = 0.005;

/// Free grid points tried for reachability before a pick is declared infeasible.
const PLACEMENT_GRID_TRIES: usize = 64;

/// How far past first contact a sweep must carry its object to count (m).
const CONTACT_MARGIN: f64 = 0.005;

/// Plans of an arm push tried, each on the IK branch the last one's timed sweep took.
const ARM_PLAN_ATTEMPTS: usize = 3;

/// Largest joint difference (rad) of one configuration reached two ways (IK along the
/// descent, and IK at the sweep's start).
const SAME_BRANCH: f64 = 1e-6;

/// Plans computed in the current state, per action slot (pick i at i, push i at n + i): a
/// memo only, since every plan is a pure function of the state, so it can be dropped at any
/// time (a decoded snapshot starts without it) and is dropped whenever the table changes.
#[derive(Debug, Clone, Default)]
pub(super) struct PlanCache(Vec<Option<Result<Plan, Invalid>>>);

impl PlanCache {
    fn get(&self, slot: usize) -> Option<&Result<Plan, Invalid>> {
        self.0.get(slot)?.as_ref()
    }

    fn insert(&mut self, slot: usize, plan: Result<Plan, Invalid>) {
        if self.0.len() <= slot {
            self.0.resize(slot + 1, None);
        }
        self.0[slot] = Some(plan);
    }

    /// Forgets every plan (the table changed).
    pub(super) fn clear(&mut self) {
        self.0.clear();
    }
}

/// splitmix64: decorrelates the per-(valid step, object) placement seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Task {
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
        if let Some(plan) = self.state.plans.get(slot) {
            return plan.clone();
        }
        let plan = match action.kind {
            ActionKind::Pick => self.plan_pick(i),
            ActionKind::Push => self.plan_push(i),
        };
        self.state.plans.insert(slot, plan.clone());
        plan
    }

    fn plan_pick(&self, i: usize) -> Result<Plan, Invalid> {
        let cfg = self.config();
        let s = &self.state.scene;
        let goal = s.goal_of(i);
        let r = cfg.scene.object_radius;
        let clearance = 2.0 * r + cfg.pick.padding;
        // Seeded by valid steps, not steps: an invalid step changes nothing, so it must leave
        // every plan (cached or not) as it was.
        let seed = mix(self.state.episode_seed ^ mix(((self.state.moves as u64) << 32) | i as u64));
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
        let timing = &self.model.timing;
        let grasp = self.arm_memo().grasp(timing, s.positions[i]);
        let mut unreachable = None;
        let pick = |q| {
            grasp
                .as_ref()
                .map_err(Clone::clone)
                .and_then(|g| timing.place(g, q))
        };
        let mut try_place = |q: [f64; 2]| match pick(q) {
            Ok(timing) => Some(Ok(Plan::Pick { place: q, timing })),
            // The arm collides grasping the object: no place point can help.
            Err(
                reason @ Infeasible::Collision {
                    segment: 0..GRASP_SEGMENTS,
                    ..
                },
            ) => Some(Err(Invalid::Infeasible { object: i, reason })),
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
            let (sin, cos) = libm::sincos(phi);
            let q = observable([goal[0] + rho * cos, goal[1] + rho * sin]);
            if free(q) {
                if let Some(plan) = try_place(q) {
                    return plan;
                }
            }
        }
        // A crowded goal can have free room that random draws keep missing: scan a grid.
        let step = PLACEMENT_GRID;
        let cells = (radius / step).floor() as i64;
        let mut grid: Vec<[f64; 2]> = (-cells..=cells)
            .flat_map(|a| (-cells..=cells).map(move |b| [a as f64 * step, b as f64 * step]))
            .filter(|o| libm::hypot(o[0], o[1]) <= radius - PLACE_INSET)
            .map(|o| observable([goal[0] + o[0], goal[1] + o[1]]))
            .filter(|&q| free(q))
            .collect();
        for k in 0..grid.len().min(PLACEMENT_GRID_TRIES) {
            let pick = rng.random_range(k..grid.len());
            grid.swap(k, pick);
            if let Some(plan) = try_place(grid[k]) {
                return plan;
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
        let timing = &self.model.timing;
        let no_sweep = |reason| Invalid::NoSweep { object: i, reason };
        let infeasible = |reason| Invalid::Infeasible { object: i, reason };
        match cfg.push.model {
            PushModel::Paper => {
                let sweep = push::plan_push(
                    &s.positions,
                    i,
                    s.goal_of(i),
                    cfg.scene.object_radius,
                    cfg.robot.base_radius,
                    &cfg.push,
                )
                .map_err(no_sweep)?;
                self.check_reach(i, &sweep, 0.5 * cfg.push.pusher_width, None)?;
                let timing = self
                    .arm_memo()
                    .push(timing, sweep.start, sweep.end)
                    .map_err(infeasible)?;
                Ok(Plan::Push { sweep, timing })
            }
            // The footprint a plan clears and stops by must be the one the arm executes:
            // planned on the branch nearest home, the timed sweep may start on another (the
            // nearest collides, say); then the plan is made again on the branch it took.
            PushModel::Arm => {
                let mut reference = timing.home();
                for _ in 0..ARM_PLAN_ATTEMPTS {
                    let plan = self
                        .arm_memo()
                        .arm_plan(&s.positions, i, s.goal_of(i), cfg, timing, &reference)
                        .map_err(no_sweep)?;
                    let [_, u1, v0, v1] = plan
                        .start
                        .bounds(plan.sweep.start, plan.sweep.dir)
                        .expect("a planned footprint is not empty");
                    self.check_reach(i, &plan.sweep, u1, Some((v0, v1)))?;
                    let timed = self
                        .arm_memo()
                        .push(timing, plan.sweep.start, plan.sweep.end)
                        .map_err(infeasible)?;
                    let executed = timed.sweep().expect("a push has a sweep").config_at(0.0);
                    if same_configuration(&executed, &plan.config, SAME_BRANCH) {
                        return Ok(Plan::Push {
                            sweep: plan.sweep,
                            timing: timed,
                        });
                    }
                    reference = executed;
                }
                Err(Invalid::BranchMismatch(i))
            }
        }
    }

    /// [`Invalid::SweepMissesObject`] if the pusher along `sweep` (its front `front` ahead
    /// of the tool, its sides, if narrow, at `sides` across) cannot reach object `i`.
    fn check_reach(
        &self,
        i: usize,
        sweep: &PushPlan,
        front: f64,
        sides: Option<(f64, f64)>,
    ) -> Result<(), Invalid> {
        let r = self.config().scene.object_radius;
        let [along, across] = to_local(self.state.scene.positions[i], sweep.start, sweep.dir);
        let reach = along - (front + r);
        // The arm's footprint is narrow: an object beside its line is never touched.
        let beside = sides.is_some_and(|(v0, v1)| across < v0 - r || across > v1 + r);
        if beside || sweep.length() <= reach + CONTACT_MARGIN {
            return Err(Invalid::SweepMissesObject(i));
        }
        Ok(())
    }
}
