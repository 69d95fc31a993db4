//! `MPG-PickOutOfHole-v0` (Meta-World's `pick-out-of-hole-v3`): lift a free cube out of a
//! pit to a point in the air.
//!
//! Our table is one solid box, so the hole is a pit of four walls on it (0.05 deep, as
//! Meta-World's hand may go 0.05 under the table top there) around the cube's start; the
//! object position factor moves cube and pit together, so the cube always starts in the
//! hole. **Success**: ‖cube − goal‖ ≤ 0.07, the goal 0.2 m up.
//!
//! **Expert**: grasp the cube in the pit, lift it straight up out of the pit, then carry it
//! to the goal.

use rapier3d::prelude::*;

use super::free::{CUBE_HALF, Shape, build_free};
use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

const START: Vector = Vector::new(0.0, 0.75, CUBE_HALF);
const GOAL: Vector = Vector::new(0.0, 0.6, 0.2);
/// Inner half-extents (x, y) and depth of the pit: wide enough in x for the open fingers
/// (±0.068), in y for the palm (±0.02) and a turned cube.
const PIT: Vector = Vector::new(0.08, 0.04, 0.05);

/// The pit's four walls around `centre`, standing on the table top at height `top`.
fn build_pit(scene: &mut Scene, centre: Vector, top: f32) {
    let t = 0.01;
    let z = top + PIT.z * 0.5;
    for (half, at) in [
        (
            Vector::new(PIT.x + 2.0 * t, t, PIT.z * 0.5),
            Vector::new(0.0, -PIT.y - t, 0.0),
        ),
        (
            Vector::new(PIT.x + 2.0 * t, t, PIT.z * 0.5),
            Vector::new(0.0, PIT.y + t, 0.0),
        ),
        (
            Vector::new(t, PIT.y, PIT.z * 0.5),
            Vector::new(-PIT.x - t, 0.0, 0.0),
        ),
        (
            Vector::new(t, PIT.y, PIT.z * 0.5),
            Vector::new(PIT.x + t, 0.0, 0.0),
        ),
    ] {
        scene.add_static(cuboid(
            half,
            Vector::new(centre.x, centre.y, z) + at,
            colours::FIXTURE,
        ));
    }
}

/// Lift a free cube out of a pit to a point in the air.
pub(crate) struct PickOutOfHole;

impl TaskDef for PickOutOfHole {
    fn names(&self) -> Names {
        Names {
            name: "PickOutOfHole",
            id: "MPG-PickOutOfHole-v0",
            metaworld: "pick-out-of-hole-v3",
        }
    }

    fn free_object(&self) -> Option<FreeObject> {
        Some(FreeObject {
            start: START,
            goal: GOAL,
            min_start_to_goal: None,
            turns: true,
        })
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        let f = build_free(scene, delta, obj, (START, GOAL), Shape::Cube, false);
        build_pit(scene, f.origin, delta.z);
        f
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        // Straight up out of the pit first, then to the goal.
        let d = v.delta;
        let g = GOAL + d;
        let o = v.obj;
        let clear = d.z + PIT.z + 0.05;
        let target = if o.z < clear - 0.01 && (o.x - g.x).hypot(o.y - g.y) > 0.02 {
            Vector::new(o.x, o.y, clear + 0.02)
        } else {
            g
        };
        grasp_and_slide(v, target, f32::INFINITY)
    }
}
