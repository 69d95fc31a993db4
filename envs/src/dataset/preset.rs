//! The paper's dataset presets. Each family defines its own (`maze::preset`,
//! `grid::preset`, `factorworld::preset`); [`preset`] finds one by name in [`PRESETS`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};
use crate::spec::Family;

/// The paper's data for one family: the target demos and the multi-task pool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// The family.
    pub family: Family,
    /// `(env id, demos)` of the target task(s).
    pub targets: Vec<(String, usize)>,
    /// `(env id, demos)` of the multi-task pool.
    pub pool: Vec<(String, usize)>,
    /// Where the pool comes from, for the record.
    pub note: String,
}

/// A family's preset constructor.
type PresetFn = fn() -> Result<Preset>;

/// Every family's preset, in the order the names are listed in errors; the name is the
/// family's [`Family::preset_name`].
const PRESETS: [(Family, PresetFn); 4] = [
    (Family::Maze2D, crate::maze::preset::preset),
    (Family::GridCorners, crate::grid::preset::preset),
    (Family::FactorWorld, crate::factorworld::preset::preset),
    (Family::BlockStacking, block_stacking),
];

/// Block Stacking has a family and a preset name but no environment yet.
fn block_stacking() -> Result<Preset> {
    Err(EnvError::NotImplemented(
        "Block Stacking is not built yet".into(),
    ))
}

/// The preset of a family by name (`maze2d`, `grid`, `factorworld`, `blockstacking`).
pub fn preset(name: &str) -> Result<Preset> {
    match PRESETS.iter().find(|(f, _)| f.preset_name() == name) {
        Some((_, make)) => make(),
        None => {
            let names: Vec<&str> = PRESETS.iter().map(|(f, _)| f.preset_name()).collect();
            Err(EnvError::InvalidOptions(format!(
                "unknown preset `{name}` ({})",
                names.join(", ")
            )))
        }
    }
}

/// File stem of a dataset in a preset directory.
pub fn preset_stem(dir: &Path, id: &str, role: &str) -> PathBuf {
    dir.join(format!("{id}.{role}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_found_by_family_name() {
        assert_eq!(preset("maze2d").unwrap().family, Family::Maze2D);
        assert_eq!(preset("grid").unwrap().targets[0].1, 1);
        let e = preset("blockstacking").unwrap_err().to_string();
        assert!(e.contains("Block Stacking is not built yet"), "{e}");
        let e = preset("nope").unwrap_err().to_string();
        assert!(
            e.contains("unknown preset `nope` (maze2d, grid, factorworld, blockstacking)"),
            "{e}"
        );
    }
}
