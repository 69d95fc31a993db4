//! `MPG-WindowOpen-v0` (Meta-World's `window-open-v3`): slide a window open.
//!
//! A window pane on a horizontal slide (0.2 travel, damping 2) in a fixed frame, with a
//! handle on its front. **Success**: ‖handle − goal‖ ≤ 0.05, the goal being the handle slid
//! the full travel to +x.
//!
//! **Expert**: come down to the −x side of the handle with closed fingers, the palm level
//! with the handle's top, then push along +x.

use rapier3d::prelude::*;

use crate::factorworld::moves::from_above;
use crate::factorworld::parts::{colours, cuboid, damped};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_DROP, Scene};

/// Window travel (Meta-World's slide range).
pub const WINDOW_TRAVEL: f32 = 0.2;
/// Meta-World's window handle start, before the table offset.
const HANDLE_START: Vector = Vector::new(-0.1, 0.785, 0.16);
/// The handle's place on the pane.
const WINDOW_HANDLE: Vector = Vector::new(-0.08, -0.035, 0.0);
const WINDOW_HANDLE_HALF: Vector = Vector::new(0.01, 0.025, 0.03);

/// Slide a window open.
pub(crate) struct WindowOpen;

impl TaskDef for WindowOpen {
    fn names(&self) -> Names {
        Names {
            name: "WindowOpen",
            id: "MPG-WindowOpen-v0",
            metaworld: "window-open-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let handle = HANDLE_START + delta;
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

    fn reference_point(&self) -> Vector {
        WINDOW_HANDLE
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.05)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let handle = v.obj;
        let goal_x = HANDLE_START.x + v.delta.x + WINDOW_TRAVEL;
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
        Command { to, grip: 1.0 }
    }
}
