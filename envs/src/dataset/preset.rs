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

/// The preset whose pool holds every task a pool of T may draw (`data.pool_tasks` of a
/// run): Block Stacking's with all 19 other pairs, every other family's own. It extends the
/// family's preset (the same entries first), so the seeds by position agree with it.
pub fn full_preset(family: Family) -> Result<Preset> {
    match family {
        Family::BlockStacking => {
            crate::stacking::preset::with_pool_tasks(crate::stacking::preset::pool_order().len())
        }
        _ => preset(family.preset_name()),
    }
}

/// Seed of the order in which pool tasks join a pool of T (every family but Block Stacking,
/// whose order is its own, the paper's three first).
const POOL_DRAW_SEED: u64 = 2023;

/// The family's pool tasks in the order pools of T take them: the first T are the pool of T,
/// so pools are nested. Block Stacking's is [`crate::stacking::preset::pool_order`]; the
/// other families' is their preset's pool shuffled once (Fisher-Yates on ChaCha8 seeded with
/// 2023).
pub fn pool_order(family: Family) -> Result<Vec<String>> {
    if family == Family::BlockStacking {
        return Ok(crate::stacking::preset::pool_order()
            .iter()
            .map(|p| p.id())
            .collect());
    }
    let mut ids: Vec<String> = full_preset(family)?.pool.into_iter().map(|p| p.0).collect();
    let mut rng = <crate::env::Rng as rand::SeedableRng>::seed_from_u64(POOL_DRAW_SEED);
    for i in (1..ids.len()).rev() {
        let j = rand::RngExt::random_range(&mut rng, 0..=i);
        ids.swap(i, j);
    }
    Ok(ids)
}

/// File stem of a dataset in a preset directory.
pub fn preset_stem(dir: &Path, id: &str, role: &str) -> PathBuf {
    dir.join(format!("{id}.{role}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_of_t_are_nested_and_extend_the_preset() {
        for f in [
            Family::Maze2D,
            Family::GridCorners,
            Family::FactorWorld,
            Family::BlockStacking,
        ] {
            let own = preset(f.preset_name()).unwrap();
            let full = full_preset(f).unwrap();
            assert_eq!(full.targets, own.targets);
            assert_eq!(full.pool[..own.pool.len()], own.pool[..], "{f:?}");
            let order = pool_order(f).unwrap();
            let mut sorted = order.clone();
            sorted.sort();
            let mut pool: Vec<String> = full.pool.iter().map(|p| p.0.clone()).collect();
            pool.sort();
            assert_eq!(
                sorted, pool,
                "{f:?}: the order is a permutation of the pool"
            );
        }
        // The draw is fixed: a pool of T is the same tasks on every machine and run.
        assert_eq!(
            pool_order(Family::FactorWorld).unwrap(),
            pool_order(Family::FactorWorld).unwrap()
        );
        assert_ne!(
            pool_order(Family::FactorWorld).unwrap(),
            full_preset(Family::FactorWorld)
                .unwrap()
                .pool
                .into_iter()
                .map(|p| p.0)
                .collect::<Vec<_>>(),
            "shuffled"
        );
    }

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
