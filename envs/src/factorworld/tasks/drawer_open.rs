//! `MPG-DrawerOpen-v0` (Meta-World's `drawer-open-v3`): pull a drawer open by its handle.
//!
//! A drawer slides out of a fixed case on a prismatic joint (0.2 m travel, damping 2); its
//! handle is a bar with a slot behind it. **Success**: ‖handle − goal‖ ≤ 0.03, the goal
//! being the handle pulled out the drawer's full travel.
//!
//! **Expert**: reach the slot behind the handle from above with closed fingers, hook into
//! it, then pull towards the robot until the handle is at the goal.

use rapier3d::prelude::*;

use crate::factorworld::moves::{BLOCK_HALF_Y, from_above};
use crate::factorworld::parts::{BAR_HALF, SLOT, colours, cuboid, damped};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// Drawer handle relative to the drawer base (the drawer's origin when closed).
pub const DRAWER_HANDLE: Vector = Vector::new(0.0, -0.1 - SLOT - BAR_HALF, 0.09);
/// How far the drawer slides out (its joint limit) and how far the goal is. Meta-World's
/// goal is 0.2 m out too; our drawer's joint stops there.
pub const DRAWER_TRAVEL: f32 = 0.2;
/// The drawer base (its case's front, closed) before the table offset.
pub const DRAWER_BASE: Vector = Vector::new(0.0, 0.9, 0.0);

/// The drawer, pulled out by `open` metres (0 closed); the goal is the handle fully out.
pub(crate) fn build_drawer(scene: &mut Scene, delta: Vector, open: f32) -> Fixture {
    let b = DRAWER_BASE + delta;
    scene.add_static(cuboid(
        Vector::new(0.11, 0.0875, 0.07),
        b + Vector::new(0.0, -0.0075, 0.07),
        colours::FIXTURE,
    ));
    let hy = DRAWER_HANDLE.y;
    let post_y = -0.1 - SLOT * 0.5;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(b - Vector::new(0.0, open, 0.0)),
        vec![
            cuboid(
                Vector::new(0.1, 0.09, 0.04),
                Vector::new(0.0, -0.01, 0.05),
                colours::PANEL,
            )
            .mass(0.3),
            cuboid(
                Vector::new(0.1, 0.005, 0.06),
                Vector::new(0.0, -0.095, 0.07),
                colours::PANEL,
            )
            .mass(0.1),
            cuboid(
                Vector::new(0.066, BAR_HALF, BAR_HALF),
                Vector::new(0.0, hy, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.02),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(-0.058, post_y, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(0.058, post_y, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
        ],
    );
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            b,
            Rotation::from_rotation_arc(Vector::X, -Vector::Y),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            -Vector::Y,
        )))
        .limits(JointAxis::LinX, [0.0, DRAWER_TRAVEL])
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 2.0).build());
    Fixture {
        body,
        origin: b,
        goal: b + DRAWER_HANDLE + Vector::new(0.0, -DRAWER_TRAVEL, 0.0),
        second: None,
        keepout: vec![(
            b + Vector::new(-0.2, -0.45, -0.1),
            b + Vector::new(0.2, 0.1, 0.4),
        )],
    }
}

/// Pull a drawer open by its handle.
pub(crate) struct DrawerOpen;

impl TaskDef for DrawerOpen {
    fn names(&self) -> Names {
        Names {
            name: "DrawerOpen",
            id: "MPG-DrawerOpen-v0",
            metaworld: "drawer-open-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_drawer(scene, delta, 0.0)
    }

    fn reference_point(&self) -> Vector {
        DRAWER_HANDLE
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.03)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        // Closed fingers hook into the slot behind the handle bar, then pull.
        let base = DRAWER_BASE + v.delta;
        let goal_y = base.y + DRAWER_HANDLE.y - DRAWER_TRAVEL;
        let slot = v.obj + Vector::new(0.0, BAR_HALF + 0.006 + BLOCK_HALF_Y, 0.025);
        let in_slot = (h.x - slot.x).abs() < 0.015
            && (h.y - slot.y).abs() < 0.02
            && (h.z - slot.z).abs() < 0.012;
        let to = if v.obj.y <= goal_y + 0.004 {
            h
        } else if in_slot {
            Vector::new(slot.x, (slot.y - 0.05).max(goal_y + 0.02), slot.z)
        } else {
            from_above(h, slot, base.z + 0.25)
        };
        Command { to, grip: 1.0 }
    }
}
