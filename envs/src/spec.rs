//! What an environment is: its id, spaces, horizon and task metadata.

use serde::{Deserialize, Serialize};

use crate::options::EnvOptions;
use crate::space::Space;

/// The task families of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Family {
    /// A point mass in a 2-D maze; reach one of four coloured balls.
    Maze2D,
    /// An empty grid room; reach one corner.
    GridCorners,
    /// Table-top manipulation with a floating gripper (Meta-World tasks, FactorWorld factors).
    FactorWorld,
    /// Pick one block and place it on another.
    BlockStacking,
}

impl Family {
    /// The family's name as used in ids and presets (`maze2d`, `grid`, ...).
    pub fn preset_name(self) -> &'static str {
        match self {
            Family::Maze2D => "maze2d",
            Family::GridCorners => "grid",
            Family::FactorWorld => "factorworld",
            Family::BlockStacking => "blockstacking",
        }
    }

    /// The family's name in messages (`Maze2D`, `GridCorners`, ...).
    pub(crate) fn name(self) -> &'static str {
        match self {
            Family::Maze2D => "Maze2D",
            Family::GridCorners => "GridCorners",
            Family::FactorWorld => "FactorWorld",
            Family::BlockStacking => "BlockStacking",
        }
    }
}

/// The description of one registered environment, with the options it was made with.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnvSpec {
    /// The registered id, e.g. `MPG-Maze2D-Red-v0`.
    pub id: String,
    /// The task family.
    pub family: Family,
    /// The task's short name within its family, e.g. `Red`, `DoorLock`.
    pub task: String,
    /// The observation space (always a finite `f32` box in this suite).
    pub observation_space: Space,
    /// The action space.
    pub action_space: Space,
    /// Steps before truncation.
    pub horizon: u32,
    /// Names of the extra `f32` info values an env reports beside `success`
    /// (e.g. Meta-World's `near_object`); see [`crate::Env::info`].
    pub info_keys: Vec<String>,
    /// The name of the scripted expert for this task.
    pub expert: String,
    /// Whether [`crate::Env::render_rgb`] works.
    pub renders: bool,
    /// Family-specific facts (colours, target positions, factor settings) as JSON.
    pub metadata: serde_json::Value,
    /// The options the env was made with.
    pub options: EnvOptions,
}

impl EnvSpec {
    /// Flat observation length.
    pub fn obs_dim(&self) -> usize {
        self.observation_space.flat_dim()
    }
    /// Flat action length.
    pub fn act_dim(&self) -> usize {
        self.action_space.flat_dim()
    }
}

/// One shared spec per (id, options): instances of a VecEnv then read the same bytes, which
/// keeps an env's own state small and its spec hot in cache.
pub(crate) fn shared_spec(
    id: &str,
    options: &EnvOptions,
    build: impl FnOnce() -> crate::Result<EnvSpec>,
) -> crate::Result<std::sync::Arc<EnvSpec>> {
    use std::sync::{Arc, Mutex, OnceLock};
    type Cache = Mutex<Vec<(String, EnvOptions, Arc<EnvSpec>)>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    if let Ok(c) = cache.lock()
        && let Some((_, _, s)) = c.iter().find(|(i, o, _)| i == id && o == options)
    {
        return Ok(s.clone());
    }
    let spec = Arc::new(build()?);
    if let Ok(mut c) = cache.lock() {
        // Bounded: options are user input, and a long-lived server must not grow without end.
        if c.len() >= 256 {
            c.remove(0);
        }
        c.push((id.to_string(), options.clone(), spec.clone()));
    }
    Ok(spec)
}
