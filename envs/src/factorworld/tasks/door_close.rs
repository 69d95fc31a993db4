//! `MPG-DoorClose-v0` (Meta-World's `door-close-v3`): swing an open door closed.
//!
//! The door of `MPG-DoorOpen-v0`, starting open at −π/2. **Success**: ‖handle − goal‖ ≤
//! 0.08, the goal being the handle with the door closed.
//!
//! **Expert**: come in from −x and push the open door's outer face at 0.11 from the hinge,
//! inside the handle (a descent beside it would land on it), along the direction the face
//! moves as the door closes.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use super::door_open::{DOOR_HANDLE, DOOR_HINGE, DOOR_POS, build_door};
use crate::factorworld::moves::from_above;
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_DROP, Scene};

/// Swing an open door closed.
pub(crate) struct DoorClose;

impl TaskDef for DoorClose {
    fn names(&self) -> Names {
        Names {
            name: "DoorClose",
            id: "MPG-DoorClose-v0",
            metaworld: "door-close-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(-0.5, 0.6, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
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

    fn reference_point(&self) -> Vector {
        DOOR_HANDLE
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.08)
    }

    fn command(&self, v: &View) -> Command {
        Command {
            to: door_close_waypoint(v),
            grip: 1.0,
        }
    }
}

/// Push the open door's outer face at 0.11 from the hinge, inside the handle (which spans
/// 0.17–0.31 along the door), along the direction the face moves as the door closes.
fn door_close_waypoint(v: &View) -> Vector {
    let h = v.hand;
    let d = DOOR_POS + v.delta;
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
