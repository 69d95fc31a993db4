//! Observation and action spaces.

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};

/// A space, in the gymnasium sense. Every bound is finite: the checkers of gymnasium and
/// stable-baselines3 warn on infinite bounds, and a learner normalising inputs needs them.
///
/// Actions of every space travel as `f32` slices so that one buffer layout serves the VecEnv,
/// the C ABI and numpy; a [`Space::Discrete`] action is one float holding an integer in
/// `0..n`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Space {
    /// A box of `f32` values, flat, with per-element bounds.
    Box {
        /// Lower bound per element.
        low: Vec<f32>,
        /// Upper bound per element.
        high: Vec<f32>,
    },
    /// One of `n` choices, `0..n`.
    Discrete {
        /// Number of choices.
        n: u32,
    },
}

impl Space {
    /// A box with the same bounds on every element.
    pub fn uniform_box(dim: usize, low: f32, high: f32) -> Self {
        Space::Box {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    /// The number of `f32` values a sample of this space occupies in a flat buffer.
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Box { low, .. } => low.len(),
            Space::Discrete { .. } => 1,
        }
    }

    /// Whether this is a discrete space.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }

    /// Check that `x` is a valid action of this space: right length, finite, and for a discrete
    /// space an integer in range. Box actions outside the bounds are allowed (they are clipped,
    /// as gymnasium's and Meta-World's envs do); non-finite values are not.
    pub fn validate_action(&self, x: &[f32]) -> Result<()> {
        let dim = self.flat_dim();
        if x.len() != dim {
            return Err(EnvError::Shape {
                what: "action",
                expected: dim,
                got: x.len(),
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(EnvError::InvalidValue(format!(
                "action[{i}] is {} (actions must be finite)",
                x[i]
            )));
        }
        if let Space::Discrete { n } = self {
            let a = x[0];
            if a.fract() != 0.0 || a < 0.0 || a >= *n as f32 {
                return Err(EnvError::InvalidValue(format!(
                    "discrete action must be an integer in 0..{n}, got {a}"
                )));
            }
        }
        Ok(())
    }

    /// Whether `x` lies in the space (bounds inclusive).
    pub fn contains(&self, x: &[f32]) -> bool {
        match self {
            Space::Box { low, high } => {
                x.len() == low.len()
                    && x.iter()
                        .zip(low.iter().zip(high))
                        .all(|(v, (l, h))| v.is_finite() && v >= l && v <= h)
            }
            Space::Discrete { n } => {
                x.len() == 1 && x[0].fract() == 0.0 && x[0] >= 0.0 && x[0] < *n as f32
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_actions_are_checked() {
        let s = Space::Discrete { n: 4 };
        assert!(s.validate_action(&[3.0]).is_ok());
        assert!(s.validate_action(&[4.0]).is_err());
        assert!(s.validate_action(&[1.5]).is_err());
        assert!(s.validate_action(&[-1.0]).is_err());
        assert!(s.validate_action(&[0.0, 1.0]).is_err());
    }

    #[test]
    fn box_rejects_nan_but_not_out_of_bounds() {
        let s = Space::uniform_box(2, -1.0, 1.0);
        assert!(s.validate_action(&[5.0, -3.0]).is_ok());
        assert!(s.validate_action(&[f32::NAN, 0.0]).is_err());
        assert!(s.validate_action(&[0.0, f32::INFINITY]).is_err());
        assert!(!s.contains(&[5.0, 0.0]));
        assert!(s.contains(&[1.0, -1.0]));
    }
}
