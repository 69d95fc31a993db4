//! Greedy dynamic batching of small infer requests: a model's [`Slot`] holds, beside the model,
//! the queue of requests waiting to be scored together and a pool of score buffers.
//!
//! The slot is generic over what its lock guards ([`Scorer`]), so the batcher knows nothing of
//! how models are stored: only that a model scores.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, RwLock};

use mpg_reward::{RewardModel, Scores};

use super::kserve::{Batch, Cols};
use super::poisoned;
use crate::ApiError;
use crate::error::task_failed;

/// What a slot's lock guards, as far as scoring goes: a model.
pub(super) trait Scorer: Send + Sync + 'static {
    /// The model that scores.
    fn model(&self) -> &RewardModel;
}

/// A model and the queue of small infer requests waiting to be scored together.
pub(super) struct Slot<E> {
    entry: RwLock<E>,
    queue: Mutex<Queue>,
    scores: Mutex<Vec<Scores>>,
}

impl<E> Slot<E> {
    /// A slot for `entry`, with an empty queue.
    pub(super) fn new(entry: E) -> Slot<E> {
        Slot {
            entry: RwLock::new(entry),
            queue: Mutex::new(Queue::default()),
            scores: Mutex::new(Vec::new()),
        }
    }
}

impl<E> std::ops::Deref for Slot<E> {
    type Target = RwLock<E>;
    fn deref(&self) -> &RwLock<E> {
        &self.entry
    }
}

/// Score a batch: a small one through [`score_small`], a large one alone on the blocking pool.
pub(super) async fn score<E: Scorer>(slot: Arc<Slot<E>>, b: Batch) -> Result<Cols, ApiError> {
    if b.done.len() < BLOCKING_ROWS {
        score_small(slot, b).await
    } else {
        tokio::task::spawn_blocking(move || {
            let g = slot.read().map_err(|_| poisoned())?;
            score_cols(&slot, &*g, &b)
        })
        .await
        .map_err(task_failed("scoring"))?
    }
}

/// Batches of at least this many rows are scored on the blocking pool, so a large batch never
/// stalls the async workers that serve everyone else; smaller ones go through [`score_small`].
const BLOCKING_ROWS: usize = 64;
/// Most rows [`score_small`] combines into one call.
const COMBINED_ROWS: usize = 1024;

/// Score buffers kept for reuse: a batch of 1024 rows needs megabytes of activations, and
/// allocating them per request both costs time and, with glibc's malloc, lets the heap creep
/// (freed large blocks raise its mmap threshold, and later ones fragment the arenas).
const POOLED_SCORES: usize = 8;

fn score_cols<E: Scorer>(slot: &Slot<E>, g: &E, b: &Batch) -> Result<Cols, ApiError> {
    let mut s = slot
        .scores
        .lock()
        .ok()
        .and_then(|mut p| p.pop())
        .unwrap_or_default();
    let r = g.model().score(&b.obs, &b.act, &b.next, &b.done, &mut s);
    let cols = r.map(|()| {
        [
            s.reward.clone(),
            s.discriminator.clone(),
            s.proximity.clone(),
            s.proximity_next.clone(),
        ]
    });
    if let Ok(mut p) = slot.scores.lock()
        && p.len() < POOLED_SCORES
    {
        p.push(s);
    }
    Ok(cols?)
}

/// Small requests waiting for a scorer, and whether one is at work.
#[derive(Default)]
struct Queue {
    pending: VecDeque<Pending>,
    running: bool,
}

struct Pending {
    batch: Batch,
    tx: tokio::sync::oneshot::Sender<Result<Cols, ApiError>>,
}

/// Score a small batch, combining it with whatever other small requests for the model are
/// waiting (greedy dynamic batching, as Triton's dynamic batcher without a delay): one call
/// for a batch of 64 rows costs a fraction of 64 single-row calls, which is what keeps latency
/// flat under many concurrent clients. Nothing ever waits for company: a lone request on an
/// idle model is scored at once, on this thread; requests that arrive while a scorer is busy
/// queue and are scored together, on the blocking pool, as soon as it is free. Rows are scored
/// independently, so a request's scores do not depend on what it was batched with.
async fn score_small<E: Scorer>(slot: Arc<Slot<E>>, b: Batch) -> Result<Cols, ApiError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let lead = {
        let mut q = slot.queue.lock().map_err(|_| poisoned())?;
        if q.running {
            q.pending.push_back(Pending { batch: b, tx });
            None
        } else {
            q.running = true;
            Some((b, tx))
        }
    };
    let Some((b, tx)) = lead else {
        return rx
            .await
            .map_err(|_| ApiError::Internal("the scorer stopped".into()))?;
    };
    // This request leads: score it now if training does not hold the model, else queue it.
    let guard = RunningGuard(&slot);
    let mine = match slot.try_read() {
        Ok(g) => Some(score_cols(&slot, &g, &b)),
        Err(_) => {
            let mut q = slot.queue.lock().map_err(|_| poisoned())?;
            q.pending.push_back(Pending { batch: b, tx });
            None
        }
    };
    drop(guard);
    let more = {
        let mut q = slot.queue.lock().map_err(|_| poisoned())?;
        q.running = !q.pending.is_empty();
        q.running
    };
    if more {
        let s = slot.clone();
        tokio::task::spawn_blocking(move || drain(&s));
    }
    match mine {
        Some(r) => r,
        None => rx
            .await
            .map_err(|_| ApiError::Internal("the scorer stopped".into()))?,
    }
}

/// Clears the running flag if a scorer unwinds, so the next request takes over the queue
/// (the requests of the round that failed see their senders dropped: a 500 each).
struct RunningGuard<'a, E>(&'a Slot<E>);

impl<E> Drop for RunningGuard<'_, E> {
    fn drop(&mut self) {
        if std::thread::panicking()
            && let Ok(mut q) = self.0.queue.lock()
        {
            q.running = false;
        }
    }
}

/// Score queued requests, a round of up to [`COMBINED_ROWS`] rows per call, until none is left.
fn drain<E: Scorer>(slot: &Slot<E>) {
    let _guard = RunningGuard(slot);
    loop {
        let round: Vec<Pending> = {
            let Ok(mut q) = slot.queue.lock() else {
                return;
            };
            let mut rows = 0;
            let mut round = Vec::new();
            while let Some(n) = q.pending.front().map(|p| p.batch.done.len()) {
                if !round.is_empty() && rows + n > COMBINED_ROWS {
                    break;
                }
                rows += n;
                round.extend(q.pending.pop_front());
            }
            if round.is_empty() {
                q.running = false;
                return;
            }
            round
        };
        match slot.read() {
            Ok(g) => score_round(slot, &g, round),
            Err(_) => {
                for p in round {
                    let _ = p.tx.send(Err(poisoned()));
                }
            }
        }
    }
}

fn score_round<E: Scorer>(slot: &Slot<E>, g: &E, round: Vec<Pending>) {
    if round.len() == 1 {
        for p in round {
            let r = score_cols(slot, g, &p.batch);
            let _ = p.tx.send(r);
        }
        return;
    }
    let rows: usize = round.iter().map(|p| p.batch.done.len()).sum();
    let (od, ad) = (g.model().spec().obs_dim(), g.model().spec().act_dim());
    let mut all = Batch {
        obs: Vec::with_capacity(rows * od),
        act: Vec::with_capacity(rows * ad),
        next: Vec::with_capacity(rows * od),
        done: Vec::with_capacity(rows),
    };
    for p in &round {
        all.obs.extend_from_slice(&p.batch.obs);
        all.act.extend_from_slice(&p.batch.act);
        all.next.extend_from_slice(&p.batch.next);
        all.done.extend_from_slice(&p.batch.done);
    }
    match score_cols(slot, g, &all) {
        Ok(cols) => {
            let mut at = 0;
            for p in round {
                let n = p.batch.done.len();
                let part = cols.each_ref().map(|c| c[at..at + n].to_vec());
                at += n;
                let _ = p.tx.send(Ok(part));
            }
        }
        // One bad request must not fail the others: score each alone for its own answer.
        Err(_) => {
            for p in round {
                let r = score_cols(slot, g, &p.batch);
                let _ = p.tx.send(r);
            }
        }
    }
}
