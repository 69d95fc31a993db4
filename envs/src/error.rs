//! The one error type of `mpg-envs`.

use std::path::PathBuf;

/// Everything that can go wrong in the environment core, the experts and the datasets.
///
/// Front doors (C, Python, HTTP, CLI) map each variant to their own error kind in one place,
/// so the variants are coarse on purpose: they say *what kind* of mistake was made, and the
/// message says exactly which.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// No environment is registered under this id.
    #[error("unknown environment id `{id}` (run `mpg envs` for the list)")]
    UnknownId {
        /// The id that was asked for.
        id: String,
    },
    /// The options could not be parsed or do not apply to this environment.
    #[error("invalid options: {0}")]
    InvalidOptions(String),
    /// An input buffer has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// The length the spec requires.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
    /// An input value is NaN, infinite, or outside what the space allows.
    #[error("invalid value: {0}")]
    InvalidValue(String),
    /// `step` was called before the first `reset`, or after an episode ended.
    #[error("invalid call order: {0}")]
    State(String),
    /// The feature exists in the API but is not built yet.
    #[error("not implemented: {0}")]
    NotImplemented(String),
    /// A dataset or other file is malformed, truncated, or does not match its metadata.
    #[error("{path}: {msg}", path = path.display())]
    Format {
        /// The file at fault.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// An I/O error, with the path it happened on.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An expert could not produce an action (e.g. no path exists).
    #[error("expert failed: {0}")]
    Expert(String),
}

/// Shorthand for results in this crate.
pub type Result<T, E = EnvError> = std::result::Result<T, E>;

impl EnvError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EnvError::Io {
            path: path.into(),
            source,
        }
    }
    pub(crate) fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        EnvError::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
