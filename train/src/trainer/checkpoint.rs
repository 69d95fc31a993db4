//! Checkpoints: the weights, optimiser states and averaged policy in one safetensors file,
//! the reward in its own directory, and `state.json`, written last, naming both; resuming
//! from one; and the saved policy of a finished run.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::Trainer;
use super::results::CurveRow;
use crate::bc::BcStats;
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::normalize::ObsNormalizer;
use crate::weights::{Tensors, read_safetensors, safetensors_bytes};
use mpg_envs::EnvOptions;
use mpg_envs::dataset::write_atomic;

/// Version of the checkpoint layout.
const CHECKPOINT_VERSION: u32 = 1;

/// Name prefix of the averaged policy weights in a checkpoint.
const AVERAGE_PREFIX: &str = "policy_average";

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
    /// Stem of the policy as of this checkpoint, saved as `save_policy` saves the final one
    /// (so a running run's latest policy can be replayed, e.g. by the dashboard).
    #[serde(default)]
    policy: Option<String>,
    /// The commit of the program that wrote the checkpoint ([`crate::build_commit`]).
    #[serde(default)]
    commit: Option<String>,
}

impl Trainer {
    /// Where checkpoints go: `checkpoint/` under the output directory, if there is one.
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
        let st = self.read_state(&state_path)?;
        let wpath = dir.join(&st.weights);
        let tensors = read_safetensors(&wpath)?;
        self.ac.load(&tensors)?;
        self.opt_policy
            .load("opt_policy", &tensors, st.opt_policy_t)?;
        self.opt_critic
            .load("opt_critic", &tensors, st.opt_critic_t)?;
        self.avg = if self.config.policy_average > 0.0 && st.iteration > 0 {
            Some(self.read_average(&tensors, &wpath)?)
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

    /// The checkpoint's `state.json`, checked against this trainer: the layout version, the
    /// env, options and config (except the step budget), and the reward's name.
    fn read_state(&self, state_path: &Path) -> Result<State> {
        let bytes = std::fs::read(state_path).map_err(|e| TrainError::io(state_path, e))?;
        let mut raw: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| TrainError::format(state_path, e.to_string()))?;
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
            .map_err(|e| TrainError::format(state_path, e.to_string()))?;
        if st.version != CHECKPOINT_VERSION {
            return Err(TrainError::format(
                state_path,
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
                state_path,
                "the checkpoint is of a different env, options or config",
            ));
        }
        if st.method != self.reward.name() {
            return Err(TrainError::format(
                state_path,
                format!(
                    "the checkpoint trained with reward `{}`, not `{}`",
                    st.method,
                    self.reward.name()
                ),
            ));
        }
        Ok(st)
    }

    /// The averaged policy weights of a checkpoint's `tensors` (read from `wpath`), checked
    /// against the policy's buffer sizes.
    fn read_average(&self, tensors: &Tensors, wpath: &Path) -> Result<Vec<Vec<f32>>> {
        let lens: Vec<usize> = self.ac.actor_params().iter().map(Vec::len).collect();
        lens.iter()
            .enumerate()
            .map(|(k, &n)| {
                let name = format!("{AVERAGE_PREFIX}.{k}");
                let (_, v) = tensors.raw(&name).ok_or_else(|| {
                    TrainError::format(wpath, format!("the checkpoint lacks `{name}`"))
                })?;
                if v.len() != n {
                    return Err(TrainError::format(
                        wpath,
                        format!("`{name}` has {} values, the policy {n}", v.len()),
                    ));
                }
                Ok(v.clone())
            })
            .collect::<Result<Vec<_>>>()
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
        named.extend(self.opt_policy.named("opt_policy"));
        named.extend(self.opt_critic.named("opt_critic"));
        if let Some(avg) = &self.avg {
            for (k, v) in avg.iter().enumerate() {
                named.push((format!("{AVERAGE_PREFIX}.{k}"), vec![v.len()], v.as_slice()));
            }
        }
        let bytes = safetensors_bytes(&named)?;
        write_atomic(&dir.join(&weights), &bytes)?;
        let policy = format!("policy-{:08}", self.iteration);
        self.save_policy(&dir.join(&policy))?;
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
            policy: Some(policy.clone()),
            commit: crate::build_commit().map(String::from),
        };
        let json =
            serde_json::to_vec_pretty(&st).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
        write_atomic(&dir.join("state.json"), &json)?;
        // Only now is the older checkpoint unreferenced.
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let stale = (name.starts_with("weights-") && name != weights)
                    || (name.starts_with("reward-") && name != reward_dir)
                    || (name.starts_with("policy-") && !name.starts_with(&format!("{policy}.")));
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
        let bytes = safetensors_bytes(&self.ac.named_with(self.evaluated_actor()))?;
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
}
