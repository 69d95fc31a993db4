//! DemoConditioned-BC, the paper's one-shot imitation baseline: a policy `π(a | s, e(τ))`
//! conditioned on an embedding of a demonstration, trained by behaviour cloning on the
//! multi-task pool (each task's demos condition the cloning of that task's actions), then
//! fine-tuned on the target demos and evaluated conditioned on them. It runs no RL.
//!
//! The demo encoder is a permutation-invariant set encoder: a tanh MLP over the demo's
//! `(s, a)` steps (resampled to `demo_len` evenly spaced steps), averaged. It is far cheaper
//! than the discriminator's LSTM and sees the same information a BC policy can use (which
//! states a task visits and what it does there). Networks run on
//! [`mpg_nn::Dense`]; observations are z-scored by the training demos' statistics.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use mpg_envs::dataset::Dataset;
use mpg_envs::{EnvSpec, Policy};
use mpg_nn::{Act, Adam, Dense, Tape};

use crate::bc::BcStats;
use crate::error::{Result, TrainError};
use crate::policy::ActionKind;

/// DemoConditioned-BC's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemoCondConfig {
    /// Gradient steps on the pool.
    pub pool_steps: usize,
    /// Gradient steps of fine-tuning on the target demos.
    pub finetune_steps: usize,
    /// (s, a) rows per step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Width of the demo embedding.
    pub embed: usize,
    /// Hidden width of the demo encoder (one tanh layer before the embedding).
    pub encoder_hidden: usize,
    /// Steps each demo is resampled to before encoding.
    pub demo_len: usize,
    /// Policy hidden widths (relu).
    pub hidden: Vec<usize>,
}

impl Default for DemoCondConfig {
    fn default() -> Self {
        DemoCondConfig {
            pool_steps: 6000,
            finetune_steps: 2000,
            batch_size: 128,
            lr: 1e-3,
            embed: 64,
            encoder_hidden: 128,
            demo_len: 50,
            hidden: vec![256, 256],
        }
    }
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

/// The trained networks and what they need at inference.
pub struct DemoCondPolicy {
    kind: ActionKind,
    obs_dim: usize,
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    enc_sizes: Vec<usize>,
    pol_sizes: Vec<usize>,
    /// Encoder buffers then policy buffers.
    params: Vec<Vec<f32>>,
    n_enc: usize,
    /// The conditioning embedding used by [`Policy::act`].
    embedding: Vec<f32>,
    tape: Tape,
    x: Vec<f32>,
}

impl Clone for DemoCondPolicy {
    /// The same trained policy with scratch buffers of its own (one per thread).
    fn clone(&self) -> Self {
        DemoCondPolicy {
            kind: self.kind.clone(),
            obs_dim: self.obs_dim,
            mean: self.mean.clone(),
            inv_std: self.inv_std.clone(),
            enc_sizes: self.enc_sizes.clone(),
            pol_sizes: self.pol_sizes.clone(),
            params: self.params.clone(),
            n_enc: self.n_enc,
            embedding: self.embedding.clone(),
            tape: Tape::default(),
            x: Vec::new(),
        }
    }
}

fn init_layer(rng: &mut ChaCha8Rng, inp: usize, out: usize, scale: f32) -> [Vec<f32>; 2] {
    let b = scale / (inp as f32).sqrt();
    [
        (0..inp * out).map(|_| rng.random_range(-b..=b)).collect(),
        (0..out).map(|_| rng.random_range(-b..=b)).collect(),
    ]
}

impl DemoCondPolicy {
    fn new(
        spec: &EnvSpec,
        config: &DemoCondConfig,
        stats: (Vec<f32>, Vec<f32>),
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let kind = ActionKind::from_space(&spec.action_space)?;
        let od = spec.obs_dim();
        let enc_sizes = vec![od + kind.head_dim(), config.encoder_hidden, config.embed];
        let mut pol_sizes = vec![od + config.embed];
        pol_sizes.extend(&config.hidden);
        pol_sizes.push(kind.head_dim());
        let mut params = Vec::new();
        for w in enc_sizes.windows(2) {
            params.extend(init_layer(rng, w[0], w[1], 1.0));
        }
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
        Ok(DemoCondPolicy {
            kind,
            obs_dim: od,
            mean: stats.0,
            inv_std: stats.1,
            embedding: vec![0.0; config.embed],
            enc_sizes,
            pol_sizes,
            params,
            n_enc,
            tape: Tape::default(),
            x: Vec::new(),
        })
    }

    fn acts(sizes: &[usize], hidden: Act, out: Act) -> Vec<Act> {
        let l = sizes.len() - 1;
        (0..l)
            .map(|i| if i + 1 < l { hidden } else { out })
            .collect()
    }

    fn z(&self, obs: &[f32], out: &mut Vec<f32>) {
        out.extend(
            obs.iter()
                .zip(self.mean.iter().zip(&self.inv_std))
                .map(|(&v, (&m, &s))| (v - m) * s),
        );
    }

    /// Encoded `(s, a)` rows of `demo_len` evenly spaced steps of an episode.
    fn demo_rows(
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

    /// The embedding of one demo.
    fn embed(&mut self, rows: &[f32], steps: usize) -> Result<Vec<f32>> {
        let acts = Self::acts(&self.enc_sizes, Act::Tanh, Act::Tanh);
        let enc = Dense::new(&self.enc_sizes, &acts, &self.params[..self.n_enc])?;
        enc.forward(rows, steps, &mut self.tape);
        let e = *self.enc_sizes.last().unwrap_or(&0);
        let mut out = vec![0.0; e];
        for row in self.tape.output().chunks_exact(e) {
            out.iter_mut()
                .zip(row)
                .for_each(|(o, &v)| *o += v / steps as f32);
        }
        Ok(out)
    }

    /// Condition on the mean embedding of `data`'s episodes.
    fn condition_on(&mut self, data: &Dataset, steps: usize) -> Result<()> {
        let tasks = Tasks::new(data);
        let spans: Vec<(usize, usize)> = tasks.spans.iter().flatten().copied().collect();
        if spans.is_empty() {
            return Err(TrainError::InvalidInput("no demos to condition on".into()));
        }
        let mut sum = vec![0.0; self.embedding.len()];
        let mut rows = Vec::new();
        for &sp in &spans {
            self.demo_rows(data, sp, steps, &mut rows);
            let e = self.embed(&rows, steps)?;
            sum.iter_mut()
                .zip(&e)
                .for_each(|(s, &v)| *s += v / spans.len() as f32);
        }
        self.embedding = sum;
        Ok(())
    }
}

impl Policy for DemoCondPolicy {
    fn reset(&mut self, _seed: u64) {}

    /// The deterministic action (mean, clipped to the box; or the most likely choice).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        let mut x = std::mem::take(&mut self.x);
        x.clear();
        self.z(&obs[..self.obs_dim], &mut x);
        x.extend_from_slice(&self.embedding);
        let acts = Self::acts(&self.pol_sizes, Act::Relu, Act::Identity);
        let pol = Dense::new(&self.pol_sizes, &acts, &self.params[self.n_enc..])
            .map_err(|e| mpg_envs::EnvError::InvalidValue(e.to_string()))?;
        pol.forward(&x, 1, &mut self.tape);
        self.x = x;
        let head = self.tape.output();
        match &self.kind {
            ActionKind::Continuous { low, high } => {
                for (j, a) in action.iter_mut().enumerate() {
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

/// One gradient step of the conditioned BC loss on task `t`; returns the loss.
struct Step {
    adam: Adam,
    grads: Vec<Vec<f32>>,
    enc_tape: Tape,
    pol_tape: Tape,
    rows: Vec<f32>,
    x: Vec<f32>,
    d: Vec<f32>,
    d_in: Vec<f32>,
    d_enc: Vec<f32>,
}

impl Step {
    fn run(
        &mut self,
        p: &mut DemoCondPolicy,
        tasks: &Tasks<'_>,
        t: usize,
        config: &DemoCondConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<f64> {
        let data = tasks.data;
        let spans = &tasks.spans[t];
        let (od, ad, b, steps) = (p.obs_dim, data.act_dim, config.batch_size, config.demo_len);
        let cond = spans[rng.random_range(0..spans.len())];
        p.demo_rows(data, cond, steps, &mut self.rows);
        let (enc_acts, pol_acts) = (
            DemoCondPolicy::acts(&p.enc_sizes, Act::Tanh, Act::Tanh),
            DemoCondPolicy::acts(&p.pol_sizes, Act::Relu, Act::Identity),
        );
        let (enc_p, pol_p) = p.params.split_at(p.n_enc);
        let enc = Dense::new(&p.enc_sizes, &enc_acts, enc_p)?;
        let pol = Dense::new(&p.pol_sizes, &pol_acts, pol_p)?;
        enc.forward(&self.rows, steps, &mut self.enc_tape);
        let e = config.embed;
        let mut emb = vec![0.0f32; e];
        for row in self.enc_tape.output().chunks_exact(e) {
            emb.iter_mut()
                .zip(row)
                .for_each(|(o, &v)| *o += v / steps as f32);
        }
        self.x.clear();
        let mut acts = Vec::with_capacity(b * ad);
        for _ in 0..b {
            let (s, l) = spans[rng.random_range(0..spans.len())];
            let i = s + rng.random_range(0..l);
            p.z(&data.observations[i * od..(i + 1) * od], &mut self.x);
            self.x.extend_from_slice(&emb);
            acts.extend_from_slice(&data.actions[i * ad..(i + 1) * ad]);
        }
        pol.forward(&self.x, b, &mut self.pol_tape);
        let hd = *p.pol_sizes.last().unwrap_or(&1);
        let head = self.pol_tape.output();
        self.d.clear();
        self.d.resize(b * hd, 0.0);
        let mut loss = 0.0f64;
        match &p.kind {
            ActionKind::Continuous { .. } => {
                for ((d, &mu), &a) in self.d.iter_mut().zip(head).zip(&acts) {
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
                        self.d[i * hd + k] = (q - if k == c { 1.0 } else { 0.0 }) / b as f32;
                    }
                }
            }
        }
        loss /= b as f64;
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
        let (g_enc, g_pol) = self.grads.split_at_mut(p.n_enc);
        pol.backward(&mut self.pol_tape, &self.d, g_pol, Some(&mut self.d_in));
        // Every row shares the embedding: its gradient is the sum over rows, spread evenly
        // over the demo steps the mean came from.
        let mut d_emb = vec![0.0f32; e];
        for row in self.d_in.chunks_exact(od + e) {
            d_emb.iter_mut().zip(&row[od..]).for_each(|(g, &v)| *g += v);
        }
        self.d_enc.clear();
        for _ in 0..steps {
            self.d_enc.extend(d_emb.iter().map(|&g| g / steps as f32));
        }
        enc.backward(&mut self.enc_tape, &self.d_enc, g_enc, None);
        self.adam.step(&mut p.params, &self.grads)?;
        Ok(loss)
    }
}

/// Per-dimension mean and inverse standard deviation of the observations of `sets`
/// (dimensions with no spread keep scale 1).
fn obs_stats(sets: &[&Dataset], od: usize) -> (Vec<f32>, Vec<f32>) {
    let rows = sets.iter().flat_map(|d| d.observations.chunks_exact(od));
    let (_, mean, sd) = mpg_nn::column_stats(rows, od);
    let inv = sd
        .iter()
        .map(|&sd| if sd > 1e-6 { (1.0 / sd) as f32 } else { 1.0 })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), inv)
}

/// What training reported: BC losses on the pool and on the target.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DemoCondStats {
    /// Pretraining on the pool.
    pub pool: BcStats,
    /// Fine-tuning on the target demos.
    pub finetune: BcStats,
}

fn summarise(losses: &[f64]) -> BcStats {
    let k = (losses.len() / 10).max(1).min(losses.len().max(1));
    let mean = |s: &[f64]| {
        if s.is_empty() {
            f64::NAN
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        }
    };
    BcStats {
        steps: losses.len(),
        initial_loss: mean(&losses[..k.min(losses.len())]),
        final_loss: mean(&losses[losses.len().saturating_sub(k)..]),
    }
}

/// Train DemoConditioned-BC: pretrain on `pool` (balanced over its tasks), fine-tune on
/// `target`, and return the policy conditioned on the target demos.
pub fn train(
    spec: &EnvSpec,
    target: &Dataset,
    pool: &Dataset,
    config: &DemoCondConfig,
    seed: u64,
) -> Result<(DemoCondPolicy, DemoCondStats)> {
    let od = spec.obs_dim();
    for (name, d) in [("target", target), ("pool", pool)] {
        if d.obs_dim != od || d.act_dim != spec.act_dim() {
            return Err(TrainError::InvalidInput(format!(
                "{name} demos have obs/act widths {}/{}, {} has {od}/{}",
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
                "{name} demos hold NaN or infinity"
            )));
        }
    }
    if config.batch_size == 0 || config.demo_len == 0 || config.embed == 0 {
        return Err(TrainError::Config(
            "democond: batch_size, demo_len and embed must be positive".into(),
        ));
    }
    let (t_tasks, p_tasks) = (Tasks::new(target), Tasks::new(pool));
    if t_tasks.spans.is_empty() {
        return Err(TrainError::InvalidInput(
            "democond-bc needs target demos".into(),
        ));
    }
    if p_tasks.spans.is_empty() && config.pool_steps > 0 {
        return Err(TrainError::InvalidInput(format!(
            "democond-bc pretrains on multi-task demos; {} has no pool",
            spec.id
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xdc_bc);
    let mut p = DemoCondPolicy::new(spec, config, obs_stats(&[target, pool], od), &mut rng)?;
    let lens: Vec<usize> = p.params.iter().map(Vec::len).collect();
    let mut step = Step {
        adam: Adam::new(lens.iter().copied(), config.lr),
        grads: lens.iter().map(|&n| vec![0.0; n]).collect(),
        enc_tape: Tape::default(),
        pol_tape: Tape::default(),
        rows: Vec::new(),
        x: Vec::new(),
        d: Vec::new(),
        d_in: Vec::new(),
        d_enc: Vec::new(),
    };
    let mut pool_losses = Vec::with_capacity(config.pool_steps);
    for i in 0..config.pool_steps {
        // Balanced over tasks: task i mod k.
        let t = i % p_tasks.spans.len();
        pool_losses.push(step.run(&mut p, &p_tasks, t, config, &mut rng)?);
    }
    let mut ft_losses = Vec::with_capacity(config.finetune_steps);
    for _ in 0..config.finetune_steps {
        let t = rng.random_range(0..t_tasks.spans.len());
        ft_losses.push(step.run(&mut p, &t_tasks, t, config, &mut rng)?);
    }
    if pool_losses.iter().chain(&ft_losses).any(|l| !l.is_finite()) {
        return Err(TrainError::Diverged(
            "democond-bc loss is not finite".into(),
        ));
    }
    p.condition_on(target, config.demo_len)?;
    Ok((
        p,
        DemoCondStats {
            pool: summarise(&pool_losses),
            finetune: summarise(&ft_losses),
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EVAL_SEED, SuccessCriterion};
    use crate::eval::Evaluator;
    use mpg_envs::dataset::{GenerateConfig, generate};
    use mpg_envs::{EnvOptions, registry};

    const CORNERS: [&str; 4] = [
        "MPG-GridCorners-BottomLeft-v0",
        "MPG-GridCorners-BottomRight-v0",
        "MPG-GridCorners-TopLeft-v0",
        "MPG-GridCorners-TopRight-v0",
    ];

    fn demos(id: &str, n: usize, seed: u64) -> Dataset {
        let cfg = GenerateConfig {
            episodes: n,
            seed,
            ..Default::default()
        };
        generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
    }

    fn success(id: &str, p: &mut DemoCondPolicy) -> f64 {
        let mut ev = Evaluator::new(
            id,
            &EnvOptions::default(),
            20,
            EVAL_SEED,
            SuccessCriterion::Any,
            1,
        )
        .unwrap();
        ev.run_policy(p).unwrap().success_rate
    }

    /// The embedding carries the task: conditioned on a corner's demos, the policy goes to
    /// that corner, and conditioned on another corner's it does not.
    #[test]
    fn the_demo_embedding_selects_the_task() {
        let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
        let mut pool = Dataset::default();
        for (k, id) in CORNERS[1..].iter().enumerate() {
            pool.extend(&demos(id, 20, 100 + 1000 * k as u64)).unwrap();
        }
        let target = demos(CORNERS[0], 3, 0);
        let config = DemoCondConfig {
            pool_steps: 1500,
            finetune_steps: 0,
            hidden: vec![64, 64],
            embed: 16,
            encoder_hidden: 32,
            demo_len: 20,
            ..Default::default()
        };
        let (mut p, st) = train(&spec, &target, &pool, &config, 1).unwrap();
        assert!(st.pool.final_loss < st.pool.initial_loss, "{st:?}");
        let (right, top) = (demos(CORNERS[1], 3, 7), demos(CORNERS[2], 3, 8));
        p.condition_on(&right, config.demo_len).unwrap();
        let on_right = success(CORNERS[1], &mut p);
        let right_on_top = success(CORNERS[2], &mut p);
        p.condition_on(&top, config.demo_len).unwrap();
        let on_top = success(CORNERS[2], &mut p);
        assert!(on_right >= 0.8 && on_top >= 0.8, "{on_right} {on_top}");
        assert!(right_on_top <= 0.3, "{right_on_top}");
    }

    #[test]
    fn a_family_without_a_pool_is_an_error() {
        let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
        let target = demos(CORNERS[0], 2, 0);
        let err = train(
            &spec,
            &target,
            &Dataset::default(),
            &DemoCondConfig::default(),
            0,
        );
        assert!(matches!(err, Err(TrainError::InvalidInput(_))));
    }
}
