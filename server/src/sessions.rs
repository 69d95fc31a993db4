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
use serde::Deserialize;
use serde_json::{Value, json};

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

fn spec_json(s: &mpg_envs::EnvSpec) -> Value {
    json!({
        "id": s.id,
        "family": s.family,
        "task": s.task,
        "observation_space": s.observation_space,
        "action_space": s.action_space,
        "obs_dim": s.obs_dim(),
        "act_dim": s.act_dim(),
        "horizon": s.horizon,
        "info_keys": s.info_keys,
        "renders": s.renders,
        "options": s.options,
    })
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

/// `GET /v1/envs`: every registered id with its spaces.
pub(crate) async fn list_ids() -> Result<Json<Value>, ApiError> {
    let mut out = Vec::new();
    for e in mpg_envs::registry::entries() {
        out.push(spec_json(&mpg_envs::registry::spec(
            e.id,
            &Default::default(),
        )?));
    }
    Ok(Json(json!({"envs": out})))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateBody {
    id: String,
    #[serde(default)]
    options: Option<Value>,
}

/// `POST /v1/envs {"id", "options"}`: open a session.
pub(crate) async fn create(
    State(state): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let b: CreateBody = parse_body(body)?;
    let options: mpg_envs::EnvOptions = match b.options {
        None | Some(Value::Null) => Default::default(),
        Some(v) => serde_json::from_value(v)
            .map_err(|e| ApiError::BadRequest(format!("invalid options: {e}")))?,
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
        Json(json!({"session": key, "spec": spec})),
    )
        .into_response())
}

/// `GET /v1/envs/{session}`.
pub(crate) async fn describe(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
) -> Result<Json<Value>, ApiError> {
    let s = state.sessions.get(&id)?;
    let s = lock(&s)?;
    Ok(Json(
        json!({"session": id, "spec": spec_json(s.env.spec()), "steps": s.steps}),
    ))
}

/// `DELETE /v1/envs/{session}`.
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

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ResetBody {
    seed: Option<u64>,
}

/// `POST /v1/envs/{session}/reset {"seed"}`.
pub(crate) async fn reset(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let b: ResetBody = parse_body(body)?;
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
    Ok(Json(json!({"obs": s.obs, "info": info_json(s, None)})))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepBody {
    action: Value,
}

/// `POST /v1/envs/{session}/step {"action": [..] | n}`.
pub(crate) async fn step(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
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
    Ok(Json(json!({
        "obs": s.obs,
        "reward": out.reward,
        "terminated": out.terminated,
        "truncated": out.truncated,
        "info": info_json(s, Some(out.success)),
    })))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RenderQuery {
    width: Option<u32>,
    height: Option<u32>,
}

/// `GET /v1/envs/{session}/render?width=W&height=H`: a PNG.
pub(crate) async fn render(
    State(state): State<Arc<AppState>>,
    Path(id): Path<String>,
    q: Result<Query<RenderQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::BadRequest(e.body_text()))?;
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
    .map_err(|e| ApiError::Internal(format!("render task failed: {e}")))??;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}
