//! The execution interface: an action's plan in, the table after it out.
//!
//! The planners always predict with the 2D engine ([`Planar`]: the pick places its object,
//! the push runs in rapier2d); an env executes its steps with whichever engine its config
//! names ([`crate::physics3d::Spatial`] for `physics.execution = "3d"`), and the task does
//! not care which one ran.

use crate::config::{Config, PushModel};
use crate::physics::PushSim;
use crate::physics3d::{Report, Spatial};
use crate::push::PushPlan;
use crate::robot::timing::ActionTiming;
use crate::robot::Ur5;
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
    ) {
        match &self.arm {
            None => {
                let cut = PushPlan {
                    end: sweep.centre_at(fraction * sweep.length()),
                    ..*sweep
                };
                let plan = if fraction >= 1.0 { sweep } else { &cut };
                self.sim.simulate(positions, plan, self.speed, out);
            }
            Some((robot, band)) => {
                let cut = timing
                    .sweep()
                    .and_then(|s| s.cartesian_until(fraction * s.duration))
                    .expect("a push has a Cartesian sweep");
                self.sim
                    .simulate_arm(positions, sweep, &cut, robot, *band, self.speed, out);
            }
        }
    }
}

impl Engine for Planar {
    fn execute(&mut self, scene: &Scene, action: Action, plan: &Plan) -> Execution {
        let mut positions = scene.positions.clone();
        match plan {
            Plan::Pick { place, .. } => positions[action.object] = *place,
            Plan::Push { sweep, timing } => {
                self.sweep(&scene.positions, sweep, timing, 1.0, &mut positions)
            }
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
