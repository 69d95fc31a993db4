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

use rand::RngExt;

use crate::env::{Env, Policy, Rng, Task, TaskEnv};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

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

/// The state of one grid-corners instance.
#[derive(Debug, Clone)]
pub struct GridCorners {
    corner: usize,
    x: i32,
    y: i32,
    heading: u8,
}

impl GridCorners {
    /// A task reaching corner `corner` (index into [`CORNERS`]).
    pub fn new(corner: usize) -> Self {
        GridCorners {
            corner,
            x: 1,
            y: 1,
            heading: 0,
        }
    }

    /// The deterministic transition: the cell reached from `(x, y)` by `action`.
    pub fn transition(x: i32, y: i32, action: usize) -> (i32, i32) {
        let (dx, dy) = MOVES[action];
        ((x + dx).clamp(1, SIZE), (y + dy).clamp(1, SIZE))
    }

    /// Every free cell, row-major from the bottom-left.
    pub fn cells() -> impl Iterator<Item = (i32, i32)> {
        (1..=SIZE).flat_map(|y| (1..=SIZE).map(move |x| (x, y)))
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.x as f32;
        obs[1] = self.y as f32;
        obs[2] = self.heading as f32;
    }

    fn at_goal(&self) -> bool {
        (self.x, self.y) == CORNERS[self.corner].1
    }
}

impl Task for GridCorners {
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let goal = CORNERS[self.corner].1;
        loop {
            let x = rng.random_range(1..=SIZE);
            let y = rng.random_range(1..=SIZE);
            if (x, y) != goal {
                self.x = x;
                self.y = y;
                break;
            }
        }
        self.heading = rng.random_range(0..4u8);
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let a = action[0] as usize;
        (self.x, self.y) = Self::transition(self.x, self.y, a);
        self.heading = a as u8;
        self.write_obs(obs);
        let s = self.at_goal();
        (if s { 1.0 } else { 0.0 }, s)
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        Ok(Box::new(GridExpert {
            goal: CORNERS[self.corner].1,
        }))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let n = (SIZE + 2) as f32;
        let goal = CORNERS[self.corner].1;
        for py in 0..height as usize {
            // y grows upwards, so the picture's top row is y = 7.
            let cy = (n - (py as f32 + 0.5) * n / height as f32).floor() as i32;
            for px in 0..width as usize {
                let cx = ((px as f32 + 0.5) * n / width as f32).floor() as i32;
                let rgb = if cx < 1 || cy < 1 || cx > SIZE || cy > SIZE {
                    [90, 90, 90]
                } else if (cx, cy) == (self.x, self.y) {
                    [220, 40, 40]
                } else if (cx, cy) == goal {
                    [40, 180, 60]
                } else {
                    [15, 15, 15]
                };
                let i = (py * width as usize + px) * 3;
                out[i..i + 3].copy_from_slice(&rgb);
            }
        }
        Ok(())
    }
}

/// The grid expert: closes the larger of the two gaps first, then holds the corner by pushing
/// into its walls. Shortest paths, success 1.0 from every start.
pub struct GridExpert {
    goal: (i32, i32),
}

impl Policy for GridExpert {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != 3 || action.len() != 1 {
            return Err(EnvError::Shape {
                what: "grid expert observation",
                expected: 3,
                got: obs.len(),
            });
        }
        let (dx, dy) = (self.goal.0 - obs[0] as i32, self.goal.1 - obs[1] as i32);
        let a = if dx == 0 && dy == 0 {
            // Push into the corner's vertical wall: it keeps the agent in place.
            if self.goal.0 == 1 { 2 } else { 3 }
        } else if dx.abs() >= dy.abs() {
            if dx < 0 { 2 } else { 3 }
        } else if dy > 0 {
            0
        } else {
            1
        };
        action[0] = a as f32;
        Ok(())
    }
}

fn spec(id: &str, corner: usize, options: &EnvOptions) -> Result<EnvSpec> {
    options.reject_factorworld_fields("GridCorners")?;
    options.reject_maze_fields("GridCorners")?;
    Ok(EnvSpec {
        id: id.to_string(),
        family: Family::GridCorners,
        task: CORNERS[corner].0.to_string(),
        observation_space: Space::Box {
            low: vec![1.0, 1.0, 0.0],
            high: vec![SIZE as f32, SIZE as f32, 3.0],
        },
        action_space: Space::Discrete { n: 4 },
        horizon: options.horizon_or(HORIZON)?,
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
    })
}

/// Make the grid-corners task for corner `corner` under the id `id`.
pub fn make(id: &str, corner: usize, options: &EnvOptions) -> Result<Box<dyn Env>> {
    let spec = crate::spec::shared_spec(id, options, || spec(id, corner, options))?;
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
