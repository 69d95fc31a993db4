//! DemoConditioned-BC, the paper's one-shot imitation baseline: a policy `π(a | s, e(τ))`
//! conditioned on an embedding of a demonstration, trained by behaviour cloning on the
//! multi-task pool (each task's demos condition the cloning of that task's actions), then
//! fine-tuned on the target demos and evaluated conditioned on them. It runs no RL.
//!
//! The demo encoder is a part of its own ([`DemoEncoder`]): here a permutation-invariant set
//! encoder ([`SetEncoder`]: a tanh MLP over the demo's `(s, a)` steps, resampled to
//! `demo_len` evenly spaced steps, averaged). It is far cheaper than the discriminator's LSTM
//! and sees the same information a BC policy can use (which states a task visits and what it
//! does there). Transformer-BC ([`crate::transformer_bc`]) is the same policy and protocol
//! with a transformer over the demo's steps. Networks run on [`mpg_nn::Dense`];
//! observations are z-scored by the training demos' statistics.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
use mpg_nn::{Act, Dense, Tape};

pub use crate::conditioned::{Conditioned, DemoCondStats, DemoEncoder};
use crate::conditioned::{Protocol, init_layer, train_with};
use crate::error::{Result, TrainError};

/// DemoConditioned-BC's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemoCondConfig {
    /// Gradient steps on the pool.
    pub pool_steps: usize,
    /// Gradient steps of fine-tuning (on the data `finetune_on` names).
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
    /// What the fine-tuning samples: the target demos (default) or, as the paper trains
    /// it, the target demos and the pool.
    pub finetune_on: FinetuneOn,
    /// How observations are scaled before the encoder and the policy see them.
    pub input_scale: InputScale,
    /// With `input_scale: demos`, divide by `sqrt(sd² + std_floor²)`, in observation units,
    /// so that an element that barely moves in the demos is not blown up to unit spread
    /// (0: by the standard deviation alone).
    pub std_floor: f64,
}

/// How a demo-conditioned method scales its observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputScale {
    /// z-scored by the training demos' (target and pool) mean and standard deviation.
    #[default]
    Demos,
    /// The observation space's box mapped to [−1, 1] per element, as the trainer's
    /// `obs_norm: bounds` (no statistic of the data).
    Bounds,
}

/// What a demo-conditioned method fine-tunes on after its pretraining on the pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinetuneOn {
    /// The target demos alone.
    #[default]
    Target,
    /// The target demos and the multi-task pool, each task equally often: the paper's
    /// "fine-tunes it on D_target ∪ D_multi" (§5).
    TargetAndPool,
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
            finetune_on: FinetuneOn::Target,
            input_scale: InputScale::Demos,
            std_floor: 0.0,
        }
    }
}

impl DemoCondConfig {
    fn protocol(&self) -> Protocol {
        Protocol {
            name: "democond-bc",
            pool_steps: self.pool_steps,
            finetune_steps: self.finetune_steps,
            batch_size: self.batch_size,
            lr: self.lr,
            demo_len: self.demo_len,
            hidden: self.hidden.clone(),
            seed_salt: 0xdc_bc,
            finetune_on: self.finetune_on,
            input_scale: self.input_scale,
            std_floor: self.std_floor,
        }
    }
}

/// DemoConditioned-BC's encoder: a tanh MLP per step, averaged over the steps.
#[derive(Debug, Clone)]
pub struct SetEncoder {
    sizes: Vec<usize>,
}

/// [`SetEncoder`]'s forward record.
#[derive(Debug, Default)]
pub struct SetTape {
    tape: Tape,
    steps: usize,
    d: Vec<f32>,
}

impl SetEncoder {
    /// A set encoder of the layer widths `sizes` (input first), tanh after every layer.
    pub(crate) fn new(sizes: Vec<usize>) -> Self {
        SetEncoder { sizes }
    }

    fn acts(&self) -> Vec<Act> {
        vec![Act::Tanh; self.sizes.len() - 1]
    }
}

impl DemoEncoder for SetEncoder {
    type Tape = SetTape;

    fn embed_dim(&self) -> usize {
        *self.sizes.last().unwrap_or(&0)
    }

    fn init(&self, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
        let mut params = Vec::new();
        for w in self.sizes.windows(2) {
            params.extend(init_layer(rng, w[0], w[1], 1.0));
        }
        params
    }

    fn forward(
        &self,
        params: &[Vec<f32>],
        rows: &[f32],
        steps: usize,
        tape: &mut SetTape,
    ) -> Result<Vec<f32>> {
        let acts = self.acts();
        let enc = Dense::new(&self.sizes, &acts, params)?;
        enc.forward(rows, steps, &mut tape.tape);
        tape.steps = steps;
        let e = self.embed_dim();
        let mut out = vec![0.0; e];
        for row in tape.tape.output().chunks_exact(e) {
            out.iter_mut()
                .zip(row)
                .for_each(|(o, &v)| *o += v / steps as f32);
        }
        Ok(out)
    }

    fn backward(
        &self,
        params: &[Vec<f32>],
        tape: &mut SetTape,
        d_emb: &[f32],
        grads: &mut [Vec<f32>],
    ) -> Result<()> {
        let acts = self.acts();
        let enc = Dense::new(&self.sizes, &acts, params)?;
        // The mean spreads the embedding's gradient evenly over the demo steps.
        tape.d.clear();
        for _ in 0..tape.steps {
            tape.d.extend(d_emb.iter().map(|&g| g / tape.steps as f32));
        }
        enc.backward(&mut tape.tape, &tape.d, grads, None);
        Ok(())
    }
}

/// DemoConditioned-BC's policy.
pub type DemoCondPolicy = Conditioned<SetEncoder>;

/// Train DemoConditioned-BC: pretrain on `pool` (balanced over its tasks), fine-tune on
/// `target`, and return the policy conditioned on the target demos.
pub fn train(
    spec: &EnvSpec,
    target: &Dataset,
    pool: &Dataset,
    config: &DemoCondConfig,
    seed: u64,
) -> Result<(DemoCondPolicy, DemoCondStats)> {
    if config.embed == 0 || config.encoder_hidden == 0 {
        return Err(TrainError::Config(
            "democond: embed and encoder_hidden must be positive".into(),
        ));
    }
    let (hidden, embed) = (config.encoder_hidden, config.embed);
    let encoder = move |inp: usize| SetEncoder {
        sizes: vec![inp, hidden, embed],
    };
    train_with(spec, target, pool, encoder, &config.protocol(), seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EVAL_SEED, SuccessCriterion};
    use crate::eval::Evaluator;
    use crate::test_grid::{CORNERS, demos};
    use mpg_envs::{EnvOptions, registry};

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

    /// The BottomLeft target (2 demos) and a pool of the other three corners (4 each).
    fn small_data() -> (EnvSpec, Dataset, Dataset) {
        let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
        let mut pool = Dataset::default();
        for (k, id) in CORNERS[1..].iter().enumerate() {
            pool.extend(&demos(id, 4, 100 + 1000 * k as u64)).unwrap();
        }
        (spec, demos(CORNERS[0], 2, 0), pool)
    }

    /// Tiny networks and budgets for the tests that only check what a setting changes.
    fn small_config() -> DemoCondConfig {
        DemoCondConfig {
            pool_steps: 20,
            finetune_steps: 10,
            hidden: vec![16],
            embed: 8,
            encoder_hidden: 8,
            demo_len: 6,
            batch_size: 16,
            ..Default::default()
        }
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

    /// The paper's fine-tuning draws pool tasks too: another policy from the same seed, and
    /// the default (target only) is what it always was.
    #[test]
    fn fine_tuning_on_the_target_and_the_pool_draws_from_both() {
        let (spec, target, pool) = small_data();
        let base = DemoCondConfig {
            finetune_steps: 30,
            ..small_config()
        };
        let both = DemoCondConfig {
            finetune_on: FinetuneOn::TargetAndPool,
            ..base.clone()
        };
        let (a, _) = train(&spec, &target, &pool, &base, 3).unwrap();
        let (a2, _) = train(&spec, &target, &pool, &base, 3).unwrap();
        let (b, sb) = train(&spec, &target, &pool, &both, 3).unwrap();
        assert_eq!(a.params, a2.params, "same config and seed, same bits");
        assert_ne!(a.params, b.params, "the pool changes what fine-tuning sees");
        assert!(sb.finetune.final_loss.is_finite());
        let parsed: DemoCondConfig =
            serde_json::from_str(r#"{"finetune_on": "target_and_pool"}"#).unwrap();
        assert_eq!(parsed.finetune_on, FinetuneOn::TargetAndPool);
        assert!(serde_json::from_str::<DemoCondConfig>(r#"{"finetune_on": "pool"}"#).is_err());
    }

    /// `input_scale: bounds` scales by the observation box instead of the demos' statistics:
    /// the policy's scaling is the box's, and it trains to other weights.
    #[test]
    fn bounds_scaling_uses_the_observation_box() {
        let (spec, target, pool) = small_data();
        let base = DemoCondConfig {
            finetune_steps: 10,
            ..small_config()
        };
        let bounds = DemoCondConfig {
            input_scale: InputScale::Bounds,
            ..base.clone()
        };
        let (a, _) = train(&spec, &target, &pool, &base, 3).unwrap();
        let (b, sb) = train(&spec, &target, &pool, &bounds, 3).unwrap();
        let mpg_envs::Space::Box { low, high } = &spec.observation_space else {
            panic!("the grid observes a box")
        };
        for i in 0..low.len() {
            assert!((b.mean[i] - 0.5 * (low[i] + high[i])).abs() < 1e-6);
        }
        assert_ne!(a.mean, b.mean);
        assert_ne!(a.params, b.params);
        assert!(sb.finetune.final_loss.is_finite());
        let parsed: DemoCondConfig = serde_json::from_str(r#"{"input_scale": "bounds"}"#).unwrap();
        assert_eq!(parsed.input_scale, InputScale::Bounds);
        assert!(serde_json::from_str::<DemoCondConfig>(r#"{"input_scale": "box"}"#).is_err());
    }

    /// `std_floor` shrinks the inverse scale of every element in proportion to its spread
    /// (most for the least spread), and a negative or NaN floor is refused.
    #[test]
    fn std_floor_shrinks_the_scale_of_barely_moving_elements() {
        let (spec, target, pool) = small_data();
        let base = DemoCondConfig {
            finetune_steps: 5,
            ..small_config()
        };
        let floored = DemoCondConfig {
            std_floor: 1.0,
            ..base.clone()
        };
        let (a, _) = train(&spec, &target, &pool, &base, 3).unwrap();
        let (b, _) = train(&spec, &target, &pool, &floored, 3).unwrap();
        assert_eq!(a.mean, b.mean);
        let mut checked = 0;
        for (&ia, &ib) in a.inv_std.iter().zip(&b.inv_std) {
            if ia == 1.0 && ib == 1.0 {
                continue; // no spread: passes through either way
            }
            checked += 1;
            let sd = 1.0 / ia as f64;
            let want = 1.0 / (sd * sd + 1.0).sqrt();
            assert!((ib as f64 - want).abs() < 1e-4 * want, "{ia} {ib}");
        }
        assert!(checked > 0, "the grid's demos spread in some element");
        for bad in [-1.0, f64::NAN] {
            let cfg = DemoCondConfig {
                std_floor: bad,
                ..base.clone()
            };
            assert!(train(&spec, &target, &pool, &cfg, 3).is_err(), "{bad}");
        }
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
