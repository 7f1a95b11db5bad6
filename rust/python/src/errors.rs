//! Core errors as Python exceptions: each failure kind has its own class, all `ValueError`s
//! except a missing file, which is a `FileNotFoundError`. The classes live in module
//! `forearm_push` (which re-exports them), so they display and pickle under that name.
//! Panics caught at the boundary become `RuntimeError`s ([`guard`], [`Poison`]), never
//! pyo3's `PanicException`.

use forearm_push_core::config::ConfigError as CoreConfigError;
use forearm_push_core::robot::timing::TimingError;
use forearm_push_core::robot::RobotError;
use forearm_push_core::sweep_screen::ScreenError;
use forearm_push_core::task::{SnapshotError, TaskError};
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::{PyErr, PyResult};
use std::any::Any;
use std::panic::{self, AssertUnwindSafe};
use std::sync::Mutex;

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

impl ToPyErr for ScreenError {
    fn to_py(self) -> PyErr {
        match self {
            ScreenError::Timing(e) => e.to_py(),
            ScreenError::Task(e) => e.to_py(),
        }
    }
}

impl ToPyErr for TaskError {
    fn to_py(self) -> PyErr {
        let message = self.to_string();
        task_exception(&self, message)
    }
}

/// The exception of a task error, with `message` (a batch's names the env).
pub fn task_exception(error: &TaskError, message: String) -> PyErr {
    match error {
        TaskError::ActionOutOfRange { .. } | TaskError::InvalidAction { .. } => {
            InvalidActionError::new_err(message)
        }
        TaskError::Scene(_) => SceneError::new_err(message),
        TaskError::StateMismatch { .. } | TaskError::FrameCount(_) => {
            PyValueError::new_err(message)
        }
        TaskError::EpisodeOver => PyRuntimeError::new_err(message),
    }
}

impl ToPyErr for SnapshotError {
    fn to_py(self) -> PyErr {
        PyValueError::new_err(self.to_string())
    }
}

/// The message a panic carried.
fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}

/// `f`'s result, or the message of a panic in it (or in a thread-pool job it waits for).
fn catch<T>(f: impl FnOnce() -> PyResult<T>) -> Result<PyResult<T>, String> {
    panic::catch_unwind(AssertUnwindSafe(f)).map_err(|payload| panic_message(payload.as_ref()))
}

/// The `RuntimeError` of a caught panic.
fn internal_error(message: &str, consequence: &str) -> PyErr {
    PyRuntimeError::new_err(format!(
        "internal error (a bug, please report it): {message}{consequence}"
    ))
}

/// Runs `f`, turning a panic (in it or in a thread-pool job it waits for) into a
/// `RuntimeError` naming it: pyo3 would raise its `PanicException`, a `BaseException`
/// that `except Exception` lets through.
pub fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch(f).unwrap_or_else(|message| Err(internal_error(&message, "")))
}

/// The health of an object with state: a panic may stop a call halfway, leaving the state
/// half-changed, so after one every call but a reset raises until a reset succeeds.
#[derive(Debug, Default)]
pub struct Poison(Mutex<Option<String>>);

impl Poison {
    fn cause(&self) -> std::sync::MutexGuard<'_, Option<String>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `f` as [`guard`] does, unless an earlier panic poisoned the object; a panic in
    /// `f` poisons it.
    pub fn run<T>(&self, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
        if let Some(cause) = self.cause().as_ref() {
            return Err(PyRuntimeError::new_err(format!(
                "unusable after an internal error ({cause}): call reset()"
            )));
        }
        self.watch(f)
    }

    /// Runs a reset `f`, poisoned or not: its success cures the object.
    pub fn reset<T>(&self, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
        let out = self.watch(f)?;
        *self.cause() = None;
        Ok(out)
    }

    fn watch<T>(&self, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
        catch(f).unwrap_or_else(|message| {
            let err = internal_error(&message, "; unusable until reset()");
            *self.cause() = Some(message);
            Err(err)
        })
    }
}
