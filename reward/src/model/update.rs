//! The online update: observing policy transitions, the update loop, and routing the
//! observed states into the proximity's buffers.

use std::time::Instant;

use rayon::prelude::*;

use super::score::score_chunk;
use super::{RewardModel, RoutedDisc, Stats, StepAcc, UpdateStats};
use crate::data::Ring;
use crate::error::Result;
use crate::fast::Scratch;

impl RewardModel {
    /// Add policy transitions (flat row-major batches: `obs`, `next_obs` are
    /// `rows × obs_dim`, `actions` `rows × act_dim`, `dones` one 0/1 per row) to the
    /// discriminator's negatives and to the queue the next [`RewardModel::update`] relabels
    /// into the proximity's buffers. `next_obs` must be the true next observation (the final
    /// one at an episode end, not the reset); `dones` are validated but do not change the
    /// data, since the proximity constraint holds across the last step too.
    pub fn observe(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        dones: &[f32],
    ) -> Result<()> {
        let n = self.enc.validate(obs, actions, next_obs, dones)?;
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let mut sa = vec![0.0; self.enc.sa_in()];
        let mut raw = vec![0.0; 2 * od + ad];
        for i in 0..n {
            let (s, a, s2) = (
                &obs[i * od..(i + 1) * od],
                &actions[i * ad..(i + 1) * ad],
                &next_obs[i * od..(i + 1) * od],
            );
            self.enc.sa(s, a, &mut sa);
            self.policy_sa.push(&sa);
            raw[..od].copy_from_slice(s);
            raw[od..od + ad].copy_from_slice(a);
            raw[od + ad..].copy_from_slice(s2);
            self.pending.push(&raw);
        }
        Ok(())
    }

    /// Online training, Algorithm 1's reward part: `steps` discriminator steps (Eq. 1, with
    /// the observed policy samples as negatives), then relabelling of the newly observed
    /// states (`d(s,a) > c_thresh` → expert; before the discriminator's steps with
    /// [`RewardConfig::relabel_before_update`]), then `steps` proximity steps (Eq. 3). DVD
    /// and SQIL do not train online; their stats say so with zero steps.
    ///
    /// [`RewardConfig::relabel_before_update`]: crate::RewardConfig::relabel_before_update
    pub fn update(&mut self, steps: usize) -> Result<UpdateStats> {
        self.update_until(steps, &|| false)
    }

    /// [`RewardModel::update`], stopping early once `stop()` returns true (it is asked before
    /// every step): the steps run so far are kept, and the stats count them. With a `stop`
    /// that never fires this is `update`, bit for bit.
    pub fn update_until(&mut self, steps: usize, stop: &dyn Fn() -> bool) -> Result<UpdateStats> {
        self.update_steps(steps, steps, stop)
    }

    /// [`RewardModel::update_until`] with separate step counts: `disc_steps` discriminator
    /// steps and `prox_steps` proximity steps (`Stats::steps` is the larger).
    pub fn update_steps(
        &mut self,
        disc_steps: usize,
        prox_steps: usize,
        stop: &dyn Fn() -> bool,
    ) -> Result<UpdateStats> {
        let t0 = Instant::now();
        let mut acc = StepAcc::default();
        let mut st = Stats {
            steps: disc_steps.max(prox_steps),
            ..Default::default()
        };
        let m = self.config.method;
        let early = self.config.relabel_before_update;
        if early {
            st.relabelled = self.route_pending()?;
        }
        if m.trains_online() && m.has_discriminator() {
            let t = Instant::now();
            let mut n = 0;
            self.with_training(|me, tr| {
                for _ in 0..disc_steps {
                    if stop() {
                        break;
                    }
                    if me.disc_step(tr.disc.as_mut(), &mut acc)? {
                        n += 1;
                    }
                }
                Ok(())
            })?;
            st.disc_steps = n;
            self.refresh_disc()?;
            st.disc_seconds = t.elapsed().as_secs_f64();
        }
        if !early {
            st.relabelled = self.route_pending()?;
        }
        if m.trains_online() {
            let t = Instant::now();
            let mut n = 0;
            self.with_training(|me, tr| {
                for _ in 0..prox_steps {
                    if stop() {
                        break;
                    }
                    if me.prox_step(tr, &mut acc, false)? {
                        n += 1;
                    }
                }
                Ok(())
            })?;
            st.prox_steps = n;
            st.prox_seconds = t.elapsed().as_secs_f64();
        }
        self.updates += 1;
        self.finish(st, acc, t0)
    }

    /// Move the pending transitions into the proximity's buffers, relabelling with the
    /// current discriminator where the method does.
    pub(super) fn route_pending(&mut self) -> Result<usize> {
        let m = self.config.method;
        let n = self.pending.len();
        if n == 0 {
            return Ok(0);
        }
        let (od, ad) = (self.enc.obs_dim, self.enc.act_dim);
        let relabel = m.has_proximity() && m.has_discriminator();
        let mut d = vec![0.0; n];
        let scored = relabel && self.fast.disc.is_some();
        if relabel
            && let Some(fd) = &self.fast.disc
            && let Some((_, range)) = &self.nets.disc
        {
            let params = &self.params.bufs()[range.clone()];
            let mut sa = vec![0.0; n * self.enc.sa_in()];
            let w = self.enc.sa_in();
            for i in 0..n {
                let r = self.pending.row(i);
                self.enc
                    .sa(&r[..od], &r[od..od + ad], &mut sa[i * w..(i + 1) * w]);
            }
            // Spread over the cores (a rollout's 2 048 rows on one thread were 6% of a
            // training iteration), in the blocks `score` uses, so that its reuse of these
            // outputs gives the bits it would compute itself.
            let chunk = score_chunk(n);
            sa.par_chunks(chunk * w)
                .zip(d.par_chunks_mut(chunk))
                .for_each_init(Scratch::default, |s, (sa_c, d_c)| {
                    fd.forward(params, sa_c, d_c.len(), s, d_c)
                });
        }
        let mut count = 0;
        let mut s = vec![0.0; od];
        let mut tr = vec![0.0; 2 * od];
        for (i, &di) in d.iter().enumerate() {
            let r = self.pending.row(i);
            self.enc.obs(&r[..od], &mut s);
            if relabel && di > self.config.c_thresh {
                self.relabelled.push(&s);
                count += 1;
            } else {
                tr[..od].copy_from_slice(&s);
                self.enc.obs(&r[od + ad..], &mut tr[od..]);
                self.non_expert.push(&tr);
            }
        }
        let rows = std::mem::replace(
            &mut self.pending,
            Ring::new(2 * od + ad, self.config.buffer_capacity),
        );
        self.routed = scored.then_some(RoutedDisc { rows, d });
        Ok(count)
    }
}
