//! # mpg-server: MPG over HTTP
//!
//! An axum application: environment sessions any HTTP client can drive (make, reset, step,
//! render, close), reward models scored through the Open Inference Protocol (KServe v2) and
//! trained online through MPG's own routes, uploaded demonstration datasets, health, and
//! Prometheus metrics. [`app`] builds the router apart from [`serve`], so tests drive it
//! without a socket. [`openapi`] is the OpenAPI 3 document of every route, served at
//! `GET /openapi.json` and committed as `server/openapi.json`.
//!
//! Every bad input is a 4xx with a JSON body `{"error": {"code", "message"}}` ([`ApiError`]).
//! Limits: body size, sessions, request time, concurrent requests. A bearer token is required
//! when one is configured, and [`serve`] refuses to bind off loopback without one.
//!
//! ```no_run
//! # async fn run() -> Result<(), mpg_server::ApiError> {
//! let config = mpg_server::ServerConfig::default();
//! mpg_server::serve("127.0.0.1:8080".parse().unwrap(), config).await
//! # }
//! ```

#![warn(missing_docs)]

mod dashboard;
mod datasets;
mod error;
mod layers;
mod metrics;
mod models;
mod openapi;
mod sessions;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::{Json, Router};
use serde::Serialize;
use utoipa::{OpenApi, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

pub use error::ApiError;
pub use metrics::Metrics;
/// The observe log's format (`observed.f32`), for tools and fuzzing that read one.
pub use models::log as observe_log;
pub use models::{MAX_BATCH, decode_infer_request};
pub use openapi::openapi_json;

/// Server settings; every limit has a default a single user never hits.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Required bearer token; `None` allows anyone (loopback only, see [`serve`]).
    pub token: Option<String>,
    /// Where models and checkpoints live.
    pub data_dir: PathBuf,
    /// Largest request body, bytes.
    pub max_body_bytes: usize,
    /// Most open env sessions.
    pub max_sessions: usize,
    /// Sessions idle longer than this are closed.
    pub session_ttl: Duration,
    /// Longest a request may take.
    pub request_timeout: Duration,
    /// Most requests served at once; more wait in line (health probes never do).
    pub max_concurrency: usize,
    /// Longest a request waits in that line before a 503.
    pub permit_wait: Duration,
    /// Longest a client may take to send a request's headers before its connection is closed.
    pub header_read_timeout: Duration,
    /// The runs the dashboard shows (`mpg serve --runs DIR`); `None` turns it off.
    pub runs_dir: Option<PathBuf>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            token: None,
            data_dir: PathBuf::from("mpg-data"),
            max_body_bytes: 16 << 20,
            max_sessions: 1024,
            session_ttl: Duration::from_secs(600),
            request_timeout: Duration::from_secs(60),
            max_concurrency: 256,
            permit_wait: Duration::from_secs(5),
            header_read_timeout: Duration::from_secs(10),
            runs_dir: None,
        }
    }
}

/// Shared state of the application.
pub struct AppState {
    config: ServerConfig,
    sessions: sessions::Sessions,
    models: models::Models,
    datasets: datasets::Datasets,
    metrics: Metrics,
    permits: Arc<tokio::sync::Semaphore>,
}

impl AppState {
    /// State for `config`, with every model found in its data directory loaded (and its
    /// observed transitions replayed).
    pub fn new(config: ServerConfig) -> Result<Arc<Self>, ApiError> {
        let models = models::Models::load_all(&config.data_dir);
        let metrics = Metrics::new();
        metrics.models.set(models.len() as i64);
        Ok(Arc::new(AppState {
            sessions: sessions::Sessions::new(config.max_sessions, config.session_ttl),
            models,
            datasets: datasets::Datasets::open(&config.data_dir),
            metrics,
            permits: Arc::new(tokio::sync::Semaphore::new(config.max_concurrency)),
            config,
        }))
    }

    /// Close sessions idle past their time; returns how many were closed.
    pub fn expire_sessions(&self) -> usize {
        self.sessions.expire()
    }
}

/// The routes, as two groups: open to anyone, and behind the bearer token when one is set.
///
/// Every route is registered through `routes!` from its `#[utoipa::path]`, so the router and
/// the OpenAPI document come from one list and cannot disagree.
fn routes() -> (OpenApiRouter<Arc<AppState>>, OpenApiRouter<Arc<AppState>>) {
    let public = OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(live))
        .routes(routes!(ready))
        .routes(routes!(metrics::render))
        .routes(routes!(openapi::serve_doc))
        // The dashboard's page, script and style hold no data: left out of the document,
        // which describes the API (docs/HTTP.md, "Dashboard").
        .route("/dashboard", axum::routing::get(dashboard::page))
        .route("/dashboard/app.js", axum::routing::get(dashboard::script))
        .route("/dashboard/app.css", axum::routing::get(dashboard::style));
    let protected = OpenApiRouter::new()
        .routes(routes!(dashboard::list_runs))
        .routes(routes!(dashboard::report))
        .routes(routes!(dashboard::curves))
        .routes(routes!(dashboard::run))
        .routes(routes!(dashboard::run_maps))
        .routes(routes!(dashboard::run_episode))
        .routes(routes!(dashboard::compare))
        .routes(routes!(server_metadata))
        .routes(routes!(sessions::list_ids, sessions::create))
        .routes(routes!(sessions::describe, sessions::close))
        .routes(routes!(sessions::reset))
        .routes(routes!(sessions::step))
        .routes(routes!(sessions::render))
        .routes(routes!(datasets::list, datasets::upload))
        .routes(routes!(datasets::get, datasets::delete))
        .routes(routes!(models::routes::methods))
        .routes(routes!(models::routes::list, models::routes::create))
        .routes(routes!(models::routes::get, models::routes::delete))
        .routes(routes!(models::train::pretrain))
        .routes(routes!(models::routes::observe))
        .routes(routes!(models::train::update))
        .routes(routes!(models::routes::checkpoint))
        .routes(routes!(models::train::jobs))
        .routes(routes!(models::train::job, models::train::cancel_job))
        .routes(routes!(models::routes::metadata))
        .routes(routes!(models::routes::model_ready))
        .routes(routes!(models::routes::infer));
    (public, protected)
}

/// The OpenAPI 3 document of every route (also served at `GET /openapi.json` and committed as
/// `server/openapi.json`).
pub fn openapi() -> utoipa::openapi::OpenApi {
    let (public, protected) = routes();
    let mut doc = public.merge(protected).into_openapi();
    utoipa::Modify::modify(&openapi::CommonResponses, &mut doc);
    doc
}

/// The router with every route and layer.
pub fn app(state: Arc<AppState>) -> Router {
    let (public, protected) = routes();
    let protected = protected.route_layer(middleware::from_fn_with_state(state.clone(), auth));
    let (router, _) = public.merge(protected).split_for_parts();
    router
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::track,
        ))
        .layer(axum::extract::DefaultBodyLimit::max(
            state.config.max_body_bytes,
        ))
        .layer(middleware::from_fn_with_state(state.clone(), layers::admit))
        .layer(middleware::from_fn(layers::shape_errors))
        .with_state(state)
}

async fn auth(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    if let Some(token) = &state.config.token {
        let ok = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .is_some_and(|t| constant_time_eq(t.as_bytes(), token.as_bytes()));
        if !ok {
            return ApiError::Unauthorized.into_response();
        }
    }
    next.run(req).await
}

/// Compare without an early exit, so the time taken does not reveal the token's prefix.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// `{"live": true}` while the process serves.
#[derive(Serialize, ToSchema)]
struct Live {
    live: bool,
}

/// `{"ready": true}` once models are loaded (they are before the socket opens), with the model
/// directories that failed to load and are not served.
#[derive(Serialize, ToSchema)]
struct Ready {
    ready: bool,
    /// Model directories that failed to load, by name, with why; empty when all loaded.
    broken_models: Vec<BrokenModel>,
}

/// A model directory that failed to load.
#[derive(Serialize, ToSchema)]
struct BrokenModel {
    name: String,
    error: String,
}

/// Open Inference Protocol server metadata.
#[derive(Serialize, ToSchema)]
struct ServerMetadata {
    #[schema(example = "mpg")]
    name: &'static str,
    version: &'static str,
    /// MPG's additions to the protocol.
    extensions: Vec<&'static str>,
}

/// Liveness (Open Inference Protocol).
#[utoipa::path(get, path = "/v2/health/live", tag = "health",
    responses((status = 200, description = "The server is up", body = Live)))]
async fn live() -> Json<Live> {
    Json(Live { live: true })
}

/// Readiness (Open Inference Protocol).
#[utoipa::path(get, path = "/v2/health/ready", tag = "health",
    responses((status = 200, description = "The server takes requests", body = Ready)))]
async fn ready(State(state): State<Arc<AppState>>) -> Json<Ready> {
    let broken_models = state
        .models
        .broken()
        .into_iter()
        .map(|(name, error)| BrokenModel { name, error })
        .collect();
    Json(Ready {
        ready: true,
        broken_models,
    })
}

/// Server metadata (Open Inference Protocol).
#[utoipa::path(get, path = "/v2", tag = "inference",
    responses((status = 200, description = "Name, version and extensions", body = ServerMetadata)))]
async fn server_metadata() -> Json<ServerMetadata> {
    Json(ServerMetadata {
        name: "mpg",
        version: env!("CARGO_PKG_VERSION"),
        extensions: vec!["env_sessions", "model_lifecycle", "datasets"],
    })
}

async fn not_found(req: Request) -> ApiError {
    ApiError::NotFound(format!(
        "no route for {} {}",
        req.method(),
        req.uri().path()
    ))
}

/// Names of models and datasets double as directory names: keep them short and plain.
pub(crate) fn valid_name(kind: &str, name: &str) -> Result<(), ApiError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(ApiError::BadRequest(format!(
            "{kind} name `{name}` must be 1 to 64 characters of [A-Za-z0-9_-]"
        )))
    }
}

/// Seeds are JSON integers of the document's `int64` range: 0 to 2^63−1.
pub(crate) fn check_seed(what: &str, seed: u64) -> Result<(), ApiError> {
    if seed > i64::MAX as u64 {
        return Err(ApiError::BadRequest(format!(
            "{what} {seed} is past 2^63-1 ({})",
            i64::MAX
        )));
    }
    Ok(())
}

/// Parse JSON bytes into `T` (an empty or `null` body reads as `{}`), every failure a 400.
///
/// An integer may be written with a zero fraction (`10.0`): JSON Schema counts such a number
/// as an integer, and so do clients that hold every number as a double. serde does not, so a
/// body it refuses for a float where an integer goes is parsed again with those floats made
/// integers; only that rare path pays for the generic parse.
pub(crate) fn parse_slice<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    // A JSON `null` is no body, as the document's optional bodies say (`oneOf [T, null]`).
    if bytes.is_empty() || bytes.trim_ascii() == b"null" {
        return serde_json::from_slice(b"{}")
            .map_err(|e| ApiError::BadRequest(format!("empty body: {e}")));
    }
    match serde_json::from_slice(bytes) {
        Ok(v) => Ok(v),
        Err(e)
            if e.to_string().starts_with("invalid type: floating point")
                || e.to_string().starts_with("data did not match any variant") =>
        {
            let mut v: serde_json::Value = serde_json::from_slice(bytes)
                .map_err(|_| ApiError::BadRequest(format!("invalid JSON body: {e}")))?;
            integral_floats_to_ints(&mut v);
            serde_json::from_value(v)
                .map_err(|e2| ApiError::BadRequest(format!("invalid JSON body: {e2} ({e})")))
        }
        Err(e) => Err(ApiError::BadRequest(format!("invalid JSON body: {e}"))),
    }
}

/// Turn every float with a zero fraction that fits an `i64` or `u64` into that integer (a
/// float field reads an integer just as well).
pub(crate) fn integral_floats_to_ints(v: &mut serde_json::Value) {
    use serde_json::Value;
    // Iterative: a deeply nested body must not overflow the stack.
    let mut stack = vec![v];
    while let Some(v) = stack.pop() {
        match v {
            Value::Number(n) => {
                if let Some(f) = n.as_f64().filter(|_| n.is_f64())
                    && f.fract() == 0.0
                {
                    // 2^63 and 2^64 are exact doubles; the casts below are exact under them.
                    if (0.0..18_446_744_073_709_551_616.0).contains(&f) {
                        *n = (f as u64).into();
                    } else if (-9_223_372_036_854_775_808.0..0.0).contains(&f) {
                        *n = (f as i64).into();
                    }
                }
            }
            Value::Array(a) => stack.extend(a.iter_mut()),
            Value::Object(o) => stack.extend(o.values_mut()),
            _ => {}
        }
    }
}

/// Parse a JSON body into `T`, turning every failure into a 4xx with a message.
pub(crate) fn parse_body<T: serde::de::DeserializeOwned>(
    body: Result<axum::body::Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<T, ApiError> {
    parse_slice(&body?)
}

/// Fix glibc's malloc thresholds for a long-running server: blocks of 4 MiB and more are
/// mmapped, and up to 2 MiB free at the top of a heap is kept rather than trimmed. Call once at
/// start, from a binary that runs the server (`mpg serve` does). No-op off glibc.
///
/// By default glibc raises both thresholds each time a large mmapped block is freed; under a
/// steady mix of large batches and single transitions the server's RSS then kept creeping up
/// (docs/BENCHMARKS.md, "HTTP server"). Fixing the mmap threshold at glibc's initial 128 KiB
/// stopped the creep but cost a page fault storm per request (the SGEMM packing buffers of a
/// score are larger than that), which made single requests markedly slower; these values keep
/// both the latency and a flat RSS.
pub fn tune_malloc() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; glibc documents it as safe to call at
    // any time, and a failure (return 0) leaves the defaults, which are fine.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 2 << 20);
    }
}

/// Bind `addr` and serve until SIGINT/SIGTERM, finishing in-flight requests.
///
/// Refuses to start on a non-loopback address without a token: an open env and reward server
/// on a network is an invitation.
pub async fn serve(addr: SocketAddr, config: ServerConfig) -> Result<(), ApiError> {
    if !addr.ip().is_loopback() && config.token.is_none() {
        return Err(ApiError::BadRequest(format!(
            "refusing to listen on {addr} without a token: pass --token (or set MPG_TOKEN), or bind 127.0.0.1"
        )));
    }
    std::fs::create_dir_all(&config.data_dir).map_err(|e| {
        ApiError::Internal(format!(
            "cannot create data dir {}: {e}",
            config.data_dir.display()
        ))
    })?;
    let state = AppState::new(config)?;
    let sweeper = state.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs(10));
        loop {
            tick.tick().await;
            let n = sweeper.expire_sessions();
            if n > 0 {
                tracing::info!(closed = n, "expired idle env sessions");
            }
        }
    });
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| ApiError::Internal(format!("cannot bind {addr}: {e}")))?;
    let local = listener
        .local_addr()
        .map_err(|e| ApiError::Internal(e.to_string()))?;
    tracing::info!(%local, "mpg server listening");
    // A line on stdout that scripts (and tests) can wait for.
    println!("listening on http://{local}");
    if state.config.runs_dir.is_some() {
        println!("dashboard on http://{local}/dashboard");
    }
    serve_listener(listener, state, shutdown_signal()).await?;
    tracing::info!("mpg server stopped");
    Ok(())
}

/// Serve `state` on `listener` until `shutdown` resolves, then stop accepting and let every
/// open connection finish its request in flight.
///
/// Each connection is HTTP/1.1 with a header-read timeout
/// ([`ServerConfig::header_read_timeout`]): a client that trickles its headers is cut off, not
/// left holding a connection.
pub async fn serve_listener(
    listener: tokio::net::TcpListener,
    state: Arc<AppState>,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> Result<(), ApiError> {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let header_timeout = state.config.header_read_timeout;
    let jobs = state.clone();
    let service = hyper_util::service::TowerToHyperService::new(app(state));
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let mut conns = tokio::task::JoinSet::new();
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let (stream, _) = tokio::select! {
            () = &mut shutdown => break,
            acc = listener.accept() => match acc {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors, say: back off instead of spinning.
                    tracing::warn!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        while conns.try_join_next().is_some() {}
        let service = service.clone();
        let mut stop = stop_rx.clone();
        conns.spawn(async move {
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout);
            let conn = builder.serve_connection(TokioIo::new(stream), service);
            let mut conn = std::pin::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => {}
                _ = async { let _ = stop.wait_for(|s| *s).await; } => {
                    conn.as_mut().graceful_shutdown();
                    let _ = conn.await;
                }
            }
        });
    }
    drop(listener);
    // Training jobs stop at their next step, checkpoint what they ran and record it, before
    // the process exits.
    jobs.models.stop_jobs(JOB_STOP_WAIT).await;
    let _ = stop_tx.send(true);
    while conns.join_next().await.is_some() {}
    Ok(())
}

/// Longest a shutdown waits for training jobs to stop (one step and a checkpoint each).
const JOB_STOP_WAIT: Duration = Duration::from_secs(30);

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
