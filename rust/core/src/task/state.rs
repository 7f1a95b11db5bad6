//! The task's snapshot: everything that defines its future, for branching planners.

use super::plan::PlanCache;
use super::{Status, Task, TaskError};
use crate::render::Overlay;
use crate::scene::Scene;
use rand_chacha::ChaCha8Rng;

/// Everything that defines the task's future: snapshot it to branch.
#[derive(Debug, Clone)]
pub struct TaskState {
    pub(super) scene: Scene,
    /// Seeds successive episodes.
    pub(super) stream: ChaCha8Rng,
    /// Seeds this episode's place points.
    pub(super) episode_seed: u64,
    /// The last valid action, drawn by [`Task::draw`].
    pub(super) last: Overlay,
    /// Slots of the task that took the snapshot.
    pub(super) slots: usize,
    pub(super) steps: usize,
    /// Valid steps this episode (the table changed): seeds the place points.
    pub(super) moves: usize,
    pub(super) elapsed: f64,
    pub(super) status: Status,
    pub(super) plans: PlanCache,
}

impl Task {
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
}
