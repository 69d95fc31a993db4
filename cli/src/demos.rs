//! `mpg demos`.

use std::path::PathBuf;

use mpg_envs::dataset::{self, GenerateConfig};
use serde_json::json;

use crate::{CliError, CliResult};

/// Arguments of `mpg demos`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment id (or use `--preset`).
    id: Option<String>,
    /// Build the paper's data for a family: `maze2d`, `grid`, `factorworld`.
    #[arg(long, conflicts_with = "id")]
    preset: Option<String>,
    /// Successful expert episodes to keep (single id only).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Base seed; attempt `j` uses `seed + j`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Env options as JSON.
    #[arg(long)]
    options: Option<String>,
    /// Env options as JSON for the pool's datasets of a `--preset` (the targets keep
    /// `--options`): a pool whose variation differs from the targets', e.g. one that does
    /// not share their factors.
    #[arg(long)]
    pool_options: Option<String>,
    /// Record each episode to the horizon instead of ending it at the first success (the
    /// expert then holds the goal): demos of the non-terminating task.
    #[arg(long)]
    until_horizon: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Seed offset between the datasets of a preset, so no two share an episode seed.
pub const PRESET_SEED_STRIDE: u64 = 1_000_000;

fn one(
    id: &str,
    o: &mpg_envs::EnvOptions,
    (episodes, seed): (usize, u64),
    until_horizon: bool,
    stem: &std::path::Path,
    quiet: bool,
) -> CliResult<serde_json::Value> {
    let cfg = GenerateConfig {
        episodes,
        seed,
        stop_on_success: !until_horizon,
        ..Default::default()
    };
    let pb = crate::progress::bar(episodes as u64, id, quiet);
    let d = dataset::generate(id, o, &cfg, &|n| pb.set_position(n as u64))?;
    pb.finish_and_clear();
    let mut used = o.clone();
    used.terminate_on_success = cfg.stop_on_success || o.terminate_on_success;
    let spec = mpg_envs::registry::spec(id, &used)?;
    let meta = dataset::save(
        &d,
        stem,
        &used,
        &format!("expert:{}", spec.expert),
        seed,
        true,
    )?;
    let (npz, json_path) = dataset::paths(stem);
    Ok(json!({
        "id": id,
        "episodes": meta.num_episodes,
        "steps": meta.num_steps,
        "seed": seed,
        "npz": npz,
        "metadata": json_path,
    }))
}

/// Generate the datasets.
pub fn run(a: Args) -> CliResult {
    let o = crate::parse_options(&a.options)?;
    let pool_o = match (&a.pool_options, &a.preset) {
        (Some(_), Some(_)) => crate::parse_options(&a.pool_options)?,
        (Some(_), None) => {
            return Err(CliError::Usage(
                "--pool-options applies to the pool of a --preset".into(),
            ));
        }
        (None, _) => o.clone(),
    };
    let out = match (&a.id, &a.preset) {
        (Some(id), None) => {
            let id = mpg_envs::registry::lookup(id)?.id;
            let stem = a.out.join(id);
            one(id, &o, (a.episodes, a.seed), a.until_horizon, &stem, a.json)?
        }
        (None, Some(name)) => {
            let p = dataset::preset(name)?;
            let roles = [("target", &p.targets, &o), ("pool", &p.pool, &pool_o)];
            // Every env must accept its options before any file is written, so a bad
            // `--pool-options` does not leave the targets' files without an index.
            for (_, list, opts) in &roles {
                for (id, _) in list.iter() {
                    mpg_envs::registry::spec(id, opts)?;
                }
            }
            let mut files = Vec::new();
            // Targets first, then the pool: dataset k is seeded `seed + k * stride`.
            let mut listed = [Vec::new(), Vec::new()];
            let mut k = 0u64;
            for (slot, (role, list, opts)) in roles.iter().enumerate() {
                for (id, n) in list.iter() {
                    let stem = dataset::preset_stem(&a.out, id, role);
                    let seed = a.seed + k * PRESET_SEED_STRIDE;
                    files.push(one(id, opts, (*n, seed), a.until_horizon, &stem, a.json)?);
                    listed[slot].push(json!({"id": id, "episodes": n, "stem": stem}));
                    k += 1;
                }
            }
            let [targets, pool] = listed;
            let index = json!({
                "preset": name,
                "family": p.family,
                "seed": a.seed,
                "seed_stride": PRESET_SEED_STRIDE,
                "note": p.note,
                "options": o.to_json(),
                "pool_options": pool_o.to_json(),
                "targets": targets,
                "pool": pool,
            });
            let mut bytes =
                serde_json::to_vec_pretty(&index).map_err(|e| CliError::Usage(e.to_string()))?;
            bytes.push(b'\n');
            dataset::write_atomic(&a.out.join("preset.json"), &bytes)?;
            json!({"preset": name, "files": files})
        }
        _ => {
            return Err(CliError::Usage(
                "give an environment id or --preset FAMILY".into(),
            ));
        }
    };
    if a.json {
        crate::print_json(&out);
    } else {
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    }
    Ok(())
}
