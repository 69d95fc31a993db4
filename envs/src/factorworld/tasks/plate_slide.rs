//! `MPG-PlateSlide-v0` (Meta-World's `plate-slide-v3`): push a puck on slides away from the
//! robot.
//!
//! The puck on two slides of `MPG-PlateSlideBack-v0`, starting at the table's centre, with
//! a marked goal 0.25 m further away. **Success**: ‖puck − goal‖ ≤ 0.07.
//!
//! **Expert**: put the closed fingers on the puck's side away from the goal and push,
//! steering across the push direction.

use rapier3d::prelude::*;

use super::plate_slide_back::build_slide_puck;
use crate::factorworld::moves::push_puck;
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The puck's start before the table offset (both pool plate slides).
const START: Vector = Vector::new(0.0, 0.6, 0.015);
const GOAL: Vector = Vector::new(0.0, 0.85, 0.015);

/// The pool's puck on two slides from the table's centre to `goal` (before the table
/// offset), travelling `lim_x` and `lim_y`, with the region between kept free.
pub(crate) fn build_plate(
    scene: &mut Scene,
    delta: Vector,
    goal: Vector,
    lim_x: [f32; 2],
    lim_y: [f32; 2],
) -> Fixture {
    let start = START + delta;
    let goal = goal + delta;
    let mut f = build_slide_puck(scene, start, goal, lim_x, lim_y, delta.z);
    let lo = start.min(goal);
    let hi = start.max(goal);
    f.keepout = vec![(
        lo + Vector::new(-0.12, -0.12, -0.1),
        hi + Vector::new(0.12, 0.12, 0.3),
    )];
    f
}

/// Push a puck on slides away from the robot.
pub(crate) struct PlateSlide;

impl TaskDef for PlateSlide {
    fn names(&self) -> Names {
        Names {
            name: "PlateSlide",
            id: "MPG-PlateSlide-v0",
            metaworld: "plate-slide-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_plate(scene, delta, GOAL, [-0.2, 0.2], [-0.05, 0.3])
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        Command {
            to: push_puck(v, GOAL + v.delta),
            grip: 1.0,
        }
    }
}
