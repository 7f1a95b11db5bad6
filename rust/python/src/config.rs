//! `forearm_push._core.Config`: a validated configuration.

use crate::conv;
use crate::errors::ToPyErr;
use forearm_push_core::config::{Config, PAPER_TOML};
use pyo3::prelude::*;
use std::path::PathBuf;

/// A validated configuration: the embedded paper.toml, then an optional TOML file, then
/// entries (section to dict, section.key or a bare key to a value) over it.
#[pyclass(name = "Config", module = "forearm_push._core", frozen)]
pub struct PyConfig {
    /// The core config.
    pub inner: Config,
}

#[pymethods]
impl PyConfig {
    #[new]
    #[pyo3(signature = (path=None, entries=Vec::new()))]
    fn new(path: Option<PathBuf>, entries: Vec<(String, Bound<'_, PyAny>)>) -> PyResult<PyConfig> {
        let entries = entries
            .iter()
            .map(|(k, v)| Ok((k.clone(), conv::to_toml(k, v)?)))
            .collect::<PyResult<Vec<_>>>()?;
        let inner = Config::build(path.as_deref(), entries).map_err(ToPyErr::to_py)?;
        Ok(PyConfig { inner })
    }

    /// Every key as TOML text.
    fn to_toml(&self) -> String {
        self.inner.to_toml_string()
    }

    /// The default config file's text.
    #[staticmethod]
    fn paper_toml() -> &'static str {
        PAPER_TOML
    }

    fn __repr__(&self) -> String {
        format!(
            "Config(<{} keys>)",
            self.inner
                .to_toml_string()
                .lines()
                .filter(|l| l.contains('='))
                .count()
        )
    }
}
