//! Maze2D's options: the shared ones resolved against the family's defaults, and
//! `success_radius`, the one option only this family has.

use super::{HORIZON, SUCCESS_RADIUS};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::spec::Family;

/// [`EnvOptions`] checked and resolved for a Maze2D task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MazeOptions {
    /// Episode length in steps.
    pub horizon: u32,
    /// Distance to the target ball within which a step succeeds.
    pub success_radius: f32,
}

impl MazeOptions {
    /// Check `options` for Maze2D: no other family's field, a sensible success radius and
    /// horizon (in that order, which is the order of their errors).
    pub fn parse(options: &EnvOptions) -> Result<Self> {
        options.check_family(Family::Maze2D)?;
        let success_radius = match options.success_radius {
            None => SUCCESS_RADIUS,
            Some(r) if r.is_finite() && r > 0.0 && r <= 64.0 => r,
            Some(r) => {
                return Err(EnvError::InvalidOptions(format!(
                    "success_radius must be in (0, 64], got {r}"
                )));
            }
        };
        Ok(MazeOptions {
            horizon: options.horizon_or(HORIZON)?,
            success_radius,
        })
    }
}
