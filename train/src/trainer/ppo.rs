//! PPO's update with the auxiliary BC term, on plain buffers (see `backprop`): shuffled
//! minibatches over a few epochs, early stops on the KL, and the optimisers' steps.

use rand_chacha::ChaCha8Rng;

use super::Trainer;
use crate::backprop;
use crate::config::{KlStop, PpoConfig};
use crate::error::{Result, TrainError};

/// Means over the minibatches of one update.
#[derive(Debug, Default)]
pub(crate) struct UpdateStats {
    pub(crate) policy_loss: f64,
    pub(crate) value_loss: f64,
    pub(crate) entropy: f64,
    pub(crate) bc_loss: f64,
    pub(crate) bound_loss: f64,
    pub(crate) approx_kl: f64,
    pub(crate) clip_fraction: f64,
    pub(crate) grad_norm_policy: f64,
    pub(crate) grad_norm_critic: f64,
}

impl UpdateStats {
    /// Add one minibatch's figures (the sums [`UpdateStats::mean_over`] divides).
    pub(crate) fn add(
        &mut self,
        mbs: &backprop::MinibatchStats,
        grad_norm_policy: f64,
        grad_norm_critic: f64,
    ) {
        self.grad_norm_policy += grad_norm_policy;
        self.grad_norm_critic += grad_norm_critic;
        self.policy_loss += mbs.policy_loss;
        self.value_loss += mbs.value_loss;
        self.entropy += mbs.entropy;
        self.bc_loss += mbs.bc_loss;
        self.bound_loss += mbs.bound_loss;
        self.approx_kl += mbs.approx_kl;
        self.clip_fraction += mbs.clip_fraction;
    }

    /// The sums divided by the number of minibatch steps (1 when there were none).
    pub(crate) fn mean_over(mut self, count: usize) -> Self {
        let c = count.max(1) as f64;
        for v in [
            &mut self.policy_loss,
            &mut self.value_loss,
            &mut self.entropy,
            &mut self.bc_loss,
            &mut self.bound_loss,
            &mut self.approx_kl,
            &mut self.clip_fraction,
            &mut self.grad_norm_policy,
            &mut self.grad_norm_critic,
        ] {
            *v /= c;
        }
        self
    }
}

/// Advantages standardised to mean 0 and standard deviation 1 (in f64; a single one is
/// left as it is).
pub(crate) fn standardize(adv: &mut [f32]) {
    let total = adv.len();
    if total < 2 {
        return;
    }
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / total as f64;
    let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / total as f64;
    let inv = 1.0 / (var.sqrt() + 1e-8);
    for a in adv {
        *a = ((*a as f64 - mean) * inv) as f32;
    }
}

/// PPO's loss weights from its config.
pub(crate) fn loss_weights(cfg: &PpoConfig) -> backprop::LossWeights {
    backprop::LossWeights {
        clip: cfg.clip as f32,
        dual_clip: cfg.dual_clip.map_or(f32::INFINITY, |c| c as f32),
        value_coef: cfg.value_coef as f32,
        entropy_coef: cfg.entropy_coef as f32,
        bound_coef: cfg.bound_coef as f32,
    }
}

/// One update's inputs, fixed for all its minibatches.
struct UpdateInput {
    /// The rollout's observations, normalised.
    nobs: Vec<f32>,
    /// The advantages, standardised when configured.
    adv: Vec<f32>,
    /// While the critic warms up the policy keeps its weights (and its Adam state).
    warmup: bool,
    use_bc: bool,
    weights: backprop::LossWeights,
}

/// The gradients and the minibatch buffers, reused across the minibatches of one update.
struct Sgd {
    ga: Vec<Vec<f32>>,
    gc: Vec<Vec<f32>>,
    ws: backprop::Workspace,
    o_b: Vec<f32>,
    a_b: Vec<f32>,
    lp_b: Vec<f32>,
    adv_b: Vec<f32>,
    ret_b: Vec<f32>,
    bc_o: Vec<f32>,
    bc_a: Vec<f32>,
}

impl Trainer {
    pub(super) fn ppo_update(&mut self, rng: &mut ChaCha8Rng) -> Result<UpdateStats> {
        use rand::RngExt;
        let cfg = self.config.ppo.clone();
        let input = self.update_input(&cfg);
        let total = self.buf.rewards.len();
        let mb = cfg.minibatch_size.min(total);
        let mut idx: Vec<usize> = (0..total).collect();
        let mut st = UpdateStats::default();
        let mut count = 0usize;
        // The update trains the actor-critic's own buffers in place (see `backprop`).
        let mut sgd = self.sgd_buffers();
        'epochs: for _ in 0..cfg.epochs {
            for i in (1..total).rev() {
                let j = rng.random_range(0..=i);
                idx.swap(i, j);
            }
            let mut epoch_kl = 0.0;
            let mut epoch_n = 0usize;
            for chunk in idx.chunks(mb) {
                if chunk.len() < 2 && total >= 2 {
                    continue;
                }
                let Some(mbs) = self.minibatch_step(&cfg, &input, chunk, &mut sgd, &mut st, rng)?
                else {
                    break 'epochs;
                };
                epoch_kl += mbs.approx_kl;
                epoch_n += 1;
                count += 1;
            }
            if let Some(target) = cfg.target_kl
                && cfg.kl_stop == KlStop::Epoch
                && epoch_n > 0
                && epoch_kl / epoch_n as f64 > 1.5 * target
            {
                break 'epochs;
            }
        }
        Ok(st.mean_over(count))
    }

    /// Set the learning rates for this iteration and prepare the update's inputs.
    fn update_input(&mut self, cfg: &PpoConfig) -> UpdateInput {
        // Set from the iteration on every update, so a resumed run continues the schedule.
        let lr_factor = cfg
            .lr_schedule
            .factor(self.iteration, self.config.iterations());
        self.opt_policy.lr = cfg.policy_lr * lr_factor;
        self.opt_critic.lr = cfg.critic_lr * lr_factor;
        let od = self.spec.obs_dim();
        let total = self.buf.rewards.len();
        let mut nobs = vec![0.0f32; total * od];
        self.norm.apply(&self.buf.obs, &mut nobs);
        let mut adv = self.buf.advantages.clone();
        if cfg.normalize_advantage {
            standardize(&mut adv);
        }
        let warmup = self.iteration < cfg.critic_warmup_iterations as u64;
        let use_bc = !warmup && self.bc_weight > 0.0 && self.demos.is_some();
        let weights = loss_weights(cfg);
        UpdateInput {
            nobs,
            adv,
            warmup,
            use_bc,
            weights,
        }
    }

    /// Gradient buffers of the actor-critic's sizes, and empty minibatch buffers.
    fn sgd_buffers(&self) -> Sgd {
        let zeros =
            |p: &[Vec<f32>]| -> Vec<Vec<f32>> { p.iter().map(|v| vec![0.0; v.len()]).collect() };
        let ga = zeros(self.ac.actor_params());
        let gc = zeros(self.ac.critic_params());
        Sgd {
            ga,
            gc,
            ws: backprop::Workspace::default(),
            o_b: Vec::new(),
            a_b: Vec::new(),
            lp_b: Vec::new(),
            adv_b: Vec::new(),
            ret_b: Vec::new(),
            bc_o: Vec::new(),
            bc_a: Vec::new(),
        }
    }

    /// One minibatch: its gradients (with a BC batch drawn from the demos when the auxiliary
    /// term is on), the optimisers' steps, its figures added to `st`. `None` when the
    /// minibatch KL check ends the update before the step.
    fn minibatch_step(
        &mut self,
        cfg: &PpoConfig,
        input: &UpdateInput,
        chunk: &[usize],
        sgd: &mut Sgd,
        st: &mut UpdateStats,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<backprop::MinibatchStats>> {
        let (od, ad) = (self.spec.obs_dim(), self.spec.act_dim());
        sgd.o_b.clear();
        sgd.a_b.clear();
        sgd.lp_b.clear();
        sgd.adv_b.clear();
        sgd.ret_b.clear();
        for &i in chunk {
            sgd.o_b.extend_from_slice(&input.nobs[i * od..(i + 1) * od]);
            sgd.a_b
                .extend_from_slice(&self.buf.raw_actions[i * ad..(i + 1) * ad]);
            sgd.lp_b.push(self.buf.log_probs[i]);
            sgd.adv_b.push(input.adv[i]);
            sgd.ret_b.push(self.buf.returns[i]);
        }
        let bc = match (&self.demos, input.use_bc) {
            (Some(demos), true) => {
                demos.sample_into(
                    self.config.bc.batch_size,
                    rng,
                    &self.norm,
                    &mut sgd.bc_o,
                    &mut sgd.bc_a,
                );
                Some(backprop::BcBatch {
                    obs: &sgd.bc_o,
                    actions: &sgd.bc_a,
                    weight: self.bc_weight,
                })
            }
            _ => None,
        };
        // `ppo_grads` overwrites `ga` and `gc`: no zeroing.
        let nets = backprop::Nets {
            kind: self.ac.kind(),
            actor_sizes: self.ac.actor_sizes(),
            actor: self.ac.actor_params(),
            critic_sizes: self.ac.critic_sizes(),
            critic: self.ac.critic_params(),
        };
        let batch = backprop::PpoBatch {
            obs: &sgd.o_b,
            actions: &sgd.a_b,
            old_log_prob: &sgd.lp_b,
            advantages: &sgd.adv_b,
            returns: &sgd.ret_b,
        };
        let mbs = backprop::ppo_grads(
            &nets,
            &batch,
            bc.as_ref(),
            input.weights,
            &mut sgd.ws,
            &mut sgd.ga,
            &mut sgd.gc,
        )?;
        if !mbs.loss.is_finite() {
            return Err(TrainError::Diverged(format!("PPO loss is {}", mbs.loss)));
        }
        if let Some(target) = cfg.target_kl
            && cfg.kl_stop == KlStop::Minibatch
            && mbs.approx_kl > 1.5 * target
        {
            return Ok(None);
        }
        // The two optimisers touch disjoint buffers: one thread each.
        let (opt_p, opt_c) = (&mut self.opt_policy, &mut self.opt_critic);
        let warmup = input.warmup;
        let (ap, cp) = self.ac.params_mut();
        let (ga, gc) = (&sgd.ga, &sgd.gc);
        let (np, nc) = mpg_nn::fp::join_flushed(
            || {
                if warmup {
                    Ok(0.0)
                } else {
                    opt_p.step_buffers(ap, ga, cfg.max_grad_norm)
                }
            },
            || opt_c.step_buffers(cp, gc, cfg.max_grad_norm),
        );
        st.add(&mbs, np?, nc?);
        Ok(Some(mbs))
    }
}
