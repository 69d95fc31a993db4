//! The OpenAPI document: the committed `server/openapi.json` is what the server serves, and
//! every documented operation is a real route (and every route of a documented path is
//! documented).
//!
//! After changing a route: `MPG_BLESS=1 cargo test -p mpg-server --test openapi` rewrites the
//! committed file; review its diff like code.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use axum::body::Body;
use axum::http::{Method, Request, StatusCode};
use http_body_util::BodyExt;
use mpg_server::{AppState, ServerConfig, app};
use serde_json::Value;
use tower::ServiceExt;

fn committed() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("openapi.json")
}

fn router() -> axum::Router {
    let dir = tempfile::tempdir().unwrap().keep();
    app(AppState::new(ServerConfig {
        data_dir: dir,
        ..Default::default()
    })
    .unwrap())
}

async fn send(r: &axum::Router, method: Method, uri: &str) -> (StatusCode, Vec<u8>) {
    let req = Request::builder()
        .method(method)
        .uri(uri)
        .header("content-type", "application/json")
        .body(Body::empty())
        .unwrap();
    let resp = r.clone().oneshot(req).await.unwrap();
    let s = resp.status();
    (
        s,
        resp.into_body()
            .collect()
            .await
            .unwrap()
            .to_bytes()
            .to_vec(),
    )
}

#[tokio::test]
async fn committed_document_is_what_the_server_serves() {
    let (s, served) = send(&router(), Method::GET, "/openapi.json").await;
    assert_eq!(s, StatusCode::OK);
    let served = String::from_utf8(served).unwrap();
    assert_eq!(served, mpg_server::openapi_json());
    if std::env::var_os("MPG_BLESS").is_some() {
        std::fs::write(committed(), &served).unwrap();
        return;
    }
    let on_disk = std::fs::read_to_string(committed()).unwrap_or_default();
    assert!(
        on_disk == served,
        "server/openapi.json is out of date with the routes: rerun with MPG_BLESS=1 \
         cargo test -p mpg-server --test openapi, and commit the file"
    );
}

#[tokio::test]
async fn document_is_openapi_3_with_every_operation_described() {
    let doc: Value = serde_json::from_str(mpg_server::openapi_json()).unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 20, "{} paths", paths.len());
    let mut ids = std::collections::HashSet::new();
    for (path, item) in paths {
        for (method, op) in item.as_object().unwrap() {
            let what = format!("{method} {path}");
            let id = op["operationId"].as_str().unwrap();
            assert!(
                ids.insert(id.to_string()),
                "{what}: operationId `{id}` is not unique"
            );
            assert!(
                op["summary"].as_str().is_some_and(|s| !s.is_empty()),
                "{what}: no summary"
            );
            assert!(
                op["tags"].as_array().is_some_and(|t| !t.is_empty()),
                "{what}: no tag"
            );
            let responses = op["responses"].as_object().unwrap();
            assert!(
                responses.keys().any(|k| k.starts_with('2')),
                "{what}: no success response"
            );
            assert!(responses.contains_key("500"), "{what}: no 500");
            // Every `{param}` in the path is declared.
            for seg in path.split('/').filter(|s| s.starts_with('{')) {
                let name = seg.trim_matches(|c| c == '{' || c == '}');
                let declared = op["parameters"]
                    .as_array()
                    .is_some_and(|ps| ps.iter().any(|p| p["name"] == name && p["in"] == "path"));
                assert!(declared, "{what}: path parameter `{name}` undeclared");
            }
        }
    }
    // Every schema referenced is defined.
    let text = mpg_server::openapi_json();
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    for part in text.split("\"#/components/schemas/").skip(1) {
        let name = &part[..part.find('"').unwrap()];
        assert!(
            schemas.contains_key(name),
            "schema {name} is referenced, not defined"
        );
    }
}

/// The router is built from the same `routes!` list as the document, so they cannot drift;
/// this checks it from outside: each documented operation reaches a handler (not the
/// fallback's "no route", not a 405), and no method left out of the document is routed.
#[tokio::test]
async fn every_documented_operation_is_routed_and_nothing_else_on_its_path() {
    let doc: Value = serde_json::from_str(mpg_server::openapi_json()).unwrap();
    let r = router();
    let methods = [
        Method::GET,
        Method::POST,
        Method::PUT,
        Method::DELETE,
        Method::PATCH,
    ];
    let mut operations = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        // Concrete values for the parameters; unknown ids give the handler's own 404.
        let uri = path.replace("{session}", "s999").replace("{name}", "nope");
        let item = item.as_object().unwrap();
        for m in &methods {
            let documented = item.contains_key(&m.as_str().to_lowercase());
            let (s, body) = send(&r, m.clone(), &uri).await;
            let text = String::from_utf8_lossy(&body);
            if documented {
                operations += 1;
                assert_ne!(s, StatusCode::METHOD_NOT_ALLOWED, "{m} {path}");
                assert!(
                    !text.contains("no route for"),
                    "{m} {path} hit the fallback"
                );
            } else {
                assert_eq!(
                    s,
                    StatusCode::METHOD_NOT_ALLOWED,
                    "{m} {path} is routed but not documented: {text}"
                );
            }
        }
    }
    assert!(operations >= 25, "{operations} operations");
}

/// docs/HTTP.md shows a curl for every documented operation (method and path).
#[test]
fn http_md_has_a_curl_example_for_every_operation() {
    let md =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/HTTP.md"))
            .unwrap();
    // (method, path) of every curl in the guide.
    let mut examples = Vec::new();
    for line in md.lines().filter(|l| l.contains("curl ")) {
        let words: Vec<&str> = line.split_whitespace().collect();
        let method = words
            .iter()
            .position(|w| *w == "-X")
            .and_then(|i| words.get(i + 1))
            .map_or("GET", |m| m);
        for w in &words {
            let w = w.trim_matches(|c| c == '\'' || c == '"');
            if let Some(rest) = w.split("localhost:8080").nth(1) {
                let path = rest.split(['?', '\'', '"']).next().unwrap_or("");
                examples.push((method.to_lowercase(), path.to_string()));
            }
        }
    }
    let matches = |template: &str, path: &str| {
        let (t, p): (Vec<&str>, Vec<&str>) =
            (template.split('/').collect(), path.split('/').collect());
        t.len() == p.len()
            && t.iter()
                .zip(&p)
                .all(|(t, p)| t == p || (t.starts_with('{') && !p.is_empty()))
    };
    let doc: Value = serde_json::from_str(mpg_server::openapi_json()).unwrap();
    let mut missing = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            if !examples
                .iter()
                .any(|(m, p)| m == method && matches(path, p))
            {
                missing.push(format!("{} {path}", method.to_uppercase()));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "docs/HTTP.md has no curl for: {missing:?}"
    );
}

/// The reward methods are the core's one list (`mpg_reward::Method::ALL`): `GET /v1/methods`
/// serves it, and the hand-written lists of the document and the guide say the same.
#[tokio::test]
async fn methods_are_the_cores_list() {
    let names: Vec<&str> = mpg_reward::Method::ALL.iter().map(|m| m.name()).collect();
    let (s, body) = send(&router(), Method::GET, "/v1/methods").await;
    assert_eq!(s, StatusCode::OK);
    let v: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["methods"], serde_json::json!(names));
    assert_eq!(
        v["default"],
        mpg_reward::RewardConfig::default().method.name()
    );
    let listed = format!("`{}`", names.join(", "));
    let doc: Value = serde_json::from_str(mpg_server::openapi_json()).unwrap();
    let desc = doc["components"]["schemas"]["CreateModel"]["properties"]["method"]["description"]
        .as_str()
        .unwrap();
    assert!(
        desc.starts_with(&listed),
        "CreateModel.method says {desc:?}, the core has {listed}"
    );
    let md =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/HTTP.md"))
            .unwrap();
    assert!(
        md.replace('\n', " ")
            .contains(&format!("`method` is one of {listed}")),
        "docs/HTTP.md's list of methods is not {listed}"
    );
}
