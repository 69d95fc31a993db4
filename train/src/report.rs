//! The computations of `mpg report`, shared by the CLI and the server's dashboard so that
//! both show the same numbers: the mean and 95% confidence interval over seeds (Student's
//! t, [`mean_ci`]), the runs under a directory ([`find_results`]), a run's evaluation curve
//! and last diagnostics ([`curve_of`]), the rows of (env, method) with their mean curves
//! and bands ([`collect`], [`aggregate`]), and the paired differences between rows on the
//! seeds they share ([`paired_rows`]).
//!
//! Why paired differences: two methods run on the same seeds share the seed's BC start and
//! its demos, and on Maze2D the spread between seeds (from none of the episodes to nearly
//! all for one method) dwarfs the spread between methods; the interval of the per-seed
//! difference is the one that says whether one method is above another.
//!
//! Nothing here writes a file: the markdown, the PNGs and `report.json` are the CLI's.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::{Value, json};

use crate::diagnostics::KEYS;
use crate::error::{Result, TrainError};
use crate::trainer::CurveRow;

/// Two-sided 97.5% quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// Mean and half-width of the 95% confidence interval (t-distribution; 0 for one sample,
/// NaN for none).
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
pub fn t975(df: usize) -> f64 {
    if let Some(&t) = df.checked_sub(1).and_then(|i| T975.get(i)) {
        return t;
    }
    let (z, v) = (1.959_964f64, df as f64);
    let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * v)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
}

/// Every `result.json` under `dir` (recursively, in path order), skipping the runs'
/// `checkpoint/` folders. An unreadable directory holds none.
pub fn find_results(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    find_into(dir, &mut out);
    out
}

fn find_into(dir: &Path, out: &mut Vec<PathBuf>) {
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
            find_into(&p, out);
        } else if p.file_name().is_some_and(|n| n == "result.json") {
            out.push(p);
        }
    }
}

/// The evaluation points of a curve: `(env steps, success rate)`.
pub fn eval_points(curve: &[CurveRow]) -> Vec<(f64, f64)> {
    curve
        .iter()
        .filter_map(|r| {
            r.eval
                .as_ref()
                .map(|e| (r.env_steps as f64, e.success_rate))
        })
        .collect()
}

/// The reward diagnostics ([`KEYS`]) of the last row of `rows` that has any.
pub fn last_diagnostics(rows: &[CurveRow]) -> BTreeMap<String, f64> {
    rows.iter()
        .rev()
        .map(|r| {
            KEYS.iter()
                .filter_map(|&k| Some((k.to_string(), r.reward_stats.get(k)?.as_f64()?)))
                .collect::<BTreeMap<_, _>>()
        })
        .find(|m| !m.is_empty())
        .unwrap_or_default()
}

/// A run's evaluation points and its last diagnostics, from its `curve.jsonl`. Lines that do
/// not parse are skipped and a missing file is an empty curve, as `mpg report` always read
/// them (the dashboard checks the file strictly before it gets here).
pub fn curve_of(run_dir: &Path) -> (Vec<(f64, f64)>, BTreeMap<String, f64>) {
    let Ok(text) = std::fs::read_to_string(run_dir.join("curve.jsonl")) else {
        return (Vec::new(), BTreeMap::new());
    };
    let rows: Vec<CurveRow> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    (eval_points(&rows), last_diagnostics(&rows))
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

/// Evaluation points averaged by [`tail_mean`].
pub const TAIL_EVALS: usize = 5;

/// Evaluations averaged at the end of a run: the mean of the last [`TAIL_EVALS`] evaluation
/// points of its curve, or `final_success` for a run without a learning curve (BC).
///
/// Why: a single final evaluation of 10 episodes swings between none and all of them from
/// one evaluation to the next on Maze2D (the deterministic policy reaches the goal from every
/// start or from none), so the last few evaluations say more about where a run ended up.
pub fn tail_mean(curve: &[(f64, f64)], final_success: f64) -> f64 {
    if curve.len() < 2 {
        return final_success;
    }
    let tail = &curve[curve.len().saturating_sub(TAIL_EVALS)..];
    tail.iter().map(|p| p.1).sum::<f64>() / tail.len() as f64
}

/// The mean learning curve of one row: at each evaluation point (env steps) the runs share,
/// the mean success and its 95% band over the runs there, clamped to [0, 1].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Curve {
    /// The row's env.
    pub env: String,
    /// The row's label (its method, or `method (dir)` with several directories).
    pub label: String,
    /// `(env steps, mean success)`.
    pub points: Vec<(f64, f64)>,
    /// `(env steps, low, high)` of the 95% interval.
    pub band: Vec<(f64, f64, f64)>,
}

/// What `mpg report` tabulates and plots.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// One per (env, method, directory), in that order: `env`, `method`, `source`, `label`,
    /// `seeds`, `success` (final success per seed), `mean`, `ci95`, `tail_success`,
    /// `tail_mean`, `tail_ci95`, `env_steps` (the most of any run), `final_episodes` ([min,
    /// max] over runs), `wall_clock_s_mean`, `diagnostics`.
    pub rows: Vec<Value>,
    /// [`paired_rows`] of `rows`.
    pub paired: Vec<Value>,
    /// The mean curve of each row, in the rows' order.
    pub curves: Vec<Curve>,
}

/// Collect every run under `dirs` into a [`Report`]. A row is (env, method) of one
/// directory; with one directory its label is the method, with several `method (dir)`.
/// A directory without runs, or a `result.json` that does not parse or lacks env, method or
/// success rate, is an error naming the file.
pub fn collect(dirs: &[PathBuf]) -> Result<Report> {
    let mut files = Vec::new();
    for (k, dir) in dirs.iter().enumerate() {
        let found = find_results(dir);
        if found.is_empty() {
            return Err(TrainError::InvalidInput(format!(
                "no result.json under {}",
                dir.display()
            )));
        }
        files.extend(found.into_iter().map(|f| (k, f)));
    }
    aggregate(dirs, &files)
}

/// One run as a row holds it.
struct Run {
    seed: u64,
    success: f64,
    steps: u64,
    wall: f64,
    curve: Vec<(f64, f64)>,
    episodes: u64,
    diag: BTreeMap<String, f64>,
}

/// [`collect`] over a chosen list of result files, each with the index of the directory of
/// `dirs` it was found under (the dashboard passes the runs it could read).
pub fn aggregate(dirs: &[PathBuf], files: &[(usize, PathBuf)]) -> Result<Report> {
    let source = |k: usize| (dirs.len() > 1).then(|| dirs[k].display().to_string());
    let mut groups: BTreeMap<(String, String, Option<String>), Vec<Run>> = BTreeMap::new();
    for (k, f) in files {
        let v: Value = std::fs::read(f)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .ok_or_else(|| {
                TrainError::InvalidInput(format!("{}: not a result file", f.display()))
            })?;
        let (Some(env), Some(method), Some(s)) = (
            v["env"].as_str(),
            v["method"].as_str(),
            v["success_rate"].as_f64(),
        ) else {
            return Err(TrainError::InvalidInput(format!(
                "{}: missing env, method or success_rate",
                f.display()
            )));
        };
        let wall = v["total_s"]
            .as_f64()
            .or(v["wall_clock_s"].as_f64())
            .unwrap_or(0.0);
        let run_dir = match f.parent() {
            Some(p) => p.to_path_buf(),
            None => dirs.get(*k).cloned().unwrap_or_default(),
        };
        let (curve, diag) = curve_of(&run_dir);
        groups
            .entry((env.to_string(), method.to_string(), source(*k)))
            .or_default()
            .push(Run {
                seed: v["seed"].as_u64().unwrap_or(0),
                success: s,
                steps: v["env_steps"].as_u64().unwrap_or(0),
                wall,
                curve,
                episodes: v["final_eval"]["episodes"].as_u64().unwrap_or(0),
                diag,
            });
    }
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    for ((env, method, source), runs) in &groups {
        let label = match source {
            Some(d) => format!("{method} ({d})"),
            None => method.clone(),
        };
        let succ: Vec<f64> = runs.iter().map(|r| r.success).collect();
        let (mean, ci) = mean_ci(&succ);
        let tail: Vec<f64> = runs
            .iter()
            .map(|r| tail_mean(&r.curve, r.success))
            .collect();
        let (tail_m, tail_ci) = mean_ci(&tail);
        let (wall, _) = mean_ci(&runs.iter().map(|r| r.wall).collect::<Vec<_>>());
        curves.push(mean_curve(
            env,
            &label,
            runs.iter().map(|r| r.curve.as_slice()),
        ));
        rows.push(json!({
            "env": env,
            "method": method,
            "source": source,
            "label": label,
            "seeds": runs.iter().map(|r| r.seed).collect::<Vec<_>>(),
            "success": succ,
            "mean": mean,
            "ci95": ci,
            "tail_success": tail,
            "tail_mean": tail_m,
            "tail_ci95": tail_ci,
            "env_steps": runs.iter().map(|r| r.steps).max().unwrap_or(0),
            "final_episodes": [
                runs.iter().map(|r| r.episodes).min().unwrap_or(0),
                runs.iter().map(|r| r.episodes).max().unwrap_or(0),
            ],
            "wall_clock_s_mean": wall,
            "diagnostics": mean_diagnostics(&runs.iter().map(|r| &r.diag).collect::<Vec<_>>()),
        }));
    }
    let paired = paired_rows(&rows);
    Ok(Report {
        rows,
        paired,
        curves,
    })
}

/// The mean of several runs' evaluation curves at each env-step count any of them evaluated
/// at, with the 95% band over the runs there (clamped to [0, 1]).
pub fn mean_curve<'a>(
    env: &str,
    label: &str,
    runs: impl IntoIterator<Item = &'a [(f64, f64)]>,
) -> Curve {
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for r in runs {
        for &(x, y) in r {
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
    Curve {
        env: env.to_string(),
        label: label.to_string(),
        points,
        band,
    }
}

/// Every pair of rows of one env with at least two seeds in common: the per-seed difference
/// of their final success, its mean ± 95% interval (Student's t over the shared seeds), and
/// on how many seeds the first is ahead, level and behind. Each pair is written with the
/// row of the higher mean first, so a difference reads as a lead. A row needs `env`,
/// `label`, `seeds` and `success`.
pub fn paired_rows(rows: &[Value]) -> Vec<Value> {
    let mut out = Vec::new();
    for (i, a) in rows.iter().enumerate() {
        for b in &rows[i + 1..] {
            if a["env"] != b["env"] {
                continue;
            }
            if let Some(p) = paired(a, b) {
                out.push(p);
            }
        }
    }
    out
}

/// The paired difference of two rows (see [`paired_rows`]), whatever their envs; `None`
/// with fewer than two shared seeds.
pub fn paired(a: &Value, b: &Value) -> Option<Value> {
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
    let (sa, sb) = (per_seed(a), per_seed(b));
    let shared: Vec<u64> = sa.keys().filter(|s| sb.contains_key(s)).copied().collect();
    if shared.len() < 2 {
        return None;
    }
    let mut diff: Vec<f64> = shared.iter().map(|s| sa[s] - sb[s]).collect();
    let (mut first, mut second) = (a, b);
    if diff.iter().sum::<f64>() < 0.0 {
        diff.iter_mut().for_each(|d| *d = -*d);
        (first, second) = (b, a);
    }
    let (mean, ci) = mean_ci(&diff);
    let count = |f: fn(f64) -> bool| diff.iter().filter(|&&d| f(d)).count();
    Some(json!({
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
    }))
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
        assert!(mean_ci(&[]).0.is_nan());
    }

    #[test]
    fn t_quantiles_past_the_table_continue_it() {
        // Published values past the table's 30 degrees of freedom.
        assert!((t975(31) - 2.0395).abs() < 2e-4, "{}", t975(31));
        assert!((t975(39) - 2.0227).abs() < 2e-4, "{}", t975(39));
        assert!((t975(120) - 1.9799).abs() < 2e-4, "{}", t975(120));
        assert!(t975(31) < t975(30) && t975(31) > t975(32));
    }

    fn row(env: &str, label: &str, seeds: &[u64], success: &[f64]) -> Value {
        json!({"env": env, "method": label, "label": label, "seeds": seeds, "success": success})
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
        assert_eq!(p["seeds"], json!([1, 2, 3]));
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
        assert!(paired(&rows[0], &rows[2]).is_none());
    }

    #[test]
    fn a_seed_found_twice_counts_once() {
        let rows = [
            row("E", "a", &[0, 0, 1], &[1.0, 0.0, 1.0]),
            row("E", "b", &[0, 1], &[0.5, 0.5]),
        ];
        let p = paired_rows(&rows);
        assert_eq!(p[0]["seeds"], json!([0, 1]));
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

    #[test]
    fn the_mean_curve_has_a_band_over_the_runs_at_each_point() {
        let a = [(0.0, 0.0), (10.0, 0.5)];
        let b = [(0.0, 0.2), (10.0, 1.0), (20.0, 1.0)];
        let c = mean_curve("E", "m", [&a[..], &b[..]]);
        assert_eq!(c.points, vec![(0.0, 0.1), (10.0, 0.75), (20.0, 1.0)]);
        let (m, h) = mean_ci(&[0.5, 1.0]);
        assert_eq!(c.band[1], (10.0, (m - h).max(0.0), (m + h).min(1.0)));
        // One run at 20: no interval.
        assert_eq!(c.band[2], (20.0, 1.0, 1.0));
    }

    fn write_run(dir: &Path, method: &str, seed: u64, success: f64, curve: &[(u64, f64)]) {
        std::fs::create_dir_all(dir).unwrap();
        let result = json!({"env": "E", "method": method, "seed": seed, "success_rate": success,
            "env_steps": curve.last().map_or(0, |p| p.0), "total_s": 2.0,
            "final_eval": {"episodes": 10}});
        std::fs::write(dir.join("result.json"), result.to_string()).unwrap();
        let mut lines = String::new();
        for &(steps, s) in curve {
            let row = CurveRow {
                env_steps: steps,
                eval: Some(crate::EvalStats {
                    success_rate: s,
                    ..Default::default()
                }),
                ..Default::default()
            };
            lines.push_str(&serde_json::to_string(&row).unwrap());
            lines.push('\n');
        }
        std::fs::write(dir.join("curve.jsonl"), lines).unwrap();
    }

    #[test]
    fn collect_groups_the_runs_of_a_directory_by_env_and_method() {
        let t = tempfile::tempdir().unwrap();
        write_run(
            &t.path().join("mpg/seed0"),
            "mpg",
            0,
            0.8,
            &[(0, 0.0), (100, 0.8)],
        );
        write_run(
            &t.path().join("mpg/seed1"),
            "mpg",
            1,
            0.6,
            &[(0, 0.2), (100, 0.6)],
        );
        write_run(&t.path().join("bc/seed0"), "bc", 0, 0.1, &[]);
        write_run(&t.path().join("bc/seed1"), "bc", 1, 0.3, &[]);
        // A checkpoint's files are not runs.
        write_run(&t.path().join("mpg/seed1/checkpoint"), "mpg", 9, 1.0, &[]);
        let r = collect(&[t.path().to_path_buf()]).unwrap();
        let labels: Vec<&str> = r
            .rows
            .iter()
            .map(|r| r["label"].as_str().unwrap())
            .collect();
        assert_eq!(labels, ["bc", "mpg"]);
        let mpg = &r.rows[1];
        assert_eq!(mpg["seeds"], json!([0, 1]));
        let (m, c) = mean_ci(&[0.8, 0.6]);
        assert_eq!(
            (mpg["mean"].as_f64(), mpg["ci95"].as_f64()),
            (Some(m), Some(c))
        );
        assert_eq!(r.curves[1].points, vec![(0.0, 0.1), (100.0, 0.7)]);
        assert!(r.curves[0].points.is_empty());
        assert_eq!(r.paired.len(), 1);
        assert_eq!(r.paired[0]["a"], "mpg");
        let empty = tempfile::tempdir().unwrap();
        assert!(collect(&[empty.path().to_path_buf()]).is_err());
        std::fs::write(t.path().join("bc/seed1/result.json"), "{\"env\":").unwrap();
        let e = collect(&[t.path().to_path_buf()]).unwrap_err().to_string();
        assert!(e.contains("not a result file"), "{e}");
    }
}
