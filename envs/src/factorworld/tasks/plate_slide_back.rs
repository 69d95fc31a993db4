//! `MPG-PlateSlideBack-v0` (Meta-World's `plate-slide-back-v3`): drag a puck on a slide back
//! towards the robot.
//!
//! The puck rides on Meta-World's two slides (x ±0.2, y −0.3–0.05, damping 1), so it moves
//! in the table plane without turning. **Success**: ‖puck − goal‖ ≤ 0.07, the goal a
//! marked disc 0.25 m nearer the robot.
//!
//! **Expert**: come down behind the puck (on its far side) with closed fingers, then push it
//! towards the robot, steering across the push onto the goal.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::moves::{BLOCK_HALF_Y, dist_xy, from_above};
use crate::factorworld::parts::{PUCK_RADIUS, colours, damped};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The puck's start before the table offset.
const START: Vector = Vector::new(0.0, 0.85, 0.015);
/// The goal before the table offset.
const GOAL: Vector = Vector::new(0.0, 0.6, 0.015);

/// A puck on Meta-World's two slides at `start`, travelling `lim_x` and `lim_y` from there,
/// with a flat goal marker at `goal` on the table top at height `top`. The fixture keeps
/// nothing out of the distractors' way; the caller says what.
pub(crate) fn build_slide_puck(
    scene: &mut Scene,
    start: Vector,
    goal: Vector,
    lim_x: [f32; 2],
    lim_y: [f32; 2],
    top: f32,
) -> Fixture {
    // A flat goal marker, flush with the table top.
    scene.add_decoration(
        ColliderBuilder::cylinder(0.0005, 0.05)
            .translation(Vector::new(goal.x, goal.y, top + 0.0005))
            .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
            .user_data(colours::GOAL),
    );
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(start),
        vec![
            ColliderBuilder::cylinder(0.013, PUCK_RADIUS)
                .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
                .friction(1.0)
                .mass(0.2)
                .user_data(colours::TARGET),
        ],
    );
    // Meta-World's two slides: the puck moves in the table plane only, without rotating.
    let joint = GenericJointBuilder::new(
        JointAxesMask::LIN_Z | JointAxesMask::ANG_X | JointAxesMask::ANG_Y | JointAxesMask::ANG_Z,
    )
    .local_anchor1(start)
    .local_anchor2(Vector::ZERO)
    .limits(JointAxis::LinX, lim_x)
    .limits(JointAxis::LinY, lim_y)
    .contacts_enabled(false);
    let joint = damped(JointAxis::LinY, damped(JointAxis::LinX, joint, 1.0), 1.0);
    scene.attach(body, joint.build());
    Fixture {
        body,
        origin: start,
        goal,
        second: None,
        keepout: Vec::new(),
    }
}

/// Drag a puck on a slide back towards the robot.
pub(crate) struct PlateSlideBack;

impl TaskDef for PlateSlideBack {
    fn names(&self) -> Names {
        Names {
            name: "PlateSlideBack",
            id: "MPG-PlateSlideBack-v0",
            metaworld: "plate-slide-back-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let start = START + delta;
        let goal = GOAL + delta;
        let mut f = build_slide_puck(scene, start, goal, [-0.2, 0.2], [-0.3, 0.05], delta.z);
        f.keepout = vec![(
            start + Vector::new(-0.12, -0.36, -0.1),
            start + Vector::new(0.12, 0.12, 0.3),
        )];
        f
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let goal = GOAL + v.delta;
        let z = v.delta.z + 0.052;
        let behind = Vector::new(v.obj.x, v.obj.y + PUCK_RADIUS + BLOCK_HALF_Y + 0.006, z);
        let dy = h.y - v.obj.y;
        let pushing = (h.x - v.obj.x).abs() < 0.02 && dy > 0.04 && dy < 0.08 && h.z < z + 0.02;
        let to = if dist_xy(v.obj, goal) < 0.015 {
            h
        } else if pushing {
            behind + Vector::new(goal.x - v.obj.x, -0.05, 0.0)
        } else {
            from_above(h, behind, z + 0.12)
        };
        Command { to, grip: 1.0 }
    }
}
