//! The execution interface: an action's plan in, the table after it out.
//!
//! The planners always predict with the 2D engine ([`Planar`]: the pick places its object,
//! the push runs in rapier2d); an env executes its steps with whichever engine its config
//! names ([`crate::physics3d::Spatial`] for `physics.execution = "3d"`), and the task does
//! not care which one ran.

use crate::config::Config;
use crate::physics::PushSim;
use crate::physics3d::{Report, Spatial};
use crate::push::PushPlan;
use crate::scene::Scene;
use crate::task::{Action, Plan};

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
/// in rapier2d with the sweep's pusher.
pub struct Planar {
    sim: PushSim,
    /// Pusher speed along the sweep (m/s): the Cartesian tool speed.
    speed: f64,
}

impl Planar {
    /// The 2D engine of `config`.
    pub fn new(config: &Config) -> Planar {
        Planar {
            sim: PushSim::new(config),
            speed: config.timing.cartesian_speed,
        }
    }

    /// Simulates the sweep `sweep` of the objects at `positions`, the result into `out`.
    pub fn sweep(&mut self, positions: &[[f64; 2]], sweep: &PushPlan, out: &mut Vec<[f64; 2]>) {
        self.sim.simulate(positions, sweep, self.speed, out);
    }
}

impl Engine for Planar {
    fn execute(&mut self, scene: &Scene, action: Action, plan: &Plan) -> Execution {
        let mut positions = scene.positions.clone();
        match plan {
            Plan::Pick { place, .. } => positions[action.object] = *place,
            Plan::Push { sweep, .. } => self.sweep(&scene.positions, sweep, &mut positions),
        }
        Execution {
            positions,
            report: None,
        }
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
