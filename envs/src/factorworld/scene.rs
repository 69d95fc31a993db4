//! The scene every FactorWorld task shares: floor, table, and a floating two-finger gripper
//! driven like Meta-World's mocap. Tasks add their fixtures with the helpers here.

use rapier3d::parry::query::{ShapeCastOptions, cast_shapes};
use rapier3d::parry::shape::Cuboid;
use rapier3d::prelude::*;

/// Control period: 80 Hz, as Meta-World (timestep 0.0025 s × frame_skip 5).
pub const CONTROL_DT: f32 = 1.0 / 80.0;
/// Physics pipeline steps per control step.
pub const PIPELINE_STEPS: usize = 1;
/// Solver iterations (TGS substeps) per pipeline step; see the module docs for the trade-off.
pub const SOLVER_ITERATIONS: usize = 4;
/// Metres the hand target moves per unit action per step (Meta-World's `action_scale`).
pub const ACTION_SCALE: f32 = 0.01;

/// Half-extents of the palm. The hand position (`obs[0:3]`) is the palm's centre. The palm is
/// narrower than the open fingers' span (they slide beyond its ends) so that, with the fingers
/// closed, the hand can reach down beside a lever hanging from a pivot.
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
/// Finger motor: force-based position servo (see `rapier-notes.md`: the acceleration-based
/// default scales the force by the finger's tiny mass and the grasp slips).
const FINGER_KP: f32 = 1000.0;
const FINGER_KD: f32 = 50.0;
/// Grip force limit, N.
pub const GRIP_FORCE: f32 = 20.0;

/// Table top half-extents in x and y (Meta-World's table, centred at (0, 0.6)).
pub const TABLE_HALF_XY: [f32; 2] = [0.7, 0.4];
const TABLE_HALF_Z: f32 = 0.025;
/// The table position with no table factor: the centre of its top surface.
pub const TABLE_DEFAULT: Vector = Vector::new(0.0, 0.6, 0.0);
/// The floor lies this far under the table top, so anything pushed off the table stays bounded.
const FLOOR_DROP: f32 = 0.75;

/// Collision group of the gripper: its parts never collide with each other.
const GRIPPER_GROUP: Group = Group::GROUP_1;

/// RGB colours, packed into a collider's `user_data` for the renderer.
pub fn rgb(r: u8, g: u8, b: u8) -> u128 {
    ((r as u128) << 16) | ((g as u128) << 8) | b as u128
}

/// Unpack a colour from a collider's `user_data`.
pub fn unpack_rgb(data: u128) -> [u8; 3] {
    [(data >> 16) as u8, (data >> 8) as u8, data as u8]
}

/// Colours of the scene parts.
pub mod colours {
    /// Table top.
    pub const TABLE: u128 = 0x8a_6a_4a;
    /// Floor.
    pub const FLOOR: u128 = 0x50_50_58;
    /// Gripper palm.
    pub const PALM: u128 = 0x30_30_38;
    /// Gripper fingers.
    pub const FINGER: u128 = 0xc8_c8_d0;
    /// Static fixture parts (cases, doors, walls).
    pub const FIXTURE: u128 = 0xb4_b4_a8;
    /// The part the task is about (handle, lever, button, puck).
    pub const TARGET: u128 = 0xd2_3c_28;
    /// A second fixture colour for moving panels.
    pub const PANEL: u128 = 0x5a_82_b4;
}

/// The physics world of one episode with the gripper in it.
pub struct Scene {
    /// Every body, collider and joint.
    pub world: PhysicsWorld,
    /// The fixed body holding the table, the floor and every static fixture part.
    pub ground: RigidBodyHandle,
    /// The kinematic palm.
    pub palm: RigidBodyHandle,
    /// The two fingers (−x, +x).
    pub fingers: [RigidBodyHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    /// The gripper's colliders: palm, then the two fingers.
    pub gripper_colliders: [ColliderHandle; 3],
    /// The table's collider.
    pub table_collider: ColliderHandle,
    /// The centre of the table top.
    pub table_pos: Vector,
    /// Lower bound of the hand (mocap) position.
    pub hand_low: Vector,
    /// Upper bound of the hand (mocap) position.
    pub hand_high: Vector,
    mocap: Vector,
    /// Static parts the hand cannot pass through (see [`Scene::step_control`]).
    blockers: Vec<(ColliderHandle, Vector, Vector)>,
}

impl Scene {
    /// A world with the floor, the table centred at `table_pos` and the gripper at `hand`
    /// (clipped to the bounds) with its fingers open.
    pub fn new(table_pos: Vector, hand_low: Vector, hand_high: Vector, hand: Vector) -> Scene {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = CONTROL_DT / PIPELINE_STEPS as f32;
        ip.num_solver_iterations = SOLVER_ITERATIONS;
        // The default 30 Hz contact spring lets a 20 N finger sink 1–2 cm into what it holds.
        ip.contact_softness = SpringCoefficients::new(300.0, 10.0);
        let ground = world
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::ZERO));
        let table_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(TABLE_HALF_XY[0], TABLE_HALF_XY[1], TABLE_HALF_Z)
                .translation(table_pos - Vector::new(0.0, 0.0, TABLE_HALF_Z))
                .friction(1.0)
                .user_data(colours::TABLE),
            ground,
            &mut world.bodies,
        );
        world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(3.0, 3.0, 0.05)
                .translation(table_pos - Vector::new(0.0, 0.0, FLOOR_DROP + 0.05))
                .friction(1.0)
                .user_data(colours::FLOOR),
            ground,
            &mut world.bodies,
        );
        let hand = hand.clamp(hand_low, hand_high);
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
                .user_data(colours::PALM),
            palm,
            &mut world.bodies,
        );
        let mut fingers = [palm; 2];
        let mut finger_joints = [ImpulseJointHandle::invalid(); 2];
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
                    .user_data(colours::FINGER),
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
            finger_joints[i] = world.impulse_joints.insert(palm, f, joint, true);
            fingers[i] = f;
        }
        Scene {
            world,
            ground,
            palm,
            fingers,
            finger_joints,
            gripper_colliders: [palm_collider, finger_colliders[0], finger_colliders[1]],
            table_collider,
            table_pos,
            hand_low,
            hand_high,
            mocap: hand,
            blockers: Vec::new(),
        }
    }

    /// A static part on the ground body, placed in world coordinates. The hand cannot move
    /// through it.
    pub fn add_static(&mut self, collider: ColliderBuilder) -> ColliderHandle {
        let h =
            self.world
                .colliders
                .insert_with_parent(collider, self.ground, &mut self.world.bodies);
        if let Some(c) = self.world.colliders.get(h) {
            let a = c.compute_aabb();
            self.blockers.push((h, a.mins, a.maxs));
        }
        h
    }

    /// A static decoration (a goal marker) that the hand may pass over.
    pub fn add_decoration(&mut self, collider: ColliderBuilder) -> ColliderHandle {
        self.world
            .colliders
            .insert_with_parent(collider, self.ground, &mut self.world.bodies)
    }

    /// How far the hand can move from `start` by `d` before the gripper's bounding box meets a
    /// static part, sliding along what it touches (up to three contacts).
    fn unblocked(&self, start: Vector, d: Vector) -> Vector {
        if self.blockers.is_empty() {
            return start + d;
        }
        let hand = self.hand();
        let reach_x = self
            .fingers
            .iter()
            .map(|&f| (self.translation(f).x - hand.x).abs() + FINGER_HALF.x)
            .fold(PALM_HALF.x, f32::max);
        let top = PALM_HALF.z;
        let bottom = -FINGER_REACH;
        let shape = Cuboid::new(Vector::new(reach_x, PALM_HALF.y, (top - bottom) * 0.5));
        let offset = Vector::new(0.0, 0.0, (top + bottom) * 0.5);
        let opts = ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: false,
            compute_impact_geometry_on_penetration: true,
        };
        let mut pos = start;
        let mut rem = d;
        for _ in 0..3 {
            let len = rem.length();
            if len < 1e-7 {
                break;
            }
            let mut best: Option<(f32, Vector)> = None;
            // Only parts near the swept box can stop it; most steps test none.
            let lo = (pos + offset).min(pos + offset + rem) - shape.half_extents - 1e-3;
            let hi = (pos + offset).max(pos + offset + rem) + shape.half_extents + 1e-3;
            for &(c, amin, amax) in &self.blockers {
                if lo.cmpgt(amax).any() || hi.cmplt(amin).any() {
                    continue;
                }
                let Some(col) = self.world.colliders.get(c) else {
                    continue;
                };
                let hit = cast_shapes(
                    &Pose::from_translation(pos + offset),
                    rem,
                    &shape,
                    col.position(),
                    Vector::ZERO,
                    col.shape(),
                    opts,
                );
                if let Ok(Some(hit)) = hit {
                    // A touching part only blocks motion into it, not along it or away.
                    if rem.dot(hit.normal1) > 0.0 && best.is_none_or(|b| hit.time_of_impact < b.0) {
                        best = Some((hit.time_of_impact, hit.normal1));
                    }
                }
            }
            match best {
                None => {
                    pos += rem;
                    break;
                }
                Some((t, n)) => {
                    let t = (t - 1e-4 / len).max(0.0);
                    pos += rem * t;
                    let rest = rem * (1.0 - t);
                    rem = rest - n * rest.dot(n).max(0.0);
                }
            }
        }
        pos
    }

    /// A dynamic body at `pose` with `colliders` given in its local frame.
    pub fn add_dynamic(
        &mut self,
        body: RigidBodyBuilder,
        colliders: Vec<ColliderBuilder>,
    ) -> (RigidBodyHandle, Vec<ColliderHandle>) {
        let h = self.world.bodies.insert(body);
        let cs = colliders
            .into_iter()
            .map(|c| {
                self.world
                    .colliders
                    .insert_with_parent(c, h, &mut self.world.bodies)
            })
            .collect();
        (h, cs)
    }

    /// Attach `body` to the ground with `joint` (whose first frame is in world coordinates).
    pub fn attach(&mut self, body: RigidBodyHandle, joint: impl Into<GenericJoint>) {
        self.world
            .impulse_joints
            .insert(self.ground, body, joint, true);
    }

    /// Apply one Meta-World action: `a[:3]` moves the hand target by at most
    /// [`ACTION_SCALE`] per axis (clipped to the hand bounds); `a[3]` in [-1, 1] sets the
    /// finger servo target from open (−1) to closed (+1). Then advance one control period.
    pub fn step_control(&mut self, a: &[f32]) {
        let d = Vector::new(a[0], a[1], a[2]).clamp(Vector::splat(-1.0), Vector::splat(1.0))
            * ACTION_SCALE;
        let start = self.mocap;
        // The mocap of Meta-World is dragged back by the arm's contacts; our kinematic palm
        // would pass through fixed parts, so its motion is stopped (and slid) at them instead.
        let target = (start + d).clamp(self.hand_low, self.hand_high);
        let target = self
            .unblocked(start, target - start)
            .clamp(self.hand_low, self.hand_high);
        self.mocap = target;
        let u = a[3].clamp(-1.0, 1.0);
        let s = FINGER_OPEN + (FINGER_CLOSED - FINGER_OPEN) * (u + 1.0) * 0.5;
        for j in self.finger_joints {
            if let Some(joint) = self.world.impulse_joints.get_mut(j, true) {
                joint
                    .data
                    .set_motor_position(JointAxis::LinX, s, FINGER_KP, FINGER_KD);
            }
        }
        for k in 1..=PIPELINE_STEPS {
            let p = start.lerp(target, k as f32 / PIPELINE_STEPS as f32);
            if let Some(palm) = self.world.bodies.get_mut(self.palm) {
                palm.set_next_kinematic_translation(p);
            }
            self.world.step();
        }
    }

    /// Run `n` control periods holding the hand still with the fingers open (used to let a
    /// freshly placed scene settle).
    pub fn settle(&mut self, n: usize) {
        for _ in 0..n {
            self.step_control(&[0.0, 0.0, 0.0, -1.0]);
        }
    }

    /// The hand position (palm centre).
    pub fn hand(&self) -> Vector {
        self.translation(self.palm)
    }

    /// The point between the finger pads.
    pub fn tcp(&self) -> Vector {
        (self.translation(self.fingers[0]) + self.translation(self.fingers[1])) * 0.5
    }

    /// Meta-World's gripper opening: finger distance / 0.1, clipped to [0, 1].
    pub fn opening(&self) -> f32 {
        let d = self
            .translation(self.fingers[0])
            .distance(self.translation(self.fingers[1]));
        (d / 0.1).clamp(0.0, 1.0)
    }

    /// A body's position (origin of its frame).
    pub fn translation(&self, h: RigidBodyHandle) -> Vector {
        self.world
            .bodies
            .get(h)
            .map_or(Vector::ZERO, |b| b.translation())
    }

    /// A body's pose.
    pub fn pose(&self, h: RigidBodyHandle) -> Pose {
        self.world
            .bodies
            .get(h)
            .map_or(Pose::IDENTITY, |b| *b.position())
    }

    /// Whether any gripper collider touches any collider of `body`.
    pub fn gripper_touches(&self, body: RigidBodyHandle) -> bool {
        let Some(b) = self.world.bodies.get(body) else {
            return false;
        };
        b.colliders().iter().any(|&c| {
            self.gripper_colliders.iter().any(|&g| {
                self.world
                    .narrow_phase
                    .contact_pair(c, g)
                    .is_some_and(|p| p.has_any_active_contact())
            })
        })
    }

    /// World AABBs of the gripper's colliders, as (min, max).
    pub fn gripper_aabb(&self) -> (Vector, Vector) {
        let mut lo = Vector::splat(f32::INFINITY);
        let mut hi = Vector::splat(f32::NEG_INFINITY);
        for &c in &self.gripper_colliders {
            if let Some(col) = self.world.colliders.get(c) {
                let a = col.compute_aabb();
                lo = lo.min(a.mins);
                hi = hi.max(a.maxs);
            }
        }
        (lo, hi)
    }

    /// Whether every body's pose is finite (a guard against solver blow-ups).
    pub fn is_finite(&self) -> bool {
        self.world
            .bodies
            .iter()
            .all(|(_, b)| b.position().is_finite() && b.linvel().is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene::new(
            TABLE_DEFAULT,
            Vector::new(-0.5, 0.4, 0.05),
            Vector::new(0.5, 1.0, 0.5),
            Vector::new(0.0, 0.6, 0.2),
        )
    }

    #[test]
    fn hand_moves_one_centimetre_per_step_and_respects_bounds() {
        let mut s = scene();
        let h0 = s.hand();
        s.step_control(&[1.0, -5.0, 0.5, -1.0]);
        let d = s.hand() - h0;
        assert!(
            (d.x - 0.01).abs() < 1e-5 && (d.y + 0.01).abs() < 1e-5,
            "{d:?}"
        );
        assert!((d.z - 0.005).abs() < 1e-5, "{d:?}");
        for _ in 0..40 {
            s.step_control(&[0.0, 0.0, -1.0, -1.0]);
        }
        assert!((s.hand().z - 0.05).abs() < 1e-5, "{:?}", s.hand());
    }

    #[test]
    fn fingers_close_and_open() {
        let mut s = scene();
        s.settle(5);
        let open = s.opening();
        for _ in 0..20 {
            s.step_control(&[0.0, 0.0, 0.0, 1.0]);
        }
        let closed = s.opening();
        assert!(
            open > 1.0 - 1e-3 && (closed - 0.2).abs() < 0.02,
            "{open} {closed}"
        );
        // The fingers hang below the palm and stay with it.
        let tcp = s.tcp();
        assert!((s.hand().z - tcp.z - FINGER_DROP).abs() < 2e-3, "{tcp:?}");
    }

    #[test]
    fn grasps_lifts_and_holds_a_cube() {
        let mut s = scene();
        let h = 0.02;
        let (cube, _) = s.add_dynamic(
            RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.6, h)),
            vec![ColliderBuilder::cuboid(h, h, h).mass(0.1).friction(1.0)],
        );
        // Descend with open fingers until the pads are at the cube's centre, close, lift.
        let target_z = h + FINGER_DROP;
        for _ in 0..30 {
            let dz = ((target_z - s.hand().z) / ACTION_SCALE).clamp(-1.0, 1.0);
            s.step_control(&[0.0, 0.0, dz, -1.0]);
        }
        for _ in 0..20 {
            s.step_control(&[0.0, 0.0, 0.0, 1.0]);
        }
        for _ in 0..30 {
            s.step_control(&[0.0, 0.0, 1.0, 1.0]);
        }
        let rel = s.translation(cube) - s.hand();
        for _ in 0..40 {
            s.step_control(&[0.0, 0.0, 0.0, 1.0]);
        }
        let rel2 = s.translation(cube) - s.hand();
        assert!(
            s.translation(cube).z > 0.2,
            "cube at {:?}",
            s.translation(cube)
        );
        assert!(rel.distance(rel2) < 3e-3, "slipped {rel:?} -> {rel2:?}");
        assert!(s.is_finite());
    }
}
