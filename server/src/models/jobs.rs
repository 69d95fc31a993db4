//! A model's handle: its entry behind a lock, plus what the API answers without that lock (its
//! description, its dims, its training jobs), so a long training never stalls a reader.
//!
//! Training (`pretrain`, `update`) runs as a job on the blocking pool, holding the model's
//! write lock; the request that starts it is answered `202` with the job, and the job is polled
//! at `GET /v1/models/{name}/jobs/{id}`. While a job runs, the model's description and metadata
//! are answered from the state before it, and every call that needs the model itself (infer,
//! observe, checkpoint, another job, delete) is a `409` naming the job.
//!
//! A model's jobs are kept in `jobs.json` in its directory, written atomically when a job is
//! acknowledged (before the `202`) and when it ends, so a job's fate is known after a restart:
//! one that was running when the process died reads `interrupted` (see [`load_jobs`]).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use mpg_envs::Space;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::poisoned;
use super::store::{Entry, ModelDescription, ModelSlot, describe};
use crate::ApiError;

/// Finished jobs a model remembers (the oldest is forgotten first).
const KEPT_JOBS: usize = 16;

/// The file of a model's job records, in its directory.
pub(super) const JOBS_FILE: &str = "jobs.json";

/// What a job does.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum JobKind {
    /// Pretraining on the demos.
    Pretrain,
    /// Online update steps on the observed transitions.
    Update,
}

/// Where a job is.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum JobStatus {
    /// Training.
    Running,
    /// Trained and checkpointed.
    Succeeded,
    /// Stopped by an error (`error` says which); the model keeps its last checkpointed state
    /// in its files, and its in-memory state is what the steps before the error made.
    Failed,
    /// Stopped early by `DELETE` of the job (or the server's shutdown): the steps run until
    /// then are kept and checkpointed, and `stats` counts them.
    Cancelled,
    /// The server stopped (a crash, a kill) while the job ran: it is not resumed, and the
    /// model is what its last checkpoint holds, which is the state before the job (or, if
    /// the process died between the job's checkpoint and its record, the job's result).
    Interrupted,
}

/// A training job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct Job {
    /// Per model, counting from 1.
    id: u64,
    model: String,
    kind: JobKind,
    steps: usize,
    status: JobStatus,
    /// Present once it succeeded or was cancelled: `steps`, `disc_steps`, `prox_steps`, losses and accuracies,
    /// `relabelled`, `expert_states`, `policy_transitions`, `seconds`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    stats: Option<mpg_reward::Stats>,
    /// Present once it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// `jobs.json`: the jobs a model remembers and the next id, so ids are never reused.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JobFile {
    next_job: u64,
    jobs: VecDeque<Job>,
}

/// The jobs recorded in model directory `dir` and the next id; a job recorded as running
/// (the process died while it trained) now reads `interrupted`, and the file says so.
pub(super) fn load_jobs(dir: &Path) -> Result<(VecDeque<Job>, u64), String> {
    let path = dir.join(JOBS_FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((VecDeque::new(), 1)),
        Err(e) => return Err(format!("{JOBS_FILE}: {e}")),
    };
    let mut f: JobFile = serde_json::from_slice(&bytes).map_err(|e| format!("{JOBS_FILE}: {e}"))?;
    let mut changed = false;
    for j in f.jobs.iter_mut() {
        if j.status == JobStatus::Running {
            tracing::warn!(model = %j.model, job = j.id, "training job was running when the server stopped; marked interrupted");
            j.status = JobStatus::Interrupted;
            changed = true;
        }
    }
    let next = f
        .jobs
        .iter()
        .map(|j| j.id + 1)
        .max()
        .unwrap_or(1)
        .max(f.next_job);
    f.next_job = next;
    if changed {
        write_jobs(dir, &f).map_err(|e| format!("{JOBS_FILE}: {e}"))?;
    }
    Ok((f.jobs, next))
}

fn write_jobs(dir: &Path, f: &JobFile) -> Result<(), ApiError> {
    let bytes = serde_json::to_vec_pretty(f)
        .map_err(|e| ApiError::Internal(format!("cannot encode {JOBS_FILE}: {e}")))?;
    mpg_envs::dataset::write_atomic(&dir.join(JOBS_FILE), &bytes)?;
    Ok(())
}

impl Job {
    /// The job's id.
    pub(super) fn id(&self) -> u64 {
        self.id
    }
}

/// What is answered without the entry's lock.
struct View {
    desc: ModelDescription,
    od: usize,
    ad: usize,
    action_space: Space,
    running: Option<(u64, Arc<AtomicBool>)>,
    jobs: VecDeque<Job>,
    next_job: u64,
    deleted: bool,
    /// The model's directory, where `jobs.json` lives.
    dir: PathBuf,
    /// Set at shutdown: no new job starts.
    closing: bool,
}

impl View {
    /// Write the job records. Called under the view's lock, which `mark_deleted` also takes,
    /// so a record is never written into (and never recreates) a deleted model's directory.
    fn persist(&self) -> Result<(), ApiError> {
        if self.deleted {
            return Ok(());
        }
        let f = JobFile {
            next_job: self.next_job,
            jobs: self.jobs.clone(),
        };
        write_jobs(&self.dir, &f)
    }
}

/// A stored model: its entry (behind the slot's lock, with its infer queue) and its view.
pub(super) struct Model {
    pub(super) slot: Arc<ModelSlot>,
    view: Mutex<View>,
    /// Held by every checkpoint save, so two saves' generations and clean-ups never
    /// interleave (a save needs only the entry's read lock, which scoring shares).
    pub(super) save: Mutex<()>,
}

impl Model {
    /// A handle for `entry`, remembering `jobs` (from [`load_jobs`]) and numbering new jobs
    /// from `next_job`.
    pub(super) fn new(entry: Entry, jobs: VecDeque<Job>, next_job: u64) -> Model {
        let s = entry.model.spec();
        let view = View {
            desc: describe(&entry),
            od: s.obs_dim(),
            ad: s.act_dim(),
            action_space: s.action_space.clone(),
            running: None,
            jobs,
            next_job,
            deleted: false,
            dir: entry.dir.clone(),
            closing: false,
        };
        Model {
            slot: Arc::new(super::batcher::Slot::new(entry)),
            view: Mutex::new(view),
            save: Mutex::new(()),
        }
    }

    fn view(&self) -> Result<std::sync::MutexGuard<'_, View>, ApiError> {
        self.view.lock().map_err(|_| poisoned())
    }

    /// The description as of the last change that finished.
    pub(super) fn describe(&self) -> Result<ModelDescription, ApiError> {
        Ok(self.view()?.desc.clone())
    }

    /// Observation and action sizes.
    pub(super) fn dims(&self) -> Result<(usize, usize), ApiError> {
        let v = self.view()?;
        Ok((v.od, v.ad))
    }

    /// The env's action space (observe checks box actions against its bounds).
    pub(super) fn action_space(&self) -> Result<Space, ApiError> {
        Ok(self.view()?.action_space.clone())
    }

    /// `Ok` when the model exists and no job trains it; else the 404 or 409 to answer.
    pub(super) fn check_idle(&self) -> Result<(), ApiError> {
        let v = self.view()?;
        idle(&v)
    }

    /// Refresh the description from the entry (after a change, under the entry's lock).
    pub(super) fn refresh(&self, e: &Entry) -> Result<(), ApiError> {
        self.view()?.desc = describe(e);
        Ok(())
    }

    /// Mark the model deleted: every later call on this handle is a 404.
    pub(super) fn mark_deleted(&self) -> Result<(), ApiError> {
        self.view()?.deleted = true;
        Ok(())
    }

    /// Register a running job, or the 404/409 that forbids it; the job, and the flag that
    /// asks it to stop.
    pub(super) fn start_job(
        &self,
        kind: JobKind,
        steps: usize,
    ) -> Result<(Job, Arc<AtomicBool>), ApiError> {
        let mut v = self.view()?;
        idle(&v)?;
        if v.closing {
            return Err(ApiError::Unavailable(
                "the server is shutting down; no new training job starts".into(),
            ));
        }
        let id = v.next_job;
        v.next_job += 1;
        let job = Job {
            id,
            model: v.desc.name.clone(),
            kind,
            steps,
            status: JobStatus::Running,
            stats: None,
            error: None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let before = v.jobs.clone();
        if v.jobs.len() >= KEPT_JOBS {
            v.jobs.pop_front();
        }
        v.jobs.push_back(job.clone());
        // Recorded before it is acknowledged: a 202's job is known after any restart.
        if let Err(e) = v.persist() {
            v.jobs = before;
            v.next_job = id;
            return Err(e);
        }
        v.running = Some((id, stop.clone()));
        Ok((job, stop))
    }

    /// Ask job `id` to stop: the job, still running, or a 409 if it has ended (404: unknown).
    pub(super) fn cancel_job(&self, id: u64) -> Result<Job, ApiError> {
        let v = self.view()?;
        let job = v.jobs.iter().find(|j| j.id == id).cloned().ok_or_else(|| {
            ApiError::NotFound(format!("model `{}` has no job {id}", v.desc.name))
        })?;
        match &v.running {
            Some((r, stop)) if *r == id => {
                stop.store(true, Ordering::Relaxed);
                Ok(job)
            }
            _ => Err(ApiError::Conflict(format!(
                "job {id} has ended ({:?})",
                job.status
            ))),
        }
    }

    /// The server is shutting down: start no new job, and ask the running one, if any, to
    /// stop. `true` while a job still runs.
    pub(super) fn cancel_running(&self) -> bool {
        let Ok(mut v) = self.view.lock() else {
            return false;
        };
        v.closing = true;
        if let Some((_, stop)) = &v.running {
            stop.store(true, Ordering::Relaxed);
            return true;
        }
        false
    }

    /// Whether a job trains the model now.
    pub(super) fn is_training(&self) -> bool {
        self.view
            .lock()
            .map(|v| v.running.is_some())
            .unwrap_or(false)
    }

    /// Record how job `id` ended.
    pub(super) fn finish_job(&self, id: u64, r: Result<mpg_reward::Stats, ApiError>) {
        // A poisoned view means a panic already; the job then reads as running forever, which
        // the error log explains.
        let Ok(mut v) = self.view.lock() else {
            tracing::error!(job = id, "model view poisoned; job outcome lost");
            return;
        };
        let mut cancelled = false;
        if let Some((r, stop)) = &v.running
            && *r == id
        {
            cancelled = stop.load(Ordering::Relaxed);
            v.running = None;
        }
        if let Some(j) = v.jobs.iter_mut().find(|j| j.id == id) {
            match r {
                Ok(st) => {
                    j.status = if cancelled {
                        JobStatus::Cancelled
                    } else {
                        JobStatus::Succeeded
                    };
                    j.stats = Some(st);
                }
                Err(e) => {
                    tracing::warn!(model = %j.model, job = id, error = %e, "training job failed");
                    j.status = JobStatus::Failed;
                    j.error = Some(e.public_message());
                }
            }
        }
        // Failing this leaves the job `running` in the file, so a restart reports it
        // `interrupted`: the model's checkpoint is what it then holds, as that status says.
        if let Err(e) = v.persist() {
            tracing::error!(job = id, error = %e, "cannot record how a training job ended");
        }
    }

    /// Job `id`, if the model remembers it.
    pub(super) fn job(&self, id: u64) -> Result<Option<Job>, ApiError> {
        Ok(self.view()?.jobs.iter().find(|j| j.id == id).cloned())
    }

    /// Every job the model remembers, oldest first.
    pub(super) fn jobs(&self) -> Result<Vec<Job>, ApiError> {
        Ok(self.view()?.jobs.iter().cloned().collect())
    }
}

fn idle(v: &View) -> Result<(), ApiError> {
    if v.deleted {
        return Err(ApiError::NotFound(format!(
            "no model named `{}` (deleted)",
            v.desc.name
        )));
    }
    if let Some((id, _)) = &v.running {
        return Err(ApiError::Conflict(format!(
            "model `{}` is training (job {id}); poll GET /v1/models/{}/jobs/{id} and retry when it ends",
            v.desc.name, v.desc.name
        )));
    }
    Ok(())
}
