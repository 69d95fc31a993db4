//! Transformer-BC, the paper's Transformer baseline: DemoConditioned-BC's policy and protocol
//! ([`crate::conditioned`]: pretraining on the pool balanced over its tasks, fine-tuning on
//! the target demos, evaluation conditioned on them) with a transformer over the demo's
//! steps as the demo encoder ([`TransformerEncoder`]).
//!
//! The encoder: each of the `demo_len` resampled `(s, a)` steps projected to `d_model`, plus
//! a learned positional encoding (initialised sinusoidal), then `blocks` pre-norm encoder
//! blocks (`x + MHA(LN(x))`, then `x + FFN(LN(x))` with a relu FFN), a final layer norm, and
//! the mean over the steps as the embedding. Unlike the set encoder it sees the order of the
//! steps and lets each step attend to the others. Forward and backward are written by hand
//! on [`mpg_nn`]'s dense layers, layer norm and attention.
//!
//! robomimic's BC-Transformer is a causal transformer over the agent's own recent
//! observations; here, as the issue asks, the transformer reads the demonstration and the
//! policy conditions on it — what makes a one-shot baseline out of it.

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use mpg_envs::dataset::Dataset;
use mpg_envs::{EnvOptions, EnvSpec, Space};
use mpg_nn::{
    Act, Dense, Tape, attention_backward, attention_forward, layer_norm_backward,
    layer_norm_forward,
};

use crate::conditioned::{Conditioned, DemoCondStats, DemoEncoder, Protocol, init_layer};
use crate::error::{Result, TrainError};
use crate::policy::ActionKind;

/// Transformer-BC's settings (`transformer_bc` in a run config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TransformerBcConfig {
    /// Gradient steps on the pool.
    pub pool_steps: usize,
    /// Gradient steps of fine-tuning (on the data `finetune_on` names).
    pub finetune_steps: usize,
    /// (s, a) rows per step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Width of the transformer (and of the demo embedding).
    pub d_model: usize,
    /// Attention heads per block (`d_model` must be a multiple).
    pub heads: usize,
    /// Encoder blocks.
    pub blocks: usize,
    /// Hidden width of each block's feed-forward layer.
    pub ff: usize,
    /// Steps each demo is resampled to before encoding (the sequence length).
    pub demo_len: usize,
    /// Policy hidden widths (relu).
    pub hidden: Vec<usize>,
    /// What the fine-tuning samples (as DemoConditioned-BC's).
    pub finetune_on: crate::democond::FinetuneOn,
    /// The floor of the z-scoring's standard deviation (as DemoConditioned-BC's).
    pub std_floor: f64,
}

impl Default for TransformerBcConfig {
    fn default() -> Self {
        TransformerBcConfig {
            pool_steps: 6000,
            finetune_steps: 2000,
            batch_size: 128,
            lr: 1e-3,
            d_model: 64,
            heads: 4,
            blocks: 2,
            ff: 128,
            demo_len: 50,
            hidden: vec![256, 256],
            finetune_on: crate::democond::FinetuneOn::Target,
            std_floor: 0.0,
        }
    }
}

/// The most of the sizes a config may ask for: past them a run no longer fits the
/// minutes-per-run budget of a baseline, and is most likely a typo.
const MAX_WIDTH: usize = 4096;
const MAX_BLOCKS: usize = 16;
const MAX_DEMO_LEN: usize = 1000;

impl TransformerBcConfig {
    /// Every value in range, or an error naming the first that is not.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(format!("transformer_bc.{m}")));
        let width = |name: &str, v: usize| -> Result<()> {
            if (1..=MAX_WIDTH).contains(&v) {
                Ok(())
            } else {
                bad(format!("{name} must be 1 to {MAX_WIDTH}, not {v}"))
            }
        };
        width("d_model", self.d_model)?;
        width("ff", self.ff)?;
        width("batch_size", self.batch_size)?;
        for &h in &self.hidden {
            width("hidden", h)?;
        }
        if self.heads == 0 || !self.d_model.is_multiple_of(self.heads) {
            return bad(format!(
                "heads must divide d_model ({}), not {}",
                self.d_model, self.heads
            ));
        }
        if !(1..=MAX_BLOCKS).contains(&self.blocks) {
            return bad(format!(
                "blocks must be 1 to {MAX_BLOCKS}, not {}",
                self.blocks
            ));
        }
        if !(1..=MAX_DEMO_LEN).contains(&self.demo_len) {
            return bad(format!(
                "demo_len must be 1 to {MAX_DEMO_LEN}, not {}",
                self.demo_len
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be a positive number, not {}", self.lr));
        }
        if !(self.std_floor.is_finite() && self.std_floor >= 0.0) {
            return bad(format!(
                "std_floor must be finite and >= 0, not {}",
                self.std_floor
            ));
        }
        Ok(())
    }

    fn protocol(&self) -> Protocol {
        Protocol {
            name: "transformer-bc",
            pool_steps: self.pool_steps,
            finetune_steps: self.finetune_steps,
            batch_size: self.batch_size,
            lr: self.lr,
            demo_len: self.demo_len,
            hidden: self.hidden.clone(),
            seed_salt: 0x7f_bc,
            finetune_on: self.finetune_on,
            input_scale: crate::democond::InputScale::Demos,
            std_floor: self.std_floor,
        }
    }

    fn encoder(&self, inp: usize) -> TransformerEncoder {
        TransformerEncoder {
            inp,
            d: self.d_model,
            heads: self.heads,
            blocks: self.blocks,
            ff: self.ff,
            steps: self.demo_len,
        }
    }
}

/// The transformer demo encoder. Its buffers: the input projection (weight, bias), the
/// positional encoding (`steps × d`), per block `[ln1 γ, ln1 β, W_qkv, b_qkv, W_o, b_o,
/// ln2 γ, ln2 β, W_1, b_1, W_2, b_2]`, then the final norm's γ and β.
#[derive(Debug, Clone, PartialEq)]
pub struct TransformerEncoder {
    inp: usize,
    d: usize,
    heads: usize,
    blocks: usize,
    ff: usize,
    steps: usize,
}

const POS: usize = 2;
const FIRST_BLOCK: usize = 3;
const PER_BLOCK: usize = 12;

/// One block's forward record.
#[derive(Debug, Default)]
struct BlockTape {
    /// The residual stream into the block.
    x: Vec<f32>,
    h1: Vec<f32>,
    s1: Vec<f32>,
    qkv: Tape,
    probs: Vec<f32>,
    att: Vec<f32>,
    o: Tape,
    /// The residual stream after attention.
    mid: Vec<f32>,
    h2: Vec<f32>,
    s2: Vec<f32>,
    ffn: Tape,
}

/// [`TransformerEncoder`]'s forward record and backward scratch.
#[derive(Debug, Default)]
pub struct TransformerTape {
    steps: usize,
    inp: Tape,
    blocks: Vec<BlockTape>,
    x_final: Vec<f32>,
    y_final: Vec<f32>,
    s_final: Vec<f32>,
    g: Vec<f32>,
    dx: Vec<f32>,
    dh: Vec<f32>,
    d_ln: Vec<f32>,
    d_att: Vec<f32>,
    d_qkv: Vec<f32>,
    scratch: Vec<f32>,
}

fn add(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| x + y).collect()
}

impl TransformerEncoder {
    fn final_norm(&self) -> usize {
        FIRST_BLOCK + PER_BLOCK * self.blocks
    }

    fn n_buffers(&self) -> usize {
        self.final_norm() + 2
    }

    /// The sinusoidal table of "Attention is all you need", the positional encoding's start.
    fn sinusoid(&self) -> Vec<f32> {
        let d = self.d;
        let mut out = Vec::with_capacity(self.steps * d);
        for t in 0..self.steps {
            for j in 0..d {
                let f = (t as f64) / 10_000f64.powf((2 * (j / 2)) as f64 / d as f64);
                out.push(if j % 2 == 0 { f.sin() } else { f.cos() } as f32);
            }
        }
        out
    }
}

impl DemoEncoder for TransformerEncoder {
    type Tape = TransformerTape;

    fn embed_dim(&self) -> usize {
        self.d
    }

    fn init(&self, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
        let d = self.d;
        let mut p = Vec::with_capacity(self.n_buffers());
        p.extend(init_layer(rng, self.inp, d, 1.0));
        p.push(self.sinusoid());
        for _ in 0..self.blocks {
            p.extend([vec![1.0; d], vec![0.0; d]]);
            p.extend(init_layer(rng, d, 3 * d, 1.0));
            p.extend(init_layer(rng, d, d, 1.0));
            p.extend([vec![1.0; d], vec![0.0; d]]);
            p.extend(init_layer(rng, d, self.ff, 1.0));
            p.extend(init_layer(rng, self.ff, d, 1.0));
        }
        p.extend([vec![1.0; d], vec![0.0; d]]);
        p
    }

    fn forward(
        &self,
        params: &[Vec<f32>],
        rows: &[f32],
        steps: usize,
        tape: &mut TransformerTape,
    ) -> Result<Vec<f32>> {
        let (t, d) = (steps, self.d);
        if t != self.steps || rows.len() != t * self.inp || params.len() != self.n_buffers() {
            return Err(TrainError::InvalidInput(format!(
                "the transformer encoder reads {} steps of {} values with {} buffers; got {} \
                 values over {t} steps and {} buffers",
                self.steps,
                self.inp,
                self.n_buffers(),
                rows.len(),
                params.len()
            )));
        }
        let id = [Act::Identity];
        let (in_sizes, qkv_sizes, o_sizes, ffn_sizes) =
            ([self.inp, d], [d, 3 * d], [d, d], [d, self.ff, d]);
        let ffn_acts = [Act::Relu, Act::Identity];
        Dense::new(&in_sizes, &id, &params[..2])?.forward(rows, t, &mut tape.inp);
        let mut x = add(tape.inp.output(), &params[POS]);
        tape.steps = t;
        tape.blocks.resize_with(self.blocks, BlockTape::default);
        for (k, bt) in tape.blocks.iter_mut().enumerate() {
            let p = &params[FIRST_BLOCK + PER_BLOCK * k..FIRST_BLOCK + PER_BLOCK * (k + 1)];
            bt.x = x;
            layer_norm_forward(&bt.x, t, d, &p[0], &p[1], &mut bt.h1, &mut bt.s1)?;
            Dense::new(&qkv_sizes, &id, &p[2..4])?.forward(&bt.h1, t, &mut bt.qkv);
            attention_forward(
                bt.qkv.output(),
                t,
                d,
                self.heads,
                &mut bt.probs,
                &mut bt.att,
            )?;
            Dense::new(&o_sizes, &id, &p[4..6])?.forward(&bt.att, t, &mut bt.o);
            bt.mid = add(&bt.x, bt.o.output());
            layer_norm_forward(&bt.mid, t, d, &p[6], &p[7], &mut bt.h2, &mut bt.s2)?;
            Dense::new(&ffn_sizes, &ffn_acts, &p[8..12])?.forward(&bt.h2, t, &mut bt.ffn);
            x = add(&bt.mid, bt.ffn.output());
        }
        tape.x_final = x;
        let f = self.final_norm();
        layer_norm_forward(
            &tape.x_final,
            t,
            d,
            &params[f],
            &params[f + 1],
            &mut tape.y_final,
            &mut tape.s_final,
        )?;
        let mut emb = vec![0.0f32; d];
        for row in tape.y_final.chunks_exact(d) {
            emb.iter_mut()
                .zip(row)
                .for_each(|(e, &v)| *e += v / t as f32);
        }
        Ok(emb)
    }

    fn backward(
        &self,
        params: &[Vec<f32>],
        tape: &mut TransformerTape,
        d_emb: &[f32],
        grads: &mut [Vec<f32>],
    ) -> Result<()> {
        let (t, d) = (tape.steps, self.d);
        if d_emb.len() != d || grads.len() != self.n_buffers() || tape.blocks.len() != self.blocks {
            return Err(TrainError::InvalidInput(
                "transformer encoder backward without its forward".into(),
            ));
        }
        let id = [Act::Identity];
        let (in_sizes, qkv_sizes, o_sizes, ffn_sizes) =
            ([self.inp, d], [d, 3 * d], [d, d], [d, self.ff, d]);
        let ffn_acts = [Act::Relu, Act::Identity];
        let TransformerTape {
            inp,
            blocks,
            x_final,
            s_final,
            g,
            dx,
            dh,
            d_ln,
            d_att,
            d_qkv,
            scratch,
            ..
        } = tape;
        // The mean spreads the embedding's gradient evenly over the steps.
        g.clear();
        for _ in 0..t {
            g.extend(d_emb.iter().map(|&v| v / t as f32));
        }
        let f = self.final_norm();
        {
            let (gg, gb) = grads[f..f + 2].split_at_mut(1);
            layer_norm_backward(
                x_final, t, d, &params[f], s_final, g, dx, &mut gg[0], &mut gb[0],
            )?;
        }
        for (k, bt) in blocks.iter_mut().enumerate().rev() {
            let base = FIRST_BLOCK + PER_BLOCK * k;
            let p = &params[base..base + PER_BLOCK];
            let gk = &mut grads[base..base + PER_BLOCK];
            // x_out = mid + FFN(LN2(mid)): dx reaches mid directly and through the branch.
            Dense::new(&ffn_sizes, &ffn_acts, &p[8..12])?.backward(
                &mut bt.ffn,
                dx,
                &mut gk[8..12],
                Some(dh),
            );
            {
                let (gg, gb) = gk[6..8].split_at_mut(1);
                layer_norm_backward(
                    &bt.mid, t, d, &p[6], &bt.s2, dh, d_ln, &mut gg[0], &mut gb[0],
                )?;
            }
            dx.iter_mut().zip(d_ln.iter()).for_each(|(a, b)| *a += b);
            // mid = x + W_o · MHA(LN1(x)).
            Dense::new(&o_sizes, &id, &p[4..6])?.backward(
                &mut bt.o,
                dx,
                &mut gk[4..6],
                Some(d_att),
            );
            attention_backward(
                bt.qkv.output(),
                t,
                d,
                self.heads,
                &bt.probs,
                d_att,
                d_qkv,
                scratch,
            )?;
            Dense::new(&qkv_sizes, &id, &p[2..4])?.backward(
                &mut bt.qkv,
                d_qkv,
                &mut gk[2..4],
                Some(dh),
            );
            {
                let (gg, gb) = gk[..2].split_at_mut(1);
                layer_norm_backward(&bt.x, t, d, &p[0], &bt.s1, dh, d_ln, &mut gg[0], &mut gb[0])?;
            }
            dx.iter_mut().zip(d_ln.iter()).for_each(|(a, b)| *a += b);
        }
        grads[POS]
            .iter_mut()
            .zip(dx.iter())
            .for_each(|(a, b)| *a += b);
        Dense::new(&in_sizes, &id, &params[..2])?.backward(inp, dx, &mut grads[..2], None);
        Ok(())
    }
}

/// Transformer-BC's policy.
pub type TransformerBcPolicy = Conditioned<TransformerEncoder>;

/// Train Transformer-BC: pretrain on `pool` (balanced over its tasks), fine-tune on `target`,
/// and return the policy conditioned on the target demos.
pub fn train(
    spec: &EnvSpec,
    target: &Dataset,
    pool: &Dataset,
    config: &TransformerBcConfig,
    seed: u64,
) -> Result<(TransformerBcPolicy, DemoCondStats)> {
    config.validate()?;
    let c = config.clone();
    crate::conditioned::train_with(
        spec,
        target,
        pool,
        move |inp| c.encoder(inp),
        &config.protocol(),
        seed,
    )
}

/// The JSON half of a saved Transformer-BC policy.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Meta {
    /// Names the format, so that another policy's metadata is not read as this one's.
    format: String,
    env: String,
    options: EnvOptions,
    action_space: Space,
    config: TransformerBcConfig,
}

/// The `format` of a saved Transformer-BC policy's metadata.
pub const FORMAT: &str = "mpg-transformer-bc-1";

/// The stem a run writes its trained policy under (`<out>/transformer_bc_policy.{json,safetensors}`).
pub const POLICY_STEM: &str = "transformer_bc_policy";

/// Write `policy` (trained with `config` on `env` under `options`) as `stem.safetensors`
/// (every buffer, the observation scaling and the embedding) and `stem.json`, atomically.
pub fn save(
    policy: &TransformerBcPolicy,
    config: &TransformerBcConfig,
    env: &str,
    options: &EnvOptions,
    stem: &Path,
) -> Result<()> {
    let spec = mpg_envs::registry::spec(env, options)?;
    let meta = Meta {
        format: FORMAT.into(),
        env: env.into(),
        options: options.clone(),
        action_space: spec.action_space.clone(),
        config: config.clone(),
    };
    let mut named: Vec<crate::weights::Named<'_>> = policy
        .params
        .iter()
        .enumerate()
        .map(|(i, b)| (format!("p{i}"), vec![b.len()], b.as_slice()))
        .collect();
    for (n, v) in [
        ("mean", &policy.mean),
        ("inv_std", &policy.inv_std),
        ("embedding", &policy.embedding),
    ] {
        named.push((n.into(), vec![v.len()], v.as_slice()));
    }
    let bytes = crate::weights::safetensors_bytes(&named)?;
    let json =
        serde_json::to_vec_pretty(&meta).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    mpg_envs::dataset::write_atomic(&stem.with_extension("safetensors"), &bytes)?;
    mpg_envs::dataset::write_atomic(&stem.with_extension("json"), &json)?;
    Ok(())
}

/// Read back what [`save`] wrote: the policy (conditioned as it was), the env id and its
/// options. A file of another format, or buffers that do not fit the config, is an error.
pub fn load(stem: &Path) -> Result<(TransformerBcPolicy, String, EnvOptions)> {
    let meta_path = stem.with_extension("json");
    let bytes = std::fs::read(&meta_path).map_err(|e| TrainError::io(&meta_path, e))?;
    let meta: Meta = serde_json::from_slice(&bytes).map_err(|e| {
        TrainError::format(
            &meta_path,
            format!("not a Transformer-BC policy's metadata: {e}"),
        )
    })?;
    if meta.format != FORMAT {
        return Err(TrainError::format(
            &meta_path,
            format!("format `{}`, not `{FORMAT}`", meta.format),
        ));
    }
    meta.config
        .validate()
        .map_err(|e| TrainError::format(&meta_path, e.to_string()))?;
    let spec = mpg_envs::registry::spec(&meta.env, &meta.options)?;
    crate::saved::check_action_space(&meta_path, &meta.env, &meta.action_space, &spec)?;
    let kind = ActionKind::from_space(&spec.action_space)?;
    let weights = stem.with_extension("safetensors");
    let t = crate::weights::read_safetensors(&weights)?;
    let vec_of = |name: &str| -> Result<Vec<f32>> {
        t.raw(name)
            .filter(|(shape, _)| shape.len() == 1)
            .map(|(_, v)| v.clone())
            .ok_or_else(|| TrainError::format(&weights, format!("lacks the vector `{name}`")))
    };
    let od = spec.obs_dim();
    let encoder = meta.config.encoder(od + kind.head_dim());
    let n = encoder.n_buffers() + 2 * (meta.config.hidden.len() + 1);
    let params = (0..n)
        .map(|i| vec_of(&format!("p{i}")))
        .collect::<Result<Vec<_>>>()?;
    let policy = Conditioned::from_parts(
        kind,
        vec_of("mean")?,
        vec_of("inv_std")?,
        encoder,
        &meta.config.hidden,
        params,
        vec_of("embedding")?,
    )
    .map_err(|e| TrainError::format(&weights, e.to_string()))?;
    if policy.obs_dim != od {
        return Err(TrainError::format(
            &weights,
            format!(
                "scales {} observations, `{}` has {od}",
                policy.obs_dim, meta.env
            ),
        ));
    }
    Ok((policy, meta.env, meta.options))
}

#[cfg(test)]
#[path = "transformer_bc_tests.rs"]
mod tests;
