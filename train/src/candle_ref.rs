//! The candle reference of the hand-written passes, for tests only: the actor-critic's
//! losses on candle's graph (whose autodiff the gradient tests hold the `backprop` passes
//! to), the candle-tensor initialisation the flat one must reproduce, and Adam over candle
//! variables.

use candle_core::{D, Device, Tensor, Var};
use rand::RngExt;

use crate::config::BcLoss;
use crate::error::{Result, TrainError};
use crate::policy::{ActionKind, ActorCritic, LN_2PI};

/// A fully connected network of candle variables: hidden layers with relu, a linear output.
#[derive(Debug)]
pub(crate) struct Mlp {
    /// `(weight [in, out], bias [out])` per layer.
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    /// The initialisation as it was on candle tensors: uniform in `±1/√fan_in`, the output
    /// layer scaled by `out_scale` with a zero bias.
    pub(crate) fn new(sizes: &[usize], out_scale: f64, rng: &mut impl rand::Rng) -> Result<Self> {
        let dev = Device::Cpu;
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for (l, w) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            let mut bound = 1.0 / (fan_in as f64).sqrt();
            if l + 2 == sizes.len() {
                bound *= out_scale;
            }
            let b32 = bound as f32;
            let wv: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.random_range(-b32..=b32))
                .collect();
            let bv: Vec<f32> = if l + 2 == sizes.len() {
                vec![0.0; fan_out]
            } else {
                (0..fan_out).map(|_| rng.random_range(-b32..=b32)).collect()
            };
            layers.push((
                Var::from_tensor(&Tensor::from_vec(wv, (fan_in, fan_out), &dev)?)?,
                Var::from_tensor(&Tensor::from_vec(bv, fan_out, &dev)?)?,
            ));
        }
        Ok(Mlp { layers })
    }

    /// Variables holding `params` (laid out as `init_mlp`'s) for layers `sizes`.
    fn from_params(sizes: &[usize], params: &[Vec<f32>]) -> Result<Self> {
        let dev = Device::Cpu;
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for (l, w) in sizes.windows(2).enumerate() {
            layers.push((
                Var::from_tensor(&Tensor::from_slice(&params[2 * l], (w[0], w[1]), &dev)?)?,
                Var::from_tensor(&Tensor::from_slice(&params[2 * l + 1], w[1], &dev)?)?,
            ));
        }
        Ok(Mlp { layers })
    }

    /// Forward `x [batch, in]` to `[batch, out]`.
    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (l, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if l < last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// The variables, weight then bias per layer.
    pub(crate) fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }
}

/// The values of `vars`, flattened, in order.
pub(crate) fn values(vars: &[Var]) -> Vec<Vec<f32>> {
    vars.iter()
        .map(|v| {
            v.as_tensor()
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .unwrap_or_default()
        })
        .collect()
}

/// Per-sample outputs of [`CandleAc::evaluate`], each `[batch]`.
pub(crate) struct Evaluated {
    pub(crate) log_prob: Tensor,
    pub(crate) entropy: Tensor,
    pub(crate) value: Tensor,
}

/// An actor-critic's weights as candle variables, with its losses on candle's graph.
pub(crate) struct CandleAc {
    kind: ActionKind,
    actor: Mlp,
    log_std: Option<Var>,
    critic: Mlp,
}

impl CandleAc {
    /// Variables holding a copy of `ac`'s weights.
    pub(crate) fn new(ac: &ActorCritic) -> Result<Self> {
        let layers = 2 * (ac.actor_sizes().len() - 1);
        let log_std = match ac.actor_params().get(layers) {
            Some(ls) => Some(Var::from_tensor(&Tensor::from_slice(
                ls,
                ls.len(),
                &Device::Cpu,
            )?)?),
            None => None,
        };
        Ok(CandleAc {
            kind: ac.kind().clone(),
            actor: Mlp::from_params(ac.actor_sizes(), ac.actor_params())?,
            log_std,
            critic: Mlp::from_params(ac.critic_sizes(), ac.critic_params())?,
        })
    }

    /// The policy's variables (network and log-std), in `ActorCritic::actor_params`' order.
    pub(crate) fn actor_vars(&self) -> Vec<Var> {
        let mut v = self.actor.vars();
        v.extend(self.log_std.iter().cloned());
        v
    }

    /// The critic's variables.
    pub(crate) fn critic_vars(&self) -> Vec<Var> {
        self.critic.vars()
    }

    /// Actions as [`CandleAc::evaluate`] takes them: `[batch, act_dim]` f32 for Box,
    /// `[batch]` u32 for Discrete.
    pub(crate) fn action_tensor(&self, actions: &[f32], batch: usize) -> Result<Tensor> {
        match &self.kind {
            ActionKind::Continuous { low, .. } => Ok(Tensor::from_slice(
                actions,
                (batch, low.len()),
                &Device::Cpu,
            )?),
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
                Ok(Tensor::from_vec(idx, batch, &Device::Cpu)?)
            }
        }
    }

    /// Log-probability, entropy and value for normalised `obs [batch, obs_dim]`.
    pub(crate) fn evaluate(&self, obs: &Tensor, actions: &Tensor) -> Result<Evaluated> {
        let batch = obs.dim(0)?;
        let log_prob = self.log_prob(obs, actions)?;
        let head = self.actor.forward(obs)?;
        let entropy = match (&self.kind, &self.log_std) {
            (ActionKind::Continuous { low, .. }, Some(ls)) => ls
                .as_tensor()
                .sum_all()?
                .affine(1.0, 0.5 * (1.0 + LN_2PI as f64) * low.len() as f64)?
                .broadcast_as(batch)?
                .contiguous()?,
            _ => {
                let logp = candle_nn::ops::log_softmax(&head, D::Minus1)?;
                logp.exp()?.mul(&logp)?.sum(1)?.neg()?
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
    pub(crate) fn actor_head(&self, obs: &Tensor) -> Result<Tensor> {
        self.actor.forward(obs)
    }

    /// The behaviour-cloning loss: Eq. 4's `‖a − μ(s)‖²` (or the Gaussian NLL) for Box,
    /// cross-entropy for Discrete.
    pub(crate) fn bc_loss(&self, obs: &Tensor, actions: &Tensor, loss: BcLoss) -> Result<Tensor> {
        match (&self.kind, loss) {
            (ActionKind::Continuous { .. }, BcLoss::Mse) => {
                let mean = self.actor.forward(obs)?;
                Ok(actions.sub(&mean)?.sqr()?.sum(1)?.mean_all()?)
            }
            _ => Ok(self.log_prob(obs, actions)?.neg()?.mean_all()?),
        }
    }

    fn log_prob(&self, obs: &Tensor, actions: &Tensor) -> Result<Tensor> {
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
}

/// Adam over candle variables, stepped from candle's gradients: [`mpg_nn::Adam`]'s update.
pub(crate) struct VarAdam {
    vars: Vec<Var>,
    opt: mpg_nn::Adam,
}

impl VarAdam {
    /// Adam over `vars` with PyTorch's defaults.
    pub(crate) fn new(vars: Vec<Var>, lr: f64) -> Self {
        let opt = mpg_nn::Adam::new(vars.iter().map(|v| v.elem_count()), lr);
        VarAdam { vars, opt }
    }

    /// One step; gradients are first scaled so their global norm is at most `max_norm`.
    pub(crate) fn step(
        &mut self,
        grads: &candle_core::backprop::GradStore,
        max_norm: Option<f64>,
    ) -> Result<f64> {
        let mut gs: Vec<Option<Vec<f32>>> = Vec::with_capacity(self.vars.len());
        let mut sq = 0.0f64;
        for var in &self.vars {
            match grads.get(var.as_tensor()) {
                Some(g) => {
                    let g = g.flatten_all()?.to_vec1::<f32>()?;
                    sq += mpg_nn::sum_squares(&g);
                    gs.push(Some(g));
                }
                None => gs.push(None),
            }
        }
        let norm = sq.sqrt();
        let (step, inv_bc2, scale) = self.opt.begin(norm, max_norm)?;
        for (k, g) in gs.into_iter().enumerate() {
            let Some(g) = g else { continue };
            let var = &self.vars[k];
            let mut w = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            self.opt.update(k, &mut w, &g, step, inv_bc2, scale);
            var.set(&Tensor::from_vec(w, var.as_tensor().shape(), &Device::Cpu)?)?;
        }
        Ok(norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::init_mlp;
    use mpg_nn::{Dense, Tape};
    use rand::SeedableRng;

    #[test]
    fn flat_init_draws_the_candle_init_bit_for_bit() {
        for (sizes, scale) in [(vec![5, 16, 7, 3], 0.01), (vec![9, 1], 1.0)] {
            let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(11);
            let mut r2 = r1.clone();
            let want = values(&Mlp::new(&sizes, scale, &mut r1).unwrap().vars());
            let got = init_mlp(&sizes, scale, &mut r2).unwrap();
            let bits = |v: &[Vec<f32>]| -> Vec<Vec<u32>> {
                v.iter()
                    .map(|b| b.iter().map(|x| x.to_bits()).collect())
                    .collect()
            };
            assert_eq!(bits(&want), bits(&got));
            // The same number of draws: the streams go on in step.
            assert_eq!(r1.random::<u64>(), r2.random::<u64>());
        }
    }

    #[test]
    fn a_fresh_actor_critic_draws_the_candle_init_bit_for_bit() {
        let config = crate::config::TrainConfig::default();
        for id in ["MPG-Maze2D-v0", "MPG-GridCorners-BottomLeft-v0"] {
            let spec = mpg_envs::registry::spec(id, &Default::default()).unwrap();
            let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(4);
            let mut r2 = r1.clone();
            let ac = ActorCritic::new(&spec, &config, &mut r1).unwrap();
            // The candle init's order: the actor's layers, then the critic's.
            let actor = Mlp::new(ac.actor_sizes(), 0.01, &mut r2).unwrap();
            let critic = Mlp::new(ac.critic_sizes(), 1.0, &mut r2).unwrap();
            let mut want = values(&actor.vars());
            if let ActionKind::Continuous { low, .. } = ac.kind() {
                want.push(vec![config.ppo.init_std.ln() as f32; low.len()]);
            }
            let bits =
                |v: &[Vec<f32>]| -> Vec<u32> { v.concat().iter().map(|x| x.to_bits()).collect() };
            assert_eq!(bits(ac.actor_params()), bits(&want), "{id}");
            assert_eq!(
                bits(ac.critic_params()),
                bits(&values(&critic.vars())),
                "{id}"
            );
            assert_eq!(r1.random::<u64>(), r2.random::<u64>());
        }
    }

    #[test]
    fn fast_path_matches_candle() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let sizes = [5, 16, 7, 3];
        let net = Mlp::new(&sizes, 1.0, &mut rng).unwrap();
        let x: Vec<f32> = (0..4 * 5).map(|i| (i as f32 * 0.37).sin()).collect();
        let want = net
            .forward(&Tensor::from_vec(x.clone(), (4, 5), &Device::Cpu).unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let params = values(&net.vars());
        let acts = crate::backprop::relu_acts(&sizes);
        let dense = Dense::new(&sizes, &acts, &params).unwrap();
        let mut tape = Tape::default();
        dense.forward(&x, 4, &mut tape);
        for (a, b) in want.iter().zip(tape.output()) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &Device::Cpu).unwrap()).unwrap();
        let mut opt = VarAdam::new(vec![x.clone()], 0.1);
        for _ in 0..300 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, Some(1.0)).unwrap();
        }
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
    }
}
