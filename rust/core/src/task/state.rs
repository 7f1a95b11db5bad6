//! The task's snapshot: everything that defines its future, for branching planners, and its
//! byte encoding, for pickling and checkpoints.

use super::plan::PlanCache;
use super::{Status, Task, TaskError};
use crate::render::Overlay;
use crate::scene::Scene;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Everything that defines the task's future: snapshot it to branch.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// Not encoded: plans are pure functions of the rest, recomputed when asked for.
    #[serde(skip)]
    pub(super) plans: PlanCache,
}

/// Why bytes do not decode to a [`TaskState`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SnapshotError {
    /// The bytes do not start with the snapshot header.
    #[error("not a forearm_push task snapshot")]
    NotASnapshot,
    /// The snapshot was written in another format version.
    #[error("task snapshot format {found} is not supported (this build reads format {supported})")]
    Version {
        /// The version in the bytes.
        found: u32,
        /// The version this build reads and writes.
        supported: u32,
    },
    /// The payload is truncated or corrupt.
    #[error("corrupt task snapshot: {0}")]
    Corrupt(String),
    /// The payload decodes but describes no task state.
    #[error("inconsistent task snapshot: {0}")]
    Inconsistent(String),
}

/// The first bytes of every encoded snapshot.
const MAGIC: &[u8; 4] = b"FPTS";

/// The encoding's version: bump it whenever [`TaskState`] or a type in it changes shape.
pub const SNAPSHOT_FORMAT: u32 = 1;

impl TaskState {
    /// The snapshot as bytes: a header (magic, the format version), then the state in
    /// postcard's encoding (floats bit-exact). The plan cache is left out.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&SNAPSHOT_FORMAT.to_le_bytes());
        postcard::to_extend(self, out).expect("a task state always encodes")
    }

    /// A snapshot from [`TaskState::to_bytes`], checked for the header, the format version
    /// and the state's own consistency (lengths, slots, finite numbers).
    pub fn from_bytes(bytes: &[u8]) -> Result<TaskState, SnapshotError> {
        let payload = bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or(SnapshotError::NotASnapshot)?;
        let (version, payload) = payload
            .split_first_chunk::<4>()
            .ok_or(SnapshotError::NotASnapshot)?;
        let found = u32::from_le_bytes(*version);
        if found != SNAPSHOT_FORMAT {
            return Err(SnapshotError::Version {
                found,
                supported: SNAPSHOT_FORMAT,
            });
        }
        let (state, rest): (TaskState, &[u8]) = postcard::take_from_bytes(payload)
            .map_err(|e| SnapshotError::Corrupt(e.to_string()))?;
        if !rest.is_empty() {
            return Err(SnapshotError::Corrupt(format!(
                "{} trailing bytes",
                rest.len()
            )));
        }
        state.check()?;
        Ok(state)
    }

    /// What a decoded state must satisfy for the task to step it without failing.
    fn check(&self) -> Result<(), SnapshotError> {
        let bad = |what: String| Err(SnapshotError::Inconsistent(what));
        let s = &self.scene;
        if s.positions.len() != s.colors.len() {
            return bad(format!(
                "{} positions but {} colours",
                s.positions.len(),
                s.colors.len()
            ));
        }
        if s.positions.len() > self.slots {
            return bad(format!(
                "{} objects in {} slots",
                s.positions.len(),
                self.slots
            ));
        }
        let finite = s
            .positions
            .iter()
            .chain(&s.goals)
            .flatten()
            .all(|v| v.is_finite());
        if !finite || !self.elapsed.is_finite() {
            return bad("a non-finite position or elapsed time".into());
        }
        if self.moves > self.steps {
            return bad(format!("{} valid steps of {}", self.moves, self.steps));
        }
        Ok(())
    }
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

    /// A snapshot without the plan cache, to roll back to: cheaper than
    /// [`Task::get_state`], and restoring it gives the same future, plans being pure.
    pub fn checkpoint(&mut self) -> TaskState {
        let plans = std::mem::take(&mut self.state.plans);
        let out = self.state.clone();
        self.state.plans = plans;
        out
    }

    /// Restores a snapshot this task took itself.
    pub(crate) fn restore(&mut self, state: TaskState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::robot::timing::Timing;
    use crate::robot::Ur5;
    use crate::task::Model;
    use std::sync::Arc;

    fn task() -> Task {
        let config = Config::default();
        let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
        Task::new(Arc::new(Model { config, timing }))
    }

    /// Steps `actions` and returns every reward's and position's bits.
    fn future(task: &mut Task, actions: &[i64]) -> Vec<u64> {
        let mut out = Vec::new();
        for &a in actions {
            let r = task.step(a).unwrap();
            out.push(r.reward.to_bits());
            out.extend(task.scene().positions.iter().flatten().map(|v| v.to_bits()));
            if r.status != Status::Running {
                task.reset(None).unwrap();
            }
        }
        out
    }

    #[test]
    fn decoded_snapshots_have_the_same_future() {
        let mut t = task();
        t.reset(Some(5)).unwrap();
        t.step(0).unwrap();
        t.step(19).unwrap();
        let bytes = t.get_state().to_bytes();
        let actions = [1, 12, 2, 13, 3, 4, 5, 6, 7, 8, 9, 0, 1, 2, 3];
        let expected = future(&mut t, &actions);
        let mut other = task();
        other
            .set_state(TaskState::from_bytes(&bytes).unwrap())
            .unwrap();
        assert_eq!(future(&mut other, &actions), expected);
    }

    #[test]
    fn bad_bytes_are_named() {
        let mut t = task();
        t.reset(Some(1)).unwrap();
        let bytes = t.get_state().to_bytes();
        assert_eq!(
            TaskState::from_bytes(b"nope").unwrap_err(),
            SnapshotError::NotASnapshot
        );
        let mut newer = bytes.clone();
        newer[4] = 9;
        assert!(matches!(
            TaskState::from_bytes(&newer),
            Err(SnapshotError::Version { found: 9, .. })
        ));
        assert!(matches!(
            TaskState::from_bytes(&bytes[..bytes.len() - 3]),
            Err(SnapshotError::Corrupt(_))
        ));
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            TaskState::from_bytes(&longer),
            Err(SnapshotError::Corrupt(_))
        ));
        let mut state = t.get_state();
        state.scene.colors.pop();
        assert!(matches!(
            TaskState::from_bytes(&state.to_bytes()),
            Err(SnapshotError::Inconsistent(_))
        ));
    }
}
