//! The two layers a transformer adds to dense ones: layer normalisation and multi-head
//! scaled dot-product self-attention, each with its backward pass, on flat row-major `f32`
//! buffers.
//!
//! Attention here is the core alone, `softmax(Q Kᵀ / √d_h) V` per head over one sequence:
//! the projections into `Q | K | V` and out of the heads are [`crate::Dense`] layers of the
//! caller's, so every product still runs through [`gemm()`] and a model is free to put its
//! norms and residuals where it wants (pre- or post-norm).
//!
//! ```
//! use mpg_nn::layers::attention::{attention_forward, layer_norm_forward};
//! // A sequence of 3 steps of width 4, 2 heads; Q = K = V = x.
//! let x: Vec<f32> = (0..12).map(|i| (i as f32 * 0.7).sin()).collect();
//! let qkv: Vec<f32> = x.chunks(4).flat_map(|r| r.iter().chain(r).chain(r).copied()).collect();
//! let (mut probs, mut out) = (Vec::new(), Vec::new());
//! attention_forward(&qkv, 3, 4, 2, &mut probs, &mut out)?;
//! assert_eq!(out.len(), 12);
//! // Each head's attention rows are distributions.
//! for row in probs.chunks(3) {
//!     assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
//! }
//! let (mut y, mut stats) = (Vec::new(), Vec::new());
//! layer_norm_forward(&x, 3, 4, &[1.0; 4], &[0.0; 4], &mut y, &mut stats)?;
//! assert!(y[..4].iter().sum::<f32>().abs() < 1e-5);
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

use crate::error::{NnError, Result};
use crate::kernels::gemm;

/// The variance floor of [`layer_norm_forward`] (PyTorch's default).
pub const LN_EPS: f32 = 1e-5;

fn check(what: &str, len: usize, want: usize) -> Result<()> {
    if len < want {
        return Err(NnError::Shape(format!(
            "{what} holds {len} values, {want} needed"
        )));
    }
    Ok(())
}

/// Layer normalisation of `n` rows of width `d`: `y = (x − mean) / √(var + ε) · gamma + beta`
/// per row. `stats` keeps each row's mean and inverse deviation for the backward.
pub fn layer_norm_forward(
    x: &[f32],
    n: usize,
    d: usize,
    gamma: &[f32],
    beta: &[f32],
    y: &mut Vec<f32>,
    stats: &mut Vec<f32>,
) -> Result<()> {
    check("layer norm input", x.len(), n * d)?;
    if gamma.len() != d || beta.len() != d || d == 0 {
        return Err(NnError::Shape(format!(
            "layer norm of width {d} with gamma/beta of {}/{}",
            gamma.len(),
            beta.len()
        )));
    }
    y.clear();
    stats.clear();
    for row in x[..n * d].chunks_exact(d) {
        let mean = row.iter().sum::<f32>() / d as f32;
        let var = row.iter().map(|&v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let rstd = 1.0 / (var + LN_EPS).sqrt();
        y.extend(
            row.iter()
                .zip(gamma.iter().zip(beta))
                .map(|(&v, (&g, &b))| (v - mean) * rstd * g + b),
        );
        stats.extend([mean, rstd]);
    }
    Ok(())
}

/// The backward of [`layer_norm_forward`]: `dx` (overwritten) from `dy`, and the
/// parameters' gradients added into `d_gamma` / `d_beta`.
#[allow(clippy::too_many_arguments)]
pub fn layer_norm_backward(
    x: &[f32],
    n: usize,
    d: usize,
    gamma: &[f32],
    stats: &[f32],
    dy: &[f32],
    dx: &mut Vec<f32>,
    d_gamma: &mut [f32],
    d_beta: &mut [f32],
) -> Result<()> {
    check("layer norm input", x.len(), n * d)?;
    check("layer norm gradient", dy.len(), n * d)?;
    check("layer norm stats", stats.len(), 2 * n)?;
    if gamma.len() != d || d_gamma.len() != d || d_beta.len() != d {
        return Err(NnError::Shape(format!(
            "layer norm backward of width {d} with gamma/d_gamma/d_beta of {}/{}/{}",
            gamma.len(),
            d_gamma.len(),
            d_beta.len()
        )));
    }
    dx.clear();
    let mut g = vec![0.0f32; d];
    for (r, (row, dyr)) in x
        .chunks_exact(d)
        .zip(dy.chunks_exact(d))
        .take(n)
        .enumerate()
    {
        let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
        let (mut m1, mut m2) = (0.0f32, 0.0f32);
        for j in 0..d {
            let xh = (row[j] - mean) * rstd;
            d_gamma[j] += dyr[j] * xh;
            d_beta[j] += dyr[j];
            g[j] = dyr[j] * gamma[j];
            m1 += g[j];
            m2 += g[j] * xh;
        }
        let (m1, m2) = (m1 / d as f32, m2 / d as f32);
        dx.extend((0..d).map(|j| rstd * (g[j] - m1 - (row[j] - mean) * rstd * m2)));
    }
    Ok(())
}

fn check_heads(qkv: usize, t: usize, d: usize, heads: usize) -> Result<usize> {
    if t == 0 || heads == 0 || d == 0 || !d.is_multiple_of(heads) {
        return Err(NnError::Shape(format!(
            "attention over {t} steps of width {d} in {heads} heads: the width must be a \
             positive multiple of the heads"
        )));
    }
    check("attention Q|K|V", qkv, 3 * t * d)?;
    Ok(d / heads)
}

/// Multi-head self-attention over one sequence of `t` steps. `qkv` is `t × 3d`, each row
/// `q | k | v` with head `h` in columns `h·d_h .. (h+1)·d_h` of each part (`d_h = d / heads`).
/// Writes `out` (`t × d`, the heads side by side) and keeps the attention weights in
/// `probs` (`heads × t × t`, row `i` of head `h` the distribution step `i` attends with).
pub fn attention_forward(
    qkv: &[f32],
    t: usize,
    d: usize,
    heads: usize,
    probs: &mut Vec<f32>,
    out: &mut Vec<f32>,
) -> Result<()> {
    let dh = check_heads(qkv.len(), t, d, heads)?;
    let scale = 1.0 / (dh as f32).sqrt();
    probs.clear();
    probs.resize(heads * t * t, 0.0);
    out.clear();
    out.resize(t * d, 0.0);
    for h in 0..heads {
        let p = &mut probs[h * t * t..(h + 1) * t * t];
        let (q, k, v) = (&qkv[h * dh..], &qkv[d + h * dh..], &qkv[2 * d + h * dh..]);
        // scores (t × t) = Q_h · K_hᵀ
        gemm(t, dh, t, q, (3 * d, 1), k, (1, 3 * d), 0.0, p, t);
        for row in p.chunks_exact_mut(t) {
            softmax_scaled(row, scale);
        }
        // out_h (t × d_h, row stride d) = P · V_h
        gemm(
            t,
            t,
            dh,
            p,
            (t, 1),
            v,
            (3 * d, 1),
            0.0,
            &mut out[h * dh..],
            d,
        );
    }
    Ok(())
}

/// `row ← softmax(scale · row)`, shifted by the maximum so that no term overflows.
fn softmax_scaled(row: &mut [f32], scale: f32) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for v in row.iter_mut() {
        *v = ((*v - max) * scale).exp();
        sum += *v;
    }
    row.iter_mut().for_each(|v| *v /= sum);
}

/// The backward of [`attention_forward`]: `d_qkv` (`t × 3d`, overwritten) from `d_out`
/// (`t × d`), with the `probs` the forward kept. `scratch` is reused between calls.
#[allow(clippy::too_many_arguments)]
pub fn attention_backward(
    qkv: &[f32],
    t: usize,
    d: usize,
    heads: usize,
    probs: &[f32],
    d_out: &[f32],
    d_qkv: &mut Vec<f32>,
    scratch: &mut Vec<f32>,
) -> Result<()> {
    let dh = check_heads(qkv.len(), t, d, heads)?;
    check("attention weights", probs.len(), heads * t * t)?;
    check("attention output gradient", d_out.len(), t * d)?;
    let scale = 1.0 / (dh as f32).sqrt();
    d_qkv.clear();
    d_qkv.resize(t * 3 * d, 0.0);
    scratch.clear();
    scratch.resize(t * t, 0.0);
    for h in 0..heads {
        let p = &probs[h * t * t..(h + 1) * t * t];
        let (q, k, v) = (&qkv[h * dh..], &qkv[d + h * dh..], &qkv[2 * d + h * dh..]);
        let dout = &d_out[h * dh..];
        // dV_h = Pᵀ · dO_h
        gemm(
            t,
            t,
            dh,
            p,
            (1, t),
            dout,
            (d, 1),
            0.0,
            &mut d_qkv[2 * d + h * dh..],
            3 * d,
        );
        // dP = dO_h · V_hᵀ, then through the softmax: dS = scale · P ⊙ (dP − Σ_j dP ⊙ P).
        let ds = &mut scratch[..];
        gemm(t, dh, t, dout, (d, 1), v, (1, 3 * d), 0.0, ds, t);
        for (dr, pr) in ds.chunks_exact_mut(t).zip(p.chunks_exact(t)) {
            let dot: f32 = dr.iter().zip(pr).map(|(a, b)| a * b).sum();
            dr.iter_mut()
                .zip(pr)
                .for_each(|(g, &pv)| *g = scale * pv * (*g - dot));
        }
        // dQ_h = dS · K_h, dK_h = dSᵀ · Q_h
        gemm(
            t,
            t,
            dh,
            ds,
            (t, 1),
            k,
            (3 * d, 1),
            0.0,
            &mut d_qkv[h * dh..],
            3 * d,
        );
        gemm(
            t,
            t,
            dh,
            ds,
            (1, t),
            q,
            (3 * d, 1),
            0.0,
            &mut d_qkv[d + h * dh..],
            3 * d,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random vector in [-1, 1].
    fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
            })
            .collect()
    }

    fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
    }

    /// The directional derivative of `f` along `dir` at `x` by central differences.
    fn numeric(f: &dyn Fn(&[f32]) -> f64, x: &[f32], dir: &[f32], eps: f32) -> f64 {
        let at = |s: f32| -> Vec<f32> { x.iter().zip(dir).map(|(&v, &u)| v + s * u).collect() };
        (f(&at(eps)) - f(&at(-eps))) / (2.0 * eps as f64)
    }

    fn close(analytic: f64, numeric: f64) {
        let tol = 2e-3 * analytic.abs().max(numeric.abs()).max(1.0);
        assert!(
            (analytic - numeric).abs() < tol,
            "analytic {analytic} vs numeric {numeric}"
        );
    }

    #[test]
    fn layer_norm_normalises_and_its_gradients_match_finite_differences() {
        let (n, d) = (5, 8);
        let x: Vec<f32> = noise(n * d, 1).iter().map(|v| 3.0 * v + 0.5).collect();
        let gamma: Vec<f32> = noise(d, 2).iter().map(|v| 1.0 + 0.5 * v).collect();
        let beta = noise(d, 3);
        let r = noise(n * d, 4);
        let (mut y, mut st) = (Vec::new(), Vec::new());
        layer_norm_forward(&x, n, d, &[1.0; 8], &[0.0; 8], &mut y, &mut st).unwrap();
        for row in y.chunks(d) {
            let m = row.iter().sum::<f32>() / d as f32;
            let v = row.iter().map(|v| (v - m) * (v - m)).sum::<f32>() / d as f32;
            assert!(m.abs() < 1e-5 && (v - 1.0).abs() < 1e-3, "{m} {v}");
        }
        // loss = Σ r ⊙ LN(x; gamma, beta)
        let loss = |x: &[f32], g: &[f32], b: &[f32]| {
            let (mut y, mut st) = (Vec::new(), Vec::new());
            layer_norm_forward(x, n, d, g, b, &mut y, &mut st).unwrap();
            dot(&y, &r)
        };
        layer_norm_forward(&x, n, d, &gamma, &beta, &mut y, &mut st).unwrap();
        let (mut dx, mut dg, mut db) = (Vec::new(), vec![0.0; d], vec![0.0; d]);
        layer_norm_backward(&x, n, d, &gamma, &st, &r, &mut dx, &mut dg, &mut db).unwrap();
        for seed in 10..13 {
            let ux = noise(n * d, seed);
            let ug = noise(d, seed + 100);
            let ub = noise(d, seed + 200);
            close(
                dot(&dx, &ux),
                numeric(&|v| loss(v, &gamma, &beta), &x, &ux, 1e-2),
            );
            close(
                dot(&dg, &ug),
                numeric(&|v| loss(&x, v, &beta), &gamma, &ug, 1e-2),
            );
            close(
                dot(&db, &ub),
                numeric(&|v| loss(&x, &gamma, v), &beta, &ub, 1e-2),
            );
        }
    }

    #[test]
    fn attention_gradients_match_finite_differences() {
        for (t, d, heads) in [(6, 8, 2), (1, 4, 1), (9, 12, 3)] {
            let qkv = noise(t * 3 * d, t as u64);
            let r = noise(t * d, 7);
            let loss = |qkv: &[f32]| {
                let (mut p, mut o) = (Vec::new(), Vec::new());
                attention_forward(qkv, t, d, heads, &mut p, &mut o).unwrap();
                dot(&o, &r)
            };
            let (mut p, mut o) = (Vec::new(), Vec::new());
            attention_forward(&qkv, t, d, heads, &mut p, &mut o).unwrap();
            let (mut g, mut scratch) = (Vec::new(), Vec::new());
            attention_backward(&qkv, t, d, heads, &p, &r, &mut g, &mut scratch).unwrap();
            // Along random directions, and along each of Q, K and V alone.
            for (seed, part) in [(20, None), (21, Some(0)), (22, Some(1)), (23, Some(2))] {
                let mut u = noise(qkv.len(), seed);
                if let Some(part) = part {
                    for (c, v) in u.iter_mut().enumerate() {
                        if (c % (3 * d)) / d != part {
                            *v = 0.0;
                        }
                    }
                }
                close(dot(&g, &u), numeric(&loss, &qkv, &u, 1e-2));
            }
        }
    }

    /// Against a direct per-element evaluation of the definition.
    #[test]
    fn attention_is_softmax_of_scaled_dot_products() {
        let (t, d, heads) = (4, 6, 2);
        let dh = d / heads;
        let qkv = noise(t * 3 * d, 5);
        let (mut p, mut o) = (Vec::new(), Vec::new());
        attention_forward(&qkv, t, d, heads, &mut p, &mut o).unwrap();
        let at = |i: usize, part: usize, h: usize, c: usize| qkv[i * 3 * d + part * d + h * dh + c];
        for h in 0..heads {
            for i in 0..t {
                let s: Vec<f64> = (0..t)
                    .map(|j| {
                        (0..dh)
                            .map(|c| at(i, 0, h, c) as f64 * at(j, 1, h, c) as f64)
                            .sum::<f64>()
                            / (dh as f64).sqrt()
                    })
                    .collect();
                let z: f64 = s.iter().map(|v| v.exp()).sum();
                for c in 0..dh {
                    let want: f64 = (0..t).map(|j| s[j].exp() / z * at(j, 2, h, c) as f64).sum();
                    let got = o[i * d + h * dh + c] as f64;
                    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let (mut p, mut o) = (Vec::new(), Vec::new());
        assert!(attention_forward(&[0.0; 36], 2, 6, 4, &mut p, &mut o).is_err());
        assert!(attention_forward(&[0.0; 10], 2, 6, 2, &mut p, &mut o).is_err());
        let (mut y, mut st) = (Vec::new(), Vec::new());
        assert!(layer_norm_forward(&[0.0; 4], 2, 2, &[1.0], &[0.0; 2], &mut y, &mut st).is_err());
    }
}
