//! FactorWorld: table-top manipulation on rapier3d (Meta-World tasks with FactorWorld's
//! factors of variation). Being built; no task is registered yet.

use crate::registry::Entry;

pub mod scene;

pub(crate) fn entries() -> Vec<Entry> {
    Vec::new()
}
