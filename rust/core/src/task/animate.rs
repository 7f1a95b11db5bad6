//! Frames of the task: the table as it stands, and an action's sweep animated.

use super::{Action, Plan, Task, TaskError};
use crate::config::PushModel;
use crate::render::{Overlay, Renderer};
use crate::scene::Scene;

/// Most frames of one animation: each costs a push simulation and an image.
pub const MAX_FRAMES: usize = 1000;

impl Task {
    /// Draws the table, the arm at home and the last action into `out` (RGB bytes).
    pub fn draw(&self, renderer: &mut Renderer, out: &mut Vec<u8>) {
        let arm = self
            .model
            .timing
            .robot()
            .link_poses(&self.model.timing.home());
        renderer.render_rgb(&self.state.scene, &arm, &self.state.last, out);
    }

    /// Frames of `action` for an animation, without changing the task: `frames` (1 to
    /// [`MAX_FRAMES`]) RGB images
    /// of its sweep, pusher drawn where it is (under `push.model = "arm"`, with the arm at
    /// its configuration then), the last one the executed outcome (a pick or an invalid
    /// action gives that one image). Frame k shows the sweep cut at fraction
    /// k / frames and settled: objects stop within millimetres once contact ends, so it
    /// stands for the table mid-sweep.
    pub fn animate(
        &mut self,
        action: Action,
        frames: usize,
        renderer: &mut Renderer,
    ) -> Result<Vec<Vec<u8>>, TaskError> {
        if !(1..=MAX_FRAMES).contains(&frames) {
            return Err(TaskError::FrameCount(frames));
        }
        let outcome = self.predict(action);
        let robot = self.model.timing.robot();
        let home = robot.link_poses(&self.model.timing.home());
        let mut table = self.state.scene.clone();
        let mut image = |table: &Scene, arm: &[_], overlay: Overlay| {
            let mut out = Vec::new();
            renderer.render_rgb(table, arm, &overlay, &mut out);
            out
        };
        let Ok(Plan::Push { sweep, timing }) = outcome.plan else {
            let overlay = match outcome.plan {
                Ok(Plan::Pick { place, .. }) => Overlay::Pick {
                    from: table.positions[action.object],
                    to: place,
                },
                _ => Overlay::None,
            };
            table.positions = outcome.positions;
            return Ok(vec![image(&table, &home, overlay)]);
        };
        let arm_mode = self.model.config.push.model == PushModel::Arm;
        let mut positions = Vec::new();
        Ok((1..=frames)
            .map(|k| {
                let fraction = k as f64 / frames as f64;
                if k == frames {
                    positions.clone_from(&outcome.positions);
                } else {
                    self.planar.sweep(
                        &self.state.scene.positions,
                        &sweep,
                        &timing,
                        fraction,
                        &mut positions,
                    );
                }
                table.positions.clone_from(&positions);
                // The arm where the sweep has it at the cut (the physics' cut is by time,
                // the block's by length); the block's frames keep the arm at home.
                let (arm, pusher) = match (arm_mode, timing.sweep()) {
                    (true, Some(seg)) => {
                        let q = seg.config_at(fraction * seg.duration);
                        let tool = robot.fk(&q).translation.vector;
                        (robot.link_poses(&q), [tool.x, tool.y])
                    }
                    _ => (home.clone(), sweep.centre_at(fraction * sweep.length())),
                };
                let overlay = Overlay::Push {
                    start: sweep.start,
                    end: sweep.end,
                    dir: sweep.dir,
                    pusher: Some(pusher),
                };
                image(&table, &arm, overlay)
            })
            .collect())
    }
}
