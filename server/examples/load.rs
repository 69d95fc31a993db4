//! A bounded loopback load test of the HTTP server, and its in-process baseline.
//!
//! ```sh
//! cargo run --release -p mpg-server --example load            # about a minute and a half
//! cargo run --release -p mpg-server --example load -- --seconds 2 --soak-seconds 10
//! ```
//!
//! Starts the server as a child process (this binary again, bound to 127.0.0.1 on a free port,
//! on a temporary data directory), makes a Maze2D MPG reward at the paper's sizes, then
//! measures, each phase stopping at a request count or a time limit, whichever comes first:
//!
//! 1. scored transitions/s at batch 1024: in-process `RewardModel::score` on the same
//!    checkpoint, then `POST /v2/models/{name}/infer` from one client;
//! 2. latency of single-transition infer requests from 1 and from 64 concurrent clients
//!    (keep-alive connections), p50/p99/max;
//! 3. the server's RSS (`VmRSS`) before and after a soak of single and batch requests (after
//!    a short warm-up round of the same mix).
//!
//! Every response is checked for status 200, and the first of each kind against the
//! in-process scores (1e-6). Prints a table and, last, one JSON line. Loopback only.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use http_body_util::{BodyExt, Full};
use hyper::Request;
use hyper::client::conn::http1::SendRequest;
use hyper_util::rt::TokioIo;
use serde_json::{Value, json};

const MODEL: &str = "bench";
const ENV: &str = "MPG-Maze2D-v0";

type Error = Box<dyn std::error::Error + Send + Sync>;

struct Args {
    seconds: f64,
    soak_seconds: f64,
    max_requests: usize,
}

fn args() -> Result<Args, Error> {
    let mut a = Args {
        seconds: 8.0,
        soak_seconds: 45.0,
        max_requests: 200_000,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || -> Result<String, Error> {
            it.next().ok_or_else(|| format!("{k} needs a value").into())
        };
        match k.as_str() {
            "--seconds" => a.seconds = val()?.parse()?,
            "--soak-seconds" => a.soak_seconds = val()?.parse()?,
            "--max-requests" => a.max_requests = val()?.parse()?,
            "--serve" => {}
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    if !(a.seconds > 0.0 && a.soak_seconds > 0.0 && a.max_requests > 0) {
        return Err("--seconds, --soak-seconds and --max-requests must be positive".into());
    }
    Ok(a)
}

/// The server child: killed however the parent ends.
struct ServerProcess {
    child: Child,
    addr: String,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start_server(data: &Path) -> Result<ServerProcess, Error> {
    let mut child = Command::new(std::env::current_exe()?)
        .arg("--serve")
        .env("MPG_LOAD_DATA_DIR", data)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if let Some(a) = line.strip_prefix("listening on http://") {
                let _ = tx.send(a.to_string());
            }
        }
    });
    let mut s = ServerProcess {
        child,
        addr: String::new(),
    };
    s.addr = rx.recv_timeout(Duration::from_secs(60))?;
    Ok(s)
}

fn rss_kib(pid: u32) -> Result<u64, Error> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let line = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .ok_or("no VmRSS")?;
    Ok(line.split_whitespace().nth(1).ok_or("bad VmRSS")?.parse()?)
}

/// One keep-alive HTTP/1.1 connection.
struct Conn {
    tx: SendRequest<Full<hyper::body::Bytes>>,
    host: String,
}

impl Conn {
    async fn open(addr: &str) -> Result<Conn, Error> {
        let stream = tokio::net::TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        let (tx, conn) = hyper::client::conn::http1::handshake(TokioIo::new(stream)).await?;
        tokio::spawn(conn);
        Ok(Conn {
            tx,
            host: addr.to_string(),
        })
    }

    async fn send(
        &mut self,
        method: &str,
        path: &str,
        body: hyper::body::Bytes,
    ) -> Result<(u16, hyper::body::Bytes), Error> {
        self.tx.ready().await?;
        let req = Request::builder()
            .method(method)
            .uri(path)
            .header("host", &self.host)
            .header("content-type", "application/json")
            .body(Full::new(body))?;
        let resp = self.tx.send_request(req).await?;
        let status = resp.status().as_u16();
        let bytes = resp.into_body().collect().await?.to_bytes();
        Ok((status, bytes))
    }

    async fn ok(&mut self, method: &str, path: &str, body: &Value) -> Result<Value, Error> {
        let (s, b) = self
            .send(method, path, body.to_string().into_bytes().into())
            .await?;
        if !(200..300).contains(&s) {
            return Err(format!("{method} {path}: {s} {}", String::from_utf8_lossy(&b)).into());
        }
        Ok(serde_json::from_slice(&b)?)
    }
}

/// Rows of expert transitions to score.
struct Rows {
    obs: Vec<f32>,
    act: Vec<f32>,
    next: Vec<f32>,
    od: usize,
    ad: usize,
}

impl Rows {
    fn take(&self, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (od, ad) = (self.od, self.ad);
        let total = self.obs.len() / od;
        let idx = (0..n).map(|i| i % total);
        let mut o = Vec::with_capacity(n * od);
        let mut a = Vec::with_capacity(n * ad);
        let mut x = Vec::with_capacity(n * od);
        for i in idx {
            o.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            a.extend_from_slice(&self.act[i * ad..(i + 1) * ad]);
            x.extend_from_slice(&self.next[i * od..(i + 1) * od]);
        }
        (o, a, x)
    }

    /// An infer request body for the first `n` rows, in the protocol's flat form.
    fn infer_body(&self, n: usize) -> hyper::body::Bytes {
        let (o, a, x) = self.take(n);
        let body = json!({"inputs": [
            {"name": "obs", "shape": [n, self.od], "datatype": "FP32", "data": o},
            {"name": "action", "shape": [n, self.ad], "datatype": "FP32", "data": a},
            {"name": "next_obs", "shape": [n, self.od], "datatype": "FP32", "data": x},
        ], "outputs": [{"name": "reward"}]});
        body.to_string().into_bytes().into()
    }
}

fn check_rewards(bytes: &[u8], want: &[f32]) -> Result<(), Error> {
    let v: Value = serde_json::from_slice(bytes)?;
    let got: Vec<f32> = serde_json::from_value(v["outputs"][0]["data"].clone())?;
    if got.len() != want.len() {
        return Err(format!("{} rewards, expected {}", got.len(), want.len()).into());
    }
    for (g, w) in got.iter().zip(want) {
        if (g - w).abs() > 1e-6 {
            return Err(format!("HTTP reward {g} vs in-process {w}").into());
        }
    }
    Ok(())
}

fn percentile(sorted: &[Duration], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[k].as_secs_f64() * 1e3
}

/// `clients` connections, each sending `body` back to back until `limit` requests in all or
/// `secs` seconds; returns every latency and the wall time.
async fn closed_loop(
    addr: &str,
    clients: usize,
    body: hyper::body::Bytes,
    limit: usize,
    secs: f64,
) -> Result<(Vec<Duration>, Duration), Error> {
    let path = format!("/v2/models/{MODEL}/infer");
    let left = Arc::new(std::sync::atomic::AtomicIsize::new(
        limit.min(isize::MAX as usize) as isize,
    ));
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let (addr, path, body, left) = (addr.to_string(), path.clone(), body.clone(), left.clone());
        tasks.push(tokio::spawn(async move {
            let mut c = Conn::open(&addr).await?;
            let mut lat = Vec::new();
            while Instant::now() < deadline
                && left.fetch_sub(1, std::sync::atomic::Ordering::Relaxed) > 0
            {
                let t = Instant::now();
                let (s, b) = c.send("POST", &path, body.clone()).await?;
                lat.push(t.elapsed());
                if s != 200 {
                    return Err::<_, Error>(
                        format!("status {s}: {}", String::from_utf8_lossy(&b)).into(),
                    );
                }
            }
            Ok(lat)
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await??);
    }
    let wall = t0.elapsed();
    all.sort();
    Ok((all, wall))
}

fn serve_child() -> Result<(), Error> {
    let data = PathBuf::from(std::env::var_os("MPG_LOAD_DATA_DIR").ok_or("no data dir")?);
    let config = mpg_server::ServerConfig {
        data_dir: data,
        ..Default::default()
    };
    // As `mpg serve` does; MPG_LOAD_MALLOC=default leaves glibc's dynamic threshold on,
    // to see what it costs.
    if std::env::var("MPG_LOAD_MALLOC").as_deref() != Ok("default") {
        mpg_server::tune_malloc();
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(mpg_server::serve("127.0.0.1:0".parse()?, config))?;
    Ok(())
}

fn main() -> Result<(), Error> {
    if std::env::args().nth(1).as_deref() == Some("--serve") {
        return serve_child();
    }
    let a = args()?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    eprintln!("load average before: {}", load.trim());
    let data = tempfile::tempdir()?;
    let server = start_server(data.path())?;
    let pid = server.child.id();
    eprintln!("server pid {pid} on {}", server.addr);

    // The client gets one thread: on a small machine the server needs the rest.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let addr = server.addr.clone();
    let report = rt.block_on(async move { run(&a, &addr, pid, data.path()).await })?;
    drop(server);
    println!("{report}");
    Ok(())
}

async fn run(a: &Args, addr: &str, pid: u32, data: &Path) -> Result<Value, Error> {
    let mut c = Conn::open(addr).await?;
    let t = Instant::now();
    c.ok(
        "POST",
        "/v1/models",
        &json!({
            "name": MODEL, "env_id": ENV, "method": "mpg", "seed": 0,
            "demos": {"target_episodes": 4, "seed": 0, "pool": [["MPG-Maze2D-Green-v0", 20]]},
        }),
    )
    .await?;
    eprintln!(
        "model made in {:.1} s (paper sizes: hidden 256, LSTM 2x128)",
        t.elapsed().as_secs_f64()
    );

    // Transitions to score: the expert's, from a seed the model never saw.
    let cfg = mpg_envs::dataset::GenerateConfig {
        episodes: 8,
        seed: 777,
        ..Default::default()
    };
    let d = mpg_envs::dataset::generate(ENV, &Default::default(), &cfg, &|_| {})?;
    let rows = Rows {
        od: d.obs_dim,
        ad: d.act_dim,
        obs: d.observations,
        act: d.actions,
        next: d.next_observations,
    };

    // 1. In process, the same checkpoint, batch 1024.
    let model = mpg_reward::RewardModel::load(&data.join("models").join(MODEL))?;
    let (o, ac, x) = rows.take(1024);
    let done = vec![0.0; 1024];
    let mut sc = mpg_reward::Scores::new();
    model.score(&o, &ac, &x, &done, &mut sc)?; // warm-up
    let want_batch = sc.reward.clone();
    let (mut n, t0) = (0usize, Instant::now());
    while t0.elapsed().as_secs_f64() < a.seconds && n < a.max_requests {
        model.score(&o, &ac, &x, &done, &mut sc)?;
        n += 1;
    }
    let inproc = (n * 1024) as f64 / t0.elapsed().as_secs_f64();
    let (o1, a1, x1) = rows.take(1);
    model.score(&o1, &a1, &x1, &[0.0], &mut sc)?;
    let want_single = sc.reward.clone();
    let t1 = Instant::now();
    let mut k = 0;
    while t1.elapsed().as_secs_f64() < 1.0 && k < 100_000 {
        model.score(&o1, &a1, &x1, &[0.0], &mut sc)?;
        k += 1;
    }
    let inproc_single_us = t1.elapsed().as_secs_f64() * 1e6 / k as f64;
    drop(model);
    eprintln!(
        "in-process batch 1024: {inproc:.0} transitions/s; one transition: {inproc_single_us:.1} µs"
    );

    // 2. Over HTTP, batch 1024, one client.
    let path = format!("/v2/models/{MODEL}/infer");
    let batch = rows.infer_body(1024);
    let (s, b) = c.send("POST", &path, batch.clone()).await?;
    if s != 200 {
        return Err(format!("infer: {s}").into());
    }
    check_rewards(&b, &want_batch)?;
    let (lat, wall) = closed_loop(addr, 1, batch.clone(), a.max_requests, a.seconds).await?;
    let http = (lat.len() * 1024) as f64 / wall.as_secs_f64();
    eprintln!(
        "HTTP batch 1024: {http:.0} transitions/s ({:.0}% of in-process), {} requests of {} KiB, p50 {:.2} ms",
        100.0 * http / inproc,
        lat.len(),
        batch.len() / 1024,
        percentile(&lat, 0.5)
    );

    // 3. Single transitions, 1 and 64 clients.
    let single = rows.infer_body(1);
    let (s, b) = c.send("POST", &path, single.clone()).await?;
    if s != 200 {
        return Err(format!("infer: {s}").into());
    }
    check_rewards(&b, &want_single)?;
    let mut singles = Vec::new();
    for clients in [1usize, 64] {
        let (lat, wall) =
            closed_loop(addr, clients, single.clone(), a.max_requests, a.seconds).await?;
        let row = json!({
            "clients": clients,
            "requests": lat.len(),
            "requests_per_s": lat.len() as f64 / wall.as_secs_f64(),
            "p50_ms": percentile(&lat, 0.5),
            "p99_ms": percentile(&lat, 0.99),
            "max_ms": percentile(&lat, 1.0),
        });
        eprintln!(
            "single transition, {clients:>2} client(s): {} requests, {:.0} req/s, p50 {:.3} ms, p99 {:.3} ms, max {:.2} ms",
            lat.len(),
            row["requests_per_s"].as_f64().unwrap_or(0.0),
            row["p50_ms"].as_f64().unwrap_or(0.0),
            row["p99_ms"].as_f64().unwrap_or(0.0),
            row["max_ms"].as_f64().unwrap_or(0.0),
        );
        singles.push(row);
    }

    // 4. RSS across a soak: 64 single-transition clients and 2 batch clients at once. A
    // short round of the same mix first, so the allocator's arenas for this concurrency are
    // grown before the "before" reading: what is left to see is growth per request.
    let warm = (a.soak_seconds / 8.0).clamp(1.0, 5.0);
    let (w1, w2) = tokio::join!(
        closed_loop(addr, 64, single.clone(), usize::MAX, warm),
        closed_loop(addr, 2, batch.clone(), usize::MAX, warm),
    );
    w1?;
    w2?;
    let rss_before = rss_kib(pid)?;
    let t = Instant::now();
    // RSS every eighth of the soak: growth that levels off is the allocator settling, growth
    // that keeps going is a leak.
    let soak = a.soak_seconds;
    let sampler = tokio::spawn(async move {
        let mut trace = Vec::new();
        for _ in 0..8 {
            tokio::time::sleep(Duration::from_secs_f64(soak / 8.0)).await;
            trace.push(rss_kib(pid).unwrap_or(0));
        }
        trace
    });
    let (sl, bl) = tokio::join!(
        closed_loop(addr, 64, single.clone(), usize::MAX, soak),
        closed_loop(addr, 2, batch.clone(), usize::MAX, soak),
    );
    let (sl, bl) = (sl?, bl?);
    let rss_after = rss_kib(pid)?;
    let trace = sampler.await?;
    let soak_requests = sl.0.len() + bl.0.len();
    eprintln!(
        "soak {:.0} s: {soak_requests} requests ({} single, {} batch 1024); RSS {rss_before} KiB -> {rss_after} KiB ({:+.1}%)",
        t.elapsed().as_secs_f64(),
        sl.0.len(),
        bl.0.len(),
        100.0 * (rss_after as f64 - rss_before as f64) / rss_before as f64
    );
    eprintln!("RSS during the soak, KiB: {trace:?}");
    let (_, metrics) = c.send("GET", "/metrics", hyper::body::Bytes::new()).await?;
    let scored = String::from_utf8_lossy(&metrics)
        .lines()
        .find(|l| l.starts_with("mpg_scored_transitions_total"))
        .and_then(|l| l.split_whitespace().nth(1).map(str::to_string))
        .unwrap_or_default();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    eprintln!("load average after: {}", load.trim());
    Ok(json!({
        "env": ENV,
        "inprocess_batch1024_per_s": inproc,
        "inprocess_single_us": inproc_single_us,
        "http_batch1024_per_s": http,
        "http_vs_inprocess": http / inproc,
        "singles": singles,
        "rss_kib_before": rss_before,
        "rss_kib_after": rss_after,
        "rss_kib_trace": trace,
        "soak_requests": soak_requests,
        "server_scored_transitions": scored,
        "loadavg_after": load.trim(),
    }))
}
