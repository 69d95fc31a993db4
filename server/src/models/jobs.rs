//! A model's handle: its entry behind a lock, plus what the API answers without that lock (its
//! description, its dims, its training jobs), so a long training never stalls a reader.
//!
//! Training (`pretrain`, `update`) runs as a job on the blocking pool, holding the model's
//! write lock; the request that starts it is answered `202` with the job, and the job is polled
//! at `GET /v1/models/{name}/jobs/{id}`. While a job runs, the model's description and metadata
//! are answered from the state before it, and every call that needs the model itself (infer,
//! observe, checkpoint, another job, delete) is a `409` naming the job.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use mpg_envs::Space;
use serde::Serialize;
use utoipa::ToSchema;

use super::poisoned;
use super::store::{Entry, ModelDescription, ModelSlot, describe};
use crate::ApiError;

/// Finished jobs a model remembers (the oldest is forgotten first).
const KEPT_JOBS: usize = 16;

/// What a job does.
#[derive(Debug, Clone, Copy, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum JobKind {
    /// Pretraining on the demos.
    Pretrain,
    /// Online update steps on the observed transitions.
    Update,
}

/// Where a job is.
#[derive(Debug, Clone, Copy, Serialize, ToSchema, PartialEq, Eq)]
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
}

/// A training job.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub(crate) struct Job {
    /// Per model, counting from 1.
    id: u64,
    model: String,
    kind: JobKind,
    steps: usize,
    status: JobStatus,
    /// Present once it succeeded or was cancelled: `steps`, `disc_steps`, `prox_steps`, losses and accuracies,
    /// `relabelled`, `expert_states`, `policy_transitions`, `seconds`.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    stats: Option<mpg_reward::Stats>,
    /// Present once it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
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
    /// A handle for `entry`.
    pub(super) fn new(entry: Entry) -> Model {
        let s = entry.model.spec();
        let view = View {
            desc: describe(&entry),
            od: s.obs_dim(),
            ad: s.act_dim(),
            action_space: s.action_space.clone(),
            running: None,
            jobs: VecDeque::new(),
            next_job: 1,
            deleted: false,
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
        v.running = Some((id, stop.clone()));
        if v.jobs.len() >= KEPT_JOBS {
            v.jobs.pop_front();
        }
        v.jobs.push_back(job.clone());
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

    /// Ask the running job, if any, to stop (the server is shutting down).
    pub(super) fn cancel_running(&self) {
        if let Ok(v) = self.view.lock()
            && let Some((_, stop)) = &v.running
        {
            stop.store(true, Ordering::Relaxed);
        }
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
