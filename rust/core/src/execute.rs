//! The execution interface: an action's plan in, the table after it out.
//!
//! The planners always predict with the 2D engine ([`Planar`]: the pick places its object,
//! the push runs in rapier2d); an env executes its steps with whichever engine its config
//! names ([`crate::physics3d::Spatial`] for `physics.execution = "3d"`), and the task does
//! not care which one ran.

use crate::config::{Config, PushModel};
use crate::physics::{Influence, PushOutcome, PushSim};
use crate::physics3d::{Report, Spatial};
use crate::push::PushPlan;
use crate::robot::timing::ActionTiming;
use crate::robot::Ur5;
use crate::scene::Scene;
use crate::task::{Action, Model, Plan};
use std::sync::Mutex;

/// What executing an action did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Execution {
    /// Object centres afterwards, in the scene's order (projected onto the table).
    pub positions: Vec<[f64; 2]>,
    /// What the 3D engine saw (contacts, toppled and fallen objects); `None` from the 2D one.
    pub report: Option<Report>,
}

/// Executes a feasible action's plan on a table.
pub trait Engine: Send {
    /// Executes `plan`, the plan of `action`, on `scene`.
    fn execute(&mut self, scene: &Scene, action: Action, plan: &Plan) -> Execution;
}

/// The 2D engine: a pick puts its object at the place point, a push is simulated top-down
/// in rapier2d with the sweep's pusher: the block, or the arm's footprint along its timed
/// sweep (`push.model = "arm"`).
pub struct Planar {
    sim: PushSim,
    /// Pusher speed along the sweep (m/s): the Cartesian tool speed.
    speed: f64,
    /// Under `push.model = "arm"`: the robot and the object-height band.
    arm: Option<(Ur5, f64)>,
}

impl Planar {
    /// The 2D engine of `config` for the arm `robot`.
    pub fn new(config: &Config, robot: &Ur5) -> Planar {
        Planar {
            sim: PushSim::new(config),
            speed: config.timing.cartesian_speed,
            arm: (config.push.model == PushModel::Arm)
                .then(|| (robot.clone(), config.scene.object_height)),
        }
    }

    /// Simulates the push `sweep` timed by `timing` of the objects at `positions`, cut
    /// `fraction` of the way along it (1: the whole push), the result into `out`.
    pub fn sweep(
        &mut self,
        positions: &[[f64; 2]],
        sweep: &PushPlan,
        timing: &ActionTiming,
        fraction: f64,
        out: &mut Vec<[f64; 2]>,
    ) -> PushOutcome {
        match &self.arm {
            None => {
                let cut = PushPlan {
                    end: sweep.centre_at(fraction * sweep.length()),
                    ..*sweep
                };
                let plan = if fraction >= 1.0 { sweep } else { &cut };
                self.sim.simulate(positions, plan, self.speed, out)
            }
            Some((robot, band)) => {
                let cut = timing
                    .sweep()
                    .and_then(|s| s.cartesian_until(fraction * s.duration))
                    .expect("a push has a Cartesian sweep");
                self.sim
                    .simulate_arm(positions, sweep, &cut, robot, *band, self.speed, out)
            }
        }
    }

    /// As [`Engine::execute`], the table after it with what a push read of the table
    /// (`None` for a pick, which reads nothing but its place point).
    pub fn execute_traced(
        &mut self,
        scene: &Scene,
        action: Action,
        plan: &Plan,
    ) -> (Vec<[f64; 2]>, Option<Influence>) {
        let mut positions = scene.positions.clone();
        let influence = match plan {
            Plan::Pick { place, .. } => {
                positions[action.object] = *place;
                None
            }
            Plan::Push { sweep, timing } => {
                let outcome = self.sweep(&scene.positions, sweep, timing, 1.0, &mut positions);
                Some(outcome.influence)
            }
        };
        (positions, influence)
    }
}

impl Engine for Planar {
    fn execute(&mut self, scene: &Scene, action: Action, plan: &Plan) -> Execution {
        Execution {
            positions: self.execute_traced(scene, action, plan).0,
            report: None,
        }
    }
}

/// Spare 2D engines for predictions run in parallel: each prediction takes one for itself
/// (a simulator has state), and gives it back. Results do not depend on which engine runs
/// which push ([`PushSim`] starts every push from a fresh world).
#[derive(Default)]
pub struct PlanarPool {
    spare: Mutex<Vec<Planar>>,
}

impl PlanarPool {
    /// Runs `f` on a spare engine of `model`, built if none is spare.
    pub fn with<R>(&self, model: &Model, f: impl FnOnce(&mut Planar) -> R) -> R {
        // A panic elsewhere leaves the list of spares whole: poisoning is ignored.
        let spare = self.spare.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut engine = spare.unwrap_or_else(|| Planar::new(&model.config, model.timing.robot()));
        let out = f(&mut engine);
        self.spare
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(engine);
        out
    }
}

impl Engine for Spatial {
    fn execute(&mut self, scene: &Scene, action: Action, plan: &Plan) -> Execution {
        let (timing, pick) = match plan {
            Plan::Pick { timing, .. } => (timing, Some(action.object)),
            Plan::Push { timing, .. } => (timing, None),
        };
        let mut positions = Vec::with_capacity(scene.len());
        let report = self.run(&scene.positions, timing, pick, &mut positions);
        Execution {
            positions,
            report: Some(report),
        }
    }
}
