//! The matrix products every layer runs on.
//!
//! - [`gemm()`]: `c = op(a)·op(b) + beta·c` on strided views (transposes are free), through
//!   the `gemm` crate or, for a few rows, a register-tiled kernel that needs no packing.
//! - [`Panels`] / [`panel_gemm`]: a matrix packed once for many products with few rows (the
//!   LSTM's recurrent weights at every time step), with the small-row kernel's bits.

mod panel;
mod sgemm;

pub use panel::{Panels, panel_gemm};
pub use sgemm::{SMALL_M, gemm};
