//! PEMIRL's reward side: the context encoder `q(m | τ)`, the AIRL reward
//! `f(s, s', m) = g(s, m) + γ h(s', m) − h(s, m)`, the discriminator's step and the
//! information term, all with hand-written backwards on `mpg-nn`.

use std::collections::BTreeMap;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use mpg_nn::{Act, Dense, Tape};

use super::{
    Finished, INFO_BATCH, LOGSIG_HALF, LOGSIG_MID, Meta, PemirlConfig, Span, TaskSet, Zscore,
    demo_rows,
};
use crate::conditioned::{DemoEncoder, init_layer};
use crate::democond::{SetEncoder, SetTape};
use crate::error::{Result, TrainError};
use crate::nn::Adam;
use crate::policy::{ActionKind, ActorCritic, gaussian_log_prob, log_softmax};

/// The reward side: the context encoder, `g` and `h`, in one list of buffers (encoder, then
/// `g`, then `h`) that one Adam steps.
#[derive(Debug, Clone)]
pub(super) struct RewardNets {
    pub(super) encoder: SetEncoder,
    pub(super) g_sizes: Vec<usize>,
    pub(super) acts: Vec<Act>,
    pub(super) params: Vec<Vec<f32>>,
    pub(super) n_enc: usize,
    pub(super) n_g: usize,
    pub(super) cd: usize,
}

impl RewardNets {
    pub(super) fn new(
        od: usize,
        enc_in: usize,
        c: &PemirlConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let encoder = SetEncoder::new(vec![enc_in, c.encoder_hidden, 2 * c.context_dim]);
        let mut params = encoder.init(rng);
        let n_enc = params.len();
        let mut g_sizes = vec![od + c.context_dim];
        g_sizes.extend(&c.reward_hidden);
        g_sizes.push(1);
        let layers = g_sizes.len() - 1;
        let acts = crate::backprop::relu_acts(&g_sizes);
        for _net in 0..2 {
            for w in g_sizes.windows(2) {
                params.extend(init_layer(rng, w[0], w[1], 1.0));
            }
        }
        Ok(RewardNets {
            encoder,
            n_g: 2 * layers,
            g_sizes,
            acts,
            params,
            n_enc,
            cd: c.context_dim,
        })
    }

    pub(super) fn g(&self) -> Result<Dense<'_>> {
        Ok(Dense::new(
            &self.g_sizes,
            &self.acts,
            &self.params[self.n_enc..self.n_enc + self.n_g],
        )?)
    }

    pub(super) fn h(&self) -> Result<Dense<'_>> {
        Ok(Dense::new(
            &self.g_sizes,
            &self.acts,
            &self.params[self.n_enc + self.n_g..],
        )?)
    }

    /// `q(m | rows)`: its mean and `log σ`, and the encoder's raw output (for the backward).
    pub(super) fn encode(
        &self,
        rows: &[f32],
        steps: usize,
        tape: &mut SetTape,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let t = self
            .encoder
            .forward(&self.params[..self.n_enc], rows, steps, tape)?;
        let mu = t[..self.cd].to_vec();
        let logsig = t[self.cd..]
            .iter()
            .map(|&v| LOGSIG_MID + LOGSIG_HALF * v)
            .collect();
        Ok((mu, logsig))
    }

    /// Add the encoder's gradients given those of the mean and `log σ`.
    pub(super) fn encode_backward(
        &self,
        tape: &mut SetTape,
        d_mu: &[f32],
        d_logsig: &[f32],
        grads: &mut [Vec<f32>],
    ) -> Result<()> {
        let d: Vec<f32> = d_mu
            .iter()
            .copied()
            .chain(d_logsig.iter().map(|&g| g * LOGSIG_HALF))
            .collect();
        self.encoder.backward(
            &self.params[..self.n_enc],
            tape,
            &d,
            &mut grads[..self.n_enc],
        )
    }

    /// `f(s, s', m)` for rows `[z(s), m]` and `[z(s'), m]` (`n` each), `terminal` rows
    /// without the `h(s')` term.
    pub(super) fn f(
        &self,
        xs: &[f32],
        xn: &[f32],
        terminal: &[bool],
        gamma: f32,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        let n = terminal.len();
        let (g, h) = (self.g()?, self.h()?);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let mut gv = vec![0.0; n];
        let mut hs = vec![0.0; n];
        let mut hn = vec![0.0; n];
        g.forward_buffers(xs, n, &mut a, &mut b, &mut gv);
        h.forward_buffers(xs, n, &mut a, &mut b, &mut hs);
        h.forward_buffers(xn, n, &mut a, &mut b, &mut hn);
        out.clear();
        out.extend((0..n).map(|i| {
            let next = if terminal[i] { 0.0 } else { gamma * hn[i] };
            gv[i] + next - hs[i]
        }));
        Ok(())
    }
}

/// The rollout as the discriminator reads it.
pub(super) struct Sides<'a> {
    pub(super) x: &'a [f32],
    pub(super) xn: &'a [f32],
    pub(super) logp: &'a [f32],
    pub(super) metas: &'a [Meta],
    pub(super) by_group: &'a BTreeMap<(usize, usize), Vec<usize>>,
}

/// One context group of a discriminator batch: its rows, and what its context came from.
struct Group {
    tape: SetTape,
    mu: Vec<f32>,
    logsig: Vec<f32>,
    eps: Vec<f32>,
    rows: std::ops::Range<usize>,
}

/// `log π(a | x)` of the current policy for `b` rows of inputs and env actions.
fn log_probs(
    ac: &ActorCritic,
    kind: &ActionKind,
    x: &[f32],
    a: &[f32],
    b: usize,
) -> Result<Vec<f32>> {
    let sizes = ac.actor_sizes();
    let layers = sizes.len() - 1;
    let acts = crate::backprop::relu_acts(sizes);
    let params = ac.actor_params();
    let net = crate::backprop::relu_net(sizes, &acts, params)?;
    let mut tape = Tape::default();
    net.forward(x, b, &mut tape);
    let head = tape.output();
    let hd = kind.head_dim();
    let ad = kind.act_dim();
    let mut out = Vec::with_capacity(b);
    let mut ls = vec![0.0; hd];
    for i in 0..b {
        let h = &head[i * hd..(i + 1) * hd];
        let ai = &a[i * ad..(i + 1) * ad];
        out.push(match kind {
            ActionKind::Continuous { .. } => {
                gaussian_log_prob(ai, h, params.get(2 * layers).map_or(&[][..], |v| v))
            }
            ActionKind::Discrete { n } => {
                log_softmax(h, &mut ls);
                ls[(ai[0].max(0.0) as usize).min(n - 1)]
            }
        });
    }
    Ok(out)
}

/// What a discriminator step reads besides the rollout: the policy (for `log π` of demo
/// actions), the tasks, the scaling and the settings.
pub(super) struct Ctx<'a> {
    pub(super) ac: &'a ActorCritic,
    pub(super) tasks: &'a TaskSet<'a>,
    pub(super) z: &'a Zscore,
    pub(super) kind: &'a ActionKind,
    pub(super) config: &'a PemirlConfig,
    pub(super) gamma: f32,
}

/// One Adam step of the discriminator (and the context encoder through it), with the
/// information term and the context's KL; returns the discriminator loss.
pub(super) fn reward_step(
    nets: &mut RewardNets,
    opt: &mut Adam,
    cx: &Ctx<'_>,
    sides: &Sides<'_>,
    finished: &[Finished],
    rng: &mut ChaCha8Rng,
) -> Result<f64> {
    let mut grads: Vec<Vec<f32>> = nets.params.iter().map(|p| vec![0.0; p.len()]).collect();
    let loss = disc_grads(nets, cx, sides, rng, &mut grads)?;
    info_grads(nets, cx.config, finished, rng, &mut grads)?;
    opt.step_buffers(&mut nets.params, &grads, Some(10.0))?;
    Ok(loss)
}

/// A discriminator batch: rows `[z(s), m]`, `[z(s'), m]` by context group, their side and
/// `log π`.
#[derive(Default)]
struct DiscBatch {
    groups: Vec<Group>,
    xs: Vec<f32>,
    xn: Vec<f32>,
    term: Vec<bool>,
    logp: Vec<f32>,
    expert: Vec<bool>,
    rows: Vec<f32>,
    acts: Vec<f32>,
}

impl DiscBatch {
    /// A context sampled from `q` for a demo of `task`, as a new group (rows to follow).
    fn open(
        &mut self,
        nets: &RewardNets,
        cx: &Ctx<'_>,
        sp: Span<'_>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>> {
        demo_rows(cx.z, cx.kind, sp, cx.config.demo_len, &mut self.rows);
        let mut tape = SetTape::default();
        let (mu, logsig) = nets.encode(&self.rows, cx.config.demo_len, &mut tape)?;
        let eps: Vec<f32> = (0..mu.len()).map(|_| StandardNormal.sample(rng)).collect();
        let g = Group {
            tape,
            mu,
            logsig,
            eps,
            rows: self.term.len()..self.term.len(),
        };
        let m = context(&g);
        self.groups.push(g);
        Ok(m)
    }

    fn close(&mut self) {
        if let Some(g) = self.groups.last_mut() {
            g.rows.end = self.term.len();
        }
    }

    /// `per` transitions drawn from the demos `from`, under context `m`, on side `expert`.
    fn push_demos(
        &mut self,
        cx: &Ctx<'_>,
        from: &[Span<'_>],
        m: &[f32],
        per: usize,
        expert: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<()> {
        let first = self.term.len();
        let xw = cx.z.mean.len() + m.len();
        self.acts.clear();
        for _ in 0..per {
            let sp = from[rng.random_range(0..from.len())];
            let t = sp.start + rng.random_range(0..sp.len);
            let data = sp.data;
            let (o, a) = (data.obs_dim, data.act_dim);
            cx.z.apply(&data.observations[t * o..(t + 1) * o], &mut self.xs);
            self.xs.extend_from_slice(m);
            cx.z.apply(&data.next_observations[t * o..(t + 1) * o], &mut self.xn);
            self.xn.extend_from_slice(m);
            self.term
                .push(data.terminals.get(t).copied().unwrap_or(false));
            self.acts
                .extend_from_slice(&data.actions[t * a..(t + 1) * a]);
            self.expert.push(expert);
        }
        let lp = log_probs(cx.ac, cx.kind, &self.xs[first * xw..], &self.acts, per)?;
        self.logp.extend(lp);
        Ok(())
    }

    /// `per` rollout transitions of `idx`, under context `m` (the policy's side).
    fn push_rollout(
        &mut self,
        sides: &Sides<'_>,
        idx: &[usize],
        od: usize,
        m: &[f32],
        per: usize,
        rng: &mut ChaCha8Rng,
    ) {
        let xw = od + m.len();
        for _ in 0..per {
            let i = idx[rng.random_range(0..idx.len())];
            self.xs.extend_from_slice(&sides.x[i * xw..i * xw + od]);
            self.xs.extend_from_slice(m);
            self.xn.extend_from_slice(&sides.xn[i * xw..i * xw + od]);
            self.xn.extend_from_slice(m);
            self.term.push(sides.metas[i].terminated);
            self.logp.push(sides.logp[i]);
            self.expert.push(false);
        }
    }
}

/// Draw a discriminator batch: `groups` context groups of the demos (a task, a demo for the
/// context, transitions from any of its demos), then `groups` of the policy (a rollout
/// episode's (task, demo) and its transitions, the context recomputed from that demo; or,
/// with `mismatched_negatives`, another task's demo transitions under a task's context).
fn draw_batch(
    nets: &RewardNets,
    cx: &Ctx<'_>,
    sides: &Sides<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<DiscBatch> {
    let (config, tasks) = (cx.config, cx.tasks);
    let per = (config.batch_size / config.groups).max(1);
    let mut b = DiscBatch::default();
    for _ in 0..config.groups {
        let d = &tasks.demos[rng.random_range(0..tasks.ids.len())];
        let m = b.open(nets, cx, d[rng.random_range(0..d.len())], rng)?;
        b.push_demos(cx, d, &m, per, true, rng)?;
        b.close();
    }
    let k = tasks.ids.len();
    for _ in 0..config.groups {
        if config.mismatched_negatives > 0.0 && rng.random_bool(config.mismatched_negatives) {
            let task = rng.random_range(0..k);
            let d = &tasks.demos[task];
            let m = b.open(nets, cx, d[rng.random_range(0..d.len())], rng)?;
            let other = (task + 1 + rng.random_range(0..k - 1)) % k;
            b.push_demos(cx, &tasks.demos[other], &m, per, false, rng)?;
        } else {
            let j = rng.random_range(0..sides.metas.len());
            let key = (sides.metas[j].task, sides.metas[j].demo);
            let m = b.open(nets, cx, tasks.demos[key.0][key.1], rng)?;
            b.push_rollout(sides, &sides.by_group[&key], cx.z.mean.len(), &m, per, rng);
        }
        b.close();
    }
    Ok(b)
}

/// The discriminator's loss (with the contexts' KL) and its gradients, added into `grads`.
pub(super) fn disc_grads(
    nets: &RewardNets,
    cx: &Ctx<'_>,
    sides: &Sides<'_>,
    rng: &mut ChaCha8Rng,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let mut b = draw_batch(nets, cx, sides, rng)?;
    let (od, cd) = (cx.z.mean.len(), cx.config.context_dim);
    let xw = od + cd;
    let n = b.term.len();
    let (g_net, h_net) = (nets.g()?, nets.h()?);
    let (mut tg, mut th) = (Tape::default(), Tape::default());
    g_net.forward(&b.xs, n, &mut tg);
    let mut both = b.xs.clone();
    both.extend_from_slice(&b.xn);
    h_net.forward(&both, 2 * n, &mut th);
    let (gv, hv) = (tg.output(), th.output());
    let n_pos = b.expert.iter().filter(|&&e| e).count().max(1);
    let n_neg = (n - n_pos).max(1);
    let mut loss = 0.0f64;
    let mut d_g = vec![0.0f32; n];
    let mut d_h = vec![0.0f32; 2 * n];
    for i in 0..n {
        let next = if b.term[i] { 0.0 } else { cx.gamma };
        let l = gv[i] + next * hv[n + i] - hv[i] - b.logp[i];
        // Demo rows: −log σ(ℓ); policy rows: −log(1 − σ(ℓ)).
        let (li, dl) = if b.expert[i] {
            (
                softplus(-l) / n_pos as f32,
                -mpg_nn::sigmoid(-l) / n_pos as f32,
            )
        } else {
            (
                softplus(l) / n_neg as f32,
                mpg_nn::sigmoid(l) / n_neg as f32,
            )
        };
        loss += li as f64;
        d_g[i] = dl;
        d_h[i] = -dl;
        d_h[n + i] = next * dl;
    }
    let (_, rest) = grads.split_at_mut(nets.n_enc);
    let (gg, hg) = rest.split_at_mut(nets.n_g);
    let (mut din_g, mut din_h) = (Vec::new(), Vec::new());
    g_net.backward(&mut tg, &d_g, gg, Some(&mut din_g));
    h_net.backward(&mut th, &d_h, hg, Some(&mut din_h));
    // Each group's context gets its rows' input gradients, through the sample to q's
    // mean and log σ, plus the KL's.
    let kl = cx.config.kl_weight as f32 / b.groups.len() as f32;
    for g in &mut b.groups {
        let mut d_mu = vec![0.0f32; cd];
        let mut d_ls = vec![0.0f32; cd];
        for k in 0..cd {
            let dm: f32 = g
                .rows
                .clone()
                .map(|r| {
                    din_g[r * xw + od + k] + din_h[r * xw + od + k] + din_h[(n + r) * xw + od + k]
                })
                .sum();
            let s = g.logsig[k].exp();
            loss += (kl * 0.5 * (g.mu[k] * g.mu[k] + s * s - 1.0 - 2.0 * g.logsig[k])) as f64;
            d_mu[k] = dm + kl * g.mu[k];
            d_ls[k] = dm * s * g.eps[k] + kl * (s * s - 1.0);
        }
        nets.encode_backward(&mut g.tape, &d_mu, &d_ls, grads)?;
    }
    if !loss.is_finite() {
        return Err(TrainError::Diverged(format!(
            "pemirl: discriminator loss {loss}"
        )));
    }
    Ok(loss)
}

/// The information term: `−log q(m | τ_π)` (without its constant) over a few finished
/// policy episodes, its gradients added into `grads` (the encoder's); returns the term.
pub(super) fn info_grads(
    nets: &RewardNets,
    config: &PemirlConfig,
    finished: &[Finished],
    rng: &mut ChaCha8Rng,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    if finished.is_empty() || config.info_weight == 0.0 {
        return Ok(0.0);
    }
    let mut loss = 0.0f64;
    let k = INFO_BATCH.min(finished.len());
    let w = config.info_weight as f32 / k as f32;
    for _ in 0..k {
        let ep = &finished[rng.random_range(0..finished.len())];
        let mut tape = SetTape::default();
        let (mu, logsig) = nets.encode(&ep.rows, config.demo_len, &mut tape)?;
        let mut d_mu = vec![0.0; mu.len()];
        let mut d_ls = vec![0.0; mu.len()];
        for j in 0..mu.len() {
            let inv = (-logsig[j]).exp();
            let u = (ep.ctx[j] - mu[j]) * inv;
            loss += (w * (0.5 * u * u + logsig[j])) as f64;
            d_mu[j] = -w * u * inv;
            d_ls[j] = w * (1.0 - u * u);
        }
        nets.encode_backward(&mut tape, &d_mu, &d_ls, grads)?;
    }
    Ok(loss)
}

fn context(g: &Group) -> Vec<f32> {
    g.mu.iter()
        .zip(&g.logsig)
        .zip(&g.eps)
        .map(|((&m, &ls), &e)| m + ls.exp() * e)
        .collect()
}

/// The iteration's reward figures, as a curve row's `reward_stats`.
pub(super) fn reward_stats(disc_loss: f64, rewards: &[f32]) -> crate::reward::RewardStats {
    let n = rewards.len().max(1) as f64;
    let mean = rewards.iter().map(|&r| r as f64).sum::<f64>() / n;
    let var = rewards
        .iter()
        .map(|&r| (r as f64 - mean).powi(2))
        .sum::<f64>()
        / n;
    let mut m = crate::reward::RewardStats::new();
    m.insert("disc_loss".into(), serde_json::json!(disc_loss));
    m.insert("reward_std".into(), serde_json::json!(var.sqrt()));
    m
}

fn softplus(x: f32) -> f32 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}
