//! `mpg study` end to end on the grid world, every kind at its `--quick` budget: the grid of
//! runs, the table and the plot, and a resume after a run is lost.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;

fn mpg(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_mpg"))
        .args(args)
        .output()
        .expect("run mpg");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

const ENV: &str = "MPG-GridCorners-BottomLeft-v0";

fn study(kind: &str, out: &Path, extra: &[&str]) -> serde_json::Value {
    let o = out.to_str().unwrap();
    let mut args = vec![
        "study", kind, "--env", ENV, "--quick", "--seeds", "2", "--out", o,
    ];
    args.extend_from_slice(extra);
    args.push("--json");
    let (code, stdout, stderr) = mpg(&args);
    assert_eq!(code, 0, "{kind}: {stderr}");
    serde_json::from_str(stdout.trim()).unwrap()
}

fn is_png(p: &Path) -> bool {
    std::fs::read(p).is_ok_and(|b| b.starts_with(b"\x89PNG"))
}

#[test]
fn every_study_runs_its_grid_and_writes_table_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    // (kind, points × methods)
    for (kind, cells) in [
        ("demos", 2),
        ("tasks", 2),
        ("lambda", 2),
        ("zeta", 2),
        ("ablation", 5),
        ("ample", 5),
    ] {
        let out = dir.path().join(kind);
        let v = study(kind, &out, &[]);
        assert_eq!(v["failed"], 0, "{kind}: {v}");
        let runs = v["runs"].as_array().unwrap();
        assert_eq!(runs.len(), cells * 2, "{kind}: {v}");
        let rows = v["study"]["rows"].as_array().unwrap();
        assert_eq!(rows.len(), cells, "{kind}: {v}");
        for r in rows {
            assert_eq!(r["seeds"], serde_json::json!([0, 1]), "{kind}: {r}");
            let m = r["mean"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&m), "{kind}: {r}");
        }
        let png = v["study"]["plot"]["png"].as_str().unwrap();
        assert!(is_png(Path::new(png)), "{kind}: {png}");
        let md = std::fs::read_to_string(out.join("study.md")).unwrap();
        assert!(md.contains(&format!("`mpg study {kind}`")), "{md}");
        let saved: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("study.json")).unwrap()).unwrap();
        assert_eq!(saved["rows"], v["study"]["rows"]);
    }
    // The swept studies pair every point with the first on the shared seeds.
    let lambda: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("lambda/study.json")).unwrap())
            .unwrap();
    let paired = lambda["paired_vs_first_point"].as_array().unwrap();
    assert_eq!(paired.len(), 1, "{lambda}");
    assert_eq!(paired[0]["point"], "lambda50");
    assert_eq!(paired[0]["against"], "lambda10");
    // The ablation pairs its methods with each other.
    let abl: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("ablation/study.json")).unwrap())
            .unwrap();
    assert_eq!(abl["paired_methods"].as_array().unwrap().len(), 10, "{abl}");
}

#[test]
fn a_study_resumes_and_reproduces_a_lost_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let first = study("demos", &out, &[]);
    // The run of one point and seed is lost (as if the study had been killed before it).
    let lost = out.join("demos10").join("mpg").join("seed1");
    std::fs::remove_dir_all(&lost).unwrap();
    let again = study("demos", &out, &["--resume"]);
    let runs = again["runs"].as_array().unwrap();
    let ran: Vec<_> = runs.iter().filter(|r| r["status"] == "ok").collect();
    assert_eq!(ran.len(), 1, "{again}");
    assert_eq!(ran[0]["dir"], lost.to_str().unwrap());
    assert_eq!(runs.iter().filter(|r| r["status"] == "kept").count(), 3);
    // Same seed, same config: the rerun ends where the lost run did.
    assert_eq!(again["study"]["rows"], first["study"]["rows"]);
}

#[test]
fn bad_studies_fail_before_any_run() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("s");
    let o = o.to_str().unwrap();
    for (args, needle) in [
        (vec!["tasks", "--values", "40"], "pool_tasks"),
        (vec!["demos", "--values", "2.5"], "whole numbers"),
        (vec!["lambda", "--values", "x"], "not a number"),
        (vec!["ablation", "--values", "1"], "--values does not apply"),
        (vec!["lambda", "--methods", "nope"], "nope"),
    ] {
        let mut a = vec!["study"];
        a.extend(args.iter().copied());
        a.extend(["--env", ENV, "--quick", "--out", o]);
        let (code, _, stderr) = mpg(&a);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    // Nothing ran: no run directory was made.
    assert!(!Path::new(o).join("lambda10").exists());
}

/// `--quick` makes one seed the default, not a cap: five asked for are five run.
#[test]
fn an_explicit_seed_count_holds_under_quick() {
    let dir = tempfile::tempdir().unwrap();
    for (seeds, want) in [(Some("5"), vec![0, 1, 2, 3, 4]), (None, vec![0])] {
        let out = dir.path().join(seeds.unwrap_or("default"));
        let o = out.to_str().unwrap();
        let mut args = vec![
            "study", "lambda", "--env", ENV, "--quick", "--values", "10", "--out", o, "--json",
        ];
        if let Some(n) = seeds {
            args.extend(["--seeds", n]);
        }
        let (code, stdout, stderr) = mpg(&args);
        assert_eq!(code, 0, "{stderr}");
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        let rows = v["study"]["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 1, "{v}");
        assert_eq!(rows[0]["seeds"], serde_json::json!(want), "{seeds:?}: {v}");
    }
}
