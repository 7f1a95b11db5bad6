//! `forearm_push._core.Config`: a validated configuration.

use crate::conv;
use crate::errors::{guard, ToPyErr};
use forearm_push_core::config::{Config, PAPER_TOML};
use pyo3::prelude::*;
use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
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
        guard(|| {
            let entries = entries
                .iter()
                .map(|(k, v)| Ok((k.clone(), conv::to_toml(k, v)?)))
                .collect::<PyResult<Vec<_>>>()?;
            let inner = Config::build(path.as_deref(), entries).map_err(ToPyErr::to_py)?;
            Ok(PyConfig { inner })
        })
    }

    /// Every key as TOML text.
    fn to_toml(&self) -> PyResult<String> {
        guard(|| Ok(self.inner.to_toml_string()))
    }

    /// The default config file's text.
    #[staticmethod]
    fn paper_toml() -> &'static str {
        PAPER_TOML
    }

    /// The config from TOML text holding the keys that differ from the default (or every
    /// key, as to_toml() writes them).
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<PyConfig> {
        guard(|| {
            let inner = Config::from_toml_str(text).map_err(ToPyErr::to_py)?;
            Ok(PyConfig { inner })
        })
    }

    /// Pickles through the TOML text, which holds every value exactly.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        guard(|| {
            let from_toml = slf.get_type().getattr("from_toml")?;
            Ok((from_toml, (slf.get().inner.to_toml_string(),)))
        })
    }

    /// Equal when every key has the same value (as TOML text, so equality and the hash
    /// agree).
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> PyResult<bool> {
        guard(|| {
            Ok(other
                .cast::<PyConfig>()
                .is_ok_and(|o| o.get().inner.to_toml_string() == self.inner.to_toml_string()))
        })
    }

    fn __hash__(&self) -> PyResult<u64> {
        guard(|| {
            let mut h = DefaultHasher::new();
            self.inner.to_toml_string().hash(&mut h);
            Ok(h.finish())
        })
    }

    /// Config(entries=[(key, value), ...]) with the keys that differ from the default: it
    /// evaluates back to an equal config.
    fn __repr__(&self) -> PyResult<String> {
        guard(|| {
            let diff = self.inner.diff_from_default();
            if diff.is_empty() {
                return Ok("Config()".to_string());
            }
            let entries: Vec<String> = diff
                .iter()
                .map(|(key, value)| format!("({key:?}, {value})"))
                .collect();
            Ok(format!("Config(entries=[{}])", entries.join(", ")))
        })
    }
}
