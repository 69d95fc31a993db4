//! The discriminator's scoring form on plain `f32` buffers; the proximity nets score
//! through [`mpg_nn::FastMlp`].
//!
//! Tests hold every output equal to the candle forward within 1e-5. Weights are copied out
//! of the candle parameters after every training step that changes them
//! ([`fast_mlp`]); buffers live in a caller-owned [`Scratch`] so that a call allocates
//! nothing once the buffers have grown to the batch size.

use mpg_nn::{Act, FastMlp, gemm, grow, tanh_inplace};

/// The logistic function, as candle computes it (the proximity head applies it).
pub use mpg_nn::sigmoid;

use crate::error::Result;
use crate::nn::{Mlp, to_vec};

/// A scoring copy of a candle [`Mlp`]: tanh after every layer but a linear output.
pub fn fast_mlp(m: &Mlp) -> Result<FastMlp> {
    let mut sizes = Vec::with_capacity(m.layers.len() + 1);
    let mut params = Vec::with_capacity(2 * m.layers.len());
    for l in &m.layers {
        let (input, output) = l.w.dims2()?;
        if sizes.is_empty() {
            sizes.push(input);
        }
        sizes.push(output);
        params.push(to_vec(&l.w)?);
        params.push(to_vec(&l.b)?);
    }
    let mut acts = vec![Act::Tanh; m.layers.len()];
    if m.linear_out
        && let Some(a) = acts.last_mut()
    {
        *a = Act::Identity;
    }
    Ok(FastMlp::new(sizes, acts, params)?)
}

/// The discriminator's scoring form. The head's first layer splits into a demo part, folded
/// with the bias into one constant row per cached target demo (`c_k = e_k W_demo + b`), and an
/// (s, a) part computed once per row: `d = mean_k σ(w₂ · tanh(h W_sa + c_k) + b₂)`.
#[derive(Debug, Clone, Default)]
pub struct FastDisc {
    /// (s, a) encoder.
    pub sa: FastMlp,
    w_sa: Vec<f32>,
    consts: Vec<f32>,
    w2: Vec<f32>,
    b2: f32,
    hidden: usize,
    k: usize,
}

impl FastDisc {
    /// Build from the candle discriminator and the demo embeddings `emb` (`k × emb_dim`,
    /// empty for a plain discriminator).
    pub fn new(d: &crate::nets::Discriminator, emb: &[f32], k: usize) -> Result<Self> {
        let sa = fast_mlp(&d.sa)?;
        let (rows, hidden) = d.head1.w.dims2()?;
        let w1 = to_vec(&d.head1.w)?;
        let b1 = to_vec(&d.head1.b)?;
        let e = d.emb;
        let w_demo = &w1[..e * hidden];
        let w_sa = w1[e * hidden..rows * hidden].to_vec();
        let k = if e == 0 { 1 } else { k };
        let mut consts = vec![0.0; k * hidden];
        for (j, c) in consts.chunks_exact_mut(hidden).enumerate() {
            c.copy_from_slice(&b1);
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
            sa,
            w_sa,
            consts,
            w2: to_vec(&d.head2.w)?,
            b2: to_vec(&d.head2.b)?.first().copied().unwrap_or(0.0),
            hidden,
            k,
        })
    }

    /// Floating-point operations of one row: the (s, a) MLP, its share of the first head
    /// layer, and per demo the add, the second head layer's dot product (tanh not counted).
    pub fn flops(&self) -> u64 {
        let h = self.hidden as u64;
        self.sa.flops() + 2 * h * h + self.k as u64 * 3 * h
    }

    /// Demo embeddings each row's `d` is averaged over (1 for a plain discriminator).
    pub fn demos(&self) -> usize {
        self.k
    }

    /// `d` for `n` encoded rows `sa (n × sa_in)` into `out (n)`.
    pub fn forward(&self, sa: &[f32], n: usize, s: &mut Scratch, out: &mut [f32]) {
        let h = self.hidden;
        grow(&mut s.h, n * h);
        grow(&mut s.z, n * h);
        grow(&mut s.row, h);
        self.sa
            .forward(sa, n, &mut s.a, &mut s.b, &mut s.h[..n * h]);
        gemm(n, h, h, &s.h, (h, 1), &self.w_sa, (h, 1), 0.0, &mut s.z, h);
        let inv_k = 1.0 / self.k as f32;
        for (i, o) in out[..n].iter_mut().enumerate() {
            let z = &s.z[i * h..(i + 1) * h];
            let mut acc = 0.0f32;
            for c in self.consts.chunks_exact(h) {
                for ((r, &zv), &cv) in s.row.iter_mut().zip(z).zip(c) {
                    *r = zv + cv;
                }
                tanh_inplace(&mut s.row[..h]);
                let logit = dot(&s.row[..h], &self.w2) + self.b2;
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
    /// Hidden-layer buffers of [`FastMlp::forward`].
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
