//! # mpg-envs
//!
//! Environments with intra-task variation for few-shot inverse RL, their scripted experts,
//! and demonstration datasets: the foundation of the MPG system.
//!
//! - [`Env`]: reset with a seed, step into caller-provided buffers, `terminated` and
//!   `truncated` apart, `success` in every step's outcome.
//! - [`make`] / [`registry`]: every task by id (`MPG-Maze2D-v0`, `MPG-GridCorners-BottomLeft-v0`,
//!   ...), with [`EnvOptions`] that parse from JSON and reject unknown fields.
//! - [`VecEnv`]: N envs stepped on a persistent thread pool, NEXT_STEP or SAME_STEP autoreset.
//! - [`dataset`]: expert demonstrations as `.npz` (D4RL keys) plus JSON metadata.
//!
//! ```
//! use mpg_envs::{make, EnvOptions};
//! let mut env = make("MPG-Maze2D-v0", &EnvOptions::default()).unwrap();
//! let mut obs = vec![0.0; env.spec().obs_dim()];
//! env.reset(Some(7), &mut obs).unwrap();
//! let mut expert = env.expert().unwrap();
//! expert.reset(7);
//! let mut action = vec![0.0; env.spec().act_dim()];
//! let mut solved = false;
//! for _ in 0..env.spec().horizon {
//!     expert.act(&obs, &mut action).unwrap();
//!     let out = env.step(&action, &mut obs).unwrap();
//!     solved |= out.success;
//!     if out.truncated || out.terminated { break; }
//! }
//! assert!(solved);
//! ```

#![warn(missing_docs)]

pub mod dataset;
mod env;
pub mod error;
pub mod factorworld;
pub mod grid;
pub mod json;
pub mod maze;
mod options;
pub mod registry;
pub mod sim;
mod space;
mod spec;
pub mod stacking;
pub mod vec_env;

pub use env::{Env, Policy, RandomPolicy, Rng, StepOutcome, Task, TaskEnv};
pub use error::{EnvError, Result};
pub use mpg_nn::fp;
pub use options::{EnvOptions, FactorOptions, Placement, Split};
pub use registry::{ids, make, make_json};
pub use space::Space;
pub use spec::{EnvSpec, Family};
pub use vec_env::{AutoReset, StepPool, VecEnv, VecEnvConfig};

/// The crate version, recorded in dataset metadata.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
