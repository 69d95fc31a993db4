//! `MPG-HandlePull-v0` (Meta-World's `handle-pull-v3`): pull a pressed handle up.
//!
//! The handle of `MPG-HandlePressSide-v0` facing the robot (−y), starting pressed down.
//! **Success**: ‖tip − goal‖ ≤ 0.05, the goal being the tip raised its full travel.
//!
//! **Expert**: close the open fingers around the bar near its tip, then lift slowly enough
//! that the slide's damping stays well under the grip's friction.

use rapier3d::prelude::*;

use super::handle_press_side::{HANDLE_TIP, HANDLE_TOP_Z, build_handle};
use crate::factorworld::moves::from_above;
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_DROP, Scene};

/// Pull a pressed handle up.
pub(crate) struct HandlePull;

impl TaskDef for HandlePull {
    fn names(&self) -> Names {
        Names {
            name: "HandlePull",
            id: "MPG-HandlePull-v0",
            metaworld: "handle-pull-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_handle(scene, delta, false)
    }

    fn reference_point(&self) -> Vector {
        Vector::new(0.0, -HANDLE_TIP, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.05)
    }

    fn command(&self, v: &View) -> Command {
        // Close the open fingers around the bar near its tip, then lift slowly enough that
        // the slide's damping (30 N·s/m) stays well under the grip's friction.
        let h = v.hand;
        let closed = 1.0;
        let tip = v.obj;
        let goal_z = v.delta.z + HANDLE_TOP_Z;
        let at = Vector::new(tip.x, tip.y + 0.015, tip.z + FINGER_DROP - 0.004);
        let there =
            (h.x - at.x).abs() < 0.01 && (h.y - at.y).abs() < 0.012 && (h.z - at.z).abs() < 0.01;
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
}
