//! Fault injection on real processes over loopback: SIGKILL at pseudo-random points of a
//! client's observe / checkpoint / update / delete / create traffic, and a full disk (a file
//! size limit, `RLIMIT_FSIZE`, set in the child: writes past it fail with `EFBIG`) during
//! observe, checkpoint and dataset upload. Every case ends with a restart whose state is what
//! was acknowledged: every acknowledged row, in order, and at most the one request whose reply
//! the kill cut off.
//!
//! The server is this test binary run again as `child_server` (an ignored test that serves
//! when `MPG_CHILD_DATA` is set), so no other binary is needed.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// Serves on an ephemeral loopback port when run by [`Server::start`]; passes otherwise.
#[test]
#[ignore = "run by the other tests as their server process"]
fn child_server() {
    let Some(data) = std::env::var_os("MPG_CHILD_DATA") else {
        return;
    };
    let config = mpg_server::ServerConfig {
        data_dir: data.into(),
        ..Default::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(mpg_server::serve("127.0.0.1:0".parse().unwrap(), config))
        .unwrap();
}

struct Server {
    child: Child,
    addr: SocketAddr,
}

impl Server {
    /// Start a server on `data`; with `fsize`, no file it writes may grow past that many bytes.
    fn start(data: &Path, fsize: Option<u64>) -> Server {
        let mut cmd = Command::new(std::env::current_exe().unwrap());
        cmd.args(["--exact", "child_server", "--ignored", "--nocapture"])
            .env("MPG_CHILD_DATA", data)
            .env("RUST_LOG", "off")
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        if let Some(limit) = fsize {
            // SAFETY: only async-signal-safe calls between fork and exec (setrlimit, signal).
            unsafe {
                cmd.pre_exec(move || {
                    let lim = libc::rlimit {
                        rlim_cur: limit,
                        rlim_max: limit,
                    };
                    if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    // Past the limit a write fails with EFBIG instead of killing the process.
                    libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                    Ok(())
                });
            }
        }
        let mut child = cmd.spawn().unwrap();
        let out = child.stdout.take().unwrap();
        let mut lines = BufReader::new(out).lines();
        let t0 = Instant::now();
        let addr = loop {
            let line = lines
                .next()
                .expect("server exited before listening")
                .unwrap();
            if let Some(a) = line.strip_prefix("listening on http://") {
                break a.parse().unwrap();
            }
            assert!(t0.elapsed() < Duration::from_secs(60));
        };
        // Keep draining stdout so the child never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Server { child, addr }
    }

    fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One request on a fresh connection; `None` when the server is gone.
fn http(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> Option<(u16, Value)> {
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let mut s = TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(60))).ok()?;
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).ok()?;
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok()?;
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split_whitespace().nth(1)?.parse().ok()?;
    let v = serde_json::from_str(text.split("\r\n\r\n").nth(1)?).unwrap_or(Value::Null);
    Some((status, v))
}

fn create_body(name: &str) -> Value {
    json!({
        "name": name,
        "env_id": "MPG-GridCorners-BottomLeft-v0",
        "config": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
        "seed": 1,
        "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]]},
    })
}

/// Request `k`: `n` rows whose first observation value is the request's number, so the log
/// shows which requests it holds, in which order.
fn rows(k: usize, n: usize) -> Value {
    let obs: Vec<[f32; 3]> = (0..n).map(|i| [k as f32, (i % 4) as f32, 0.0]).collect();
    let act: Vec<f32> = (0..n).map(|i| (i % 4) as f32).collect();
    json!({"obs": obs, "action": act, "next_obs": obs, "done": vec![0; n]})
}

/// The request numbers of the log's rows, in order.
fn logged(data: &Path, name: &str) -> Vec<usize> {
    let p = data.join("models").join(name).join("observed.f32");
    let bytes = std::fs::read(p).unwrap_or_default();
    let rows = mpg_server::observe_log::parse_log(&bytes, 3, 1).unwrap();
    assert_eq!(rows.torn_bytes, 0);
    rows.obs.chunks(3).map(|r| r[0] as usize).collect()
}

fn ready(addr: SocketAddr) -> Value {
    let (s, v) = http(addr, "GET", "/v2/health/ready", None).unwrap();
    assert_eq!(s, 200);
    v
}

/// A small deterministic generator for kill times and traffic mixes.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self, n: u64) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 33) % n
    }
}

#[test]
fn sigkill_at_random_points_keeps_what_was_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    let mut rng = Lcg(7);
    let mut srv = Server::start(data, None);
    let (s, v) = http(srv.addr, "POST", "/v1/models", Some(&create_body("m"))).unwrap();
    assert_eq!(s, 201, "{v}");
    let mut acked: Vec<usize> = Vec::new();
    let mut k = 0;
    for round in 0..6 {
        let addr = srv.addr;
        let start_k = k;
        let mix = rng.next(3);
        // A client thread: observes (numbered requests), with checkpoints, updates and
        // create/delete of a second model mixed in, until the server dies.
        let client = std::thread::spawn(move || {
            let mut ok = Vec::new();
            let mut k = start_k;
            let mut in_flight = None;
            for i in 0.. {
                let r = match (i + mix) % 5 {
                    0 => http(addr, "POST", "/v1/models/m/checkpoint", None),
                    1 if i % 3 == 0 => http(
                        addr,
                        "POST",
                        "/v1/models/m/update",
                        Some(&json!({"steps": 2})),
                    ),
                    2 if i % 4 == 0 => http(addr, "POST", "/v1/models", Some(&create_body("x"))),
                    3 if i % 4 == 0 => http(addr, "DELETE", "/v1/models/x", None),
                    _ => {
                        k += 1;
                        in_flight = Some(k);
                        let r = http(addr, "POST", "/v1/models/m/observe", Some(&rows(k, 3)));
                        if let Some((200, _)) = r {
                            ok.push(k);
                            in_flight = None;
                        }
                        r
                    }
                };
                match r {
                    None => break,
                    Some((s, v)) => assert!(s < 500, "{s}: {v}"),
                }
            }
            (ok, in_flight, k)
        });
        std::thread::sleep(Duration::from_millis(100 + rng.next(400)));
        srv.kill();
        let (ok, in_flight, last) = client.join().unwrap();
        k = last;
        acked.extend(ok);
        srv = Server::start(data, None);
        // A create or delete of `x` cut off by the kill leaves its directory: reported, never
        // reused, removed by DELETE. `m` always loads.
        let v = ready(srv.addr);
        for b in v["broken_models"].as_array().unwrap() {
            assert_eq!(b["name"], "x", "round {round}: {v}");
            let (s, _) = http(srv.addr, "DELETE", "/v1/models/x", None).unwrap();
            assert_eq!(s, 204);
        }
        // Every acknowledged request, in order, three rows each; at most the one in flight.
        let got = logged(data, "m");
        let want: Vec<usize> = acked.iter().flat_map(|&k| [k; 3]).collect();
        let extra = &got[want.len().min(got.len())..];
        assert_eq!(
            &got[..want.len().min(got.len())],
            &want[..],
            "round {round}"
        );
        assert!(
            got.len() >= want.len(),
            "round {round}: acknowledged rows lost"
        );
        assert!(
            extra.is_empty() || (extra.len() == 3 && Some(extra[0]) == in_flight),
            "round {round}: rows never acknowledged: {extra:?}"
        );
        acked.extend(extra.first().copied());
        let (s, v) = http(srv.addr, "GET", "/v1/models/m", None).unwrap();
        assert_eq!(s, 200);
        assert_eq!(v["observed"], got.len());
    }
    assert!(acked.len() > 6, "too few requests got through: {acked:?}");
}

#[test]
fn a_full_disk_fails_requests_cleanly_and_loses_nothing_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    let srv = Server::start(data, None);
    let (s, v) = http(srv.addr, "POST", "/v1/models", Some(&create_body("m"))).unwrap();
    assert_eq!(s, 201, "{v}");
    srv.kill();
    let weights: u64 = std::fs::read_dir(data.join("models/m"))
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_name().to_string_lossy().starts_with("weights.g"))
        .map(|e| e.metadata().unwrap().len())
        .sum();

    // Files may not grow past half the weights: the log fills up, checkpoints fail.
    let limit = weights / 2;
    let srv = Server::start(data, Some(limit));
    let mut acked = Vec::new();
    let mut failed = 0;
    for k in 1..=limit as usize / (100 * 32) + 3 {
        let (s, v) = http(
            srv.addr,
            "POST",
            "/v1/models/m/observe",
            Some(&rows(k, 100)),
        )
        .unwrap();
        match s {
            200 => acked.push(k),
            500 => {
                failed += 1;
                let msg = v["error"]["message"].as_str().unwrap();
                assert!(!msg.contains('/'), "a path in a 500: {msg}");
            }
            s => panic!("{s}: {v}"),
        }
    }
    assert!(!acked.is_empty() && failed > 0, "{acked:?} {failed}");
    let (s, v) = http(srv.addr, "POST", "/v1/models/m/checkpoint", None).unwrap();
    assert_eq!(s, 500, "{v}");
    // Values that do not compress, so the stored file outgrows the limit.
    let mut rng = Lcg(3);
    let mut v = || rng.next(1 << 20) as f32 / 1024.0;
    let big: Vec<Value> = (0..40)
        .map(|_| {
            let obs: Vec<[f32; 3]> = (0..101).map(|_| [v(), v(), v()]).collect();
            json!({"observations": obs, "actions": vec![[1.0]; 100]})
        })
        .collect();
    let upload =
        json!({"name": "big", "tasks": ["MPG-GridCorners-BottomLeft-v0"], "episodes": big});
    let (s, v) = http(srv.addr, "POST", "/v1/datasets", Some(&upload)).unwrap();
    assert_eq!(s, 500, "{v}");
    let (s, _) = http(srv.addr, "GET", "/v2/health/live", None).unwrap();
    assert_eq!(s, 200);
    srv.kill();

    // Room again: the acknowledged rows, the last good checkpoint, no dataset, no staging.
    let srv = Server::start(data, None);
    assert_eq!(ready(srv.addr)["broken_models"], json!([]));
    let want: Vec<usize> = acked.iter().flat_map(|&k| [k; 100]).collect();
    assert_eq!(logged(data, "m"), want);
    let (s, v) = http(srv.addr, "GET", "/v1/datasets", None).unwrap();
    assert_eq!(s, 200);
    assert!(!v.to_string().contains("\"big\""), "{v}");
    let left: Vec<String> = std::fs::read_dir(data.join("datasets"))
        .map(|rd| {
            rd.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "left in datasets/: {left:?}");
    let (s, _) = http(
        srv.addr,
        "POST",
        "/v1/models/m/observe",
        Some(&rows(999, 1)),
    )
    .unwrap();
    assert_eq!(s, 200);
    let (s, _) = http(srv.addr, "POST", "/v1/models/m/checkpoint", None).unwrap();
    assert_eq!(s, 200);
    srv.kill();
    let srv = Server::start(data, None);
    assert_eq!(ready(srv.addr)["broken_models"], json!([]));
    let mut want = want;
    want.push(999);
    assert_eq!(logged(data, "m"), want);
}

/// Scores of a fixed batch (the model's state, as far as a client can see it).
fn scores(addr: SocketAddr, name: &str) -> Value {
    let obs: Vec<f32> = (0..8)
        .flat_map(|i| [(i % 3) as f32, (i % 4) as f32, 0.0])
        .collect();
    let act: Vec<f32> = (0..8).map(|i| (i % 4) as f32).collect();
    let body = json!({"inputs": [
        {"name": "obs", "shape": [8, 3], "datatype": "FP32", "data": obs},
        {"name": "action", "shape": [8, 1], "datatype": "FP32", "data": act},
        {"name": "next_obs", "shape": [8, 3], "datatype": "FP32", "data": obs},
    ]});
    let (s, v) = http(
        addr,
        "POST",
        &format!("/v2/models/{name}/infer"),
        Some(&body),
    )
    .unwrap();
    assert_eq!(s, 200, "{v}");
    v["outputs"].clone()
}

/// Poll a job until it has ended.
fn wait_job(addr: SocketAddr, url: &str) -> Value {
    let t0 = Instant::now();
    loop {
        let (s, v) = http(addr, "GET", url, None).unwrap();
        assert_eq!(s, 200, "{v}");
        if v["status"] != "running" {
            return v;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "{v}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `http` that must answer `want`; the body.
fn expect(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>, want: u16) -> Value {
    let (s, v) = http(addr, method, path, body).unwrap();
    assert_eq!(s, want, "{method} {path}: {v}");
    v
}

#[test]
fn jobs_survive_a_sigkill_and_a_running_one_reads_interrupted() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    let srv = Server::start(data, None);
    expect(srv.addr, "POST", "/v1/models", Some(&create_body("m")), 201);
    expect(
        srv.addr,
        "POST",
        "/v1/models/m/pretrain",
        Some(&json!({"steps": 3})),
        202,
    );
    let first = wait_job(srv.addr, "/v1/models/m/jobs/1");
    assert_eq!(first["status"], "succeeded", "{first}");
    let before = scores(srv.addr, "m");
    let v = expect(
        srv.addr,
        "POST",
        "/v1/models/m/pretrain",
        Some(&json!({"steps": 100_000})),
        202,
    );
    assert_eq!(v["id"], 2);
    std::thread::sleep(Duration::from_millis(400));
    let (_, v) = http(srv.addr, "GET", "/v1/models/m/jobs/2", None).unwrap();
    assert_eq!(v["status"], "running", "{v}");
    srv.kill();

    let srv = Server::start(data, None);
    assert_eq!(ready(srv.addr)["broken_models"], json!([]));
    // The finished job keeps its result; the one the kill cut off reads interrupted, and the
    // model is its last checkpoint: the state the first job left.
    let v = expect(srv.addr, "GET", "/v1/models/m/jobs/1", None, 200);
    assert_eq!(v, first);
    let v = expect(srv.addr, "GET", "/v1/models/m/jobs/2", None, 200);
    assert_eq!(v["status"], "interrupted", "{v}");
    assert_eq!(v["steps"], 100_000);
    assert!(v.get("stats").is_none(), "{v}");
    assert_eq!(scores(srv.addr, "m"), before);
    // Ids are never reused, and the model trains again.
    let v = expect(
        srv.addr,
        "POST",
        "/v1/models/m/update",
        Some(&json!({"steps": 1})),
        202,
    );
    assert_eq!(v["id"], 3, "{v}");
    assert_eq!(
        wait_job(srv.addr, "/v1/models/m/jobs/3")["status"],
        "succeeded"
    );
    let (_, v) = http(srv.addr, "GET", "/v1/models/m/jobs", None).unwrap();
    let ids: Vec<u64> = v["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, [1, 2, 3]);
    // A second restart changes nothing.
    srv.kill();
    let srv = Server::start(data, None);
    let (_, v2) = http(srv.addr, "GET", "/v1/models/m/jobs", None).unwrap();
    assert_eq!(v2, v);
}

#[test]
fn sigterm_during_a_job_stops_it_in_bound_and_keeps_its_steps() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path();
    let mut srv = Server::start(data, None);
    expect(srv.addr, "POST", "/v1/models", Some(&create_body("m")), 201);
    let before = scores(srv.addr, "m");
    expect(
        srv.addr,
        "POST",
        "/v1/models/m/observe",
        Some(&rows(1, 5)),
        200,
    );
    expect(
        srv.addr,
        "POST",
        "/v1/models/m/pretrain",
        Some(&json!({"steps": 100_000})),
        202,
    );
    std::thread::sleep(Duration::from_millis(400));
    let t0 = Instant::now();
    // SAFETY: a plain kill(2) of our own child.
    assert_eq!(
        unsafe { libc::kill(srv.child.id() as i32, libc::SIGTERM) },
        0
    );
    let status = loop {
        if let Some(st) = srv.child.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no exit 30 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let took = t0.elapsed();
    assert!(status.success(), "{status:?}");
    drop(srv);

    let srv = Server::start(data, None);
    assert_eq!(ready(srv.addr)["broken_models"], json!([]));
    let v = expect(srv.addr, "GET", "/v1/models/m/jobs/1", None, 200);
    assert_eq!(v["status"], "cancelled", "{v} ({took:?})");
    let ran = v["stats"]["disc_steps"].as_u64().unwrap();
    assert!(ran > 0 && ran < 100_000, "{v}");
    // The steps it ran were checkpointed (the scores moved), and the observed rows are kept.
    assert_ne!(scores(srv.addr, "m"), before);
    assert_eq!(logged(data, "m"), [1; 5]);
    eprintln!("SIGTERM to exit: {took:?}");
}
