//! The one error type of the server, its JSON body, and every conversion into it: the core's
//! errors, rejected bodies and queries, I/O failures and blocking tasks that died.

use std::path::Path;

use axum::Json;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// Every way a request can fail. Client mistakes are 4xx with a message; only a real fault of
/// the server is a 5xx.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// Malformed JSON, a wrong field, a bad value or shape.
    #[error("{0}")]
    BadRequest(String),
    /// Missing or wrong bearer token.
    #[error("missing or invalid bearer token")]
    Unauthorized,
    /// No such env id, session or route.
    #[error("{0}")]
    NotFound(String),
    /// The call is not valid now (step before reset, episode over).
    #[error("{0}")]
    Conflict(String),
    /// The body is larger than the limit.
    #[error("request body is too large: {0}")]
    PayloadTooLarge(String),
    /// Too many sessions or too large a batch.
    #[error("{0}")]
    TooMany(String),
    /// The feature is not built yet.
    #[error("{0}")]
    NotImplemented(String),
    /// The request took longer than the limit.
    #[error("{0}")]
    Timeout(String),
    /// The URI is longer than the limit.
    #[error("{0}")]
    UriTooLong(String),
    /// The headers are larger than the limit.
    #[error("{0}")]
    HeadersTooLarge(String),
    /// Every in-flight permit stayed taken for longer than the wait allowed.
    #[error("{0}")]
    Unavailable(String),
    /// A fault of the server itself.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ApiError {
    /// The HTTP status of this error.
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::TooMany(_) => StatusCode::TOO_MANY_REQUESTS,
            ApiError::NotImplemented(_) => StatusCode::NOT_IMPLEMENTED,
            ApiError::Timeout(_) => StatusCode::REQUEST_TIMEOUT,
            ApiError::UriTooLong(_) => StatusCode::URI_TOO_LONG,
            ApiError::HeadersTooLarge(_) => StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            ApiError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The stable machine-readable code in the error body.
    pub fn code(&self) -> &'static str {
        match self {
            ApiError::BadRequest(_) => "bad_request",
            ApiError::Unauthorized => "unauthorized",
            ApiError::NotFound(_) => "not_found",
            ApiError::Conflict(_) => "conflict",
            ApiError::PayloadTooLarge(_) => "payload_too_large",
            ApiError::TooMany(_) => "too_many",
            ApiError::NotImplemented(_) => "not_implemented",
            ApiError::Timeout(_) => "timeout",
            ApiError::UriTooLong(_) => "uri_too_long",
            ApiError::HeadersTooLarge(_) => "headers_too_large",
            ApiError::Unavailable(_) => "unavailable",
            ApiError::Internal(_) => "internal",
        }
    }
}

impl ApiError {
    /// The message a client may see: a fault of the server is logged in full but answered
    /// without its details (which name the server's files).
    pub fn public_message(&self) -> String {
        match self {
            ApiError::Internal(_) => "internal error: see the server's log".to_string(),
            e => e.to_string(),
        }
    }
}

impl From<mpg_envs::EnvError> for ApiError {
    fn from(e: mpg_envs::EnvError) -> Self {
        use mpg_envs::EnvError as E;
        match &e {
            E::UnknownId { .. } => ApiError::NotFound(e.to_string()),
            E::InvalidOptions(_) | E::Shape { .. } | E::InvalidValue(_) | E::Format { .. } => {
                ApiError::BadRequest(e.to_string())
            }
            E::State(_) => ApiError::Conflict(e.to_string()),
            E::NotImplemented(_) => ApiError::NotImplemented(e.to_string()),
            E::Expert(_) | E::Io { .. } => ApiError::Internal(e.to_string()),
        }
    }
}

impl From<mpg_reward::RewardError> for ApiError {
    fn from(e: mpg_reward::RewardError) -> Self {
        use mpg_reward::RewardError as E;
        match &e {
            E::Shape { .. }
            | E::InvalidValue(_)
            | E::InvalidConfig(_)
            | E::UnknownMethod(_)
            | E::Data(_) => ApiError::BadRequest(e.to_string()),
            E::NotImplemented(_) => ApiError::NotImplemented(e.to_string()),
            _ => ApiError::Internal(e.to_string()),
        }
    }
}

/// A body axum could not read: over the size limit is a 413, anything else a 400.
impl From<BytesRejection> for ApiError {
    fn from(e: BytesRejection) -> Self {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(e.body_text())
        } else {
            ApiError::BadRequest(e.body_text())
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(e: QueryRejection) -> Self {
        ApiError::BadRequest(e.body_text())
    }
}

/// An I/O failure on `path`: the server's own files, so a 500 naming the file.
pub(crate) fn io_error(path: &Path) -> impl Fn(std::io::Error) -> ApiError + '_ {
    move |e| ApiError::Internal(format!("{}: {e}", path.display()))
}

/// A blocking task (`what`: create, training, scoring...) that died before it answered.
pub(crate) fn task_failed(what: &'static str) -> impl Fn(tokio::task::JoinError) -> ApiError {
    move |e| ApiError::Internal(format!("{what} task failed: {e}"))
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        if matches!(self, ApiError::Internal(_)) {
            tracing::error!(error = %self, "request failed");
        }
        let message = self.public_message();
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code().to_string(),
                message: message.clone(),
            },
        };
        let mut resp = (self.status(), Json(body)).into_response();
        // Lets the error-shaping layer answer the protocol's form on /v2 without reparsing.
        resp.extensions_mut().insert(ErrorMessage {
            code: self.code(),
            message,
        });
        resp
    }
}

/// An error response's code and message, kept as a response extension.
#[derive(Debug, Clone)]
pub(crate) struct ErrorMessage {
    pub(crate) code: &'static str,
    pub(crate) message: String,
}

/// The body of every error response on `/v1` (on `/v2` it is `{"error": "<message>"}`).
#[derive(Debug, Serialize, ToSchema)]
pub(crate) struct ErrorBody {
    pub(crate) error: ErrorDetail,
}

/// The body of every error response on `/v2` routes (the Open Inference Protocol's).
#[derive(Debug, Serialize, ToSchema)]
pub(crate) struct OipErrorBody {
    /// A message for a person.
    pub(crate) error: String,
}

/// What went wrong.
#[derive(Debug, Serialize, ToSchema)]
pub(crate) struct ErrorDetail {
    /// Stable code: `bad_request`, `unauthorized`, `not_found`, `method_not_allowed`,
    /// `conflict`, `payload_too_large`, `too_many`, `timeout`, `uri_too_long`,
    /// `headers_too_large`, `unsupported_media_type`, `not_implemented`, `unavailable` or
    /// `internal`.
    #[schema(example = "bad_request")]
    pub(crate) code: String,
    /// A message for a person.
    pub(crate) message: String,
}
