//! PEMIRL's policy side: PPO's update, evaluation conditioned on a context, and the saved
//! policy with the context and the z-scoring folded into its first layers.

use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use mpg_envs::dataset::write_atomic;
use mpg_envs::{EnvOptions, EnvSpec};

use super::Zscore;
use crate::backprop;
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::eval::{EvalStats, Evaluator};
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActOutput, ActorCritic, PolicySnapshot};
use crate::trainer::{UpdateStats, loss_weights, standardize};
use crate::weights::safetensors_bytes;

/// The policy acting on one task's context, as an [`mpg_envs::Policy`] (evaluation).
pub(super) struct ContextPolicy {
    snap: PolicySnapshot,
    z: Zscore,
    ctx: Vec<f32>,
    x: Vec<f32>,
    out: ActOutput,
    rng: ChaCha8Rng,
}

impl ContextPolicy {
    /// `ac` acting on `[z(s), ctx]`, deterministic.
    pub(super) fn new(
        ac: &ActorCritic,
        identity: &ObsNormalizer,
        z: &Zscore,
        ctx: Vec<f32>,
    ) -> Result<Self> {
        Ok(ContextPolicy {
            snap: ac.snapshot(identity)?,
            z: z.clone(),
            ctx,
            x: Vec::new(),
            out: ActOutput::default(),
            rng: ChaCha8Rng::seed_from_u64(0),
        })
    }
}

impl mpg_envs::Policy for ContextPolicy {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> mpg_envs::Result<()> {
        self.x.clear();
        self.z.apply(obs, &mut self.x);
        self.x.extend_from_slice(&self.ctx);
        self.snap
            .act(&self.x, 1, true, false, &mut self.rng, &mut self.out)
            .map_err(|e| mpg_envs::EnvError::InvalidValue(e.to_string()))?;
        action.copy_from_slice(&self.out.env);
        Ok(())
    }
}

/// A rollout as PPO's update reads it: policy inputs, raw actions, their log-probabilities,
/// advantages and returns.
pub(super) struct PpoRollout<'a> {
    pub(super) x: &'a [f32],
    pub(super) raw: &'a [f32],
    pub(super) logp: &'a [f32],
    pub(super) adv: &'a [f32],
    pub(super) ret: &'a [f32],
}

/// PPO's clipped update on the rollout, as the trainer's (no BC term); `at` is (iteration,
/// iterations) for the learning-rate schedule.
pub(super) fn ppo_update(
    ac: &mut ActorCritic,
    (opt_p, opt_c): (&mut Adam, &mut Adam),
    train: &TrainConfig,
    (it, iterations): (u64, u64),
    r: &PpoRollout<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<UpdateStats> {
    let (x, raw, logp, adv, ret) = (r.x, r.raw, r.logp, r.adv, r.ret);
    let cfg = &train.ppo;
    let factor = cfg.lr_schedule.factor(it, iterations);
    opt_p.lr = cfg.policy_lr * factor;
    opt_c.lr = cfg.critic_lr * factor;
    let total = logp.len();
    let xw = x.len() / total.max(1);
    let ad = raw.len() / total.max(1);
    let mut adv = adv.to_vec();
    if cfg.normalize_advantage {
        standardize(&mut adv);
    }
    let weights = loss_weights(cfg);
    let zeros =
        |p: &[Vec<f32>]| -> Vec<Vec<f32>> { p.iter().map(|v| vec![0.0; v.len()]).collect() };
    let mut ga = zeros(ac.actor_params());
    let mut gc = zeros(ac.critic_params());
    let mut ws = backprop::Workspace::default();
    let mb = cfg.minibatch_size.min(total).max(1);
    let mut idx: Vec<usize> = (0..total).collect();
    let (mut o_b, mut a_b, mut lp_b, mut adv_b, mut ret_b) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut st = UpdateStats::default();
    let mut count = 0usize;
    for _ in 0..cfg.epochs {
        for i in (1..total).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        for chunk in idx.chunks(mb) {
            if chunk.len() < 2 && total >= 2 {
                continue;
            }
            o_b.clear();
            a_b.clear();
            lp_b.clear();
            adv_b.clear();
            ret_b.clear();
            for &i in chunk {
                o_b.extend_from_slice(&x[i * xw..(i + 1) * xw]);
                a_b.extend_from_slice(&raw[i * ad..(i + 1) * ad]);
                lp_b.push(logp[i]);
                adv_b.push(adv[i]);
                ret_b.push(ret[i]);
            }
            let nets = backprop::Nets {
                kind: ac.kind(),
                actor_sizes: ac.actor_sizes(),
                actor: ac.actor_params(),
                critic_sizes: ac.critic_sizes(),
                critic: ac.critic_params(),
            };
            let batch = backprop::PpoBatch {
                obs: &o_b,
                actions: &a_b,
                old_log_prob: &lp_b,
                advantages: &adv_b,
                returns: &ret_b,
            };
            let m = backprop::ppo_grads(&nets, &batch, None, weights, &mut ws, &mut ga, &mut gc)?;
            if !m.loss.is_finite() {
                return Err(TrainError::Diverged(format!("PPO loss is {}", m.loss)));
            }
            let (ap, cp) = ac.params_mut();
            let np = opt_p.step_buffers(ap, &ga, cfg.max_grad_norm)?;
            let nc = opt_c.step_buffers(cp, &gc, cfg.max_grad_norm)?;
            st.add(&m, np, nc);
            count += 1;
        }
    }
    Ok(st.mean_over(count))
}

/// `policy` on `id` over `episodes` held-out episodes from the evaluation seed.
pub(super) fn evaluate(
    id: &str,
    options: &EnvOptions,
    train: &TrainConfig,
    mut policy: ContextPolicy,
    episodes: usize,
) -> Result<EvalStats> {
    let mut ev = Evaluator::new(
        id,
        options,
        episodes,
        train.eval.seed,
        train.eval.success,
        train.env_threads,
    )?;
    ev.run_policy(&mut policy)
}

/// The conditioned actor-critic as one on raw observations: the z-scoring and the context
/// folded into the first layers of both networks.
pub(super) fn fold(
    ac: &ActorCritic,
    spec: &EnvSpec,
    pcfg: &TrainConfig,
    z: &Zscore,
    ctx: &[f32],
    rng: &mut ChaCha8Rng,
) -> Result<ActorCritic> {
    let mut plain = ActorCritic::new(spec, pcfg, rng)?;
    let od = z.mean.len();
    let fold_net = |src: &[Vec<f32>], sizes: &[usize], dst: &mut [Vec<f32>]| {
        let (inp, out) = (sizes[0], sizes[1]);
        debug_assert_eq!(inp, od + ctx.len());
        let (w, b) = (&src[0], &src[1]);
        // y = (z(s), m) W + b, z(s) = (s − mean) ⊙ inv_std.
        let mut w2 = vec![0.0; od * out];
        let mut b2 = b.clone();
        for i in 0..od {
            for j in 0..out {
                let wij = w[i * out + j];
                w2[i * out + j] = wij * z.inv_std[i];
                b2[j] -= wij * z.inv_std[i] * z.mean[i];
            }
        }
        for (k, &m) in ctx.iter().enumerate() {
            for j in 0..out {
                b2[j] += w[(od + k) * out + j] * m;
            }
        }
        dst[0] = w2;
        dst[1] = b2;
        for (d, s) in dst[2..].iter_mut().zip(&src[2..]) {
            d.clone_from(s);
        }
    };
    let (asz, csz) = (ac.actor_sizes().to_vec(), ac.critic_sizes().to_vec());
    let (a_src, c_src) = (ac.actor_params().to_vec(), ac.critic_params().to_vec());
    let (ap, cp) = plain.params_mut();
    fold_net(&a_src, &asz, ap);
    fold_net(&c_src, &csz, cp);
    Ok(plain)
}

/// Save `ac` (on raw observations) as the trainer saves its policy (see
/// [`crate::SavedPolicy`]).
pub(super) fn save_policy(
    ac: &ActorCritic,
    spec: &EnvSpec,
    options: &EnvOptions,
    pcfg: &TrainConfig,
    stem: &Path,
) -> Result<()> {
    let bytes = safetensors_bytes(&ac.named())?;
    write_atomic(&stem.with_extension("safetensors"), &bytes)?;
    let norm = ObsNormalizer::new(crate::config::ObsNorm::None, &spec.observation_space)?;
    let meta = serde_json::json!({
        "env": spec.id,
        "options": options,
        "policy_hidden": pcfg.policy_hidden,
        "critic_hidden": pcfg.critic_hidden,
        "norm": norm,
        "action_space": spec.action_space,
    });
    let json =
        serde_json::to_vec_pretty(&meta).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    write_atomic(&stem.with_extension("json"), &json)?;
    Ok(())
}
