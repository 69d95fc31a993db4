//! The middleware every request passes: admission (a bounded wait for one of the in-flight
//! permits, a time limit, limits on the URI and header sizes), and the shape of every error
//! response (JSON always; the Open Inference Protocol's `{"error": "<message>"}` on `/v2`).
//!
//! Health probes skip the permits, so they answer however many slow requests hold them.

use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body_util::BodyExt;

use crate::error::ErrorMessage;
use crate::{ApiError, AppState};

/// Longest URI accepted, bytes (past it: 414).
pub(crate) const MAX_URI_BYTES: usize = 8 << 10;
/// Most bytes of header names and values together (past it: 431).
pub(crate) const MAX_HEADER_BYTES: usize = 32 << 10;

/// Routes that never wait for a permit.
fn exempt(path: &str) -> bool {
    matches!(path, "/v2/health/live" | "/v2/health/ready")
}

/// Size limits, a permit (waited for at most `permit_wait`, else 503) and the request's time
/// limit (else 408).
pub(crate) async fn admit(
    State(state): State<Arc<AppState>>,
    req: Request,
    next: Next,
) -> Response {
    let uri_len = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if uri_len > MAX_URI_BYTES {
        return ApiError::UriTooLong(format!(
            "the URI has {uri_len} bytes; the limit is {MAX_URI_BYTES}"
        ))
        .into_response();
    }
    let header_bytes: usize = req
        .headers()
        .iter()
        .map(|(k, v)| k.as_str().len() + v.len())
        .sum();
    if header_bytes > MAX_HEADER_BYTES {
        return ApiError::HeadersTooLarge(format!(
            "the headers have {header_bytes} bytes; the limit is {MAX_HEADER_BYTES}"
        ))
        .into_response();
    }
    let limit = state.config.request_timeout;
    let permit = if exempt(req.uri().path()) {
        None
    } else {
        let wait = state.config.permit_wait;
        match tokio::time::timeout(wait, state.permits.clone().acquire_owned()).await {
            Ok(Ok(p)) => Some(p),
            _ => {
                return ApiError::Unavailable(format!(
                    "{} requests are in flight, the most this server takes; retry later",
                    state.config.max_concurrency
                ))
                .into_response();
            }
        }
    };
    let resp = match tokio::time::timeout(limit, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::Timeout(format!(
            "the request took longer than {} s",
            limit.as_secs_f64()
        ))
        .into_response(),
    };
    drop(permit);
    resp
}

/// Largest body of an error response from outside the handlers (axum's rejections) read back
/// to turn it into JSON.
const FOREIGN_ERROR_BYTES: usize = 16 << 10;

/// Every error response is JSON: ours as they are on `/v1` (`{"error": {"code", "message"}}`),
/// the protocol's `{"error": "<message>"}` on `/v2`, and those made outside the handlers
/// (a 405, a path that does not decode) rewritten into the route's shape.
pub(crate) async fn shape_errors(req: Request, next: Next) -> Response {
    let oip = req.uri().path().starts_with("/v2");
    let resp = next.run(req).await;
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let ours = resp.extensions().get::<ErrorMessage>().cloned();
    let (parts, body) = resp.into_parts();
    let (code, message) = match ours {
        Some(_) if !oip => return Response::from_parts(parts, body),
        Some(m) => (m.code, m.message),
        None => {
            let text = match http_body_util::Limited::new(body, FOREIGN_ERROR_BYTES)
                .collect()
                .await
            {
                Ok(b) => String::from_utf8_lossy(&b.to_bytes()).trim().to_string(),
                Err(_) => String::new(),
            };
            let reason = status.canonical_reason().unwrap_or("error");
            let message = if text.is_empty() {
                reason.to_string()
            } else {
                text
            };
            (code_of(status), message)
        }
    };
    let json = if oip {
        serde_json::json!({ "error": message })
    } else {
        serde_json::json!({ "error": { "code": code, "message": message } })
    };
    let mut out = Response::from_parts(parts, Body::from(json.to_string()));
    out.headers_mut().remove(header::CONTENT_LENGTH);
    out.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    out
}

/// The stable code of an error made outside the handlers.
fn code_of(status: StatusCode) -> &'static str {
    match status {
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::REQUEST_TIMEOUT => "timeout",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::URI_TOO_LONG => "uri_too_long",
        StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE => "headers_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::SERVICE_UNAVAILABLE => "unavailable",
        s if s.is_server_error() => "internal",
        _ => "bad_request",
    }
}
