//! Peak memory of one dataset upload: the growth of the process's peak RSS (`VmHWM`) while
//! the server parses, checks and stores a JSON upload of about `MB` megabytes (default 16).
//!
//! ```sh
//! cargo run --release -p mpg-server --example upload_rss -- 16
//! ```
//!
//! The body is built before the first reading, so the figure is what the server itself adds.

use axum::body::Body;
use axum::http::Request;
use tower::ServiceExt;

fn peak_kib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mb: usize = std::env::args().nth(1).map_or(Ok(16), |a| a.parse())?;
    let dir = std::env::temp_dir().join(format!("mpg-upload-rss-{}", std::process::id()));
    let state = mpg_server::AppState::new(mpg_server::ServerConfig {
        data_dir: dir.clone(),
        max_body_bytes: (mb + 1) << 20,
        ..Default::default()
    })?;
    let router = mpg_server::app(state);
    // Episodes of 200 steps of grid-like rows, until the body reaches the size asked for.
    let mut body =
        String::from(r#"{"name":"big","tasks":["MPG-GridCorners-BottomLeft-v0"],"episodes":["#);
    let mut k = 0usize;
    while body.len() < mb << 20 {
        if k > 0 {
            body.push(',');
        }
        let obs: Vec<String> = (0..201)
            .map(|i| format!("[{}.25,{}.5,{}.125]", (k + i) % 7, i % 5, i % 3))
            .collect();
        let act: Vec<String> = (0..200).map(|i| format!("[{}]", i % 4)).collect();
        body.push_str(&format!(
            r#"{{"observations":[{}],"actions":[{}]}}"#,
            obs.join(","),
            act.join(",")
        ));
        k += 1;
    }
    body.push_str("]}");
    let bytes = body.len();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let before = peak_kib();
    let status = rt.block_on(async {
        let req = Request::builder()
            .method("POST")
            .uri("/v1/datasets")
            .body(Body::from(body))
            .expect("a valid request");
        router.oneshot(req).await.map(|r| r.status())
    })?;
    let after = peak_kib();
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "upload of {:.1} MB ({k} episodes): status {status}, peak RSS {:.1} MB -> {:.1} MB (+{:.1} MB, {:.1}x the body)",
        bytes as f64 / 1e6,
        before as f64 * 1024.0 / 1e6,
        after as f64 * 1024.0 / 1e6,
        (after - before) as f64 * 1024.0 / 1e6,
        (after - before) as f64 * 1024.0 / bytes as f64
    );
    Ok(())
}
