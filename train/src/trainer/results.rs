//! What a run reports: a [`CurveRow`] per iteration, the session's [`LoopTime`], the final
//! [`TrainResult`], and the learning-curve files they are written to.

use serde::{Deserialize, Serialize};

use super::Trainer;
use crate::bc::BcStats;
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::eval::EvalStats;
use crate::reward::RewardStats;
use mpg_envs::EnvOptions;
use mpg_envs::dataset::write_atomic;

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
    pub(super) fn add(&mut self, row: &CurveRow) {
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
    /// The commit the program that finished the run was built from
    /// ([`crate::build_commit`]), when it recorded one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub commit: Option<String>,
}

impl Trainer {
    /// Write `curve.csv` (fixed columns) and `curve.jsonl` (every field).
    pub(super) fn write_curve(&self) -> Result<()> {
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
}
