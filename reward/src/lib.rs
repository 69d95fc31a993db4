//! # mpg-reward
//!
//! The learnable reward of "Generalize and Guide: Decomposing Rewards for Few-Shot IRL"
//! (MPG): a demonstration-conditioned multi-task discriminator `d(τ, s, a)` plus a proximity
//! function `p(s)`, combined as `R(s, a, s') = d(s, a) + λ [p(s) − p(s')]`, and the paper's
//! baseline rewards on the same networks and interface ([`Method`]).
//!
//! - [`RewardModel`]: `new` from an env spec, target demos and a multi-task pool; `pretrain`
//!   on the demos; `observe` policy transitions; `update`; `score` batches (every component
//!   returned, allocation-free in steady state, `&self`); `save` / `load` checkpoints.
//! - [`RewardConfig`]: every hyperparameter with the paper's defaults, from JSON.
//! - [`oracle`]: the exact proximity LP (clarabel) and a tabular reward for finite worlds.
//! - [`losses`]: the networks' losses and gradients on the layers of [`mpg_nn`].
//! - [`params`]: the networks' weights as named flat buffers (what trains, scores and is
//!   saved); [`fast`]: the scoring forward over them.
//!
//! ```
//! use mpg_envs::{dataset, registry, EnvOptions};
//! use mpg_reward::{RewardConfig, RewardModel, Scores};
//!
//! let o = EnvOptions::default();
//! let demos = |id: &str, n| {
//!     let cfg = dataset::GenerateConfig { episodes: n, ..Default::default() };
//!     dataset::generate(id, &o, &cfg, &|_| {}).unwrap()
//! };
//! let target = demos("MPG-GridCorners-BottomLeft-v0", 2);
//! let mut pool = demos("MPG-GridCorners-TopRight-v0", 4);
//! pool.extend(&demos("MPG-GridCorners-TopLeft-v0", 4)).unwrap();
//! let spec = registry::spec("MPG-GridCorners-BottomLeft-v0", &o).unwrap();
//!
//! // Small networks keep the example fast; the defaults are the paper's.
//! let config = RewardConfig { hidden: 32, lstm_hidden: 16, demo_len: 8, batch_size: 32,
//!                             ..Default::default() };
//! let mut model = RewardModel::new(config, &spec, &target, &pool, 0)?;
//! let stats = model.pretrain(5, &mut |_, _| {})?;
//! assert_eq!(stats.disc_steps, 5);
//!
//! // Two policy transitions: rows of obs [x, y, heading], discrete actions, next obs, dones.
//! let obs = [3.0, 3.0, 0.0, 2.0, 1.0, 2.0];
//! let act = [1.0, 2.0];
//! let next = [3.0, 2.0, 1.0, 1.0, 1.0, 2.0];
//! let done = [0.0, 0.0];
//! model.observe(&obs, &act, &next, &done)?;
//! model.update(2)?;
//! let mut scores = Scores::new();
//! model.score(&obs, &act, &next, &done, &mut scores)?;
//! assert_eq!(scores.reward.len(), 2);
//! assert!(scores.discriminator.iter().all(|d| (0.0..=1.0).contains(d)));
//! # Ok::<(), mpg_reward::RewardError>(())
//! ```

#![warn(missing_docs)]

pub mod checkpoint;
mod config;
mod data;
mod error;
pub mod fast;
pub mod losses;
mod model;
#[cfg(test)]
mod nets;
#[cfg(test)]
mod nn;
pub mod oracle;
pub mod params;

pub use config::{
    MAX_TRAIN_STEPS, Method, ObsScaling, ProxHead, RewardConfig, check_train_steps,
    check_update_steps, update_step_counts,
};
pub use error::{Result, RewardError};
pub use model::{RewardModel, Scores, Stats, UpdateStats};

impl RewardModel {
    /// Save a checkpoint into `dir` ([`checkpoint::save`]).
    pub fn save(&self, dir: &std::path::Path) -> Result<()> {
        checkpoint::save(self, dir)
    }

    /// Load a checkpoint from `dir` ([`checkpoint::load`]).
    pub fn load(dir: &std::path::Path) -> Result<RewardModel> {
        checkpoint::load(dir)
    }
}
