//! One iteration's transitions: stepping the envs with the current policy into a
//! time-major [`Rollout`], then relabelling its rewards and computing GAE.

use rand_chacha::ChaCha8Rng;

use super::{Trainer, mix};
use crate::error::{Result, TrainError};
use crate::gae::compute_gae;
use crate::policy::{ActHow, ActOutput, ActScratch, act, values};
use crate::reward::{RewardSource, RewardStats, Transitions};

/// Rollouts sample their actions and record the critic's values.
const SAMPLING: ActHow = ActHow {
    deterministic: false,
    with_values: true,
};

/// Storage of one rollout, time-major (`index = t · num_envs + env`).
#[derive(Debug, Default)]
pub(super) struct Rollout {
    pub(super) obs: Vec<f32>,
    pub(super) next_obs: Vec<f32>,
    pub(super) raw_actions: Vec<f32>,
    pub(super) env_actions: Vec<f32>,
    pub(super) log_probs: Vec<f32>,
    pub(super) values: Vec<f32>,
    pub(super) next_values: Vec<f32>,
    pub(super) env_rewards: Vec<f32>,
    pub(super) rewards: Vec<f32>,
    pub(super) terminated: Vec<bool>,
    pub(super) ended: Vec<bool>,
    pub(super) successes: Vec<bool>,
    pub(super) advantages: Vec<f32>,
    pub(super) returns: Vec<f32>,
}

impl Rollout {
    /// Size the buffers for `total` transitions (kept from the last iteration when equal).
    fn resize(&mut self, total: usize, od: usize, ad: usize) {
        self.obs.resize(total * od, 0.0);
        self.next_obs.resize(total * od, 0.0);
        self.raw_actions.resize(total * ad, 0.0);
        self.env_actions.resize(total * ad, 0.0);
        for v in [
            &mut self.log_probs,
            &mut self.values,
            &mut self.next_values,
            &mut self.env_rewards,
            &mut self.rewards,
            &mut self.advantages,
            &mut self.returns,
        ] {
            v.resize(total, 0.0);
        }
        for v in [&mut self.terminated, &mut self.ended, &mut self.successes] {
            v.resize(total, false);
        }
    }
}

/// Running statistics of the training episodes of each env.
#[derive(Debug, Default, Clone)]
pub(super) struct EpisodeTrack {
    ret: Vec<f64>,
    any_success: Vec<bool>,
    /// Steps left before env `e`'s first episode is cut short (0: no cut pending); see
    /// [`crate::TrainConfig::stagger_episodes`].
    cut: Vec<u64>,
}

impl Trainer {
    /// Reset the training envs on fresh seeds for this session and start the episode
    /// statistics.
    pub(super) fn start_envs(&mut self) -> Result<()> {
        // Fresh, distinct streams per session (iteration in the mix), far below EVAL_SEED in
        // practice and independent of it whatever the values, since every seed is its own
        // ChaCha stream.
        let base = mix(self.config.seed, self.iteration) % (1 << 28);
        self.venv.reset(Some(base))?;
        self.cur_obs = self.venv.buffers().obs.clone();
        let n = self.config.num_envs;
        let horizon = u64::from(self.spec.horizon);
        self.track = EpisodeTrack {
            ret: vec![0.0; n],
            any_success: vec![false; n],
            cut: (0..n as u64)
                .map(|i| {
                    if self.config.stagger_episodes {
                        horizon * i / n as u64
                    } else {
                        0
                    }
                })
                .collect(),
        };
        self.envs_started = true;
        Ok(())
    }

    /// Roll out one iteration; returns (episodes ended, of which successful, their returns).
    pub(super) fn collect(&mut self, rng: &mut ChaCha8Rng) -> Result<(usize, usize, f64)> {
        let n = self.config.num_envs;
        let steps = self.config.rollout_steps;
        let (od, ad) = (self.spec.obs_dim(), self.spec.act_dim());
        let total = n * steps;
        self.buf.resize(total, od, ad);
        // The policy acts on its own buffers: no copy of the weights per iteration.
        let nets = self.ac.nets_with(self.ac.actor_params())?;
        let mut scratch = ActScratch::default();
        let mut out = ActOutput::default();
        let mut trunc_rows: Vec<usize> = Vec::with_capacity(n);
        let mut trunc_obs: Vec<f32> = Vec::with_capacity(n * od);
        let mut trunc_vals: Vec<f32> = Vec::with_capacity(n);
        let (mut eps, mut succ, mut rets) = (0usize, 0usize, 0.0f64);
        let mut cut_now = vec![false; n];
        for t in 0..steps {
            let base = t * n;
            act(
                &nets,
                &self.norm,
                &mut scratch,
                &self.cur_obs,
                n,
                SAMPLING,
                rng,
                &mut out,
            )?;
            let b = &mut self.buf;
            b.obs[base * od..(base + n) * od].copy_from_slice(&self.cur_obs);
            b.raw_actions[base * ad..(base + n) * ad].copy_from_slice(&out.raw);
            b.env_actions[base * ad..(base + n) * ad].copy_from_slice(&out.env);
            b.log_probs[base..base + n].copy_from_slice(&out.log_prob);
            b.values[base..base + n].copy_from_slice(&out.value);
            let o = self.venv.step(&out.env)?;
            trunc_rows.clear();
            trunc_obs.clear();
            for e in 0..n {
                let i = base + e;
                b.env_rewards[i] = o.rewards[e];
                b.terminated[i] = o.terminated[e];
                b.ended[i] = o.terminated[e] || o.truncated[e];
                b.successes[i] = o.success[e];
                let src = if o.has_final[e] { &o.final_obs } else { &o.obs };
                b.next_obs[i * od..(i + 1) * od].copy_from_slice(&src[e * od..(e + 1) * od]);
                if o.truncated[e] && !o.terminated[e] {
                    trunc_rows.push(i);
                    trunc_obs.extend_from_slice(&o.final_obs[e * od..(e + 1) * od]);
                }
                cut_now[e] = false;
                let cut = &mut self.track.cut[e];
                if b.ended[i] {
                    *cut = 0;
                } else if *cut > 0 {
                    *cut -= 1;
                    if *cut == 0 {
                        // A truncation of our own: the env goes on from `o.obs` unless reset.
                        cut_now[e] = true;
                        b.ended[i] = true;
                        trunc_rows.push(i);
                        trunc_obs.extend_from_slice(&o.obs[e * od..(e + 1) * od]);
                    }
                }
                self.track.ret[e] += o.rewards[e] as f64;
                self.track.any_success[e] |= o.success[e];
                if b.ended[i] {
                    // A cut episode is not a finished one: not in the training statistics.
                    if !cut_now[e] {
                        eps += 1;
                        succ += self.track.any_success[e] as usize;
                        rets += self.track.ret[e];
                    }
                    self.track.ret[e] = 0.0;
                    self.track.any_success[e] = false;
                }
            }
            self.cur_obs.copy_from_slice(&o.obs);
            if cut_now.iter().any(|&c| c) {
                self.venv.reset_masked(&cut_now, None)?;
                let fresh = &self.venv.buffers().obs;
                for (e, _) in cut_now.iter().enumerate().filter(|(_, c)| **c) {
                    self.cur_obs[e * od..(e + 1) * od]
                        .copy_from_slice(&fresh[e * od..(e + 1) * od]);
                }
            }
            if !trunc_rows.is_empty() {
                // Truncation is not termination: bootstrap from the real last observation.
                trunc_vals.resize(trunc_rows.len(), 0.0);
                let rows = trunc_rows.len();
                values(
                    &nets,
                    &self.norm,
                    &mut scratch,
                    &trunc_obs,
                    rows,
                    &mut trunc_vals,
                )?;
                for (&i, &v) in trunc_rows.iter().zip(&trunc_vals) {
                    self.buf.next_values[i] = v;
                }
            }
        }
        let mut last = vec![0.0f32; n];
        values(&nets, &self.norm, &mut scratch, &self.cur_obs, n, &mut last)?;
        let b = &mut self.buf;
        for t in 0..steps {
            for (e, &last_v) in last.iter().enumerate() {
                let i = t * n + e;
                if b.ended[i] {
                    continue;
                }
                b.next_values[i] = if t + 1 < steps {
                    b.values[i + n]
                } else {
                    last_v
                };
            }
        }
        Ok((eps, succ, rets))
    }

    /// Relabel the rollout with the reward source (after its `observe` and `update`), then
    /// compute GAE with the absorbing value where configured.
    pub(super) fn relabel(&mut self) -> Result<RewardStats> {
        let (od, ad, n) = (
            self.spec.obs_dim(),
            self.spec.act_dim(),
            self.config.num_envs,
        );
        let mut rewards = std::mem::take(&mut self.buf.rewards);
        let result = relabel_with(self.reward.as_mut(), &self.buf, od, ad, n, &mut rewards);
        self.buf.rewards = rewards;
        let mut stats = result?;
        if let Some(i) = self.buf.rewards.iter().position(|r| !r.is_finite()) {
            return Err(TrainError::Diverged(format!(
                "reward `{}` gave {} for transition {i}",
                self.reward.name(),
                self.buf.rewards[i]
            )));
        }
        let gamma = self.config.ppo.gamma as f32;
        let mut terminal_value = 0.0f32;
        if self.config.absorbing.from_demos()
            && let Some(r) = self.reward.absorbing_reward(self.config.absorbing)?
        {
            if !r.is_finite() {
                return Err(TrainError::Diverged(format!(
                    "reward `{}` gave {r} for the absorbing state",
                    self.reward.name()
                )));
            }
            terminal_value = r / (1.0 - gamma);
            stats.insert("absorbing_reward".into(), r.into());
        }
        let b = &mut self.buf;
        compute_gae(
            self.config.num_envs,
            &b.rewards,
            &b.values,
            &b.next_values,
            &b.terminated,
            &b.ended,
            terminal_value,
            gamma,
            self.config.ppo.gae_lambda as f32,
            &mut b.advantages,
            &mut b.returns,
        );
        Ok(stats)
    }
}

impl Trainer {
    /// The reward's diagnostics for the rollout it last relabelled.
    pub(super) fn diagnose(&mut self) -> Result<RewardStats> {
        let (od, ad, n) = (
            self.spec.obs_dim(),
            self.spec.act_dim(),
            self.config.num_envs,
        );
        let tr = transitions(&self.buf, od, ad, n);
        self.reward.diagnose(&tr)
    }
}

fn transitions(b: &Rollout, obs_dim: usize, act_dim: usize, num_envs: usize) -> Transitions<'_> {
    Transitions {
        len: b.env_rewards.len(),
        obs_dim,
        act_dim,
        num_envs,
        obs: &b.obs,
        actions: &b.env_actions,
        next_obs: &b.next_obs,
        dones: &b.ended,
        terminated: &b.terminated,
        env_rewards: &b.env_rewards,
        successes: &b.successes,
    }
}

fn relabel_with(
    reward: &mut dyn RewardSource,
    b: &Rollout,
    od: usize,
    ad: usize,
    n: usize,
    out: &mut [f32],
) -> Result<RewardStats> {
    let tr = transitions(b, od, ad, n);
    reward.observe(&tr)?;
    let mut stats = reward.update()?;
    let t = std::time::Instant::now();
    reward.relabel(&tr, out)?;
    // Beside the update's own disc/prox seconds, so a curve row shows where the step went.
    stats.insert("score_seconds".into(), t.elapsed().as_secs_f64().into());
    Ok(stats)
}
