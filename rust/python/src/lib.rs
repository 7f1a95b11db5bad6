//! Thin pyo3 binding of `forearm-push-core`: conversions, errors, buffers, GIL release.

mod config;
mod conv;
mod env;
mod errors;
mod planner;
mod robot;
mod vector;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("UR5_URDF", forearm_push_core::robot::UR5_URDF)?;
    m.add_class::<config::PyConfig>()?;
    m.add_class::<robot::PyUr5>()?;
    m.add_class::<env::PySortCore>()?;
    m.add_class::<env::PyTaskState>()?;
    m.add_class::<planner::PyPlanner>()?;
    m.add_class::<vector::PyBatch>()?;
    m.add_function(wrap_pyfunction!(planner::optimum, m)?)?;
    m.add(
        "MAX_OPTIMUM_NODES",
        forearm_push_core::planner::MAX_OPTIMUM_NODES,
    )?;
    let py = m.py();
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("UrdfError", py.get_type::<errors::UrdfError>())?;
    m.add("SceneError", py.get_type::<errors::SceneError>())?;
    m.add(
        "InvalidActionError",
        py.get_type::<errors::InvalidActionError>(),
    )?;
    Ok(())
}
