//! The shared rapier rig for table-top manipulation: a world with a floor and a table, a
//! floating two-finger gripper, the contact and solver settings its grasp was tuned under,
//! and a software renderer.
//!
//! ## What it provides
//! - [`Scene`] ([`scene`]): one episode's rapier3d world (z up, gravity −9.81) with a floor,
//!   a [`Table`] and the gripper. A family adds its own parts with
//!   [`Scene::add_static`] (fixed, and the hand cannot pass through them),
//!   [`Scene::add_decoration`] (fixed markers the hand may cross),
//!   [`Scene::add_dynamic`] and [`Scene::attach`] (a joint to the ground), then drives the
//!   gripper with [`Scene::step_control`] and reads it back with [`Scene::hand`],
//!   [`Scene::tcp`], [`Scene::opening`] and [`Scene::gripper_touches`].
//! - [`Gripper`] ([`gripper`]): a kinematic palm moved like a mocap target by at most
//!   [`ACTION_SCALE`] per axis per step, and two dynamic fingers on prismatic joints with
//!   force-based position servos limited to [`GRIP_FORCE`], driven independently or
//!   mirrored ([`FingerDrive`]; [`Scene::with_drive`]).
//! - [`contact`]: the world settings every scene shares.
//! - [`render`]: a ray caster that draws every collider in the colour packed in its
//!   `user_data`, seen by a fixed [`Camera`].
//!
//! The rig knows nothing of any family's tasks: what stands on the table, where the goal is
//! and what counts as success belong to the family that builds on it.
//!
//! ## Why the contact settings are what they are
//! The numbers come from the grasp experiments in `rapier-notes.md` (a cube picked, lifted,
//! carried, held and placed with this gripper):
//! - **Contact spring** [`CONTACT_SOFTNESS_HZ`] = 300 Hz (ζ 10) instead of rapier's 30 Hz:
//!   the spring's stiffness is relative to the bodies' masses, and with light fingers
//!   pushing with 20 N the default lets them sink centimetres into what they hold.
//! - **Substeps**: one pipeline step per 12.5 ms control step ([`PIPELINE_STEPS`]) with
//!   [`SOLVER_ITERATIONS`] = 4 TGS substeps, the cheapest setting that still holds a
//!   grasped cube (one or two substeps drop it or let it slide); eight hold it more tightly
//!   at a higher cost. The cost of a step is dominated by substeps, and an
//!   extra pipeline step would also re-run collision detection, so the substeps are solver
//!   iterations. The unit test `grasps_lifts_and_holds_a_cube` checks the grasp at this
//!   setting.
//! - **Fingers**: 0.05 kg, no gravity, position servos kp 1000 / kd 50 with the force-based
//!   motor model and a 20 N limit (the acceleration-based default scales the force by the
//!   finger's mass, and the grasp slips); heavier fingers or a weaker grip made grasps
//!   worse.
//! - **Palm**: kinematic, set to the interpolated mocap target before each pipeline step. A
//!   dynamic palm pulled by a soft joint held objects less firmly in every try. rapier
//!   computes no contacts between kinematic and fixed bodies, so each step's hand motion is
//!   shape-cast against the static parts (the gripper's bounding box) and stopped and slid
//!   at contact, as the arm's contacts stop Meta-World's mocap.
//! - **Contact recycling**: rapier's default (on) is kept: FactorWorld's results were
//!   measured with it. It keeps a contact pair's points while the pair has moved less than
//!   5 cm since its last full update, so a finger that closes from near a face it brushed on
//!   the way down can be pushed by a stale contact; Block Stacking, whose fingers close on
//!   every block from 12 mm off, turns it off.
//! - **Determinism**: `enhanced-determinism` is not enabled. The same binary gives
//!   bit-identical episodes, which needs a fresh world per episode and a fixed insertion
//!   order: [`Scene::new`] always inserts the ground, table, floor and gripper in that
//!   order, and families must insert their parts in a fixed order too.

pub mod contact;
pub mod gripper;
pub mod render;
pub mod scene;

pub use contact::{
    CONTACT_DAMPING_RATIO, CONTACT_SOFTNESS_HZ, CONTROL_DT, PIPELINE_STEPS, SOLVER_ITERATIONS,
};
pub use gripper::{
    ACTION_SCALE, FINGER_CLOSED, FINGER_DROP, FINGER_HALF, FINGER_OPEN, FINGER_REACH, FingerDrive,
    GRIP_FORCE, Gripper, PALM_HALF,
};
pub use render::{Camera, rgb, unpack_rgb};
pub use scene::{Scene, Table};
