//! FactorWorld: Meta-World's table-top manipulation tasks with FactorWorld's factors of
//! variation, re-made on rapier3d.
//!
//! ## Description
//! A floating two-finger gripper over a table, driven like Meta-World's mocap: each step moves
//! the hand target by at most 1 cm per axis and sets the finger servo. Seven target tasks of
//! the paper are built on one shared scene ([`scene`]); each adds its fixture with rapier
//! joints and limits ([`tasks`]):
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
//! The 18 tasks of the paper's multi-task pool (`MPG-Reach-v0` … `MPG-HandlePull-v0`) are
//! built on the same scene in [`pool`], with their free objects (puck, cube, ball, peg,
//! hammer and nail) and fixtures; the module's docs list them with their success tests.
//!
//! The coordinates are Meta-World's (z up, table top centre at (0, 0.6, 0), the robot at
//! −y). Fixture geometry is ours (Meta-World's meshes are not), chosen so the same kind of
//! motion solves each task: handles are bars with a 6 cm slot behind them that the closed
//! fingers hook into; levers and buttons are pushed. Where our geometry forced a change of a
//! Meta-World number, the constant in [`tasks`] says so (the drawer travels 0.2 m, the
//! distance to its goal; the lock lever has no gravity, standing in for its detent).
//!
//! ## Physics
//! rapier3d 0.36, z up, gravity −9.81. One pipeline step per 12.5 ms control step (80 Hz)
//! with [`scene::SOLVER_ITERATIONS`] = 4 TGS substeps, contact softness 300 Hz / ζ 10, the
//! palm kinematic (position-based, moved exactly to the mocap target), fingers dynamic on
//! prismatic joints with force-based position motors (20 N). `rapier-notes.md` measured
//! 1 × 4 as the cheapest setting that still holds a grasped cube (vslip 1 mm); none of the
//! seven target tasks lifts an object, and the unit test `grasps_lifts_and_holds_a_cube`
//! checks the grasp at this setting. 1 × 8 costs about twice as much for no change in
//! these tasks. `enhanced-determinism` is not enabled: the same binary gives bit-identical
//! episodes (fresh world per reset, fixed insertion order), which is what the suite promises.
//!
//! The kinematic palm would pass through fixed parts (rapier computes no kinematic–fixed
//! contacts), so each step's hand motion is shape-cast against the static fixture parts
//! (the gripper's bounding box) and stopped and slid at contact, as the arm's contacts stop
//! Meta-World's mocap. Without it a random policy opened the drawer from behind, through its
//! case (5 % of episodes); with it random success is 0–2 % per task.
//!
//! Speed (release, one thread, Meta-World's bench protocol: 5000 steps, reset every 500,
//! policy time included; `cargo test --release -p mpg-envs --test factorworld_release
//! throughput -- --nocapture`), measured on the shared 2-core box under load average ~9, so
//! noisy: random actions 30–43k steps/s (door-lock 41k, drawer-open 32k, vs Meta-World's 3.0k
//! and 4.5k there); the scripted experts 4–14k steps/s, because a hooked handle keeps ~40
//! contact points in the solver every substep.
//!
//! ## Observation space (42, `f32`)
//! | index | value |
//! |---|---|
//! | 0–2 | hand position (palm centre) |
//! | 3 | gripper opening: finger distance / 0.1, clipped to [0, 1] (0.2 closed, 1 open) |
//! | 4–6 | the task's reference point: drawer handle, lock tip, puck centre, door handle, lever tip, button face |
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
//!   fixture.
//! - `distractors` (default 2, at most 8): boxes, cylinders, spheres, capsules and convex
//!   hulls from 100 training or 70 evaluation prototypes (`distractor_split`), scaled
//!   0.3–0.8, random yaw, placed on the table without overlapping fixtures, the region where
//!   the task's part moves, the gripper or each other; resampled every reset. They are
//!   dynamic bodies that collide with everything.
//! - `object_pos` / `object_size` act on free objects only; the target tasks (and the pool's
//!   articulated tasks) have none, so setting either to `true` there is an `InvalidOptions`
//!   error. On the pool tasks with a free object `object_pos` is on by default and
//!   `object_size` off ([`pool`] has the ranges and why).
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
//! [`experts::FactorWorldExpert`]: stateless scripted phases on the observation only, with
//! σ = 0.002 Gaussian action noise seeded by `Policy::reset`.

pub mod experts;
pub mod factors;
pub(crate) mod options;
pub mod pool;
pub(crate) mod preset;
mod render;
pub mod scene;
pub mod tasks;

use std::sync::Arc;

use rapier3d::math::Vector;

use crate::Env;
use crate::env::{Policy, Rng, Task, TaskEnv};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

use factors::{Factors, Placed};
pub use pool::PoolTask;
use scene::{Scene, TABLE_DEFAULT};
use tasks::{Evaluation, Fixture, TaskKind};

pub use experts::FactorWorldExpert;

/// Observation length.
pub const OBS_DIM: usize = 42;
/// Default horizon (Meta-World's `max_path_length`).
pub const HORIZON: u32 = 500;
/// Info keys, in order.
pub const INFO_KEYS: [&str; 3] = ["near_object", "grasp_success", "obj_to_target"];

/// One FactorWorld task: the fixture, the factors, and the current episode's world.
pub struct FactorWorld {
    kind: TaskKind,
    factors: Factors,
    observe_goal: bool,
    episode: Option<Episode>,
}

struct Episode {
    scene: Scene,
    fixture: Fixture,
    distractors: Vec<Placed>,
    prev: [f32; 18],
    last: Evaluation,
}

/// The bounds of the observation box.
pub fn obs_bounds() -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![0.0f32; OBS_DIM];
    let mut hi = vec![0.0f32; OBS_DIM];
    let mut set = |i: usize, l: [f32; 3], h: [f32; 3]| {
        lo[i..i + 3].copy_from_slice(&l);
        hi[i..i + 3].copy_from_slice(&h);
    };
    for base in [0, 18] {
        set(base, [-0.6, 0.25, -0.1], [0.6, 1.15, 0.6]);
        set(base + 4, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
        set(base + 11, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
    }
    set(36, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
    let (tlo, thi) = factors::TABLE_RANGE;
    let t0 = TABLE_DEFAULT + tlo;
    let t1 = TABLE_DEFAULT + thi;
    set(39, t0.to_array(), t1.to_array());
    for base in [0, 18] {
        lo[base + 3] = 0.0;
        hi[base + 3] = 1.0;
        for k in [7, 8, 9, 10, 14, 15, 16, 17] {
            lo[base + k] = -1.0;
            hi[base + k] = 1.0;
        }
    }
    (lo, hi)
}

impl FactorWorld {
    /// The task `kind` with `options` (validated).
    pub fn new(kind: TaskKind, options: &EnvOptions) -> Result<Self> {
        Ok(FactorWorld {
            kind,
            factors: Factors::resolve(kind, options.factors.as_ref())?,
            observe_goal: options.observe_goal.unwrap_or(false),
            episode: None,
        })
    }

    /// Which task.
    pub fn kind(&self) -> TaskKind {
        self.kind
    }

    /// The resolved factor settings.
    pub fn factors(&self) -> &Factors {
        &self.factors
    }

    /// The current world (after the first reset).
    pub fn scene(&self) -> Option<&Scene> {
        self.episode.as_ref().map(|e| &e.scene)
    }

    /// The current fixture (after the first reset).
    pub fn fixture(&self) -> Option<&Fixture> {
        self.episode.as_ref().map(|e| &e.fixture)
    }

    /// Bodies and prototypes of the current distractors.
    pub fn distractors(&self) -> &[Placed] {
        self.episode.as_ref().map_or(&[], |e| &e.distractors)
    }

    fn build(&self, rng: &mut Rng) -> Episode {
        let delta = if self.factors.table_pos {
            factors::uniform_in(rng, factors::TABLE_RANGE)
        } else {
            Vector::ZERO
        };
        let table = TABLE_DEFAULT + delta;
        let (lo, hi) = self.kind.hand_bounds();
        let (lo, hi) = (lo + delta, hi + delta);
        let default_hand = self.kind.hand_init() + delta;
        let obj = pool::sample_object(self.kind, &self.factors, rng);
        let mut hand = default_hand;
        if self.factors.arm_pos {
            // Probe the fixture once with the hand at its default, then test shifted copies of
            // the gripper's box against the fixture's colliders.
            let mut probe = Scene::new(table, lo, hi, default_hand);
            self.kind.build_with(&mut probe, delta, &obj);
            for _ in 0..50 {
                let h = (default_hand + factors::uniform_in(rng, factors::ARM_RANGE)).clamp(lo, hi);
                if gripper_clear_at(&probe, h - default_hand)
                    && pool::hand_start_ok(self.kind, h, delta)
                {
                    hand = h;
                    break;
                }
            }
        }
        let mut scene = Scene::new(table, lo, hi, hand);
        let fixture = self.kind.build_with(&mut scene, delta, &obj);
        let distractors = factors::place_distractors(
            &mut scene,
            &fixture.keepout,
            self.factors.distractors,
            self.factors.split,
            rng,
        );
        Episode {
            scene,
            fixture,
            distractors,
            prev: [0.0; 18],
            last: Evaluation::default(),
        }
    }
}

/// Whether the gripper of `probe`, moved by `shift`, keeps 2 cm from every fixture collider.
fn gripper_clear_at(probe: &Scene, shift: Vector) -> bool {
    let (g0, g1) = probe.gripper_aabb();
    let g = (
        g0 + shift - Vector::splat(0.02),
        g1 + shift + Vector::splat(0.02),
    );
    probe
        .world
        .colliders
        .iter()
        .filter(|(h, c)| {
            let a = c.compute_aabb();
            !probe.gripper_colliders.contains(h) && a.maxs.x - a.mins.x < 1.0
        })
        .all(|(_, c)| {
            let a = c.compute_aabb();
            !(g.0.x < a.maxs.x
                && a.mins.x < g.1.x
                && g.0.y < a.maxs.y
                && a.mins.y < g.1.y
                && g.0.z < a.maxs.z
                && a.mins.z < g.1.z)
        })
}

impl Episode {
    fn write_obs(&mut self, observe_goal: bool, obs: &mut [f32]) {
        let s = &self.scene;
        let mut cur = [0.0f32; 18];
        cur[0..3].copy_from_slice(&s.hand().to_array());
        cur[3] = s.opening();
        let (p, q) = self.fixture.reference(s);
        cur[4..7].copy_from_slice(&p.to_array());
        cur[7..11].copy_from_slice(&q);
        if let Some((p2, q2)) = self.fixture.second_reference(s) {
            cur[11..14].copy_from_slice(&p2.to_array());
            cur[14..18].copy_from_slice(&q2);
        }
        obs[0..18].copy_from_slice(&cur);
        obs[18..36].copy_from_slice(&self.prev);
        if observe_goal {
            obs[36..39].copy_from_slice(&self.fixture.goal.to_array());
        } else {
            obs[36..39].fill(0.0);
        }
        obs[39..42].copy_from_slice(&s.table_pos.to_array());
        self.prev = cur;
        let (lo, hi) = bounds();
        for ((x, l), h) in obs.iter_mut().zip(lo).zip(hi) {
            *x = if x.is_finite() { x.clamp(*l, *h) } else { 0.0 };
        }
    }
}

fn bounds() -> &'static (Vec<f32>, Vec<f32>) {
    static B: std::sync::OnceLock<(Vec<f32>, Vec<f32>)> = std::sync::OnceLock::new();
    B.get_or_init(obs_bounds)
}

impl Task for FactorWorld {
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // The scene settles under rapier at reset; see `step` for the mode.
        let mut ep = crate::fp::flush_subnormals(|| self.build(rng));
        ep.last = ep.fixture.evaluate(&ep.scene);
        // At reset the previous frame is a copy of the current one (Meta-World).
        ep.write_obs(false, obs);
        let mut first = [0.0f32; 18];
        first.copy_from_slice(&obs[0..18]);
        ep.prev = first;
        ep.write_obs(self.observe_goal, obs);
        self.episode = Some(ep);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let Some(ep) = self.episode.as_mut() else {
            // TaskEnv never steps before a reset.
            obs.fill(0.0);
            return (0.0, false);
        };
        // Resting bodies' damped velocities decay into subnormals, and each operation on
        // one costs a microcode assist on x86: measured, a DoorLock step took less than
        // half the time with them flushed (`crate::fp`). Maze2D and the grid never produce
        // them, and there the mode switch itself would cost more than the step.
        crate::fp::flush_subnormals(|| {
            ep.scene.step_control(action);
            ep.last = ep.fixture.evaluate(&ep.scene);
        });
        ep.write_obs(self.observe_goal, obs);
        let success = ep.last.success;
        (if success { 1.0 } else { 0.0 }, success)
    }

    fn info(&self, out: &mut [f32]) {
        out.fill(0.0);
        if let Some(ep) = &self.episode {
            let (p, _) = ep.fixture.reference(&ep.scene);
            out[0] = f32::from(ep.scene.tcp().distance(p) <= 0.05);
            out[1] = f32::from(ep.scene.gripper_touches(ep.fixture.body));
            out[2] = ep.last.obj_to_target;
        }
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        Ok(Box::new(FactorWorldExpert::new(self.kind)))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let ep = self
            .episode
            .as_ref()
            .ok_or_else(|| EnvError::State("render called before reset".into()))?;
        render::draw(&ep.scene, width, height, out);
        Ok(())
    }
}

fn spec(kind: TaskKind, options: &EnvOptions, factors: &Factors) -> Result<EnvSpec> {
    options.reject_maze_fields("FactorWorld")?;
    let (low, high) = obs_bounds();
    let (hlo, hhi) = kind.hand_bounds();
    Ok(EnvSpec {
        id: kind.id().to_string(),
        family: Family::FactorWorld,
        task: kind.name().to_string(),
        observation_space: Space::Box { low, high },
        action_space: Space::uniform_box(4, -1.0, 1.0),
        horizon: options.horizon_or(HORIZON)?,
        info_keys: INFO_KEYS.iter().map(|s| s.to_string()).collect(),
        expert: format!("factorworld-scripted-{}", kind.metaworld_name()),
        renders: true,
        metadata: serde_json::json!({
            "metaworld_task": kind.metaworld_name(),
            "control_hz": 80,
            "physics": {
                "engine": "rapier3d 0.36",
                "pipeline_steps_per_control_step": scene::PIPELINE_STEPS,
                "solver_iterations": scene::SOLVER_ITERATIONS,
                "contact_softness_hz": 300.0,
                "grip_force_n": scene::GRIP_FORCE,
            },
            "hand_init": kind.hand_init().to_array(),
            "hand_bounds": [hlo.to_array(), hhi.to_array()],
            "table_default": TABLE_DEFAULT.to_array(),
            "observe_goal": options.observe_goal.unwrap_or(false),
            "factors": {
                "arm_pos": factors.arm_pos,
                "table_pos": factors.table_pos,
                "object_pos": factors.object_pos,
                "object_size": factors.object_size,
                "distractors": factors.distractors,
                "distractor_split": factors.split,
                "arm_range": [factors::ARM_RANGE.0.to_array(), factors::ARM_RANGE.1.to_array()],
                "table_range": [factors::TABLE_RANGE.0.to_array(), factors::TABLE_RANGE.1.to_array()],
            },
            "expert_noise": experts::EXPERT_NOISE,
        }),
        options: options.clone(),
    })
}

/// Make the FactorWorld task `kind` as an [`Env`].
pub fn make(kind: TaskKind, options: &EnvOptions) -> Result<Box<dyn Env>> {
    let task = FactorWorld::new(kind, options)?;
    let spec = Arc::new(spec(kind, options, &task.factors)?);
    Ok(Box::new(TaskEnv::new(spec, task)))
}

/// Make the FactorWorld task `kind` as a concrete [`TaskEnv`] (tests, tools).
pub fn make_task_env(kind: TaskKind, options: &EnvOptions) -> Result<TaskEnv<FactorWorld>> {
    let task = FactorWorld::new(kind, options)?;
    let spec = Arc::new(spec(kind, options, &task.factors)?);
    Ok(TaskEnv::new(spec, task))
}

pub(crate) fn entries() -> Vec<Entry> {
    fn drawer_open(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::DrawerOpen, o)
    }
    fn door_lock(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::DoorLock, o)
    }
    fn door_unlock(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::DoorUnlock, o)
    }
    fn plate_slide_back(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::PlateSlideBack, o)
    }
    fn door_open(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::DoorOpen, o)
    }
    fn lever_pull(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::LeverPull, o)
    }
    fn button_press_wall(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make(TaskKind::ButtonPressWall, o)
    }
    let f = Family::FactorWorld;
    let mut v = vec![
        Entry::new(TaskKind::DrawerOpen.id(), f, drawer_open),
        Entry::new(TaskKind::DoorLock.id(), f, door_lock),
        Entry::new(TaskKind::DoorUnlock.id(), f, door_unlock),
        Entry::new(TaskKind::PlateSlideBack.id(), f, plate_slide_back),
        Entry::new(TaskKind::DoorOpen.id(), f, door_open),
        Entry::new(TaskKind::LeverPull.id(), f, lever_pull),
        Entry::new(TaskKind::ButtonPressWall.id(), f, button_press_wall),
    ];
    v.extend(pool_entries());
    v
}

/// The pool tasks whose experts pass the suite's bar (≥ 95 % over 100 seeded episodes).
pub const POOL_REGISTERED: &[PoolTask] = &[
    PoolTask::Reach,
    PoolTask::Push,
    PoolTask::PickPlace,
    PoolTask::DialTurn,
    PoolTask::DrawerClose,
    PoolTask::ButtonPress,
    PoolTask::PegInsertSide,
    PoolTask::WindowOpen,
    PoolTask::SweepInto,
    PoolTask::Basketball,
    PoolTask::DoorClose,
    PoolTask::FaucetOpen,
    PoolTask::Hammer,
    PoolTask::HandlePressSide,
    PoolTask::PickOutOfHole,
    PoolTask::PlateSlide,
    PoolTask::PlateSlideSide,
    PoolTask::HandlePull,
];

/// A registry constructor.
type MakeFn = fn(&EnvOptions) -> Result<Box<dyn Env>>;

fn pool_entries() -> Vec<Entry> {
    // Registry entries take plain function pointers, so one small function per task.
    macro_rules! pool_fns {
        ($($task:ident),* $(,)?) => {
            vec![$({
                fn make_it(o: &EnvOptions) -> Result<Box<dyn Env>> {
                    make(TaskKind::Pool(PoolTask::$task), o)
                }
                (PoolTask::$task, make_it as MakeFn)
            }),*]
        };
    }
    let all: Vec<(PoolTask, MakeFn)> = pool_fns!(
        Reach,
        Push,
        PickPlace,
        DialTurn,
        DrawerClose,
        ButtonPress,
        PegInsertSide,
        WindowOpen,
        SweepInto,
        Basketball,
        DoorClose,
        FaucetOpen,
        Hammer,
        HandlePressSide,
        PickOutOfHole,
        PlateSlide,
        PlateSlideSide,
        HandlePull,
    );
    all.into_iter()
        .filter(|(p, _)| POOL_REGISTERED.contains(p))
        .map(|(p, m)| Entry::new(p.id(), Family::FactorWorld, m))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::options::FactorOptions;
    use rapier3d::parry::bounding_volume::BoundingVolume;

    fn opts(f: FactorOptions) -> EnvOptions {
        EnvOptions {
            factors: Some(f),
            ..EnvOptions::default()
        }
    }

    fn no_factors() -> FactorOptions {
        FactorOptions {
            arm_pos: false,
            table_pos: false,
            distractors: 0,
            ..FactorOptions::default()
        }
    }

    #[test]
    fn every_target_task_is_registered_with_a_valid_spec() {
        for kind in TaskKind::ALL {
            let env = crate::make(kind.id(), &EnvOptions::default()).unwrap();
            let s = env.spec();
            assert_eq!(s.family, Family::FactorWorld);
            assert_eq!((s.obs_dim(), s.act_dim(), s.horizon), (OBS_DIM, 4, HORIZON));
            assert!(s.info_keys.iter().any(|k| k == "near_object"));
            let Space::Box { low, high } = &s.observation_space else {
                panic!("box expected");
            };
            assert!(
                low.iter()
                    .zip(high)
                    .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
            );
        }
    }

    #[test]
    fn table_factor_moves_fixture_goal_and_hand_bounds_together() {
        let kind = TaskKind::DrawerOpen;
        let mut obs = vec![0.0; OBS_DIM];
        let mut fixed = make_task_env(kind, &opts(no_factors())).unwrap();
        fixed.reset(Some(3), &mut obs).unwrap();
        let moving_opts = opts(FactorOptions {
            table_pos: true,
            ..no_factors()
        });
        let mut moving = make_task_env(kind, &moving_opts).unwrap();
        moving.reset(Some(3), &mut obs).unwrap();
        let (a, b) = (fixed.task(), moving.task());
        let (sa, sb) = (a.scene().unwrap(), b.scene().unwrap());
        let d = sb.table_pos - sa.table_pos;
        assert!(d.length() > 1e-3, "the table did not move");
        let (fa, fb) = (a.fixture().unwrap(), b.fixture().unwrap());
        for diff in [
            fb.origin - fa.origin,
            fb.goal - fa.goal,
            sb.hand_low - sa.hand_low,
            sb.hand_high - sa.hand_high,
            sb.hand() - sa.hand(),
            fb.reference(sb).0 - fa.reference(sa).0,
        ] {
            assert!((diff - d).length() < 1e-5, "{diff:?} vs {d:?}");
        }
        // The table position is in the observation.
        assert!((Vector::new(obs[39], obs[40], obs[41]) - sb.table_pos).length() < 1e-6);
    }

    #[test]
    fn distractors_are_present_apart_and_solid() {
        let o = opts(FactorOptions {
            distractors: 4,
            ..FactorOptions::default()
        });
        let mut env = make_task_env(TaskKind::DoorLock, &o).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(Some(11), &mut obs).unwrap();
        let task = env.task();
        let scene = task.scene().unwrap();
        let ds = task.distractors();
        assert_eq!(ds.len(), 4);
        let boxes: Vec<_> = ds
            .iter()
            .map(|d| scene.world.bodies[d.body].colliders()[0])
            .map(|c| scene.world.colliders[c].compute_aabb())
            .collect();
        for (i, a) in boxes.iter().enumerate() {
            for b in &boxes[i + 1..] {
                assert!(!a.intersects(b), "distractors overlap");
            }
        }
        // Train and eval draw from disjoint prototype sets.
        assert!(ds.iter().all(|d| d.prototype < factors::TRAIN_SHAPES));
        let eval = opts(FactorOptions {
            distractors: 4,
            distractor_split: crate::Split::Eval,
            ..FactorOptions::default()
        });
        let mut env2 = make_task_env(TaskKind::DoorLock, &eval).unwrap();
        env2.reset(Some(11), &mut obs).unwrap();
        assert!(
            env2.task()
                .distractors()
                .iter()
                .all(|d| d.prototype >= factors::TRAIN_SHAPES)
        );
        // Put the hand over one and lower it: the fingers push on it.
        let mut scene = Scene::new(
            TABLE_DEFAULT,
            Vector::new(-0.5, 0.4, 0.05),
            Vector::new(0.5, 1.0, 0.5),
            Vector::new(0.0, 0.6, 0.12),
        );
        let proto = factors::Prototype::get(0);
        let (c, _, _) = proto.collider(0.5);
        let (body, _) = scene.add_dynamic(
            rapier3d::prelude::RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.6, 0.0)),
            vec![c],
        );
        let mut touched = false;
        for _ in 0..12 {
            scene.step_control(&[0.0, 0.0, -1.0, 1.0]);
            touched |= scene.gripper_touches(body);
        }
        assert!(touched, "the gripper passed through a distractor");
    }

    #[test]
    fn options_that_do_not_apply_are_errors() {
        let bad = opts(FactorOptions {
            object_pos: Some(true),
            ..FactorOptions::default()
        });
        let e = crate::make(TaskKind::PlateSlideBack.id(), &bad)
            .err()
            .unwrap();
        assert!(e.to_string().contains("object_pos"), "{e}");
        let e = crate::make_json(
            TaskKind::DoorOpen.id(),
            r#"{"factors": {"object_size": true}}"#,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("object_size"), "{e}");
        assert!(crate::make_json(TaskKind::DoorOpen.id(), r#"{"factors": {"bogus": 1}}"#).is_err());
        // `false` for a factor that cannot apply is fine: it says what is already true.
        assert!(
            crate::make_json(
                TaskKind::DoorOpen.id(),
                r#"{"factors": {"object_pos": false}}"#
            )
            .is_ok()
        );
    }

    #[test]
    fn goal_is_hidden_unless_asked_for() {
        let mut obs = vec![0.0; OBS_DIM];
        let mut env = crate::make(TaskKind::DoorLock.id(), &EnvOptions::default()).unwrap();
        env.reset(Some(0), &mut obs).unwrap();
        assert_eq!(&obs[36..39], &[0.0; 3]);
        assert_eq!(
            &obs[0..18],
            &obs[18..36],
            "previous frame is a copy at reset"
        );
        let o = EnvOptions {
            observe_goal: Some(true),
            ..EnvOptions::default()
        };
        let mut env = make_task_env(TaskKind::DoorLock, &o).unwrap();
        env.reset(Some(0), &mut obs).unwrap();
        let goal = env.task().fixture().unwrap().goal;
        assert!((Vector::new(obs[36], obs[37], obs[38]) - goal).length() < 1e-6);
    }

    #[test]
    fn bad_input_is_rejected() {
        let mut env = crate::make(TaskKind::DrawerOpen.id(), &EnvOptions::default()).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        assert!(env.step(&[0.0; 4], &mut obs).is_err(), "step before reset");
        assert!(env.reset(Some(0), &mut [0.0; 41]).is_err());
        env.reset(Some(0), &mut obs).unwrap();
        assert!(env.step(&[0.0; 3], &mut obs).is_err());
        assert!(env.step(&[0.0, f32::NAN, 0.0, 0.0], &mut obs).is_err());
        assert!(env.step(&[0.0, 0.0, f32::INFINITY, 0.0], &mut obs).is_err());
        assert!(env.step(&[0.0; 4], &mut [0.0; 43]).is_err());
        let mut info = vec![0.0; 2];
        assert!(env.info(&mut info).is_err());
        let mut expert = env.expert().unwrap();
        let mut a = [0.0; 4];
        assert!(expert.act(&obs[..40], &mut a).is_err());
        let mut nan = obs.clone();
        nan[5] = f32::NAN;
        assert!(expert.act(&nan, &mut a).is_err());
        // Out-of-range but finite actions are clipped, as in Meta-World.
        assert!(env.step(&[5.0, -7.0, 3.0, 2.0], &mut obs).is_ok());
    }

    #[test]
    fn renders_the_scene() {
        let mut env = crate::make(TaskKind::ButtonPressWall.id(), &EnvOptions::default()).unwrap();
        let (w, h) = (48u32, 36u32);
        let mut img = vec![0u8; (w * h * 3) as usize];
        assert!(
            env.render_rgb(w, h, &mut img).is_err(),
            "render before reset"
        );
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(Some(0), &mut obs).unwrap();
        env.render_rgb(w, h, &mut img).unwrap();
        let distinct: std::collections::HashSet<&[u8]> = img.chunks(3).collect();
        assert!(
            distinct.len() > 8,
            "a flat image: {} colours",
            distinct.len()
        );
        assert!(env.render_rgb(w, h, &mut img[3..]).is_err());
    }
}
