//! `MPG-Push-v0` (Meta-World's `push-v3`): move a free puck to a goal on the table.
//!
//! A free puck (r 0.025) and a marked disc as the goal. **Success**: ‖puck − goal‖ ≤ 0.05.
//!
//! **Expert**: open fingers down around the puck at table height, close, then slide it to
//! the goal in the grasp (Meta-World's push policy also closes on the object).

use rapier3d::prelude::*;

use super::free::{MIN_START_TO_GOAL, PUSH_PUCK, Shape, build_free};
use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

const START: Vector = Vector::new(0.0, 0.6, PUSH_PUCK.1);
const GOAL: Vector = Vector::new(0.1, 0.8, PUSH_PUCK.1);

/// Move a free puck to a goal on the table.
pub(crate) struct Push;

impl TaskDef for Push {
    fn names(&self) -> Names {
        Names {
            name: "Push",
            id: "MPG-Push-v0",
            metaworld: "push-v3",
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
        build_free(scene, delta, obj, (START, GOAL), Shape::Puck, true)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.05)
    }

    fn command(&self, v: &View) -> Command {
        grasp_and_slide(v, GOAL + v.delta, f32::INFINITY)
    }
}
