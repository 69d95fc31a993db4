//! Env sessions: make, reset, step, render and close environments over HTTP.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use utoipa::{IntoParams, ToSchema};

use crate::error::{ErrorBody, task_failed};
use crate::{ApiError, AppState, parse_body};

struct Session {
    env: Box<dyn mpg_envs::Env>,
    obs: Vec<f32>,
    info: Vec<f32>,
    last_used: Instant,
    steps: u64,
}

/// The open sessions. Each session has its own lock, so two clients stepping two sessions
/// never wait on each other; the map's lock is held only to find or insert a session.
pub(crate) struct Sessions {
    map: Mutex<HashMap<String, Arc<Mutex<Session>>>>,
    next: std::sync::atomic::AtomicU64,
    max: usize,
    ttl: Duration,
}

impl Sessions {
    pub(crate) fn new(max: usize, ttl: Duration) -> Self {
        Sessions {
            map: Mutex::new(HashMap::new()),
            next: std::sync::atomic::AtomicU64::new(1),
            max,
            ttl,
        }
    }

    fn get(&self, id: &str) -> Result<Arc<Mutex<Session>>, ApiError> {
        let map = self
            .map
            .lock()
            .map_err(|_| ApiError::Internal("session map poisoned".into()))?;
        map.get(id).cloned().ok_or_else(|| {
            ApiError::NotFound(format!("no env session `{id}` (closed or expired?)"))
        })
    }

    pub(crate) fn expire(&self) -> usize {
        let Ok(mut map) = self.map.lock() else {
            return 0;
        };
        let before = map.len();
        let ttl = self.ttl;
        map.retain(|_, s| {
            s.lock()
                .map(|s| s.last_used.elapsed() < ttl)
                .unwrap_or(false)
        });
        before - map.len()
    }

    pub(crate) fn len(&self) -> usize {
        self.map.lock().map(|m| m.len()).unwrap_or(0)
    }
}

fn lock(s: &Mutex<Session>) -> Result<std::sync::MutexGuard<'_, Session>, ApiError> {
    s.lock()
        .map_err(|_| ApiError::Internal("session poisoned".into()))
}

/// An env's spec: spaces, horizon, info keys, options.
#[derive(Serialize, ToSchema)]
pub(crate) struct SpecBody {
    #[schema(example = "MPG-Maze2D-v0")]
    id: String,
    #[schema(value_type = String, example = "Maze2D")]
    family: mpg_envs::Family,
    task: String,
    /// `{"Box": {"low", "high", "shape"}}` or `{"Discrete": {"n"}}`.
    #[schema(value_type = Object)]
    observation_space: mpg_envs::Space,
    /// As `observation_space`.
    #[schema(value_type = Object)]
    action_space: mpg_envs::Space,
    obs_dim: usize,
    act_dim: usize,
    horizon: u32,
    /// Names of the `info` values every step reports.
    info_keys: Vec<String>,
    renders: bool,
    /// The options the env was made with (factors of variation, horizon, ...).
    #[schema(value_type = Object)]
    options: mpg_envs::EnvOptions,
}

fn spec_json(s: &mpg_envs::EnvSpec) -> SpecBody {
    SpecBody {
        id: s.id.clone(),
        family: s.family,
        task: s.task.clone(),
        observation_space: s.observation_space.clone(),
        action_space: s.action_space.clone(),
        obs_dim: s.obs_dim(),
        act_dim: s.act_dim(),
        horizon: s.horizon,
        info_keys: s.info_keys.clone(),
        renders: s.renders,
        options: s.options.clone(),
    }
}

fn info_json(s: &Session, success: Option<bool>) -> Value {
    let mut m = serde_json::Map::new();
    for (k, v) in s.env.spec().info_keys.iter().zip(&s.info) {
        m.insert(k.clone(), json!(v));
    }
    if let Some(ok) = success {
        m.insert("success".into(), json!(ok));
        m.insert("is_success".into(), json!(ok));
    }
    Value::Object(m)
}

/// Every registered env.
#[derive(Serialize, ToSchema)]
pub(crate) struct EnvList {
    envs: Vec<SpecBody>,
}

/// List every registered env id with its spaces.
#[utoipa::path(get, operation_id = "list_envs", path = "/v1/envs", tag = "envs",
    responses((status = 200, description = "Every registered env", body = EnvList)))]
pub(crate) async fn list_ids() -> Result<Json<EnvList>, ApiError> {
    let mut envs = Vec::new();
    for e in mpg_envs::registry::entries() {
        envs.push(spec_json(&mpg_envs::registry::spec(
            e.id,
            &Default::default(),
        )?));
    }
    Ok(Json(EnvList { envs }))
}

/// Open an env session.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct OpenSession {
    /// A registered env id.
    #[schema(example = "MPG-Maze2D-v0")]
    id: String,
    /// Env options (`horizon`, factors of variation, ...); unknown fields are a 400.
    #[serde(default)]
    #[schema(value_type = Option<Object>, example = json!({"horizon": 500}))]
    options: Option<Value>,
}

/// A new session and its env's spec.
#[derive(Serialize, ToSchema)]
pub(crate) struct SessionCreated {
    #[schema(example = "s1")]
    session: String,
    spec: SpecBody,
}

/// Open an env session.
#[utoipa::path(post, operation_id = "open_session", path = "/v1/envs", tag = "envs", request_body = OpenSession,
    responses(
        (status = 201, description = "The session is open", body = SessionCreated),
        (status = 404, description = "No such env id", body = ErrorBody),
        (status = 429, description = "Too many open sessions", body = ErrorBody),
    ))]
pub(crate) async fn create(
    State(state): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let b: OpenSession = parse_body(body)?;
    let options: mpg_envs::EnvOptions = match b.options {
        None | Some(Value::Null) => Default::default(),
        Some(mut v) => {
            // `{"horizon": 20.0}` is 20, as in every body (see `parse_slice`).
            crate::integral_floats_to_ints(&mut v);
            mpg_envs::EnvOptions::from_value(v)
                .map_err(|e| ApiError::BadRequest(format!("invalid options: {e}")))?
        }
    };
    let env = mpg_envs::make(&b.id, &options)?;
    let spec = spec_json(env.spec());
    let (od, id) = (env.spec().obs_dim(), env.spec().info_keys.len());
    let sessions = &state.sessions;
    let key = format!(
        "s{}",
        sessions
            .next
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    );
    {
        let mut map = sessions
            .map
            .lock()
            .map_err(|_| ApiError::Internal("session map poisoned".into()))?;
        if map.len() >= sessions.max {
            return Err(ApiError::TooMany(format!(
                "{} env sessions are open, the limit; close some (DELETE /v1/envs/ID)",
                map.len()
            )));
        }
        map.insert(
            key.clone(),
            Arc::new(Mutex::new(Session {
                env,
                obs: vec![0.0; od],
                info: vec![0.0; id],
                last_used: Instant::now(),
                steps: 0,
            })),
        );
    }
    state.metrics.sessions.set(sessions.len() as i64);
    Ok((
        StatusCode::CREATED,
        Json(SessionCreated { session: key, spec }),
    )
        .into_response())
}

/// A session: its env's spec and the steps taken.
#[derive(Serialize, ToSchema)]
pub(crate) struct SessionInfo {
    session: String,
    spec: SpecBody,
    steps: u64,
}

/// Describe a session.
#[utoipa::path(get, operation_id = "get_session", path = "/v1/envs/{session}", tag = "envs",
    params(("session" = String, Path, description = "Session id from `POST /v1/envs`")),
    responses(
        (status = 200, description = "The session", body = SessionInfo),
        (status = 404, description = "No such session (closed or expired)", body = ErrorBody),
    ))]
pub(crate) async fn describe(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<SessionInfo>, ApiError> {
    let s = state.sessions.get(&id)?;
    let s = lock(&s)?;
    Ok(Json(SessionInfo {
        session: id,
        spec: spec_json(s.env.spec()),
        steps: s.steps,
    }))
}

/// Close a session.
#[utoipa::path(delete, operation_id = "close_session", path = "/v1/envs/{session}", tag = "envs",
    params(("session" = String, Path, description = "Session id")),
    responses(
        (status = 204, description = "Closed"),
        (status = 404, description = "No such session", body = ErrorBody),
    ))]
pub(crate) async fn close(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let removed = state
        .sessions
        .map
        .lock()
        .map_err(|_| ApiError::Internal("session map poisoned".into()))?
        .remove(&id);
    state.metrics.sessions.set(state.sessions.len() as i64);
    match removed {
        Some(_) => Ok(StatusCode::NO_CONTENT),
        None => Err(ApiError::NotFound(format!("no env session `{id}`"))),
    }
}

/// Reset a session's env.
#[derive(Deserialize, Default, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct ResetBody {
    /// Seed of the episode, 0 to 2^63−1; none continues the env's own stream.
    #[schema(example = 7, minimum = 0, maximum = 9223372036854775807_u64)]
    seed: Option<u64>,
}

/// The first observation of an episode.
#[derive(Serialize, ToSchema)]
pub(crate) struct ResetResponse {
    obs: Vec<f32>,
    /// The env's `info_keys` with their values.
    #[schema(value_type = Object)]
    info: Value,
}

/// Reset the env (an empty body is `{}`).
#[utoipa::path(post, operation_id = "reset_session", path = "/v1/envs/{session}/reset", tag = "envs",
    params(("session" = String, Path, description = "Session id")),
    request_body(content = Option<ResetBody>, description = "May be empty"),
    responses(
        (status = 200, description = "The first observation", body = ResetResponse),
        (status = 404, description = "No such session", body = ErrorBody),
    ))]
pub(crate) async fn reset(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<ResetResponse>, ApiError> {
    let b: ResetBody = parse_body(body)?;
    if let Some(seed) = b.seed {
        crate::check_seed("seed", seed)?;
    }
    let s = state.sessions.get(&id)?;
    let mut guard = lock(&s)?;
    let s = &mut *guard;
    s.last_used = Instant::now();
    let mut obs = std::mem::take(&mut s.obs);
    let r = s.env.reset(b.seed, &mut obs);
    s.obs = obs;
    r?;
    let mut info = std::mem::take(&mut s.info);
    s.env.info(&mut info)?;
    s.info = info;
    Ok(Json(ResetResponse {
        obs: s.obs.clone(),
        info: info_json(s, None),
    }))
}

/// An action: a list of numbers for a box space, a bare integer for a discrete one.
#[derive(Serialize, ToSchema)]
#[serde(untagged)]
#[allow(dead_code)] // documents the accepted forms; `StepBody` parses them by hand
pub(crate) enum Action {
    /// A discrete action.
    Discrete(u32),
    /// A box action.
    Box(Vec<f32>),
}

/// Step a session's env.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct StepBody {
    #[schema(value_type = Action, example = json!([0.5, -0.2]))]
    action: Value,
}

/// One step's outcome.
#[derive(Serialize, ToSchema)]
pub(crate) struct StepResponse {
    obs: Vec<f32>,
    reward: f32,
    terminated: bool,
    truncated: bool,
    /// The env's `info_keys` with `success` and `is_success`.
    #[schema(value_type = Object)]
    info: Value,
}

/// Step the env with one action.
#[utoipa::path(post, operation_id = "step_session", path = "/v1/envs/{session}/step", tag = "envs",
    params(("session" = String, Path, description = "Session id")),
    request_body = StepBody,
    responses(
        (status = 200, description = "The step's outcome", body = StepResponse),
        (status = 404, description = "No such session", body = ErrorBody),
        (status = 409, description = "Step before reset, or after the episode ended", body = ErrorBody),
    ))]
pub(crate) async fn step(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<StepResponse>, ApiError> {
    let b: StepBody = parse_body(body)?;
    // A discrete action may come as a bare integer; a box action as a list of numbers.
    let action: Vec<f32> = match &b.action {
        Value::Number(n) => vec![
            n.as_f64()
                .ok_or_else(|| ApiError::BadRequest("action is not a number".into()))?
                as f32,
        ],
        Value::Array(xs) => xs
            .iter()
            .map(|x| {
                x.as_f64().map(|v| v as f32).ok_or_else(|| {
                    ApiError::BadRequest(format!("action element {x} is not a number"))
                })
            })
            .collect::<Result<_, _>>()?,
        other => {
            return Err(ApiError::BadRequest(format!(
                "action must be a number or a list of numbers, got {other}"
            )));
        }
    };
    let s = state.sessions.get(&id)?;
    let mut guard = lock(&s)?;
    let s = &mut *guard;
    s.last_used = Instant::now();
    let mut next = s.obs.clone();
    let out = s.env.step(&action, &mut next)?;
    s.obs = next;
    s.steps += 1;
    let mut info = std::mem::take(&mut s.info);
    s.env.info(&mut info)?;
    s.info = info;
    state.metrics.env_steps.inc();
    Ok(Json(StepResponse {
        obs: s.obs.clone(),
        reward: out.reward,
        terminated: out.terminated,
        truncated: out.truncated,
        info: info_json(s, Some(out.success)),
    }))
}

/// Frame size, pixels (1 to 2048 each).
#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(crate) struct RenderQuery {
    /// Width, 1 to 2048, default 256.
    #[param(minimum = 1, maximum = 2048)]
    width: Option<u32>,
    /// Height, 1 to 2048, default 256.
    #[param(minimum = 1, maximum = 2048)]
    height: Option<u32>,
}

/// Render the env's current state as a PNG.
#[utoipa::path(get, operation_id = "render_session", path = "/v1/envs/{session}/render", tag = "envs",
    params(("session" = String, Path, description = "Session id"), RenderQuery),
    responses(
        (status = 200, description = "An RGB PNG", content_type = "image/png", body = Vec<u8>),
        (status = 400, description = "Bad size or unknown query field", body = ErrorBody),
        (status = 404, description = "No such session", body = ErrorBody),
        (status = 409, description = "Render before the first reset", body = ErrorBody),
        (status = 501, description = "This env does not render", body = ErrorBody),
    ))]
pub(crate) async fn render(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    q: Result<Query<RenderQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q?;
    let (w, h) = (q.width.unwrap_or(256), q.height.unwrap_or(256));
    if w == 0 || h == 0 || w > 2048 || h > 2048 {
        return Err(ApiError::BadRequest(format!(
            "render size {w}x{h} must be within 1..=2048"
        )));
    }
    let s = state.sessions.get(&id)?;
    let png = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, ApiError> {
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        {
            let mut g = lock(&s)?;
            g.last_used = Instant::now();
            g.env.render_rgb(w, h, &mut rgb)?;
        }
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc
            .write_header()
            .map_err(|e| ApiError::Internal(format!("png: {e}")))?;
        wr.write_image_data(&rgb)
            .map_err(|e| ApiError::Internal(format!("png: {e}")))?;
        wr.finish()
            .map_err(|e| ApiError::Internal(format!("png: {e}")))?;
        Ok(out)
    })
    .await
    .map_err(task_failed("render"))??;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}
