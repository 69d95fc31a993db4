//! FactorWorld: Meta-World's table-top manipulation tasks with FactorWorld's factors of
//! variation, re-made on rapier3d.
//!
//! ## Description
//! A floating two-finger gripper over a table, driven like Meta-World's mocap: each step moves
//! the hand target by at most 1 cm per axis and sets the finger servo. Every task is built on
//! the shared rapier rig ([`crate::sim`]: table, gripper, contact settings, renderer) and
//! adds its fixture with rapier joints and limits, in its own file under [`tasks`] (which
//! also holds its success test and its expert's phases). The seven target tasks of the paper:
//!
//! | id | fixture | success (Meta-World's `evaluate_state`) |
//! |---|---|---|
//! | `MPG-DrawerOpen-v0` | drawer on a prismatic joint (0.2 m travel, damping 2) | ‖handle − goal‖ ≤ 0.03 |
//! | `MPG-DoorLock-v0` | lock lever on a hinge (0–π/2) on a fixed door | \|goal_z − tip_z\| ≤ 0.02 |
//! | `MPG-DoorUnlock-v0` | the same lever, starting locked | \|goal_x − tip_x\| ≤ 0.02 |
//! | `MPG-PlateSlideBack-v0` | puck on two slides (x ±0.2, y −0.3–0.05, damping 1) | ‖puck − goal‖ ≤ 0.07 |
//! | `MPG-DoorOpen-v0` | door on a hinge (−2–0 rad) with a handle | \|handle_x − goal_x\| ≤ 0.08 |
//! | `MPG-LeverPull-v0` | lever (radius 0.2) on a hinge (0–π/2) | \|θ − π/2\| ≤ π/24 |
//! | `MPG-ButtonPressWall-v0` | button on a prismatic joint (0.06 travel) behind a 0.2 m wall | \|goal_y − face_y\| ≤ 0.03 |
//!
//! The 18 tasks of the paper's multi-task pool ([`PoolTask::ALL`], the one list of them) are
//! built on the same scene, reusing the target fixtures where Meta-World does (the drawer,
//! the door, the button box, the puck on two slides) and adding free objects (puck, cube,
//! ball, peg, hammer and nail) and other fixtures:
//!
//! | id | what moves | success (Meta-World's `evaluate_state`) |
//! |---|---|---|
//! | `MPG-Reach-v0` | the hand to a point in the air (a free cube lies on the table, unused) | ‖tcp − goal‖ ≤ 0.05 |
//! | `MPG-Push-v0` | a free puck (r 0.025) over the table | ‖puck − goal‖ ≤ 0.05 |
//! | `MPG-PickPlace-v0` | a free cube (0.04), picked up and carried to a point 0.2 m up | ‖cube − goal‖ ≤ 0.07 |
//! | `MPG-SweepInto-v0` | a free cube (0.04) to the hole's place, a marked disc | ‖cube − goal‖ ≤ 0.05 |
//! | `MPG-Basketball-v0` | a free ball (r 0.025), lifted over a square ring 0.25 m up and lowered in | ‖ball − ring centre‖ ≤ 0.08 |
//! | `MPG-PickOutOfHole-v0` | a free cube lifted out of a 0.05 deep pit to a point 0.2 m up | ‖cube − goal‖ ≤ 0.07 |
//! | `MPG-Hammer-v0` | a free hammer, grasped and swung into a nail on a slide (0.1, damping 2) in a box; `obs[11:18]` is the nail head | nail driven > 0.09 |
//! | `MPG-PegInsertSide-v0` | a free peg (0.12 long, a knob on its rear for the fingers) lifted and slid head first into a hole in a box | ‖peg head − goal‖ ≤ 0.07 (the goal 4 cm inside the hole) |
//! | `MPG-DrawerClose-v0` | the target drawer, starting 0.15 m open | ‖handle − goal‖ ≤ 0.065 |
//! | `MPG-ButtonPress-v0` | the target button box without its wall | \|goal_y − face_y\| ≤ 0.02 |
//! | `MPG-DoorClose-v0` | the target door, starting open at −π/2 | ‖handle − goal‖ ≤ 0.08 |
//! | `MPG-PlateSlide-v0` | the puck on two slides, pushed away from the robot | ‖puck − goal‖ ≤ 0.07 |
//! | `MPG-PlateSlideSide-v0` | the puck on two slides, pushed sideways (−x) | ‖puck − goal‖ ≤ 0.07 |
//! | `MPG-HandlePressSide-v0` | a handle on a vertical slide (0.1, damping 30), pressed down | ‖tip − goal‖ ≤ 0.02 |
//! | `MPG-HandlePull-v0` | the same handle facing the robot, starting pressed, pulled up | ‖tip − goal‖ ≤ 0.05 |
//! | `MPG-WindowOpen-v0` | a window pane on a horizontal slide (0.2, damping 2) | ‖handle − goal‖ ≤ 0.05 |
//! | `MPG-DialTurn-v0` | a dial on a vertical hinge, turned by a peg on its rim | ‖peg − goal‖ ≤ 0.07 |
//! | `MPG-FaucetOpen-v0` | a faucet arm (0.175) on a vertical hinge (±π/2) | ‖arm end − goal‖ ≤ 0.07 |
//!
//! The coordinates are Meta-World's (z up, table top centre at (0, 0.6, 0), the robot at
//! −y). Fixture geometry is ours (Meta-World's meshes are not), chosen so the same kind of
//! motion solves each task: handles are bars with a 6 cm slot behind them that the closed
//! fingers hook into; levers and buttons are pushed; where Meta-World's geometry is a mesh
//! we use boxes and cylinders. Where our geometry forced a change of a Meta-World number,
//! the constant in the task's file says so (the drawer travels 0.2 m, the distance to its
//! goal; the lock lever has no gravity, standing in for its detent).
//!
//! ## Physics
//! The rig's settings ([`crate::sim`], whose docs say why): rapier3d 0.36, z up, gravity
//! −9.81, one pipeline step per 12.5 ms control step (80 Hz) with
//! [`crate::sim::SOLVER_ITERATIONS`] TGS substeps, contact softness 300 Hz / ζ 10, the palm
//! kinematic (moved exactly to the mocap target), fingers dynamic on prismatic joints with
//! force-based position motors (20 N). None of the seven target tasks lifts an object;
//! PickPlace, PickOutOfHole, Basketball, Hammer and PegInsertSide lift and carry theirs at
//! the same setting, and no task raises the iteration count. What made those grasps hold
//! is in the experts: they wait for the fingers to finish closing before lifting, carry the
//! ball and the hammer slowly (a body held at two points turns freely about the line
//! between the pads), grip the hammer at its centre of mass, and centre on the peg's knob
//! before closing.
//!
//! The kinematic palm would pass through fixed parts (rapier computes no kinematic–fixed
//! contacts), so each step's hand motion is shape-cast against the static fixture parts
//! and stopped and slid at contact, as the arm's contacts stop Meta-World's mocap; without
//! it a random policy could open the drawer from behind, through its case.
//!
//! Speed: `cargo test --release -p mpg-envs --test factorworld_release throughput --
//! --nocapture` measures steps per second under Meta-World's bench protocol (5000 steps,
//! reset every 500, policy time included); the figures are in `docs/BENCHMARKS.md`. The
//! scripted experts step slower than random actions, because a hooked handle keeps many
//! contact points in the solver every substep.
//!
//! ## Observation space (42, `f32`)
//! | index | value |
//! |---|---|
//! | 0–2 | hand position (palm centre) |
//! | 3 | gripper opening: finger distance / 0.1, clipped to [0, 1] (0.2 closed, 1 open) |
//! | 4–6 | the task's reference point: drawer handle, lock tip, puck centre, door handle, lever tip, button face; object centre, handle tip, peg, arm end in the pool |
//! | 7–10 | that part's orientation quaternion (w, x, y, z) |
//! | 11–17 | second object slot: Hammer's nail head (pool); zero elsewhere (no target task has one) |
//! | 18–35 | the previous step's 0–17 (a copy of the current at reset) |
//! | 36–38 | goal position when `observe_goal`, else zeros (the default, as in the paper) |
//! | 39–41 | table position (top centre) |
//!
//! Values are clipped to the (finite) bounds of the space.
//!
//! ## Action space (4, `f32` in [−1, 1])
//! `a[0:3]` moves the hand target by `0.01 · a` metres, clipped to the hand bounds
//! (Meta-World's (−0.5, 0.4, 0.05)–(0.5, 1, 0.5), shifted with the table; its z_low of −0.15
//! for the lock and lever tasks is raised to 0.05 because our fingers would otherwise enter
//! the table). `a[3]` sets the fingers from open (−1) to closed (+1).
//!
//! ## Rewards
//! Sparse, FactorWorld style: 1 in every step whose state succeeds, else 0. Info keys:
//! `near_object` (pad centre within 0.05 of the reference point), `grasp_success` (the gripper
//! touches the task's moving part), `obj_to_target` (the quantity the success test
//! thresholds: metres, radians for the lever).
//!
//! ## Starting state
//! FactorWorld keeps Meta-World's `random_init` off, so fixtures sit at their default place
//! on the table and all variation comes from the factors ([`factors`], FactorWorld's
//! `data.yaml` ranges), each on by default and switchable in `EnvOptions.factors`:
//! - `table_pos`: the table and everything on it, the goal and the hand bounds move by
//!   Δ ∈ x ±0.025, y ±0.1, z −0.08–0.
//! - `arm_pos`: the hand starts at its default + Δ ∈ x ±0.5, y −0.2–0.4, z −0.15–0.1, clipped
//!   to the hand bounds and resampled (up to 50 times) while the gripper would overlap a
//!   fixture (or, for Reach, start within 0.1 of its goal).
//! - `distractors` (default 2, at most 8): boxes, cylinders, spheres, capsules and convex
//!   hulls from 100 training or 70 evaluation prototypes (`distractor_split`), scaled
//!   0.3–0.8, random yaw, placed on the table without overlapping fixtures, the region where
//!   the task's part moves, the gripper or each other; resampled every reset. They are
//!   dynamic bodies that collide with everything. Kept out of the task's way like this,
//!   the experts never touch them (the demos are the same bytes without them);
//!   `distractor_placement: "table"` lets them stand anywhere on the placement area, in the
//!   task's way too, as FactorWorld's uniform placement does ([`crate::Placement`]).
//! - `object_pos` / `object_size` act on free objects only; the target tasks (and the pool's
//!   articulated tasks) have none, so setting either to `true` there is an `InvalidOptions`
//!   error (as FactorWorld's `object_pos` wrapper does nothing there). On the pool tasks with
//!   a free object (Reach, Push, PickPlace, SweepInto, Basketball, PickOutOfHole, Hammer,
//!   PegInsertSide) **object position** is on by default (FactorWorld applies it to every
//!   task with a free `objjoint`): the object starts at its default place + Δ with
//!   Δ ∈ x ±0.3, y −0.1–0.2, and a random turn about the vertical (FactorWorld adds its
//!   angle to an Euler angle of the object's quaternion; on a puck or cube only a turn about
//!   the vertical keeps it resting on the table). The hammer and the peg are not turned (the
//!   handle must lie across the fingers, the peg must point into its fixed hole);
//!   PickOutOfHole's pit moves with its cube. A start too near the goal is drawn again (up
//!   to 50 times; each task's file says how near), so an episode never begins solved.
//!   **Object size** (scale 0.7–1.6 of the object's dimensions, FactorWorld's
//!   `object_size`) is off unless asked for, as `FactorOptions::object_size` documents: the
//!   experts are written for the default sizes and succeed less often with it on, so
//!   datasets with it on keep fewer episodes.
//!
//! The fingers start open.
//!
//! ## Episode end
//! Truncated at the horizon (500). Terminated on success only with `terminate_on_success`.
//!
//! ## Arguments
//! `horizon`, `terminate_on_success`, `observe_goal`, `factors` (see [`crate::EnvOptions`]).
//!
//! ## Experts
//! [`experts::FactorWorldExpert`]: stateless scripted phases on the observation only
//! (`obs[0:11]`, the nail head for Hammer, and the table position), one script per task in
//! its file, with σ = 0.002 Gaussian action noise seeded by `Policy::reset`: pushes with
//! the closed fingers for the articulated tasks, and for the free objects a grasp at table
//! height, then a slide or carry to the goal (Meta-World's push and sweep policies also
//! close on the object and drag it).

mod env;
pub mod experts;
pub mod factors;
mod kind;
mod moves;
mod obs;
pub(crate) mod options;
mod parts;
pub(crate) mod preset;
mod task;
pub mod tasks;

pub use env::{FactorWorld, HORIZON, make, make_task_env};
pub use experts::FactorWorldExpert;
pub use obs::{INFO_KEYS, OBS_DIM, obs_bounds};
pub use parts::{TABLE_DEFAULT, TABLE_HALF_XY};
pub use tasks::{PoolTask, TaskKind};

use crate::Env;
use crate::error::Result;
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::spec::Family;

/// Every pool task is registered: each one's expert passes the suite's bar, which the
/// release tests check.
pub const POOL_REGISTERED: &[PoolTask] = &PoolTask::ALL;

/// The pool tasks' ids, in [`PoolTask::ALL`]'s order (the paper's).
pub fn pool_ids() -> Vec<&'static str> {
    PoolTask::ALL.iter().map(|p| p.id()).collect()
}

/// A registry constructor.
type MakeFn = fn(&EnvOptions) -> Result<Box<dyn Env>>;

/// Registry entries take plain function pointers: one per index into the task lists.
fn make_target<const I: usize>(o: &EnvOptions) -> Result<Box<dyn Env>> {
    make(TaskKind::ALL[I], o)
}

fn make_pool<const I: usize>(o: &EnvOptions) -> Result<Box<dyn Env>> {
    make(TaskKind::Pool(POOL_REGISTERED[I]), o)
}

const TARGET_MAKERS: [MakeFn; 7] = [
    make_target::<0>,
    make_target::<1>,
    make_target::<2>,
    make_target::<3>,
    make_target::<4>,
    make_target::<5>,
    make_target::<6>,
];

const POOL_MAKERS: [MakeFn; 18] = [
    make_pool::<0>,
    make_pool::<1>,
    make_pool::<2>,
    make_pool::<3>,
    make_pool::<4>,
    make_pool::<5>,
    make_pool::<6>,
    make_pool::<7>,
    make_pool::<8>,
    make_pool::<9>,
    make_pool::<10>,
    make_pool::<11>,
    make_pool::<12>,
    make_pool::<13>,
    make_pool::<14>,
    make_pool::<15>,
    make_pool::<16>,
    make_pool::<17>,
];

const _: () = assert!(POOL_MAKERS.len() == POOL_REGISTERED.len());

/// The registry entries: the targets, then the pool, each in the paper's order.
pub(crate) fn entries() -> Vec<Entry> {
    let f = Family::FactorWorld;
    let targets = TaskKind::ALL.iter().zip(TARGET_MAKERS);
    let pool = POOL_REGISTERED
        .iter()
        .map(|&p| TaskKind::Pool(p))
        .zip(POOL_MAKERS);
    targets
        .map(|(k, m)| (*k, m))
        .chain(pool)
        .map(|(k, m)| Entry::new(k.id(), f, m))
        .collect()
}
