//! `mpg heatmap`: reward maps — the discriminator `d(s, a)` and the proximity `p(s)` of a
//! reward model on every cell of a grid-corners env (the paper's ablation heatmaps) or of the
//! Maze2D map — as PNG heatmaps and JSON. The model is pretrained here on the demos, or
//! loaded from a training run's checkpoint (`--checkpoint`), which shows what the proximity
//! learned online.

use std::path::{Path, PathBuf};

use serde_json::json;

use mpg_train::mpg_reward::{Method, RewardConfig, RewardModel, Stats, checkpoint, oracle};
use mpg_train::plot::{HeatmapText, heatmap};
use mpg_train::run::prepare_data;

use crate::train::train_err;
use crate::{CliError, CliResult};

/// Arguments of `mpg heatmap`.
#[derive(clap::Args)]
pub struct Args {
    /// A grid-corners or Maze2D target id [default: MPG-GridCorners-BottomLeft-v0, or the
    /// checkpoint's env].
    id: Option<String>,
    /// A reward checkpoint to draw instead of pretraining one: a run's `checkpoint/` folder
    /// (its latest reward) or a reward model folder (with `checkpoint.json`).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Reward method (mpg, gail, disc-only, prox-only, ...); not with `--checkpoint`.
    #[arg(long, default_value = "mpg", conflicts_with = "checkpoint")]
    method: String,
    /// Reward pretraining steps on the demos; not with `--checkpoint`.
    #[arg(long, default_value_t = 1000, conflicts_with = "checkpoint")]
    steps: usize,
    /// Seed of the reward networks.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Demo directory (generated with the experts when missing).
    #[arg(long, default_value = "data")]
    data: PathBuf,
    /// Output directory: `discriminator.png`, `proximity.png`, `proximity_log10.png`,
    /// `maps.json`.
    #[arg(long, default_value = "runs/heatmap")]
    out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The reward model folder a `--checkpoint` path names: a run's checkpoint folder points to
/// its latest reward through `state.json`.
pub(crate) fn reward_model_dir(path: &Path) -> Result<PathBuf, CliError> {
    if path.join(checkpoint::MANIFEST).exists() {
        return Ok(path.to_path_buf());
    }
    let state = path.join("state.json");
    let bytes = std::fs::read(&state).map_err(|e| {
        CliError::Usage(format!(
            "{} is neither a reward checkpoint (no {}) nor a run's checkpoint folder ({}: {e})",
            path.display(),
            checkpoint::MANIFEST,
            state.display()
        ))
    })?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| CliError::Usage(format!("{}: {e}", state.display())))?;
    let Some(dir) = v["reward_dir"].as_str() else {
        return Err(CliError::Usage(format!(
            "{} names no `reward_dir`",
            state.display()
        )));
    };
    Ok(path.join(dir).join("model"))
}

/// Run `mpg heatmap`.
pub fn run(a: Args) -> CliResult {
    let (model, stats) = model_to_draw(&a)?;
    let (id, method) = (model.spec().id.clone(), model.method());
    let maps = match model.spec().family {
        mpg_envs::Family::GridCorners => oracle::grid_maps(&model),
        mpg_envs::Family::Maze2D => oracle::maze_maps(&model),
        _ => {
            return Err(CliError::Usage(format!(
                "{id} is neither a grid-corners nor a Maze2D env; heatmaps are drawn over \
                 their cells"
            )));
        }
    }
    .map_err(reward_err)?;
    std::fs::create_dir_all(&a.out)?;
    let (d_png, p_png) = (a.out.join("discriminator.png"), a.out.join("proximity.png"));
    let p_log_png = a.out.join("proximity_log10.png");
    // Grid corners: rows top to bottom are y = 1.., each value a cell's mean over headings
    // (and actions for d). Maze2D: rows are the map's rows; walls are grey.
    let cell = if maps.proximity.len() > 10 { 12 } else { 40 };
    let (x_label, y_label) = match model.spec().family {
        mpg_envs::Family::GridCorners => ("x − 1 (cell column)", "y − 1 (cell row, 0 at the top)"),
        _ => ("map column", "map row (walls grey)"),
    };
    let text = |what: &str, scale: &str| HeatmapText {
        title: format!("{id} — {method}: {what}"),
        x_label: x_label.into(),
        y_label: y_label.into(),
        scale_label: scale.into(),
    };
    let d_text = text("discriminator", "d(s, a)");
    heatmap(&d_png, &maps.discriminator, 0.0, 1.0, cell, &d_text).map_err(train_err)?;
    let finite = || {
        maps.proximity
            .iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
    };
    let p_hi = finite().fold(0.0f32, f32::max).max(1e-6);
    let p_text = text("proximity (0 at the expert's states)", "p(s)");
    heatmap(&p_png, &maps.proximity, 0.0, p_hi, cell, &p_text).map_err(train_err)?;
    // Correct proximities near the demos are ζ per step (1e-3 …), so a log scale shows
    // what a linear one flattens; 1e-6 is the floor.
    let log10: Vec<Vec<f32>> = maps
        .proximity
        .iter()
        // `f32::max` drops a NaN, so walls stay NaN (grey) only by testing first.
        .map(|r| {
            r.iter()
                .map(|v| if v.is_nan() { *v } else { v.max(1e-6).log10() })
                .collect()
        })
        .collect();
    let log_text = text("proximity, log scale", "log10 p(s)");
    heatmap(&p_log_png, &log10, -6.0, 0.0, cell, &log_text).map_err(train_err)?;
    let truth = against_truth(&a, &model, &maps.proximity)?;
    let source = match &a.checkpoint {
        Some(p) => json!({ "checkpoint": p }),
        None => json!({ "pretrain_steps": a.steps, "seed": a.seed }),
    };
    let doc = json!({
        "env": id,
        "method": method.to_string(),
        "source": source,
        "discriminator": maps.discriminator,
        "proximity": maps.proximity,
        "proximity_scale_max": p_hi,
        "proximity_min": finite().fold(f32::INFINITY, f32::min),
        "stats": stats,
        "against_truth": truth,
    });
    let bytes = serde_json::to_vec_pretty(&doc).map_err(|e| CliError::Usage(e.to_string()))?;
    mpg_envs::dataset::write_atomic(&a.out.join("maps.json"), &bytes)?;
    if a.json {
        crate::print_json(&json!({
            "discriminator_png": d_png,
            "proximity_png": p_png,
            "proximity_log10_png": p_log_png,
            "maps": a.out.join("maps.json"),
        }));
    } else {
        let from = match &a.checkpoint {
            Some(p) => format!("from {}", p.display()),
            None => format!("after {} pretraining steps", a.steps),
        };
        println!(
            "{method} on {id} {from} (p in [{:.2e}, {p_hi:.2e}]):",
            finite().fold(f32::INFINITY, f32::min)
        );
        for f in [&d_png, &p_png, &p_log_png, &a.out.join("maps.json")] {
            println!("  {}", f.display());
        }
        if let Some(r) = truth["prox_rank_true"].as_f64() {
            print!("  Spearman(p, true distance to the demos' cells) {r:.3}");
            if let Some(e) = truth["prox_lp_mae"].as_f64() {
                print!(", mean |p − p*| against the exact LP {e:.2e}");
            }
            println!(" over {} cells", truth["cells"]);
        }
    }
    Ok(())
}

/// The proximity map against ground truth over every free cell, from the cells the
/// target demos (of `--data`, the preset's) visit: Spearman with the true distance (grid:
/// steps, from the exact LP `p* = min(1, ζ·steps)`; Maze2D: BFS cells) and, on the grid,
/// the mean |p − p*|. The same figures a run reports per evaluation over its rollout's
/// states (`prox_rank_true`, `prox_lp_mae`), here over the whole map.
fn against_truth(a: &Args, model: &RewardModel, prox: &[Vec<f32>]) -> CliResult<serde_json::Value> {
    if !model.method().has_proximity() {
        return Ok(json!({}));
    }
    let id = model.spec().id.clone();
    let data = prepare_data(&a.data, &id, &|_, _, _| {}).map_err(train_err)?;
    let od = data.target.obs_dim;
    let (mut p, mut dist, mut star) = (Vec::new(), Vec::new(), Vec::new());
    match model.spec().family {
        mpg_envs::Family::GridCorners => {
            let zeta = f64::from(model.config().zeta);
            let mut cells: Vec<(i32, i32)> = (data.target.observations)
                .chunks_exact(od)
                .map(mpg_envs::grid::observed_cell)
                .collect();
            cells.sort_unstable();
            cells.dedup();
            let lp = oracle::grid_proximity(&cells, zeta).map_err(reward_err)?;
            for (x, y) in mpg_envs::grid::GridCorners::cells() {
                let (r, c) = (y as usize - 1, x as usize - 1);
                p.push(f64::from(prox[r][c]));
                star.push(lp[r][c]);
                dist.push(if zeta > 0.0 {
                    lp[r][c] / zeta
                } else {
                    lp[r][c]
                });
            }
        }
        _ => {
            let field = mpg_envs::maze::StateSetDistance::new(&data.target.observations);
            for (r, c) in mpg_envs::maze::MazeMap::get().free_cells() {
                let o = mpg_envs::maze::observation([r as f32, c as f32], [0.0, 0.0]);
                if let Some(d) = field.cells(&o) {
                    p.push(f64::from(prox[r][c]));
                    dist.push(f64::from(d));
                }
            }
        }
    }
    let mae = (!star.is_empty())
        .then(|| p.iter().zip(&star).map(|(a, b)| (a - b).abs()).sum::<f64>() / star.len() as f64);
    Ok(json!({
        "cells": p.len(),
        "prox_rank_true": mpg_train::diagnostics::spearman(&p, &dist),
        "prox_lp_mae": mae,
    }))
}

/// The reward model the maps are drawn from: `--checkpoint`'s (checked against the id when
/// one is given), or one pretrained here on the demos; with its pretraining stats.
fn model_to_draw(a: &Args) -> CliResult<(RewardModel, Option<Stats>)> {
    let pair = match &a.checkpoint {
        Some(path) => {
            let model = checkpoint::load(&reward_model_dir(path)?).map_err(reward_err)?;
            if let Some(id) = &a.id {
                let id = mpg_envs::registry::lookup(id)?.id;
                if id != model.spec().id {
                    return Err(CliError::Usage(format!(
                        "the checkpoint is of {}, not {id}",
                        model.spec().id
                    )));
                }
            }
            (model, None)
        }
        None => {
            let method: Method = a.method.parse().map_err(reward_err)?;
            let id = a.id.as_deref().unwrap_or("MPG-GridCorners-BottomLeft-v0");
            let id = mpg_envs::registry::lookup(id)?.id;
            let spec = mpg_envs::registry::spec(id, &Default::default())?;
            if !matches!(
                spec.family,
                mpg_envs::Family::GridCorners | mpg_envs::Family::Maze2D
            ) {
                return Err(CliError::Usage(format!(
                    "{id} is neither a grid-corners nor a Maze2D env; heatmaps are drawn over \
                     their cells"
                )));
            }
            let data = prepare_data(&a.data, id, &|_, _, _| {}).map_err(train_err)?;
            let config = RewardConfig {
                method,
                ..Default::default()
            };
            let mut model = RewardModel::new(config, &spec, &data.target, &data.pool, a.seed)
                .map_err(reward_err)?;
            let stats = model
                .pretrain(a.steps, &mut |_, _| {})
                .map_err(reward_err)?;
            (model, Some(stats))
        }
    };
    Ok(pair)
}

/// The reward crate's errors as the user's (the message says what was wrong).
fn reward_err(e: mpg_train::mpg_reward::RewardError) -> CliError {
    CliError::Usage(e.to_string())
}
