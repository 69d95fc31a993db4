//! The scene: a world with a floor, a table and the gripper, moved one control step at a
//! time. Families add their own bodies with the helpers here.

use rapier3d::parry::query::{ShapeCastOptions, cast_shapes};
use rapier3d::parry::shape::Cuboid;
use rapier3d::prelude::*;

use super::contact::{self, PIPELINE_STEPS};
use super::gripper::{ACTION_SCALE, FINGER_HALF, FINGER_REACH, FingerDrive, Gripper, PALM_HALF};
use super::render::{self, Camera, colours};

/// Half-thickness of the table top.
const TABLE_HALF_Z: f32 = 0.025;
/// The floor lies this far under the table top, so anything pushed off the table stays bounded.
const FLOOR_DROP: f32 = 0.75;

/// Where the table stands and how large its top is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// The centre of the table top.
    pub top: Vector,
    /// Half-extents of the top in x and y.
    pub half_xy: [f32; 2],
}

/// The physics world of one episode with the gripper in it.
pub struct Scene {
    /// Every body, collider and joint.
    pub world: PhysicsWorld,
    /// The fixed body holding the table, the floor and every static part.
    pub ground: RigidBodyHandle,
    /// The gripper's bodies and colliders.
    pub gripper: Gripper,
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
    /// A world with the floor, `table` and the gripper at `hand` (clipped to the bounds)
    /// with its fingers open.
    pub fn new(table: Table, hand_low: Vector, hand_high: Vector, hand: Vector) -> Scene {
        Self::with_drive(table, hand_low, hand_high, hand, FingerDrive::Independent)
    }

    /// [`Scene::new`] with the gripper's fingers driven by `drive`.
    pub fn with_drive(
        table: Table,
        hand_low: Vector,
        hand_high: Vector,
        hand: Vector,
        drive: FingerDrive,
    ) -> Scene {
        let mut world = contact::world();
        let table_pos = table.top;
        let ground = world
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::ZERO));
        let table_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(table.half_xy[0], table.half_xy[1], TABLE_HALF_Z)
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
        let gripper = Gripper::insert_with(&mut world, hand, drive);
        Scene {
            world,
            ground,
            gripper,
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

    /// How far the hand can move from `start` by `d` before the gripper's bounding box meets a
    /// static part, sliding along what it touches (up to three contacts).
    fn unblocked(&self, start: Vector, d: Vector) -> Vector {
        if self.blockers.is_empty() {
            return start + d;
        }
        let hand = self.hand();
        let reach_x = self
            .gripper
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

    /// Apply one Meta-World action: `a[:3]` moves the hand target by at most
    /// [`ACTION_SCALE`] per axis (clipped to the hand bounds); `a[3]` in [-1, 1] sets the
    /// finger servo target from open (−1) to closed (+1). Then advance one control period.
    pub fn step_control(&mut self, a: &[f32]) {
        let d = Vector::new(a[0], a[1], a[2]).clamp(Vector::splat(-1.0), Vector::splat(1.0))
            * ACTION_SCALE;
        let start = self.mocap;
        // A mocap arm is dragged back by its contacts; the kinematic palm would pass through
        // fixed parts (rapier computes no kinematic–fixed contacts), so its motion is
        // stopped (and slid) at them instead.
        let target = (start + d).clamp(self.hand_low, self.hand_high);
        let target = self
            .unblocked(start, target - start)
            .clamp(self.hand_low, self.hand_high);
        self.mocap = target;
        self.gripper.set_grip(&mut self.world, a[3]);
        for k in 1..=PIPELINE_STEPS {
            let p = start.lerp(target, k as f32 / PIPELINE_STEPS as f32);
            if let Some(palm) = self.world.bodies.get_mut(self.gripper.palm) {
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
        self.translation(self.gripper.palm)
    }

    /// The point between the finger pads.
    pub fn tcp(&self) -> Vector {
        let [a, b] = self.gripper.fingers;
        (self.translation(a) + self.translation(b)) * 0.5
    }

    /// Meta-World's gripper opening: finger distance / 0.1, clipped to [0, 1].
    pub fn opening(&self) -> f32 {
        let [a, b] = self.gripper.fingers;
        let d = self.translation(a).distance(self.translation(b));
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
            self.gripper.colliders.iter().any(|&g| {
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
        for &c in &self.gripper.colliders {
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

    /// Draw the scene as `camera` sees it (see [`render::draw`]).
    pub fn render(&self, camera: &Camera, width: u32, height: u32, out: &mut [u8]) {
        render::draw(&self.world.colliders, camera, width, height, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::gripper::FINGER_DROP;

    fn scene() -> Scene {
        let table = Table {
            top: Vector::new(0.0, 0.6, 0.0),
            half_xy: [0.7, 0.4],
        };
        Scene::new(
            table,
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

    /// Grasp a cube standing 5 mm off the palm centre, lift it, carry it 0.2 m along x and
    /// stop; return every step's palm, finger and cube x, bit for bit, and the scene.
    fn grasp_and_carry(drive: FingerDrive) -> (Vec<u32>, Scene, RigidBodyHandle) {
        let table = Table {
            top: Vector::new(0.0, 0.6, 0.0),
            half_xy: [0.7, 0.4],
        };
        let mut s = Scene::with_drive(
            table,
            Vector::new(-0.5, 0.4, 0.05),
            Vector::new(0.5, 1.0, 0.5),
            Vector::new(0.0, 0.6, 0.2),
            drive,
        );
        let h = 0.04;
        let (cube, _) = s.add_dynamic(
            RigidBodyBuilder::dynamic().translation(Vector::new(0.005, 0.6, h)),
            vec![ColliderBuilder::cuboid(h, h, h).mass(0.1).friction(1.0)],
        );
        let mut trace = Vec::new();
        let hold_z = 2.0 * h + PALM_HALF.z + 0.004;
        let script = (0..60)
            .map(|_| (0.0, -1.0))
            .chain((0..20).map(|_| (0.0, 1.0)))
            .chain((0..20).map(|_| (0.0, 1.0)))
            .chain((0..20).map(|_| (1.0, 1.0)))
            .chain((0..60).map(|_| (0.0, 1.0)));
        for (k, (ax, grip)) in script.enumerate() {
            let z = if k < 80 { hold_z } else { 0.25 };
            let az = ((z - s.hand().z) / ACTION_SCALE).clamp(-0.4, 1.0);
            s.step_control(&[ax, 0.0, az, grip]);
            let [a, b] = s.gripper.fingers;
            for v in [
                s.hand().x,
                s.translation(a).x,
                s.translation(b).x,
                s.translation(cube).x,
            ] {
                trace.push(v.to_bits());
            }
        }
        (trace, s, cube)
    }

    #[test]
    fn the_default_scene_drives_its_fingers_independently() {
        // FactorWorld builds its scenes with `Scene::new`: that must stay the independent
        // drive, step for step, whatever the mirrored drive does.
        let (a, s, _) = grasp_and_carry(FingerDrive::Independent);
        assert_eq!(s.gripper.drive(), FingerDrive::Independent);
        let t = scene();
        assert_eq!(t.gripper.drive(), FingerDrive::Independent);
        let (b, _, _) = grasp_and_carry(FingerDrive::Independent);
        assert_eq!(a, b);
        let (m, _, _) = grasp_and_carry(FingerDrive::Mirrored);
        assert_ne!(
            a, m,
            "the mirrored drive should differ from the independent one"
        );
    }

    /// After [`grasp_and_carry`], knock the held cube along +x and hold still for 80 steps;
    /// return how far the fingers' midpoint is then from the palm centre.
    fn knocked_midpoint(drive: FingerDrive) -> f32 {
        let (_, mut s, cube) = grasp_and_carry(drive);
        assert!(
            s.translation(cube).z > 0.15,
            "not lifted: {:?}",
            s.translation(cube)
        );
        if let Some(b) = s.world.bodies.get_mut(cube) {
            b.apply_impulse(Vector::new(0.03, 0.0, 0.0), true);
        }
        for _ in 0..80 {
            s.step_control(&[0.0, 0.0, 0.0, 1.0]);
        }
        assert!(s.is_finite());
        let [a, b] = s.gripper.fingers;
        (s.translation(a).x + s.translation(b).x) * 0.5 - s.hand().x
    }

    #[test]
    fn mirrored_fingers_bring_a_knocked_cube_back_under_the_palm() {
        // With both independent servos saturated nothing pulls the pair back (the drift
        // behind Block Stacking's off-centre releases); the mirrored drive's centring does.
        let independent = knocked_midpoint(FingerDrive::Independent);
        let mirrored = knocked_midpoint(FingerDrive::Mirrored);
        eprintln!("midpoint after the knock: independent {independent}, mirrored {mirrored}");
        assert!(
            independent.abs() > 3e-3,
            "independent drive re-centred ({independent})"
        );
        assert!(
            mirrored.abs() < 1e-3,
            "mirrored drive left the fingers at {mirrored}"
        );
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
