//! The scoring hot path: the reward networks' forward passes on plain `f32` buffers, with
//! [`crate::grad::gemm()`] (the `gemm` crate, or a register-tiled kernel for a few rows) and a
//! vectorised `tanh`.
//!
//! Tests hold every output equal to the candle forward within 1e-5. Weights are copied out
//! of the candle parameters after every training step that changes them
//! ([`FastMlp::from_mlp`]); buffers live in a caller-owned [`Scratch`] so that a call
//! allocates nothing once the buffers have grown to the batch size.

use crate::error::Result;
use crate::nn::{Linear, Mlp, to_vec};

/// A linear layer `y = x W + b`, `W` row-major `(input, output)`.
#[derive(Debug, Clone, Default)]
pub struct FastLinear {
    w: Vec<f32>,
    b: Vec<f32>,
    input: usize,
    output: usize,
}

impl FastLinear {
    /// Copy a candle layer.
    pub fn from_linear(l: &Linear) -> Result<Self> {
        let (input, output) = l.w.dims2()?;
        Ok(FastLinear {
            w: to_vec(&l.w)?,
            b: to_vec(&l.b)?,
            input,
            output,
        })
    }

    /// Floating-point operations of one row (a multiply-add counts 2).
    pub fn flops(&self) -> u64 {
        2 * (self.input * self.output) as u64
    }

    /// `y (n × output) = x (n × input) · W + b`.
    pub fn forward(&self, x: &[f32], n: usize, y: &mut [f32]) {
        let (k, m) = (self.input, self.output);
        debug_assert!(x.len() >= n * k && y.len() >= n * m);
        for row in y[..n * m].chunks_exact_mut(m) {
            row.copy_from_slice(&self.b);
        }
        if n == 0 {
            return;
        }
        crate::grad::gemm(n, k, m, x, (k, 1), &self.w, (m, 1), 1.0, y, m);
    }
}

/// A tanh MLP (see [`crate::nn::Mlp`]).
#[derive(Debug, Clone, Default)]
pub struct FastMlp {
    layers: Vec<FastLinear>,
    linear_out: bool,
}

impl FastMlp {
    /// Copy a candle MLP.
    pub fn from_mlp(m: &Mlp) -> Result<Self> {
        Ok(FastMlp {
            layers: m
                .layers
                .iter()
                .map(FastLinear::from_linear)
                .collect::<Result<_>>()?,
            linear_out: m.linear_out,
        })
    }

    /// Floating-point operations of one row through every layer (tanh not counted).
    pub fn flops(&self) -> u64 {
        self.layers.iter().map(FastLinear::flops).sum()
    }

    /// Output width.
    pub fn output(&self) -> usize {
        self.layers.last().map_or(0, |l| l.output)
    }

    /// Widest hidden layer.
    fn width(&self) -> usize {
        self.layers.iter().map(|l| l.output).max().unwrap_or(0)
    }

    /// `x (n × input) → out (n × output)`, with hidden layers in `a` and `b` (grown as
    /// needed).
    pub fn forward(
        &self,
        x: &[f32],
        n: usize,
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        let w = self.width();
        grow(a, n * w);
        grow(b, n * w);
        let last = self.layers.len().saturating_sub(1);
        for (i, l) in self.layers.iter().enumerate() {
            // Layers alternate between the two buffers: layer i reads what layer i−1 wrote.
            let (src, dst): (&[f32], &mut [f32]) = if i == 0 {
                (x, if i == last { &mut out[..] } else { &mut a[..] })
            } else if i % 2 == 1 {
                (&a[..], if i == last { &mut out[..] } else { &mut b[..] })
            } else {
                (&b[..], if i == last { &mut out[..] } else { &mut a[..] })
            };
            l.forward(src, n, dst);
            if !(self.linear_out && i == last) {
                tanh_inplace(&mut dst[..n * l.output]);
            }
        }
    }
}

/// Grow `v` to at least `len` values; never shrinks, so steady-state calls do not allocate.
#[inline]
pub fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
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
        let sa = FastMlp::from_mlp(&d.sa)?;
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
        crate::grad::gemm(n, h, h, &s.h, (h, 1), &self.w_sa, (h, 1), 0.0, &mut s.z, h);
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

/// The logistic function, as candle computes it.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `e^y` for `y ≤ 0` (Cephes' `expf` polynomial, relative error ≈ 1e-7), branch-free so that
/// it vectorises.
#[inline(always)]
fn exp_neg(y: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23: adding it rounds to an integer.
    let y = y.max(-87.0);
    let m = y * LOG2E + MAGIC;
    let n = m - MAGIC;
    let r = (y - n * 0.693_359_4) - n * (-2.121_944_4e-4);
    let z = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let e = p * z + r + 1.0;
    let ni = (m.to_bits() as i32).wrapping_sub(0x4B40_0000);
    e * f32::from_bits(((ni + 127) << 23) as u32)
}

#[inline(always)]
fn tanh_one(x: f32) -> f32 {
    let ax = x.abs().min(9.0);
    let t = exp_neg(-2.0 * ax);
    ((1.0 - t) / (1.0 + t)).copysign(x)
}

#[inline(always)]
fn tanh_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = tanh_one(*v);
    }
}

/// `σ(x)` from `e^−|x|`, a select instead of a branch on the sign: no overflow on either
/// side, and the loop vectorises.
#[inline(always)]
fn sigmoid_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        let t = exp_neg(-v.abs());
        let s = 1.0 / (1.0 + t);
        *v = if *v >= 0.0 { s } else { t * s };
    }
}

/// `pub fn $name(x: &mut [f32])`: `$body` over the slice in place, compiled for AVX-512 and
/// for AVX2 + FMA besides the baseline, and run in the widest the CPU has.
macro_rules! simd_inplace {
    ($(#[$doc:meta])* $name:ident = $body:ident) => {
        $(#[$doc])*
        pub fn $name(x: &mut [f32]) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512(x: &mut [f32]) {
                    $body(x)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2(x: &mut [f32]) {
                    $body(x)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the feature the function was compiled for.
                    unsafe { avx512(x) };
                    return;
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    unsafe { avx2(x) };
                    return;
                }
            }
            $body(x)
        }
    };
}

simd_inplace! {
    /// The logistic function over a slice in place; absolute error below 1e-7 everywhere (the
    /// LSTM's gates: libm's scalar `expf` was 1% of a training run).
    sigmoid_inplace = sigmoid_body
}

simd_inplace! {
    /// `tanh` over a slice in place; absolute error below 3e-7 everywhere.
    tanh_inplace = tanh_body
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_accurate() {
        let mut xs: Vec<f32> = (-40_000..=40_000).map(|i| i as f32 * 1e-3).collect();
        xs.extend([
            0.0,
            -0.0,
            1e-8,
            -1e-8,
            88.0,
            -88.0,
            -104.0,
            f32::MAX,
            -f32::MAX,
        ]);
        let mut ys = xs.clone();
        sigmoid_inplace(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let want = 1.0 / (1.0 + (-*x as f64).exp());
            assert!(
                (want - *y as f64).abs() < 1e-7,
                "sigmoid({x}) = {y}, want {want}"
            );
        }
    }

    #[test]
    fn tanh_is_accurate() {
        let mut xs: Vec<f32> = (-20_000..=20_000).map(|i| i as f32 * 1e-3).collect();
        xs.extend([0.0, -0.0, 1e-8, -1e-8, 30.0, -100.0, f32::MAX, -f32::MAX]);
        let mut ys = xs.clone();
        tanh_inplace(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            assert!(
                (x.tanh() - y).abs() < 3e-7,
                "tanh({x}) = {y}, want {}",
                x.tanh()
            );
        }
    }
}
