//! `mpg report DIR...`: the paper-style table (mean success ± 95% confidence interval over
//! seeds, Student's t) of every run under the directories, the paired differences between
//! its rows on the seeds they share, as report.md / report.json, and the mean learning
//! curves as PNG.
//!
//! Why paired differences: two methods run on the same seeds share the seed's BC start and
//! its demos, and on Maze2D the spread between seeds (from none of the episodes to nearly
//! all for one method) dwarfs the spread between methods; the interval of the per-seed
//! difference is the one that says whether one method is above another.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mpg_train::CurveRow;
use mpg_train::diagnostics::KEYS;
use mpg_train::plot::{PALETTE, Series, line_chart};
use serde_json::{Value, json};

use crate::train::{eval_points, train_err};
use crate::{CliError, CliResult};

/// Arguments of `mpg report`.
#[derive(clap::Args)]
pub struct Args {
    /// Directories searched (recursively) for runs' `result.json`. With more than one, a
    /// row is a method of one directory (the same method in two directories is two rows,
    /// compared on the seeds they share).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where report.md, report.json and the curves go [default: the first directory].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Two-sided 97.5% quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// Mean and half-width of the 95% confidence interval (t-distribution; 0 for one sample).
pub fn mean_ci(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, t975(n - 1) * (var / n as f64).sqrt())
}

/// Student's t two-sided 95% quantile for `df` degrees of freedom: the table to 30, then the
/// Cornish–Fisher expansion around the normal's 1.959964 (within 1e-4 of the exact value
/// there, where the normal quantile alone is 4% short at 30 and 3% at 40).
fn t975(df: usize) -> f64 {
    if let Some(&t) = df.checked_sub(1).and_then(|i| T975.get(i)) {
        return t;
    }
    let (z, v) = (1.959_964f64, df as f64);
    let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * v)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
}

fn find_results(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if p.file_name().is_some_and(|n| n == "checkpoint") {
                continue;
            }
            find_results(&p, out);
        } else if p.file_name().is_some_and(|n| n == "result.json") {
            out.push(p);
        }
    }
}

/// A run's evaluation points, and the reward diagnostics of its last row that has them
/// (`mpg_train::diagnostics`).
fn curve_of(run_dir: &Path) -> (Vec<(f64, f64)>, BTreeMap<String, f64>) {
    let Ok(text) = std::fs::read_to_string(run_dir.join("curve.jsonl")) else {
        return (Vec::new(), BTreeMap::new());
    };
    let rows: Vec<CurveRow> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let diag = rows
        .iter()
        .rev()
        .map(|r| {
            KEYS.iter()
                .filter_map(|&k| Some((k.to_string(), r.reward_stats.get(k)?.as_f64()?)))
                .collect::<BTreeMap<_, _>>()
        })
        .find(|m| !m.is_empty())
        .unwrap_or_default();
    (eval_points(&rows), diag)
}

/// The mean over runs of each diagnostic, over the runs that report it.
fn mean_diagnostics(runs: &[&BTreeMap<String, f64>]) -> serde_json::Map<String, Value> {
    let mut out = serde_json::Map::new();
    for k in KEYS {
        let v: Vec<f64> = runs.iter().filter_map(|m| m.get(k).copied()).collect();
        if !v.is_empty() {
            out.insert(k.into(), json!(v.iter().sum::<f64>() / v.len() as f64));
        }
    }
    out
}

/// Evaluations averaged at the end of a run: the mean of the last [`TAIL_EVALS`] evaluation
/// points of its curve, or `final_success` for a run without a learning curve (BC).
///
/// Why: a single final evaluation of 10 episodes swings between none and all of them from
/// one evaluation to the next on Maze2D (the deterministic policy reaches the goal from every
/// start or from none), so the last few evaluations say more about where a run ended up.
fn tail_mean(curve: &[(f64, f64)], final_success: f64) -> f64 {
    if curve.len() < 2 {
        return final_success;
    }
    let tail = &curve[curve.len().saturating_sub(TAIL_EVALS)..];
    tail.iter().map(|p| p.1).sum::<f64>() / tail.len() as f64
}

/// Evaluation points averaged by [`tail_mean`].
pub const TAIL_EVALS: usize = 5;

/// Collect every run under `dir`, write report.json, report.md and curves PNGs there, and
/// return the report.
pub fn build(dir: &Path) -> CliResult<Value> {
    build_many(&[dir.to_path_buf()], dir)
}

/// Collect every run under `dirs`, write report.json, report.md and curves PNGs into `out`,
/// and return the report. A row is (env, method) of one directory; with one directory its
/// label is the method, with several `method (dir)`.
pub fn build_many(dirs: &[PathBuf], out: &Path) -> CliResult<Value> {
    let mut files = Vec::new();
    for (k, dir) in dirs.iter().enumerate() {
        let mut found = Vec::new();
        find_results(dir, &mut found);
        if found.is_empty() {
            return Err(CliError::Usage(format!(
                "no result.json under {}",
                dir.display()
            )));
        }
        files.extend(found.into_iter().map(|f| (k, f)));
    }
    let source = |k: usize| (dirs.len() > 1).then(|| dirs[k].display().to_string());
    // (env, method, source) → runs (seed, success, steps, wall, curve, final evaluation's
    // episodes, last diagnostics)
    type Run = (
        u64,
        f64,
        u64,
        f64,
        Vec<(f64, f64)>,
        u64,
        BTreeMap<String, f64>,
    );
    let mut groups: BTreeMap<(String, String, Option<String>), Vec<Run>> = BTreeMap::new();
    for (k, f) in &files {
        let v: Value = std::fs::read(f)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .ok_or_else(|| CliError::Usage(format!("{}: not a result file", f.display())))?;
        let (Some(env), Some(method), Some(s)) = (
            v["env"].as_str(),
            v["method"].as_str(),
            v["success_rate"].as_f64(),
        ) else {
            return Err(CliError::Usage(format!(
                "{}: missing env, method or success_rate",
                f.display()
            )));
        };
        let wall = v["total_s"]
            .as_f64()
            .or(v["wall_clock_s"].as_f64())
            .unwrap_or(0.0);
        let run_dir = f.parent().unwrap_or(&dirs[*k]);
        let (curve, diag) = curve_of(run_dir);
        groups
            .entry((env.to_string(), method.to_string(), source(*k)))
            .or_default()
            .push((
                v["seed"].as_u64().unwrap_or(0),
                s,
                v["env_steps"].as_u64().unwrap_or(0),
                wall,
                curve,
                v["final_eval"]["episodes"].as_u64().unwrap_or(0),
                diag,
            ));
    }
    let mut rows = Vec::new();
    let mut by_env: BTreeMap<String, Vec<Series>> = BTreeMap::new();
    for ((env, method, source), runs) in &groups {
        let label = match source {
            Some(d) => format!("{method} ({d})"),
            None => method.clone(),
        };
        let succ: Vec<f64> = runs.iter().map(|r| r.1).collect();
        let (mean, ci) = mean_ci(&succ);
        let tail: Vec<f64> = runs.iter().map(|r| tail_mean(&r.4, r.1)).collect();
        let (tail_m, tail_ci) = mean_ci(&tail);
        let (wall, _) = mean_ci(&runs.iter().map(|r| r.3).collect::<Vec<_>>());
        // Mean curve over the seeds at the evaluation points they share.
        let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for r in runs {
            for &(x, y) in &r.4 {
                at.entry(x as u64).or_default().push(y);
            }
        }
        let mut points = Vec::new();
        let mut band = Vec::new();
        for (x, ys) in &at {
            let (m, c) = mean_ci(ys);
            points.push((*x as f64, m));
            band.push((*x as f64, (m - c).max(0.0), (m + c).min(1.0)));
        }
        let colour = PALETTE[by_env.get(env).map_or(0, |v| v.len()) % PALETTE.len()].0;
        by_env.entry(env.clone()).or_default().push(Series {
            label: label.clone(),
            points,
            band,
        });
        rows.push(json!({
            "env": env,
            "method": method,
            "source": source,
            "label": label,
            "seeds": runs.iter().map(|r| r.0).collect::<Vec<_>>(),
            "success": succ,
            "mean": mean,
            "ci95": ci,
            "tail_success": tail,
            "tail_mean": tail_m,
            "tail_ci95": tail_ci,
            "env_steps": runs.iter().map(|r| r.2).max().unwrap_or(0),
            "final_episodes": [
                runs.iter().map(|r| r.5).min().unwrap_or(0),
                runs.iter().map(|r| r.5).max().unwrap_or(0),
            ],
            "wall_clock_s_mean": wall,
            "colour": colour,
            "diagnostics": mean_diagnostics(&runs.iter().map(|r| &r.6).collect::<Vec<_>>()),
        }));
    }
    let paired = paired_rows(&rows);
    std::fs::create_dir_all(out)?;
    let mut plots = Vec::new();
    for (env, series) in &by_env {
        let p = out.join(format!("curves-{env}.png"));
        // The title names the methods and the seeds their runs used.
        let seeds: Vec<u64> = rows
            .iter()
            .filter(|r| r["env"] == env.as_str())
            .flat_map(|r| r["seeds"].as_array().cloned().unwrap_or_default())
            .filter_map(|s| s.as_u64())
            .collect();
        let labels: Vec<&str> = series.iter().map(|s| s.label.as_str()).collect();
        let title = mpg_train::plot::curve_title(env, &labels, &seeds);
        let chart = mpg_train::plot::LineChart::success(title);
        line_chart(&p, &chart, series).map_err(train_err)?;
        plots.push(json!({"env": env, "png": p}));
    }
    let report = json!({"dir": out, "dirs": dirs, "rows": rows, "paired": paired, "plots": plots});
    let mut bytes =
        serde_json::to_vec_pretty(&report).map_err(|e| CliError::Usage(e.to_string()))?;
    bytes.push(b'\n');
    mpg_envs::dataset::write_atomic(&out.join("report.json"), &bytes)?;
    mpg_envs::dataset::write_atomic(&out.join("report.md"), markdown(&report).as_bytes())?;
    Ok(report)
}

/// Every pair of rows of one env with at least two seeds in common: the per-seed difference
/// of their final success, its mean ± 95% interval (Student's t over the shared seeds), and
/// on how many seeds the first is ahead, level and behind. Each pair is written with the
/// row of the higher mean first, so a difference reads as a lead.
pub fn paired_rows(rows: &[Value]) -> Vec<Value> {
    let per_seed = |r: &Value| -> BTreeMap<u64, f64> {
        let seeds = r["seeds"].as_array().cloned().unwrap_or_default();
        let succ = r["success"].as_array().cloned().unwrap_or_default();
        let mut m = BTreeMap::new();
        for (s, v) in seeds.iter().zip(&succ) {
            if let (Some(s), Some(v)) = (s.as_u64(), v.as_f64()) {
                // A seed found twice under one row (two copies of a run) counts once.
                m.entry(s).or_insert(v);
            }
        }
        m
    };
    let mut out = Vec::new();
    for (i, a) in rows.iter().enumerate() {
        for b in &rows[i + 1..] {
            if a["env"] != b["env"] {
                continue;
            }
            let (sa, sb) = (per_seed(a), per_seed(b));
            let shared: Vec<u64> = sa.keys().filter(|s| sb.contains_key(s)).copied().collect();
            if shared.len() < 2 {
                continue;
            }
            let mut diff: Vec<f64> = shared.iter().map(|s| sa[s] - sb[s]).collect();
            let (mut first, mut second) = (a, b);
            if diff.iter().sum::<f64>() < 0.0 {
                diff.iter_mut().for_each(|d| *d = -*d);
                (first, second) = (b, a);
            }
            let (mean, ci) = mean_ci(&diff);
            let count = |f: fn(f64) -> bool| diff.iter().filter(|&&d| f(d)).count();
            out.push(json!({
                "env": a["env"],
                "a": first["label"],
                "b": second["label"],
                "seeds": shared,
                "mean": mean,
                "ci95": ci,
                "ahead": count(|d| d > 0.0),
                "tied": count(|d| d == 0.0),
                "behind": count(|d| d < 0.0),
                // The interval excludes 0: the lead is clear at the 95% level.
                "clear": mean - ci > 0.0,
            }));
        }
    }
    out
}

/// The report as a markdown table (success in %, mean ± 95% CI half-width).
pub fn markdown(report: &Value) -> String {
    let mut s = String::from(
        "| env | method | success (%) | episodes | last 5 evals (%) | seeds | env steps | wall clock / run (s) | curve colour |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for r in report["rows"].as_array().into_iter().flatten() {
        let seeds = r["seeds"].as_array().map_or(0, |v| v.len());
        // One seed has no interval; "± 0.0" would read as a certain result.
        let cell = |mean: &str, ci: &str| {
            let m = 100.0 * r[mean].as_f64().unwrap_or(f64::NAN);
            if seeds < 2 {
                format!("{m:.1} (one seed)")
            } else {
                format!("{m:.1} ± {:.1}", 100.0 * r[ci].as_f64().unwrap_or(f64::NAN))
            }
        };
        let success = cell("mean", "ci95");
        // Reports written before the column existed have no tail: say so, do not invent it.
        let tail = if r["tail_mean"].is_f64() {
            cell("tail_mean", "tail_ci95")
        } else {
            "–".to_string()
        };
        // Runs of one row can differ (some made before `eval.final_episodes`): show the range.
        let episodes = match (
            r["final_episodes"][0].as_u64(),
            r["final_episodes"][1].as_u64(),
        ) {
            (Some(a), Some(b)) if a == b => a.to_string(),
            (Some(a), Some(b)) => format!("{a}–{b}"),
            _ => "–".to_string(),
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} | {} |\n",
            r["env"].as_str().unwrap_or(""),
            r["label"].as_str().or(r["method"].as_str()).unwrap_or(""),
            success,
            episodes,
            tail,
            seeds,
            r["env_steps"],
            r["wall_clock_s_mean"].as_f64().unwrap_or(0.0),
            r["colour"].as_str().unwrap_or(""),
        ));
    }
    s.push_str(
        "\nSuccess: final evaluation on held-out seeds, of `episodes` episodes per run; last 5 \
         evals: the mean of each run's last five evaluations (the final one included; the \
         final one alone for runs without a curve, such as BC); ± is the 95% confidence \
         interval over seeds (Student's t). Curves: mean success vs env steps, shaded 95% CI.\n",
    );
    diagnostics_table(report, &mut s);
    let paired = report["paired"].as_array().cloned().unwrap_or_default();
    if !paired.is_empty() {
        s.push_str(
            "\n| env | a − b | shared seeds | difference (points) | a ahead / level / behind | clear |\n\
             |---|---|---|---|---|---|\n",
        );
        for p in &paired {
            s.push_str(&format!(
                "| {} | {} − {} | {} | {:+.1} ± {:.1} | {} / {} / {} | {} |\n",
                p["env"].as_str().unwrap_or(""),
                p["a"].as_str().unwrap_or(""),
                p["b"].as_str().unwrap_or(""),
                p["seeds"].as_array().map_or(0, |v| v.len()),
                100.0 * p["mean"].as_f64().unwrap_or(f64::NAN),
                100.0 * p["ci95"].as_f64().unwrap_or(f64::NAN),
                p["ahead"],
                p["tied"],
                p["behind"],
                if p["clear"].as_bool() == Some(true) {
                    "yes"
                } else {
                    "no"
                },
            ));
        }
        s.push_str(
            "\nPaired: the per-seed difference of the final success of two rows, on the seeds \
             both have; ± is its 95% confidence interval (Student's t); clear: the interval \
             excludes 0.\n",
        );
    }
    for p in report["plots"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "\n![{}]({})\n",
            p["env"].as_str().unwrap_or(""),
            Path::new(p["png"].as_str().unwrap_or(""))
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default()
        ));
    }
    s
}

/// The rows' reward diagnostics at their last evaluation, when any row has them.
fn diagnostics_table(report: &Value, s: &mut String) {
    let rows: Vec<&Value> = report["rows"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|r| r["diagnostics"].as_object().is_some_and(|m| !m.is_empty()))
        .collect();
    if rows.is_empty() {
        return;
    }
    s.push_str(&format!(
        "\n| env | method | {} |\n|---|---|{}\n",
        KEYS.join(" | "),
        "---|".repeat(KEYS.len())
    ));
    for r in rows {
        let cells: Vec<String> = KEYS
            .iter()
            .map(|k| match r["diagnostics"][k].as_f64() {
                Some(v) => format!("{v:.3}"),
                None => "–".into(),
            })
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} |\n",
            r["env"].as_str().unwrap_or(""),
            r["label"].as_str().or(r["method"].as_str()).unwrap_or(""),
            cells.join(" | ")
        ));
    }
    s.push_str(
        "\nReward diagnostics at each run's last evaluation, mean over the runs that report \
         them (`mpg_train::diagnostics`): prox_rank_* are Spearman's correlation of the \
         proximity's distance reading with the steps still to go to success (held-out expert \
         episodes; the policy's successful episodes), 1 = perfect order; prox_violation_share \
         is the share of rollout transitions with p(s) > p(s') + ζ; shaping_std_ratio is \
         std(λΔp) / std(d); disc_auc_* the discriminator's ROC AUC of held-out expert \
         transitions against pool and policy ones.\n",
    );
}

/// Run `mpg report`.
pub fn run(a: Args) -> CliResult {
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].clone());
    let r = build_many(&a.dirs, &out)?;
    if a.json {
        crate::print_json(&r);
    } else {
        print!("{}", markdown(&r));
        println!("written: {}", out.join("report.md").display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_interval_matches_the_table() {
        let (m, c) = mean_ci(&[0.2, 0.4, 0.6]);
        assert!((m - 0.4).abs() < 1e-12);
        // sd 0.2, n 3: 4.303 · 0.2 / √3.
        assert!((c - 4.303 * 0.2 / 3f64.sqrt()).abs() < 1e-9);
        assert_eq!(mean_ci(&[0.5]), (0.5, 0.0));
    }

    #[test]
    fn t_quantiles_past_the_table_continue_it() {
        // Published values past the table's 30 degrees of freedom.
        assert!((t975(31) - 2.0395).abs() < 2e-4, "{}", t975(31));
        assert!((t975(39) - 2.0227).abs() < 2e-4, "{}", t975(39));
        assert!((t975(120) - 1.9799).abs() < 2e-4, "{}", t975(120));
        assert!(t975(31) < t975(30) && t975(31) > t975(32));
    }

    #[test]
    fn one_seed_has_no_interval_in_the_table() {
        let row = |seeds: Vec<u64>| {
            serde_json::json!({"rows": [{"env": "E", "method": "m", "mean": 0.5, "ci95": 0.0,
                "seeds": seeds, "env_steps": 10, "wall_clock_s_mean": 1.0, "colour": "red"}]})
        };
        assert!(markdown(&row(vec![0])).contains("| 50.0 (one seed) | – | – | 1 |"));
        assert!(markdown(&row(vec![0, 1])).contains("| 50.0 ± 0.0 | – | – | 2 |"));
        let mut r = row(vec![0, 1]);
        r["rows"][0]["final_episodes"] = serde_json::json!([50, 50]);
        assert!(markdown(&r).contains("| 50.0 ± 0.0 | 50 | – | 2 |"));
        r["rows"][0]["final_episodes"] = serde_json::json!([10, 50]);
        assert!(markdown(&r).contains("| 50.0 ± 0.0 | 10–50 | – | 2 |"));
    }

    fn row(env: &str, label: &str, seeds: &[u64], success: &[f64]) -> Value {
        serde_json::json!({"env": env, "method": label, "label": label, "seeds": seeds,
            "success": success})
    }

    #[test]
    fn paired_differences_use_the_shared_seeds_and_read_as_a_lead() {
        let rows = [
            row("E", "bc", &[0, 1, 2, 3], &[0.5, 0.2, 0.9, 0.4]),
            row("E", "mpg", &[1, 2, 3, 4], &[0.6, 0.9, 0.8, 0.0]),
            // Another env's row is never paired with these.
            row("F", "mpg", &[0, 1, 2, 3], &[1.0, 1.0, 1.0, 1.0]),
        ];
        let p = paired_rows(&rows);
        assert_eq!(p.len(), 1, "{p:?}");
        let p = &p[0];
        // Seeds 1–3: mpg − bc = +0.4, 0, +0.4 → mpg first.
        assert_eq!(
            (p["a"].as_str(), p["b"].as_str()),
            (Some("mpg"), Some("bc"))
        );
        assert_eq!(p["seeds"], serde_json::json!([1, 2, 3]));
        let (m, c) = mean_ci(&[0.4, 0.0, 0.4]);
        assert!((p["mean"].as_f64().unwrap() - m).abs() < 1e-12);
        assert!((p["ci95"].as_f64().unwrap() - c).abs() < 1e-12);
        assert_eq!(
            (
                p["ahead"].as_u64(),
                p["tied"].as_u64(),
                p["behind"].as_u64()
            ),
            (Some(2), Some(1), Some(0))
        );
        // 4.303 · sd / √3 is wider than the mean here: not clear.
        assert_eq!(p["clear"].as_bool(), Some(false));
        let md = markdown(&serde_json::json!({"rows": [], "paired": [p]}));
        assert!(md.contains("| E | mpg − bc | 3 | +26.7 ± "), "{md}");
    }

    #[test]
    fn a_consistent_lead_is_clear_and_one_shared_seed_is_no_comparison() {
        let rows = [
            row("E", "a", &[0, 1, 2, 3, 4], &[0.9, 0.8, 0.95, 0.85, 0.9]),
            row("E", "b", &[0, 1, 2, 3, 4], &[0.5, 0.45, 0.6, 0.5, 0.55]),
            row("E", "c", &[4, 9], &[0.1, 0.2]),
        ];
        let p = paired_rows(&rows);
        // a−b (5 seeds); a−c and b−c share only seed 4.
        assert_eq!(p.len(), 1);
        assert_eq!(p[0]["clear"].as_bool(), Some(true));
        assert_eq!(p[0]["ahead"].as_u64(), Some(5));
    }

    #[test]
    fn a_seed_found_twice_counts_once() {
        let rows = [
            row("E", "a", &[0, 0, 1], &[1.0, 0.0, 1.0]),
            row("E", "b", &[0, 1], &[0.5, 0.5]),
        ];
        let p = paired_rows(&rows);
        assert_eq!(p[0]["seeds"], serde_json::json!([0, 1]));
        assert!((p[0]["mean"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn tail_is_the_mean_of_the_last_evaluations() {
        let curve: Vec<(f64, f64)> = (0..8).map(|i| (i as f64, (i % 2) as f64)).collect();
        // Points 3..8: 1, 0, 1, 0, 1.
        assert!((tail_mean(&curve, 0.0) - 0.6).abs() < 1e-12);
        assert_eq!(tail_mean(&curve[..3], 0.7), (0.0 + 1.0 + 0.0) / 3.0);
        // No curve (BC): the final evaluation.
        assert_eq!(tail_mean(&[(0.0, 0.0)], 0.3), 0.3);
        assert_eq!(tail_mean(&[], 0.3), 0.3);
    }
}
