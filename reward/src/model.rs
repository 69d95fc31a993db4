//! [`RewardModel`]: the object users hold — build from an env spec and demos, pretrain,
//! observe policy transitions, update, score, save and load.

use std::collections::HashMap;
use std::time::Instant;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Method, ObsScaling, ProxHead, RewardConfig};
use crate::data::{Demos, InputEncoder, Ring, sample_row};
use crate::error::{Result, RewardError};
use crate::fast::{FastDisc, FastMlp, Scratch, grow};
use crate::grad;
use crate::nets::{DiscConfig, Discriminator, Proximity};
use crate::nn::{LstmConfig, ParamStore, accuracy, mse, to_vec};

/// Rows per block of the scoring path; blocks run in parallel for large batches.
const BLOCK: usize = 256;
/// Batches from this many rows up are scored on several threads.
const PARALLEL_ROWS: usize = 128;
/// One block of the output buffers with its index: reward, discriminator, proximity,
/// proximity_next.
type Block<'a> = (
    usize,
    (
        ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]),
        &'a mut [f32],
    ),
);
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
    /// Steps asked for.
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

/// The fast copies of the networks used by `score`.
#[derive(Debug, Clone, Default)]
struct FastNets {
    disc: Option<FastDisc>,
    prox: Option<FastMlp>,
    goal: Vec<FastMlp>,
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
    pub(crate) store: ParamStore,
    disc: Option<Discriminator>,
    prox: Option<Proximity>,
    goal: Vec<Proximity>,
    /// The hand-written training state of the discriminator and proximity (see
    /// [`crate::grad`]).
    training: Training,
    opt_goal: Vec<AdamW>,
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

/// Rows per block of [`RewardModel::score`]: mid-sized batches split across every worker (a
/// 256-row batch on one of two cores ran at 0.58x PyTorch's two threads), large ones in
/// blocks that fit the caches.
fn score_chunk(n: usize) -> usize {
    let workers = rayon::current_num_threads().max(1);
    if n >= PARALLEL_ROWS && workers > 1 {
        n.div_ceil(workers).next_multiple_of(16).min(BLOCK)
    } else {
        n.max(1)
    }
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
            .field("params", &self.store.num_params())
            .field("policy_transitions", &self.policy_sa.len())
            .field("updates", &self.updates)
            .finish()
    }
}

fn adam(vars: Vec<candle_core::Var>, lr: f64) -> Result<AdamW> {
    Ok(AdamW::new(
        vars,
        ParamsAdamW {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        },
    )?)
}

/// A network's weights as flat buffers while it trains, with their gradients and Adam. The
/// candle variables stay the weights of record (checkpoints, scoring, the candle
/// reference); `load`/`store` copy between the two around each training call.
#[derive(Debug)]
struct Flat {
    vars: Vec<candle_core::Var>,
    params: Vec<Vec<f32>>,
    grads: Vec<Vec<f32>>,
    adam: grad::Adam,
}

impl Flat {
    fn new(vars: Vec<candle_core::Var>, lr: f64) -> Self {
        let lens: Vec<usize> = vars.iter().map(|v| v.elem_count()).collect();
        Flat {
            params: lens.iter().map(|&n| vec![0.0; n]).collect(),
            grads: lens.iter().map(|&n| vec![0.0; n]).collect(),
            adam: grad::Adam::new(lens, lr),
            vars,
        }
    }

    fn load(&mut self) -> Result<()> {
        for (p, v) in self.params.iter_mut().zip(&self.vars) {
            *p = to_vec(v.as_tensor())?;
        }
        Ok(())
    }

    fn store(&self) -> Result<()> {
        for (p, v) in self.params.iter().zip(&self.vars) {
            v.set(&Tensor::from_slice(p, v.as_tensor().shape(), &Device::Cpu)?)?;
        }
        Ok(())
    }

    fn zero_grads(&mut self) {
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
    }

    fn step(&mut self) -> Result<()> {
        self.adam.step(&mut self.params, &self.grads)
    }
}

/// The discriminator's training state: weights, shape, [`grad::disc_grads`]'s buffers.
#[derive(Debug)]
struct DiscTrain {
    flat: Flat,
    shape: grad::DiscShape,
    ws: grad::DiscWorkspace,
    penalty: grad::PenaltyWorkspace,
}

impl DiscTrain {
    fn new(shape: grad::DiscShape, vars: Vec<candle_core::Var>, lr: f64) -> Result<Self> {
        if vars.len() != shape.num_buffers() {
            return Err(RewardError::InvalidConfig(format!(
                "the discriminator has {} parameters, its shape needs {}",
                vars.len(),
                shape.num_buffers()
            )));
        }
        Ok(DiscTrain {
            flat: Flat::new(vars, lr),
            shape,
            ws: grad::DiscWorkspace::default(),
            penalty: grad::PenaltyWorkspace::default(),
        })
    }
}

/// The proximity's training state.
#[derive(Debug)]
struct ProxTrain {
    flat: Flat,
    sizes: Vec<usize>,
    ws: grad::ProxScratch,
    x: Vec<f32>,
}

/// Everything the hand-written training passes keep between steps.
#[derive(Debug, Default)]
struct Training {
    disc: Option<DiscTrain>,
    prox: Option<ProxTrain>,
}

impl Training {
    fn load(&mut self) -> Result<()> {
        if let Some(d) = &mut self.disc {
            d.flat.load()?;
        }
        if let Some(p) = &mut self.prox {
            p.flat.load()?;
        }
        Ok(())
    }

    fn store(&self) -> Result<()> {
        if let Some(d) = &self.disc {
            d.flat.store()?;
        }
        if let Some(p) = &self.prox {
            p.flat.store()?;
        }
        Ok(())
    }
}

fn row_hash(bits: impl Iterator<Item = u32>) -> u64 {
    // FNV-1a: deterministic across runs and platforms, unlike std's RandomState.
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bits {
        for byte in b.to_le_bytes() {
            h ^= byte as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
    }
    h
}

fn raw_bits<'a>(s: &'a [f32], a: &'a [f32]) -> impl Iterator<Item = u32> + 'a {
    s.iter().chain(a).map(|v| (v + 0.0).to_bits())
}

impl RewardModel {
    /// A fresh model for the env `spec` with target-task demos `target` and the multi-task
    /// pool `pool` (which must not contain the target task; pass an empty dataset for none).
    ///
    /// The same arguments and `seed` give the same weights and the same training.
    pub fn new(
        config: RewardConfig,
        spec: &EnvSpec,
        target: &Dataset,
        pool: &Dataset,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        let m = config.method;
        let mut enc = InputEncoder::new(spec)?;
        if config.obs_norm == ObsScaling::Data {
            let od = enc.obs_dim;
            let pool_rows: &[f32] = if m.uses_pool() {
                &pool.observations
            } else {
                &[]
            };
            enc.fit_obs(
                target
                    .observations
                    .chunks_exact(od)
                    .chain(pool_rows.chunks_exact(od)),
            );
        }
        let demos = Demos::new(
            &enc,
            target,
            pool,
            m.uses_pool(),
            config.demo_len,
            config.goalpro_gamma,
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut store = ParamStore::default();
        let (h, od) = (config.hidden, enc.obs_dim);
        let disc = if m.has_discriminator() {
            let lstm = m.conditioned().then(|| LstmConfig {
                input: enc.sa_in(),
                hidden: config.lstm_hidden,
                layers: config.lstm_layers,
            });
            Some(Discriminator::init(
                &DiscConfig {
                    sa_in: enc.sa_in(),
                    hidden: h,
                    lstm,
                },
                &mut store,
                &mut rng,
            )?)
        } else {
            None
        };
        let n_disc = store.vars().len();
        let prox = if m.has_proximity() {
            Some(Proximity::init(od, h, &mut store, "prox", &mut rng)?.with_head(config.prox_head))
        } else {
            None
        };
        let n_prox = store.vars().len();
        let mut goal = Vec::new();
        if m == Method::GoalPro {
            for i in 0..config.goalpro_ensemble {
                goal.push(Proximity::init(
                    od,
                    h,
                    &mut store,
                    &format!("goal{i}"),
                    &mut rng,
                )?);
            }
        }
        let vars = store.vars();
        let disc_train = match &disc {
            Some(_) => Some(DiscTrain::new(
                grad::DiscShape {
                    sa_in: enc.sa_in(),
                    hidden: h,
                    lstm: m.conditioned().then_some(grad::LstmShape {
                        input: enc.sa_in(),
                        hidden: config.lstm_hidden,
                        layers: config.lstm_layers,
                    }),
                },
                vars[..n_disc].to_vec(),
                config.lr,
            )?),
            None => None,
        };
        let prox_train = prox.as_ref().map(|_| ProxTrain {
            flat: Flat::new(vars[n_disc..n_prox].to_vec(), config.lr),
            sizes: vec![od, h, h, 1],
            ws: grad::ProxScratch::default(),
            x: Vec::new(),
        });
        let per = if goal.is_empty() {
            0
        } else {
            (vars.len() - n_prox) / goal.len()
        };
        let opt_goal = (0..goal.len())
            .map(|i| {
                adam(
                    vars[n_prox + i * per..n_prox + (i + 1) * per].to_vec(),
                    config.lr,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let (mut sqil_index, mut sqil_rows) = (HashMap::new(), Vec::new());
        if m == Method::Sqil {
            let (ad, w) = (enc.act_dim, enc.obs_dim + enc.act_dim);
            for i in 0..target.num_steps() {
                let s = &target.observations[i * od..(i + 1) * od];
                let a = &target.actions[i * ad..(i + 1) * ad];
                sqil_index
                    .entry(row_hash(raw_bits(s, a)))
                    .or_insert_with(Vec::new)
                    .push(sqil_rows.len() / w);
                sqil_rows.extend_from_slice(s);
                sqil_rows.extend_from_slice(a);
            }
        }
        let cap = config.buffer_capacity;
        let mut model = RewardModel {
            policy_sa: Ring::new(enc.sa_in(), cap),
            non_expert: Ring::new(2 * od, cap),
            relabelled: Ring::new(od, cap),
            pending: Ring::new(2 * od + enc.act_dim, cap),
            config,
            spec: spec.clone(),
            seed,
            target: target.clone(),
            pool: pool.clone(),
            enc,
            demos,
            store,
            disc,
            prox,
            goal,
            training: Training {
                disc: disc_train,
                prox: prox_train,
            },
            opt_goal,
            rng,
            sqil_index,
            sqil_rows,
            fast: FastNets::default(),
            routed: None,
            updates: 0,
            saved_demos: Default::default(),
        };
        model.refresh_fast()?;
        Ok(model)
    }

    /// Floating-point operations the scoring path spends on one transition (a multiply-add
    /// counts 2; activations are not counted): what `mpg bench reward` divides by its time
    /// to report GFLOP/s. `d` once, every proximity net on `s` and `s'`.
    pub fn score_flops(&self) -> u64 {
        let d = self.fast.disc.as_ref().map_or(0, FastDisc::flops);
        let p = match (&self.fast.prox, self.config.method) {
            (Some(p), _) => 2 * p.flops(),
            (None, Method::GoalPro) => self.fast.goal.iter().map(|g| 2 * g.flops()).sum(),
            _ => 0,
        };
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
        self.store.num_params()
    }

    /// Task ids known to the discriminator (target first).
    pub fn tasks(&self) -> &[String] {
        &self.demos.tasks
    }

    /// Rebuild the scoring copies after the weights changed; re-encodes the target demos
    /// (the only LSTM run scoring depends on).
    pub(crate) fn refresh_fast(&mut self) -> Result<()> {
        self.refresh_fast_parts(true, true)
    }

    /// Refresh the scoring copy of the discriminator (which re-encodes the target demos
    /// with the LSTM) and/or of the proximity nets: after a phase that trained only one.
    fn refresh_fast_parts(&mut self, disc: bool, prox: bool) -> Result<()> {
        if disc {
            self.routed = None;
            self.fast.disc = match &self.disc {
                Some(d) => {
                    let k = self.demos.task_demos[0].len().min(self.config.score_demos);
                    // The hand-written LSTM forward (held equal to candle's by the gradient
                    // tests) rather than candle's: this runs after every update.
                    let (emb, k) = match &d.encoder {
                        Some(e) => {
                            let (l, w) = (self.config.demo_len, self.enc.sa_in());
                            let mut x = Vec::with_capacity(k * l * w);
                            for &i in &self.demos.task_demos[0][..k] {
                                x.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
                            }
                            let mut params = Vec::with_capacity(3 * e.layers.len());
                            for layer in &e.layers {
                                for t in [&layer.w_ih, &layer.w_hh, &layer.b] {
                                    params.push(to_vec(t)?);
                                }
                            }
                            let shape = grad::LstmShape {
                                input: w,
                                hidden: self.config.lstm_hidden,
                                layers: e.layers.len(),
                            };
                            let mut tape = grad::LstmTape::default();
                            let emb = grad::lstm_forward(&shape, &params, &x, k, l, &mut tape)?;
                            (emb.to_vec(), k)
                        }
                        None => (Vec::new(), 1),
                    };
                    Some(FastDisc::new(d, &emb, k)?)
                }
                None => None,
            };
        }
        if prox {
            self.fast.prox = match &self.prox {
                Some(p) => Some(FastMlp::from_mlp(&p.mlp)?),
                None => None,
            };
            self.fast.goal = self
                .goal
                .iter()
                .map(|g| FastMlp::from_mlp(&g.mlp))
                .collect::<Result<_>>()?;
        }
        Ok(())
    }

    /// Run `f` with the training state holding the current weights, then write the trained
    /// weights back into the candle parameters (also when `f` fails, so the model never
    /// keeps a half-synchronised copy).
    fn with_training<R>(
        &mut self,
        f: impl FnOnce(&mut Self, &mut Training) -> Result<R>,
    ) -> Result<R> {
        let mut tr = std::mem::take(&mut self.training);
        if let Err(e) = tr.load() {
            // Nothing trained: the candle weights are still the right ones.
            self.training = tr;
            return Err(e);
        }
        let out = crate::grad::flush_subnormals(|| f(self, &mut tr));
        let stored = tr.store();
        self.training = tr;
        let r = out?;
        stored?;
        Ok(r)
    }

    /// `(K, demo_len, sa_in)` for the demos `idx`.
    fn demo_tensor(&self, idx: &[usize]) -> Result<Tensor> {
        let (l, w) = (self.config.demo_len, self.enc.sa_in());
        let mut data = Vec::with_capacity(idx.len() * l * w);
        for &i in idx {
            data.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
        }
        Ok(Tensor::from_vec(data, (idx.len(), l, w), &Device::Cpu)?)
    }

    /// Train on the demos alone before any policy data: the discriminator on same-task
    /// positives and other-task negatives, the proximity with the target demos as expert
    /// states and the pool's transitions as non-expert ones (appendix C), GoalPro's ensemble
    /// on its labels. DVD is trained only here (the paper uses 200 steps), then frozen.
    ///
    /// `progress(step, steps)` is called after every step.
    pub fn pretrain(
        &mut self,
        steps: usize,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Stats> {
        let t0 = Instant::now();
        let mut acc = StepAcc::default();
        let mut st = Stats {
            steps,
            ..Default::default()
        };
        if self.config.method == Method::Sqil {
            st.seconds = t0.elapsed().as_secs_f64();
            return Ok(st);
        }
        let (mut disc_steps, mut prox_steps) = (0, 0);
        let (mut disc_s, mut prox_s) = (0.0, 0.0);
        self.with_training(|me, tr| {
            for i in 0..steps {
                let t = Instant::now();
                if me.disc_step(tr.disc.as_mut(), &mut acc)? {
                    disc_steps += 1;
                }
                let t1 = Instant::now();
                if me.prox_step(tr.prox.as_mut(), &mut acc, true)? {
                    prox_steps += 1;
                }
                disc_s += (t1 - t).as_secs_f64();
                prox_s += t1.elapsed().as_secs_f64();
                progress(i + 1, steps);
            }
            Ok(())
        })?;
        st.disc_steps = disc_steps;
        st.prox_steps = prox_steps;
        st.disc_seconds = disc_s;
        st.prox_seconds = prox_s;
        self.refresh_fast()?;
        self.finish(st, acc, t0)
    }

    fn finish(&self, mut st: Stats, acc: StepAcc, t0: Instant) -> Result<Stats> {
        st.disc_loss = acc.disc_loss.mean();
        st.disc_penalty = acc.disc_penalty.mean();
        st.disc_accuracy = acc.disc_acc.mean();
        st.disc_accuracy_other_task = acc.acc_other.mean();
        st.disc_accuracy_policy = acc.acc_policy.mean();
        st.prox_loss = acc.prox_loss.mean();
        st.expert_states = self.expert_count();
        st.policy_transitions = self.policy_sa.len();
        st.seconds = t0.elapsed().as_secs_f64();
        Ok(st)
    }

    fn expert_count(&self) -> usize {
        self.demos.target_states.len() / self.enc.obs_dim + self.relabelled.len()
    }

    /// Add policy transitions (flat row-major batches: `obs`, `next_obs` are
    /// `rows × obs_dim`, `actions` `rows × act_dim`, `dones` one 0/1 per row) to the
    /// discriminator's negatives and to the queue the next [`RewardModel::update`] relabels
    /// into the proximity's buffers. `next_obs` must be the true next observation (the final
    /// one at an episode end, not the reset); `dones` are validated but do not change the
    /// data, since the proximity constraint holds across the last step too.
    pub fn observe(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        dones: &[f32],
    ) -> Result<()> {
        let n = self.enc.validate(obs, actions, next_obs, dones)?;
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let mut sa = vec![0.0; self.enc.sa_in()];
        let mut raw = vec![0.0; 2 * od + ad];
        for i in 0..n {
            let (s, a, s2) = (
                &obs[i * od..(i + 1) * od],
                &actions[i * ad..(i + 1) * ad],
                &next_obs[i * od..(i + 1) * od],
            );
            self.enc.sa(s, a, &mut sa);
            self.policy_sa.push(&sa);
            raw[..od].copy_from_slice(s);
            raw[od..od + ad].copy_from_slice(a);
            raw[od + ad..].copy_from_slice(s2);
            self.pending.push(&raw);
        }
        Ok(())
    }

    /// Online training, Algorithm 1's reward part: `steps` discriminator steps (Eq. 1, with
    /// the observed policy samples as negatives), then relabelling of the newly observed
    /// states (`d(s,a) > c_thresh` → expert), then `steps` proximity steps (Eq. 3). DVD and
    /// SQIL do not train online; their stats say so with zero steps.
    pub fn update(&mut self, steps: usize) -> Result<UpdateStats> {
        let t0 = Instant::now();
        let mut acc = StepAcc::default();
        let mut st = Stats {
            steps,
            ..Default::default()
        };
        let m = self.config.method;
        if m.trains_online() && m.has_discriminator() {
            let t = Instant::now();
            let mut n = 0;
            self.with_training(|me, tr| {
                for _ in 0..steps {
                    if me.disc_step(tr.disc.as_mut(), &mut acc)? {
                        n += 1;
                    }
                }
                Ok(())
            })?;
            st.disc_steps = n;
            self.refresh_fast_parts(true, false)?;
            st.disc_seconds = t.elapsed().as_secs_f64();
        }
        st.relabelled = self.route_pending()?;
        if m.trains_online() {
            let t = Instant::now();
            let mut n = 0;
            self.with_training(|me, tr| {
                for _ in 0..steps {
                    if me.prox_step(tr.prox.as_mut(), &mut acc, false)? {
                        n += 1;
                    }
                }
                Ok(())
            })?;
            st.prox_steps = n;
            self.refresh_fast_parts(false, true)?;
            st.prox_seconds = t.elapsed().as_secs_f64();
        }
        self.updates += 1;
        self.finish(st, acc, t0)
    }

    /// Move the pending transitions into the proximity's buffers, relabelling with the
    /// current discriminator where the method does.
    fn route_pending(&mut self) -> Result<usize> {
        let m = self.config.method;
        let n = self.pending.len();
        if n == 0 {
            return Ok(0);
        }
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let relabel = m.has_proximity() && m.has_discriminator();
        let mut d = vec![0.0; n];
        let scored = relabel && self.fast.disc.is_some();
        if relabel && let Some(fd) = &self.fast.disc {
            let mut sa = vec![0.0; n * self.enc.sa_in()];
            let w = self.enc.sa_in();
            for i in 0..n {
                let r = self.pending.row(i);
                self.enc
                    .sa(&r[..od], &r[od..od + ad], &mut sa[i * w..(i + 1) * w]);
            }
            // Spread over the cores (a rollout's 2 048 rows on one thread were 6% of a
            // training iteration), in the blocks `score` uses, so that its reuse of these
            // outputs gives the bits it would compute itself.
            let chunk = score_chunk(n);
            sa.par_chunks(chunk * w)
                .zip(d.par_chunks_mut(chunk))
                .for_each_init(Scratch::default, |s, (sa_c, d_c)| {
                    fd.forward(sa_c, d_c.len(), s, d_c)
                });
        }
        let mut count = 0;
        let mut s = vec![0.0; od];
        let mut tr = vec![0.0; 2 * od];
        for (i, &di) in d.iter().enumerate() {
            let r = self.pending.row(i);
            self.enc.obs(&r[..od], &mut s);
            if relabel && di > self.config.c_thresh {
                self.relabelled.push(&s);
                count += 1;
            } else {
                tr[..od].copy_from_slice(&s);
                self.enc.obs(&r[od + ad..], &mut tr[od..]);
                self.non_expert.push(&tr);
            }
        }
        let rows = std::mem::replace(
            &mut self.pending,
            Ring::new(2 * od + ad, self.config.buffer_capacity),
        );
        self.routed = scored.then_some(RoutedDisc { rows, d });
        Ok(count)
    }

    /// One discriminator step; `false` if the method has none or there are no negatives.
    fn disc_step(&mut self, dt: Option<&mut DiscTrain>, acc: &mut StepAcc) -> Result<bool> {
        let m = self.config.method;
        let Some(dt) = dt else {
            return Ok(false);
        };
        let b = self.config.batch_size;
        let w = self.enc.sa_in();
        let nt = self.demos.num_tasks();
        let use_policy = !self.policy_sa.is_empty() && m != Method::Dvd;
        let other_tasks = nt > 1;
        if !use_policy && !other_tasks {
            return Ok(false);
        }
        let pf = if !other_tasks {
            1.0
        } else if use_policy {
            self.config.policy_negative_fraction
        } else {
            0.0
        };
        let mut sa = Vec::with_capacity(b * w);
        let mut labels = Vec::with_capacity(b);
        // 0: other-task negative, 1: policy negative, 2: positive.
        let mut kinds = Vec::with_capacity(b);
        let mut demo_rows = Vec::with_capacity(b);
        let mut idx = Vec::new();
        if m.conditioned() {
            let k = self
                .config
                .demos_per_step
                .min(self.demos.demo_task.len())
                .max(1);
            let on_target = use_policy && self.config.policy_negatives_on_target;
            // With policy negatives on the target, slot 0 is always a target demo (task 0).
            let off = if on_target {
                0
            } else {
                self.rng.random_range(0..nt)
            };
            for j in 0..k {
                // Balanced over tasks: demo j conditions on task (off + j) mod nt.
                let t = (off + j) % nt;
                let ds = &self.demos.task_demos[t];
                idx.push(ds[self.rng.random_range(0..ds.len())]);
            }
            for r in 0..b {
                let j = r % k;
                let t = self.demos.demo_task[idx[j]];
                self.fill_row(t, r, b, pf, &mut sa, &mut labels, &mut kinds);
                let policy_row = kinds.last() == Some(&1);
                demo_rows.push(if on_target && policy_row { 0 } else { j as u32 });
            }
        } else {
            for r in 0..b {
                demo_rows.push(0);
                self.fill_row(0, r, b, pf, &mut sa, &mut labels, &mut kinds);
            }
        }
        let (l, w_sa) = (self.config.demo_len, self.enc.sa_in());
        let mut seqs = Vec::with_capacity(idx.len() * l * w_sa);
        for &i in &idx {
            seqs.extend_from_slice(&self.demos.seqs[i * l * w_sa..(i + 1) * l * w_sa]);
        }
        dt.flat.zero_grads();
        let batch = grad::DiscBatch {
            demos: &seqs,
            num_demos: idx.len().max(1),
            demo_len: l,
            demo_idx: &demo_rows,
            sa: &sa,
            labels: &labels,
        };
        let lv = grad::disc_grads(
            &dt.shape,
            &dt.flat.params,
            &batch,
            &mut dt.ws,
            &mut dt.flat.grads,
        )?;
        if !lv.is_finite() {
            return Err(RewardError::InvalidValue(format!(
                "discriminator loss is {lv}: training diverged"
            )));
        }
        let coef = self.config.grad_penalty_weight();
        if coef > 0.0 && b >= 2 {
            // Row r < b/2 is a positive and row r + b/2 its negative (`fill_row`); each
            // interpolate keeps the positive's conditioning demo.
            let half = b / 2;
            let e_w = dt.shape.lstm.map_or(0, |l| l.hidden);
            let emb = dt.ws.demo_embeddings();
            let (mut x_hat, mut e_hat) = (Vec::with_capacity(half * w), Vec::new());
            for r in 0..half {
                let t: f32 = self.rng.random();
                let (pos, neg) = (
                    &sa[r * w..(r + 1) * w],
                    &sa[(r + half) * w..(r + half + 1) * w],
                );
                x_hat.extend(pos.iter().zip(neg).map(|(&p, &q)| t * p + (1.0 - t) * q));
                if e_w > 0 {
                    let j = demo_rows[r] as usize;
                    e_hat.extend_from_slice(&emb[j * e_w..(j + 1) * e_w]);
                }
            }
            let gp = grad::disc_grad_penalty(
                &dt.shape,
                &dt.flat.params,
                &x_hat,
                &e_hat,
                coef,
                &mut dt.penalty,
                &mut dt.flat.grads,
            )?;
            if !gp.is_finite() {
                return Err(RewardError::InvalidValue(format!(
                    "discriminator gradient penalty is {gp}: training diverged"
                )));
            }
            acc.disc_penalty.add(gp as f32);
        }
        dt.flat.step()?;
        let lv = lv as f32;
        let zv = &dt.ws.logits;
        acc.disc_loss.add(lv);
        acc.disc_acc.add(accuracy(zv, &labels));
        for (kind, a) in [(0u8, &mut acc.acc_other), (1u8, &mut acc.acc_policy)] {
            let (zs, ys): (Vec<f32>, Vec<f32>) = zv
                .iter()
                .zip(&labels)
                .zip(&kinds)
                .filter(|(_, k)| **k == kind)
                .map(|((z, y), _)| (*z, *y))
                .unzip();
            if !zs.is_empty() {
                a.add(accuracy(&zs, &ys));
            }
        }
        Ok(true)
    }

    /// Row `r` of a batch of `b` conditioned on task `t`: the first half positives (an
    /// (s, a) of task `t`), the second half negatives (a policy sample with probability
    /// `pf`, else an (s, a) of another task).
    #[allow(clippy::too_many_arguments)]
    fn fill_row(
        &mut self,
        t: usize,
        r: usize,
        b: usize,
        pf: f32,
        sa: &mut Vec<f32>,
        labels: &mut Vec<f32>,
        kinds: &mut Vec<u8>,
    ) {
        let w = self.enc.sa_in();
        let nt = self.demos.num_tasks();
        let rng = &mut self.rng;
        if r < b / 2 {
            let (_, row) = sample_row(&self.demos.task_sa[t], w, rng);
            sa.extend_from_slice(row);
            labels.push(1.0);
            kinds.push(2);
        } else if rng.random::<f32>() < pf {
            let i = self.policy_sa.sample(rng);
            sa.extend_from_slice(self.policy_sa.row(i));
            labels.push(0.0);
            kinds.push(1);
        } else {
            let mut o = rng.random_range(0..nt - 1);
            if o >= t {
                o += 1;
            }
            let (_, row) = sample_row(&self.demos.task_sa[o], w, rng);
            sa.extend_from_slice(row);
            labels.push(0.0);
            kinds.push(0);
        }
    }

    /// One proximity step (or one step of every GoalPro member); `false` when there is
    /// nothing to train on.
    fn prox_step(
        &mut self,
        pt: Option<&mut ProxTrain>,
        acc: &mut StepAcc,
        pretraining: bool,
    ) -> Result<bool> {
        if self.config.method == Method::GoalPro {
            return self.goal_step(acc);
        }
        let Some(pt) = pt else {
            return Ok(false);
        };
        let (b, od) = (self.config.batch_size, self.enc.obs_dim);
        let from_policy = !pretraining && !self.non_expert.is_empty();
        if !from_policy && self.demos.pool_s.is_empty() {
            return Ok(false);
        }
        let rng = &mut self.rng;
        let pick = |rng: &mut ChaCha8Rng, s: &mut Vec<f32>, next: &mut Vec<f32>| {
            if from_policy {
                let r = self.non_expert.row(self.non_expert.sample(rng));
                s.extend_from_slice(&r[..od]);
                next.extend_from_slice(&r[od..]);
            } else {
                let (i, row) = sample_row(&self.demos.pool_s, od, rng);
                s.extend_from_slice(row);
                next.extend_from_slice(&self.demos.pool_next[i * od..(i + 1) * od]);
            }
        };
        let (mut s_max, mut unused) = (Vec::with_capacity(b * od), Vec::with_capacity(b * od));
        let (mut s_c, mut n_c) = (Vec::with_capacity(b * od), Vec::with_capacity(b * od));
        for _ in 0..b {
            pick(rng, &mut s_max, &mut unused);
            pick(rng, &mut s_c, &mut n_c);
        }
        let n_target = self.demos.target_states.len() / od;
        let n_exp = n_target + self.relabelled.len();
        let mut s_e = Vec::with_capacity(b * od);
        for _ in 0..b {
            let i = rng.random_range(0..n_exp);
            if i < n_target {
                s_e.extend_from_slice(&self.demos.target_states[i * od..(i + 1) * od]);
            } else {
                s_e.extend_from_slice(self.relabelled.row(i - n_target));
            }
        }
        let x = &mut pt.x;
        x.clear();
        x.extend_from_slice(&s_max);
        x.extend_from_slice(&s_c);
        x.extend_from_slice(&n_c);
        x.extend_from_slice(&s_e);
        let c = &self.config;
        pt.flat.zero_grads();
        let lv = grad::prox_grads(
            &pt.sizes,
            &pt.flat.params,
            x,
            grad::ProxGroups {
                max: b,
                pairs: b,
                expert: b,
            },
            (c.alpha, c.beta, c.zeta, c.expert_slack * c.zeta),
            c.prox_head,
            &mut pt.ws,
            &mut pt.flat.grads,
        )? as f32;
        if !lv.is_finite() {
            return Err(RewardError::InvalidValue(format!(
                "proximity loss is {lv}: training diverged"
            )));
        }
        pt.flat.step()?;
        acc.prox_loss.add(lv);
        Ok(true)
    }

    /// GoalPro: every member regresses `γ^(T−t)` on target states and 0 on policy states
    /// (half a batch each once there are policy states), each on its own bootstrap draw.
    fn goal_step(&mut self, acc: &mut StepAcc) -> Result<bool> {
        let (b, od) = (self.config.batch_size, self.enc.obs_dim);
        let have_policy = !self.non_expert.is_empty();
        let n_exp = if have_policy { b / 2 } else { b };
        let mut total = 0.0;
        for (g, opt) in self.goal.iter().zip(self.opt_goal.iter_mut()) {
            let mut x = Vec::with_capacity(b * od);
            let mut y = Vec::with_capacity(b);
            for _ in 0..n_exp {
                let (i, row) = sample_row(&self.demos.target_states, od, &mut self.rng);
                x.extend_from_slice(row);
                y.push(self.demos.target_goal_labels[i]);
            }
            for _ in n_exp..b {
                let r = self.non_expert.row(self.non_expert.sample(&mut self.rng));
                x.extend_from_slice(&r[..od]);
            }
            y.resize(b, 0.0);
            let xt = Tensor::from_vec(x, (b, od), &Device::Cpu)?;
            let yt = Tensor::from_vec(y, b, &Device::Cpu)?;
            let loss = mse(&g.forward(&xt)?, &yt)?;
            total += loss.to_scalar::<f32>()?;
            opt.backward_step(&loss)?;
        }
        acc.prox_loss.add(total / self.goal.len().max(1) as f32);
        Ok(!self.goal.is_empty())
    }

    /// Score a batch of transitions into `out` (resized to the batch; see [`Scores`]).
    /// Inputs are flat row-major like [`RewardModel::observe`]'s; `dones` are validated but
    /// do not change the reward.
    ///
    /// Batches of 128 rows and more run on rayon's threads. Never re-runs the LSTM: the
    /// target demos' encodings are cached at every weight change.
    pub fn score(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        dones: &[f32],
        out: &mut Scores,
    ) -> Result<()> {
        let n = self.enc.validate(obs, actions, next_obs, dones)?;
        for v in [
            &mut out.reward,
            &mut out.discriminator,
            &mut out.proximity,
            &mut out.proximity_next,
        ] {
            v.clear();
            v.resize(n, 0.0);
        }
        let chunk = score_chunk(n);
        let threads = n.div_ceil(chunk).max(1);
        if out.scratch.len() < threads {
            out.scratch.resize_with(threads, Scratch::default);
        }
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let Scores {
            reward,
            discriminator,
            proximity,
            proximity_next,
            scratch,
        } = out;
        // The trainer scores the rollout it has just observed: the relabelling pass of the
        // update computed the discriminator on these very rows, with these weights.
        let routed = self
            .routed
            .as_ref()
            .filter(|c| c.matches(obs, actions, self.enc.obs_dim, self.enc.act_dim));
        if let Some(c) = routed {
            discriminator.copy_from_slice(&c.d);
        }
        let have_disc = routed.is_some();
        let job = |(i, (((r, d), p), pn)): Block<'_>, s: &mut Scratch| {
            let lo = i * chunk;
            let m = r.len();
            self.score_block(
                have_disc,
                &obs[lo * od..(lo + m) * od],
                &actions[lo * ad..(lo + m) * ad],
                &next_obs[lo * od..(lo + m) * od],
                s,
                r,
                d,
                p,
                pn,
            );
        };
        if threads == 1 {
            if let Some(s) = scratch.first_mut() {
                job(
                    (
                        0,
                        (
                            (
                                (&mut reward[..], &mut discriminator[..]),
                                &mut proximity[..],
                            ),
                            &mut proximity_next[..],
                        ),
                    ),
                    s,
                );
            }
        } else {
            reward
                .par_chunks_mut(chunk)
                .zip(discriminator.par_chunks_mut(chunk))
                .zip(proximity.par_chunks_mut(chunk))
                .zip(proximity_next.par_chunks_mut(chunk))
                .enumerate()
                .zip(scratch.par_iter_mut())
                .for_each(|(item, s)| job(item, s));
        }
        Ok(())
    }

    /// Score `m` raw rows with the fast networks; `have_disc`: `disc` holds the
    /// discriminator's outputs already.
    #[allow(clippy::too_many_arguments)]
    fn score_block(
        &self,
        have_disc: bool,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        s: &mut Scratch,
        reward: &mut [f32],
        disc: &mut [f32],
        prox: &mut [f32],
        prox_next: &mut [f32],
    ) {
        let m = reward.len();
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let method = self.config.method;
        let c = &self.config;
        if method == Method::Sqil {
            let w = od + ad;
            for i in 0..m {
                let (so, a) = (&obs[i * od..(i + 1) * od], &actions[i * ad..(i + 1) * ad]);
                let hit = self
                    .sqil_index
                    .get(&row_hash(raw_bits(so, a)))
                    .is_some_and(|rows| {
                        rows.iter().any(|&j| {
                            self.sqil_rows[j * w..(j + 1) * w]
                                .iter()
                                .zip(so.iter().chain(a))
                                .all(|(x, y)| (x + 0.0).to_bits() == (y + 0.0).to_bits())
                        })
                    });
                let v = if hit { 1.0 } else { 0.0 };
                reward[i] = v;
                disc[i] = v;
            }
            return;
        }
        if let Some(fd) = self.fast.disc.as_ref().filter(|_| !have_disc) {
            let w = self.enc.sa_in();
            grow(&mut s.sa, m * w);
            for i in 0..m {
                self.enc.sa(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &mut s.sa[i * w..(i + 1) * w],
                );
            }
            let sa = std::mem::take(&mut s.sa);
            fd.forward(&sa[..m * w], m, s, disc);
            s.sa = sa;
        }
        let nets: &[FastMlp] = match (&self.fast.prox, method) {
            (Some(p), _) => std::slice::from_ref(p),
            (None, Method::GoalPro) => &self.fast.goal,
            _ => &[],
        };
        if !nets.is_empty() {
            grow(&mut s.obs, 2 * m * od);
            for i in 0..m {
                self.enc
                    .obs(&obs[i * od..(i + 1) * od], &mut s.obs[i * od..(i + 1) * od]);
                self.enc.obs(
                    &next_obs[i * od..(i + 1) * od],
                    &mut s.obs[(m + i) * od..(m + i + 1) * od],
                );
            }
            grow(&mut s.out, 2 * m);
            grow(&mut s.ens, 2 * m * nets.len());
            let x = std::mem::take(&mut s.obs);
            for (k, net) in nets.iter().enumerate() {
                let (a, b) = (&mut s.a, &mut s.b);
                net.forward(
                    &x[..2 * m * od],
                    2 * m,
                    a,
                    b,
                    &mut s.ens[k * 2 * m..(k + 1) * 2 * m],
                );
            }
            s.obs = x;
            // GoalPro's ensemble regresses labels through a sigmoid whatever the head.
            let head = match method {
                Method::GoalPro => ProxHead::Sigmoid,
                _ => c.prox_head,
            };
            for v in s.ens[..2 * m * nets.len()].iter_mut() {
                *v = head.apply(*v);
            }
            let e = nets.len() as f32;
            for i in 0..m {
                let (mut ps, mut pn, mut pn2) = (0.0, 0.0, 0.0);
                for k in 0..nets.len() {
                    let a = s.ens[k * 2 * m + i];
                    let b = s.ens[k * 2 * m + m + i];
                    ps += a;
                    pn += b;
                    pn2 += b * b;
                }
                prox[i] = ps / e;
                prox_next[i] = pn / e;
                s.out[i] = (pn2 / e - (pn / e) * (pn / e)).max(0.0).sqrt();
            }
        }
        for i in 0..m {
            let d = disc[i];
            let dp = prox[i] - prox_next[i];
            reward[i] = match method {
                Method::Mpg | Method::NoMultitask => d + c.lambda * dp,
                Method::DiscOnly | Method::Dvd => d,
                Method::ProxOnly => c.lambda * dp,
                Method::Gail => -(1.0 - d.clamp(EPS, 1.0 - EPS)).ln(),
                Method::MtAirl => {
                    let d = d.clamp(EPS, 1.0 - EPS);
                    d.ln() - (1.0 - d).ln()
                }
                Method::GoalPro => -dp - c.goalpro_std_coef * s.out[i],
                Method::Sqil => d,
            };
        }
    }

    /// `R(s, a, s)` for every step `(s, a)` of the target demos: the reward per step of
    /// staying in that expert state, where a stationary step's shaping term vanishes (MPG's
    /// `d`, GAIL's `−ln(1 − D)`, SQIL's 1). The trainer values the absorbing state the
    /// demos end in from these (`mpg_train::Absorbing`).
    pub fn stationary_demo_rewards(&self) -> Result<Vec<f32>> {
        let t = &self.target;
        let n = t.num_steps();
        if n == 0 {
            return Err(RewardError::Data("no target demo steps".into()));
        }
        let mut out = Scores::new();
        self.score(
            &t.observations,
            &t.actions,
            &t.observations,
            &vec![0.0; n],
            &mut out,
        )?;
        Ok(out.reward)
    }

    /// The mean of [`RewardModel::stationary_demo_rewards`] (`mpg_train::Absorbing::Expert`).
    pub fn stationary_demo_reward(&self) -> Result<f32> {
        let r = self.stationary_demo_rewards()?;
        Ok((r.iter().map(|&r| r as f64).sum::<f64>() / r.len() as f64) as f32)
    }

    /// The same components as [`RewardModel::score`] computed by the autodiff library's
    /// forward (slower; it checks the fast path): `(discriminator, proximity,
    /// proximity_next)`, with zeros for components the method lacks. Not for SQIL.
    pub fn score_reference(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let n = obs.len() / self.enc.obs_dim.max(1);
        self.enc.validate(obs, actions, next_obs, &vec![0.0; n])?;
        let (od, ad, w) = (self.enc.obs_dim, self.enc.act_dim, self.enc.sa_in());
        let dev = Device::Cpu;
        let mut d = vec![0.0; n];
        if let Some(disc) = &self.disc {
            let mut sa = vec![0.0; n * w];
            for i in 0..n {
                self.enc.sa(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &mut sa[i * w..(i + 1) * w],
                );
            }
            let sa_t = Tensor::from_vec(sa, (n, w), &dev)?;
            let k = self.demos.task_demos[0].len().min(self.config.score_demos);
            let (emb, k) = if disc.encoder.is_some() {
                let idx = self.demos.task_demos[0][..k].to_vec();
                (disc.encode(&self.demo_tensor(&idx)?)?, k)
            } else {
                (None, 1)
            };
            for j in 0..k {
                let idx = Tensor::from_vec(vec![j as u32; n], n, &dev)?;
                let z = disc.logits(emb.as_ref(), &idx, &sa_t)?;
                let p = to_vec(&candle_nn::ops::sigmoid(&z)?)?;
                for (a, b) in d.iter_mut().zip(p) {
                    *a += b / k as f32;
                }
            }
        }
        let nets: Vec<&Proximity> = match (&self.prox, self.config.method) {
            (Some(p), _) => vec![p],
            (None, Method::GoalPro) => self.goal.iter().collect(),
            _ => vec![],
        };
        let (mut p, mut pn) = (vec![0.0; n], vec![0.0; n]);
        let enc = |raw: &[f32]| -> Result<Tensor> {
            let mut x = vec![0.0; n * od];
            for i in 0..n {
                self.enc
                    .obs(&raw[i * od..(i + 1) * od], &mut x[i * od..(i + 1) * od]);
            }
            Ok(Tensor::from_vec(x, (n, od), &dev)?)
        };
        let (xs, xn) = (enc(obs)?, enc(next_obs)?);
        for net in &nets {
            for (dst, x) in [(&mut p, &xs), (&mut pn, &xn)] {
                for (a, b) in dst.iter_mut().zip(to_vec(&net.forward(x)?)?) {
                    *a += b / nets.len() as f32;
                }
            }
        }
        Ok((d, p, pn))
    }

    /// Proximity `p(s)` of raw observations (`rows × obs_dim`) with the candle forward; for
    /// GoalPro the ensemble mean. An error for methods without a proximity.
    pub fn proximity(&self, obs: &[f32]) -> Result<Vec<f32>> {
        if self.prox.is_none() && self.goal.is_empty() {
            return Err(RewardError::InvalidConfig(format!(
                "method `{}` has no proximity function",
                self.config.method
            )));
        }
        let n = obs.len() / self.enc.obs_dim;
        let acts = vec![0.0; n * self.enc.act_dim];
        Ok(self.score_reference(obs, &acts, obs)?.1)
    }

    /// Trainable parameters by name (for checkpoints and gradient checks).
    pub(crate) fn params(&self) -> &ParamStore {
        &self.store
    }

    /// Replace every weight (from a checkpoint) and refresh the scoring copies.
    pub(crate) fn set_weights(&mut self, lookup: &crate::nn::WeightLookup<'_>) -> Result<()> {
        self.store.assign(lookup)?;
        self.refresh_fast()
    }

    /// Loss of one freshly sampled training batch of each network, for gradient checks:
    /// `(discriminator loss, proximity loss)`.
    #[cfg(test)]
    pub(crate) fn losses_for_test(&mut self) -> Result<Vec<Tensor>> {
        let mut out = Vec::new();
        let b = self.config.batch_size;
        let w = self.enc.sa_in();
        let dev = Device::Cpu;
        if let Some(disc) = &self.disc {
            let idx: Vec<usize> = (0..self.demos.demo_task.len().min(4)).collect();
            let emb = disc.encode(&self.demo_tensor(&idx)?)?;
            let rows: Vec<u32> = (0..b).map(|r| (r % idx.len()) as u32).collect();
            let mut sa = Vec::new();
            let mut y = Vec::new();
            for r in 0..b {
                let t = r % self.demos.num_tasks();
                let (_, row) = sample_row(&self.demos.task_sa[t], w, &mut self.rng);
                sa.extend_from_slice(row);
                y.push((r % 2) as f32);
            }
            let z = disc.logits(
                emb.as_ref(),
                &Tensor::from_vec(rows, b, &dev)?,
                &Tensor::from_vec(sa, (b, w), &dev)?,
            )?;
            out.push(crate::nn::bce_with_logits(
                &z,
                &Tensor::from_vec(y, b, &dev)?,
            )?);
        }
        if let Some(p) = &self.prox {
            let od = self.enc.obs_dim;
            let x = Tensor::from_vec(self.demos.target_states[..4 * od].to_vec(), (4, od), &dev)?;
            let v = p.forward(&x)?;
            let n = |i| v.narrow(0, i, 1);
            out.push(crate::nn::proximity_loss(
                &n(0)?,
                &n(1)?,
                &n(2)?,
                &n(3)?,
                (100.0, 5.0, 1e-3, 0.0),
            )?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpg_envs::EnvOptions;
    use mpg_envs::dataset::{GenerateConfig, generate};

    fn _assert_send_sync() {
        fn f<T: Send + Sync>() {}
        f::<RewardModel>();
    }

    fn demos(id: &str, n: usize, seed: u64) -> Dataset {
        let cfg = GenerateConfig {
            episodes: n,
            seed,
            ..Default::default()
        };
        generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
    }

    pub(crate) fn grid_model(method: Method) -> RewardModel {
        let target = demos("MPG-GridCorners-BottomLeft-v0", 3, 0);
        let mut pool = demos("MPG-GridCorners-TopRight-v0", 4, 10);
        pool.extend(&demos("MPG-GridCorners-TopLeft-v0", 4, 20))
            .unwrap();
        let spec =
            mpg_envs::registry::spec("MPG-GridCorners-BottomLeft-v0", &EnvOptions::default())
                .unwrap();
        let config = RewardConfig {
            method,
            hidden: 24,
            lstm_hidden: 12,
            demo_len: 6,
            batch_size: 16,
            demos_per_step: 3,
            ..Default::default()
        };
        RewardModel::new(config, &spec, &target, &pool, 3).unwrap()
    }

    #[test]
    fn the_gradient_penalty_is_trained_down_and_reported() {
        for method in [Method::Mpg, Method::Gail] {
            let mut off = grid_model(method);
            off.config.grad_penalty = Some(0.0);
            assert_eq!(off.pretrain(5, &mut |_, _| {}).unwrap().disc_penalty, None);
            let mut m = grid_model(method);
            m.config.grad_penalty = Some(10.0);
            let first = m
                .pretrain(20, &mut |_, _| {})
                .unwrap()
                .disc_penalty
                .unwrap();
            m.pretrain(400, &mut |_, _| {}).unwrap();
            let last = m
                .pretrain(20, &mut |_, _| {})
                .unwrap()
                .disc_penalty
                .unwrap();
            assert!(first.is_finite() && last.is_finite() && last >= 0.0);
            assert!(last < first, "{method}: penalty {first} -> {last}");
        }
    }

    fn random_batch(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut o, mut a, mut n2) = (vec![], vec![], vec![]);
        for _ in 0..n {
            let (x, y) = (rng.random_range(1..=6), rng.random_range(1..=6));
            let act = rng.random_range(0..4usize);
            let (x2, y2) = mpg_envs::grid::GridCorners::transition(x, y, act);
            o.extend([x as f32, y as f32, rng.random_range(0..4) as f32]);
            a.push(act as f32);
            n2.extend([x2 as f32, y2 as f32, act as f32]);
        }
        (o, a, n2, vec![0.0; n])
    }

    #[test]
    fn every_parameter_receives_gradient() {
        for m in [Method::Mpg, Method::Gail] {
            let mut model = grid_model(m);
            let losses = model.losses_for_test().unwrap();
            let mut seen = std::collections::HashSet::new();
            for loss in losses {
                let grads = loss.backward().unwrap();
                for (name, var) in model.params().named() {
                    if let Some(g) = grads.get(var.as_tensor()) {
                        let norm = g
                            .sqr()
                            .unwrap()
                            .sum_all()
                            .unwrap()
                            .to_scalar::<f32>()
                            .unwrap();
                        if norm > 0.0 {
                            seen.insert(name.to_string());
                        }
                    }
                }
            }
            for (name, _) in model.params().named() {
                assert!(seen.contains(name), "{m}: `{name}` got no gradient");
            }
        }
    }

    #[test]
    fn scoring_the_routed_rows_reuses_their_discriminator_bit_for_bit() {
        let (o, a, n2, d) = random_batch(300, 2);
        let mut model = grid_model(Method::Mpg);
        model.pretrain(3, &mut |_, _| {}).unwrap();
        model.observe(&o, &a, &n2, &d).unwrap();
        model.update(2).unwrap();
        let routed = model.routed.as_ref().unwrap();
        assert!(routed.matches(&o, &a, 3, 1));
        let mut a2 = a.clone();
        a2[299] = (a2[299] + 1.0) % 4.0;
        assert!(!routed.matches(&o, &a2, 3, 1), "one action differs");
        let mut cached = Scores::new();
        model.score(&o, &a, &n2, &d, &mut cached).unwrap();
        model.routed = None;
        let mut fresh = Scores::new();
        model.score(&o, &a, &n2, &d, &mut fresh).unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&cached.discriminator), bits(&fresh.discriminator));
        assert_eq!(bits(&cached.reward), bits(&fresh.reward));
        // A new discriminator invalidates them.
        model.observe(&o, &a, &n2, &d).unwrap();
        model.refresh_fast().unwrap();
        assert!(model.routed.is_none());
    }

    #[test]
    fn fast_forward_equals_candle_forward() {
        let (o, a, n2, d) = random_batch(300, 1);
        for m in Method::ALL {
            if m == Method::Sqil {
                continue;
            }
            let mut model = grid_model(m);
            model.pretrain(3, &mut |_, _| {}).unwrap();
            model.observe(&o, &a, &n2, &d).unwrap();
            model.update(2).unwrap();
            let mut s = Scores::new();
            model.score(&o, &a, &n2, &d, &mut s).unwrap();
            let (rd, rp, rpn) = model.score_reference(&o, &a, &n2).unwrap();
            for i in 0..d.len() {
                assert!((s.discriminator[i] - rd[i]).abs() < 1e-5, "{m} d[{i}]");
                assert!((s.proximity[i] - rp[i]).abs() < 1e-5, "{m} p[{i}]");
                assert!((s.proximity_next[i] - rpn[i]).abs() < 1e-5, "{m} p'[{i}]");
            }
            // Large batches take the parallel path: same numbers.
            let (o2, a2, n22, d2) = random_batch(2500, 2);
            model.score(&o2, &a2, &n22, &d2, &mut s).unwrap();
            let r = s.reward.clone();
            let mut one = Scores::new();
            for i in [0usize, 1023, 1024, 2499] {
                model
                    .score(
                        &o2[i * 3..i * 3 + 3],
                        &a2[i..i + 1],
                        &n22[i * 3..i * 3 + 3],
                        &d2[i..i + 1],
                        &mut one,
                    )
                    .unwrap();
                assert!((one.reward[0] - r[i]).abs() < 1e-4, "{m} row {i}");
            }
        }
    }

    #[test]
    fn rewards_combine_components() {
        let (o, a, n2, d) = random_batch(50, 4);
        let model = grid_model(Method::Mpg);
        let mut s = Scores::new();
        model.score(&o, &a, &n2, &d, &mut s).unwrap();
        for i in 0..50 {
            let want = s.discriminator[i] + 100.0 * (s.proximity[i] - s.proximity_next[i]);
            assert!((s.reward[i] - want).abs() < 1e-4);
        }
        let gail = grid_model(Method::Gail);
        gail.score(&o, &a, &n2, &d, &mut s).unwrap();
        assert!(s.proximity.iter().all(|&p| p == 0.0));
        assert!((s.reward[0] + (1.0 - s.discriminator[0]).ln()).abs() < 1e-4);
    }

    /// The model's scores of its own target demos' transitions.
    fn score_demos(model: &RewardModel) -> Scores {
        let t = &model.target;
        let mut s = Scores::new();
        let n = t.num_steps();
        model
            .score(
                &t.observations,
                &t.actions,
                &t.next_observations,
                &vec![0.0; n],
                &mut s,
            )
            .unwrap();
        s
    }

    #[test]
    fn sqil_labels_demo_transitions() {
        let model = grid_model(Method::Sqil);
        let mut s = score_demos(&model);
        assert!(s.reward.iter().all(|&r| r == 1.0));
        let (o, a, n2, d) = random_batch(40, 5);
        model.score(&o, &a, &n2, &d, &mut s).unwrap();
        assert!(s.reward.contains(&0.0));
    }

    #[test]
    fn the_stationary_demo_reward_is_the_discriminator_part_on_the_demos() {
        for method in [Method::Mpg, Method::Gail, Method::ProxOnly, Method::Sqil] {
            let mut model = grid_model(method);
            model.pretrain(30, &mut |_, _| {}).unwrap();
            let n = model.target.num_steps();
            let s = score_demos(&model);
            // What a demo step earns without its shaping term.
            let part = |d: f32| match method {
                Method::Mpg | Method::Sqil => d,
                Method::Gail => -(1.0 - d.clamp(EPS, 1.0 - EPS)).ln(),
                _ => 0.0,
            };
            let want = s.discriminator.iter().map(|&d| part(d) as f64).sum::<f64>() / n as f64;
            let got = model.stationary_demo_reward().unwrap() as f64;
            assert!((got - want).abs() < 1e-5, "{method:?}: {got} vs {want}");
            let each = model.stationary_demo_rewards().unwrap();
            assert_eq!(each.len(), n);
            for (r, &d) in each.iter().zip(&s.discriminator) {
                assert!((r - part(d)).abs() < 1e-5, "{method:?}: {r} vs {}", part(d));
            }
            if method == Method::Mpg {
                // Not a constant: the trained discriminator puts the demos above a coin.
                assert!(got > 0.5 && got < 1.0, "{got}");
            }
        }
    }

    #[test]
    fn malformed_datasets_are_errors() {
        let mut target = demos("MPG-GridCorners-BottomLeft-v0", 2, 0);
        let spec =
            mpg_envs::registry::spec("MPG-GridCorners-BottomLeft-v0", &EnvOptions::default())
                .unwrap();
        target.episode_lengths[1] += 5;
        let e = RewardModel::new(
            RewardConfig::default(),
            &spec,
            &target,
            &Dataset::default(),
            0,
        )
        .unwrap_err();
        assert!(matches!(e, RewardError::Data(_)), "{e}");
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let mut model = grid_model(Method::Mpg);
        let mut s = Scores::new();
        let e = model
            .score(&[1.0; 5], &[0.0], &[1.0; 3], &[0.0], &mut s)
            .unwrap_err();
        assert!(matches!(e, RewardError::Shape { .. }), "{e}");
        let e = model
            .score(&[1.0, f32::NAN, 0.0], &[0.0], &[1.0; 3], &[0.0], &mut s)
            .unwrap_err();
        assert!(e.to_string().contains("obs[1]"), "{e}");
        let e = model
            .observe(&[1.0; 3], &[4.0], &[1.0; 3], &[0.0])
            .unwrap_err();
        assert!(e.to_string().contains("discrete"), "{e}");
        let e = model
            .observe(&[1.0; 3], &[0.0], &[1.0; 3], &[f32::INFINITY])
            .unwrap_err();
        assert!(matches!(e, RewardError::InvalidValue(_)));
        // An empty batch is fine.
        model.score(&[], &[], &[], &[], &mut s).unwrap();
        assert!(s.is_empty());
    }
}
