//! Where the trainer's rewards come from: the [`RewardSource`] trait and [`EnvReward`].
//!
//! The trainer is written against this trait alone, so the env's own reward, the MPG reward
//! and every baseline reward plug into the same loop (Algorithm 1: roll out → `observe` →
//! `update` → `relabel` → PPO).

use std::path::Path;

use crate::error::{Result, TrainError};

/// One batch of policy transitions, time-major (`index = t · num_envs + env`), with raw
/// (unnormalised) observations.
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    /// Number of transitions.
    pub len: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width (1 for Discrete: the index as a float).
    pub act_dim: usize,
    /// Parallel envs the batch was collected from (rows of one time step are adjacent).
    pub num_envs: usize,
    /// `len × obs_dim`: s_t.
    pub obs: &'a [f32],
    /// `len × act_dim`: a_t as the env executed it (clipped to the bounds for Box).
    pub actions: &'a [f32],
    /// `len × obs_dim`: s_{t+1}; at an episode end, the episode's real last observation (not
    /// the first observation of the next episode).
    pub next_obs: &'a [f32],
    /// `len`: the episode ended at this step (terminated or truncated), imitation's `done`.
    pub dones: &'a [bool],
    /// `len`: the episode ended inside the MDP (s_{t+1} is terminal).
    pub terminated: &'a [bool],
    /// `len`: the env's own reward.
    pub env_rewards: &'a [f32],
    /// `len`: the env's success flag after the step.
    pub successes: &'a [bool],
}

impl Transitions<'_> {
    /// Check that every buffer has the length its shape implies.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("obs", self.obs.len(), self.len * self.obs_dim),
            ("actions", self.actions.len(), self.len * self.act_dim),
            ("next_obs", self.next_obs.len(), self.len * self.obs_dim),
            ("dones", self.dones.len(), self.len),
            ("terminated", self.terminated.len(), self.len),
            ("env_rewards", self.env_rewards.len(), self.len),
            ("successes", self.successes.len(), self.len),
        ];
        for (what, got, want) in checks {
            if got != want {
                return Err(TrainError::InvalidInput(format!(
                    "transitions: `{what}` has {got} values, expected {want}"
                )));
            }
        }
        Ok(())
    }
}

/// Statistics a reward source reports after an update (losses, accuracies, buffer sizes),
/// as a JSON object so every reward can report what it has.
pub type RewardStats = serde_json::Map<String, serde_json::Value>;

/// A reward for the policy, possibly learned online from the policy's own transitions.
pub trait RewardSource: Send {
    /// A short name for results and logs (`env`, `mpg`, `gail`, ...).
    fn name(&self) -> &str;
    /// Take in freshly collected policy transitions (replay and proximity buffers).
    fn observe(&mut self, batch: &Transitions<'_>) -> Result<()>;
    /// Train the reward model on what it has observed; called once per iteration, after
    /// `observe` and before `relabel`.
    fn update(&mut self) -> Result<RewardStats>;
    /// Write one reward per transition into `out` (`batch.len` values).
    fn relabel(&mut self, batch: &Transitions<'_>, out: &mut [f32]) -> Result<()>;
    /// The reward per step of staying in the expert's states, `r` of `kind` (one of
    /// [`crate::Absorbing::from_demos`]), under the reward as it is now; `None` (the
    /// default) for a reward that is not learned from demos, whose terminations keep the
    /// value 0.
    fn absorbing_reward(&mut self, _kind: crate::Absorbing) -> Result<Option<f32>> {
        Ok(None)
    }
    /// What the reward knows, measured against ground truth ([`crate::diagnostics`]), for
    /// `batch`, the rollout last given to [`RewardSource::relabel`]; called at evaluation
    /// iterations. It only reads the reward. The default (a reward with nothing learned to
    /// probe) reports nothing.
    fn diagnose(&mut self, _batch: &Transitions<'_>) -> Result<RewardStats> {
        Ok(RewardStats::new())
    }
    /// Save the reward's learned state into `dir` (created by the caller) for resuming.
    fn save(&self, dir: &Path) -> Result<()>;
    /// Restore the state written by [`RewardSource::save`].
    fn load(&mut self, dir: &Path) -> Result<()>;
}

/// The environment's own reward: RL with the true (sparse) task reward. Stateless.
#[derive(Debug, Clone)]
pub struct EnvReward {
    /// Multiply the env reward by this (1 = unchanged).
    pub scale: f32,
}

impl EnvReward {
    /// The env reward, unscaled.
    pub fn new() -> Self {
        EnvReward { scale: 1.0 }
    }
}

impl Default for EnvReward {
    fn default() -> Self {
        EnvReward::new()
    }
}

impl RewardSource for EnvReward {
    fn name(&self) -> &str {
        "env"
    }

    fn observe(&mut self, batch: &Transitions<'_>) -> Result<()> {
        batch.validate()
    }

    fn update(&mut self) -> Result<RewardStats> {
        Ok(RewardStats::new())
    }

    fn relabel(&mut self, batch: &Transitions<'_>, out: &mut [f32]) -> Result<()> {
        batch.validate()?;
        if out.len() != batch.len {
            return Err(TrainError::InvalidInput(format!(
                "relabel: {} outputs for {} transitions",
                out.len(),
                batch.len
            )));
        }
        for (o, &r) in out.iter_mut().zip(batch.env_rewards) {
            *o = r * self.scale;
        }
        Ok(())
    }

    fn save(&self, _dir: &Path) -> Result<()> {
        // Nothing is learned, so there is nothing to save.
        Ok(())
    }

    fn load(&mut self, _dir: &Path) -> Result<()> {
        Ok(())
    }
}
