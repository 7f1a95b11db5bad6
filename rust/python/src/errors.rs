//! Core errors as Python exceptions: each failure kind has its own class, all `ValueError`s
//! except a missing file, which is a `FileNotFoundError`. The classes live in module
//! `forearm_push` (which re-exports them), so they display and pickle under that name.

use forearm_push_core::config::ConfigError as CoreConfigError;
use forearm_push_core::robot::timing::TimingError;
use forearm_push_core::robot::RobotError;
use forearm_push_core::task::{SnapshotError, TaskError};
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

create_exception!(
    forearm_push,
    ConfigError,
    PyValueError,
    "A config key is unknown, of the wrong type, NaN or out of range."
);
create_exception!(
    forearm_push,
    UrdfError,
    PyValueError,
    "A URDF is malformed or breaks the UR5 model's assumptions."
);
create_exception!(
    forearm_push,
    SceneError,
    PyValueError,
    "A given scene is invalid (overlap, NaN, shape, count)."
);
create_exception!(
    forearm_push,
    InvalidActionError,
    PyValueError,
    "An action is outside the space, or masked under invalid_action = \"raise\"."
);

/// Converts a core error into the matching Python exception.
pub trait ToPyErr {
    /// The Python exception.
    fn to_py(self) -> PyErr;
}

impl ToPyErr for CoreConfigError {
    fn to_py(self) -> PyErr {
        match self {
            CoreConfigError::FileNotFound(_) => PyFileNotFoundError::new_err(self.to_string()),
            _ => ConfigError::new_err(self.to_string()),
        }
    }
}

impl ToPyErr for RobotError {
    fn to_py(self) -> PyErr {
        match self {
            RobotError::FileNotFound(_) => PyFileNotFoundError::new_err(self.to_string()),
            RobotError::NonFinite(_) => PyValueError::new_err(self.to_string()),
            _ => UrdfError::new_err(self.to_string()),
        }
    }
}

impl ToPyErr for TimingError {
    fn to_py(self) -> PyErr {
        ConfigError::new_err(self.to_string())
    }
}

impl ToPyErr for TaskError {
    fn to_py(self) -> PyErr {
        match self {
            TaskError::ActionOutOfRange { .. } | TaskError::InvalidAction { .. } => {
                InvalidActionError::new_err(self.to_string())
            }
            TaskError::Scene(_) => SceneError::new_err(self.to_string()),
            TaskError::StateMismatch { .. } => PyValueError::new_err(self.to_string()),
            TaskError::EpisodeOver => PyRuntimeError::new_err(self.to_string()),
        }
    }
}

impl ToPyErr for SnapshotError {
    fn to_py(self) -> PyErr {
        PyValueError::new_err(self.to_string())
    }
}
