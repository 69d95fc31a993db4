//! The training state of the weights: gradients and Adam per network (the weights
//! themselves are the model's [`Params`], updated in place), and the per-demo constants of
//! the discriminator's scoring form, rebuilt after every change of its weights.

use std::ops::Range;

use mpg_nn::Tape;

use super::RewardModel;
use crate::error::{Result, RewardError};
use crate::fast::FastDisc;
use crate::losses;
use crate::params::Params;

/// A network's gradients and Adam over its buffers `range` of the model's [`Params`].
#[derive(Debug)]
pub(super) struct Flat {
    range: Range<usize>,
    pub(super) grads: Vec<Vec<f32>>,
    adam: mpg_nn::Adam,
}

impl Flat {
    pub(super) fn new(params: &Params, range: Range<usize>, lr: f64) -> Self {
        let lens: Vec<usize> = params.bufs()[range.clone()].iter().map(Vec::len).collect();
        Flat {
            grads: lens.iter().map(|&n| vec![0.0; n]).collect(),
            adam: mpg_nn::Adam::new(lens, lr),
            range,
        }
    }

    /// The network's weights among `params`.
    pub(super) fn params<'a>(&self, params: &'a Params) -> &'a [Vec<f32>] {
        &params.bufs()[self.range.clone()]
    }

    pub(super) fn zero_grads(&mut self) {
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
    }

    /// One Adam step of the network's weights in `params`.
    pub(super) fn step(&mut self, params: &mut Params) -> Result<()> {
        let w = &mut params.bufs_mut()[self.range.clone()];
        Ok(self.adam.step(w, &self.grads)?)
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
        params: &Params,
        range: Range<usize>,
        lr: f64,
    ) -> Result<Self> {
        if range.len() != shape.num_buffers() {
            return Err(RewardError::InvalidConfig(format!(
                "the discriminator has {} parameters, its shape needs {}",
                range.len(),
                shape.num_buffers()
            )));
        }
        Ok(DiscTrain {
            flat: Flat::new(params, range, lr),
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
    /// Eq. 3's α as this training state holds it: the config's, or the dual-ascent
    /// multiplier ([`crate::RewardConfig::prox_dual_rate`]).
    pub(super) alpha: f32,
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

impl RewardModel {
    /// Rebuild the scoring copies after the weights changed; re-encodes the target demos
    /// (the only LSTM run scoring depends on).
    pub(crate) fn refresh_fast(&mut self) -> Result<()> {
        self.refresh_disc()
    }

    /// Rebuild the discriminator's per-demo constants (which re-encodes the target demos
    /// with the LSTM) after a phase that trained it; the proximity nets score straight from
    /// their buffers.
    pub(super) fn refresh_disc(&mut self) -> Result<()> {
        self.routed = None;
        self.fast.disc = match &self.nets.disc {
            Some((shape, range)) => {
                let params = &self.params.bufs()[range.clone()];
                let k = self.demos.task_demos[0].len().min(self.config.score_demos);
                // The hand-written LSTM forward (held equal to candle's by the gradient
                // tests): this runs after every update.
                let (emb, k) = match &shape.lstm {
                    Some(lstm) => {
                        let (l, w) = (self.config.demo_len, self.enc.sa_in());
                        let mut x = Vec::with_capacity(k * l * w);
                        for &i in &self.demos.task_demos[0][..k] {
                            x.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
                        }
                        let n = lstm.num_buffers();
                        let mut tape = mpg_nn::LstmTape::default();
                        let emb = mpg_nn::lstm_forward(lstm, &params[..n], &x, k, l, &mut tape)?;
                        (emb.to_vec(), k)
                    }
                    None => (Vec::new(), 1),
                };
                Some(FastDisc::new(shape, params, &emb, k)?)
            }
            None => None,
        };
        Ok(())
    }

    /// Run `f` with the training state (taken out of the model for the call, so that `f`
    /// may borrow the rest of it), with subnormals flushed as every training pass runs.
    pub(super) fn with_training<R>(
        &mut self,
        f: impl FnOnce(&mut Self, &mut Training) -> Result<R>,
    ) -> Result<R> {
        let mut tr = std::mem::take(&mut self.training);
        let out = mpg_nn::fp::flush_subnormals(|| f(self, &mut tr));
        self.training = tr;
        out
    }
}
