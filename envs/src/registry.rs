//! The registry: every environment by id.
//!
//! Ids follow `MPG-<Task>-v0`. The version suffix may be left out (`MPG-DoorLock` means the
//! latest version, as in gymnasium).

use std::sync::OnceLock;

use crate::env::Env;
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::spec::{EnvSpec, Family};

/// One registered id and how to build it.
#[derive(Clone, Copy)]
pub struct Entry {
    /// The id.
    pub id: &'static str,
    /// Its family.
    pub family: Family,
    make: fn(&EnvOptions) -> Result<Box<dyn Env>>,
}

impl Entry {
    pub(crate) const fn new(
        id: &'static str,
        family: Family,
        make: fn(&EnvOptions) -> Result<Box<dyn Env>>,
    ) -> Self {
        Entry { id, family, make }
    }

    /// Build an instance with `options`.
    pub fn make(&self, options: &EnvOptions) -> Result<Box<dyn Env>> {
        (self.make)(options)
    }
}

impl std::fmt::Debug for Entry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Entry")
            .field("id", &self.id)
            .field("family", &self.family)
            .finish()
    }
}

/// Every registered entry, in a fixed order (families, then tasks).
pub fn entries() -> &'static [Entry] {
    static ALL: OnceLock<Vec<Entry>> = OnceLock::new();
    ALL.get_or_init(|| {
        let mut v = crate::maze::entries();
        v.extend(crate::grid::entries());
        v.extend(crate::factorworld::entries());
        v.extend(crate::stacking::entries());
        v
    })
}

/// Every registered id.
pub fn ids() -> Vec<&'static str> {
    entries().iter().map(|e| e.id).collect()
}

/// Find an entry by id, accepting the id without its `-v0` suffix.
pub fn lookup(id: &str) -> Result<&'static Entry> {
    let all = entries();
    all.iter()
        .find(|e| e.id == id)
        .or_else(|| all.iter().rfind(|e| e.id.strip_suffix("-v0") == Some(id)))
        .ok_or_else(|| EnvError::UnknownId { id: id.to_string() })
}

/// Build the environment `id` with `options`.
///
/// ```
/// let env = mpg_envs::make("MPG-GridCorners-BottomLeft-v0", &Default::default()).unwrap();
/// assert_eq!(env.spec().horizon, 50);
/// assert!(mpg_envs::make("MPG-Nope-v0", &Default::default()).is_err());
/// ```
pub fn make(id: &str, options: &EnvOptions) -> Result<Box<dyn Env>> {
    lookup(id)?.make(options)
}

/// Build the environment `id` with options given as JSON (empty string: defaults).
pub fn make_json(id: &str, options_json: &str) -> Result<Box<dyn Env>> {
    let options = EnvOptions::from_json(options_json)?;
    make(id, &options)
}

/// The spec of `id` with `options` (builds an instance to read it).
pub fn spec(id: &str, options: &EnvOptions) -> Result<EnvSpec> {
    Ok(make(id, options)?.spec().clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_unique_and_resolve() {
        let ids = ids();
        let mut sorted = ids.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), ids.len());
        for id in ids {
            let env = make(id, &EnvOptions::default()).unwrap();
            assert_eq!(env.spec().id, id);
        }
        assert_eq!(lookup("MPG-Maze2D").unwrap().id, "MPG-Maze2D-v0");
    }

    #[test]
    fn unknown_id_and_options_are_clear_errors() {
        let e = make("MPG-Nope-v0", &EnvOptions::default()).err().unwrap();
        assert!(e.to_string().contains("MPG-Nope-v0"), "{e}");
        let e = make_json("MPG-Maze2D-v0", r#"{"bogus": 1}"#).err().unwrap();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = make_json("MPG-Maze2D-v0", r#"{"observe_goal": true}"#)
            .err()
            .unwrap();
        assert!(e.to_string().contains("observe_goal"), "{e}");
        assert!(make_json("MPG-Maze2D-v0", r#"{"horizon": 0}"#).is_err());
        for bad in ["0", "-1", "1e9"] {
            let json = format!(r#"{{"success_radius": {bad}}}"#);
            let e = make_json("MPG-Maze2D-v0", &json).err().unwrap();
            assert!(e.to_string().contains("success_radius"), "{e}");
        }
        for other in ["MPG-DoorLock-v0", "MPG-GridCorners-BottomLeft-v0"] {
            let e = make_json(other, r#"{"success_radius": 2.0}"#)
                .err()
                .unwrap();
            assert!(e.to_string().contains("does not apply"), "{other}: {e}");
        }
    }
}
