//! `mpg train`, `mpg experiment` and `mpg report` end to end on the grid world.
#![allow(clippy::unwrap_used)]

use std::path::Path;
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

/// Small networks and budget: this checks the plumbing, not learning.
const SMALL: &str = r#"{"train": {"num_envs": 4, "rollout_steps": 64, "policy_hidden": [32, 32],
  "critic_hidden": [32, 32], "bc": {"pretrain_steps": 20}, "eval": {"episodes": 4,
  "every_iterations": 2}}, "reward": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8,
  "batch_size": 32}, "loop": {"pretrain_steps": 5, "warmup_steps": 256,
  "updates_per_iteration": 2}}"#;

fn train(data: &Path, out: &Path, method: &str, extra: &[&str]) -> (i32, String, String) {
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec![
        "train",
        "MPG-GridCorners-BottomLeft-v0",
        "--method",
        method,
        "--steps",
        "1024",
        "--data",
        d,
        "--out",
        o,
        "--config",
        SMALL,
        "--json",
    ];
    args.extend_from_slice(extra);
    mpg(&args)
}

#[test]
fn train_runs_end_to_end_and_writes_a_valid_result() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let (code, stdout, stderr) = train(&data, &out, "mpg", &[]);
    assert_eq!(code, 0, "{stderr}");
    // --json: one JSON line, no progress output.
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["method"], "mpg");
    assert_eq!(v["env_steps"], 1024);
    assert!(v["loop_env_steps_per_s"].as_f64().unwrap() > 0.0);
    // The learned reward reports its parts; together they are within the reward step.
    let lt = &v["loop_time"];
    let secs = |k: &str| lt[k].as_f64().unwrap();
    for k in [
        "rollout_s",
        "reward_s",
        "update_s",
        "disc_s",
        "prox_s",
        "score_s",
    ] {
        assert!(secs(k) > 0.0, "{k} in {lt}");
    }
    assert!(
        secs("disc_s") + secs("prox_s") + secs("score_s") <= secs("reward_s"),
        "{lt}"
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    assert_eq!(r["method"], "mpg");
    assert_eq!(r["env"], "MPG-GridCorners-BottomLeft-v0");
    let s = r["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&s));
    // The grid's proximity is held against the exact LP at every evaluation after the first.
    let curve = std::fs::read_to_string(out.join("curve.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = curve
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let lp: Vec<f64> = (rows.iter())
        .filter_map(|r| r["reward_stats"]["prox_lp_mae"].as_f64())
        .collect();
    assert!(
        !lp.is_empty() && lp.iter().all(|e| (0.0..=1.0).contains(e)),
        "{lp:?}"
    );
    assert!(
        rows.iter()
            .any(|r| r["reward_stats"]["prox_rank_true"].is_f64())
    );
    assert_eq!(r["run_config"]["reward"]["method"], "mpg");
    assert_eq!(
        r["target_demos"][0], 1,
        "suite.md: 1 target demo on the grid"
    );
    assert_eq!(r["pool"][0], 3, "the three other corners");
    assert!(r["reward_pretrain"]["disc_steps"].as_u64().unwrap() > 0);
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert!(csv.starts_with("iteration,env_steps,"));
    assert_eq!(
        csv.lines().count(),
        1 + 1 + 4,
        "header, pre-training eval, 4 iterations"
    );
    assert!(
        std::fs::read(out.join("curve.png"))
            .unwrap()
            .starts_with(b"\x89PNG")
    );
    // TensorBoard's events: the file version, then a record per curve row.
    let steps = |f: &Path| -> Vec<i64> {
        let (ev, torn) = mpg_train::tensorboard::read_events(&std::fs::read(f).unwrap()).unwrap();
        assert!(!torn);
        ev.iter().map(|e| e.step).collect()
    };
    let tb = out.join("tb");
    let files = || -> Vec<std::path::PathBuf> {
        let mut v: Vec<_> = std::fs::read_dir(&tb)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    assert_eq!(files().len(), 1);
    assert_eq!(steps(&files()[0]), [0, 0, 256, 512, 768, 1024]);
    // The demos were generated into --data, and a second run loads them.
    assert!(
        data.join("MPG-GridCorners-BottomLeft-v0.target.json")
            .exists()
    );
    assert!(data.join("MPG-GridCorners-TopRight-v0.pool.json").exists());

    // --resume with a larger budget continues from the checkpoint.
    let (code, stdout, stderr) = mpg(&[
        "train",
        "MPG-GridCorners-BottomLeft-v0",
        "--steps",
        "1536",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--config",
        SMALL,
        "--resume",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["resumed"], true);
    assert_eq!(v["env_steps"], 1536);
    // A resumed session writes a file of its own, from the checkpoint on.
    let f = files();
    assert_eq!(f.len(), 2, "{f:?}");
    let resumed = f.iter().map(|p| steps(p)).find(|s| s.len() < 6).unwrap();
    assert_eq!(resumed, [0, 1280, 1536]);
}

#[test]
fn experiment_runs_the_grid_and_reports_it() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("grid"));
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let args = [
        "experiment",
        "--env",
        "MPG-GridCorners-BottomLeft-v0",
        "--methods",
        "bc,gail",
        "--seeds",
        "2",
        "--steps",
        "512",
        "--jobs",
        "2",
        "--data",
        d,
        "--out",
        o,
        "--config",
        SMALL,
        "--json",
    ];
    let (code, stdout, stderr) = mpg(&args);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["failed"], 0);
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    assert!(runs.iter().all(|r| r["status"] == "ok"), "{v}");
    let rows = v["report"]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        assert_eq!(r["seeds"], serde_json::json!([0, 1]), "{r}");
        assert_eq!(r["final_episodes"], serde_json::json!([50, 50]), "{r}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("| MPG-GridCorners-BottomLeft-v0 | gail |"),
        "{md}"
    );
    assert!(
        std::fs::read(out.join("curves-MPG-GridCorners-BottomLeft-v0.png"))
            .unwrap()
            .starts_with(b"\x89PNG")
    );
    // --resume keeps the finished runs; the report of the same runs is the same.
    let mut again = args.to_vec();
    again.push("--resume");
    let (code, stdout, stderr) = mpg(&again);
    assert_eq!(code, 0, "{stderr}");
    let w: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let kept = w["runs"].as_array().unwrap();
    assert!(kept.iter().all(|r| r["status"] == "kept"), "{w}");
    assert_eq!(w["report"]["rows"], v["report"]["rows"]);
    // `mpg report` alone reads the same directory.
    let (code, stdout, stderr) = mpg(&["report", o, "--json"]);
    assert_eq!(code, 0, "{stderr}");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(r["rows"], v["report"]["rows"]);
    // The two methods ran on the same seeds: one paired comparison, over both.
    let paired = r["paired"].as_array().unwrap();
    assert_eq!(paired.len(), 1, "{r}");
    assert_eq!(paired[0]["seeds"], serde_json::json!([0, 1]));
    // Two directories: a row per method and directory, the report written where asked.
    let both = dir.path().join("both");
    let (code, stdout, stderr) = mpg(&[
        "report",
        out.join("bc").to_str().unwrap(),
        out.join("gail").to_str().unwrap(),
        "--out",
        both.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let b: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let labels: Vec<&str> = b["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["label"].as_str().unwrap())
        .collect();
    assert_eq!(labels.len(), 2);
    assert!(labels.iter().all(|l| l.contains('(')), "{labels:?}");
    assert_eq!(b["paired"][0]["mean"], paired[0]["mean"]);
    assert!(both.join("report.md").exists());
    // A directory without runs is an error, not an empty report.
    let (code, _, stderr) = mpg(&["report", o, d]);
    assert_ne!(code, 0);
    assert!(stderr.contains("no result.json"), "{stderr}");
}

#[test]
fn print_config_shows_the_resolved_config_and_reads_back() {
    let (code, out, err) = mpg(&["train", "MPG-Maze2D-v0", "--print-config"]);
    assert_eq!(code, 0, "{err}");
    let c: serde_json::Value = serde_json::from_str(&out).unwrap();
    // The family's own defaults, not the generic ones.
    assert_eq!(c["train"]["ppo"]["init_std"], 0.2);
    assert_eq!(c["train"]["rollout_steps"], 1024);
    let (code, out2, _) = mpg(&[
        "train",
        "MPG-Maze2D-v0",
        "--print-config",
        "--seed",
        "7",
        "--steps",
        "5000",
        "--config",
        r#"{"train": {"ppo": {"epochs": 3}}}"#,
    ]);
    assert_eq!(code, 0);
    let c2: serde_json::Value = serde_json::from_str(&out2).unwrap();
    assert_eq!(
        (&c2["train"]["seed"], &c2["train"]["total_env_steps"]),
        (&serde_json::json!(7), &serde_json::json!(5000))
    );
    assert_eq!(c2["train"]["ppo"]["epochs"], 3);
    // The printout is a complete config file: fed back, it prints itself.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.json");
    std::fs::write(&file, &out2).unwrap();
    let (code, out3, _) = mpg(&[
        "train",
        "MPG-Maze2D-v0",
        "--print-config",
        "--seed",
        "7",
        "--config",
        file.to_str().unwrap(),
    ]);
    assert_eq!((code, out3), (0, out2));
    // It trains nothing and writes nothing.
    assert!(!Path::new("runs/MPG-Maze2D-v0/mpg-s7").exists());
}

#[test]
fn bad_methods_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let (code, _, stderr) = train(&data, &out, "mgp", &[]);
    assert_eq!(code, 2);
    assert!(stderr.contains("unknown method `mgp`"), "{stderr}");
    assert!(stderr.contains("no-multitask"), "{stderr}");
}

#[test]
fn democond_bc_pretrains_on_the_pool_and_runs_no_rl() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let (code, stdout, stderr) = train(&data, &out, "democond-bc", &[]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["method"], "democond-bc");
    assert_eq!(v["env_steps"], 0);
    assert!(v["files"]["democond"].is_string(), "{v}");
    assert!(v["files"].get("checkpoint").is_none(), "{v}");
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("democond.json")).unwrap()).unwrap();
    let pool = &stats["democond"]["pool"];
    assert!(pool["steps"].as_u64().unwrap() > 0, "{stats}");
    assert!(
        pool["final_loss"].as_f64() < pool["initial_loss"].as_f64(),
        "{stats}"
    );
}

/// Transformer-BC trains as DemoConditioned-BC does (no RL), writes its stats and a policy
/// that loads back and acts.
#[test]
fn transformer_bc_pretrains_on_the_pool_and_saves_its_policy() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let config = SMALL.replacen(
        '{',
        r#"{"transformer_bc": {"pool_steps": 300, "finetune_steps": 100, "d_model": 16,
          "heads": 2, "ff": 32, "demo_len": 10, "hidden": [32]}, "#,
        1,
    );
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let (code, stdout, stderr) = mpg(&[
        "train",
        "MPG-GridCorners-BottomLeft-v0",
        "--method",
        "transformer-bc",
        "--data",
        d,
        "--out",
        o,
        "--config",
        &config,
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["method"], "transformer-bc");
    assert_eq!(v["env_steps"], 0);
    assert!(v["files"]["transformer_bc"].is_string(), "{v}");
    assert!(v["files"]["transformer_bc_policy"].is_string(), "{v}");
    assert!(v["files"].get("checkpoint").is_none(), "{v}");
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("transformer_bc.json")).unwrap()).unwrap();
    let pool = &stats["transformer_bc"]["pool"];
    assert_eq!(pool["steps"], 300, "{stats}");
    assert!(
        pool["final_loss"].as_f64() < pool["initial_loss"].as_f64(),
        "{stats}"
    );
    let result: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    assert_eq!(result["run_config"]["transformer_bc"]["d_model"], 16);
    let (mut policy, env, _) =
        mpg_train::transformer_bc::load(&out.join("transformer_bc_policy")).unwrap();
    assert_eq!(env, "MPG-GridCorners-BottomLeft-v0");
    let mut action = [0.0f32];
    mpg_envs::Policy::act(&mut policy, &[1.0, 1.0, 0.0], &mut action).unwrap();
    assert!((0.0..4.0).contains(&action[0]), "{action:?}");
    // `mpg eval --policy` on the run's held-out seeds repeats its final evaluation.
    let stem = out.join("transformer_bc_policy.safetensors");
    let (code, stdout, stderr) = mpg(&[
        "eval",
        "MPG-GridCorners-BottomLeft-v0",
        "--policy",
        stem.to_str().unwrap(),
        "--episodes",
        "50",
        "--seed",
        "1000000000",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(result["final_eval"]["episodes"], 50);
    assert_eq!(e["success_rate"], v["success_rate"]);
    let (code, _, stderr) = mpg(&["eval", "MPG-Maze2D-v0", "--policy", stem.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(stderr.contains("spaces differ"), "{stderr}");
}

#[test]
fn bc_trains_no_rl() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let (code, stdout, stderr) = train(&data, &out, "bc", &[]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["method"], "bc");
    assert_eq!(v["env_steps"], 0);

    // `mpg eval --policy` on the trainer's held-out seeds repeats its final evaluation (50
    // episodes by default, more than the curve's 4).
    let policy = out.join("policy.safetensors");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("result.json")).unwrap()).unwrap();
    assert_eq!(r["final_eval"]["episodes"], 50);
    let (code, stdout, stderr) = mpg(&[
        "eval",
        "MPG-GridCorners-BottomLeft-v0",
        "--policy",
        policy.to_str().unwrap(),
        "--episodes",
        "50",
        "--seed",
        "1000000000",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(e["success_rate"], v["success_rate"]);
    // A policy of another family's spaces is refused with one line.
    let (code, _, stderr) = mpg(&[
        "eval",
        "MPG-Maze2D-v0",
        "--policy",
        policy.to_str().unwrap(),
    ]);
    assert_ne!(code, 0);
    assert!(stderr.contains("spaces differ"), "{stderr}");
    let png = dir.path().join("bc.png");
    let (code, _, stderr) = mpg(&[
        "render",
        "MPG-GridCorners-BottomLeft-v0",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
}

#[test]
fn heatmap_draws_the_grid_maps_and_refuses_other_families() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("maps"));
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let (code, stdout, stderr) =
        mpg(&["heatmap", "--steps", "5", "--data", d, "--out", o, "--json"]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert!(v["proximity_png"].is_string(), "{v}");
    for f in ["discriminator.png", "proximity.png"] {
        let bytes = std::fs::read(out.join(f)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{f}");
    }
    let maps: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("maps.json")).unwrap()).unwrap();
    let rows = maps["discriminator"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| r.as_array().unwrap().len() == 6));
    // The map against the exact LP and the true distance, over every cell.
    let t = &maps["against_truth"];
    assert_eq!(t["cells"], 36, "{t}");
    let rho = t["prox_rank_true"].as_f64().unwrap();
    assert!((-1.0..=1.0).contains(&rho), "{t}");
    let mae = t["prox_lp_mae"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&mae), "{t}");
    let (code, _, stderr) = mpg(&["heatmap", "MPG-DoorLock-v0", "--data", d, "--out", o]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("neither a grid-corners nor a Maze2D env"),
        "{stderr}"
    );
}

#[test]
fn a_trained_run_is_drawn_and_scored_from_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let (code, _, stderr) = train(&data, &out, "mpg", &[]);
    assert_eq!(code, 0, "{stderr}");
    let ckpt = out.join("checkpoint");
    let maps = dir.path().join("maps");
    let (c, m) = (ckpt.to_str().unwrap(), maps.to_str().unwrap());
    // The run's demos: the map is held against the truth from them (and nothing is written
    // into the working directory).
    let d = data.to_str().unwrap();
    let (code, stdout, stderr) = mpg(&[
        "heatmap",
        "--checkpoint",
        c,
        "--data",
        d,
        "--out",
        m,
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert!(v["proximity_log10_png"].is_string(), "{v}");
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(maps.join("maps.json")).unwrap()).unwrap();
    assert_eq!(doc["env"], "MPG-GridCorners-BottomLeft-v0");
    assert_eq!(doc["source"]["checkpoint"], c);
    let p = doc["proximity"].as_array().unwrap();
    assert_eq!(p.len(), 6);
    assert!(
        p.iter()
            .flat_map(|r| r.as_array().unwrap())
            .all(|x| (0.0..=1.0).contains(&x.as_f64().unwrap()))
    );
    // The checkpoint is of one env: naming another is refused.
    let (code, _, stderr) = mpg(&[
        "heatmap",
        "MPG-GridCorners-TopRight-v0",
        "--checkpoint",
        c,
        "--out",
        m,
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("the checkpoint is of"), "{stderr}");
    let (code, _, stderr) = mpg(&["heatmap", "--checkpoint", m, "--out", m]);
    assert_eq!(code, 2);
    assert!(stderr.contains("neither a reward checkpoint"), "{stderr}");
    // What a checkpoint fixes cannot be asked for beside it.
    let (code, _, _) = mpg(&["heatmap", "--checkpoint", c, "--method", "gail", "--out", m]);
    assert_ne!(code, 0);

    // `mpg rollout` with the trained policy and its reward: one score per step, the
    // reward as the model scores it, and the same bits twice.
    let policy = out.join("policy.safetensors");
    let args = [
        "rollout",
        "MPG-GridCorners-BottomLeft-v0",
        "--policy",
        policy.to_str().unwrap(),
        "--reward",
        c,
        "--steps",
        "30",
        "--format",
        "json",
    ];
    let (code, stdout, stderr) = mpg(&args);
    assert_eq!(code, 0, "{stderr}");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let steps = r["observations"].as_array().unwrap().len() - 1;
    assert!(steps >= 1);
    for k in ["reward", "discriminator", "proximity", "proximity_next"] {
        assert_eq!(r["scores"][k].as_array().unwrap().len(), steps, "{k}");
    }
    let dg = &r["scores"]["diagnostics"];
    let share = dg["prox_violation_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share), "{dg}");
    assert!(dg["steps_ranked"].as_u64().unwrap() <= steps as u64, "{dg}");
    let (_, again, _) = mpg(&args);
    assert_eq!(stdout, again);
    let (code, _, stderr) = mpg(&[&args[..6], &["--format", "bits"]].concat());
    assert_eq!(code, 2);
    assert!(stderr.contains("--reward needs --format json"), "{stderr}");
}

/// PEMIRL meta-trains over the grid preset's corners (its envs, not only their demos),
/// writes the run's files, names its tasks, and saves a policy that `mpg eval` replays as
/// the final evaluation; a resumed finished run keeps its result.
#[test]
fn pemirl_meta_trains_over_the_pool_tasks_and_saves_a_plain_policy() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("data"), dir.path().join("run"));
    let config = SMALL.replacen(
        '{',
        r#"{"pemirl": {"policy_hidden": [32], "reward_hidden": [32], "context_dim": 4,
          "encoder_hidden": 16, "demo_len": 8, "batch_size": 32, "groups": 4}, "#,
        1,
    );
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    let args = [
        "train",
        "MPG-GridCorners-BottomLeft-v0",
        "--method",
        "pemirl",
        "--steps",
        "2048",
        "--data",
        d,
        "--out",
        o,
        "--config",
        &config,
        "--json",
    ];
    let (code, stdout, stderr) = mpg(&args);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["method"], "pemirl");
    assert_eq!(v["env_steps"], 2048);
    let read = |f: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join(f)).unwrap()).unwrap()
    };
    let tasks = read("pemirl.json")["pemirl"]["tasks"].clone();
    let tasks = tasks.as_array().unwrap();
    assert_eq!(tasks[0], "MPG-GridCorners-BottomLeft-v0");
    assert!(tasks.len() >= 2, "{tasks:?}");
    let result = read("result.json");
    assert_eq!(result["config"]["policy_hidden"], serde_json::json!([32]));
    assert_eq!(result["run_config"]["pemirl"]["context_dim"], 4);
    let curve = std::fs::read_to_string(out.join("curve.jsonl")).unwrap();
    assert_eq!(curve.lines().count(), 8, "2048 steps of 4 × 64");
    let stem = out.join("policy.safetensors");
    let (code, stdout, stderr) = mpg(&[
        "eval",
        "MPG-GridCorners-BottomLeft-v0",
        "--policy",
        stem.to_str().unwrap(),
        "--episodes",
        "50",
        "--seed",
        "1000000000",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let e: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(e["success_rate"], v["success_rate"]);
    let mut resumed = args.to_vec();
    resumed.push("--resume");
    let (code, stdout2, stderr) = mpg(&resumed);
    assert_eq!(code, 0, "{stderr}");
    let v2: serde_json::Value = serde_json::from_str(stdout2.trim()).unwrap();
    assert_eq!(v2["success_rate"], v["success_rate"]);
}
