//! Many tasks stepped in parallel on a thread pool, writing into preallocated buffers.
//!
//! Each env owns its seed stream, and envs never share state, so results are bit-identical
//! whatever the thread count, and identical to the same tasks stepped one by one. A call
//! that fails leaves every env and buffer as it found them: the envs are checkpointed
//! (cheaply, without their plan caches) and rolled back, since an autoreset can fail after
//! other envs have stepped.

use crate::pool::ProcessPool;
use crate::render::{RenderError, Renderer};
use crate::robot::timing::Motion;
use crate::task::{ActionKind, Model, Status, Task, TaskError, TaskState};
use rayon::prelude::*;
use std::sync::Arc;

/// Most envs in a batch.
pub const MAX_ENVS: usize = 1 << 16;

/// Most threads of a batch's pool (0 is one per core).
pub const MAX_THREADS: usize = 1024;

/// When a finished env starts its next episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autoreset {
    /// On the step after the one that ended it, ignoring that step's action (Gymnasium's
    /// default): that step returns the new episode's first observation, reward 0.
    NextStep,
    /// In the step that ended it (stable-baselines3): the final observation is kept in
    /// [`Buffers::final_obs`] and the returned one starts the next episode.
    SameStep,
}

/// Why a batch call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    /// Zero envs, or more than [`MAX_ENVS`]; more threads than [`MAX_THREADS`].
    #[error("{what} = {value} is out of range: in [{min}, {max}]")]
    Size {
        /// `n_envs` or `threads`.
        what: &'static str,
        /// The value given.
        value: usize,
        /// The least allowed.
        min: usize,
        /// The most allowed.
        max: usize,
    },
    /// The thread pool could not be built.
    #[error("cannot build a pool of {threads} threads: {message}")]
    ThreadPool {
        /// Threads asked for.
        threads: usize,
        /// The OS error.
        message: String,
    },
    /// Input of the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The number of envs.
        expected: usize,
    },
    /// The pixel renderer could not be built.
    #[error("pixel observations: {0}")]
    Render(RenderError),
    /// One env failed.
    #[error("env {index}: {error}")]
    Env {
        /// Which env.
        index: usize,
        /// Its error.
        error: TaskError,
    },
}

/// Per-env step results, one entry (or one row) per env; overwritten by every call.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Buffers {
    /// Observations, `n_envs x obs_len`.
    pub obs: Vec<f32>,
    /// Action masks, `n_envs x n_actions`, as of the last [`Batch::masks`] call: masks cost
    /// a plan per action, so they are computed only when asked for.
    pub masks: Vec<bool>,
    /// Rewards.
    pub rewards: Vec<f64>,
    /// Episode ended by the task (success, fallen, stuck).
    pub terminated: Vec<bool>,
    /// Episode cut by the step limit.
    pub truncated: Vec<bool>,
    /// The step was an autoreset (NextStep: no action was taken).
    pub reset: Vec<bool>,
    /// Action duration (s).
    pub duration: Vec<f64>,
    /// Seconds spent in the episode, as of the returned step.
    pub elapsed: Vec<f64>,
    /// Whether the action was valid.
    pub action_valid: Vec<bool>,
    /// 0 pick, 1 push.
    pub action_kind: Vec<u8>,
    /// The action's object slot.
    pub action_object: Vec<u32>,
    /// Objects the action moved.
    pub objects_moved: Vec<u32>,
    /// Sorted objects after the step.
    pub sorted: Vec<u32>,
    /// All sorted.
    pub is_success: Vec<bool>,
    /// Episode status after the step: 0 running, 1 success, 2 fallen, 3 stuck, 4 toppled (and 0 for
    /// an episode cut by the step limit).
    pub status: Vec<u8>,
    /// Contacts (link, object, motion) the 3D execution saw (0 under the 2D one).
    pub contacts: Vec<u32>,
    /// Of those, the ones outside the sweep (every one of a pick).
    pub contacts_outside_sweep: Vec<u32>,
    /// SameStep only: the observation that ended the episode, `n_envs x obs_len` (rows of
    /// envs that did not finish are left as they were).
    pub final_obs: Vec<f32>,
}

/// One env's pixel observation: its renderer and images.
struct Painter {
    renderer: Renderer,
    pixels: Vec<u8>,
    /// SameStep: the image that ended the last episode.
    final_pixels: Vec<u8>,
}

/// N tasks of one model on a thread pool.
pub struct Batch {
    tasks: Vec<Task>,
    /// Per env, when observations carry pixels.
    painters: Vec<Option<Painter>>,
    /// Envs whose episode ended in the last step (NextStep resets them on the next).
    done: Vec<bool>,
    pool: ProcessPool,
    autoreset: Autoreset,
    buffers: Buffers,
    /// The masks buffer is behind the envs' state.
    masks_stale: bool,
}

/// One env's slice of every buffer.
struct Row<'a> {
    obs: &'a mut [f32],
    final_obs: &'a mut [f32],
    painter: Option<&'a mut Painter>,
}

impl Batch {
    /// `n_envs` tasks of `model` on `threads` threads (0: one per core).
    pub fn new(
        model: Arc<Model>,
        n_envs: usize,
        threads: usize,
        autoreset: Autoreset,
    ) -> Result<Batch, BatchError> {
        for (what, value, min, max) in [
            ("n_envs", n_envs, 1, MAX_ENVS),
            ("threads", threads, 0, MAX_THREADS),
        ] {
            if !(min..=max).contains(&value) {
                return Err(BatchError::Size {
                    what,
                    value,
                    min,
                    max,
                });
            }
        }
        let pool = ProcessPool::new(threads).map_err(|e| BatchError::ThreadPool {
            threads,
            message: e.to_string(),
        })?;
        let tasks: Vec<Task> = (0..n_envs).map(|_| Task::new(model.clone())).collect();
        let config = &model.config;
        let painters = (0..n_envs)
            .map(|_| {
                if !config.task.obs_mode.has_pixels() {
                    return Ok(None);
                }
                let r = &config.render;
                let renderer = Renderer::new(r.pixel_width, r.pixel_height, config)?;
                let len = r.pixel_width as usize * r.pixel_height as usize * 3;
                Ok(Some(Painter {
                    renderer,
                    pixels: vec![0; len],
                    final_pixels: vec![0; len],
                }))
            })
            .collect::<Result<Vec<_>, RenderError>>()
            .map_err(BatchError::Render)?;
        let (obs_len, n_actions) = (tasks[0].obs_len(), tasks[0].n_actions());
        let buffers = Buffers {
            obs: vec![0.0; n_envs * obs_len],
            masks: vec![false; n_envs * n_actions],
            rewards: vec![0.0; n_envs],
            terminated: vec![false; n_envs],
            truncated: vec![false; n_envs],
            reset: vec![false; n_envs],
            duration: vec![0.0; n_envs],
            elapsed: vec![0.0; n_envs],
            action_valid: vec![false; n_envs],
            action_kind: vec![0; n_envs],
            action_object: vec![0; n_envs],
            objects_moved: vec![0; n_envs],
            sorted: vec![0; n_envs],
            is_success: vec![false; n_envs],
            status: vec![0; n_envs],
            contacts: vec![0; n_envs],
            contacts_outside_sweep: vec![0; n_envs],
            final_obs: vec![0.0; n_envs * obs_len],
        };
        Ok(Batch {
            tasks,
            painters,
            done: vec![false; n_envs],
            pool,
            autoreset,
            buffers,
            masks_stale: true,
        })
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Always false: a batch has at least one env.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// Threads in the pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// The envs, to read their tables.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// Writes every env's pixel observation of the last call (or, with `finals`, the
    /// images that ended episodes in the last SameStep step), one after the other, into
    /// `out`; false when observations carry no pixels.
    pub fn write_pixels(&self, finals: bool, out: &mut Vec<u8>) -> bool {
        out.clear();
        for p in &self.painters {
            let Some(p) = p else { return false };
            out.extend_from_slice(if finals { &p.final_pixels } else { &p.pixels });
        }
        true
    }

    /// Draws every env with `renderer`, one frame after the other, into `out`.
    pub fn render_frames(&self, renderer: &mut Renderer, out: &mut Vec<u8>) {
        out.clear();
        let mut frame = Vec::new();
        for task in &self.tasks {
            task.draw(renderer, &mut frame);
            out.extend_from_slice(&frame);
        }
    }

    /// A test hook: env `index`'s next step panics halfway ([`Task::panic_next_step`]),
    /// inside the thread pool; false when there is no such env.
    pub fn panic_next_step(&mut self, index: usize) -> bool {
        self.tasks
            .get_mut(index)
            .map(Task::panic_next_step)
            .is_some()
    }

    /// The buffers of the last call.
    pub fn buffers(&self) -> &Buffers {
        &self.buffers
    }

    fn check_len(&self, what: &'static str, got: usize) -> Result<(), BatchError> {
        if got == self.len() {
            Ok(())
        } else {
            Err(BatchError::Length {
                what,
                got,
                expected: self.len(),
            })
        }
    }

    /// Resets every env: `seeds[i]` restarts env i's seed stream (`None` continues it).
    /// Writes the observations. On an error (the lowest failing env is named) every env and
    /// every buffer is as it was before the call.
    pub fn reset(&mut self, seeds: &[Option<u64>]) -> Result<(), BatchError> {
        self.check_len("seeds", seeds.len())?;
        let before = self.checkpoint();
        let obs_len = self.tasks[0].obs_len();
        let b = &mut self.buffers;
        let tasks = &mut self.tasks;
        let painters = &mut self.painters;
        self.masks_stale = true;
        let results: Vec<Result<(), TaskError>> = self.pool.install(|| {
            tasks
                .par_iter_mut()
                .zip(painters.par_iter_mut())
                .zip(b.obs.par_chunks_mut(obs_len))
                .zip(seeds.par_iter())
                .map(|(((task, painter), obs), &seed)| {
                    task.reset(seed)?;
                    task.write_obs(obs);
                    if let Some(p) = painter {
                        task.draw(&mut p.renderer, &mut p.pixels);
                    }
                    Ok(())
                })
                .collect()
        });
        if let Err((index, error)) = all_ok(results) {
            self.roll_back(before);
            return Err(BatchError::Env { index, error });
        }
        self.done.fill(false);
        self.buffers.reset.fill(true);
        Ok(())
    }

    /// What a failed call restores: every env's state, which ones are done, and the final
    /// observations (the other buffers are rewritten from the states, or left untouched).
    fn checkpoint(&mut self) -> Checkpoint {
        let same_step = self.autoreset == Autoreset::SameStep;
        Checkpoint {
            states: self.tasks.iter_mut().map(Task::checkpoint).collect(),
            done: self.done.clone(),
            final_obs: same_step.then(|| self.buffers.final_obs.clone()),
            final_pixels: self
                .painters
                .iter()
                .map(|p| {
                    p.as_ref()
                        .filter(|_| same_step)
                        .map(|p| p.final_pixels.clone())
                })
                .collect(),
        }
    }

    /// Puts every env and buffer back as [`Batch::checkpoint`] found them.
    fn roll_back(&mut self, before: Checkpoint) {
        let obs_len = self.tasks[0].obs_len();
        for (((task, state), obs), (painter, finals)) in self
            .tasks
            .iter_mut()
            .zip(before.states)
            .zip(self.buffers.obs.chunks_mut(obs_len))
            .zip(self.painters.iter_mut().zip(before.final_pixels))
        {
            task.restore(state);
            // The buffers held each env's observation of its state, which is back.
            task.write_obs(obs);
            if let Some(p) = painter {
                task.draw(&mut p.renderer, &mut p.pixels);
                if let Some(finals) = finals {
                    p.final_pixels = finals;
                }
            }
        }
        self.done = before.done;
        if let Some(final_obs) = before.final_obs {
            self.buffers.final_obs = final_obs;
        }
        self.masks_stale = true;
    }

    /// Action masks of every env, `n_envs x n_actions`, computed in parallel if anything
    /// changed since the last call. An env that NextStep will reset on its next step has
    /// every action valid: the action is ignored, and an all-false mask breaks samplers.
    pub fn masks(&mut self) -> &[bool] {
        if self.masks_stale {
            let n_actions = self.tasks[0].n_actions();
            let ignored = self.autoreset == Autoreset::NextStep;
            let (tasks, done) = (&mut self.tasks, &self.done);
            let masks = &mut self.buffers.masks;
            self.pool.install(|| {
                tasks
                    .par_iter_mut()
                    .zip(done.par_iter())
                    .zip(masks.par_chunks_mut(n_actions))
                    .for_each(|((task, &done), out)| {
                        if done && ignored {
                            out.fill(true);
                        } else {
                            task.write_masks(out);
                        }
                    });
            });
            self.masks_stale = false;
        }
        &self.buffers.masks
    }

    /// Steps every env with its action, autoresetting finished ones as configured.
    /// Writes every buffer but the masks. On an error (an out-of-range action, a masked one
    /// under `invalid_action = "raise"`, or an autoreset that found no playable table; the
    /// lowest failing env is named) every env and every buffer is as it was before the
    /// call, as if no env had stepped: the envs that stepped are rolled back.
    pub fn step(&mut self, actions: &[i64]) -> Result<(), BatchError> {
        self.check_len("actions", actions.len())?;
        // Check every action first, so a bad one leaves every env as it was.
        for (index, (task, &a)) in self.tasks.iter_mut().zip(actions).enumerate() {
            let checked = if self.done[index] && self.autoreset == Autoreset::NextStep {
                task.decode(a).map(|_| ())
            } else {
                task.check(a).map(|_| ())
            };
            checked.map_err(|error| BatchError::Env { index, error })?;
        }
        let before = self.checkpoint();
        let obs_len = self.tasks[0].obs_len();
        let autoreset = self.autoreset;
        self.masks_stale = true;
        let b = &mut self.buffers;
        let rows = b
            .obs
            .chunks_mut(obs_len)
            .zip(b.final_obs.chunks_mut(obs_len))
            .zip(self.painters.iter_mut())
            .map(|((obs, final_obs), painter)| Row {
                obs,
                final_obs,
                painter: painter.as_mut(),
            })
            .collect::<Vec<_>>();
        let scalars = self
            .tasks
            .iter_mut()
            .zip(self.done.iter_mut())
            .zip(actions)
            .zip(rows)
            .collect::<Vec<_>>();
        let results: Vec<Result<Scalars, TaskError>> = self.pool.install(|| {
            scalars
                .into_par_iter()
                .map(|(((task, done), &a), row)| step_one(task, done, a, row, autoreset))
                .collect()
        });
        let results = match all_ok(results) {
            Ok(results) => results,
            Err((index, error)) => {
                self.roll_back(before);
                return Err(BatchError::Env { index, error });
            }
        };
        let b = &mut self.buffers;
        for (i, s) in results.into_iter().enumerate() {
            b.rewards[i] = s.reward;
            b.terminated[i] = s.terminated;
            b.truncated[i] = s.truncated;
            b.reset[i] = s.reset;
            b.duration[i] = s.duration;
            b.elapsed[i] = s.elapsed;
            b.action_valid[i] = s.action_valid;
            b.action_kind[i] = s.action_kind;
            b.action_object[i] = s.action_object;
            b.objects_moved[i] = s.objects_moved;
            b.sorted[i] = s.sorted;
            b.is_success[i] = s.is_success;
            b.status[i] = s.status;
            b.contacts[i] = s.contacts;
            b.contacts_outside_sweep[i] = s.contacts_outside_sweep;
        }
        Ok(())
    }
}

/// Per-env results, or the lowest-indexed error with its env.
fn all_ok<T>(results: Vec<Result<T, TaskError>>) -> Result<Vec<T>, (usize, TaskError)> {
    results
        .into_iter()
        .enumerate()
        .map(|(i, r)| r.map_err(|e| (i, e)))
        .collect()
}

/// Everything [`Batch::roll_back`] restores.
struct Checkpoint {
    states: Vec<TaskState>,
    done: Vec<bool>,
    /// SameStep only: the final observations and images a failed step may have written.
    final_obs: Option<Vec<f32>>,
    final_pixels: Vec<Option<Vec<u8>>>,
}

struct Scalars {
    reward: f64,
    terminated: bool,
    truncated: bool,
    reset: bool,
    duration: f64,
    elapsed: f64,
    action_valid: bool,
    action_kind: u8,
    action_object: u32,
    objects_moved: u32,
    sorted: u32,
    is_success: bool,
    status: u8,
    contacts: u32,
    contacts_outside_sweep: u32,
}

fn step_one(
    task: &mut Task,
    done: &mut bool,
    action: i64,
    row: Row<'_>,
    autoreset: Autoreset,
) -> Result<Scalars, TaskError> {
    if *done && autoreset == Autoreset::NextStep {
        task.reset(None)?;
        *done = false;
        task.write_obs(row.obs);
        if let Some(p) = row.painter {
            task.draw(&mut p.renderer, &mut p.pixels);
        }
        return Ok(Scalars {
            reward: 0.0,
            terminated: false,
            truncated: false,
            reset: true,
            duration: 0.0,
            elapsed: 0.0,
            action_valid: true,
            action_kind: 0,
            action_object: 0,
            objects_moved: 0,
            sorted: task.sorted_count() as u32,
            is_success: false,
            status: 0,
            contacts: 0,
            contacts_outside_sweep: 0,
        });
    }
    let r = task.step(action)?;
    let terminated = r.status != Status::Running;
    let out = Scalars {
        reward: r.reward,
        terminated,
        truncated: r.truncated,
        reset: false,
        duration: r.outcome.duration,
        elapsed: task.elapsed(),
        action_valid: r.outcome.valid(),
        action_kind: u8::from(r.outcome.action.kind == ActionKind::Push),
        action_object: r.outcome.action.object as u32,
        objects_moved: r.outcome.moved.len() as u32,
        sorted: task.sorted_count() as u32,
        is_success: r.status == Status::Success,
        status: match r.status {
            Status::Running => 0,
            Status::Success => 1,
            Status::Fallen => 2,
            Status::Stuck => 3,
            Status::Toppled => 4,
        },
        contacts: r
            .outcome
            .report
            .as_ref()
            .map_or(0, |x| x.contacts.len() as u32),
        contacts_outside_sweep: r.outcome.report.as_ref().map_or(0, |x| {
            x.contacts
                .iter()
                .filter(|c| c.motion != Motion::Sweep)
                .count() as u32
        }),
    };
    let finished = terminated || r.truncated;
    let mut painter = row.painter;
    match (finished, autoreset) {
        (true, Autoreset::SameStep) => {
            task.write_obs(row.final_obs);
            if let Some(p) = painter.as_deref_mut() {
                task.draw(&mut p.renderer, &mut p.final_pixels);
            }
            task.reset(None)?;
        }
        (true, Autoreset::NextStep) => *done = true,
        (false, _) => {}
    }
    task.write_obs(row.obs);
    if let Some(p) = painter {
        task.draw(&mut p.renderer, &mut p.pixels);
    }
    Ok(out)
}
