//! [`FastMlp`]: a dense network that owns its weights, for batched inference without a tape.
//!
//! The scoring path of every network (the reward's proximity nets and discriminator
//! encoder, the policy and critic of a rollout) is this forward: the layers of [`Dense`]
//! alternating between two caller-owned buffers, so that a call allocates nothing once they
//! have grown to the batch size.
//!
//! ```
//! use mpg_nn::{Act, FastMlp};
//! let net = FastMlp::new(
//!     vec![2, 4, 1],
//!     vec![Act::Relu, Act::Identity],
//!     vec![vec![0.5; 8], vec![0.0; 4], vec![1.0; 4], vec![0.1]],
//! )?;
//! let (mut a, mut b, mut y) = (Vec::new(), Vec::new(), [0.0f32; 1]);
//! net.forward(&[1.0, 1.0], 1, &mut a, &mut b, &mut y);
//! assert!((y[0] - 4.1).abs() < 1e-6);
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

use crate::act::Act;
use crate::error::{NnError, Result};
use crate::layers::dense::Dense;

/// A dense network `sizes[0] → … → sizes[L]` over its own parameters (laid out as
/// [`Dense`]'s), layer `l` followed by `acts[l]`.
#[derive(Debug, Clone, Default)]
pub struct FastMlp {
    sizes: Vec<usize>,
    acts: Vec<Act>,
    params: Vec<Vec<f32>>,
}

impl FastMlp {
    /// A network over `params`, checked against the sizes as [`Dense::new`] checks them.
    pub fn new(sizes: Vec<usize>, acts: Vec<Act>, params: Vec<Vec<f32>>) -> Result<Self> {
        Dense::new(&sizes, &acts, &params)?;
        Ok(FastMlp {
            sizes,
            acts,
            params,
        })
    }

    /// The network as a [`Dense`] view, for a training step on its weights.
    pub fn dense(&self) -> Dense<'_> {
        Dense::unchecked(&self.sizes, &self.acts, &self.params)
    }

    /// The parameter buffers (per layer weight, then bias).
    pub fn params(&self) -> &[Vec<f32>] {
        &self.params
    }

    /// The parameter buffers, to be changed in place (their lengths must stay).
    pub fn params_mut(&mut self) -> &mut [Vec<f32>] {
        &mut self.params
    }

    /// The layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Floating-point operations of one row through every layer (a multiply-add counts 2;
    /// activations are not counted).
    pub fn flops(&self) -> u64 {
        self.sizes
            .windows(2)
            .map(|w| 2 * (w[0] * w[1]) as u64)
            .sum()
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.sizes.first().copied().unwrap_or(0)
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        if self.sizes.len() < 2 {
            return 0;
        }
        self.sizes.last().copied().unwrap_or(0)
    }

    /// `x (n × input) → out (n × output)`, with hidden layers in `a` and `b` (grown as
    /// needed, never shrunk).
    ///
    /// # Panics
    /// If `x` or `out` is shorter than `n` rows.
    pub fn forward(
        &self,
        x: &[f32],
        n: usize,
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        self.dense().forward_buffers(x, n, a, b, out);
    }

    /// [`FastMlp::forward`] with the lengths checked: `x` holds exactly `batch` rows of the
    /// input, `y` exactly `batch` rows of the output.
    pub fn forward_checked(
        &self,
        x: &[f32],
        batch: usize,
        y: &mut [f32],
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
    ) -> Result<()> {
        if x.len() != batch * self.input_dim() || y.len() != batch * self.output_dim() {
            return Err(NnError::Shape(format!(
                "forward: {} inputs and {} outputs for a batch of {batch} through {}→{}",
                x.len(),
                y.len(),
                self.input_dim(),
                self.output_dim()
            )));
        }
        self.forward(x, batch, a, b, y);
        Ok(())
    }
}

/// Grow `v` to at least `len` values; never shrinks, so steady-state calls do not allocate.
#[inline]
pub fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::dense::Tape;

    /// The forward of a [`FastMlp`] is its [`Dense`] tape's forward, bit for bit, for every
    /// depth (the buffers alternate differently for odd and even layer counts).
    #[test]
    fn forward_gives_the_tape_bits() {
        for depth in 1..=4usize {
            let mut sizes = vec![5usize];
            sizes.extend((0..depth).map(|l| 3 + 4 * l));
            let mut acts = vec![Act::Tanh; depth];
            acts[0] = Act::Relu;
            acts[depth - 1] = Act::Identity;
            let params: Vec<Vec<f32>> = (0..2 * depth)
                .map(|k| {
                    let len = if k % 2 == 0 {
                        sizes[k / 2] * sizes[k / 2 + 1]
                    } else {
                        sizes[k / 2 + 1]
                    };
                    (0..len)
                        .map(|i| ((i * 7 + k) as f32 * 0.37).sin())
                        .collect()
                })
                .collect();
            let net = FastMlp::new(sizes.clone(), acts.clone(), params.clone()).unwrap();
            let n = 9;
            let x: Vec<f32> = (0..n * 5).map(|i| (i as f32 * 0.11).cos()).collect();
            let mut tape = Tape::default();
            net.dense().forward(&x, n, &mut tape);
            let mut y = vec![0.0; n * net.output_dim()];
            let (mut a, mut b) = (Vec::new(), Vec::new());
            net.forward_checked(&x, n, &mut y, &mut a, &mut b).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&y), bits(tape.output()), "depth {depth}");
            assert!(
                net.forward_checked(&x, n - 1, &mut y, &mut a, &mut b)
                    .is_err()
            );
        }
        assert!(
            FastMlp::new(
                vec![2, 3],
                vec![Act::Relu],
                vec![vec![0.0; 5], vec![0.0; 3]]
            )
            .is_err()
        );
    }
}
