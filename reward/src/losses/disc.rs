//! The discriminator's loss and its gradient: mean BCE-with-logits over a batch of
//! (demo, (s, a)) rows, through the head, the (s, a) MLP and the LSTM demo encoder.

use mpg_nn::fp::join_flushed;
use mpg_nn::{
    Act, Dense, LstmShape, LstmTape, Tape, gemm, lstm_backward, lstm_forward, sigmoid, tanh_inplace,
};

use crate::error::{Result, RewardError};

/// Shape of a discriminator for [`disc_grads`]: optional LSTM demo encoder, tanh MLP
/// `sa_in → hidden → hidden`, head `[emb, sa] → hidden (tanh) → 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiscShape {
    /// Encoded (s, a) width.
    pub sa_in: usize,
    /// MLP width.
    pub hidden: usize,
    /// The demo encoder, if any.
    pub lstm: Option<LstmShape>,
}

impl DiscShape {
    /// Number of parameter buffers, in [`crate::params::Params::discriminator`]'s order.
    pub fn num_buffers(&self) -> usize {
        self.lstm.map_or(0, |l| l.num_buffers()) + 4 + 4
    }
}

/// One discriminator minibatch for [`disc_grads`].
#[derive(Debug, Clone, Copy)]
pub struct DiscBatch<'a> {
    /// Demo sequences `(K, L, sa_in)`, batch-major; empty without an encoder.
    pub demos: &'a [f32],
    /// `K`.
    pub num_demos: usize,
    /// `L`.
    pub demo_len: usize,
    /// Row `r` is conditioned on demo `demo_idx[r]`.
    pub demo_idx: &'a [u32],
    /// `(n, sa_in)` encoded (s, a) rows.
    pub sa: &'a [f32],
    /// `(n)` labels in {0, 1}.
    pub labels: &'a [f32],
}

/// Buffers of [`disc_grads`], reusable across steps.
#[derive(Debug, Default)]
pub struct DiscWorkspace {
    /// One per thread, each with its share of the demos and of the rows.
    sides: [DiscSide; 2],
    emb: Vec<f32>,
    /// The second thread's gradients, summed into the caller's after: the LSTM's buffers,
    /// the (s, a) MLP's, then the head's weight rows that read the (s, a) features.
    g_side: Vec<Vec<f32>>,
    /// The embeddings through the head's first layer, `(K, hidden)`.
    e: Vec<f32>,
    /// Per-demo sums of the head's pre-activation gradient, `(K, hidden)`.
    s: Vec<f32>,
    d_emb: Vec<f32>,
    /// The logits of the last step, `(n)`.
    pub logits: Vec<f32>,
}

/// One thread's share of a [`disc_grads`] step.
#[derive(Debug, Default)]
struct DiscSide {
    lstm: LstmTape,
    sa: Tape,
    /// The head's hidden layer on this side's rows: the (s, a) part of the pre-activation,
    /// then (with the demo part added) its tanh.
    z: Vec<f32>,
    /// Gradient wrt the head's pre-activation.
    dpre: Vec<f32>,
    /// Gradient wrt the (s, a) features.
    d_h: Vec<f32>,
}

/// The discriminator's mean BCE-with-logits loss on a batch (the stable form
/// `relu(z) − z·y + ln(1 + e^−|z|)`, as the tests' candle reference) and its gradient,
/// added into `grads` (laid out as `params`). The logits are left in `ws.logits`.
///
/// The head's first layer reads `[emb_j, h(s, a)]`, so its pre-activation splits into a
/// demo part, one product per demo (`K` rows, not `n`), and an (s, a) part. Two threads
/// each take half the demos' LSTM pass (the costly, sequential part) and half the rows'
/// (s, a) MLP and (s, a) part of the head; between the passes, one thread joins the halves
/// (a few `K × hidden` products and the loss).
pub fn disc_grads(
    shape: &DiscShape,
    params: &[Vec<f32>],
    batch: &DiscBatch<'_>,
    ws: &mut DiscWorkspace,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    if params.len() != shape.num_buffers() || grads.len() != params.len() {
        return Err(RewardError::InvalidConfig(
            "discriminator buffers do not fit its shape".into(),
        ));
    }
    let sa_sizes = [shape.sa_in, shape.hidden, shape.hidden];
    let net = Net::new(shape, params, &sa_sizes, batch)?;
    let (n, k, hd, emb_w, nl) = (
        batch.labels.len(),
        batch.num_demos,
        net.hd,
        net.emb_w,
        net.nl,
    );
    // Side 0 takes demos 0..ka and rows 0..ra, side 1 the rest.
    let ka = if shape.lstm.is_some() { k / 2 } else { 0 };
    let kb = if shape.lstm.is_some() { k - ka } else { 0 };
    let ra = n / 2;
    let per = shape.lstm.map_or(0, |l| batch.demo_len * l.input);
    let (demos_a, demos_b) = batch.demos.split_at((ka * per).min(batch.demos.len()));
    let DiscWorkspace {
        sides,
        emb,
        g_side,
        e,
        s,
        d_emb,
        logits,
    } = ws;
    let [side_a, side_b] = sides;
    let (fa, fb) = join_flushed(
        || net.side_forward(batch, side_a, demos_a, ka, (0, ra)),
        || net.side_forward(batch, side_b, demos_b, kb, (ra, n)),
    );
    fa?;
    fb?;

    emb.clear();
    if shape.lstm.is_some() {
        if ka > 0 {
            emb.extend_from_slice(side_a.lstm.final_hidden());
        }
        emb.extend_from_slice(side_b.lstm.final_hidden());
    }
    e.clear();
    e.resize(k * hd, 0.0);
    if emb_w > 0 {
        gemm(k, emb_w, hd, emb, (emb_w, 1), net.w3_e, (hd, 1), 0.0, e, hd);
    }
    s.clear();
    s.resize(k * hd, 0.0);
    let (g_lstm, g_rest) = grads.split_at_mut(nl);
    let (g_sa, g_head) = g_rest.split_at_mut(4);
    let (g_w3, g_rest) = g_head.split_at_mut(1);
    let (g_b3, g_rest) = g_rest.split_at_mut(1);
    let (g_w4, g_b4) = g_rest.split_at_mut(1);
    let (g_w3_e, g_w3_h) = g_w3[0].split_at_mut(emb_w * hd);
    let mut loss = net.head_loss(
        batch,
        [(&mut *side_a, 0, ra), (&mut *side_b, ra, n)],
        (e, s, logits),
        (&mut g_w4[0], &mut g_b3[0], &mut g_b4[0]),
    );
    loss /= n as f64;
    d_emb.clear();
    if emb_w > 0 {
        gemm(emb_w, k, hd, emb, (1, emb_w), s, (hd, 1), 1.0, g_w3_e, hd);
        d_emb.resize(k * emb_w, 0.0);
        gemm(
            k,
            hd,
            emb_w,
            s,
            (hd, 1),
            net.w3_e,
            (1, hd),
            0.0,
            d_emb,
            emb_w,
        );
    }

    g_side.resize_with(nl + 5, Vec::new);
    for (i, g) in g_side.iter_mut().enumerate() {
        let len = if i < nl + 4 { params[i].len() } else { hd * hd };
        g.clear();
        g.resize(len, 0.0);
    }
    let (dea, deb) = d_emb.split_at(ka * emb_w);
    let (gb_lstm, gb_rest) = g_side.split_at_mut(nl);
    let (gb_sa, gb_w3_h) = gb_rest.split_at_mut(4);
    let (ba, bb) = join_flushed(
        || net.side_backward(side_a, ka, dea, (g_sa, g_w3_h, g_lstm)),
        || net.side_backward(side_b, kb, deb, (gb_sa, &mut gb_w3_h[0], gb_lstm)),
    );
    ba?;
    bb?;
    let targets = g_lstm
        .iter_mut()
        .chain(g_sa.iter_mut())
        .map(|g| g.as_mut_slice());
    for (g, h) in targets.chain(std::iter::once(g_w3_h)).zip(g_side.iter()) {
        g.iter_mut().zip(h).for_each(|(a, &b)| *a += b);
    }
    Ok(loss)
}

/// The discriminator's parameters as views, checked against its shape and a batch.
struct Net<'a> {
    shape: &'a DiscShape,
    lstm_p: &'a [Vec<f32>],
    sa_net: Dense<'a>,
    /// The head's first layer: its demo rows, its (s, a) rows, its bias.
    w3_e: &'a [f32],
    w3_h: &'a [f32],
    b3: &'a [f32],
    w4: &'a [f32],
    b4: &'a [f32],
    /// (s, a) width, MLP width, embedding width, LSTM buffers.
    w: usize,
    hd: usize,
    emb_w: usize,
    nl: usize,
}

/// The (s, a) MLP's activations: two tanh layers.
static SA_ACTS: [Act; 2] = [Act::Tanh, Act::Tanh];

impl<'a> Net<'a> {
    /// Views of `params` (which hold [`DiscShape::num_buffers`] buffers); `sa_sizes` are
    /// the (s, a) MLP's widths.
    fn new(
        shape: &'a DiscShape,
        params: &'a [Vec<f32>],
        sa_sizes: &'a [usize; 3],
        batch: &DiscBatch<'_>,
    ) -> Result<Self> {
        let n = batch.labels.len();
        let (w, hd) = (shape.sa_in, shape.hidden);
        if n == 0 || batch.sa.len() != n * w {
            return Err(RewardError::InvalidConfig(
                "discriminator batch is empty or ragged".into(),
            ));
        }
        let nl = shape.lstm.map_or(0, |l| l.num_buffers());
        let emb_w = shape.lstm.map_or(0, |l| l.hidden);
        let (lstm_p, rest) = params.split_at(nl);
        let (sa_p, head_p) = rest.split_at(4);
        let sa_net = Dense::new(sa_sizes, &SA_ACTS, sa_p)?;
        let (w3, b3, w4, b4) = (&head_p[0], &head_p[1], &head_p[2], &head_p[3]);
        if w3.len() != (emb_w + hd) * hd || b3.len() != hd || w4.len() != hd || b4.len() != 1 {
            return Err(RewardError::InvalidConfig(
                "discriminator head buffers do not fit its shape".into(),
            ));
        }
        let (w3_e, w3_h) = w3.split_at(emb_w * hd);
        let (k, l_steps) = (batch.num_demos, batch.demo_len);
        if let Some(l) = &shape.lstm {
            if k == 0
                || batch.demo_idx.len() != n
                || batch.demo_idx.iter().any(|&i| i as usize >= k)
            {
                return Err(RewardError::InvalidConfig(
                    "demo indices do not fit the batch".into(),
                ));
            }
            if batch.demos.len() != k * l_steps * l.input {
                return Err(RewardError::InvalidConfig(format!(
                    "demos have {} values, not {k}×{l_steps}×{}",
                    batch.demos.len(),
                    l.input
                )));
            }
        }
        Ok(Net {
            shape,
            lstm_p,
            sa_net,
            w3_e,
            w3_h,
            b3,
            w4,
            b4,
            w,
            hd,
            emb_w,
            nl,
        })
    }

    /// One side's forward: its `kd` demos through the LSTM, its rows `lo..hi` through the
    /// (s, a) MLP and the (s, a) part of the head's pre-activation.
    fn side_forward(
        &self,
        batch: &DiscBatch<'_>,
        side: &mut DiscSide,
        demos: &[f32],
        kd: usize,
        (lo, hi): (usize, usize),
    ) -> Result<()> {
        let (w, hd) = (self.w, self.hd);
        if let (Some(l), true) = (&self.shape.lstm, kd > 0) {
            lstm_forward(l, self.lstm_p, demos, kd, batch.demo_len, &mut side.lstm)?;
        }
        let m = hi - lo;
        side.z.clear();
        if m > 0 {
            self.sa_net
                .forward(&batch.sa[lo * w..hi * w], m, &mut side.sa);
            for _ in 0..m {
                side.z.extend_from_slice(self.b3);
            }
            let h = side.sa.output();
            gemm(
                m,
                hd,
                hd,
                h,
                (hd, 1),
                self.w3_h,
                (hd, 1),
                1.0,
                &mut side.z,
                hd,
            );
        }
        Ok(())
    }

    /// The head's hidden layer, the logits and the summed loss of both sides' rows: mean of
    /// relu(z) − z·y + ln(1 + e^−|z|), whose derivative is σ(z) − y. Writes each side's
    /// pre-activation gradient, the per-demo sums `s`, and adds the head's last layer's and
    /// first bias's gradients.
    fn head_loss(
        &self,
        batch: &DiscBatch<'_>,
        sides: [(&mut DiscSide, usize, usize); 2],
        (e, s, logits): (&[f32], &mut [f32], &mut Vec<f32>),
        (g_w4, g_b3, g_b4): (&mut [f32], &mut [f32], &mut [f32]),
    ) -> f64 {
        let (hd, emb_w, w4) = (self.hd, self.emb_w, self.w4);
        let n = batch.labels.len();
        let mut loss = 0.0f64;
        logits.clear();
        for (side, lo, hi) in sides {
            side.dpre.clear();
            side.dpre.resize((hi - lo) * hd, 0.0);
            for (i, r) in (lo..hi).enumerate() {
                let j = if emb_w > 0 {
                    batch.demo_idx[r] as usize
                } else {
                    0
                };
                let zr = &mut side.z[i * hd..(i + 1) * hd];
                if emb_w > 0 {
                    zr.iter_mut()
                        .zip(&e[j * hd..(j + 1) * hd])
                        .for_each(|(a, &b)| *a += b);
                }
                tanh_inplace(zr);
                let logit = zr
                    .iter()
                    .zip(w4.iter())
                    .fold(self.b4[0], |v, (&a, &b)| a.mul_add(b, v));
                let y = batch.labels[r];
                loss += (logit.max(0.0) - logit * y + (-logit.abs()).exp().ln_1p()) as f64;
                let dz = (sigmoid(logit) - y) / n as f32;
                logits.push(logit);
                g_b4[0] += dz;
                let dp = &mut side.dpre[i * hd..(i + 1) * hd];
                for c in 0..hd {
                    g_w4[c] += zr[c] * dz;
                    dp[c] = dz * w4[c] * (1.0 - zr[c] * zr[c]);
                    g_b3[c] += dp[c];
                }
                if emb_w > 0 {
                    s[j * hd..(j + 1) * hd]
                        .iter_mut()
                        .zip(dp.iter())
                        .for_each(|(a, &b)| *a += b);
                }
            }
        }
        loss
    }

    /// One side's backward: from its pre-activation gradient into the head's (s, a) rows,
    /// the (s, a) MLP, and (with `kd` demos) the LSTM from the embeddings' gradient.
    fn side_backward(
        &self,
        side: &mut DiscSide,
        kd: usize,
        d_emb: &[f32],
        (g_sa, g_w3_h, g_lstm): (&mut [Vec<f32>], &mut [f32], &mut [Vec<f32>]),
    ) -> Result<()> {
        let hd = self.hd;
        let DiscSide {
            lstm,
            sa,
            dpre,
            d_h,
            ..
        } = side;
        let m = dpre.len() / hd.max(1);
        if m > 0 {
            gemm(
                hd,
                m,
                hd,
                sa.output(),
                (1, hd),
                dpre,
                (hd, 1),
                1.0,
                g_w3_h,
                hd,
            );
            d_h.resize(m * hd, 0.0);
            gemm(m, hd, hd, dpre, (hd, 1), self.w3_h, (1, hd), 0.0, d_h, hd);
            self.sa_net.backward(sa, d_h, g_sa, None);
        }
        if let (Some(l), true) = (&self.shape.lstm, kd > 0) {
            lstm_backward(l, self.lstm_p, lstm, d_emb, g_lstm)?;
        }
        Ok(())
    }
}

impl DiscWorkspace {
    /// The demo embeddings of the last [`disc_grads`] call, `(K, H)` (empty without an
    /// encoder).
    pub fn demo_embeddings(&self) -> &[f32] {
        &self.emb
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{DiscConfig, Discriminator};
    use crate::nn::{LstmConfig, ParamStore, bce_with_logits, to_vec};
    use candle_core::{Device, Tensor};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn check_disc(with_lstm: bool) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (sa_in, hidden, lh, k, l, n) = (5usize, 16usize, 6usize, 3usize, 4usize, 10usize);
        let lstm = with_lstm.then_some(LstmConfig {
            input: sa_in,
            hidden: lh,
            layers: 2,
        });
        let mut store = ParamStore::default();
        let disc = Discriminator::init(
            &DiscConfig {
                sa_in,
                hidden,
                lstm: lstm.clone(),
            },
            &mut store,
            &mut rng,
        )
        .unwrap();
        let demos: Vec<f32> = (0..k * l * sa_in)
            .map(|_| rng.random_range(-1.5f32..1.5))
            .collect();
        let sa: Vec<f32> = (0..n * sa_in)
            .map(|_| rng.random_range(-1.5f32..1.5))
            .collect();
        let labels: Vec<f32> = (0..n).map(|i| (i % 2) as f32).collect();
        let idx: Vec<u32> = (0..n).map(|i| (i % k) as u32).collect();
        let dev = Device::Cpu;
        let emb = disc
            .encode(&Tensor::from_slice(&demos, (k, l, sa_in), &dev).unwrap())
            .unwrap();
        let z = disc
            .logits(
                emb.as_ref(),
                &Tensor::from_slice(&idx, n, &dev).unwrap(),
                &Tensor::from_slice(&sa, (n, sa_in), &dev).unwrap(),
            )
            .unwrap();
        let loss = bce_with_logits(&z, &Tensor::from_slice(&labels, n, &dev).unwrap()).unwrap();
        let want_grads = loss.backward().unwrap();
        let vars = store.vars();
        let params: Vec<Vec<f32>> = vars
            .iter()
            .map(|v| to_vec(v.as_tensor()).unwrap())
            .collect();
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let shape = DiscShape {
            sa_in,
            hidden,
            lstm: lstm.map(|c| LstmShape {
                input: c.input,
                hidden: c.hidden,
                layers: c.layers,
            }),
        };
        let mut ws = DiscWorkspace::default();
        let got = disc_grads(
            &shape,
            &params,
            &DiscBatch {
                demos: if with_lstm { &demos } else { &[] },
                num_demos: k,
                demo_len: l,
                demo_idx: &idx,
                sa: &sa,
                labels: &labels,
            },
            &mut ws,
            &mut grads,
        )
        .unwrap();
        let want = loss.to_scalar::<f32>().unwrap() as f64;
        assert!((got - want).abs() < 1e-5, "loss {got} vs {want}");
        for (a, b) in to_vec(&z).unwrap().iter().zip(&ws.logits) {
            assert!((a - b).abs() < 1e-5, "logit {a} vs {b}");
        }
        for (i, v) in vars.iter().enumerate() {
            let want = want_grads
                .get(v.as_tensor())
                .map(|g| to_vec(g).unwrap())
                .unwrap_or_else(|| vec![0.0; v.elem_count()]);
            let scale = want.iter().fold(1e-4f32, |s, &x| s.max(x.abs()));
            assert!(want.iter().any(|&x| x != 0.0), "buffer {i} has no gradient");
            for (a, b) in want.iter().zip(&grads[i]) {
                assert!((a - b).abs() <= 2e-4 * scale, "buffer {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn demo_conditioned_discriminator_gradients_match_candle() {
        check_disc(true);
    }

    #[test]
    fn plain_discriminator_gradients_match_candle() {
        check_disc(false);
    }
}
