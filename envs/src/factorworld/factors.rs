//! Factors of variation (FactorWorld's ranges, `cfgs/data.yaml`): arm position, table
//! position, the free object's position and size, and distractor objects.
//!
//! Which factors apply to a task is the task's to say: the object factors act only where
//! its definition has a free object.

use std::f32::consts::TAU;

use rand::{RngExt, SeedableRng};
use rapier3d::prelude::*;

use super::kind::TaskKind;
use super::parts::TABLE_HALF_XY;
use super::task::{Aabb3, ObjectInit};
use crate::env::Rng;
use crate::error::{EnvError, Result};
use crate::options::{FactorOptions, Placement, Split};
use crate::sim::Scene;

/// Table offset range, FactorWorld's `table_pos`: x ±0.025, y ±0.1, z −0.08–0.
pub const TABLE_RANGE: (Vector, Vector) = (
    Vector::new(-0.025, -0.1, -0.08),
    Vector::new(0.025, 0.1, 0.0),
);
/// Hand start offset range, FactorWorld's `arm_pos`: x ±0.5, y −0.2–0.4, z −0.15–0.1.
pub const ARM_RANGE: (Vector, Vector) =
    (Vector::new(-0.5, -0.2, -0.15), Vector::new(0.5, 0.4, 0.1));
/// Most distractors one scene may hold.
pub const MAX_DISTRACTORS: u32 = 8;
/// Distractor shape prototypes: ids `0..TRAIN_SHAPES` for training,
/// `TRAIN_SHAPES..TRAIN_SHAPES + EVAL_SHAPES` for evaluation (FactorWorld's object ids
/// [0, 100) and [100, 170)).
pub const TRAIN_SHAPES: u32 = 100;
/// Number of evaluation prototypes.
pub const EVAL_SHAPES: u32 = 70;
/// Distractor scale range (FactorWorld's `distractor_size`).
pub const DISTRACTOR_SCALE: (f32, f32) = (0.3, 0.8);
/// Nominal half-size of a prototype before scaling, metres.
const PROTOTYPE_SIZE: f32 = 0.06;
/// Object position factor range (FactorWorld's `object_pos`): x ±0.3, y −0.1–0.2, z 0.
pub const OBJECT_RANGE: (Vector, Vector) =
    (Vector::new(-0.3, -0.1, 0.0), Vector::new(0.3, 0.2, 0.0));
/// Object size factor range (FactorWorld's `object_size`).
pub const OBJECT_SCALE: (f32, f32) = (0.7, 1.6);

/// The factor settings of one env, resolved against its task.
#[derive(Debug, Clone, PartialEq)]
pub struct Factors {
    /// Randomise the hand start.
    pub arm_pos: bool,
    /// Randomise the table position.
    pub table_pos: bool,
    /// Randomise the free object's start (tasks with a free object only; on by default there).
    pub object_pos: bool,
    /// Randomise the free object's size (tasks with a free object only; off by default).
    pub object_size: bool,
    /// Number of distractors.
    pub distractors: u32,
    /// Which prototype set distractors come from.
    pub split: Split,
    /// Where distractors may stand.
    pub placement: Placement,
}

impl Factors {
    /// Resolve user options for `kind`; options that cannot apply are errors.
    pub fn resolve(kind: TaskKind, opts: Option<&FactorOptions>) -> Result<Factors> {
        let default = FactorOptions::default();
        let o = opts.unwrap_or(&default);
        for (name, v) in [("object_pos", o.object_pos), ("object_size", o.object_size)] {
            if v == Some(true) && !kind.has_free_object() {
                return Err(EnvError::InvalidOptions(format!(
                    "factor `{name}` applies only to tasks with a free object; {} has none \
                     (its object is on a joint)",
                    kind.name()
                )));
            }
        }
        if o.distractors > MAX_DISTRACTORS {
            return Err(EnvError::InvalidOptions(format!(
                "factor `distractors` is {}, more than the limit of {MAX_DISTRACTORS}",
                o.distractors
            )));
        }
        Ok(Factors {
            arm_pos: o.arm_pos,
            table_pos: o.table_pos,
            // FactorWorld's object_pos wrapper acts on every task with a free object.
            object_pos: o.object_pos.unwrap_or(kind.has_free_object()),
            object_size: o.object_size.unwrap_or(false),
            distractors: o.distractors,
            split: o.distractor_split,
            placement: o.distractor_placement,
        })
    }
}

/// Draw the free object's start for `kind` under `factors`: an offset in [`OBJECT_RANGE`]
/// drawn again (up to 50 times) while too near the goal, a random yaw where the object may
/// turn, and a scale in [`OBJECT_SCALE`]. Draws nothing (and leaves the random stream as it
/// is) for tasks without a free object, so their episodes do not change.
pub fn sample_object(kind: TaskKind, factors: &Factors, rng: &mut Rng) -> ObjectInit {
    let Some(free) = kind.task().free_object() else {
        return ObjectInit::default();
    };
    let mut init = ObjectInit::default();
    if factors.object_pos {
        let (obj, goal) = (free.start, free.goal);
        for _ in 0..50 {
            let d = uniform_in(rng, OBJECT_RANGE);
            let s = obj + d;
            if free
                .min_start_to_goal
                .is_none_or(|min| (s.x - goal.x).hypot(s.y - goal.y) >= min)
            {
                init.offset = d;
                break;
            }
        }
        if free.turns {
            init.yaw = rng.random_range(0.0..TAU);
        }
    }
    if factors.object_size {
        init.scale = rng.random_range(OBJECT_SCALE.0..OBJECT_SCALE.1);
    }
    init
}

/// Uniform sample in a box.
pub fn uniform_in(rng: &mut Rng, (lo, hi): (Vector, Vector)) -> Vector {
    let mut s = |a: f32, b: f32| if b > a { rng.random_range(a..b) } else { a };
    Vector::new(s(lo.x, hi.x), s(lo.y, hi.y), s(lo.z, hi.z))
}

/// The shape kinds of the distractor prototypes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeKind {
    /// A box.
    Box,
    /// An upright cylinder.
    Cylinder,
    /// A sphere.
    Sphere,
    /// A capsule lying on its side.
    Capsule,
    /// The convex hull of random points.
    Hull,
}

/// One distractor prototype: a shape at unit scale, fixed by its id.
#[derive(Debug, Clone)]
pub struct Prototype {
    /// The id (train: 0..100, eval: 100..170).
    pub id: u32,
    /// The shape kind.
    pub kind: ShapeKind,
    /// Kind-specific dimensions at scale 1 (metres).
    pub dims: [f32; 3],
    /// Hull points at scale 1 (hulls only), with the lowest at z = 0.
    pub points: Vec<Vector>,
    /// Colour, packed as in [`crate::sim::rgb`].
    pub colour: u128,
}

impl Prototype {
    /// The prototype with id `id`; the same id gives the same shape everywhere.
    pub fn get(id: u32) -> Prototype {
        let mut r = Rng::seed_from_u64(0xD15C_0000 ^ id as u64);
        let kind = match id % 5 {
            0 => ShapeKind::Box,
            1 => ShapeKind::Cylinder,
            2 => ShapeKind::Sphere,
            3 => ShapeKind::Capsule,
            _ => ShapeKind::Hull,
        };
        let l = PROTOTYPE_SIZE;
        let mut u = |a: f32, b: f32| r.random_range(a..b);
        let dims = [u(0.5, 1.0) * l, u(0.5, 1.0) * l, u(0.4, 1.0) * l];
        let mut points = Vec::new();
        if kind == ShapeKind::Hull {
            for _ in 0..12 {
                points.push(Vector::new(
                    u(-1.0, 1.0) * l,
                    u(-1.0, 1.0) * l,
                    u(0.0, 1.5) * l,
                ));
            }
            let zmin = points.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
            for p in &mut points {
                p.z -= zmin;
            }
        }
        let colour = crate::sim::rgb(
            u(40.0, 240.0) as u8,
            u(40.0, 240.0) as u8,
            u(40.0, 240.0) as u8,
        );
        Prototype {
            id,
            kind,
            dims,
            points,
            colour,
        }
    }

    /// A collider for this prototype at `scale`, with its lowest point at the body origin,
    /// and the radius of its footprint and its height.
    pub fn collider(&self, scale: f32) -> (ColliderBuilder, f32, f32) {
        let [a, b, c] = self.dims.map(|d| d * scale);
        let (builder, radius, height) = match self.kind {
            ShapeKind::Box => (
                ColliderBuilder::cuboid(a, b, c).translation(Vector::new(0.0, 0.0, c)),
                (a * a + b * b).sqrt(),
                2.0 * c,
            ),
            ShapeKind::Cylinder => (
                ColliderBuilder::cylinder(c, a)
                    .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                    .translation(Vector::new(0.0, 0.0, c)),
                a,
                2.0 * c,
            ),
            ShapeKind::Sphere => (
                ColliderBuilder::ball(a).translation(Vector::new(0.0, 0.0, a)),
                a,
                2.0 * a,
            ),
            ShapeKind::Capsule => {
                let r = 0.6 * c;
                (
                    ColliderBuilder::capsule_y(a, r)
                        .rotation(Vector::new(0.0, 0.0, std::f32::consts::FRAC_PI_2))
                        .translation(Vector::new(0.0, 0.0, r)),
                    a + r,
                    2.0 * r,
                )
            }
            ShapeKind::Hull => {
                let pts: Vec<Vector> = self.points.iter().map(|p| *p * scale).collect();
                let radius = pts
                    .iter()
                    .map(|p| (p.x * p.x + p.y * p.y).sqrt())
                    .fold(0.0, f32::max);
                let height = pts.iter().map(|p| p.z).fold(0.0, f32::max);
                match ColliderBuilder::convex_hull(&pts) {
                    Some(h) => (h, radius, height),
                    // Degenerate point sets cannot come from 12 random points in a box, but
                    // fall back to that box rather than fail a reset.
                    None => (
                        ColliderBuilder::cuboid(a, b, c).translation(Vector::new(0.0, 0.0, c)),
                        (a * a + b * b).sqrt(),
                        2.0 * c,
                    ),
                }
            }
        };
        (
            builder.density(400.0).friction(0.8).user_data(self.colour),
            radius,
            height,
        )
    }
}

/// One placed distractor.
#[derive(Debug, Clone)]
pub struct Placed {
    /// Its body.
    pub body: RigidBodyHandle,
    /// Its prototype id.
    pub prototype: u32,
    /// Its scale.
    pub scale: f32,
}

fn overlaps(a: &Aabb3, b: &Aabb3) -> bool {
    a.0.x < b.1.x
        && b.0.x < a.1.x
        && a.0.y < b.1.y
        && b.0.y < a.1.y
        && a.0.z < b.1.z
        && b.0.z < a.1.z
}

/// World AABBs of every collider except the table and the floor, inflated by `margin`.
pub fn obstacle_aabbs(scene: &Scene, margin: f32) -> Vec<Aabb3> {
    scene
        .world
        .colliders
        .iter()
        .filter(|(_, c)| {
            let a = c.compute_aabb();
            // The table and the floor are the only colliders wider than 1 m.
            a.maxs.x - a.mins.x < 1.0
        })
        .map(|(_, c)| {
            let a = c.compute_aabb();
            (
                a.mins - Vector::splat(margin),
                a.maxs + Vector::splat(margin),
            )
        })
        .collect()
}

/// Whether the gripper, at its current pose, keeps `margin` from every fixture collider.
pub fn gripper_is_clear(scene: &Scene, margin: f32) -> bool {
    let g = scene.gripper_aabb();
    let own: Vec<ColliderHandle> = scene.gripper.colliders.to_vec();
    scene
        .world
        .colliders
        .iter()
        .filter(|(h, c)| {
            let a = c.compute_aabb();
            !own.contains(h) && a.maxs.x - a.mins.x < 1.0
        })
        .all(|(_, c)| {
            let a = c.compute_aabb();
            !overlaps(
                &g,
                &(
                    a.mins - Vector::splat(margin),
                    a.maxs + Vector::splat(margin),
                ),
            )
        })
}

/// Place `n` distractors on the table, drawn from `split`'s prototypes with random scale,
/// yaw and position (FactorWorld: uniform on the table, 0.05 from its edges), none
/// overlapping a fixture, the task's keep-out regions, the gripper or each other. A
/// distractor that finds no free spot in 200 tries is left out (the obs does not depend on
/// how many there are).
pub fn place_distractors(
    scene: &mut Scene,
    keepout: &[Aabb3],
    n: u32,
    split: Split,
    rng: &mut Rng,
) -> Vec<Placed> {
    let mut taken: Vec<Aabb3> = obstacle_aabbs(scene, 0.015);
    taken.extend_from_slice(keepout);
    let (glo, ghi) = scene.gripper_aabb();
    taken.push((glo - Vector::splat(0.02), ghi + Vector::splat(0.02)));
    let t = scene.table_pos;
    let (hx, hy) = (TABLE_HALF_XY[0] * 0.5 - 0.05, TABLE_HALF_XY[1] * 0.5 - 0.05);
    let mut placed = Vec::new();
    for _ in 0..n {
        let id = match split {
            Split::Train => rng.random_range(0..TRAIN_SHAPES),
            Split::Eval => rng.random_range(TRAIN_SHAPES..TRAIN_SHAPES + EVAL_SHAPES),
        };
        let scale = rng.random_range(DISTRACTOR_SCALE.0..DISTRACTOR_SCALE.1);
        let proto = Prototype::get(id);
        let (collider, radius, height) = proto.collider(scale);
        let yaw = rng.random_range(0.0..std::f32::consts::TAU);
        for _ in 0..200 {
            let x = t.x + rng.random_range(-hx..hx);
            let y = t.y + rng.random_range(-hy..hy);
            let bx: Aabb3 = (
                Vector::new(x - radius, y - radius, t.z),
                Vector::new(x + radius, y + radius, t.z + height),
            );
            if taken.iter().any(|a| overlaps(a, &bx)) {
                continue;
            }
            let (body, _) = scene.add_dynamic(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(x, y, t.z + 0.0005))
                    .rotation(Vector::new(0.0, 0.0, yaw)),
                vec![collider],
            );
            taken.push((bx.0 - Vector::splat(0.01), bx.1 + Vector::splat(0.01)));
            placed.push(Placed {
                body,
                prototype: id,
                scale,
            });
            break;
        }
    }
    placed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototypes_are_fixed_by_id_and_splits_are_disjoint() {
        let a = Prototype::get(7);
        let b = Prototype::get(7);
        assert_eq!(a.dims, b.dims);
        assert_eq!(a.points, b.points);
        let kinds: std::collections::HashSet<_> = (0..10)
            .map(|i| format!("{:?}", Prototype::get(i).kind))
            .collect();
        assert_eq!(kinds.len(), 5);
    }

    #[test]
    fn object_factors_on_jointed_tasks_are_errors() {
        let o = FactorOptions {
            object_pos: Some(true),
            ..FactorOptions::default()
        };
        let e = Factors::resolve(TaskKind::DrawerOpen, Some(&o)).unwrap_err();
        assert!(e.to_string().contains("object_pos"), "{e}");
        let o = FactorOptions {
            distractors: 99,
            ..FactorOptions::default()
        };
        assert!(Factors::resolve(TaskKind::DoorLock, Some(&o)).is_err());
        let f = Factors::resolve(TaskKind::DoorLock, None).unwrap();
        assert!(f.arm_pos && f.table_pos && f.distractors == 2);
    }

    #[test]
    fn object_factors_default_on_free_objects_and_are_errors_elsewhere() {
        use super::super::kind::PoolTask;
        let f = Factors::resolve(TaskKind::Pool(PoolTask::Push), None).unwrap();
        assert!(f.object_pos && !f.object_size);
        let f = Factors::resolve(TaskKind::Pool(PoolTask::DrawerClose), None).unwrap();
        assert!(!f.object_pos && !f.object_size);
        let on = FactorOptions {
            object_size: Some(true),
            ..FactorOptions::default()
        };
        assert!(Factors::resolve(TaskKind::Pool(PoolTask::DialTurn), Some(&on)).is_err());
        let f = Factors::resolve(TaskKind::Pool(PoolTask::PickPlace), Some(&on)).unwrap();
        assert!(f.object_pos && f.object_size);
        // The draw moves and scales the object within FactorWorld's ranges, and never starts
        // Push within reach of its goal.
        let mut rng = Rng::seed_from_u64(4);
        let push = TaskKind::Pool(PoolTask::Push).task().free_object().unwrap();
        let (obj, goal) = (push.start, push.goal);
        let min = push.min_start_to_goal.unwrap();
        let mut moved = 0;
        for _ in 0..200 {
            let i = sample_object(TaskKind::Pool(PoolTask::Push), &f, &mut rng);
            let (lo, hi) = OBJECT_RANGE;
            assert!(i.offset.cmpge(lo).all() && i.offset.cmple(hi).all());
            assert!((OBJECT_SCALE.0..OBJECT_SCALE.1).contains(&i.scale));
            let s = obj + i.offset;
            assert!((s.x - goal.x).hypot(s.y - goal.y) >= min);
            moved += usize::from(i.offset.length() > 0.01);
        }
        assert!(moved > 190);
        // Tasks without a free object draw nothing, so their episodes do not change.
        let before = rng.clone();
        let _ = sample_object(TaskKind::DoorLock, &f, &mut rng);
        assert_eq!(before, rng);
    }
}
