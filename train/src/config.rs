//! The training configuration: one serde struct with embedded defaults.
//!
//! Every field has a default, so `{}` is a valid config, and unknown fields are rejected so a
//! typo never silently falls back to a default. Defaults follow the paper's appendix (PPO clip
//! 0.2, minibatch 128, policy lr 3e-4, 2×256 relu policy and critic) and, where the paper is
//! silent, the code base it names (youngwoon/robot-learning: γ 0.99, GAE λ 0.95, 5 PPO epochs,
//! value coefficient 0.5, entropy coefficient 1e-4, BC learning rate 1e-3, advantage
//! normalisation).

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// How observations are scaled before they enter the policy and the critic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsNorm {
    /// Raw observations.
    None,
    /// Map the observation space's (finite) box to `[-1, 1]` per element. Fixed, so a
    /// BC-initialised policy sees the same inputs during PPO as during pretraining, and there
    /// is no statistic to drift or to checkpoint. The default.
    #[default]
    Bounds,
    /// Running mean and standard deviation (initialised from the demos, updated after every
    /// rollout, clipped to ±5 standard deviations as in robot-learning).
    Running,
    /// The target demos' mean and standard deviation, fixed after they are computed (as
    /// `bounds`, the BC-initialised policy keeps its inputs during PPO); elements constant in
    /// the demos pass through centred.
    Demos,
}

/// Which steps of an episode count for its success.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SuccessCriterion {
    /// Solved at any step (Meta-World's protocol: the first step with `success == 1`).
    #[default]
    Any,
    /// Solved at the last step of the episode.
    Final,
}

/// The value of the state an episode reaches when it *terminates* (not when it is truncated:
/// a truncated episode bootstraps from its last observation's value).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Absorbing {
    /// 0: nothing follows a termination, the usual RL convention. Right for the env's own
    /// reward; for a learned reward that is positive everywhere (MPG's `d`, GAIL's
    /// `−ln(1 − D)`) it makes every termination the worst outcome, so an agent learns to
    /// avoid the very end the demos reach (the survival bias of Kostrikov et al., 2019).
    #[default]
    Zero,
    /// The demos' own end: every target demo ends in the termination, so the absorbing
    /// state is one the expert stays in, and it is worth what staying in the expert's
    /// states earns under the learned reward, `r / (1 − γ)` with `r` the mean of
    /// `R(s, a, s)` over the target demos' `(s, a)` (the shaping term of a stationary step
    /// is 0), recomputed after every reward update. The reward sources that are not learned
    /// from demos (the env's reward) keep 0. DAC (Kostrikov et al., 2019) learns this
    /// value with an absorbing-state input to the discriminator; this takes the value the
    /// learned reward gives the expert's states instead, with no new input.
    Expert,
    /// As `Expert` with `r` the *largest* `R(s, a, s)` over the target demos: ending is
    /// then worth at least as much as staying forever in any one of the expert's states.
    /// With the mean, a policy that circles through the demos' best-scored stretch earns
    /// more than one that finishes whenever the reward near the goal is below its mean (on
    /// Maze2D the learned `d` fell to 0.2–0.4 over the demos' last steps against a mean of
    /// 0.5–0.6, and policies that reached the ball at first learned to shuttle along a
    /// corridor instead). Measured there it does not help (docs/RESULTS.md, "Why the
    /// defaults are what they are").
    ExpertBest,
}

impl Absorbing {
    /// Whether the value comes from the learned reward on the demos (`r / (1 − γ)`).
    pub fn from_demos(self) -> bool {
        matches!(self, Absorbing::Expert | Absorbing::ExpertBest)
    }
}

/// The loss of BC pretraining for Box actions (Discrete actions always use cross-entropy).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BcLoss {
    /// `‖a − μ(s)‖²`, the paper's Eq. 4; leaves the log-std as it is.
    #[default]
    Mse,
    /// Negative Gaussian log-likelihood of the demo action; also fits the log-std.
    Nll,
}

/// How PPO's learning rates change over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// `policy_lr` and `critic_lr` throughout (robot-learning, stable-baselines3).
    #[default]
    Constant,
    /// Linear decay towards 0: update `i` of `n` runs at `lr · (1 − i/n)` (CleanRL's
    /// `anneal_lr`, the PPO paper's Atari setting).
    Linear,
}

impl LrSchedule {
    /// The factor on the learning rates of update `iteration` (0-based) of `iterations`.
    pub fn factor(self, iteration: u64, iterations: u64) -> f64 {
        match self {
            LrSchedule::Constant => 1.0,
            LrSchedule::Linear if iterations == 0 => 1.0,
            LrSchedule::Linear => 1.0 - iteration.min(iterations) as f64 / iterations as f64,
        }
    }
}

/// Where [`PpoConfig::target_kl`] is checked.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KlStop {
    /// After each epoch, on the mean approximate KL of its minibatches.
    #[default]
    Epoch,
    /// Before each minibatch's step, on that minibatch's approximate KL; the update ends
    /// without the step (stable-baselines3's `target_kl`). Catches a policy that moves far
    /// within the first epoch, which the epoch check lets through.
    Minibatch,
}

/// PPO's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Discount factor γ.
    pub gamma: f64,
    /// GAE λ.
    pub gae_lambda: f64,
    /// Clip range of the probability ratio.
    pub clip: f64,
    /// Dual-clip PPO (Ye et al., 2020): for a negative advantage `A` the surrogate is
    /// bounded below by `c·A`, so a sample whose ratio is past `c` adds no gradient; `null`
    /// (the default) for PPO's surrogate alone. Must be above `1 + clip`; the authors use 3.
    pub dual_clip: Option<f64>,
    /// Passes over each rollout.
    pub epochs: usize,
    /// Minibatch size.
    pub minibatch_size: usize,
    /// Adam learning rate of the policy.
    pub policy_lr: f64,
    /// Adam learning rate of the critic.
    pub critic_lr: f64,
    /// How both learning rates change over the run.
    pub lr_schedule: LrSchedule,
    /// Weight of the value loss.
    pub value_coef: f64,
    /// Weight of the entropy bonus.
    pub entropy_coef: f64,
    /// Clip the global gradient norm of each network to this; `null` for no clipping.
    pub max_grad_norm: Option<f64>,
    /// Normalise advantages over each rollout.
    pub normalize_advantage: bool,
    /// Stop an update's epochs early once the approximate KL exceeds 1.5 times this.
    pub target_kl: Option<f64>,
    /// Where `target_kl` is checked.
    pub kl_stop: KlStop,
    /// Initial standard deviation of the Gaussian policy (Box actions), in action units.
    pub init_std: f64,
    /// The first PPO iterations of a run, which fit only the critic and leave the policy as
    /// BC left it (0): a fresh critic's advantages are noise, and normalised noise moves a
    /// good BC start as far as a real signal would.
    pub critic_warmup_iterations: usize,
    /// Weight of a penalty `Σ (μ − clamp(μ, low, high))²` on the Gaussian means that leave
    /// the action bounds, averaged over the minibatch (rl_games' bounds loss; 0: off). The
    /// env clips every action, so a mean past a bound turns all of its exploration noise
    /// into one action and gets a gradient of noise: on Maze2D a policy pushing into a wall
    /// drifted to means of 4–5 (20 standard deviations past the bound) and never tried
    /// another direction there. 1 is the default for what it did to MPG on Maze2D and
    /// DoorLock (docs/RESULTS.md, "Why the defaults are what they are").
    pub bound_coef: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            dual_clip: None,
            epochs: 5,
            minibatch_size: 128,
            policy_lr: 3e-4,
            critic_lr: 3e-4,
            lr_schedule: LrSchedule::Constant,
            value_coef: 0.5,
            entropy_coef: 1e-4,
            max_grad_norm: Some(0.5),
            normalize_advantage: true,
            target_kl: None,
            kl_stop: KlStop::Epoch,
            // robot-learning's `target_init_std`.
            init_std: 0.5,
            critic_warmup_iterations: 0,
            bound_coef: 1.0,
        }
    }
}

/// Behaviour cloning: pretraining and the auxiliary loss during PPO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Gradient steps of BC pretraining on the target demos (0: no pretraining).
    pub pretrain_steps: usize,
    /// Adam learning rate of pretraining.
    pub lr: f64,
    /// Minibatch size of pretraining and of the auxiliary loss.
    pub batch_size: usize,
    /// Pretraining loss for Box actions.
    pub loss: BcLoss,
    /// Initial weight of the auxiliary BC loss (Eq. 4) in the PPO loss (0: off).
    pub aux_weight: f64,
    /// The auxiliary weight is multiplied by this after every PPO iteration. The paper gives
    /// no schedule; a geometric decay (as in DAPG) lets RL take over once the reward is learned.
    pub aux_decay: f64,
    /// Lower bound of the decayed auxiliary weight.
    pub aux_min_weight: f64,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            pretrain_steps: 2000,
            lr: 1e-3,
            batch_size: 128,
            loss: BcLoss::Mse,
            aux_weight: 1.0,
            aux_decay: 0.99,
            aux_min_weight: 0.0,
        }
    }
}

/// Evaluation on held-out seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Episodes per evaluation.
    pub episodes: usize,
    /// Episodes of the final evaluation, the run's result (0: the curve's last evaluation).
    /// Its seeds start at `seed` too, so its first `episodes` are the curve's last point's.
    /// Ten episodes are too few for a result: on Maze2D one evaluation of 10 swings by
    /// tens of points from one iteration to the next.
    pub final_episodes: usize,
    /// Evaluate every this many PPO iterations (and always after the last).
    pub every_iterations: usize,
    /// First evaluation seed; far from training seeds so the two never meet.
    pub seed: u64,
    /// What counts as a successful episode.
    pub success: SuccessCriterion,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 20,
            final_episodes: 50,
            every_iterations: 5,
            seed: EVAL_SEED,
            success: SuccessCriterion::Any,
        }
    }
}

/// The first held-out evaluation seed: training envs are seeded from `config.seed` upwards,
/// so evaluation starts a billion seeds away.
pub const EVAL_SEED: u64 = 1_000_000_000;

/// Everything a training run needs besides the env, the demos and the reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of the networks, the action noise and the training envs.
    pub seed: u64,
    /// Budget of environment steps (rounded up to whole iterations).
    pub total_env_steps: u64,
    /// Parallel training envs.
    pub num_envs: usize,
    /// Steps per env per iteration; one iteration collects `num_envs × rollout_steps`.
    pub rollout_steps: usize,
    /// VecEnv worker threads (0: one per core).
    pub env_threads: usize,
    /// Hidden layers of the policy (relu).
    pub policy_hidden: Vec<usize>,
    /// Hidden layers of the critic (relu).
    pub critic_hidden: Vec<usize>,
    /// Observation scaling.
    pub obs_norm: ObsNorm,
    /// For `obs_norm` `demos` and `running`: the floor of the standard deviation, in
    /// observation units (each element is divided by `sqrt(var + floor²)`).
    pub obs_std_floor: f64,
    /// PPO.
    pub ppo: PpoConfig,
    /// Behaviour cloning.
    pub bc: BcConfig,
    /// Evaluation.
    pub eval: EvalConfig,
    /// Write a checkpoint every this many iterations (0: only at the end), when the trainer
    /// has an output directory.
    pub checkpoint_every: usize,
    /// Cut each env's first episode of a session short, env `i` of `n` after
    /// `horizon · i / n` steps (a truncation, bootstrapped), so the envs' episodes stop
    /// starting together. Without it every env of a fixed-horizon family resets on the same
    /// step for the whole run, and each rollout holds one window of the episode (with
    /// Maze2D's 1 024-step rollouts and 1 500-step horizon, one iteration sees mostly
    /// starts, the next mostly ends). Off by default: on Maze2D it made MPG and GAIL worse
    /// (docs/RESULTS.md, "Why the defaults are what they are").
    pub stagger_episodes: bool,
    /// Evaluate and save an exponential moving average of the policy's weights instead of
    /// the latest ones: after each PPO update, `avg ← a·avg + (1 − a)·weights`, starting
    /// from the weights BC left (0: off, the latest weights). Training rollouts always use
    /// the latest weights. Weight averaging along the RL trajectory (Nikishin et al., 2018)
    /// smooths out single updates that move a policy far.
    pub policy_average: f64,
    /// The value of the state after a termination (see [`Absorbing`]).
    pub absorbing: Absorbing,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            total_env_steps: 200_000,
            num_envs: 8,
            rollout_steps: 256,
            env_threads: 0,
            policy_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            obs_norm: ObsNorm::Bounds,
            obs_std_floor: 1e-4,
            ppo: PpoConfig::default(),
            bc: BcConfig::default(),
            eval: EvalConfig::default(),
            checkpoint_every: 10,
            stagger_episodes: false,
            policy_average: 0.0,
            absorbing: Absorbing::Zero,
        }
    }
}

impl TrainConfig {
    /// Parse a config from JSON (missing fields take their defaults; unknown fields are an
    /// error); an empty string means the defaults. The result is validated.
    ///
    /// ```
    /// let c = mpg_train::TrainConfig::from_json(r#"{"num_envs": 4, "ppo": {"epochs": 3}}"#).unwrap();
    /// assert_eq!((c.num_envs, c.ppo.epochs, c.ppo.clip), (4, 3, 0.2));
    /// assert!(mpg_train::TrainConfig::from_json(r#"{"ppo": {"epoch": 3}}"#).is_err());
    /// ```
    pub fn from_json(s: &str) -> Result<Self> {
        let c: TrainConfig = if s.trim().is_empty() {
            TrainConfig::default()
        } else {
            serde_json::from_str(s).map_err(|e| TrainError::Config(e.to_string()))?
        };
        c.validate()?;
        Ok(c)
    }

    /// The config as JSON (for result files and checkpoints).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// Steps collected per iteration.
    pub fn steps_per_iteration(&self) -> usize {
        self.num_envs * self.rollout_steps
    }

    /// Iterations needed for the budget.
    pub fn iterations(&self) -> u64 {
        self.total_env_steps
            .div_ceil(self.steps_per_iteration().max(1) as u64)
    }

    /// Check that every value is usable.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.num_envs == 0 || self.num_envs > 4096 {
            return bad(format!(
                "num_envs must be in 1..=4096, got {}",
                self.num_envs
            ));
        }
        if self.rollout_steps == 0 {
            return bad("rollout_steps must be at least 1".into());
        }
        for (name, h) in [
            ("policy_hidden", &self.policy_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if h.iter().any(|&w| w == 0 || w > 8192) {
                return bad(format!("{name} widths must be in 1..=8192, got {h:?}"));
            }
        }
        let p = &self.ppo;
        let unit = |name: &str, v: f64| -> Result<()> {
            if !(0.0..=1.0).contains(&v) {
                return Err(TrainError::Config(format!(
                    "{name} must be in [0, 1], got {v}"
                )));
            }
            Ok(())
        };
        unit("ppo.gamma", p.gamma)?;
        if self.absorbing.from_demos() && p.gamma >= 1.0 {
            return bad(
                "absorbing `expert` and `expert_best` are worth r / (1 − γ): they need \
                 ppo.gamma < 1"
                    .into(),
            );
        }
        unit("ppo.gae_lambda", p.gae_lambda)?;
        unit("bc.aux_decay", self.bc.aux_decay)?;
        let positive = |name: &str, v: f64| -> Result<()> {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrainError::Config(format!(
                    "{name} must be positive and finite, got {v}"
                )));
            }
            Ok(())
        };
        positive("ppo.clip", p.clip)?;
        positive("ppo.policy_lr", p.policy_lr)?;
        positive("ppo.critic_lr", p.critic_lr)?;
        positive("ppo.init_std", p.init_std)?;
        positive("bc.lr", self.bc.lr)?;
        if let Some(c) = p.dual_clip
            && !(c.is_finite() && c > 1.0 + p.clip)
        {
            return bad(format!(
                "ppo.dual_clip must be finite and above 1 + ppo.clip, got {c}"
            ));
        }
        if !(p.bound_coef.is_finite() && p.bound_coef >= 0.0) {
            return bad(format!(
                "ppo.bound_coef must be finite and non-negative, got {}",
                p.bound_coef
            ));
        }
        if let Some(g) = p.max_grad_norm {
            positive("ppo.max_grad_norm", g)?;
        }
        if let Some(k) = p.target_kl {
            positive("ppo.target_kl", k)?;
        }
        let nonneg = |name: &str, v: f64| -> Result<()> {
            if !(v.is_finite() && v >= 0.0) {
                return Err(TrainError::Config(format!(
                    "{name} must be non-negative and finite, got {v}"
                )));
            }
            Ok(())
        };
        nonneg("ppo.value_coef", p.value_coef)?;
        nonneg("ppo.entropy_coef", p.entropy_coef)?;
        nonneg("bc.aux_weight", self.bc.aux_weight)?;
        nonneg("bc.aux_min_weight", self.bc.aux_min_weight)?;
        if p.epochs == 0 || p.minibatch_size == 0 || self.bc.batch_size == 0 {
            return bad(
                "ppo.epochs, ppo.minibatch_size and bc.batch_size must be at least 1".into(),
            );
        }
        if self.eval.every_iterations == 0 {
            return bad("eval.every_iterations must be at least 1".into());
        }
        // 1 would never leave the BC weights.
        if !(0.0..1.0).contains(&self.policy_average) {
            return bad(format!(
                "policy_average must be in [0, 1), got {}",
                self.policy_average
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_validate() {
        let c = TrainConfig::default();
        c.validate().unwrap();
        let back = TrainConfig::from_json(&c.to_json().to_string()).unwrap();
        assert_eq!(back, c);
        assert_eq!(TrainConfig::from_json("").unwrap(), c);
        assert_eq!(TrainConfig::from_json("{}").unwrap(), c);
    }

    #[test]
    fn bad_values_are_rejected() {
        for s in [
            r#"{"num_envs": 0}"#,
            r#"{"ppo": {"gamma": 1.5}}"#,
            r#"{"ppo": {"clip": -0.1}}"#,
            r#"{"bc": {"batch_size": 0}}"#,
            r#"{"obs_norm": "whiten"}"#,
            r#"{"policy_average": 1.0}"#,
            r#"{"ppo": {"bound_coef": -1.0}}"#,
            r#"{"ppo": {"dual_clip": 1.1}}"#,
            r#"{"unknown": 1}"#,
        ] {
            assert!(TrainConfig::from_json(s).is_err(), "{s}");
        }
    }

    #[test]
    fn linear_schedule_decays_to_zero_from_the_configured_rate() {
        let c = TrainConfig::from_json(r#"{"ppo": {"lr_schedule": "linear"}}"#).unwrap();
        let f = |i| c.ppo.lr_schedule.factor(i, 4);
        assert_eq!((f(0), f(1), f(3), f(4), f(9)), (1.0, 0.75, 0.25, 0.0, 0.0));
        assert_eq!(LrSchedule::Constant.factor(3, 4), 1.0);
        assert!(TrainConfig::from_json(r#"{"ppo": {"lr_schedule": "cosine"}}"#).is_err());
    }
}
