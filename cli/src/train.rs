//! `mpg train`: the main job. Demos (generated if missing), reward pretraining, PPO with the
//! learned reward, evaluation, and the result files (JSON, CSV curve, PNG plot).

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use mpg_train::learned::TrainMethod;
use mpg_train::plot::{LineChart, Series, curve_title, line_chart};
use mpg_train::run::{self, Event, RunConfig, RunResult};
use mpg_train::{CurveRow, TrainError};
use serde_json::json;

use crate::{CliError, CliResult};

/// Arguments of `mpg train`.
#[derive(clap::Args)]
pub struct Args {
    /// Target environment id (e.g. `MPG-DoorLock-v0`).
    pub id: String,
    /// Method: mpg, gail, mt-airl, dvd, goalpro, sqil, disc-only, prox-only, no-multitask,
    /// gail-prox, bc, democond-bc, transformer-bc, pemirl.
    #[arg(long, default_value = "mpg")]
    pub method: String,
    /// Seed of networks, action noise and training envs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Env-step budget (overrides the config's `train.total_env_steps`).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Output directory [default: runs/ID/METHOD-sSEED].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Directory of the demos (generated there with the scripted experts if missing).
    #[arg(long, default_value = "data")]
    pub data: PathBuf,
    /// Config overlay: a JSON file, or inline JSON, with any of `train`, `reward`, `loop`,
    /// `options` (over the family's embedded defaults).
    #[arg(long)]
    pub config: Option<String>,
    /// Continue from the output directory's last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Print the result as JSON; no progress bar.
    #[arg(long)]
    pub json: bool,
    /// Print the complete config this run would use (the family's defaults, `--config`,
    /// `--seed` and `--steps` applied) as JSON, and exit without training. The output is a
    /// valid `--config` file.
    #[arg(long)]
    pub print_config: bool,
}

/// The preset's demos for `id` (the selection `select` of them) from `dir`, generated there
/// if missing, with a progress bar on stderr unless `quiet`.
pub fn prepare_data_with_bar(
    dir: &std::path::Path,
    id: &str,
    select: &run::DataConfig,
    quiet: bool,
) -> CliResult<run::RunData> {
    let data_bar = crate::progress::bar(1, "demos", quiet);
    let data = run::prepare_data_with(dir, id, select, &|ds, k, n| {
        data_bar.set_length(n as u64);
        data_bar.set_message(ds.to_string());
        data_bar.set_position(k as u64);
    })
    .map_err(train_err)?;
    data_bar.finish_and_clear();
    Ok(data)
}

/// Map the trainer's errors onto the CLI's (the message is what the user needs).
pub fn train_err(e: TrainError) -> CliError {
    match e {
        TrainError::Env(e) => CliError::Env(e),
        other => CliError::Usage(other.to_string()),
    }
}

/// The config of a run: family defaults, then `--config`, then `--seed` / `--steps`.
pub fn resolve_config(
    id: &str,
    config: Option<&str>,
    seed: u64,
    steps: Option<u64>,
) -> CliResult<RunConfig> {
    let family = mpg_envs::registry::lookup(id)?.family;
    let overlay = match config {
        None => String::new(),
        Some(s) if s.trim_start().starts_with('{') => s.to_string(),
        Some(path) => std::fs::read_to_string(path)
            .map_err(|e| CliError::Usage(format!("--config {path}: {e}")))?,
    };
    let mut c = RunConfig::from_json_over(family, &overlay).map_err(train_err)?;
    c.train.seed = seed;
    if let Some(s) = steps {
        c.train.total_env_steps = s;
    }
    Ok(c)
}

fn bar(total: u64, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(total.max(1));
    let style = ProgressStyle::with_template(
        "{prefix:>10} [{bar:30}] {human_pos}/{human_len} steps {msg} ({elapsed}, eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    pb.set_style(style);
    pb
}

fn stat(row: &CurveRow, key: &str) -> Option<f64> {
    row.reward_stats.get(key).and_then(|v| v.as_f64())
}

/// The iteration's figures for the bar: success, reward losses, throughput.
fn row_message(row: &CurveRow, last_success: Option<f64>) -> String {
    let mut m = String::new();
    if let Some(s) = last_success {
        m.push_str(&format!("success {:.0}% ", 100.0 * s));
    }
    if let Some(s) = row.train_success {
        m.push_str(&format!("train {:.0}% ", 100.0 * s));
    }
    if row.reward_stats.get("warmup").and_then(|v| v.as_bool()) == Some(true) {
        m.push_str("reward warm-up ");
    } else {
        if let Some(d) = stat(row, "disc_loss") {
            m.push_str(&format!("d-loss {d:.3} "));
        }
        if let Some(p) = stat(row, "prox_loss") {
            m.push_str(&format!("p-loss {p:.4} "));
        }
    }
    m.push_str(&format!("R̄ {:.3} ", row.reward_mean));
    m.push_str(&format!("{:.0} steps/s", row.env_steps_per_s));
    m
}

fn read_curve(out: &Path) -> CliResult<Vec<CurveRow>> {
    let p = out.join("curve.jsonl");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| CliError::Usage(format!("{}: {e}", p.display())))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l).map_err(|e| CliError::Usage(format!("{}: {e}", p.display())))
        })
        .collect()
}

/// Run one training job; the building block of `mpg experiment` too.
pub fn train_one(a: &Args) -> CliResult<(RunResult, PathBuf)> {
    let t0 = Instant::now();
    let method: TrainMethod = a.method.parse().map_err(train_err)?;
    let id = mpg_envs::registry::lookup(&a.id)?.id;
    let config = resolve_config(id, a.config.as_deref(), a.seed, a.steps)?;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs")
            .join(id)
            .join(format!("{method}-s{}", a.seed))
    });
    let quiet = a.json;

    let data = prepare_data_with_bar(&a.data, id, &config.data, quiet)?;
    if !quiet && !data.generated.is_empty() {
        eprintln!(
            "generated {} dataset(s) into {} in {:.1}s",
            data.generated.len(),
            a.data.display(),
            t0.elapsed().as_secs_f64()
        );
    }

    let total = if method == TrainMethod::Bc {
        0
    } else {
        config.train.total_env_steps
    };
    let pre_bar = crate::progress::bar(config.loop_.pretrain_steps as u64, "reward", quiet);
    let pb = bar(total, quiet);
    pb.set_prefix(method.to_string());
    let mut last_success = None;
    let result = run::run(
        method,
        id,
        &config,
        &data,
        &out,
        a.resume,
        &mut |ev| match ev {
            Event::RewardPretrain(i, _) => pre_bar.set_position(i as u64),
            Event::RewardPretrained(_) => pre_bar.finish_and_clear(),
            Event::PolicyStart => pb.set_message("policy start: training DemoConditioned-BC"),
            Event::PolicyStarted(n) => {
                pb.set_message(format!("policy start: {n} DemoConditioned-BC episodes"))
            }
            Event::Iteration(row) => {
                if let Some(e) = &row.eval {
                    last_success = Some(e.success_rate);
                }
                pb.set_position(row.env_steps);
                pb.set_message(row_message(row, last_success));
            }
        },
    )
    .map_err(train_err)?;
    pre_bar.finish_and_clear();
    pb.finish_and_clear();

    let curve = read_curve(&out)?;
    let series = Series {
        label: method.to_string(),
        points: mpg_train::report::eval_points(&curve),
        band: Vec::new(),
    };
    let chart = LineChart::success(curve_title(id, &[method.name()], &[a.seed]));
    line_chart(&out.join("curve.png"), &chart, &[series]).map_err(train_err)?;
    Ok((result, out))
}

/// Run `mpg train`.
pub fn run(a: Args) -> CliResult {
    if a.print_config {
        let id = mpg_envs::registry::lookup(&a.id)?.id;
        let c = resolve_config(id, a.config.as_deref(), a.seed, a.steps)?;
        let text = serde_json::to_string_pretty(&c)
            .map_err(|e| CliError::Usage(format!("config: {e}")))?;
        println!("{text}");
        return Ok(());
    }
    let (r, out) = train_one(&a)?;
    let t = &r.train;
    // Only the files this method wrote (DemoConditioned-BC and Transformer-BC have no PPO policy or checkpoint).
    let mut files = serde_json::Map::new();
    for (k, name) in [
        ("result", "result.json"),
        ("curve_csv", "curve.csv"),
        ("curve_png", "curve.png"),
        ("policy", "policy.safetensors"),
        ("checkpoint", "checkpoint"),
        ("democond", "democond.json"),
        ("transformer_bc", "transformer_bc.json"),
        ("transformer_bc_policy", "transformer_bc_policy.safetensors"),
    ] {
        let p = out.join(name);
        if p.exists() {
            files.insert(k.into(), json!(p));
        }
    }
    if a.json {
        crate::print_json(&json!({
            "method": t.method,
            "env": t.env,
            "seed": t.seed,
            "success_rate": t.success_rate,
            "env_steps": t.env_steps,
            "wall_clock_s": r.total_s,
            "loop_env_steps_per_s": t.env_steps_per_s,
            "loop_time": t.loop_time,
            "resumed": r.resumed,
            "files": files,
        }));
    } else {
        println!(
            "{} on {} (seed {}): success {:.1}% over {} held-out episodes",
            t.method,
            t.env,
            t.seed,
            100.0 * t.success_rate,
            t.final_eval.episodes
        );
        println!(
            "{} env steps in {:.1}s (reward pretraining {:.1}s); loop throughput {:.0} env steps/s \
             (rollout + reward + PPO updates, without evaluation)",
            t.env_steps, r.total_s, r.reward_pretrain_s, t.env_steps_per_s
        );
        let lt = &t.loop_time;
        let total = lt.rollout_s + lt.reward_s + lt.update_s;
        if total > 0.0 {
            let pct = |x: f64| 100.0 * x / total;
            let mut reward = format!("reward {:.1}s ({:.0}%", lt.reward_s, pct(lt.reward_s));
            if lt.disc_s + lt.prox_s + lt.score_s > 0.0 {
                reward += &format!(
                    ": discriminator {:.1}s, proximity {:.1}s, scoring {:.1}s",
                    lt.disc_s, lt.prox_s, lt.score_s
                );
            }
            println!(
                "  loop time: rollout {:.1}s ({:.0}%), {reward}), PPO update {:.1}s ({:.0}%)",
                lt.rollout_s,
                pct(lt.rollout_s),
                lt.update_s,
                pct(lt.update_s)
            );
        }
        for (k, p) in &files {
            println!("  {k:<10} {}", p.as_str().unwrap_or_default());
        }
    }
    Ok(())
}
