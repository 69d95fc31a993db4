//! `MPG-DialTurn-v0` (Meta-World's `dial-turn-v3`): turn a dial half a turn.
//!
//! A dial on a vertical hinge (damping 0.2) on a fixed base, turned by a peg on its rim.
//! **Success**: ‖peg − goal‖ ≤ 0.07, the goal being the peg half a turn from its start
//! (the success radius then needs a turn of at least 78°).
//!
//! **Expert**: put the closed fingers against the peg's side and push along the tangent,
//! counter-clockwise, the palm clear over the peg's top.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::moves::turn;
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The dial's base before the table offset.
const DIAL_BASE: Vector = Vector::new(0.0, 0.7, 0.0);
/// Dial disc radius.
pub const DIAL_RADIUS: f32 = 0.055;
/// Distance of the dial's peg from the axis.
pub const DIAL_PEG_RADIUS: f32 = 0.045;
const DIAL_DISC_Z: f32 = 0.04;
const DIAL_PEG_Z: f32 = 0.08;
const DIAL_PEG_HALF: f32 = 0.008;

/// Turn a dial half a turn.
pub(crate) struct DialTurn;

impl TaskDef for DialTurn {
    fn names(&self) -> Names {
        Names {
            name: "DialTurn",
            id: "MPG-DialTurn-v0",
            metaworld: "dial-turn-v3",
        }
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let c = DIAL_BASE + delta;
        // parry's cylinders stand along y; these stand upright.
        let upright = Vector::new(FRAC_PI_2, 0.0, 0.0);
        scene.add_static(
            ColliderBuilder::cylinder(0.015, DIAL_RADIUS)
                .translation(c + Vector::new(0.0, 0.0, 0.015))
                .rotation(upright)
                .friction(1.0)
                .user_data(colours::FIXTURE),
        );
        let disc = c + Vector::new(0.0, 0.0, DIAL_DISC_Z);
        let (body, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(disc),
            vec![
                ColliderBuilder::cylinder(0.01, DIAL_RADIUS)
                    .rotation(upright)
                    .friction(1.0)
                    .mass(0.1)
                    .user_data(colours::PANEL),
                cuboid(
                    Vector::new(DIAL_PEG_HALF, DIAL_PEG_HALF, 0.03),
                    Vector::new(0.0, -DIAL_PEG_RADIUS, DIAL_PEG_Z - DIAL_DISC_Z),
                    colours::TARGET,
                )
                .mass(0.01),
            ],
        );
        // Meta-World's knob joint has damping 1; with our kinematic palm that resists a push
        // strongly at full speed, which only makes the contact violent, so 0.2 is used.
        let joint = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(disc)
            .local_anchor2(Vector::ZERO)
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 0.2)
            .contacts_enabled(false);
        scene.attach(body, joint.build());
        Fixture {
            body,
            origin: c,
            // Half a turn from the start: the success radius (0.07) then needs ≥ 78°.
            goal: c + Vector::new(0.0, DIAL_PEG_RADIUS, DIAL_PEG_Z),
            second: None,
            keepout: vec![(
                c + Vector::new(-0.15, -0.2, -0.1),
                c + Vector::new(0.15, 0.15, 0.4),
            )],
        }
    }

    fn reference_point(&self) -> Vector {
        Vector::new(0.0, -DIAL_PEG_RADIUS, DIAL_PEG_Z - DIAL_DISC_Z)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let c = DIAL_BASE + v.delta;
        let goal = c + Vector::new(0.0, DIAL_PEG_RADIUS, DIAL_PEG_Z);
        let to = if v.obj.distance(goal) < 0.025 {
            h
        } else {
            // Push with the fingers, the palm clear over the peg's top: a palm level with
            // the top landed on it and pinned the dial.
            turn(v, c, DIAL_PEG_RADIUS, v.obj.z + 0.014, DIAL_PEG_HALF)
        };
        Command { to, grip: 1.0 }
    }
}
