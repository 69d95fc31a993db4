//! The `mpg` binary end to end: acceptance checks of the foundation.
#![allow(clippy::unwrap_used)]

use std::process::Command;

fn mpg(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mpg"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s.trim()).unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

#[test]
fn envs_lists_the_suite() {
    let (code, out, _) = mpg(&["envs", "--json"]);
    assert_eq!(code, 0);
    let v = json(&out);
    let ids: Vec<&str> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    for id in [
        "MPG-Maze2D-v0",
        "MPG-Maze2D-Red-v0",
        "MPG-Maze2D-Green-v0",
        "MPG-Maze2D-Blue-v0",
        "MPG-Maze2D-Yellow-v0",
        "MPG-GridCorners-BottomLeft-v0",
        "MPG-GridCorners-BottomRight-v0",
        "MPG-GridCorners-TopLeft-v0",
        "MPG-GridCorners-TopRight-v0",
    ] {
        assert!(ids.contains(&id), "{id} missing from {ids:?}");
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "runs every expert for 100 episodes: cargo test --release"
)]
fn every_expert_reaches_95_percent() {
    let (_, out, _) = mpg(&["envs", "--json"]);
    for e in json(&out).as_array().unwrap() {
        let id = e["id"].as_str().unwrap();
        let (code, out, err) = mpg(&[
            "eval",
            id,
            "--policy",
            "expert",
            "--episodes",
            "100",
            "--seed",
            "0",
            "--json",
        ]);
        assert_eq!(code, 0, "{id}: {err}");
        let rate = json(&out)["success_rate"].as_f64().unwrap();
        assert!(rate >= 0.95, "{id}: expert success rate {rate}");
    }
}

#[test]
fn random_policy_rarely_solves_the_maze() {
    let (code, out, _) = mpg(&[
        "eval",
        "MPG-Maze2D-v0",
        "--policy",
        "random",
        "--episodes",
        "4",
        "--json",
    ]);
    assert_eq!(code, 0);
    let v = json(&out);
    assert!(v["success_rate"].as_f64().unwrap() < 0.5);
    assert_eq!(v["mean_length"].as_f64().unwrap(), 1500.0);
}

#[test]
fn demos_are_byte_identical_and_truncation_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = vec![];
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        let (code, _, err) = mpg(&[
            "demos",
            "MPG-Maze2D-Yellow-v0",
            "--episodes",
            "3",
            "--seed",
            "4",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(code, 0, "{err}");
        let npz = std::fs::read(out.join("MPG-Maze2D-Yellow-v0.npz")).unwrap();
        let meta = std::fs::read(out.join("MPG-Maze2D-Yellow-v0.json")).unwrap();
        bytes.push((npz, meta));
    }
    assert_eq!(bytes[0], bytes[1]);
    let stem = dir.path().join("a").join("MPG-Maze2D-Yellow-v0");
    let (code, out, _) = mpg(&["inspect", stem.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    assert_eq!(json(&out)["episodes"], 3);
    let npz = dir.path().join("a").join("MPG-Maze2D-Yellow-v0.npz");
    let full = std::fs::read(&npz).unwrap();
    std::fs::write(&npz, &full[..full.len() / 2]).unwrap();
    let (code, _, err) = mpg(&["inspect", stem.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("MPG-Maze2D-Yellow-v0.npz"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn demos_until_the_horizon_keep_the_expert_after_success() {
    let dir = tempfile::tempdir().unwrap();
    let mut lengths = vec![];
    for (run, flag) in [("stop", None), ("hold", Some("--until-horizon"))] {
        let out = dir.path().join(run);
        let mut args = vec![
            "demos",
            "MPG-GridCorners-BottomLeft-v0",
            "--episodes",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ];
        args.extend(flag);
        let (code, _, err) = mpg(&args);
        assert_eq!(code, 0, "{err}");
        let stem = out.join("MPG-GridCorners-BottomLeft-v0");
        let (code, o, _) = mpg(&["inspect", stem.to_str().unwrap(), "--json"]);
        assert_eq!(code, 0);
        let v = json(&o);
        assert_eq!(v["success_rate"], 1.0);
        lengths.push(v["mean_length"].as_f64().unwrap());
    }
    // The grid's horizon is 50; its expert reaches a corner in fewer steps.
    assert!(lengths[0] < 50.0, "{lengths:?}");
    assert_eq!(lengths[1], 50.0);
}

#[test]
fn preset_builds_target_and_pool() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = mpg(&[
        "demos",
        "--preset",
        "grid",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let index = json(&std::fs::read_to_string(dir.path().join("preset.json")).unwrap());
    assert_eq!(index["targets"][0]["episodes"], 1);
    assert_eq!(index["pool"].as_array().unwrap().len(), 3);
    let stem = dir.path().join("MPG-GridCorners-TopRight-v0.pool");
    let (code, out, _) = mpg(&["inspect", stem.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    assert_eq!(json(&out)["episodes"], 200);
}

#[test]
fn pool_options_reach_the_pool_only() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (code, _, err) = mpg(&[
        "demos",
        "--preset",
        "grid",
        "--pool-options",
        r#"{"horizon": 40}"#,
        "--out",
        d.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let meta = |name: &str| json(&std::fs::read_to_string(d.join(name)).unwrap());
    let pool = meta("MPG-GridCorners-TopRight-v0.pool.json");
    assert_eq!(pool["options"]["horizon"], 40, "{pool}");
    let index = meta("preset.json");
    let target = index["targets"][0]["id"].as_str().unwrap().to_string();
    let target = meta(&format!("{target}.target.json"));
    assert!(target["options"]["horizon"].is_null(), "{target}");
    assert_eq!(index["pool_options"]["horizon"], 40);
    assert!(index["options"]["horizon"].is_null());
    // Without --preset there is no pool to give options to.
    let (code, _, err) = mpg(&[
        "demos",
        "MPG-GridCorners-TopRight-v0",
        "--pool-options",
        "{}",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    // Options the family rejects are an error before anything is written.
    let bad = dir.path().join("bad");
    let (code, _, err) = mpg(&[
        "demos",
        "--preset",
        "grid",
        "--pool-options",
        r#"{"success_radius": 1.0}"#,
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("success_radius"), "{err}");
    assert!(!bad.exists() || std::fs::read_dir(&bad).unwrap().next().is_none());
}

#[test]
fn bad_input_exits_nonzero_with_one_line() {
    for args in [
        vec!["eval", "MPG-Nope-v0"],
        vec!["eval", "MPG-Maze2D-v0", "--options", r#"{"horizn": 5}"#],
        vec!["eval", "MPG-Maze2D-v0", "--policy", "telepathy"],
        vec!["eval", "MPG-Maze2D-v0", "--options", "{not json"],
        vec!["bench", "env", "MPG-Nope-v0"],
        vec!["demos", "--preset", "nope", "--out", "/tmp/x"],
    ] {
        let (code, _, err) = mpg(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("mpg: error: "), "{err}");
    }
}

#[cfg(unix)]
#[test]
fn a_reader_that_hangs_up_ends_output_without_a_panic() {
    use std::io::Read;
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_mpg"))
        .args(["rollout", "MPG-Maze2D-v0", "--steps", "1500"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read one line, then hang up, as `| head -1` does; 1 500 lines overfill the pipe.
    let mut stdout = child.stdout.take().unwrap();
    let mut byte = [0u8; 1];
    while stdout.read(&mut byte).unwrap() == 1 && byte[0] != b'\n' {}
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{err}");
}

#[test]
fn bench_reports_steps_per_sec() {
    let (code, out, _) = mpg(&[
        "bench",
        "env",
        "MPG-Maze2D-v0",
        "--steps",
        "20000",
        "--json",
    ]);
    assert_eq!(code, 0);
    assert!(json(&out)["steps_per_sec"].as_f64().unwrap() > 0.0);
    let (code, out, _) = mpg(&[
        "bench",
        "env",
        "MPG-Maze2D-v0",
        "--vec",
        "8",
        "--steps",
        "8000",
        "--json",
    ]);
    assert_eq!(code, 0);
    assert_eq!(json(&out)["num_envs"], 8);
}

#[test]
fn bench_reward_reports_transitions_per_sec() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap();
    let (code, out, err) = mpg(&[
        "bench",
        "reward",
        "--env",
        "MPG-GridCorners-BottomLeft-v0",
        "--batch",
        "300",
        "--seconds",
        "0.2",
        "--data",
        data,
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["batch"], 300);
    assert_eq!(v["method"], "mpg");
    assert!(v["transitions_per_sec"].as_f64().unwrap() > 0.0);
    assert!(v["calls"].as_u64().unwrap() >= 1);
    // d's MLP, its head and p on s and s': at least the two 256x256 layers of each.
    assert!(v["flops_per_transition"].as_u64().unwrap() > 4 * 2 * 256 * 256);
    for args in [
        vec!["bench", "reward", "--batch", "0", "--data", data],
        vec!["bench", "reward", "--seconds", "nan", "--data", data],
        vec!["bench", "reward", "--method", "telepathy", "--data", data],
        vec!["bench", "reward", "--env", "MPG-Nope-v0", "--data", data],
    ] {
        let (code, _, err) = mpg(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.starts_with("mpg: error: "), "{err}");
    }
}
