//! Maze2D's observation layout (the table in [`crate::maze`]'s docs), in one place: the env
//! writes observations, the expert reads them, and tools outside the crate (the reward's maps)
//! build and read them through these functions instead of their own copy of the indices.

use super::{TARGETS, VMAX, cell_of};

/// Length of an observation.
pub const OBS_DIM: usize = 12;
/// Length of an action (a force direction).
pub const ACT_DIM: usize = 2;

/// Write the observation of the agent at `pos` with velocity `vel` into `obs[..OBS_DIM]`.
#[inline]
pub fn write_observation(pos: [f32; 2], vel: [f32; 2], obs: &mut [f32]) {
    obs[0] = pos[0];
    obs[1] = pos[1];
    obs[2] = vel[0];
    obs[3] = vel[1];
    for (k, (_, (r, c), _)) in TARGETS.iter().enumerate() {
        obs[4 + 2 * k] = *r as f32;
        obs[5 + 2 * k] = *c as f32;
    }
}

/// The observation of the agent at `pos` with velocity `vel`.
///
/// ```
/// let o = mpg_envs::maze::observation([10.0, 24.0], [0.0, 0.0]);
/// assert_eq!(mpg_envs::maze::observed_cell(&o), (10, 24));
/// ```
pub fn observation(pos: [f32; 2], vel: [f32; 2]) -> [f32; OBS_DIM] {
    let mut obs = [0.0; OBS_DIM];
    write_observation(pos, vel, &mut obs);
    obs
}

/// The agent's position in an observation.
#[inline]
pub fn observed_position(obs: &[f32]) -> [f32; 2] {
    [obs[0], obs[1]]
}

/// The agent's velocity in an observation.
#[inline]
pub fn observed_velocity(obs: &[f32]) -> [f32; 2] {
    [obs[2], obs[3]]
}

/// The map cell `(row, column)` the agent of an observation is in.
pub fn observed_cell(obs: &[f32]) -> (i64, i64) {
    cell_of(observed_position(obs))
}

/// The bounds of the observation box for a map whose largest coordinate is `hi`.
pub(super) fn bounds(hi: f32) -> (Vec<f32>, Vec<f32>) {
    let mut low = vec![0.0; OBS_DIM];
    let mut high = vec![hi; OBS_DIM];
    for k in 2..4 {
        low[k] = -VMAX;
        high[k] = VMAX;
    }
    (low, high)
}
