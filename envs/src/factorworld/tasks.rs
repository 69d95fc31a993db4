//! The seven target tasks: their fixtures (rapier bodies and joints), reference points, goals
//! and success checks.
//!
//! Positions are written in Meta-World's world frame (table top centre at (0, 0.6, 0)) and
//! shifted by the table factor's offset, so every fixture and goal moves with the table.

use std::f32::consts::{FRAC_PI_2, PI};

use rapier3d::prelude::*;

use super::pool::{self, ObjectInit, PoolTask};
use super::scene::{Scene, colours};

/// Depth of the slot between a handle bar and the face it is mounted on. The closed fingers
/// (4 cm deep in y) hook into it.
pub const SLOT: f32 = 0.06;
/// Half-thickness of handle bars.
pub const BAR_HALF: f32 = 0.008;

/// Drawer handle relative to the drawer base (the drawer's origin when closed).
pub const DRAWER_HANDLE: Vector = Vector::new(0.0, -0.1 - SLOT - BAR_HALF, 0.09);
/// How far the drawer slides out (its joint limit) and how far the goal is.
pub const DRAWER_TRAVEL: f32 = 0.2;
/// Lock lever pivot relative to the door position.
pub const LOCK_PIVOT: Vector = Vector::new(-0.05, -0.065, 0.05);
/// Distance from the lock pivot to the lock's reference point (its tip).
pub const LOCK_RADIUS: f32 = 0.1;
/// Door-open hinge relative to the door position.
pub const DOOR_HINGE: Vector = Vector::new(-0.3, 0.0, 0.0);
/// Door-open handle relative to the hinge, in the door's frame. It sits near the door's top
/// edge so that the palm, hooked into its slot, passes over the door as it swings (the palm
/// keeps its world orientation and would otherwise strike the panel past ~15°).
pub const DOOR_HANDLE: Vector = Vector::new(0.24, -0.015 - SLOT - BAR_HALF, 0.115);
/// Lever pivot height above the lever base.
pub const LEVER_PIVOT: Vector = Vector::new(0.0, 0.0, 0.25);
/// Lever length, pivot to tip (Meta-World's `LEVER_RADIUS`).
pub const LEVER_RADIUS: f32 = 0.2;
/// Button face at rest relative to the button box position.
pub const BUTTON_FACE: Vector = Vector::new(0.0, -0.07, 0.0);
/// Button travel (its joint limit).
pub const BUTTON_TRAVEL: f32 = 0.06;
/// Puck radius (plate-slide-back).
pub const PUCK_RADIUS: f32 = 0.035;

/// The seven target tasks of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskKind {
    /// Pull a drawer open by its handle.
    DrawerOpen,
    /// Push a lock lever on a door down.
    DoorLock,
    /// Push a lowered lock lever back up, sideways.
    DoorUnlock,
    /// Drag a puck on a slide back towards the robot.
    PlateSlideBack,
    /// Pull a hinged door open by its handle.
    DoorOpen,
    /// Lift a lever from horizontal to vertical.
    LeverPull,
    /// Press a button that sits behind a wall.
    ButtonPressWall,
    /// One of the multi-task pool's tasks ([`pool`]).
    Pool(PoolTask),
}

impl TaskKind {
    /// Every target task, in the paper's order.
    pub const ALL: [TaskKind; 7] = [
        TaskKind::DrawerOpen,
        TaskKind::DoorLock,
        TaskKind::DoorUnlock,
        TaskKind::PlateSlideBack,
        TaskKind::DoorOpen,
        TaskKind::LeverPull,
        TaskKind::ButtonPressWall,
    ];

    /// The task's name in ids (`DrawerOpen`).
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::DrawerOpen => "DrawerOpen",
            TaskKind::DoorLock => "DoorLock",
            TaskKind::DoorUnlock => "DoorUnlock",
            TaskKind::PlateSlideBack => "PlateSlideBack",
            TaskKind::DoorOpen => "DoorOpen",
            TaskKind::LeverPull => "LeverPull",
            TaskKind::ButtonPressWall => "ButtonPressWall",
            TaskKind::Pool(p) => p.name(),
        }
    }

    /// The registered id.
    pub fn id(self) -> &'static str {
        match self {
            TaskKind::DrawerOpen => "MPG-DrawerOpen-v0",
            TaskKind::DoorLock => "MPG-DoorLock-v0",
            TaskKind::DoorUnlock => "MPG-DoorUnlock-v0",
            TaskKind::PlateSlideBack => "MPG-PlateSlideBack-v0",
            TaskKind::DoorOpen => "MPG-DoorOpen-v0",
            TaskKind::LeverPull => "MPG-LeverPull-v0",
            TaskKind::ButtonPressWall => "MPG-ButtonPressWall-v0",
            TaskKind::Pool(p) => p.id(),
        }
    }

    /// The Meta-World task this one re-makes.
    pub fn metaworld_name(self) -> &'static str {
        match self {
            TaskKind::DrawerOpen => "drawer-open-v3",
            TaskKind::DoorLock => "door-lock-v3",
            TaskKind::DoorUnlock => "door-unlock-v3",
            TaskKind::PlateSlideBack => "plate-slide-back-v3",
            TaskKind::DoorOpen => "door-open-v3",
            TaskKind::LeverPull => "lever-pull-v3",
            TaskKind::ButtonPressWall => "button-press-wall-v3",
            TaskKind::Pool(p) => p.metaworld_name(),
        }
    }

    /// Meta-World's `hand_init_pos` (before the table and arm factors).
    pub fn hand_init(self) -> Vector {
        match self {
            TaskKind::LeverPull | TaskKind::ButtonPressWall => Vector::new(0.0, 0.4, 0.2),
            TaskKind::Pool(p) => p.hand_init(),
            _ => Vector::new(0.0, 0.6, 0.2),
        }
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
        matches!(self, TaskKind::Pool(p) if p.has_free_object())
    }

    /// Build the task's fixtures into `scene`, shifted by the table offset `delta`, with any
    /// free object at its default place and size.
    pub fn build(self, scene: &mut Scene, delta: Vector) -> Fixture {
        self.build_with(scene, delta, &ObjectInit::default())
    }

    /// Build the task's fixtures, with the free object (if any) placed as `obj` says.
    pub fn build_with(self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture {
        match self {
            TaskKind::Pool(p) => pool::build(p, scene, delta, obj),
            TaskKind::DrawerOpen => build_drawer(scene, delta, 0.0),
            TaskKind::DoorLock => build_lock(scene, delta, false),
            TaskKind::DoorUnlock => build_lock(scene, delta, true),
            TaskKind::PlateSlideBack => build_puck(scene, delta),
            TaskKind::DoorOpen => build_door(scene, delta, 0.0),
            TaskKind::LeverPull => build_lever(scene, delta),
            TaskKind::ButtonPressWall => build_button(scene, delta, true),
        }
    }
}

/// An axis-aligned box in world coordinates, as (min, max).
pub type Aabb3 = (Vector, Vector);

/// The moving part of a task and where it has to go.
#[derive(Debug, Clone)]
pub struct Fixture {
    /// Which task.
    pub kind: TaskKind,
    /// The body whose reference point is `obs[4:7]`.
    pub body: RigidBodyHandle,
    /// The fixture's anchor (drawer base, door position, ...), world frame.
    pub origin: Vector,
    /// The goal (`obs[36:39]` when observed).
    pub goal: Vector,
    /// A second moving body whose pose fills Meta-World's second object slot (`obs[11:18]`;
    /// Hammer's nail), if the task has one.
    pub second: Option<RigidBodyHandle>,
    /// Regions kept free of distractors: where the fixture moves and the hand works.
    pub keepout: Vec<Aabb3>,
}

/// What a task reports after a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Evaluation {
    /// The success criterion of `factorworld.md` §2.
    pub success: bool,
    /// The distance the success criterion thresholds (metres, or radians for the lever).
    pub obj_to_target: f32,
}

impl Fixture {
    /// The reference point (`obs[4:7]`) and the body's orientation as (w, x, y, z).
    pub fn reference(&self, scene: &Scene) -> (Vector, [f32; 4]) {
        let pose = scene.pose(self.body);
        let q = pose.rotation;
        let quat = [q.w, q.x, q.y, q.z];
        let local = match self.kind {
            TaskKind::Pool(p) => return pool::reference(p, self, scene),
            TaskKind::DrawerOpen => DRAWER_HANDLE,
            TaskKind::DoorLock | TaskKind::DoorUnlock => Vector::new(LOCK_RADIUS, 0.0, 0.0),
            TaskKind::PlateSlideBack | TaskKind::ButtonPressWall => Vector::ZERO,
            TaskKind::DoorOpen => DOOR_HANDLE,
            TaskKind::LeverPull => Vector::new(0.0, -LEVER_RADIUS, 0.0),
        };
        (pose.transform_point(local), quat)
    }

    /// The second object's reference point and orientation (w, x, y, z), if any.
    pub fn second_reference(&self, scene: &Scene) -> Option<(Vector, [f32; 4])> {
        match self.kind {
            TaskKind::Pool(p) => pool::second_reference(p, self, scene),
            _ => None,
        }
    }

    /// The success check, exactly as Meta-World's `evaluate_state` (several use one axis).
    pub fn evaluate(&self, scene: &Scene) -> Evaluation {
        let (p, _) = self.reference(scene);
        let g = self.goal;
        let (d, thr) = match self.kind {
            TaskKind::Pool(p) => pool::distance(p, self, scene),
            TaskKind::DrawerOpen => (p.distance(g), 0.03),
            TaskKind::DoorLock => ((g.z - p.z).abs(), 0.02),
            TaskKind::DoorUnlock => ((g.x - p.x).abs(), 0.02),
            TaskKind::PlateSlideBack => (p.distance(g), 0.07),
            TaskKind::DoorOpen => ((p.x - g.x).abs(), 0.08),
            TaskKind::LeverPull => ((lever_angle(scene, self.body) - FRAC_PI_2).abs(), PI / 24.0),
            TaskKind::ButtonPressWall => ((g.y - p.y).abs(), 0.03),
        };
        Evaluation {
            success: d <= thr,
            obj_to_target: d,
        }
    }
}

/// The lever's lift angle: 0 horizontal (pointing at the robot), π/2 vertical.
pub fn lever_angle(scene: &Scene, body: RigidBodyHandle) -> f32 {
    let arm = scene.pose(body).rotation * Vector::new(0.0, -1.0, 0.0);
    arm.z.atan2(-arm.y)
}

pub(super) fn cuboid(h: Vector, at: Vector, colour: u128) -> ColliderBuilder {
    ColliderBuilder::cuboid(h.x, h.y, h.z)
        .translation(at)
        .friction(1.0)
        .user_data(colour)
}

pub(super) fn damped(
    axis: JointAxis,
    joint: GenericJointBuilder,
    damping: f32,
) -> GenericJointBuilder {
    joint
        .motor_model(axis, MotorModel::ForceBased)
        .motor_velocity(axis, 0.0, damping)
}

/// The drawer, pulled out by `open` metres (0 closed).
pub(super) fn build_drawer(scene: &mut Scene, delta: Vector, open: f32) -> Fixture {
    let b = Vector::new(0.0, 0.9, 0.0) + delta;
    scene.add_static(cuboid(
        Vector::new(0.11, 0.0875, 0.07),
        b + Vector::new(0.0, -0.0075, 0.07),
        colours::FIXTURE,
    ));
    let hy = DRAWER_HANDLE.y;
    let post_y = -0.1 - SLOT * 0.5;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(b - Vector::new(0.0, open, 0.0)),
        vec![
            cuboid(
                Vector::new(0.1, 0.09, 0.04),
                Vector::new(0.0, -0.01, 0.05),
                colours::PANEL,
            )
            .mass(0.3),
            cuboid(
                Vector::new(0.1, 0.005, 0.06),
                Vector::new(0.0, -0.095, 0.07),
                colours::PANEL,
            )
            .mass(0.1),
            cuboid(
                Vector::new(0.066, BAR_HALF, BAR_HALF),
                Vector::new(0.0, hy, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.02),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(-0.058, post_y, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(0.058, post_y, DRAWER_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
        ],
    );
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            b,
            Rotation::from_rotation_arc(Vector::X, -Vector::Y),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            -Vector::Y,
        )))
        .limits(JointAxis::LinX, [0.0, DRAWER_TRAVEL])
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 2.0).build());
    Fixture {
        kind: TaskKind::DrawerOpen,
        body,
        origin: b,
        goal: b + DRAWER_HANDLE + Vector::new(0.0, -DRAWER_TRAVEL, 0.0),
        second: None,
        keepout: vec![(
            b + Vector::new(-0.2, -0.45, -0.1),
            b + Vector::new(0.2, 0.1, 0.4),
        )],
    }
}

fn build_lock(scene: &mut Scene, delta: Vector, locked: bool) -> Fixture {
    let d = Vector::new(0.0, 0.85, 0.15) + delta;
    scene.add_static(cuboid(Vector::new(0.15, 0.02, 0.13), d, colours::PANEL));
    let pivot = d + LOCK_PIVOT;
    // The axle from the door face to the lever; parry's cylinders run along y already.
    scene.add_static(
        ColliderBuilder::cylinder(0.0175, 0.01)
            .translation(Vector::new(pivot.x, d.y - 0.02 - 0.0175, pivot.z))
            .user_data(colours::FIXTURE),
    );
    let q0 = if locked { FRAC_PI_2 } else { 0.0 };
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(pivot)
            .rotation(Vector::new(0.0, q0, 0.0))
            // A real lock has a detent; without gravity the lever stays where it is pushed.
            .gravity_scale(0.0),
        vec![
            cuboid(
                Vector::new(0.06, 0.01, 0.012),
                Vector::new(0.05, 0.0, 0.0),
                colours::TARGET,
            )
            .mass(0.05),
        ],
    );
    let joint = RevoluteJointBuilder::new(Vector::Y)
        .local_anchor1(pivot)
        .local_anchor2(Vector::ZERO)
        .limits([0.0, FRAC_PI_2])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.05)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    let goal = if locked {
        pivot + Vector::new(LOCK_RADIUS, -0.04, 0.0)
    } else {
        pivot + Vector::new(0.0, -0.04, -LOCK_RADIUS)
    };
    Fixture {
        kind: if locked {
            TaskKind::DoorUnlock
        } else {
            TaskKind::DoorLock
        },
        body,
        origin: d,
        goal,
        second: None,
        keepout: vec![(
            d + Vector::new(-0.25, -0.3, -0.2),
            d + Vector::new(0.25, 0.1, 0.3),
        )],
    }
}

fn build_puck(scene: &mut Scene, delta: Vector) -> Fixture {
    let start = Vector::new(0.0, 0.85, 0.015) + delta;
    let goal = Vector::new(0.0, 0.6, 0.015) + delta;
    let mut f = build_slide_puck(scene, start, goal, [-0.2, 0.2], [-0.3, 0.05], delta.z);
    f.keepout = vec![(
        start + Vector::new(-0.12, -0.36, -0.1),
        start + Vector::new(0.12, 0.12, 0.3),
    )];
    f
}

/// A puck on Meta-World's two slides at `start`, travelling `lim_x` and `lim_y` from there,
/// with a flat goal marker at `goal` on the table top at height `top`.
pub(super) fn build_slide_puck(
    scene: &mut Scene,
    start: Vector,
    goal: Vector,
    lim_x: [f32; 2],
    lim_y: [f32; 2],
    top: f32,
) -> Fixture {
    // A flat goal marker, flush with the table top.
    scene.add_decoration(
        ColliderBuilder::cylinder(0.0005, 0.05)
            .translation(Vector::new(goal.x, goal.y, top + 0.0005))
            .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
            .user_data(0x3c_b4_50),
    );
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(start),
        vec![
            ColliderBuilder::cylinder(0.013, PUCK_RADIUS)
                .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
                .friction(1.0)
                .mass(0.2)
                .user_data(colours::TARGET),
        ],
    );
    // Meta-World's two slides: the puck moves in the table plane only, without rotating.
    let joint = GenericJointBuilder::new(
        JointAxesMask::LIN_Z | JointAxesMask::ANG_X | JointAxesMask::ANG_Y | JointAxesMask::ANG_Z,
    )
    .local_anchor1(start)
    .local_anchor2(Vector::ZERO)
    .limits(JointAxis::LinX, lim_x)
    .limits(JointAxis::LinY, lim_y)
    .contacts_enabled(false);
    let joint = damped(JointAxis::LinY, damped(JointAxis::LinX, joint, 1.0), 1.0);
    scene.attach(body, joint.build());
    Fixture {
        kind: TaskKind::PlateSlideBack,
        body,
        origin: start,
        goal,
        second: None,
        keepout: Vec::new(),
    }
}

/// The door, swung to `angle` (0 closed, negative open).
pub(super) fn build_door(scene: &mut Scene, delta: Vector, angle: f32) -> Fixture {
    let d = Vector::new(0.1, 0.95, 0.15) + delta;
    let hinge = d + DOOR_HINGE;
    scene.add_static(
        ColliderBuilder::cylinder(0.14, 0.015)
            .translation(hinge + Vector::new(-0.02, 0.0, 0.0))
            .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
            .user_data(colours::FIXTURE),
    );
    let post_y = -0.015 - SLOT * 0.5;
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic()
            .translation(hinge)
            .rotation(Vector::new(0.0, 0.0, angle)),
        vec![
            cuboid(
                Vector::new(0.15, 0.015, 0.13),
                Vector::new(0.15, 0.0, 0.0),
                colours::PANEL,
            )
            .mass(1.0),
            cuboid(
                Vector::new(0.066, BAR_HALF, BAR_HALF),
                DOOR_HANDLE,
                colours::TARGET,
            )
            .mass(0.02),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(DOOR_HANDLE.x - 0.058, post_y, DOOR_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
            cuboid(
                Vector::new(BAR_HALF, SLOT * 0.5, BAR_HALF),
                Vector::new(DOOR_HANDLE.x + 0.058, post_y, DOOR_HANDLE.z),
                colours::TARGET,
            )
            .mass(0.01),
        ],
    );
    let joint = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor1(hinge)
        .local_anchor2(Vector::ZERO)
        .limits([-2.0, 0.0])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 0.5)
        .contacts_enabled(false);
    scene.attach(body, joint.build());
    Fixture {
        kind: TaskKind::DoorOpen,
        body,
        origin: d,
        goal: d + Vector::new(-0.3, -0.45, 0.0),
        second: None,
        keepout: vec![(
            hinge + Vector::new(-0.12, -0.45, -0.2),
            hinge + Vector::new(0.42, 0.06, 0.3),
        )],
    }
}

fn build_lever(scene: &mut Scene, delta: Vector) -> Fixture {
    let b = Vector::new(0.0, 0.7, 0.0) + delta;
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
        kind: TaskKind::LeverPull,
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

/// The button box, with the wall in front of it when `wall`.
pub(super) fn build_button(scene: &mut Scene, delta: Vector, wall: bool) -> Fixture {
    let c = Vector::new(0.0, 0.9, 0.115) + delta;
    let face = c + BUTTON_FACE;
    scene.add_static(cuboid(
        Vector::new(0.06, 0.04, 0.06),
        c + Vector::new(0.0, 0.04, 0.0),
        colours::FIXTURE,
    ));
    if wall {
        // The wall between the hand and the button, 0.2 high.
        scene.add_static(cuboid(
            Vector::new(0.12, 0.01, 0.1),
            Vector::new(c.x, face.y - 0.1, delta.z + 0.1),
            colours::PANEL,
        ));
    }
    let (body, _) = scene.add_dynamic(
        RigidBodyBuilder::dynamic().translation(face),
        vec![
            ColliderBuilder::cylinder(0.035, 0.02)
                .translation(Vector::new(0.0, 0.035, 0.0))
                .friction(1.0)
                .mass(0.05)
                .user_data(colours::TARGET),
        ],
    );
    let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
        .local_frame1(Pose::from_parts(
            face,
            Rotation::from_rotation_arc(Vector::X, Vector::Y),
        ))
        .local_frame2(Pose::from_rotation(Rotation::from_rotation_arc(
            Vector::X,
            Vector::Y,
        )))
        .limits(JointAxis::LinX, [0.0, BUTTON_TRAVEL])
        .contacts_enabled(false);
    scene.attach(body, damped(JointAxis::LinX, joint, 1.0).build());
    Fixture {
        kind: TaskKind::ButtonPressWall,
        body,
        origin: c,
        goal: face + Vector::new(0.0, BUTTON_TRAVEL, 0.0),
        second: None,
        keepout: vec![(
            c + Vector::new(-0.2, -0.3, -0.2),
            c + Vector::new(0.2, 0.1, 0.3),
        )],
    }
}

#[cfg(test)]
mod tests {
    use super::super::scene::TABLE_DEFAULT;
    use super::*;

    fn scene_for(kind: TaskKind) -> (Scene, Fixture) {
        let (lo, hi) = kind.hand_bounds();
        let mut s = Scene::new(TABLE_DEFAULT, lo, hi, kind.hand_init());
        let f = kind.build(&mut s, Vector::ZERO);
        (s, f)
    }

    #[test]
    fn fixtures_start_unsolved_and_stay_put() {
        for kind in TaskKind::ALL {
            let (mut s, f) = scene_for(kind);
            let (p0, _) = f.reference(&s);
            assert!(!f.evaluate(&s).success, "{kind:?} starts solved");
            s.settle(20);
            let (p1, _) = f.reference(&s);
            assert!(p0.distance(p1) < 2e-3, "{kind:?} drifted {p0:?} -> {p1:?}");
            assert!(s.is_finite());
        }
    }

    #[test]
    fn lock_joint_angle_convention() {
        // The locked lever points down: its tip is one radius under the pivot.
        let (s, f) = scene_for(TaskKind::DoorUnlock);
        let (tip, _) = f.reference(&s);
        let pivot = f.origin + LOCK_PIVOT;
        assert!(
            (tip - pivot - Vector::new(0.0, 0.0, -LOCK_RADIUS)).length() < 1e-4,
            "{tip:?}"
        );
    }
}
