//! The live dashboard of `mpg serve --runs DIR`: a page at `/dashboard` and read-only JSON
//! under `/dashboard/api/` about the runs under DIR — their status, the success curves per
//! run and per method with the 95% band over seeds, a run's reward statistics over
//! training, its reward maps, an episode of its policy, and the table and paired
//! differences of `mpg report` (computed by `mpg_train::report`, the code `mpg report`
//! runs, so the two show the same numbers).
//!
//! Read-only: no route here writes a file. The JSON routes sit behind the bearer token like
//! every protected route; the page and its script hold no data and are served to anyone
//! (a browser cannot send a header when it follows a link), and the page sends the token
//! it is given (`#token=...` in its address, or typed in) with each of its calls. The page
//! polls every two seconds rather than holding a server-sent event stream: a stream cannot
//! carry the bearer header from a browser's `EventSource`, and a poll of a few small JSON
//! documents costs the server one directory walk.
//!
//! The page, its script and its style are compiled into the binary (`include_str!`): no
//! CDN, no file beside the binary; charts are drawn on canvases by the script itself.

mod runs;
mod views;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

use crate::error::{ErrorBody, task_failed};
use crate::{ApiError, AppState};
use runs::{Run, RunSummary, Status};
use views::{Episode, Maps};

const PAGE: &str = include_str!("page.html");
const SCRIPT: &str = include_str!("page.js");
const STYLE: &str = include_str!("page.css");

/// The page (public: it holds no data).
pub(crate) async fn page() -> Html<&'static str> {
    Html(PAGE)
}

/// The page's script.
pub(crate) async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        SCRIPT,
    )
        .into_response()
}

/// The page's style.
pub(crate) async fn style() -> Response {
    ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], STYLE).into_response()
}

fn root(state: &AppState) -> Result<PathBuf, ApiError> {
    state.config.runs_dir.clone().ok_or_else(|| {
        ApiError::NotFound(
            "the dashboard is off: start the server with `mpg serve --runs DIR`".into(),
        )
    })
}

/// Run `f` on the runs directory in a blocking task.
async fn blocking<T: Send + 'static>(
    state: &AppState,
    f: impl FnOnce(PathBuf) -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    let dir = root(state)?;
    tokio::task::spawn_blocking(move || f(dir))
        .await
        .map_err(task_failed("dashboard"))?
}

/// The runs under the directory.
#[derive(Serialize, ToSchema)]
pub(crate) struct RunList {
    /// The runs directory.
    dir: String,
    /// Every run found, in path order.
    runs: Vec<RunSummary>,
    /// Whether the listing stopped at its limit of runs.
    truncated: bool,
    /// Seconds without a write after which a run without a result counts as stopped.
    running_window_s: u64,
}

/// List the runs under the runs directory with their status.
#[utoipa::path(get, operation_id = "dashboard_runs", path = "/dashboard/api/runs", tag = "dashboard",
    responses(
        (status = 200, description = "Every run, with method, env, seed, status and success", body = RunList),
        (status = 404, description = "The server runs without --runs", body = ErrorBody),
    ))]
pub(crate) async fn list_runs(
    State(state): State<Arc<AppState>>,
) -> Result<Json<RunList>, ApiError> {
    let list = blocking(&state, |dir| {
        let runs: Vec<RunSummary> = runs::list(&dir).into_iter().map(|r| r.summary).collect();
        Ok(RunList {
            dir: dir.display().to_string(),
            truncated: runs.len() >= runs::MAX_RUNS,
            runs,
            running_window_s: runs::RUNNING_WINDOW.as_secs(),
        })
    })
    .await?;
    Ok(Json(list))
}

/// `mpg report` of the finished runs.
#[derive(Serialize, ToSchema)]
pub(crate) struct ReportView {
    /// `mpg_train::report::Report`: `rows`, `paired`, `curves` (what `mpg report --json`
    /// prints, less its file names and curve colours).
    #[schema(value_type = Object)]
    report: mpg_train::report::Report,
    /// Runs left out: not finished, or failed.
    excluded: Vec<String>,
}

fn report_of(dir: &std::path::Path, all: &[Run]) -> Result<ReportView, ApiError> {
    let mut files = Vec::new();
    let mut excluded = Vec::new();
    for r in all {
        if r.summary.status == Status::Finished {
            files.push((0, r.dir.join("result.json")));
        } else {
            excluded.push(r.summary.id.clone());
        }
    }
    let report = mpg_train::report::aggregate(&[dir.to_path_buf()], &files)
        .map_err(|e| ApiError::Internal(e.to_string()))?;
    Ok(ReportView { report, excluded })
}

/// The report table of the finished runs, as `mpg report` computes it.
#[utoipa::path(get, operation_id = "dashboard_report", path = "/dashboard/api/report", tag = "dashboard",
    responses(
        (status = 200, description = "Rows (mean success ± 95% CI per env and method), paired differences, mean curves", body = ReportView),
        (status = 404, description = "The server runs without --runs", body = ErrorBody),
    ))]
pub(crate) async fn report(
    State(state): State<Arc<AppState>>,
) -> Result<Json<ReportView>, ApiError> {
    let v = blocking(&state, |dir| report_of(&dir, &runs::list(&dir))).await?;
    Ok(Json(v))
}

/// `(env steps, success rate)` of each evaluation of a run.
type Points = Vec<(f64, f64)>;

/// One run's evaluation curve.
#[derive(Serialize, ToSchema)]
pub(crate) struct RunCurve {
    id: String,
    env: Option<String>,
    method: Option<String>,
    status: Status,
    /// `(env steps, success rate)` of each evaluation.
    #[schema(value_type = Vec<Vec<f64>>)]
    points: Vec<(f64, f64)>,
}

/// The success curves, live.
#[derive(Serialize, ToSchema)]
pub(crate) struct Curves {
    /// Each run that reads, running ones included.
    runs: Vec<RunCurve>,
    /// Per (env, method): the mean over its runs (running ones included) at each evaluation
    /// point, with the 95% band over the runs there (`mpg_train::report::mean_curve`).
    #[schema(value_type = Vec<Object>)]
    methods: Vec<mpg_train::report::Curve>,
}

/// Success curves of every run and per method, running runs included.
#[utoipa::path(get, operation_id = "dashboard_curves", path = "/dashboard/api/curves", tag = "dashboard",
    responses(
        (status = 200, description = "Per-run curves and per-method means with their 95% band", body = Curves),
        (status = 404, description = "The server runs without --runs", body = ErrorBody),
    ))]
pub(crate) async fn curves(State(state): State<Arc<AppState>>) -> Result<Json<Curves>, ApiError> {
    let c = blocking(&state, |dir| {
        let all: Vec<Run> = runs::list(&dir)
            .into_iter()
            .filter(|r| r.summary.status != Status::Failed)
            .collect();
        let mut groups: BTreeMap<(String, String), Vec<Points>> = BTreeMap::new();
        let mut out = Vec::new();
        for r in &all {
            let points = mpg_train::report::eval_points(&r.rows);
            if let (Some(e), Some(m)) = (&r.summary.env, &r.summary.method) {
                groups
                    .entry((e.clone(), m.clone()))
                    .or_default()
                    .push(points.clone());
            }
            out.push(RunCurve {
                id: r.summary.id.clone(),
                env: r.summary.env.clone(),
                method: r.summary.method.clone(),
                status: r.summary.status,
                points,
            });
        }
        let methods = groups
            .iter()
            .map(|((e, m), c)| mpg_train::report::mean_curve(e, m, c.iter().map(Vec::as_slice)))
            .collect();
        Ok(Curves { runs: out, methods })
    })
    .await?;
    Ok(Json(c))
}

/// Which run.
#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(crate) struct RunQuery {
    /// The run's id, as the listing names it (`exp/mpg/seed0`).
    id: String,
}

fn one_run(dir: &std::path::Path, id: &str) -> Result<Run, ApiError> {
    runs::find(dir, id)
        .ok_or_else(|| ApiError::NotFound(format!("no run `{id}` under the runs directory")))
}

/// `view` of run `id`, read again while it fails because a training run replaced the
/// checkpoint file that `version` names between the read of its `state.json` and the
/// read of the file (the trainer deletes the older one once the new one is referenced).
fn read_settled<T>(
    dir: &std::path::Path,
    id: &str,
    version: fn(&Run) -> Option<String>,
    view: fn(&Run) -> Result<T, String>,
) -> Result<T, ApiError> {
    let mut run = one_run(dir, id)?;
    let mut tries = 0;
    loop {
        match view(&run) {
            Ok(v) => return Ok(v),
            Err(e) => {
                let again = one_run(dir, id)?;
                tries += 1;
                if tries >= 5 || version(&again) == version(&run) {
                    return Err(ApiError::Conflict(e));
                }
                run = again;
            }
        }
    }
}

/// A run's figures over training.
#[derive(Serialize, ToSchema)]
pub(crate) struct RunDetail {
    summary: RunSummary,
    /// Name → `(env steps, value)` per curve row: `success` (evaluations), `train_success`,
    /// `reward_mean` (the relabelled reward per step), `bc_weight`, `env_steps_per_s`, and
    /// every number the reward reported (`reward_stats.<key>`: its losses, accuracies,
    /// relabelled states and diagnostics).
    #[schema(value_type = Object)]
    series: BTreeMap<String, Vec<(f64, f64)>>,
}

/// One run: its summary and every figure of its curve over env steps.
#[utoipa::path(get, operation_id = "dashboard_run", path = "/dashboard/api/run", tag = "dashboard",
    params(RunQuery),
    responses(
        (status = 200, description = "The run's summary and its series", body = RunDetail),
        (status = 400, description = "No id, or an unknown query field", body = ErrorBody),
        (status = 404, description = "No such run under the runs directory", body = ErrorBody),
    ))]
pub(crate) async fn run(
    State(state): State<Arc<AppState>>,
    q: Result<Query<RunQuery>, QueryRejection>,
) -> Result<Json<RunDetail>, ApiError> {
    let Query(q) = q?;
    let d = blocking(&state, move |dir| {
        let r = one_run(&dir, &q.id)?;
        let mut series: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
        let mut put = |k: String, x: u64, v: Option<f64>| {
            if let Some(v) = v.filter(|v| v.is_finite()) {
                series.entry(k).or_default().push((x as f64, v));
            }
        };
        for row in &r.rows {
            let x = row.env_steps;
            put(
                "success".into(),
                x,
                row.eval.as_ref().map(|e| e.success_rate),
            );
            put("train_success".into(), x, row.train_success);
            put("reward_mean".into(), x, Some(row.reward_mean));
            put("bc_weight".into(), x, Some(row.bc_weight));
            put("env_steps_per_s".into(), x, Some(row.env_steps_per_s));
            for (k, v) in &row.reward_stats {
                if let Value::Number(n) = v {
                    put(format!("reward_stats.{k}"), x, n.as_f64());
                }
            }
        }
        Ok(RunDetail {
            summary: r.summary,
            series,
        })
    })
    .await?;
    Ok(Json(d))
}

/// A run's reward maps.
#[utoipa::path(get, operation_id = "dashboard_run_maps", path = "/dashboard/api/run/maps", tag = "dashboard",
    params(RunQuery),
    responses(
        (status = 200, description = "d and p per cell of the latest reward checkpoint (`mpg heatmap --checkpoint`'s maps)", body = Maps),
        (status = 400, description = "No id, or an unknown query field", body = ErrorBody),
        (status = 404, description = "No such run", body = ErrorBody),
        (status = 409, description = "No checkpoint yet, a family without maps, or an unreadable checkpoint", body = ErrorBody),
    ))]
pub(crate) async fn run_maps(
    State(state): State<Arc<AppState>>,
    q: Result<Query<RunQuery>, QueryRejection>,
) -> Result<Json<Maps>, ApiError> {
    let Query(q) = q?;
    let m = blocking(&state, move |dir| {
        let reward_dir = |r: &Run| {
            let st = r.state.as_ref()?;
            st["reward_dir"].as_str().map(String::from)
        };
        read_settled(&dir, &q.id, reward_dir, views::maps)
    })
    .await?;
    Ok(Json(m))
}

/// One episode of a run's policy.
#[utoipa::path(get, operation_id = "dashboard_run_episode", path = "/dashboard/api/run/episode", tag = "dashboard",
    params(RunQuery),
    responses(
        (status = 200, description = "The first episode of the run's evaluation, replayed with its final policy (or, while it trains, its latest checkpoint's), as a PNG sheet of frames", body = Episode),
        (status = 400, description = "No id, or an unknown query field", body = ErrorBody),
        (status = 404, description = "No such run", body = ErrorBody),
        (status = 409, description = "No policy to replay yet (one is saved with each checkpoint and at the end)", body = ErrorBody),
    ))]
pub(crate) async fn run_episode(
    State(state): State<Arc<AppState>>,
    q: Result<Query<RunQuery>, QueryRejection>,
) -> Result<Json<Episode>, ApiError> {
    let Query(q) = q?;
    let e = blocking(&state, move |dir| {
        let policy = |r: &Run| r.policy_stem.as_ref().map(|p| p.display().to_string());
        read_settled(&dir, &q.id, policy, views::episode)
    })
    .await?;
    Ok(Json(e))
}

/// Two rows of the report.
#[derive(Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(crate) struct CompareQuery {
    /// Env id of both rows.
    env: String,
    /// Label (method) of the first row.
    a: String,
    /// Label (method) of the second row.
    b: String,
}

/// Two methods side by side.
#[derive(Serialize, ToSchema)]
pub(crate) struct Comparison {
    /// The two report rows, as asked.
    #[schema(value_type = Vec<Object>)]
    rows: Vec<Value>,
    /// Their mean curves with bands.
    #[schema(value_type = Vec<Object>)]
    curves: Vec<mpg_train::report::Curve>,
    /// Their paired difference on the seeds they share, the higher row first (`null` with
    /// fewer than two shared seeds), as `mpg report` prints it.
    #[schema(value_type = Object)]
    paired: Option<Value>,
}

/// Compare two methods of one env: their rows, curves and paired difference.
#[utoipa::path(get, operation_id = "dashboard_compare", path = "/dashboard/api/compare", tag = "dashboard",
    params(CompareQuery),
    responses(
        (status = 200, description = "Both rows, their curves and their paired difference", body = Comparison),
        (status = 400, description = "A missing or unknown query field", body = ErrorBody),
        (status = 404, description = "No such row among the finished runs", body = ErrorBody),
    ))]
pub(crate) async fn compare(
    State(state): State<Arc<AppState>>,
    q: Result<Query<CompareQuery>, QueryRejection>,
) -> Result<Json<Comparison>, ApiError> {
    let Query(q) = q?;
    let c = blocking(&state, move |dir| {
        let v = report_of(&dir, &runs::list(&dir))?;
        let pick = |label: &str| {
            v.report
                .rows
                .iter()
                .position(|r| r["env"] == q.env.as_str() && r["label"] == label)
                .ok_or_else(|| {
                    ApiError::NotFound(format!("no finished `{label}` runs of {}", q.env))
                })
        };
        let (i, j) = (pick(&q.a)?, pick(&q.b)?);
        Ok(Comparison {
            paired: mpg_train::report::paired(&v.report.rows[i], &v.report.rows[j]),
            rows: vec![v.report.rows[i].clone(), v.report.rows[j].clone()],
            curves: vec![v.report.curves[i].clone(), v.report.curves[j].clone()],
        })
    })
    .await?;
    Ok(Json(c))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run whose checkpoint names reward folder `name` (and an empty weights file).
    fn write_state(run: &std::path::Path, name: &str) {
        let ck = run.join("checkpoint");
        std::fs::create_dir_all(&ck).unwrap();
        let mut w = 2u64.to_le_bytes().to_vec();
        w.extend_from_slice(b"{}");
        std::fs::write(ck.join("weights-1.safetensors"), w).unwrap();
        let st = serde_json::json!({"weights": "weights-1.safetensors", "reward_dir": name});
        std::fs::write(ck.join("state.json"), st.to_string()).unwrap();
    }

    fn reward_dir(r: &Run) -> Option<String> {
        r.state.as_ref()?["reward_dir"].as_str().map(String::from)
    }

    /// Fails on `reward-a` after the "trainer" moved the checkpoint on to `reward-b`.
    fn replaced_mid_read(r: &Run) -> Result<String, String> {
        match reward_dir(r).as_deref() {
            Some("reward-a") => {
                write_state(&r.dir, "reward-b");
                Err("reward-a is gone".into())
            }
            other => Ok(other.unwrap_or("none").to_string()),
        }
    }

    fn always_fails(_: &Run) -> Result<String, String> {
        Err("unreadable".into())
    }

    #[test]
    fn a_checkpoint_replaced_mid_read_is_read_again() {
        let root = tempfile::tempdir().unwrap();
        write_state(&root.path().join("r"), "reward-a");
        let got = read_settled(root.path(), "r", reward_dir, replaced_mid_read).unwrap();
        assert_eq!(got, "reward-b");
    }

    #[test]
    fn a_checkpoint_that_stays_unreadable_is_a_conflict() {
        let root = tempfile::tempdir().unwrap();
        write_state(&root.path().join("r"), "reward-a");
        let e = read_settled(root.path(), "r", reward_dir, always_fails).unwrap_err();
        assert!(
            matches!(e, ApiError::Conflict(ref m) if m == "unreadable"),
            "{e:?}"
        );
        let e = read_settled(root.path(), "nope", reward_dir, always_fails).unwrap_err();
        assert!(matches!(e, ApiError::NotFound(_)), "{e:?}");
    }
}
