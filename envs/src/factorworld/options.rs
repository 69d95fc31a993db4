//! FactorWorld's options: the factors of variation a user may switch, and the check of the
//! family's fields in [`EnvOptions`].
//!
//! The factor settings are resolved against a task (which objects are free) by
//! `factors::Factors::resolve`; here live the user-facing types and the family-level check.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::options::EnvOptions;
use crate::spec::Family;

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
    /// Where on the table distractors may stand ([`Placement`]; `clear` by default).
    pub distractor_placement: Placement,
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
            distractor_placement: Placement::Clear,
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

/// Where distractors may be placed on the table.
///
/// Either way a distractor never starts inside a fixture, the gripper or another
/// distractor. `clear` also keeps it out of each task's keep-out region (where its part
/// moves: in front of a door, under a drawer's travel) — so that, as measured
/// (docs/RESULTS.md, step 5), the expert never touches one and the demos are the same bytes
/// with or without them. `table` drops that region, as FactorWorld (which places
/// distractors uniformly on the table) does: a distractor may then stand in the task's way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Outside the task's keep-out region (the default).
    #[default]
    Clear,
    /// Anywhere on the table's placement area (FactorWorld's).
    Table,
}

/// Check that `options` sets no field of another family.
pub(crate) fn check(options: &EnvOptions) -> Result<()> {
    options.check_family(Family::FactorWorld)
}
