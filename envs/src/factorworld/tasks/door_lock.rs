//! `MPG-DoorLock-v0` (Meta-World's `door-lock-v3`): push a lock lever on a door down.
//!
//! A lever on a hinge (0–π/2) is mounted on a fixed door and starts horizontal. It has no
//! gravity, standing in for a real lock's detent, so it stays where it is pushed.
//! **Success**: |goal_z − tip_z| ≤ 0.02, the goal being the tip turned down a quarter turn.
//!
//! **Expert**: come down over the lever's tip from above with closed fingers, then press
//! the tip down until it is at the goal's height.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::moves::{dist_xy, from_above};
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::{FINGER_REACH, Scene};

/// The door's position before the table offset.
pub const DOOR: Vector = Vector::new(0.0, 0.85, 0.15);
/// Lock lever pivot relative to the door position.
pub const LOCK_PIVOT: Vector = Vector::new(-0.05, -0.065, 0.05);
/// Distance from the lock pivot to the lock's reference point (its tip).
pub const LOCK_RADIUS: f32 = 0.1;

/// The door with its lock lever, horizontal or (`locked`) turned down.
pub(crate) fn build_lock(scene: &mut Scene, delta: Vector, locked: bool) -> Fixture {
    let d = DOOR + delta;
    scene.add_static(cuboid(Vector::new(0.15, 0.02, 0.13), d, colours::PANEL));
    let pivot = d + LOCK_PIVOT;
    // The axle from the door face to the lever; parry's cylinders run along y already.
    scene.add_static(
        ColliderBuilder::cylinder(0.0175, 0.01)
            .translation(Vector::new(pivot.x, d.y - 0.02 - 0.0175, pivot.z))
            .user_data(colours::FIXTURE),
    );
    let q0 = if locked { FRAC_PI_2 } else { 0.0 };
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(pivot)
            .rotation(Vector::new(0.0, q0, 0.0))
            // A real lock has a detent; without gravity the lever stays where it is pushed.
            .gravity_scale(0.0),
        vec![
            cuboid(
                Vector::new(0.06, 0.01, 0.012),
                Vector::new(0.05, 0.0, 0.0),
                colours::TARGET,
            )
            .mass(0.05),
        ],
    );
    let joint = RevoluteJointBuilder::new(Vector::Y)
        .local_anchor1(pivot)
        .local_anchor2(Vector::ZERO)
        .limits([0.0, FRAC_PI_2])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.05)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    let goal = if locked {
        pivot + Vector::new(LOCK_RADIUS, -0.04, 0.0)
    } else {
        pivot + Vector::new(0.0, -0.04, -LOCK_RADIUS)
    };
    Fixture {
        body,
        origin: d,
        goal,
        second: None,
        keepout: vec![(
            d + Vector::new(-0.25, -0.3, -0.2),
            d + Vector::new(0.25, 0.1, 0.3),
        )],
    }
}

/// The lever's tip in the lever's frame.
pub(crate) const LOCK_TIP: Vector = Vector::new(LOCK_RADIUS, 0.0, 0.0);

/// Push a lock lever on a door down.
pub(crate) struct DoorLock;

impl TaskDef for DoorLock {
    fn names(&self) -> Names {
        Names {
            name: "DoorLock",
            id: "MPG-DoorLock-v0",
            metaworld: "door-lock-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_lock(scene, delta, false)
    }

    fn reference_point(&self) -> Vector {
        LOCK_TIP
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        ((p.fixture.goal.z - p.reference.z).abs(), 0.02)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let pivot = DOOR + v.delta + LOCK_PIVOT;
        let goal_z = pivot.z - LOCK_RADIUS;
        let contact = FINGER_REACH + 0.012;
        let above = v.obj + Vector::new(-0.01, 0.0, contact + 0.008);
        let pressing = dist_xy(h, v.obj) < 0.03 && h.z < v.obj.z + contact + 0.02;
        let to = if v.obj.z <= goal_z + 0.008 {
            h
        } else if pressing {
            v.obj + Vector::new(-0.012, 0.0, contact - 0.02)
        } else {
            from_above(h, above, pivot.z + 0.16)
        };
        Command { to, grip: 1.0 }
    }
}
