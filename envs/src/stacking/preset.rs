//! Block Stacking's dataset preset: the paper's 25 target demos of PurpleOnBlue and 200
//! demos each of PurpleOnGreen, BlackOnBlue and GreenOnWhite, and pools of another size
//! for the paper's task-diversity study (its T = 2, 4, 8).

use rand::{RngExt, SeedableRng};

use super::blocks::{Colour, Pair, TARGET};
use crate::dataset::Preset;
use crate::error::{EnvError, Result};
use crate::spec::Family;

/// Target demos (the paper's).
const TARGET_DEMOS: usize = 25;
/// Demos per pool task (the paper's).
const POOL_DEMOS: usize = 200;
/// The paper's pool, in its order.
const PAPER_POOL: [Pair; 3] = [
    Pair {
        top: Colour::Purple,
        bottom: Colour::Green,
    },
    Pair {
        top: Colour::Black,
        bottom: Colour::Blue,
    },
    Pair {
        top: Colour::Green,
        bottom: Colour::White,
    },
];
/// Seed of the order in which the other pairs join larger pools.
const POOL_DRAW_SEED: u64 = 2023;

/// Every pair but the target, in the order pools take them: the paper's three first, then
/// the other 16 shuffled once (Fisher-Yates on ChaCha8 seeded with 2023). A
/// pool of T tasks is the first T, so pools are nested: each larger one adds tasks to the
/// smaller ones, and T = 3 is the paper's.
pub fn pool_order() -> Vec<Pair> {
    let mut rest: Vec<Pair> = Pair::all()
        .into_iter()
        .filter(|p| *p != TARGET && !PAPER_POOL.contains(p))
        .collect();
    let mut rng = crate::env::Rng::seed_from_u64(POOL_DRAW_SEED);
    for i in (1..rest.len()).rev() {
        let j = rng.random_range(0..=i);
        rest.swap(i, j);
    }
    PAPER_POOL.iter().copied().chain(rest).collect()
}

/// The paper's preset: three pool tasks.
pub(crate) fn preset() -> Result<Preset> {
    with_pool_tasks(PAPER_POOL.len())
}

/// The preset with a pool of `t` tasks (1 to 19), the first `t` of [`pool_order`]; the
/// preset name `blockstacking:T` selects it.
pub fn with_pool_tasks(t: usize) -> Result<Preset> {
    let order = pool_order();
    if t == 0 || t > order.len() {
        return Err(EnvError::InvalidOptions(format!(
            "a Block Stacking pool takes 1 to {} tasks, not {t}",
            order.len()
        )));
    }
    let pool: Vec<(String, usize)> = order[..t].iter().map(|p| (p.id(), POOL_DEMOS)).collect();
    Ok(Preset {
        family: Family::BlockStacking,
        targets: vec![(TARGET.id(), TARGET_DEMOS)],
        pool,
        note: format!(
            "paper: {TARGET_DEMOS} target demos of {}, {POOL_DEMOS} demos each of the pool; \
             pool of {t}: the paper's three first, then the other pairs in an order drawn \
             with seed {POOL_DRAW_SEED} (Fisher-Yates, ChaCha8)",
            TARGET.name()
        ),
    })
}

/// The preset for the argument of `blockstacking:<arg>`.
pub(crate) fn with_argument(arg: &str) -> Result<Preset> {
    let t: usize = arg.trim().parse().map_err(|_| {
        EnvError::InvalidOptions(format!(
            "preset `blockstacking:{arg}`: the argument is the number of pool tasks (1 to 19)"
        ))
    })?;
    with_pool_tasks(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_pool_and_nested_larger_ones() {
        let p = preset().unwrap();
        assert_eq!(
            p.targets,
            vec![("MPG-BlockStacking-PurpleOnBlue-v0".to_string(), 25)]
        );
        let ids: Vec<&str> = p.pool.iter().map(|(i, _)| i.as_str()).collect();
        assert_eq!(
            ids,
            [
                "MPG-BlockStacking-PurpleOnGreen-v0",
                "MPG-BlockStacking-BlackOnBlue-v0",
                "MPG-BlockStacking-GreenOnWhite-v0"
            ]
        );
        assert!(p.pool.iter().all(|(_, n)| *n == 200));
        let order = pool_order();
        assert_eq!(order.len(), 19);
        assert!(!order.contains(&TARGET));
        let small = with_pool_tasks(2).unwrap();
        let big = with_pool_tasks(8).unwrap();
        assert_eq!(small.pool[..], p.pool[..2]);
        assert_eq!(big.pool[..3], p.pool[..]);
        assert_eq!(big.pool.len(), 8);
        let all = crate::registry::ids();
        assert!(big.pool.iter().all(|(id, _)| all.contains(&id.as_str())));
        for bad in ["0", "20", "x", "-1"] {
            let e = with_argument(bad).unwrap_err().to_string();
            assert!(e.contains("pool"), "{bad}: {e}");
        }
        assert_eq!(with_argument("4").unwrap().pool.len(), 4);
    }
}
