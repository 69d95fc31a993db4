//! The PPO update by hand: forward, backward and Adam for the actor-critic's relu MLPs on
//! plain `f32` buffers.
//!
//! At PPO's sizes (minibatch 128, 2×256) candle spends most of an update in per-op dispatch,
//! allocation and copies rather than in the products (perf: gemm ≈ 15% of the time). The
//! layers run on [`mpg_nn::Dense`] (one `sgemm` forward, two backward), the loss
//! gradients are written out in closed form, and nothing allocates after the first
//! minibatch. The candle graph stays the reference: the tests hold every gradient of this
//! module equal to candle's autodiff of the same loss.

use mpg_nn::{Act, Dense, Tape};

use crate::error::{Result, TrainError};
use crate::policy::ActionKind;

const LN_2PI: f32 = 1.837_877_1;

/// The trainer's relu MLP (linear output) over the first `2·layers` buffers of `params`.
pub(crate) fn relu_net<'a>(
    sizes: &'a [usize],
    acts: &'a [Act],
    params: &'a [Vec<f32>],
) -> Result<Dense<'a>> {
    let layers = sizes.len().saturating_sub(1);
    let params = params
        .get(..2 * layers)
        .ok_or_else(|| TrainError::InvalidInput("too few parameter buffers".into()))?;
    Dense::new(sizes, acts, params).map_err(|e| TrainError::InvalidInput(e.to_string()))
}

pub(crate) fn relu_acts(sizes: &[usize]) -> Vec<Act> {
    let layers = sizes.len().saturating_sub(1);
    (0..layers)
        .map(|l| {
            if l + 1 < layers {
                Act::Relu
            } else {
                Act::Identity
            }
        })
        .collect()
}

/// One PPO minibatch: normalised observations, the actions taken (raw, as the env got them
/// before clipping; a choice index as `f32` for Discrete), and the rollout's statistics.
pub(crate) struct PpoBatch<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub old_log_prob: &'a [f32],
    pub advantages: &'a [f32],
    pub returns: &'a [f32],
}

/// The auxiliary BC term of a minibatch: normalised demo observations and demo actions.
pub(crate) struct BcBatch<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub weight: f64,
}

/// The loss settings of [`ppo_grads`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct LossWeights {
    pub clip: f32,
    /// Dual-clip bound `c` on negative advantages (`f32::INFINITY`: off).
    pub dual_clip: f32,
    pub value_coef: f32,
    pub entropy_coef: f32,
    /// Weight of the penalty on Gaussian means outside the action bounds (0: off).
    pub bound_coef: f32,
}

/// What one minibatch's loss came to.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct MinibatchStats {
    pub loss: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub bc_loss: f64,
    pub bound_loss: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
}

/// Buffers reused across minibatches; one set per thread of [`ppo_grads`].
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    actor: Tape,
    critic: Tape,
    d_head: Vec<f32>,
    d_value: Vec<f32>,
    probs: Vec<f32>,
    /// The BC term's two halves (one per thread), and the second half's actor gradient.
    bc: [BcScratch; 2],
    g_bc: Vec<Vec<f32>>,
}

#[derive(Debug, Default)]
pub(crate) struct BcScratch {
    pub tape: Tape,
    pub d_head: Vec<f32>,
    pub probs: Vec<f32>,
}

/// The actor-critic as parameter buffers: the actor's layers then (Box) its log-std, and the
/// critic's layers — the orders of `ActorCritic::actor_params` and `critic_params`.
pub(crate) struct Nets<'a> {
    pub kind: &'a ActionKind,
    pub actor_sizes: &'a [usize],
    pub actor: &'a [Vec<f32>],
    pub critic_sizes: &'a [usize],
    pub critic: &'a [Vec<f32>],
}

fn check_action(kind: &ActionKind, a: f32) -> Result<usize> {
    match kind {
        ActionKind::Discrete { n } if a.fract() == 0.0 && a >= 0.0 && (a as usize) < *n => {
            Ok(a as usize)
        }
        _ => Err(TrainError::InvalidInput(format!(
            "discrete action {a} is not a valid choice"
        ))),
    }
}

/// Log-softmax of each row of `logits [m, n]` into `logp`, softmax into `p`.
fn log_softmax_rows(logits: &[f32], n: usize, logp: &mut [f32], p: &mut [f32]) {
    for ((row, lrow), prow) in logits
        .chunks_exact(n)
        .zip(logp.chunks_exact_mut(n))
        .zip(p.chunks_exact_mut(n))
    {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lse = max + row.iter().map(|&v| (v - max).exp()).sum::<f32>().ln();
        for ((l, q), &v) in lrow.iter_mut().zip(prow.iter_mut()).zip(row) {
            *l = v - lse;
            *q = l.exp();
        }
    }
}

/// The clipped-surrogate PPO loss with value loss, entropy bonus and the optional auxiliary
/// BC term (the loss of the candle reference in the tests), and its gradients, written into
/// `g_actor` and `g_critic` (their previous contents are overwritten).
pub(crate) fn ppo_grads(
    nets: &Nets<'_>,
    batch: &PpoBatch<'_>,
    bc: Option<&BcBatch<'_>>,
    w: LossWeights,
    ws: &mut Workspace,
    g_actor: &mut [Vec<f32>],
    g_critic: &mut [Vec<f32>],
) -> Result<MinibatchStats> {
    let od = nets.actor_sizes[0];
    let m = batch.old_log_prob.len();
    let layers = nets.actor_sizes.len() - 1;
    let (actor_acts, critic_acts) = (relu_acts(nets.actor_sizes), relu_acts(nets.critic_sizes));
    let actor = relu_net(nets.actor_sizes, &actor_acts, nets.actor)?;
    let critic = relu_net(nets.critic_sizes, &critic_acts, nets.critic)?;
    if batch.obs.len() != m * od || batch.advantages.len() != m || batch.returns.len() != m {
        return Err(TrainError::InvalidInput(
            "PPO minibatch arrays disagree".into(),
        ));
    }
    // Two threads: the actor's PPO term and the first half of the BC rows on one, the
    // critic and the second half of the BC rows on the other (about equal work; the
    // halves' actor gradients are summed after). Each half reads only shared weights.
    let layers_a = 2 * layers;
    let Workspace {
        actor: t_actor,
        critic: t_critic,
        d_head,
        d_value,
        probs,
        bc: [bc_a, bc_b],
        g_bc,
    } = ws;
    let halves = match bc {
        Some(bc) => {
            let nb = bc.obs.len() / od.max(1);
            if nb == 0 || bc.obs.len() != nb * od || bc.actions.len() % nb != 0 {
                return Err(TrainError::InvalidInput(
                    "BC minibatch is empty or ragged".into(),
                ));
            }
            let aw = bc.actions.len() / nb;
            let cut = nb / 2;
            let half = |lo: usize, hi: usize| BcRows {
                obs: &bc.obs[lo * od..hi * od],
                actions: &bc.actions[lo * aw..hi * aw],
                weight: bc.weight,
                total: nb,
            };
            Some((half(0, cut), half(cut, nb)))
        }
        None => None,
    };
    if halves.is_some() {
        // Written, not added into, by the second half's BC pass: sized, not zeroed.
        g_bc.resize_with(layers_a, Vec::new);
        for (g, src) in g_bc.iter_mut().zip(g_actor.iter()) {
            g.resize(src.len(), 0.0);
        }
    }
    let (ra, rb) = mpg_nn::fp::join_flushed(
        || -> Result<(MinibatchStats, f64)> {
            let st = actor_term(nets, &actor, batch, w, t_actor, d_head, probs, g_actor)?;
            let l = match &halves {
                Some((h, _)) if !h.obs.is_empty() => {
                    bc_grads(nets, &actor, h, bc_a, &mut g_actor[..layers_a], false)?
                }
                _ => 0.0,
            };
            Ok((st, l))
        },
        || -> Result<(f64, f64)> {
            let v = critic_term(nets, &critic, batch, w, t_critic, d_value, g_critic);
            let l = match &halves {
                Some((_, h)) => bc_grads(nets, &actor, h, bc_b, g_bc, true)?,
                None => 0.0,
            };
            Ok((v, l))
        },
    );
    let (mut st, bc_1) = ra?;
    let (value_loss, bc_2) = rb?;
    st.value_loss = value_loss;
    st.loss = st.policy_loss + w.value_coef as f64 * st.value_loss
        - w.entropy_coef as f64 * st.entropy
        + w.bound_coef as f64 * st.bound_loss;
    if let Some(bc) = bc {
        for (g, h) in g_actor.iter_mut().zip(g_bc.iter()) {
            for (a, b) in g.iter_mut().zip(h) {
                *a += b;
            }
        }
        st.bc_loss = bc_1 + bc_2;
        st.loss += bc.weight * st.bc_loss;
    }
    Ok(st)
}

/// The clipped surrogate and entropy terms: forward the actor, write `∂/∂head`, backward
/// into `g_actor` (the log-std's gradient too, for Box actions).
#[allow(clippy::too_many_arguments)]
fn actor_term(
    nets: &Nets<'_>,
    actor: &Dense<'_>,
    batch: &PpoBatch<'_>,
    w: LossWeights,
    tape: &mut Tape,
    d_head: &mut Vec<f32>,
    probs: &mut Vec<f32>,
    g_actor: &mut [Vec<f32>],
) -> Result<MinibatchStats> {
    let m = batch.old_log_prob.len();
    let hd = *nets.actor_sizes.last().unwrap_or(&0);
    let layers = nets.actor_sizes.len() - 1;
    actor.forward(batch.obs, m, tape);
    d_head.clear();
    d_head.resize(m * hd, 0.0);
    let inv_m = 1.0 / m as f32;
    let mut st = MinibatchStats::default();
    let (mut pg_sum, mut kl_sum, mut clipped) = (0.0f64, 0.0f64, 0usize);
    let (lo, hi) = (1.0 - w.clip, 1.0 + w.clip);
    // Per-sample gradient of the surrogate wrt log π(a|s), and the PPO statistics.
    let mut surrogate = |i: usize, lp: f32| -> f32 {
        let log_ratio = lp - batch.old_log_prob[i];
        let r = log_ratio.exp();
        let a = batch.advantages[i];
        let (s1, s2) = (r * a, r.clamp(lo, hi) * a);
        // Dual clip: with a < 0 the surrogate min(s1, s2) is r·a for every r > 1 + ε, so
        // one sample far in the tail (r in the thousands, where the log-ratio of a Gaussian
        // grows with the square of the mean's move) sets the minibatch's gradient alone.
        // Bounded below by c·a, it stops pulling once r passes c.
        let capped = a < 0.0 && s1 < w.dual_clip * a;
        pg_sum += if capped { w.dual_clip * a } else { s1.min(s2) } as f64;
        kl_sum += ((r - 1.0) - log_ratio) as f64;
        if (r - 1.0).abs() > w.clip {
            clipped += 1;
        }
        if s1 <= s2 && !capped {
            -a * r * inv_m
        } else {
            0.0
        }
    };
    let mut d_log_std: Vec<f32> = Vec::new();
    match nets.kind {
        ActionKind::Continuous { low, high } => {
            let ls = &nets.actor[2 * layers];
            let ad = ls.len();
            if hd != ad || batch.actions.len() != m * ad || low.len() != ad || high.len() != ad {
                return Err(TrainError::InvalidInput(
                    "Box action widths disagree".into(),
                ));
            }
            d_log_std.resize(ad, 0.0);
            let inv_std: Vec<f32> = ls.iter().map(|&l| (-l).exp()).collect();
            let mut bound_sum = 0.0f64;
            let ls_sum: f32 = ls.iter().sum();
            let head = tape.output();
            for i in 0..m {
                let mu = &head[i * ad..(i + 1) * ad];
                let act = &batch.actions[i * ad..(i + 1) * ad];
                let mut lp = -ls_sum - 0.5 * LN_2PI * ad as f32;
                for j in 0..ad {
                    let z = (act[j] - mu[j]) * inv_std[j];
                    lp -= 0.5 * z * z;
                }
                let g = surrogate(i, lp);
                for j in 0..ad {
                    let z = (act[j] - mu[j]) * inv_std[j];
                    // The env clips every action to the bounds, so past them the mean moves
                    // nothing the env sees: noise is absorbed by the clip and the surrogate's
                    // gradient there is noise too. The penalty pulls such means back.
                    let out = mu[j] - mu[j].clamp(low[j], high[j]);
                    bound_sum += (out * out) as f64;
                    d_head[i * ad + j] = g * z * inv_std[j] + 2.0 * w.bound_coef * out * inv_m;
                    d_log_std[j] += g * (z * z - 1.0);
                }
            }
            st.bound_loss = bound_sum / m as f64;
            // Entropy Σ log σ + const is the same for every sample.
            let ent = ls_sum + 0.5 * (1.0 + LN_2PI) * ad as f32;
            st.entropy = ent as f64;
            for d in &mut d_log_std {
                *d -= w.entropy_coef;
            }
        }
        ActionKind::Discrete { .. } => {
            probs.clear();
            probs.resize(2 * m * hd, 0.0);
            let (logp, p) = probs.split_at_mut(m * hd);
            log_softmax_rows(tape.output(), hd, logp, p);
            let mut ent_sum = 0.0f64;
            for i in 0..m {
                let k = check_action(nets.kind, batch.actions[i])?;
                let (lrow, prow) = (&logp[i * hd..(i + 1) * hd], &p[i * hd..(i + 1) * hd]);
                let h: f32 = -lrow.iter().zip(prow).map(|(&l, &q)| l * q).sum::<f32>();
                ent_sum += h as f64;
                let g = surrogate(i, lrow[k]);
                let d = &mut d_head[i * hd..(i + 1) * hd];
                for c in 0..hd {
                    let onehot = if c == k { 1.0 } else { 0.0 };
                    // d lp/d logit = onehot − p; d H/d logit = −p (log p + H).
                    d[c] =
                        g * (onehot - prow[c]) + w.entropy_coef * inv_m * prow[c] * (lrow[c] + h);
                }
            }
            st.entropy = ent_sum / m as f64;
        }
    }
    st.policy_loss = -pg_sum / m as f64;
    st.approx_kl = kl_sum / m as f64;
    st.clip_fraction = clipped as f64 / m as f64;
    actor.backward_set(tape, d_head, &mut g_actor[..2 * layers], None);
    if !d_log_std.is_empty() {
        g_actor[2 * layers].copy_from_slice(&d_log_std);
    }
    Ok(st)
}

/// The value loss `c_v · mean((v − R)²)`, its gradient into `g_critic`; returns the mean.
fn critic_term(
    nets: &Nets<'_>,
    critic: &Dense<'_>,
    batch: &PpoBatch<'_>,
    w: LossWeights,
    tape: &mut Tape,
    d_value: &mut Vec<f32>,
    g_critic: &mut [Vec<f32>],
) -> f64 {
    let m = batch.old_log_prob.len();
    critic.forward(batch.obs, m, tape);
    let inv_m = 1.0 / m as f32;
    d_value.clear();
    let mut vsum = 0.0f64;
    for (&v, &ret) in tape.output().iter().zip(batch.returns) {
        let e = v - ret;
        vsum += (e * e) as f64;
        d_value.push(2.0 * w.value_coef * e * inv_m);
    }
    let critic_layers = nets.critic_sizes.len() - 1;
    critic.backward_set(tape, d_value, &mut g_critic[..2 * critic_layers], None);
    vsum / m as f64
}

/// Some rows of the BC minibatch; `total` is the whole minibatch's row count (the mean's
/// denominator).
pub(crate) struct BcRows<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub weight: f64,
    pub total: usize,
}

/// Eq. 4's auxiliary loss over `rows`, `weight · mean ‖a − μ(s)‖²` for Box and
/// `weight · mean −log π(a|s)` for Discrete (the mean over the whole minibatch), with its
/// gradient added into `g_actor` (the layer buffers). Returns these rows' share of the
/// unweighted loss.
pub(crate) fn bc_grads(
    nets: &Nets<'_>,
    actor: &Dense<'_>,
    rows: &BcRows<'_>,
    ws: &mut BcScratch,
    g_actor: &mut [Vec<f32>],
    overwrite: bool,
) -> Result<f64> {
    let od = nets.actor_sizes[0];
    let hd = *nets.actor_sizes.last().unwrap_or(&0);
    let nb = rows.obs.len() / od.max(1);
    actor.forward(rows.obs, nb, &mut ws.tape);
    let head = ws.tape.output();
    let scale = (rows.weight / rows.total as f64) as f32;
    ws.d_head.clear();
    ws.d_head.resize(nb * hd, 0.0);
    let mut loss = 0.0f64;
    match nets.kind {
        ActionKind::Continuous { .. } => {
            if rows.actions.len() != nb * hd {
                return Err(TrainError::InvalidInput("BC action widths disagree".into()));
            }
            for ((d, &mu), &a) in ws.d_head.iter_mut().zip(head).zip(rows.actions) {
                let e = a - mu;
                loss += (e * e) as f64;
                *d = -2.0 * scale * e;
            }
        }
        ActionKind::Discrete { .. } => {
            if rows.actions.len() != nb {
                return Err(TrainError::InvalidInput("BC action widths disagree".into()));
            }
            ws.probs.clear();
            ws.probs.resize(2 * nb * hd, 0.0);
            let (logp, p) = ws.probs.split_at_mut(nb * hd);
            log_softmax_rows(head, hd, logp, p);
            for i in 0..nb {
                let k = check_action(nets.kind, rows.actions[i])?;
                loss -= logp[i * hd + k] as f64;
                for c in 0..hd {
                    let onehot = if c == k { 1.0 } else { 0.0 };
                    ws.d_head[i * hd + c] = -scale * (onehot - p[i * hd + c]);
                }
            }
        }
    }
    let layers = nets.actor_sizes.len() - 1;
    let g = &mut g_actor[..2 * layers];
    if overwrite {
        actor.backward_set(&mut ws.tape, &ws.d_head, g, None);
    } else {
        actor.backward(&mut ws.tape, &ws.d_head, g, None);
    }
    Ok(loss / rows.total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candle_ref::{CandleAc, values};
    use crate::config::{BcLoss, TrainConfig};
    use crate::policy::ActorCritic;
    use candle_core::{Device, Tensor};
    use rand::{RngExt, SeedableRng};

    fn spec(id: &str) -> mpg_envs::EnvSpec {
        mpg_envs::registry::spec(id, &mpg_envs::EnvOptions::default()).unwrap()
    }

    /// Candle's autodiff of the trainer's loss against [`ppo_grads`], for one random
    /// minibatch; every gradient must agree.
    fn check(id: &str, with_bc: bool, dual_clip: Option<f32>, bound_coef: f32) {
        let spec = spec(id);
        let config = TrainConfig {
            policy_hidden: vec![32, 16],
            critic_hidden: vec![24],
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut ac = ActorCritic::new(&spec, &config, &mut rng).unwrap();
        // Move the weights off their small-output init so every term matters.
        let (ap, cp) = ac.params_mut();
        for v in ap.iter_mut().chain(cp.iter_mut()) {
            for x in v.iter_mut() {
                *x = rng.random_range(-0.4f32..0.4);
            }
        }
        let cand = CandleAc::new(&ac).unwrap();
        let (od, ad, m, nb) = (spec.obs_dim(), spec.act_dim(), 12usize, 5usize);
        let obs: Vec<f32> = (0..m * od)
            .map(|_| rng.random_range(-2.0f32..2.0))
            .collect();
        let bc_obs: Vec<f32> = (0..nb * od)
            .map(|_| rng.random_range(-2.0f32..2.0))
            .collect();
        let draw_actions = |rng: &mut rand_chacha::ChaCha8Rng, n: usize| -> Vec<f32> {
            match ac.kind() {
                ActionKind::Continuous { .. } => (0..n * ad)
                    .map(|_| rng.random_range(-1.5f32..1.5))
                    .collect(),
                ActionKind::Discrete { n: k } => {
                    (0..n).map(|_| rng.random_range(0..*k) as f32).collect()
                }
            }
        };
        let actions = draw_actions(&mut rng, m);
        let bc_actions = draw_actions(&mut rng, nb);
        let mut advantages: Vec<f32> = (0..m).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let returns: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0f32..3.0)).collect();
        // Old log-probs near the current ones, so some ratios fall inside the clip range and
        // some outside.
        let dev = Device::Cpu;
        let obs_t = Tensor::from_slice(&obs, (m, od), &dev).unwrap();
        let act_t = cand.action_tensor(&actions, m).unwrap();
        let lp_now = cand
            .evaluate(&obs_t, &act_t)
            .unwrap()
            .log_prob
            .to_vec1::<f32>()
            .unwrap();
        // With a dual clip, ratios up to e: some negative-advantage samples pass it.
        let lo = if dual_clip.is_some() { -1.0f32 } else { -0.5 };
        let old: Vec<f32> = lp_now
            .iter()
            .map(|&l| l + rng.random_range(lo..0.5))
            .collect();
        if dual_clip.is_some() {
            for a in advantages.iter_mut().step_by(2) {
                *a = -a.abs();
            }
        }
        let w = LossWeights {
            clip: 0.2,
            dual_clip: dual_clip.unwrap_or(f32::INFINITY),
            value_coef: 0.5,
            entropy_coef: 0.01,
            bound_coef,
        };
        let bc_weight = 0.7;

        // Candle: the same loss as the trainer's graph.
        let ev = cand.evaluate(&obs_t, &act_t).unwrap();
        let old_t = Tensor::from_slice(&old, m, &dev).unwrap();
        let adv_t = Tensor::from_slice(&advantages, m, &dev).unwrap();
        let ret_t = Tensor::from_slice(&returns, m, &dev).unwrap();
        let ratio = ev.log_prob.sub(&old_t).unwrap().exp().unwrap();
        let s1 = ratio.mul(&adv_t).unwrap();
        let s2 = ratio.clamp(0.8f32, 1.2f32).unwrap().mul(&adv_t).unwrap();
        let mut obj = s1.minimum(&s2).unwrap();
        if let Some(c) = dual_clip {
            let capped = (0..m)
                .filter(|&i| advantages[i] < 0.0 && (lp_now[i] - old[i]).exp() > c)
                .count();
            assert!(capped > 0, "{id}: no sample past the dual clip");
            // Where a < 0: max(obj, c·a) = obj + relu(c·a − obj).
            let neg: Vec<f32> = advantages.iter().map(|&a| (a < 0.0) as u8 as f32).collect();
            let neg = Tensor::from_slice(&neg, m, &dev).unwrap();
            let lift = adv_t
                .affine(c as f64, 0.0)
                .unwrap()
                .sub(&obj)
                .unwrap()
                .relu()
                .unwrap()
                .mul(&neg)
                .unwrap();
            obj = obj.add(&lift).unwrap();
        }
        let pg = obj.mean_all().unwrap().neg().unwrap();
        let vloss = ev
            .value
            .sub(&ret_t)
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap();
        let ent = ev.entropy.mean_all().unwrap();
        let mut loss = pg
            .add(&vloss.affine(0.5, 0.0).unwrap())
            .unwrap()
            .sub(&ent.affine(0.01, 0.0).unwrap())
            .unwrap();
        if bound_coef > 0.0 {
            let mu = cand.actor_head(&obs_t).unwrap();
            if let ActionKind::Continuous { low, high } = ac.kind() {
                let lo = Tensor::from_slice(low, (1, ad), &dev).unwrap();
                let hi = Tensor::from_slice(high, (1, ad), &dev).unwrap();
                let over = mu.broadcast_sub(&hi).unwrap().relu().unwrap();
                let under = lo.broadcast_sub(&mu).unwrap().relu().unwrap();
                let pen = over
                    .sqr()
                    .unwrap()
                    .add(&under.sqr().unwrap())
                    .unwrap()
                    .sum(1)
                    .unwrap()
                    .mean_all()
                    .unwrap();
                let n_out = mu
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    .iter()
                    .filter(|v| v.abs() > 1.0)
                    .count();
                assert!(n_out > 0, "{id}: no mean outside the bounds");
                loss = loss
                    .add(&pen.affine(bound_coef as f64, 0.0).unwrap())
                    .unwrap();
            }
        }
        if with_bc {
            let bo = Tensor::from_slice(&bc_obs, (nb, od), &dev).unwrap();
            let ba = cand.action_tensor(&bc_actions, nb).unwrap();
            let l = cand.bc_loss(&bo, &ba, BcLoss::Mse).unwrap();
            loss = loss.add(&l.affine(bc_weight, 0.0).unwrap()).unwrap();
        }
        let grads = loss.backward().unwrap();

        // By hand.
        let (avars, cvars) = (cand.actor_vars(), cand.critic_vars());
        let (ap, cp) = (values(&avars), values(&cvars));
        let hd = ac.kind().head_dim();
        let actor_sizes = [od, 32, 16, hd];
        let critic_sizes = [od, 24, 1];
        let nets = Nets {
            kind: ac.kind(),
            actor_sizes: &actor_sizes,
            actor: &ap,
            critic_sizes: &critic_sizes,
            critic: &cp,
        };
        // Stale values in the buffers: `ppo_grads` must overwrite every one.
        let mut ga: Vec<Vec<f32>> = ap.iter().map(|v| vec![7.0; v.len()]).collect();
        let mut gc: Vec<Vec<f32>> = cp.iter().map(|v| vec![7.0; v.len()]).collect();
        let bc = BcBatch {
            obs: &bc_obs,
            actions: &bc_actions,
            weight: bc_weight,
        };
        let batch = PpoBatch {
            obs: &obs,
            actions: &actions,
            old_log_prob: &old,
            advantages: &advantages,
            returns: &returns,
        };
        // Twice on one workspace: the second call starts from the first one's buffers.
        let mut ws = Workspace::default();
        let mut st = MinibatchStats::default();
        for _ in 0..2 {
            st = ppo_grads(
                &nets,
                &batch,
                with_bc.then_some(&bc),
                w,
                &mut ws,
                &mut ga,
                &mut gc,
            )
            .unwrap();
        }
        let want_loss = loss.to_scalar::<f32>().unwrap() as f64;
        assert!(
            (st.loss - want_loss).abs() < 1e-4 * (1.0 + want_loss.abs()),
            "{st:?} vs {want_loss}"
        );
        for (vars, mine) in [(&avars, &ga), (&cvars, &gc)] {
            for (k, v) in vars.iter().enumerate() {
                let want = match grads.get(v.as_tensor()) {
                    Some(g) => g.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                    None => vec![0.0; v.elem_count()],
                };
                let scale = want.iter().fold(1e-3f32, |s, &x| s.max(x.abs()));
                for (a, b) in want.iter().zip(&mine[k]) {
                    assert!((a - b).abs() <= 1e-4 * scale, "{id} var {k}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn gaussian_gradients_match_candle() {
        check("MPG-Maze2D-v0", false, None, 0.0);
        check("MPG-Maze2D-v0", true, None, 0.0);
        check("MPG-Maze2D-v0", false, Some(1.3), 0.0);
        check("MPG-Maze2D-v0", true, None, 0.7);
    }

    #[test]
    fn categorical_gradients_match_candle() {
        check("MPG-GridCorners-BottomLeft-v0", false, None, 0.0);
        check("MPG-GridCorners-BottomLeft-v0", true, None, 0.0);
        // No bounds on a categorical head: the coefficient must change nothing.
        check("MPG-GridCorners-BottomLeft-v0", false, Some(1.3), 0.7);
    }

    /// With advantages of 0 the surrogate has no gradient, so the bound penalty alone moves
    /// the head: a mean of 3 on a box of [-1, 1] descends to the bound and stops there.
    #[test]
    fn the_bound_penalty_pulls_means_back_to_the_bounds_and_no_further() {
        let spec = spec("MPG-Maze2D-v0");
        let config = TrainConfig {
            policy_hidden: vec![8],
            critic_hidden: vec![8],
            ..Default::default()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let ac = ActorCritic::new(&spec, &config, &mut rng).unwrap();
        let (od, m) = (spec.obs_dim(), 16usize);
        let mut ap = ac.actor_params().to_vec();
        let cp = ac.critic_params().to_vec();
        // Zero output weights: the head is its bias, 3 and −0.5 for every state.
        ap[2].fill(0.0);
        ap[3].copy_from_slice(&[3.0, -0.5]);
        let obs: Vec<f32> = (0..m * od)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let actions: Vec<f32> = (0..m * 2).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let (old, adv, ret) = (vec![0.0f32; m], vec![0.0f32; m], vec![0.0f32; m]);
        let batch = PpoBatch {
            obs: &obs,
            actions: &actions,
            old_log_prob: &old,
            advantages: &adv,
            returns: &ret,
        };
        let w = LossWeights {
            clip: 0.2,
            dual_clip: f32::INFINITY,
            value_coef: 0.5,
            entropy_coef: 0.0,
            bound_coef: 1.0,
        };
        let sizes = [od, 8, 2];
        let csizes = [od, 8, 1];
        let mut ws = Workspace::default();
        let mut first = 0.0;
        for step in 0..400 {
            let mut ga: Vec<Vec<f32>> = ap.iter().map(|v| vec![0.0; v.len()]).collect();
            let mut gc: Vec<Vec<f32>> = cp.iter().map(|v| vec![0.0; v.len()]).collect();
            let nets = Nets {
                kind: ac.kind(),
                actor_sizes: &sizes,
                actor: &ap,
                critic_sizes: &csizes,
                critic: &cp,
            };
            let st = ppo_grads(&nets, &batch, None, w, &mut ws, &mut ga, &mut gc).unwrap();
            if step == 0 {
                first = st.bound_loss;
            }
            // Plain gradient descent on the output bias only.
            for (p, g) in ap[3].iter_mut().zip(&ga[3]) {
                *p -= 0.05 * g;
            }
        }
        assert!((first - 4.0).abs() < 1e-5, "(3 − 1)² = 4, got {first}");
        assert!((ap[3][0] - 1.0).abs() < 1e-3, "mean at {}", ap[3][0]);
        assert_eq!(ap[3][1], -0.5, "a mean inside the bounds is left alone");
    }
}
