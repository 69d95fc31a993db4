//! `MPG-LeverPull-v0` (Meta-World's `lever-pull-v3`): lift a lever from horizontal to
//! vertical.
//!
//! A lever (radius 0.2, Meta-World's `LEVER_RADIUS`) hangs on a hinge (0–π/2, damping 0.2)
//! at the top of a post, its tip pointing at the robot. **Success**: |θ − π/2| ≤ π/24, θ
//! the lift angle.
//!
//! **Expert**: get under the lever's tip from the front (never through the lever), then
//! push with the palm along the tip's direction of travel until the lever stands up.

use std::f32::consts::{FRAC_PI_2, PI};

use rapier3d::prelude::*;

use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{Command, Fixture, Names, ObjectInit, Probe, TaskDef, View};
use crate::sim::Scene;

/// The lever's base before the table offset.
const LEVER_BASE: Vector = Vector::new(0.0, 0.7, 0.0);
/// Lever pivot height above the lever base.
pub const LEVER_PIVOT: Vector = Vector::new(0.0, 0.0, 0.25);
/// Lever length, pivot to tip (Meta-World's `LEVER_RADIUS`).
pub const LEVER_RADIUS: f32 = 0.2;

/// The lever's lift angle: 0 horizontal (pointing at the robot), π/2 vertical.
pub fn lever_angle(scene: &Scene, body: RigidBodyHandle) -> f32 {
    let arm = scene.pose(body).rotation * Vector::new(0.0, -1.0, 0.0);
    arm.z.atan2(-arm.y)
}

/// Lift a lever from horizontal to vertical.
pub(crate) struct LeverPull;

impl TaskDef for LeverPull {
    fn names(&self) -> Names {
        Names {
            name: "LeverPull",
            id: "MPG-LeverPull-v0",
            metaworld: "lever-pull-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn build(&self, scene: &mut Scene, delta: Vector, _obj: &ObjectInit) -> Fixture {
        let b = LEVER_BASE + delta;
        let pivot = b + LEVER_PIVOT;
        scene.add_static(cuboid(
            Vector::new(0.015, 0.015, 0.135),
            b + Vector::new(0.0, 0.03, 0.135),
            colours::FIXTURE,
        ));
        let (body, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(pivot),
            vec![
                cuboid(
                    Vector::new(0.012, 0.012, 0.012),
                    Vector::ZERO,
                    colours::FIXTURE,
                )
                .mass(0.02),
                cuboid(
                    Vector::new(0.01, LEVER_RADIUS * 0.5, 0.01),
                    Vector::new(0.0, -LEVER_RADIUS * 0.5, 0.0),
                    colours::TARGET,
                )
                .mass(0.1),
                cuboid(
                    Vector::new(0.03, 0.012, 0.012),
                    Vector::new(0.0, -LEVER_RADIUS, 0.0),
                    colours::TARGET,
                )
                .mass(0.05),
            ],
        );
        // Rotation about −x lifts the tip (which points at the robot) towards +z.
        let joint = RevoluteJointBuilder::new(-Vector::X)
            .local_anchor1(pivot)
            .local_anchor2(Vector::ZERO)
            .limits([0.0, FRAC_PI_2])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 0.2)
            .contacts_enabled(false);
        scene.attach(body, joint.build());
        Fixture {
            body,
            origin: b,
            goal: pivot + Vector::new(0.0, 0.0, LEVER_RADIUS),
            second: None,
            keepout: vec![(
                b + Vector::new(-0.12, -0.4, -0.1),
                b + Vector::new(0.12, 0.1, 0.6),
            )],
        }
    }

    fn reference_point(&self) -> Vector {
        Vector::new(0.0, -LEVER_RADIUS, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        let theta = lever_angle(p.scene, p.fixture.body);
        ((theta - FRAC_PI_2).abs(), PI / 24.0)
    }

    fn command(&self, v: &View) -> Command {
        Command {
            to: lever_waypoint(v),
            grip: 1.0,
        }
    }
}

/// Get under the lever's tip from the front (never through the lever), then push along the
/// tip's direction of travel with the palm until the lever stands up.
fn lever_waypoint(v: &View) -> Vector {
    let h = v.hand;
    let tip = v.obj;
    let pivot_y = LEVER_BASE.y + v.delta.y;
    // Direction the tip moves as the lever lifts, and the lift angle.
    let t = v.rot * Vector::Z;
    let arm = v.rot * Vector::new(0.0, -1.0, 0.0);
    let theta = arm.z.atan2(-arm.y);
    // Distance from the palm centre to its face along `t` (palm half-extents y 0.02, z 0.008).
    let support = 0.02 * theta.sin().abs() + 0.008 * theta.cos().abs();
    let ready = tip - t * (0.012 + support + 0.003);
    if h.distance(ready) < 0.025 {
        return if theta > 1.52 { h } else { ready + t * 0.03 };
    }
    let corridor = (h.x - tip.x).abs() < 0.02
        && h.z < tip.z - 0.025
        && h.y > tip.y - 0.09
        && h.y < tip.y + 0.03;
    if corridor {
        return ready - t * 0.012;
    }
    // The hand bounds leave only 0.1 m in front of the tip, so the front lane is narrow.
    if h.y > tip.y - 0.05 {
        let beside = (h.x - tip.x).abs() < 0.11;
        if beside && (h.z > tip.z - 0.07 || h.y > pivot_y + 0.005) {
            let side = if h.x >= tip.x { 1.0 } else { -1.0 };
            return Vector::new(tip.x + side * 0.12, h.y, h.z);
        }
        return Vector::new(h.x, tip.y - 0.07, h.z);
    }
    Vector::new(tip.x, tip.y - 0.07, tip.z - 0.06)
}
