//! `MPG-ButtonPressWall-v0` (Meta-World's `button-press-wall-v3`): press a button that sits
//! behind a wall.
//!
//! A button on a prismatic joint (0.06 travel, damping 1) in a fixed box, with a 0.2 m wall
//! between it and the robot. **Success**: |goal_y − face_y| ≤ 0.03, the goal being the
//! face pressed its full travel.
//!
//! **Expert**: come over the wall from above to in front of the button's face with closed
//! fingers, then push the face in (+y).

use rapier3d::prelude::*;

use crate::factorworld::moves::{BLOCK_HALF_Y, from_above};
use crate::factorworld::parts::{colours, cuboid, damped};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The button box's position before the table offset.
pub const BUTTON_BOX: Vector = Vector::new(0.0, 0.9, 0.115);
/// Button face at rest relative to the button box position.
pub const BUTTON_FACE: Vector = Vector::new(0.0, -0.07, 0.0);
/// Button travel (its joint limit).
pub const BUTTON_TRAVEL: f32 = 0.06;

/// The button box, with the wall in front of it when `wall`; the goal is the face pressed
/// its full travel.
pub(crate) fn build_button(scene: &mut Scene, delta: Vector, wall: bool) -> Fixture {
    let c = BUTTON_BOX + delta;
    let face = c + BUTTON_FACE;
    scene.add_static(cuboid(
        Vector::new(0.06, 0.04, 0.06),
        c + Vector::new(0.0, 0.04, 0.0),
        colours::FIXTURE,
    ));
    if wall {
        // The wall between the hand and the button, 0.2 high.
        scene.add_static(cuboid(
            Vector::new(0.12, 0.01, 0.1),
            Vector::new(c.x, face.y - 0.1, delta.z + 0.1),
            colours::PANEL,
        ));
    }
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(face),
        vec![
            ColliderBuilder::cylinder(0.035, 0.02)
                .translation(Vector::new(0.0, 0.035, 0.0))
                .friction(1.0)
                .mass(0.05)
                .user_data(colours::TARGET),
        ],
    );
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            face,
            Rotation::from_rotation_arc(Vector::X, Vector::Y),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            Vector::Y,
        )))
        .limits(JointAxis::LinX, [0.0, BUTTON_TRAVEL])
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 1.0).build());
    Fixture {
        body,
        origin: c,
        goal: face + Vector::new(0.0, BUTTON_TRAVEL, 0.0),
        second: None,
        keepout: vec![(
            c + Vector::new(-0.2, -0.3, -0.2),
            c + Vector::new(0.2, 0.1, 0.3),
        )],
    }
}

/// Button presses (with or without the wall): come in from above, then push the face in +y.
pub(crate) fn button_command(v: &View) -> Command {
    let h = v.hand;
    let box_pos = BUTTON_BOX + v.delta;
    let goal_y = box_pos.y + BUTTON_FACE.y + BUTTON_TRAVEL;
    let pre = v.obj + Vector::new(0.0, -BLOCK_HALF_Y - 0.012, 0.028);
    let pushing = (h.x - v.obj.x).abs() < 0.015
        && (h.z - pre.z).abs() < 0.015
        && h.y > v.obj.y - 0.06
        && h.y < v.obj.y;
    let to = if v.obj.y >= goal_y - 0.012 {
        h
    } else if pushing {
        Vector::new(v.obj.x, v.obj.y + 0.02, pre.z)
    } else {
        from_above(h, pre, v.delta.z + 0.3)
    };
    Command { to, grip: 1.0 }
}

/// Press a button that sits behind a wall.
pub(crate) struct ButtonPressWall;

impl TaskDef for ButtonPressWall {
    fn names(&self) -> Names {
        Names {
            name: "ButtonPressWall",
            id: "MPG-ButtonPressWall-v0",
            metaworld: "button-press-wall-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_button(scene, delta, true)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        ((p.fixture.goal.y - p.reference.y).abs(), 0.03)
    }

    fn command(&self, v: &View) -> Command {
        button_command(v)
    }
}
