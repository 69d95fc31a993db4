//! The names `mpg-train` imported from this module before the numeric stack moved to
//! [`mpg_nn`] and the losses to [`crate::losses`].

// merge shim: the lead removes this module at merge, once train imports from mpg_nn.
pub use mpg_nn::fp::{flush_subnormals, join_flushed};
pub use mpg_nn::{Act, Adam, Dense, Tape, column_stats};
