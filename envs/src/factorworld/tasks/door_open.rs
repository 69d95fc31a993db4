//! `MPG-DoorOpen-v0` (Meta-World's `door-open-v3`): pull a hinged door open by its handle.
//!
//! A door on a vertical hinge (−2–0 rad, damping 0.5) with a handle bar near its top edge
//! and a slot behind the bar. **Success**: |handle_x − goal_x| ≤ 0.08, the goal being where
//! the handle is with the door swung open.
//!
//! **Expert**: reach the slot behind the handle from above with closed fingers, hook into
//! it, then pull along the door's outward normal (which turns as the door swings) until
//! the door is open past 70°.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::moves::{BLOCK_HALF_Y, from_above};
use crate::factorworld::parts::{BAR_HALF, SLOT, colours, cuboid};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The door's position before the table offset.
pub const DOOR_POS: Vector = Vector::new(0.1, 0.95, 0.15);
/// Door-open hinge relative to the door position.
pub const DOOR_HINGE: Vector = Vector::new(-0.3, 0.0, 0.0);
/// Door-open handle relative to the hinge, in the door's frame. It sits near the door's top
/// edge so that the palm, hooked into its slot, passes over the door as it swings (the palm
/// keeps its world orientation and would otherwise strike the panel past ~15°).
pub const DOOR_HANDLE: Vector = Vector::new(0.24, -0.015 - SLOT - BAR_HALF, 0.115);

/// The door, swung to `angle` (0 closed, negative open); the goal is the handle swung open.
pub(crate) fn build_door(scene: &mut Scene, delta: Vector, angle: f32) -> Fixture {
    let d = DOOR_POS + delta;
    let hinge = d + DOOR_HINGE;
    scene.add_static(
        ColliderBuilder::cylinder(0.14, 0.015)
            .translation(hinge + Vector::new(-0.02, 0.0, 0.0))
            .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
            .user_data(colours::FIXTURE),
    );
    let post_y = -0.015 - SLOT * 0.5;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(hinge)
            .rotation(Vector::new(0.0, 0.0, angle)),
        vec![
            cuboid(
                Vector::new(0.15, 0.015, 0.13),
                Vector::new(0.15, 0.0, 0.0),
                colours::PANEL,
            )
            .mass(1.0),
            cuboid(
                Vector::new(0.066, BAR_HALF, BAR_HALF),
                DOOR_HANDLE,
                colours::TARGET,
            )
            .mass(0.02),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(DOOR_HANDLE.x - 0.058, post_y, DOOR_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(DOOR_HANDLE.x + 0.058, post_y, DOOR_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
        ],
    );
    let joint = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor1(hinge)
        .local_anchor2(Vector::ZERO)
        .limits([-2.0, 0.0])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.5)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    Fixture {
        body,
        origin: d,
        goal: d + Vector::new(-0.3, -0.45, 0.0),
        second: None,
        keepout: vec![(
            hinge + Vector::new(-0.12, -0.45, -0.2),
            hinge + Vector::new(0.42, 0.06, 0.3),
        )],
    }
}

/// Pull a hinged door open by its handle.
pub(crate) struct DoorOpen;

impl TaskDef for DoorOpen {
    fn names(&self) -> Names {
        Names {
            name: "DoorOpen",
            id: "MPG-DoorOpen-v0",
            metaworld: "door-open-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_door(scene, delta, 0.0)
    }

    fn reference_point(&self) -> Vector {
        DOOR_HANDLE
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        ((p.reference.x - p.fixture.goal.x).abs(), 0.08)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        // `out` is the door's outward normal (towards the robot when closed).
        let d = DOOR_POS + v.delta;
        let out = v.rot * Vector::new(0.0, -1.0, 0.0);
        let angle = 2.0 * v.rot.z.atan2(v.rot.w);
        let slot = v.obj - out * (BAR_HALF + 0.006 + BLOCK_HALF_Y) + Vector::new(0.0, 0.0, 0.025);
        let rel = h - slot;
        let in_slot = rel.x.abs() < 0.02 && rel.y.abs() < 0.02 && rel.z.abs() < 0.012;
        let to = if angle <= -1.22 {
            h
        } else if in_slot {
            slot + out * 0.05
        } else {
            from_above(h, slot, d.z + 0.21)
        };
        Command { to, grip: 1.0 }
    }
}
