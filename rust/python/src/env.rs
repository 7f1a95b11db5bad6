//! `forearm_push._core.SortCore`: one sorting task, stepped with the GIL released.

use crate::config::PyConfig;
use crate::conv;
use crate::errors::{guard, Poison, SceneError, ToPyErr};
use forearm_push_core::config::Config;
use forearm_push_core::render::Renderer;
use forearm_push_core::robot::timing::{Motion, Timing};
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::{Color, Scene};
use forearm_push_core::task::{ActionKind, Model, Outcome, Plan, Status, Task, TaskState};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::sync::Arc;

/// An opaque snapshot of a task (scene, generator, counters) for set_state; pickles
/// through its bytes.
#[pyclass(name = "TaskState", module = "forearm_push._core", frozen)]
pub struct PyTaskState {
    pub(crate) state: TaskState,
}

#[pymethods]
impl PyTaskState {
    /// The snapshot as bytes (a versioned header, then the state bit-exact).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        guard(|| Ok(PyBytes::new(py, &self.state.to_bytes())))
    }

    /// A snapshot from to_bytes(); bad bytes raise ValueError.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<PyTaskState> {
        guard(|| {
            let state = TaskState::from_bytes(data).map_err(ToPyErr::to_py)?;
            Ok(PyTaskState { state })
        })
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        Ok((from_bytes, (slf.get().to_bytes(slf.py())?,)))
    }
}

/// Observation bounds: low, high.
type Bounds<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

/// Smallest and largest sampling step of `SortCore.trajectory` (s).
const MIN_TRAJECTORY_DT: f64 = 1e-4;
const MAX_TRAJECTORY_DT: f64 = 1.0;

/// One sorting task: the Rust side of ForearmPushSortEnv.
#[pyclass(name = "SortCore", module = "forearm_push._core")]
pub struct PySortCore {
    task: Task,
    /// Set by a panic mid-call, until a reset.
    poison: Poison,
    /// `render()` frames, at `[render] width x height`.
    frames: Renderer,
    /// Pixel observations, at `[render] pixel_width x pixel_height`.
    pixels: Renderer,
}

/// A renderer of `width` x `height` for `config`.
pub fn renderer(width: u32, height: u32, config: &Config) -> PyResult<Renderer> {
    Renderer::new(width, height, config).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// An RGB image as a (height, width, 3) uint8 array.
pub fn image<'py>(py: Python<'py>, rgb: Vec<u8>, r: &Renderer) -> Bound<'py, PyArray3<u8>> {
    PyArray1::from_vec(py, rgb)
        .reshape([r.height() as usize, r.width() as usize, 3])
        .expect("height x width x 3 bytes")
}

/// The shared model (robot, timing) of a config.
pub fn model(config: &PyConfig) -> PyResult<Arc<Model>> {
    let cfg = config.inner.clone();
    let robot = Ur5::from_config(&cfg.robot).map_err(ToPyErr::to_py)?;
    let timing = Timing::new(robot, cfg.timing.clone()).map_err(ToPyErr::to_py)?;
    Ok(Arc::new(Model {
        config: cfg,
        timing,
    }))
}

fn kind_name(kind: ActionKind) -> &'static str {
    match kind {
        ActionKind::Pick => "pick",
        ActionKind::Push => "push",
    }
}

pub(crate) fn status_name(status: Status) -> Option<&'static str> {
    match status {
        Status::Running => None,
        Status::Success => Some("success"),
        Status::Fallen => Some("fallen"),
        Status::Stuck => Some("stuck"),
        Status::Toppled => Some("toppled"),
    }
}

/// The outcome of an action as a dict.
pub fn outcome_dict<'py>(py: Python<'py>, o: &Outcome) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("action_valid", o.valid())?;
    d.set_item("action_kind", kind_name(o.action.kind))?;
    d.set_item("action_object", o.action.object)?;
    d.set_item("duration", o.duration)?;
    d.set_item("objects_moved", o.moved.len())?;
    d.set_item("moved", o.moved.clone())?;
    d.set_item("positions", conv::points_array(py, &o.positions))?;
    match &o.plan {
        Ok(Plan::Pick { place, .. }) => d.set_item("place", PyArray1::from_slice(py, place))?,
        Ok(Plan::Push { sweep, .. }) => {
            d.set_item("sweep_start", PyArray1::from_slice(py, &sweep.start))?;
            d.set_item("sweep_end", PyArray1::from_slice(py, &sweep.end))?;
        }
        Err(reason) => d.set_item("invalid_reason", reason.to_string())?,
    }
    if let Some(r) = &o.report {
        // What the 3D execution saw: each (link, object, motion) contact, those outside the
        // sweep apart, and the objects that toppled or fell.
        let contacts = pyo3::types::PyList::empty(py);
        let outside = pyo3::types::PyList::empty(py);
        for c in &r.contacts {
            let e = PyDict::new(py);
            e.set_item("link", &*c.link)?;
            e.set_item("object", c.object)?;
            e.set_item("motion", conv::motion_name(c.motion))?;
            e.set_item("segment", c.segment)?;
            e.set_item("time", c.time)?;
            if c.motion != Motion::Sweep {
                outside.append(&e)?;
            }
            contacts.append(e)?;
        }
        d.set_item("contacts", contacts)?;
        d.set_item("contacts_outside_sweep", outside)?;
        d.set_item("toppled", r.toppled.clone())?;
        d.set_item("fallen", r.fallen.clone())?;
        d.set_item("missed_grasp", r.missed_grasp)?;
    }
    Ok(d)
}

#[pymethods]
impl PySortCore {
    /// A test hook: the next step panics halfway, as a bug would, to check that the panic
    /// surfaces as a RuntimeError and the env refuses use until a reset.
    fn _panic_next_step(&mut self) {
        self.task.panic_next_step();
    }

    #[new]
    fn new(config: PyRef<'_, PyConfig>) -> PyResult<PySortCore> {
        let r = &config.inner.render;
        guard(|| {
            Ok(PySortCore {
                task: Task::new(model(&config)?),
                poison: Poison::default(),
                frames: renderer(r.width, r.height, &config.inner)?,
                pixels: renderer(r.pixel_width, r.pixel_height, &config.inner)?,
            })
        })
    }

    /// A top-down frame (render.height, render.width, 3) uint8: table, goals, objects, the
    /// arm at home and the last action.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        self.poison.run(|| {
            let mut rgb = Vec::new();
            self.task.draw(&mut self.frames, &mut rgb);
            Ok(image(py, rgb, &self.frames))
        })
    }

    /// That many images of an action at render() size, the sweep animated, without
    /// changing the task; the last is the outcome.
    #[pyo3(signature = (action, frames=12))]
    fn animate<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
        frames: usize,
    ) -> PyResult<Vec<Bound<'py, PyArray3<u8>>>> {
        self.poison.run(|| {
            let a = self.task.decode(action).map_err(ToPyErr::to_py)?;
            let (task, renderer) = (&mut self.task, &mut self.frames);
            let images = py
                .detach(|| task.animate(a, frames, renderer))
                .map_err(ToPyErr::to_py)?;
            Ok(images
                .into_iter()
                .map(|rgb| image(py, rgb, &self.frames))
                .collect())
        })
    }

    /// The pixel observation (render.pixel_height, render.pixel_width, 3) uint8.
    fn pixels<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        self.poison.run(|| {
            let mut rgb = Vec::new();
            self.task.draw(&mut self.pixels, &mut rgb);
            Ok(image(py, rgb, &self.pixels))
        })
    }

    /// Pixel (column, row) of the world point (x, y) in render() frames, or in pixel
    /// observations when pixels=True.
    #[pyo3(signature = (x, y, pixels=false))]
    fn to_pixel(&self, x: f64, y: f64, pixels: bool) -> PyResult<(f64, f64)> {
        guard(|| {
            let r = if pixels { &self.pixels } else { &self.frames };
            Ok(r.to_pixel([x, y]))
        })
    }

    /// Samples a new episode; a seed restarts the seed stream, None continues it.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<()> {
        let task = &mut self.task;
        self.poison
            .reset(|| py.detach(|| task.reset(seed)).map_err(ToPyErr::to_py))
    }

    /// Starts from a given table (a seed restarts the seed stream): positions (n, 2), colours (n,) of 0 red / 1 blue, goals
    /// (2, 2) with row 0 red, row 1 blue.
    fn reset_to(
        &mut self,
        positions: PyReadonlyArray2<'_, f64>,
        colors: PyReadonlyArray1<'_, i64>,
        goals: PyReadonlyArray2<'_, f64>,
        seed: Option<u64>,
    ) -> PyResult<()> {
        let positions = conv::points("scene positions", &positions)?;
        let goal_rows = conv::points("scene goals", &goals)?;
        let goals: [[f64; 2]; 2] = goal_rows.try_into().map_err(|g: Vec<[f64; 2]>| {
            SceneError::new_err(format!(
                "scene goals must have shape (2, 2), got ({}, 2)",
                g.len()
            ))
        })?;
        let colors = colors
            .as_array()
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                Color::from_code(c).ok_or_else(|| {
                    SceneError::new_err(format!(
                        "scene colors[{i}] = {c}: must be 0 (red) or 1 (blue)"
                    ))
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let scene = Scene {
            positions,
            colors,
            goals,
        };
        let task = &mut self.task;
        self.poison
            .reset(|| task.reset_to(scene, seed).map_err(ToPyErr::to_py))
    }

    /// Executes an action: (reward, terminated, truncated, info).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(f64, bool, bool, Bound<'py, PyDict>)> {
        self.poison.run(|| {
            let task = &mut self.task;
            let r = py.detach(|| task.step(action)).map_err(ToPyErr::to_py)?;
            let info = outcome_dict(py, &r.outcome)?;
            info.set_item("elapsed", self.task.elapsed())?;
            info.set_item("sorted", self.task.sorted_count())?;
            info.set_item("is_success", r.status == Status::Success)?;
            info.set_item("termination", status_name(r.status))?;
            Ok((r.reward, r.status != Status::Running, r.truncated, info))
        })
    }

    /// What an action would do, without changing the task.
    fn predict<'py>(&mut self, py: Python<'py>, action: i64) -> PyResult<Bound<'py, PyDict>> {
        self.poison.run(|| {
            let a = self.task.decode(action).map_err(ToPyErr::to_py)?;
            let task = &mut self.task;
            let outcome = py.detach(|| task.predict(a));
            outcome_dict(py, &outcome)
        })
    }

    /// The state observation as a fresh float32 array.
    fn obs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.poison.run(|| {
            let mut out = vec![0.0f32; self.task.obs_len()];
            self.task.write_obs(&mut out);
            Ok(PyArray1::from_vec(py, out))
        })
    }

    /// Observation bounds (low, high) as float32 arrays.
    fn obs_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bounds<'py>> {
        guard(|| {
            let (low, high) = self.task.obs_bounds();
            Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
        })
    }

    /// The action mask: True where the action is valid now.
    fn action_masks<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        self.poison.run(|| {
            let task = &mut self.task;
            Ok(PyArray1::from_vec(py, py.detach(|| task.action_masks())))
        })
    }

    /// Snapshot of the whole state.
    fn get_state(&self) -> PyResult<PyTaskState> {
        self.poison.run(|| {
            Ok(PyTaskState {
                state: self.task.get_state(),
            })
        })
    }

    /// Restores a snapshot (which, like a reset, makes a poisoned task usable again).
    fn set_state(&mut self, state: PyRef<'_, PyTaskState>) -> PyResult<()> {
        let task = &mut self.task;
        self.poison
            .reset(|| task.set_state(state.state.clone()).map_err(ToPyErr::to_py))
    }

    /// The joint trajectory the 3D engine executes for a valid action, sampled at its
    /// steps of dt seconds (default physics3d.time_step): a dict with 'kind' ("pick" or
    /// "push"), 'object', 'duration', 'times' (T,), 'q' (T, 6), 'segments' (dicts of
    /// 'motion', 'start', 'duration'), and 'grasp_time', 'release_time' and 'place' for a
    /// pick, 'sweep_start' and 'sweep_end' for a push. An invalid action raises
    /// InvalidActionError, whatever task.invalid_action.
    #[pyo3(signature = (action, dt=None))]
    fn trajectory<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
        dt: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        self.poison.run(|| {
            let dt = dt.unwrap_or(self.task.model().config.physics3d.time_step);
            if !(MIN_TRAJECTORY_DT..=MAX_TRAJECTORY_DT).contains(&dt) {
                return Err(PyValueError::new_err(format!(
                    "dt = {dt}: must be in [{MIN_TRAJECTORY_DT}, {MAX_TRAJECTORY_DT}] s"
                )));
            }
            let (a, plan) = self.task.planned(action).map_err(ToPyErr::to_py)?;
            let timing = match &plan {
                Plan::Pick { timing, .. } | Plan::Push { timing, .. } => timing,
            };
            let (times, q) = timing.sample(dt).expect("a plan has segments");
            let d = PyDict::new(py);
            d.set_item("kind", kind_name(a.kind))?;
            d.set_item("object", a.object)?;
            d.set_item("duration", timing.total())?;
            d.set_item("times", PyArray1::from_vec(py, times))?;
            d.set_item("q", conv::joints_array(py, &q))?;
            let segments = pyo3::types::PyList::empty(py);
            let mut start = 0.0;
            for seg in &timing.segments {
                let e = PyDict::new(py);
                e.set_item("motion", conv::motion_name(seg.motion))?;
                e.set_item("start", start)?;
                e.set_item("duration", seg.duration)?;
                segments.append(e)?;
                if a.kind == ActionKind::Pick {
                    match seg.motion {
                        Motion::Close => d.set_item("grasp_time", start)?,
                        Motion::Open => d.set_item("release_time", start)?,
                        _ => {}
                    }
                }
                start += seg.duration;
            }
            d.set_item("segments", segments)?;
            match &plan {
                Plan::Pick { place, .. } => d.set_item("place", PyArray1::from_slice(py, place))?,
                Plan::Push { sweep, .. } => {
                    d.set_item("sweep_start", PyArray1::from_slice(py, &sweep.start))?;
                    d.set_item("sweep_end", PyArray1::from_slice(py, &sweep.end))?;
                }
            }
            Ok(d)
        })
    }

    /// Object centres, (n, 2).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.poison
            .run(|| Ok(conv::points_array(py, &self.task.scene().positions)))
    }

    /// Object colours, (n,): 0 red, 1 blue.
    #[getter]
    fn colors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        self.poison.run(|| {
            let c: Vec<i64> = self
                .task
                .scene()
                .colors
                .iter()
                .map(|c| c.index() as i64)
                .collect();
            Ok(PyArray1::from_vec(py, c))
        })
    }

    /// Goal centres, (2, 2): row 0 red, row 1 blue.
    #[getter]
    fn goals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.poison
            .run(|| Ok(conv::points_array(py, &self.task.scene().goals)))
    }

    /// Sum of object-to-own-goal-centre distances (m), the greedy planner's score.
    #[getter]
    fn heuristic(&self) -> PyResult<f64> {
        self.poison.run(|| Ok(self.task.heuristic()))
    }

    /// Observation / action slots N.
    #[getter]
    fn slots(&self) -> PyResult<usize> {
        guard(|| Ok(self.task.slots()))
    }

    /// Length of the state observation.
    #[getter]
    fn obs_len(&self) -> PyResult<usize> {
        guard(|| Ok(self.task.obs_len()))
    }

    /// Steps this episode.
    #[getter]
    fn steps(&self) -> PyResult<usize> {
        self.poison.run(|| Ok(self.task.steps()))
    }

    /// Seconds this episode.
    #[getter]
    fn elapsed(&self) -> PyResult<f64> {
        self.poison.run(|| Ok(self.task.elapsed()))
    }

    /// Sorted objects.
    #[getter]
    fn sorted(&self) -> PyResult<usize> {
        self.poison.run(|| Ok(self.task.sorted_count()))
    }

    /// None while running, else "success", "fallen" or "stuck".
    #[getter]
    fn termination(&self) -> PyResult<Option<&'static str>> {
        self.poison.run(|| Ok(status_name(self.task.status())))
    }
}
