//! `forearm_push.robot.UR5`: kinematics and action timing of the UR5 model.

use crate::config::PyConfig;
use crate::conv;
use crate::errors::{guard, ToPyErr};
use forearm_push_core::footprint::Footprint;
use forearm_push_core::robot::collision::Geometry;
use forearm_push_core::robot::sweep_search::{self, Candidate};
use forearm_push_core::robot::timing::{ActionTiming, Infeasible, Timing};
use forearm_push_core::robot::trajectory::Path;
use forearm_push_core::robot::Ur5;
use forearm_push_core::sweep_screen;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The UR5 model: forward and inverse kinematics from its URDF, and the timing model.
#[pyclass(name = "UR5", module = "forearm_push._core", frozen)]
pub struct PyUr5 {
    timing: Timing,
}

/// Sweep-pose candidates from a finite (k, 3) array of push_height, roll, tilt rows.
fn candidate_rows(rows: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Candidate>> {
    let rows = rows.as_array();
    if rows.ncols() != 3 || rows.iter().any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "candidates must be a finite (k, 3) array of push_height, roll, tilt; got shape {:?}",
            rows.shape()
        )));
    }
    Ok(rows
        .rows()
        .into_iter()
        .map(|r| Candidate {
            push_height: r[0],
            roll: r[1],
            tilt: r[2],
        })
        .collect())
}

/// An action's timing as a dict: `feasible`, then `duration`, `segments` and `path`, or
/// `reason`.
pub fn timing_dict<'py>(
    py: Python<'py>,
    t: Result<ActionTiming, Infeasible>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("feasible", t.is_ok())?;
    match t {
        Ok(t) => {
            d.set_item("duration", t.total())?;
            let segments: Vec<(String, f64)> = t
                .segments
                .iter()
                .map(|s| (conv::motion_name(s.motion), s.duration))
                .collect();
            d.set_item("segments", segments)?;
            // Each segment's joint path: the ends of a joint move, the IK samples of a
            // Cartesian segment, the held configuration.
            let mut path = Vec::with_capacity(t.segments.len());
            for s in &t.segments {
                let vertices: Vec<[f64; 6]> = match &s.path {
                    Path::Joint { from, to, .. } => vec![*from, *to],
                    Path::Cartesian { samples, .. } => samples.clone(),
                    Path::Hold(q) => vec![*q],
                };
                path.push(conv::joints_array(py, &vertices));
            }
            d.set_item("path", path)?;
        }
        Err(reason) => d.set_item("reason", reason.to_string())?,
    }
    Ok(d)
}

impl PyUr5 {
    fn build(robot: Ur5, config: Option<&PyConfig>) -> PyResult<PyUr5> {
        let cfg = config.map(|c| c.inner.clone()).unwrap_or_default();
        let timing = Timing::new(robot, cfg.timing).map_err(ToPyErr::to_py)?;
        Ok(PyUr5 { timing })
    }
}

#[pymethods]
impl PyUr5 {
    /// The embedded UR5 (or the config's robot.urdf), timed by the config's [timing].
    #[new]
    #[pyo3(signature = (config=None))]
    fn new(config: Option<PyRef<'_, PyConfig>>) -> PyResult<PyUr5> {
        guard(|| {
            let robot = match config.as_ref() {
                Some(c) => Ur5::from_config(&c.inner.robot).map_err(ToPyErr::to_py)?,
                None => Ur5::embedded(),
            };
            PyUr5::build(robot, config.as_deref())
        })
    }

    /// A UR5 loaded from a URDF file.
    #[staticmethod]
    #[pyo3(signature = (path, config=None))]
    fn from_urdf(path: PathBuf, config: Option<PyRef<'_, PyConfig>>) -> PyResult<PyUr5> {
        guard(|| {
            let robot = Ur5::from_urdf_file(&path).map_err(ToPyErr::to_py)?;
            PyUr5::build(robot, config.as_deref())
        })
    }

    /// Pose of tool0 in base_link at joint angles q, as a (4, 4) array.
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        guard(|| {
            let q = conv::joints("q", q)?;
            Ok(conv::pose_array(py, &self.timing.robot().fk(&q)))
        })
    }

    /// Pose of every link of the chain, by name.
    fn link_poses<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            let q = conv::joints("q", q)?;
            let d = PyDict::new(py);
            for (name, pose) in self.timing.robot().link_poses(&q) {
                d.set_item(name, conv::pose_array(py, &pose))?;
            }
            Ok(d)
        })
    }

    /// Every collision shape of the arm at joint angles q (the URDF's <collision>
    /// primitives, and the configured gripper), as dicts: 'link', 'kind' ("box",
    /// "cylinder", "capsule", "sphere"), 'pose' (4, 4) in base_link (cylinders and capsules
    /// run along its z), and 'radius' and 'length', or 'size' for a box.
    fn collision_shapes<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        guard(|| {
            let q = conv::joints("q", q)?;
            let robot = self.timing.robot();
            let shapes = robot.collision().shapes();
            let mut out = Vec::with_capacity(shapes.len());
            for (shape, (link, pose)) in shapes.iter().zip(robot.collision_poses(&q)) {
                let d = PyDict::new(py);
                d.set_item("link", &*link)?;
                d.set_item("pose", conv::pose_array(py, &pose))?;
                match shape.geometry {
                    Geometry::Box { half } => {
                        d.set_item("kind", "box")?;
                        d.set_item(
                            "size",
                            PyArray1::from_vec(py, half.map(|h| 2.0 * h).to_vec()),
                        )?;
                    }
                    Geometry::Cylinder {
                        radius,
                        half_length,
                    }
                    | Geometry::Capsule {
                        radius,
                        half_length,
                    } => {
                        let kind = if matches!(shape.geometry, Geometry::Cylinder { .. }) {
                            "cylinder"
                        } else {
                            "capsule"
                        };
                        d.set_item("kind", kind)?;
                        d.set_item("radius", radius)?;
                        d.set_item("length", 2.0 * half_length)?;
                    }
                    Geometry::Sphere { radius } => {
                        d.set_item("kind", "sphere")?;
                        d.set_item("radius", radius)?;
                    }
                }
                out.push(d);
            }
            Ok(out)
        })
    }

    /// Each link's clearance at joint angles q, by link: a dict with 'table', the height of
    /// its lowest point above the table plane (m, negative below it), and 'base', its
    /// distance to the base (m, 0 when touching); None where the check leaves the link out
    /// (the base and shoulder for the table, those and the upper arm for the base).
    fn clearances<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            let q = conv::joints("q", q)?;
            let d = PyDict::new(py);
            for c in self.timing.robot().clearances(&q) {
                let link = PyDict::new(py);
                link.set_item("table", c.table)?;
                link.set_item("base", c.base)?;
                d.set_item(&*c.link, link)?;
            }
            Ok(d)
        })
    }

    /// Every IK solution within joint limits for the (4, 4) pose T, as a (k, 6) array.
    #[allow(non_snake_case)]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        T: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        guard(|| {
            let target = conv::pose("T", T)?;
            let sols = self.timing.robot().ik(&target);
            Ok(conv::joints_array(py, &sols))
        })
    }

    /// The IK solution nearest q_ref, or None when T is unreachable.
    #[allow(non_snake_case)]
    fn ik_nearest<'py>(
        &self,
        py: Python<'py>,
        T: PyReadonlyArray2<'py, f64>,
        q_ref: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        guard(|| {
            let target = conv::pose("T", T)?;
            let q_ref = conv::joints("q_ref", q_ref)?;
            Ok(self
                .timing
                .robot()
                .ik_nearest(&target, &q_ref)
                .map(|q| PyArray1::from_slice(py, &q)))
        })
    }

    /// Duration of a synchronised joint move from q_a to q_b (s).
    fn move_time(
        &self,
        q_a: PyReadonlyArray1<'_, f64>,
        q_b: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<f64> {
        guard(|| {
            Ok(self
                .timing
                .move_time(&conv::joints("q_a", q_a)?, &conv::joints("q_b", q_b)?))
        })
    }

    /// The home configuration (tool above the home point, pointing down, elbow up).
    #[getter]
    fn home<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        guard(|| Ok(PyArray1::from_slice(py, &self.timing.home())))
    }

    /// Joint limits as a (6, 2) array of [lower, upper].
    #[getter]
    fn joint_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        guard(|| {
            let lim = self.timing.robot().joint_limits();
            let flat: Vec<f64> = lim.iter().flat_map(|&(lo, hi)| [lo, hi]).collect();
            Ok(PyArray1::from_vec(py, flat).reshape([6, 2]).expect("6 x 2"))
        })
    }

    /// An upper bound on the duration of any feasible pick&place, from the joint, speed and
    /// gripper limits alone (s): the default per-object failure penalty.
    fn pick_time_bound(&self) -> PyResult<f64> {
        guard(|| Ok(self.timing.pick_time_bound()))
    }

    /// Timing of picking the object at p and placing it at q: a dict with 'feasible', then
    /// 'duration', 'segments' (motion name, seconds) and 'path' (per segment, the (k, 6)
    /// joint configurations it passes through: a joint move's ends, a Cartesian segment's
    /// IK samples), or the 'reason' it is infeasible (a collision names the link, the
    /// obstacle and the segment).
    fn pick_time<'py>(
        &self,
        py: Python<'py>,
        p: PyReadonlyArray1<'py, f64>,
        q: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            timing_dict(
                py,
                self.timing.pick(conv::point("p", p)?, conv::point("q", q)?),
            )
        })
    }

    /// The arm's footprint at joint angles q in the band 0 <= z <= band (the v1 pusher): for
    /// each collision shape that reaches into the band, a dict with 'link', 'shape' (its
    /// index in collision_shapes) and 'hull', the (k, 2) convex polygon of its band-clipped
    /// projection onto the table, counter-clockwise (m).
    fn footprint<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        band: f64,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        guard(|| {
            let q = conv::joints("q", q)?;
            if !(band.is_finite() && band > 0.0) {
                return Err(PyValueError::new_err(format!(
                    "band = {band} must be positive and finite"
                )));
            }
            let robot = self.timing.robot();
            let shapes = robot.collision().shapes();
            Footprint::of(robot, &q, band)
                .slices
                .iter()
                .map(|s| {
                    let d = PyDict::new(py);
                    d.set_item("link", &*shapes[s.shape].link)?;
                    d.set_item("shape", s.shape)?;
                    d.set_item("hull", conv::points_array(py, &s.hull))?;
                    Ok(d)
                })
                .collect()
        })
    }

    /// The sweep-pose search: each candidate (rows of push_height, roll, tilt; m, rad) scored
    /// over the representative pushes (a 4 x 5 grid of tool starts over the config's
    /// workspace, 8 directions each, 0.15 m) with this UR5's timing settings otherwise, in
    /// the band 0 <= z <= band. One dict per candidate: 'push_height', 'roll', 'tilt',
    /// 'pushes', 'feasible', 'touching', 'median_width', 'median_depth',
    /// 'forearm_clearance', 'links' (link -> feasible pushes it touches in),
    /// 'forearm_angles' and 'angles' (degrees between push and radial direction), and
    /// 'branches' (per IK branch at the sweep starts: 'branch', 'reachable', 'free',
    /// 'elbow_height', 'median_width').
    #[pyo3(signature = (candidates, band, config=None))]
    fn sweep_search<'py>(
        &self,
        py: Python<'py>,
        candidates: PyReadonlyArray2<'py, f64>,
        band: f64,
        config: Option<PyRef<'_, PyConfig>>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        guard(|| {
            let cands = candidate_rows(&candidates)?;
            if !(band.is_finite() && band > 0.0) {
                return Err(PyValueError::new_err(format!(
                    "band = {band} must be positive and finite"
                )));
            }
            let cfg = config.map(|c| c.inner.clone()).unwrap_or_default();
            let pushes = sweep_search::representative_pushes(&cfg);
            let robot = self.timing.robot();
            let timing = self.timing.config();
            let (scores, branches) = py.detach(|| {
                let scores = sweep_search::search(robot, timing, band, &cands, &pushes);
                let branches: Vec<_> = cands
                    .iter()
                    .map(|&c| sweep_search::branches(robot, timing, band, c, &pushes))
                    .collect();
                (scores, branches)
            });
            let scores = scores.map_err(ToPyErr::to_py)?;
            scores
                .iter()
                .zip(branches)
                .map(|(s, b)| {
                    let d = PyDict::new(py);
                    d.set_item("push_height", s.candidate.push_height)?;
                    d.set_item("roll", s.candidate.roll)?;
                    d.set_item("tilt", s.candidate.tilt)?;
                    d.set_item("pushes", s.pushes)?;
                    d.set_item("feasible", s.feasible)?;
                    d.set_item("touching", s.touching)?;
                    d.set_item("median_width", s.median_width)?;
                    d.set_item("median_depth", s.median_depth)?;
                    d.set_item("forearm_clearance", s.forearm_clearance)?;
                    let links = PyDict::new(py);
                    for (l, n) in &s.links {
                        links.set_item(&**l, *n)?;
                    }
                    d.set_item("links", links)?;
                    d.set_item("forearm_angles", s.forearm_angles.clone())?;
                    d.set_item("angles", s.angles.clone())?;
                    let rows: Vec<Bound<'py, PyDict>> = b
                        .iter()
                        .map(|br| {
                            let e = PyDict::new(py);
                            e.set_item("branch", br.branch)?;
                            e.set_item("reachable", br.reachable)?;
                            e.set_item("free", br.free)?;
                            e.set_item("elbow_height", br.elbow_height)?;
                            e.set_item("median_width", br.median_width)?;
                            Ok(e)
                        })
                        .collect::<PyResult<_>>()?;
                    d.set_item("branches", rows)?;
                    Ok(d)
                })
                .collect()
        })
    }

    /// The sweep-pose search's 3D screen: each candidate's valid pushes (push.model "arm")
    /// on the reset scenes of seeds 0..scenes of config, executed by this UR5 in the 3D
    /// engine. One dict per candidate: 'pushes', and of them 'toppled', 'fallen' and 'failed'
    /// (toppled or fallen), and 'failure_rate' (failed / pushes; None with no push).
    #[pyo3(signature = (candidates, scenes, config=None))]
    fn sweep_screen<'py>(
        &self,
        py: Python<'py>,
        candidates: PyReadonlyArray2<'py, f64>,
        scenes: i64,
        config: Option<PyRef<'_, PyConfig>>,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        guard(|| {
            let cands = candidate_rows(&candidates)?;
            let scenes = conv::count("scenes", scenes)? as u64;
            let cfg = config.map(|c| c.inner.clone()).unwrap_or_default();
            let robot = self.timing.robot();
            let screens = py
                .detach(|| sweep_screen::screen(&cfg, robot, &cands, scenes))
                .map_err(ToPyErr::to_py)?;
            screens
                .iter()
                .map(|s| {
                    let d = PyDict::new(py);
                    d.set_item("pushes", s.pushes)?;
                    d.set_item("toppled", s.toppled)?;
                    d.set_item("fallen", s.fallen)?;
                    d.set_item("failed", s.failed)?;
                    d.set_item("failure_rate", s.failure_rate())?;
                    Ok(d)
                })
                .collect()
        })
    }

    /// Timing of a forearm sweep of the tool from s to e: a dict as pick_time returns.
    fn push_time<'py>(
        &self,
        py: Python<'py>,
        s: PyReadonlyArray1<'py, f64>,
        e: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        guard(|| {
            timing_dict(
                py,
                self.timing.push(conv::point("s", s)?, conv::point("e", e)?),
            )
        })
    }
}
