//! The one error type of `mpg-nn`.

use std::path::PathBuf;

/// What can go wrong in the numeric stack.
///
/// The messages read as the reward core's did when this code lived there ("invalid config",
/// "invalid value"), so an error passed through unchanged says the same thing.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// Parameter, gradient or input buffers do not fit the shape they are used with: a bug
    /// in the caller.
    #[error("invalid config: {0}")]
    Shape(String),
    /// A gradient is NaN or infinite: training diverged.
    #[error("invalid value: {0}")]
    NonFinite(String),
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
pub type Result<T, E = NnError> = std::result::Result<T, E>;
