//! The Maze2D expert: shortest path on the grid, then a controller along its straight legs.

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::{
    DAMPING, GEAR, MASS, MazeMap, UNREACHABLE, VMAX, cell_of, observed_position, observed_velocity,
};
use crate::env::{Policy, Rng};
use crate::error::{EnvError, Result};

/// Top speed the expert asks for (a margin under the velocity clip).
const CRUISE: f32 = 4.5;
/// Deceleration the expert plans with, well under the ~24 m/s² the force limit allows.
const BRAKE: f32 = 8.0;
/// Gain from velocity error to commanded acceleration, 1/s.
const KV: f32 = 12.0;
/// Gain from lateral offset to lateral speed, 1/s.
const KLAT: f32 = 4.0;

/// Follows the BFS shortest path to its target.
///
/// Each step it finds the current cell, walks the distance field down to the first turn of the
/// path (or the target), and commands a velocity along that straight leg — limited so the
/// ball can brake to rest at the turn — plus a correction towards the leg's centre line. The
/// commanded acceleration becomes a force, with the damping compensated, clipped to the action
/// bounds. Gaussian noise (σ = `noise`, default 0.1) is added to the action for diverse
/// demonstrations; the episode's noise stream comes from the seed given to `reset`.
pub struct MazeExpert {
    target: usize,
    noise: f32,
    rng: Rng,
}

impl MazeExpert {
    /// The expert for target index `target`, with the default noise.
    pub fn new(target: usize) -> Self {
        Self::with_noise(target, 0.1)
    }

    /// The expert with Gaussian action noise of standard deviation `noise` (0 for none).
    pub fn with_noise(target: usize, noise: f32) -> Self {
        MazeExpert {
            target,
            noise,
            rng: Rng::seed_from_u64(0),
        }
    }
}

/// The next cell downhill in the distance field from `(r, c)`.
fn downhill(map: &MazeMap, k: usize, r: i64, c: i64) -> Option<(i64, i64)> {
    let here = map.distance(k, r, c);
    if here == 0 || here == UNREACHABLE {
        return None;
    }
    [(1, 0), (-1, 0), (0, 1), (0, -1)]
        .into_iter()
        .map(|(dr, dc)| (r + dr, c + dc))
        .find(|&(nr, nc)| map.distance(k, nr, nc) == here - 1)
}

impl Policy for MazeExpert {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() < 4 || action.len() != 2 {
            return Err(EnvError::Shape {
                what: "maze expert observation/action",
                expected: 12,
                got: obs.len(),
            });
        }
        let map = MazeMap::get();
        let pos = observed_position(obs);
        let vel = observed_velocity(obs);
        let (r, c) = cell_of(pos);
        if map.distance(self.target, r, c) == UNREACHABLE {
            return Err(EnvError::Expert(format!(
                "no path from cell ({r}, {c}) to the target"
            )));
        }
        // The end of the current straight leg: walk downhill while the direction holds.
        let mut end = (r, c);
        let mut dir: Option<(i64, i64)> = None;
        while let Some(n) = downhill(map, self.target, end.0, end.1) {
            let d = (n.0 - end.0, n.1 - end.1);
            if dir.is_some_and(|d0| d0 != d) {
                break;
            }
            dir = Some(d);
            end = n;
        }
        let goal = [end.0 as f32, end.1 as f32];
        let mut v_des = [0.0f32; 2];
        match dir {
            // At the target's cell: come to rest at its centre.
            None => {
                for k in 0..2 {
                    let e = goal[k] - pos[k];
                    v_des[k] = e.signum() * (2.0 * BRAKE * e.abs()).sqrt().min(CRUISE);
                }
            }
            Some(d) => {
                let (along, lat) = if d.0 != 0 { (0, 1) } else { (1, 0) };
                let e = goal[along] - pos[along];
                v_des[along] = e.signum() * (2.0 * BRAKE * e.abs()).sqrt().min(CRUISE);
                v_des[lat] = (KLAT * (goal[lat] - pos[lat])).clamp(-CRUISE, CRUISE);
            }
        }
        let normal = Normal::new(0.0f32, self.noise.max(0.0))
            .map_err(|e| EnvError::Expert(e.to_string()))?;
        for k in 0..2 {
            let acc = KV * (v_des[k] - vel[k]);
            let force = MASS * acc + DAMPING * vel[k].clamp(-VMAX, VMAX);
            let mut a = force / GEAR;
            if self.noise > 0.0 {
                a += normal.sample(&mut self.rng);
            }
            action[k] = a.clamp(-1.0, 1.0);
        }
        Ok(())
    }
}
