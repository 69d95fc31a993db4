//! `mpg serve` killed with SIGKILL right after acknowledging an update comes back with that
//! update: a real process, a real socket, no chance to flush anything on the way down.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use serde_json::{Value, json};

/// Every wait in this test is bounded by this.
const TIMEOUT: Duration = Duration::from_secs(120);

/// The server process; killed and reaped however the test ends.
struct Server {
    child: Child,
    addr: String,
}

impl Server {
    fn start(data: &Path) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_mpg"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(data)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(a) = line.strip_prefix("listening on http://") {
                    let _ = tx.send(a.to_string());
                }
            }
        });
        let mut s = Server {
            child,
            addr: String::new(),
        };
        // `s` is built first so that a timeout here still kills the child (in `drop`).
        s.addr = rx
            .recv_timeout(TIMEOUT)
            .expect("mpg serve did not report its address in time");
        s
    }

    /// One request on a fresh connection; returns the status and the JSON body.
    fn call(&self, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
        let mut sock = TcpStream::connect(&self.addr).unwrap();
        sock.set_read_timeout(Some(TIMEOUT)).unwrap();
        sock.set_write_timeout(Some(TIMEOUT)).unwrap();
        let body = body.map(Value::to_string).unwrap_or_default();
        write!(
            sock,
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\n\
             Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
            self.addr,
            body.len()
        )
        .unwrap();
        let mut resp = Vec::new();
        sock.read_to_end(&mut resp).unwrap();
        let text = String::from_utf8(resp).unwrap();
        let status: u16 = text[9..12].parse().unwrap();
        let (_, payload) = text.split_once("\r\n\r\n").unwrap();
        let v = serde_json::from_str(payload).unwrap_or(Value::Null);
        (status, v)
    }

    fn sigkill(mut self) {
        // `Child::kill` is SIGKILL on unix: no signal handler, no graceful shutdown.
        self.child.kill().unwrap();
        let status = self.child.wait().unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::process::ExitStatusExt;
            assert_eq!(status.signal(), Some(9), "{status:?}");
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

const OBS: [[f32; 3]; 3] = [[3.0, 3.0, 0.0], [2.0, 1.0, 2.0], [0.0, 0.0, 5.0]];
const NEXT: [[f32; 3]; 3] = [[3.0, 2.0, 1.0], [1.0, 1.0, 2.0], [0.0, 1.0, 6.0]];
const ACT: [f32; 3] = [1.0, 2.0, 0.0];

fn scores(s: &Server) -> Vec<Vec<f32>> {
    let body = json!({"inputs": [
        {"name": "obs", "shape": [3, 3], "datatype": "FP32", "data": OBS},
        {"name": "action", "shape": [3, 1], "datatype": "FP32", "data": ACT},
        {"name": "next_obs", "shape": [3, 3], "datatype": "FP32", "data": NEXT},
    ]});
    let (st, v) = s.call("POST", "/v2/models/grid/infer", Some(&body));
    assert_eq!(st, 200, "{v}");
    v["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| serde_json::from_value(o["data"].clone()).unwrap())
        .collect()
}

/// Run a training job (`pretrain` or `update`) to its end: the 202 and its job, polled until
/// it is no longer running; the finished job (checkpointed when it succeeded).
fn train(s: &Server, kind: &str, steps: usize) -> Value {
    let (st, v) = s.call(
        "POST",
        &format!("/v1/models/grid/{kind}"),
        Some(&json!({ "steps": steps })),
    );
    assert_eq!(st, 202, "{v}");
    let id = v["id"].as_u64().unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let (st, v) = s.call("GET", &format!("/v1/models/grid/jobs/{id}"), None);
        assert_eq!(st, 200, "{v}");
        if v["status"] != "running" {
            assert_eq!(v["status"], "succeeded", "{v}");
            return v;
        }
        assert!(t0.elapsed().as_secs() < 120, "the job did not finish: {v}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn sigkill_after_an_acknowledged_update_loses_nothing() {
    let data = tempfile::tempdir().unwrap();
    let s = Server::start(data.path());
    let (st, v) = s.call(
        "POST",
        "/v1/models",
        Some(&json!({
            "name": "grid",
            "env_id": "MPG-GridCorners-BottomLeft-v0",
            "method": "mpg",
            "config": {"hidden": 32, "lstm_hidden": 16, "demo_len": 8, "batch_size": 32},
            "seed": 1,
            "demos": {"target_episodes": 2, "pool": [["MPG-GridCorners-TopRight-v0", 4]]},
        })),
    );
    assert_eq!(st, 201, "{v}");
    train(&s, "pretrain", 3);
    let (st, v) = s.call(
        "POST",
        "/v1/models/grid/observe",
        Some(&json!({"obs": OBS, "action": ACT, "next_obs": NEXT, "done": [0, 0, 1]})),
    );
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["total_observed"], 3);
    let before = scores(&s);
    let v = train(&s, "update", 4);
    assert_eq!(v["stats"]["disc_steps"], 4, "{v}");
    // Scoring reads and writes nothing: the kill below still lands with no flush after the
    // job's success was read.
    let acked = scores(&s);
    assert_ne!(
        acked, before,
        "the update changed nothing, so this test would prove nothing"
    );
    s.sigkill();

    let s = Server::start(data.path());
    let (st, v) = s.call("GET", "/v1/models/grid", None);
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["observed"], 3, "the observed transitions were replayed");
    assert_eq!(scores(&s), acked, "the acknowledged update is present");

    // Twice over: a restart must not change what it loaded.
    s.sigkill();
    let s = Server::start(data.path());
    assert_eq!(scores(&s), acked);
    // And training goes on from there, with the replayed transitions in the buffer.
    let v = train(&s, "update", 1);
    assert_eq!(v["stats"]["policy_transitions"], 3, "{v}");
}
