//! `MPG-Basketball-v0` (Meta-World's `basketball-v3`): put a free ball into a hoop.
//!
//! A free ball (r 0.025) and a hoop: a pole, a backboard and a square ring 0.25 m up.
//! **Success**: ‖ball − ring centre‖ ≤ 0.08. The ball's start is drawn again while under
//! the ring (within 0.17 of it), where it could not be lifted out.
//!
//! **Expert**: grasp the ball at table height, lift it straight up to above the ring, carry
//! it over, lower it in. A ball held at two points turns freely about the line between the
//! pads and rolls out of a grasp that stops hard, so it is carried at 0.4 of full speed.

use rapier3d::prelude::*;

use super::free::{BALL_RADIUS, Shape, build_free};
use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

/// The hoop's base (Meta-World's default basket position).
pub const HOOP_BASE: Vector = Vector::new(0.0, 0.9, 0.0);
/// The ring centre relative to the hoop's base (the goal: Meta-World's basket
/// + (0, −0.083, 0.25)).
pub const HOOP_RING: Vector = Vector::new(0.0, -0.083, 0.25);
/// Inner half-width of the (square) ring.
const RING_HALF: f32 = 0.06;
const START: Vector = Vector::new(0.0, 0.6, BALL_RADIUS);

/// The hoop: a pole, a backboard and a square ring of four bars around the goal.
fn build_hoop(scene: &mut Scene, delta: Vector) {
    let b = HOOP_BASE + delta;
    let ring = b + HOOP_RING;
    let top = ring.z + 0.13;
    scene.add_static(cuboid(
        Vector::new(0.012, 0.012, (top - delta.z) * 0.5),
        Vector::new(b.x, b.y + 0.03, (top + delta.z) * 0.5),
        colours::FIXTURE,
    ));
    scene.add_static(cuboid(
        Vector::new(0.12, 0.008, 0.09),
        Vector::new(b.x, b.y + 0.01, ring.z + 0.06),
        colours::PANEL,
    ));
    let t = 0.006;
    let o = RING_HALF + t;
    for (half, at) in [
        (Vector::new(o + t, t, t), Vector::new(0.0, -o, 0.0)),
        (Vector::new(o + t, t, t), Vector::new(0.0, o, 0.0)),
        (Vector::new(t, o, t), Vector::new(-o, 0.0, 0.0)),
        (Vector::new(t, o, t), Vector::new(o, 0.0, 0.0)),
    ] {
        scene.add_static(cuboid(half, ring + at, colours::TARGET));
    }
    // The ring's back bar meets the backboard.
    scene.add_static(cuboid(
        Vector::new(0.02, (b.y - ring.y - o) * 0.5, t),
        Vector::new(ring.x, (b.y + ring.y + o) * 0.5, ring.z),
        colours::TARGET,
    ));
}

/// Put a free ball into a hoop.
pub(crate) struct Basketball;

impl TaskDef for Basketball {
    fn names(&self) -> Names {
        Names {
            name: "Basketball",
            id: "MPG-Basketball-v0",
            metaworld: "basketball-v3",
        }
    }

    fn free_object(&self) -> Option<FreeObject> {
        Some(FreeObject {
            start: START,
            goal: HOOP_BASE + HOOP_RING,
            min_start_to_goal: Some(0.17),
            turns: true,
        })
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        build_hoop(scene, delta);
        let goal = HOOP_BASE + HOOP_RING;
        build_free(scene, delta, obj, (START, goal), Shape::Ball, false)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.08)
    }

    fn command(&self, v: &View) -> Command {
        // Lift the ball straight up to above the ring, carry it over, lower it in.
        let g = HOOP_BASE + HOOP_RING + v.delta;
        let o = v.obj;
        let over = g.z + 0.1;
        let target = if (o.x - g.x).hypot(o.y - g.y) < 0.02 {
            g
        } else if o.z < over - 0.02 {
            Vector::new(o.x, o.y, over)
        } else {
            Vector::new(g.x, g.y, over)
        };
        grasp_and_slide(v, target, 0.016)
    }
}
