//! `MPG-Reach-v0` (Meta-World's `reach-v3`): move the hand to a point in the air.
//!
//! A free cube (0.04) lies on the table, unused, as in Meta-World. **Success**:
//! ‖tcp − goal‖ ≤ 0.05, the tcp being the point between the finger pads. A hand start within
//! 0.1 of the goal is drawn again, so an episode never begins solved.
//!
//! **Expert**: move the tcp straight to the goal with the fingers open.

use rapier3d::prelude::*;

use super::free::{CUBE_HALF, Shape, build_free};
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::{FINGER_DROP, Scene};

const START: Vector = Vector::new(0.0, 0.6, CUBE_HALF);
const GOAL: Vector = Vector::new(-0.1, 0.8, 0.2);

/// Move the hand to a point in the air.
pub(crate) struct Reach;

impl TaskDef for Reach {
    fn names(&self) -> Names {
        Names {
            name: "Reach",
            id: "MPG-Reach-v0",
            metaworld: "reach-v3",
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

    fn hand_start_ok(&self, hand: Vector, delta: Vector) -> bool {
        // The goal is a point in the air that the arm factor's range covers.
        (hand - Vector::new(0.0, 0.0, FINGER_DROP)).distance(GOAL + delta) >= 0.1
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        build_free(scene, delta, obj, (START, GOAL), Shape::Cube, false)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.scene.tcp().distance(p.fixture.goal), 0.05)
    }

    fn command(&self, v: &View) -> Command {
        // The tcp is between the pads, FINGER_DROP under the hand.
        Command {
            to: GOAL + v.delta + Vector::new(0.0, 0.0, FINGER_DROP),
            grip: -1.0,
        }
    }
}
