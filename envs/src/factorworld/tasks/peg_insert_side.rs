//! `MPG-PegInsertSide-v0` (Meta-World's `peg-insert-side-v3`): insert a free peg sideways
//! into a hole in a box.
//!
//! A free peg (0.12 long) lies along x with a knob on its rear end; a fixed box has a square
//! tunnel along x at 0.13 height. **Success**: ‖peg head − goal‖ ≤ 0.07, the goal 4 cm inside
//! the hole. The peg is not turned by the object factor (it must point into the fixed hole)
//! and starts at least 0.3 from the hole.
//!
//! **Expert**: centre on the knob to 2 mm and grip it (a finger that met the knob first
//! tipped the light peg over), lift the peg to the hole's height, line its head up 6 cm out
//! from the goal, then slide it in along −x.

use rapier3d::prelude::*;

use crate::factorworld::moves::grasp_and_carry;
use crate::factorworld::parts::{colours, cuboid};
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

/// The peg lies along x; its head (`obs[4:7]`) is its −x end. Our fingers close along x, so
/// they cannot grip a peg lying along x from above: the peg carries a knob at its rear end
/// that they grip instead.
const PEG_HALF: Vector = Vector::new(0.06, 0.012, 0.012);
/// The knob is short enough that the palm (between the fingers) clears its top while the
/// finger tips clear the peg beneath: 31 mm of the pads' 40 mm.
const PEG_KNOB_HALF: Vector = Vector::new(0.01, 0.015, 0.0155);
/// The knob's centre relative to the peg's centre.
const PEG_KNOB: Vector = Vector::new(0.045, 0.0, PEG_HALF.z + PEG_KNOB_HALF.z);
/// The hole's box (Meta-World's default box position), its half-extents, and the hole: a
/// square tunnel along x (half-width 0.03) at 0.13 height.
pub const PEG_BOX: Vector = Vector::new(-0.3, 0.6, 0.0);
const PEG_BOX_HALF: Vector = Vector::new(0.07, 0.1, 0.13);
const PEG_HOLE_HALF: f32 = 0.03;
const PEG_HOLE_Z: f32 = 0.13;
/// The goal relative to the box (Meta-World's box + (0.03, 0, 0.13)): 4 cm into the hole.
const PEG_GOAL: Vector = Vector::new(0.03, 0.0, PEG_HOLE_Z);
const START: Vector = Vector::new(0.0, 0.6, PEG_HALF.z);

/// Insert a free peg sideways into a hole in a box.
pub(crate) struct PegInsertSide;

impl TaskDef for PegInsertSide {
    fn names(&self) -> Names {
        Names {
            name: "PegInsertSide",
            id: "MPG-PegInsertSide-v0",
            metaworld: "peg-insert-side-v3",
        }
    }

    fn free_object(&self) -> Option<FreeObject> {
        // Its goal is inside the box: keep the peg's start clear of the box.
        Some(FreeObject {
            start: START,
            goal: PEG_BOX + PEG_GOAL,
            min_start_to_goal: Some(0.3),
            turns: false,
        })
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        let b = PEG_BOX + delta;
        let (hx, hy, h) = (PEG_BOX_HALF.x, PEG_BOX_HALF.y, PEG_HOLE_HALF);
        let z0 = b.z + PEG_HOLE_Z - h;
        let z1 = b.z + PEG_HOLE_Z + h;
        let top = b.z + 2.0 * PEG_BOX_HALF.z;
        let side = (hy - h) * 0.5;
        // The box with its tunnel: four slabs.
        for (half, at) in [
            (
                Vector::new(hx, hy, (z0 - b.z) * 0.5),
                Vector::new(b.x, b.y, (z0 + b.z) * 0.5),
            ),
            (
                Vector::new(hx, hy, (top - z1) * 0.5),
                Vector::new(b.x, b.y, (top + z1) * 0.5),
            ),
            (
                Vector::new(hx, side, h),
                Vector::new(b.x, b.y - h - side, b.z + PEG_HOLE_Z),
            ),
            (
                Vector::new(hx, side, h),
                Vector::new(b.x, b.y + h + side, b.z + PEG_HOLE_Z),
            ),
        ] {
            scene.add_static(cuboid(half, at, colours::FIXTURE));
        }
        let s = obj.scale;
        let goal = PEG_BOX + PEG_GOAL;
        let centre = Vector::new(START.x, START.y, PEG_HALF.z * s) + obj.offset + delta;
        let (body, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(centre),
            vec![
                cuboid(PEG_HALF * s, Vector::ZERO, colours::TARGET).mass(0.05),
                cuboid(PEG_KNOB_HALF * s, PEG_KNOB * s, colours::PANEL).mass(0.01),
            ],
        );
        Fixture {
            body,
            origin: centre,
            goal: goal + delta,
            second: None,
            keepout: vec![(
                Vector::new(b.x - 0.1, centre.y.min(b.y) - 0.15, delta.z - 0.1),
                Vector::new(centre.x + 0.15, centre.y.max(b.y) + 0.15, delta.z + 0.4),
            )],
        }
    }

    fn reference_point(&self) -> Vector {
        Vector::new(-PEG_HALF.x, 0.0, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        (p.reference.distance(p.fixture.goal), 0.07)
    }

    fn command(&self, v: &View) -> Command {
        // Grip the knob, lift the peg to the hole's height, line its head up 6 cm out
        // from the goal (2 cm outside the box), then slide it in along −x.
        let d = v.delta;
        let head = v.obj;
        let g = PEG_BOX + PEG_GOAL + d;
        // Grip 11.5 mm over the knob's centre: the hand then sits where the palm clears
        // the knob and the finger tips the peg.
        let knob = v.rot * (PEG_KNOB + Vector::new(PEG_HALF.x, 0.0, 0.0115));
        let pre = g + Vector::new(0.06, 0.0, 0.0);
        let aligned = (head.y - g.y).abs() < 0.008 && (head.z - g.z).abs() < 0.008;
        let target = if head.distance(g) < 0.01 {
            head
        } else if aligned && head.x < pre.x + 0.01 {
            g - Vector::new(0.01, 0.0, 0.0)
        } else if head.z < g.z - 0.01 && head.x > pre.x + 0.05 {
            Vector::new(head.x, head.y, g.z)
        } else {
            pre
        };
        // A finger that meets the tall knob well before the other tips the light peg
        // over, so the hand centres on the knob to 2 mm before closing.
        // Travel over the box (0.26 high) to reach the peg.
        let safe = d.z + 2.0 * PEG_BOX_HALF.z + 0.08;
        grasp_and_carry(v, knob, target, 0.012, 0.002, safe)
    }
}
