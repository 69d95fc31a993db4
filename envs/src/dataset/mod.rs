//! Demonstration datasets: generation with the scripted experts, `.npz` files with D4RL-style
//! keys plus a JSON metadata file, validated loading, and the paper's presets.
//!
//! ## Files
//! `NAME.npz` holds, for `T` steps over `E` episodes:
//!
//! | key | dtype | shape | meaning |
//! |---|---|---|---|
//! | `observations` | f32 | (T, obs_dim) | observation before the action |
//! | `next_observations` | f32 | (T, obs_dim) | observation after it |
//! | `actions` | f32 | (T, act_dim) | the action |
//! | `rewards` | f32 | (T,) | the env's reward |
//! | `terminals` | bool | (T,) | the step terminated the episode |
//! | `timeouts` | bool | (T,) | the step truncated the episode |
//! | `successes` | bool | (T,) | the state reached is a success |
//! | `task_ids` | i32 | (T,) | index into the metadata's `tasks` |
//! | `episode_starts` | i64 | (E,) | first step of each episode |
//! | `episode_lengths` | i64 | (E,) | steps of each episode |
//! | `episode_seeds` | u64 | (E,) | the reset seed that produced each episode |
//!
//! `NAME.json` holds [`DatasetMeta`]: env id, options, seeds, expert, format version, sizes and
//! the CRC-32 of the `.npz` bytes, so a file that was truncated or swapped is caught on load.
//! Nothing host- or time-dependent is stored (zip entries carry the fixed 1980-01-01 time), so
//! the same seed gives byte-identical files. Both files are written atomically (temporary
//! file, fsync, rename), the `.npz` first.
//!
//! ## Seeds
//! Episode attempt `j` of a generation with seed `s` resets the env and the expert with
//! `s + j`. With `only_successful` (the default for demos) failed attempts are skipped and the
//! next seed is tried; `episode_seeds` lists exactly the seeds kept.
//!
//! ## Where things are
//! [`Dataset`] and [`Episode`] with their layout check live in `episodes`, the `.npz` + JSON
//! files in `io`, generation with the experts in `generate`, and the presets, each defined in
//! its family's folder, are dispatched from `preset`.

mod episodes;
mod generate;
mod io;
mod preset;

use std::path::Path;

use crate::error::{EnvError, Result};

pub use episodes::{Dataset, Episode};
pub use generate::{GenerateConfig, PolicyMaker, generate, generate_with};
pub use io::{DatasetMeta, FORMAT_VERSION, load, load_bytes, paths, require_parent_dir, save};
pub use preset::{Preset, full_preset, pool_order, preset, preset_stem};

/// Write `bytes` to `path` atomically: a temporary file in the same directory, fsync, rename
/// ([`mpg_nn::io::write_atomic`], with its I/O error as this crate's).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    mpg_nn::io::write_atomic(path, bytes).map_err(|e| match e {
        mpg_nn::NnError::Io { path, source } => EnvError::io(path, source),
        other => EnvError::io(path, std::io::Error::other(other.to_string())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::options::EnvOptions;

    #[test]
    fn roundtrip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = GenerateConfig {
            episodes: 3,
            seed: 5,
            ..Default::default()
        };
        let o = EnvOptions::default();
        let d = generate("MPG-GridCorners-TopLeft-v0", &o, &cfg, &|_| {}).unwrap();
        assert_eq!(d.num_episodes(), 3);
        assert_eq!(d.success_rate(), 1.0);
        let stem = dir.path().join("demo");
        save(&d, &stem, &o, "expert", 5, true).unwrap();
        let (back, meta) = load(&stem).unwrap();
        assert_eq!(back, d);
        assert_eq!(meta.num_steps, d.num_steps());
        let (npz, _) = paths(&stem);
        let bytes = std::fs::read(&npz).unwrap();
        std::fs::write(&npz, &bytes[..bytes.len() - 10]).unwrap();
        let err = load(&stem).unwrap_err().to_string();
        assert!(err.contains("demo.npz"), "{err}");
    }

    #[test]
    fn same_seed_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = GenerateConfig {
            episodes: 2,
            seed: 9,
            ..Default::default()
        };
        let o = EnvOptions::default();
        let mut files = vec![];
        for k in 0..2 {
            let d = generate("MPG-Maze2D-Blue-v0", &o, &cfg, &|_| {}).unwrap();
            let stem = dir.path().join(format!("run{k}"));
            save(&d, &stem, &o, "expert", 9, true).unwrap();
            files.push(std::fs::read(paths(&stem).0).unwrap());
        }
        assert_eq!(files[0], files[1]);
    }

    #[test]
    fn a_missing_parent_directory_is_named() {
        let dir = tempfile::tempdir().unwrap();
        assert!(require_parent_dir(&dir.path().join("demo")).is_ok());
        assert!(require_parent_dir(&dir.path().join("demo.npz")).is_ok());
        let missing = dir.path().join("no").join("such");
        let e = require_parent_dir(&missing.join("demo")).unwrap_err();
        assert!(matches!(e, crate::EnvError::Io { .. }), "{e}");
        assert!(e.to_string().contains("no/such"), "{e}");
        assert!(!dir.path().join("no").exists());
    }

    /// Found by the `dataset` fuzz target: sizes from a file's metadata that overflow, or
    /// that promise more data than the file holds, are format errors, never a panic or an
    /// allocation of what the metadata claims.
    #[test]
    fn sizes_from_a_file_cannot_overflow_or_over_allocate() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = GenerateConfig {
            episodes: 2,
            ..Default::default()
        };
        let o = EnvOptions::default();
        let d = generate("MPG-GridCorners-TopLeft-v0", &o, &cfg, &|_| {}).unwrap();
        let stem = dir.path().join("demo");
        save(&d, &stem, &o, "expert", 0, true).unwrap();
        let (npz_path, json_path) = paths(&stem);
        let npz = std::fs::read(npz_path).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(json_path).unwrap()).unwrap();
        for (key, value) in [
            ("num_steps", serde_json::json!(usize::MAX / 2)),
            ("num_steps", serde_json::json!(1u64 << 40)),
            ("obs_dim", serde_json::json!(usize::MAX)),
            ("num_episodes", serde_json::json!(1u64 << 40)),
        ] {
            let mut meta = json.clone();
            meta[key] = value;
            let bytes = serde_json::to_vec(&meta).unwrap();
            let e = load_bytes(&bytes, &npz, &stem).unwrap_err();
            assert!(matches!(e, crate::EnvError::Format { .. }), "{key}: {e}");
        }
        let mut bad = d.clone();
        bad.episode_lengths[0] = i64::MAX;
        assert!(bad.check_layout().is_err());
    }
}
