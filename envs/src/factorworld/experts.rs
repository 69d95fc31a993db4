//! The scripted phase experts: one [`FactorWorldExpert`] type that runs each task's phases
//! (its file's `command`, under [`super::tasks`]).
//!
//! Like Meta-World's policies they are stateless functions of the observation: they read the
//! hand (`obs[0:3]`), the task's reference point and orientation (`obs[4:11]`) and the table
//! position (`obs[39:42]`, which fixes where the fixture's goal is, as FactorWorld keeps the
//! fixture at its default place on the table). None reads privileged state. Each phase moves
//! the hand target with `p · (waypoint − hand)`, clipped to the action bounds, and Gaussian
//! noise of σ = 0.002 is added to every action component (FactorWorld's data collection).

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rapier3d::math::{Rotation, Vector};

use super::kind::TaskKind;
use super::obs::OBS_DIM;
use super::parts::TABLE_DEFAULT;
use super::task::View;
use crate::env::{Policy, Rng};
use crate::error::{EnvError, Result};

/// Action noise of FactorWorld's data collection (`1e-3 × 2`).
pub const EXPERT_NOISE: f32 = 0.002;
/// Proportional gain from waypoint error (m) to action.
const GAIN: f32 = 25.0;

/// The scripted expert of one FactorWorld task.
pub struct FactorWorldExpert {
    kind: TaskKind,
    noise: f32,
    rng: Rng,
}

impl FactorWorldExpert {
    /// The expert for `kind` with the data-collection noise.
    pub fn new(kind: TaskKind) -> Self {
        Self::with_noise(kind, EXPERT_NOISE)
    }

    /// The expert with Gaussian action noise of standard deviation `noise` (0 for none).
    pub fn with_noise(kind: TaskKind, noise: f32) -> Self {
        FactorWorldExpert {
            kind,
            noise,
            rng: Rng::seed_from_u64(0),
        }
    }
}

fn v3(o: &[f32], i: usize) -> Vector {
    Vector::new(o[i], o[i + 1], o[i + 2])
}

impl Policy for FactorWorldExpert {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != OBS_DIM {
            return Err(EnvError::Shape {
                what: "FactorWorld expert observation",
                expected: OBS_DIM,
                got: obs.len(),
            });
        }
        if action.len() != 4 {
            return Err(EnvError::Shape {
                what: "FactorWorld expert action",
                expected: 4,
                got: action.len(),
            });
        }
        if obs.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::InvalidValue(
                "observation holds a non-finite value".into(),
            ));
        }
        let q = Rotation::from_xyzw(obs[8], obs[9], obs[10], obs[7]).normalize();
        let view = View {
            hand: v3(obs, 0),
            opening: obs[3],
            prev_opening: obs[21],
            obj: v3(obs, 4),
            obj2: v3(obs, 11),
            rot: q,
            delta: v3(obs, 39) - TABLE_DEFAULT,
        };
        let c = self.kind.task().command(&view);
        let d = (c.to - view.hand) * GAIN;
        let raw = [d.x, d.y, d.z, c.grip];
        let normal = Normal::new(0.0f32, self.noise.max(0.0))
            .map_err(|e| EnvError::Expert(e.to_string()))?;
        for (a, r) in action.iter_mut().zip(raw) {
            let n = if self.noise > 0.0 {
                normal.sample(&mut self.rng)
            } else {
                0.0
            };
            *a = (r.clamp(-1.0, 1.0) + n).clamp(-1.0, 1.0);
        }
        Ok(())
    }
}
