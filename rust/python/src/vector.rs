//! `forearm_push._core.Batch`: N tasks stepped in parallel with the GIL released.

use crate::config::PyConfig;
use crate::conv::count;
use crate::env::{model, renderer};
use crate::errors::{guard, task_exception, Poison};
use forearm_push_core::batch::{Autoreset, Batch, BatchError};
use forearm_push_core::render::Renderer;
use numpy::{PyArray1, PyArray2, PyArray4, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// N sorting tasks on a thread pool: the Rust side of the vector envs.
#[pyclass(name = "Batch", module = "forearm_push._core")]
pub struct PyBatch {
    batch: Batch,
    /// Set by a panic mid-call, until a reset.
    poison: Poison,
    /// `render()` frames.
    frames: Renderer,
    pixel_shape: [usize; 3],
}

/// Rewards, terminated and truncated, one entry per env.
type Results<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
);

fn to_py(e: BatchError) -> PyErr {
    match &e {
        BatchError::Env { error, .. } => task_exception(error, e.to_string()),
        BatchError::ThreadPool { .. } => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn rows<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    flat: &[T],
    n: usize,
) -> Bound<'py, PyArray2<T>> {
    PyArray1::from_slice(py, flat)
        .reshape([n, flat.len() / n])
        .expect("n rows of equal length")
}

#[pymethods]
impl PyBatch {
    /// n_envs tasks on a pool of the given threads (0: one per core); autoreset is
    /// "next_step" (Gymnasium) or "same_step" (stable-baselines3).
    #[new]
    #[pyo3(signature = (config, n_envs, threads=0, autoreset="next_step"))]
    fn new(
        config: PyRef<'_, PyConfig>,
        n_envs: i64,
        threads: i64,
        autoreset: &str,
    ) -> PyResult<PyBatch> {
        let (n_envs, threads) = (count("n_envs", n_envs)?, count("threads", threads)?);
        let autoreset = match autoreset {
            "next_step" => Autoreset::NextStep,
            "same_step" => Autoreset::SameStep,
            other => {
                return Err(PyValueError::new_err(format!(
                    "autoreset must be \"next_step\" or \"same_step\", not {other:?}"
                )))
            }
        };
        guard(|| {
            let batch = Batch::new(model(&config)?, n_envs, threads, autoreset).map_err(to_py)?;
            let r = &config.inner.render;
            Ok(PyBatch {
                batch,
                poison: Poison::default(),
                frames: renderer(r.width, r.height, &config.inner)?,
                pixel_shape: [r.pixel_height as usize, r.pixel_width as usize, 3],
            })
        })
    }

    /// Resets every env; seeds[i] restarts env i's seed stream, None continues it.
    fn reset(&mut self, py: Python<'_>, seeds: Vec<Option<u64>>) -> PyResult<()> {
        let batch = &mut self.batch;
        self.poison
            .reset(|| py.detach(|| batch.reset(&seeds)).map_err(to_py))
    }

    /// Steps every env (int64 actions, one per env).
    fn step(&mut self, py: Python<'_>, actions: PyReadonlyArray1<'_, i64>) -> PyResult<()> {
        let actions = actions.as_slice()?.to_vec();
        let batch = &mut self.batch;
        self.poison
            .run(|| py.detach(|| batch.step(&actions)).map_err(to_py))
    }

    /// Observations of the last call, (n, obs_len) float32 (a fresh copy).
    fn obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.poison
            .run(|| Ok(rows(py, &self.batch.buffers().obs, self.batch.len())))
    }

    /// SameStep: the observations that ended episodes in the last step, (n, obs_len).
    fn final_obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.poison
            .run(|| Ok(rows(py, &self.batch.buffers().final_obs, self.batch.len())))
    }

    /// Action masks of the current states, (n, 2 N) bool (computed on first request).
    fn action_masks<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        self.poison.run(|| {
            let n = self.batch.len();
            let batch = &mut self.batch;
            py.detach(|| {
                batch.masks();
            });
            Ok(rows(py, &self.batch.buffers().masks, n))
        })
    }

    /// Rewards, terminated and truncated flags of the last step.
    fn results<'py>(&self, py: Python<'py>) -> PyResult<Results<'py>> {
        self.poison.run(|| {
            let b = self.batch.buffers();
            Ok((
                PyArray1::from_slice(py, &b.rewards),
                PyArray1::from_slice(py, &b.terminated),
                PyArray1::from_slice(py, &b.truncated),
            ))
        })
    }

    /// Per-env info arrays of the last call.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.poison.run(|| self.info_dict(py))
    }

    /// Object centres of env i, (n_i, 2).
    fn positions<'py>(&self, py: Python<'py>, i: i64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.poison.run(|| {
            let task = usize::try_from(i)
                .ok()
                .and_then(|i| self.batch.tasks().get(i))
                .ok_or_else(|| PyValueError::new_err(format!("env index {i} out of range")))?;
            Ok(crate::conv::points_array(py, &task.scene().positions))
        })
    }

    /// Pixel observations of the last call, (n, h, w, 3) uint8 (with finals, the images
    /// that ended episodes in the last same-step step); None without pixel observations.
    #[pyo3(signature = (finals=false))]
    fn pixels<'py>(
        &self,
        py: Python<'py>,
        finals: bool,
    ) -> PyResult<Option<Bound<'py, PyArray4<u8>>>> {
        self.poison.run(|| {
            let mut out = Vec::new();
            if !self.batch.write_pixels(finals, &mut out) {
                return Ok(None);
            }
            let [h, w, c] = self.pixel_shape;
            Ok(Some(
                PyArray1::from_vec(py, out)
                    .reshape([self.batch.len(), h, w, c])
                    .expect("n images"),
            ))
        })
    }

    /// Every env's render() frame, (n, height, width, 3) uint8.
    fn render_frames<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray4<u8>>> {
        self.poison.run(|| {
            let mut out = Vec::new();
            self.batch.render_frames(&mut self.frames, &mut out);
            let (h, w) = (self.frames.height() as usize, self.frames.width() as usize);
            Ok(PyArray1::from_vec(py, out)
                .reshape([self.batch.len(), h, w, 3])
                .expect("n frames"))
        })
    }

    /// The info of a reset: each env's elapsed time and sorted count, (n,) arrays.
    fn reset_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.poison.run(|| {
            let tasks = self.batch.tasks();
            let elapsed: Vec<f64> = tasks.iter().map(|t| t.elapsed()).collect();
            let sorted: Vec<u32> = tasks.iter().map(|t| t.sorted_count() as u32).collect();
            let d = PyDict::new(py);
            d.set_item("elapsed", PyArray1::from_vec(py, elapsed))?;
            d.set_item("sorted", PyArray1::from_vec(py, sorted))?;
            Ok(d)
        })
    }

    /// A test hook: env i's next step panics halfway inside the thread pool, as a bug
    /// would, to check that the panic surfaces as a RuntimeError and the batch refuses use
    /// until a reset.
    fn _panic_next_step(&mut self, i: usize) -> PyResult<()> {
        if self.batch.panic_next_step(i) {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!("env index {i} out of range")))
        }
    }

    /// Number of envs.
    fn __len__(&self) -> PyResult<usize> {
        guard(|| Ok(self.batch.len()))
    }

    /// Threads in the pool.
    #[getter]
    fn threads(&self) -> PyResult<usize> {
        guard(|| Ok(self.batch.threads()))
    }
}

impl PyBatch {
    fn info_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let b = self.batch.buffers();
        let d = PyDict::new(py);
        d.set_item("duration", PyArray1::from_slice(py, &b.duration))?;
        d.set_item("elapsed", PyArray1::from_slice(py, &b.elapsed))?;
        d.set_item("action_valid", PyArray1::from_slice(py, &b.action_valid))?;
        d.set_item("action_kind", PyArray1::from_slice(py, &b.action_kind))?;
        d.set_item("action_object", PyArray1::from_slice(py, &b.action_object))?;
        d.set_item("objects_moved", PyArray1::from_slice(py, &b.objects_moved))?;
        d.set_item("sorted", PyArray1::from_slice(py, &b.sorted))?;
        d.set_item("is_success", PyArray1::from_slice(py, &b.is_success))?;
        d.set_item("reset", PyArray1::from_slice(py, &b.reset))?;
        d.set_item("status", PyArray1::from_slice(py, &b.status))?;
        d.set_item("n_contacts", PyArray1::from_slice(py, &b.contacts))?;
        d.set_item(
            "n_contacts_outside_sweep",
            PyArray1::from_slice(py, &b.contacts_outside_sweep),
        )?;
        Ok(d)
    }
}
