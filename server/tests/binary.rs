//! The Open Inference Protocol's binary tensor data extension: raw input tensors framed by
//! `Inference-Header-Content-Length`, binary outputs on request, the same scores as JSON.
#![allow(clippy::unwrap_used)]

mod common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::{call, create, state};
use http_body_util::BodyExt;
use mpg_server::app;
use serde_json::{Value, json};
use tower::ServiceExt;

const OBS: [f32; 6] = [3.0, 3.0, 0.0, 2.0, 1.0, 2.0];
const ACT: [f32; 2] = [1.0, 2.0];
const NEXT: [f32; 6] = [3.0, 2.0, 1.0, 1.0, 1.0, 2.0];

fn le(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Send a framed request; the status, the JSON part and the binary part of the reply.
async fn framed(r: &axum::Router, header: &Value, raw: &[u8]) -> (StatusCode, Value, Vec<u8>) {
    let json = header.to_string();
    let mut body = json.clone().into_bytes();
    body.extend_from_slice(raw);
    let req = Request::builder()
        .method("POST")
        .uri("/v2/models/b/infer")
        .header("content-type", "application/octet-stream")
        .header("inference-header-content-length", json.len())
        .body(Body::from(body))
        .unwrap();
    let resp = r.clone().oneshot(req).await.unwrap();
    let status = resp.status();
    let n: Option<usize> = resp
        .headers()
        .get("inference-header-content-length")
        .map(|v| v.to_str().unwrap().parse().unwrap());
    let bytes = resp
        .into_body()
        .collect()
        .await
        .unwrap()
        .to_bytes()
        .to_vec();
    let n = n.unwrap_or(bytes.len());
    let v = serde_json::from_slice(&bytes[..n]).unwrap();
    (status, v, bytes[n..].to_vec())
}

fn binary_input(name: &str, shape: &[usize], bytes: usize) -> Value {
    json!({"name": name, "shape": shape, "datatype": "FP32",
           "parameters": {"binary_data_size": bytes}})
}

#[tokio::test]
async fn binary_tensors_score_as_json_ones_do() {
    let dir = tempfile::tempdir().unwrap();
    let r = app(state(dir.path()));
    create(&r, "b").await;
    let (s, plain) = call(
        &r,
        "POST",
        "/v2/models/b/infer",
        Some(json!({"inputs": [
            {"name": "obs", "shape": [2, 3], "datatype": "FP32", "data": OBS},
            {"name": "action", "shape": [2, 1], "datatype": "FP32", "data": ACT},
            {"name": "next_obs", "shape": [2, 3], "datatype": "FP32", "data": NEXT},
        ]})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{plain}");
    let want: Vec<f32> = serde_json::from_value(plain["outputs"][0]["data"].clone()).unwrap();

    // Binary inputs (one JSON input among them), all outputs binary.
    let mut raw = le(&OBS);
    raw.extend(le(&NEXT));
    let header = json!({
        "inputs": [
            binary_input("obs", &[2, 3], 24),
            {"name": "action", "shape": [2, 1], "datatype": "FP32", "data": ACT},
            binary_input("next_obs", &[2, 3], 24),
        ],
        "parameters": {"binary_data_output": true},
    });
    let (s, v, out) = framed(&r, &header, &raw).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["outputs"].as_array().unwrap().len(), 4);
    assert_eq!(v["outputs"][0]["parameters"]["binary_data_size"], 8);
    assert!(v["outputs"][0].get("data").is_none());
    assert_eq!(out.len(), 4 * 8);
    let got: Vec<f32> = out[..8]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(got, want);

    // One output asked for, in JSON, the other binary.
    let header = json!({
        "inputs": [binary_input("obs", &[2, 3], 24),
                   binary_input("action", &[2, 1], 8),
                   binary_input("next_obs", &[2, 3], 24)],
        "outputs": [{"name": "reward", "parameters": {"binary_data": false}},
                    {"name": "proximity", "parameters": {"binary_data": true}}],
    });
    let mut raw = le(&OBS);
    raw.extend(le(&ACT));
    raw.extend(le(&NEXT));
    let (s, v, out) = framed(&r, &header, &raw).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let json_part: Vec<f32> = serde_json::from_value(v["outputs"][0]["data"].clone()).unwrap();
    assert_eq!(json_part, want);
    assert_eq!(out.len(), 8);

    // Bad framing: every case a 400 with the protocol's string error.
    let good_header = header.clone();
    let cases: Vec<(Value, Vec<u8>)> = vec![
        (good_header.clone(), raw[..raw.len() - 1].to_vec()),
        (good_header.clone(), [raw.clone(), vec![0]].concat()),
        (good_header, vec![]),
        (
            json!({"inputs": [{"name": "obs", "shape": [2, 3], "datatype": "FP32"}]}),
            vec![],
        ),
        (
            json!({"inputs": [binary_input("obs", &[2, 3], 24)]}),
            le(&[f32::NAN; 6]),
        ),
    ];
    for (h, raw) in cases {
        let (s, v, _) = framed(&r, &h, &raw).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{h}: {v}");
        assert!(v["error"].is_string(), "{v}");
    }
    for bad in ["-1", "x", "999999"] {
        let req = Request::builder()
            .method("POST")
            .uri("/v2/models/b/infer")
            .header("inference-header-content-length", bad)
            .body(Body::from("{}"))
            .unwrap();
        let resp = r.clone().oneshot(req).await.unwrap();
        assert_eq!(resp.status(), StatusCode::BAD_REQUEST, "{bad}");
    }
}
