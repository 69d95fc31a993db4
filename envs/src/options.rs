//! Options every environment accepts, as one serde struct.
//!
//! The same struct parses from JSON in every front door (C `options_json`, Python keyword
//! arguments, HTTP bodies, the CLI's `--options`), so an option means the same thing
//! everywhere. Unknown fields are rejected, and an option that does not apply to the chosen
//! family is an error rather than silently ignored.
//!
//! The JSON is flat (`{"horizon": 100, "success_radius": 2.0}`), so every field lives in
//! [`EnvOptions`]; what a field means and which values it takes belongs to its family. Each
//! family's `options` module checks and resolves the fields that concern it
//! (`maze::options`, `grid::options`, `factorworld::options`), and
//! [`EnvOptions::check_family`] rejects the fields of every other family from one table, so
//! a new family adds its fields and a table line here and its own `options` module, and
//! touches no other family.

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};
use crate::spec::Family;

pub use crate::factorworld::options::{FactorOptions, Placement, Split};

/// Options for [`crate::make`]. Every field has a default; `{}` is valid JSON for the defaults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// Episode length in steps; the family's horizon (see `suite.md`) when unset.
    pub horizon: Option<u32>,
    /// End the episode (`terminated = true`) on the first step that succeeds. Off by default
    /// for outside users, as Meta-World's gymnasium envs (which truncate only); the paper's
    /// envs end at success, so the trainer's family defaults for the paper's families
    /// (`mpg train`, `mpg experiment`) turn it on.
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

impl EnvOptions {
    /// Parse options from a JSON object; an empty string means the defaults.
    ///
    /// ```
    /// let o = mpg_envs::EnvOptions::from_json(r#"{"horizon": 100}"#).unwrap();
    /// assert_eq!(o.horizon, Some(100));
    /// assert!(mpg_envs::EnvOptions::from_json(r#"{"horizn": 100}"#).is_err());
    /// assert!(mpg_envs::EnvOptions::from_json("[100]").is_err());
    /// ```
    pub fn from_json(s: &str) -> Result<Self> {
        if s.trim().is_empty() {
            return Ok(Self::default());
        }
        crate::json::from_object_str(s).map_err(|e| EnvError::InvalidOptions(e.to_string()))
    }

    /// Options from an already parsed JSON value: an object, or `null` for the defaults.
    /// Every other value (`[3]` among them) is an error, as in [`EnvOptions::from_json`].
    ///
    /// ```
    /// use serde_json::json;
    /// let o = mpg_envs::EnvOptions::from_value(json!({"horizon": 100})).unwrap();
    /// assert_eq!(o.horizon, Some(100));
    /// assert!(mpg_envs::EnvOptions::from_value(json!([100])).is_err());
    /// ```
    pub fn from_value(v: serde_json::Value) -> Result<Self> {
        if v.is_null() {
            return Ok(Self::default());
        }
        crate::json::from_object_value(v).map_err(|e| EnvError::InvalidOptions(e.to_string()))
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

    /// The family-specific fields, in field order: name, owning family, whether it is set.
    /// The order is the order in which [`EnvOptions::check_family`] reports them.
    fn family_fields(&self) -> [(&'static str, Family, bool); 3] {
        [
            (
                "observe_goal",
                Family::FactorWorld,
                self.observe_goal.is_some(),
            ),
            ("factors", Family::FactorWorld, self.factors.is_some()),
            (
                "success_radius",
                Family::Maze2D,
                self.success_radius.is_some(),
            ),
        ]
    }

    /// Reject every set option that belongs to a family other than `family`: an option that
    /// does not apply is an error, never silently ignored.
    pub(crate) fn check_family(&self, family: Family) -> Result<()> {
        match self
            .family_fields()
            .into_iter()
            .find(|&(_, owner, set)| set && owner != family)
        {
            Some((name, _, _)) => Err(EnvError::InvalidOptions(format!(
                "option `{name}` does not apply to {} environments",
                family.name()
            ))),
            None => Ok(()),
        }
    }
}
