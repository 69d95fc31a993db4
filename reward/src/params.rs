//! The networks' weights: named flat `f32` buffers, the one representation that trains
//! (Adam updates them in place), scores (read through [`mpg_nn::Dense`] views) and is saved
//! (one safetensors tensor per buffer).
//!
//! The initialisers draw from the model's ChaCha stream, buffer by buffer in creation order,
//! so that a model is a pure function of its seed: discriminator (`disc.lstm.l{i}.{w_ih,
//! w_hh,b}`, `disc.sa.{0,1}`, `disc.head1`, `disc.head2`), proximity (`prox.{0,1,2}`), then
//! GoalPro's members (`goal{i}.{0,1,2}`), each dense layer as `.weight (in, out)` then
//! `.bias (out)`. Weights are stored `(in, out)` so that a row-major batch `(n, in)`
//! multiplies them directly.

use std::ops::Range;

use mpg_nn::LstmShape;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, RewardError};
use crate::losses::DiscShape;

/// A source of weights by name: `(shape, values)`.
pub type WeightLookup<'a> = dyn Fn(&str) -> Option<(Vec<usize>, Vec<f32>)> + 'a;

/// Named parameter buffers with their shapes, in creation order.
#[derive(Debug, Clone, Default)]
pub struct Params {
    names: Vec<String>,
    shapes: Vec<Vec<usize>>,
    bufs: Vec<Vec<f32>>,
}

impl Params {
    /// Append an `(shape)` buffer uniform in `[-bound, bound]` (PyTorch's default for
    /// linear and LSTM layers: `bound = 1/sqrt(fan_in)`).
    pub fn uniform(&mut self, name: String, shape: &[usize], bound: f32, rng: &mut ChaCha8Rng) {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..=bound)).collect();
        self.names.push(name);
        self.shapes.push(shape.to_vec());
        self.bufs.push(data);
    }

    /// A dense layer `in → out`: `{prefix}.weight (in, out)`, `{prefix}.bias (out)`.
    pub fn linear(&mut self, input: usize, output: usize, prefix: &str, rng: &mut ChaCha8Rng) {
        let bound = 1.0 / (input.max(1) as f32).sqrt();
        self.uniform(format!("{prefix}.weight"), &[input, output], bound, rng);
        self.uniform(format!("{prefix}.bias"), &[output], bound, rng);
    }

    /// Dense layers `input → widths[0] → …` named `{prefix}.{i}`.
    pub fn mlp(&mut self, input: usize, widths: &[usize], prefix: &str, rng: &mut ChaCha8Rng) {
        let mut width = input;
        for (i, &out) in widths.iter().enumerate() {
            self.linear(width, out, &format!("{prefix}.{i}"), rng);
            width = out;
        }
    }

    /// A stacked LSTM (PyTorch's gate order, one bias): `{prefix}.l{i}.{w_ih,w_hh,b}`.
    pub fn lstm(&mut self, c: &LstmShape, prefix: &str, rng: &mut ChaCha8Rng) {
        let bound = 1.0 / (c.hidden.max(1) as f32).sqrt();
        let h4 = 4 * c.hidden;
        for i in 0..c.layers {
            let input = if i == 0 { c.input } else { c.hidden };
            self.uniform(format!("{prefix}.l{i}.w_ih"), &[input, h4], bound, rng);
            self.uniform(format!("{prefix}.l{i}.w_hh"), &[c.hidden, h4], bound, rng);
            self.uniform(format!("{prefix}.l{i}.b"), &[h4], bound, rng);
        }
    }

    /// The discriminator `d(τ, s, a)` (`disc.*`): the demo encoder if any, the (s, a)
    /// encoder `sa_in → hidden → hidden`, the head `[emb, hidden] → hidden → 1`. Returns
    /// its buffers' range.
    pub fn discriminator(&mut self, c: &DiscShape, rng: &mut ChaCha8Rng) -> Range<usize> {
        let start = self.bufs.len();
        if let Some(l) = &c.lstm {
            self.lstm(l, "disc.lstm", rng);
        }
        let emb = c.lstm.map_or(0, |l| l.hidden);
        self.mlp(c.sa_in, &[c.hidden, c.hidden], "disc.sa", rng);
        self.linear(emb + c.hidden, c.hidden, "disc.head1", rng);
        self.linear(c.hidden, 1, "disc.head2", rng);
        start..self.bufs.len()
    }

    /// A proximity net `obs → hidden → hidden → 1` (`{prefix}.*`); returns its range.
    pub fn proximity(
        &mut self,
        obs_in: usize,
        hidden: usize,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Range<usize> {
        let start = self.bufs.len();
        self.mlp(obs_in, &[hidden, hidden, 1], prefix, rng);
        start..self.bufs.len()
    }

    /// Number of buffers.
    pub fn len(&self) -> usize {
        self.bufs.len()
    }

    /// Whether there are no buffers.
    pub fn is_empty(&self) -> bool {
        self.bufs.is_empty()
    }

    /// Number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.bufs.iter().map(Vec::len).sum()
    }

    /// `(name, shape, values)` of every buffer, in creation order.
    pub fn named(&self) -> impl Iterator<Item = (&str, &[usize], &[f32])> {
        self.names
            .iter()
            .zip(&self.shapes)
            .zip(&self.bufs)
            .map(|((n, s), b)| (n.as_str(), s.as_slice(), b.as_slice()))
    }

    /// The buffers.
    pub fn bufs(&self) -> &[Vec<f32>] {
        &self.bufs
    }

    /// The buffers, to be changed in place (their lengths must stay).
    pub fn bufs_mut(&mut self) -> &mut [Vec<f32>] {
        &mut self.bufs
    }

    /// Overwrite every buffer from `(name, shape, values)`; every name must be present with
    /// its exact shape and finite values.
    pub fn assign(&mut self, lookup: &WeightLookup<'_>) -> Result<()> {
        for ((name, want), buf) in self.names.iter().zip(&self.shapes).zip(&mut self.bufs) {
            let (shape, data) = lookup(name).ok_or_else(|| {
                RewardError::InvalidConfig(format!("weights lack the tensor `{name}`"))
            })?;
            if &shape != want {
                return Err(RewardError::InvalidConfig(format!(
                    "tensor `{name}` has shape {shape:?}, the model needs {want:?}"
                )));
            }
            if data.iter().any(|v| !v.is_finite()) {
                return Err(RewardError::InvalidValue(format!(
                    "tensor `{name}` holds NaN or infinity"
                )));
            }
            *buf = data;
        }
        Ok(())
    }
}
