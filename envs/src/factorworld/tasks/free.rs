//! The free object that Reach, Push, PickPlace, SweepInto, Basketball and PickOutOfHole
//! share: a cube, a puck or a ball lying on the table, with a flat goal marker where the
//! goal is on the table.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::parts::colours;
use crate::factorworld::task::{Fixture, ObjectInit};
use crate::sim::Scene;

/// Half-size of the cube (Reach, PickPlace, SweepInto, PickOutOfHole).
pub const CUBE_HALF: f32 = 0.02;
/// Radius and half-height of the push puck.
pub const PUSH_PUCK: (f32, f32) = (0.025, 0.02);
/// Ball radius (Basketball).
pub const BALL_RADIUS: f32 = 0.025;
/// A free object's start is drawn again while it is this close to the goal (xy).
pub const MIN_START_TO_GOAL: f32 = 0.12;

/// The free object's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Shape {
    /// A cube of half-size [`CUBE_HALF`].
    Cube,
    /// An upright puck of [`PUSH_PUCK`].
    Puck,
    /// A ball of radius [`BALL_RADIUS`].
    Ball,
}

/// Build a free object of `shape` starting at `start` (its default centre, before the table
/// offset `delta` and the object factors' `obj`), with its goal at `goal`. A goal
/// `on_table` is marked with a flat disc and lowered to the object's resting height.
pub(crate) fn build_free(
    scene: &mut Scene,
    delta: Vector,
    obj: &ObjectInit,
    (start, goal): (Vector, Vector),
    shape: Shape,
    on_table: bool,
) -> Fixture {
    let s = obj.scale;
    let (collider, half_z) = match shape {
        Shape::Ball => {
            let r = BALL_RADIUS * s;
            (ColliderBuilder::ball(r), r)
        }
        Shape::Puck => {
            let (r, h) = (PUSH_PUCK.0 * s, PUSH_PUCK.1 * s);
            // parry's cylinders stand along y; turn it upright.
            let c = ColliderBuilder::cylinder(h, r).rotation(Vector::new(FRAC_PI_2, 0.0, 0.0));
            (c, h)
        }
        Shape::Cube => {
            let h = CUBE_HALF * s;
            (ColliderBuilder::cuboid(h, h, h), h)
        }
    };
    let centre = Vector::new(start.x, start.y, half_z) + obj.offset + delta;
    let goal = goal + delta;
    if on_table {
        // Sweep-into's hole and push's goal, as a flat disc on the table top; a sensor, so
        // the object slides onto it instead of catching on its 1 mm edge.
        scene.add_decoration(
            ColliderBuilder::cylinder(0.0005, 0.05)
                .sensor(true)
                .translation(Vector::new(goal.x, goal.y, delta.z + 0.0005))
                .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
                .user_data(colours::GOAL),
        );
    }
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(centre)
            .rotation(Vector::new(0.0, 0.0, obj.yaw)),
        vec![collider.friction(1.0).mass(0.1).user_data(colours::TARGET)],
    );
    let goal = if on_table {
        Vector::new(goal.x, goal.y, delta.z + half_z)
    } else {
        goal
    };
    let (lo, hi) = (centre.min(goal), centre.max(goal));
    Fixture {
        body,
        origin: centre,
        goal,
        second: None,
        keepout: vec![(
            Vector::new(lo.x - 0.1, lo.y - 0.1, delta.z - 0.1),
            Vector::new(hi.x + 0.1, hi.y + 0.1, delta.z + 0.3),
        )],
    }
}
