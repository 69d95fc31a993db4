//! # mpg-train
//!
//! PPO with BC initialisation and the auxiliary BC loss (the paper's Eq. 4), evaluation on
//! held-out seeds, learning curves, and resumable checkpoints — Algorithm 1 of "Generalize
//! and Guide" with the reward left open behind [`RewardSource`].
//!
//! - [`Trainer`]: `new(config, env id, options, demos, reward)`, then [`Trainer::run`].
//! - [`RewardSource`]: `observe` → `update` → `relabel`, once per iteration; [`EnvReward`] is
//!   the env's own reward, and the MPG reward and the baselines implement the same trait.
//! - [`TrainConfig`]: one serde struct with embedded defaults that also parses from JSON.
//! - [`PolicySnapshot`]: the policy as fast batched inference; it is also an
//!   [`mpg_envs::Policy`], so anything that drives a policy can drive a trained one.
//!
//! ```no_run
//! use mpg_train::{EnvReward, TrainConfig, Trainer};
//! use mpg_envs::EnvOptions;
//! let config = TrainConfig::from_json(r#"{"total_env_steps": 20000}"#).unwrap();
//! let mut t = Trainer::new(config, "MPG-GridCorners-BottomLeft-v0", &EnvOptions::default(),
//!                          None, Box::new(EnvReward::new())).unwrap();
//! let result = t.run(&mut |row| println!("{} steps", row.env_steps)).unwrap();
//! println!("success {:.2}", result.success_rate);
//! ```

#![warn(missing_docs)]

mod backprop;
pub mod bc;
#[cfg(test)]
mod candle_ref;
pub mod conditioned;
pub mod config;
pub mod democond;
pub mod diagnostics;
pub mod error;
pub mod eval;
pub mod gae;
pub mod learned;
pub mod nn;
pub mod normalize;
pub mod pemirl;
pub mod plot;
pub mod policy;
pub mod report;
pub mod reward;
pub mod run;
pub mod saved;
pub mod tensorboard;
#[cfg(test)]
mod test_grid;
pub mod trainer;
pub mod transformer_bc;
mod weights;

pub use bc::{BcStats, Demos};
pub use config::{
    Absorbing, BcConfig, BcLoss, EVAL_SEED, EvalConfig, KlStop, LrSchedule, ObsNorm, PpoConfig,
    SuccessCriterion, TrainConfig,
};
pub use error::{Result, TrainError};
pub use eval::{EvalStats, Evaluator};
pub use learned::{LearnedReward, LoopConfig, NoRl, TrainMethod};
/// The reward crate, re-exported for front ends that drive both.
pub use mpg_reward;
pub use normalize::ObsNormalizer;
pub use policy::{ActOutput, ActionKind, ActorCritic, PolicySnapshot};
pub use reward::{EnvReward, RewardSource, RewardStats, Transitions};
pub use saved::SavedPolicy;
pub use trainer::{CurveRow, LoopTime, TrainResult, Trainer};

/// The commit the running program was built from, as its front door recorded it.
static BUILD_COMMIT: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Record the commit this program was built from (e.g. `3f2a9c1d0e4b`, `-dirty` appended
/// when the tree had uncommitted changes). Runs write it into their checkpoint and
/// `result.json` (`commit`), so a figure can be traced to the code that made it. The
/// library cannot know it: the binary does (`mpg` embeds it at build time). Set once; later
/// calls are ignored.
pub fn set_build_commit(commit: &str) {
    let c = commit.trim();
    if !c.is_empty() {
        let _ = BUILD_COMMIT.set(c.to_owned());
    }
}

/// The commit [`set_build_commit`] recorded, if any.
pub fn build_commit() -> Option<&'static str> {
    BUILD_COMMIT.get().map(String::as_str)
}
