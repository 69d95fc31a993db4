//! [`RewardModel`]: the object users hold — build from an env spec and demos, pretrain,
//! observe policy transitions, update, score, save and load.
//!
//! One concern per file: `build` (construction), `state` (the training state of the
//! weights and the scoring copies), `pretrain`, the online update (`update`: observing and
//! routing transitions; `disc_step`, `prox_step`: one gradient step of each network),
//! `score` (the scoring hot path and its reference).

use std::collections::HashMap;

use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{Method, RewardConfig};
use crate::data::{Demos, InputEncoder, Ring};
use crate::error::Result;
use crate::fast::{FastDisc, Scratch, dense_flops};
use crate::losses::DiscShape;
use crate::params::Params;
use mpg_nn::{Act, Dense};

mod build;
#[cfg(test)]
mod candle_ref;
mod disc_step;
mod pretrain;
mod prox_step;
mod score;
mod state;
#[cfg(test)]
mod tests;
mod update;

use state::Training;

/// Clamp of `d` before a log in the GAIL and MT-AIRL rewards.
const EPS: f32 = 1e-6;

/// Per-row outputs of [`RewardModel::score`]; reuse one across calls so that scoring does
/// not allocate once its buffers have grown to the batch size.
///
/// Components a method does not have are 0 (e.g. `proximity` for GAIL, `discriminator` for
/// GoalPro); for SQIL `discriminator` holds the 0/1 label.
#[derive(Debug, Clone, Default)]
pub struct Scores {
    /// The reward of each row.
    pub reward: Vec<f32>,
    /// `d(s, a)` (target-task discriminator, mean over the cached target demos).
    pub discriminator: Vec<f32>,
    /// `p(s)`.
    pub proximity: Vec<f32>,
    /// `p(s')`.
    pub proximity_next: Vec<f32>,
    scratch: Vec<Scratch>,
}

impl Scores {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of rows of the last call.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether the last call scored no rows.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
}

/// What a pretraining or update call did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Steps asked for (of an update with separate counts, the larger).
    pub steps: usize,
    /// Discriminator gradient steps taken.
    pub disc_steps: usize,
    /// Proximity (or GoalPro ensemble) gradient steps taken.
    pub prox_steps: usize,
    /// Mean discriminator loss over the steps taken.
    pub disc_loss: Option<f32>,
    /// Mean gradient penalty (weighted) over the steps taken; `None` when it is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disc_penalty: Option<f32>,
    /// Mean discriminator accuracy on its training batches (positives and negatives alike).
    pub disc_accuracy: Option<f32>,
    /// Mean accuracy on the batches' negatives that came from other tasks.
    pub disc_accuracy_other_task: Option<f32>,
    /// Mean accuracy on the batches' policy negatives.
    pub disc_accuracy_policy: Option<f32>,
    /// Mean proximity (or GoalPro regression) loss.
    pub prox_loss: Option<f32>,
    /// α after the call, with dual ascent on ([`crate::RewardConfig::prox_dual_rate`]);
    /// absent otherwise (α is then the config's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prox_alpha: Option<f32>,
    /// Policy states relabelled as expert in this call (`d(s,a) > c_thresh`).
    pub relabelled: usize,
    /// Expert states available to the proximity (target demos + relabelled).
    pub expert_states: usize,
    /// Policy transitions held for the discriminator.
    pub policy_transitions: usize,
    /// Wall-clock seconds of the call.
    pub seconds: f64,
    /// Of which the discriminator's steps (with the refresh of its scoring copy).
    #[serde(default)]
    pub disc_seconds: f64,
    /// Of which the proximity's (or GoalPro ensemble's) steps, likewise.
    #[serde(default)]
    pub prox_seconds: f64,
}

/// Stats of [`RewardModel::update`] (the same fields as pretraining's).
pub type UpdateStats = Stats;

#[derive(Default)]
struct Acc {
    sum: f64,
    n: usize,
}

impl Acc {
    fn add(&mut self, v: f32) {
        if v.is_finite() {
            self.sum += v as f64;
            self.n += 1;
        }
    }
    fn mean(&self) -> Option<f32> {
        (self.n > 0).then(|| (self.sum / self.n as f64) as f32)
    }
}

#[derive(Default)]
struct StepAcc {
    disc_loss: Acc,
    disc_penalty: Acc,
    disc_acc: Acc,
    acc_other: Acc,
    acc_policy: Acc,
    prox_loss: Acc,
}

/// What `score` keeps besides the weights: the discriminator's per-demo constants.
#[derive(Debug, Clone, Default)]
struct FastNets {
    disc: Option<FastDisc>,
}

/// The activations of a proximity net: tanh, tanh, then the logit.
const PROX_ACTS: [Act; 3] = [Act::Tanh, Act::Tanh, Act::Identity];

/// Where each network's buffers lie among the model's [`Params`].
#[derive(Debug, Clone, Default)]
struct Nets {
    disc: Option<(DiscShape, std::ops::Range<usize>)>,
    prox: Option<std::ops::Range<usize>>,
    goal: Vec<std::ops::Range<usize>>,
    /// Widths of every proximity net (and GoalPro member): `obs, hidden, hidden, 1`.
    prox_sizes: [usize; 4],
}

/// The learned reward of one target task: MPG or one of the baselines ([`Method`]).
///
/// ```no_run
/// # use mpg_reward::*;
/// # fn demo(spec: &mpg_envs::EnvSpec, target: &mpg_envs::dataset::Dataset,
/// #         pool: &mpg_envs::dataset::Dataset) -> Result<()> {
/// let mut model = RewardModel::new(RewardConfig::default(), spec, target, pool, 0)?;
/// model.pretrain(1000, &mut |_, _| {})?;
/// // ... roll out the policy, then:
/// # let (obs, act, next, done) = (vec![0.0; 12], vec![0.0; 2], vec![0.0; 12], vec![0.0]);
/// model.observe(&obs, &act, &next, &done)?;
/// let stats = model.update(10)?;
/// let mut scores = Scores::new();
/// model.score(&obs, &act, &next, &done, &mut scores)?;
/// # Ok(()) }
/// ```
///
/// `RewardModel` is `Send + Sync`. [`RewardModel::score`] takes `&self` and may run on many
/// threads at once (each with its own [`Scores`]); the training calls take `&mut self`.
pub struct RewardModel {
    pub(crate) config: RewardConfig,
    pub(crate) spec: EnvSpec,
    pub(crate) seed: u64,
    pub(crate) target: Dataset,
    pub(crate) pool: Dataset,
    enc: InputEncoder,
    demos: Demos,
    /// Every network's weights: what trains, scores and is saved.
    pub(crate) params: Params,
    nets: Nets,
    /// The hand-written training state of the discriminator and proximity (see
    /// [`crate::losses`]).
    training: Training,
    rng: ChaCha8Rng,
    /// Encoded policy (s, a): the discriminator's negatives.
    policy_sa: Ring,
    /// Encoded non-expert policy transitions `[s, s']`.
    non_expert: Ring,
    /// Encoded policy states relabelled as expert.
    relabelled: Ring,
    /// Raw policy transitions `[s, a, s']` not yet routed to the proximity buffers.
    pending: Ring,
    /// Indices into the target demos' raw (s, a) rows by hash (SQIL).
    sqil_index: HashMap<u64, Vec<usize>>,
    sqil_rows: Vec<f32>,
    fast: FastNets,
    /// The discriminator's outputs on the rows the last relabelling pass scored, until its
    /// scoring copy changes (see [`RoutedDisc`]).
    routed: Option<RoutedDisc>,
    pub(crate) updates: u64,
    /// Where the last checkpoint wrote the demos (they never change after `new`), so that
    /// the next one can link them instead of compressing them again.
    pub(crate) saved_demos: std::sync::Mutex<Vec<crate::checkpoint::SavedDemo>>,
}

/// The discriminator's outputs `d` on the rows of the last relabelling pass (its raw
/// `[s, a, s']` transitions, kept rather than copied).
/// The trainer scores the same rows again right after the proximity's update, which leaves
/// the discriminator alone, so `score` takes `d` from here instead of computing it again (the
/// discriminator, averaged over the score demos, is most of a score's work). Cleared whenever
/// the discriminator's scoring copy is rebuilt.
#[derive(Debug, Clone)]
struct RoutedDisc {
    rows: Ring,
    d: Vec<f32>,
}

impl RoutedDisc {
    /// Whether `obs`, `actions` are exactly (bit for bit) the rows `d` was computed on.
    fn matches(&self, obs: &[f32], actions: &[f32], od: usize, ad: usize) -> bool {
        let n = self.d.len();
        let same = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        obs.len() == n * od
            && actions.len() == n * ad
            && (0..n).all(|i| {
                let r = self.rows.row(i);
                same(&r[..od], &obs[i * od..(i + 1) * od])
                    && same(&r[od..od + ad], &actions[i * ad..(i + 1) * ad])
            })
    }
}

impl std::fmt::Debug for RewardModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardModel")
            .field("method", &self.config.method)
            .field("env", &self.spec.id)
            .field("tasks", &self.demos.tasks.len())
            .field("params", &self.params.num_params())
            .field("policy_transitions", &self.policy_sa.len())
            .field("updates", &self.updates)
            .finish()
    }
}

impl RewardModel {
    /// Floating-point operations the scoring path spends on one transition (a multiply-add
    /// counts 2; activations are not counted): what `mpg bench reward` divides by its time
    /// to report GFLOP/s. `d` once, every proximity net on `s` and `s'`.
    pub fn score_flops(&self) -> u64 {
        let d = self.fast.disc.as_ref().map_or(0, FastDisc::flops);
        let p = self.scored_prox().len() as u64 * 2 * dense_flops(&self.nets.prox_sizes);
        d + p
    }

    /// How many demo embeddings scoring averages `d` over: the target demos up to
    /// `score_demos` for a demo-conditioned discriminator, 1 for a plain one, 0 without one.
    pub fn scored_demos(&self) -> usize {
        self.fast.disc.as_ref().map_or(0, FastDisc::demos)
    }

    /// The configuration.
    pub fn config(&self) -> &RewardConfig {
        &self.config
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.config.method
    }

    /// The env spec the model was built for.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Number of trainable scalars.
    pub fn num_params(&self) -> usize {
        self.params.num_params()
    }

    /// Task ids known to the discriminator (target first).
    pub fn tasks(&self) -> &[String] {
        &self.demos.tasks
    }

    /// Trainable parameters by name (for checkpoints and gradient checks).
    pub(crate) fn params(&self) -> &Params {
        &self.params
    }

    /// Replace every weight (from a checkpoint) and refresh the discriminator's constants.
    pub(crate) fn set_weights(&mut self, lookup: &crate::params::WeightLookup<'_>) -> Result<()> {
        self.params.assign(lookup)?;
        self.refresh_fast()
    }

    /// The buffer ranges of the proximity nets scoring averages: the proximity, or
    /// GoalPro's ensemble, or none.
    fn scored_prox(&self) -> &[std::ops::Range<usize>] {
        match (&self.nets.prox, self.config.method) {
            (Some(p), _) => std::slice::from_ref(p),
            (None, Method::GoalPro) => &self.nets.goal,
            _ => &[],
        }
    }

    /// The proximity net with buffers `range` as a dense view.
    fn prox_net(&self, range: &std::ops::Range<usize>) -> Result<Dense<'_>> {
        let params = &self.params.bufs()[range.clone()];
        Ok(Dense::new(&self.nets.prox_sizes, &PROX_ACTS, params)?)
    }
}
