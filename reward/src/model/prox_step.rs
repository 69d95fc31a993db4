//! One proximity step (Eq. 3), or one step of every GoalPro ensemble member.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::state::{GoalTrain, Training};
use super::{RewardModel, StepAcc};
use crate::config::Method;
use crate::data::sample_row;
use crate::error::{Result, RewardError};
use crate::losses;

impl RewardModel {
    /// One proximity step (or one step of every GoalPro member); `false` when there is
    /// nothing to train on.
    pub(super) fn prox_step(
        &mut self,
        tr: &mut Training,
        acc: &mut StepAcc,
        pretraining: bool,
    ) -> Result<bool> {
        if self.config.method == Method::GoalPro {
            return self.goal_step(&mut tr.goal, acc);
        }
        let Some(pt) = tr.prox.as_mut() else {
            return Ok(false);
        };
        let (b, od) = (self.config.batch_size, self.enc.obs_dim);
        let from_policy = !pretraining && !self.non_expert.is_empty();
        if !from_policy && self.demos.pool_s.is_empty() {
            return Ok(false);
        }
        let rng = &mut self.rng;
        let pick = |rng: &mut ChaCha8Rng, s: &mut Vec<f32>, next: &mut Vec<f32>| {
            if from_policy {
                let r = self.non_expert.row(self.non_expert.sample(rng));
                s.extend_from_slice(&r[..od]);
                next.extend_from_slice(&r[od..]);
            } else {
                let (i, row) = sample_row(&self.demos.pool_s, od, rng);
                s.extend_from_slice(row);
                next.extend_from_slice(&self.demos.pool_next[i * od..(i + 1) * od]);
            }
        };
        let (mut s_max, mut unused) = (Vec::with_capacity(b * od), Vec::with_capacity(b * od));
        let (mut s_c, mut n_c) = (Vec::with_capacity(b * od), Vec::with_capacity(b * od));
        for _ in 0..b {
            pick(rng, &mut s_max, &mut unused);
            pick(rng, &mut s_c, &mut n_c);
        }
        let n_target = self.demos.target_states.len() / od;
        let n_exp = n_target + self.relabelled.len();
        let mut s_e = Vec::with_capacity(b * od);
        for _ in 0..b {
            let i = rng.random_range(0..n_exp);
            if i < n_target {
                s_e.extend_from_slice(&self.demos.target_states[i * od..(i + 1) * od]);
            } else {
                s_e.extend_from_slice(self.relabelled.row(i - n_target));
            }
        }
        let x = &mut pt.x;
        x.clear();
        x.extend_from_slice(&s_max);
        x.extend_from_slice(&s_c);
        x.extend_from_slice(&n_c);
        x.extend_from_slice(&s_e);
        let c = &self.config;
        pt.flat.zero_grads();
        let (lv, viol) = losses::prox_grads(
            &pt.sizes,
            pt.flat.params(&self.params),
            x,
            losses::ProxGroups {
                max: b,
                pairs: b,
                expert: b,
            },
            (pt.alpha, c.beta, c.zeta, c.expert_slack * c.zeta),
            c.prox_head,
            &mut pt.ws,
            &mut pt.flat.grads,
        )?;
        let lv = lv as f32;
        if !lv.is_finite() {
            return Err(RewardError::InvalidValue(format!(
                "proximity loss is {lv}: training diverged"
            )));
        }
        pt.flat.step(&mut self.params)?;
        if c.prox_dual_rate > 0.0 {
            pt.alpha = dual_alpha(pt.alpha, viol, c);
        }
        acc.prox_loss.add(lv);
        Ok(true)
    }

    /// Eq. 3's α as the proximity's training state holds it (`None` without a proximity).
    pub fn prox_alpha(&self) -> Option<f32> {
        self.training.prox.as_ref().map(|p| p.alpha)
    }

    /// GoalPro: every member regresses `γ^(T−t)` on target states and 0 on policy states
    /// (half a batch each once there are policy states), each on its own bootstrap draw.
    pub(super) fn goal_step(&mut self, goal: &mut [GoalTrain], acc: &mut StepAcc) -> Result<bool> {
        let (b, od) = (self.config.batch_size, self.enc.obs_dim);
        let have_policy = !self.non_expert.is_empty();
        let n_exp = if have_policy { b / 2 } else { b };
        let mut total = 0.0;
        for g in goal.iter_mut() {
            let mut x = Vec::with_capacity(b * od);
            let mut y = Vec::with_capacity(b);
            for _ in 0..n_exp {
                let (i, row) = sample_row(&self.demos.target_states, od, &mut self.rng);
                x.extend_from_slice(row);
                y.push(self.demos.target_goal_labels[i]);
            }
            for _ in n_exp..b {
                let r = self.non_expert.row(self.non_expert.sample(&mut self.rng));
                x.extend_from_slice(&r[..od]);
            }
            y.resize(b, 0.0);
            let flat = &mut g.flat;
            let lv = losses::goal_grads(
                &g.sizes,
                flat.params(&self.params),
                &x,
                &y,
                (&mut g.tape, &mut g.d),
                &mut flat.grads,
            )?;
            total += lv as f32;
            flat.step(&mut self.params)?;
        }
        acc.prox_loss.add(total / goal.len().max(1) as f32);
        Ok(!goal.is_empty())
    }
}

/// One dual-ascent step on α ([`crate::RewardConfig::prox_dual_rate`]): multiplicative, so
/// that α moves by the same factor whatever its scale, with the step's error clipped to
/// ±1 so that one wild batch moves it by at most `exp(rate)`; kept within `[1e-6, 1e9]`
/// so that it can always come back.
pub(crate) fn dual_alpha(alpha: f32, violation: f64, c: &crate::RewardConfig) -> f32 {
    let eps = (c.prox_dual_tolerance * c.zeta) as f64;
    let err = (violation / eps - 1.0).clamp(-1.0, 1.0);
    let a = alpha as f64 * (c.prox_dual_rate as f64 * err).exp();
    a.clamp(1e-6, 1e9) as f32
}
