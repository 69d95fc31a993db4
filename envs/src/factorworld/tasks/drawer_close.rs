//! `MPG-DrawerClose-v0` (Meta-World's `drawer-close-v3`): push an open drawer closed.
//!
//! The drawer of `MPG-DrawerOpen-v0`, starting 0.15 m open (Meta-World's `maxDist`).
//! **Success**: ‖handle − goal‖ ≤ 0.065, the goal being the handle with the drawer closed.
//!
//! **Expert**: come down in front of the handle bar with closed fingers, then push its
//! front face until the drawer is closed.

use rapier3d::prelude::*;

use super::drawer_open::{DRAWER_BASE, DRAWER_HANDLE, build_drawer};
use crate::factorworld::moves::{BLOCK_HALF_Y, from_above};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_DROP, Scene};

/// How far the drawer starts open (Meta-World's `maxDist` 0.15).
pub const DRAWER_CLOSE_OPEN: f32 = 0.15;

/// Push an open drawer closed.
pub(crate) struct DrawerClose;

impl TaskDef for DrawerClose {
    fn names(&self) -> Names {
        Names {
            name: "DrawerClose",
            id: "MPG-DrawerClose-v0",
            metaworld: "drawer-close-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let mut f = build_drawer(scene, delta, DRAWER_CLOSE_OPEN);
        f.goal = f.origin + DRAWER_HANDLE;
        f
    }

    fn reference_point(&self) -> Vector {
        DRAWER_HANDLE
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.065)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        // Push the handle bar's front face with the closed fingers until closed.
        let base = DRAWER_BASE + v.delta;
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
        Command { to, grip: 1.0 }
    }
}
