//! The [`Trainer`]: BC pretraining, then Algorithm 1's loop — roll out, `observe`, `update`
//! and `relabel` the reward, PPO with the auxiliary BC loss — with evaluation, learning
//! curves, checkpoints and resumption.
//!
//! By concern: `rollout` collects an iteration's transitions and relabels their rewards,
//! `ppo` updates the actor-critic on them, `run_loop` drives the iterations and the final
//! evaluation, `checkpoint` saves and restores a run, and `results` holds what a run
//! reports (curve rows, loop time, the result) and writes the curve files.

mod checkpoint;
mod ppo;
mod results;
mod rollout;
mod run_loop;

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::bc::{self, BcStats, Demos};
use crate::config::{ObsNorm, TrainConfig};
use crate::error::Result;
use crate::eval::{EvalStats, Evaluator};
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActorCritic, PolicySnapshot};
use crate::reward::RewardSource;
use mpg_envs::dataset::Dataset;
use mpg_envs::{AutoReset, EnvOptions, EnvSpec, VecEnv, VecEnvConfig};
use mpg_nn::fp::flush_subnormals;

pub(crate) use ppo::{UpdateStats, loss_weights, standardize};
pub use results::{CurveRow, LoopTime, TrainResult};
use rollout::{EpisodeTrack, Rollout};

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
    /// The averaged actor weights of [`TrainConfig::policy_average`] (laid out as
    /// [`ActorCritic::actor_params`]), once the first PPO update has run.
    avg: Option<Vec<Vec<f32>>>,
}

pub(crate) fn mix(a: u64, b: u64) -> u64 {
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
        let opt_policy = Adam::new(ac.actor_shapes(), config.ppo.policy_lr);
        let opt_critic = Adam::new(ac.critic_shapes(), config.ppo.critic_lr);
        let mut norm = ObsNormalizer::new(config.obs_norm, &spec.observation_space)?
            .with_std_floor(config.obs_std_floor)?;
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
        let mut ac = self.ac.clone();
        if let Some(avg) = &self.avg {
            ac.params_mut().0.clone_from_slice(avg);
        }
        ac.into_snapshot(&self.norm)
    }

    /// The actor weights the run evaluates and saves (see [`Trainer::policy`]).
    fn evaluated_actor(&self) -> &[Vec<f32>] {
        self.avg.as_deref().unwrap_or(self.ac.actor_params())
    }

    /// Fold the latest actor weights into the average.
    fn update_average(&mut self) -> Result<()> {
        let a = self.config.policy_average;
        if a == 0.0 {
            return Ok(());
        }
        let latest = self.ac.actor_params();
        match &mut self.avg {
            None => self.avg = Some(latest.to_vec()),
            Some(avg) => {
                for (m, w) in avg.iter_mut().zip(latest) {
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
            bc::pretrain(&mut self.ac, demos, &self.norm, &self.config.bc, &mut rng)
        })?;
        self.bc_stats = Some(stats.clone());
        self.pretrained = true;
        Ok(Some(stats))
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
