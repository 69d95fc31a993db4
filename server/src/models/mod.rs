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
//! - [`kserve`]: the protocol's wire types (tensors, requests, responses, metadata).
//! - [`batcher`]: the queue that scores small concurrent infer requests together.
//!
//! Imports point one way: `routes` → `jobs` ⇄ `store` → `log`, `batcher` → `kserve`.

mod batcher;
mod jobs;
mod kserve;
pub mod log;
pub(crate) mod routes;
mod store;

use crate::ApiError;

pub(crate) use kserve::checked_f32;
pub(crate) use store::Models;

/// Most rows in one infer or observe request.
pub const MAX_BATCH: usize = 65_536;

/// A model's lock, poisoned by a panic in an earlier request on that model.
fn poisoned() -> ApiError {
    ApiError::Internal("model lock poisoned by an earlier fault".into())
}
