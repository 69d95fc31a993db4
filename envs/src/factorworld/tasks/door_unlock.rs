//! `MPG-DoorUnlock-v0` (Meta-World's `door-unlock-v3`): push a lowered lock lever back up,
//! sideways.
//!
//! The same door and lever as `MPG-DoorLock-v0`, starting locked (turned down).
//! **Success**: |goal_x − tip_x| ≤ 0.02, the goal being the tip back at horizontal.
//!
//! **Expert**: come down beside the lever's tip (on the −x side, in front of the axle) with
//! closed fingers, then push along +x until the tip is at the goal.

use rapier3d::prelude::*;

use super::door_lock::{DOOR, LOCK_PIVOT, LOCK_RADIUS, LOCK_TIP, build_lock};
use crate::factorworld::moves::{BLOCK_HALF_X, from_above};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// Push a lowered lock lever back up, sideways.
pub(crate) struct DoorUnlock;

impl TaskDef for DoorUnlock {
    fn names(&self) -> Names {
        Names {
            name: "DoorUnlock",
            id: "MPG-DoorUnlock-v0",
            metaworld: "door-unlock-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_lock(scene, delta, true)
    }

    fn reference_point(&self) -> Vector {
        LOCK_TIP
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        ((p.fixture.goal.x - p.reference.x).abs(), 0.02)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let pivot = DOOR + v.delta + LOCK_PIVOT;
        let goal_x = pivot.x + LOCK_RADIUS;
        // 14 mm in front of the lever's plane, so the palm clears the axle behind it.
        let side = v.obj + Vector::new(-0.012 - BLOCK_HALF_X - 0.015, -0.014, 0.033);
        let pushing = (h.y - side.y).abs() < 0.01
            && (h.z - side.z).abs() < 0.02
            && h.x > v.obj.x - 0.07
            && h.x < v.obj.x;
        let to = if v.obj.x >= goal_x - 0.008 {
            h
        } else if pushing {
            side + Vector::new(0.03, 0.0, 0.005)
        } else {
            from_above(h, side, pivot.z + 0.16)
        };
        Command { to, grip: 1.0 }
    }
}
