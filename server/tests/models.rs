//! Reward models over HTTP: lifecycle, Open Inference Protocol scoring, durability.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::sync::Arc;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use mpg_server::{AppState, ServerConfig, app};
use serde_json::{Value, json};
use tower::ServiceExt;

fn state(dir: &Path) -> Arc<AppState> {
    AppState::new(ServerConfig {
        data_dir: dir.to_path_buf(),
        ..Default::default()
    })
    .unwrap()
}

async fn call(
    router: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<Value>,
) -> (StatusCode, Value) {
    let req = Request::builder()
        .method(method)
        .uri(uri)
        .header("content-type", "application/json")
        .body(body.map_or_else(Body::empty, |b| Body::from(b.to_string())))
        .unwrap();
    let resp = router.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    let v = if bytes.is_empty() {
        Value::Null
    } else {
        serde_json::from_slice(&bytes).unwrap_or(Value::Null)
    };
    (status, v)
}

/// Start a pretrain or update job and wait for it: the finished job.
async fn train(r: &axum::Router, name: &str, kind: &str, steps: usize) -> Value {
    train_body(r, name, kind, json!({"steps": steps})).await
}

/// [`train`] with the request body given whole.
async fn train_body(r: &axum::Router, name: &str, kind: &str, body: Value) -> Value {
    let (s, v) = call(r, "POST", &format!("/v1/models/{name}/{kind}"), Some(body)).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["status"], "running");
    let url = format!("/v1/models/{name}/jobs/{}", v["id"]);
    let t0 = std::time::Instant::now();
    loop {
        let (s, job) = call(r, "GET", &url, None).await;
        assert_eq!(s, StatusCode::OK, "{job}");
        if job["status"] != "running" {
            assert_eq!(job["status"], "succeeded", "{job}");
            return job;
        }
        assert!(t0.elapsed().as_secs() < 120, "job never ended: {job}");
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
}

const SMALL: &str = r#"{"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32}"#;

async fn create(r: &axum::Router, name: &str) {
    let body = json!({
        "name": name,
        "env_id": "MPG-GridCorners-BottomLeft-v0",
        "method": "mpg",
        "config": serde_json::from_str::<Value>(SMALL).unwrap(),
        "seed": 1,
        "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]], "seed": 0},
    });
    let (s, v) = call(r, "POST", "/v1/models", Some(body)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
}

fn infer_body(obs: &[[f32; 3]], act: &[f32], next: &[[f32; 3]]) -> Value {
    let n = obs.len();
    json!({
        "id": "req-1",
        "inputs": [
            {"name": "obs", "shape": [n, 3], "datatype": "FP32", "data": obs},
            {"name": "action", "shape": [n, 1], "datatype": "FP32", "data": act},
            {"name": "next_obs", "shape": [n, 3], "datatype": "FP32", "data": next.iter().flatten().collect::<Vec<_>>()},
        ]
    })
}

#[tokio::test]
async fn lifecycle_scoring_and_restart() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "grid").await;
    let v = train(&r, "grid", "pretrain", 3).await;
    assert_eq!(v["stats"]["disc_steps"], 3);

    let obs = [[3.0, 3.0, 0.0], [2.0, 1.0, 2.0]];
    let next = [[3.0, 2.0, 1.0], [1.0, 1.0, 2.0]];
    let act = [1.0, 2.0];
    let (s, v) = call(
        &r,
        "POST",
        "/v1/models/grid/observe",
        Some(json!({"obs": obs, "action": act, "next_obs": next, "done": [0, 0]})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["total_observed"], 2);
    let v = train(&r, "grid", "update", 2).await;
    assert_eq!(v["stats"]["steps"], 2, "{v}");
    assert_eq!(v["stats"]["prox_steps"], 2, "{v}");
    // Separate counts: the proximity may train on more of a rollout than d does.
    let v = train_body(&r, "grid", "update", json!({"steps": 1, "prox_steps": 3})).await;
    let st = &v["stats"];
    assert_eq!(
        (&st["disc_steps"], &st["prox_steps"]),
        (&json!(1), &json!(3)),
        "{v}"
    );
    assert_eq!(v["steps"], 3, "the job counts the larger: {v}");

    // OIP metadata and scoring.
    let (s, meta) = call(&r, "GET", "/v2/models/grid", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(meta["inputs"][0]["shape"], json!([-1, 3]));
    let (s, out) = call(
        &r,
        "POST",
        "/v2/models/grid/infer",
        Some(infer_body(&obs, &act, &next)),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{out}");
    assert_eq!(out["id"], "req-1");
    assert_eq!(out["outputs"][0]["name"], "reward");
    let http: Vec<f32> = serde_json::from_value(out["outputs"][0]["data"].clone()).unwrap();

    // The same checkpoint, in process, scores the same within 1e-6.
    let model = mpg_reward::RewardModel::load(&dir.path().join("models").join("grid")).unwrap();
    let mut sc = mpg_reward::Scores::new();
    let flat = |x: &[[f32; 3]]| x.iter().flatten().copied().collect::<Vec<f32>>();
    model
        .score(&flat(&obs), &act, &flat(&next), &[0.0, 0.0], &mut sc)
        .unwrap();
    for (a, b) in http.iter().zip(&sc.reward) {
        assert!((a - b).abs() <= 1e-6, "{a} vs {b}");
    }

    // A restart (nothing flushed on the way down, as after SIGKILL) finds the model, its
    // acknowledged update and its observed transitions.
    drop(r);
    let r2 = app(state(dir.path()));
    let (s, v) = call(&r2, "GET", "/v1/models/grid", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["observed"], 2);
    let (_, out2) = call(
        &r2,
        "POST",
        "/v2/models/grid/infer",
        Some(infer_body(&obs, &act, &next)),
    )
    .await;
    let again: Vec<f32> = serde_json::from_value(out2["outputs"][0]["data"].clone()).unwrap();
    assert_eq!(again, http);

    let (s, _) = call(&r2, "DELETE", "/v1/models/grid", None).await;
    assert_eq!(s, StatusCode::NO_CONTENT);
    let (s, _) = call(&r2, "GET", "/v2/models/grid", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn bad_model_requests_are_4xx() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "m").await;
    let ok_obs = json!([[3, 3, 0]]);
    let t = |name: &str, shape: Value, data: Value| json!({"name": name, "shape": shape, "datatype": "FP32", "data": data});
    let infer = |inputs: Value| json!({"inputs": inputs});
    let cases: Vec<(&str, &str, Value)> = vec![
        (
            "POST",
            "/v1/models",
            json!({"name": "m", "env_id": "MPG-GridCorners-BottomLeft-v0", "demos": {"target_episodes": 1}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "bad name!", "env_id": "MPG-GridCorners-BottomLeft-v0", "demos": {"target_episodes": 1}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "x", "env_id": "MPG-Nope-v0", "demos": {"target_episodes": 1}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "x", "env_id": "MPG-GridCorners-BottomLeft-v0", "method": "magic", "demos": {"target_episodes": 1}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "x", "env_id": "MPG-GridCorners-BottomLeft-v0", "config": {"hiden": 3}, "demos": {"target_episodes": 1}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "x", "env_id": "MPG-GridCorners-BottomLeft-v0", "demos": {"target_episodes": 0}}),
        ),
        (
            "POST",
            "/v1/models",
            json!({"name": "x", "env_id": "MPG-GridCorners-BottomLeft-v0"}),
        ),
        ("POST", "/v1/models/m/update", json!({"steps": 0})),
        (
            "POST",
            "/v1/models/m/update",
            json!({"steps": 0, "prox_steps": 0}),
        ),
        (
            "POST",
            "/v1/models/m/update",
            json!({"steps": 1, "prox_steps": 100_001}),
        ),
        (
            "POST",
            "/v1/models/m/update",
            json!({"steps": 1, "prox_steps": -1}),
        ),
        (
            "POST",
            "/v1/models/m/pretrain",
            json!({"steps": 1, "prox_steps": 2}),
        ),
        ("POST", "/v1/models/m/update", json!({"steps": "many"})),
        ("POST", "/v1/models/nope/update", json!({"steps": 1})),
        ("POST", "/v2/models/nope/infer", infer(json!([]))),
        ("POST", "/v2/models/m/infer", json!({})),
        ("POST", "/v2/models/m/infer", infer(json!([]))),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([1, 3]), ok_obs.clone())])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([1, 4]), json!([[1, 2, 3, 4]]))])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([2, 3]), ok_obs.clone())])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([-1, 3]), ok_obs.clone())])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("bogus", json!([1, 3]), ok_obs.clone())])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(
                json!([{"name": "obs", "shape": [1, 3], "datatype": "BYTES", "data": ["a", "b", "c"]}]),
            ),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([1, 3]), json!([["a", 1, 2]]))])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([
                t("obs", json!([1, 3]), ok_obs.clone()),
                t("action", json!([1, 1]), json!([[9]])),
                t("next_obs", json!([1, 3]), ok_obs.clone())
            ])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([
                t("obs", json!([1, 3]), ok_obs.clone()),
                t("action", json!([2, 1]), json!([[1], [1]])),
                t("next_obs", json!([1, 3]), ok_obs.clone())
            ])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([1, 3]), json!([[1e39, 1, 1]]))])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            infer(json!([t("obs", json!([70000, 3]), json!([]))])),
        ),
        (
            "POST",
            "/v2/models/m/infer",
            json!({"inputs": [], "outputs": [{"name": "nope"}]}),
        ),
        (
            "POST",
            "/v1/models/m/observe",
            json!({"obs": [[1, 1, 0]], "action": [1]}),
        ),
        (
            "POST",
            "/v1/models/m/observe",
            json!({"obs": [[1, 1, 0]], "action": [1], "next_obs": [[1, 1]]}),
        ),
        (
            "POST",
            "/v1/models/m/observe",
            json!({"obs": [[1, 1, 0]], "action": [7], "next_obs": [[1, 1, 0]]}),
        ),
        (
            "POST",
            "/v1/models/m/observe",
            json!({"obs": [[1, 1, 0]], "action": [1], "next_obs": [[1, 1, 0]], "extra": 1}),
        ),
        ("POST", "/v1/models/m/observe", json!([1, 2, 3])),
    ];
    for (method, uri, body) in &cases {
        let (s, v) = call(&r, method, uri, Some(body.clone())).await;
        assert!(s.is_client_error(), "{method} {uri} {body}: {s} {v}");
        // The Open Inference Protocol's error is a string; ours on /v1 an object.
        let message = if uri.starts_with("/v2") {
            &v["error"]
        } else {
            &v["error"]["message"]
        };
        assert!(
            message.as_str().is_some_and(|m| !m.is_empty()),
            "{uri}: {v}"
        );
    }
    assert!(cases.len() >= 30);
    let (s, v) = call(&r, "GET", "/v1/models/m", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["observed"], 0, "a rejected observe must not be logged");
}

/// A dataset in the upload form: episodes alternate between the Minari layout (`T + 1`
/// observations) and explicit `next_observations`, so both paths are covered.
fn upload_body(name: &str, d: &mpg_envs::dataset::Dataset) -> Value {
    let (od, ad) = (d.obs_dim, d.act_dim);
    let rows = |x: &[f32], w: usize| x.chunks(w).map(|r| r.to_vec()).collect::<Vec<_>>();
    let episodes: Vec<Value> = (0..d.num_episodes())
        .map(|i| {
            let s = d.episode_starts[i] as usize;
            let t = d.episode_lengths[i] as usize;
            let obs = rows(&d.observations[s * od..(s + t) * od], od);
            let next = rows(&d.next_observations[s * od..(s + t) * od], od);
            let mut e = json!({
                "task": d.task_ids[s],
                "seed": d.episode_seeds[i],
                "actions": rows(&d.actions[s * ad..(s + t) * ad], ad),
                "rewards": &d.rewards[s..s + t],
                "terminals": &d.terminals[s..s + t],
                "timeouts": &d.timeouts[s..s + t],
                "successes": &d.successes[s..s + t],
            });
            if i % 2 == 0 {
                let mut all = obs.clone();
                all.push(next[t - 1].clone());
                e["observations"] = json!(all);
            } else {
                e["observations"] = json!(obs);
                e["next_observations"] = json!(next);
            }
            e
        })
        .collect();
    json!({"name": name, "tasks": d.tasks, "episodes": episodes})
}

fn expert(id: &str, n: usize, seed: u64) -> mpg_envs::dataset::Dataset {
    let cfg = mpg_envs::dataset::GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    mpg_envs::dataset::generate(id, &Default::default(), &cfg, &|_| {}).unwrap()
}

#[tokio::test]
async fn uploaded_datasets_make_the_same_model_as_generated_demos() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    // The demos `create` generates for `{"target_episodes": 2, "pool": [[TopRight, 4]], "seed": 0}`.
    let target = expert("MPG-GridCorners-BottomLeft-v0", 2, 0);
    let pool = expert("MPG-GridCorners-TopRight-v0", 4, 1_000_000);
    let (s, v) = call(&r, "POST", "/v1/datasets", Some(upload_body("t", &target))).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    assert_eq!(v["num_steps"], target.num_steps());
    assert_eq!(v["num_episodes"], 2);
    let (s, v) = call(&r, "POST", "/v1/datasets", Some(upload_body("p", &pool))).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let (s, v) = call(&r, "GET", "/v1/datasets", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["datasets"].as_array().unwrap().len(), 2);
    // Stored in the project's format: the loader (checksums, layout) reads it back as sent.
    let (back, meta) =
        mpg_envs::dataset::load(&dir.path().join("datasets").join("t").join("data")).unwrap();
    assert_eq!(back.observations, target.observations);
    assert_eq!(back.next_observations, target.next_observations);
    assert_eq!(back.episode_lengths, target.episode_lengths);
    assert_eq!(meta.policy, "uploaded");

    create(&r, "gen").await;
    let body = json!({
        "name": "up",
        "env_id": "MPG-GridCorners-BottomLeft-v0",
        "method": "mpg",
        "config": serde_json::from_str::<Value>(SMALL).unwrap(),
        "seed": 1,
        "demos": {"target_dataset": "t", "pool_dataset": "p"},
    });
    let (s, v) = call(&r, "POST", "/v1/models", Some(body)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    assert_eq!(v["demos"]["target_dataset"], "t");
    let obs = [[3.0, 3.0, 0.0], [2.0, 1.0, 2.0], [0.0, 0.0, 5.0]];
    let next = [[3.0, 2.0, 1.0], [1.0, 1.0, 2.0], [0.0, 1.0, 6.0]];
    let act = [1.0, 2.0, 0.0];
    let (_, a) = call(
        &r,
        "POST",
        "/v2/models/gen/infer",
        Some(infer_body(&obs, &act, &next)),
    )
    .await;
    let (_, b) = call(
        &r,
        "POST",
        "/v2/models/up/infer",
        Some(infer_body(&obs, &act, &next)),
    )
    .await;
    for k in 0..4 {
        let x: Vec<f32> = serde_json::from_value(a["outputs"][k]["data"].clone()).unwrap();
        let y: Vec<f32> = serde_json::from_value(b["outputs"][k]["data"].clone()).unwrap();
        assert_eq!(x.len(), 3);
        for (x, y) in x.iter().zip(&y) {
            assert!((x - y).abs() <= 1e-6, "output {k}: {x} vs {y}");
        }
    }

    // Deleting a dataset leaves the models made from it whole (they hold their own copy).
    let (s, _) = call(&r, "DELETE", "/v1/datasets/t", None).await;
    assert_eq!(s, StatusCode::NO_CONTENT);
    let (s, _) = call(&r, "GET", "/v1/datasets/t", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    let (s, _) = call(
        &r,
        "POST",
        "/v2/models/up/infer",
        Some(infer_body(&obs, &act, &next)),
    )
    .await;
    assert_eq!(s, StatusCode::OK);

    // A restart finds the datasets left, and removes an upload a crash left half-staged.
    let staged = dir.path().join("datasets").join(".incoming-x-1-1");
    std::fs::create_dir_all(&staged).unwrap();
    std::fs::write(staged.join("data.npz"), b"torn").unwrap();
    drop(r);
    let r2 = app(state(dir.path()));
    let (s, v) = call(&r2, "GET", "/v1/datasets", None).await;
    assert_eq!(s, StatusCode::OK);
    let names: Vec<&str> = v["datasets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["p"]);
    assert!(!staged.exists());
}

#[tokio::test]
async fn bad_dataset_uploads_are_4xx_and_store_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let st = AppState::new(ServerConfig {
        data_dir: dir.path().to_path_buf(),
        max_body_bytes: 256 << 10,
        ..Default::default()
    })
    .unwrap();
    let r = app(st);
    let good = upload_body("g", &expert("MPG-GridCorners-BottomLeft-v0", 1, 0));
    let (s, v) = call(&r, "POST", "/v1/datasets", Some(good.clone())).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let ep = |e: Value| json!({"name": "x", "tasks": ["a", "b"], "episodes": [e]});
    let two = json!([[1, 1, 0], [1, 2, 1]]);
    let mut with_big = good.clone();
    with_big["name"] = json!("big");
    let steps = vec![json!([0]); 40_000];
    let obs = vec![json!([1, 1, 0]); 40_001];
    with_big["episodes"][0]["actions"] = json!(steps);
    with_big["episodes"][0]["observations"] = json!(obs);
    with_big["episodes"][0]["rewards"] = Value::Null;
    let cases: Vec<(Value, StatusCode)> = vec![
        (good.clone(), StatusCode::CONFLICT),
        (
            json!({"name": "x", "tasks": ["a"]}),
            StatusCode::BAD_REQUEST,
        ),
        (
            json!({"name": "x", "tasks": ["a"], "episodes": []}),
            StatusCode::BAD_REQUEST,
        ),
        (
            json!({"name": "x", "tasks": [], "episodes": []}),
            StatusCode::BAD_REQUEST,
        ),
        (
            json!({"name": "../x", "tasks": ["a"], "episodes": []}),
            StatusCode::BAD_REQUEST,
        ),
        (
            json!({"name": "x", "tasks": ["a", "a"], "episodes": [{"observations": two, "actions": [[1]]}]}),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1]], "extra": 1})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": []})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": [[1, 1, 0]], "actions": [[1]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": [[1, 1, 0], [1, 2]], "actions": [[1]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1, 2]], "next_observations": [[1, 1, 1]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1e39]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": [[1, "a", 0], [1, 2, 1]], "actions": [[1]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": [[1, null, 0], [1, 2, 1]], "actions": [[1]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1]], "task": 2})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1]], "rewards": [1, 2]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1]], "successes": [1]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": two, "actions": [[1]], "timeouts": [true, false]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            ep(json!({"observations": [[], []], "actions": [[]]})),
            StatusCode::BAD_REQUEST,
        ),
        (with_big, StatusCode::PAYLOAD_TOO_LARGE),
    ];
    for (body, want) in &cases {
        let (s, v) = call(&r, "POST", "/v1/datasets", Some(body.clone())).await;
        let shown: String = body.to_string().chars().take(300).collect();
        assert_eq!(s, *want, "{shown}: {v}");
        if s != StatusCode::PAYLOAD_TOO_LARGE {
            assert!(
                v["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty()),
                "{v}"
            );
        }
    }
    // Truncated and non-JSON bodies.
    let text = good.to_string();
    for raw in [&text[..text.len() / 2], "", "not json", "[1, 2]"] {
        let req = Request::builder()
            .method("POST")
            .uri("/v1/datasets")
            .header("content-type", "application/json")
            .body(Body::from(raw.to_string()))
            .unwrap();
        let resp = r.clone().oneshot(req).await.unwrap();
        assert_eq!(resp.status(), StatusCode::BAD_REQUEST, "{raw:?}");
    }
    // Models from a dataset that is missing, the wrong shape, or overlapping the target.
    let maze = upload_body("maze", &expert("MPG-Maze2D-v0", 1, 0));
    let (s, v) = call(&r, "POST", "/v1/datasets", Some(maze)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let model = |demos: Value| json!({"name": "m", "env_id": "MPG-GridCorners-BottomLeft-v0", "config": serde_json::from_str::<Value>(SMALL).unwrap(), "demos": demos});
    let bad_models: Vec<(Value, StatusCode)> = vec![
        (
            model(json!({"target_dataset": "nope"})),
            StatusCode::NOT_FOUND,
        ),
        (
            model(json!({"target_dataset": "g", "target_episodes": 2})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"target_dataset": "bad/name"})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"pool": [["MPG-GridCorners-TopRight-v0", 2]]})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"target_dataset": "maze"})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"target_dataset": "g", "pool_dataset": "maze"})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"target_dataset": "g", "pool_dataset": "g"})),
            StatusCode::BAD_REQUEST,
        ),
        (
            model(json!({"target_dataset": "g", "pool_dataset": "nope"})),
            StatusCode::NOT_FOUND,
        ),
    ];
    for (body, want) in &bad_models {
        let (s, v) = call(&r, "POST", "/v1/models", Some(body.clone())).await;
        assert_eq!(s, *want, "{body}: {v}");
        assert!(
            v["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty()),
            "{v}"
        );
    }
    for (m, uri) in [
        ("GET", "/v1/datasets/nope"),
        ("DELETE", "/v1/datasets/nope"),
        ("GET", "/v1/datasets/a.b"),
    ] {
        let (s, _) = call(&r, m, uri, None).await;
        assert!(s.is_client_error(), "{m} {uri}: {s}");
    }
    // Only the two good uploads are stored, no staging is left, no model was made.
    let mut left: Vec<String> = std::fs::read_dir(dir.path().join("datasets"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["g", "maze"]);
    let (_, v) = call(&r, "GET", "/v1/models", None).await;
    assert_eq!(v["models"], json!([]));
    let (s, _) = call(&r, "GET", "/v2/health/ready", None).await;
    assert_eq!(s, StatusCode::OK);
}

/// A bounded loopback load: 16 keep-alive clients, 25 small requests each, against a real
/// socket. Concurrent small requests are scored together (dynamic batching): each must still
/// get exactly its own rows' scores, and a bad one its own 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_small_requests_get_their_own_scores() {
    use http_body_util::Full;
    use hyper::body::Bytes;
    let dir = tempfile::tempdir().unwrap();
    let st = state(dir.path());
    let r = app(st.clone());
    create(&r, "grid").await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move { axum::serve(listener, app(st)).await });

    let model = mpg_reward::RewardModel::load(&dir.path().join("models").join("grid")).unwrap();
    // Every cell of the 7x7 grid with each of the 4 actions: distinct rows, distinct scores.
    let rows: Vec<([f32; 3], f32, [f32; 3])> = (0..196)
        .map(|i| {
            let (x, y, a) = ((i / 28) as f32, ((i / 4) % 7) as f32, (i % 4) as f32);
            ([x, y, 0.0], a, [x, y, 1.0])
        })
        .collect();
    let want: Vec<f32> = rows
        .iter()
        .map(|(o, a, n)| {
            let mut sc = mpg_reward::Scores::new();
            model.score(o, &[*a], n, &[0.0], &mut sc).unwrap();
            sc.reward[0]
        })
        .collect();
    let rows = Arc::new(rows);
    let mut tasks = Vec::new();
    for c in 0..16usize {
        let rows = rows.clone();
        tasks.push(tokio::spawn(async move {
            let stream = tokio::net::TcpStream::connect(addr).await.unwrap();
            let (mut tx, conn) =
                hyper::client::conn::http1::handshake(hyper_util::rt::TokioIo::new(stream))
                    .await
                    .unwrap();
            tokio::spawn(conn);
            let mut got = Vec::new();
            for k in 0..25 {
                // A few requests carry 3 rows, so rounds mix request sizes.
                let first = (c * 25 + k) % rows.len();
                let n = if k % 5 == 0 { 3 } else { 1 };
                let idx: Vec<usize> = (first..first + n).map(|i| i % rows.len()).collect();
                let obs: Vec<[f32; 3]> = idx.iter().map(|&i| rows[i].0).collect();
                // Every seventh request has an action outside the space: it alone must fail,
                // whatever it was batched with.
                let bad = k % 7 == 3;
                let act: Vec<f32> = idx
                    .iter()
                    .map(|&i| if bad { 9.0 } else { rows[i].1 })
                    .collect();
                let next: Vec<[f32; 3]> = idx.iter().map(|&i| rows[i].2).collect();
                let body = infer_body(&obs, &act, &next).to_string();
                tx.ready().await.unwrap();
                let req = Request::builder()
                    .method("POST")
                    .uri("/v2/models/grid/infer")
                    .header("host", "localhost")
                    .header("content-type", "application/json")
                    .body(Full::new(Bytes::from(body)))
                    .unwrap();
                let resp = tx.send_request(req).await.unwrap();
                let status = resp.status();
                let b = resp.into_body().collect().await.unwrap().to_bytes();
                let v: Value = serde_json::from_slice(&b).unwrap();
                if bad {
                    assert_eq!(status, StatusCode::BAD_REQUEST, "{v}");
                    continue;
                }
                assert_eq!(status, StatusCode::OK, "{v}");
                let r: Vec<f32> = serde_json::from_value(v["outputs"][0]["data"].clone()).unwrap();
                got.push((idx, r));
            }
            got
        }));
    }
    let mut scored = 0;
    for t in tasks {
        for (idx, r) in t.await.unwrap() {
            assert_eq!(r.len(), idx.len());
            for (i, v) in idx.iter().zip(&r) {
                assert!((v - want[*i]).abs() <= 1e-6, "row {i}: {v} vs {}", want[*i]);
            }
            scored += idx.len();
        }
    }
    // Per client: 25 requests, k = 3, 10, 17, 24 bad (one of them, k = 10, of 3 rows).
    assert_eq!(scored, 16 * (20 + 5 * 3 - 3 - 3));
    let (s, _) = call(&r, "GET", "/v2/health/ready", None).await;
    assert_eq!(s, StatusCode::OK);
    server.abort();
}
