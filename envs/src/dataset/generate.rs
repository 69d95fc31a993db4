//! Generation: episodes of one env by its scripted expert (or random actions), in parallel
//! and deterministic for a seed (see the seeds section of [`crate::dataset`]).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Dataset;
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;

/// How to generate episodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenerateConfig {
    /// Episodes to keep.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Use the scripted expert (`true`) or uniformly random actions.
    pub expert: bool,
    /// Keep only episodes that succeed (demos); otherwise keep every attempt.
    pub only_successful: bool,
    /// End each episode at its first success (the options' `terminate_on_success`).
    pub stop_on_success: bool,
    /// Give up after this many attempts per kept episode.
    pub max_attempts_factor: usize,
}

impl Default for GenerateConfig {
    fn default() -> Self {
        GenerateConfig {
            episodes: 10,
            seed: 0,
            expert: true,
            only_successful: true,
            stop_on_success: true,
            max_attempts_factor: 10,
        }
    }
}

/// One episode as generated.
struct Rollout {
    seed: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    timeouts: Vec<bool>,
    successes: Vec<bool>,
}

/// Makes the policy of one episode, given the env it will act in (the scripted expert
/// comes from its env).
pub type PolicyMaker<'a> = &'a (dyn Fn(&dyn crate::Env) -> Result<Box<dyn crate::Policy>> + Sync);

fn rollout(id: &str, options: &EnvOptions, seed: u64, make: PolicyMaker<'_>) -> Result<Rollout> {
    let mut env = crate::registry::make(id, options)?;
    let spec = env.spec().clone();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let mut policy = make(env.as_ref())?;
    let mut obs = vec![0.0; od];
    let mut next = vec![0.0; od];
    let mut act = vec![0.0; ad];
    env.reset(Some(seed), &mut obs)?;
    policy.reset(seed);
    let cap = spec.horizon as usize;
    let mut r = Rollout {
        seed,
        obs: Vec::with_capacity(cap * od),
        next_obs: Vec::with_capacity(cap * od),
        actions: Vec::with_capacity(cap * ad),
        rewards: Vec::with_capacity(cap),
        terminals: Vec::with_capacity(cap),
        timeouts: Vec::with_capacity(cap),
        successes: Vec::with_capacity(cap),
    };
    loop {
        policy.act(&obs, &mut act)?;
        let out = env.step(&act, &mut next)?;
        r.obs.extend_from_slice(&obs);
        r.next_obs.extend_from_slice(&next);
        r.actions.extend_from_slice(&act);
        r.rewards.push(out.reward);
        r.terminals.push(out.terminated);
        r.timeouts.push(out.truncated);
        r.successes.push(out.success);
        if out.terminated || out.truncated {
            return Ok(r);
        }
        std::mem::swap(&mut obs, &mut next);
    }
}

/// Generate episodes of `id` in parallel; deterministic for a given config whatever the
/// number of threads (attempts run in batches and are kept in seed order).
///
/// `progress` is called with the number of episodes kept so far.
pub fn generate(
    id: &str,
    options: &EnvOptions,
    config: &GenerateConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset> {
    let expert = config.expert;
    let make = move |env: &dyn crate::Env| -> Result<Box<dyn crate::Policy>> {
        if expert {
            env.expert()
        } else {
            Ok(Box::new(crate::RandomPolicy::new(env.spec())))
        }
    };
    let d = generate_with(id, options, config, &make, progress)?;
    if d.num_episodes() < config.episodes {
        return Err(EnvError::Expert(format!(
            "{id}: only {} of {} episodes succeeded in {} attempts",
            d.num_episodes(),
            config.episodes,
            max_attempts(config)
        )));
    }
    Ok(d)
}

fn max_attempts(config: &GenerateConfig) -> usize {
    config
        .episodes
        .saturating_mul(config.max_attempts_factor.max(1))
}

/// [`generate`] with any policy (`make` builds one per episode; `config.expert` is not
/// read): a trained policy's episodes, e.g. DemoConditioned-BC's as the start of another
/// policy. Where [`generate`] fails when too few attempts succeed, this returns the
/// episodes kept when the attempts ran out (possibly none).
pub fn generate_with(
    id: &str,
    options: &EnvOptions,
    config: &GenerateConfig,
    make: PolicyMaker<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset> {
    let mut options = options.clone();
    if config.stop_on_success {
        options.terminate_on_success = true;
    }
    let spec = crate::registry::spec(id, &options)?;
    if config.episodes == 0 {
        return Err(EnvError::InvalidOptions(
            "episodes must be at least 1".into(),
        ));
    }
    let max_attempts = max_attempts(config);
    let batch = (rayon::current_num_threads() * 4).max(8);
    let mut kept: Vec<Rollout> = Vec::with_capacity(config.episodes);
    let mut next_seed = 0usize;
    while kept.len() < config.episodes && next_seed < max_attempts {
        let want = (config.episodes - kept.len()).min(batch).max(1);
        let n = if config.only_successful {
            want.max(batch.min(max_attempts - next_seed))
        } else {
            want
        };
        let n = n.min(max_attempts - next_seed);
        let results: Vec<Result<Rollout>> = (next_seed..next_seed + n)
            .into_par_iter()
            .map(|j| rollout(id, &options, config.seed.wrapping_add(j as u64), make))
            .collect();
        next_seed += n;
        for r in results {
            let r = r?;
            if kept.len() < config.episodes
                && (!config.only_successful || r.successes.iter().any(|&s| s))
            {
                kept.push(r);
            }
        }
        progress(kept.len());
    }
    let mut d = Dataset {
        tasks: vec![spec.id.clone()],
        obs_dim: spec.obs_dim(),
        act_dim: spec.act_dim(),
        ..Default::default()
    };
    for r in kept {
        d.episode_starts.push(d.rewards.len() as i64);
        d.episode_lengths.push(r.rewards.len() as i64);
        d.episode_seeds.push(r.seed);
        d.task_ids.extend(std::iter::repeat_n(0, r.rewards.len()));
        d.observations.extend(r.obs);
        d.next_observations.extend(r.next_obs);
        d.actions.extend(r.actions);
        d.rewards.extend(r.rewards);
        d.terminals.extend(r.terminals);
        d.timeouts.extend(r.timeouts);
        d.successes.extend(r.successes);
    }
    Ok(d)
}
