//! Block Stacking: SPiRL's block stacking (five coloured blocks, pick one and put it on
//! another) re-made on rapier3d with the shared rig.
//!
//! ## Description
//! Five cubes of edge 0.08 — purple, blue, green, black, white — stand on a table in a row
//! along x, in a random order at random places. The rig's floating two-finger gripper
//! ([`crate::sim`]) moves in the vertical x–z plane through that row (the paper's "x–z
//! plane"; SPiRL's y–z) and closes its fingers along x. Task "X on Y" is to pick block X
//! and set it on block Y; the 20 ordered pairs are 20 tasks:
//!
//! | id | task |
//! |---|---|
//! | `MPG-BlockStacking-<X>On<Y>-v0` | X on Y, for X ≠ Y in purple, blue, green, black, white |
//! | `MPG-BlockStacking-v0` | PurpleOnBlue, the paper's target task |
//!
//! The paper's multi-task data come from PurpleOnGreen, BlackOnBlue and GreenOnWhite.
//!
//! ## Physics
//! The rig's settings (80 Hz control, one pipeline step with
//! [`crate::sim::SOLVER_ITERATIONS`] TGS substeps, contact softness 300 Hz, kinematic palm,
//! 20 N force-based finger servos), with two differences, both so that a block is held, and
//! let go, centred: the fingers use the rig's mirrored drive
//! ([`crate::sim::FingerDrive::Mirrored`]), which pulls a held block back under the palm
//! (with independent servos, both saturated on it, it drifted with the fingers), and rapier's
//! contact recycling is off (a recycled contact from the approach pushed a closing finger
//! off the block). See docs/BENCHMARKS.md, Block Stacking.
//! Blocks are free dynamic bodies of 0.1 kg with friction
//! 1, the mass the rig's grasp was tuned for (`rapier-notes.md`): a block that is let go
//! falls and tumbles, one set down on another rests there. The palm is 16 mm thick and
//! its fingers reach 48 mm below the hand, so a grasp holds the upper part of a block, the
//! palm just clear of its top face.
//!
//! ## Action Space (3, `f32` in [−1, 1])
//! `a[0]` moves the hand target along x and `a[1]` along z by `0.01 · a` metres per step,
//! clipped to the hand bounds x ∈ [−0.55, 0.55], z ∈ [0.05, 0.5] (y stays 0); `a[2]` sets
//! the fingers from open (−1) to closed (+1), continuously (the paper's "degree of the
//! gripper's opening"; SPiRL discretises it).
//!
//! ## Observation Space (43, `f32`)
//! SPiRL's `flatten_block_obs` layout with velocities and quaternions:
//!
//! | index | value |
//! |---|---|
//! | 0–2 | hand position (palm centre) |
//! | 3–5 | hand velocity over the last step, m/s |
//! | 6 | gripper opening: finger distance / 0.1, clipped to [0, 1] (the rig's) |
//! | 7 | finger position: mean distance of the fingers from the palm centre, m (0.06 open) |
//! | 8–22 | block positions, purple, blue, green, black, white |
//! | 23–42 | block orientations as quaternions (w, x, y, z), same order |
//!
//! Positions are clipped to ±2 (SPiRL's `clip_obs`). The observation does not say which
//! pair is the task.
//!
//! ## Rewards
//! Sparse: 1 in every step whose state succeeds, else 0. Success is SPiRL's `task_complete`
//! for the pair: X stacked on Y (|dx|, |dy| < 0.04 and |dz − 0.08| < 0.005), the fingers
//! open (each more than [`OPEN_FINGER`] from the palm centre) and the hand more than 0.2
//! above X. Info keys: `grasp_success` (both fingers touch X), `obj_to_target` (distance
//! from X to its place on Y).
//!
//! ## Starting State
//! Block centres at y = 0 on the table, x drawn uniformly over every arrangement within
//! ±0.45 whose neighbours stand at least 0.14 apart (room for the open fingers beside each
//! block), colours in a random order, upright. The hand starts at z = 0.3 over a random
//! x in ±0.4 with the fingers open.
//!
//! ## Episode End
//! Truncated at the horizon (500). Terminated on success only with `terminate_on_success`,
//! which is off by default for outside users (gymnasium style) and on in the trainer's
//! family defaults (`train/configs/blockstacking.json`), as the paper's runs and SPiRL's
//! env end at task completion.
//!
//! ## Arguments
//! `horizon`, `terminate_on_success` (see [`crate::EnvOptions`]); the family has no options
//! of its own.
//!
//! ## Expert
//! [`StackingExpert`] ([`expert`]): closed-loop and memoryless, a function of the
//! observation alone with its motion blended in funnels (over X, down, grasp, lift, carry
//! over Y, down, release, retreat), with noisy sub-goals drawn per episode and Gaussian
//! noise on the movement actions.

pub mod blocks;
mod env;
pub mod expert;
pub(crate) mod preset;

pub use blocks::{Colour, IDS, Pair, TARGET};
pub use env::{
    ACT_DIM, BlockStacking, CAMERA, Episode, Evaluation, HORIZON, INFO_KEYS, OBS_DIM, OPEN_FINGER,
    make, make_task_env, obs_bounds,
};
pub use expert::StackingExpert;
pub use preset::{pool_order, with_pool_tasks};

use crate::Env;
use crate::error::Result;
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::spec::Family;

/// The pair an index of [`IDS`] names (the last is the default id, the target).
fn pair_of(i: usize) -> Pair {
    Pair::all().get(i).copied().unwrap_or(TARGET)
}

/// Registry entries take plain function pointers: one per index into [`IDS`].
fn make_id<const I: usize>(o: &EnvOptions) -> Result<Box<dyn Env>> {
    make(IDS[I], pair_of(I), o)
}

/// A registry constructor.
type MakeFn = fn(&EnvOptions) -> Result<Box<dyn Env>>;

const MAKERS: [MakeFn; 21] = [
    make_id::<0>,
    make_id::<1>,
    make_id::<2>,
    make_id::<3>,
    make_id::<4>,
    make_id::<5>,
    make_id::<6>,
    make_id::<7>,
    make_id::<8>,
    make_id::<9>,
    make_id::<10>,
    make_id::<11>,
    make_id::<12>,
    make_id::<13>,
    make_id::<14>,
    make_id::<15>,
    make_id::<16>,
    make_id::<17>,
    make_id::<18>,
    make_id::<19>,
    make_id::<20>,
];

/// The registry entries: the 20 pairs, then the default id.
pub(crate) fn entries() -> Vec<Entry> {
    IDS.iter()
        .zip(MAKERS)
        .map(|(id, m)| Entry::new(id, Family::BlockStacking, m))
        .collect()
}

/// The pair of a registered Block Stacking id (`None` for any other id).
pub fn pair_for_id(id: &str) -> Option<Pair> {
    IDS.iter().position(|&i| i == id).map(pair_of)
}

#[cfg(test)]
mod tests;
