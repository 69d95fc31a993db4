//! `mpg inspect`: load a dataset with full validation and summarise it.

use std::path::PathBuf;

use serde_json::json;

use crate::CliResult;

/// Arguments of `mpg inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// Dataset path (`DIR/NAME`, `DIR/NAME.npz` or `DIR/NAME.json`).
    path: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Load and summarise.
pub fn run(a: Args) -> CliResult {
    let (d, meta) = mpg_envs::dataset::load(&a.path)?;
    let lens: Vec<i64> = d.episode_lengths.clone();
    let mean_len = lens.iter().sum::<i64>() as f64 / lens.len().max(1) as f64;
    let v = json!({
        "tasks": meta.tasks,
        "policy": meta.policy,
        "seed": meta.seed,
        "episodes": d.num_episodes(),
        "steps": d.num_steps(),
        "obs_dim": d.obs_dim,
        "act_dim": d.act_dim,
        "mean_length": mean_len,
        "success_rate": d.success_rate(),
        "format_version": meta.format_version,
        "generator": meta.generator,
    });
    if a.json {
        crate::print_json(&v);
    } else {
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    }
    Ok(())
}
