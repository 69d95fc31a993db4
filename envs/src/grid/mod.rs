//! Grid corners: an empty 8×8 room (6×6 free cells); reach one corner.
//!
//! ## Description
//! The agent moves one cell per step in an empty room walled on all sides. The task picks a
//! corner; `BottomLeft` is the paper's target. The environment is small enough to enumerate,
//! which is what it is for: pictures of the learned reward, and an exact check of the
//! proximity function against the LP oracle (see [`GridCorners::transition`]).
//!
//! ## Coordinates
//! `x` grows to the right, `y` grows upwards; free cells are `1..=6` on both axes, the border
//! (0 and 7) is wall. `BottomLeft` is `(1, 1)`, `TopRight` is `(6, 6)`.
//!
//! ## Observation space (3, `f32`)
//! `[x, y, heading]` with `x, y` in `[1, 6]` and `heading` in `0..=3`: the direction of the last
//! move attempt, coded as the actions are.
//!
//! ## Action space
//! `Discrete(4)`: 0 up (+y), 1 down (−y), 2 left (−x), 3 right (+x). A move into the wall
//! leaves the agent in place (and turns it).
//!
//! ## Rewards
//! 1 in every step that ends on the target corner, else 0.
//!
//! ## Starting state
//! A uniformly random free cell other than the target corner, and a random heading.
//!
//! ## Episode end
//! Truncated at the horizon (50 steps: five times the longest shortest path). Terminated on
//! success only with `terminate_on_success`.
//!
//! ## Arguments
//! `horizon`, `terminate_on_success` (see [`crate::EnvOptions`]).

mod env;
mod expert;
mod options;
pub(crate) mod preset;
mod render;

use crate::env::{Env, TaskEnv};
use crate::error::Result;
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

pub use env::GridCorners;
pub use expert::GridExpert;
use options::GridOptions;

/// Side of the free area.
pub const SIZE: i32 = 6;
/// Default horizon.
pub const HORIZON: u32 = 50;

/// The four corners, in id order: name and cell.
pub const CORNERS: [(&str, (i32, i32)); 4] = [
    ("BottomLeft", (1, 1)),
    ("BottomRight", (SIZE, 1)),
    ("TopLeft", (1, SIZE)),
    ("TopRight", (SIZE, SIZE)),
];

/// Cell offset of each action.
pub const MOVES: [(i32, i32); 4] = [(0, 1), (0, -1), (-1, 0), (1, 0)];

/// Length of an observation.
pub const OBS_DIM: usize = 3;

/// The observation of the agent at cell `(x, y)` whose last move attempt was `heading`: the
/// one place the observation layout `[x, y, heading]` is written.
///
/// ```
/// let o = mpg_envs::grid::observation(2, 5, 1);
/// assert_eq!(mpg_envs::grid::observed_cell(&o), (2, 5));
/// ```
#[inline]
pub fn observation(x: i32, y: i32, heading: u8) -> [f32; OBS_DIM] {
    [x as f32, y as f32, heading as f32]
}

/// The cell `(x, y)` of an observation.
#[inline]
pub fn observed_cell(obs: &[f32]) -> (i32, i32) {
    (obs[0] as i32, obs[1] as i32)
}

fn spec(id: &str, corner: usize, resolved: GridOptions, options: &EnvOptions) -> EnvSpec {
    EnvSpec {
        id: id.to_string(),
        family: Family::GridCorners,
        task: CORNERS[corner].0.to_string(),
        observation_space: Space::Box {
            low: vec![1.0, 1.0, 0.0],
            high: vec![SIZE as f32, SIZE as f32, 3.0],
        },
        action_space: Space::Discrete { n: 4 },
        horizon: resolved.horizon,
        info_keys: vec![],
        expert: "grid-shortest-path".into(),
        renders: true,
        metadata: serde_json::json!({
            "size": SIZE,
            "corner": CORNERS[corner].0,
            "goal_cell": [CORNERS[corner].1.0, CORNERS[corner].1.1],
            "actions": ["up", "down", "left", "right"],
            "coordinates": "x grows right, y grows up; free cells 1..=6",
        }),
        options: options.clone(),
    }
}

/// Make the grid-corners task for corner `corner` under the id `id`.
pub fn make(id: &str, corner: usize, options: &EnvOptions) -> Result<Box<dyn Env>> {
    let resolved = GridOptions::parse(options)?;
    let spec = crate::spec::shared_spec(id, options, || Ok(spec(id, corner, resolved, options)))?;
    Ok(Box::new(TaskEnv::new(spec, GridCorners::new(corner))))
}

pub(crate) fn entries() -> Vec<Entry> {
    fn bl(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-GridCorners-BottomLeft-v0", 0, o)
    }
    fn br(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-GridCorners-BottomRight-v0", 1, o)
    }
    fn tl(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-GridCorners-TopLeft-v0", 2, o)
    }
    fn tr(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-GridCorners-TopRight-v0", 3, o)
    }
    vec![
        Entry::new("MPG-GridCorners-BottomLeft-v0", Family::GridCorners, bl),
        Entry::new("MPG-GridCorners-BottomRight-v0", Family::GridCorners, br),
        Entry::new("MPG-GridCorners-TopLeft-v0", Family::GridCorners, tl),
        Entry::new("MPG-GridCorners-TopRight-v0", Family::GridCorners, tr),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walls_hold_the_agent() {
        assert_eq!(GridCorners::transition(1, 1, 1), (1, 1));
        assert_eq!(GridCorners::transition(1, 1, 2), (1, 1));
        assert_eq!(GridCorners::transition(1, 1, 0), (1, 2));
        assert_eq!(GridCorners::transition(6, 6, 3), (6, 6));
        assert_eq!(GridCorners::cells().count(), 36);
    }
}
