//! The grid's dataset preset: the paper's target demo and multi-task pool.

use crate::dataset::Preset;
use crate::error::Result;
use crate::spec::Family;

/// One demo of the bottom-left corner; 200 of each other corner for the pool.
pub(crate) fn preset() -> Result<Preset> {
    Ok(Preset {
        family: Family::GridCorners,
        targets: vec![("MPG-GridCorners-BottomLeft-v0".into(), 1)],
        pool: ["BottomRight", "TopLeft", "TopRight"]
            .iter()
            .map(|c| (format!("MPG-GridCorners-{c}-v0"), 200))
            .collect(),
        note: "suite.md: 1 target demo; 200 demos for each other corner".into(),
    })
}
