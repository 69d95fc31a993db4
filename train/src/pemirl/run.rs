//! PEMIRL's meta-training loop between iterations: the slots' episodes over the tasks, the
//! rollout, the discriminator's steps, the labels and PPO.

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use mpg_envs::dataset::Dataset;
use mpg_envs::{EnvOptions, EnvSpec, Space};

use super::reward::{Ctx, RewardNets, Sides, reward_step};
use super::update::{ContextPolicy, PpoRollout, evaluate, ppo_update};
use super::{
    Finished, INFO_RING, Meta, PemirlConfig, SALT, Slot, TaskSet, Zscore, demo_rows, push_action,
    resample, target_context,
};
use crate::conditioned::obs_stats;
use crate::config::TrainConfig;
use crate::democond::SetTape;
use crate::error::{Result, TrainError};
use crate::eval::EvalStats;
use crate::gae::compute_gae;
use crate::nn::Adam;
use crate::normalize::ObsNormalizer;
use crate::policy::{ActOutput, ActionKind, ActorCritic};

/// A run between iterations: the tasks and their envs, the networks and their optimisers.
pub(super) struct Run<'a> {
    pub(super) spec: EnvSpec,
    pub(super) options: &'a EnvOptions,
    pub(super) train: &'a TrainConfig,
    pub(super) config: &'a PemirlConfig,
    pub(super) tasks: TaskSet<'a>,
    pub(super) z: Zscore,
    pub(super) kind: ActionKind,
    pub(super) nets: RewardNets,
    pub(super) ac: ActorCritic,
    /// The policy's settings: the run's with PEMIRL's widths.
    pub(super) pcfg: TrainConfig,
    pub(super) identity: ObsNormalizer,
    pub(super) opt_p: Adam,
    pub(super) opt_c: Adam,
    pub(super) opt_r: Adam,
    pub(super) slots: Vec<Slot>,
    pub(super) finished: Vec<Finished>,
    pub(super) rng: ChaCha8Rng,
}

/// One iteration's transitions, time-major (`t · num_envs + env`).
pub(super) struct Batch {
    /// Policy inputs `[z(s), m]` and `[z(s'), m]`.
    pub(super) x: Vec<f32>,
    pub(super) xn: Vec<f32>,
    pub(super) raw: Vec<f32>,
    pub(super) logp: Vec<f32>,
    pub(super) values: Vec<f32>,
    pub(super) next_values: Vec<f32>,
    pub(super) ended: Vec<bool>,
    pub(super) terminated: Vec<bool>,
    pub(super) metas: Vec<Meta>,
    /// Transitions by the (task, demo) their episode was conditioned on.
    pub(super) by_group: BTreeMap<(usize, usize), Vec<usize>>,
    pub(super) episodes: usize,
    pub(super) successes: usize,
    pub(super) returns: f64,
}

impl<'a> Run<'a> {
    pub(super) fn new(
        target_id: &str,
        options: &'a EnvOptions,
        train: &'a TrainConfig,
        config: &'a PemirlConfig,
        target: &'a Dataset,
        pool: &'a Dataset,
    ) -> Result<Self> {
        config.validate()?;
        train.validate()?;
        let spec = mpg_envs::registry::spec(target_id, options)?;
        let kind = ActionKind::from_space(&spec.action_space)?;
        let (od, ad, head) = (spec.obs_dim(), spec.act_dim(), kind.head_dim());
        for (what, d) in [("target", target), ("pool", pool)] {
            if d.num_episodes() > 0 && (d.obs_dim != od || d.act_dim != ad) {
                return Err(TrainError::InvalidInput(format!(
                    "pemirl: {what} demos have obs/act widths {}/{}, {} has {od}/{ad}",
                    d.obs_dim, d.act_dim, spec.id
                )));
            }
            if d.observations
                .iter()
                .chain(&d.actions)
                .any(|v| !v.is_finite())
            {
                return Err(TrainError::InvalidInput(format!(
                    "pemirl: the {what} demos hold a NaN or infinity"
                )));
            }
        }
        let tasks = TaskSet::new(&spec.id, target, pool)?;
        for id in &tasks.ids[1..] {
            let s = mpg_envs::registry::spec(id, options)?;
            if s.obs_dim() != od || s.action_space != spec.action_space {
                return Err(TrainError::InvalidInput(format!(
                    "pemirl: pool task {id} has other observation or action spaces than {}",
                    spec.id
                )));
            }
        }
        let (mean, inv_std) = obs_stats(&[target, pool], od, config.std_floor);
        let cd = config.context_dim;
        let mut rng = ChaCha8Rng::seed_from_u64(crate::trainer::mix(train.seed, SALT));
        let nets = RewardNets::new(od, od + head, config, &mut rng)?;
        // The policy acts on [z(s), m]: its own spec has that observation width.
        let mut pspec = spec.clone();
        pspec.observation_space = Space::Box {
            low: vec![-1e6; od + cd],
            high: vec![1e6; od + cd],
        };
        let mut pcfg = train.clone();
        pcfg.policy_hidden = config.policy_hidden.clone();
        pcfg.critic_hidden = config.policy_hidden.clone();
        let ac = ActorCritic::new(&pspec, &pcfg, &mut rng)?;
        let identity = ObsNormalizer::new(crate::config::ObsNorm::None, &pspec.observation_space)?;
        let shapes: Vec<Vec<usize>> = nets.params.iter().map(|p| vec![p.len()]).collect();
        let slots = (0..train.num_envs)
            .map(|_| Slot {
                task: 0,
                demo: 0,
                ctx: vec![0.0; cd],
                envs: (0..tasks.ids.len()).map(|_| None).collect(),
                obs: vec![0.0; od],
                rows: Vec::new(),
                ep_len: 0,
                ep_return: 0.0,
                ep_success: false,
                episodes: 0,
            })
            .collect();
        let mut run = Run {
            opt_p: Adam::new(ac.actor_shapes(), train.ppo.policy_lr),
            opt_c: Adam::new(ac.critic_shapes(), train.ppo.critic_lr),
            opt_r: Adam::new(shapes, config.reward_lr),
            spec,
            options,
            train,
            config,
            tasks,
            z: Zscore { mean, inv_std },
            kind,
            nets,
            ac,
            pcfg,
            identity,
            slots,
            finished: Vec::new(),
            rng,
        };
        for e in 0..run.slots.len() {
            run.start(e)?;
        }
        Ok(run)
    }

    /// The mean of `q(m | τ)` for demo `demo` of task `task`.
    pub(super) fn context(&self, task: usize, demo: usize) -> Result<Vec<f32>> {
        let mut rows = Vec::new();
        let sp = self.tasks.demos[task][demo];
        demo_rows(&self.z, &self.kind, sp, self.config.demo_len, &mut rows);
        let (mu, _) = self
            .nets
            .encode(&rows, self.config.demo_len, &mut SetTape::default())?;
        Ok(mu)
    }

    /// Start slot `e`'s next episode: draw its task (uniform over the tasks) and a demo of
    /// it, set its context from that demo, reset its env (made on first use).
    pub(super) fn start(&mut self, e: usize) -> Result<()> {
        let task = self.rng.random_range(0..self.tasks.ids.len());
        let demo = self.rng.random_range(0..self.tasks.demos[task].len());
        let ctx = self.context(task, demo)?;
        let slot = &mut self.slots[e];
        slot.ctx = ctx;
        slot.task = task;
        slot.demo = demo;
        if slot.envs[task].is_none() {
            slot.envs[task] = Some(mpg_envs::make(&self.tasks.ids[task], self.options)?);
        }
        let env = slot.envs[task]
            .as_mut()
            .ok_or_else(|| TrainError::InvalidInput("pemirl: env not made".into()))?;
        // Training seeds per (slot, episode): distinct, reproducible, far from evaluation's.
        let s = crate::trainer::mix(self.train.seed ^ SALT, ((e as u64) << 40) | slot.episodes);
        env.reset(Some(s % crate::config::EVAL_SEED), &mut slot.obs)?;
        slot.episodes += 1;
        slot.rows.clear();
        slot.ep_len = 0;
        slot.ep_return = 0.0;
        slot.ep_success = false;
        Ok(())
    }

    /// `rollout_steps` steps of every slot with the current policy.
    pub(super) fn rollout(&mut self) -> Result<Batch> {
        let (n, t_steps) = (self.slots.len(), self.train.rollout_steps);
        let total = n * t_steps;
        let (od, ad) = (self.z.mean.len(), self.kind.act_dim());
        let w = self.kind.head_dim() + od;
        let xw = od + self.config.context_dim;
        let mut snap = self.ac.snapshot(&self.identity)?;
        let mut b = Batch {
            x: vec![0.0; total * xw],
            xn: vec![0.0; total * xw],
            raw: vec![0.0; total * ad],
            logp: vec![0.0; total],
            values: vec![0.0; total],
            next_values: vec![0.0; total],
            ended: vec![false; total],
            terminated: vec![false; total],
            metas: Vec::with_capacity(total),
            by_group: BTreeMap::new(),
            episodes: 0,
            successes: 0,
            returns: 0.0,
        };
        let mut out = ActOutput::default();
        let mut row = Vec::with_capacity(xw);
        let mut next = vec![0.0; od];
        for t in 0..t_steps {
            let base = t * n;
            for (e, slot) in self.slots.iter().enumerate() {
                row.clear();
                self.z.apply(&slot.obs, &mut row);
                row.extend_from_slice(&slot.ctx);
                b.x[(base + e) * xw..(base + e + 1) * xw].copy_from_slice(&row);
            }
            let x = &b.x[base * xw..(base + n) * xw];
            snap.act(x, n, false, true, &mut self.rng, &mut out)?;
            for e in 0..n {
                let i = base + e;
                let a_env = &out.env[e * ad..(e + 1) * ad];
                b.raw[i * ad..(i + 1) * ad].copy_from_slice(&out.raw[e * ad..(e + 1) * ad]);
                b.logp[i] = out.log_prob[e];
                b.values[i] = out.value[e];
                let slot = &mut self.slots[e];
                let env = slot.envs[slot.task].as_mut().ok_or_else(|| {
                    TrainError::InvalidInput("pemirl: a slot lost its env".into())
                })?;
                let step = env.step(a_env, &mut next)?;
                if next.iter().any(|v| !v.is_finite()) {
                    return Err(TrainError::Diverged(format!(
                        "{} returned a non-finite observation",
                        self.tasks.ids[slot.task]
                    )));
                }
                // The policy's own (z(s), a) rows, for the information term.
                self.z.apply(&slot.obs, &mut slot.rows);
                push_action(&self.kind, a_env, &mut slot.rows);
                slot.ep_len += 1;
                slot.ep_return += step.reward as f64;
                slot.ep_success |= step.success;
                row.clear();
                self.z.apply(&next, &mut row);
                row.extend_from_slice(&slot.ctx);
                b.xn[i * xw..(i + 1) * xw].copy_from_slice(&row);
                b.terminated[i] = step.terminated;
                b.ended[i] = step.terminated || step.truncated;
                b.metas.push(Meta {
                    task: slot.task,
                    demo: slot.demo,
                    terminated: step.terminated,
                });
                if !b.ended[i] {
                    slot.obs.copy_from_slice(&next);
                    continue;
                }
                b.episodes += 1;
                b.successes += slot.ep_success as usize;
                b.returns += slot.ep_return;
                let rows = resample(&slot.rows, slot.ep_len, w, self.config.demo_len);
                if self.finished.len() == INFO_RING {
                    self.finished.remove(0);
                }
                self.finished.push(Finished {
                    rows,
                    ctx: slot.ctx.clone(),
                });
                self.start(e)?;
            }
        }
        snap.values(&b.xn, total, &mut b.next_values)?;
        for (i, m) in b.metas.iter().enumerate() {
            b.by_group.entry((m.task, m.demo)).or_default().push(i);
        }
        Ok(b)
    }

    /// One discriminator step on this rollout.
    pub(super) fn reward_step(&mut self, b: &Batch) -> Result<f64> {
        let sides = Sides {
            x: &b.x,
            xn: &b.xn,
            logp: &b.logp,
            metas: &b.metas,
            by_group: &b.by_group,
        };
        let ctx = Ctx {
            ac: &self.ac,
            tasks: &self.tasks,
            z: &self.z,
            kind: &self.kind,
            config: self.config,
            gamma: self.train.ppo.gamma as f32,
        };
        reward_step(
            &mut self.nets,
            &mut self.opt_r,
            &ctx,
            &sides,
            &self.finished,
            &mut self.rng,
        )
    }

    /// The rollout's rewards `f(s, s', m) − log π(a | s, m)`, `m` recomputed from each
    /// episode's demo with the updated encoder.
    pub(super) fn label(&self, b: &Batch) -> Result<Vec<f32>> {
        let (od, xw) = (self.z.mean.len(), b.x.len() / b.logp.len().max(1));
        let gamma = self.train.ppo.gamma as f32;
        let mut rewards = vec![0.0f32; b.logp.len()];
        let (mut f, mut xs, mut xn, mut term) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (&(task, demo), idx) in &b.by_group {
            let mu = self.context(task, demo)?;
            xs.clear();
            xn.clear();
            term.clear();
            for &i in idx {
                xs.extend_from_slice(&b.x[i * xw..i * xw + od]);
                xs.extend_from_slice(&mu);
                xn.extend_from_slice(&b.xn[i * xw..i * xw + od]);
                xn.extend_from_slice(&mu);
                term.push(b.metas[i].terminated);
            }
            self.nets.f(&xs, &xn, &term, gamma, &mut f)?;
            for (k, &i) in idx.iter().enumerate() {
                rewards[i] = f[k] - b.logp[i];
            }
        }
        if rewards.iter().any(|r| !r.is_finite()) {
            return Err(TrainError::Diverged("pemirl: a non-finite reward".into()));
        }
        Ok(rewards)
    }

    /// GAE on `rewards` (a termination is worth 0), then PPO's update.
    pub(super) fn ppo(
        &mut self,
        b: &Batch,
        rewards: &[f32],
        it: u64,
        iterations: u64,
    ) -> Result<crate::trainer::UpdateStats> {
        let total = rewards.len();
        let (mut adv, mut ret) = (vec![0.0; total], vec![0.0; total]);
        compute_gae(
            self.slots.len(),
            rewards,
            &b.values,
            &b.next_values,
            &b.terminated,
            &b.ended,
            0.0,
            self.train.ppo.gamma as f32,
            self.train.ppo.gae_lambda as f32,
            &mut adv,
            &mut ret,
        );
        let opts = (&mut self.opt_p, &mut self.opt_c);
        let rollout = PpoRollout {
            x: &b.x,
            raw: &b.raw,
            logp: &b.logp,
            adv: &adv,
            ret: &ret,
        };
        ppo_update(
            &mut self.ac,
            opts,
            self.train,
            (it, iterations),
            &rollout,
            &mut self.rng,
        )
    }

    /// The policy on the target, conditioned on its demos.
    pub(super) fn evaluate(&self, episodes: usize) -> Result<EvalStats> {
        let ctx = target_context(&self.nets, &self.tasks, &self.z, &self.kind, self.config)?;
        let policy = ContextPolicy::new(&self.ac, &self.identity, &self.z, ctx)?;
        evaluate(&self.spec.id, self.options, self.train, policy, episodes)
    }
}
