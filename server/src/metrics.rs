//! Prometheus metrics: request counts and latency per route, env steps, open sessions.

use std::sync::Arc;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

use crate::AppState;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RouteLabels {
    route: String,
    method: String,
    status: u16,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RouteOnly {
    route: String,
}

/// The server's metrics and their registry.
pub struct Metrics {
    registry: Registry,
    requests: Family<RouteLabels, Counter>,
    latency: Family<RouteOnly, Histogram>,
    /// Env steps served.
    pub env_steps: Counter,
    /// Open env sessions.
    pub sessions: Gauge,
    /// Transitions scored by reward models.
    pub scored: Counter,
    /// Loaded reward models.
    pub models: Gauge,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// A fresh registry with every metric.
    pub fn new() -> Self {
        let mut registry = Registry::with_prefix("mpg");
        let requests = Family::<RouteLabels, Counter>::default();
        // 50 µs to ~6.5 s: single env steps are tens of microseconds, big batches seconds.
        let latency = Family::<RouteOnly, Histogram>::new_with_constructor(|| {
            Histogram::new(exponential_buckets(0.00005, 2.0, 18))
        });
        let env_steps = Counter::default();
        let sessions = Gauge::default();
        let scored = Counter::default();
        let models = Gauge::default();
        registry.register(
            "http_requests",
            "HTTP requests by route, method and status",
            requests.clone(),
        );
        registry.register(
            "http_request_duration_seconds",
            "Request latency by route",
            latency.clone(),
        );
        registry.register("env_steps", "Env steps served over HTTP", env_steps.clone());
        registry.register("env_sessions", "Open env sessions", sessions.clone());
        registry.register(
            "scored_transitions",
            "Transitions scored by reward models",
            scored.clone(),
        );
        registry.register("reward_models", "Loaded reward models", models.clone());
        Metrics {
            registry,
            requests,
            latency,
            env_steps,
            sessions,
            scored,
            models,
        }
    }
}

/// Middleware recording every request.
pub(crate) async fn track(
    State(state): State<Arc<AppState>>,
    req: Request,
    next: Next,
) -> Response {
    // The matched route, not the raw path: session ids must not explode the label set.
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    // Known methods only: each method a client invents would otherwise be a new series.
    let method = match req.method().as_str() {
        m @ ("GET" | "POST" | "PUT" | "DELETE" | "PATCH" | "HEAD" | "OPTIONS") => m,
        _ => "other",
    }
    .to_string();
    let t0 = Instant::now();
    let resp = next.run(req).await;
    let m = &state.metrics;
    m.latency
        .get_or_create(&RouteOnly {
            route: route.clone(),
        })
        .observe(t0.elapsed().as_secs_f64());
    m.requests
        .get_or_create(&RouteLabels {
            route,
            method,
            status: resp.status().as_u16(),
        })
        .inc();
    resp
}

/// Prometheus metrics (OpenMetrics text).
#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, description = "Request counts and latency per route, env steps, \
open sessions, scored transitions, loaded models",
        content_type = "application/openmetrics-text", body = String)))]
pub(crate) async fn render(State(state): State<Arc<AppState>>) -> Response {
    let mut out = String::new();
    if prometheus_client::encoding::text::encode(&mut out, &state.metrics.registry).is_err() {
        return crate::ApiError::Internal("metrics encoding failed".into()).into_response();
    }
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        out,
    )
        .into_response()
}
