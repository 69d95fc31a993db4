//! The Block Stacking env: the five blocks on the rig's table, the gripper in the x–z
//! plane, stepped as a [`Task`], with its spec.

use rand::RngExt;
use rapier3d::prelude::*;

use super::blocks::{self, Colour, HALF, Pair};
use super::expert::StackingExpert;
use crate::Env;
use crate::env::{Policy, Rng, Task, TaskEnv};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::sim::{self, Camera, FINGER_DROP, Scene, Table};
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

/// Default horizon (the paper's).
pub const HORIZON: u32 = 500;
/// Observation length.
pub const OBS_DIM: usize = 43;
/// Action length: horizontal and vertical displacement, gripper.
pub const ACT_DIM: usize = 3;
/// Info keys, in order (`success` is reported beside them by every door).
pub const INFO_KEYS: [&str; 2] = ["grasp_success", "obj_to_target"];
/// The fingers count as open when each stands at least this far from the palm centre
/// (fully open is [`sim::FINGER_OPEN`]; closed on a block, about `HALF` plus a finger's
/// half width).
pub const OPEN_FINGER: f32 = 0.055;
/// SPiRL's "clear above": the hand this far over the top block.
pub const CLEAR_ABOVE: f32 = 0.2;
/// Lower and upper hand bounds (the hand stays at y = 0, the plane of the blocks).
pub const HAND_LOW: Vector = Vector::new(-0.55, 0.0, 0.05);
/// See [`HAND_LOW`].
pub const HAND_HIGH: Vector = Vector::new(0.55, 0.0, 0.5);
/// The hand starts at this height, at a random x within ± [`HAND_START_X`].
pub const HAND_START_Z: f32 = 0.3;
/// See [`HAND_START_Z`].
pub const HAND_START_X: f32 = 0.4;

/// The finger drive: mirrored, so a held block stays under the palm and is let go centred
/// (with independent servos, both saturated on the block, it drifted with the fingers).
pub const FINGER_DRIVE: sim::FingerDrive = sim::FingerDrive::Mirrored;
/// rapier's contact recycling, off: it keeps a contact pair's points while the pair has
/// moved less than 5 cm since its last full update, so a finger closing on a block from the
/// open width (12 mm off) still carried the speculative contact it met on the way down,
/// with that contact's normal, and was pushed back off a face it no longer neared.
pub const CONTACT_RECYCLING: bool = false;

/// The table: top at the origin, wide along the blocks' axis.
pub const TABLE: Table = Table {
    top: Vector::ZERO,
    half_xy: [0.65, 0.3],
};

/// The camera of `render_rgb`: in front of the plane, looking at the row of blocks.
pub const CAMERA: Camera = Camera {
    eye: Vector::new(0.0, -1.35, 0.5),
    look_at: Vector::new(0.0, 0.0, 0.1),
    fov_y: 0.75,
};

/// One Block Stacking task and its current episode.
pub struct BlockStacking {
    pair: Pair,
    episode: Option<Episode>,
}

/// One episode's world.
pub struct Episode {
    /// The world with the table, the gripper and the blocks.
    pub scene: Scene,
    /// The blocks' bodies, in [`Colour::ALL`]'s order.
    pub blocks: [RigidBodyHandle; 5],
    prev_hand: Vector,
    last: Evaluation,
}

/// What the success test found in a state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Evaluation {
    /// The top block rests on the bottom one, the fingers are open and the hand clear above.
    pub success: bool,
    /// The top block is stacked on the bottom one (SPiRL's `stacked_on`).
    pub stacked: bool,
    /// Distance from the top block to its place on the bottom one.
    pub obj_to_target: f32,
}

impl Episode {
    /// Build the scene from `rng`: block places, then the hand's start.
    fn build(rng: &mut Rng) -> Episode {
        let xs = blocks::place(rng);
        let hand = Vector::new(
            rng.random_range(-HAND_START_X..HAND_START_X),
            0.0,
            HAND_START_Z,
        );
        let mut scene = Scene::with_drive(TABLE, HAND_LOW, HAND_HIGH, hand, FINGER_DRIVE);
        scene.world.integration_parameters.contact_recycling = CONTACT_RECYCLING;
        let mut handles = [scene.ground; 5];
        for (c, x) in Colour::ALL.into_iter().zip(xs) {
            let (h, _) = scene.add_dynamic(
                RigidBodyBuilder::dynamic().translation(Vector::new(x, 0.0, HALF)),
                vec![
                    ColliderBuilder::cuboid(HALF, HALF, HALF)
                        .mass(blocks::MASS)
                        .friction(1.0)
                        .user_data(c.rgb()),
                ],
            );
            handles[c.index()] = h;
        }
        Episode {
            scene,
            blocks: handles,
            prev_hand: hand,
            last: Evaluation::default(),
        }
    }

    /// A block's position.
    pub fn block(&self, c: Colour) -> Vector {
        self.scene.translation(self.blocks[c.index()])
    }

    /// Mean distance of the fingers from the palm centre along the finger axis.
    pub fn finger_offset(&self) -> f32 {
        let h = self.scene.hand();
        let [a, b] = self.scene.gripper.fingers;
        ((self.scene.translation(a).x - h.x).abs() + (self.scene.translation(b).x - h.x).abs())
            * 0.5
    }

    /// The success test for `pair` (SPiRL's `task_complete`).
    pub fn evaluate(&self, pair: Pair) -> Evaluation {
        let top = self.block(pair.top);
        let bottom = self.block(pair.bottom);
        let stacked = blocks::stacked_on(top, bottom);
        let open = self.finger_offset() > OPEN_FINGER;
        let clear = self.scene.hand().z - top.z > CLEAR_ABOVE;
        Evaluation {
            success: stacked && open && clear,
            stacked,
            obj_to_target: top.distance(bottom + Vector::new(0.0, 0.0, 2.0 * HALF)),
        }
    }

    /// Whether both fingers touch block `c`.
    pub fn grasps(&self, c: Colour) -> bool {
        let s = &self.scene;
        let Some(b) = s.world.bodies.get(self.blocks[c.index()]) else {
            return false;
        };
        let touches = |g: ColliderHandle| {
            b.colliders().iter().any(|&bc| {
                s.world
                    .narrow_phase
                    .contact_pair(bc, g)
                    .is_some_and(|p| p.has_any_active_contact())
            })
        };
        touches(s.gripper.colliders[1]) && touches(s.gripper.colliders[2])
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let s = &self.scene;
        let hand = s.hand();
        obs[0..3].copy_from_slice(&hand.to_array());
        let v = (hand - self.prev_hand) / sim::CONTROL_DT;
        obs[3..6].copy_from_slice(&v.to_array());
        obs[6] = s.opening();
        obs[7] = self.finger_offset();
        for (i, &h) in self.blocks.iter().enumerate() {
            let p = s.pose(h);
            obs[8 + 3 * i..11 + 3 * i].copy_from_slice(&p.translation.to_array());
            let q = p.rotation;
            obs[23 + 4 * i..27 + 4 * i].copy_from_slice(&[q.w, q.x, q.y, q.z]);
        }
        let (lo, hi) = bounds();
        for ((x, l), h) in obs.iter_mut().zip(lo).zip(hi) {
            *x = if x.is_finite() { x.clamp(*l, *h) } else { 0.0 };
        }
    }
}

/// The bounds of the observation box: positions within SPiRL's clip of ±2, the hand's
/// velocity within its largest step per control period, the opening in [0, 1], the finger
/// offset within the servo's travel, quaternion components in [−1, 1].
pub fn obs_bounds() -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![-2.0f32; OBS_DIM];
    let mut hi = vec![2.0f32; OBS_DIM];
    let vmax = sim::ACTION_SCALE / sim::CONTROL_DT;
    for i in 3..6 {
        (lo[i], hi[i]) = (-vmax, vmax);
    }
    (lo[6], hi[6]) = (0.0, 1.0);
    (lo[7], hi[7]) = (0.0, sim::FINGER_OPEN + 0.01);
    for i in 23..OBS_DIM {
        (lo[i], hi[i]) = (-1.0, 1.0);
    }
    (lo, hi)
}

fn bounds() -> &'static (Vec<f32>, Vec<f32>) {
    static B: std::sync::OnceLock<(Vec<f32>, Vec<f32>)> = std::sync::OnceLock::new();
    B.get_or_init(obs_bounds)
}

impl BlockStacking {
    /// The task `pair`.
    pub fn new(pair: Pair) -> Self {
        BlockStacking {
            pair,
            episode: None,
        }
    }

    /// Which pair.
    pub fn pair(&self) -> Pair {
        self.pair
    }

    /// The current episode (after the first reset).
    pub fn episode(&self) -> Option<&Episode> {
        self.episode.as_ref()
    }
}

impl Task for BlockStacking {
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let mut ep = Episode::build(rng);
        ep.last = ep.evaluate(self.pair);
        ep.write_obs(obs);
        self.episode = Some(ep);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let Some(ep) = self.episode.as_mut() else {
            // TaskEnv never steps before a reset.
            obs.fill(0.0);
            return (0.0, false);
        };
        ep.prev_hand = ep.scene.hand();
        // Resting blocks' damped velocities decay into subnormals (see FactorWorld's step).
        crate::fp::flush_subnormals(|| {
            ep.scene
                .step_control(&[action[0], 0.0, action[1], action[2]]);
        });
        ep.last = ep.evaluate(self.pair);
        ep.write_obs(obs);
        let success = ep.last.success;
        (if success { 1.0 } else { 0.0 }, success)
    }

    fn info(&self, out: &mut [f32]) {
        out.fill(0.0);
        if let Some(ep) = &self.episode {
            out[0] = f32::from(ep.grasps(self.pair.top));
            out[1] = ep.last.obj_to_target;
        }
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        Ok(Box::new(StackingExpert::new(self.pair)))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let ep = self
            .episode
            .as_ref()
            .ok_or_else(|| EnvError::State("render called before reset".into()))?;
        ep.scene.render(&CAMERA, width, height, out);
        Ok(())
    }
}

fn spec(id: &str, pair: Pair, options: &EnvOptions) -> Result<EnvSpec> {
    options.check_family(Family::BlockStacking)?;
    let (low, high) = obs_bounds();
    Ok(EnvSpec {
        id: id.to_string(),
        family: Family::BlockStacking,
        task: pair.name(),
        observation_space: Space::Box { low, high },
        action_space: Space::uniform_box(ACT_DIM, -1.0, 1.0),
        horizon: options.horizon_or(HORIZON)?,
        info_keys: INFO_KEYS.iter().map(|s| s.to_string()).collect(),
        expert: format!("blockstacking-scripted-{}", pair.name()),
        renders: true,
        metadata: serde_json::json!({
            "top": pair.top.name(),
            "bottom": pair.bottom.name(),
            "colours": Colour::ALL.iter().map(|c| c.name()).collect::<Vec<_>>(),
            "block_edge": 2.0 * HALF,
            "block_mass_kg": blocks::MASS,
            "place_range": [-blocks::PLACE_RANGE, blocks::PLACE_RANGE],
            "min_spacing": blocks::MIN_SPACING,
            "hand_bounds": [HAND_LOW.to_array(), HAND_HIGH.to_array()],
            "control_hz": 80,
            "physics": {
                "engine": "rapier3d 0.36",
                "pipeline_steps_per_control_step": sim::PIPELINE_STEPS,
                "solver_iterations": sim::SOLVER_ITERATIONS,
                "contact_softness_hz": sim::CONTACT_SOFTNESS_HZ,
                "grip_force_n": sim::GRIP_FORCE,
                "finger_drop": FINGER_DROP,
                "finger_drive": format!("{FINGER_DRIVE:?}").to_lowercase(),
                "contact_recycling": CONTACT_RECYCLING,
            },
            "expert_noise": super::expert::EXPERT_NOISE,
        }),
        options: options.clone(),
    })
}

/// Make the task `pair`, registered as `id`, as a concrete [`TaskEnv`] (tests, tools).
pub fn make_task_env(id: &str, pair: Pair, options: &EnvOptions) -> Result<TaskEnv<BlockStacking>> {
    let spec = crate::spec::shared_spec(id, options, || spec(id, pair, options))?;
    Ok(TaskEnv::new(spec, BlockStacking::new(pair)))
}

/// Make the task `pair`, registered as `id`, as an [`Env`].
pub fn make(id: &str, pair: Pair, options: &EnvOptions) -> Result<Box<dyn Env>> {
    Ok(Box::new(make_task_env(id, pair, options)?))
}
