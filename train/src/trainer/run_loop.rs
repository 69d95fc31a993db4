//! The training loop: BC pretraining, then iterations of rollout, reward and PPO update
//! with evaluations and checkpoints along the way, and the final evaluation.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::results::{CurveRow, LoopTime, TrainResult};
use super::{Trainer, mix, on_pool};
use crate::error::{Result, TrainError};
use crate::eval::{EvalStats, Evaluator};
use mpg_envs::dataset::write_atomic;
use mpg_nn::fp::flush_subnormals;

impl Trainer {
    /// The run's result: `latest` (the curve's last evaluation of the current policy) when
    /// it already has `eval.final_episodes` episodes, else a fresh evaluation with that many.
    fn final_evaluation(&mut self, latest: Option<EvalStats>) -> Result<EvalStats> {
        let ev = &self.config.eval;
        let episodes = match (ev.final_episodes, latest) {
            (0, Some(e)) => return Ok(e),
            (n, Some(e)) if e.episodes == n => return Ok(e),
            (0, None) => ev.episodes.max(1),
            (n, _) => n,
        };
        let mut evaluator = Evaluator::new(
            &self.env_id,
            &self.options,
            episodes,
            ev.seed,
            ev.success,
            self.config.env_threads,
        )?;
        let mut p = self.policy()?;
        evaluator.run(&mut p)
    }

    /// Train until the budget is spent, calling `progress` after every iteration; returns the
    /// final result (also written as `result.json` beside `curve.csv` / `curve.jsonl` when
    /// there is an output directory).
    pub fn run(&mut self, progress: &mut dyn FnMut(&CurveRow)) -> Result<TrainResult> {
        let t_start = Instant::now();
        on_pool(|| self.pretrain())?;
        let mut session = Session::default();
        if self.iteration == 0 && self.curve.is_empty() {
            let ev = self.evaluate()?;
            let row = CurveRow {
                wall_clock_s: self.wall_clock(&t_start),
                eval: Some(ev),
                bc_weight: self.bc_weight,
                ..Default::default()
            };
            progress(&row);
            self.curve.push(row);
        }
        let total_iters = self.config.iterations();
        let mut last_eval: Option<EvalStats> = None;
        while self.iteration < total_iters {
            let row = self.iterate(&t_start, total_iters, &mut session)?;
            if let Some(ev) = &row.eval {
                last_eval = Some(ev.clone());
            }
            progress(&row);
            session.loop_time.add(&row);
            self.curve.push(row);
            let every = self.config.checkpoint_every as u64;
            if every > 0 && self.iteration.is_multiple_of(every) && self.iteration < total_iters {
                self.save_checkpoint(self.wall_clock(&t_start))?;
                self.write_curve()?;
            }
        }
        self.finish(&t_start, &session, last_eval)
    }

    /// Seconds since the run started: this session's and those before a resume.
    fn wall_clock(&self, t_start: &Instant) -> f64 {
        self.elapsed_before_s + t_start.elapsed().as_secs_f64()
    }

    /// One PPO iteration: roll out, relabel, update, evaluate when due; its curve row.
    fn iterate(
        &mut self,
        t_start: &Instant,
        total_iters: u64,
        session: &mut Session,
    ) -> Result<CurveRow> {
        if !self.envs_started {
            self.start_envs()?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(mix(self.config.seed, self.iteration));
        let t0 = Instant::now();
        let pool = self.venv.step_pool();
        let (eps, succ, ret) = pool.install(|| self.collect(&mut rng))?;
        let t1 = Instant::now();
        let mut reward_stats = on_pool(|| self.relabel())?;
        let t2 = Instant::now();
        if self.avg.is_none() {
            // The average starts where BC left the policy.
            self.update_average()?;
        }
        let upd = on_pool(|| flush_subnormals(|| self.ppo_update(&mut rng)))?;
        self.update_average()?;
        let t3 = Instant::now();
        self.norm.update(&self.buf.obs);
        let steps = self.config.steps_per_iteration() as u64;
        self.env_steps += steps;
        session.steps += steps;
        self.iteration += 1;
        session.train_s += (t3 - t0).as_secs_f64();
        let bc_weight = self.bc_weight;
        // The auxiliary weight's schedule starts with the policy's first update.
        if self.iteration > self.config.ppo.critic_warmup_iterations as u64 {
            self.bc_weight = (self.bc_weight * self.config.bc.aux_decay)
                .max(self.config.bc.aux_min_weight.min(self.bc_weight));
        }
        let eval = if self
            .iteration
            .is_multiple_of(self.config.eval.every_iterations as u64)
            || self.iteration == total_iters
        {
            Some(self.evaluate()?)
        } else {
            None
        };
        if eval.is_some() {
            reward_stats.extend(on_pool(|| self.diagnose())?);
        }
        let n = self.buf.rewards.len().max(1) as f64;
        Ok(CurveRow {
            iteration: self.iteration,
            env_steps: self.env_steps,
            wall_clock_s: self.wall_clock(t_start),
            env_steps_per_s: session.steps_per_s(),
            eval,
            train_episodes: eps,
            train_success: (eps > 0).then(|| succ as f64 / eps as f64),
            train_return: (eps > 0).then(|| ret / eps as f64),
            reward_mean: self.buf.rewards.iter().map(|&r| r as f64).sum::<f64>() / n,
            policy_loss: upd.policy_loss,
            value_loss: upd.value_loss,
            entropy: upd.entropy,
            bc_loss: upd.bc_loss,
            bc_weight,
            bound_loss: upd.bound_loss,
            approx_kl: upd.approx_kl,
            clip_fraction: upd.clip_fraction,
            grad_norm_policy: upd.grad_norm_policy,
            grad_norm_critic: upd.grad_norm_critic,
            rollout_s: (t1 - t0).as_secs_f64(),
            reward_s: (t2 - t1).as_secs_f64(),
            update_s: (t3 - t2).as_secs_f64(),
            reward_stats,
        })
    }

    /// The end of a run: the final evaluation, the last checkpoint, the result and (with an
    /// output directory) the curve, policy and result files.
    fn finish(
        &mut self,
        t_start: &Instant,
        session: &Session,
        last_eval: Option<EvalStats>,
    ) -> Result<TrainResult> {
        let latest = last_eval.or_else(|| self.curve.iter().rev().find_map(|r| r.eval.clone()));
        let final_eval = self.final_evaluation(latest)?;
        let wall = self.wall_clock(t_start);
        self.save_checkpoint(wall)?;
        let result = TrainResult {
            method: self.reward.name().to_string(),
            env: self.env_id.clone(),
            options: self.options.clone(),
            seed: self.config.seed,
            success_rate: final_eval.success_rate,
            final_eval,
            env_steps: self.env_steps,
            iterations: self.iteration,
            wall_clock_s: wall,
            env_steps_per_s: session.steps_per_s(),
            loop_time: session.loop_time,
            bc: self.bc_stats.clone(),
            config: self.config.clone(),
            commit: crate::build_commit().map(String::from),
        };
        if let Some(dir) = &self.out_dir {
            self.write_curve()?;
            self.save_policy(&dir.join("policy"))?;
            let json = serde_json::to_vec_pretty(&result)
                .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
            write_atomic(&dir.join("result.json"), &json)?;
        }
        Ok(result)
    }
}

/// This session's loop: env steps, seconds in the loop, and where they went.
#[derive(Debug, Default)]
struct Session {
    steps: u64,
    train_s: f64,
    loop_time: LoopTime,
}

impl Session {
    /// Env steps per second of the loop (see [`CurveRow::env_steps_per_s`]).
    fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.train_s.max(1e-9)
    }
}
