//! `mpg bench`.

use std::time::Instant;

use mpg_envs::{Policy, VecEnv, VecEnvConfig};
use serde_json::json;

use crate::{CliError, CliResult};

/// What to measure.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Env stepping with uniformly random actions (resets included).
    Env(EnvArgs),
}

/// Arguments of `mpg bench env`.
#[derive(clap::Args)]
pub struct EnvArgs {
    /// Environment id.
    id: String,
    /// Step a VecEnv of this many envs (0: a single env, no VecEnv).
    #[arg(long, default_value_t = 0)]
    vec: usize,
    /// VecEnv worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Total env steps to time.
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Seed of the env and the random actions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Run a benchmark.
pub fn run(c: Command) -> CliResult {
    match c {
        Command::Env(a) => env(a),
    }
}

fn env(a: EnvArgs) -> CliResult {
    if a.steps == 0 {
        return Err(CliError::Usage("--steps must be at least 1".into()));
    }
    let id = mpg_envs::registry::lookup(&a.id)?.id;
    let o = mpg_envs::EnvOptions::default();
    // Actions are drawn before the clock starts: we time the env, not the sampler.
    let probe = mpg_envs::make(id, &o)?;
    let spec = probe.spec().clone();
    let ad = spec.act_dim();
    let mut policy = mpg_envs::RandomPolicy::new(&spec);
    policy.reset(a.seed);
    // A long bank, so no env sees a short periodic sequence (which would drift it into a wall).
    let bank_rows = 65_536usize.max(4 * a.vec);
    let mut bank = vec![0.0f32; bank_rows * ad];
    for row in bank.chunks_mut(ad) {
        policy.act(&[], row)?;
    }
    let (elapsed, steps, threads) = if a.vec == 0 {
        let mut env = mpg_envs::make(id, &o)?;
        let mut obs = vec![0.0; spec.obs_dim()];
        env.reset(Some(a.seed), &mut obs)?;
        let t0 = Instant::now();
        for t in 0..a.steps {
            let k = (t as usize) % bank_rows;
            let out = env.step(&bank[k * ad..(k + 1) * ad], &mut obs)?;
            if out.terminated || out.truncated {
                env.reset(None, &mut obs)?;
            }
        }
        (t0.elapsed(), a.steps, 1)
    } else {
        let cfg = VecEnvConfig {
            num_threads: a.threads,
            ..Default::default()
        };
        let mut v = VecEnv::new(id, &o, a.vec, cfg)?;
        v.reset(Some(a.seed))?;
        let batch = a.vec * ad;
        let windows = bank.len() / batch;
        let iters = a.steps.div_ceil(a.vec as u64).max(1);
        let t0 = Instant::now();
        for it in 0..iters {
            let k = it as usize % windows;
            v.step(&bank[k * batch..(k + 1) * batch])?;
        }
        (t0.elapsed(), iters * a.vec as u64, v.num_threads())
    };
    let sps = steps as f64 / elapsed.as_secs_f64();
    if a.json {
        crate::print_json(&json!({
            "id": id,
            "num_envs": a.vec.max(1),
            "vec": a.vec > 0,
            "threads": threads,
            "steps": steps,
            "seconds": elapsed.as_secs_f64(),
            "steps_per_sec": sps,
        }));
    } else {
        println!(
            "{id}  envs={}  threads={threads}  steps={steps}  {:.3}s  steps_per_sec={sps:.0}",
            a.vec.max(1),
            elapsed.as_secs_f64()
        );
    }
    Ok(())
}
