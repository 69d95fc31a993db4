//! The training state of the weights: flat buffers with their gradients and Adam while a
//! network trains, and the scoring copies rebuilt after every change.

use candle_core::{Device, Tensor};
use mpg_nn::Tape;

use super::RewardModel;
use crate::error::{Result, RewardError};
use crate::fast::{FastDisc, fast_mlp};
use crate::losses;
use crate::nn::to_vec;

/// A network's weights as flat buffers while it trains, with their gradients and Adam. The
/// candle variables stay the weights of record (checkpoints, scoring, the candle
/// reference); `load`/`store` copy between the two around each training call.
#[derive(Debug)]
pub(super) struct Flat {
    vars: Vec<candle_core::Var>,
    pub(super) params: Vec<Vec<f32>>,
    pub(super) grads: Vec<Vec<f32>>,
    adam: mpg_nn::Adam,
}

impl Flat {
    pub(super) fn new(vars: Vec<candle_core::Var>, lr: f64) -> Self {
        let lens: Vec<usize> = vars.iter().map(|v| v.elem_count()).collect();
        Flat {
            params: lens.iter().map(|&n| vec![0.0; n]).collect(),
            grads: lens.iter().map(|&n| vec![0.0; n]).collect(),
            adam: mpg_nn::Adam::new(lens, lr),
            vars,
        }
    }

    fn load(&mut self) -> Result<()> {
        for (p, v) in self.params.iter_mut().zip(&self.vars) {
            *p = to_vec(v.as_tensor())?;
        }
        Ok(())
    }

    fn store(&self) -> Result<()> {
        for (p, v) in self.params.iter().zip(&self.vars) {
            v.set(&Tensor::from_slice(p, v.as_tensor().shape(), &Device::Cpu)?)?;
        }
        Ok(())
    }

    pub(super) fn zero_grads(&mut self) {
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
    }

    pub(super) fn step(&mut self) -> Result<()> {
        Ok(self.adam.step(&mut self.params, &self.grads)?)
    }
}

/// The discriminator's training state: weights, shape, [`losses::disc_grads`]'s buffers.
#[derive(Debug)]
pub(super) struct DiscTrain {
    pub(super) flat: Flat,
    pub(super) shape: losses::DiscShape,
    pub(super) ws: losses::DiscWorkspace,
    pub(super) penalty: losses::PenaltyWorkspace,
}

impl DiscTrain {
    pub(super) fn new(
        shape: losses::DiscShape,
        vars: Vec<candle_core::Var>,
        lr: f64,
    ) -> Result<Self> {
        if vars.len() != shape.num_buffers() {
            return Err(RewardError::InvalidConfig(format!(
                "the discriminator has {} parameters, its shape needs {}",
                vars.len(),
                shape.num_buffers()
            )));
        }
        Ok(DiscTrain {
            flat: Flat::new(vars, lr),
            shape,
            ws: losses::DiscWorkspace::default(),
            penalty: losses::PenaltyWorkspace::default(),
        })
    }
}

/// The proximity's training state.
#[derive(Debug)]
pub(super) struct ProxTrain {
    pub(super) flat: Flat,
    pub(super) sizes: Vec<usize>,
    pub(super) ws: losses::ProxScratch,
    pub(super) x: Vec<f32>,
}

/// One GoalPro ensemble member's training state.
#[derive(Debug)]
pub(super) struct GoalTrain {
    pub(super) flat: Flat,
    pub(super) sizes: Vec<usize>,
    pub(super) tape: Tape,
    pub(super) d: Vec<f32>,
}

/// Everything the hand-written training passes keep between steps.
#[derive(Debug, Default)]
pub(super) struct Training {
    pub(super) disc: Option<DiscTrain>,
    pub(super) prox: Option<ProxTrain>,
    pub(super) goal: Vec<GoalTrain>,
}

impl Training {
    fn flats(&mut self) -> impl Iterator<Item = &mut Flat> {
        let d = self.disc.as_mut().map(|d| &mut d.flat);
        let p = self.prox.as_mut().map(|p| &mut p.flat);
        d.into_iter()
            .chain(p)
            .chain(self.goal.iter_mut().map(|g| &mut g.flat))
    }

    fn load(&mut self) -> Result<()> {
        self.flats().try_for_each(Flat::load)
    }

    fn store(&mut self) -> Result<()> {
        self.flats().try_for_each(|f| f.store())
    }
}

impl RewardModel {
    /// Rebuild the scoring copies after the weights changed; re-encodes the target demos
    /// (the only LSTM run scoring depends on).
    pub(crate) fn refresh_fast(&mut self) -> Result<()> {
        self.refresh_fast_parts(true, true)
    }

    /// Refresh the scoring copy of the discriminator (which re-encodes the target demos
    /// with the LSTM) and/or of the proximity nets: after a phase that trained only one.
    pub(super) fn refresh_fast_parts(&mut self, disc: bool, prox: bool) -> Result<()> {
        if disc {
            self.routed = None;
            self.fast.disc = match &self.disc {
                Some(d) => {
                    let k = self.demos.task_demos[0].len().min(self.config.score_demos);
                    // The hand-written LSTM forward (held equal to candle's by the gradient
                    // tests) rather than candle's: this runs after every update.
                    let (emb, k) = match &d.encoder {
                        Some(e) => {
                            let (l, w) = (self.config.demo_len, self.enc.sa_in());
                            let mut x = Vec::with_capacity(k * l * w);
                            for &i in &self.demos.task_demos[0][..k] {
                                x.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
                            }
                            let mut params = Vec::with_capacity(3 * e.layers.len());
                            for layer in &e.layers {
                                for t in [&layer.w_ih, &layer.w_hh, &layer.b] {
                                    params.push(to_vec(t)?);
                                }
                            }
                            let shape = mpg_nn::LstmShape {
                                input: w,
                                hidden: self.config.lstm_hidden,
                                layers: e.layers.len(),
                            };
                            let mut tape = mpg_nn::LstmTape::default();
                            let emb = mpg_nn::lstm_forward(&shape, &params, &x, k, l, &mut tape)?;
                            (emb.to_vec(), k)
                        }
                        None => (Vec::new(), 1),
                    };
                    Some(FastDisc::new(d, &emb, k)?)
                }
                None => None,
            };
        }
        if prox {
            self.fast.prox = match &self.prox {
                Some(p) => Some(fast_mlp(&p.mlp)?),
                None => None,
            };
            self.fast.goal = self
                .goal
                .iter()
                .map(|g| fast_mlp(&g.mlp))
                .collect::<Result<_>>()?;
        }
        Ok(())
    }

    /// Run `f` with the training state holding the current weights, then write the trained
    /// weights back into the candle parameters (also when `f` fails, so the model never
    /// keeps a half-synchronised copy).
    pub(super) fn with_training<R>(
        &mut self,
        f: impl FnOnce(&mut Self, &mut Training) -> Result<R>,
    ) -> Result<R> {
        let mut tr = std::mem::take(&mut self.training);
        if let Err(e) = tr.load() {
            // Nothing trained: the candle weights are still the right ones.
            self.training = tr;
            return Err(e);
        }
        let out = mpg_nn::fp::flush_subnormals(|| f(self, &mut tr));
        let stored = tr.store();
        self.training = tr;
        let r = out?;
        stored?;
        Ok(r)
    }

    /// `(K, demo_len, sa_in)` for the demos `idx`.
    pub(super) fn demo_tensor(&self, idx: &[usize]) -> Result<Tensor> {
        let (l, w) = (self.config.demo_len, self.enc.sa_in());
        let mut data = Vec::with_capacity(idx.len() * l * w);
        for &i in idx {
            data.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
        }
        Ok(Tensor::from_vec(data, (idx.len(), l, w), &Device::Cpu)?)
    }
}
