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

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path as UrlPath, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use mpg_envs::dataset::{self, Dataset, GenerateConfig};
use mpg_reward::{RewardConfig, RewardModel, Scores};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::{ApiError, AppState, parse_body};

/// Most rows in one infer or observe request.
pub const MAX_BATCH: usize = 65_536;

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

/// How a model was made (`model.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelInfo {
    name: String,
    env_id: String,
    method: String,
    seed: u64,
    demos: DemoSource,
}

/// Where a model's demos come from.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DemoSource {
    /// Target-task demos generated with the scripted expert.
    target_episodes: usize,
    /// Multi-task pool: `(env id, episodes)`, generated with the experts.
    #[serde(default)]
    pool: Vec<(String, usize)>,
    /// Base seed of the generation.
    #[serde(default)]
    seed: u64,
}

pub(crate) struct Entry {
    info: ModelInfo,
    model: RewardModel,
    dir: PathBuf,
    /// Rows in `observed.f32`.
    logged: usize,
}

/// Every model, by name.
#[derive(Default)]
pub(crate) struct Models {
    map: RwLock<HashMap<String, Arc<RwLock<Entry>>>>,
}

fn poisoned() -> ApiError {
    ApiError::Internal("model lock poisoned by an earlier fault".into())
}

fn valid_name(name: &str) -> Result<(), ApiError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(ApiError::BadRequest(format!(
            "model name `{name}` must be 1 to 64 characters of [A-Za-z0-9_-]"
        )))
    }
}

fn models_dir(data_dir: &Path) -> PathBuf {
    data_dir.join("models")
}

fn row_floats(model: &RewardModel) -> usize {
    let s = model.spec();
    2 * s.obs_dim() + s.act_dim() + 1
}

/// Append transitions to the model's log and fsync it.
fn log_observed(
    e: &mut Entry,
    obs: &[f32],
    act: &[f32],
    next: &[f32],
    done: &[f32],
) -> Result<(), ApiError> {
    let s = e.model.spec();
    let (od, ad) = (s.obs_dim(), s.act_dim());
    let n = done.len();
    let mut bytes = Vec::with_capacity(n * row_floats(&e.model) * 4);
    for i in 0..n {
        for v in obs[i * od..(i + 1) * od]
            .iter()
            .chain(&act[i * ad..(i + 1) * ad])
            .chain(&next[i * od..(i + 1) * od])
            .chain(std::iter::once(&done[i]))
        {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let path = e.dir.join("observed.f32");
    let io = |err: std::io::Error| ApiError::Internal(format!("{}: {err}", path.display()));
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io)?;
    f.write_all(&bytes).map_err(io)?;
    f.sync_data().map_err(io)?;
    e.logged += n;
    Ok(())
}

/// Replay the log into the model's buffer; a torn last row (a crash mid-append, never
/// acknowledged) is dropped.
fn replay(e: &mut Entry) -> Result<(), ApiError> {
    let path = e.dir.join("observed.f32");
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(err) if err.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(err) => return Err(ApiError::Internal(format!("{}: {err}", path.display()))),
    };
    let rf = row_floats(&e.model);
    let rows = bytes.len() / (4 * rf);
    let s = e.model.spec();
    let (od, ad) = (s.obs_dim(), s.act_dim());
    let floats: Vec<f32> = bytes[..rows * rf * 4]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let (mut o, mut a, mut n, mut d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in floats.chunks_exact(rf) {
        o.extend_from_slice(&r[..od]);
        a.extend_from_slice(&r[od..od + ad]);
        n.extend_from_slice(&r[od + ad..2 * od + ad]);
        d.push(r[rf - 1]);
    }
    if rows > 0 {
        e.model.observe(&o, &a, &n, &d)?;
    }
    e.logged = rows;
    Ok(())
}

impl Models {
    /// Load every model under `data_dir/models/`.
    pub(crate) fn load_all(data_dir: &Path) -> Result<Models, ApiError> {
        let models = Models::default();
        let dir = models_dir(data_dir);
        let Ok(rd) = std::fs::read_dir(&dir) else {
            return Ok(models);
        };
        for ent in rd.flatten() {
            let d = ent.path();
            let info_path = d.join("model.json");
            let Ok(bytes) = std::fs::read(&info_path) else {
                continue;
            };
            let info: ModelInfo = serde_json::from_slice(&bytes)
                .map_err(|e| ApiError::Internal(format!("{}: {e}", info_path.display())))?;
            let model = RewardModel::load(&d)?;
            let mut entry = Entry {
                info,
                model,
                dir: d,
                logged: 0,
            };
            replay(&mut entry)?;
            tracing::info!(model = %entry.info.name, observed = entry.logged, "loaded reward model");
            models
                .map
                .write()
                .map_err(|_| poisoned())?
                .insert(entry.info.name.clone(), Arc::new(RwLock::new(entry)));
        }
        Ok(models)
    }

    fn get(&self, name: &str) -> Result<Arc<RwLock<Entry>>, ApiError> {
        self.map
            .read()
            .map_err(|_| poisoned())?
            .get(name)
            .cloned()
            .ok_or_else(|| ApiError::NotFound(format!("no model named `{name}`")))
    }

    pub(crate) fn len(&self) -> usize {
        self.map.read().map(|m| m.len()).unwrap_or(0)
    }
}

fn describe(e: &Entry) -> Value {
    let s = e.model.spec();
    json!({
        "name": e.info.name,
        "env_id": e.info.env_id,
        "method": e.info.method,
        "seed": e.info.seed,
        "obs_dim": s.obs_dim(),
        "act_dim": s.act_dim(),
        "observed": e.logged,
        "demos": e.info.demos,
        "config": e.model.config(),
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateBody {
    name: String,
    env_id: String,
    #[serde(default)]
    method: Option<String>,
    #[serde(default)]
    config: Option<Value>,
    #[serde(default)]
    seed: u64,
    demos: DemoSource,
}

fn generate(id: &str, n: usize, seed: u64) -> Result<Dataset, ApiError> {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    Ok(dataset::generate(id, &Default::default(), &cfg, &|_| {})?)
}

/// `POST /v1/models`: make a model from an env and expert demos, checkpoint it.
pub(crate) async fn create(
    State(state): State<Arc<AppState>>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let b: CreateBody = parse_body(body)?;
    valid_name(&b.name)?;
    if state
        .models
        .map
        .read()
        .map_err(|_| poisoned())?
        .contains_key(&b.name)
    {
        return Err(ApiError::Conflict(format!(
            "a model named `{}` exists; DELETE it first",
            b.name
        )));
    }
    let limit = 1000;
    if b.demos.target_episodes == 0
        || b.demos.target_episodes > limit
        || b.demos.pool.iter().any(|(_, n)| *n == 0 || *n > limit)
    {
        return Err(ApiError::BadRequest(format!(
            "demo counts must be within 1..={limit}"
        )));
    }
    if b.demos.pool.len() > 32 {
        return Err(ApiError::BadRequest("at most 32 pool tasks".into()));
    }
    let mut config: RewardConfig = match b.config {
        None | Some(Value::Null) => RewardConfig::default(),
        Some(v) => serde_json::from_value(v)
            .map_err(|e| ApiError::BadRequest(format!("invalid reward config: {e}")))?,
    };
    if let Some(m) = &b.method {
        config.method = m.parse()?;
    }
    let spec = mpg_envs::registry::spec(&b.env_id, &Default::default())?;
    let dir = models_dir(&state.config.data_dir).join(&b.name);
    let entry = tokio::task::spawn_blocking(move || -> Result<Entry, ApiError> {
        let target = generate(&spec.id, b.demos.target_episodes, b.demos.seed)?;
        let mut pool = Dataset::default();
        for (k, (id, n)) in b.demos.pool.iter().enumerate() {
            let seed = b.demos.seed.wrapping_add(1_000_000 * (k as u64 + 1));
            pool.extend(&generate(id, *n, seed)?)?;
        }
        let model = RewardModel::new(config, &spec, &target, &pool, b.seed)?;
        let info = ModelInfo {
            name: b.name.clone(),
            env_id: spec.id.clone(),
            method: format!("{:?}", model.method()).to_lowercase(),
            seed: b.seed,
            demos: b.demos,
        };
        std::fs::create_dir_all(&dir)
            .map_err(|e| ApiError::Internal(format!("{}: {e}", dir.display())))?;
        model.save(&dir)?;
        let bytes =
            serde_json::to_vec_pretty(&info).map_err(|e| ApiError::Internal(e.to_string()))?;
        // model.json last: a model directory without it is an unfinished create, ignored on load.
        dataset::write_atomic(&dir.join("model.json"), &bytes)?;
        Ok(Entry {
            info,
            model,
            dir,
            logged: 0,
        })
    })
    .await
    .map_err(|e| ApiError::Internal(format!("create task failed: {e}")))??;
    let body = describe(&entry);
    state
        .models
        .map
        .write()
        .map_err(|_| poisoned())?
        .insert(entry.info.name.clone(), Arc::new(RwLock::new(entry)));
    state.metrics.models.set(state.models.len() as i64);
    Ok((StatusCode::CREATED, Json(body)).into_response())
}

/// `GET /v1/models`.
pub(crate) async fn list(State(state): State<Arc<AppState>>) -> Result<Json<Value>, ApiError> {
    let map = state.models.map.read().map_err(|_| poisoned())?;
    let mut out = Vec::new();
    for e in map.values() {
        out.push(describe(&*e.read().map_err(|_| poisoned())?));
    }
    out.sort_by(|a, b| a["name"].as_str().cmp(&b["name"].as_str()));
    Ok(Json(json!({"models": out})))
}

/// `GET /v1/models/{name}`.
pub(crate) async fn get(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<Value>, ApiError> {
    let e = state.models.get(&name)?;
    let e = e.read().map_err(|_| poisoned())?;
    Ok(Json(describe(&e)))
}

/// `DELETE /v1/models/{name}`: forget the model and remove its directory.
pub(crate) async fn delete(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<StatusCode, ApiError> {
    let removed = state
        .models
        .map
        .write()
        .map_err(|_| poisoned())?
        .remove(&name);
    let Some(e) = removed else {
        return Err(ApiError::NotFound(format!("no model named `{name}`")));
    };
    state.metrics.models.set(state.models.len() as i64);
    let dir = e.read().map_err(|_| poisoned())?.dir.clone();
    std::fs::remove_dir_all(&dir)
        .map_err(|err| ApiError::Internal(format!("{}: {err}", dir.display())))?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepsBody {
    steps: usize,
}

async fn train(
    state: Arc<AppState>,
    name: String,
    body: Result<Bytes, BytesRejection>,
    pretrain: bool,
) -> Result<Json<Value>, ApiError> {
    let b: StepsBody = parse_body(body)?;
    if b.steps == 0 || b.steps > 100_000 {
        return Err(ApiError::BadRequest(
            "steps must be within 1..=100000".into(),
        ));
    }
    let e = state.models.get(&name)?;
    let stats = tokio::task::spawn_blocking(move || -> Result<mpg_reward::Stats, ApiError> {
        let mut g = e.write().map_err(|_| poisoned())?;
        let st = if pretrain {
            g.model.pretrain(b.steps, &mut |_, _| {})?
        } else {
            g.model.update(b.steps)?
        };
        // Checkpoint before acknowledging: an acknowledged update survives a crash.
        g.model.save(&g.dir)?;
        Ok(st)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("training task failed: {e}")))??;
    Ok(Json(json!({"model": name, "stats": stats})))
}

/// `POST /v1/models/{name}/pretrain {"steps"}`.
pub(crate) async fn pretrain(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    train(state, name, body, true).await
}

/// `POST /v1/models/{name}/update {"steps"}`.
pub(crate) async fn update(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    train(state, name, body, false).await
}

/// `POST /v1/models/{name}/checkpoint`.
pub(crate) async fn checkpoint(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<Value>, ApiError> {
    let e = state.models.get(&name)?;
    tokio::task::spawn_blocking(move || -> Result<(), ApiError> {
        let g = e.read().map_err(|_| poisoned())?;
        g.model.save(&g.dir)?;
        Ok(())
    })
    .await
    .map_err(|e| ApiError::Internal(format!("checkpoint task failed: {e}")))??;
    Ok(Json(json!({"model": name, "checkpointed": true})))
}

fn flatten(v: &Value, out: &mut Vec<f32>, what: &str) -> Result<(), ApiError> {
    match v {
        Value::Array(xs) => {
            for x in xs {
                flatten(x, out, what)?;
            }
            Ok(())
        }
        Value::Number(n) => {
            let f = n
                .as_f64()
                .ok_or_else(|| ApiError::BadRequest(format!("{what}: {n} is not a number")))?;
            if !f.is_finite() || f.abs() > f32::MAX as f64 {
                return Err(ApiError::BadRequest(format!(
                    "{what}: {f} is not a finite f32"
                )));
            }
            out.push(f as f32);
            Ok(())
        }
        Value::Bool(b) => {
            out.push(if *b { 1.0 } else { 0.0 });
            Ok(())
        }
        other => Err(ApiError::BadRequest(format!(
            "{what}: {other} is not a number"
        ))),
    }
}

/// A batch of transitions from named inputs.
struct Batch {
    obs: Vec<f32>,
    act: Vec<f32>,
    next: Vec<f32>,
    done: Vec<f32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Tensor {
    name: String,
    shape: Vec<i64>,
    datatype: String,
    data: Value,
    #[serde(default)]
    #[allow(dead_code)]
    parameters: Option<Value>,
}

fn batch_from_tensors(inputs: Vec<Tensor>, od: usize, ad: usize) -> Result<Batch, ApiError> {
    let mut got: HashMap<String, Vec<f32>> = HashMap::new();
    let mut rows: Option<usize> = None;
    for t in inputs {
        let want_cols = match t.name.as_str() {
            "obs" | "next_obs" => od,
            "action" => ad,
            "done" => 1,
            other => {
                return Err(ApiError::BadRequest(format!(
                    "unknown input `{other}` (obs, action, next_obs, done)"
                )));
            }
        };
        if !matches!(
            t.datatype.as_str(),
            "FP32" | "FP64" | "FP16" | "INT32" | "INT64" | "BOOL"
        ) {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: datatype {} is not numeric",
                t.name, t.datatype
            )));
        }
        if t.shape.iter().any(|&d| d < 0) || t.shape.is_empty() || t.shape.len() > 2 {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: shape {:?} must be [B] or [B, D] with D ≥ 0",
                t.name, t.shape
            )));
        }
        let b = t.shape[0] as usize;
        let cols = if t.shape.len() == 2 {
            t.shape[1] as usize
        } else {
            1
        };
        if cols != want_cols {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: shape {:?}, expected [B, {want_cols}]",
                t.name, t.shape
            )));
        }
        if b > MAX_BATCH {
            return Err(ApiError::TooMany(format!(
                "batch of {b} rows is over the limit of {MAX_BATCH}"
            )));
        }
        if *rows.get_or_insert(b) != b {
            return Err(ApiError::BadRequest(
                "inputs disagree on the batch size".into(),
            ));
        }
        let mut data = Vec::with_capacity(b * cols);
        flatten(&t.data, &mut data, &t.name)?;
        if data.len() != b * cols {
            return Err(ApiError::BadRequest(format!(
                "input `{}`: {} values for shape {:?}",
                t.name,
                data.len(),
                t.shape
            )));
        }
        if got.insert(t.name.clone(), data).is_some() {
            return Err(ApiError::BadRequest(format!(
                "input `{}` given twice",
                t.name
            )));
        }
    }
    let n = rows.ok_or_else(|| ApiError::BadRequest("no inputs".into()))?;
    let mut take = |k: &str| {
        got.remove(k)
            .ok_or_else(|| ApiError::BadRequest(format!("missing input `{k}`")))
    };
    let obs = take("obs")?;
    let act = take("action")?;
    let next = take("next_obs")?;
    let done = got.remove("done").unwrap_or_else(|| vec![0.0; n]);
    Ok(Batch {
        obs,
        act,
        next,
        done,
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InferRequest {
    #[serde(default)]
    id: Option<String>,
    inputs: Vec<Tensor>,
    #[serde(default)]
    outputs: Option<Vec<Value>>,
    #[serde(default)]
    #[allow(dead_code)]
    parameters: Option<Value>,
}

const OUTPUTS: [&str; 4] = ["reward", "discriminator", "proximity", "proximity_next"];

/// `POST /v2/models/{name}/infer`: score transitions (Open Inference Protocol).
pub(crate) async fn infer(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let req: InferRequest = parse_body(body)?;
    let e = state.models.get(&name)?;
    let wanted: Vec<String> = match &req.outputs {
        None => OUTPUTS.iter().map(|s| s.to_string()).collect(),
        Some(list) => list
            .iter()
            .map(|o| {
                let n = o.get("name").and_then(Value::as_str).ok_or_else(|| {
                    ApiError::BadRequest("each requested output needs a name".into())
                })?;
                if OUTPUTS.contains(&n) {
                    Ok(n.to_string())
                } else {
                    Err(ApiError::BadRequest(format!(
                        "unknown output `{n}` ({})",
                        OUTPUTS.join(", ")
                    )))
                }
            })
            .collect::<Result<_, _>>()?,
    };
    let g = e.read().map_err(|_| poisoned())?;
    let s = g.model.spec();
    let b = batch_from_tensors(req.inputs, s.obs_dim(), s.act_dim())?;
    let mut scores = Scores::new();
    g.model
        .score(&b.obs, &b.act, &b.next, &b.done, &mut scores)?;
    state.metrics.scored.inc_by(scores.len() as u64);
    let n = scores.len();
    let outputs: Vec<Value> = wanted
        .iter()
        .map(|w| {
            let data = match w.as_str() {
                "reward" => &scores.reward,
                "discriminator" => &scores.discriminator,
                "proximity" => &scores.proximity,
                _ => &scores.proximity_next,
            };
            json!({"name": w, "shape": [n], "datatype": "FP32", "data": data})
        })
        .collect();
    let mut resp = json!({"model_name": name, "model_version": "1", "outputs": outputs});
    if let Some(id) = req.id {
        resp["id"] = json!(id);
    }
    Ok(Json(resp))
}

/// `POST /v1/models/{name}/observe`: feed policy transitions, as named tensors (the infer
/// request's `inputs`) or as `{"obs": [[..]], "action": [[..]], "next_obs": [[..]], "done": [..]}`.
pub(crate) async fn observe(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<Value>, ApiError> {
    let v: Value = parse_body(body)?;
    let e = state.models.get(&name)?;
    let (od, ad) = {
        let g = e.read().map_err(|_| poisoned())?;
        (g.model.spec().obs_dim(), g.model.spec().act_dim())
    };
    let batch = if v.get("inputs").is_some() {
        let req: InferRequest = serde_json::from_value(v)
            .map_err(|e| ApiError::BadRequest(format!("invalid body: {e}")))?;
        batch_from_tensors(req.inputs, od, ad)?
    } else {
        let obj = v
            .as_object()
            .ok_or_else(|| ApiError::BadRequest("body must be a JSON object".into()))?;
        for k in obj.keys() {
            if !["obs", "action", "next_obs", "done"].contains(&k.as_str()) {
                return Err(ApiError::BadRequest(format!(
                    "unknown field `{k}` (obs, action, next_obs, done)"
                )));
            }
        }
        let field = |k: &str, cols: usize| -> Result<(Vec<f32>, usize), ApiError> {
            let x = obj
                .get(k)
                .ok_or_else(|| ApiError::BadRequest(format!("missing field `{k}`")))?;
            let mut out = Vec::new();
            flatten(x, &mut out, k)?;
            if cols == 0 || out.len() % cols != 0 {
                return Err(ApiError::BadRequest(format!(
                    "`{k}`: {} values are not rows of {cols}",
                    out.len()
                )));
            }
            Ok((out.clone(), out.len() / cols))
        };
        let (obs, n) = field("obs", od)?;
        let (act, na) = field("action", ad)?;
        let (next, nn) = field("next_obs", od)?;
        let done = match obj.get("done") {
            None => vec![0.0; n],
            Some(_) => field("done", 1)?.0,
        };
        if na != n || nn != n || done.len() != n {
            return Err(ApiError::BadRequest(format!(
                "fields disagree on the batch size ({n}, {na}, {nn}, {})",
                done.len()
            )));
        }
        if n > MAX_BATCH {
            return Err(ApiError::TooMany(format!(
                "batch of {n} rows is over the limit of {MAX_BATCH}"
            )));
        }
        Batch {
            obs,
            act,
            next,
            done,
        }
    };
    let n = batch.done.len();
    let total = tokio::task::spawn_blocking(move || -> Result<usize, ApiError> {
        let mut g = e.write().map_err(|_| poisoned())?;
        // Validate through the model first, so a rejected batch is never logged.
        g.model
            .observe(&batch.obs, &batch.act, &batch.next, &batch.done)?;
        log_observed(&mut g, &batch.obs, &batch.act, &batch.next, &batch.done)?;
        Ok(g.logged)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("observe task failed: {e}")))??;
    Ok(Json(
        json!({"model": name, "observed": n, "total_observed": total}),
    ))
}

/// `GET /v2/models/{name}`: Open Inference Protocol model metadata.
pub(crate) async fn metadata(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<Value>, ApiError> {
    let e = state.models.get(&name)?;
    let g = e.read().map_err(|_| poisoned())?;
    let s = g.model.spec();
    let (od, ad) = (s.obs_dim() as i64, s.act_dim() as i64);
    Ok(Json(json!({
        "name": name,
        "versions": ["1"],
        "platform": "mpg",
        "inputs": [
            {"name": "obs", "datatype": "FP32", "shape": [-1, od]},
            {"name": "action", "datatype": "FP32", "shape": [-1, ad]},
            {"name": "next_obs", "datatype": "FP32", "shape": [-1, od]},
            {"name": "done", "datatype": "FP32", "shape": [-1], "parameters": {"optional": true}},
        ],
        "outputs": OUTPUTS.iter().map(|o| json!({"name": o, "datatype": "FP32", "shape": [-1]})).collect::<Vec<_>>(),
    })))
}

/// `GET /v2/models/{name}/ready`.
pub(crate) async fn model_ready(
    State(state): State<Arc<AppState>>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<Value>, ApiError> {
    state.models.get(&name)?;
    Ok(Json(json!({"name": name, "ready": true})))
}
