//! `MPG-HandlePressSide-v0` (Meta-World's `handle-press-side-v3`): press a sideways handle
//! down.
//!
//! A handle bar pointing +x from a fixed box, on a vertical slide (0.1 travel, damping 30),
//! starting up; it keeps its height when let go. **Success**: ‖tip − goal‖ ≤ 0.02, the
//! goal being the tip pressed its full travel.
//!
//! **Expert**: come down over the bar's tip with closed fingers, then press it down.

use rapier3d::prelude::*;

use crate::factorworld::moves::from_above;
use crate::factorworld::parts::{colours, cuboid, damped};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_REACH, Scene};

/// Handle travel of the handle tasks (their slide's range).
pub const HANDLE_TRAVEL: f32 = 0.1;
/// Height of the raised handle bar's centre above the table.
pub const HANDLE_TOP_Z: f32 = 0.17;
/// Half-extents of the handle box (the fixed part).
const HANDLE_BOX_HALF: Vector = Vector::new(0.04, 0.04, 0.1);
/// Half-length of the handle bar, and the tip's distance from the bar's centre.
const HANDLE_BAR_HALF_LEN: f32 = 0.06;
pub(crate) const HANDLE_TIP: f32 = 0.05;

/// The handle tasks: a box with a bar on a vertical slide. The `side` bar (HandlePressSide)
/// points +x and starts up; the other (HandlePull) points at the robot (−y) and starts
/// pressed down. The goal is the tip at the slide's other end.
pub(crate) fn build_handle(scene: &mut Scene, delta: Vector, side: bool) -> Fixture {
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

/// Press a sideways handle down.
pub(crate) struct HandlePressSide;

impl TaskDef for HandlePressSide {
    fn names(&self) -> Names {
        Names {
            name: "HandlePressSide",
            id: "MPG-HandlePressSide-v0",
            metaworld: "handle-press-side-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_handle(scene, delta, true)
    }

    fn reference_point(&self) -> Vector {
        Vector::new(HANDLE_TIP, 0.0, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.02)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let tip = v.obj;
        let goal_z = v.delta.z + HANDLE_TOP_Z - HANDLE_TRAVEL;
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
        Command { to, grip: 1.0 }
    }
}
