//! The paper's dataset presets. Each family defines its own (`maze::preset`,
//! `grid::preset`, `factorworld::preset`, `stacking::preset`); [`preset`] finds one by name
//! in [`PRESETS`].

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
    (Family::BlockStacking, crate::stacking::preset::preset),
];

/// The preset of a family by name (`maze2d`, `grid`, `factorworld`, `blockstacking`).
/// `blockstacking:T` is Block Stacking's preset with a pool of T tasks (the paper's
/// task-diversity study); no other preset takes an argument.
pub fn preset(name: &str) -> Result<Preset> {
    let (family, arg) = match name.split_once(':') {
        Some((f, a)) => (f, Some(a)),
        None => (name, None),
    };
    match (PRESETS.iter().find(|(f, _)| f.preset_name() == family), arg) {
        (Some((Family::BlockStacking, _)), Some(a)) => crate::stacking::preset::with_argument(a),
        (Some(_), Some(_)) => Err(EnvError::InvalidOptions(format!(
            "preset `{family}` takes no argument (`{name}`)"
        ))),
        (Some((_, make)), None) => make(),
        (None, _) => {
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
        assert_eq!(preset("blockstacking").unwrap().pool.len(), 3);
        assert_eq!(preset("blockstacking:8").unwrap().pool.len(), 8);
        assert!(preset("blockstacking:0").is_err());
        let e = preset("maze2d:3").unwrap_err().to_string();
        assert!(e.contains("takes no argument"), "{e}");
        let e = preset("nope").unwrap_err().to_string();
        assert!(
            e.contains("unknown preset `nope` (maze2d, grid, factorworld, blockstacking)"),
            "{e}"
        );
    }
}
