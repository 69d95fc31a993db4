//! Maze2D's dataset preset: the paper's target demos and multi-task pool.

use crate::dataset::Preset;
use crate::error::Result;
use crate::spec::Family;

/// Two demos of the red ball; 200 of each other ball for the pool.
pub(crate) fn preset() -> Result<Preset> {
    Ok(Preset {
        family: Family::Maze2D,
        targets: vec![("MPG-Maze2D-Red-v0".into(), 2)],
        pool: ["Green", "Blue", "Yellow"]
            .iter()
            .map(|c| (format!("MPG-Maze2D-{c}-v0"), 200))
            .collect(),
        note: "suite.md: 2 target demos; 200 demos for each other ball".into(),
    })
}
