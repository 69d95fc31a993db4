//! `mpg study`: the paper's analyses as grids of `mpg train` runs — success against the
//! number of target demos, the number of pool tasks, the proximity weight λ and the timestep
//! factor ζ, the reward ablations, and the ample-data comparison — each ending in a table
//! and a plot, like `mpg report`.
//!
//! A study is a list of points (a config overlay each, e.g. `{"reward": {"lambda": 50}}`)
//! times methods times seeds. Every run has its own directory `OUT/<point>/<method>/seed<k>`
//! and all share one demo directory: the data selection of `data.target_demos` and
//! `data.pool_tasks` keeps every file at its preset seed, so points that differ in the
//! selection share the files they have in common, and the N-demo set is the first N of a
//! larger one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mpg_train::learned::TrainMethod;
use mpg_train::plot::{LineChart, Series, line_chart};
use mpg_train::run::merge_json;
use serde_json::{Value, json};

use crate::experiment::{GridJob, run_grid};
use crate::train::train_err;
use crate::{CliError, CliResult};
use mpg_train::report::mean_ci;

/// Which analysis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// Number of target demos (the paper: 5, 10, 15, 20, 25).
    Demos,
    /// Number of pool tasks T (the paper: 2, 4, 8 on Block Stacking), drawn as nested
    /// pools in the family's fixed order.
    Tasks,
    /// The proximity weight λ (the paper: 10, 50, 100, 200).
    Lambda,
    /// The proximity timestep factor ζ (the paper: 0.0005 to 0.005).
    Zeta,
    /// MPG against its parts: the discriminator alone, the proximity alone, no multi-task
    /// data, and GAIL with MPG's proximity.
    Ablation,
    /// Ample data: 200 target demos for MPG, BC, SQIL and GAIL, and BC on 2000 (the
    /// paper's "oracle").
    Ample,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Demos => "demos",
            Kind::Tasks => "tasks",
            Kind::Lambda => "lambda",
            Kind::Zeta => "zeta",
            Kind::Ablation => "ablation",
            Kind::Ample => "ample",
        }
    }

    /// The swept value's name on the plot's x axis, for the kinds that sweep one.
    fn axis(self) -> Option<&'static str> {
        match self {
            Kind::Demos => Some("target demos"),
            Kind::Tasks => Some("pool tasks T"),
            Kind::Lambda => Some("proximity weight lambda"),
            Kind::Zeta => Some("timestep factor zeta"),
            Kind::Ablation | Kind::Ample => None,
        }
    }

    /// The paper's values of the swept setting.
    fn default_values(self) -> &'static [f64] {
        match self {
            Kind::Demos => &[5.0, 10.0, 15.0, 20.0, 25.0],
            Kind::Tasks => &[2.0, 4.0, 8.0],
            Kind::Lambda => &[10.0, 50.0, 100.0, 200.0],
            Kind::Zeta => &[0.0005, 0.001, 0.002, 0.005],
            Kind::Ablation | Kind::Ample => &[],
        }
    }

    /// The methods a point runs unless `--methods` says otherwise.
    fn default_methods(self) -> &'static str {
        match self {
            Kind::Demos | Kind::Tasks | Kind::Lambda | Kind::Zeta => "mpg",
            Kind::Ablation => "mpg,disc-only,prox-only,no-multitask,gail-prox",
            Kind::Ample => "mpg,bc,sqil,gail",
        }
    }
}

/// Arguments of `mpg study`.
#[derive(clap::Args)]
pub struct Args {
    /// The analysis.
    #[arg(value_enum)]
    kind: Kind,
    /// Target environment id.
    #[arg(long)]
    env: String,
    /// Seeds per method and point (0..N) [default: 5; 1 with --quick].
    #[arg(long)]
    seeds: Option<u64>,
    /// Output directory [default: `runs/study-KIND-ENV_ID`].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Demo directory [default: OUT/data].
    #[arg(long)]
    data: Option<PathBuf>,
    /// Comma-separated values of the swept setting [default: the paper's].
    #[arg(long)]
    values: Option<String>,
    /// Comma-separated methods [default: the study's].
    #[arg(long)]
    methods: Option<String>,
    /// Env-step budget per run (default: the family's).
    #[arg(long)]
    steps: Option<u64>,
    /// Config overlay under every point's (see `mpg train --config`).
    #[arg(long)]
    config: Option<String>,
    /// Runs at once [default: one per 2 cores].
    #[arg(long)]
    jobs: Option<usize>,
    /// Continue: finished runs are kept, unfinished ones resume from their checkpoints.
    #[arg(long)]
    resume: bool,
    /// A test budget: small networks, 1024 env steps, the first two values, one seed unless
    /// --seeds is given, and a tenth of the ample study's demos.
    #[arg(long)]
    quick: bool,
    /// Print JSON; no progress output.
    #[arg(long)]
    json: bool,
}

/// `--quick`'s networks and loop: the CLI tests' small settings.
const QUICK: &str = r#"{"train": {"num_envs": 4, "rollout_steps": 64, "policy_hidden": [32, 32],
  "critic_hidden": [32, 32], "bc": {"pretrain_steps": 20}, "eval": {"episodes": 4,
  "every_iterations": 2}}, "reward": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8,
  "batch_size": 32}, "loop": {"pretrain_steps": 5, "warmup_steps": 256, "probe_episodes": 2},
  "democond": {"pool_steps": 20, "finetune_steps": 10}}"#;

/// One point of a study: a label (its directory), its x value where the study sweeps one,
/// its methods and its config overlay.
struct Point {
    label: String,
    x: Option<f64>,
    methods: Vec<TrainMethod>,
    overlay: Value,
}

fn parse_methods(s: &str) -> CliResult<Vec<TrainMethod>> {
    let m: Vec<TrainMethod> = s
        .split(',')
        .filter(|m| !m.trim().is_empty())
        .map(|m| m.trim().parse().map_err(train_err))
        .collect::<CliResult<_>>()?;
    if m.is_empty() {
        return Err(CliError::Usage("--methods names no method".into()));
    }
    Ok(m)
}

/// A value as a directory label: `lambda50`, `zeta0.0005`, `demos25`.
fn label(kind: Kind, x: f64) -> String {
    format!("{}{x}", kind.name())
}

fn points(kind: Kind, values: &[f64], methods: &[TrainMethod], quick: bool) -> Vec<Point> {
    let swept = |x: f64, overlay: Value| Point {
        label: label(kind, x),
        x: Some(x),
        methods: methods.to_vec(),
        overlay,
    };
    match kind {
        Kind::Demos => values
            .iter()
            .map(|&x| swept(x, json!({"data": {"target_demos": x as u64}})))
            .collect(),
        Kind::Tasks => values
            .iter()
            .map(|&x| swept(x, json!({"data": {"pool_tasks": x as u64}})))
            .collect(),
        Kind::Lambda => values
            .iter()
            .map(|&x| swept(x, json!({"reward": {"lambda": x}})))
            .collect(),
        Kind::Zeta => values
            .iter()
            .map(|&x| swept(x, json!({"reward": {"zeta": x}})))
            .collect(),
        Kind::Ablation => vec![Point {
            label: "ablation".into(),
            x: None,
            methods: methods.to_vec(),
            overlay: json!({}),
        }],
        Kind::Ample => {
            let (ample, oracle) = if quick { (20, 200) } else { (200, 2000) };
            vec![
                Point {
                    label: format!("demos{ample}"),
                    x: None,
                    methods: methods.to_vec(),
                    overlay: json!({"data": {"target_demos": ample}}),
                },
                Point {
                    label: format!("oracle-bc{oracle}"),
                    x: None,
                    methods: vec![TrainMethod::Bc],
                    overlay: json!({"data": {"target_demos": oracle}}),
                },
            ]
        }
    }
}

/// Run the study's grid (resumable), then write `study.json`, `study.md` and `study.png`
/// (and each point's `mpg report` files in its directory).
pub fn run(a: Args) -> CliResult {
    let id = mpg_envs::registry::lookup(&a.env)?.id;
    let kind = a.kind;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("study-{}-{id}", kind.name())));
    let data = a.data.clone().unwrap_or_else(|| out.join("data"));
    let seeds = a.seeds.unwrap_or(if a.quick { 1 } else { 5 });
    if seeds == 0 {
        return Err(CliError::Usage("--seeds must be at least 1".into()));
    }
    let methods = parse_methods(a.methods.as_deref().unwrap_or(kind.default_methods()))?;
    let mut values: Vec<f64> = match &a.values {
        Some(v) => v
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| {
                s.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| CliError::Usage(format!("--values: `{s}` is not a number")))
            })
            .collect::<CliResult<_>>()?,
        None => kind.default_values().to_vec(),
    };
    if kind.axis().is_some() {
        if a.quick && a.values.is_none() {
            // Two points; pools of 1 and 2, which every family has.
            values = match kind {
                Kind::Tasks => vec![1.0, 2.0],
                _ => values[..2].to_vec(),
            };
        }
        if values.is_empty() {
            return Err(CliError::Usage("--values names no value".into()));
        }
        if matches!(kind, Kind::Demos | Kind::Tasks)
            && values.iter().any(|&x| x < 1.0 || x.fract() != 0.0)
        {
            return Err(CliError::Usage(format!(
                "--values of `{}` are counts (whole numbers from 1)",
                kind.name()
            )));
        }
    } else if a.values.is_some() {
        return Err(CliError::Usage(format!(
            "`{}` sweeps no value: --values does not apply",
            kind.name()
        )));
    }
    let mut base = json!({});
    if a.quick {
        merge_json(
            &mut base,
            serde_json::from_str(QUICK).map_err(|e| CliError::Usage(e.to_string()))?,
        );
    }
    if let Some(c) = &a.config {
        let text = if c.trim_start().starts_with('{') {
            c.clone()
        } else {
            std::fs::read_to_string(c).map_err(|e| CliError::Usage(format!("--config {c}: {e}")))?
        };
        let v: Value =
            serde_json::from_str(&text).map_err(|e| CliError::Usage(format!("--config: {e}")))?;
        merge_json(&mut base, v);
    }
    let steps = a.steps.or(a.quick.then_some(1024));
    let pts = points(kind, &values, &methods, a.quick);
    let mut jobs = Vec::new();
    for p in &pts {
        let mut overlay = base.clone();
        merge_json(&mut overlay, p.overlay.clone());
        let overlay = overlay.to_string();
        // Checked and its demos made before any run starts, so that a bad point fails the
        // study at once and parallel runs never race on a file.
        let config = crate::train::resolve_config(id, Some(&overlay), 0, steps)?;
        mpg_train::run::prepare_data_with(&data, id, &config.data, &|_, _, _| {})
            .map_err(train_err)?;
        for &m in &p.methods {
            for s in 0..seeds {
                jobs.push(GridJob {
                    id: id.to_string(),
                    method: m,
                    seed: s,
                    dir: out.join(&p.label).join(m.name()).join(format!("seed{s}")),
                    data: data.clone(),
                    steps,
                    config: Some(overlay.clone()),
                });
            }
        }
    }
    let runs = run_grid(&jobs, a.jobs, a.resume, a.json)?;
    let failed = runs.iter().filter(|r| r["status"] == "failed").count();
    let study = tabulate(kind, id, &out, &pts)?;
    if a.json {
        crate::print_json(&json!({"env": id, "kind": kind.name(), "runs": runs,
                                  "failed": failed, "study": study}));
    } else {
        println!("{}", markdown(&study));
        println!("study: {}", out.join("study.md").display());
    }
    if failed > 0 {
        return Err(CliError::Usage(format!(
            "{failed} of {} runs failed",
            runs.len()
        )));
    }
    Ok(())
}

/// A method's runs at one point: the point's x value, its label, final success by seed.
type AtPoint = (Option<f64>, String, BTreeMap<u64, f64>);

/// Final success per seed of each method at each point, from each point's report.
fn tabulate(kind: Kind, id: &str, out: &Path, pts: &[Point]) -> CliResult<Value> {
    let mut rows = Vec::new();
    // method → (x, seed → success) over the points, for the sweep plot and the pairing.
    let mut per_method: BTreeMap<String, Vec<AtPoint>> = BTreeMap::new();
    for p in pts {
        let dir = out.join(&p.label);
        if !dir.exists() {
            continue;
        }
        let report = crate::report::build(&dir)?;
        for r in report["rows"].as_array().into_iter().flatten() {
            let method = r["method"].as_str().unwrap_or("?").to_string();
            let seeds: Vec<u64> = r["seeds"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_u64)
                .collect();
            let succ: Vec<f64> = r["success"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_f64)
                .collect();
            let by_seed: BTreeMap<u64, f64> =
                seeds.iter().copied().zip(succ.iter().copied()).collect();
            rows.push(json!({
                "point": p.label, "x": p.x, "method": method, "seeds": seeds,
                "success": succ, "mean": r["mean"], "ci95": r["ci95"],
            }));
            per_method
                .entry(method)
                .or_default()
                .push((p.x, p.label.clone(), by_seed));
        }
    }
    // Paired against the method's first point, on the seeds both have.
    let mut paired = Vec::new();
    for (method, at) in &per_method {
        let Some((_, first_label, first)) = at.first() else {
            continue;
        };
        for (_, lab, s) in at.iter().skip(1) {
            let diff: Vec<f64> = s
                .iter()
                .filter_map(|(seed, v)| first.get(seed).map(|f| v - f))
                .collect();
            if diff.len() < 2 {
                continue;
            }
            let (mean, ci) = mean_ci(&diff);
            paired.push(
                json!({"method": method, "point": lab, "against": first_label,
                               "seeds": diff.len(), "mean": mean, "ci95": ci,
                               "clear": (mean - ci > 0.0) || (mean + ci < 0.0)}),
            );
        }
    }
    let mut plot = None;
    let mut paired_methods = Value::Array(Vec::new());
    if let Some(axis) = kind.axis() {
        let series: Vec<Series> = per_method
            .iter()
            .map(|(method, at)| {
                let mut points = Vec::new();
                let mut band = Vec::new();
                for (x, _, s) in at {
                    let Some(x) = *x else { continue };
                    let (m, c) = mean_ci(&s.values().copied().collect::<Vec<_>>());
                    points.push((x, m));
                    band.push((x, (m - c).max(0.0), (m + c).min(1.0)));
                }
                Series {
                    label: method.clone(),
                    points,
                    band,
                }
            })
            .collect();
        let p = out.join("study.png");
        let seeds: usize = per_method
            .values()
            .flat_map(|at| at.iter().map(|(_, _, s)| s.len()))
            .max()
            .unwrap_or(0);
        let chart = LineChart {
            title: format!(
                "mpg study {} on {id}: final success, {seeds} seeds",
                kind.name()
            ),
            x_label: axis.to_string(),
            y_label: "final success rate".into(),
            y_range: (0.0, 1.0),
        };
        line_chart(&p, &chart, &series).map_err(train_err)?;
        plot = Some(json!({"png": p, "x": axis, "y": "final success rate"}));
    } else {
        // No swept value: the figure is the curves of every method at every point, from
        // one report over the points' directories.
        let dirs: Vec<PathBuf> = pts
            .iter()
            .map(|p| out.join(&p.label))
            .filter(|d| d.exists())
            .collect();
        if !dirs.is_empty() {
            let r = crate::report::build_many(&dirs, out)?;
            plot = r["plots"].get(0).cloned();
            paired_methods = r["paired"].clone();
        }
    }
    let study = json!({"kind": kind.name(), "env": id, "dir": out, "rows": rows,
                       "paired_vs_first_point": paired, "paired_methods": paired_methods,
                       "plot": plot});
    let mut bytes =
        serde_json::to_vec_pretty(&study).map_err(|e| CliError::Usage(e.to_string()))?;
    bytes.push(b'\n');
    mpg_envs::dataset::write_atomic(&out.join("study.json"), &bytes)?;
    mpg_envs::dataset::write_atomic(&out.join("study.md"), markdown(&study).as_bytes())?;
    Ok(study)
}

/// The study as markdown: a row per point and method, then the paired differences.
fn markdown(study: &Value) -> String {
    let pct = |v: &Value| {
        v.as_f64()
            .map_or("–".to_string(), |x| format!("{:.1}", 100.0 * x))
    };
    let mut s = format!(
        "# `mpg study {}` on {}\n\n| point | method | seeds | final success (%) |\n|---|---|---|---|\n",
        study["kind"].as_str().unwrap_or("?"),
        study["env"].as_str().unwrap_or("?")
    );
    for r in study["rows"].as_array().into_iter().flatten() {
        s += &format!(
            "| {} | {} | {} | {} ± {} |\n",
            r["point"].as_str().unwrap_or("?"),
            r["method"].as_str().unwrap_or("?"),
            r["seeds"].as_array().map_or(0, Vec::len),
            pct(&r["mean"]),
            pct(&r["ci95"]),
        );
    }
    let paired = study["paired_vs_first_point"].as_array();
    if paired.is_some_and(|p| !p.is_empty()) {
        s += "\nPaired on shared seeds, against each method's first point:\n\n\
              | method | point | against | seeds | difference (points of %) |\n|---|---|---|---|---|\n";
        for p in paired.into_iter().flatten() {
            s += &format!(
                "| {} | {} | {} | {} | {:+.1} ± {:.1}{} |\n",
                p["method"].as_str().unwrap_or("?"),
                p["point"].as_str().unwrap_or("?"),
                p["against"].as_str().unwrap_or("?"),
                p["seeds"],
                100.0 * p["mean"].as_f64().unwrap_or(f64::NAN),
                100.0 * p["ci95"].as_f64().unwrap_or(f64::NAN),
                if p["clear"] == true { ", clear" } else { "" }
            );
        }
    }
    let methods = study["paired_methods"].as_array();
    if methods.is_some_and(|p| !p.is_empty()) {
        s += "\nPaired on shared seeds, method against method (the leader first):\n\n\
              | leader | other | seeds | difference (points of %) |\n|---|---|---|---|\n";
        for p in methods.into_iter().flatten() {
            s += &format!(
                "| {} | {} | {} | {:+.1} ± {:.1}{} |\n",
                p["a"].as_str().unwrap_or("?"),
                p["b"].as_str().unwrap_or("?"),
                p["seeds"].as_array().map_or(0, Vec::len),
                100.0 * p["mean"].as_f64().unwrap_or(f64::NAN),
                100.0 * p["ci95"].as_f64().unwrap_or(f64::NAN),
                if p["clear"] == true { ", clear" } else { "" }
            );
        }
    }
    if let Some(png) = study["plot"]["png"].as_str() {
        s += &format!("\nFigure: {png}\n");
    }
    s
}
