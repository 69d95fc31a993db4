//! The grid-corners task: its state, deterministic moves and reset.

use rand::RngExt;

use super::expert::GridExpert;
use super::{CORNERS, MOVES, SIZE, observation, render};
use crate::env::{Policy, Rng, Task};
use crate::error::Result;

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
        obs[..super::OBS_DIM].copy_from_slice(&observation(self.x, self.y, self.heading));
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
        Ok(Box::new(GridExpert::new(CORNERS[self.corner].1)))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        render::draw((self.x, self.y), CORNERS[self.corner].1, width, height, out);
        Ok(())
    }
}
