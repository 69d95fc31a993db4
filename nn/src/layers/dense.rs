//! Stacks of dense layers on borrowed flat buffers: forward with a tape, backward into
//! parameter gradients (and the input's).
//!
//! Parameters are per layer `weight (in, out)` row-major, then `bias (out)`: PyTorch's
//! `nn.Linear` transposed, so that a forward is `x · W` with no transpose. Every layer is one
//! [`gemm()`] forward and two backward (strides make the transposes free).
//!
//! ```
//! use mpg_nn::{Act, Dense, Tape};
//! let sizes = [2, 3, 1];
//! let acts = [Act::Tanh, Act::Identity];
//! let params = vec![vec![0.1; 6], vec![0.0; 3], vec![0.5; 3], vec![0.2]];
//! let net = Dense::new(&sizes, &acts, &params)?;
//! let mut tape = Tape::default();
//! net.forward(&[1.0, -1.0], 1, &mut tape);
//! assert!((tape.output()[0] - 0.2).abs() < 1e-6);
//! let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
//! net.backward(&mut tape, &[1.0], &mut grads, None);
//! assert_eq!(grads[3], [1.0]);
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

use crate::act::Act;
use crate::error::{NnError, Result};
use crate::kernels::gemm;

/// A stack of dense layers `sizes[0] → … → sizes[L]`, layer `l` followed by `acts[l]`,
/// over borrowed parameters.
#[derive(Debug, Clone, Copy)]
pub struct Dense<'a> {
    sizes: &'a [usize],
    acts: &'a [Act],
    params: &'a [Vec<f32>],
}

/// Activations of a [`Dense`] forward, kept for its backward; reusable across calls.
#[derive(Debug, Default)]
pub struct Tape {
    acts: Vec<Vec<f32>>,
    grad: Vec<f32>,
    grad_in: Vec<f32>,
    batch: usize,
}

impl Tape {
    /// The output of the last forward, `batch × sizes[L]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map_or(&[], |v| v.as_slice())
    }
}

impl<'a> Dense<'a> {
    /// Check the parameters against the sizes (`2·L` buffers of the right lengths).
    pub fn new(sizes: &'a [usize], acts: &'a [Act], params: &'a [Vec<f32>]) -> Result<Self> {
        let layers = sizes.len().saturating_sub(1);
        let ok = layers > 0
            && acts.len() == layers
            && params.len() == 2 * layers
            && (0..layers).all(|l| {
                params[2 * l].len() == sizes[l] * sizes[l + 1]
                    && params[2 * l + 1].len() == sizes[l + 1]
            });
        if !ok {
            return Err(NnError::Shape(format!(
                "{} parameter buffers do not fit the layer sizes {sizes:?}",
                params.len()
            )));
        }
        Ok(Dense {
            sizes,
            acts,
            params,
        })
    }

    /// Layer `l` on `batch` rows: `y (batch × sizes[l+1]) = act(x W + b)`, every row of `y`
    /// overwritten. The one dense forward of the workspace: training tapes and scoring
    /// copies ([`crate::FastMlp`]) both run it, so both give the same bits.
    pub fn layer(&self, l: usize, x: &[f32], batch: usize, y: &mut [f32]) {
        let (inp, out) = (self.sizes[l], self.sizes[l + 1]);
        let y = &mut y[..batch * out];
        for row in y.chunks_exact_mut(out) {
            row.copy_from_slice(&self.params[2 * l + 1]);
        }
        let w = &self.params[2 * l];
        gemm(batch, inp, out, x, (inp, 1), w, (out, 1), 1.0, y, out);
        self.acts[l].forward(y);
    }

    /// `x (n × sizes[0]) → out (n × sizes[L])` without a tape: the hidden layers alternate
    /// between `a` and `b` (grown as needed, never shrunk, so steady-state scoring does not
    /// allocate). The forward of every scoring path ([`crate::FastMlp::forward`] and views
    /// over a model's own buffers alike).
    pub fn forward_buffers(
        &self,
        x: &[f32],
        n: usize,
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        let w = self.sizes.iter().skip(1).copied().max().unwrap_or(0);
        crate::layers::mlp::grow(a, n * w);
        crate::layers::mlp::grow(b, n * w);
        let last = self.sizes.len().saturating_sub(2);
        for i in 0..self.sizes.len().saturating_sub(1) {
            // Layers alternate between the two buffers: layer i reads what layer i−1 wrote.
            let (src, dst): (&[f32], &mut [f32]) = if i == 0 {
                (x, if i == last { &mut out[..] } else { &mut a[..] })
            } else if i % 2 == 1 {
                (&a[..], if i == last { &mut out[..] } else { &mut b[..] })
            } else {
                (&b[..], if i == last { &mut out[..] } else { &mut a[..] })
            };
            self.layer(i, src, n, dst);
        }
    }

    /// The layer widths, input first.
    pub fn sizes(&self) -> &'a [usize] {
        self.sizes
    }

    /// The activation after each layer.
    pub fn acts(&self) -> &'a [Act] {
        self.acts
    }

    /// The parameter buffers: per layer `weight (in, out)` row-major, then `bias (out)`.
    pub fn params(&self) -> &'a [Vec<f32>] {
        self.params
    }

    /// A view the caller has already checked (a [`crate::FastMlp`] checks at construction).
    pub(crate) fn unchecked(sizes: &'a [usize], acts: &'a [Act], params: &'a [Vec<f32>]) -> Self {
        Dense {
            sizes,
            acts,
            params,
        }
    }

    /// Forward `x (batch × sizes[0])`, recording the activations in `tape`.
    pub fn forward(&self, x: &[f32], batch: usize, tape: &mut Tape) {
        let layers = self.sizes.len() - 1;
        tape.acts.resize_with(layers + 1, Vec::new);
        tape.batch = batch;
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(&x[..batch * self.sizes[0]]);
        for l in 0..layers {
            let (done, rest) = tape.acts.split_at_mut(l + 1);
            let y = &mut rest[0];
            y.resize(batch * self.sizes[l + 1], 0.0);
            self.layer(l, &done[l], batch, y);
        }
    }

    /// Backward from `d_out` (the loss's gradient wrt the last forward's output), adding
    /// each parameter's gradient into `grads` (laid out as the parameters) and, when given,
    /// writing the gradient wrt the input into `d_in`.
    pub fn backward(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        d_in: Option<&mut Vec<f32>>,
    ) {
        self.backward_with(tape, d_out, grads, d_in, false)
    }

    /// [`Dense::backward`] writing the parameter gradients instead of adding them: the
    /// buffers need no zeroing first (a PPO update zeroes 0.6 MB of them per minibatch
    /// otherwise), and the values are those of adding into zeros.
    pub fn backward_set(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        d_in: Option<&mut Vec<f32>>,
    ) {
        self.backward_with(tape, d_out, grads, d_in, true)
    }

    fn backward_with(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        mut d_in: Option<&mut Vec<f32>>,
        overwrite: bool,
    ) {
        let beta = if overwrite { 0.0 } else { 1.0 };
        let layers = self.sizes.len() - 1;
        let batch = tape.batch;
        tape.grad.clear();
        tape.grad
            .extend_from_slice(&d_out[..batch * self.sizes[layers]]);
        for l in (0..layers).rev() {
            let (inp, out) = (self.sizes[l], self.sizes[l + 1]);
            self.acts[l].backward(&tape.acts[l + 1], &mut tape.grad);
            let (h, dz) = (&tape.acts[l], &tape.grad);
            // d weight (in, out) += hᵀ · dz (or = with `overwrite`)
            gemm(
                inp,
                batch,
                out,
                h,
                (1, inp),
                dz,
                (out, 1),
                beta,
                &mut grads[2 * l],
                out,
            );
            let db = &mut grads[2 * l + 1];
            if overwrite {
                db.fill(0.0);
            }
            for row in dz.chunks_exact(out) {
                db.iter_mut().zip(row).for_each(|(g, &d)| *g += d);
            }
            let target = if l == 0 {
                match d_in.as_deref_mut() {
                    Some(v) => v,
                    None => break,
                }
            } else {
                &mut tape.grad_in
            };
            // d h (batch, in) = dz · weightᵀ; beta = 0 overwrites, so no zeroing first.
            target.resize(batch * inp, 0.0);
            let w = &self.params[2 * l];
            gemm(batch, out, inp, dz, (out, 1), w, (1, out), 0.0, target, inp);
            if l > 0 {
                std::mem::swap(&mut tape.grad, &mut tape.grad_in);
            }
        }
    }
}
