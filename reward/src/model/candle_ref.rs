//! The candle reference of a model: its networks built on candle with its current weights,
//! so that tests hold the hand-written passes and the scoring path to candle's forward and
//! autodiff.

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::RewardModel;
use crate::config::{Method, RewardConfig};
use crate::data::{InputEncoder, sample_row};
use crate::error::Result;
use crate::nets::{DiscConfig, Discriminator, Proximity};
use crate::nn::{LstmConfig, ParamStore, to_vec};

/// A model's networks on candle.
pub(crate) struct CandleNets {
    pub(crate) store: ParamStore,
    pub(crate) disc: Option<Discriminator>,
    pub(crate) prox: Option<Proximity>,
    pub(crate) goal: Vec<Proximity>,
}

/// The candle networks of `config`, initialised as the model was before its weights became
/// flat buffers: discriminator, proximity, GoalPro's members.
pub(crate) fn candle_init(
    config: &RewardConfig,
    enc: &InputEncoder,
    rng: &mut ChaCha8Rng,
) -> Result<CandleNets> {
    let m = config.method;
    let mut store = ParamStore::default();
    let (h, od) = (config.hidden, enc.obs_dim);
    let disc = if m.has_discriminator() {
        let lstm = m.conditioned().then(|| LstmConfig {
            input: enc.sa_in(),
            hidden: config.lstm_hidden,
            layers: config.lstm_layers,
        });
        let c = DiscConfig {
            sa_in: enc.sa_in(),
            hidden: h,
            lstm,
        };
        Some(Discriminator::init(&c, &mut store, rng)?)
    } else {
        None
    };
    let prox = if m.has_proximity() {
        Some(Proximity::init(od, h, &mut store, "prox", rng)?.with_head(config.prox_head))
    } else {
        None
    };
    let mut goal = Vec::new();
    if m == Method::GoalPro {
        for i in 0..config.goalpro_ensemble {
            let name = format!("goal{i}");
            goal.push(Proximity::init(od, h, &mut store, &name, rng)?);
        }
    }
    Ok(CandleNets {
        store,
        disc,
        prox,
        goal,
    })
}

impl RewardModel {
    /// The model's networks on candle, holding its current weights.
    pub(crate) fn candle(&self) -> Result<CandleNets> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let nets = candle_init(&self.config, &self.enc, &mut rng)?;
        nets.store.assign(&|name| {
            self.params
                .named()
                .find(|(n, _, _)| *n == name)
                .map(|(_, s, v)| (s.to_vec(), v.to_vec()))
        })?;
        Ok(nets)
    }

    /// `(K, demo_len, sa_in)` for the demos `idx`.
    pub(crate) fn demo_tensor(&self, idx: &[usize]) -> Result<Tensor> {
        let (l, w) = (self.config.demo_len, self.enc.sa_in());
        let mut data = Vec::with_capacity(idx.len() * l * w);
        for &i in idx {
            data.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
        }
        Ok(Tensor::from_vec(data, (idx.len(), l, w), &Device::Cpu)?)
    }

    /// Loss of one freshly sampled training batch of each candle network, for gradient
    /// checks: the networks and `(discriminator loss, proximity loss)`.
    pub(crate) fn losses_for_test(&mut self) -> Result<(CandleNets, Vec<Tensor>)> {
        let nets = self.candle()?;
        let mut out = Vec::new();
        let b = self.config.batch_size;
        let w = self.enc.sa_in();
        let dev = Device::Cpu;
        if let Some(disc) = &nets.disc {
            let idx: Vec<usize> = (0..self.demos.demo_task.len().min(4)).collect();
            let emb = disc.encode(&self.demo_tensor(&idx)?)?;
            let rows: Vec<u32> = (0..b).map(|r| (r % idx.len()) as u32).collect();
            let mut sa = Vec::new();
            let mut y = Vec::new();
            for r in 0..b {
                let t = r % self.demos.num_tasks();
                let (_, row) = sample_row(&self.demos.task_sa[t], w, &mut self.rng);
                sa.extend_from_slice(row);
                y.push((r % 2) as f32);
            }
            let z = disc.logits(
                emb.as_ref(),
                &Tensor::from_vec(rows, b, &dev)?,
                &Tensor::from_vec(sa, (b, w), &dev)?,
            )?;
            out.push(crate::nn::bce_with_logits(
                &z,
                &Tensor::from_vec(y, b, &dev)?,
            )?);
        }
        if let Some(p) = &nets.prox {
            let od = self.enc.obs_dim;
            let x = Tensor::from_vec(self.demos.target_states[..4 * od].to_vec(), (4, od), &dev)?;
            let v = p.forward(&x)?;
            let n = |i| v.narrow(0, i, 1);
            out.push(crate::nn::proximity_loss(
                &n(0)?,
                &n(1)?,
                &n(2)?,
                &n(3)?,
                (100.0, 5.0, 1e-3, 0.0),
            )?);
        }
        Ok((nets, out))
    }

    /// [`RewardModel::score_reference`]'s components by candle's forward.
    pub(crate) fn score_candle(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let n = obs.len() / self.enc.obs_dim.max(1);
        self.enc.validate(obs, actions, next_obs, &vec![0.0; n])?;
        let (od, ad, w) = (self.enc.obs_dim, self.enc.act_dim, self.enc.sa_in());
        let dev = Device::Cpu;
        let cn = self.candle()?;
        let mut d = vec![0.0; n];
        if let Some(disc) = &cn.disc {
            let mut sa = vec![0.0; n * w];
            for i in 0..n {
                self.enc.sa(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &mut sa[i * w..(i + 1) * w],
                );
            }
            let sa_t = Tensor::from_vec(sa, (n, w), &dev)?;
            let k = self.demos.task_demos[0].len().min(self.config.score_demos);
            let (emb, k) = if disc.encoder.is_some() {
                let idx = self.demos.task_demos[0][..k].to_vec();
                (disc.encode(&self.demo_tensor(&idx)?)?, k)
            } else {
                (None, 1)
            };
            for j in 0..k {
                let idx = Tensor::from_vec(vec![j as u32; n], n, &dev)?;
                let z = disc.logits(emb.as_ref(), &idx, &sa_t)?;
                let p = to_vec(&candle_nn::ops::sigmoid(&z)?)?;
                for (a, b) in d.iter_mut().zip(p) {
                    *a += b / k as f32;
                }
            }
        }
        let nets: Vec<&Proximity> = match (&cn.prox, self.config.method) {
            (Some(p), _) => vec![p],
            (None, Method::GoalPro) => cn.goal.iter().collect(),
            _ => vec![],
        };
        let (mut p, mut pn) = (vec![0.0; n], vec![0.0; n]);
        let enc = |raw: &[f32]| -> Result<Tensor> {
            let mut x = vec![0.0; n * od];
            for i in 0..n {
                self.enc
                    .obs(&raw[i * od..(i + 1) * od], &mut x[i * od..(i + 1) * od]);
            }
            Ok(Tensor::from_vec(x, (n, od), &dev)?)
        };
        let (xs, xn) = (enc(obs)?, enc(next_obs)?);
        for net in &nets {
            for (dst, x) in [(&mut p, &xs), (&mut pn, &xn)] {
                for (a, b) in dst.iter_mut().zip(to_vec(&net.forward(x)?)?) {
                    *a += b / nets.len() as f32;
                }
            }
        }
        Ok((d, p, pn))
    }
}
