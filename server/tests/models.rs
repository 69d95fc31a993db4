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
    let (s, v) = call(
        &r,
        "POST",
        "/v1/models/grid/pretrain",
        Some(json!({"steps": 3})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");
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
    let (s, v) = call(
        &r,
        "POST",
        "/v1/models/grid/update",
        Some(json!({"steps": 2})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{v}");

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
        assert!(
            v["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty()),
            "{uri}: {v}"
        );
    }
    assert!(cases.len() >= 30);
    let (s, v) = call(&r, "GET", "/v1/models/m", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["observed"], 0, "a rejected observe must not be logged");
}
