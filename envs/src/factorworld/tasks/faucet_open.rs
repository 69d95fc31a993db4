//! `MPG-FaucetOpen-v0` (Meta-World's `faucet-open-v3`): turn a faucet arm a quarter turn.
//!
//! A faucet arm (0.175 long, Meta-World's `handle_length`) on a vertical hinge (±π/2,
//! damping 0.5) on a fixed base. **Success**: ‖arm end − goal‖ ≤ 0.07, the goal being the
//! arm's end turned to point +x.
//!
//! **Expert**: put the closed fingers against the arm's side at 0.14 from the hub and push
//! along the tangent, counter-clockwise.

use std::f32::consts::FRAC_PI_2;

use rapier3d::prelude::*;

use crate::factorworld::moves::turn;
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The faucet's base before the table offset.
const FAUCET_BASE: Vector = Vector::new(0.0, 0.8, 0.0);
/// Faucet arm length (Meta-World's `handle_length` 0.175).
pub const FAUCET_LENGTH: f32 = 0.175;
const FAUCET_Z: f32 = 0.125;
const FAUCET_ARM_HALF: f32 = 0.01;

/// Turn a faucet arm a quarter turn.
pub(crate) struct FaucetOpen;

impl TaskDef for FaucetOpen {
    fn names(&self) -> Names {
        Names {
            name: "FaucetOpen",
            id: "MPG-FaucetOpen-v0",
            metaworld: "faucet-open-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let c = FAUCET_BASE + delta;
        let upright = Vector::new(FRAC_PI_2, 0.0, 0.0);
        scene.add_static(
            ColliderBuilder::cylinder(0.055, 0.02)
                .translation(c + Vector::new(0.0, 0.0, 0.055))
                .rotation(upright)
                .user_data(colours::FIXTURE),
        );
        let hub = c + Vector::new(0.0, 0.0, FAUCET_Z);
        let (body, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(hub),
            vec![
                ColliderBuilder::cylinder(0.012, 0.025)
                    .rotation(upright)
                    .mass(0.05)
                    .user_data(colours::FIXTURE),
                cuboid(
                    Vector::new(FAUCET_ARM_HALF, FAUCET_LENGTH * 0.5, FAUCET_ARM_HALF),
                    Vector::new(0.0, -FAUCET_LENGTH * 0.5, 0.0),
                    colours::TARGET,
                )
                .mass(0.05),
                cuboid(
                    Vector::splat(0.015),
                    Vector::new(0.0, -FAUCET_LENGTH, 0.0),
                    colours::TARGET,
                )
                .mass(0.02),
            ],
        );
        let joint = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(hub)
            .local_anchor2(Vector::ZERO)
            .limits([-FRAC_PI_2, FRAC_PI_2])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 0.5)
            .contacts_enabled(false);
        scene.attach(body, joint.build());
        Fixture {
            body,
            origin: c,
            // Opened a quarter turn: the arm points +x.
            goal: hub + Vector::new(FAUCET_LENGTH, 0.0, 0.0),
            second: None,
            keepout: vec![(
                c + Vector::new(-0.25, -0.3, -0.1),
                c + Vector::new(0.25, 0.25, 0.4),
            )],
        }
    }

    fn reference_point(&self) -> Vector {
        Vector::new(0.0, -FAUCET_LENGTH, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let hub = FAUCET_BASE + Vector::new(0.0, 0.0, FAUCET_Z) + v.delta;
        let goal = hub + Vector::new(FAUCET_LENGTH, 0.0, 0.0);
        let to = if v.obj.distance(goal) < 0.03 {
            h
        } else {
            turn(v, hub, 0.14, hub.z, FAUCET_ARM_HALF)
        };
        Command { to, grip: 1.0 }
    }
}
