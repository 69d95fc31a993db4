//! `mpg experiment`: a grid of `mpg train` runs (methods × seeds) on one env, each in its own
//! process (a crashed run does not take the grid down), then the report.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

use mpg_train::learned::TrainMethod;
use serde_json::json;

use crate::train::train_err;
use crate::{CliError, CliResult};

/// Arguments of `mpg experiment`.
#[derive(clap::Args)]
pub struct Args {
    /// Target environment id.
    #[arg(long)]
    env: String,
    /// Comma-separated methods (see `mpg train --method`).
    #[arg(long, default_value = "mpg,gail,bc")]
    methods: String,
    /// Seeds per method (0..N).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Output directory: one `<method>/seed<k>` run directory each, `report.*` at the top.
    #[arg(long)]
    out: PathBuf,
    /// Demo directory [default: OUT/data].
    #[arg(long)]
    data: Option<PathBuf>,
    /// Env-step budget per run (default: the family's).
    #[arg(long)]
    steps: Option<u64>,
    /// Config overlay for every run (see `mpg train --config`).
    #[arg(long)]
    config: Option<String>,
    /// Runs at once [default: one per 2 cores, at least 1: each run's envs use every core].
    #[arg(long)]
    jobs: Option<usize>,
    /// Continue runs from their checkpoints; finished runs are kept.
    #[arg(long)]
    resume: bool,
    /// Print JSON; no progress output.
    #[arg(long)]
    json: bool,
}

/// Run the grid, then write the report.
pub fn run(a: Args) -> CliResult {
    let methods: Vec<TrainMethod> = a
        .methods
        .split(',')
        .filter(|m| !m.trim().is_empty())
        .map(|m| m.parse().map_err(train_err))
        .collect::<CliResult<_>>()?;
    if methods.is_empty() || a.seeds == 0 {
        return Err(CliError::Usage(
            "--methods and --seeds must name at least one run".into(),
        ));
    }
    let id = mpg_envs::registry::lookup(&a.env)?.id;
    let data = a.data.clone().unwrap_or_else(|| a.out.join("data"));
    // Generate the demos once, before the runs start, so parallel runs never race on them
    // (the selection the runs' config makes; the config is checked here once, too).
    let config = crate::train::resolve_config(id, a.config.as_deref(), 0, a.steps)?;
    mpg_train::run::prepare_data_with(&data, id, &config.data, &|_, _, _| {}).map_err(train_err)?;
    let mut jobs: Vec<GridJob> = Vec::new();
    for &m in &methods {
        for s in 0..a.seeds {
            jobs.push(GridJob {
                id: id.to_string(),
                method: m,
                seed: s,
                dir: a.out.join(m.name()).join(format!("seed{s}")),
                data: data.clone(),
                steps: a.steps,
                config: a.config.clone(),
            });
        }
    }
    let runs = run_grid(&jobs, a.jobs, a.resume, a.json)?;
    let failed = runs.iter().filter(|r| r["status"] == "failed").count();
    let report = crate::report::build(&a.out)?;
    if a.json {
        crate::print_json(&json!({"env": id, "runs": runs, "failed": failed, "report": report}));
    } else {
        println!("{}", crate::report::markdown(&report));
        println!("report: {}", a.out.join("report.md").display());
    }
    if failed > 0 {
        return Err(CliError::Usage(format!(
            "{failed} of {} runs failed",
            runs.len()
        )));
    }
    Ok(())
}

/// One `mpg train` run of a grid.
#[derive(Debug, Clone)]
pub struct GridJob {
    /// Target env id.
    pub id: String,
    /// Method.
    pub method: TrainMethod,
    /// Seed.
    pub seed: u64,
    /// Run directory.
    pub dir: PathBuf,
    /// Demo directory (prepared before the grid starts).
    pub data: PathBuf,
    /// Env-step budget (the family's when `None`).
    pub steps: Option<u64>,
    /// Config overlay (`mpg train --config`).
    pub config: Option<String>,
}

/// Run `jobs`, each as its own `mpg train` process (a crashed run does not take the grid
/// down), `parallel` at once (one per 2 cores by default: each run's envs use every core).
/// With `resume`, finished runs are kept and unfinished ones continue from their
/// checkpoints; without it a finished run is run again. Returns one entry per job, in the
/// order they finished: `status` `ok`, `kept` or `failed` (with the run's stderr).
pub fn run_grid(
    jobs: &[GridJob],
    parallel: Option<usize>,
    resume: bool,
    quiet: bool,
) -> CliResult<Vec<serde_json::Value>> {
    let exe = std::env::current_exe()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let parallel = parallel.unwrap_or((cores / 2).max(1)).max(1);
    let queue = Mutex::new(jobs.iter());
    let results = Mutex::new(Vec::new());
    let pb = crate::progress::bar(jobs.len() as u64, "runs", quiet);
    std::thread::scope(|scope| {
        for _ in 0..parallel.min(jobs.len()) {
            scope.spawn(|| {
                loop {
                    let next = queue.lock().ok().and_then(|mut q| q.next());
                    let Some(job) = next else { break };
                    let (m, s, dir) = (job.method, job.seed, &job.dir);
                    if !resume && dir.join("result.json").exists() {
                        let _ = std::fs::remove_dir_all(dir);
                    }
                    let done = resume && dir.join("result.json").exists();
                    let mut cmd = Command::new(&exe);
                    cmd.arg("train")
                        .arg(&job.id)
                        .args(["--method", m.name(), "--seed", &s.to_string(), "--json"])
                        .arg("--out")
                        .arg(dir)
                        .arg("--data")
                        .arg(&job.data);
                    if let Some(st) = job.steps {
                        cmd.args(["--steps", &st.to_string()]);
                    }
                    if let Some(c) = &job.config {
                        cmd.args(["--config", c]);
                    }
                    if resume {
                        cmd.arg("--resume");
                    }
                    let entry = if done {
                        json!({"method": m.name(), "seed": s, "dir": dir, "status": "kept"})
                    } else {
                        match cmd.output() {
                            Ok(o) if o.status.success() => {
                                json!({"method": m.name(), "seed": s, "dir": dir, "status": "ok",
                                       "result": serde_json::from_slice::<serde_json::Value>(&o.stdout).ok()})
                            }
                            Ok(o) => json!({"method": m.name(), "seed": s, "dir": dir,
                                            "status": "failed",
                                            "error": String::from_utf8_lossy(&o.stderr).trim().to_string()}),
                            Err(e) => json!({"method": m.name(), "seed": s, "dir": dir,
                                             "status": "failed", "error": e.to_string()}),
                        }
                    };
                    if !quiet && entry["status"] == "failed" {
                        pb.println(format!("{} seed {s} failed: {}", m.name(), entry["error"]));
                    }
                    if let Ok(mut r) = results.lock() {
                        r.push(entry);
                    }
                    pb.inc(1);
                }
            });
        }
    });
    pb.finish_and_clear();
    Ok(results.into_inner().unwrap_or_default())
}
