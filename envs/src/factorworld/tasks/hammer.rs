//! `MPG-Hammer-v0` (Meta-World's `hammer-v3`): drive a nail into its box with a free hammer.
//!
//! A free hammer lies on the table; a nail on a slide (0.1 travel, damping 2) sticks out of
//! a fixed box. `obs[11:18]` is the nail head's pose. **Success**: the nail driven more
//! than 0.09 of its travel (Meta-World's test on the slide's position).
//!
//! **Expert**: grasp the handle at the hammer's centre of mass, slide the hammer back along
//! the table to in front of the nail if it lies beyond it, lift it to the nail's height,
//! line the head up 3 cm short of the nail head, then drive the nail in, carrying at 0.3
//! of full speed so the hammer does not turn in the grasp.

use rapier3d::prelude::*;

use crate::factorworld::moves::grasp_and_slide;
use crate::factorworld::parts::{colours, cuboid, damped};
use crate::factorworld::task::{
    Command, Fixture, FreeObject, Names, ObjectInit, Probe, TaskDef, View,
};
use crate::sim::Scene;

/// Half-extents of the handle (along y) and of the head at its +y end.
const HAMMER_HANDLE_HALF: Vector = Vector::new(0.012, 0.08, HAMMER_HALF_Z);
const HAMMER_HEAD_HALF: Vector = Vector::new(0.03, 0.015, HAMMER_HALF_Z);
/// The hammer's half-height (it lies flat).
const HAMMER_HALF_Z: f32 = 0.012;
/// The hammer's reference point (`obs[4:7]`, where it is grasped): its centre of mass on the
/// handle (handle and head weigh the same), so neither gravity nor the carry's accelerations
/// turn it in the grasp (rotation about the line between two finger pads meets no friction
/// torque; grasped at the handle's centre, the head sagged and the hammer slipped out).
const HAMMER_GRIP: f32 = 0.5 * (0.08 + 0.015);
/// From the hammer's reference point to the head's face.
const HAMMER_FACE: f32 = 0.08 + 2.0 * 0.015 - HAMMER_GRIP;
/// The nail's box (Meta-World's fixed box position): the nail sticks out of the box's −y
/// face at 0.1 m height.
pub const NAIL_BOX: Vector = Vector::new(0.24, 0.85, 0.0);
const NAIL_BOX_HALF: Vector = Vector::new(0.06, 0.04, 0.1);
const NAIL_SHAFT_HALF: f32 = 0.055;
const NAIL_HEAD_HALF: Vector = Vector::new(0.02, 0.005, 0.02);
const NAIL_Z: f32 = 0.1;
/// The nail head's start relative to the box.
pub(crate) const NAIL_HEAD: Vector = Vector::new(
    0.0,
    -NAIL_BOX_HALF.y - 2.0 * NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y,
    NAIL_Z,
);
/// The nail's slide travel (Meta-World's `NailSlideJoint` range).
pub const NAIL_TRAVEL: f32 = 0.1;
const START: Vector = Vector::new(0.0, 0.5, HAMMER_HALF_Z);

/// Drive a nail into its box with a free hammer.
pub(crate) struct Hammer;

impl TaskDef for Hammer {
    fn names(&self) -> Names {
        Names {
            name: "Hammer",
            id: "MPG-Hammer-v0",
            metaworld: "hammer-v3",
        }
    }

    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.4, 0.2)
    }

    fn free_object(&self) -> Option<FreeObject> {
        // The hammer keeps its heading: its handle must lie across the fingers' closing
        // direction to be grasped, and the nail it drives is fixed.
        Some(FreeObject {
            start: START,
            goal: goal(),
            min_start_to_goal: None,
            turns: false,
        })
    }

    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        let b = NAIL_BOX + delta;
        scene.add_static(cuboid(
            NAIL_BOX_HALF,
            b + Vector::new(0.0, 0.0, NAIL_BOX_HALF.z),
            colours::FIXTURE,
        ));
        let nail_at = b + Vector::new(0.0, -NAIL_BOX_HALF.y - NAIL_SHAFT_HALF, NAIL_Z);
        let (nail, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(nail_at),
            vec![
                cuboid(
                    Vector::new(0.006, NAIL_SHAFT_HALF, 0.006),
                    Vector::ZERO,
                    colours::FIXTURE,
                )
                .mass(0.02),
                cuboid(
                    NAIL_HEAD_HALF,
                    Vector::new(0.0, -NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y, 0.0),
                    colours::PANEL,
                )
                .mass(0.01),
            ],
        );
        // The joint's contacts are off, so the nail slides into its box without touching it.
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .local_frame1(Pose::from_parts(
                nail_at,
                Rotation::from_rotation_arc(Vector::X, Vector::Y),
            ))
            .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
                Vector::X,
                Vector::Y,
            )))
            .limits(JointAxis::LinX, [0.0, NAIL_TRAVEL])
            .contacts_enabled(false);
        scene.attach(nail, damped(JointAxis::LinX, joint, 2.0).build());
        let s = obj.scale;
        let centre = Vector::new(START.x, START.y, HAMMER_HALF_Z * s) + obj.offset + delta;
        let (body, _) = scene.add_dynamic(
            RigidBodyBuilder::dynamic().translation(centre),
            vec![
                cuboid(HAMMER_HANDLE_HALF * s, Vector::ZERO, colours::TARGET).mass(0.05),
                cuboid(
                    HAMMER_HEAD_HALF * s,
                    Vector::new(0.0, (HAMMER_HANDLE_HALF.y + HAMMER_HEAD_HALF.y) * s, 0.0),
                    colours::PANEL,
                )
                .mass(0.05),
            ],
        );
        let goal = goal() + delta;
        Fixture {
            body,
            origin: centre,
            goal,
            second: Some(nail),
            keepout: vec![(
                Vector::new(centre.x.min(b.x) - 0.15, centre.y - 0.15, delta.z - 0.1),
                Vector::new(centre.x.max(b.x) + 0.15, b.y + 0.1, delta.z + 0.4),
            )],
        }
    }

    fn reference_point(&self) -> Vector {
        Vector::new(0.0, HAMMER_GRIP, 0.0)
    }

    fn second_point(&self) -> Vector {
        Vector::new(0.0, -NAIL_SHAFT_HALF - NAIL_HEAD_HALF.y, 0.0)
    }

    fn distance(&self, p: &Probe) -> (f32, f32) {
        // Meta-World: the nail's slide position > 0.09 of its 0.1 travel.
        let g = p.fixture.goal;
        let head = p.second.unwrap_or(g - Vector::new(0.0, NAIL_TRAVEL, 0.0));
        ((g.y - head.y).max(0.0), NAIL_TRAVEL - 0.09)
    }

    fn command(&self, v: &View) -> Command {
        let o = v.obj;
        let head = v.obj2;
        let start = NAIL_BOX + NAIL_HEAD + v.delta;
        let done = head.y >= start.y + NAIL_TRAVEL - 0.004;
        // Where the hammer's origin is when its face touches the nail head.
        let touch_y = head.y - NAIL_HEAD_HALF.y - HAMMER_FACE;
        let line = Vector::new(head.x, touch_y - 0.03, head.z);
        let aligned = (o.x - head.x).abs() < 0.01 && (o.z - head.z).abs() < 0.01;
        let target = if done {
            o
        } else if aligned && o.y > line.y - 0.01 && o.y < touch_y + 0.01 {
            Vector::new(head.x, touch_y + 0.04, head.z)
        } else if o.y > line.y + 0.01 && o.z < head.z - 0.02 {
            // 2 cm past the threshold, so the next phase does not flip back to this one.
            Vector::new(o.x, line.y - 0.02, o.z)
        } else if o.z < head.z - 0.01 {
            Vector::new(o.x, o.y, head.z)
        } else {
            line
        };
        grasp_and_slide(v, target, 0.012)
    }
}

/// The goal before the table offset: the nail head driven its full travel.
fn goal() -> Vector {
    NAIL_BOX + NAIL_HEAD + Vector::new(0.0, NAIL_TRAVEL, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factorworld::parts::TABLE_DEFAULT;
    use crate::factorworld::{OBS_DIM, PoolTask, TaskKind, make_task_env};

    #[test]
    fn hammer_fills_the_second_object_slot() {
        use crate::Env;
        let mut env = make_task_env(
            TaskKind::Pool(PoolTask::Hammer),
            &crate::EnvOptions::default(),
        )
        .unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(Some(1), &mut obs).unwrap();
        let d = Vector::new(obs[39], obs[40], obs[41]) - TABLE_DEFAULT;
        let nail = Vector::new(obs[11], obs[12], obs[13]);
        assert!(
            (nail - (NAIL_BOX + NAIL_HEAD + d)).length() < 2e-3,
            "{nail:?}"
        );
        let mut env = make_task_env(
            TaskKind::Pool(PoolTask::Push),
            &crate::EnvOptions::default(),
        )
        .unwrap();
        env.reset(Some(1), &mut obs).unwrap();
        assert!(obs[11..18].iter().all(|x| *x == 0.0));
    }
}
