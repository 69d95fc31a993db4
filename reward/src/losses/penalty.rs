//! The gradient penalty of the discriminator, `coef · mean (‖∇ₓ f(x̂)‖ − 1)²`, and its
//! second-order gradient.

use mpg_nn::{gemm, tanh_inplace};

use super::disc::DiscShape;
use crate::error::{Result, RewardError};

/// Buffers of [`disc_grad_penalty`], reusable across steps.
#[derive(Debug, Default)]
pub struct PenaltyWorkspace {
    a: [Vec<f32>; 3],
    g: [Vec<f32>; 4],
    u: [Vec<f32>; 3],
    r: Vec<f32>,
    ru: Vec<f32>,
    q: [Vec<f32>; 3],
    dz: Vec<f32>,
    delta: Vec<f32>,
    in3: Vec<f32>,
}

/// The gradient penalty of the robot-learning GAIL the paper builds on, `coef · mean_i
/// (‖∇ₓ f(x̂ᵢ)‖ − 1)²` with `f` the discriminator's logit and `x̂` rows of (s, a) input
/// (interpolates of expert and negative rows), and its gradient — a second-order one,
/// through the input gradient's own backward pass — added into the (s, a) MLP's and the
/// head's buffers of `grads`. Each row is conditioned on its embedding in `emb (n, H)`,
/// held constant: the penalty smooths the discriminator in (s, a), not the demo encoder.
#[allow(clippy::too_many_arguments)]
pub fn disc_grad_penalty(
    shape: &DiscShape,
    params: &[Vec<f32>],
    x: &[f32],
    emb: &[f32],
    coef: f32,
    ws: &mut PenaltyWorkspace,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let (w, hd) = (shape.sa_in, shape.hidden);
    let e_w = shape.lstm.map_or(0, |l| l.hidden);
    let nl = shape.lstm.map_or(0, |l| l.num_buffers());
    let n = x.len() / w.max(1);
    if params.len() != shape.num_buffers()
        || grads.len() != params.len()
        || n == 0
        || x.len() != n * w
        || emb.len() != n * e_w
    {
        return Err(RewardError::InvalidConfig(
            "gradient-penalty inputs do not fit the discriminator".into(),
        ));
    }
    let p = &params[nl..];
    let (w1, b1, w2, b2, w3, b3, w4) = (&p[0], &p[1], &p[2], &p[3], &p[4], &p[5], &p[6]);
    let i3 = e_w + hd;
    let PenaltyWorkspace {
        a,
        g,
        u,
        r,
        ru,
        q,
        dz,
        delta,
        in3,
    } = ws;
    let sq = |v: &[f32], out: &mut Vec<f32>| {
        out.clear();
        out.extend(v.iter().map(|&t| 1.0 - t * t));
    };
    // Forward: a1, a2 (the (s, a) MLP), a3 (the head's hidden layer on [e, a2]).
    let layer = |inp: &[f32], k: usize, wt: &[f32], b: &[f32], out: &mut Vec<f32>| {
        out.clear();
        for _ in 0..n {
            out.extend_from_slice(b);
        }
        gemm(n, k, hd, inp, (k, 1), wt, (hd, 1), 1.0, out, hd);
        tanh_inplace(out);
    };
    let [a1, a2, a3] = a;
    layer(x, w, w1, b1, a1);
    layer(a1, hd, w2, b2, a2);
    in3.clear();
    for i in 0..n {
        in3.extend_from_slice(&emb[i * e_w..(i + 1) * e_w]);
        in3.extend_from_slice(&a2[i * hd..(i + 1) * hd]);
    }
    layer(in3, i3, w3, b3, a3);
    // The input gradient: g3 = w4 on every row, u = g ⊙ (1 − a²), back through W3's (s, a)
    // rows, W2, W1.
    let [g0, g1, g2, g3] = g;
    g3.clear();
    for _ in 0..n {
        g3.extend_from_slice(&w4[..hd]);
    }
    let w3g = &w3[e_w * hd..];
    let [u1, u2, u3] = u;
    // One layer of the input gradient: s = 1 − a², u = g ⊙ s, then g_prev = u·Wᵀ for a
    // row-major W of `k × hd` (its transpose has strides (1, hd)).
    let step = |g: &[f32],
                a_l: &[f32],
                wt: &[f32],
                k: usize,
                s: &mut Vec<f32>,
                u: &mut Vec<f32>,
                prev: &mut Vec<f32>| {
        sq(a_l, s);
        u.clear();
        u.extend(g.iter().zip(s.iter()).map(|(&gv, &sv)| gv * sv));
        prev.resize(n * k, 0.0);
        gemm(n, hd, k, u, (hd, 1), wt, (1, hd), 0.0, prev, k);
    };
    let (mut s1, mut s2, mut s3) = (Vec::new(), Vec::new(), Vec::new());
    step(g3, a3, w3g, hd, &mut s3, u3, g2);
    step(g2, a2, w2, hd, &mut s2, u2, g1);
    step(g1, a1, w1, w, &mut s1, u1, g0);
    // The penalty and its gradient with respect to g0.
    let mut loss = 0.0f64;
    r.clear();
    r.resize(n * w, 0.0);
    for i in 0..n {
        let row = &g0[i * w..(i + 1) * w];
        let norm = row
            .iter()
            .map(|&v| (v as f64) * (v as f64))
            .sum::<f64>()
            .sqrt();
        loss += (norm - 1.0).powi(2);
        let k = (coef as f64 * 2.0 * (norm - 1.0) / norm.max(1e-12) / n as f64) as f32;
        for (o, &v) in r[i * w..(i + 1) * w].iter_mut().zip(row) {
            *o = k * v;
        }
    }
    loss *= coef as f64 / n as f64;
    second_order(
        (n, w, hd, e_w),
        (w1, w2, w3g),
        [x, a1, a2, a3, in3],
        ([u1, u2, u3], [g1, g2, g3], [&s1, &s2, &s3]),
        r,
        (ru, q, dz, delta),
        &mut grads[nl..],
    );
    Ok(loss)
}

/// The penalty's gradient (`r`, its gradient wrt the input gradient of every row) back
/// through the input-gradient pass and then the forward pass, into the (s, a) MLP's and
/// the head's buffers `grads` (from the discriminator's first (s, a) buffer on).
#[allow(clippy::type_complexity)]
fn second_order(
    (n, w, hd, e_w): (usize, usize, usize, usize),
    (w1, w2, w3g): (&[f32], &[f32], &[f32]),
    [x, a1, a2, a3, in3]: [&[f32]; 5],
    ([u1, u2, u3], [g1, g2, g3], [s1, s2, s3]): ([&[f32]; 3], [&[f32]; 3], [&[f32]; 3]),
    r: &[f32],
    (ru, q, dz, delta): (
        &mut Vec<f32>,
        &mut [Vec<f32>; 3],
        &mut Vec<f32>,
        &mut Vec<f32>,
    ),
    grads: &mut [Vec<f32>],
) {
    let i3 = e_w + hd;
    let (g_sa, g_head) = grads.split_at_mut(4);
    // Back through the input-gradient pass, first layer first. At each layer: the weight's
    // share from g_{l−1} = u_l·W_lᵀ, the adjoint of u_l, then of g_l (through 1 − a²) and
    // of a_l (q_l, for the forward pass below).
    let mut back = |r_in: &[f32],
                    k: usize,
                    wt: &[f32],
                    rs: (usize, usize),
                    u_l: &[f32],
                    g_l: &[f32],
                    a_l: &[f32],
                    s_l: &[f32],
                    dw: &mut [f32],
                    q_l: &mut Vec<f32>,
                    r_out: &mut Vec<f32>| {
        // dW (k × hd, or its transpose view for W3g) += r_inᵀ · u_l.
        gemm(k, n, hd, r_in, (1, k), u_l, (hd, 1), 1.0, dw, rs.0);
        // ru = r_in · W (n × hd).
        ru.resize(n * hd, 0.0);
        gemm(n, k, hd, r_in, (k, 1), wt, rs, 0.0, ru, hd);
        r_out.clear();
        q_l.clear();
        for j in 0..n * hd {
            r_out.push(ru[j] * s_l[j]);
            q_l.push(-2.0 * a_l[j] * ru[j] * g_l[j]);
        }
    };
    let [q1, q2, q3] = q;
    let mut r1 = Vec::new();
    back(r, w, w1, (hd, 1), u1, g1, a1, s1, &mut g_sa[0], q1, &mut r1);
    let mut r2 = Vec::new();
    back(
        &r1,
        hd,
        w2,
        (hd, 1),
        u2,
        g2,
        a2,
        s2,
        &mut g_sa[2],
        q2,
        &mut r2,
    );
    let mut r3 = Vec::new();
    back(
        &r2,
        hd,
        w3g,
        (hd, 1),
        u3,
        g3,
        a3,
        s3,
        &mut g_head[0][e_w * hd..],
        q3,
        &mut r3,
    );
    // g3 is w4 broadcast: its adjoint sums into w4.
    for i in 0..n {
        for (gw, &v) in g_head[2][..hd].iter_mut().zip(&r3[i * hd..(i + 1) * hd]) {
            *gw += v;
        }
    }
    // The forward pass backward, with the q's injected at every hidden layer.
    let mut fwd_back = |d_a: &[f32],
                        s_l: &[f32],
                        inp: &[f32],
                        k: usize,
                        dw: &mut [f32],
                        db: &mut [f32]|
     -> Vec<f32> {
        dz.clear();
        dz.extend(d_a.iter().zip(s_l).map(|(&d, &sv)| d * sv));
        gemm(k, n, hd, inp, (1, k), dz, (hd, 1), 1.0, dw, hd);
        for row in dz.chunks_exact(hd) {
            db.iter_mut().zip(row).for_each(|(b, &v)| *b += v);
        }
        dz.clone()
    };
    let (gw3, rest) = g_head.split_at_mut(1);
    let dz3 = fwd_back(q3, s3, in3, i3, &mut gw3[0], &mut rest[0]);
    // δ2 = dz3 · W3gᵀ + q2 (the embedding's share is dropped: it is held constant).
    delta.resize(n * hd, 0.0);
    gemm(n, hd, hd, &dz3, (hd, 1), w3g, (1, hd), 0.0, delta, hd);
    delta.iter_mut().zip(q2.iter()).for_each(|(d, &v)| *d += v);
    let d2 = delta.clone();
    let (gw1, rest) = g_sa.split_at_mut(2);
    let (gw2, gb2) = rest.split_at_mut(1);
    let dz2 = fwd_back(&d2, s2, a1, hd, &mut gw2[0], &mut gb2[0]);
    gemm(n, hd, hd, &dz2, (hd, 1), w2, (1, hd), 0.0, delta, hd);
    delta.iter_mut().zip(q1.iter()).for_each(|(d, &v)| *d += v);
    let d1 = delta.clone();
    let (gw1a, gb1) = gw1.split_at_mut(1);
    fwd_back(&d1, s1, x, w, &mut gw1a[0], &mut gb1[0]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpg_nn::LstmShape;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The second-order gradient of [`disc_grad_penalty`] against central differences of
    /// its loss, with and without a demo embedding.
    #[test]
    fn gradient_penalty_gradients_match_finite_differences() {
        for e_w in [0usize, 2] {
            let mut rng = ChaCha8Rng::seed_from_u64(21 + e_w as u64);
            let (w, hd, n) = (3usize, 5usize, 4usize);
            let shape = DiscShape {
                sa_in: w,
                hidden: hd,
                lstm: (e_w > 0).then_some(LstmShape {
                    input: w,
                    hidden: e_w,
                    layers: 1,
                }),
            };
            let nl = shape.lstm.map_or(0, |l| l.num_buffers());
            let mut sizes = vec![1; nl];
            sizes.extend([w * hd, hd, hd * hd, hd, (e_w + hd) * hd, hd, hd, 1]);
            let mut params: Vec<Vec<f32>> = sizes
                .iter()
                .map(|&k| (0..k).map(|_| rng.random_range(-0.8f32..0.8)).collect())
                .collect();
            let x: Vec<f32> = (0..n * w).map(|_| rng.random_range(-1.5f32..1.5)).collect();
            let emb: Vec<f32> = (0..n * e_w)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let mut ws = PenaltyWorkspace::default();
            let zeros = |p: &[Vec<f32>]| -> Vec<Vec<f32>> {
                p.iter().map(|v| vec![0.0; v.len()]).collect()
            };
            let mut grads = zeros(&params);
            let coef = 3.0;
            disc_grad_penalty(&shape, &params, &x, &emb, coef, &mut ws, &mut grads).unwrap();
            let mut worst = 0.0f64;
            for b in nl..params.len() {
                for k in 0..params[b].len() {
                    let h = 1e-3f32;
                    let mut f = |v: f32, params: &mut Vec<Vec<f32>>| {
                        params[b][k] = v;
                        let mut g = zeros(params);
                        disc_grad_penalty(&shape, params, &x, &emb, coef, &mut ws, &mut g).unwrap()
                    };
                    let v0 = params[b][k];
                    let num = (f(v0 + h, &mut params) - f(v0 - h, &mut params)) / (2.0 * h as f64);
                    params[b][k] = v0;
                    let got = grads[b][k] as f64;
                    let err = (got - num).abs() / (1e-2 + num.abs());
                    worst = worst.max(err);
                    assert!(err < 3e-2, "e_w {e_w} buffer {b}[{k}]: {got} vs {num}");
                }
            }
            // The penalised quantity is the logit's input gradient: the loss against central
            // differences of a plain forward in x.
            let logit = |xr: &[f32], er: &[f32]| -> f64 {
                let p = &params[nl..];
                let dense = |inp: &[f32], wt: &[f32], b: &[f32]| -> Vec<f32> {
                    (0..hd)
                        .map(|j| {
                            let z: f32 = b[j]
                                + inp
                                    .iter()
                                    .enumerate()
                                    .map(|(i, &v)| v * wt[i * hd + j])
                                    .sum::<f32>();
                            z.tanh()
                        })
                        .collect()
                };
                let a1 = dense(xr, &p[0], &p[1]);
                let a2 = dense(&a1, &p[2], &p[3]);
                let in3: Vec<f32> = er.iter().chain(&a2).copied().collect();
                let a3 = dense(&in3, &p[4], &p[5]);
                (p[7][0] + a3.iter().zip(&p[6]).map(|(a, b)| a * b).sum::<f32>()) as f64
            };
            let mut want = 0.0f64;
            for i in 0..n {
                let (xr, er) = (&x[i * w..(i + 1) * w], &emb[i * e_w..(i + 1) * e_w]);
                let mut sq = 0.0;
                for k in 0..w {
                    let (mut hi, mut lo) = (xr.to_vec(), xr.to_vec());
                    hi[k] += 1e-3;
                    lo[k] -= 1e-3;
                    let d = (logit(&hi, er) - logit(&lo, er)) / 2e-3;
                    sq += d * d;
                }
                want += (sq.sqrt() - 1.0).powi(2);
            }
            want *= coef as f64 / n as f64;
            let mut g = zeros(&params);
            let got = disc_grad_penalty(&shape, &params, &x, &emb, coef, &mut ws, &mut g).unwrap();
            assert!(
                (got - want).abs() < 1e-2 * want.max(1e-2),
                "penalty {got} vs {want}"
            );
            // The LSTM's buffers get nothing: the embedding is held constant.
            assert!(grads[..nl].iter().flatten().all(|&g| g == 0.0));
            eprintln!("gradient penalty, embedding width {e_w}: worst relative error {worst:.2e}");
        }
    }
}
