//! The actor-critic: a Gaussian policy with state-independent log-std for Box actions, a
//! categorical policy for Discrete actions, a separate critic, as flat buffers that train in
//! place, act (through [`Dense`] views, in rollouts with no copy) and are saved.

use mpg_nn::{Act, Dense, Tape};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::backprop::relu_acts;
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::nn::{init_mlp, invalid_input, mlp_shapes};
use crate::normalize::ObsNormalizer;
use crate::weights::{Named, Tensors};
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

/// The trainable actor-critic, as the flat buffers that train, act and are saved.
#[derive(Debug, Clone)]
pub struct ActorCritic {
    kind: ActionKind,
    actor_sizes: Vec<usize>,
    critic_sizes: Vec<usize>,
    actor_acts: Vec<Act>,
    critic_acts: Vec<Act>,
    /// The actor's layers (weight, bias per layer), then (Box) the log-std.
    actor: Vec<Vec<f32>>,
    /// The critic's layers.
    critic: Vec<Vec<f32>>,
}

impl ActorCritic {
    /// A fresh actor-critic for `spec`, initialised from `rng`: the actor's layers, then
    /// the critic's (see [`init_mlp`]); the log-std starts at `ln(init_std)`.
    pub fn new(spec: &EnvSpec, config: &TrainConfig, rng: &mut impl rand::Rng) -> Result<Self> {
        let kind = ActionKind::from_space(&spec.action_space)?;
        let obs_dim = spec.obs_dim();
        let mut actor_sizes = vec![obs_dim];
        actor_sizes.extend(&config.policy_hidden);
        actor_sizes.push(kind.head_dim());
        let mut actor = init_mlp(&actor_sizes, 0.01, rng)?;
        let mut critic_sizes = vec![obs_dim];
        critic_sizes.extend(&config.critic_hidden);
        critic_sizes.push(1);
        let critic = init_mlp(&critic_sizes, 1.0, rng)?;
        if let ActionKind::Continuous { low, .. } = &kind {
            actor.push(vec![config.ppo.init_std.ln() as f32; low.len()]);
        }
        Ok(ActorCritic {
            kind,
            actor_acts: relu_acts(&actor_sizes),
            critic_acts: relu_acts(&critic_sizes),
            actor_sizes,
            critic_sizes,
            actor,
            critic,
        })
    }

    /// The action space.
    pub fn kind(&self) -> &ActionKind {
        &self.kind
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.actor_sizes[0]
    }

    /// The actor network's layer widths (observation width first, head last).
    pub fn actor_sizes(&self) -> &[usize] {
        &self.actor_sizes
    }

    /// The critic network's layer widths.
    pub fn critic_sizes(&self) -> &[usize] {
        &self.critic_sizes
    }

    /// The policy's buffers: per layer weight `[in, out]` and bias, then (Box) the log-std.
    pub fn actor_params(&self) -> &[Vec<f32>] {
        &self.actor
    }

    /// The critic's buffers, per layer weight then bias.
    pub fn critic_params(&self) -> &[Vec<f32>] {
        &self.critic
    }

    /// Both sets of buffers, to train in place (their lengths must stay).
    pub fn params_mut(&mut self) -> (&mut [Vec<f32>], &mut [Vec<f32>]) {
        (&mut self.actor, &mut self.critic)
    }

    /// The shapes of [`ActorCritic::actor_params`].
    pub fn actor_shapes(&self) -> Vec<Vec<usize>> {
        let mut s = mlp_shapes(&self.actor_sizes);
        if let ActionKind::Continuous { low, .. } = &self.kind {
            s.push(vec![low.len()]);
        }
        s
    }

    /// The shapes of [`ActorCritic::critic_params`].
    pub fn critic_shapes(&self) -> Vec<Vec<usize>> {
        mlp_shapes(&self.critic_sizes)
    }

    /// The weights as the hand-written passes read them, with `actor` in place of the
    /// actor's own buffers (the weight average acts and is saved this way).
    pub(crate) fn nets_with<'a>(&'a self, actor: &'a [Vec<f32>]) -> Result<PolicyNets<'a>> {
        let layers = 2 * (self.actor_sizes.len() - 1);
        let head = |p: &'a [Vec<f32>], sizes: &'a [usize], acts: &'a [Act]| {
            p.get(..2 * (sizes.len() - 1))
                .ok_or_else(|| TrainError::InvalidInput("too few parameter buffers".into()))
                .and_then(|p| Dense::new(sizes, acts, p).map_err(invalid_input))
        };
        Ok(PolicyNets {
            kind: &self.kind,
            actor: head(actor, &self.actor_sizes, &self.actor_acts)?,
            critic: head(&self.critic, &self.critic_sizes, &self.critic_acts)?,
            log_std: actor.get(layers).map_or(&[], |v| v.as_slice()),
        })
    }

    /// Named tensors of every weight, with `actor` as the actor's buffers: the layout of
    /// `policy.safetensors` and of a checkpoint's weights.
    pub(crate) fn named_with<'a>(&'a self, actor: &'a [Vec<f32>]) -> Vec<Named<'a>> {
        let mut out = Vec::new();
        let nets = [
            ("actor", actor, &self.actor_sizes),
            ("critic", self.critic.as_slice(), &self.critic_sizes),
        ];
        for (prefix, params, sizes) in nets {
            for (l, shape) in mlp_shapes(sizes).chunks(2).enumerate() {
                let kinds = [("weight", &shape[0]), ("bias", &shape[1])];
                for (k, (what, shape)) in kinds.into_iter().enumerate() {
                    out.push((
                        format!("{prefix}.{l}.{what}"),
                        shape.clone(),
                        params[2 * l + k].as_slice(),
                    ));
                }
            }
        }
        if let ActionKind::Continuous { low, .. } = &self.kind {
            let layers = 2 * (self.actor_sizes.len() - 1);
            out.push(("log_std".into(), vec![low.len()], actor[layers].as_slice()));
        }
        out
    }

    /// Named tensors of every weight, for a checkpoint.
    pub(crate) fn named(&self) -> Vec<Named<'_>> {
        self.named_with(&self.actor)
    }

    /// Load weights saved by [`ActorCritic::named`]; every shape must match.
    pub(crate) fn load(&mut self, tensors: &Tensors) -> Result<()> {
        let (ashapes, cshapes) = (self.actor_shapes(), self.critic_shapes());
        let mut loaded: Vec<Vec<f32>> = Vec::with_capacity(ashapes.len() + cshapes.len());
        for (name, shape, _) in self.named() {
            loaded.push(tensors.get(&name, &shape)?.to_vec());
        }
        let layers = 2 * (self.actor_sizes.len() - 1);
        let mut it = loaded.into_iter();
        for p in self.actor[..layers].iter_mut().chain(&mut self.critic) {
            *p = it.next().unwrap_or_default();
        }
        if let Some(ls) = self.actor.get_mut(layers) {
            *ls = it.next().unwrap_or_default();
        }
        Ok(())
    }

    /// An inference copy with the given observation scaling.
    pub fn snapshot(&self, norm: &ObsNormalizer) -> Result<PolicySnapshot> {
        self.clone().into_snapshot(norm)
    }

    /// [`ActorCritic::snapshot`] for a caller done with these weights: no second copy.
    pub fn into_snapshot(self, norm: &ObsNormalizer) -> Result<PolicySnapshot> {
        PolicySnapshot::new(self, norm.clone())
    }
}

/// The actor-critic's weights as [`Dense`] views over its buffers: what acts, in rollouts
/// (with no copy of the weights) and in a [`PolicySnapshot`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct PolicyNets<'a> {
    kind: &'a ActionKind,
    actor: Dense<'a>,
    critic: Dense<'a>,
    log_std: &'a [f32],
}

/// The buffers of an [`act`] between calls: the scaled observations and the two forwards.
#[derive(Debug, Default)]
pub(crate) struct ActScratch {
    nobs: Vec<f32>,
    actor: Tape,
    critic: Tape,
}

impl Clone for ActScratch {
    /// Fresh buffers: nothing in them outlives a call.
    fn clone(&self) -> Self {
        ActScratch::default()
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
/// inference: evaluation, and any front door that only acts.
#[derive(Debug, Clone)]
pub struct PolicySnapshot {
    ac: ActorCritic,
    norm: ObsNormalizer,
    scratch: ActScratch,
    one_obs: Vec<f32>,
}

impl PolicySnapshot {
    /// `ac` acting on observations scaled by `norm`; its buffers are checked here.
    fn new(ac: ActorCritic, norm: ObsNormalizer) -> Result<Self> {
        ac.nets_with(ac.actor_params())?;
        Ok(PolicySnapshot {
            ac,
            norm,
            scratch: ActScratch::default(),
            one_obs: Vec::new(),
        })
    }

    /// The action space.
    pub fn kind(&self) -> &ActionKind {
        self.ac.kind()
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.ac.obs_dim()
    }

    /// The log-std of the Gaussian (empty for Discrete).
    pub fn log_std(&self) -> &[f32] {
        let layers = 2 * (self.ac.actor_sizes().len() - 1);
        self.ac
            .actor_params()
            .get(layers)
            .map_or(&[], |v| v.as_slice())
    }

    /// Critic values of `batch` raw observations.
    pub fn values(&mut self, obs: &[f32], batch: usize, out: &mut [f32]) -> Result<()> {
        let nets = self.ac.nets_with(self.ac.actor_params())?;
        values(&nets, &self.norm, &mut self.scratch, obs, batch, out)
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
        let nets = self.ac.nets_with(self.ac.actor_params())?;
        let how = ActHow {
            deterministic,
            with_values,
        };
        act(
            &nets,
            &self.norm,
            &mut self.scratch,
            obs,
            batch,
            how,
            rng,
            out,
        )
    }
}

/// Critic values of `batch` raw observations, through `nets` on `norm`'s scaling.
pub(crate) fn values(
    nets: &PolicyNets<'_>,
    norm: &ObsNormalizer,
    s: &mut ActScratch,
    obs: &[f32],
    batch: usize,
    out: &mut [f32],
) -> Result<()> {
    let od = nets.critic.sizes()[0];
    if obs.len() != batch * od || out.len() != batch {
        return Err(TrainError::InvalidInput(format!(
            "values: {} observation values and {} outputs for {batch} rows of {od}",
            obs.len(),
            out.len()
        )));
    }
    s.nobs.resize(batch * od, 0.0);
    norm.apply(obs, &mut s.nobs);
    nets.critic.forward(&s.nobs, batch, &mut s.critic);
    out.copy_from_slice(s.critic.output());
    Ok(())
}

/// How [`act`] acts: the mean or most likely choice instead of a sample, and whether it
/// fills the critic's values too.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ActHow {
    /// The mean (Box, then clipped) or the most likely choice (Discrete).
    pub(crate) deterministic: bool,
    /// Fill [`ActOutput::value`].
    pub(crate) with_values: bool,
}

/// Act on `batch` raw observations through `nets` (see [`PolicySnapshot::act`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn act(
    nets: &PolicyNets<'_>,
    norm: &ObsNormalizer,
    s: &mut ActScratch,
    obs: &[f32],
    batch: usize,
    how: ActHow,
    rng: &mut impl rand::Rng,
    out: &mut ActOutput,
) -> Result<()> {
    let od = nets.actor.sizes()[0];
    if obs.len() != batch * od {
        return Err(TrainError::InvalidInput(format!(
            "{} observation values for {batch} rows of {od}",
            obs.len()
        )));
    }
    s.nobs.resize(batch * od, 0.0);
    norm.apply(obs, &mut s.nobs);
    let ActScratch {
        nobs,
        actor: tape_a,
        critic: tape_c,
    } = s;
    if how.with_values && rayon::current_thread_index().is_some() {
        // Actor and critic read the same inputs and nothing of each other: one thread
        // each (a rollout step's forward over 8 envs is ~25 µs; a join costs ~2 µs from a
        // pool thread, as the trainer's rollout runs, but ~11 from outside one, so other
        // callers keep one thread). The sampling below stays in order: the same bits.
        // A plain join: both halves keep the floating-point mode of a thread that does
        // not flush subnormals, as the forward on one thread did.
        let (actor, critic) = (nets.actor, nets.critic);
        let nobs = &*nobs;
        rayon::join(
            || actor.forward(nobs, batch, tape_a),
            || critic.forward(nobs, batch, tape_c),
        );
    } else {
        nets.actor.forward(nobs, batch, tape_a);
        if how.with_values {
            nets.critic.forward(nobs, batch, tape_c);
        }
    }
    if how.with_values {
        out.value.resize(batch, 0.0);
        out.value.copy_from_slice(tape_c.output());
    }
    sample(nets, tape_a.output(), batch, how.deterministic, rng, out);
    Ok(())
}

/// Actions from the actor's `head` (means or logits, `batch` rows): sampled from `rng`
/// unless `deterministic`, with their log-probabilities.
fn sample(
    nets: &PolicyNets<'_>,
    head: &[f32],
    batch: usize,
    deterministic: bool,
    rng: &mut impl rand::Rng,
    out: &mut ActOutput,
) {
    let ad = nets.kind.act_dim();
    out.raw.resize(batch * ad, 0.0);
    out.env.resize(batch * ad, 0.0);
    out.log_prob.resize(batch, 0.0);
    match nets.kind {
        ActionKind::Continuous { low, high } => {
            for b in 0..batch {
                let mean = &head[b * ad..(b + 1) * ad];
                let mut lp = 0.0;
                for i in 0..ad {
                    let ls = nets.log_std[i];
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
                log_softmax(&head[b * n..(b + 1) * n], &mut logp);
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
}

impl mpg_envs::Policy for PolicySnapshot {
    fn reset(&mut self, _seed: u64) {}

    /// The deterministic action (mean, clipped; or the most likely choice).
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        let ad = self.kind().act_dim();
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
    use crate::candle_ref::CandleAc;
    use candle_core::{Device, Tensor};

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
            let cand = CandleAc::new(&ac).unwrap();
            let ot = Tensor::from_vec(nobs, (4, od), &Device::Cpu).unwrap();
            let at = cand.action_tensor(&out.raw, 4).unwrap();
            let ev = cand.evaluate(&ot, &at).unwrap();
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
