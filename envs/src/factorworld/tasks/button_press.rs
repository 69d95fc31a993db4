//! `MPG-ButtonPress-v0` (Meta-World's `button-press-v3`): press a button.
//!
//! The button box of `MPG-ButtonPressWall-v0` without its wall. **Success**:
//! |goal_y − face_y| ≤ 0.02, the goal being the face pressed its full travel.
//!
//! **Expert**: as for the wall task: come in from above to in front of the face with closed
//! fingers, then push it in (+y).

use rapier3d::prelude::*;

use super::button_press_wall::{BUTTON_FACE, BUTTON_TRAVEL, build_button, button_command};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// Press a button (no wall).
pub(crate) struct ButtonPress;

impl TaskDef for ButtonPress {
    fn names(&self) -> Names {
        Names {
            name: "ButtonPress",
            id: "MPG-ButtonPress-v0",
            metaworld: "button-press-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let mut f = build_button(scene, delta, false);
        f.goal = f.origin + BUTTON_FACE + Vector::new(0.0, BUTTON_TRAVEL, 0.0);
        f
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        ((p.fixture.goal.y - p.reference.y).abs(), 0.02)
    }

    fn command(&self, v: &View) -> Command {
        button_command(v)
    }
}
