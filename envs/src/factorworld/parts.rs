//! FactorWorld's pieces on the shared rig: Meta-World's table, the camera, the fixture
//! colours and the small builders every task's fixtures are made of.

use rapier3d::prelude::*;

use crate::sim::{Camera, Table};

/// Table top half-extents in x and y (Meta-World's table, centred at (0, 0.6)).
pub const TABLE_HALF_XY: [f32; 2] = [0.7, 0.4];
/// The table position with no table factor: the centre of its top surface.
pub const TABLE_DEFAULT: Vector = Vector::new(0.0, 0.6, 0.0);

/// Meta-World's table with its top centred at `top`.
pub fn table(top: Vector) -> Table {
    Table {
        top,
        half_xy: TABLE_HALF_XY,
    }
}

/// The camera renders are drawn from (fixed in the world, like Meta-World's `corner`
/// cameras).
pub const CAMERA: Camera = Camera {
    eye: Vector::new(0.62, 0.18, 0.55),
    look_at: Vector::new(0.0, 0.72, 0.12),
    fov_y: 0.85,
};

/// Depth of the slot between a handle bar and the face it is mounted on. The closed fingers
/// (4 cm deep in y) hook into it.
pub const SLOT: f32 = 0.06;
/// Half-thickness of handle bars.
pub const BAR_HALF: f32 = 0.008;
/// Radius of the puck on two slides (the plate-slide tasks).
pub const PUCK_RADIUS: f32 = 0.035;

/// Colours of the fixture parts (packed as [`crate::sim::rgb`] does).
pub mod colours {
    /// Static fixture parts (cases, doors, walls).
    pub const FIXTURE: u128 = 0xb4_b4_a8;
    /// The part the task is about (handle, lever, button, puck).
    pub const TARGET: u128 = 0xd2_3c_28;
    /// A second fixture colour for moving panels.
    pub const PANEL: u128 = 0x5a_82_b4;
    /// Flat goal markers on the table.
    pub const GOAL: u128 = 0x3c_b4_50;
}

/// A box collider of half-extents `h` at `at` (in its body's frame), friction 1.
pub fn cuboid(h: Vector, at: Vector, colour: u128) -> ColliderBuilder {
    ColliderBuilder::cuboid(h.x, h.y, h.z)
        .translation(at)
        .friction(1.0)
        .user_data(colour)
}

/// `joint` with a velocity motor of target 0 on `axis`: viscous damping, as MuJoCo's joint
/// `damping` attribute.
pub fn damped(axis: JointAxis, joint: GenericJointBuilder, damping: f32) -> GenericJointBuilder {
    joint
        .motor_model(axis, MotorModel::ForceBased)
        .motor_velocity(axis, 0.0, damping)
}
