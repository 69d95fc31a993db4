//! # mpg-nn
//!
//! The one numeric stack of the MPG workspace: every network (the reward's discriminator and
//! proximity, the policy and critic, the demo-conditioned policy) trains and scores on these
//! hand-written passes over flat `f32` buffers.
//!
//! At the paper's sizes (batch 128, 2×256 MLPs, an LSTM over 8 demos × 50 steps) an autodiff
//! library spends most of a step in per-op dispatch, allocation and page faults rather than
//! in the products. Here every layer is one SGEMM forward and two backward, and buffers are
//! reused between steps. The `mpg-reward` and `mpg-train` tests hold every gradient built on
//! these passes equal to candle's autodiff of the same loss.
//!
//! - [`kernels`]: [`gemm()`] on strided views, [`Panels`] / [`panel_gemm`] for a matrix read
//!   many times.
//! - [`act`]: [`Act`] and the vectorised [`sigmoid_inplace`] / [`tanh_inplace`].
//! - [`layers`]: [`Dense`] / [`Tape`] (forward, backward), [`FastMlp`] (forward only, owned
//!   weights), the stacked LSTM ([`lstm_forward`], [`lstm_backward`]), self-attention and
//!   layer normalisation ([`attention_forward`], [`layer_norm_forward`] and their backwards).
//! - [`optim`]: [`Adam`] and its update loop [`adam_update`].
//! - [`reduce`]: [`sum_squares`], [`all_finite`], [`column_stats`].
//! - [`fp`]: [`flush_subnormals`](fp::flush_subnormals) and [`join_flushed`](fp::join_flushed);
//!   [`io`]: [`write_atomic`](io::write_atomic).
//!
//! Everything is deterministic: the same inputs give the same bits on every x86-64 host with
//! AVX2 + FMA (each kernel picks its path by CPU feature, and the paths agree bit for bit).
//!
//! ```
//! use mpg_nn::{Act, Adam, Dense, Tape};
//!
//! // Fit y = 2x with one linear layer.
//! let sizes = [1, 1];
//! let acts = [Act::Identity];
//! let mut params = vec![vec![0.0f32], vec![0.0]];
//! let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
//! let mut adam = Adam::new(params.iter().map(Vec::len), 0.05);
//! let mut tape = Tape::default();
//! let (x, y) = ([1.0f32, 2.0, -1.0], [2.0f32, 4.0, -2.0]);
//! for _ in 0..500 {
//!     let net = Dense::new(&sizes, &acts, &params)?;
//!     net.forward(&x, 3, &mut tape);
//!     // d/dz of the mean squared error.
//!     let d: Vec<f32> = tape.output().iter().zip(&y).map(|(z, t)| 2.0 * (z - t) / 3.0).collect();
//!     net.backward_set(&mut tape, &d, &mut grads, None);
//!     adam.step(&mut params, &grads)?;
//! }
//! assert!((params[0][0] - 2.0).abs() < 1e-2, "{}", params[0][0]);
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

#![warn(missing_docs)]

pub mod act;
mod error;
pub mod fp;
pub mod io;
pub mod kernels;
pub mod layers;
pub mod optim;
pub mod reduce;

pub use act::{Act, sigmoid, sigmoid_inplace, tanh_inplace};
pub use error::{NnError, Result};
pub use kernels::{Panels, SMALL_M, gemm, panel_gemm};
pub use layers::attention::{
    attention_backward, attention_forward, layer_norm_backward, layer_norm_forward,
};
pub use layers::dense::{Dense, Tape};
pub use layers::lstm::{LstmShape, LstmTape, lstm_backward, lstm_forward};
pub use layers::mlp::{FastMlp, grow};
pub use optim::{Adam, adam_update};
pub use reduce::{all_finite, column_stats, sum_squares};
