//! Options every environment accepts, as one serde struct.
//!
//! The same struct parses from JSON in every front door (C `options_json`, Python keyword
//! arguments, HTTP bodies, the CLI's `--options`), so an option means the same thing
//! everywhere. Unknown fields are rejected, and an option that does not apply to the chosen
//! family is an error rather than silently ignored.

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};

/// Options for [`crate::make`]. Every field has a default; `{}` is valid JSON for the defaults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// Episode length in steps; the family's horizon (see `suite.md`) when unset.
    pub horizon: Option<u32>,
    /// End the episode (`terminated = true`) on the first step that succeeds. Off by default,
    /// as in the suite: the policy must learn to stay at the goal.
    pub terminate_on_success: bool,
    /// FactorWorld only: whether the goal position appears in `obs[36:39]` (zeros otherwise).
    /// The paper hides it, so the default is `false`.
    pub observe_goal: Option<bool>,
    /// FactorWorld only: the factors of variation.
    pub factors: Option<FactorOptions>,
    /// Maze2D only: the distance to the target ball within which a step succeeds. Unset is
    /// the suite's 0.5 (Farama's D4RL); the SPiRL/SkiLD maze the paper's Maze2D comes from
    /// counts 2.0.
    pub success_radius: Option<f32>,
}

/// FactorWorld's factors of variation. Each is on by default for the target tasks and can be
/// switched off one by one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FactorOptions {
    /// Randomise the hand's start position.
    pub arm_pos: bool,
    /// Randomise the table position (moves the whole scene and workspace).
    pub table_pos: bool,
    /// Randomise the position of free objects. Unset means "on where the task has a free
    /// object"; `true` on a task whose objects are all on joints is an error.
    pub object_pos: Option<bool>,
    /// Randomise the size of free objects. Unset means off; `true` on a task without a free
    /// object is an error.
    pub object_size: Option<bool>,
    /// Number of distractor objects on the table (at most 8).
    pub distractors: u32,
    /// Which shape set the distractors are drawn from; train and eval are disjoint.
    pub distractor_split: Split,
}

impl Default for FactorOptions {
    fn default() -> Self {
        FactorOptions {
            arm_pos: true,
            table_pos: true,
            object_pos: None,
            object_size: None,
            distractors: 2,
            distractor_split: Split::Train,
        }
    }
}

/// A train/eval split of a discrete factor.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// The training set.
    #[default]
    Train,
    /// The held-out evaluation set.
    Eval,
}

impl EnvOptions {
    /// Parse options from a JSON object; an empty string means the defaults.
    ///
    /// ```
    /// let o = mpg_envs::EnvOptions::from_json(r#"{"horizon": 100}"#).unwrap();
    /// assert_eq!(o.horizon, Some(100));
    /// assert!(mpg_envs::EnvOptions::from_json(r#"{"horizn": 100}"#).is_err());
    /// ```
    pub fn from_json(s: &str) -> Result<Self> {
        if s.trim().is_empty() {
            return Ok(Self::default());
        }
        serde_json::from_str(s).map_err(|e| EnvError::InvalidOptions(e.to_string()))
    }

    /// The options as a JSON value (for dataset metadata and HTTP responses).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// The horizon to use, checking a user-given one is sensible.
    pub(crate) fn horizon_or(&self, default: u32) -> Result<u32> {
        match self.horizon {
            None => Ok(default),
            Some(0) => Err(EnvError::InvalidOptions(
                "horizon must be at least 1".into(),
            )),
            Some(h) if h > 1_000_000 => Err(EnvError::InvalidOptions(format!(
                "horizon {h} is larger than the limit of 1000000"
            ))),
            Some(h) => Ok(h),
        }
    }

    /// The success radius to use (Maze2D), checking a user-given one is sensible.
    pub(crate) fn success_radius_or(&self, default: f32) -> Result<f32> {
        match self.success_radius {
            None => Ok(default),
            Some(r) if r.is_finite() && r > 0.0 && r <= 64.0 => Ok(r),
            Some(r) => Err(EnvError::InvalidOptions(format!(
                "success_radius must be in (0, 64], got {r}"
            ))),
        }
    }

    /// Reject the Maze2D-only options for a family that has none of them.
    pub(crate) fn reject_maze_fields(&self, family: &str) -> Result<()> {
        if self.success_radius.is_some() {
            return Err(EnvError::InvalidOptions(format!(
                "option `success_radius` does not apply to {family} environments"
            )));
        }
        Ok(())
    }

    /// Reject the FactorWorld-only options for a family that has none of them.
    pub(crate) fn reject_factorworld_fields(&self, family: &str) -> Result<()> {
        if self.observe_goal.is_some() {
            return Err(EnvError::InvalidOptions(format!(
                "option `observe_goal` does not apply to {family} environments"
            )));
        }
        if self.factors.is_some() {
            return Err(EnvError::InvalidOptions(format!(
                "option `factors` does not apply to {family} environments"
            )));
        }
        Ok(())
    }
}
