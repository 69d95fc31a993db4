//! The multi-task pool: Meta-World's pool tasks of the paper on the shared scene.
//!
//! ## Description
//! The paper draws its multi-task demonstrations from 18 Meta-World tasks. Each is built here
//! on the same table and gripper as the targets ([`super::scene`]), reusing the target
//! fixtures where Meta-World does (the drawer, the door, the button box, the puck on two
//! slides), and adding the free objects and the other fixtures:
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
//! ## Physics of the carried objects
//! PickPlace, PickOutOfHole, Basketball, Hammer and PegInsertSide lift and carry their
//! object at the shared setting (1 pipeline step × 4 solver iterations, 20 N fingers); no
//! task raises the iteration count, so these cost what the others do. What made the grasps
//! hold was in the experts: they wait for the fingers to finish closing before lifting (lifts
//! that began mid-squeeze slipped: PickPlace 4/100), carry the ball and the hammer at 0.4
//! and 0.3 of full speed (a body held at two points turns freely about the line between the
//! pads, and at full speed the ball rolled out when the hand stopped), grip the hammer at its
//! centre of mass, and centre on the peg's knob to 2 mm before closing (a finger that met the
//! knob first tipped the light peg over).
//!
//! Where Meta-World's geometry is a mesh we use boxes and cylinders, sized so the same motion
//! solves the task; where a Meta-World number did not fit, the constant here says so.
//!
//! ## Observation, action, rewards, episode end, arguments
//! As for every FactorWorld task ([`super`]): 42 values with `obs[4:7]` the task's
//! reference point (object centre, handle tip, peg, arm end), 4 actions, a sparse 0/1
//! reward, truncation at 500 steps, the same options.
//!
//! ## Starting state
//! As FactorWorld (`random_init` off), fixtures and goals sit at Meta-World's default place
//! on the table and the variation comes from the factors: table position, arm position and
//! distractors as for the targets, and for the tasks with a free object (Reach, Push,
//! PickPlace, SweepInto, Basketball, PickOutOfHole, Hammer, PegInsertSide) FactorWorld's **object position** factor, which is **on
//! by default** there (FactorWorld applies it to every task with a free `objjoint`): the
//! object starts at its
//! default place + Δ with Δ ∈ x ±0.3, y −0.1–0.2 (the ball is drawn again while under the
//! ring, within 0.17 of it; PickOutOfHole's pit moves with its cube), and a random yaw (FactorWorld adds its
//! angle to an Euler angle of the object's quaternion; on a puck or cube only a turn about
//! the vertical keeps it resting on the table, so we turn about z; the hammer is not
//! turned, as its handle must lie across the fingers and its nail is fixed, nor is the peg,
//! which must point into its fixed hole; the peg starts at least 0.3 from the hole). A start within 0.12 m of
//! the goal is drawn again (up to 50 times), so an episode never begins solved.
//! **Object size** (scale 0.7–1.6 of the object's dimensions, FactorWorld's `object_size`)
//! is off unless asked for, as `FactorOptions::object_size` documents. The experts are
//! written for the default sizes: with it on they succeed less often (50 episodes each:
//! Reach 100 %, Hammer 90 %, PickPlace 84 %, PickOutOfHole 82 %, SweepInto 68 %, Basketball
//! 68 %, Push 62 %, PegInsertSide 16 %), so datasets with it on keep fewer episodes. Both are
//! `InvalidOptions` errors when set `true` on a task whose object is on a joint (as
//! FactorWorld's `object_pos` wrapper does nothing there).
//!
//! ## Experts
//! Stateless phase scripts on the observation alone (`obs[0:11]` and the table position),
//! as for the targets: pushes with the closed fingers for the articulated tasks, and for the
//! free objects a grasp at table height, then a slide to the goal (Meta-World's push and
//! sweep policies also close on the object and drag it).

use std::f32::consts::{FRAC_PI_2, TAU};

use rand::RngExt;
use rapier3d::prelude::*;

use super::experts::{BLOCK_HALF_X, BLOCK_HALF_Y, Command, View, button_command, from_above};
use super::factors::{Factors, uniform_in};
use super::scene::{FINGER_DROP, FINGER_REACH, Scene, colours};
use super::tasks::{
    BUTTON_TRAVEL, DOOR_HANDLE, DOOR_HINGE, DRAWER_HANDLE, Fixture, PUCK_RADIUS, TaskKind,
    build_button, build_door, build_drawer, build_slide_puck, cuboid, damped,
};
use crate::env::Rng;

/// The pool tasks built so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoolTask {
    /// Move the hand to a point in the air.
    Reach,
    /// Move a free puck to a goal on the table.
    Push,
    /// Pick a free cube up and hold it at a goal in the air.
    PickPlace,
    /// Move a free cube to the place of the hole.
    SweepInto,
    /// Put a free ball into a hoop.
    Basketball,
    /// Lift a free cube out of a pit to a point in the air.
    PickOutOfHole,
    /// Drive a nail into its box with a free hammer.
    Hammer,
    /// Insert a free peg sideways into a hole in a box.
    PegInsertSide,
    /// Push an open drawer closed.
    DrawerClose,
    /// Press a button (no wall).
    ButtonPress,
    /// Swing an open door closed.
    DoorClose,
    /// Push a puck on slides away from the robot.
    PlateSlide,
    /// Push a puck on slides sideways.
    PlateSlideSide,
    /// Press a sideways handle down.
    HandlePressSide,
    /// Pull a pressed handle up.
    HandlePull,
    /// Slide a window open.
    WindowOpen,
    /// Turn a dial half a turn.
    DialTurn,
    /// Turn a faucet arm a quarter turn.
    FaucetOpen,
}

/// Object position factor range (FactorWorld's `object_pos`): x ±0.3, y −0.1–0.2, z 0.
pub const OBJECT_RANGE: (Vector, Vector) =
    (Vector::new(-0.3, -0.1, 0.0), Vector::new(0.3, 0.2, 0.0));
/// Object size factor range (FactorWorld's `object_size`).
pub const OBJECT_SCALE: (f32, f32) = (0.7, 1.6);
/// A free object's start is drawn again while it is this close to the goal (xy).
const MIN_START_TO_GOAL: f32 = 0.12;

/// Hammer: half-extents of the handle (along y) and of the head at its +y end.
const HAMMER_HANDLE_HALF: Vector = Vector::new(0.012, 0.08, HAMMER_HALF_Z);
const HAMMER_HEAD_HALF: Vector = Vector::new(0.03, 0.015, HAMMER_HALF_Z);
/// The hammer's half-height (it lies flat).
const HAMMER_HALF_Z: f32 = 0.012;
/// The hammer's reference point (`obs[4:7]`, where it is grasped): its centre of mass on the
/// handle (handle and head weigh the same), so neither gravity nor the carry's accelerations
/// turn it in the grasp (rotation about the line between two finger pads meets no friction
/// torque; grasped at the handle's centre, the head sagged and the hammer slipped out).
const HAMMER_GRIP: f32 = 0.5 * (0.08 + 0.015);
/// From the hammer's reference point to the head's face.
const HAMMER_FACE: f32 = 0.08 + 2.0 * 0.015 - HAMMER_GRIP;
/// The nail's box (Meta-World's fixed box position) and the nail head's start relative to
/// it: the nail sticks out of the box's −y face at 0.1 m height.
pub const NAIL_BOX: Vector = Vector::new(0.24, 0.85, 0.0);
const NAIL_BOX_HALF: Vector = Vector::new(0.06, 0.04, 0.1);
const NAIL_SHAFT_HALF: f32 = 0.055;
const NAIL_HEAD_HALF: Vector = Vector::new(0.02, 0.005, 0.02);
const NAIL_Z: f32 = 0.1;
/// The nail head's start relative to the box.
const NAIL_HEAD: Vector = Vector::new(
    0.0,
    -NAIL_BOX_HALF.y - 2.0 * NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y,
    NAIL_Z,
);
/// The nail's slide travel (Meta-World's `NailSlideJoint` range).
pub const NAIL_TRAVEL: f32 = 0.1;

/// PegInsertSide: the peg lies along x; its head (`obs[4:7]`) is its −x end. Our fingers
/// close along x, so they cannot grip a peg lying along x from above: the peg carries a
/// knob at its rear end that they grip instead.
const PEG_HALF: Vector = Vector::new(0.06, 0.012, 0.012);
/// The knob is short enough that the palm (between the fingers) clears its top while the
/// finger tips clear the peg beneath: 31 mm of the pads' 40 mm.
const PEG_KNOB_HALF: Vector = Vector::new(0.01, 0.015, 0.0155);
/// The knob's centre relative to the peg's centre.
const PEG_KNOB: Vector = Vector::new(0.045, 0.0, PEG_HALF.z + PEG_KNOB_HALF.z);
/// The hole's box (Meta-World's default box position), its half-extents, and the hole: a
/// square tunnel along x (half-width 0.03) at 0.13 height.
pub const PEG_BOX: Vector = Vector::new(-0.3, 0.6, 0.0);
const PEG_BOX_HALF: Vector = Vector::new(0.07, 0.1, 0.13);
const PEG_HOLE_HALF: f32 = 0.03;
const PEG_HOLE_Z: f32 = 0.13;
/// The goal relative to the box (Meta-World's box + (0.03, 0, 0.13)): 4 cm into the hole.
const PEG_GOAL: Vector = Vector::new(0.03, 0.0, PEG_HOLE_Z);

/// Ball radius (Basketball).
pub const BALL_RADIUS: f32 = 0.025;
/// The hoop's base (Meta-World's default basket position) and the ring centre above it
/// (the goal: Meta-World's basket + (0, −0.083, 0.25)).
pub const HOOP_BASE: Vector = Vector::new(0.0, 0.9, 0.0);
/// The ring centre relative to the hoop's base.
pub const HOOP_RING: Vector = Vector::new(0.0, -0.083, 0.25);
/// Inner half-width of the (square) ring.
const RING_HALF: f32 = 0.06;
/// Half-size of the cube (Reach, SweepInto).
pub const CUBE_HALF: f32 = 0.02;
/// Radius and half-height of the push puck.
pub const PUSH_PUCK: (f32, f32) = (0.025, 0.02);
/// How far the drawer starts open (Meta-World's `maxDist` 0.15).
pub const DRAWER_CLOSE_OPEN: f32 = 0.15;
/// Handle travel of the handle tasks (their slide's range).
pub const HANDLE_TRAVEL: f32 = 0.1;
/// Height of the raised handle bar's centre above the table.
pub const HANDLE_TOP_Z: f32 = 0.17;
/// Half-extents of the handle box (the fixed part).
const HANDLE_BOX_HALF: Vector = Vector::new(0.04, 0.04, 0.1);
/// Half-length of the handle bar, and the tip's distance from the bar's centre.
const HANDLE_BAR_HALF_LEN: f32 = 0.06;
const HANDLE_TIP: f32 = 0.05;
/// Window travel (Meta-World's slide range) and the handle's place on the pane.
pub const WINDOW_TRAVEL: f32 = 0.2;
const WINDOW_HANDLE: Vector = Vector::new(-0.08, -0.035, 0.0);
const WINDOW_HANDLE_HALF: Vector = Vector::new(0.01, 0.025, 0.03);
/// Dial: disc radius, peg radius (its distance from the axis), heights.
pub const DIAL_RADIUS: f32 = 0.055;
/// Distance of the dial's peg from the axis.
pub const DIAL_PEG_RADIUS: f32 = 0.045;
const DIAL_DISC_Z: f32 = 0.04;
const DIAL_PEG_Z: f32 = 0.08;
const DIAL_PEG_HALF: f32 = 0.008;
/// Faucet arm length (Meta-World's `handle_length` 0.175) and its height.
pub const FAUCET_LENGTH: f32 = 0.175;
const FAUCET_Z: f32 = 0.125;
const FAUCET_ARM_HALF: f32 = 0.01;

impl PoolTask {
    /// Every pool task built, in the paper's order.
    pub const ALL: [PoolTask; 18] = [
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

    /// The name in ids.
    pub fn name(self) -> &'static str {
        match self {
            PoolTask::Reach => "Reach",
            PoolTask::Push => "Push",
            PoolTask::PickPlace => "PickPlace",
            PoolTask::SweepInto => "SweepInto",
            PoolTask::Basketball => "Basketball",
            PoolTask::PickOutOfHole => "PickOutOfHole",
            PoolTask::Hammer => "Hammer",
            PoolTask::PegInsertSide => "PegInsertSide",
            PoolTask::DrawerClose => "DrawerClose",
            PoolTask::ButtonPress => "ButtonPress",
            PoolTask::DoorClose => "DoorClose",
            PoolTask::PlateSlide => "PlateSlide",
            PoolTask::PlateSlideSide => "PlateSlideSide",
            PoolTask::HandlePressSide => "HandlePressSide",
            PoolTask::HandlePull => "HandlePull",
            PoolTask::WindowOpen => "WindowOpen",
            PoolTask::DialTurn => "DialTurn",
            PoolTask::FaucetOpen => "FaucetOpen",
        }
    }

    /// The registered id.
    pub fn id(self) -> &'static str {
        match self {
            PoolTask::Reach => "MPG-Reach-v0",
            PoolTask::Push => "MPG-Push-v0",
            PoolTask::PickPlace => "MPG-PickPlace-v0",
            PoolTask::SweepInto => "MPG-SweepInto-v0",
            PoolTask::Basketball => "MPG-Basketball-v0",
            PoolTask::PickOutOfHole => "MPG-PickOutOfHole-v0",
            PoolTask::Hammer => "MPG-Hammer-v0",
            PoolTask::PegInsertSide => "MPG-PegInsertSide-v0",
            PoolTask::DrawerClose => "MPG-DrawerClose-v0",
            PoolTask::ButtonPress => "MPG-ButtonPress-v0",
            PoolTask::DoorClose => "MPG-DoorClose-v0",
            PoolTask::PlateSlide => "MPG-PlateSlide-v0",
            PoolTask::PlateSlideSide => "MPG-PlateSlideSide-v0",
            PoolTask::HandlePressSide => "MPG-HandlePressSide-v0",
            PoolTask::HandlePull => "MPG-HandlePull-v0",
            PoolTask::WindowOpen => "MPG-WindowOpen-v0",
            PoolTask::DialTurn => "MPG-DialTurn-v0",
            PoolTask::FaucetOpen => "MPG-FaucetOpen-v0",
        }
    }

    /// The Meta-World task this one re-makes.
    pub fn metaworld_name(self) -> &'static str {
        match self {
            PoolTask::Reach => "reach-v3",
            PoolTask::Push => "push-v3",
            PoolTask::PickPlace => "pick-place-v3",
            PoolTask::SweepInto => "sweep-into-v3",
            PoolTask::Basketball => "basketball-v3",
            PoolTask::PickOutOfHole => "pick-out-of-hole-v3",
            PoolTask::Hammer => "hammer-v3",
            PoolTask::PegInsertSide => "peg-insert-side-v3",
            PoolTask::DrawerClose => "drawer-close-v3",
            PoolTask::ButtonPress => "button-press-v3",
            PoolTask::DoorClose => "door-close-v3",
            PoolTask::PlateSlide => "plate-slide-v3",
            PoolTask::PlateSlideSide => "plate-slide-side-v3",
            PoolTask::HandlePressSide => "handle-press-side-v3",
            PoolTask::HandlePull => "handle-pull-v3",
            PoolTask::WindowOpen => "window-open-v3",
            PoolTask::DialTurn => "dial-turn-v3",
            PoolTask::FaucetOpen => "faucet-open-v3",
        }
    }

    /// Meta-World's `hand_init_pos`.
    pub fn hand_init(self) -> Vector {
        match self {
            PoolTask::ButtonPress
            | PoolTask::WindowOpen
            | PoolTask::FaucetOpen
            | PoolTask::Hammer => Vector::new(0.0, 0.4, 0.2),
            PoolTask::DoorClose => Vector::new(-0.5, 0.6, 0.2),
            _ => Vector::new(0.0, 0.6, 0.2),
        }
    }

    /// Whether the task's object is free (not on a joint).
    pub fn has_free_object(self) -> bool {
        matches!(
            self,
            PoolTask::Reach
                | PoolTask::Push
                | PoolTask::PickPlace
                | PoolTask::SweepInto
                | PoolTask::Basketball
                | PoolTask::PickOutOfHole
                | PoolTask::Hammer
                | PoolTask::PegInsertSide
        )
    }

    /// Whether the goal is a point in the air (not on the table).
    fn goal_in_air(self) -> bool {
        matches!(
            self,
            PoolTask::Reach | PoolTask::PickPlace | PoolTask::PickOutOfHole
        )
    }

    /// The free object's default centre and the goal, before the table offset.
    fn object_and_goal(self) -> (Vector, Vector) {
        match self {
            PoolTask::Reach => (
                Vector::new(0.0, 0.6, CUBE_HALF),
                Vector::new(-0.1, 0.8, 0.2),
            ),
            PoolTask::PickPlace => (Vector::new(0.0, 0.6, CUBE_HALF), Vector::new(0.1, 0.8, 0.2)),
            PoolTask::Push => (
                Vector::new(0.0, 0.6, PUSH_PUCK.1),
                Vector::new(0.1, 0.8, PUSH_PUCK.1),
            ),
            PoolTask::SweepInto => (
                Vector::new(0.0, 0.6, CUBE_HALF),
                Vector::new(0.0, 0.84, CUBE_HALF),
            ),
            PoolTask::Basketball => (Vector::new(0.0, 0.6, BALL_RADIUS), HOOP_BASE + HOOP_RING),
            PoolTask::PickOutOfHole => (
                Vector::new(0.0, 0.75, CUBE_HALF),
                Vector::new(0.0, 0.6, 0.2),
            ),
            PoolTask::PegInsertSide => (Vector::new(0.0, 0.6, PEG_HALF.z), PEG_BOX + PEG_GOAL),
            PoolTask::Hammer => (
                Vector::new(0.0, 0.5, HAMMER_HALF_Z),
                NAIL_BOX + NAIL_HEAD + Vector::new(0.0, NAIL_TRAVEL, 0.0),
            ),
            _ => (Vector::ZERO, Vector::ZERO),
        }
    }
}

/// Where and how big a free object starts (the object factors' draw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectInit {
    /// Offset from the default place, in the table plane.
    pub offset: Vector,
    /// Turn about the vertical, radians.
    pub yaw: f32,
    /// Scale of the object's dimensions.
    pub scale: f32,
}

impl Default for ObjectInit {
    fn default() -> Self {
        ObjectInit {
            offset: Vector::ZERO,
            yaw: 0.0,
            scale: 1.0,
        }
    }
}

/// Draw the free object's start for `kind` under `factors`. Draws nothing (and leaves the
/// random stream as it is) for tasks without a free object, so their episodes do not change.
pub fn sample_object(kind: TaskKind, factors: &Factors, rng: &mut Rng) -> ObjectInit {
    let TaskKind::Pool(p) = kind else {
        return ObjectInit::default();
    };
    if !p.has_free_object() {
        return ObjectInit::default();
    }
    let mut init = ObjectInit::default();
    if factors.object_pos {
        let (obj, goal) = p.object_and_goal();
        for _ in 0..50 {
            let d = uniform_in(rng, OBJECT_RANGE);
            let s = obj + d;
            // Reach's and PickPlace's goals are in the air: the cube never starts near them.
            // The ball must not start under the ring, where it could not be lifted out.
            let min = if p == PoolTask::Basketball {
                0.17
            } else if p == PoolTask::PegInsertSide {
                // Its goal is inside the box: keep the peg's start clear of the box.
                0.3
            } else {
                MIN_START_TO_GOAL
            };
            if p.goal_in_air() || p == PoolTask::Hammer || (s.x - goal.x).hypot(s.y - goal.y) >= min
            {
                init.offset = d;
                break;
            }
        }
        // The hammer keeps its heading: its handle must lie across the fingers' closing
        // direction to be grasped, and the nail it drives is fixed.
        if p != PoolTask::Hammer && p != PoolTask::PegInsertSide {
            init.yaw = rng.random_range(0.0..TAU);
        }
    }
    if factors.object_size {
        init.scale = rng.random_range(OBJECT_SCALE.0..OBJECT_SCALE.1);
    }
    init
}

/// Whether a hand start `hand` (table offset `delta`) leaves the task unsolved: Reach's goal
/// is a point in the air that the arm factor's range covers, so starts whose tcp is within
/// 0.1 of it are drawn again. Every other task accepts any start.
pub fn hand_start_ok(kind: TaskKind, hand: Vector, delta: Vector) -> bool {
    if kind != TaskKind::Pool(PoolTask::Reach) {
        return true;
    }
    let (_, goal) = PoolTask::Reach.object_and_goal();
    (hand - Vector::new(0.0, 0.0, FINGER_DROP)).distance(goal + delta) >= 0.1
}

/// Build `p`'s fixtures into `scene`, shifted by the table offset `delta`.
pub(super) fn build(p: PoolTask, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
    let kind = TaskKind::Pool(p);
    let mut f = match p {
        PoolTask::Reach | PoolTask::Push | PoolTask::PickPlace | PoolTask::SweepInto => {
            build_free(p, scene, delta, obj)
        }
        PoolTask::Basketball => {
            build_hoop(scene, delta);
            build_free(p, scene, delta, obj)
        }
        PoolTask::PickOutOfHole => {
            let f = build_free(p, scene, delta, obj);
            build_pit(scene, f.origin, delta.z);
            f
        }
        PoolTask::Hammer => build_hammer(scene, delta, obj),
        PoolTask::PegInsertSide => build_peg(scene, delta, obj),
        PoolTask::DrawerClose => {
            let mut f = build_drawer(scene, delta, DRAWER_CLOSE_OPEN);
            f.goal = f.origin + DRAWER_HANDLE;
            f
        }
        PoolTask::ButtonPress => {
            let mut f = build_button(scene, delta, false);
            f.goal = f.origin + super::tasks::BUTTON_FACE + Vector::new(0.0, BUTTON_TRAVEL, 0.0);
            f
        }
        PoolTask::DoorClose => {
            let mut f = build_door(scene, delta, -FRAC_PI_2);
            let hinge = f.origin + DOOR_HINGE;
            f.goal = hinge + DOOR_HANDLE;
            // The hand comes in from −x to push the open door's outer face.
            f.keepout.push((
                hinge + Vector::new(-0.25, -0.4, -0.2),
                hinge + Vector::new(0.05, 0.06, 0.3),
            ));
            f
        }
        PoolTask::PlateSlide | PoolTask::PlateSlideSide => {
            let start = Vector::new(0.0, 0.6, 0.015) + delta;
            let (goal, lx, ly) = if p == PoolTask::PlateSlide {
                (Vector::new(0.0, 0.85, 0.015), [-0.2, 0.2], [-0.05, 0.3])
            } else {
                (Vector::new(-0.25, 0.6, 0.015), [-0.3, 0.05], [-0.1, 0.1])
            };
            let goal = goal + delta;
            let mut f = build_slide_puck(scene, start, goal, lx, ly, delta.z);
            let lo = start.min(goal);
            let hi = start.max(goal);
            f.keepout = vec![(
                lo + Vector::new(-0.12, -0.12, -0.1),
                hi + Vector::new(0.12, 0.12, 0.3),
            )];
            f
        }
        PoolTask::HandlePressSide | PoolTask::HandlePull => build_handle(p, scene, delta),
        PoolTask::WindowOpen => build_window(scene, delta),
        PoolTask::DialTurn => build_dial(scene, delta),
        PoolTask::FaucetOpen => build_faucet(scene, delta),
    };
    f.kind = kind;
    f
}

/// The reference point (`obs[4:7]`) and orientation (w, x, y, z).
pub(super) fn reference(p: PoolTask, f: &Fixture, scene: &Scene) -> (Vector, [f32; 4]) {
    let pose = scene.pose(f.body);
    let q = pose.rotation;
    let local = match p {
        PoolTask::DrawerClose => DRAWER_HANDLE,
        PoolTask::DoorClose => DOOR_HANDLE,
        PoolTask::HandlePressSide => Vector::new(HANDLE_TIP, 0.0, 0.0),
        PoolTask::HandlePull => Vector::new(0.0, -HANDLE_TIP, 0.0),
        PoolTask::WindowOpen => WINDOW_HANDLE,
        PoolTask::DialTurn => Vector::new(0.0, -DIAL_PEG_RADIUS, DIAL_PEG_Z - DIAL_DISC_Z),
        PoolTask::FaucetOpen => Vector::new(0.0, -FAUCET_LENGTH, 0.0),
        PoolTask::Hammer => Vector::new(0.0, HAMMER_GRIP, 0.0),
        PoolTask::PegInsertSide => Vector::new(-PEG_HALF.x, 0.0, 0.0),
        _ => Vector::ZERO,
    };
    (pose.transform_point(local), [q.w, q.x, q.y, q.z])
}

/// The second object's reference point and orientation: Hammer's nail head.
pub(super) fn second_reference(
    p: PoolTask,
    f: &Fixture,
    scene: &Scene,
) -> Option<(Vector, [f32; 4])> {
    let b = f.second?;
    let pose = scene.pose(b);
    let q = pose.rotation;
    let local = match p {
        PoolTask::Hammer => Vector::new(0.0, -NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y, 0.0),
        _ => Vector::ZERO,
    };
    Some((pose.transform_point(local), [q.w, q.x, q.y, q.z]))
}

/// The distance the success test thresholds, and its threshold (`factorworld.md` §2).
pub(super) fn distance(p: PoolTask, f: &Fixture, scene: &Scene) -> (f32, f32) {
    let (r, _) = reference(p, f, scene);
    let g = f.goal;
    match p {
        PoolTask::Reach => (scene.tcp().distance(g), 0.05),
        PoolTask::Push | PoolTask::SweepInto => (r.distance(g), 0.05),
        PoolTask::PickPlace | PoolTask::PickOutOfHole => (r.distance(g), 0.07),
        PoolTask::Basketball => (r.distance(g), 0.08),
        PoolTask::PegInsertSide => (r.distance(g), 0.07),
        PoolTask::Hammer => {
            // Meta-World: the nail's slide position > 0.09 of its 0.1 travel.
            let head = f
                .second_reference(scene)
                .map_or(g - Vector::new(0.0, NAIL_TRAVEL, 0.0), |(p, _)| p);
            ((g.y - head.y).max(0.0), NAIL_TRAVEL - 0.09)
        }
        PoolTask::DrawerClose => (r.distance(g), 0.065),
        PoolTask::ButtonPress => ((g.y - r.y).abs(), 0.02),
        PoolTask::DoorClose => (r.distance(g), 0.08),
        PoolTask::PlateSlide | PoolTask::PlateSlideSide => (r.distance(g), 0.07),
        PoolTask::HandlePressSide => (r.distance(g), 0.02),
        PoolTask::HandlePull => (r.distance(g), 0.05),
        PoolTask::WindowOpen => (r.distance(g), 0.05),
        PoolTask::DialTurn | PoolTask::FaucetOpen => (r.distance(g), 0.07),
    }
}

fn build_free(p: PoolTask, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
    let (start, goal) = p.object_and_goal();
    let s = obj.scale;
    let (collider, half_z) = if p == PoolTask::Basketball {
        let r = BALL_RADIUS * s;
        (ColliderBuilder::ball(r), r)
    } else if p == PoolTask::Push {
        let (r, h) = (PUSH_PUCK.0 * s, PUSH_PUCK.1 * s);
        // parry's cylinders stand along y; turn it upright.
        let c = ColliderBuilder::cylinder(h, r).rotation(Vector::new(FRAC_PI_2, 0.0, 0.0));
        (c, h)
    } else {
        let h = CUBE_HALF * s;
        (ColliderBuilder::cuboid(h, h, h), h)
    };
    let centre = Vector::new(start.x, start.y, half_z) + obj.offset + delta;
    let goal = goal + delta;
    if !p.goal_in_air() && p != PoolTask::Basketball {
        // Sweep-into's hole and push's goal, as a flat disc on the table top; a sensor, so
        // the object slides onto it instead of catching on its 1 mm edge.
        scene.add_decoration(
            ColliderBuilder::cylinder(0.0005, 0.05)
                .sensor(true)
                .translation(Vector::new(goal.x, goal.y, delta.z + 0.0005))
                .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
                .user_data(0x3c_b4_50),
        );
    }
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(centre)
            .rotation(Vector::new(0.0, 0.0, obj.yaw)),
        vec![collider.friction(1.0).mass(0.1).user_data(colours::TARGET)],
    );
    let goal = if p.goal_in_air() || p == PoolTask::Basketball {
        goal
    } else {
        Vector::new(goal.x, goal.y, delta.z + half_z)
    };
    let (lo, hi) = (centre.min(goal), centre.max(goal));
    Fixture {
        kind: TaskKind::Pool(p),
        body,
        origin: centre,
        goal,
        second: None,
        keepout: vec![(
            Vector::new(lo.x - 0.1, lo.y - 0.1, delta.z - 0.1),
            Vector::new(hi.x + 0.1, hi.y + 0.1, delta.z + 0.3),
        )],
    }
}

/// Hammer: the free hammer, and the nail on a slide (damping 2) in a fixed box.
fn build_hammer(scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
    let b = NAIL_BOX + delta;
    scene.add_static(cuboid(
        NAIL_BOX_HALF,
        b + Vector::new(0.0, 0.0, NAIL_BOX_HALF.z),
        colours::FIXTURE,
    ));
    let nail_at = b + Vector::new(0.0, -NAIL_BOX_HALF.y - NAIL_SHAFT_HALF, NAIL_Z);
    let (nail, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(nail_at),
        vec![
            cuboid(
                Vector::new(0.006, NAIL_SHAFT_HALF, 0.006),
                Vector::ZERO,
                colours::FIXTURE,
            )
            .mass(0.02),
            cuboid(
                NAIL_HEAD_HALF,
                Vector::new(0.0, -NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y, 0.0),
                colours::PANEL,
            )
            .mass(0.01),
        ],
    );
    // The joint's contacts are off, so the nail slides into its box without touching it.
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            nail_at,
            Rotation::from_rotation_arc(Vector::X, Vector::Y),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            Vector::Y,
        )))
        .limits(JointAxis::LinX, [0.0, NAIL_TRAVEL])
        .contacts_enabled(false);
    scene.attach(nail, damped(JointAxis::LinX, joint, 2.0).build());
    let s = obj.scale;
    let (start, goal) = PoolTask::Hammer.object_and_goal();
    let centre = Vector::new(start.x, start.y, HAMMER_HALF_Z * s) + obj.offset + delta;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(centre),
        vec![
            cuboid(HAMMER_HANDLE_HALF * s, Vector::ZERO, colours::TARGET).mass(0.05),
            cuboid(
                HAMMER_HEAD_HALF * s,
                Vector::new(0.0, (HAMMER_HANDLE_HALF.y + HAMMER_HEAD_HALF.y) * s, 0.0),
                colours::PANEL,
            )
            .mass(0.05),
        ],
    );
    let goal = goal + delta;
    Fixture {
        kind: TaskKind::Pool(PoolTask::Hammer),
        body,
        origin: centre,
        goal,
        second: Some(nail),
        keepout: vec![(
            Vector::new(centre.x.min(b.x) - 0.15, centre.y - 0.15, delta.z - 0.1),
            Vector::new(centre.x.max(b.x) + 0.15, b.y + 0.1, delta.z + 0.4),
        )],
    }
}

/// PegInsertSide: the box with its tunnel (four slabs) and the free peg.
fn build_peg(scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
    let b = PEG_BOX + delta;
    let (hx, hy, h) = (PEG_BOX_HALF.x, PEG_BOX_HALF.y, PEG_HOLE_HALF);
    let z0 = b.z + PEG_HOLE_Z - h;
    let z1 = b.z + PEG_HOLE_Z + h;
    let top = b.z + 2.0 * PEG_BOX_HALF.z;
    let side = (hy - h) * 0.5;
    for (half, at) in [
        (
            Vector::new(hx, hy, (z0 - b.z) * 0.5),
            Vector::new(b.x, b.y, (z0 + b.z) * 0.5),
        ),
        (
            Vector::new(hx, hy, (top - z1) * 0.5),
            Vector::new(b.x, b.y, (top + z1) * 0.5),
        ),
        (
            Vector::new(hx, side, h),
            Vector::new(b.x, b.y - h - side, b.z + PEG_HOLE_Z),
        ),
        (
            Vector::new(hx, side, h),
            Vector::new(b.x, b.y + h + side, b.z + PEG_HOLE_Z),
        ),
    ] {
        scene.add_static(cuboid(half, at, colours::FIXTURE));
    }
    let s = obj.scale;
    let (start, goal) = PoolTask::PegInsertSide.object_and_goal();
    let centre = Vector::new(start.x, start.y, PEG_HALF.z * s) + obj.offset + delta;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(centre),
        vec![
            cuboid(PEG_HALF * s, Vector::ZERO, colours::TARGET).mass(0.05),
            cuboid(PEG_KNOB_HALF * s, PEG_KNOB * s, colours::PANEL).mass(0.01),
        ],
    );
    Fixture {
        kind: TaskKind::Pool(PoolTask::PegInsertSide),
        body,
        origin: centre,
        goal: goal + delta,
        second: None,
        keepout: vec![(
            Vector::new(b.x - 0.1, centre.y.min(b.y) - 0.15, delta.z - 0.1),
            Vector::new(centre.x + 0.15, centre.y.max(b.y) + 0.15, delta.z + 0.4),
        )],
    }
}

/// Inner half-extents (x, y) and depth of PickOutOfHole's pit: wide enough in x for the open
/// fingers (±0.068), in y for the palm (±0.02) and a turned cube.
const PIT: Vector = Vector::new(0.08, 0.04, 0.05);

/// PickOutOfHole's hole. Our table is one solid box, so the hole is a pit of four walls on
/// it (0.05 deep, as Meta-World's hand may go 0.05 under the table top there) around the
/// cube's start; the object position factor moves cube and pit together, so the cube always
/// starts in the hole.
fn build_pit(scene: &mut Scene, centre: Vector, top: f32) {
    let t = 0.01;
    let z = top + PIT.z * 0.5;
    for (half, at) in [
        (
            Vector::new(PIT.x + 2.0 * t, t, PIT.z * 0.5),
            Vector::new(0.0, -PIT.y - t, 0.0),
        ),
        (
            Vector::new(PIT.x + 2.0 * t, t, PIT.z * 0.5),
            Vector::new(0.0, PIT.y + t, 0.0),
        ),
        (
            Vector::new(t, PIT.y, PIT.z * 0.5),
            Vector::new(-PIT.x - t, 0.0, 0.0),
        ),
        (
            Vector::new(t, PIT.y, PIT.z * 0.5),
            Vector::new(PIT.x + t, 0.0, 0.0),
        ),
    ] {
        scene.add_static(cuboid(
            half,
            Vector::new(centre.x, centre.y, z) + at,
            colours::FIXTURE,
        ));
    }
}

/// The hoop: a pole, a backboard and a square ring of four bars around the goal.
fn build_hoop(scene: &mut Scene, delta: Vector) {
    let b = HOOP_BASE + delta;
    let ring = b + HOOP_RING;
    let top = ring.z + 0.13;
    scene.add_static(cuboid(
        Vector::new(0.012, 0.012, (top - delta.z) * 0.5),
        Vector::new(b.x, b.y + 0.03, (top + delta.z) * 0.5),
        colours::FIXTURE,
    ));
    scene.add_static(cuboid(
        Vector::new(0.12, 0.008, 0.09),
        Vector::new(b.x, b.y + 0.01, ring.z + 0.06),
        colours::PANEL,
    ));
    let t = 0.006;
    let o = RING_HALF + t;
    for (half, at) in [
        (Vector::new(o + t, t, t), Vector::new(0.0, -o, 0.0)),
        (Vector::new(o + t, t, t), Vector::new(0.0, o, 0.0)),
        (Vector::new(t, o, t), Vector::new(-o, 0.0, 0.0)),
        (Vector::new(t, o, t), Vector::new(o, 0.0, 0.0)),
    ] {
        scene.add_static(cuboid(half, ring + at, colours::TARGET));
    }
    // The ring's back bar meets the backboard.
    scene.add_static(cuboid(
        Vector::new(0.02, (b.y - ring.y - o) * 0.5, t),
        Vector::new(ring.x, (b.y + ring.y + o) * 0.5, ring.z),
        colours::TARGET,
    ));
}

/// The handle tasks: a box with a bar on a vertical slide. HandlePressSide's bar points +x
/// and starts up; HandlePull's points at the robot (−y) and starts pressed down.
fn build_handle(p: PoolTask, scene: &mut Scene, delta: Vector) -> Fixture {
    let side = p == PoolTask::HandlePressSide;
    let b = if side {
        Vector::new(-0.3, 0.7, 0.0)
    } else {
        Vector::new(0.0, 0.9, 0.0)
    } + delta;
    scene.add_static(cuboid(
        HANDLE_BOX_HALF,
        b + Vector::new(0.0, 0.0, HANDLE_BOX_HALF.z),
        colours::FIXTURE,
    ));
    let out = if side { Vector::X } else { -Vector::Y };
    let start_z = if side {
        HANDLE_TOP_Z
    } else {
        HANDLE_TOP_Z - HANDLE_TRAVEL
    };
    let reach = HANDLE_BOX_HALF.x + HANDLE_BAR_HALF_LEN;
    let centre = b + out * reach + Vector::new(0.0, 0.0, start_z);
    let half = if side {
        Vector::new(HANDLE_BAR_HALF_LEN, 0.015, 0.01)
    } else {
        Vector::new(0.015, HANDLE_BAR_HALF_LEN, 0.01)
    };
    let (body, _) = scene.add_dynamic(
        // The handle keeps its height when let go (Meta-World's handle does not fall).
        RigidBodyBuilder::dynamic()
            .translation(centre)
            .gravity_scale(0.0),
        vec![cuboid(half, Vector::ZERO, colours::TARGET).mass(0.1)],
    );
    let limits = if side {
        [-HANDLE_TRAVEL, 0.0]
    } else {
        [0.0, HANDLE_TRAVEL]
    };
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            centre,
            Rotation::from_rotation_arc(Vector::X, Vector::Z),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            Vector::Z,
        )))
        .limits(JointAxis::LinX, limits)
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 30.0).build());
    let tip = centre + out * HANDLE_TIP;
    let goal = if side {
        tip - Vector::new(0.0, 0.0, HANDLE_TRAVEL)
    } else {
        tip + Vector::new(0.0, 0.0, HANDLE_TRAVEL)
    };
    Fixture {
        kind: TaskKind::Pool(p),
        body,
        origin: b,
        goal,
        second: None,
        keepout: vec![(
            tip.min(b) - Vector::new(0.15, 0.15, 0.1),
            tip.max(b) + Vector::new(0.15, 0.15, 0.4),
        )],
    }
}

fn build_window(scene: &mut Scene, delta: Vector) -> Fixture {
    // Meta-World's window handle starts at (−0.1, 0.785, 0.16).
    let handle = Vector::new(-0.1, 0.785, 0.16) + delta;
    let pane = handle - WINDOW_HANDLE;
    // The frame: a top rail over the pane's whole travel and two posts beyond its ends.
    let (x0, x1) = (pane.x - 0.12, pane.x + WINDOW_TRAVEL + 0.12);
    scene.add_static(cuboid(
        Vector::new((x1 - x0) * 0.5 + 0.01, 0.015, 0.01),
        Vector::new((x0 + x1) * 0.5, pane.y, pane.z + 0.115),
        colours::FIXTURE,
    ));
    for x in [x0, x1] {
        scene.add_static(cuboid(
            Vector::new(0.01, 0.015, (pane.z + 0.125 - delta.z) * 0.5),
            Vector::new(x, pane.y, (pane.z + 0.125 + delta.z) * 0.5),
            colours::FIXTURE,
        ));
    }
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(pane),
        vec![
            cuboid(Vector::new(0.1, 0.01, 0.1), Vector::ZERO, colours::PANEL).mass(0.3),
            cuboid(WINDOW_HANDLE_HALF, WINDOW_HANDLE, colours::TARGET).mass(0.02),
        ],
    );
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_anchor1(pane)
        .local_anchor2(Vector::ZERO)
        .limits(JointAxis::LinX, [0.0, WINDOW_TRAVEL])
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 2.0).build());
    Fixture {
        kind: TaskKind::Pool(PoolTask::WindowOpen),
        body,
        origin: pane,
        goal: handle + Vector::new(WINDOW_TRAVEL, 0.0, 0.0),
        second: None,
        keepout: vec![(
            Vector::new(x0 - 0.15, handle.y - 0.3, delta.z - 0.1),
            Vector::new(x1 + 0.05, pane.y + 0.05, delta.z + 0.4),
        )],
    }
}

fn build_dial(scene: &mut Scene, delta: Vector) -> Fixture {
    let c = Vector::new(0.0, 0.7, 0.0) + delta;
    // parry's cylinders stand along y; these stand upright.
    let upright = Vector::new(FRAC_PI_2, 0.0, 0.0);
    scene.add_static(
        ColliderBuilder::cylinder(0.015, DIAL_RADIUS)
            .translation(c + Vector::new(0.0, 0.0, 0.015))
            .rotation(upright)
            .friction(1.0)
            .user_data(colours::FIXTURE),
    );
    let disc = c + Vector::new(0.0, 0.0, DIAL_DISC_Z);
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(disc),
        vec![
            ColliderBuilder::cylinder(0.01, DIAL_RADIUS)
                .rotation(upright)
                .friction(1.0)
                .mass(0.1)
                .user_data(colours::PANEL),
            cuboid(
                Vector::new(DIAL_PEG_HALF, DIAL_PEG_HALF, 0.03),
                Vector::new(0.0, -DIAL_PEG_RADIUS, DIAL_PEG_Z - DIAL_DISC_Z),
                colours::TARGET,
            )
            .mass(0.01),
        ],
    );
    // Meta-World's knob joint has damping 1; with our kinematic palm that resists a push with
    // ~7 N·m at full speed, which only makes the contact violent, so 0.2 is used.
    let joint = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor1(disc)
        .local_anchor2(Vector::ZERO)
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.2)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    Fixture {
        kind: TaskKind::Pool(PoolTask::DialTurn),
        body,
        origin: c,
        // Half a turn from the start: the success radius (0.07) then needs ≥ 78°.
        goal: c + Vector::new(0.0, DIAL_PEG_RADIUS, DIAL_PEG_Z),
        second: None,
        keepout: vec![(
            c + Vector::new(-0.15, -0.2, -0.1),
            c + Vector::new(0.15, 0.15, 0.4),
        )],
    }
}

fn build_faucet(scene: &mut Scene, delta: Vector) -> Fixture {
    let c = Vector::new(0.0, 0.8, 0.0) + delta;
    let upright = Vector::new(FRAC_PI_2, 0.0, 0.0);
    scene.add_static(
        ColliderBuilder::cylinder(0.055, 0.02)
            .translation(c + Vector::new(0.0, 0.0, 0.055))
            .rotation(upright)
            .user_data(colours::FIXTURE),
    );
    let hub = c + Vector::new(0.0, 0.0, FAUCET_Z);
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(hub),
        vec![
            ColliderBuilder::cylinder(0.012, 0.025)
                .rotation(upright)
                .mass(0.05)
                .user_data(colours::FIXTURE),
            cuboid(
                Vector::new(FAUCET_ARM_HALF, FAUCET_LENGTH * 0.5, FAUCET_ARM_HALF),
                Vector::new(0.0, -FAUCET_LENGTH * 0.5, 0.0),
                colours::TARGET,
            )
            .mass(0.05),
            cuboid(
                Vector::splat(0.015),
                Vector::new(0.0, -FAUCET_LENGTH, 0.0),
                colours::TARGET,
            )
            .mass(0.02),
        ],
    );
    let joint = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor1(hub)
        .local_anchor2(Vector::ZERO)
        .limits([-FRAC_PI_2, FRAC_PI_2])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.5)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    Fixture {
        kind: TaskKind::Pool(PoolTask::FaucetOpen),
        body,
        origin: c,
        // Opened a quarter turn: the arm points +x.
        goal: hub + Vector::new(FAUCET_LENGTH, 0.0, 0.0),
        second: None,
        keepout: vec![(
            c + Vector::new(-0.25, -0.3, -0.1),
            c + Vector::new(0.25, 0.25, 0.4),
        )],
    }
}

// ---------------------------------------------------------------------------------------
// Experts
// ---------------------------------------------------------------------------------------

/// The expert's phase command for `p`.
pub(super) fn command(p: PoolTask, v: &View) -> Command {
    let h = v.hand;
    let d = v.delta;
    let closed = 1.0;
    match p {
        PoolTask::Reach => {
            let (_, g) = p.object_and_goal();
            // The tcp is between the pads, FINGER_DROP under the hand.
            Command {
                to: g + d + Vector::new(0.0, 0.0, FINGER_DROP),
                grip: -1.0,
            }
        }
        PoolTask::Push | PoolTask::SweepInto | PoolTask::PickPlace => {
            let (_, g) = p.object_and_goal();
            grasp_and_slide(v, g + d, f32::INFINITY)
        }
        PoolTask::Hammer => hammer_command(v),
        PoolTask::PegInsertSide => {
            // Grip the knob, lift the peg to the hole's height, line its head up 6 cm out
            // from the goal (2 cm outside the box), then slide it in along −x.
            let head = v.obj;
            let g = PEG_BOX + PEG_GOAL + d;
            // Grip 11.5 mm over the knob's centre: the hand then sits where the palm clears
            // the knob and the finger tips the peg.
            let knob = v.rot * (PEG_KNOB + Vector::new(PEG_HALF.x, 0.0, 0.0115));
            let pre = g + Vector::new(0.06, 0.0, 0.0);
            let aligned = (head.y - g.y).abs() < 0.008 && (head.z - g.z).abs() < 0.008;
            let target = if head.distance(g) < 0.01 {
                head
            } else if aligned && head.x < pre.x + 0.01 {
                g - Vector::new(0.01, 0.0, 0.0)
            } else if head.z < g.z - 0.01 && head.x > pre.x + 0.05 {
                Vector::new(head.x, head.y, g.z)
            } else {
                pre
            };
            // A finger that meets the tall knob well before the other tips the light peg
            // over, so the hand centres on the knob to 2 mm before closing.
            // Travel over the box (0.26 high) to reach the peg.
            let safe = d.z + 2.0 * PEG_BOX_HALF.z + 0.08;
            grasp_and_carry(v, knob, target, 0.012, 0.002, safe)
        }
        PoolTask::PickOutOfHole => {
            // Straight up out of the pit first, then to the goal.
            let (_, g) = p.object_and_goal();
            let g = g + d;
            let o = v.obj;
            let clear = d.z + PIT.z + 0.05;
            let target = if o.z < clear - 0.01 && (o.x - g.x).hypot(o.y - g.y) > 0.02 {
                Vector::new(o.x, o.y, clear + 0.02)
            } else {
                g
            };
            grasp_and_slide(v, target, f32::INFINITY)
        }
        PoolTask::Basketball => {
            // Lift the ball straight up to above the ring, carry it over, lower it in.
            let g = HOOP_BASE + HOOP_RING + d;
            let o = v.obj;
            let over = g.z + 0.1;
            let target = if (o.x - g.x).hypot(o.y - g.y) < 0.02 {
                g
            } else if o.z < over - 0.02 {
                Vector::new(o.x, o.y, over)
            } else {
                Vector::new(g.x, g.y, over)
            };
            // A ball held at two points rolls out of a grasp that stops hard, so it is
            // carried at 0.4 of full speed.
            grasp_and_slide(v, target, 0.016)
        }
        PoolTask::DrawerClose => {
            // Push the handle bar's front face with the closed fingers until closed.
            let base = Vector::new(0.0, 0.9, 0.0) + d;
            let goal_y = base.y + DRAWER_HANDLE.y;
            let pre = v.obj + Vector::new(0.0, -0.008 - BLOCK_HALF_Y - 0.012, FINGER_DROP);
            let pushing = (h.x - pre.x).abs() < 0.02
                && (h.z - pre.z).abs() < 0.015
                && h.y > v.obj.y - 0.07
                && h.y < v.obj.y;
            let to = if v.obj.y >= goal_y - 0.01 {
                h
            } else if pushing {
                Vector::new(pre.x, v.obj.y + 0.03, pre.z)
            } else {
                from_above(h, pre, base.z + 0.3)
            };
            Command { to, grip: closed }
        }
        PoolTask::ButtonPress => button_command(v),
        PoolTask::DoorClose => Command {
            to: door_close_waypoint(v),
            grip: closed,
        },
        PoolTask::PlateSlide | PoolTask::PlateSlideSide => {
            let goal = if p == PoolTask::PlateSlide {
                Vector::new(0.0, 0.85, 0.015)
            } else {
                Vector::new(-0.25, 0.6, 0.015)
            } + d;
            Command {
                to: push_puck(v, goal),
                grip: closed,
            }
        }
        PoolTask::HandlePressSide => {
            let tip = v.obj;
            let goal_z = d.z + HANDLE_TOP_Z - HANDLE_TRAVEL;
            let over = Vector::new(tip.x - 0.02, tip.y, tip.z + 0.01 + FINGER_REACH + 0.004);
            let pressing =
                (h.x - over.x).abs() < 0.015 && (h.y - over.y).abs() < 0.015 && h.z < over.z + 0.02;
            let to = if tip.z <= goal_z + 0.006 {
                h
            } else if pressing {
                Vector::new(over.x, over.y, over.z - 0.03)
            } else {
                from_above(h, over, tip.z + 0.15)
            };
            Command { to, grip: closed }
        }
        PoolTask::HandlePull => {
            // Close the open fingers around the bar near its tip, then lift slowly enough that
            // the slide's damping (30 N·s/m) stays well under the grip's friction.
            let tip = v.obj;
            let goal_z = d.z + HANDLE_TOP_Z;
            let at = Vector::new(tip.x, tip.y + 0.015, tip.z + FINGER_DROP - 0.004);
            let there = (h.x - at.x).abs() < 0.01
                && (h.y - at.y).abs() < 0.012
                && (h.z - at.z).abs() < 0.01;
            if there {
                if tip.z >= goal_z - 0.008 {
                    Command {
                        to: h,
                        grip: closed,
                    }
                } else if v.opening < 0.6 {
                    Command {
                        to: at + Vector::new(0.0, 0.0, 0.012),
                        grip: closed,
                    }
                } else {
                    Command {
                        to: at,
                        grip: closed,
                    }
                }
            } else {
                Command {
                    to: from_above(h, at, tip.z + 0.15),
                    grip: -1.0,
                }
            }
        }
        PoolTask::WindowOpen => {
            let handle = v.obj;
            let goal_x = Vector::new(-0.1, 0.785, 0.16).x + d.x + WINDOW_TRAVEL;
            // The palm (half-width 0.03) is level with the handle's top, so it leads.
            let pre = Vector::new(
                handle.x - WINDOW_HANDLE_HALF.x - 0.03 - 0.008,
                handle.y - 0.004,
                handle.z + FINGER_DROP,
            );
            let pushing = (h.y - pre.y).abs() < 0.01
                && (h.z - pre.z).abs() < 0.015
                && h.x > handle.x - 0.07
                && h.x < handle.x;
            let to = if handle.x >= goal_x - 0.01 {
                h
            } else if pushing {
                pre + Vector::new(0.05, 0.0, 0.0)
            } else {
                from_above(h, pre, handle.z + 0.2)
            };
            Command { to, grip: closed }
        }
        PoolTask::DialTurn => {
            let c = Vector::new(0.0, 0.7, 0.0) + d;
            let goal = c + Vector::new(0.0, DIAL_PEG_RADIUS, DIAL_PEG_Z);
            let to = if v.obj.distance(goal) < 0.025 {
                h
            } else {
                // Push with the fingers, the palm clear over the peg's top: a palm level with
                // the top landed on it and pinned the dial (4/100).
                turn(v, c, DIAL_PEG_RADIUS, v.obj.z + 0.014, DIAL_PEG_HALF)
            };
            Command { to, grip: closed }
        }
        PoolTask::FaucetOpen => {
            let hub = Vector::new(0.0, 0.8, FAUCET_Z) + d;
            let goal = hub + Vector::new(FAUCET_LENGTH, 0.0, 0.0);
            let to = if v.obj.distance(goal) < 0.03 {
                h
            } else {
                turn(v, hub, 0.14, hub.z, FAUCET_ARM_HALF)
            };
            Command { to, grip: closed }
        }
    }
}

/// Free objects: open fingers down around the object at table height, close, then carry it
/// to `goal` in the grasp (along the table when the goal is on it, else lifting it).
fn grasp_and_slide(v: &View, goal: Vector, max_step: f32) -> Command {
    grasp_and_carry(v, Vector::ZERO, goal, max_step, 0.012, f32::NEG_INFINITY)
}

/// As [`grasp_and_slide`], gripping the object at `grip` from its reference point (a
/// world-frame offset) and steering the reference point to `goal`; the fingers close once
/// the hand is within `centre` (xy) of the grip point, and it travels to the object at
/// least at height `safe` (over fixtures taller than the default 0.15 over the object).
fn grasp_and_carry(
    v: &View,
    grip: Vector,
    goal: Vector,
    max_step: f32,
    centre: f32,
    safe: f32,
) -> Command {
    let h = v.hand;
    let o = v.obj;
    let gp = o + grip;
    // Pads a little under the grip point, but never under the hand's lower bound.
    let z = (gp.z + FINGER_DROP - 0.004).max(v.delta.z + 0.052);
    let at = Vector::new(gp.x, gp.y, z);
    let dxy = (h.x - gp.x).hypot(h.y - gp.y);
    let level = (h.z - z).abs() < 0.012;
    // The two finger servos let a grasped object sit off the palm's centre (rapier-notes.md,
    // "lateral sway"), so a held object is recognised by the fingers' opening instead.
    let lift = goal.z - o.z > 0.03;
    let held = if lift {
        // Lifting before the fingers have finished squeezing lets the object slip, so wait
        // until the opening has settled (against the previous frame's, `obs[21]`).
        (h.z - z).abs() < 0.02
            && dxy < 0.035
            && v.opening < 0.85
            && v.opening > 0.3
            && (v.opening < 0.8 || (v.opening - v.prev_opening).abs() < 0.002)
            && (o.z > v.delta.z + 0.03 || (v.opening - v.prev_opening).abs() < 0.002)
    } else {
        (h.z - z).abs() < 0.02 && dxy < 0.035 && v.opening < 0.85 && v.opening > 0.3
    };
    if held {
        let to = if o.distance(goal) < 0.01 {
            h
        } else {
            // Steer the object (not the hand) onto the goal, at most `max_step` per step.
            let step = goal - o;
            let len = step.length();
            let step = if len > max_step {
                step * (max_step / len)
            } else {
                step
            };
            h + step
        };
        return Command { to, grip: 1.0 };
    }
    if dxy < centre && level {
        // In place: close (the fingers take a few steps to reach it).
        return Command { to: at, grip: 1.0 };
    }
    Command {
        to: from_above(h, at, (o.z + 0.15).max(safe)),
        grip: -1.0,
    }
}

/// Hammer: grasp the handle's centre, slide the hammer back along the table to in front of
/// the nail if it lies beyond it, lift it to the nail's height, line the head up 3 cm short
/// of the nail head, then drive the nail in.
fn hammer_command(v: &View) -> Command {
    let o = v.obj;
    let head = v.obj2;
    let start = NAIL_BOX + NAIL_HEAD + v.delta;
    let done = head.y >= start.y + NAIL_TRAVEL - 0.004;
    // Where the hammer's origin is when its face touches the nail head.
    let touch_y = head.y - NAIL_HEAD_HALF.y - HAMMER_FACE;
    let line = Vector::new(head.x, touch_y - 0.03, head.z);
    let aligned = (o.x - head.x).abs() < 0.01 && (o.z - head.z).abs() < 0.01;
    let target = if done {
        o
    } else if aligned && o.y > line.y - 0.01 && o.y < touch_y + 0.01 {
        Vector::new(head.x, touch_y + 0.04, head.z)
    } else if o.y > line.y + 0.01 && o.z < head.z - 0.02 {
        // 2 cm past the threshold, so the next phase does not flip back to this one.
        Vector::new(o.x, line.y - 0.02, o.z)
    } else if o.z < head.z - 0.01 {
        Vector::new(o.x, o.y, head.z)
    } else {
        line
    };
    grasp_and_slide(v, target, 0.012)
}

/// A puck on slides: put the closed fingers on its far side from the goal and push, steering
/// across the push direction.
fn push_puck(v: &View, goal: Vector) -> Vector {
    let h = v.hand;
    let o = v.obj;
    let to_goal = Vector::new(goal.x - o.x, goal.y - o.y, 0.0);
    if to_goal.length() < 0.015 {
        return h;
    }
    let dir = to_goal.normalize();
    let z = v.delta.z + 0.052;
    let support = BLOCK_HALF_X * dir.x.abs() + BLOCK_HALF_Y * dir.y.abs();
    let behind = Vector::new(o.x, o.y, z) - dir * (PUCK_RADIUS + support + 0.006);
    let rel = h - behind;
    let along = rel.dot(dir);
    let across = (rel - dir * along).length();
    let pushing = across < 0.02 && along > -0.02 && along < 0.02 && (h.z - z).abs() < 0.02;
    if pushing {
        behind + dir * 0.05
    } else {
        from_above(h, behind, z + 0.12)
    }
}

/// Turn a part about a vertical axis at `centre` counter-clockwise: put the closed fingers
/// against the part's side at `radius`, their pads' centre at height `z`, and push along the
/// tangent.
fn turn(v: &View, centre: Vector, radius: f32, z: f32, part_half: f32) -> Vector {
    let h = v.hand;
    let r = Vector::new(v.obj.x - centre.x, v.obj.y - centre.y, 0.0);
    let u = r.normalize_or_zero();
    let t = Vector::new(-u.y, u.x, 0.0);
    let support = BLOCK_HALF_X * t.x.abs() + BLOCK_HALF_Y * t.y.abs();
    let q = Vector::new(centre.x, centre.y, z + FINGER_DROP) + u * radius;
    let pre = q - t * (support + part_half + 0.006);
    if h.distance(pre) < 0.015 {
        pre + t * 0.03
    } else {
        from_above(h, pre, z + 0.15)
    }
}

/// Door-close: push the open door's outer face at 0.11 from the hinge, inside the handle
/// (which spans 0.17–0.31 along the door; a descent beside it would land on it), along the
/// direction the face moves as the door closes.
fn door_close_waypoint(v: &View) -> Vector {
    let h = v.hand;
    let d = Vector::new(0.1, 0.95, 0.15) + v.delta;
    let hinge = d + DOOR_HINGE;
    // The door's angle, 0 closed, −π/2 fully open.
    let angle = 2.0 * v.rot.z.atan2(v.rot.w);
    let along = Vector::new(angle.cos(), angle.sin(), 0.0);
    let out = Vector::new(angle.sin(), -angle.cos(), 0.0);
    let z = d.z - 0.05 + FINGER_DROP;
    let face = hinge + along * 0.11 + out * 0.015;
    let support = 0.03 * out.x.abs() + 0.02 * out.y.abs();
    let pre = Vector::new(face.x, face.y, z) + out * (support + 0.008);
    if angle > -0.05 {
        return h;
    }
    if h.distance(pre) < 0.02 {
        pre - out * 0.04
    } else {
        from_above(h, pre, d.z + 0.25)
    }
}

#[cfg(test)]
mod tests {
    use super::super::scene::TABLE_DEFAULT;
    use super::*;

    #[test]
    fn object_factors_default_on_free_objects_and_are_errors_elsewhere() {
        use crate::options::FactorOptions;
        let f = Factors::resolve(TaskKind::Pool(PoolTask::Push), None).unwrap();
        assert!(f.object_pos && !f.object_size);
        let f = Factors::resolve(TaskKind::Pool(PoolTask::DrawerClose), None).unwrap();
        assert!(!f.object_pos && !f.object_size);
        let on = FactorOptions {
            object_size: Some(true),
            ..FactorOptions::default()
        };
        assert!(Factors::resolve(TaskKind::Pool(PoolTask::DialTurn), Some(&on)).is_err());
        let f = Factors::resolve(TaskKind::Pool(PoolTask::PickPlace), Some(&on)).unwrap();
        assert!(f.object_pos && f.object_size);
        // The draw moves and scales the object within FactorWorld's ranges, and never starts
        // Push within reach of its goal.
        let mut rng = <Rng as rand::SeedableRng>::seed_from_u64(4);
        let (obj, goal) = PoolTask::Push.object_and_goal();
        let mut moved = 0;
        for _ in 0..200 {
            let i = sample_object(TaskKind::Pool(PoolTask::Push), &f, &mut rng);
            let (lo, hi) = OBJECT_RANGE;
            assert!(i.offset.cmpge(lo).all() && i.offset.cmple(hi).all());
            assert!((OBJECT_SCALE.0..OBJECT_SCALE.1).contains(&i.scale));
            let s = obj + i.offset;
            assert!((s.x - goal.x).hypot(s.y - goal.y) >= MIN_START_TO_GOAL);
            moved += usize::from(i.offset.length() > 0.01);
        }
        assert!(moved > 190);
        // Tasks without a free object draw nothing, so their episodes do not change.
        let before = rng.clone();
        let _ = sample_object(TaskKind::DoorLock, &f, &mut rng);
        assert_eq!(before, rng);
    }

    #[test]
    fn hammer_fills_the_second_object_slot() {
        use crate::Env;
        let mut env = crate::factorworld::make_task_env(
            TaskKind::Pool(PoolTask::Hammer),
            &crate::EnvOptions::default(),
        )
        .unwrap();
        let mut obs = vec![0.0; crate::factorworld::OBS_DIM];
        env.reset(Some(1), &mut obs).unwrap();
        let d = Vector::new(obs[39], obs[40], obs[41]) - TABLE_DEFAULT;
        let nail = Vector::new(obs[11], obs[12], obs[13]);
        assert!(
            (nail - (NAIL_BOX + NAIL_HEAD + d)).length() < 2e-3,
            "{nail:?}"
        );
        let mut env = crate::factorworld::make_task_env(
            TaskKind::Pool(PoolTask::Push),
            &crate::EnvOptions::default(),
        )
        .unwrap();
        env.reset(Some(1), &mut obs).unwrap();
        assert!(obs[11..18].iter().all(|x| *x == 0.0));
    }

    #[test]
    fn pool_fixtures_start_unsolved_and_stay_put() {
        for p in PoolTask::ALL {
            let kind = TaskKind::Pool(p);
            let (lo, hi) = kind.hand_bounds();
            let mut s = Scene::new(TABLE_DEFAULT, lo, hi, kind.hand_init());
            let f = kind.build(&mut s, Vector::ZERO);
            let (p0, _) = f.reference(&s);
            assert!(!f.evaluate(&s).success, "{p:?} starts solved");
            s.settle(20);
            let (p1, _) = f.reference(&s);
            assert!(p0.distance(p1) < 3e-3, "{p:?} drifted {p0:?} -> {p1:?}");
            assert!(s.is_finite());
        }
    }
}
