//! The one error type of `mpg-train`.

use std::path::PathBuf;

/// Everything that can go wrong while training, evaluating or checkpointing a policy.
///
/// Coarse on purpose (as in `mpg-envs`): the variant says what kind of mistake it is, the
/// message says exactly which, and front doors map variants to their own error kinds.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An error from the environment core (bad id, options, actions, datasets).
    #[error(transparent)]
    Env(#[from] mpg_envs::EnvError),
    /// An error inside the tensor code (shapes, dtypes); a bug if it ever reaches a user.
    #[error("tensor error: {0}")]
    Tensor(String),
    /// The training configuration is malformed or inconsistent.
    #[error("invalid config: {0}")]
    Config(String),
    /// An input (demos, buffers, checkpoints) does not fit the environment or is non-finite.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// Training produced NaN or infinity (diverged).
    #[error("training diverged: {0}")]
    Diverged(String),
    /// The reward source failed.
    #[error("reward source: {0}")]
    Reward(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// The feature exists in the API but is not built yet.
    #[error("not implemented: {0}")]
    NotImplemented(String),
    /// A checkpoint or result file is malformed or does not match this run.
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
}

/// Shorthand for results in this crate.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;

#[cfg(test)]
impl From<candle_core::Error> for TrainError {
    /// The candle reference of the tests.
    fn from(e: candle_core::Error) -> Self {
        TrainError::Tensor(e.to_string())
    }
}

impl TrainError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainError::Io {
            path: path.into(),
            source,
        }
    }
    pub(crate) fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        TrainError::Format {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
