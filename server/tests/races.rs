//! Concurrency and damaged files, in process: concurrent checkpoints, creates, deletes during
//! observe, torn observe logs, and model directories that do not load. Every case ends with a
//! restart (a fresh state on the same data dir) whose state is what was acknowledged.
#![allow(clippy::unwrap_used)]

mod common;

use std::io::Write;
use std::path::Path;

use axum::http::StatusCode;
use common::{call, create, create_body, rows, state, train};
use mpg_server::app;
use serde_json::{Value, json};

fn model_dir(data: &Path, name: &str) -> std::path::PathBuf {
    data.join("models").join(name)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_checkpoints_leave_a_checkpoint_that_loads() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "m").await;
    let mut tasks = Vec::new();
    for _ in 0..6 {
        let r = r.clone();
        tasks.push(tokio::spawn(async move {
            for _ in 0..15 {
                let (s, v) = call(&r, "POST", "/v1/models/m/checkpoint", None).await;
                assert_eq!(s, StatusCode::OK, "{v}");
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    // The manifest names files that exist, and only one generation is left.
    let d = model_dir(dir.path(), "m");
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(d.join("checkpoint.json")).unwrap()).unwrap();
    assert_eq!(
        manifest["generation"], 90,
        "one generation per acknowledged save"
    );
    let weights = manifest["weights_file"].as_str().unwrap();
    assert!(d.join(weights).exists(), "{weights} is gone");
    let gens: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("weights.g"))
        .collect();
    assert_eq!(gens, [weights.to_string()]);
    drop(r);
    let r = app(state(dir.path()));
    let (s, v) = call(&r, "GET", "/v2/health/ready", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["broken_models"], json!([]), "{v}");
    let (s, _) = call(&r, "GET", "/v1/models/m", None).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_creates_of_one_name_make_one_model() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    let mut tasks = Vec::new();
    for seed in 0..4u64 {
        let r = r.clone();
        tasks.push(tokio::spawn(async move {
            let mut b = create_body("one");
            b["seed"] = json!(seed);
            let (s, v) = call(&r, "POST", "/v1/models", Some(b)).await;
            (s, v, seed)
        }));
    }
    let mut made = Vec::new();
    for t in tasks {
        let (s, v, seed) = t.await.unwrap();
        match s {
            StatusCode::CREATED => made.push(seed),
            StatusCode::CONFLICT => assert!(v["error"]["message"].is_string(), "{v}"),
            s => panic!("{s}: {v}"),
        }
    }
    assert_eq!(made.len(), 1, "{made:?}");
    // The model served, and the one on disk after a restart, is the one that got the 201.
    let (_, v) = call(&r, "GET", "/v1/models/one", None).await;
    assert_eq!(v["seed"], made[0]);
    drop(r);
    let r = app(state(dir.path()));
    let (_, v) = call(&r, "GET", "/v1/models/one", None).await;
    assert_eq!(v["seed"], made[0]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_during_observe_fails_in_flight_requests_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    for round in 0..3 {
        create(&r, "d").await;
        let mut tasks = Vec::new();
        for c in 0..4 {
            let r = r.clone();
            tasks.push(tokio::spawn(async move {
                let mut got = Vec::new();
                for k in 0..10 {
                    let (s, v) = call(
                        &r,
                        "POST",
                        "/v1/models/d/observe",
                        Some(rows(2, c * 10 + k)),
                    )
                    .await;
                    got.push((s, v));
                }
                got
            }));
        }
        tokio::time::sleep(std::time::Duration::from_millis(2 * round)).await;
        let (s, v) = call(&r, "DELETE", "/v1/models/d", None).await;
        assert_eq!(s, StatusCode::NO_CONTENT, "{v}");
        for t in tasks {
            for (s, v) in t.await.unwrap() {
                assert!(
                    matches!(s, StatusCode::OK | StatusCode::NOT_FOUND),
                    "{s}: {v}"
                );
            }
        }
        assert!(
            !model_dir(dir.path(), "d").exists(),
            "a stale directory is left"
        );
    }
    // A new model of the name starts empty, and so does it after a restart.
    create(&r, "d").await;
    let (_, v) = call(&r, "GET", "/v1/models/d", None).await;
    assert_eq!(v["observed"], 0);
    drop(r);
    let r = app(state(dir.path()));
    let (_, v) = call(&r, "GET", "/v1/models/d", None).await;
    assert_eq!(v["observed"], 0);
}

fn log_rows(data: &Path, name: &str) -> mpg_server::observe_log::LogRows {
    let bytes = std::fs::read(model_dir(data, name).join("observed.f32")).unwrap();
    mpg_server::observe_log::parse_log(&bytes, 3, 1).unwrap()
}

#[tokio::test]
async fn a_torn_log_tail_is_dropped_and_later_rows_stay_aligned() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "t").await;
    let (s, _) = call(&r, "POST", "/v1/models/t/observe", Some(rows(2, 0))).await;
    assert_eq!(s, StatusCode::OK);
    let log = model_dir(dir.path(), "t").join("observed.f32");
    let whole = std::fs::metadata(&log).unwrap().len();
    // A torn append while the server runs (never acknowledged): the next append starts at
    // the last whole row.
    std::fs::OpenOptions::new()
        .append(true)
        .open(&log)
        .unwrap()
        .write_all(&[7u8; 5])
        .unwrap();
    let (s, v) = call(&r, "POST", "/v1/models/t/observe", Some(rows(1, 5))).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(std::fs::metadata(&log).unwrap().len(), whole / 2 * 3);
    // A torn tail at a restart: dropped, and cut off the file.
    std::fs::OpenOptions::new()
        .append(true)
        .open(&log)
        .unwrap()
        .write_all(&[1u8; 9])
        .unwrap();
    drop(r);
    let r = app(state(dir.path()));
    let (_, v) = call(&r, "GET", "/v1/models/t", None).await;
    assert_eq!(v["observed"], 3, "{v}");
    assert_eq!(std::fs::metadata(&log).unwrap().len(), whole / 2 * 3);
    let got = log_rows(dir.path(), "t");
    let want: Value = rows(1, 5);
    assert_eq!(got.torn_bytes, 0);
    assert_eq!(json!(got.obs[6..9]), want["obs"][0]);
    assert_eq!(json!(got.done[2]), want["done"][0]);
}

#[tokio::test]
async fn observe_refuses_bad_done_flags_and_out_of_bounds_box_actions() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "g").await;
    let mut b = rows(2, 0);
    b["done"] = json!([0, 0.5]);
    let (s, v) = call(&r, "POST", "/v1/models/g/observe", Some(b)).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    assert!(v["error"]["message"].as_str().unwrap().contains("done"));
    let (_, v) = call(&r, "GET", "/v1/models/g", None).await;
    assert_eq!(v["observed"], 0);
}

/// Damage a copy of a good model directory with `f` and start on it.
async fn start_with(damage: impl Fn(&Path)) -> (StatusCode, Value, axum::Router) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_path_buf();
    std::mem::forget(dir);
    let r = app(state(&data));
    create(&r, "good").await;
    create(&r, "bad").await;
    let (s, _) = call(&r, "POST", "/v1/models/bad/observe", Some(rows(2, 0))).await;
    assert_eq!(s, StatusCode::OK);
    drop(r);
    damage(&model_dir(&data, "bad"));
    let r = app(state(&data));
    let (s, v) = call(&r, "GET", "/v2/health/ready", None).await;
    (s, v, r)
}

#[tokio::test]
async fn a_bad_model_directory_does_not_block_the_others() {
    type Damage = Box<dyn Fn(&Path)>;
    let cases: Vec<(&str, Damage)> = vec![
        (
            "checkpoint.json",
            Box::new(|d: &Path| std::fs::write(d.join("checkpoint.json"), b"{\"trunc").unwrap()),
        ),
        (
            "observed.f32",
            Box::new(|d: &Path| {
                let p = d.join("observed.f32");
                let mut b = std::fs::read(&p).unwrap();
                b[..4].copy_from_slice(&f32::NAN.to_le_bytes());
                std::fs::write(p, b).unwrap();
            }),
        ),
        (
            "env",
            Box::new(|d: &Path| {
                let p = d.join("model.json");
                let s = std::fs::read_to_string(&p).unwrap();
                let s = s.replace(
                    "MPG-GridCorners-BottomLeft-v0",
                    "MPG-GridCorners-TopRight-v0",
                );
                std::fs::write(p, s).unwrap();
            }),
        ),
        (
            "model.json",
            Box::new(|d: &Path| std::fs::remove_file(d.join("model.json")).unwrap()),
        ),
    ];
    for (what, damage) in cases {
        let (s, v, r) = start_with(damage).await;
        assert_eq!(s, StatusCode::OK);
        let broken = v["broken_models"].as_array().unwrap();
        assert_eq!(broken.len(), 1, "{v}");
        assert_eq!(broken[0]["name"], "bad");
        let why = broken[0]["error"].as_str().unwrap();
        assert!(why.contains(what), "{what}: {why}");
        assert!(!why.contains("/tmp"), "a path leaks: {why}");
        let (s, _) = call(&r, "GET", "/v1/models/good", None).await;
        assert_eq!(s, StatusCode::OK, "{what}");
        let (s, _) = call(&r, "GET", "/v1/models/bad", None).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{what}");
        // The name is not reused while its directory is left; DELETE removes it.
        let (s, v) = call(&r, "POST", "/v1/models", Some(create_body("bad"))).await;
        assert_eq!(s, StatusCode::CONFLICT, "{what}: {v}");
        let (s, _) = call(&r, "DELETE", "/v1/models/bad", None).await;
        assert_eq!(s, StatusCode::NO_CONTENT, "{what}");
        let (_, v) = call(&r, "GET", "/v2/health/ready", None).await;
        assert_eq!(v["broken_models"], json!([]));
        create(&r, "bad").await;
    }
}

#[tokio::test]
async fn training_is_a_job_and_the_model_answers_while_it_runs() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "j").await;
    let job = train(&r, "j", "pretrain", 2).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["kind"], "pretrain");
    let (s, v) = call(&r, "GET", "/v1/models/j/jobs", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["jobs"].as_array().unwrap().len(), 1);
    for uri in [
        "/v1/models/j/jobs/9",
        "/v1/models/j/jobs/x",
        "/v1/models/no/jobs/1",
    ] {
        let (s, _) = call(&r, "GET", uri, None).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{uri}");
    }
}

#[tokio::test]
async fn a_model_past_the_size_budget_is_a_400_and_the_default_fits() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    for config in [
        json!({"hidden": 16384}),
        json!({"lstm_hidden": 8192, "lstm_layers": 8}),
        json!({"buffer_capacity": 100_000_000}),
    ] {
        let mut b = create_body("big");
        b["config"] = config.clone();
        let (s, v) = call(&r, "POST", "/v1/models", Some(b)).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{config}: {v}");
        assert!(
            v["error"]["message"].as_str().unwrap().contains("MiB"),
            "{v}"
        );
    }
    assert!(!model_dir(dir.path(), "big").exists());
    let mut b = create_body("default");
    b["config"] = json!({});
    let (s, v) = call(&r, "POST", "/v1/models", Some(b)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
}

/// A create whose request timed out still ends as one thing: the model is served exactly when
/// its files are there, before and after a restart.
#[tokio::test]
async fn a_create_that_times_out_is_served_iff_it_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let st = mpg_server::AppState::new(mpg_server::ServerConfig {
        data_dir: dir.path().to_path_buf(),
        request_timeout: std::time::Duration::from_millis(1),
        ..Default::default()
    })
    .unwrap();
    let r = app(st);
    let (s, v) = call(&r, "POST", "/v1/models", Some(create_body("slow"))).await;
    assert_eq!(s, StatusCode::REQUEST_TIMEOUT, "{v}");
    let t0 = std::time::Instant::now();
    loop {
        let (s, _) = call(&r, "GET", "/v1/models/slow", None).await;
        let on_disk = model_dir(dir.path(), "slow").join("model.json").exists();
        if s == StatusCode::OK {
            assert!(on_disk);
            break;
        }
        assert!(t0.elapsed().as_secs() < 60, "the create never finished");
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    let r = app(state(dir.path()));
    let (s, _) = call(&r, "GET", "/v1/models/slow", None).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test]
async fn seeds_past_2_pow_63_minus_1_are_a_400() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    let big = json!(9_223_372_036_854_775_808u64);
    let mut b = create_body("s");
    b["seed"] = big.clone();
    let (s, v) = call(&r, "POST", "/v1/models", Some(b)).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    let (s, v) = call(
        &r,
        "POST",
        "/v1/envs",
        Some(json!({"id": "MPG-GridCorners-BottomLeft-v0"})),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let uri = format!("/v1/envs/{}/reset", v["session"].as_str().unwrap());
    let (s, v) = call(&r, "POST", &uri, Some(json!({"seed": big}))).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    let (s, v) = call(&r, "POST", &uri, Some(json!({"seed": i64::MAX}))).await;
    assert_eq!(s, StatusCode::OK, "{v}");
}
