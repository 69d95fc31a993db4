//! Scoring: the batched, allocation-free hot path over the networks' buffers, and the
//! reference forward it is checked against.

use rayon::prelude::*;

use super::build::{raw_bits, row_hash};
use super::{EPS, RewardModel, Scores};
use crate::config::{Method, ProxHead};
use crate::error::{Result, RewardError};
use crate::fast::{Scratch, sigmoid};
use crate::losses::DiscShape;
use mpg_nn::{Act, Dense, LstmTape, Tape, grow, lstm_forward};

/// Rows per block of the scoring path; blocks run in parallel for large batches.
const BLOCK: usize = 256;
/// Batches from this many rows up are scored on several threads.
const PARALLEL_ROWS: usize = 128;
/// One block of the output buffers with its index: reward, discriminator, proximity,
/// proximity_next.
type Block<'a> = (
    usize,
    (
        ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]),
        &'a mut [f32],
    ),
);

/// Rows per block of [`RewardModel::score`]: mid-sized batches split across every worker (a
/// 256-row batch on one of two cores ran at 0.58x PyTorch's two threads), large ones in
/// blocks that fit the caches.
pub(super) fn score_chunk(n: usize) -> usize {
    let workers = rayon::current_num_threads().max(1);
    if n >= PARALLEL_ROWS && workers > 1 {
        n.div_ceil(workers).next_multiple_of(16).min(BLOCK)
    } else {
        n.max(1)
    }
}

impl RewardModel {
    /// Score a batch of transitions into `out` (resized to the batch; see [`Scores`]).
    /// Inputs are flat row-major like [`RewardModel::observe`]'s; `dones` are validated but
    /// do not change the reward.
    ///
    /// Batches of 128 rows and more run on rayon's threads. Never re-runs the LSTM: the
    /// target demos' encodings are cached at every weight change.
    pub fn score(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        dones: &[f32],
        out: &mut Scores,
    ) -> Result<()> {
        let n = self.enc.validate(obs, actions, next_obs, dones)?;
        for v in [
            &mut out.reward,
            &mut out.discriminator,
            &mut out.proximity,
            &mut out.proximity_next,
        ] {
            v.clear();
            v.resize(n, 0.0);
        }
        let chunk = score_chunk(n);
        let threads = n.div_ceil(chunk).max(1);
        if out.scratch.len() < threads {
            out.scratch.resize_with(threads, Scratch::default);
        }
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let Scores {
            reward,
            discriminator,
            proximity,
            proximity_next,
            scratch,
        } = out;
        // The trainer scores the rollout it has just observed: the relabelling pass of the
        // update computed the discriminator on these very rows, with these weights.
        let routed = self
            .routed
            .as_ref()
            .filter(|c| c.matches(obs, actions, self.enc.obs_dim, self.enc.act_dim));
        if let Some(c) = routed {
            discriminator.copy_from_slice(&c.d);
        }
        let have_disc = routed.is_some();
        let job = |(i, (((r, d), p), pn)): Block<'_>, s: &mut Scratch| {
            let lo = i * chunk;
            let m = r.len();
            self.score_block(
                have_disc,
                &obs[lo * od..(lo + m) * od],
                &actions[lo * ad..(lo + m) * ad],
                &next_obs[lo * od..(lo + m) * od],
                s,
                r,
                d,
                p,
                pn,
            );
        };
        if threads == 1 {
            if let Some(s) = scratch.first_mut() {
                job(
                    (
                        0,
                        (
                            (
                                (&mut reward[..], &mut discriminator[..]),
                                &mut proximity[..],
                            ),
                            &mut proximity_next[..],
                        ),
                    ),
                    s,
                );
            }
        } else {
            reward
                .par_chunks_mut(chunk)
                .zip(discriminator.par_chunks_mut(chunk))
                .zip(proximity.par_chunks_mut(chunk))
                .zip(proximity_next.par_chunks_mut(chunk))
                .enumerate()
                .zip(scratch.par_iter_mut())
                .for_each(|(item, s)| job(item, s));
        }
        Ok(())
    }

    /// Score `m` raw rows with the fast networks; `have_disc`: `disc` holds the
    /// discriminator's outputs already.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn score_block(
        &self,
        have_disc: bool,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        s: &mut Scratch,
        reward: &mut [f32],
        disc: &mut [f32],
        prox: &mut [f32],
        prox_next: &mut [f32],
    ) {
        let m = reward.len();
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let method = self.config.method;
        let c = &self.config;
        if method == Method::Sqil {
            self.score_sqil(obs, actions, reward, disc);
            return;
        }
        if let Some(fd) = self.fast.disc.as_ref().filter(|_| !have_disc)
            && let Some((_, range)) = &self.nets.disc
        {
            let w = self.enc.sa_in();
            grow(&mut s.sa, m * w);
            for i in 0..m {
                self.enc.sa(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &mut s.sa[i * w..(i + 1) * w],
                );
            }
            let sa = std::mem::take(&mut s.sa);
            fd.forward(&self.params.bufs()[range.clone()], &sa[..m * w], m, s, disc);
            s.sa = sa;
        }
        let nets = self.scored_prox();
        if !nets.is_empty() {
            grow(&mut s.obs, 2 * m * od);
            for i in 0..m {
                self.enc
                    .obs(&obs[i * od..(i + 1) * od], &mut s.obs[i * od..(i + 1) * od]);
                self.enc.obs(
                    &next_obs[i * od..(i + 1) * od],
                    &mut s.obs[(m + i) * od..(m + i + 1) * od],
                );
            }
            grow(&mut s.out, 2 * m);
            grow(&mut s.ens, 2 * m * nets.len());
            let x = std::mem::take(&mut s.obs);
            for (k, range) in nets.iter().enumerate() {
                let (a, b) = (&mut s.a, &mut s.b);
                let net = self
                    .prox_net(range)
                    .expect("the proximity buffers keep the layout they were built with");
                net.forward_buffers(
                    &x[..2 * m * od],
                    2 * m,
                    a,
                    b,
                    &mut s.ens[k * 2 * m..(k + 1) * 2 * m],
                );
            }
            s.obs = x;
            // GoalPro's ensemble regresses labels through a sigmoid whatever the head.
            let head = match method {
                Method::GoalPro => ProxHead::Sigmoid,
                _ => c.prox_head,
            };
            for v in s.ens[..2 * m * nets.len()].iter_mut() {
                *v = head.apply(*v);
            }
            let e = nets.len() as f32;
            for i in 0..m {
                let (mut ps, mut pn, mut pn2) = (0.0, 0.0, 0.0);
                for k in 0..nets.len() {
                    let a = s.ens[k * 2 * m + i];
                    let b = s.ens[k * 2 * m + m + i];
                    ps += a;
                    pn += b;
                    pn2 += b * b;
                }
                prox[i] = ps / e;
                prox_next[i] = pn / e;
                s.out[i] = (pn2 / e - (pn / e) * (pn / e)).max(0.0).sqrt();
            }
        }
        for i in 0..m {
            let d = disc[i];
            let dp = prox[i] - prox_next[i];
            reward[i] = match method {
                Method::Mpg | Method::NoMultitask => d + c.lambda * dp,
                Method::DiscOnly | Method::Dvd => d,
                Method::ProxOnly => c.lambda * dp,
                Method::Gail => -(1.0 - d.clamp(EPS, 1.0 - EPS)).ln(),
                Method::GailProx => -(1.0 - d.clamp(EPS, 1.0 - EPS)).ln() + c.lambda * dp,
                Method::MtAirl => {
                    let d = d.clamp(EPS, 1.0 - EPS);
                    d.ln() - (1.0 - d).ln()
                }
                Method::GoalPro => -dp - c.goalpro_std_coef * s.out[i],
                Method::Sqil => d,
            };
        }
    }

    /// SQIL's labels: 1 for a row that is (bit for bit) a target demo step, else 0.
    fn score_sqil(&self, obs: &[f32], actions: &[f32], reward: &mut [f32], disc: &mut [f32]) {
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let w = od + ad;
        for i in 0..reward.len() {
            let (so, a) = (&obs[i * od..(i + 1) * od], &actions[i * ad..(i + 1) * ad]);
            let hit = self
                .sqil_index
                .get(&row_hash(raw_bits(so, a)))
                .is_some_and(|rows| {
                    rows.iter().any(|&j| {
                        self.sqil_rows[j * w..(j + 1) * w]
                            .iter()
                            .zip(so.iter().chain(a))
                            .all(|(x, y)| (x + 0.0).to_bits() == (y + 0.0).to_bits())
                    })
                });
            let v = if hit { 1.0 } else { 0.0 };
            reward[i] = v;
            disc[i] = v;
        }
    }

    /// `R(s, a, s)` for every step `(s, a)` of the target demos: the reward per step of
    /// staying in that expert state, where a stationary step's shaping term vanishes (MPG's
    /// `d`, GAIL's `−ln(1 − D)`, SQIL's 1). The trainer values the absorbing state the
    /// demos end in from these (`mpg_train::Absorbing`).
    pub fn stationary_demo_rewards(&self) -> Result<Vec<f32>> {
        let t = &self.target;
        let n = t.num_steps();
        if n == 0 {
            return Err(RewardError::Data("no target demo steps".into()));
        }
        let mut out = Scores::new();
        self.score(
            &t.observations,
            &t.actions,
            &t.observations,
            &vec![0.0; n],
            &mut out,
        )?;
        Ok(out.reward)
    }

    /// The mean of [`RewardModel::stationary_demo_rewards`] (`mpg_train::Absorbing::Expert`).
    pub fn stationary_demo_reward(&self) -> Result<f32> {
        let r = self.stationary_demo_rewards()?;
        Ok((r.iter().map(|&r| r as f64).sum::<f64>() / r.len() as f64) as f32)
    }

    /// The same components as [`RewardModel::score`] computed by the training passes'
    /// layers (slower; it checks the fast path): the LSTM run on the demos, the head's
    /// first layer on each row's concatenated `[embedding, (s, a) encoding]` rather than on
    /// folded per-demo constants. `(discriminator, proximity, proximity_next)`, with zeros
    /// for components the method lacks. Not for SQIL.
    pub fn score_reference(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let n = obs.len() / self.enc.obs_dim.max(1);
        self.enc.validate(obs, actions, next_obs, &vec![0.0; n])?;
        let (od, ad, w) = (self.enc.obs_dim, self.enc.act_dim, self.enc.sa_in());
        let mut d = vec![0.0; n];
        if let Some((shape, range)) = &self.nets.disc {
            let mut sa = vec![0.0; n * w];
            for i in 0..n {
                self.enc.sa(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &mut sa[i * w..(i + 1) * w],
                );
            }
            self.disc_reference(shape, &self.params.bufs()[range.clone()], &sa, n, &mut d)?;
        }
        let nets = self.scored_prox();
        let (mut p, mut pn) = (vec![0.0; n], vec![0.0; n]);
        let enc = |raw: &[f32]| -> Vec<f32> {
            let mut x = vec![0.0; n * od];
            for i in 0..n {
                self.enc
                    .obs(&raw[i * od..(i + 1) * od], &mut x[i * od..(i + 1) * od]);
            }
            x
        };
        let (xs, xn) = (enc(obs), enc(next_obs));
        let head = match self.config.method {
            Method::GoalPro => ProxHead::Sigmoid,
            _ => self.config.prox_head,
        };
        let mut tape = Tape::default();
        for r in nets {
            let net = self.prox_net(r)?;
            for (dst, x) in [(&mut p, &xs), (&mut pn, &xn)] {
                net.forward(x, n, &mut tape);
                for (a, &z) in dst.iter_mut().zip(tape.output()) {
                    *a += head.apply(z) / nets.len() as f32;
                }
            }
        }
        Ok((d, p, pn))
    }

    /// `d` of `n` encoded rows `sa` averaged over the scored target demos, by the training
    /// passes' layers (see [`RewardModel::score_reference`]), added into `d`.
    fn disc_reference(
        &self,
        shape: &DiscShape,
        params: &[Vec<f32>],
        sa: &[f32],
        n: usize,
        d: &mut [f32],
    ) -> Result<()> {
        let h = shape.hidden;
        let at = shape.lstm.map_or(0, |l| l.num_buffers());
        let (emb, k, e) = match &shape.lstm {
            Some(lstm) => {
                let k = self.demos.task_demos[0].len().min(self.config.score_demos);
                let (l, w) = (self.config.demo_len, self.enc.sa_in());
                let mut x = Vec::with_capacity(k * l * w);
                for &i in &self.demos.task_demos[0][..k] {
                    x.extend_from_slice(&self.demos.seqs[i * l * w..(i + 1) * l * w]);
                }
                let mut tape = LstmTape::default();
                let emb = lstm_forward(lstm, &params[..at], &x, k, l, &mut tape)?.to_vec();
                (emb, k, lstm.hidden)
            }
            None => (Vec::new(), 1, 0),
        };
        let sa_sizes = [shape.sa_in, h, h];
        let mut tape = Tape::default();
        Dense::new(&sa_sizes, &[Act::Tanh, Act::Tanh], &params[at..at + 4])?
            .forward(sa, n, &mut tape);
        let hs = tape.output().to_vec();
        let head_sizes = [e + h, h, 1];
        let head = Dense::new(&head_sizes, &[Act::Tanh, Act::Identity], &params[at + 4..])?;
        let mut x = vec![0.0; n * (e + h)];
        for j in 0..k {
            for (i, row) in x.chunks_exact_mut(e + h).enumerate() {
                row[..e].copy_from_slice(&emb[j * e..(j + 1) * e]);
                row[e..].copy_from_slice(&hs[i * h..(i + 1) * h]);
            }
            head.forward(&x, n, &mut tape);
            for (a, &z) in d.iter_mut().zip(tape.output()) {
                *a += sigmoid(z) / k as f32;
            }
        }
        Ok(())
    }

    /// Proximity `p(s)` of raw observations (`rows × obs_dim`) with the reference forward
    /// ([`RewardModel::score_reference`]); for GoalPro the ensemble mean. An error for
    /// methods without a proximity.
    pub fn proximity(&self, obs: &[f32]) -> Result<Vec<f32>> {
        if self.nets.prox.is_none() && self.nets.goal.is_empty() {
            return Err(RewardError::InvalidConfig(format!(
                "method `{}` has no proximity function",
                self.config.method
            )));
        }
        let n = obs.len() / self.enc.obs_dim;
        let acts = vec![0.0; n * self.enc.act_dim];
        Ok(self.score_reference(obs, &acts, obs)?.1)
    }
}
