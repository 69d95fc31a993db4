//! The reward networks' losses and their gradients, on the layers of [`mpg_nn`].
//!
//! Parameters are flat buffers in the order the networks are built in
//! ([`crate::params::Params::discriminator`], [`crate::params::Params::proximity`]): per dense layer
//! `weight (in, out)` row-major then `bias (out)`; per LSTM layer `w_ih`, `w_hh`, `b`. The
//! tests hold every gradient here equal to candle's autodiff of the same loss.
//!
//! - [`disc`]: [`disc_grads`], the discriminator's BCE on a batch ([`DiscShape`],
//!   [`DiscBatch`], [`DiscWorkspace`]).
//! - [`prox`]: [`prox_grads`], the proximity's Eq. 3 ([`ProxGroups`], [`ProxScratch`]), and
//!   [`goal_grads`], GoalPro's regression.
//! - [`penalty`]: [`disc_grad_penalty`], the discriminator's gradient penalty
//!   ([`PenaltyWorkspace`]).

pub mod disc;
pub mod penalty;
pub mod prox;

pub use disc::{DiscBatch, DiscShape, DiscWorkspace, disc_grads};
pub use penalty::{PenaltyWorkspace, disc_grad_penalty};
pub use prox::{ProxGroups, ProxScratch, goal_grads, prox_grads};
