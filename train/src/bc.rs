//! Behaviour cloning on the target demos: pretraining, and minibatches for the auxiliary
//! loss (the paper's Eq. 4) inside PPO.

use rand::RngExt;

use mpg_nn::Act;

use crate::backprop::{BcRows, BcScratch, Nets, bc_grads, relu_acts, relu_net};
use crate::config::{BcConfig, BcLoss};
use crate::error::{Result, TrainError};
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActionKind, ActorCritic};
use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;

/// The (observation, action) pairs of the target demos.
#[derive(Debug, Clone)]
pub struct Demos {
    obs: Vec<f32>,
    actions: Vec<f32>,
    obs_dim: usize,
    act_dim: usize,
}

impl Demos {
    /// Every step of `data`, checked against `spec` (widths, finite values, valid choices).
    pub fn from_dataset(data: &Dataset, spec: &EnvSpec) -> Result<Self> {
        let (od, ad) = (spec.obs_dim(), spec.act_dim());
        if data.obs_dim != od || data.act_dim != ad {
            return Err(TrainError::InvalidInput(format!(
                "demos have obs/act widths {}/{}, {} has {od}/{ad}",
                data.obs_dim, data.act_dim, spec.id
            )));
        }
        let n = data.num_steps();
        if n == 0 {
            return Err(TrainError::InvalidInput("the demo set is empty".into()));
        }
        if data.observations.len() != n * od || data.actions.len() != n * ad {
            return Err(TrainError::InvalidInput(
                "demo arrays do not match their step count".into(),
            ));
        }
        if data
            .observations
            .iter()
            .chain(&data.actions)
            .any(|v| !v.is_finite())
        {
            return Err(TrainError::InvalidInput(
                "demos contain NaN or infinity".into(),
            ));
        }
        if let ActionKind::Discrete { n: k } = ActionKind::from_space(&spec.action_space)?
            && let Some(a) = data
                .actions
                .iter()
                .find(|&&a| a.fract() != 0.0 || a < 0.0 || a as usize >= k)
        {
            return Err(TrainError::InvalidInput(format!(
                "demo action {a} is not in 0..{k}"
            )));
        }
        Ok(Demos {
            obs: data.observations.clone(),
            actions: data.actions.clone(),
            obs_dim: od,
            act_dim: ad,
        })
    }

    /// Number of (observation, action) pairs.
    pub fn len(&self) -> usize {
        self.obs.len() / self.obs_dim.max(1)
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Raw observations, `len × obs_dim`.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// A minibatch drawn uniformly with replacement into plain buffers: normalised
    /// observations, and actions as stored.
    pub fn sample_into(
        &self,
        batch: usize,
        rng: &mut impl rand::Rng,
        norm: &ObsNormalizer,
        nobs: &mut Vec<f32>,
        act: &mut Vec<f32>,
    ) {
        let (od, ad, n) = (self.obs_dim, self.act_dim, self.len());
        let mut raw = Vec::with_capacity(batch * od);
        act.clear();
        for _ in 0..batch {
            let i = rng.random_range(0..n);
            raw.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            act.extend_from_slice(&self.actions[i * ad..(i + 1) * ad]);
        }
        nobs.clear();
        nobs.resize(raw.len(), 0.0);
        norm.apply(&raw, nobs);
    }
}

/// What BC pretraining reports.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct BcStats {
    /// Gradient steps taken.
    pub steps: usize,
    /// Mean loss over the first 10% of steps.
    pub initial_loss: f64,
    /// Mean loss over the last 10% of steps.
    pub final_loss: f64,
}

/// Pretrain the policy on the demos with its own Adam (learning rate `config.lr`), on the
/// hand-written passes of the `backprop` module (Maze2D's 10 000 steps took ~20 s through
/// candle's graph): the MSE on the mean (Box), the cross-entropy (Discrete), or the Gaussian
/// NLL (Box with [`BcLoss::Nll`], which fits the log-std too).
pub fn pretrain(
    ac: &mut ActorCritic,
    demos: &Demos,
    norm: &ObsNormalizer,
    config: &BcConfig,
    rng: &mut impl rand::Rng,
) -> Result<BcStats> {
    let steps = config.pretrain_steps;
    let nll = matches!(
        (ac.kind(), config.loss),
        (ActionKind::Continuous { .. }, BcLoss::Nll)
    );
    let mut opt = Adam::new(ac.actor_shapes(), config.lr);
    let kind = ac.kind().clone();
    let (actor_sizes, critic_sizes) = (ac.actor_sizes().to_vec(), ac.critic_sizes().to_vec());
    // The policy's own buffers train in place.
    let params = ac.params_mut().0;
    let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
    let layers = 2 * (actor_sizes.len() - 1);
    let mut ws = BcScratch::default();
    let (mut obs, mut act) = (Vec::new(), Vec::new());
    let mut losses = Vec::with_capacity(steps);
    for _ in 0..steps {
        demos.sample_into(config.batch_size, rng, norm, &mut obs, &mut act);
        grads.iter_mut().for_each(|g| g.fill(0.0));
        let nets = Nets {
            kind: &kind,
            actor_sizes: &actor_sizes,
            actor: params,
            critic_sizes: &critic_sizes,
            critic: &[],
        };
        let l = if nll {
            nll_grads(&nets, &obs, &act, &mut ws, &mut grads)?
        } else {
            pretrain_grads(&nets, &obs, &act, &mut ws, &mut grads[..layers])?
        };
        if !l.is_finite() {
            return Err(TrainError::Diverged(format!("BC loss is {l}")));
        }
        losses.push(l);
        opt.step_buffers(params, &grads, None)?;
    }
    Ok(stats(steps, &losses))
}

/// The actor of `nets` as a [`mpg_nn::Dense`] view, and the row count of `obs`.
fn actor_rows<'a>(
    nets: &Nets<'a>,
    acts: &'a [Act],
    obs: &[f32],
) -> Result<(mpg_nn::Dense<'a>, usize)> {
    let od = nets.actor_sizes[0];
    let nb = obs.len() / od.max(1);
    if nb == 0 || obs.len() != nb * od {
        return Err(TrainError::InvalidInput(
            "BC minibatch is empty or ragged".into(),
        ));
    }
    Ok((relu_net(nets.actor_sizes, acts, nets.actor)?, nb))
}

/// One BC pretraining minibatch: Eq. 4's unweighted loss over `obs`/`actions` (MSE on the
/// mean for Box, cross-entropy for Discrete) and its gradient added into `g_actor` (the
/// actor's layer buffers; a Box log-std gets none).
fn pretrain_grads(
    nets: &Nets<'_>,
    obs: &[f32],
    actions: &[f32],
    ws: &mut BcScratch,
    g_actor: &mut [Vec<f32>],
) -> Result<f64> {
    let acts = relu_acts(nets.actor_sizes);
    let (actor, nb) = actor_rows(nets, &acts, obs)?;
    let rows = BcRows {
        obs,
        actions,
        weight: 1.0,
        total: nb,
    };
    bc_grads(nets, &actor, &rows, ws, g_actor, false)
}

/// The Gaussian NLL of the demo actions, `mean −log π(a|s)` with `π = N(μ(s), e^{2 log σ})`,
/// and its gradient written into `g_actor` (the layers, then the log-std).
fn nll_grads(
    nets: &Nets<'_>,
    obs: &[f32],
    actions: &[f32],
    ws: &mut BcScratch,
    g_actor: &mut [Vec<f32>],
) -> Result<f64> {
    let acts = relu_acts(nets.actor_sizes);
    let (actor, nb) = actor_rows(nets, &acts, obs)?;
    let layers = 2 * (nets.actor_sizes.len() - 1);
    let ad = *nets.actor_sizes.last().unwrap_or(&0);
    let log_std = nets.actor.get(layers).filter(|l| l.len() == ad);
    let (Some(log_std), true) = (log_std, actions.len() == nb * ad && g_actor.len() > layers)
    else {
        return Err(TrainError::InvalidInput(
            "a Gaussian BC batch without its log-std or with ragged actions".into(),
        ));
    };
    actor.forward(obs, nb, &mut ws.tape);
    let inv: Vec<f32> = log_std.iter().map(|&l| (-l).exp()).collect();
    let (g_layers, g_ls) = g_actor.split_at_mut(layers);
    let g_ls = &mut g_ls[0];
    g_ls.fill(0.0);
    ws.d_head.clear();
    let mut loss = 0.0f64;
    let half_ln_2pi = 0.5 * crate::policy::LN_2PI as f64;
    for (mu, a) in ws
        .tape
        .output()
        .chunks_exact(ad)
        .zip(actions.chunks_exact(ad))
    {
        for j in 0..ad {
            let z = (a[j] - mu[j]) * inv[j];
            loss += 0.5 * (z as f64) * (z as f64) + log_std[j] as f64 + half_ln_2pi;
            ws.d_head.push(-z * inv[j] / nb as f32);
            g_ls[j] += (1.0 - z * z) / nb as f32;
        }
    }
    actor.backward_set(&mut ws.tape, &ws.d_head, g_layers, None);
    Ok(loss / nb as f64)
}

/// Mean losses over the first and the last 10% of the steps.
pub(crate) fn stats(steps: usize, losses: &[f64]) -> BcStats {
    let k = (steps / 10).max(1).min(steps.max(1));
    let mean = |s: &[f64]| {
        if s.is_empty() {
            f64::NAN
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        }
    };
    BcStats {
        steps,
        initial_loss: mean(&losses[..k.min(losses.len())]),
        final_loss: mean(&losses[losses.len().saturating_sub(k)..]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::candle_ref::{CandleAc, VarAdam, values};
    use crate::config::{ObsNorm, TrainConfig};
    use candle_core::{Device, Tensor};
    use mpg_envs::dataset::{GenerateConfig, generate};
    use rand::SeedableRng;

    /// Pretraining on candle's graph: the reference of the hand-written passes.
    fn pretrain_candle(
        ac: &CandleAc,
        demos: &Demos,
        norm: &ObsNormalizer,
        config: &BcConfig,
        rng: &mut impl rand::Rng,
    ) -> Result<BcStats> {
        let steps = config.pretrain_steps;
        let mut opt = VarAdam::new(ac.actor_vars(), config.lr);
        let mut losses = Vec::with_capacity(steps);
        let (mut nobs, mut act) = (Vec::new(), Vec::new());
        for _ in 0..steps {
            let b = config.batch_size;
            demos.sample_into(b, rng, norm, &mut nobs, &mut act);
            let obs = Tensor::from_slice(&nobs, (b, demos.obs_dim), &Device::Cpu)?;
            let act = ac.action_tensor(&act, b)?;
            let loss = ac.bc_loss(&obs, &act, config.loss)?;
            let l = loss.to_scalar::<f32>()? as f64;
            losses.push(l);
            opt.step(&loss.backward()?, None)?;
        }
        Ok(stats(steps, &losses))
    }

    /// The hand-written pretraining against candle's graph from the same start and the same
    /// minibatches: the losses agree step for step and the weights end where candle's do.
    fn hand_matches_candle(id: &str, loss: BcLoss) {
        let spec = mpg_envs::registry::spec(id, &Default::default()).unwrap();
        let gen_cfg = GenerateConfig {
            episodes: 2,
            ..Default::default()
        };
        let data = generate(id, &Default::default(), &gen_cfg, &|_| {}).unwrap();
        let demos = Demos::from_dataset(&data, &spec).unwrap();
        let config = TrainConfig {
            policy_hidden: vec![32, 32],
            critic_hidden: vec![8],
            ..Default::default()
        };
        let norm = ObsNormalizer::new(ObsNorm::Bounds, &spec.observation_space).unwrap();
        let bc = BcConfig {
            pretrain_steps: 200,
            loss,
            ..config.bc.clone()
        };
        let run = |hand: bool| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let mut ac = ActorCritic::new(&spec, &config, &mut rng).unwrap();
            if hand {
                let st = pretrain(&mut ac, &demos, &norm, &bc, &mut rng).unwrap();
                (st, ac.actor_params().concat())
            } else {
                let cand = CandleAc::new(&ac).unwrap();
                let st = pretrain_candle(&cand, &demos, &norm, &bc, &mut rng).unwrap();
                (st, values(&cand.actor_vars()).concat())
            }
        };
        let ((sh, wh), (sc, wc)) = (run(true), run(false));
        assert!(sh.final_loss < sh.initial_loss, "{id}: {sh:?}");
        for (a, b) in [
            (sh.initial_loss, sc.initial_loss),
            (sh.final_loss, sc.final_loss),
        ] {
            assert!(
                (a - b).abs() <= 1e-3 * b.abs().max(1e-3),
                "{id}: {a} vs {b}"
            );
        }
        let worst = wh
            .iter()
            .zip(&wc)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "{id}: weights differ by {worst}");
    }

    #[test]
    fn hand_written_gaussian_nll_pretraining_matches_candle() {
        hand_matches_candle("MPG-Maze2D-v0", BcLoss::Nll);
    }

    #[test]
    fn hand_written_pretraining_matches_candle_for_box_actions() {
        hand_matches_candle("MPG-Maze2D-v0", BcLoss::Mse);
    }

    #[test]
    fn hand_written_pretraining_matches_candle_for_discrete_actions() {
        hand_matches_candle("MPG-GridCorners-BottomLeft-v0", BcLoss::Mse);
    }
}
