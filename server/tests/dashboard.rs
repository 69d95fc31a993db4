//! The dashboard's JSON (`/dashboard/api/...`) over a directory of real runs: trained here
//! through `mpg_train::run`, the code `mpg train` runs, so the files are the ones a run
//! writes. The numbers are `mpg report`'s (`mpg_train::report`), a damaged run shows as
//! failed and leaves the rest as they were, and nothing outside the directory is read.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use mpg_server::{AppState, ServerConfig, app};
use mpg_train::learned::TrainMethod;
use mpg_train::run::{self, RunConfig};
use serde_json::Value;
use tower::ServiceExt;

const ENV: &str = "MPG-GridCorners-BottomLeft-v0";

/// Small networks and budget (as the CLI's tests train): the plumbing, not learning.
const SMALL: &str = r#"{"train": {"num_envs": 4, "rollout_steps": 64, "policy_hidden": [32, 32],
  "critic_hidden": [32, 32], "bc": {"pretrain_steps": 20}, "eval": {"episodes": 4,
  "every_iterations": 2}, "checkpoint_every": 2}, "reward": {"hidden": 32, "lstm_hidden": 16,
  "demo_len": 8, "batch_size": 32}, "loop": {"pretrain_steps": 5, "warmup_steps": 256,
  "updates_per_iteration": 2, "probe_episodes": 0}}"#;

/// Two seeds of `mpg` and of `bc`, trained once for every test (`<method>/seed<k>`, the
/// layout of `mpg experiment`).
fn trained() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // What `mpg` records from its build: the runs carry it.
        mpg_train::set_build_commit("0123abcd4567");
        let root = tempfile::tempdir().unwrap().keep();
        let data = run::prepare_data(&root.join("data"), ENV, &|_, _, _| {}).unwrap();
        let family = mpg_envs::registry::lookup(ENV).unwrap().family;
        let runs = root.join("runs");
        for method in ["mpg", "bc"] {
            for seed in 0..2 {
                let mut c = RunConfig::from_json_over(family, SMALL).unwrap();
                c.train.seed = seed;
                c.train.total_env_steps = 1024;
                let m: TrainMethod = method.parse().unwrap();
                let out = runs.join(method).join(format!("seed{seed}"));
                run::run(m, ENV, &c, &data, &out, false, &mut |_| {}).unwrap();
            }
        }
        runs
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), &dest).unwrap();
        }
    }
}

/// A copy of the trained runs this test may change.
fn runs_copy() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("runs");
    copy_dir(trained(), &dir);
    (t, dir)
}

fn router(runs: Option<&Path>, token: Option<&str>) -> axum::Router {
    let data = tempfile::tempdir().unwrap().keep();
    app(AppState::new(ServerConfig {
        data_dir: data,
        runs_dir: runs.map(Path::to_path_buf),
        token: token.map(String::from),
        ..Default::default()
    })
    .unwrap())
}

async fn get(r: &axum::Router, uri: &str) -> (StatusCode, Value) {
    common::call(r, "GET", uri, None).await
}

fn by_id<'a>(list: &'a Value, id: &str) -> &'a Value {
    list["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == id)
        .unwrap_or_else(|| panic!("no run {id} in {list}"))
}

#[tokio::test]
async fn the_runs_are_listed_with_what_their_files_say() {
    let (_t, dir) = runs_copy();
    let r = router(Some(&dir), None);
    let (s, list) = get(&r, "/dashboard/api/runs").await;
    assert_eq!(s, StatusCode::OK, "{list}");
    assert_eq!(list["runs"].as_array().unwrap().len(), 4, "{list}");
    for method in ["mpg", "bc"] {
        for seed in 0..2u64 {
            let id = format!("{method}/seed{seed}");
            let run = by_id(&list, &id);
            let result: Value =
                serde_json::from_slice(&std::fs::read(dir.join(&id).join("result.json")).unwrap())
                    .unwrap();
            assert_eq!(run["status"], "finished", "{run}");
            assert_eq!(run["method"], method);
            assert_eq!(run["env"], ENV);
            assert_eq!(run["seed"], seed);
            assert_eq!(run["experiment"], "");
            assert_eq!(run["final_success"], result["success_rate"]);
            assert_eq!(run["has_policy"], true, "{run}");
            assert_eq!(
                run["policy_iteration"],
                Value::Null,
                "the final policy: {run}"
            );
            assert_eq!(run["commit"], "0123abcd4567", "{run}");
            assert_eq!(result["commit"], "0123abcd4567");
        }
    }
    // The learned reward's checkpoint holds a reward model to draw; BC's holds none.
    assert_eq!(by_id(&list, "mpg/seed0")["has_maps"], true);
    assert_eq!(by_id(&list, "bc/seed0")["has_maps"], false);
    assert!(by_id(&list, "mpg/seed0")["evals"].as_u64().unwrap() >= 2);
}

#[tokio::test]
async fn the_report_is_mpg_reports() {
    let (_t, dir) = runs_copy();
    let r = router(Some(&dir), None);
    let (s, v) = get(&r, "/dashboard/api/report").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let expected =
        serde_json::to_value(mpg_train::report::collect(std::slice::from_ref(&dir)).unwrap())
            .unwrap();
    assert_eq!(v["report"], expected);
    assert_eq!(v["excluded"], serde_json::json!([]));
    assert_eq!(v["report"]["rows"].as_array().unwrap().len(), 2);
    // Every run is finished: the live per-method curves are the report's.
    let (_, c) = get(&r, "/dashboard/api/curves").await;
    assert_eq!(c["methods"], expected["curves"]);
    assert_eq!(c["runs"].as_array().unwrap().len(), 4);
    // Two methods on two shared seeds: their paired difference is the report's.
    let (s, cmp) = get(&r, &format!("/dashboard/api/compare?env={ENV}&a=mpg&b=bc")).await;
    assert_eq!(s, StatusCode::OK, "{cmp}");
    let p = &expected["paired"][0];
    assert_eq!(cmp["paired"], *p);
    assert_eq!(cmp["rows"][0]["label"], "mpg");
    let (s, _) = get(
        &r,
        &format!("/dashboard/api/compare?env={ENV}&a=mpg&b=gail"),
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn a_run_has_its_series_maps_and_an_episode() {
    let (_t, dir) = runs_copy();
    let r = router(Some(&dir), None);
    let (s, d) = get(&r, "/dashboard/api/run?id=mpg/seed0").await;
    assert_eq!(s, StatusCode::OK, "{d}");
    let series = d["series"].as_object().unwrap();
    let curve = std::fs::read_to_string(dir.join("mpg/seed0/curve.jsonl")).unwrap();
    let rows: Vec<mpg_train::CurveRow> = curve
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let evals = mpg_train::report::eval_points(&rows);
    assert_eq!(
        series["success"],
        serde_json::to_value(&evals).unwrap(),
        "{d}"
    );
    assert!(
        series.contains_key("reward_stats.disc_loss"),
        "{:?}",
        series.keys()
    );
    assert_eq!(series["reward_mean"].as_array().unwrap().len(), rows.len());
    // The reward's two components, on the evaluation rows after the first (which has no
    // rollout scored yet).
    for k in ["d_term_mean", "shaping_mean"] {
        let have = rows
            .iter()
            .filter(|r| r.reward_stats.contains_key(k))
            .count();
        assert_eq!(have, evals.len() - 1, "{k}");
        let got = series[&format!("reward_stats.{k}")]
            .as_array()
            .unwrap()
            .len();
        assert_eq!(got, have, "{k}");
    }

    let (s, m) = get(&r, "/dashboard/api/run/maps?id=mpg/seed0").await;
    assert_eq!(s, StatusCode::OK, "{m}");
    let d_map = m["discriminator"].as_array().unwrap();
    assert!(!d_map.is_empty());
    for v in d_map.iter().flat_map(|r| r.as_array().unwrap()) {
        let v = v.as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "d = {v}");
    }
    assert_eq!(m["proximity"].as_array().unwrap().len(), d_map.len());

    let (s, e) = get(&r, "/dashboard/api/run/episode?id=mpg/seed0").await;
    assert_eq!(s, StatusCode::OK, "{e}");
    let frames = e["frames"].as_u64().unwrap();
    assert!(frames >= 2, "{frames} frames");
    assert!(e["steps"].as_u64().unwrap() >= 1);
    let png = decode_base64(e["sheet_png"].as_str().unwrap());
    let dec = png::Decoder::new(std::io::Cursor::new(png));
    let reader = dec.read_info().unwrap();
    let info = reader.info();
    assert_eq!(info.width as u64, e["width"].as_u64().unwrap());
    assert_eq!(info.height as u64, frames * e["height"].as_u64().unwrap());
}

fn decode_base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let mut out = Vec::new();
    for chunk in s.as_bytes().chunks(4) {
        let n = chunk.iter().take_while(|&&c| c != b'=').count();
        let mut acc = 0u32;
        for (i, &c) in chunk[..n].iter().enumerate() {
            acc |= u32::from(val(c)) << (18 - 6 * i);
        }
        out.extend_from_slice(&acc.to_be_bytes()[1..n]);
    }
    out
}

/// A way to break a copy of a run.
type Damage = dyn Fn(&Path);

#[tokio::test]
async fn damaged_runs_show_as_failed_and_the_rest_as_before() {
    let (_t, dir) = runs_copy();
    let r = router(Some(&dir), None);
    let (_, before) = get(&r, "/dashboard/api/report").await;
    let damage: [(&str, &Damage); 5] = [
        ("csv", &|d: &Path| {
            let csv = std::fs::read(d.join("curve.csv")).unwrap();
            std::fs::write(d.join("curve.csv"), &csv[..csv.len() - 7]).unwrap();
        }),
        ("jsonl", &|d: &Path| {
            let j = std::fs::read(d.join("curve.jsonl")).unwrap();
            std::fs::write(d.join("curve.jsonl"), &j[..j.len() / 2]).unwrap();
        }),
        ("weights", &|d: &Path| {
            let st: Value =
                serde_json::from_slice(&std::fs::read(d.join("checkpoint/state.json")).unwrap())
                    .unwrap();
            let w = d.join("checkpoint").join(st["weights"].as_str().unwrap());
            let bytes = std::fs::read(&w).unwrap();
            std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
        }),
        ("result", &|d: &Path| {
            std::fs::write(d.join("result.json"), b"\x89PNG not json").unwrap();
        }),
        ("policy", &|d: &Path| {
            let p = std::fs::read(d.join("policy.safetensors")).unwrap();
            std::fs::write(d.join("policy.safetensors"), &p[..p.len() - 100]).unwrap();
        }),
    ];
    for (name, f) in &damage {
        let d = dir.join("bad").join(name);
        copy_dir(&dir.join("mpg/seed0"), &d);
        f(&d);
    }
    // Files that are no run's: beside the runs and inside one.
    std::fs::write(dir.join("notes.bin"), [0u8, 159, 146, 150]).unwrap();
    std::fs::write(dir.join("mpg/seed1/unknown.dat"), [7u8; 33]).unwrap();
    let (s, list) = get(&r, "/dashboard/api/runs").await;
    assert_eq!(s, StatusCode::OK, "{list}");
    for (name, _) in &damage {
        let run = by_id(&list, &format!("bad/{name}"));
        assert_eq!(run["status"], "failed", "{name}: {run}");
        let why = run["error"].as_str().unwrap();
        let file = match *name {
            "csv" => "curve.csv",
            "jsonl" => "curve.jsonl",
            "weights" => "weights-",
            "result" => "result.json",
            _ => "policy.safetensors",
        };
        assert!(why.contains(file), "{name}: {why}");
    }
    for id in ["mpg/seed0", "mpg/seed1", "bc/seed0", "bc/seed1"] {
        assert_eq!(by_id(&list, id)["status"], "finished", "{id}");
    }
    // The report counts the good runs alone, and as before.
    let (_, after) = get(&r, "/dashboard/api/report").await;
    assert_eq!(after["report"], before["report"]);
    assert_eq!(after["excluded"].as_array().unwrap().len(), damage.len());
    // A failed run's own view still answers where it can, and maps of a broken
    // checkpoint are a 409, not a 500.
    let (s, _) = get(&r, "/dashboard/api/run?id=bad/csv").await;
    assert_eq!(s, StatusCode::OK);
    let (s, e) = get(&r, "/dashboard/api/run/maps?id=bad/weights").await;
    assert_eq!(s, StatusCode::CONFLICT, "{e}");
    let (s, e) = get(&r, "/dashboard/api/run/episode?id=bad/policy").await;
    assert_eq!(s, StatusCode::CONFLICT, "{e}");
}

#[tokio::test]
async fn a_run_without_a_result_is_running_while_it_writes() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("runs");
    copy_dir(&trained().join("mpg/seed0"), &dir.join("live"));
    copy_dir(&trained().join("mpg/seed0"), &dir.join("dead"));
    for d in ["live", "dead"] {
        std::fs::remove_file(dir.join(d).join("result.json")).unwrap();
    }
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
    for f in ["", "curve.jsonl", "checkpoint/state.json"] {
        let p = dir.join("dead").join(f);
        std::fs::File::open(&p).unwrap().set_modified(old).unwrap();
    }
    let r = router(Some(&dir), None);
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    let live = by_id(&list, "live");
    assert_eq!(live["status"], "running", "{live}");
    // Method, env and seed come from the checkpoint before there is a result.
    assert_eq!(live["method"], "mpg");
    assert_eq!(live["env"], ENV);
    assert_eq!(live["seed"], 0);
    assert_eq!(live["final_success"], Value::Null);
    assert!(live["latest_success"].is_f64());
    // Its latest checkpoint's policy replays while it trains, and says which it is.
    let st: Value =
        serde_json::from_slice(&std::fs::read(dir.join("live/checkpoint/state.json")).unwrap())
            .unwrap();
    assert_eq!(live["has_policy"], true, "{live}");
    assert_eq!(live["policy_iteration"], st["iteration"], "{live}");
    assert_eq!(
        live["commit"], "0123abcd4567",
        "from the checkpoint: {live}"
    );
    let (s, e) = get(&r, "/dashboard/api/run/episode?id=live").await;
    assert_eq!(s, StatusCode::OK, "{e}");
    assert_eq!(e["iteration"], st["iteration"]);
    assert!(e["frames"].as_u64().unwrap() >= 2, "{e}");
    let dead = by_id(&list, "dead");
    assert_eq!(dead["status"], "failed", "{dead}");
    assert!(
        dead["error"].as_str().unwrap().contains("stopped"),
        "{dead}"
    );
    let (_, rep) = get(&r, "/dashboard/api/report").await;
    assert_eq!(rep["report"]["rows"], serde_json::json!([]));
    let (_, c) = get(&r, "/dashboard/api/curves").await;
    assert_eq!(c["runs"].as_array().unwrap().len(), 1);
    assert_eq!(c["methods"][0]["label"], "mpg");
    // A truncated checkpoint policy fails that run, naming the file.
    let stem = st["policy"].as_str().unwrap();
    let p = dir
        .join("live/checkpoint")
        .join(format!("{stem}.safetensors"));
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 64]).unwrap();
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    let live = by_id(&list, "live");
    assert_eq!(live["status"], "failed", "{live}");
    assert!(live["error"].as_str().unwrap().contains(stem), "{live}");
    let (s, _) = get(&r, "/dashboard/api/run/episode?id=live").await;
    assert_eq!(s, StatusCode::CONFLICT);
}

#[tokio::test]
async fn paths_outside_the_directory_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("runs");
    copy_dir(&trained().join("mpg/seed0"), &dir.join("inside"));
    // A run outside the directory, linked from inside it.
    copy_dir(&trained().join("bc/seed0"), &t.path().join("outside"));
    #[cfg(unix)]
    std::os::unix::fs::symlink(t.path().join("outside"), dir.join("link")).unwrap();
    // A run inside whose result is a link to a file outside.
    #[cfg(unix)]
    {
        copy_dir(&trained().join("bc/seed1"), &dir.join("linked-file"));
        let f = dir.join("linked-file/result.json");
        std::fs::rename(&f, t.path().join("secret.json")).unwrap();
        std::os::unix::fs::symlink(t.path().join("secret.json"), &f).unwrap();
    }
    let r = router(Some(&dir), None);
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    #[cfg(unix)]
    {
        let linked = by_id(&list, "linked-file");
        assert_eq!(linked["status"], "failed", "{linked}");
        assert!(
            linked["error"].as_str().unwrap().contains("symbolic link"),
            "{linked}"
        );
        assert_eq!(linked["final_success"], Value::Null);
        std::fs::remove_dir_all(dir.join("linked-file")).unwrap();
    }
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    let ids: Vec<&str> = list["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["inside"]);
    let abs = t.path().join("outside");
    for id in [
        "../outside",
        "inside/../../outside",
        "link",
        abs.to_str().unwrap(),
        "",
        "inside/checkpoint",
    ] {
        for route in ["run", "run/maps", "run/episode"] {
            let uri = format!("/dashboard/api/{route}?id={}", id.replace('/', "%2F"));
            let (s, v) = get(&r, &uri).await;
            assert_eq!(s, StatusCode::NOT_FOUND, "{uri}: {v}");
        }
    }
    let (s, _) = get(&r, "/dashboard/api/run?id=inside").await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = get(&r, "/dashboard/api/run?id=inside&path=/etc").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
}

async fn raw(r: &axum::Router, uri: &str, token: Option<&str>) -> (StatusCode, String, String) {
    let mut req = Request::builder().uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let resp = r
        .clone()
        .oneshot(req.body(Body::empty()).unwrap())
        .await
        .unwrap();
    let s = resp.status();
    let ct = resp
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body = resp.into_body().collect().await.unwrap().to_bytes();
    (s, ct, String::from_utf8_lossy(&body).into_owned())
}

#[tokio::test]
async fn the_api_takes_the_token_and_the_page_holds_no_data() {
    let (_t, dir) = runs_copy();
    let r = router(Some(&dir), Some("sesame"));
    let (s, _, _) = raw(&r, "/dashboard/api/runs", None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, _, _) = raw(&r, "/dashboard/api/runs", Some("wrong")).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, _, body) = raw(&r, "/dashboard/api/runs", Some("sesame")).await;
    assert_eq!(s, StatusCode::OK, "{body}");
    for (uri, ct) in [
        ("/dashboard", "text/html"),
        ("/dashboard/app.js", "text/javascript"),
        ("/dashboard/app.css", "text/css"),
    ] {
        let (s, got, body) = raw(&r, uri, None).await;
        assert_eq!(s, StatusCode::OK, "{uri}");
        assert!(got.starts_with(ct), "{uri}: {got}");
        assert!(!body.contains("seed0"), "{uri} holds a run's data");
    }
    // Everything the page loads is its own: no address of another host.
    let (_, _, page) = raw(&r, "/dashboard", None).await;
    let (_, _, js) = raw(&r, "/dashboard/app.js", None).await;
    for text in [&page, &js] {
        assert!(!text.contains("http://") && !text.contains("https://"));
    }
}

#[tokio::test]
async fn the_dashboard_is_off_without_a_runs_directory() {
    let r = router(None, None);
    for uri in [
        "/dashboard/api/runs",
        "/dashboard/api/report",
        "/dashboard/api/curves",
        "/dashboard/api/run?id=x",
    ] {
        let (s, v) = get(&r, uri).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{uri}");
        assert!(v.to_string().contains("--runs"), "{uri}: {v}");
    }
}

/// A Transformer-BC run saves its own policy: the dashboard replays that one.
#[tokio::test]
async fn a_transformer_bc_run_replays_its_own_policy() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("runs");
    let data = run::prepare_data(&t.path().join("data"), ENV, &|_, _, _| {}).unwrap();
    let family = mpg_envs::registry::lookup(ENV).unwrap().family;
    let c = RunConfig::from_json_over(
        family,
        r#"{"transformer_bc": {"pool_steps": 20, "finetune_steps": 10, "d_model": 16,
            "heads": 2, "blocks": 1, "ff": 16, "demo_len": 8, "hidden": [16]},
            "train": {"eval": {"episodes": 2}}}"#,
    )
    .unwrap();
    let out = dir.join("transformer-bc").join("seed0");
    let m: TrainMethod = "transformer-bc".parse().unwrap();
    run::run(m, ENV, &c, &data, &out, false, &mut |_| {}).unwrap();
    let r = router(Some(&dir), None);
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    let tbc = by_id(&list, "transformer-bc/seed0");
    assert_eq!(tbc["status"], "finished", "{tbc}");
    assert_eq!(tbc["method"], "transformer-bc");
    assert_eq!(tbc["has_policy"], true, "{tbc}");
    let (s, e) = get(&r, "/dashboard/api/run/episode?id=transformer-bc/seed0").await;
    assert_eq!(s, StatusCode::OK, "{e}");
    assert!(e["frames"].as_u64().unwrap() >= 2, "{e}");
    assert_eq!(e["iteration"], Value::Null);
}

/// A PEMIRL run (no checkpoint, its own loop) lists as finished with its curve, and its
/// saved policy, a plain actor-critic with the target's context folded in, replays.
#[tokio::test]
async fn a_pemirl_run_lists_and_replays() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("runs");
    let data = run::prepare_data(&t.path().join("data"), ENV, &|_, _, _| {}).unwrap();
    let family = mpg_envs::registry::lookup(ENV).unwrap().family;
    let c = RunConfig::from_json_over(
        family,
        r#"{"pemirl": {"policy_hidden": [16], "reward_hidden": [16], "context_dim": 4,
            "encoder_hidden": 8, "demo_len": 6, "batch_size": 16, "groups": 2},
            "train": {"total_env_steps": 1024, "num_envs": 4, "rollout_steps": 64,
            "eval": {"episodes": 2, "final_episodes": 2, "every_iterations": 2}}}"#,
    )
    .unwrap();
    let out = dir.join("pemirl").join("seed0");
    let m: TrainMethod = "pemirl".parse().unwrap();
    run::run(m, ENV, &c, &data, &out, false, &mut |_| {}).unwrap();
    let r = router(Some(&dir), None);
    let (_, list) = get(&r, "/dashboard/api/runs").await;
    let p = by_id(&list, "pemirl/seed0");
    assert_eq!(p["status"], "finished", "{p}");
    assert_eq!(p["method"], "pemirl");
    assert_eq!(p["has_policy"], true, "{p}");
    let (s, e) = get(&r, "/dashboard/api/run/episode?id=pemirl/seed0").await;
    assert_eq!(s, StatusCode::OK, "{e}");
    assert!(e["frames"].as_u64().unwrap() >= 2, "{e}");
}
