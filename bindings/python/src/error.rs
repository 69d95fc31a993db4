//! The one place where Rust errors become Python exceptions.
//!
//! The exception classes live in `mpg/errors.py`, not here, because each one has two bases
//! (e.g. `ShapeError(MpgError, ValueError)`) so that code catching the builtin kind keeps
//! working; pyo3's `create_exception!` can only give one.

use std::panic::{AssertUnwindSafe, catch_unwind};

use mpg_envs::EnvError;
use mpg_reward::RewardError;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// Everything a binding call can fail with.
#[derive(Debug, thiserror::Error)]
pub(crate) enum Error {
    /// An error of the environment core.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// An error of the reward core.
    #[error(transparent)]
    Reward(#[from] RewardError),
    /// An array from Python has the wrong shape (the core only sees flat lengths).
    #[error("{what}: expected shape {expected:?}, got {got:?}")]
    Shape {
        what: &'static str,
        expected: Vec<usize>,
        got: Vec<usize>,
    },
    /// A value from Python the core never sees (a dict entry, a config field).
    #[error("invalid value: {0}")]
    InvalidValue(String),
    /// A lock was poisoned by a panic in an earlier call on the same object.
    #[error("this object is unusable after an internal error in an earlier call")]
    Poisoned,
    /// A panic in the core, caught before it could unwind into Python.
    #[error("internal error (a bug in mpg; please report it): {0}")]
    Panic(String),
}

pub(crate) type Result<T, E = Error> = std::result::Result<T, E>;

/// The trainer's data preparation fails with env errors, file errors or its own; each becomes
/// the exception an env or dataset call would raise for the same fault.
impl From<mpg_train::TrainError> for Error {
    fn from(e: mpg_train::TrainError) -> Self {
        use mpg_train::TrainError as T;
        match e {
            T::Env(e) => Error::Env(e),
            T::Io { path, source } => Error::Env(EnvError::Io { path, source }),
            T::Format { path, msg } => Error::Env(EnvError::Format { path, msg }),
            T::NotImplemented(m) => Error::Env(EnvError::NotImplemented(m)),
            other => Error::InvalidValue(other.to_string()),
        }
    }
}

/// Run `f`, turning a panic into [`Error::Panic`]: unwinding into the interpreter would abort
/// it, and pyo3's own `PanicException` derives from `BaseException`, which `except Exception`
/// does not catch.
pub(crate) fn guard<T>(f: impl FnOnce() -> Result<T>) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panic without a message".into());
            Err(Error::Panic(msg))
        }
    }
}

/// The name of the `mpg.errors` class for an error, and the path it names if any.
fn class_of(e: &Error) -> (&'static str, Option<String>) {
    match e {
        Error::Env(e) => env_class(e),
        Error::Reward(e) => match e {
            RewardError::Shape { .. } => ("ShapeError", None),
            RewardError::InvalidValue(_) | RewardError::Data(_) => ("InvalidValueError", None),
            RewardError::InvalidConfig(_) | RewardError::UnknownMethod(_) => {
                ("InvalidOptionsError", None)
            }
            RewardError::NotImplemented(_) => ("UnimplementedError", None),
            RewardError::Checkpoint { path, .. } => {
                ("CheckpointError", Some(path.display().to_string()))
            }
            RewardError::Io { path, .. } => ("MpgIOError", Some(path.display().to_string())),
            RewardError::Solver(_) | RewardError::Nn(_) => ("RewardError", None),
            RewardError::Env(e) => env_class(e),
        },
        Error::Shape { .. } => ("ShapeError", None),
        Error::InvalidValue(_) => ("InvalidValueError", None),
        Error::Poisoned => ("StateError", None),
        Error::Panic(_) => ("InternalError", None),
    }
}

fn env_class(e: &EnvError) -> (&'static str, Option<String>) {
    match e {
        EnvError::UnknownId { .. } => ("UnknownEnvError", None),
        EnvError::InvalidOptions(_) => ("InvalidOptionsError", None),
        EnvError::Shape { .. } => ("ShapeError", None),
        EnvError::InvalidValue(_) => ("InvalidValueError", None),
        EnvError::State(_) => ("StateError", None),
        EnvError::NotImplemented(_) => ("UnimplementedError", None),
        EnvError::Format { path, .. } => ("DatasetFormatError", Some(path.display().to_string())),
        EnvError::Io { path, .. } => ("MpgIOError", Some(path.display().to_string())),
        EnvError::Expert(_) => ("ExpertError", None),
    }
}

macro_rules! classes {
    ($($name:ident),* $(,)?) => {
        fn lookup<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyType>> {
            $(
                #[allow(non_upper_case_globals)]
                static $name: PyOnceLock<Py<PyType>> = PyOnceLock::new();
            )*
            let cell = match name {
                $(stringify!($name) => &$name,)*
                _ => return Err(PyRuntimeError::new_err(format!("no exception class {name}"))),
            };
            cell.import(py, "mpg.errors", name).cloned()
        }
    };
}

classes!(
    UnknownEnvError,
    InvalidOptionsError,
    ShapeError,
    InvalidValueError,
    StateError,
    UnimplementedError,
    DatasetFormatError,
    MpgIOError,
    ExpertError,
    CheckpointError,
    RewardError,
    InternalError,
);

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        let (name, path) = class_of(&e);
        let msg = e.to_string();
        Python::attach(|py| match lookup(py, name) {
            Ok(cls) => match path {
                Some(p) => PyErr::from_type(cls, (msg, p)),
                None => PyErr::from_type(cls, (msg,)),
            },
            // Only if the package is broken (the extension imported without `mpg.errors`).
            Err(_) => PyRuntimeError::new_err(msg),
        })
    }
}
