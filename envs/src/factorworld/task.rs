//! What a FactorWorld task is: the [`TaskDef`] trait every file under [`super::tasks`]
//! implements, and the values that pass between a task and the env (the built [`Fixture`],
//! the [`Evaluation`], what the expert reads and asks for).

use rapier3d::prelude::*;

use crate::sim::Scene;

/// An axis-aligned box in world coordinates, as (min, max).
pub type Aabb3 = (Vector, Vector);

/// The moving part of a task and where it has to go.
#[derive(Debug, Clone)]
pub struct Fixture {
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

/// Where and how big a free object starts (the object factors' draw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectInit {
    /// Offset from the default place, in the table plane.
    pub offset: Vector,
    /// Turn about the vertical, radians.
    pub yaw: f32,
    /// Scale of the object's dimensions.
    pub scale: f32,
}

impl Default for ObjectInit {
    fn default() -> Self {
        ObjectInit {
            offset: Vector::ZERO,
            yaw: 0.0,
            scale: 1.0,
        }
    }
}

/// A task's names.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Names {
    /// The name in ids (`DrawerOpen`).
    pub name: &'static str,
    /// The registered id (`MPG-DrawerOpen-v0`).
    pub id: &'static str,
    /// The Meta-World task it re-makes (`drawer-open-v3`).
    pub metaworld: &'static str,
}

/// A task's free object, for the object factors: where it and its goal are before the
/// table offset, and how its start is drawn.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FreeObject {
    /// The object's default centre.
    pub start: Vector,
    /// The goal.
    pub goal: Vector,
    /// A start closer than this to the goal (in the table plane) is drawn again; `None`
    /// accepts any start (goals in the air, and the hammer's, which is the nail's end).
    pub min_start_to_goal: Option<f32>,
    /// Whether the start gets a random turn about the vertical.
    pub turns: bool,
}

/// What the success test reads: the scene, the built fixture, and the reference points
/// the observation shows (`obs[4:7]`, and `obs[11:14]` where there is a second object).
pub(crate) struct Probe<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The task's fixture.
    pub fixture: &'a Fixture,
    /// The reference point.
    pub reference: Vector,
    /// The second object's reference point, if any.
    pub second: Option<Vector>,
}

/// What an expert reads from the observation.
pub(crate) struct View {
    /// Hand position, `obs[0:3]`.
    pub hand: Vector,
    /// Gripper opening, `obs[3]`.
    pub opening: f32,
    /// The previous step's gripper opening, `obs[21]`.
    pub prev_opening: f32,
    /// The task's reference point, `obs[4:7]`.
    pub obj: Vector,
    /// Its orientation, `obs[7:11]`.
    pub rot: Rotation,
    /// The second object's position, `obs[11:14]` (zero where there is none).
    pub obj2: Vector,
    /// The table factor's offset: where the default fixture has moved.
    pub delta: Vector,
}

/// What one expert phase asks for: a hand waypoint and the gripper command.
pub(crate) struct Command {
    /// The hand waypoint.
    pub to: Vector,
    /// The gripper command, −1 open to +1 closed.
    pub grip: f32,
}

/// One FactorWorld task: its scene, its observation's reference point, its success test and
/// its scripted expert. The env and the expert reach every task through this trait.
pub(crate) trait TaskDef: Sync {
    /// The task's names.
    fn names(&self) -> Names;

    /// Meta-World's `hand_init_pos` (before the table and arm factors).
    fn hand_init(&self) -> Vector {
        Vector::new(0.0, 0.6, 0.2)
    }

    /// The free object, if the task has one (the object factors apply only then).
    fn free_object(&self) -> Option<FreeObject> {
        None
    }

    /// Whether a hand start `hand` (table offset `delta`) is acceptable; a start that
    /// would begin solved is drawn again.
    fn hand_start_ok(&self, _hand: Vector, _delta: Vector) -> bool {
        true
    }

    /// Build the task's parts into `scene`, shifted by the table offset `delta`, with the
    /// free object (if any) placed as `obj` says.
    fn build(&self, scene: &mut Scene, delta: Vector, obj: &ObjectInit) -> Fixture;

    /// The reference point (`obs[4:7]`) in the frame of the fixture's body.
    fn reference_point(&self) -> Vector {
        Vector::ZERO
    }

    /// The second object's reference point in its body's frame.
    fn second_point(&self) -> Vector {
        Vector::ZERO
    }

    /// The distance the success test thresholds, and its threshold (Meta-World's
    /// `evaluate_state`): success is `distance <= threshold`.
    fn distance(&self, p: &Probe) -> (f32, f32);

    /// The scripted expert's phase for what it sees.
    fn command(&self, v: &View) -> Command;
}
