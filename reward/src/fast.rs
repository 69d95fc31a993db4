//! The scoring forward on the networks' own buffers ([`crate::params::Params`]): the
//! proximity nets through [`Dense::forward_buffers`](mpg_nn::Dense::forward_buffers), the discriminator through [`FastDisc`], which
//! keeps only what depends on the cached target demos.
//!
//! Tests hold every output equal to the candle forward within 1e-5. Buffers live in a
//! caller-owned [`Scratch`] so that a call allocates nothing once the buffers have grown to
//! the batch size.

use mpg_nn::{Act, Dense, gemm, grow, tanh_inplace};

/// The logistic function, as candle computes it (the proximity head applies it).
pub use mpg_nn::sigmoid;

use crate::error::Result;
use crate::losses::DiscShape;

/// The activations of the discriminator's (s, a) encoder: tanh after both layers.
const SA_ACTS: [Act; 2] = [Act::Tanh, Act::Tanh];

/// Floating-point operations of one row through dense layers of `sizes` (a multiply-add
/// counts 2; activations are not counted).
pub fn dense_flops(sizes: &[usize]) -> u64 {
    sizes.windows(2).map(|w| 2 * (w[0] * w[1]) as u64).sum()
}

/// The discriminator's scoring form over its buffers. The head's first layer splits into a
/// demo part, folded with the bias into one constant row per cached target demo
/// (`c_k = e_k W_demo + b`), and an (s, a) part computed once per row:
/// `d = mean_k σ(w₂ · tanh(h W_sa + c_k) + b₂)`.
#[derive(Debug, Clone, Default)]
pub struct FastDisc {
    /// Widths of the (s, a) encoder: `sa_in, hidden, hidden`.
    sa_sizes: [usize; 3],
    /// Index of the (s, a) encoder's first buffer among the discriminator's.
    at: usize,
    /// Width of the demo embedding (0 without an encoder).
    emb: usize,
    consts: Vec<f32>,
    hidden: usize,
    k: usize,
}

impl FastDisc {
    /// The per-demo constants of the discriminator with buffers `params` (laid out as
    /// [`crate::params::Params::discriminator`]'s) and shape `c`, for the demo embeddings
    /// `emb` (`k × emb_dim`, empty for a plain discriminator).
    pub fn new(c: &DiscShape, params: &[Vec<f32>], emb: &[f32], k: usize) -> Result<Self> {
        let at = c.lstm.map_or(0, |l| l.num_buffers());
        let sa_sizes = [c.sa_in, c.hidden, c.hidden];
        Dense::new(&sa_sizes, &SA_ACTS, params.get(at..at + 4).unwrap_or(&[]))?;
        let hidden = c.hidden;
        let e = c.lstm.map_or(0, |l| l.hidden);
        let fits = params.len() == c.num_buffers()
            && params[at + 4].len() == (e + hidden) * hidden
            && params[at + 5].len() == hidden
            && params[at + 6].len() == hidden
            && params[at + 7].len() == 1
            && emb.len() >= if e == 0 { 0 } else { k * e };
        if !fits {
            return Err(crate::RewardError::InvalidConfig(format!(
                "{} discriminator buffers do not fit its shape {c:?}",
                params.len()
            )));
        }
        let (w1, b1) = (&params[at + 4], &params[at + 5]);
        let w_demo = &w1[..e * hidden];
        let k = if e == 0 { 1 } else { k };
        let mut consts = vec![0.0; k * hidden];
        for (j, c) in consts.chunks_exact_mut(hidden).enumerate() {
            c.copy_from_slice(b1);
            if e > 0 {
                let ej = &emb[j * e..(j + 1) * e];
                for (q, &eq) in ej.iter().enumerate() {
                    for (cv, &wv) in c.iter_mut().zip(&w_demo[q * hidden..(q + 1) * hidden]) {
                        *cv += eq * wv;
                    }
                }
            }
        }
        Ok(FastDisc {
            sa_sizes,
            at,
            emb: e,
            consts,
            hidden,
            k,
        })
    }

    /// Floating-point operations of one row: the (s, a) MLP, its share of the first head
    /// layer, and per demo the add, the second head layer's dot product (tanh not counted).
    pub fn flops(&self) -> u64 {
        let h = self.hidden as u64;
        dense_flops(&self.sa_sizes) + 2 * h * h + self.k as u64 * 3 * h
    }

    /// Demo embeddings each row's `d` is averaged over (1 for a plain discriminator).
    pub fn demos(&self) -> usize {
        self.k
    }

    /// `d` for `n` encoded rows `sa (n × sa_in)` into `out (n)`, with the discriminator's
    /// buffers `params` (those this was built from, or trained versions of them: the
    /// per-demo constants are as of the last [`FastDisc::new`]).
    ///
    /// # Panics
    /// If `params` does not have the layout [`FastDisc::new`] checked.
    pub fn forward(
        &self,
        params: &[Vec<f32>],
        sa: &[f32],
        n: usize,
        s: &mut Scratch,
        out: &mut [f32],
    ) {
        let (h, at) = (self.hidden, self.at);
        let net = Dense::new(&self.sa_sizes, &SA_ACTS, &params[at..at + 4])
            .expect("the discriminator's buffers keep the layout checked by FastDisc::new");
        let w_sa = &params[at + 4][self.emb * h..];
        let (w2, b2) = (&params[at + 6], params[at + 7][0]);
        grow(&mut s.h, n * h);
        grow(&mut s.z, n * h);
        grow(&mut s.row, h);
        net.forward_buffers(sa, n, &mut s.a, &mut s.b, &mut s.h[..n * h]);
        gemm(n, h, h, &s.h, (h, 1), w_sa, (h, 1), 0.0, &mut s.z, h);
        let inv_k = 1.0 / self.k as f32;
        for (i, o) in out[..n].iter_mut().enumerate() {
            let z = &s.z[i * h..(i + 1) * h];
            let mut acc = 0.0f32;
            for c in self.consts.chunks_exact(h) {
                for ((r, &zv), &cv) in s.row.iter_mut().zip(z).zip(c) {
                    *r = zv + cv;
                }
                tanh_inplace(&mut s.row[..h]);
                let logit = dot(&s.row[..h], w2) + b2;
                acc += sigmoid(logit);
            }
            *o = acc * inv_k;
        }
    }
}

/// Per-call buffers of the fast path; owned by [`crate::Scores`].
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    /// Encoded (s, a) rows.
    pub sa: Vec<f32>,
    /// Encoded observations: `s` rows then `s'` rows.
    pub obs: Vec<f32>,
    /// Logits / outputs of the proximity nets (`2n`).
    pub out: Vec<f32>,
    /// Per-net outputs of an ensemble.
    pub ens: Vec<f32>,
    /// Hidden-layer buffers of [`Dense::forward_buffers`](mpg_nn::Dense::forward_buffers).
    pub a: Vec<f32>,
    /// The other hidden-layer buffer.
    pub b: Vec<f32>,
    h: Vec<f32>,
    z: Vec<f32>,
    row: Vec<f32>,
}

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums vectorise and keep the error of a 256-term sum small.
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    acc.iter().sum::<f32>() + tail
}
