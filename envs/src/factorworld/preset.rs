//! FactorWorld's dataset preset: the paper's seven target tasks with their demo counts, and
//! the multi-task pool drawn from the 18 pool tasks.

use rand::{RngExt, SeedableRng};

use super::PoolTask;
use crate::dataset::Preset;
use crate::error::{EnvError, Result};
use crate::spec::Family;

/// Seed of the pool draw.
const POOL_DRAW_SEED: u64 = 2023;
/// Number of pool tasks drawn.
const POOL_TASKS: usize = 10;

/// The target tasks with their demos, and the pool: 10 of the 18 pool tasks drawn with a
/// fixed seed, 200 demos each.
pub(crate) fn preset() -> Result<Preset> {
    let ids = crate::registry::ids();
    let have = |id: &str| ids.contains(&id);
    let targets: Vec<(String, usize)> = [
        ("MPG-DrawerOpen-v0", 5),
        ("MPG-DoorLock-v0", 10),
        ("MPG-DoorUnlock-v0", 5),
        ("MPG-PlateSlideBack-v0", 5),
        ("MPG-DoorOpen-v0", 2),
        ("MPG-LeverPull-v0", 25),
        ("MPG-ButtonPressWall-v0", 10),
    ]
    .iter()
    .filter(|(id, _)| have(id))
    .map(|(id, n)| (id.to_string(), *n))
    .collect();
    if targets.is_empty() {
        return Err(EnvError::NotImplemented(
            "no FactorWorld task is registered yet".into(),
        ));
    }
    // The paper: 10 pool tasks drawn from Meta-World's 18 with a fixed seed, 200 demos
    // each. The 18 are shuffled once (Fisher-Yates on ChaCha8 seeded with
    // POOL_DRAW_SEED); the pool is the first 10 of that order that are registered, so
    // it is exactly the paper's draw once all 18 exist, and a task not built yet is
    // skipped (and named in the note) rather than faked.
    let mut order: Vec<&str> = PoolTask::ALL.iter().map(|p| p.id()).collect();
    let mut rng = crate::env::Rng::seed_from_u64(POOL_DRAW_SEED);
    for i in (1..order.len()).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    let drawn: Vec<&str> = order.iter().copied().filter(|id| have(id)).collect();
    if drawn.len() >= POOL_TASKS {
        let pool: Vec<(String, usize)> = drawn[..POOL_TASKS]
            .iter()
            .map(|id| (id.to_string(), 200))
            .collect();
        let last = order
            .iter()
            .position(|id| *id == drawn[POOL_TASKS - 1])
            .unwrap_or(order.len() - 1);
        let skipped: Vec<&str> = order[..=last]
            .iter()
            .copied()
            .filter(|id| !have(id))
            .collect();
        Ok(Preset {
            family: Family::FactorWorld,
            targets,
            pool,
            note: format!(
                "paper: {POOL_TASKS} of the 18 pool tasks drawn with seed \
                 {POOL_DRAW_SEED} (Fisher-Yates, ChaCha8), 200 demos each; draw order {}; \
                 skipped as not yet registered: {}",
                order.join(", "),
                if skipped.is_empty() {
                    "none".to_string()
                } else {
                    skipped.join(", ")
                }
            ),
        })
    } else {
        // Too few pool tasks registered: the pool is the registered target tasks
        // (each target's training leaves its own task out).
        let pool = targets.iter().map(|(id, _)| (id.clone(), 200)).collect();
        Ok(Preset {
            family: Family::FactorWorld,
            targets,
            pool,
            note: "pool drawn from the FactorWorld target tasks until 10 pool tasks exist".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The draw runs over the one list of pool tasks; this is the list the preset drew from
    /// when it kept its own copy, in its order, so the draw (and every dataset) is unchanged.
    #[test]
    fn the_pool_list_is_the_one_the_draw_was_made_on() {
        let ids: Vec<&str> = PoolTask::ALL.iter().map(|p| p.id()).collect();
        assert_eq!(
            ids,
            [
                "MPG-Reach-v0",
                "MPG-Push-v0",
                "MPG-PickPlace-v0",
                "MPG-DialTurn-v0",
                "MPG-DrawerClose-v0",
                "MPG-ButtonPress-v0",
                "MPG-PegInsertSide-v0",
                "MPG-WindowOpen-v0",
                "MPG-SweepInto-v0",
                "MPG-Basketball-v0",
                "MPG-DoorClose-v0",
                "MPG-FaucetOpen-v0",
                "MPG-Hammer-v0",
                "MPG-HandlePressSide-v0",
                "MPG-PickOutOfHole-v0",
                "MPG-PlateSlide-v0",
                "MPG-PlateSlideSide-v0",
                "MPG-HandlePull-v0",
            ]
        );
    }
}
