//! The grid's scripted expert.

use super::observed_cell;
use crate::env::Policy;
use crate::error::{EnvError, Result};

/// The grid expert: closes the larger of the two gaps first, then holds the corner by pushing
/// into its walls. Its paths are shortest paths, so it reaches the corner from every start.
pub struct GridExpert {
    goal: (i32, i32),
}

impl GridExpert {
    /// The expert for the corner cell `goal`.
    pub(super) fn new(goal: (i32, i32)) -> Self {
        GridExpert { goal }
    }
}

impl Policy for GridExpert {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != super::OBS_DIM || action.len() != 1 {
            return Err(EnvError::Shape {
                what: "grid expert observation",
                expected: super::OBS_DIM,
                got: obs.len(),
            });
        }
        let (x, y) = observed_cell(obs);
        let (dx, dy) = (self.goal.0 - x, self.goal.1 - y);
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
