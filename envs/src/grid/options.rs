//! The grid's options: only the shared ones, resolved against the family's defaults.

use super::HORIZON;
use crate::error::Result;
use crate::options::EnvOptions;
use crate::spec::Family;

/// [`EnvOptions`] checked and resolved for a grid-corners task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GridOptions {
    /// Episode length in steps.
    pub horizon: u32,
}

impl GridOptions {
    /// Check `options` for the grid: no other family's field and a sensible horizon.
    pub fn parse(options: &EnvOptions) -> Result<Self> {
        options.check_family(Family::GridCorners)?;
        Ok(GridOptions {
            horizon: options.horizon_or(HORIZON)?,
        })
    }
}
