//! Pretraining on the demos alone, and the stats every training call reports.

use std::time::Instant;

use super::{RewardModel, Stats, StepAcc};
use crate::config::Method;
use crate::error::Result;

impl RewardModel {
    /// Train on the demos alone before any policy data: the discriminator on same-task
    /// positives and other-task negatives, the proximity with the target demos as expert
    /// states and the pool's transitions as non-expert ones (appendix C), GoalPro's ensemble
    /// on its labels. DVD is trained only here (the paper uses 200 steps), then frozen.
    ///
    /// `progress(step, steps)` is called after every step.
    pub fn pretrain(
        &mut self,
        steps: usize,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Stats> {
        self.pretrain_until(steps, progress, &|| false)
    }

    /// [`RewardModel::pretrain`], stopping early once `stop()` returns true (it is asked
    /// before every step): the steps run so far are kept, and the stats count them. With a
    /// `stop` that never fires this is `pretrain`, bit for bit.
    pub fn pretrain_until(
        &mut self,
        steps: usize,
        progress: &mut dyn FnMut(usize, usize),
        stop: &dyn Fn() -> bool,
    ) -> Result<Stats> {
        let t0 = Instant::now();
        let mut acc = StepAcc::default();
        let mut st = Stats {
            steps,
            ..Default::default()
        };
        if self.config.method == Method::Sqil {
            st.seconds = t0.elapsed().as_secs_f64();
            return Ok(st);
        }
        let (mut disc_steps, mut prox_steps) = (0, 0);
        let (mut disc_s, mut prox_s) = (0.0, 0.0);
        self.with_training(|me, tr| {
            for i in 0..steps {
                if stop() {
                    break;
                }
                let t = Instant::now();
                if me.disc_step(tr.disc.as_mut(), &mut acc)? {
                    disc_steps += 1;
                }
                let t1 = Instant::now();
                if me.prox_step(tr, &mut acc, true)? {
                    prox_steps += 1;
                }
                disc_s += (t1 - t).as_secs_f64();
                prox_s += t1.elapsed().as_secs_f64();
                progress(i + 1, steps);
            }
            Ok(())
        })?;
        st.disc_steps = disc_steps;
        st.prox_steps = prox_steps;
        st.disc_seconds = disc_s;
        st.prox_seconds = prox_s;
        self.refresh_fast()?;
        self.finish(st, acc, t0)
    }

    pub(super) fn finish(&self, mut st: Stats, acc: StepAcc, t0: Instant) -> Result<Stats> {
        st.disc_loss = acc.disc_loss.mean();
        st.disc_penalty = acc.disc_penalty.mean();
        st.disc_accuracy = acc.disc_acc.mean();
        st.disc_accuracy_other_task = acc.acc_other.mean();
        st.disc_accuracy_policy = acc.acc_policy.mean();
        st.prox_loss = acc.prox_loss.mean();
        if self.config.prox_dual_rate > 0.0 {
            st.prox_alpha = self.prox_alpha();
        }
        st.expert_states = self.expert_count();
        st.policy_transitions = self.policy_sa.len();
        st.seconds = t0.elapsed().as_secs_f64();
        Ok(st)
    }

    pub(super) fn expert_count(&self) -> usize {
        self.demos.target_states.len() / self.enc.obs_dim + self.relabelled.len()
    }
}
