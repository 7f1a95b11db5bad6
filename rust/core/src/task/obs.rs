//! Observations: the state vector, its bounds, and the table rebuilt from one.

use super::Task;
use crate::config::StateLayout;
use crate::scene::{Color, Scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Margin around the table in the observation bounds (m).
const OBS_MARGIN: f64 = 0.5;

impl Task {
    /// Floats per slot in the state observation (4 or 8, by `task.state_layout`).
    pub fn slot_len(&self) -> usize {
        self.config().task.state_layout.slot_len()
    }

    /// Length of the state observation: [`Task::slot_len`] per slot, 3 per goal.
    pub fn obs_len(&self) -> usize {
        self.slot_len() * self.slots() + 6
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
                high.extend([span_x, span_y, libm::hypotf(span_x, span_y), 1.0]);
            }
        }
        for _ in 0..2 {
            low.extend([bx[0], by[0], 0.0]);
            high.extend([bx[1], by[1], radius]);
        }
        (low, high)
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
                o[6] = libm::hypotf(o[4], o[5]);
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
