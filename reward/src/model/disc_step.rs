//! One discriminator step: a batch of positives and negatives, the loss's gradient (with
//! the gradient penalty where it is on), Adam.

use rand::RngExt;

use super::state::DiscTrain;
use super::{RewardModel, StepAcc};
use crate::config::Method;
use crate::data::sample_row;
use crate::error::{Result, RewardError};
use crate::losses;

impl RewardModel {
    /// One discriminator step; `false` if the method has none or there are no negatives.
    pub(super) fn disc_step(
        &mut self,
        dt: Option<&mut DiscTrain>,
        acc: &mut StepAcc,
    ) -> Result<bool> {
        let m = self.config.method;
        let Some(dt) = dt else {
            return Ok(false);
        };
        let b = self.config.batch_size;
        let w = self.enc.sa_in();
        let nt = self.demos.num_tasks();
        let use_policy = !self.policy_sa.is_empty() && m != Method::Dvd;
        let other_tasks = nt > 1;
        if !use_policy && !other_tasks {
            return Ok(false);
        }
        let pf = if !other_tasks {
            1.0
        } else if use_policy {
            self.config.policy_negative_fraction
        } else {
            0.0
        };
        let mut sa = Vec::with_capacity(b * w);
        let mut labels = Vec::with_capacity(b);
        // 0: other-task negative, 1: policy negative, 2: positive.
        let mut kinds = Vec::with_capacity(b);
        let mut demo_rows = Vec::with_capacity(b);
        let mut idx = Vec::new();
        if m.conditioned() {
            let k = self
                .config
                .demos_per_step
                .min(self.demos.demo_task.len())
                .max(1);
            let on_target = use_policy && self.config.policy_negatives_on_target;
            // With policy negatives on the target, slot 0 is always a target demo (task 0).
            let off = if on_target {
                0
            } else {
                self.rng.random_range(0..nt)
            };
            for j in 0..k {
                // Balanced over tasks: demo j conditions on task (off + j) mod nt.
                let t = (off + j) % nt;
                let ds = &self.demos.task_demos[t];
                idx.push(ds[self.rng.random_range(0..ds.len())]);
            }
            for r in 0..b {
                let j = r % k;
                let t = self.demos.demo_task[idx[j]];
                self.fill_row(t, r, b, pf, &mut sa, &mut labels, &mut kinds);
                let policy_row = kinds.last() == Some(&1);
                demo_rows.push(if on_target && policy_row { 0 } else { j as u32 });
            }
        } else {
            for r in 0..b {
                demo_rows.push(0);
                self.fill_row(0, r, b, pf, &mut sa, &mut labels, &mut kinds);
            }
        }
        let (l, w_sa) = (self.config.demo_len, self.enc.sa_in());
        let mut seqs = Vec::with_capacity(idx.len() * l * w_sa);
        for &i in &idx {
            seqs.extend_from_slice(&self.demos.seqs[i * l * w_sa..(i + 1) * l * w_sa]);
        }
        dt.flat.zero_grads();
        let batch = losses::DiscBatch {
            demos: &seqs,
            num_demos: idx.len().max(1),
            demo_len: l,
            demo_idx: &demo_rows,
            sa: &sa,
            labels: &labels,
        };
        let lv = losses::disc_grads(
            &dt.shape,
            dt.flat.params(&self.params),
            &batch,
            &mut dt.ws,
            &mut dt.flat.grads,
        )?;
        if !lv.is_finite() {
            return Err(RewardError::InvalidValue(format!(
                "discriminator loss is {lv}: training diverged"
            )));
        }
        let coef = self.config.grad_penalty_weight();
        if coef > 0.0 && b >= 2 {
            let gp = self.penalty_step(dt, &sa, &demo_rows, coef)?;
            acc.disc_penalty.add(gp as f32);
        }
        dt.flat.step(&mut self.params)?;
        let lv = lv as f32;
        let zv = &dt.ws.logits;
        acc.disc_loss.add(lv);
        record_accuracy(acc, zv, &labels, &kinds);
        Ok(true)
    }

    /// The gradient penalty of a step's batch `sa` (rows conditioned on `demo_rows`), its
    /// gradient added into the step's; returns the (weighted) penalty.
    fn penalty_step(
        &mut self,
        dt: &mut DiscTrain,
        sa: &[f32],
        demo_rows: &[u32],
        coef: f32,
    ) -> Result<f64> {
        let (b, w) = (self.config.batch_size, self.enc.sa_in());
        // Row r < b/2 is a positive and row r + b/2 its negative (`fill_row`); each
        // interpolate keeps the positive's conditioning demo.
        let half = b / 2;
        let e_w = dt.shape.lstm.map_or(0, |l| l.hidden);
        let emb = dt.ws.demo_embeddings();
        let (mut x_hat, mut e_hat) = (Vec::with_capacity(half * w), Vec::new());
        for r in 0..half {
            let t: f32 = self.rng.random();
            let (pos, neg) = (
                &sa[r * w..(r + 1) * w],
                &sa[(r + half) * w..(r + half + 1) * w],
            );
            x_hat.extend(pos.iter().zip(neg).map(|(&p, &q)| t * p + (1.0 - t) * q));
            if e_w > 0 {
                let j = demo_rows[r] as usize;
                e_hat.extend_from_slice(&emb[j * e_w..(j + 1) * e_w]);
            }
        }
        let gp = losses::disc_grad_penalty(
            &dt.shape,
            dt.flat.params(&self.params),
            &x_hat,
            &e_hat,
            coef,
            &mut dt.penalty,
            &mut dt.flat.grads,
        )?;
        if !gp.is_finite() {
            return Err(RewardError::InvalidValue(format!(
                "discriminator gradient penalty is {gp}: training diverged"
            )));
        }
        Ok(gp)
    }

    /// Row `r` of a batch of `b` conditioned on task `t`: the first half positives (an
    /// (s, a) of task `t`), the second half negatives (a policy sample with probability
    /// `pf`, else an (s, a) of another task).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fill_row(
        &mut self,
        t: usize,
        r: usize,
        b: usize,
        pf: f32,
        sa: &mut Vec<f32>,
        labels: &mut Vec<f32>,
        kinds: &mut Vec<u8>,
    ) {
        let w = self.enc.sa_in();
        let nt = self.demos.num_tasks();
        let rng = &mut self.rng;
        if r < b / 2 {
            let (_, row) = sample_row(&self.demos.task_sa[t], w, rng);
            sa.extend_from_slice(row);
            labels.push(1.0);
            kinds.push(2);
        } else if rng.random::<f32>() < pf {
            let i = self.policy_sa.sample(rng);
            sa.extend_from_slice(self.policy_sa.row(i));
            labels.push(0.0);
            kinds.push(1);
        } else {
            let mut o = rng.random_range(0..nt - 1);
            if o >= t {
                o += 1;
            }
            let (_, row) = sample_row(&self.demos.task_sa[o], w, rng);
            sa.extend_from_slice(row);
            labels.push(0.0);
            kinds.push(0);
        }
    }
}

/// Fraction of rows whose logit sign matches the 0/1 label.
fn accuracy(z: &[f32], y: &[f32]) -> f32 {
    if z.is_empty() {
        return 0.0;
    }
    let ok = z
        .iter()
        .zip(y)
        .filter(|(z, y)| (**z > 0.0) == (**y > 0.5))
        .count();
    ok as f32 / z.len() as f32
}

/// The step's accuracy on all rows of the batch, on its other-task negatives (kind 0) and
/// on its policy negatives (kind 1).
fn record_accuracy(acc: &mut StepAcc, zv: &[f32], labels: &[f32], kinds: &[u8]) {
    acc.disc_acc.add(accuracy(zv, labels));
    for (kind, a) in [(0u8, &mut acc.acc_other), (1u8, &mut acc.acc_policy)] {
        let (zs, ys): (Vec<f32>, Vec<f32>) = zv
            .iter()
            .zip(labels)
            .zip(kinds)
            .filter(|(_, k)| **k == kind)
            .map(|((z, y), _)| (*z, *y))
            .unzip();
        if !zs.is_empty() {
            a.add(accuracy(&zs, &ys));
        }
    }
}
