//! `MPG-PickPlace-v0` (Meta-World's `pick-place-v3`): pick a free cube up and hold it at a
//! goal in the air.
//!
//! A free cube (0.04) and a goal 0.2 m above the table. **Success**: ‖cube − goal‖ ≤ 0.07.
//!
//! **Expert**: open fingers down around the cube at table height, close, wait for the
//! fingers to finish closing, then carry it to the goal.

use rapier3d::prelude::*;

use super::free::{CUBE_HALF, Shape, build_free};
use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

const START: Vector = Vector::new(0.0, 0.6, CUBE_HALF);
const GOAL: Vector = Vector::new(0.1, 0.8, 0.2);

/// Pick a free cube up and hold it at a goal in the air.
pub(crate) struct PickPlace;

impl TaskDef for PickPlace {
    fn names(&self) -> Names {
        Names {
            name: "PickPlace",
            id: "MPG-PickPlace-v0",
            metaworld: "pick-place-v3",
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
        build_free(scene, delta, obj, (START, GOAL), Shape::Cube, false)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        grasp_and_slide(v, GOAL + v.delta, f32::INFINITY)
    }
}
