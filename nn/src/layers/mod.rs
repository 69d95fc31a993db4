//! Layers with their backward passes, on flat `f32` buffers.
//!
//! - [`Dense`](dense::Dense) / [`Tape`](dense::Tape): a stack of dense layers over borrowed parameters, forward with a
//!   tape and backward into the gradients; [`FastMlp`](mlp::FastMlp): the same layers over owned
//!   parameters, forward only, for scoring and rollouts.
//! - [`attention_forward`](attention::attention_forward) / [`layer_norm_forward`](attention::layer_norm_forward)
//!   and their backwards: a transformer's self-attention and layer normalisation.
//! - [`lstm_forward`](lstm::lstm_forward) / [`lstm_backward`](lstm::lstm_backward): a stacked LSTM over a batch of sequences.

pub mod attention;
pub mod dense;
pub mod lstm;
pub mod mlp;
