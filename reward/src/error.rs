//! The one error type of `mpg-reward`.

use std::path::PathBuf;

/// Everything that can go wrong in the reward core.
///
/// Front doors map each variant to their own error kind in one place; the variants say what
/// kind of mistake was made and the message says exactly which.
#[derive(Debug, thiserror::Error)]
pub enum RewardError {
    /// An input buffer has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length passed.
        got: usize,
    },
    /// An input value is NaN, infinite or out of range.
    #[error("invalid value: {0}")]
    InvalidValue(String),
    /// The configuration is inconsistent or does not fit the data.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
    /// No reward method has this name.
    #[error(
        "unknown method `{0}` (mpg, gail, mt-airl, dvd, goalpro, sqil, disc-only, prox-only, no-multitask)"
    )]
    UnknownMethod(String),
    /// The datasets cannot train this model (empty, wrong sizes, missing tasks).
    #[error("invalid data: {0}")]
    Data(String),
    /// The feature exists in the API but is not built yet.
    #[error("not implemented: {0}")]
    NotImplemented(String),
    /// A checkpoint is missing, truncated, corrupted or does not match the model.
    #[error("{path}: {msg}", path = path.display())]
    Checkpoint {
        /// The file at fault.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// An I/O error with the path it happened on.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The LP oracle's solver did not reach an optimum.
    #[error("LP solver: {0}")]
    Solver(String),
    /// A numerical failure inside the network library (a bug, or a diverged model).
    #[error("network: {0}")]
    Nn(String),
    /// An error from the environment core (datasets, specs).
    #[error(transparent)]
    Env(#[from] mpg_envs::EnvError),
}

/// Shorthand for results in this crate.
pub type Result<T, E = RewardError> = std::result::Result<T, E>;

impl RewardError {
    pub(crate) fn ckpt(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        RewardError::Checkpoint {
            path: path.into(),
            msg: msg.into(),
        }
    }
}

impl From<mpg_nn::NnError> for RewardError {
    /// Buffers that do not fit their shape are a configuration error, a non-finite gradient
    /// an invalid value: the variants these errors had before the numeric stack moved.
    fn from(e: mpg_nn::NnError) -> Self {
        match e {
            mpg_nn::NnError::Shape(m) => RewardError::InvalidConfig(m),
            mpg_nn::NnError::NonFinite(m) => RewardError::InvalidValue(m),
            mpg_nn::NnError::Io { path, source } => RewardError::Io { path, source },
        }
    }
}

#[cfg(test)]
impl From<candle_core::Error> for RewardError {
    /// The candle reference networks of the tests report through the same variant.
    fn from(e: candle_core::Error) -> Self {
        RewardError::Nn(e.to_string())
    }
}
