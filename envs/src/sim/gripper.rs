//! The floating two-finger gripper: a kinematic palm moved like a mocap target, and two
//! dynamic fingers on prismatic joints driven by force-limited position servos.
//!
//! The palm is kinematic (moved exactly where it is told) because a dynamic palm pulled
//! by a soft joint let grasped objects slip more in every configuration tried
//! (`rapier-notes.md`). The finger servos are force-based: rapier's acceleration-based
//! default scales the motor force by the finger's small mass, so the real grip force
//! would be far below [`GRIP_FORCE`] and grasped objects slide out.
//!
//! Two finger drives ([`FingerDrive`]), on the same joints. [`FingerDrive::Independent`]
//! (FactorWorld's, and the default): each finger's servo has the commanded target. Once
//! both servos saturate on a held object their forces cancel wherever the fingers are, so the
//! fingers and the object drift together along the finger axis as a unit, with nothing
//! pulling them back under the palm. [`FingerDrive::Mirrored`] (Block Stacking's): each
//! control step each servo's target is set to lead its finger by the force it is to apply,
//! so the pair squeezes with [`GRIP_FORCE`] wherever it is, and a small force on the
//! fingers' midpoint pulls them (and what they hold) back to the palm centre, as a parallel
//! gripper's mirrored linkage keeps its grasp centred.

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
/// Servo force limit of [`FingerDrive::Mirrored`]: the grip and the centring.
const MIRRORED_FORCE: f32 = GRIP_FORCE + CENTRE_FORCE;
/// Centring of [`FingerDrive::Mirrored`]: N per metre of the fingers' midpoint off the palm
/// centre, and its limit. The limit is below what tips a block standing on the table (a
/// push at the pads' height tips a 0.1 kg block of edge 0.08 before it slides, from about
/// 0.6 N): the centring pulls a held block back under the palm, it does not shove one that
/// still stands.
const CENTRE_KP: f32 = 200.0;
const CENTRE_FORCE: f32 = 0.5;

/// How the two fingers are driven (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FingerDrive {
    /// One servo per finger, each to the palm (FactorWorld; the tuned grasp of
    /// `rapier-notes.md`).
    #[default]
    Independent,
    /// The same servos with targets that squeeze with [`GRIP_FORCE`] wherever the fingers
    /// are and pull their midpoint back to the palm centre (Block Stacking).
    Mirrored,
}

/// Collision group of the gripper: its parts never collide with each other.
const GRIPPER_GROUP: Group = Group::GROUP_1;

/// The gripper's bodies, joints and colliders in a world.
#[derive(Debug, Clone, Copy)]
pub struct Gripper {
    /// The kinematic palm.
    pub palm: RigidBodyHandle,
    /// The two fingers (−x, +x).
    pub fingers: [RigidBodyHandle; 2],
    /// The two palm–finger joints.
    joints: [ImpulseJointHandle; 2],
    drive: FingerDrive,
    /// The gripper's colliders: palm, then the two fingers.
    pub colliders: [ColliderHandle; 3],
}

impl Gripper {
    /// Insert the gripper into `world` with its palm at `hand` and its fingers open,
    /// driven independently.
    pub fn insert(world: &mut PhysicsWorld, hand: Vector) -> Gripper {
        Self::insert_with(world, hand, FingerDrive::Independent)
    }

    /// Insert the gripper with the finger drive `drive`. Bodies, colliders and joints go
    /// in in the same order for both drives; only the servos' force limit differs.
    pub fn insert_with(world: &mut PhysicsWorld, hand: Vector, drive: FingerDrive) -> Gripper {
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
            let force = match drive {
                FingerDrive::Independent => GRIP_FORCE,
                FingerDrive::Mirrored => MIRRORED_FORCE,
            };
            let joint = PrismaticJointBuilder::new(Vector::X * side)
                .local_anchor1(Vector::new(0.0, 0.0, -FINGER_DROP))
                .local_anchor2(Vector::ZERO)
                .limits([FINGER_CLOSED, FINGER_OPEN])
                .motor_model(MotorModel::ForceBased)
                .motor_position(FINGER_OPEN, FINGER_KP, FINGER_KD)
                .motor_max_force(force)
                .contacts_enabled(false);
            joints[i] = world.impulse_joints.insert(palm, f, joint, true);
            fingers[i] = f;
        }
        Gripper {
            palm,
            fingers,
            joints,
            drive,
            colliders: [palm_collider, finger_colliders[0], finger_colliders[1]],
        }
    }

    /// The finger drive.
    pub fn drive(&self) -> FingerDrive {
        self.drive
    }

    /// Set the finger servos from `u` in [−1, 1]: open (−1) to closed (+1), linearly, as
    /// each finger's offset from the palm centre. A mirrored gripper's targets also depend
    /// on where the fingers are when it is called (see the module docs): the scene calls it
    /// once per control step, before the physics step.
    pub fn set_grip(&self, world: &mut PhysicsWorld, u: f32) {
        let u = u.clamp(-1.0, 1.0);
        let s = FINGER_OPEN + (FINGER_CLOSED - FINGER_OPEN) * (u + 1.0) * 0.5;
        if self.drive == FingerDrive::Mirrored {
            self.set_mirrored(world, s);
            return;
        }
        for j in self.joints {
            if let Some(joint) = world.impulse_joints.get_mut(j, true) {
                joint
                    .data
                    .set_motor_position(JointAxis::LinX, s, FINGER_KP, FINGER_KD);
            }
        }
    }

    fn set_mirrored(&self, world: &mut PhysicsWorld, s: f32) {
        let (Some(palm), Some(fa), Some(fb)) = (
            world.bodies.get(self.palm),
            world.bodies.get(self.fingers[0]),
            world.bodies.get(self.fingers[1]),
        ) else {
            return;
        };
        let x = palm.translation().x;
        // Each finger's offset from the palm centre (the joints' positions).
        let offsets = [x - fa.translation().x, fb.translation().x - x];
        let mid = (offsets[1] - offsets[0]) * 0.5;
        // Net force on the fingers along +x: back toward the palm centre.
        let centre = (-CENTRE_KP * mid).clamp(-CENTRE_FORCE, CENTRE_FORCE);
        // The −x finger pushes +x inward, the +x finger −x: share the centring between
        // them on top of the grip. Each servo's target leads its finger by the force it is
        // to apply, so the pair squeezes with GRIP_FORCE whatever the fingers' place.
        let inward = [GRIP_FORCE + centre * 0.5, GRIP_FORCE - centre * 0.5];
        for ((j, p), f) in self.joints.into_iter().zip(offsets).zip(inward) {
            let target = s.clamp(p - f / FINGER_KP, p + GRIP_FORCE / FINGER_KP);
            if let Some(joint) = world.impulse_joints.get_mut(j, true) {
                joint
                    .data
                    .set_motor_position(JointAxis::LinX, target, FINGER_KP, FINGER_KD);
            }
        }
    }
}
