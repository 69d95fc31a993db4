//! PEMIRL (Yu et al., 2019, "Meta-Inverse Reinforcement Learning with Probabilistic Context
//! Variables"), the paper's meta-IRL baseline: one reward and one policy for every task of
//! the multi-task set, both conditioned on a context `m` inferred from a demonstration.
//!
//! Unlike every other method here it needs the pool tasks' *environments*, not only their
//! demos: it meta-trains by running the policy in all of them. As the paper runs it
//! (its appendix, "PEMIRL"):
//!
//! - **tasks**: the target and the pool's tasks, each episode's task drawn uniformly
//!   (balanced, so the target gets its share of the budget), the same total env steps as
//!   the other methods;
//! - **context**: `q(m | τ)`, a diagonal Gaussian from a demo encoder (DemoConditioned-BC's
//!   set encoder over `demo_len` evenly spaced `(z-scored s, a)` steps) with a KL term to
//!   `N(0, I)`; an episode's policy acts on the mean of `q` for a demo of its task drawn at
//!   the episode's start;
//! - **reward**: AIRL's disentangled form `f(s, s', m) = g(s, m) + γ h(s', m) − h(s, m)`,
//!   discriminator `D = exp f / (exp f + π(a | s, m))`, trained on the tasks' demos (their
//!   context from another demo of the same task, sampled from `q`) against the policy's
//!   transitions (their context recomputed from the demo the episode was given); the policy's
//!   reward is `log D − log(1 − D) = f − log π`;
//! - **mutual information**: `q` is also trained to recover, from the policy's own episodes,
//!   the context they were conditioned on (`log q(m | τ_π)`, PEMIRL's info term; here its
//!   gradient reaches the encoder only, not the reward through importance weights);
//! - **networks**: the other methods' architectures at double width (512), no BC
//!   initialisation and no auxiliary BC loss (a context-conditioned policy cannot be
//!   pretrained by BC before there is a context, the paper's reason).
//!
//! The trained policy is saved as an ordinary actor-critic: the target's context and the
//! z-scoring fold into its first layers (exactly, up to float rounding), so `mpg eval`,
//! `mpg rollout`, `mpg render` and the dashboard act with it like any other run's policy.
//! A run has no checkpoint: `--resume` on an unfinished PEMIRL run starts it again.

use std::path::Path;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use mpg_envs::dataset::{Dataset, write_atomic};
use mpg_envs::{EnvOptions, EnvSpec, Space};
use mpg_nn::{Act, Dense, Tape};

use crate::backprop;
use crate::conditioned::{DemoEncoder, init_layer, obs_stats};
use crate::config::TrainConfig;
use crate::democond::{SetEncoder, SetTape};
use crate::error::{Result, TrainError};
use crate::eval::{EvalStats, Evaluator};
use crate::gae::compute_gae;
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActOutput, ActionKind, ActorCritic, PolicySnapshot};
use crate::policy::{gaussian_log_prob, log_softmax};
use crate::trainer::CurveRow;
use crate::weights::safetensors_bytes;

/// PEMIRL's settings; the PPO settings, budget and evaluation are the run's
/// [`TrainConfig`]'s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PemirlConfig {
    /// Width of the context `m`.
    pub context_dim: usize,
    /// Hidden width of the context encoder.
    pub encoder_hidden: usize,
    /// Steps each demo (and each policy episode) is resampled to before encoding.
    pub demo_len: usize,
    /// Policy and critic hidden widths (the paper: the other methods' at double width).
    pub policy_hidden: Vec<usize>,
    /// Hidden widths of the reward's `g` and `h` networks (relu).
    pub reward_hidden: Vec<usize>,
    /// Adam learning rate of the reward and the encoder.
    pub reward_lr: f64,
    /// Discriminator steps per PPO iteration.
    pub reward_steps: usize,
    /// Transitions per side (demos, policy) in a discriminator step.
    pub batch_size: usize,
    /// Contexts per side in a discriminator step (each covers `batch_size / groups` rows).
    pub groups: usize,
    /// Weight of the mutual-information term.
    pub info_weight: f64,
    /// Weight of the context's KL to `N(0, I)`.
    pub kl_weight: f64,
    /// Share of the policy side's context groups made of another task's demo transitions
    /// under this task's context (0: PEMIRL as published). Not in PEMIRL: MPG's multi-task
    /// negatives, which make the discriminator read the context from the first update.
    pub mismatched_negatives: f64,
}

impl Default for PemirlConfig {
    fn default() -> Self {
        PemirlConfig {
            context_dim: 16,
            encoder_hidden: 128,
            demo_len: 50,
            policy_hidden: vec![512, 512],
            reward_hidden: vec![512, 512],
            reward_lr: 1e-3,
            reward_steps: 10,
            batch_size: 128,
            groups: 8,
            info_weight: 0.0,
            kl_weight: 0.1,
            mismatched_negatives: 0.0,
        }
    }
}

impl PemirlConfig {
    /// Check that every value is usable.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(TrainError::Config(format!("pemirl: {what}")));
        if self.context_dim == 0 || self.encoder_hidden == 0 || self.demo_len == 0 {
            return bad("context_dim, encoder_hidden and demo_len must be positive");
        }
        for (name, h) in [
            ("policy_hidden", &self.policy_hidden),
            ("reward_hidden", &self.reward_hidden),
        ] {
            if h.is_empty() || h.contains(&0) {
                return bad(&format!(
                    "{name} must be non-empty widths above 0, not {h:?}"
                ));
            }
        }
        if !(self.reward_lr.is_finite() && self.reward_lr > 0.0) {
            return bad("reward_lr must be a positive number");
        }
        if self.groups == 0 || self.batch_size < self.groups {
            return bad("groups must be at least 1 and at most batch_size");
        }
        let usable = |w: f64| w.is_finite() && w >= 0.0;
        if !(usable(self.info_weight) && usable(self.kl_weight)) {
            return bad("info_weight and kl_weight must be numbers ≥ 0");
        }
        if !(0.0..=1.0).contains(&self.mismatched_negatives) {
            return bad("mismatched_negatives must be within [0, 1]");
        }
        Ok(())
    }
}

/// `log σ` of the context is `LOGSIG_MID + LOGSIG_HALF · t` for the encoder's tanh output
/// `t`: σ within [0.018, 0.37], so a context is neither a point nor drowned in its noise.
const LOGSIG_MID: f32 = -2.5;
const LOGSIG_HALF: f32 = 1.5;
/// Finished policy episodes kept for the information term.
const INFO_RING: usize = 64;
/// Policy episodes per information-term batch.
const INFO_BATCH: usize = 4;
/// Mixed into the run's seed so PEMIRL's draws differ from other methods' of one seed.
const SALT: u64 = 0x9e_31_71;

/// One episode of a task's demos.
#[derive(Debug, Clone, Copy)]
struct Span<'a> {
    data: &'a Dataset,
    start: usize,
    len: usize,
}

/// The meta-training tasks: the target first, then the pool's, with their demos.
struct TaskSet<'a> {
    ids: Vec<String>,
    demos: Vec<Vec<Span<'a>>>,
}

impl<'a> TaskSet<'a> {
    fn new(target_id: &str, target: &'a Dataset, pool: &'a Dataset) -> Result<Self> {
        let spans = |d: &'a Dataset, task: Option<usize>| -> Vec<Span<'a>> {
            (0..d.num_episodes())
                .filter_map(|i| {
                    let ep = d.episode(i);
                    let (start, len) =
                        (d.episode_starts[i] as usize, d.episode_lengths[i] as usize);
                    (len > 0 && task.is_none_or(|t| ep.task == t)).then_some(Span {
                        data: d,
                        start,
                        len,
                    })
                })
                .collect()
        };
        let mut ids = vec![target_id.to_string()];
        let mut demos = vec![spans(target, None)];
        for (j, id) in pool.tasks.iter().enumerate() {
            let canonical = mpg_envs::registry::lookup(id)?.id.to_string();
            let s = spans(pool, Some(j));
            if s.is_empty() {
                continue;
            }
            match ids.iter().position(|x| *x == canonical) {
                Some(k) => demos[k].extend(s),
                None => {
                    ids.push(canonical);
                    demos.push(s);
                }
            }
        }
        if demos[0].is_empty() {
            return Err(TrainError::InvalidInput(
                "pemirl: no target demos to condition on".into(),
            ));
        }
        if ids.len() < 2 {
            return Err(TrainError::InvalidInput(
                "pemirl meta-trains over the target and the pool's tasks: this run has no \
                 multi-task pool"
                    .into(),
            ));
        }
        Ok(TaskSet { ids, demos })
    }
}

/// The reward side: the context encoder, `g` and `h`, in one list of buffers (encoder, then
/// `g`, then `h`) that one Adam steps.
#[derive(Debug, Clone)]
struct RewardNets {
    encoder: SetEncoder,
    g_sizes: Vec<usize>,
    acts: Vec<Act>,
    params: Vec<Vec<f32>>,
    n_enc: usize,
    n_g: usize,
    cd: usize,
}

impl RewardNets {
    fn new(od: usize, enc_in: usize, c: &PemirlConfig, rng: &mut ChaCha8Rng) -> Result<Self> {
        let encoder = SetEncoder::new(vec![enc_in, c.encoder_hidden, 2 * c.context_dim]);
        let mut params = encoder.init(rng);
        let n_enc = params.len();
        let mut g_sizes = vec![od + c.context_dim];
        g_sizes.extend(&c.reward_hidden);
        g_sizes.push(1);
        let layers = g_sizes.len() - 1;
        let acts: Vec<Act> = (0..layers)
            .map(|l| {
                if l + 1 < layers {
                    Act::Relu
                } else {
                    Act::Identity
                }
            })
            .collect();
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

    fn g(&self) -> Result<Dense<'_>> {
        Ok(Dense::new(
            &self.g_sizes,
            &self.acts,
            &self.params[self.n_enc..self.n_enc + self.n_g],
        )?)
    }

    fn h(&self) -> Result<Dense<'_>> {
        Ok(Dense::new(
            &self.g_sizes,
            &self.acts,
            &self.params[self.n_enc + self.n_g..],
        )?)
    }

    /// `q(m | rows)`: its mean and `log σ`, and the encoder's raw output (for the backward).
    fn encode(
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
    fn encode_backward(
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
    fn f(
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

/// A rollout transition's bookkeeping beside the PPO buffers.
#[derive(Debug, Clone, Copy)]
struct Meta {
    task: usize,
    demo: usize,
    terminated: bool,
}

/// One env slot: its current task, context and episode.
struct Slot {
    task: usize,
    demo: usize,
    ctx: Vec<f32>,
    envs: Vec<Option<Box<dyn mpg_envs::Env>>>,
    obs: Vec<f32>,
    rows: Vec<f32>,
    ep_len: usize,
    ep_return: f64,
    ep_success: bool,
    episodes: u64,
}

/// A finished policy episode for the information term: its encoder rows and its context.
struct Finished {
    rows: Vec<f32>,
    ctx: Vec<f32>,
}

/// The policy acting on one task's context, as an [`mpg_envs::Policy`] (evaluation).
struct ContextPolicy {
    snap: PolicySnapshot,
    z: Zscore,
    ctx: Vec<f32>,
    x: Vec<f32>,
    out: ActOutput,
    rng: ChaCha8Rng,
}

impl mpg_envs::Policy for ContextPolicy {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        self.x.clear();
        self.z.apply(obs, &mut self.x);
        self.x.extend_from_slice(&self.ctx);
        self.snap
            .act(&self.x, 1, true, false, &mut self.rng, &mut self.out)
            .map_err(|e| mpg_envs::EnvError::InvalidValue(e.to_string()))?;
        action.copy_from_slice(&self.out.env);
        Ok(())
    }
}

/// The demos' observation statistics: `z(s) = (s − mean) · inv_std`.
#[derive(Debug, Clone)]
struct Zscore {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
}

impl Zscore {
    fn apply(&self, obs: &[f32], out: &mut Vec<f32>) {
        out.extend(
            obs.iter()
                .zip(self.mean.iter().zip(&self.inv_std))
                .map(|(&v, (&m, &s))| (v - m) * s),
        );
    }
}

/// What a PEMIRL run returns to [`crate::run`]: its curve, final evaluation and the saved
/// policy's stem.
#[derive(Debug, Clone)]
pub struct PemirlOutcome {
    /// One row per PPO iteration.
    pub curve: Vec<CurveRow>,
    /// The final evaluation on the target, conditioned on its demos.
    pub final_eval: EvalStats,
    /// Env steps collected over every task.
    pub env_steps: u64,
    /// PPO iterations.
    pub iterations: u64,
    /// Env steps per second of the training loop (evaluations excluded).
    pub env_steps_per_s: f64,
    /// The meta-training tasks, the target first.
    pub tasks: Vec<String>,
    /// The trained policy and context encoder, to condition on any task's demos.
    pub model: PemirlModel,
}

/// A trained PEMIRL policy with its context encoder: conditioned on a task's demos it acts
/// for that task (the meta-learned adaptation; the run's result conditions it on the
/// target's).
#[derive(Debug, Clone)]
pub struct PemirlModel {
    ac: ActorCritic,
    nets: RewardNets,
    z: Zscore,
    kind: ActionKind,
    config: PemirlConfig,
    identity: ObsNormalizer,
}

impl PemirlModel {
    /// The context of `demos`: the mean over its episodes of `q(m | τ)`'s mean.
    pub fn context_of(&self, demos: &Dataset) -> Result<Vec<f32>> {
        if demos.obs_dim != self.z.mean.len() {
            return Err(TrainError::InvalidInput(format!(
                "pemirl: demos of {} observations for a policy of {}",
                demos.obs_dim,
                self.z.mean.len()
            )));
        }
        let spans: Vec<Span<'_>> = (0..demos.num_episodes())
            .map(|i| Span {
                data: demos,
                start: demos.episode_starts[i] as usize,
                len: demos.episode_lengths[i] as usize,
            })
            .filter(|s| s.len > 0)
            .collect();
        mean_context(&self.nets, &spans, &self.z, &self.kind, &self.config)
    }

    /// The policy acting on `context` (deterministic, as evaluations act).
    pub fn policy(&self, context: Vec<f32>) -> Result<Box<dyn mpg_envs::Policy>> {
        if context.len() != self.config.context_dim || context.iter().any(|v| !v.is_finite()) {
            return Err(TrainError::InvalidInput(format!(
                "pemirl: a context must be {} finite numbers",
                self.config.context_dim
            )));
        }
        Ok(Box::new(ContextPolicy {
            snap: self.ac.snapshot(&self.identity)?,
            z: self.z.clone(),
            ctx: context,
            x: Vec::new(),
            out: ActOutput::default(),
            rng: ChaCha8Rng::seed_from_u64(0),
        }))
    }
}

/// The policy file's stem in a run's directory, as every RL run's.
pub const POLICY_STEM: &str = "policy";

/// Train PEMIRL for `target_id` over its pool's tasks, evaluate on the target and save the
/// policy (conditioned on the target demos) as `out/policy.{json,safetensors}`.
#[allow(clippy::too_many_arguments)]
pub fn train(
    target_id: &str,
    options: &EnvOptions,
    train: &TrainConfig,
    config: &PemirlConfig,
    target: &Dataset,
    pool: &Dataset,
    out: Option<&Path>,
    on_row: &mut dyn FnMut(&CurveRow),
) -> Result<PemirlOutcome> {
    config.validate()?;
    train.validate()?;
    let t0 = Instant::now();
    let spec = mpg_envs::registry::spec(target_id, options)?;
    let kind = ActionKind::from_space(&spec.action_space)?;
    let (od, ad, head) = (spec.obs_dim(), spec.act_dim(), kind.head_dim());
    for (what, d) in [("target", target), ("pool", pool)] {
        if d.num_episodes() > 0 && (d.obs_dim != od || d.act_dim != ad) {
            return Err(TrainError::InvalidInput(format!(
                "pemirl: {what} demos have obs/act widths {}/{}, {} has {od}/{ad}",
                d.obs_dim, d.act_dim, spec.id
            )));
        }
        if d.observations
            .iter()
            .chain(&d.actions)
            .any(|v| !v.is_finite())
        {
            return Err(TrainError::InvalidInput(format!(
                "pemirl: the {what} demos hold a NaN or infinity"
            )));
        }
    }
    let tasks = TaskSet::new(&spec.id, target, pool)?;
    for id in &tasks.ids[1..] {
        let s = mpg_envs::registry::spec(id, options)?;
        if s.obs_dim() != od || s.action_space != spec.action_space {
            return Err(TrainError::InvalidInput(format!(
                "pemirl: pool task {id} has other observation or action spaces than {}",
                spec.id
            )));
        }
    }
    let (mean, inv_std) = obs_stats(&[target, pool], od);
    let z = Zscore { mean, inv_std };
    let cd = config.context_dim;
    let mut rng = ChaCha8Rng::seed_from_u64(crate::trainer::mix(train.seed, SALT));
    let mut nets = RewardNets::new(od, od + head, config, &mut rng)?;
    // The policy acts on [z(s), m]: its own spec has that observation width.
    let mut pspec = spec.clone();
    pspec.observation_space = Space::Box {
        low: vec![-1e6; od + cd],
        high: vec![1e6; od + cd],
    };
    let mut pcfg = train.clone();
    pcfg.policy_hidden = config.policy_hidden.clone();
    pcfg.critic_hidden = config.policy_hidden.clone();
    let mut ac = ActorCritic::new(&pspec, &pcfg, &mut rng)?;
    let identity = ObsNormalizer::new(crate::config::ObsNorm::None, &pspec.observation_space)?;
    let mut opt_p = Adam::new(ac.actor_shapes(), train.ppo.policy_lr);
    let mut opt_c = Adam::new(ac.critic_shapes(), train.ppo.critic_lr);
    let shapes: Vec<Vec<usize>> = nets.params.iter().map(|p| vec![p.len()]).collect();
    let mut opt_r = Adam::new(shapes, config.reward_lr);

    let n = train.num_envs;
    let gamma = train.ppo.gamma as f32;
    let mut slots: Vec<Slot> = (0..n)
        .map(|_| Slot {
            task: 0,
            demo: 0,
            ctx: vec![0.0; cd],
            envs: (0..tasks.ids.len()).map(|_| None).collect(),
            obs: vec![0.0; od],
            rows: Vec::new(),
            ep_len: 0,
            ep_return: 0.0,
            ep_success: false,
            episodes: 0,
        })
        .collect();
    let ctx_of = |nets: &RewardNets, task: usize, demo: usize, rows: &mut Vec<f32>| {
        demo_rows(&z, &kind, tasks.demos[task][demo], config.demo_len, rows);
        nets.encode(rows, config.demo_len, &mut SetTape::default())
    };
    let mut scratch = Vec::new();
    for (i, slot) in slots.iter_mut().enumerate() {
        start_episode(slot, i, train.seed, &tasks, options, &mut rng, |t, d| {
            ctx_of(&nets, t, d, &mut scratch).map(|(mu, _)| mu)
        })?;
    }

    let iterations = train.iterations();
    let t_steps = train.rollout_steps;
    let total = n * t_steps;
    let xw = od + cd;
    let mut finished: Vec<Finished> = Vec::new();
    let mut curve = Vec::new();
    let mut env_steps = 0u64;
    let mut loop_s = 0.0;
    let mut out_act = ActOutput::default();
    for it in 0..iterations {
        let ti = Instant::now();
        // Roll out.
        let mut snap = ac.snapshot(&identity)?;
        let mut x = vec![0.0; total * xw];
        let mut xn = vec![0.0; total * xw];
        let mut raw = vec![0.0; total * ad];
        let mut logp = vec![0.0; total];
        let mut values = vec![0.0; total];
        let mut ended = vec![false; total];
        let mut terminated = vec![false; total];
        let mut metas = Vec::with_capacity(total);
        let (mut ep_n, mut ep_succ, mut ep_ret) = (0usize, 0usize, 0.0f64);
        let mut row = Vec::with_capacity(xw);
        let mut next = vec![0.0; od];
        for t in 0..t_steps {
            let base = t * n;
            for (e, slot) in slots.iter().enumerate() {
                row.clear();
                z.apply(&slot.obs, &mut row);
                row.extend_from_slice(&slot.ctx);
                x[(base + e) * xw..(base + e + 1) * xw].copy_from_slice(&row);
            }
            snap.act(
                &x[base * xw..(base + n) * xw],
                n,
                false,
                true,
                &mut rng,
                &mut out_act,
            )?;
            for (e, slot) in slots.iter_mut().enumerate() {
                let i = base + e;
                let a_env = &out_act.env[e * ad..(e + 1) * ad];
                raw[i * ad..(i + 1) * ad].copy_from_slice(&out_act.raw[e * ad..(e + 1) * ad]);
                logp[i] = out_act.log_prob[e];
                values[i] = out_act.value[e];
                let env = slot.envs[slot.task].as_mut().ok_or_else(|| {
                    TrainError::InvalidInput("pemirl: a slot lost its env".into())
                })?;
                let step = env.step(a_env, &mut next)?;
                if next.iter().any(|v| !v.is_finite()) {
                    return Err(TrainError::Diverged(format!(
                        "{} returned a non-finite observation",
                        tasks.ids[slot.task]
                    )));
                }
                // The policy's own (z(s), a) rows, for the information term.
                z.apply(&slot.obs, &mut slot.rows);
                push_action(&kind, a_env, &mut slot.rows);
                slot.ep_len += 1;
                slot.ep_return += step.reward as f64;
                slot.ep_success |= step.success;
                row.clear();
                z.apply(&next, &mut row);
                row.extend_from_slice(&slot.ctx);
                xn[i * xw..(i + 1) * xw].copy_from_slice(&row);
                terminated[i] = step.terminated;
                ended[i] = step.terminated || step.truncated;
                metas.push(Meta {
                    task: slot.task,
                    demo: slot.demo,
                    terminated: step.terminated,
                });
                if ended[i] {
                    ep_n += 1;
                    ep_succ += slot.ep_success as usize;
                    ep_ret += slot.ep_return;
                    let rows = resample(&slot.rows, slot.ep_len, od + head, config.demo_len);
                    if finished.len() == INFO_RING {
                        finished.remove(0);
                    }
                    finished.push(Finished {
                        rows,
                        ctx: slot.ctx.clone(),
                    });
                    start_episode(slot, e, train.seed, &tasks, options, &mut rng, |t, d| {
                        ctx_of(&nets, t, d, &mut scratch).map(|(mu, _)| mu)
                    })?;
                } else {
                    slot.obs.copy_from_slice(&next);
                }
            }
        }
        env_steps += total as u64;
        let mut next_values = vec![0.0; total];
        snap.values(&xn, total, &mut next_values)?;

        // The reward's update, then the rollout's labels from it.
        let mut by_group: std::collections::BTreeMap<(usize, usize), Vec<usize>> =
            Default::default();
        for (i, m) in metas.iter().enumerate() {
            by_group.entry((m.task, m.demo)).or_default().push(i);
        }
        let sides = Sides {
            x: &x,
            xn: &xn,
            logp: &logp,
            metas: &metas,
            by_group: &by_group,
        };
        let mut disc_loss = 0.0;
        for _ in 0..config.reward_steps {
            disc_loss += reward_step(
                &mut nets, &mut opt_r, &ac, &tasks, &z, &kind, config, gamma, &sides, &finished,
                &mut rng,
            )? / config.reward_steps.max(1) as f64;
        }
        let mut rewards = vec![0.0f32; total];
        let mut f = Vec::new();
        let (mut xs_g, mut xn_g, mut term_g) = (Vec::new(), Vec::new(), Vec::new());
        for (&(task, demo), idx) in &by_group {
            let (mu, _) = ctx_of(&nets, task, demo, &mut scratch)?;
            xs_g.clear();
            xn_g.clear();
            term_g.clear();
            for &i in idx {
                xs_g.extend_from_slice(&x[i * xw..i * xw + od]);
                xs_g.extend_from_slice(&mu);
                xn_g.extend_from_slice(&xn[i * xw..i * xw + od]);
                xn_g.extend_from_slice(&mu);
                term_g.push(metas[i].terminated);
            }
            nets.f(&xs_g, &xn_g, &term_g, gamma, &mut f)?;
            for (k, &i) in idx.iter().enumerate() {
                rewards[i] = f[k] - logp[i];
            }
        }
        if rewards.iter().any(|r| !r.is_finite()) {
            return Err(TrainError::Diverged("pemirl: a non-finite reward".into()));
        }

        // PPO.
        let mut adv = vec![0.0; total];
        let mut ret = vec![0.0; total];
        compute_gae(
            n,
            &rewards,
            &values,
            &next_values,
            &terminated,
            &ended,
            0.0,
            gamma,
            train.ppo.gae_lambda as f32,
            &mut adv,
            &mut ret,
        );
        let st = ppo_update(
            &mut ac, &mut opt_p, &mut opt_c, train, it, iterations, &x, &raw, &logp, &adv, &ret,
            &mut rng,
        )?;
        loop_s += ti.elapsed().as_secs_f64();

        let every = train.eval.every_iterations.max(1) as u64;
        let eval = if (it + 1) % every == 0 || it + 1 == iterations {
            let e = evaluate(
                &spec.id,
                options,
                train,
                &ac,
                &identity,
                &z,
                target_context(&nets, &tasks, &z, &kind, config)?,
                train.eval.episodes.max(1),
            )?;
            Some(e)
        } else {
            None
        };
        let row = CurveRow {
            iteration: it + 1,
            env_steps,
            wall_clock_s: t0.elapsed().as_secs_f64(),
            env_steps_per_s: env_steps as f64 / loop_s.max(1e-9),
            eval,
            train_episodes: ep_n,
            train_success: (ep_n > 0).then(|| ep_succ as f64 / ep_n as f64),
            train_return: (ep_n > 0).then(|| ep_ret / ep_n as f64),
            reward_mean: rewards.iter().map(|&r| r as f64).sum::<f64>() / total as f64,
            policy_loss: st.policy_loss,
            value_loss: st.value_loss,
            entropy: st.entropy,
            approx_kl: st.approx_kl,
            clip_fraction: st.clip_fraction,
            grad_norm_policy: st.grad_norm_policy,
            grad_norm_critic: st.grad_norm_critic,
            reward_stats: reward_stats(disc_loss, &rewards),
            ..CurveRow::default()
        };
        on_row(&row);
        curve.push(row);
    }
    let ctx = target_context(&nets, &tasks, &z, &kind, config)?;
    let final_n = match train.eval.final_episodes {
        0 => train.eval.episodes.max(1),
        k => k,
    };
    let final_eval = evaluate(
        &spec.id,
        options,
        train,
        &ac,
        &identity,
        &z,
        ctx.clone(),
        final_n,
    )?;
    if let Some(dir) = out {
        let folded = fold(&ac, &spec, &pcfg, &z, &ctx, &mut rng)?;
        save_policy(&folded, &spec, options, &pcfg, &dir.join(POLICY_STEM))?;
    }
    Ok(PemirlOutcome {
        curve,
        final_eval,
        env_steps,
        iterations,
        env_steps_per_s: env_steps as f64 / loop_s.max(1e-9),
        tasks: tasks.ids.clone(),
        model: PemirlModel {
            ac,
            nets,
            z,
            kind,
            config: config.clone(),
            identity,
        },
    })
}

/// Start slot `e`'s next episode: draw its task (uniform over the tasks) and a demo of it,
/// set its context from `ctx(task, demo)`, reset its env (made on first use).
fn start_episode(
    slot: &mut Slot,
    e: usize,
    seed: u64,
    tasks: &TaskSet<'_>,
    options: &EnvOptions,
    rng: &mut ChaCha8Rng,
    mut ctx: impl FnMut(usize, usize) -> Result<Vec<f32>>,
) -> Result<()> {
    let task = rng.random_range(0..tasks.ids.len());
    let demo = rng.random_range(0..tasks.demos[task].len());
    slot.ctx = ctx(task, demo)?;
    slot.task = task;
    slot.demo = demo;
    if slot.envs[task].is_none() {
        slot.envs[task] = Some(mpg_envs::make(&tasks.ids[task], options)?);
    }
    let env = slot.envs[task]
        .as_mut()
        .ok_or_else(|| TrainError::InvalidInput("pemirl: env not made".into()))?;
    // Training seeds per (slot, episode): distinct, reproducible, far from evaluation's.
    let s = crate::trainer::mix(seed ^ SALT, ((e as u64) << 40) | slot.episodes);
    env.reset(Some(s % crate::config::EVAL_SEED), &mut slot.obs)?;
    slot.episodes += 1;
    slot.rows.clear();
    slot.ep_len = 0;
    slot.ep_return = 0.0;
    slot.ep_success = false;
    Ok(())
}

fn push_action(kind: &ActionKind, a: &[f32], out: &mut Vec<f32>) {
    match kind {
        ActionKind::Continuous { .. } => out.extend_from_slice(a),
        ActionKind::Discrete { n } => {
            let c = (a[0].max(0.0) as usize).min(n - 1);
            out.extend((0..*n).map(|i| if i == c { 1.0 } else { 0.0 }));
        }
    }
}

/// `steps` evenly spaced rows of `len` rows of width `w`.
fn resample(rows: &[f32], len: usize, w: usize, steps: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(steps * w);
    for k in 0..steps {
        let t = if steps > 1 && len > 1 {
            (k * (len - 1)) / (steps - 1)
        } else {
            0
        };
        out.extend_from_slice(&rows[t * w..(t + 1) * w]);
    }
    out
}

/// A demo's encoder rows: `(z(s), a)` at `steps` evenly spaced steps.
fn demo_rows(z: &Zscore, kind: &ActionKind, sp: Span<'_>, steps: usize, out: &mut Vec<f32>) {
    out.clear();
    let (od, ad) = (sp.data.obs_dim, sp.data.act_dim);
    for k in 0..steps {
        let t = sp.start
            + if steps > 1 {
                (k * (sp.len - 1)) / (steps - 1)
            } else {
                0
            };
        z.apply(&sp.data.observations[t * od..(t + 1) * od], out);
        push_action(kind, &sp.data.actions[t * ad..(t + 1) * ad], out);
    }
}

/// The target's context: the mean over its demos of `q`'s mean.
fn target_context(
    nets: &RewardNets,
    tasks: &TaskSet<'_>,
    z: &Zscore,
    kind: &ActionKind,
    config: &PemirlConfig,
) -> Result<Vec<f32>> {
    mean_context(nets, &tasks.demos[0], z, kind, config)
}

/// The mean over `demos` of `q(m | τ)`'s mean.
fn mean_context(
    nets: &RewardNets,
    demos: &[Span<'_>],
    z: &Zscore,
    kind: &ActionKind,
    config: &PemirlConfig,
) -> Result<Vec<f32>> {
    if demos.is_empty() {
        return Err(TrainError::InvalidInput(
            "pemirl: no demos to condition on".into(),
        ));
    }
    let mut sum = vec![0.0f32; config.context_dim];
    let mut rows = Vec::new();
    for &sp in demos {
        demo_rows(z, kind, sp, config.demo_len, &mut rows);
        let (mu, _) = nets.encode(&rows, config.demo_len, &mut SetTape::default())?;
        sum.iter_mut()
            .zip(&mu)
            .for_each(|(s, &m)| *s += m / demos.len() as f32);
    }
    Ok(sum)
}

/// The rollout as the discriminator reads it.
struct Sides<'a> {
    x: &'a [f32],
    xn: &'a [f32],
    logp: &'a [f32],
    metas: &'a [Meta],
    by_group: &'a std::collections::BTreeMap<(usize, usize), Vec<usize>>,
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
    let acts: Vec<Act> = (0..layers)
        .map(|l| {
            if l + 1 < layers {
                Act::Relu
            } else {
                Act::Identity
            }
        })
        .collect();
    let params = ac.actor_params();
    let net = Dense::new(sizes, &acts, &params[..2 * layers])?;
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

/// One Adam step of the discriminator (and the context encoder through it), with the
/// information term and the context's KL; returns the discriminator loss.
#[allow(clippy::too_many_arguments)]
fn reward_step(
    nets: &mut RewardNets,
    opt: &mut Adam,
    ac: &ActorCritic,
    tasks: &TaskSet<'_>,
    z: &Zscore,
    kind: &ActionKind,
    config: &PemirlConfig,
    gamma: f32,
    sides: &Sides<'_>,
    finished: &[Finished],
    rng: &mut ChaCha8Rng,
) -> Result<f64> {
    let mut grads: Vec<Vec<f32>> = nets.params.iter().map(|p| vec![0.0; p.len()]).collect();
    let loss = disc_grads(
        nets, ac, tasks, z, kind, config, gamma, sides, rng, &mut grads,
    )?;
    info_grads(nets, config, finished, rng, &mut grads)?;
    opt.step_buffers(&mut nets.params, &grads, Some(10.0))?;
    Ok(loss)
}

/// The discriminator's loss and its gradients (added into `grads`).
#[allow(clippy::too_many_arguments)]
fn disc_grads(
    nets: &RewardNets,
    ac: &ActorCritic,
    tasks: &TaskSet<'_>,
    z: &Zscore,
    kind: &ActionKind,
    config: &PemirlConfig,
    gamma: f32,
    sides: &Sides<'_>,
    rng: &mut ChaCha8Rng,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let (od, cd) = (z.mean.len(), config.context_dim);
    let xw = od + cd;
    let per = (config.batch_size / config.groups).max(1);
    let mut groups: Vec<Group> = Vec::new();
    let (mut xs, mut xn) = (Vec::new(), Vec::new());
    let mut term = Vec::new();
    let mut logp = Vec::new();
    let mut expert = Vec::new();
    let mut rows = Vec::new();
    let mut acts = Vec::new();
    let sample_ctx = |nets: &RewardNets, rows: &[f32], rng: &mut ChaCha8Rng| -> Result<Group> {
        let mut tape = SetTape::default();
        let (mu, logsig) = nets.encode(rows, config.demo_len, &mut tape)?;
        let eps: Vec<f32> = (0..cd).map(|_| StandardNormal.sample(rng)).collect();
        Ok(Group {
            tape,
            mu,
            logsig,
            eps,
            rows: 0..0,
        })
    };
    // Demos: a task, a demo for the context, transitions from any of its demos.
    for _ in 0..config.groups {
        let task = rng.random_range(0..tasks.ids.len());
        let d = &tasks.demos[task];
        demo_rows(
            z,
            kind,
            d[rng.random_range(0..d.len())],
            config.demo_len,
            &mut rows,
        );
        let mut g = sample_ctx(nets, &rows, rng)?;
        let m = context(&g);
        let first = term.len();
        acts.clear();
        for _ in 0..per {
            let sp = d[rng.random_range(0..d.len())];
            let t = sp.start + rng.random_range(0..sp.len);
            let data = sp.data;
            let (o, a) = (data.obs_dim, data.act_dim);
            z.apply(&data.observations[t * o..(t + 1) * o], &mut xs);
            xs.extend_from_slice(&m);
            z.apply(&data.next_observations[t * o..(t + 1) * o], &mut xn);
            xn.extend_from_slice(&m);
            term.push(data.terminals.get(t).copied().unwrap_or(false));
            acts.extend_from_slice(&data.actions[t * a..(t + 1) * a]);
            expert.push(true);
        }
        logp.extend(log_probs(ac, kind, &xs[first * xw..], &acts, per)?);
        g.rows = first..term.len();
        groups.push(g);
    }
    // The policy: a rollout episode's (task, demo), its transitions with their context
    // recomputed from that demo; or, with `mismatched_negatives`, another task's demo
    // transitions under a task's context.
    for _ in 0..config.groups {
        let first = term.len();
        let mismatched =
            config.mismatched_negatives > 0.0 && rng.random_bool(config.mismatched_negatives);
        let mut g = if mismatched {
            let task = rng.random_range(0..tasks.ids.len());
            let d = &tasks.demos[task];
            demo_rows(
                z,
                kind,
                d[rng.random_range(0..d.len())],
                config.demo_len,
                &mut rows,
            );
            let g = sample_ctx(nets, &rows, rng)?;
            let m = context(&g);
            let other = (task + 1 + rng.random_range(0..tasks.ids.len() - 1)) % tasks.ids.len();
            let od_ = &tasks.demos[other];
            acts.clear();
            for _ in 0..per {
                let sp = od_[rng.random_range(0..od_.len())];
                let t = sp.start + rng.random_range(0..sp.len);
                let data = sp.data;
                let (o, a) = (data.obs_dim, data.act_dim);
                z.apply(&data.observations[t * o..(t + 1) * o], &mut xs);
                xs.extend_from_slice(&m);
                z.apply(&data.next_observations[t * o..(t + 1) * o], &mut xn);
                xn.extend_from_slice(&m);
                term.push(data.terminals.get(t).copied().unwrap_or(false));
                acts.extend_from_slice(&data.actions[t * a..(t + 1) * a]);
                expert.push(false);
            }
            logp.extend(log_probs(ac, kind, &xs[first * xw..], &acts, per)?);
            g
        } else {
            let j = rng.random_range(0..sides.metas.len());
            let key = (sides.metas[j].task, sides.metas[j].demo);
            let idx = &sides.by_group[&key];
            demo_rows(
                z,
                kind,
                tasks.demos[key.0][key.1],
                config.demo_len,
                &mut rows,
            );
            let g = sample_ctx(nets, &rows, rng)?;
            let m = context(&g);
            for _ in 0..per {
                let i = idx[rng.random_range(0..idx.len())];
                xs.extend_from_slice(&sides.x[i * xw..i * xw + od]);
                xs.extend_from_slice(&m);
                xn.extend_from_slice(&sides.xn[i * xw..i * xw + od]);
                xn.extend_from_slice(&m);
                term.push(sides.metas[i].terminated);
                logp.push(sides.logp[i]);
                expert.push(false);
            }
            g
        };
        g.rows = first..term.len();
        groups.push(g);
    }
    let b = term.len();
    let (g_net, h_net) = (nets.g()?, nets.h()?);
    let mut tg = Tape::default();
    let mut th = Tape::default();
    g_net.forward(&xs, b, &mut tg);
    let mut both = xs.clone();
    both.extend_from_slice(&xn);
    h_net.forward(&both, 2 * b, &mut th);
    let (gv, hv) = (tg.output().to_vec(), th.output().to_vec());
    let (n_pos, n_neg) = (config.groups * per, config.groups * per);
    let mut loss = 0.0f64;
    let mut d_g = vec![0.0f32; b];
    let mut d_h = vec![0.0f32; 2 * b];
    for i in 0..b {
        let next = if term[i] { 0.0 } else { gamma };
        let f = gv[i] + next * hv[b + i] - hv[i];
        let l = f - logp[i];
        // Expert rows: −log σ(ℓ); policy rows: −log(1 − σ(ℓ)).
        let (li, dl) = if expert[i] {
            (softplus(-l), -mpg_nn::sigmoid(-l) / n_pos as f32)
        } else {
            (softplus(l), mpg_nn::sigmoid(l) / n_neg as f32)
        };
        loss += li as f64 / if expert[i] { n_pos } else { n_neg } as f64;
        d_g[i] = dl;
        d_h[i] = -dl;
        d_h[b + i] = next * dl;
    }
    let (_, rest) = grads.split_at_mut(nets.n_enc);
    let (gg, hg) = rest.split_at_mut(nets.n_g);
    let mut din_g = Vec::new();
    let mut din_h = Vec::new();
    g_net.backward(&mut tg, &d_g, gg, Some(&mut din_g));
    h_net.backward(&mut th, &d_h, hg, Some(&mut din_h));
    let kl = config.kl_weight as f32 / groups.len() as f32;
    for g in &mut groups {
        let mut dm = vec![0.0f32; cd];
        for r in g.rows.clone() {
            for k in 0..cd {
                dm[k] +=
                    din_g[r * xw + od + k] + din_h[r * xw + od + k] + din_h[(b + r) * xw + od + k];
            }
        }
        let mut d_mu = vec![0.0f32; cd];
        let mut d_ls = vec![0.0f32; cd];
        for k in 0..cd {
            let s = g.logsig[k].exp();
            loss += (kl * 0.5 * (g.mu[k] * g.mu[k] + s * s - 1.0 - 2.0 * g.logsig[k])) as f64;
            d_mu[k] = dm[k] + kl * g.mu[k];
            d_ls[k] = dm[k] * s * g.eps[k] + kl * (s * s - 1.0);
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
fn info_grads(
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
fn reward_stats(disc_loss: f64, rewards: &[f32]) -> crate::reward::RewardStats {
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

/// Means of one PPO update.
#[derive(Debug, Default)]
struct PpoStats {
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    approx_kl: f64,
    clip_fraction: f64,
    grad_norm_policy: f64,
    grad_norm_critic: f64,
}

/// PPO's clipped update on the rollout, as the trainer's (no BC term).
#[allow(clippy::too_many_arguments)]
fn ppo_update(
    ac: &mut ActorCritic,
    opt_p: &mut Adam,
    opt_c: &mut Adam,
    train: &TrainConfig,
    it: u64,
    iterations: u64,
    x: &[f32],
    raw: &[f32],
    logp: &[f32],
    adv: &[f32],
    ret: &[f32],
    rng: &mut ChaCha8Rng,
) -> Result<PpoStats> {
    let cfg = &train.ppo;
    let factor = cfg.lr_schedule.factor(it, iterations);
    opt_p.lr = cfg.policy_lr * factor;
    opt_c.lr = cfg.critic_lr * factor;
    let total = logp.len();
    let xw = x.len() / total.max(1);
    let ad = raw.len() / total.max(1);
    let mut adv = adv.to_vec();
    if cfg.normalize_advantage && total > 1 {
        let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / total as f64;
        let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / total as f64;
        let inv = 1.0 / (var.sqrt() + 1e-8);
        adv.iter_mut()
            .for_each(|a| *a = ((*a as f64 - mean) * inv) as f32);
    }
    let weights = backprop::LossWeights {
        clip: cfg.clip as f32,
        dual_clip: cfg.dual_clip.map_or(f32::INFINITY, |c| c as f32),
        value_coef: cfg.value_coef as f32,
        entropy_coef: cfg.entropy_coef as f32,
        bound_coef: cfg.bound_coef as f32,
    };
    let zeros =
        |p: &[Vec<f32>]| -> Vec<Vec<f32>> { p.iter().map(|v| vec![0.0; v.len()]).collect() };
    let mut ga = zeros(ac.actor_params());
    let mut gc = zeros(ac.critic_params());
    let mut ws = backprop::Workspace::default();
    let mb = cfg.minibatch_size.min(total).max(1);
    let mut idx: Vec<usize> = (0..total).collect();
    let (mut o_b, mut a_b, mut lp_b, mut adv_b, mut ret_b) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut st = PpoStats::default();
    let mut count = 0usize;
    for _ in 0..cfg.epochs {
        for i in (1..total).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        for chunk in idx.chunks(mb) {
            if chunk.len() < 2 && total >= 2 {
                continue;
            }
            o_b.clear();
            a_b.clear();
            lp_b.clear();
            adv_b.clear();
            ret_b.clear();
            for &i in chunk {
                o_b.extend_from_slice(&x[i * xw..(i + 1) * xw]);
                a_b.extend_from_slice(&raw[i * ad..(i + 1) * ad]);
                lp_b.push(logp[i]);
                adv_b.push(adv[i]);
                ret_b.push(ret[i]);
            }
            let nets = backprop::Nets {
                kind: ac.kind(),
                actor_sizes: ac.actor_sizes(),
                actor: ac.actor_params(),
                critic_sizes: ac.critic_sizes(),
                critic: ac.critic_params(),
            };
            let batch = backprop::PpoBatch {
                obs: &o_b,
                actions: &a_b,
                old_log_prob: &lp_b,
                advantages: &adv_b,
                returns: &ret_b,
            };
            let m = backprop::ppo_grads(&nets, &batch, None, weights, &mut ws, &mut ga, &mut gc)?;
            if !m.loss.is_finite() {
                return Err(TrainError::Diverged(format!("PPO loss is {}", m.loss)));
            }
            let (ap, cp) = ac.params_mut();
            st.grad_norm_policy += opt_p.step_buffers(ap, &ga, cfg.max_grad_norm)?;
            st.grad_norm_critic += opt_c.step_buffers(cp, &gc, cfg.max_grad_norm)?;
            st.policy_loss += m.policy_loss;
            st.value_loss += m.value_loss;
            st.entropy += m.entropy;
            st.approx_kl += m.approx_kl;
            st.clip_fraction += m.clip_fraction;
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    for v in [
        &mut st.policy_loss,
        &mut st.value_loss,
        &mut st.entropy,
        &mut st.approx_kl,
        &mut st.clip_fraction,
        &mut st.grad_norm_policy,
        &mut st.grad_norm_critic,
    ] {
        *v /= c;
    }
    Ok(st)
}

/// The policy on the target, conditioned on `ctx`, deterministic, over `episodes` held-out
/// episodes from the evaluation seed.
#[allow(clippy::too_many_arguments)]
fn evaluate(
    id: &str,
    options: &EnvOptions,
    train: &TrainConfig,
    ac: &ActorCritic,
    identity: &ObsNormalizer,
    z: &Zscore,
    ctx: Vec<f32>,
    episodes: usize,
) -> Result<EvalStats> {
    let mut ev = Evaluator::new(
        id,
        options,
        episodes,
        train.eval.seed,
        train.eval.success,
        train.env_threads,
    )?;
    let mut p = ContextPolicy {
        snap: ac.snapshot(identity)?,
        z: z.clone(),
        ctx,
        x: Vec::new(),
        out: ActOutput::default(),
        rng: ChaCha8Rng::seed_from_u64(0),
    };
    ev.run_policy(&mut p)
}

/// The conditioned actor-critic as one on raw observations: the z-scoring and the context
/// folded into the first layers of both networks.
fn fold(
    ac: &ActorCritic,
    spec: &EnvSpec,
    pcfg: &TrainConfig,
    z: &Zscore,
    ctx: &[f32],
    rng: &mut ChaCha8Rng,
) -> Result<ActorCritic> {
    let mut plain = ActorCritic::new(spec, pcfg, rng)?;
    let od = z.mean.len();
    let fold_net = |src: &[Vec<f32>], sizes: &[usize], dst: &mut [Vec<f32>]| {
        let (inp, out) = (sizes[0], sizes[1]);
        debug_assert_eq!(inp, od + ctx.len());
        let (w, b) = (&src[0], &src[1]);
        // y = (z(s), m) W + b, z(s) = (s − mean) ⊙ inv_std.
        let mut w2 = vec![0.0; od * out];
        let mut b2 = b.clone();
        for i in 0..od {
            for j in 0..out {
                let wij = w[i * out + j];
                w2[i * out + j] = wij * z.inv_std[i];
                b2[j] -= wij * z.inv_std[i] * z.mean[i];
            }
        }
        for (k, &m) in ctx.iter().enumerate() {
            for j in 0..out {
                b2[j] += w[(od + k) * out + j] * m;
            }
        }
        dst[0] = w2;
        dst[1] = b2;
        for (d, s) in dst[2..].iter_mut().zip(&src[2..]) {
            d.clone_from(s);
        }
    };
    let (asz, csz) = (ac.actor_sizes().to_vec(), ac.critic_sizes().to_vec());
    let (a_src, c_src) = (ac.actor_params().to_vec(), ac.critic_params().to_vec());
    let (ap, cp) = plain.params_mut();
    fold_net(&a_src, &asz, ap);
    fold_net(&c_src, &csz, cp);
    Ok(plain)
}

/// Save `ac` (on raw observations) as the trainer saves its policy (see
/// [`crate::SavedPolicy`]).
fn save_policy(
    ac: &ActorCritic,
    spec: &EnvSpec,
    options: &EnvOptions,
    pcfg: &TrainConfig,
    stem: &Path,
) -> Result<()> {
    let bytes = safetensors_bytes(&ac.named())?;
    write_atomic(&stem.with_extension("safetensors"), &bytes)?;
    let norm = ObsNormalizer::new(crate::config::ObsNorm::None, &spec.observation_space)?;
    let meta = serde_json::json!({
        "env": spec.id,
        "options": options,
        "policy_hidden": pcfg.policy_hidden,
        "critic_hidden": pcfg.critic_hidden,
        "norm": norm,
        "action_space": spec.action_space,
    });
    let json =
        serde_json::to_vec_pretty(&meta).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    write_atomic(&stem.with_extension("json"), &json)?;
    Ok(())
}

#[cfg(test)]
#[path = "pemirl_tests.rs"]
mod tests;
