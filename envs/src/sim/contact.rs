//! The world settings every rig scene shares: gravity, the control period, the solver's
//! substeps and the contact spring.
//!
//! These are the settings under which the gripper's grasp was tuned (`rapier-notes.md`); a
//! scene that changes them changes how firmly the fingers hold, so they are constants here
//! rather than options.

use rapier3d::prelude::*;

/// Control period: 80 Hz, as Meta-World (timestep 0.0025 s × frame_skip 5).
pub const CONTROL_DT: f32 = 1.0 / 80.0;
/// Physics pipeline steps per control step.
pub const PIPELINE_STEPS: usize = 1;
/// Solver iterations (TGS substeps) per pipeline step; see the [`super`] docs for the
/// trade-off.
pub const SOLVER_ITERATIONS: usize = 4;
/// Natural frequency of the contact spring, Hz. rapier's default of 30 Hz lets a 20 N finger
/// sink well into what it holds, because the spring's stiffness is relative to the light
/// finger's mass.
pub const CONTACT_SOFTNESS_HZ: f32 = 300.0;
/// Damping ratio of the contact spring (rapier's default).
pub const CONTACT_DAMPING_RATIO: f32 = 10.0;
/// Gravity along z (z is up), m/s².
pub const GRAVITY_Z: f32 = -9.81;

/// An empty world with the rig's gravity, timestep, substeps and contact spring.
pub fn world() -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, GRAVITY_Z);
    let ip = &mut world.integration_parameters;
    ip.dt = CONTROL_DT / PIPELINE_STEPS as f32;
    ip.num_solver_iterations = SOLVER_ITERATIONS;
    ip.contact_softness = SpringCoefficients::new(CONTACT_SOFTNESS_HZ, CONTACT_DAMPING_RATIO);
    world
}
