//! Policies written by [`Trainer::save_policy`](crate::Trainer::save_policy), read back to
//! evaluate or watch them (`mpg eval --policy runs/x/policy.safetensors`) without the trainer.
//!
//! A saved policy is two files with one stem: `stem.safetensors` (the actor-critic's weights)
//! and `stem.json` (the env it trained on, its options, the layer sizes, the observation
//! scaling and the action space). Both are checked against each other on load, so a
//! truncated or mismatched pair is an error, not a policy that acts on garbage.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use mpg_envs::{EnvOptions, EnvSpec, Space};

use crate::normalize::ObsNormalizer;
use crate::policy::{ActOutput, ActorCritic, PolicySnapshot};
use crate::{Result, TrainConfig, TrainError};

/// A saved policy's action space against its env's: a mismatch is an error naming the
/// file (`meta_path`), the env and both spaces.
pub(crate) fn check_action_space(
    meta_path: &Path,
    env: &str,
    saved: &Space,
    spec: &EnvSpec,
) -> Result<()> {
    if *saved != spec.action_space {
        return Err(TrainError::format(
            meta_path,
            format!(
                "saved for the action space {saved:?}, but `{env}` has {:?}",
                spec.action_space
            ),
        ));
    }
    Ok(())
}

/// The JSON half of a saved policy.
#[derive(Debug, Clone, Deserialize)]
struct Meta {
    env: String,
    options: EnvOptions,
    policy_hidden: Vec<usize>,
    critic_hidden: Vec<usize>,
    norm: ObsNormalizer,
    action_space: Space,
}

/// A saved policy, ready to act one observation at a time as an [`mpg_envs::Policy`].
///
/// By default it acts deterministically (the Gaussian's mean, clipped, or the most likely
/// choice), as the trainer's evaluation does; [`SavedPolicy::sampling`] makes it sample,
/// seeded by [`mpg_envs::Policy::reset`].
#[derive(Debug, Clone)]
pub struct SavedPolicy {
    env: String,
    options: EnvOptions,
    spec: EnvSpec,
    snapshot: PolicySnapshot,
    deterministic: bool,
    rng: ChaCha8Rng,
    out: ActOutput,
}

impl SavedPolicy {
    /// Load `path`: the `.safetensors` file or its stem (the `.json` beside it is read too).
    pub fn load(path: &Path) -> Result<SavedPolicy> {
        let weights = path.with_extension("safetensors");
        let meta_path = path.with_extension("json");
        let bytes = std::fs::read(&meta_path).map_err(|e| TrainError::io(&meta_path, e))?;
        let meta: Meta = serde_json::from_slice(&bytes).map_err(|e| {
            TrainError::format(&meta_path, format!("not a saved policy's metadata: {e}"))
        })?;
        let env = mpg_envs::make(&meta.env, &meta.options)?;
        let spec = env.spec().clone();
        check_action_space(&meta_path, &meta.env, &meta.action_space, &spec)?;
        if meta.norm.dim() != spec.obs_dim() {
            return Err(TrainError::format(
                &meta_path,
                format!(
                    "observation scaling of {} values, but `{}` observes {}",
                    meta.norm.dim(),
                    meta.env,
                    spec.obs_dim()
                ),
            ));
        }
        let config = TrainConfig {
            policy_hidden: meta.policy_hidden.clone(),
            critic_hidden: meta.critic_hidden.clone(),
            ..TrainConfig::default()
        };
        // The initial weights are overwritten by the file's; the seed only fills them first.
        let mut ac = ActorCritic::new(&spec, &config, &mut ChaCha8Rng::seed_from_u64(0))?;
        let tensors = crate::weights::read_safetensors(&weights)?;
        ac.load(&tensors)
            .map_err(|e| TrainError::format(&weights, e.to_string()))?;
        Ok(SavedPolicy {
            env: meta.env,
            options: meta.options,
            spec,
            snapshot: ac.into_snapshot(&meta.norm)?,
            deterministic: true,
            rng: ChaCha8Rng::seed_from_u64(0),
            out: ActOutput::default(),
        })
    }

    /// The env id the policy was trained on.
    pub fn env(&self) -> &str {
        &self.env
    }

    /// The env options it was trained with.
    pub fn options(&self) -> &EnvOptions {
        &self.options
    }

    /// The spec of the env it was trained on (spaces, horizon).
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The inference copy (for batched use).
    pub fn snapshot(&self) -> &PolicySnapshot {
        &self.snapshot
    }

    /// Sample actions instead of taking the mean / most likely one.
    pub fn sampling(mut self) -> Self {
        self.deterministic = false;
        self
    }
}

impl mpg_envs::Policy for SavedPolicy {
    fn reset(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        let det = self.deterministic;
        self.snapshot
            .act(obs, 1, det, false, &mut self.rng, &mut self.out)
            .map_err(|e| mpg_envs::EnvError::InvalidValue(e.to_string()))?;
        if action.len() != self.out.env.len() {
            return Err(mpg_envs::EnvError::InvalidValue(format!(
                "action buffer of {} values for a policy of {}",
                action.len(),
                self.out.env.len()
            )));
        }
        action.copy_from_slice(&self.out.env);
        Ok(())
    }
}
