//! `mpg heatmap`: the grid-corners reward maps of the paper's ablations — the
//! discriminator `d(s, a)` and the proximity `p(s)` of a reward model on every cell, as PNG
//! heatmaps and JSON.

use std::path::PathBuf;

use serde_json::json;

use mpg_train::mpg_reward::{Method, RewardConfig, RewardModel, oracle};
use mpg_train::plot::heatmap;
use mpg_train::run::prepare_data;

use crate::train::train_err;
use crate::{CliError, CliResult};

/// Arguments of `mpg heatmap`.
#[derive(clap::Args)]
pub struct Args {
    /// A grid-corners target id (e.g. `MPG-GridCorners-BottomLeft-v0`).
    #[arg(default_value = "MPG-GridCorners-BottomLeft-v0")]
    id: String,
    /// Reward method (mpg, gail, disc-only, prox-only, ...).
    #[arg(long, default_value = "mpg")]
    method: String,
    /// Reward pretraining steps on the demos.
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Seed of the reward networks.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Demo directory (generated with the experts when missing).
    #[arg(long, default_value = "data")]
    data: PathBuf,
    /// Output directory: `discriminator.png`, `proximity.png`, `maps.json`.
    #[arg(long, default_value = "runs/heatmap")]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Run `mpg heatmap`.
pub fn run(a: Args) -> CliResult {
    crate::train::single_threaded_tensors();
    let method: Method = a
        .method
        .parse()
        .map_err(|e: mpg_train::mpg_reward::RewardError| CliError::Usage(e.to_string()))?;
    let id = mpg_envs::registry::lookup(&a.id)?.id;
    let spec = mpg_envs::registry::spec(id, &Default::default())?;
    if spec.family != mpg_envs::Family::GridCorners {
        return Err(CliError::Usage(format!(
            "{id} is not a grid-corners env; heatmaps are drawn over the grid's cells"
        )));
    }
    let data = prepare_data(&a.data, id, &|_, _, _| {}).map_err(train_err)?;
    let config = RewardConfig {
        method,
        ..Default::default()
    };
    let reward_err = |e: mpg_train::mpg_reward::RewardError| CliError::Usage(e.to_string());
    let mut model =
        RewardModel::new(config, &spec, &data.target, &data.pool, a.seed).map_err(reward_err)?;
    let stats = model
        .pretrain(a.steps, &mut |_, _| {})
        .map_err(reward_err)?;
    let maps = oracle::grid_maps(&model).map_err(reward_err)?;
    std::fs::create_dir_all(&a.out)?;
    let (d_png, p_png) = (a.out.join("discriminator.png"), a.out.join("proximity.png"));
    // Rows top to bottom are y = 1..; each value is a cell's mean over headings (and
    // actions for d).
    heatmap(&d_png, &maps.discriminator, 0.0, 1.0, 40).map_err(train_err)?;
    let p_hi = maps
        .proximity
        .iter()
        .flatten()
        .copied()
        .fold(0.0f32, f32::max)
        .max(1e-6);
    heatmap(&p_png, &maps.proximity, 0.0, p_hi, 40).map_err(train_err)?;
    let doc = json!({
        "env": id,
        "method": method.to_string(),
        "pretrain_steps": a.steps,
        "seed": a.seed,
        "discriminator": maps.discriminator,
        "proximity": maps.proximity,
        "proximity_scale_max": p_hi,
        "stats": stats,
    });
    let bytes = serde_json::to_vec_pretty(&doc).map_err(|e| CliError::Usage(e.to_string()))?;
    mpg_envs::dataset::write_atomic(&a.out.join("maps.json"), &bytes)?;
    if a.json {
        crate::print_json(&json!({
            "discriminator_png": d_png,
            "proximity_png": p_png,
            "maps": a.out.join("maps.json"),
        }));
    } else {
        println!(
            "{method} on {id} after {} pretraining steps:\n  {}\n  {}\n  {}",
            a.steps,
            d_png.display(),
            p_png.display(),
            a.out.join("maps.json").display()
        );
    }
    Ok(())
}
