//! `mpg eval`.

use rayon::prelude::*;
use serde_json::json;

use crate::{CliError, CliResult, PolicyChoice};

/// Arguments of `mpg eval`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment id.
    id: String,
    /// `expert` (the scripted expert), `random`, or a saved policy (a run's
    /// `policy.safetensors`).
    #[arg(long, default_value = "expert")]
    policy: String,
    /// Episodes to run.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Episode `i` resets the env and the policy with `seed + i`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Env options as JSON (see `EnvOptions`).
    #[arg(long)]
    options: Option<String>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// What one episode gave.
#[derive(Clone, Copy)]
struct EpisodeResult {
    success: bool,
    ret: f64,
    len: u32,
}

fn episode(
    id: &str,
    o: &mpg_envs::EnvOptions,
    policy: &PolicyChoice,
    seed: u64,
) -> CliResult<EpisodeResult> {
    let mut env = mpg_envs::make(id, o)?;
    let spec = env.spec().clone();
    let mut pol = policy.make(env.as_ref())?;
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut act = vec![0.0; spec.act_dim()];
    env.reset(Some(seed), &mut obs)?;
    pol.reset(seed);
    let mut r = EpisodeResult {
        success: false,
        ret: 0.0,
        len: 0,
    };
    loop {
        pol.act(&obs, &mut act)?;
        let out = env.step(&act, &mut obs)?;
        r.success |= out.success;
        r.ret += out.reward as f64;
        r.len += 1;
        if out.terminated || out.truncated {
            return Ok(r);
        }
    }
}

/// Run the evaluation.
pub fn run(a: Args) -> CliResult {
    if a.episodes == 0 {
        return Err(CliError::Usage("--episodes must be at least 1".into()));
    }
    let o = crate::parse_options(&a.options)?;
    let id = mpg_envs::registry::lookup(&a.id)?.id;
    // Fail fast on a bad policy or options before starting the workers.
    let policy = PolicyChoice::parse(&a.policy)?;
    policy.make(mpg_envs::make(id, &o)?.as_ref())?;
    let pb = crate::progress::bar(a.episodes as u64, "episodes", a.json);
    let results: Vec<CliResult<EpisodeResult>> = (0..a.episodes)
        .into_par_iter()
        .map(|i| {
            let r = episode(id, &o, &policy, a.seed.wrapping_add(i as u64));
            pb.inc(1);
            r
        })
        .collect();
    pb.finish_and_clear();
    let results: Vec<EpisodeResult> = results.into_iter().collect::<CliResult<_>>()?;
    let n = results.len() as f64;
    let success_rate = results.iter().filter(|r| r.success).count() as f64 / n;
    let mean_return = results.iter().map(|r| r.ret).sum::<f64>() / n;
    let mean_length = results.iter().map(|r| r.len as f64).sum::<f64>() / n;
    if a.json {
        crate::print_json(&json!({
            "id": id,
            "policy": a.policy,
            "episodes": a.episodes,
            "seed": a.seed,
            "success_rate": success_rate,
            "mean_return": mean_return,
            "mean_length": mean_length,
        }));
    } else {
        println!(
            "{id}  policy={}  episodes={}  success_rate={success_rate:.3}  mean_return={mean_return:.2}  mean_length={mean_length:.1}",
            a.policy, a.episodes
        );
    }
    Ok(())
}
