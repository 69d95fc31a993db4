//! Liveness and limits on a real loopback socket: health answers while a model trains and
//! while slow requests hold every permit, a client that trickles its headers is cut off, and
//! every error (405, 408, 414, 431, a path that does not decode) is JSON; `/v2` errors are the
//! protocol's `{"error": "<message>"}`.
#![allow(clippy::unwrap_used)]

mod common;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use mpg_server::{AppState, ServerConfig, serve_listener};
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// A server on an ephemeral loopback port for `config` (its data dir a fresh temp dir).
async fn start(mut config: ServerConfig) -> (SocketAddr, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    config.data_dir = dir.path().to_path_buf();
    let state = AppState::new(config).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(serve_listener(listener, state, std::future::pending()));
    (addr, dir)
}

/// Send raw request bytes on a fresh connection and read the reply to its end.
async fn raw(addr: SocketAddr, request: &[u8]) -> (u16, Value) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(request).await.unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.unwrap();
    let text = String::from_utf8_lossy(&out).into_owned();
    let status: u16 = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text.split("\r\n\r\n").nth(1).unwrap_or("");
    let v = serde_json::from_str(body).unwrap_or(Value::String(body.to_string()));
    (status, v)
}

async fn http(addr: SocketAddr, method: &str, path: &str, body: Option<Value>) -> (u16, Value) {
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\
Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    raw(addr, req.as_bytes()).await
}

async fn wait_job(addr: SocketAddr, url: &str) -> Value {
    loop {
        let (s, job) = http(addr, "GET", url, None).await;
        assert_eq!(s, 200, "{job}");
        if job["status"] != "running" {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_readers_answer_while_a_model_trains() {
    let (addr, _dir) = start(ServerConfig::default()).await;
    let (s, v) = http(addr, "POST", "/v1/models", Some(common::create_body("m"))).await;
    assert_eq!(s, 201, "{v}");
    let (s, _) = http(
        addr,
        "POST",
        "/v1/models/m/observe",
        Some(common::rows(8, 0)),
    )
    .await;
    assert_eq!(s, 200);
    // Size a job to last a few seconds on this machine.
    let t0 = Instant::now();
    let (s, job) = http(
        addr,
        "POST",
        "/v1/models/m/update",
        Some(json!({"steps": 10})),
    )
    .await;
    assert_eq!(s, 202, "{job}");
    let done = wait_job(addr, &format!("/v1/models/m/jobs/{}", job["id"])).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let per_step = t0.elapsed().as_secs_f64() / 10.0;
    let steps = ((4.0 / per_step) as usize).clamp(10, 100_000);
    let (s, job) = http(
        addr,
        "POST",
        "/v1/models/m/update",
        Some(json!({"steps": steps})),
    )
    .await;
    assert_eq!(s, 202, "{job}");
    let url = format!("/v1/models/m/jobs/{}", job["id"]);

    let mut tasks = Vec::new();
    for k in 0..12 {
        tasks.push(tokio::spawn(async move {
            let (method, path, want) = match k % 4 {
                0 => ("GET", "/v2/health/live", 200),
                1 => ("GET", "/v1/models/m", 200),
                2 => ("GET", "/v2/models/m", 200),
                _ => ("POST", "/v1/models/m/checkpoint", 409),
            };
            let t = Instant::now();
            let (s, v) = http(addr, method, path, None).await;
            (path, s, want, t.elapsed(), v)
        }));
    }
    for t in tasks {
        let (path, s, want, took, v) = t.await.unwrap();
        assert_eq!(s, want, "{path}: {v}");
        assert!(took < Duration::from_secs(2), "{path} took {took:?}");
    }
    // The checks above ran while the job trained.
    let (_, now) = http(addr, "GET", &url, None).await;
    assert_eq!(
        now["status"], "running",
        "the job ended before the checks: {now}"
    );
    let done = wait_job(addr, &url).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["stats"]["steps"], steps);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_clients_neither_hold_a_connection_nor_starve_health() {
    let (addr, _dir) = start(ServerConfig {
        header_read_timeout: Duration::from_millis(500),
        max_concurrency: 2,
        permit_wait: Duration::from_millis(200),
        request_timeout: Duration::from_secs(30),
        ..Default::default()
    })
    .await;
    // Headers a byte at a time, slower than the timeout allows: the server hangs up.
    let t0 = Instant::now();
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /v2/health/live HTTP/1.1\r\nHo")
        .await
        .unwrap();
    let mut buf = [0u8; 256];
    let mut closed = false;
    for b in b"st: x\r\n\r\n" {
        tokio::time::sleep(Duration::from_millis(300)).await;
        if s.write_all(&[*b]).await.is_err() {
            closed = true;
            break;
        }
    }
    if !closed {
        let n = tokio::time::timeout(Duration::from_secs(3), s.read(&mut buf))
            .await
            .unwrap()
            .unwrap_or(0);
        let head = String::from_utf8_lossy(&buf[..n]).into_owned();
        assert!(n == 0 || head.contains(" 408 "), "{head}");
    }
    assert!(t0.elapsed() < Duration::from_secs(5));

    // Two bodies that never come hold both permits.
    let mut holders = Vec::new();
    for _ in 0..2 {
        let mut h = TcpStream::connect(addr).await.unwrap();
        h.write_all(
            b"POST /v1/datasets HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100000\r\n\r\n{",
        )
        .await
        .unwrap();
        holders.push(h);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let t = Instant::now();
    let (s, v) = http(addr, "GET", "/v1/models", None).await;
    assert_eq!(s, 503, "{v}");
    assert_eq!(v["error"]["code"], "unavailable", "{v}");
    assert!(t.elapsed() < Duration::from_secs(2));
    for _ in 0..5 {
        let t = Instant::now();
        let (s, v) = http(addr, "GET", "/v2/health/live", None).await;
        assert_eq!(s, 200, "{v}");
        let (s, _) = http(addr, "GET", "/v2/health/ready", None).await;
        assert_eq!(s, 200);
        assert!(t.elapsed() < Duration::from_secs(1));
    }
    drop(holders);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_is_json_and_v2_errors_are_the_protocols() {
    let (addr, _dir) = start(ServerConfig {
        request_timeout: Duration::from_millis(300),
        ..Default::default()
    })
    .await;
    let long = format!("/v1/models/{}", "a".repeat(10_000));
    let big_header = format!(
        "GET /v1/models HTTP/1.1\r\nHost: x\r\nConnection: close\r\nX-Big: {}\r\n\r\n",
        "b".repeat(40_000)
    );
    let cases: Vec<(Vec<u8>, u16)> = vec![
        (b"DELETE /v1/methods HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".to_vec(), 405),
        (b"GET /v1/models/%FF%FE/jobs/1 HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".to_vec(), 400),
        (format!("GET {long} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").into_bytes(), 414),
        (big_header.into_bytes(), 431),
        (b"GET /nowhere HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".to_vec(), 404),
        // A body slower than the request's time limit.
        (b"POST /v1/models HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: 50\r\n\r\n{".to_vec(), 408),
    ];
    for (req, want) in cases {
        let head = String::from_utf8_lossy(&req[..40.min(req.len())]).into_owned();
        let (s, v) = raw(addr, &req).await;
        assert_eq!(s, want, "{head}: {v}");
        assert!(v["error"]["message"].is_string(), "{head}: {v}");
        assert!(v["error"]["code"].is_string(), "{head}: {v}");
    }
    // The Open Inference Protocol's error body is a string.
    for (m, path, body) in [
        ("GET", "/v2/models/nope", None),
        ("POST", "/v2/models/nope/infer", Some(json!({"inputs": []}))),
        ("POST", "/v2/models/nope/infer", None),
        ("PUT", "/v2/models/nope/infer", None),
    ] {
        let (s, v) = http(addr, m, path, body).await;
        assert!((400..500).contains(&s), "{m} {path}: {s}");
        assert!(v["error"].is_string(), "{m} {path}: {v}");
    }
    // Invented methods share one metrics label.
    for m in ["FOOA", "FOOB"] {
        let (s, _) = http(addr, m, "/v1/models", None).await;
        assert!((400..500).contains(&s));
    }
    let (_, v) = http(addr, "GET", "/metrics", None).await;
    let text = v.as_str().unwrap();
    assert!(text.contains("method=\"other\""), "{text}");
    assert!(!text.contains("FOOA"), "{text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_job_stops_between_steps_and_keeps_them() {
    let (addr, dir) = start(ServerConfig::default()).await;
    let (s, v) = http(addr, "POST", "/v1/models", Some(common::create_body("c"))).await;
    assert_eq!(s, 201, "{v}");
    let (s, job) = http(
        addr,
        "POST",
        "/v1/models/c/pretrain",
        Some(json!({"steps": 100_000})),
    )
    .await;
    assert_eq!(s, 202, "{job}");
    let url = format!("/v1/models/c/jobs/{}", job["id"]);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t = Instant::now();
    let (s, v) = http(addr, "DELETE", &url, None).await;
    assert_eq!(s, 202, "{v}");
    let done = wait_job(addr, &url).await;
    assert!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    assert_eq!(done["status"], "cancelled", "{done}");
    let ran = done["stats"]["disc_steps"].as_u64().unwrap();
    assert!(ran > 0 && ran < 100_000, "{done}");
    let (s, v) = http(addr, "DELETE", &url, None).await;
    assert_eq!(s, 409, "{v}");
    // The steps it ran are checkpointed: the model's updates counter is in the manifest.
    let manifest: Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("models/c/checkpoint.json")).unwrap(),
    )
    .unwrap();
    assert!(manifest["generation"].as_u64().unwrap() >= 1, "{manifest}");
    let (s, _) = http(
        addr,
        "POST",
        "/v1/models/c/observe",
        Some(common::rows(2, 0)),
    )
    .await;
    assert_eq!(s, 200);
}
