//! FactorWorld's tasks, one file each: the seven targets of the paper and the eighteen tasks
//! of its multi-task pool, each a task definition (the crate's `TaskDef` trait) with its
//! fixtures, reference point, success test and scripted expert.
//!
//! Positions are written in Meta-World's world frame (table top centre at (0, 0.6, 0)) and
//! shifted by the table factor's offset, so every fixture and goal moves with the table.
//! Pool tasks reuse the target fixtures where Meta-World does (the drawer, the door, the
//! button box, the puck on two slides) by calling the target file's builder.
//!
//! This module maps [`TaskKind`] and [`PoolTask`] to their definitions; everything the env
//! and the expert need of a task goes through `TaskKind::task`.

mod basketball;
mod button_press;
mod button_press_wall;
mod dial_turn;
mod door_close;
mod door_lock;
mod door_open;
mod door_unlock;
mod drawer_close;
mod drawer_open;
mod faucet_open;
mod free;
mod hammer;
mod handle_press_side;
mod handle_pull;
mod lever_pull;
mod peg_insert_side;
mod pick_out_of_hole;
mod pick_place;
mod plate_slide;
mod plate_slide_back;
mod plate_slide_side;
mod push;
mod reach;
mod sweep_into;
mod window_open;

use rapier3d::math::Vector;

pub use super::kind::{PoolTask, TaskKind};
pub use super::task::{Aabb3, Evaluation, Fixture, ObjectInit};
use super::task::{Probe, TaskDef};
use crate::sim::Scene;

pub use lever_pull::lever_angle;

impl TaskKind {
    /// The task's definition.
    pub(crate) fn task(self) -> &'static dyn TaskDef {
        match self {
            TaskKind::DrawerOpen => &drawer_open::DrawerOpen,
            TaskKind::DoorLock => &door_lock::DoorLock,
            TaskKind::DoorUnlock => &door_unlock::DoorUnlock,
            TaskKind::PlateSlideBack => &plate_slide_back::PlateSlideBack,
            TaskKind::DoorOpen => &door_open::DoorOpen,
            TaskKind::LeverPull => &lever_pull::LeverPull,
            TaskKind::ButtonPressWall => &button_press_wall::ButtonPressWall,
            TaskKind::Pool(p) => p.task(),
        }
    }

    /// The task's name in ids (`DrawerOpen`).
    pub fn name(self) -> &'static str {
        self.task().names().name
    }

    /// The registered id.
    pub fn id(self) -> &'static str {
        self.task().names().id
    }

    /// The Meta-World task this one re-makes.
    pub fn metaworld_name(self) -> &'static str {
        self.task().names().metaworld
    }

    /// Meta-World's `hand_init_pos` (before the table and arm factors).
    pub fn hand_init(self) -> Vector {
        self.task().hand_init()
    }

    /// Hand (mocap) bounds before the table factor. Meta-World's `(-.5, .4, .05)–(.5, 1, .5)`
    /// for every task: its z_low of −0.15 for the lock and lever tasks would put our fingers
    /// through the table (the kinematic palm does not collide with fixed bodies), and those
    /// tasks never need the hand below the table top.
    pub fn hand_bounds(self) -> (Vector, Vector) {
        (Vector::new(-0.5, 0.4, 0.05), Vector::new(0.5, 1.0, 0.5))
    }

    /// Whether the task has a free object (for the object position and size factors).
    /// None of the seven target tasks does: their objects are on joints.
    pub fn has_free_object(self) -> bool {
        self.task().free_object().is_some()
    }

    /// Build the task's fixtures into `scene`, shifted by the table offset `delta`, with any
    /// free object at its default place and size.
    pub fn build(self, scene: &mut Scene, delta: Vector) -> Fixture {
        self.build_with(scene, delta, &ObjectInit::default())
    }

    /// Build the task's fixtures, with the free object (if any) placed as `obj` says.
    pub fn build_with(self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        self.task().build(scene, delta, obj)
    }

    /// The reference point (`obs[4:7]`) of `f` and its body's orientation as (w, x, y, z).
    pub fn reference(self, f: &Fixture, scene: &Scene) -> (Vector, [f32; 4]) {
        let pose = scene.pose(f.body);
        let q = pose.rotation;
        let quat = [q.w, q.x, q.y, q.z];
        (pose.transform_point(self.task().reference_point()), quat)
    }

    /// The second object's reference point and orientation (w, x, y, z), if any.
    pub fn second_reference(self, f: &Fixture, scene: &Scene) -> Option<(Vector, [f32; 4])> {
        let b = f.second?;
        let pose = scene.pose(b);
        let q = pose.rotation;
        let local = self.task().second_point();
        Some((pose.transform_point(local), [q.w, q.x, q.y, q.z]))
    }

    /// The success check, exactly as Meta-World's `evaluate_state` (several use one axis).
    pub fn evaluate(self, f: &Fixture, scene: &Scene) -> Evaluation {
        let (reference, _) = self.reference(f, scene);
        let second = self.second_reference(f, scene).map(|(p, _)| p);
        let probe = Probe {
            scene,
            fixture: f,
            reference,
            second,
        };
        let (d, thr) = self.task().distance(&probe);
        Evaluation {
            success: d <= thr,
            obj_to_target: d,
        }
    }
}

impl PoolTask {
    /// The task's definition.
    pub(crate) fn task(self) -> &'static dyn TaskDef {
        match self {
            PoolTask::Reach => &reach::Reach,
            PoolTask::Push => &push::Push,
            PoolTask::PickPlace => &pick_place::PickPlace,
            PoolTask::SweepInto => &sweep_into::SweepInto,
            PoolTask::Basketball => &basketball::Basketball,
            PoolTask::PickOutOfHole => &pick_out_of_hole::PickOutOfHole,
            PoolTask::Hammer => &hammer::Hammer,
            PoolTask::PegInsertSide => &peg_insert_side::PegInsertSide,
            PoolTask::DrawerClose => &drawer_close::DrawerClose,
            PoolTask::ButtonPress => &button_press::ButtonPress,
            PoolTask::DoorClose => &door_close::DoorClose,
            PoolTask::PlateSlide => &plate_slide::PlateSlide,
            PoolTask::PlateSlideSide => &plate_slide_side::PlateSlideSide,
            PoolTask::HandlePressSide => &handle_press_side::HandlePressSide,
            PoolTask::HandlePull => &handle_pull::HandlePull,
            PoolTask::WindowOpen => &window_open::WindowOpen,
            PoolTask::DialTurn => &dial_turn::DialTurn,
            PoolTask::FaucetOpen => &faucet_open::FaucetOpen,
        }
    }

    /// The name in ids.
    pub fn name(self) -> &'static str {
        self.task().names().name
    }

    /// The registered id.
    pub fn id(self) -> &'static str {
        self.task().names().id
    }

    /// The Meta-World task this one re-makes.
    pub fn metaworld_name(self) -> &'static str {
        self.task().names().metaworld
    }

    /// Meta-World's `hand_init_pos`.
    pub fn hand_init(self) -> Vector {
        self.task().hand_init()
    }

    /// Whether the task's object is free (not on a joint).
    pub fn has_free_object(self) -> bool {
        self.task().free_object().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factorworld::parts::{TABLE_DEFAULT, table};

    fn scene_for(kind: TaskKind) -> (Scene, Fixture) {
        let (lo, hi) = kind.hand_bounds();
        let mut s = Scene::new(table(TABLE_DEFAULT), lo, hi, kind.hand_init());
        let f = kind.build(&mut s, Vector::ZERO);
        (s, f)
    }

    #[test]
    fn fixtures_start_unsolved_and_stay_put() {
        for kind in TaskKind::ALL {
            let (mut s, f) = scene_for(kind);
            let (p0, _) = kind.reference(&f, &s);
            assert!(!kind.evaluate(&f, &s).success, "{kind:?} starts solved");
            s.settle(20);
            let (p1, _) = kind.reference(&f, &s);
            assert!(p0.distance(p1) < 2e-3, "{kind:?} drifted {p0:?} -> {p1:?}");
            assert!(s.is_finite());
        }
    }

    #[test]
    fn lock_joint_angle_convention() {
        // The locked lever points down: its tip is one radius under the pivot.
        let (s, f) = scene_for(TaskKind::DoorUnlock);
        let (tip, _) = TaskKind::DoorUnlock.reference(&f, &s);
        let pivot = f.origin + door_lock::LOCK_PIVOT;
        assert!(
            (tip - pivot - Vector::new(0.0, 0.0, -door_lock::LOCK_RADIUS)).length() < 1e-4,
            "{tip:?}"
        );
    }

    #[test]
    fn pool_fixtures_start_unsolved_and_stay_put() {
        for p in PoolTask::ALL {
            let kind = TaskKind::Pool(p);
            let (mut s, f) = scene_for(kind);
            let (p0, _) = kind.reference(&f, &s);
            assert!(!kind.evaluate(&f, &s).success, "{p:?} starts solved");
            s.settle(20);
            let (p1, _) = kind.reference(&f, &s);
            assert!(p0.distance(p1) < 3e-3, "{p:?} drifted {p0:?} -> {p1:?}");
            assert!(s.is_finite());
        }
    }

    #[test]
    fn names_and_ids_are_unique_and_consistent() {
        let kinds: Vec<TaskKind> = TaskKind::ALL
            .into_iter()
            .chain(PoolTask::ALL.into_iter().map(TaskKind::Pool))
            .collect();
        let ids: std::collections::HashSet<_> = kinds.iter().map(|k| k.id()).collect();
        assert_eq!(ids.len(), 25);
        for k in kinds {
            assert_eq!(k.id(), format!("MPG-{}-v0", k.name()));
        }
    }
}
