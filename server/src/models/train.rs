//! The handlers of a model's training: `pretrain` and `update` start a job (`202`), and a
//! model's jobs are listed, polled and cancelled; the job itself runs on the blocking pool.

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path as UrlPath, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::jobs::{Job, JobKind, Model};
use super::poisoned;
use crate::error::ErrorBody;
use crate::{ApiError, AppState, parse_body};

/// How many training steps to run.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct StepsBody {
    /// 1 to 100000; of an update with `prox_steps`, the discriminator's steps (0 to 100000).
    #[schema(example = 10, minimum = 0, maximum = 100000)]
    steps: usize,
    /// Update only: the proximity's steps apart from the discriminator's (0 to 100000, not
    /// both 0); absent, the proximity takes `steps` steps too.
    #[serde(default)]
    #[schema(example = 40, minimum = 0, maximum = 100000)]
    prox_steps: Option<usize>,
}

async fn train(
    state: Arc<AppState>,
    name: String,
    body: Result<Bytes, BytesRejection>,
    kind: JobKind,
) -> Result<Response, ApiError> {
    let b: StepsBody = parse_body(body)?;
    let bad = |e: mpg_reward::RewardError| ApiError::BadRequest(e.to_string());
    // The rules of every door (C, Python, HTTP).
    if kind == JobKind::Pretrain && b.prox_steps.is_some() {
        return Err(ApiError::BadRequest(
            "prox_steps applies to update, not pretrain".into(),
        ));
    }
    let (disc, prox) = mpg_reward::update_step_counts(b.steps, b.prox_steps).map_err(bad)?;
    let m = state.models.get(&name)?;
    let (job, stop) = m.start_job(kind, disc.max(prox))?;
    let id = job.id();
    let runner = m.clone();
    // The job outlives the request: it runs on the blocking pool, never on the async workers,
    // and its outcome is polled at the job's URL.
    tokio::task::spawn_blocking(move || {
        let stop = || stop.load(std::sync::atomic::Ordering::Relaxed);
        // A panic must still end the job, or the model would read as training forever.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_job(&runner, kind, (disc, prox), &stop)
        }))
        .unwrap_or_else(|_| Err(ApiError::Internal("the training job panicked".into())));
        runner.finish_job(id, r);
    });
    let location = format!("/v1/models/{name}/jobs/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(axum::http::header::LOCATION, location)],
        Json(job),
    )
        .into_response())
}

fn run_job(
    m: &Model,
    kind: JobKind,
    (disc, prox): (usize, usize),
    stop: &dyn Fn() -> bool,
) -> Result<mpg_reward::Stats, ApiError> {
    let mut g = m.slot.write().map_err(|_| poisoned())?;
    if g.deleted {
        return Err(ApiError::NotFound("the model was deleted".into()));
    }
    let st = match kind {
        JobKind::Pretrain => g.model.pretrain_until(disc, &mut |_, _| {}, stop)?,
        JobKind::Update => g.model.update_steps(disc, prox, stop)?,
    };
    // Checkpoint before the job reads as succeeded: a succeeded job survives a crash.
    let _save = m.save.lock().map_err(|_| poisoned())?;
    g.model.save(&g.dir)?;
    m.refresh(&g)?;
    Ok(st)
}

/// Pretrain on the demos, as a job; checkpointed before the job succeeds.
#[utoipa::path(post, operation_id = "pretrain_model", path = "/v1/models/{name}/pretrain", tag = "models",
    params(("name" = String, Path, description = "Model name")),
    request_body = StepsBody,
    responses(
        (status = 202, description = "The job, training; poll its `Location`", body = Job),
        (status = 404, description = "No such model", body = ErrorBody),
        (status = 409, description = "A job trains the model already", body = ErrorBody),
    ))]
pub(crate) async fn pretrain(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    train(state, name, body, JobKind::Pretrain).await
}

/// Run online update steps on the observed transitions, as a job; checkpointed before the job
/// succeeds.
#[utoipa::path(post, operation_id = "update_model", path = "/v1/models/{name}/update", tag = "models",
    params(("name" = String, Path, description = "Model name")),
    request_body = StepsBody,
    responses(
        (status = 202, description = "The job, training; poll its `Location`", body = Job),
        (status = 404, description = "No such model", body = ErrorBody),
        (status = 409, description = "A job trains the model already", body = ErrorBody),
    ))]
pub(crate) async fn update(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    train(state, name, body, JobKind::Update).await
}

/// A model's training job.
#[utoipa::path(get, operation_id = "get_job", path = "/v1/models/{name}/jobs/{id}", tag = "models",
    params(("name" = String, Path, description = "Model name"), ("id" = u64, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job: running, succeeded (with its stats) or failed (with its error)", body = Job),
        (status = 404, description = "No such model or job", body = ErrorBody),
    ))]
pub(crate) async fn job(
    State(state): State<Arc<AppState>>,
    UrlPath((name, id)): UrlPath<(String, String)>,
) -> Result<Json<Job>, ApiError> {
    let m = state.models.get(&name)?;
    let none = || ApiError::NotFound(format!("model `{name}` has no job {id}"));
    let id: u64 = id.parse().map_err(|_| none())?;
    m.job(id)?.map(Json).ok_or_else(none)
}

/// Stop a running job between two steps; what it trained until then is kept and checkpointed.
#[utoipa::path(delete, operation_id = "cancel_job", path = "/v1/models/{name}/jobs/{id}", tag = "models",
    params(("name" = String, Path, description = "Model name"), ("id" = u64, Path, description = "Job id")),
    responses(
        (status = 202, description = "Asked to stop; poll the job until it reads `cancelled`", body = Job),
        (status = 404, description = "No such model or job", body = ErrorBody),
        (status = 409, description = "The job has ended", body = ErrorBody),
    ))]
pub(crate) async fn cancel_job(
    State(state): State<Arc<AppState>>,
    UrlPath((name, id)): UrlPath<(String, String)>,
) -> Result<(StatusCode, Json<Job>), ApiError> {
    let m = state.models.get(&name)?;
    let id: u64 = id
        .parse()
        .map_err(|_| ApiError::NotFound(format!("model `{name}` has no job {id}")))?;
    Ok((StatusCode::ACCEPTED, Json(m.cancel_job(id)?)))
}

/// A model's jobs.
#[derive(Serialize, ToSchema)]
pub(crate) struct JobList {
    /// The running job and the last finished ones, oldest first.
    jobs: Vec<Job>,
}

/// List a model's training jobs.
#[utoipa::path(get, operation_id = "list_jobs", path = "/v1/models/{name}/jobs", tag = "models",
    params(("name" = String, Path, description = "Model name")),
    responses(
        (status = 200, description = "The running job and the last finished ones", body = JobList),
        (status = 404, description = "No such model", body = ErrorBody),
    ))]
pub(crate) async fn jobs(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<JobList>, ApiError> {
    let jobs = state.models.get(&name)?.jobs()?;
    Ok(Json(JobList { jobs }))
}
