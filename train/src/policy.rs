//! The actor-critic: a Gaussian policy with state-independent log-std for Box actions, a
//! categorical policy for Discrete actions, a separate critic, and their fast snapshot.

use std::collections::HashMap;

use candle_core::{D, DType, Device, Tensor, Var};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{BcLoss, TrainConfig};
use crate::error::{Result, TrainError};
use crate::nn::{FastMlp, Mlp, Scratch};
use crate::normalize::ObsNormalizer;
use mpg_envs::{EnvSpec, Space};

/// `ln(2π)`.
pub(crate) const LN_2PI: f32 = 1.837_877_1;

/// The action space as the policy sees it.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionKind {
    /// A box: the policy samples unbounded Gaussians; the env gets them clipped to the bounds.
    Continuous {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
    /// `n` choices.
    Discrete {
        /// Number of choices.
        n: usize,
    },
}

impl ActionKind {
    /// From an env's action space.
    pub fn from_space(space: &Space) -> Result<Self> {
        match space {
            Space::Box { low, high } => Ok(ActionKind::Continuous {
                low: low.clone(),
                high: high.clone(),
            }),
            Space::Discrete { n } if *n >= 1 => Ok(ActionKind::Discrete { n: *n as usize }),
            Space::Discrete { n } => Err(TrainError::InvalidInput(format!(
                "Discrete({n}) has no actions"
            ))),
        }
    }

    /// Floats per action in env buffers.
    pub fn act_dim(&self) -> usize {
        match self {
            ActionKind::Continuous { low, .. } => low.len(),
            ActionKind::Discrete { .. } => 1,
        }
    }

    /// Width of the policy network's output (means or logits).
    pub fn head_dim(&self) -> usize {
        match self {
            ActionKind::Continuous { low, .. } => low.len(),
            ActionKind::Discrete { n } => *n,
        }
    }
}

/// Log-density of a diagonal Gaussian at `a`, summed over dimensions.
pub fn gaussian_log_prob(a: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    a.iter()
        .zip(mean)
        .zip(log_std)
        .map(|((&a, &m), &ls)| {
            let z = (a - m) * (-ls).exp();
            -0.5 * z * z - ls - 0.5 * LN_2PI
        })
        .sum()
}

/// Entropy of a diagonal Gaussian.
pub fn gaussian_entropy(log_std: &[f32]) -> f32 {
    log_std.iter().map(|&ls| ls + 0.5 * (1.0 + LN_2PI)).sum()
}

/// `log softmax(logits)` into `out`, computed stably.
pub fn log_softmax(logits: &[f32], out: &mut [f32]) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lse = max + logits.iter().map(|&l| (l - max).exp()).sum::<f32>().ln();
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = l - lse;
    }
}

/// The trainable actor-critic.
#[derive(Debug)]
pub struct ActorCritic {
    kind: ActionKind,
    obs_dim: usize,
    actor: Mlp,
    log_std: Option<Var>,
    critic: Mlp,
    dev: Device,
}

/// Per-sample outputs of [`ActorCritic::evaluate`], each `[batch]`.
pub struct Evaluated {
    /// Log-probability of the given actions.
    pub log_prob: Tensor,
    /// Entropy of the action distribution.
    pub entropy: Tensor,
    /// Critic value.
    pub value: Tensor,
}

impl ActorCritic {
    /// A fresh actor-critic for `spec`, initialised from `rng`.
    pub fn new(spec: &EnvSpec, config: &TrainConfig, rng: &mut impl rand::Rng) -> Result<Self> {
        let dev = Device::Cpu;
        let kind = ActionKind::from_space(&spec.action_space)?;
        let obs_dim = spec.obs_dim();
        let mut sizes = vec![obs_dim];
        sizes.extend(&config.policy_hidden);
        sizes.push(kind.head_dim());
        let actor = Mlp::new(&sizes, 0.01, rng, &dev)?;
        let mut sizes = vec![obs_dim];
        sizes.extend(&config.critic_hidden);
        sizes.push(1);
        let critic = Mlp::new(&sizes, 1.0, rng, &dev)?;
        let log_std = match &kind {
            ActionKind::Continuous { low, .. } => Some(Var::from_tensor(&Tensor::from_vec(
                vec![config.ppo.init_std.ln() as f32; low.len()],
                low.len(),
                &dev,
            )?)?),
            ActionKind::Discrete { .. } => None,
        };
        Ok(ActorCritic {
            kind,
            obs_dim,
            actor,
            log_std,
            critic,
            dev,
        })
    }

    /// The action space.
    pub fn kind(&self) -> &ActionKind {
        &self.kind
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The device tensors live on.
    pub fn device(&self) -> &Device {
        &self.dev
    }

    /// The policy's variables (network and log-std).
    pub fn actor_vars(&self) -> Vec<Var> {
        let mut v = self.actor.vars();
        v.extend(self.log_std.iter().cloned());
        v
    }

    /// The actor network's layer widths (observation width first, head last).
    pub fn actor_sizes(&self) -> Vec<usize> {
        self.actor.sizes()
    }

    /// The critic network's layer widths.
    pub fn critic_sizes(&self) -> Vec<usize> {
        self.critic.sizes()
    }

    /// The critic's variables.
    pub fn critic_vars(&self) -> Vec<Var> {
        self.critic.vars()
    }

    /// Actions in the layout [`ActorCritic::evaluate`] takes: `[batch, act_dim]` f32 for
    /// Box, `[batch]` u32 for Discrete.
    pub fn action_tensor(&self, actions: &[f32], batch: usize) -> Result<Tensor> {
        match &self.kind {
            ActionKind::Continuous { low, .. } => {
                Ok(Tensor::from_slice(actions, (batch, low.len()), &self.dev)?)
            }
            ActionKind::Discrete { n } => {
                let idx = actions
                    .iter()
                    .map(|&a| {
                        if a.fract() == 0.0 && a >= 0.0 && (a as usize) < *n {
                            Ok(a as u32)
                        } else {
                            Err(TrainError::InvalidInput(format!(
                                "discrete action {a} is not in 0..{n}"
                            )))
                        }
                    })
                    .collect::<Result<Vec<u32>>>()?;
                Ok(Tensor::from_vec(idx, batch, &self.dev)?)
            }
        }
    }

    /// Log-probability, entropy and value for normalised `obs [batch, obs_dim]` and `actions`
    /// (from [`ActorCritic::action_tensor`]).
    pub fn evaluate(&self, obs: &Tensor, actions: &Tensor) -> Result<Evaluated> {
        let head = self.actor.forward(obs)?;
        let batch = obs.dim(0)?;
        let (log_prob, entropy) = match (&self.kind, &self.log_std) {
            (ActionKind::Continuous { low, .. }, Some(log_std)) => {
                let ad = low.len();
                let ls = log_std.as_tensor();
                let z = actions
                    .broadcast_sub(&head)?
                    .broadcast_mul(&ls.neg()?.exp()?)?;
                let lp = z
                    .sqr()?
                    .affine(-0.5, 0.0)?
                    .broadcast_sub(ls)?
                    .sum(1)?
                    .affine(1.0, -0.5 * LN_2PI as f64 * ad as f64)?;
                let ent = ls
                    .sum_all()?
                    .affine(1.0, 0.5 * (1.0 + LN_2PI as f64) * ad as f64)?
                    .broadcast_as(batch)?
                    .contiguous()?;
                (lp, ent)
            }
            (ActionKind::Discrete { .. }, _) => {
                let logp = candle_nn::ops::log_softmax(&head, D::Minus1)?;
                let lp = logp.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?;
                let ent = logp.exp()?.mul(&logp)?.sum(1)?.neg()?;
                (lp, ent)
            }
            (ActionKind::Continuous { .. }, None) => {
                return Err(TrainError::InvalidInput(
                    "a Box policy without its log-std".into(),
                ));
            }
        };
        let value = self.critic.forward(obs)?.squeeze(1)?;
        Ok(Evaluated {
            log_prob,
            entropy,
            value,
        })
    }

    /// The actor's output on normalised `obs`: Gaussian means (Box) or logits (Discrete).
    #[cfg(test)]
    pub(crate) fn actor_head(&self, obs: &Tensor) -> Result<Tensor> {
        self.actor.forward(obs)
    }

    /// The behaviour-cloning loss on normalised `obs` and demo `actions`: Eq. 4's
    /// `‖a − μ(s)‖²` (or the Gaussian NLL) for Box, cross-entropy for Discrete.
    pub fn bc_loss(&self, obs: &Tensor, actions: &Tensor, loss: BcLoss) -> Result<Tensor> {
        match (&self.kind, loss) {
            (ActionKind::Continuous { .. }, BcLoss::Mse) => {
                let mean = self.actor.forward(obs)?;
                Ok(actions.sub(&mean)?.sqr()?.sum(1)?.mean_all()?)
            }
            _ => Ok(self
                .evaluate_actor_log_prob(obs, actions)?
                .neg()?
                .mean_all()?),
        }
    }

    fn evaluate_actor_log_prob(&self, obs: &Tensor, actions: &Tensor) -> Result<Tensor> {
        let head = self.actor.forward(obs)?;
        match (&self.kind, &self.log_std) {
            (ActionKind::Continuous { low, .. }, Some(log_std)) => {
                let ls = log_std.as_tensor();
                let z = actions
                    .broadcast_sub(&head)?
                    .broadcast_mul(&ls.neg()?.exp()?)?;
                Ok(z.sqr()?
                    .affine(-0.5, 0.0)?
                    .broadcast_sub(ls)?
                    .sum(1)?
                    .affine(1.0, -0.5 * LN_2PI as f64 * low.len() as f64)?)
            }
            (ActionKind::Discrete { .. }, _) => {
                let logp = candle_nn::ops::log_softmax(&head, D::Minus1)?;
                Ok(logp.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)?)
            }
            (ActionKind::Continuous { .. }, None) => Err(TrainError::InvalidInput(
                "a Box policy without its log-std".into(),
            )),
        }
    }

    /// Named tensors of every weight, for a checkpoint.
    pub fn named(&self) -> Vec<(String, Tensor)> {
        let mut out = self.actor.named("actor");
        out.extend(self.critic.named("critic"));
        if let Some(ls) = &self.log_std {
            out.push(("log_std".into(), ls.as_tensor().clone()));
        }
        out
    }

    /// Load weights saved by [`ActorCritic::named`]; every shape must match.
    pub fn load(&self, tensors: &HashMap<String, Tensor>) -> Result<()> {
        self.actor.load("actor", tensors)?;
        self.critic.load("critic", tensors)?;
        if let Some(ls) = &self.log_std {
            let src = tensors
                .get("log_std")
                .ok_or_else(|| TrainError::InvalidInput("checkpoint lacks `log_std`".into()))?;
            if src.dims() != ls.as_tensor().dims() {
                return Err(TrainError::InvalidInput(format!(
                    "`log_std` has shape {:?} in the checkpoint, {:?} here",
                    src.dims(),
                    ls.as_tensor().dims()
                )));
            }
            ls.set(&src.to_dtype(DType::F32)?)?;
        }
        Ok(())
    }

    /// An inference copy with the given observation scaling.
    pub fn snapshot(&self, norm: &ObsNormalizer) -> Result<PolicySnapshot> {
        let log_std = match &self.log_std {
            Some(ls) => ls.as_tensor().to_vec1::<f32>()?,
            None => Vec::new(),
        };
        Ok(PolicySnapshot {
            kind: self.kind.clone(),
            actor: self.actor.snapshot()?,
            critic: self.critic.snapshot()?,
            log_std,
            norm: norm.clone(),
            scratch: Scratch::default(),
            scratch_critic: Scratch::default(),
            nobs: Vec::new(),
            head: Vec::new(),
            one_obs: Vec::new(),
        })
    }
}

/// What [`PolicySnapshot::act`] writes per env.
#[derive(Debug, Default, Clone)]
pub struct ActOutput {
    /// The sampled action as the policy saw it (`batch × act_dim`; unclipped for Box).
    pub raw: Vec<f32>,
    /// The action sent to the env (clipped to the bounds for Box).
    pub env: Vec<f32>,
    /// Log-probability of `raw`.
    pub log_prob: Vec<f32>,
    /// Critic values of the observations.
    pub value: Vec<f32>,
}

/// A frozen copy of the policy (weights, log-std, observation scaling) for fast batched
/// inference: rollouts, evaluation, and any front door that only acts.
#[derive(Debug, Clone)]
pub struct PolicySnapshot {
    kind: ActionKind,
    actor: FastMlp,
    critic: FastMlp,
    log_std: Vec<f32>,
    norm: ObsNormalizer,
    scratch: Scratch,
    /// The critic's, so that `act` runs it beside the actor.
    scratch_critic: Scratch,
    nobs: Vec<f32>,
    head: Vec<f32>,
    one_obs: Vec<f32>,
}

impl PolicySnapshot {
    /// The action space.
    pub fn kind(&self) -> &ActionKind {
        &self.kind
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.actor.input_dim()
    }

    /// The log-std of the Gaussian (empty for Discrete).
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// Check `obs`, scale it into `nobs`, size `head`.
    fn prepare(&mut self, obs: &[f32], batch: usize) -> Result<()> {
        let od = self.obs_dim();
        if obs.len() != batch * od {
            return Err(TrainError::InvalidInput(format!(
                "{} observation values for {batch} rows of {od}",
                obs.len()
            )));
        }
        self.nobs.resize(batch * od, 0.0);
        self.norm.apply(obs, &mut self.nobs);
        self.head.resize(batch * self.kind.head_dim(), 0.0);
        Ok(())
    }

    fn run_actor(&mut self, obs: &[f32], batch: usize) -> Result<()> {
        self.prepare(obs, batch)?;
        self.scratch
            .forward(&self.actor, &self.nobs, batch, &mut self.head)
    }

    /// Critic values of `batch` raw observations.
    pub fn values(&mut self, obs: &[f32], batch: usize, out: &mut [f32]) -> Result<()> {
        let od = self.obs_dim();
        if obs.len() != batch * od || out.len() != batch {
            return Err(TrainError::InvalidInput(format!(
                "values: {} observation values and {} outputs for {batch} rows of {od}",
                obs.len(),
                out.len()
            )));
        }
        self.nobs.resize(batch * od, 0.0);
        self.norm.apply(obs, &mut self.nobs);
        self.scratch.forward(&self.critic, &self.nobs, batch, out)
    }

    /// Act on `batch` raw observations. `deterministic` takes the mean (Box, then clipped) or
    /// the most likely choice (Discrete); otherwise actions are sampled from `rng`. Values
    /// are filled only when `with_values`.
    pub fn act(
        &mut self,
        obs: &[f32],
        batch: usize,
        deterministic: bool,
        with_values: bool,
        rng: &mut impl rand::Rng,
        out: &mut ActOutput,
    ) -> Result<()> {
        if with_values && rayon::current_thread_index().is_some() {
            // Actor and critic read the same inputs and nothing of each other: one thread
            // each (a rollout step's forward over 8 envs is ~25 µs; a join costs ~2 µs from a
            // pool thread, as the trainer's rollout runs, but ~11 from outside one, so other
            // callers keep one thread). The sampling below stays in order: the same bits.
            self.prepare(obs, batch)?;
            out.value.resize(batch, 0.0);
            let PolicySnapshot {
                actor,
                critic,
                scratch,
                scratch_critic,
                nobs,
                head,
                ..
            } = self;
            // A plain join: both halves keep the floating-point mode of a thread that does
            // not flush subnormals, as the forward on one thread did.
            let (a, c) = rayon::join(
                || scratch.forward(actor, nobs, batch, head),
                || scratch_critic.forward(critic, nobs, batch, &mut out.value),
            );
            a?;
            c?;
        } else {
            self.run_actor(obs, batch)?;
            if with_values {
                out.value.resize(batch, 0.0);
                let od = self.obs_dim();
                self.scratch.forward(
                    &self.critic,
                    &self.nobs[..batch * od],
                    batch,
                    &mut out.value,
                )?;
            }
        }
        let ad = self.kind.act_dim();
        out.raw.resize(batch * ad, 0.0);
        out.env.resize(batch * ad, 0.0);
        out.log_prob.resize(batch, 0.0);
        match &self.kind {
            ActionKind::Continuous { low, high } => {
                for b in 0..batch {
                    let mean = &self.head[b * ad..(b + 1) * ad];
                    let mut lp = 0.0;
                    for i in 0..ad {
                        let ls = self.log_std[i];
                        let eps: f32 = if deterministic {
                            0.0
                        } else {
                            StandardNormal.sample(rng)
                        };
                        let a = mean[i] + ls.exp() * eps;
                        out.raw[b * ad + i] = a;
                        out.env[b * ad + i] = a.clamp(low[i], high[i]);
                        // (a − μ)/σ is exactly ε: no division on the hot path.
                        lp += -0.5 * eps * eps - ls - 0.5 * LN_2PI;
                    }
                    out.log_prob[b] = lp;
                }
            }
            ActionKind::Discrete { n } => {
                let n = *n;
                let mut logp = vec![0.0f32; n];
                for b in 0..batch {
                    log_softmax(&self.head[b * n..(b + 1) * n], &mut logp);
                    let choice = if deterministic {
                        let mut best = 0;
                        for k in 1..n {
                            if logp[k] > logp[best] {
                                best = k;
                            }
                        }
                        best
                    } else {
                        let u: f32 = rng.random();
                        let mut acc = 0.0;
                        let mut pick = n - 1;
                        for (k, &l) in logp.iter().enumerate() {
                            acc += l.exp();
                            if u < acc {
                                pick = k;
                                break;
                            }
                        }
                        pick
                    };
                    out.raw[b] = choice as f32;
                    out.env[b] = choice as f32;
                    out.log_prob[b] = logp[choice];
                }
            }
        }
        Ok(())
    }
}

impl mpg_envs::Policy for PolicySnapshot {
    fn reset(&mut self, _seed: u64) {}

    /// The deterministic action (mean, clipped; or the most likely choice).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        let ad = self.kind.act_dim();
        if action.len() != ad {
            return Err(mpg_envs::EnvError::Shape {
                what: "action",
                expected: ad,
                got: action.len(),
            });
        }
        let mut out = ActOutput::default();
        self.one_obs.clear();
        self.one_obs.extend_from_slice(obs);
        let one = std::mem::take(&mut self.one_obs);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let r = PolicySnapshot::act(self, &one, 1, true, false, &mut rng, &mut out);
        self.one_obs = one;
        r.map_err(|e| mpg_envs::EnvError::InvalidValue(e.to_string()))?;
        action.copy_from_slice(&out.env);
        Ok(())
    }
}

use rand::SeedableRng;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_log_prob_matches_closed_form() {
        // N(0.5, 0.2²) at 0.8 and N(-1, 1) at 0: ln φ by hand.
        let ls = [0.2f32.ln(), 0.0];
        let lp = gaussian_log_prob(&[0.8, 0.0], &[0.5, -1.0], &ls);
        let z1: f64 = (0.8 - 0.5) / 0.2;
        let want = -0.5 * z1 * z1 - 0.2f64.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            + (-0.5 - 0.5 * (2.0 * std::f64::consts::PI).ln());
        assert!((lp as f64 - want).abs() < 1e-5, "{lp} vs {want}");
        let h = gaussian_entropy(&ls);
        let want_h = 0.2f64.ln() + 1.0 + (2.0 * std::f64::consts::PI).ln();
        assert!((h as f64 - want_h).abs() < 1e-5);
    }

    #[test]
    fn acting_on_a_pool_thread_gives_the_same_bits() {
        let cfg = TrainConfig::default();
        let spec = mpg_envs::registry::spec("MPG-DoorLock-v0", &Default::default()).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let ac = ActorCritic::new(&spec, &cfg, &mut rng).unwrap();
        let norm = ObsNormalizer::new(cfg.obs_norm, &spec.observation_space).unwrap();
        let od = spec.obs_dim();
        let obs: Vec<f32> = (0..8 * od)
            .map(|i| ((i * 37) % 11) as f32 / 5.0 - 1.0)
            .collect();
        let act = |on_pool: bool| {
            let mut snap = ac.snapshot(&norm).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
            let mut out = ActOutput::default();
            let mut go = || snap.act(&obs, 8, false, true, &mut rng, &mut out).unwrap();
            if on_pool {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    .build()
                    .unwrap()
                    .install(go);
            } else {
                go();
            }
            [out.raw, out.env, out.log_prob, out.value]
                .iter()
                .flatten()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(act(true), act(false));
    }

    #[test]
    fn candle_and_fast_paths_agree() {
        let cfg = TrainConfig::default();
        for id in ["MPG-Maze2D-v0", "MPG-GridCorners-BottomLeft-v0"] {
            let spec = mpg_envs::registry::spec(id, &Default::default()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let ac = ActorCritic::new(&spec, &cfg, &mut rng).unwrap();
            let norm = ObsNormalizer::new(cfg.obs_norm, &spec.observation_space).unwrap();
            let mut snap = ac.snapshot(&norm).unwrap();
            let od = spec.obs_dim();
            let obs: Vec<f32> = (0..4 * od).map(|i| 1.0 + (i % 5) as f32).collect();
            let mut out = ActOutput::default();
            snap.act(&obs, 4, false, true, &mut rng, &mut out).unwrap();
            let mut nobs = vec![0.0; obs.len()];
            norm.apply(&obs, &mut nobs);
            let ot = Tensor::from_vec(nobs, (4, od), ac.device()).unwrap();
            let at = ac.action_tensor(&out.raw, 4).unwrap();
            let ev = ac.evaluate(&ot, &at).unwrap();
            let lp = ev.log_prob.to_vec1::<f32>().unwrap();
            let v = ev.value.to_vec1::<f32>().unwrap();
            for b in 0..4 {
                assert!(
                    (lp[b] - out.log_prob[b]).abs() < 1e-4,
                    "{id}: {lp:?} {:?}",
                    out.log_prob
                );
                assert!((v[b] - out.value[b]).abs() < 1e-4);
            }
            let ent = ev.entropy.to_vec1::<f32>().unwrap();
            if spec.action_space.is_discrete() {
                // A fresh policy's logits are ≈ 0: nearly uniform over 4 choices.
                assert!((ent[0] - 4f32.ln()).abs() < 0.01, "{ent:?}");
            } else {
                let want = gaussian_entropy(snap.log_std());
                assert!((ent[0] - want).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn categorical_sampling_follows_the_probabilities() {
        let logits = [0.0f32, (3.0f32).ln(), f32::NEG_INFINITY, 0.0];
        let mut lp = [0.0; 4];
        log_softmax(&logits, &mut lp);
        let p: Vec<f32> = lp.iter().map(|l| l.exp()).collect();
        assert!((p[0] - 0.2).abs() < 1e-6 && (p[1] - 0.6).abs() < 1e-6 && p[2] == 0.0);
    }
}
