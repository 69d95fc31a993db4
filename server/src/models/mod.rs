//! Reward models over HTTP: the Open Inference Protocol (KServe v2) for scoring, and
//! MPG-specific routes to create, pretrain, feed, update, checkpoint, list and delete models.
//!
//! ## Durability
//! A model lives in `DATA_DIR/models/NAME/`: `model.json` (how it was made), the reward
//! checkpoint (`checkpoint.json` + weights, written atomically by `mpg-reward`), and
//! `observed.f32`, an append-only log of every transition a client fed with `observe`, fsynced
//! before the request is acknowledged. `pretrain` and `update` checkpoint before they answer.
//! On start the server loads every model and replays its log into the policy buffer, so
//! nothing acknowledged is lost, even to SIGKILL.
//!
//! ## Files
//! - [`store`]: the models by name (a name is one model: creation reserves it), their
//!   directories, and the replay of the observe log on start.
//! - [`log`]: the observe log's format, appends and parsing.
//! - [`jobs`]: a model's handle, what is answered while it trains, and its training jobs.
//! - [`routes`]: the handlers, MPG's lifecycle routes and the protocol's inference routes.
//! - [`train`]: the handlers of training jobs (start, poll, list, cancel).
//! - [`kserve`]: the protocol's wire types (tensors, requests, responses, metadata).
//! - [`binary`]: the protocol's binary tensor data extension (raw tensors after the JSON).
//! - [`batcher`]: the queue that scores small concurrent infer requests together.
//!
//! Imports point one way: `routes` → `jobs` ⇄ `store` → `log`, `batcher` → `kserve`.

mod batcher;
pub mod binary;
mod jobs;
mod kserve;
pub mod log;
pub(crate) mod routes;
mod store;
pub(crate) mod train;

use crate::ApiError;

pub(crate) use kserve::checked_f32;
pub(crate) use store::Models;

/// Most rows in one infer or observe request.
pub const MAX_BATCH: usize = 65_536;

/// Decode an infer request's body as `POST /v2/models/{name}/infer` does, for a model with
/// `obs_dim` observation and `act_dim` action values: JSON, or, with `header_length` (the
/// `Inference-Header-Content-Length` header's value), a JSON header and raw tensors. Returns
/// the batch's row count, or the 4xx the route would answer. For fuzzing and tools.
pub fn decode_infer_request(
    header_length: Option<&str>,
    body: &[u8],
    obs_dim: usize,
    act_dim: usize,
) -> Result<usize, ApiError> {
    let mut headers = axum::http::HeaderMap::new();
    if let Some(h) = header_length {
        let v = axum::http::HeaderValue::from_str(h)
            .map_err(|_| ApiError::BadRequest("header value is not visible ASCII".into()))?;
        headers.insert(binary::HEADER, v);
    }
    let (_, b) = routes::decode_infer(&headers, body, obs_dim, act_dim)?;
    Ok(b.done.len())
}

/// A model's lock, poisoned by a panic in an earlier request on that model.
fn poisoned() -> ApiError {
    ApiError::Internal("model lock poisoned by an earlier fault".into())
}
