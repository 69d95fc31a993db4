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
//!   context sampled from `q` for a demo of the same task) against the policy's
//!   transitions (their context recomputed from the demo the episode was given); the policy's
//!   reward is `log D − log(1 − D) = f − log π`;
//! - **mutual information** (off by default, [`PemirlConfig::info_weight`] 0): `q` trained to
//!   recover, from the policy's own episodes, the context they were conditioned on
//!   (`log q(m | τ_π)`, PEMIRL's info term; here its gradient reaches the encoder only, not
//!   the reward through importance weights). On from the first update it collapsed the
//!   grid corners' contexts to one point before the policy could use them
//!   (docs/ARCHITECTURE.md has the figures);
//! - **networks**: the other methods' architectures at double width (512), no BC
//!   initialisation and no auxiliary BC loss (a context-conditioned policy cannot be
//!   pretrained by BC before there is a context, the paper's reason).
//!
//! The trained policy is saved as an ordinary actor-critic: the target's context and the
//! z-scoring fold into its first layers (exactly, up to float rounding), so `mpg eval`,
//! `mpg rollout`, `mpg render` and the dashboard act with it like any other run's policy.
//! A run has no checkpoint: `--resume` on an unfinished PEMIRL run starts it again.

mod reward;
mod run;
mod update;

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use mpg_envs::EnvOptions;
use mpg_envs::dataset::Dataset;

use crate::config::TrainConfig;
use crate::democond::SetTape;
use crate::error::{Result, TrainError};
use crate::eval::EvalStats;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActionKind, ActorCritic};
use crate::trainer::CurveRow;
use reward::{RewardNets, reward_stats};
use run::Run;
use update::{ContextPolicy, fold, save_policy};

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
    /// The floor of the z-scoring's standard deviation, in observation units (as
    /// DemoConditioned-BC's `std_floor`; 0: the standard deviation alone).
    pub std_floor: f64,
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
            std_floor: 0.0,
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
        if !usable(self.std_floor) {
            return bad("std_floor must be a number ≥ 0");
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
        Ok(Box::new(ContextPolicy::new(
            &self.ac,
            &self.identity,
            &self.z,
            context,
        )?))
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
    let t0 = Instant::now();
    let mut run = Run::new(target_id, options, train, config, target, pool)?;
    let iterations = train.iterations();
    let mut curve = Vec::new();
    let (mut env_steps, mut loop_s) = (0u64, 0.0);
    for it in 0..iterations {
        let ti = Instant::now();
        let b = run.rollout()?;
        env_steps += b.logp.len() as u64;
        let mut disc_loss = 0.0;
        for _ in 0..config.reward_steps {
            disc_loss += run.reward_step(&b)? / config.reward_steps.max(1) as f64;
        }
        let rewards = run.label(&b)?;
        let st = run.ppo(&b, &rewards, it, iterations)?;
        loop_s += ti.elapsed().as_secs_f64();
        let every = train.eval.every_iterations.max(1) as u64;
        let eval = if (it + 1) % every == 0 || it + 1 == iterations {
            Some(run.evaluate(train.eval.episodes.max(1))?)
        } else {
            None
        };
        let n = b.episodes;
        let row = CurveRow {
            iteration: it + 1,
            env_steps,
            wall_clock_s: t0.elapsed().as_secs_f64(),
            env_steps_per_s: env_steps as f64 / loop_s.max(1e-9),
            eval,
            train_episodes: n,
            train_success: (n > 0).then(|| b.successes as f64 / n as f64),
            train_return: (n > 0).then(|| b.returns / n as f64),
            reward_mean: rewards.iter().map(|&r| r as f64).sum::<f64>() / rewards.len() as f64,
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
    let final_n = match train.eval.final_episodes {
        0 => train.eval.episodes.max(1),
        k => k,
    };
    let final_eval = run.evaluate(final_n)?;
    if let Some(dir) = out {
        let ctx = target_context(&run.nets, &run.tasks, &run.z, &run.kind, config)?;
        let folded = fold(&run.ac, &run.spec, &run.pcfg, &run.z, &ctx, &mut run.rng)?;
        save_policy(
            &folded,
            &run.spec,
            options,
            &run.pcfg,
            &dir.join(POLICY_STEM),
        )?;
    }
    Ok(PemirlOutcome {
        curve,
        final_eval,
        env_steps,
        iterations,
        env_steps_per_s: env_steps as f64 / loop_s.max(1e-9),
        tasks: run.tasks.ids.clone(),
        model: PemirlModel {
            ac: run.ac,
            nets: run.nets,
            z: run.z,
            kind: run.kind,
            config: config.clone(),
            identity: run.identity,
        },
    })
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

#[cfg(test)]
mod tests;
