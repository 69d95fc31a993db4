//! What every demo-conditioned method shares: the policy `π(a | s, e(τ))` over an embedding
//! of a demonstration from a pluggable encoder ([`DemoEncoder`]), and the protocol that
//! trains it (`train_with`): behaviour cloning on the multi-task pool balanced over its
//! tasks (each task's demos condition the cloning of that task's actions), fine-tuning on
//! the target demos, then conditioning on them. DemoConditioned-BC ([`crate::democond`]) and
//! Transformer-BC ([`crate::transformer_bc`]) differ only in the encoder.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use mpg_envs::dataset::Dataset;
use mpg_envs::{EnvSpec, Policy};
use mpg_nn::{Act, Adam, Dense, Tape};

use crate::bc::BcStats;
use crate::error::{Result, TrainError};
use crate::policy::ActionKind;

/// What every demo-conditioned method trains by, whatever its encoder.
#[derive(Debug, Clone)]
pub(crate) struct Protocol {
    /// The method's name, for errors.
    pub name: &'static str,
    pub pool_steps: usize,
    pub finetune_steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub demo_len: usize,
    pub hidden: Vec<usize>,
    /// Mixed into the seed, so that two methods trained with one seed draw differently.
    pub seed_salt: u64,
    /// What the fine-tuning samples.
    pub finetune_on: crate::democond::FinetuneOn,
    /// How observations are scaled.
    pub input_scale: crate::democond::InputScale,
    /// With `input_scale: demos`, the floor of the standard deviation (observation units).
    pub std_floor: f64,
}

/// A demo encoder: `demo_len` rows of `(z-scored s, a)` (one-hot `a` for a discrete action)
/// to one embedding, with its backward. Its parameters are buffers of the policy's own list
/// (the encoder's first), so that one Adam steps them all.
pub trait DemoEncoder: Clone + Send {
    /// What a forward keeps for the backward.
    type Tape: Default + Send;
    /// Width of the embedding.
    fn embed_dim(&self) -> usize;
    /// Initial parameter buffers.
    fn init(&self, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>>;
    /// The embedding of one demo's `steps` rows.
    fn forward(
        &self,
        params: &[Vec<f32>],
        rows: &[f32],
        steps: usize,
        tape: &mut Self::Tape,
    ) -> Result<Vec<f32>>;
    /// Add the gradients of the last forward's parameters, given the embedding's, into
    /// `grads` (laid out as the parameters).
    fn backward(
        &self,
        params: &[Vec<f32>],
        tape: &mut Self::Tape,
        d_emb: &[f32],
        grads: &mut [Vec<f32>],
    ) -> Result<()>;
}

/// The episodes of one task: `(first step, length)` into a dataset.
type Spans = Vec<(usize, usize)>;

/// Training data: a dataset's episodes grouped by task.
struct Tasks<'a> {
    data: &'a Dataset,
    spans: Vec<Spans>,
}

impl<'a> Tasks<'a> {
    fn new(data: &'a Dataset) -> Self {
        let mut spans: Vec<Spans> = vec![Vec::new(); data.tasks.len().max(1)];
        for i in 0..data.num_episodes() {
            let ep = data.episode(i);
            let (s, l) = (
                data.episode_starts[i] as usize,
                data.episode_lengths[i] as usize,
            );
            if l > 0 && ep.task < spans.len() {
                spans[ep.task].push((s, l));
            }
        }
        spans.retain(|s| !s.is_empty());
        Tasks { data, spans }
    }
}

/// A policy conditioned on a demo embedding from the encoder `E`, and what it needs at
/// inference.
pub struct Conditioned<E: DemoEncoder> {
    pub(crate) kind: ActionKind,
    pub(crate) obs_dim: usize,
    pub(crate) mean: Vec<f32>,
    pub(crate) inv_std: Vec<f32>,
    pub(crate) encoder: E,
    pub(crate) pol_sizes: Vec<usize>,
    /// Encoder buffers then policy buffers.
    pub(crate) params: Vec<Vec<f32>>,
    pub(crate) n_enc: usize,
    /// The conditioning embedding used by [`Policy::act`].
    pub(crate) embedding: Vec<f32>,
    enc_tape: E::Tape,
    tape: Tape,
    x: Vec<f32>,
}

impl<E: DemoEncoder> Clone for Conditioned<E> {
    /// The same trained policy with scratch buffers of its own (one per thread).
    fn clone(&self) -> Self {
        Conditioned {
            kind: self.kind.clone(),
            obs_dim: self.obs_dim,
            mean: self.mean.clone(),
            inv_std: self.inv_std.clone(),
            encoder: self.encoder.clone(),
            pol_sizes: self.pol_sizes.clone(),
            params: self.params.clone(),
            n_enc: self.n_enc,
            embedding: self.embedding.clone(),
            enc_tape: E::Tape::default(),
            tape: Tape::default(),
            x: Vec::new(),
        }
    }
}

/// Uniform weights and biases in `±scale / √inp`.
pub(crate) fn init_layer(
    rng: &mut ChaCha8Rng,
    inp: usize,
    out: usize,
    scale: f32,
) -> [Vec<f32>; 2] {
    let b = scale / (inp as f32).sqrt();
    [
        (0..inp * out).map(|_| rng.random_range(-b..=b)).collect(),
        (0..out).map(|_| rng.random_range(-b..=b)).collect(),
    ]
}

/// The policy's layer widths: observation and embedding in, the action head out.
pub(crate) fn policy_sizes(od: usize, embed: usize, hidden: &[usize], head: usize) -> Vec<usize> {
    let mut sizes = vec![od + embed];
    sizes.extend(hidden);
    sizes.push(head);
    sizes
}

fn acts(sizes: &[usize], hidden: Act, out: Act) -> Vec<Act> {
    let l = sizes.len() - 1;
    (0..l)
        .map(|i| if i + 1 < l { hidden } else { out })
        .collect()
}

impl<E: DemoEncoder> Conditioned<E> {
    /// A fresh policy: the encoder `encoder(input width)`, initial weights from `rng`.
    pub(crate) fn new(
        spec: &EnvSpec,
        encoder: impl FnOnce(usize) -> E,
        hidden: &[usize],
        stats: (Vec<f32>, Vec<f32>),
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let kind = ActionKind::from_space(&spec.action_space)?;
        let od = spec.obs_dim();
        let encoder = encoder(od + kind.head_dim());
        let embed = encoder.embed_dim();
        let pol_sizes = policy_sizes(od, embed, hidden, kind.head_dim());
        let mut params = encoder.init(rng);
        let n_enc = params.len();
        let last = pol_sizes.len() - 2;
        for (l, w) in pol_sizes.windows(2).enumerate() {
            // A small output layer starts the policy near the zero action.
            params.extend(init_layer(
                rng,
                w[0],
                w[1],
                if l == last { 0.01 } else { 1.0 },
            ));
        }
        Ok(Conditioned {
            kind,
            obs_dim: od,
            mean: stats.0,
            inv_std: stats.1,
            embedding: vec![0.0; embed],
            encoder,
            pol_sizes,
            params,
            n_enc,
            enc_tape: E::Tape::default(),
            tape: Tape::default(),
            x: Vec::new(),
        })
    }

    /// A policy from its parts (a saved one's), checked: the buffers must fit the encoder and
    /// the policy widths.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn from_parts(
        kind: ActionKind,
        mean: Vec<f32>,
        inv_std: Vec<f32>,
        encoder: E,
        hidden: &[usize],
        params: Vec<Vec<f32>>,
        embedding: Vec<f32>,
    ) -> Result<Self> {
        let od = mean.len();
        let embed = encoder.embed_dim();
        let pol_sizes = policy_sizes(od, embed, hidden, kind.head_dim());
        // The shapes a fresh encoder has, then the policy's (weight, bias) per layer.
        let enc_lens: Vec<usize> = encoder
            .init(&mut ChaCha8Rng::seed_from_u64(0))
            .iter()
            .map(Vec::len)
            .collect();
        let n_enc = enc_lens.len();
        let want: Vec<usize> = enc_lens
            .into_iter()
            .chain(pol_sizes.windows(2).flat_map(|w| [w[0] * w[1], w[1]]))
            .collect();
        let have: Vec<usize> = params.iter().map(Vec::len).collect();
        if inv_std.len() != od || embedding.len() != embed || have != want {
            return Err(TrainError::InvalidInput(format!(
                "a conditioned policy of buffers {have:?}, {} scales and an embedding of {} \
                 does not fit {od} observations, buffers {want:?} and an embedding of {embed}",
                inv_std.len(),
                embedding.len()
            )));
        }
        Ok(Conditioned {
            kind,
            obs_dim: od,
            mean,
            inv_std,
            encoder,
            pol_sizes,
            params,
            n_enc,
            embedding,
            enc_tape: E::Tape::default(),
            tape: Tape::default(),
            x: Vec::new(),
        })
    }

    pub(crate) fn z(&self, obs: &[f32], out: &mut Vec<f32>) {
        out.extend(
            obs.iter()
                .zip(self.mean.iter().zip(&self.inv_std))
                .map(|(&v, (&m, &s))| (v - m) * s),
        );
    }

    /// Encoded `(s, a)` rows of `demo_len` evenly spaced steps of an episode.
    pub(crate) fn demo_rows(
        &self,
        data: &Dataset,
        (start, len): (usize, usize),
        steps: usize,
        out: &mut Vec<f32>,
    ) {
        out.clear();
        let (od, ad) = (data.obs_dim, data.act_dim);
        for k in 0..steps {
            let t = if steps > 1 {
                start + (k * (len - 1)) / (steps - 1)
            } else {
                start
            };
            self.z(&data.observations[t * od..(t + 1) * od], out);
            match &self.kind {
                ActionKind::Continuous { .. } => {
                    out.extend_from_slice(&data.actions[t * ad..(t + 1) * ad])
                }
                ActionKind::Discrete { n } => {
                    let c = (data.actions[t * ad].max(0.0) as usize).min(n - 1);
                    out.extend((0..*n).map(|i| if i == c { 1.0 } else { 0.0 }));
                }
            }
        }
    }

    /// Condition on the mean embedding of `data`'s episodes, each resampled to `steps`.
    pub fn condition_on(&mut self, data: &Dataset, steps: usize) -> Result<()> {
        if data.obs_dim != self.obs_dim || steps == 0 {
            return Err(TrainError::InvalidInput(format!(
                "conditioning demos of {} observations on {steps} steps; the policy observes {}",
                data.obs_dim, self.obs_dim
            )));
        }
        let tasks = Tasks::new(data);
        let spans: Vec<(usize, usize)> = tasks.spans.iter().flatten().copied().collect();
        if spans.is_empty() {
            return Err(TrainError::InvalidInput("no demos to condition on".into()));
        }
        let mut sum = vec![0.0; self.embedding.len()];
        let mut rows = Vec::new();
        let mut tape = std::mem::take(&mut self.enc_tape);
        for &sp in &spans {
            self.demo_rows(data, sp, steps, &mut rows);
            let e = self
                .encoder
                .forward(&self.params[..self.n_enc], &rows, steps, &mut tape)?;
            sum.iter_mut()
                .zip(&e)
                .for_each(|(s, &v)| *s += v / spans.len() as f32);
        }
        self.enc_tape = tape;
        self.embedding = sum;
        Ok(())
    }

    /// The parameter buffers, the encoder's first.
    pub fn params(&self) -> &[Vec<f32>] {
        &self.params
    }

    /// The embedding the policy acts on.
    pub fn embedding(&self) -> &[f32] {
        &self.embedding
    }
}

impl<E: DemoEncoder> Policy for Conditioned<E> {
    fn reset(&mut self, _seed: u64) {}

    /// The deterministic action (mean, clipped to the box; or the most likely choice).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        let bad = |e: String| mpg_envs::EnvError::InvalidValue(e);
        if obs.len() < self.obs_dim || action.len() < self.kind.act_dim() {
            return Err(bad(format!(
                "{} observations and {} action slots for a policy of {} and {}",
                obs.len(),
                action.len(),
                self.obs_dim,
                self.kind.act_dim()
            )));
        }
        let mut x = std::mem::take(&mut self.x);
        x.clear();
        self.z(&obs[..self.obs_dim], &mut x);
        x.extend_from_slice(&self.embedding);
        let acts = acts(&self.pol_sizes, Act::Relu, Act::Identity);
        let pol = Dense::new(&self.pol_sizes, &acts, &self.params[self.n_enc..])
            .map_err(|e| bad(e.to_string()))?;
        pol.forward(&x, 1, &mut self.tape);
        self.x = x;
        let head = self.tape.output();
        match &self.kind {
            ActionKind::Continuous { low, high } => {
                for (j, a) in action.iter_mut().enumerate().take(low.len()) {
                    *a = head[j].clamp(low[j], high[j]);
                }
            }
            ActionKind::Discrete { .. } => {
                let best = head
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f32::NEG_INFINITY),
                        |b, (i, &v)| if v > b.1 { (i, v) } else { b },
                    );
                action[0] = best.0 as f32;
            }
        }
        Ok(())
    }
}

/// One gradient step of the conditioned BC loss: a demo of a task to condition on, a batch
/// of that task's `(s, a)` rows, the loss's gradient and an Adam step.
pub(crate) struct Step<E: DemoEncoder> {
    adam: Adam,
    pub(crate) grads: Vec<Vec<f32>>,
    enc_tape: E::Tape,
    pol_tape: Tape,
    /// The conditioning demo's rows.
    pub(crate) rows: Vec<f32>,
    /// The batch's z-scored observations.
    pub(crate) obs: Vec<f32>,
    /// The batch's demo actions.
    pub(crate) acts: Vec<f32>,
    x: Vec<f32>,
    d: Vec<f32>,
    d_in: Vec<f32>,
}

impl<E: DemoEncoder> Step<E> {
    /// Buffers for a policy's parameters (and the optimiser's moments).
    pub(crate) fn new(p: &Conditioned<E>, lr: f64) -> Self {
        let lens: Vec<usize> = p.params.iter().map(Vec::len).collect();
        Step {
            adam: Adam::new(lens.iter().copied(), lr),
            grads: lens.iter().map(|&n| vec![0.0; n]).collect(),
            enc_tape: E::Tape::default(),
            pol_tape: Tape::default(),
            rows: Vec::new(),
            obs: Vec::new(),
            acts: Vec::new(),
            x: Vec::new(),
            d: Vec::new(),
            d_in: Vec::new(),
        }
    }

    /// One step on task `t`; returns the loss.
    fn run(
        &mut self,
        p: &mut Conditioned<E>,
        tasks: &Tasks<'_>,
        t: usize,
        proto: &Protocol,
        rng: &mut ChaCha8Rng,
    ) -> Result<f64> {
        let data = tasks.data;
        let spans = &tasks.spans[t];
        let (od, ad, b, steps) = (p.obs_dim, data.act_dim, proto.batch_size, proto.demo_len);
        let cond = spans[rng.random_range(0..spans.len())];
        p.demo_rows(data, cond, steps, &mut self.rows);
        self.obs.clear();
        self.acts.clear();
        for _ in 0..b {
            let (s, l) = spans[rng.random_range(0..spans.len())];
            let i = s + rng.random_range(0..l);
            p.z(&data.observations[i * od..(i + 1) * od], &mut self.obs);
            self.acts
                .extend_from_slice(&data.actions[i * ad..(i + 1) * ad]);
        }
        let loss = self.loss_grads(p, steps)?;
        self.adam.step(&mut p.params, &self.grads)?;
        Ok(loss)
    }

    /// The loss of the batch in `obs` / `acts` conditioned on `rows` (`steps` of them), with
    /// its gradient wrt every parameter in `grads`.
    pub(crate) fn loss_grads(&mut self, p: &Conditioned<E>, steps: usize) -> Result<f64> {
        let od = p.obs_dim;
        let b = self.obs.len() / od.max(1);
        let pol_acts = acts(&p.pol_sizes, Act::Relu, Act::Identity);
        let (enc_p, pol_p) = p.params.split_at(p.n_enc);
        let pol = Dense::new(&p.pol_sizes, &pol_acts, pol_p)?;
        let emb = p
            .encoder
            .forward(enc_p, &self.rows, steps, &mut self.enc_tape)?;
        let e = emb.len();
        self.x.clear();
        for row in self.obs.chunks_exact(od) {
            self.x.extend_from_slice(row);
            self.x.extend_from_slice(&emb);
        }
        pol.forward(&self.x, b, &mut self.pol_tape);
        let hd = *p.pol_sizes.last().unwrap_or(&1);
        let loss = head_loss(&p.kind, self.pol_tape.output(), &self.acts, hd, &mut self.d);
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
        let (g_enc, g_pol) = self.grads.split_at_mut(p.n_enc);
        pol.backward(&mut self.pol_tape, &self.d, g_pol, Some(&mut self.d_in));
        // Every row shares the embedding: its gradient is the sum over rows.
        let mut d_emb = vec![0.0f32; e];
        for row in self.d_in.chunks_exact(od + e) {
            d_emb.iter_mut().zip(&row[od..]).for_each(|(g, &v)| *g += v);
        }
        p.encoder
            .backward(enc_p, &mut self.enc_tape, &d_emb, g_enc)?;
        Ok(loss)
    }
}

/// The BC loss of a batch of heads (`b × hd`) against the demo actions — squared error of
/// the mean, or the choice's negative log-likelihood — with its gradient wrt the heads in `d`.
pub(crate) fn head_loss(
    kind: &ActionKind,
    head: &[f32],
    acts: &[f32],
    hd: usize,
    d: &mut Vec<f32>,
) -> f64 {
    let b = head.len() / hd.max(1);
    d.clear();
    d.resize(b * hd, 0.0);
    let mut loss = 0.0f64;
    match kind {
        ActionKind::Continuous { .. } => {
            for ((d, &mu), &a) in d.iter_mut().zip(head).zip(acts) {
                let err = a - mu;
                loss += (err * err) as f64;
                *d = -2.0 * err / b as f32;
            }
        }
        ActionKind::Discrete { n } => {
            for (i, row) in head.chunks_exact(hd).enumerate() {
                let c = (acts[i].max(0.0) as usize).min(n - 1);
                let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse = max + row.iter().map(|&v| (v - max).exp()).sum::<f32>().ln();
                loss -= (row[c] - lse) as f64;
                for (k, &v) in row.iter().enumerate() {
                    let q = (v - lse).exp();
                    d[i * hd + k] = (q - if k == c { 1.0 } else { 0.0 }) / b as f32;
                }
            }
        }
    }
    loss / b as f64
}

/// Per-dimension mean and inverse scale `1 / sqrt(sd² + floor²)` of the observations of
/// `sets` (dimensions with no spread keep scale 1).
pub(crate) fn obs_stats(sets: &[&Dataset], od: usize, floor: f64) -> (Vec<f32>, Vec<f32>) {
    let rows = sets.iter().flat_map(|d| d.observations.chunks_exact(od));
    let (_, mean, sd) = mpg_nn::column_stats(rows, od);
    let inv = sd
        .iter()
        .map(|&sd| {
            if sd > 1e-6 {
                (1.0 / (sd * sd + floor * floor).sqrt()) as f32
            } else {
                1.0
            }
        })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), inv)
}

/// The scaling of `obs_norm: bounds` as a mean and inverse scale: the box's centre and
/// 2 / its width (1 for a degenerate element).
fn bounds_stats(space: &mpg_envs::Space) -> Result<(Vec<f32>, Vec<f32>)> {
    let mpg_envs::Space::Box { low, high } = space else {
        return Err(TrainError::Config(
            "input_scale `bounds` needs a Box observation space".into(),
        ));
    };
    if low.iter().chain(high).any(|v| !v.is_finite()) {
        return Err(TrainError::Config(
            "input_scale `bounds` needs finite observation bounds".into(),
        ));
    }
    let mean = low.iter().zip(high).map(|(l, h)| 0.5 * (l + h)).collect();
    let inv = low
        .iter()
        .zip(high)
        .map(|(l, h)| if h > l { 2.0 / (h - l) } else { 1.0 })
        .collect();
    Ok((mean, inv))
}

/// What training reported: BC losses on the pool and on the target.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DemoCondStats {
    /// Pretraining on the pool.
    pub pool: BcStats,
    /// Fine-tuning (on the data `finetune_on` names).
    pub finetune: BcStats,
}

/// The protocol of every demo-conditioned method, with the encoder `encoder(input width)`:
/// pretrain on `pool` (balanced over its tasks), fine-tune on `target` (and `pool` with
/// `finetune_on: target_and_pool`), and return the policy
/// conditioned on the target demos.
pub(crate) fn train_with<E: DemoEncoder>(
    spec: &EnvSpec,
    target: &Dataset,
    pool: &Dataset,
    encoder: impl FnOnce(usize) -> E,
    proto: &Protocol,
    seed: u64,
) -> Result<(Conditioned<E>, DemoCondStats)> {
    let od = spec.obs_dim();
    let name = proto.name;
    for (what, d) in [("target", target), ("pool", pool)] {
        if d.obs_dim != od || d.act_dim != spec.act_dim() {
            return Err(TrainError::InvalidInput(format!(
                "{what} demos have obs/act widths {}/{}, {} has {od}/{}",
                d.obs_dim,
                d.act_dim,
                spec.id,
                spec.act_dim()
            )));
        }
        if d.observations
            .iter()
            .chain(&d.actions)
            .any(|v| !v.is_finite())
        {
            return Err(TrainError::InvalidInput(format!(
                "{what} demos hold NaN or infinity"
            )));
        }
    }
    if proto.batch_size == 0 || proto.demo_len == 0 || proto.hidden.contains(&0) {
        return Err(TrainError::Config(format!(
            "{name}: batch_size, demo_len and the hidden widths must be positive"
        )));
    }
    if !(proto.lr.is_finite() && proto.lr > 0.0) {
        return Err(TrainError::Config(format!(
            "{name}: lr must be a positive number, not {}",
            proto.lr
        )));
    }
    if !(proto.std_floor.is_finite() && proto.std_floor >= 0.0) {
        return Err(TrainError::Config(format!(
            "{name}: std_floor must be finite and >= 0, not {}",
            proto.std_floor
        )));
    }
    let (t_tasks, p_tasks) = (Tasks::new(target), Tasks::new(pool));
    if t_tasks.spans.is_empty() {
        return Err(TrainError::InvalidInput(format!(
            "{name} needs target demos"
        )));
    }
    if p_tasks.spans.is_empty() && proto.pool_steps > 0 {
        return Err(TrainError::InvalidInput(format!(
            "{name} pretrains on multi-task demos; {} has no pool",
            spec.id
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ proto.seed_salt);
    let stats = match proto.input_scale {
        crate::democond::InputScale::Demos => obs_stats(&[target, pool], od, proto.std_floor),
        crate::democond::InputScale::Bounds => bounds_stats(&spec.observation_space)?,
    };
    let mut p = Conditioned::new(spec, encoder, &proto.hidden, stats, &mut rng)?;
    let mut step = Step::new(&p, proto.lr);
    let mut pool_losses = Vec::with_capacity(proto.pool_steps);
    for i in 0..proto.pool_steps {
        // Balanced over tasks: task i mod k.
        let t = i % p_tasks.spans.len();
        pool_losses.push(step.run(&mut p, &p_tasks, t, proto, &mut rng)?);
    }
    let mut ft_losses = Vec::with_capacity(proto.finetune_steps);
    // Target tasks first, then (the paper's recipe) the pool's: one draw over all of them,
    // which with the target alone is the draw it always was.
    let (k, pool_k) = match proto.finetune_on {
        crate::democond::FinetuneOn::Target => (t_tasks.spans.len(), 0),
        crate::democond::FinetuneOn::TargetAndPool => (t_tasks.spans.len(), p_tasks.spans.len()),
    };
    for _ in 0..proto.finetune_steps {
        let j = rng.random_range(0..k + pool_k);
        let (tasks, t) = if j < k {
            (&t_tasks, j)
        } else {
            (&p_tasks, j - k)
        };
        ft_losses.push(step.run(&mut p, tasks, t, proto, &mut rng)?);
    }
    if pool_losses.iter().chain(&ft_losses).any(|l| !l.is_finite()) {
        return Err(TrainError::Diverged(format!("{name} loss is not finite")));
    }
    p.condition_on(target, proto.demo_len)?;
    Ok((
        p,
        DemoCondStats {
            pool: crate::bc::stats(pool_losses.len(), &pool_losses),
            finetune: crate::bc::stats(ft_losses.len(), &ft_losses),
        },
    ))
}
