//! The HTTP server: router tests without a socket, and a real loopback socket.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use mpg_server::{AppState, ServerConfig, app};
use serde_json::{Value, json};
use tower::ServiceExt;

fn state(token: Option<&str>) -> Arc<AppState> {
    let dir = tempfile::tempdir().unwrap().keep();
    AppState::new(ServerConfig {
        token: token.map(str::to_string),
        data_dir: dir,
        max_body_bytes: 64 << 10,
        max_sessions: 4,
        ..Default::default()
    })
    .unwrap()
}

async fn call(
    router: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<&str>,
    token: Option<&str>,
) -> (StatusCode, Vec<u8>) {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let req = req
        .header("content-type", "application/json")
        .body(body.map_or_else(Body::empty, |b| Body::from(b.to_string())))
        .unwrap();
    let resp = router.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp
        .into_body()
        .collect()
        .await
        .unwrap()
        .to_bytes()
        .to_vec();
    (status, bytes)
}

fn json_of(b: &[u8]) -> Value {
    serde_json::from_slice(b)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(b)))
}

async fn open(router: &axum::Router, id: &str, options: Value) -> String {
    let (s, b) = call(
        router,
        "POST",
        "/v1/envs",
        Some(&json!({"id": id, "options": options}).to_string()),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{}", String::from_utf8_lossy(&b));
    json_of(&b)["session"].as_str().unwrap().to_string()
}

#[tokio::test]
async fn health_and_listing() {
    let r = app(state(None));
    let (s, b) = call(&r, "GET", "/v2/health/live", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(json_of(&b)["live"], true);
    let (s, b) = call(&r, "GET", "/v1/envs", None, None).await;
    assert_eq!(s, StatusCode::OK);
    let envs = json_of(&b)["envs"].as_array().unwrap().clone();
    assert!(envs.iter().any(|e| e["id"] == "MPG-Maze2D-v0"));
}

#[tokio::test]
async fn http_rollout_equals_rust_rollout_bit_for_bit() {
    let r = app(state(None));
    let sid = open(&r, "MPG-Maze2D-v0", json!({"horizon": 50})).await;
    let (s, b) = call(
        &r,
        "POST",
        &format!("/v1/envs/{sid}/reset"),
        Some(r#"{"seed": 9}"#),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let mut http_obs: Vec<f32> = serde_json::from_value(json_of(&b)["obs"].clone()).unwrap();

    let mut env = mpg_envs::make(
        "MPG-Maze2D-v0",
        &mpg_envs::EnvOptions {
            horizon: Some(50),
            ..Default::default()
        },
    )
    .unwrap();
    let mut obs = vec![0.0; 12];
    env.reset(Some(9), &mut obs).unwrap();
    assert_eq!(http_obs, obs);
    for t in 0..50 {
        let a = [((t * 7) % 5) as f32 / 2.0 - 1.0, 0.3];
        let (s, b) = call(
            &r,
            "POST",
            &format!("/v1/envs/{sid}/step"),
            Some(&json!({"action": a}).to_string()),
            None,
        )
        .await;
        assert_eq!(s, StatusCode::OK, "{}", String::from_utf8_lossy(&b));
        let v = json_of(&b);
        http_obs = serde_json::from_value(v["obs"].clone()).unwrap();
        let out = env.step(&a, &mut obs).unwrap();
        let same = http_obs
            .iter()
            .zip(&obs)
            .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "step {t}: {http_obs:?} vs {obs:?}");
        assert_eq!(v["truncated"], out.truncated);
        assert_eq!(v["info"]["success"], out.success);
        assert_eq!(v["info"]["is_success"], out.success);
    }
    // The episode is over: stepping again is a conflict, not a crash.
    let (s, _) = call(
        &r,
        "POST",
        &format!("/v1/envs/{sid}/step"),
        Some(r#"{"action": [0, 0]}"#),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
}

#[tokio::test]
async fn render_is_a_png() {
    let r = app(state(None));
    let sid = open(&r, "MPG-GridCorners-BottomLeft-v0", Value::Null).await;
    call(
        &r,
        "POST",
        &format!("/v1/envs/{sid}/reset"),
        Some("{}"),
        None,
    )
    .await;
    let (s, b) = call(
        &r,
        "GET",
        &format!("/v1/envs/{sid}/render?width=32&height=24"),
        None,
        None,
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
}

#[tokio::test]
async fn malformed_input_is_always_4xx_and_the_server_stays_healthy() {
    let r = app(state(None));
    let sid = open(&r, "MPG-Maze2D-v0", Value::Null).await;
    let gid = open(&r, "MPG-GridCorners-TopLeft-v0", Value::Null).await;
    let step = format!("/v1/envs/{sid}/step");
    let gstep = format!("/v1/envs/{gid}/step");
    let reset = format!("/v1/envs/{sid}/reset");
    let big = format!(
        r#"{{"id": "MPG-Maze2D-v0", "pad": "{}"}}"#,
        "x".repeat(70_000)
    );
    let cases: Vec<(&str, String, Option<String>, StatusCode)> = vec![
        (
            "POST",
            "/v1/envs".into(),
            Some("{".into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some("[]".into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some("{}".into()),
            StatusCode::BAD_REQUEST,
        ),
        ("POST", "/v1/envs".into(), None, StatusCode::BAD_REQUEST),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": 5}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Nope-v0"}"#.into()),
            StatusCode::NOT_FOUND,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "extra": 1}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "options": {"horizn": 3}}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "options": {"horizon": 0}}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "options": {"horizon": -4}}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "options": {"observe_goal": true}}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(r#"{"id": "MPG-Maze2D-v0", "options": "fast"}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs".into(),
            Some(big),
            StatusCode::PAYLOAD_TOO_LARGE,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": [0.1, 0.2]}"#.into()),
            StatusCode::CONFLICT,
        ),
        (
            "POST",
            reset.clone(),
            Some(r#"{"seed": -1}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            reset.clone(),
            Some(r#"{"seed": "seven"}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            reset.clone(),
            Some(r#"{"sed": 1}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            reset.clone(),
            Some(r#"{"seed": 18446744073709551616}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            "/v1/envs/s999/reset".into(),
            Some("{}".into()),
            StatusCode::NOT_FOUND,
        ),
        (
            "POST",
            "/v1/envs/s999/step".into(),
            Some(r#"{"action": [0, 0]}"#.into()),
            StatusCode::NOT_FOUND,
        ),
        (
            "DELETE",
            "/v1/envs/s999".into(),
            None,
            StatusCode::NOT_FOUND,
        ),
        ("GET", "/v1/envs/s999".into(), None, StatusCode::NOT_FOUND),
        ("GET", "/v1/nothing".into(), None, StatusCode::NOT_FOUND),
        (
            "GET",
            format!("/v1/envs/{sid}/render?width=0&height=5"),
            None,
            StatusCode::BAD_REQUEST,
        ),
        (
            "GET",
            format!("/v1/envs/{sid}/render?width=99999"),
            None,
            StatusCode::BAD_REQUEST,
        ),
        (
            "GET",
            format!("/v1/envs/{sid}/render?width=abc"),
            None,
            StatusCode::BAD_REQUEST,
        ),
        (
            "GET",
            format!("/v1/envs/{sid}/render?depth=3"),
            None,
            StatusCode::BAD_REQUEST,
        ),
    ];
    // Reset the session, then the step cases that need a live episode.
    let (s, _) = call(&r, "POST", &reset, Some(r#"{"seed": 1}"#), None).await;
    let (gs, _) = call(
        &r,
        "POST",
        &format!("/v1/envs/{gid}/reset"),
        Some("{}"),
        None,
    )
    .await;
    assert_eq!((s, gs), (StatusCode::OK, StatusCode::OK));
    let live: Vec<(&str, String, Option<String>, StatusCode)> = vec![
        (
            "POST",
            step.clone(),
            Some(r#"{"action": [0.1]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": [0.1, 0.2, 0.3]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": [NaN, 0.2]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": [1e39, 0.2]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": ["a", 0.2]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"action": {"x": 1}}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some(r#"{"act": [0, 0]}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            step.clone(),
            Some("{}".into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            gstep.clone(),
            Some(r#"{"action": 4}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            gstep.clone(),
            Some(r#"{"action": 1.5}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
        (
            "POST",
            gstep.clone(),
            Some(r#"{"action": -1}"#.into()),
            StatusCode::BAD_REQUEST,
        ),
    ];
    let mut n = 0;
    for (method, uri, body, want) in cases.iter().chain(&live) {
        if uri == &step && *want == StatusCode::CONFLICT {
            continue; // covered before the reset above would make it valid
        }
        let (s, b) = call(&r, method, uri, body.as_deref(), None).await;
        assert_eq!(
            s,
            *want,
            "{method} {uri} {body:?}: {}",
            String::from_utf8_lossy(&b)
        );
        assert!(s.is_client_error());
        if s != StatusCode::PAYLOAD_TOO_LARGE || !b.is_empty() {
            let v = json_of(&b);
            assert!(
                v["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty()),
                "{v}"
            );
        }
        n += 1;
    }
    assert!(n >= 30, "only {n} malformed cases");
    // Still healthy, and the good session still works.
    let (s, _) = call(&r, "GET", "/v2/health/ready", None, None).await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = call(&r, "POST", &step, Some(r#"{"action": [0.1, 0.2]}"#), None).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test]
async fn step_before_reset_is_a_conflict() {
    let r = app(state(None));
    let sid = open(&r, "MPG-Maze2D-v0", Value::Null).await;
    let (s, b) = call(
        &r,
        "POST",
        &format!("/v1/envs/{sid}/step"),
        Some(r#"{"action": [0, 0]}"#),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(
        json_of(&b)["error"]["message"]
            .as_str()
            .unwrap()
            .contains("before reset")
    );
}

#[tokio::test]
async fn sessions_are_limited_and_closable() {
    let r = app(state(None));
    let mut ids = vec![];
    for _ in 0..4 {
        ids.push(open(&r, "MPG-GridCorners-TopRight-v0", Value::Null).await);
    }
    let (s, _) = call(
        &r,
        "POST",
        "/v1/envs",
        Some(r#"{"id": "MPG-Maze2D-v0"}"#),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::TOO_MANY_REQUESTS);
    let (s, _) = call(&r, "DELETE", &format!("/v1/envs/{}", ids[0]), None, None).await;
    assert_eq!(s, StatusCode::NO_CONTENT);
    open(&r, "MPG-Maze2D-v0", Value::Null).await;
}

#[tokio::test]
async fn token_is_required_when_configured() {
    let r = app(state(Some("s3cret")));
    let (s, b) = call(&r, "GET", "/v1/envs", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_eq!(json_of(&b)["error"]["code"], "unauthorized");
    let (s, _) = call(&r, "GET", "/v1/envs", None, Some("wrong")).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, _) = call(&r, "GET", "/v1/envs", None, Some("s3cret")).await;
    assert_eq!(s, StatusCode::OK);
    // Liveness probes need no token.
    let (s, _) = call(&r, "GET", "/v2/health/live", None, None).await;
    assert_eq!(s, StatusCode::OK);
}

#[tokio::test]
async fn metrics_count_requests_by_route() {
    let r = app(state(None));
    call(&r, "GET", "/v1/envs", None, None).await;
    call(&r, "GET", "/v1/envs", None, None).await;
    let (s, b) = call(&r, "GET", "/metrics", None, None).await;
    assert_eq!(s, StatusCode::OK);
    let text = String::from_utf8(b).unwrap();
    assert!(
        text.contains(
            "mpg_http_requests_total{route=\"/v1/envs\",method=\"GET\",status=\"200\"} 2"
        ),
        "{text}"
    );
    assert!(text.contains("mpg_http_request_duration_seconds_bucket"));
}

#[tokio::test]
async fn real_socket_on_loopback() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move { axum::serve(listener, app(state(None))).await });
    let body = r#"{"id": "MPG-GridCorners-BottomLeft-v0"}"#;
    let mut sock = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "POST /v1/envs HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    sock.write_all(req.as_bytes()).await.unwrap();
    let mut resp = String::new();
    sock.read_to_string(&mut resp).await.unwrap();
    assert!(resp.starts_with("HTTP/1.1 201"), "{resp}");
    assert!(resp.contains("\"session\""));
    server.abort();
}

#[tokio::test]
async fn refuses_open_bind_without_token() {
    let e = mpg_server::serve("0.0.0.0:0".parse().unwrap(), ServerConfig::default())
        .await
        .unwrap_err();
    assert!(e.to_string().contains("without a token"), "{e}");
}

/// JSON Schema counts `7.0` as the integer 7 (and clients that hold every number as a double
/// send it so): integer fields take it, and a fraction is still a 400.
#[tokio::test]
async fn integers_may_be_written_with_a_zero_fraction() {
    let r = app(state(None));
    let sid = open(
        &r,
        "MPG-GridCorners-BottomLeft-v0",
        json!({"horizon": 20.0}),
    )
    .await;
    let reset = |body: &'static str| {
        let r = r.clone();
        let uri = format!("/v1/envs/{sid}/reset");
        async move {
            let (s, b) = call(&r, "POST", &uri, Some(body), None).await;
            (s, json_of(&b))
        }
    };
    let (s, a) = reset(r#"{"seed": 7}"#).await;
    assert_eq!(s, StatusCode::OK, "{a}");
    let (s, b) = reset(r#"{"seed": 7.0}"#).await;
    assert_eq!(s, StatusCode::OK, "{b}");
    assert_eq!(a["obs"], b["obs"]);
    // The body is optional (the document: `ResetBody` or `null`); none and `null` are `{}`.
    for none in ["", "null"] {
        let (s, v) = call(
            &r,
            "POST",
            &format!("/v1/envs/{sid}/reset"),
            Some(none),
            None,
        )
        .await;
        assert_eq!(
            s,
            StatusCode::OK,
            "{none:?}: {}",
            String::from_utf8_lossy(&v)
        );
    }
    for bad in [
        r#"{"seed": 7.5}"#,
        r#"{"seed": -1.0}"#,
        r#"{"seed": 1e300}"#,
    ] {
        let (s, v) = reset(bad).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{bad}: {v}");
    }
    // A discrete action, an untagged enum's variant, likewise.
    let (s, b) = call(
        &r,
        "POST",
        &format!("/v1/envs/{sid}/step"),
        Some(r#"{"action": 1.0}"#),
        None,
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{}", String::from_utf8_lossy(&b));
}
