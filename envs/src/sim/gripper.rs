//! The floating two-finger gripper: a kinematic palm moved like a mocap target, and two
//! dynamic fingers on prismatic joints driven by force-limited position servos.
//!
//! The palm is kinematic (moved exactly where it is told) because a dynamic palm pulled
//! by a soft joint let grasped objects slip more in every configuration tried
//! (`rapier-notes.md`). The finger servos are force-based: rapier's acceleration-based
//! default scales the motor force by the finger's small mass, so the real grip force
//! would be far below [`GRIP_FORCE`] and grasped objects slide out.

use rapier3d::prelude::*;

/// Metres the hand target moves per unit action per step (Meta-World's `action_scale`).
pub const ACTION_SCALE: f32 = 0.01;
/// Half-extents of the palm. The hand position is the palm's centre. The palm is narrower
/// than the open fingers' span (they slide beyond its ends) so that, with the fingers
/// closed, the hand can reach down beside a part hanging from a pivot.
pub const PALM_HALF: Vector = Vector::new(0.03, 0.02, 0.008);
/// Half-extents of one finger.
pub const FINGER_HALF: Vector = Vector::new(0.008, 0.02, 0.02);
/// Height of the finger centres below the hand position.
pub const FINGER_DROP: f32 = 0.028;
/// Lowest point of the fingers below the hand position.
pub const FINGER_REACH: f32 = FINGER_DROP + 0.02;
/// Finger centre offset from the palm centre along x when fully open.
pub const FINGER_OPEN: f32 = 0.06;
/// Finger centre offset from the palm centre along x when closed (4 mm gap).
pub const FINGER_CLOSED: f32 = 0.01;
/// Mass of one finger, kg.
const FINGER_MASS: f32 = 0.05;
/// Finger servo gains (force-based position motor).
const FINGER_KP: f32 = 1000.0;
const FINGER_KD: f32 = 50.0;
/// Grip force limit, N.
pub const GRIP_FORCE: f32 = 20.0;

/// Collision group of the gripper: its parts never collide with each other.
const GRIPPER_GROUP: Group = Group::GROUP_1;

/// The gripper's bodies, joints and colliders in a world.
#[derive(Debug, Clone, Copy)]
pub struct Gripper {
    /// The kinematic palm.
    pub palm: RigidBodyHandle,
    /// The two fingers (−x, +x).
    pub fingers: [RigidBodyHandle; 2],
    joints: [ImpulseJointHandle; 2],
    /// The gripper's colliders: palm, then the two fingers.
    pub colliders: [ColliderHandle; 3],
}

impl Gripper {
    /// Insert the gripper into `world` with its palm at `hand` and its fingers open.
    pub fn insert(world: &mut PhysicsWorld, hand: Vector) -> Gripper {
        let groups = InteractionGroups::new(
            GRIPPER_GROUP,
            Group::ALL ^ GRIPPER_GROUP,
            InteractionTestMode::And,
        );
        let palm = world
            .bodies
            .insert(RigidBodyBuilder::kinematic_position_based().translation(hand));
        let palm_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(PALM_HALF.x, PALM_HALF.y, PALM_HALF.z)
                .friction(1.0)
                .collision_groups(groups)
                .user_data(super::render::colours::PALM),
            palm,
            &mut world.bodies,
        );
        let mut fingers = [palm; 2];
        let mut joints = [ImpulseJointHandle::invalid(); 2];
        let mut finger_colliders = [palm_collider; 2];
        for (i, side) in [-1.0f32, 1.0].into_iter().enumerate() {
            let f = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .translation(hand + Vector::new(side * FINGER_OPEN, 0.0, -FINGER_DROP))
                    .gravity_scale(0.0)
                    .can_sleep(false),
            );
            finger_colliders[i] = world.colliders.insert_with_parent(
                ColliderBuilder::cuboid(FINGER_HALF.x, FINGER_HALF.y, FINGER_HALF.z)
                    .mass(FINGER_MASS)
                    .friction(1.0)
                    .collision_groups(groups)
                    .user_data(super::render::colours::FINGER),
                f,
                &mut world.bodies,
            );
            let joint = PrismaticJointBuilder::new(Vector::X * side)
                .local_anchor1(Vector::new(0.0, 0.0, -FINGER_DROP))
                .local_anchor2(Vector::ZERO)
                .limits([FINGER_CLOSED, FINGER_OPEN])
                .motor_model(MotorModel::ForceBased)
                .motor_position(FINGER_OPEN, FINGER_KP, FINGER_KD)
                .motor_max_force(GRIP_FORCE)
                .contacts_enabled(false);
            joints[i] = world.impulse_joints.insert(palm, f, joint, true);
            fingers[i] = f;
        }
        Gripper {
            palm,
            fingers,
            joints,
            colliders: [palm_collider, finger_colliders[0], finger_colliders[1]],
        }
    }

    /// Set both finger servos from `u` in [−1, 1]: open (−1) to closed (+1), linearly.
    pub fn set_grip(&self, world: &mut PhysicsWorld, u: f32) {
        let u = u.clamp(-1.0, 1.0);
        let s = FINGER_OPEN + (FINGER_CLOSED - FINGER_OPEN) * (u + 1.0) * 0.5;
        for j in self.joints {
            if let Some(joint) = world.impulse_joints.get_mut(j, true) {
                joint
                    .data
                    .set_motor_position(JointAxis::LinX, s, FINGER_KP, FINGER_KD);
            }
        }
    }
}
