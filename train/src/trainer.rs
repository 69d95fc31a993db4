//! The [`Trainer`]: BC pretraining, then Algorithm 1's loop — roll out, `observe`, `update`
//! and `relabel` the reward, PPO with the auxiliary BC loss — with evaluation, learning
//! curves, checkpoints and resumption.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::backprop;
use crate::bc::{self, BcStats, Demos};
use crate::config::{KlStop, ObsNorm, TrainConfig};
use crate::error::{Result, TrainError};
use crate::eval::{EvalStats, Evaluator};
use crate::gae::compute_gae;
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActOutput, ActorCritic, PolicySnapshot};
use crate::reward::{RewardSource, RewardStats, Transitions};
use mpg_envs::dataset::{Dataset, write_atomic};
use mpg_envs::{AutoReset, EnvOptions, EnvSpec, VecEnv, VecEnvConfig};
use mpg_reward::grad::flush_subnormals;

/// Version of the checkpoint layout.
const CHECKPOINT_VERSION: u32 = 1;

/// Name prefix of the averaged policy weights in a checkpoint.
const AVERAGE_PREFIX: &str = "policy_average";

/// One row of the learning curve, written after every iteration (evaluation fields only on
/// iterations that evaluated).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// PPO iterations done.
    pub iteration: u64,
    /// Environment steps collected.
    pub env_steps: u64,
    /// Seconds since the run started (all sessions of a resumed run).
    pub wall_clock_s: f64,
    /// Env steps per second of the training loop: rollout, reward and policy updates,
    /// excluding evaluation and checkpoints.
    pub env_steps_per_s: f64,
    /// Evaluation on held-out seeds, when this iteration evaluated.
    pub eval: Option<EvalStats>,
    /// Episodes that ended during this iteration's rollout.
    pub train_episodes: usize,
    /// Their success rate (any step), or `None` when no episode ended.
    pub train_success: Option<f64>,
    /// Their mean env return.
    pub train_return: Option<f64>,
    /// Mean relabelled reward per step.
    pub reward_mean: f64,
    /// Mean clipped-surrogate loss.
    pub policy_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean policy entropy.
    pub entropy: f64,
    /// Mean auxiliary BC loss (0 when off).
    pub bc_loss: f64,
    /// Weight of the auxiliary BC loss in this iteration.
    pub bc_weight: f64,
    /// Mean squared excess of the Gaussian means over the action bounds (see
    /// [`crate::PpoConfig::bound_coef`]; computed whether or not it is penalised).
    #[serde(default)]
    pub bound_loss: f64,
    /// Mean approximate KL between the rollout policy and the updated one.
    pub approx_kl: f64,
    /// Fraction of samples whose ratio was clipped.
    pub clip_fraction: f64,
    /// Mean gradient norm (before clipping) of the policy.
    pub grad_norm_policy: f64,
    /// Mean gradient norm (before clipping) of the critic.
    pub grad_norm_critic: f64,
    /// Seconds in the rollout.
    pub rollout_s: f64,
    /// Seconds in the reward's observe, update and relabel.
    pub reward_s: f64,
    /// Seconds in the PPO update.
    pub update_s: f64,
    /// What the reward source reported.
    pub reward_stats: RewardStats,
}

/// Where a session's training loop spent its time: seconds summed over its iterations
/// (evaluation and checkpoints are outside the loop and not counted).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LoopTime {
    /// Collecting rollouts: the policy's forward, sampling and env steps.
    pub rollout_s: f64,
    /// The reward's update and the relabelling of the rollout (GAE included).
    pub reward_s: f64,
    /// Of `reward_s`: discriminator steps, proximity steps, scoring the rollout, where the
    /// reward source reports them (learned rewards do).
    pub disc_s: f64,
    /// See `disc_s`.
    pub prox_s: f64,
    /// See `disc_s`.
    pub score_s: f64,
    /// PPO's update (with the auxiliary BC term).
    pub update_s: f64,
}

impl LoopTime {
    fn add(&mut self, row: &CurveRow) {
        let stat = |k: &str| {
            row.reward_stats
                .get(k)
                .and_then(|v| v.as_f64())
                .unwrap_or(0.0)
        };
        self.rollout_s += row.rollout_s;
        self.reward_s += row.reward_s;
        self.update_s += row.update_s;
        self.disc_s += stat("disc_seconds");
        self.prox_s += stat("prox_seconds");
        self.score_s += stat("score_seconds");
    }
}

/// The final result of a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainResult {
    /// The reward source's name (`env`, `mpg`, ...).
    pub method: String,
    /// Env id.
    pub env: String,
    /// Env options.
    pub options: EnvOptions,
    /// `config.seed`.
    pub seed: u64,
    /// Final success rate on the held-out seeds.
    pub success_rate: f64,
    /// The final evaluation.
    pub final_eval: EvalStats,
    /// Env steps collected.
    pub env_steps: u64,
    /// PPO iterations.
    pub iterations: u64,
    /// Seconds from start to end (all sessions of a resumed run).
    pub wall_clock_s: f64,
    /// Env steps per second of the training loop (see [`CurveRow::env_steps_per_s`]), over
    /// this session.
    pub env_steps_per_s: f64,
    /// Where this session's loop time went.
    #[serde(default)]
    pub loop_time: LoopTime,
    /// BC pretraining, if it ran.
    pub bc: Option<BcStats>,
    /// The config.
    pub config: TrainConfig,
}

/// What survives in a checkpoint besides the weights.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    version: u32,
    env: String,
    options: EnvOptions,
    method: String,
    config: TrainConfig,
    iteration: u64,
    env_steps: u64,
    bc_weight: f64,
    pretrained: bool,
    bc: Option<BcStats>,
    elapsed_s: f64,
    opt_policy_t: u64,
    opt_critic_t: u64,
    norm: ObsNormalizer,
    weights: String,
    reward_dir: String,
    curve: Vec<CurveRow>,
}

/// Storage of one rollout, time-major (`index = t · num_envs + env`).
#[derive(Debug, Default)]
struct Rollout {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    raw_actions: Vec<f32>,
    env_actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    next_values: Vec<f32>,
    env_rewards: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    ended: Vec<bool>,
    successes: Vec<bool>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

/// Running statistics of the training episodes of each env.
#[derive(Debug, Default, Clone)]
struct EpisodeTrack {
    ret: Vec<f64>,
    any_success: Vec<bool>,
    /// Steps left before env `e`'s first episode is cut short (0: no cut pending); see
    /// [`TrainConfig::stagger_episodes`].
    cut: Vec<u64>,
}

#[derive(Debug, Default)]
struct UpdateStats {
    policy_loss: f64,
    value_loss: f64,
    entropy: f64,
    bc_loss: f64,
    bound_loss: f64,
    approx_kl: f64,
    clip_fraction: f64,
    grad_norm_policy: f64,
    grad_norm_critic: f64,
}

/// PPO (with BC initialisation and the auxiliary BC loss) against any [`RewardSource`].
pub struct Trainer {
    config: TrainConfig,
    env_id: String,
    options: EnvOptions,
    spec: EnvSpec,
    venv: VecEnv,
    evaluator: Evaluator,
    ac: ActorCritic,
    opt_policy: Adam,
    opt_critic: Adam,
    norm: ObsNormalizer,
    demos: Option<Demos>,
    reward: Box<dyn RewardSource>,
    out_dir: Option<PathBuf>,
    iteration: u64,
    env_steps: u64,
    bc_weight: f64,
    pretrained: bool,
    bc_stats: Option<BcStats>,
    elapsed_before_s: f64,
    curve: Vec<CurveRow>,
    buf: Rollout,
    cur_obs: Vec<f32>,
    track: EpisodeTrack,
    envs_started: bool,
    /// The averaged actor weights of [`TrainConfig::policy_average`] (in [`Adam::values`]
    /// order), once the first PPO update has run.
    avg: Option<Vec<Vec<f32>>>,
}

fn mix(a: u64, b: u64) -> u64 {
    // SplitMix64 of the pair: distinct, well-spread seeds for distinct (seed, stream) pairs.
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Trainer {
    /// A trainer for `env_id` with `options`. `demos` are the target-task demonstrations for
    /// BC pretraining and the auxiliary loss (`None`: pure RL; then both are skipped).
    pub fn new(
        config: TrainConfig,
        env_id: &str,
        options: &EnvOptions,
        demos: Option<&Dataset>,
        reward: Box<dyn RewardSource>,
    ) -> Result<Self> {
        config.validate()?;
        let venv = VecEnv::new(
            env_id,
            options,
            config.num_envs,
            VecEnvConfig {
                autoreset: AutoReset::SameStep,
                num_threads: config.env_threads,
                serial: None,
            },
        )?;
        let spec = venv.spec().clone();
        let demos = demos.map(|d| Demos::from_dataset(d, &spec)).transpose()?;
        let evaluator = Evaluator::new(
            env_id,
            options,
            config.eval.episodes.max(1),
            config.eval.seed,
            config.eval.success,
            config.env_threads,
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(mix(config.seed, u64::MAX));
        let ac = ActorCritic::new(&spec, &config, &mut rng)?;
        let opt_policy = Adam::new(ac.actor_vars(), config.ppo.policy_lr)?;
        let opt_critic = Adam::new(ac.critic_vars(), config.ppo.critic_lr)?;
        let mut norm = ObsNormalizer::new(config.obs_norm, &spec.observation_space)?;
        if let (ObsNorm::Running | ObsNorm::Demos, Some(d)) = (config.obs_norm, &demos) {
            norm.fit(d.observations());
        }
        let bc_weight = if demos.is_some() {
            config.bc.aux_weight
        } else {
            0.0
        };
        Ok(Trainer {
            env_id: env_id.to_string(),
            options: options.clone(),
            spec,
            venv,
            evaluator,
            ac,
            opt_policy,
            opt_critic,
            norm,
            demos,
            reward,
            out_dir: None,
            iteration: 0,
            env_steps: 0,
            bc_weight,
            pretrained: false,
            bc_stats: None,
            elapsed_before_s: 0.0,
            curve: Vec::new(),
            buf: Rollout::default(),
            cur_obs: Vec::new(),
            track: EpisodeTrack::default(),
            envs_started: false,
            avg: None,
            config,
        })
    }

    /// Write checkpoints, the learning curve and the result under `dir`.
    pub fn with_output_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.out_dir = Some(dir.into());
        self
    }

    /// The config.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The env's spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// PPO iterations done so far.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// Env steps collected so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// The learning curve so far.
    pub fn curve(&self) -> &[CurveRow] {
        &self.curve
    }

    /// A fast inference copy of the policy the run evaluates and saves: the latest weights,
    /// or their average with [`TrainConfig::policy_average`].
    pub fn policy(&self) -> Result<PolicySnapshot> {
        self.with_evaluated_weights(|ac| ac.snapshot(&self.norm))
    }

    /// Run `f` on the actor-critic holding the evaluated weights (see
    /// [`Trainer::policy`]), then put the latest weights back.
    fn with_evaluated_weights<T>(&self, f: impl FnOnce(&ActorCritic) -> Result<T>) -> Result<T> {
        let Some(avg) = &self.avg else {
            return f(&self.ac);
        };
        let latest = self.opt_policy.values()?;
        self.opt_policy.store(avg)?;
        let out = f(&self.ac);
        self.opt_policy.store(&latest)?;
        out
    }

    /// Fold the latest actor weights into the average.
    fn update_average(&mut self) -> Result<()> {
        let a = self.config.policy_average;
        if a == 0.0 {
            return Ok(());
        }
        let latest = self.opt_policy.values()?;
        match &mut self.avg {
            None => self.avg = Some(latest),
            Some(avg) => {
                for (m, w) in avg.iter_mut().zip(&latest) {
                    for (m, &w) in m.iter_mut().zip(w) {
                        *m = a as f32 * *m + (1.0 - a as f32) * w;
                    }
                }
            }
        }
        Ok(())
    }

    /// Evaluate the current policy on the held-out seeds.
    pub fn evaluate(&mut self) -> Result<EvalStats> {
        let mut p = self.policy()?;
        self.evaluator.run(&mut p)
    }

    /// The run's result: `latest` (the curve's last evaluation of the current policy) when
    /// it already has `eval.final_episodes` episodes, else a fresh evaluation with that many.
    fn final_evaluation(&mut self, latest: Option<EvalStats>) -> Result<EvalStats> {
        let ev = &self.config.eval;
        let episodes = match (ev.final_episodes, latest) {
            (0, Some(e)) => return Ok(e),
            (n, Some(e)) if e.episodes == n => return Ok(e),
            (0, None) => ev.episodes.max(1),
            (n, _) => n,
        };
        let mut evaluator = Evaluator::new(
            &self.env_id,
            &self.options,
            episodes,
            ev.seed,
            ev.success,
            self.config.env_threads,
        )?;
        let mut p = self.policy()?;
        evaluator.run(&mut p)
    }

    /// Run BC pretraining now (if there are demos and it has not run). [`Trainer::run`]
    /// calls this itself; it is public for BC-only baselines.
    pub fn pretrain(&mut self) -> Result<Option<BcStats>> {
        if self.pretrained || self.config.bc.pretrain_steps == 0 {
            self.pretrained = true;
            return Ok(self.bc_stats.clone());
        }
        let Some(demos) = &self.demos else {
            self.pretrained = true;
            return Ok(None);
        };
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.config.seed, u64::MAX - 1));
        let stats = flush_subnormals(|| {
            bc::pretrain(&self.ac, demos, &self.norm, &self.config.bc, &mut rng)
        })?;
        self.bc_stats = Some(stats.clone());
        self.pretrained = true;
        Ok(Some(stats))
    }

    fn checkpoint_dir(&self) -> Option<PathBuf> {
        self.out_dir.as_ref().map(|d| d.join("checkpoint"))
    }

    /// Restore the last checkpoint under the output directory, if there is one. Returns
    /// whether it resumed. The env, the reward's name and the config (except the step
    /// budget) must match the checkpoint's. Episodes restart from fresh seeds on resume.
    pub fn resume(&mut self) -> Result<bool> {
        let Some(dir) = self.checkpoint_dir() else {
            return Err(TrainError::Config(
                "resume needs an output directory (with_output_dir)".into(),
            ));
        };
        let state_path = dir.join("state.json");
        if !state_path.exists() {
            return Ok(false);
        }
        let bytes = std::fs::read(&state_path).map_err(|e| TrainError::io(&state_path, e))?;
        let mut raw: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| TrainError::format(&state_path, e.to_string()))?;
        // A field that is missing from a checkpoint's config would take today's default,
        // which for one whose default changed is not what that run trained with.
        if let Some(ppo) = raw
            .pointer_mut("/config/ppo")
            .and_then(|v| v.as_object_mut())
        {
            // Written before `ppo.bound_coef` existed: trained without the penalty.
            ppo.entry("bound_coef").or_insert(0.0.into());
        }
        let st: State = serde_json::from_value(raw)
            .map_err(|e| TrainError::format(&state_path, e.to_string()))?;
        if st.version != CHECKPOINT_VERSION {
            return Err(TrainError::format(
                &state_path,
                format!(
                    "checkpoint version {} (this build reads {CHECKPOINT_VERSION})",
                    st.version
                ),
            ));
        }
        let mut theirs = st.config.clone();
        theirs.total_env_steps = self.config.total_env_steps;
        if st.env != self.env_id || st.options != self.options || theirs != self.config {
            return Err(TrainError::format(
                &state_path,
                "the checkpoint is of a different env, options or config",
            ));
        }
        if st.method != self.reward.name() {
            return Err(TrainError::format(
                &state_path,
                format!(
                    "the checkpoint trained with reward `{}`, not `{}`",
                    st.method,
                    self.reward.name()
                ),
            ));
        }
        let wpath = dir.join(&st.weights);
        let tensors = read_safetensors(&wpath, self.ac.device())?;
        self.ac.load(&tensors)?;
        self.opt_policy
            .load("opt_policy", &tensors, st.opt_policy_t)?;
        self.opt_critic
            .load("opt_critic", &tensors, st.opt_critic_t)?;
        self.avg = if self.config.policy_average > 0.0 && st.iteration > 0 {
            let lens: Vec<usize> = self.opt_policy.values()?.iter().map(Vec::len).collect();
            let avg = lens
                .iter()
                .enumerate()
                .map(|(k, &n)| {
                    let name = format!("{AVERAGE_PREFIX}.{k}");
                    let t = tensors.get(&name).ok_or_else(|| {
                        TrainError::format(&wpath, format!("the checkpoint lacks `{name}`"))
                    })?;
                    let v = t.flatten_all()?.to_vec1::<f32>()?;
                    if v.len() != n {
                        return Err(TrainError::format(
                            &wpath,
                            format!("`{name}` has {} values, the policy {n}", v.len()),
                        ));
                    }
                    Ok(v)
                })
                .collect::<Result<Vec<_>>>()?;
            Some(avg)
        } else {
            None
        };
        self.reward.load(&dir.join(&st.reward_dir))?;
        self.norm = st.norm;
        self.iteration = st.iteration;
        self.env_steps = st.env_steps;
        self.bc_weight = st.bc_weight;
        self.pretrained = st.pretrained;
        self.bc_stats = st.bc;
        self.elapsed_before_s = st.elapsed_s;
        self.curve = st.curve;
        self.envs_started = false;
        Ok(true)
    }

    /// Write a checkpoint now (a no-op without an output directory). Weights and reward go
    /// to new files first; `state.json`, written last and atomically, names them, so a crash
    /// at any point leaves the previous checkpoint readable.
    pub fn save_checkpoint(&self, elapsed_s: f64) -> Result<()> {
        let Some(dir) = self.checkpoint_dir() else {
            return Ok(());
        };
        std::fs::create_dir_all(&dir).map_err(|e| TrainError::io(&dir, e))?;
        let weights = format!("weights-{:08}.safetensors", self.iteration);
        let reward_dir = format!("reward-{:08}", self.iteration);
        let mut named = self.ac.named();
        named.extend(self.opt_policy.named("opt_policy")?);
        named.extend(self.opt_critic.named("opt_critic")?);
        if let Some(avg) = &self.avg {
            let dev = self.ac.device();
            for (k, v) in avg.iter().enumerate() {
                named.push((
                    format!("{AVERAGE_PREFIX}.{k}"),
                    Tensor::from_slice(v, v.len(), dev)?,
                ));
            }
        }
        let bytes = safetensors_bytes(&named)?;
        write_atomic(&dir.join(&weights), &bytes)?;
        let rdir = dir.join(&reward_dir);
        std::fs::create_dir_all(&rdir).map_err(|e| TrainError::io(&rdir, e))?;
        self.reward.save(&rdir)?;
        let st = State {
            version: CHECKPOINT_VERSION,
            env: self.env_id.clone(),
            options: self.options.clone(),
            method: self.reward.name().to_string(),
            config: self.config.clone(),
            iteration: self.iteration,
            env_steps: self.env_steps,
            bc_weight: self.bc_weight,
            pretrained: self.pretrained,
            bc: self.bc_stats.clone(),
            elapsed_s,
            opt_policy_t: self.opt_policy.t,
            opt_critic_t: self.opt_critic.t,
            norm: self.norm.clone(),
            weights: weights.clone(),
            reward_dir: reward_dir.clone(),
            curve: self.curve.clone(),
        };
        let json =
            serde_json::to_vec_pretty(&st).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
        write_atomic(&dir.join("state.json"), &json)?;
        // Only now is the older checkpoint unreferenced.
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let stale = (name.starts_with("weights-") && name != weights)
                    || (name.starts_with("reward-") && name != reward_dir);
                if stale {
                    let p = e.path();
                    let _ = if p.is_dir() {
                        std::fs::remove_dir_all(&p)
                    } else {
                        std::fs::remove_file(&p)
                    };
                }
            }
        }
        Ok(())
    }

    /// Save the evaluated policy alone (see [`Trainer::policy`]; weights + JSON with the
    /// action space and observation scaling) as `stem.safetensors` / `stem.json`, atomically.
    pub fn save_policy(&self, stem: &Path) -> Result<()> {
        let bytes = self.with_evaluated_weights(|ac| safetensors_bytes(&ac.named()))?;
        write_atomic(&stem.with_extension("safetensors"), &bytes)?;
        let meta = serde_json::json!({
            "env": self.env_id,
            "options": self.options,
            "policy_hidden": self.config.policy_hidden,
            "critic_hidden": self.config.critic_hidden,
            "norm": self.norm,
            "action_space": self.spec.action_space,
        });
        let json = serde_json::to_vec_pretty(&meta)
            .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
        write_atomic(&stem.with_extension("json"), &json)?;
        Ok(())
    }

    fn start_envs(&mut self) -> Result<()> {
        // Fresh, distinct streams per session (iteration in the mix), far below EVAL_SEED in
        // practice and independent of it whatever the values, since every seed is its own
        // ChaCha stream.
        let base = mix(self.config.seed, self.iteration) % (1 << 28);
        self.venv.reset(Some(base))?;
        self.cur_obs = self.venv.buffers().obs.clone();
        let n = self.config.num_envs;
        let horizon = u64::from(self.spec.horizon);
        self.track = EpisodeTrack {
            ret: vec![0.0; n],
            any_success: vec![false; n],
            cut: (0..n as u64)
                .map(|i| {
                    if self.config.stagger_episodes {
                        horizon * i / n as u64
                    } else {
                        0
                    }
                })
                .collect(),
        };
        self.envs_started = true;
        Ok(())
    }

    /// Train until the budget is spent, calling `progress` after every iteration; returns the
    /// final result (also written as `result.json` beside `curve.csv` / `curve.jsonl` when
    /// there is an output directory).
    pub fn run(&mut self, progress: &mut dyn FnMut(&CurveRow)) -> Result<TrainResult> {
        let t_start = Instant::now();
        let elapsed = |t: &Instant, before: f64| before + t.elapsed().as_secs_f64();
        on_pool(|| self.pretrain())?;
        let mut train_s = 0.0f64;
        let mut loop_time = LoopTime::default();
        let mut session_steps = 0u64;
        if self.iteration == 0 && self.curve.is_empty() {
            let ev = self.evaluate()?;
            let row = CurveRow {
                wall_clock_s: elapsed(&t_start, self.elapsed_before_s),
                eval: Some(ev),
                bc_weight: self.bc_weight,
                ..Default::default()
            };
            progress(&row);
            self.curve.push(row);
        }
        let total_iters = self.config.iterations();
        let mut last_eval: Option<EvalStats> = None;
        while self.iteration < total_iters {
            if !self.envs_started {
                self.start_envs()?;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(mix(self.config.seed, self.iteration));
            let t0 = Instant::now();
            let pool = self.venv.step_pool();
            let (eps, succ, ret) = pool.install(|| self.collect(&mut rng))?;
            let t1 = Instant::now();
            let reward_stats = on_pool(|| self.relabel())?;
            let t2 = Instant::now();
            if self.avg.is_none() {
                // The average starts where BC left the policy.
                self.update_average()?;
            }
            let upd = on_pool(|| flush_subnormals(|| self.ppo_update(&mut rng)))?;
            self.update_average()?;
            let t3 = Instant::now();
            self.norm.update(&self.buf.obs);
            let steps = self.config.steps_per_iteration() as u64;
            self.env_steps += steps;
            session_steps += steps;
            self.iteration += 1;
            train_s += (t3 - t0).as_secs_f64();
            let bc_weight = self.bc_weight;
            // The auxiliary weight's schedule starts with the policy's first update.
            if self.iteration > self.config.ppo.critic_warmup_iterations as u64 {
                self.bc_weight = (self.bc_weight * self.config.bc.aux_decay)
                    .max(self.config.bc.aux_min_weight.min(self.bc_weight));
            }
            let eval = if self
                .iteration
                .is_multiple_of(self.config.eval.every_iterations as u64)
                || self.iteration == total_iters
            {
                let ev = self.evaluate()?;
                last_eval = Some(ev.clone());
                Some(ev)
            } else {
                None
            };
            let n = self.buf.rewards.len().max(1) as f64;
            let row = CurveRow {
                iteration: self.iteration,
                env_steps: self.env_steps,
                wall_clock_s: elapsed(&t_start, self.elapsed_before_s),
                env_steps_per_s: session_steps as f64 / train_s.max(1e-9),
                eval,
                train_episodes: eps,
                train_success: (eps > 0).then(|| succ as f64 / eps as f64),
                train_return: (eps > 0).then(|| ret / eps as f64),
                reward_mean: self.buf.rewards.iter().map(|&r| r as f64).sum::<f64>() / n,
                policy_loss: upd.policy_loss,
                value_loss: upd.value_loss,
                entropy: upd.entropy,
                bc_loss: upd.bc_loss,
                bc_weight,
                bound_loss: upd.bound_loss,
                approx_kl: upd.approx_kl,
                clip_fraction: upd.clip_fraction,
                grad_norm_policy: upd.grad_norm_policy,
                grad_norm_critic: upd.grad_norm_critic,
                rollout_s: (t1 - t0).as_secs_f64(),
                reward_s: (t2 - t1).as_secs_f64(),
                update_s: (t3 - t2).as_secs_f64(),
                reward_stats,
            };
            progress(&row);
            loop_time.add(&row);
            self.curve.push(row);
            let every = self.config.checkpoint_every as u64;
            if every > 0 && self.iteration.is_multiple_of(every) && self.iteration < total_iters {
                self.save_checkpoint(elapsed(&t_start, self.elapsed_before_s))?;
                self.write_curve()?;
            }
        }
        let latest = last_eval.or_else(|| self.curve.iter().rev().find_map(|r| r.eval.clone()));
        let final_eval = self.final_evaluation(latest)?;
        let wall = elapsed(&t_start, self.elapsed_before_s);
        self.save_checkpoint(wall)?;
        let result = TrainResult {
            method: self.reward.name().to_string(),
            env: self.env_id.clone(),
            options: self.options.clone(),
            seed: self.config.seed,
            success_rate: final_eval.success_rate,
            final_eval,
            env_steps: self.env_steps,
            iterations: self.iteration,
            wall_clock_s: wall,
            env_steps_per_s: session_steps as f64 / train_s.max(1e-9),
            loop_time,
            bc: self.bc_stats.clone(),
            config: self.config.clone(),
        };
        if let Some(dir) = &self.out_dir {
            self.write_curve()?;
            self.save_policy(&dir.join("policy"))?;
            let json = serde_json::to_vec_pretty(&result)
                .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
            write_atomic(&dir.join("result.json"), &json)?;
        }
        Ok(result)
    }

    /// Write `curve.csv` (fixed columns) and `curve.jsonl` (every field).
    fn write_curve(&self) -> Result<()> {
        let Some(dir) = &self.out_dir else {
            return Ok(());
        };
        let mut csv = String::from(
            "iteration,env_steps,wall_clock_s,env_steps_per_s,success_rate,eval_return,eval_length,\
             train_success,train_return,reward_mean,policy_loss,value_loss,entropy,bc_loss,bc_weight,\
             approx_kl,clip_fraction\n",
        );
        let opt = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
        let mut jsonl = String::new();
        for r in &self.curve {
            csv.push_str(&format!(
                "{},{},{:.3},{:.1},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.iteration,
                r.env_steps,
                r.wall_clock_s,
                r.env_steps_per_s,
                opt(r.eval.as_ref().map(|e| e.success_rate)),
                opt(r.eval.as_ref().map(|e| e.mean_return)),
                opt(r.eval.as_ref().map(|e| e.mean_length)),
                opt(r.train_success),
                opt(r.train_return),
                r.reward_mean,
                r.policy_loss,
                r.value_loss,
                r.entropy,
                r.bc_loss,
                r.bc_weight,
                r.approx_kl,
                r.clip_fraction
            ));
            jsonl.push_str(
                &serde_json::to_string(r).map_err(|e| TrainError::InvalidInput(e.to_string()))?,
            );
            jsonl.push('\n');
        }
        write_atomic(&dir.join("curve.csv"), csv.as_bytes())?;
        write_atomic(&dir.join("curve.jsonl"), jsonl.as_bytes())?;
        Ok(())
    }

    /// Roll out one iteration; returns (episodes ended, of which successful, their returns).
    fn collect(&mut self, rng: &mut ChaCha8Rng) -> Result<(usize, usize, f64)> {
        let n = self.config.num_envs;
        let steps = self.config.rollout_steps;
        let (od, ad) = (self.spec.obs_dim(), self.spec.act_dim());
        let total = n * steps;
        let b = &mut self.buf;
        b.obs.resize(total * od, 0.0);
        b.next_obs.resize(total * od, 0.0);
        b.raw_actions.resize(total * ad, 0.0);
        b.env_actions.resize(total * ad, 0.0);
        for v in [
            &mut b.log_probs,
            &mut b.values,
            &mut b.next_values,
            &mut b.env_rewards,
            &mut b.rewards,
            &mut b.advantages,
            &mut b.returns,
        ] {
            v.resize(total, 0.0);
        }
        for v in [&mut b.terminated, &mut b.ended, &mut b.successes] {
            v.resize(total, false);
        }
        let mut snap = self.ac.snapshot(&self.norm)?;
        let mut out = ActOutput::default();
        let mut trunc_rows: Vec<usize> = Vec::with_capacity(n);
        let mut trunc_obs: Vec<f32> = Vec::with_capacity(n * od);
        let mut trunc_vals: Vec<f32> = Vec::with_capacity(n);
        let (mut eps, mut succ, mut rets) = (0usize, 0usize, 0.0f64);
        let mut cut_now = vec![false; n];
        for t in 0..steps {
            let base = t * n;
            snap.act(&self.cur_obs, n, false, true, rng, &mut out)?;
            let b = &mut self.buf;
            b.obs[base * od..(base + n) * od].copy_from_slice(&self.cur_obs);
            b.raw_actions[base * ad..(base + n) * ad].copy_from_slice(&out.raw);
            b.env_actions[base * ad..(base + n) * ad].copy_from_slice(&out.env);
            b.log_probs[base..base + n].copy_from_slice(&out.log_prob);
            b.values[base..base + n].copy_from_slice(&out.value);
            let o = self.venv.step(&out.env)?;
            trunc_rows.clear();
            trunc_obs.clear();
            for e in 0..n {
                let i = base + e;
                b.env_rewards[i] = o.rewards[e];
                b.terminated[i] = o.terminated[e];
                b.ended[i] = o.terminated[e] || o.truncated[e];
                b.successes[i] = o.success[e];
                let src = if o.has_final[e] { &o.final_obs } else { &o.obs };
                b.next_obs[i * od..(i + 1) * od].copy_from_slice(&src[e * od..(e + 1) * od]);
                if o.truncated[e] && !o.terminated[e] {
                    trunc_rows.push(i);
                    trunc_obs.extend_from_slice(&o.final_obs[e * od..(e + 1) * od]);
                }
                cut_now[e] = false;
                let cut = &mut self.track.cut[e];
                if b.ended[i] {
                    *cut = 0;
                } else if *cut > 0 {
                    *cut -= 1;
                    if *cut == 0 {
                        // A truncation of our own: the env goes on from `o.obs` unless reset.
                        cut_now[e] = true;
                        b.ended[i] = true;
                        trunc_rows.push(i);
                        trunc_obs.extend_from_slice(&o.obs[e * od..(e + 1) * od]);
                    }
                }
                self.track.ret[e] += o.rewards[e] as f64;
                self.track.any_success[e] |= o.success[e];
                if b.ended[i] {
                    // A cut episode is not a finished one: not in the training statistics.
                    if !cut_now[e] {
                        eps += 1;
                        succ += self.track.any_success[e] as usize;
                        rets += self.track.ret[e];
                    }
                    self.track.ret[e] = 0.0;
                    self.track.any_success[e] = false;
                }
            }
            self.cur_obs.copy_from_slice(&o.obs);
            if cut_now.iter().any(|&c| c) {
                self.venv.reset_masked(&cut_now, None)?;
                let fresh = &self.venv.buffers().obs;
                for (e, _) in cut_now.iter().enumerate().filter(|(_, c)| **c) {
                    self.cur_obs[e * od..(e + 1) * od]
                        .copy_from_slice(&fresh[e * od..(e + 1) * od]);
                }
            }
            if !trunc_rows.is_empty() {
                // Truncation is not termination: bootstrap from the real last observation.
                trunc_vals.resize(trunc_rows.len(), 0.0);
                snap.values(&trunc_obs, trunc_rows.len(), &mut trunc_vals)?;
                for (&i, &v) in trunc_rows.iter().zip(&trunc_vals) {
                    self.buf.next_values[i] = v;
                }
            }
        }
        let mut last = vec![0.0f32; n];
        snap.values(&self.cur_obs, n, &mut last)?;
        let b = &mut self.buf;
        for t in 0..steps {
            for (e, &last_v) in last.iter().enumerate() {
                let i = t * n + e;
                if b.ended[i] {
                    continue;
                }
                b.next_values[i] = if t + 1 < steps {
                    b.values[i + n]
                } else {
                    last_v
                };
            }
        }
        Ok((eps, succ, rets))
    }

    fn relabel(&mut self) -> Result<RewardStats> {
        let (od, ad, n) = (
            self.spec.obs_dim(),
            self.spec.act_dim(),
            self.config.num_envs,
        );
        let mut rewards = std::mem::take(&mut self.buf.rewards);
        let result = relabel_with(self.reward.as_mut(), &self.buf, od, ad, n, &mut rewards);
        self.buf.rewards = rewards;
        let mut stats = result?;
        if let Some(i) = self.buf.rewards.iter().position(|r| !r.is_finite()) {
            return Err(TrainError::Diverged(format!(
                "reward `{}` gave {} for transition {i}",
                self.reward.name(),
                self.buf.rewards[i]
            )));
        }
        let gamma = self.config.ppo.gamma as f32;
        let mut terminal_value = 0.0f32;
        if self.config.absorbing.from_demos()
            && let Some(r) = self.reward.absorbing_reward(self.config.absorbing)?
        {
            if !r.is_finite() {
                return Err(TrainError::Diverged(format!(
                    "reward `{}` gave {r} for the absorbing state",
                    self.reward.name()
                )));
            }
            terminal_value = r / (1.0 - gamma);
            stats.insert("absorbing_reward".into(), r.into());
        }
        let b = &mut self.buf;
        compute_gae(
            self.config.num_envs,
            &b.rewards,
            &b.values,
            &b.next_values,
            &b.terminated,
            &b.ended,
            terminal_value,
            gamma,
            self.config.ppo.gae_lambda as f32,
            &mut b.advantages,
            &mut b.returns,
        );
        Ok(stats)
    }

    fn ppo_update(&mut self, rng: &mut ChaCha8Rng) -> Result<UpdateStats> {
        use rand::RngExt;
        let cfg = &self.config.ppo;
        // Set from the iteration on every update, so a resumed run continues the schedule.
        let lr_factor = cfg
            .lr_schedule
            .factor(self.iteration, self.config.iterations());
        self.opt_policy.lr = cfg.policy_lr * lr_factor;
        self.opt_critic.lr = cfg.critic_lr * lr_factor;
        let (od, ad) = (self.spec.obs_dim(), self.spec.act_dim());
        let total = self.buf.rewards.len();
        let mut nobs = vec![0.0f32; total * od];
        self.norm.apply(&self.buf.obs, &mut nobs);
        let mut adv = self.buf.advantages.clone();
        if cfg.normalize_advantage && total > 1 {
            let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / total as f64;
            let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / total as f64;
            let inv = 1.0 / (var.sqrt() + 1e-8);
            for a in &mut adv {
                *a = ((*a as f64 - mean) * inv) as f32;
            }
        }
        let mb = cfg.minibatch_size.min(total);
        let mut idx: Vec<usize> = (0..total).collect();
        let mut st = UpdateStats::default();
        let mut count = 0usize;
        let (mut o_b, mut a_b, mut lp_b, mut adv_b, mut ret_b) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut bc_o, mut bc_a) = (Vec::new(), Vec::new());
        // While the critic warms up the policy keeps its weights (and its Adam state).
        let warmup = self.iteration < cfg.critic_warmup_iterations as u64;
        let use_bc = !warmup && self.bc_weight > 0.0 && self.demos.is_some();
        // The update runs on plain buffers (see `backprop`); the candle variables get the
        // new weights once, at the end.
        let (actor_sizes, critic_sizes) = (self.ac.actor_sizes(), self.ac.critic_sizes());
        let mut ap = self.opt_policy.values()?;
        let mut cp = self.opt_critic.values()?;
        let mut ga: Vec<Vec<f32>> = ap.iter().map(|v| vec![0.0; v.len()]).collect();
        let mut gc: Vec<Vec<f32>> = cp.iter().map(|v| vec![0.0; v.len()]).collect();
        let mut ws = backprop::Workspace::default();
        let weights = backprop::LossWeights {
            clip: cfg.clip as f32,
            dual_clip: cfg.dual_clip.map_or(f32::INFINITY, |c| c as f32),
            value_coef: cfg.value_coef as f32,
            entropy_coef: cfg.entropy_coef as f32,
            bound_coef: cfg.bound_coef as f32,
        };
        'epochs: for _ in 0..cfg.epochs {
            for i in (1..total).rev() {
                let j = rng.random_range(0..=i);
                idx.swap(i, j);
            }
            let mut epoch_kl = 0.0;
            let mut epoch_n = 0usize;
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
                    o_b.extend_from_slice(&nobs[i * od..(i + 1) * od]);
                    a_b.extend_from_slice(&self.buf.raw_actions[i * ad..(i + 1) * ad]);
                    lp_b.push(self.buf.log_probs[i]);
                    adv_b.push(adv[i]);
                    ret_b.push(self.buf.returns[i]);
                }
                let bc = match (&self.demos, use_bc) {
                    (Some(demos), true) => {
                        demos.sample_into(
                            self.config.bc.batch_size,
                            rng,
                            &self.norm,
                            &mut bc_o,
                            &mut bc_a,
                        );
                        Some(backprop::BcBatch {
                            obs: &bc_o,
                            actions: &bc_a,
                            weight: self.bc_weight,
                        })
                    }
                    _ => None,
                };
                // `ppo_grads` overwrites `ga` and `gc`: no zeroing.
                let nets = backprop::Nets {
                    kind: self.ac.kind(),
                    actor_sizes: &actor_sizes,
                    actor: &ap,
                    critic_sizes: &critic_sizes,
                    critic: &cp,
                };
                let batch = backprop::PpoBatch {
                    obs: &o_b,
                    actions: &a_b,
                    old_log_prob: &lp_b,
                    advantages: &adv_b,
                    returns: &ret_b,
                };
                let mbs = backprop::ppo_grads(
                    &nets,
                    &batch,
                    bc.as_ref(),
                    weights,
                    &mut ws,
                    &mut ga,
                    &mut gc,
                )?;
                if !mbs.loss.is_finite() {
                    return Err(TrainError::Diverged(format!("PPO loss is {}", mbs.loss)));
                }
                if let Some(target) = cfg.target_kl
                    && cfg.kl_stop == KlStop::Minibatch
                    && mbs.approx_kl > 1.5 * target
                {
                    break 'epochs;
                }
                // The two optimisers touch disjoint buffers: one thread each.
                let (opt_p, opt_c) = (&mut self.opt_policy, &mut self.opt_critic);
                let (np, nc) = mpg_reward::grad::join_flushed(
                    || {
                        if warmup {
                            Ok(0.0)
                        } else {
                            opt_p.step_buffers(&mut ap, &ga, cfg.max_grad_norm)
                        }
                    },
                    || opt_c.step_buffers(&mut cp, &gc, cfg.max_grad_norm),
                );
                st.grad_norm_policy += np?;
                st.grad_norm_critic += nc?;
                st.policy_loss += mbs.policy_loss;
                st.value_loss += mbs.value_loss;
                st.entropy += mbs.entropy;
                st.bc_loss += mbs.bc_loss;
                st.bound_loss += mbs.bound_loss;
                st.approx_kl += mbs.approx_kl;
                st.clip_fraction += mbs.clip_fraction;
                epoch_kl += mbs.approx_kl;
                epoch_n += 1;
                count += 1;
            }
            if let Some(target) = cfg.target_kl
                && cfg.kl_stop == KlStop::Epoch
                && epoch_n > 0
                && epoch_kl / epoch_n as f64 > 1.5 * target
            {
                break 'epochs;
            }
        }
        self.opt_policy.store(&ap)?;
        self.opt_critic.store(&cp)?;
        let c = count.max(1) as f64;
        for v in [
            &mut st.policy_loss,
            &mut st.value_loss,
            &mut st.entropy,
            &mut st.bc_loss,
            &mut st.bound_loss,
            &mut st.approx_kl,
            &mut st.clip_fraction,
            &mut st.grad_norm_policy,
            &mut st.grad_norm_critic,
        ] {
            *v /= c;
        }
        Ok(st)
    }
}

fn transitions(b: &Rollout, obs_dim: usize, act_dim: usize, num_envs: usize) -> Transitions<'_> {
    Transitions {
        len: b.env_rewards.len(),
        obs_dim,
        act_dim,
        num_envs,
        obs: &b.obs,
        actions: &b.env_actions,
        next_obs: &b.next_obs,
        dones: &b.ended,
        terminated: &b.terminated,
        env_rewards: &b.env_rewards,
        successes: &b.successes,
    }
}

/// Run `f` on one of rayon's worker threads. The updates split their work with
/// `rayon::join`, which from any other thread sends both halves to the pool and sleeps until
/// they are done (two wake-ups per join); from a worker it runs one half itself and offers the
/// other.
fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::scope(|_| f())
    }
}

fn relabel_with(
    reward: &mut dyn RewardSource,
    b: &Rollout,
    od: usize,
    ad: usize,
    n: usize,
    out: &mut [f32],
) -> Result<RewardStats> {
    let tr = transitions(b, od, ad, n);
    reward.observe(&tr)?;
    let mut stats = reward.update()?;
    let t = std::time::Instant::now();
    reward.relabel(&tr, out)?;
    // Beside the update's own disc/prox seconds, so a curve row shows where the step went.
    stats.insert("score_seconds".into(), t.elapsed().as_secs_f64().into());
    Ok(stats)
}

/// The tensors of a safetensors file (as written by [`safetensors_bytes`]); a missing or
/// malformed file is an error naming it.
pub(crate) fn read_safetensors(
    path: &Path,
    device: &candle_core::Device,
) -> Result<std::collections::HashMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    candle_core::safetensors::load_buffer(&bytes, device)
        .map_err(|e| TrainError::format(path, e.to_string()))
}

fn safetensors_bytes(named: &[(String, Tensor)]) -> Result<Vec<u8>> {
    let mut views = Vec::with_capacity(named.len());
    for (name, t) in named {
        let data: Vec<f32> = t.flatten_all()?.to_vec1::<f32>()?;
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        views.push((name.clone(), t.dims().to_vec(), bytes));
    }
    let tensors: Vec<(String, safetensors::tensor::TensorView<'_>)> = views
        .iter()
        .map(|(n, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.clone(), v))
                .map_err(|e| TrainError::InvalidInput(format!("safetensors: {e}")))
        })
        .collect::<Result<_>>()?;
    safetensors::serialize(tensors, None)
        .map_err(|e| TrainError::InvalidInput(format!("safetensors: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::EnvReward;

    /// Policy steps (Adam's count) of one grid iteration: 64 transitions in minibatches of
    /// 16, 5 epochs, so 20 unless a KL check ends the update.
    fn policy_steps(ppo_extra: &str) -> u64 {
        let json = format!(
            r#"{{"total_env_steps": 64, "num_envs": 4, "rollout_steps": 16,
                 "eval": {{"episodes": 1, "final_episodes": 1}},
                 "ppo": {{"minibatch_size": 16, "epochs": 5 {ppo_extra}}}}}"#
        );
        let mut t = Trainer::new(
            TrainConfig::from_json(&json).unwrap(),
            "MPG-GridCorners-BottomLeft-v0",
            &EnvOptions::default(),
            None,
            Box::new(EnvReward::new()),
        )
        .unwrap();
        t.run(&mut |_| {}).unwrap();
        t.opt_policy.t
    }

    #[test]
    fn target_kl_is_checked_where_configured() {
        assert_eq!(policy_steps(""), 20);
        // Any step moves the policy by more than this: the epoch check ends the update after
        // its first epoch, the minibatch check within it (before the first step whose
        // minibatch sees a moved policy, or before any if rounding alone exceeds it).
        let tiny = r#", "target_kl": 1e-9"#;
        assert_eq!(policy_steps(tiny), 4);
        let per_minibatch = policy_steps(&format!(r#"{tiny}, "kl_stop": "minibatch""#));
        assert!(per_minibatch < 4, "{per_minibatch} steps");
    }
}
