//! `MPG-SweepInto-v0` (Meta-World's `sweep-into-v3`): move a free cube to the place of the
//! hole.
//!
//! A free cube (0.04); the hole is a marked disc on the table (our table is one solid box).
//! **Success**: ‖cube − goal‖ ≤ 0.05.
//!
//! **Expert**: open fingers down around the cube at table height, close, then slide it to
//! the goal in the grasp (Meta-World's sweep policy also closes on the object).

use rapier3d::prelude::*;

use super::free::{CUBE_HALF, MIN_START_TO_GOAL, Shape, build_free};
use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

const START: Vector = Vector::new(0.0, 0.6, CUBE_HALF);
const GOAL: Vector = Vector::new(0.0, 0.84, CUBE_HALF);

/// Move a free cube to the place of the hole.
pub(crate) struct SweepInto;

impl TaskDef for SweepInto {
    fn names(&self) -> Names {
        Names {
            name: "SweepInto",
            id: "MPG-SweepInto-v0",
            metaworld: "sweep-into-v3",
        }
    }

    fn free_object(&self) -> Option<FreeObject> {
        Some(FreeObject {
            start: START,
            goal: GOAL,
            min_start_to_goal: Some(MIN_START_TO_GOAL),
            turns: true,
        })
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        build_free(scene, delta, obj, (START, GOAL), Shape::Cube, true)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.05)
    }

    fn command(&self, v: &View) -> Command {
        grasp_and_slide(v, GOAL + v.delta, f32::INFINITY)
    }
}
