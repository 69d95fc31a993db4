//! Evaluation: the deterministic policy over K episodes on held-out seeds.

use serde::{Deserialize, Serialize};

use crate::config::SuccessCriterion;
use crate::error::Result;
use crate::policy::{ActOutput, PolicySnapshot};
use mpg_envs::{AutoReset, EnvOptions, VecEnv, VecEnvConfig};

/// Episodes stepped together; more would only add envs that sit idle at the end.
const MAX_PARALLEL: usize = 32;

/// What an evaluation measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction of successful episodes, by the configured criterion.
    pub success_rate: f64,
    /// Fraction solved at any step.
    pub success_any: f64,
    /// Fraction solved at the last step.
    pub success_final: f64,
    /// Mean undiscounted env return.
    pub mean_return: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Seed of the first episode (episode `i` uses `seed + i`).
    pub seed: u64,
}

/// Writes the env actions of `n` observation rows: `act(obs, n, actions)`.
type ActFn<'a> = dyn FnMut(&[f32], usize, &mut [f32]) -> Result<()> + 'a;

/// Runs evaluations of one env on a fixed set of seeds.
pub struct Evaluator {
    venv: VecEnv,
    episodes: usize,
    seed: u64,
    criterion: SuccessCriterion,
    out: ActOutput,
}

impl Evaluator {
    /// An evaluator of `episodes` episodes of `id`, seeds `seed..seed + episodes`.
    pub fn new(
        id: &str,
        options: &EnvOptions,
        episodes: usize,
        seed: u64,
        criterion: SuccessCriterion,
        threads: usize,
    ) -> Result<Self> {
        let venv = VecEnv::new(
            id,
            options,
            episodes.clamp(1, MAX_PARALLEL),
            VecEnvConfig {
                // An ended env is reset on the next step with its action ignored; its later
                // outputs are simply not counted.
                autoreset: AutoReset::NextStep,
                num_threads: threads,
                serial: None,
            },
        )?;
        Ok(Evaluator {
            venv,
            episodes,
            seed,
            criterion,
            out: ActOutput::default(),
        })
    }

    /// Evaluate the deterministic policy (mean action, clipped; or the most likely choice).
    pub fn run(&mut self, policy: &mut PolicySnapshot) -> Result<EvalStats> {
        // On the envs' own threads: each parallel step then skips a hand-off to the pool.
        let pool = self.venv.step_pool();
        pool.install(|| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
            let mut out = std::mem::take(&mut self.out);
            let r = self.run_with(&mut |obs, n, actions| {
                policy.act(obs, n, true, false, &mut rng, &mut out)?;
                actions.copy_from_slice(&out.env);
                Ok(())
            });
            self.out = out;
            r
        })
    }

    /// Evaluate any [`mpg_envs::Policy`], one env row at a time.
    pub fn run_policy(&mut self, policy: &mut dyn mpg_envs::Policy) -> Result<EvalStats> {
        let (od, ad) = (self.venv.spec().obs_dim(), self.venv.spec().act_dim());
        self.run_with(&mut |obs, n, actions| {
            for i in 0..n {
                policy.act(
                    &obs[i * od..(i + 1) * od],
                    &mut actions[i * ad..(i + 1) * ad],
                )?;
            }
            Ok(())
        })
    }

    /// The evaluation loop; `act(obs, n, actions)` writes the env actions of `n` rows.
    fn run_with(&mut self, act: &mut ActFn<'_>) -> Result<EvalStats> {
        let n = self.venv.num_envs();
        let od = self.venv.spec().obs_dim();
        let (mut any, mut fin, mut ret, mut len) = (0usize, 0usize, 0.0f64, 0u64);
        let mut done_eps = 0;
        let mut actions = vec![0.0f32; n * self.venv.spec().act_dim()];
        while done_eps < self.episodes {
            let k = (self.episodes - done_eps).min(n);
            self.venv
                .reset(Some(self.seed.wrapping_add(done_eps as u64)))?;
            let mut active = vec![false; n];
            active[..k].iter_mut().for_each(|a| *a = true);
            let mut ep_ret = vec![0.0f64; n];
            let mut ep_len = vec![0u64; n];
            let mut ep_any = vec![false; n];
            let mut obs = self.venv.buffers().obs.clone();
            while active.iter().any(|&a| a) {
                act(&obs, n, &mut actions)?;
                let b = self.venv.step(&actions)?;
                for i in 0..k {
                    if !active[i] {
                        continue;
                    }
                    ep_ret[i] += b.rewards[i] as f64;
                    ep_len[i] += 1;
                    ep_any[i] |= b.success[i];
                    if b.terminated[i] || b.truncated[i] {
                        active[i] = false;
                        any += ep_any[i] as usize;
                        fin += b.success[i] as usize;
                        ret += ep_ret[i];
                        len += ep_len[i];
                    }
                }
                obs.copy_from_slice(&b.obs[..n * od]);
            }
            done_eps += k;
        }
        let e = self.episodes.max(1) as f64;
        let (success_any, success_final) = (any as f64 / e, fin as f64 / e);
        Ok(EvalStats {
            episodes: self.episodes,
            success_rate: match self.criterion {
                SuccessCriterion::Any => success_any,
                SuccessCriterion::Final => success_final,
            },
            success_any,
            success_final,
            mean_return: ret / e,
            mean_length: len as f64 / e,
            seed: self.seed,
        })
    }
}

use rand::SeedableRng;
