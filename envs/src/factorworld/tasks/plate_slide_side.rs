//! `MPG-PlateSlideSide-v0` (Meta-World's `plate-slide-side-v3`): push a puck on slides
//! sideways.
//!
//! The puck on two slides of `MPG-PlateSlide-v0`, with the goal 0.25 m to −x.
//! **Success**: ‖puck − goal‖ ≤ 0.07.
//!
//! **Expert**: put the closed fingers on the puck's side away from the goal and push,
//! steering across the push direction.

use rapier3d::prelude::*;

use super::plate_slide::build_plate;
use crate::factorworld::moves::push_puck;
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

const GOAL: Vector = Vector::new(-0.25, 0.6, 0.015);

/// Push a puck on slides sideways.
pub(crate) struct PlateSlideSide;

impl TaskDef for PlateSlideSide {
    fn names(&self) -> Names {
        Names {
            name: "PlateSlideSide",
            id: "MPG-PlateSlideSide-v0",
            metaworld: "plate-slide-side-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        build_plate(scene, delta, GOAL, [-0.3, 0.05], [-0.1, 0.1])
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
