//! `mpg report DIR...`: the paper-style table (mean success ± 95% confidence interval over
//! seeds, Student's t) of every run under the directories, the paired differences between
//! its rows on the seeds they share, as report.md / report.json, and the mean learning
//! curves as PNG.
//!
//! The numbers come from `mpg_train::report` (shared with the server's dashboard, which
//! shows the same); this module writes them as markdown, JSON and PNG.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mpg_train::diagnostics::KEYS;
use mpg_train::plot::{PALETTE, Series, line_chart};
use mpg_train::report;
use serde_json::{Value, json};

use crate::train::train_err;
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

/// Collect every run under `dir`, write report.json, report.md and curves PNGs there, and
/// return the report.
pub fn build(dir: &Path) -> CliResult<Value> {
    build_many(&[dir.to_path_buf()], dir)
}

/// Collect every run under `dirs`, write report.json, report.md and curves PNGs into `out`,
/// and return the report. A row is (env, method) of one directory; with one directory its
/// label is the method, with several `method (dir)`.
pub fn build_many(dirs: &[PathBuf], out: &Path) -> CliResult<Value> {
    let report::Report {
        mut rows,
        paired,
        curves,
    } = report::collect(dirs).map_err(train_err)?;
    let mut by_env: BTreeMap<String, Vec<Series>> = BTreeMap::new();
    for (row, c) in rows.iter_mut().zip(curves) {
        let colour = PALETTE[by_env.get(&c.env).map_or(0, |v| v.len()) % PALETTE.len()].0;
        row["colour"] = json!(colour);
        by_env.entry(c.env).or_default().push(Series {
            label: c.label,
            points: c.points,
            band: c.band,
        });
    }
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

    #[test]
    fn paired_rows_print_as_a_lead_in_points() {
        let row = |label: &str, success: &[f64]| {
            serde_json::json!({"env": "E", "method": label, "label": label,
                "seeds": [1, 2, 3], "success": success})
        };
        let p = report::paired_rows(&[row("bc", &[0.2, 0.9, 0.4]), row("mpg", &[0.6, 0.9, 0.8])]);
        let md = markdown(&serde_json::json!({"rows": [], "paired": p}));
        assert!(md.contains("| E | mpg − bc | 3 | +26.7 ± "), "{md}");
    }
}
