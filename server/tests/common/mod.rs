//! Helpers the server's test files share: a state on a data dir, one request through the
//! router, a small model, and a finished training job.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::Path;
use std::sync::Arc;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use mpg_server::{AppState, ServerConfig};
use serde_json::{Value, json};
use tower::ServiceExt;

/// A state on `dir`, default limits.
pub fn state(dir: &Path) -> Arc<AppState> {
    AppState::new(ServerConfig {
        data_dir: dir.to_path_buf(),
        ..Default::default()
    })
    .unwrap()
}

/// One request; the status and the body as JSON (`Null` when empty, `"<not json>"` when the
/// body is not JSON, so a test can tell).
pub async fn call(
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
        serde_json::from_slice(&bytes).unwrap_or(Value::String("<not json>".into()))
    };
    (status, v)
}

/// The body of a create of a small grid model named `name`.
pub fn create_body(name: &str) -> Value {
    json!({
        "name": name,
        "env_id": "MPG-GridCorners-BottomLeft-v0",
        "method": "mpg",
        "config": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
        "seed": 1,
        "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]], "seed": 0},
    })
}

/// Create the small grid model `name`.
pub async fn create(r: &axum::Router, name: &str) {
    let (s, v) = call(r, "POST", "/v1/models", Some(create_body(name))).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
}

/// `n` valid grid transitions, row `k` distinct from the others.
pub fn rows(n: usize, k0: usize) -> Value {
    let obs: Vec<[f32; 3]> = (0..n)
        .map(|i| [((k0 + i) % 4) as f32, ((k0 + i) / 4 % 4) as f32, 0.0])
        .collect();
    let act: Vec<f32> = (0..n).map(|i| ((k0 + i) % 4) as f32).collect();
    let done: Vec<f32> = (0..n).map(|i| ((k0 + i) % 2) as f32).collect();
    json!({"obs": obs, "action": act, "next_obs": obs, "done": done})
}

/// Start a pretrain or update job and wait for it to end: the finished job.
pub async fn train(r: &axum::Router, name: &str, kind: &str, steps: usize) -> Value {
    let (s, v) = call(
        r,
        "POST",
        &format!("/v1/models/{name}/{kind}"),
        Some(json!({"steps": steps})),
    )
    .await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    let url = format!("/v1/models/{name}/jobs/{}", v["id"]);
    let t0 = std::time::Instant::now();
    loop {
        let (s, job) = call(r, "GET", &url, None).await;
        assert_eq!(s, StatusCode::OK, "{job}");
        if job["status"] != "running" {
            return job;
        }
        assert!(t0.elapsed().as_secs() < 120, "job never ended: {job}");
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
}
