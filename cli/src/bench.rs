//! `mpg bench`.

use std::time::{Duration, Instant};

use mpg_envs::{Policy, VecEnv, VecEnvConfig};
use serde_json::json;

use crate::{CliError, CliResult};

/// What to measure.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Env stepping with uniformly random actions (resets included).
    Env(EnvArgs),
    /// Batched reward scoring (`RewardModel::score`) on the family preset's demos.
    Reward(RewardArgs),
}

/// Arguments of `mpg bench reward`.
#[derive(clap::Args)]
pub struct RewardArgs {
    /// Target environment id: its family preset gives the demos and the reward defaults.
    #[arg(long, default_value = "MPG-Maze2D-v0")]
    env: String,
    /// Reward method (`mpg`, `gail`, `goalpro`, ...).
    #[arg(long, default_value = "mpg")]
    method: String,
    /// Transitions per `score` call.
    #[arg(long, default_value_t = 4096)]
    batch: usize,
    /// Seconds to time (after one warm-up call).
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Scoring threads (0: one per core, rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Directory of the demos (generated there with the scripted experts if missing).
    #[arg(long, default_value = "data")]
    data: std::path::PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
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
    /// Run the stepping loop on the VecEnv's own threads, as `mpg train` runs its rollouts
    /// (otherwise from the main thread, as a plain caller of the library does).
    #[arg(long)]
    on_pool: bool,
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
        Command::Reward(a) => reward(a),
    }
}

/// Peak resident set size of this process in MiB (Linux `VmHWM`; `None` elsewhere).
fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = s
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

fn reward(a: RewardArgs) -> CliResult {
    use mpg_train::mpg_reward::{Method, RewardModel, Scores};
    use mpg_train::run::RunConfig;

    if a.batch == 0 || a.batch > 1 << 22 {
        return Err(CliError::Usage("--batch must lie in 1..=4194304".into()));
    }
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        return Err(CliError::Usage("--seconds must lie in (0, 3600]".into()));
    }
    let entry = mpg_envs::registry::lookup(&a.env)?;
    let reward_err = |e: mpg_train::mpg_reward::RewardError| CliError::Usage(e.to_string());
    let method: Method = a.method.parse().map_err(reward_err)?;
    // Generating a preset (the FactorWorld pool is 2 000 demos) takes minutes: the bar
    // shows it on stderr, so `--json` output stays clean.
    let data = crate::train::prepare_data_with_bar(&a.data, entry.id, &Default::default(), false)?;
    let mut config = RunConfig::defaults_for(entry.family).reward;
    config.method = method;
    let spec = mpg_envs::registry::spec(entry.id, &mpg_envs::EnvOptions::default())?;
    let model =
        RewardModel::new(config.clone(), &spec, &data.target, &data.pool, 0).map_err(reward_err)?;
    // Rows drawn from the demos (target and pool) with a fixed stride: real states, and no
    // two neighbouring rows alike.
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let src: Vec<&mpg_envs::dataset::Dataset> = [&data.target, &data.pool]
        .into_iter()
        .filter(|d| d.num_steps() > 0)
        .collect();
    let total: usize = src.iter().map(|d| d.num_steps()).sum();
    let (mut obs, mut act, mut next) = (
        Vec::with_capacity(a.batch * od),
        Vec::with_capacity(a.batch * ad),
        Vec::with_capacity(a.batch * od),
    );
    for i in 0..a.batch {
        let mut j = (i * 7919) % total;
        let d = src
            .iter()
            .find(|d| {
                if j < d.num_steps() {
                    true
                } else {
                    j -= d.num_steps();
                    false
                }
            })
            .ok_or_else(|| CliError::Usage("no demo steps to score".into()))?;
        obs.extend_from_slice(&d.observations[j * od..(j + 1) * od]);
        act.extend_from_slice(&d.actions[j * ad..(j + 1) * ad]);
        next.extend_from_slice(&d.next_observations[j * od..(j + 1) * od]);
    }
    let dones = vec![0.0f32; a.batch];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build()
        .map_err(|e| CliError::Usage(format!("--threads: {e}")))?;
    let threads = pool.current_num_threads();
    let (calls, elapsed) = pool.install(|| -> CliResult<(u64, f64)> {
        let mut out = Scores::new();
        model
            .score(&obs, &act, &next, &dones, &mut out)
            .map_err(reward_err)?;
        let t0 = Instant::now();
        let mut calls = 0u64;
        while t0.elapsed().as_secs_f64() < a.seconds {
            model
                .score(&obs, &act, &next, &dones, &mut out)
                .map_err(reward_err)?;
            calls += 1;
        }
        Ok((calls, t0.elapsed().as_secs_f64()))
    })?;
    let tps = (calls * a.batch as u64) as f64 / elapsed;
    let flops = model.score_flops();
    let gflops = tps * flops as f64 / 1e9;
    let scored_demos = model.scored_demos();
    if a.json {
        crate::print_json(&json!({
            "env": entry.id,
            "method": method.to_string(),
            "batch": a.batch,
            "threads": threads,
            "calls": calls,
            "seconds": elapsed,
            "transitions_per_sec": tps,
            "ns_per_transition": 1e9 / tps,
            "flops_per_transition": flops,
            "gflops": gflops,
            "peak_rss_mib": peak_rss_mib(),
            "shape": {
                "obs_dim": od,
                "act_dim": ad,
                "hidden": config.hidden,
                "scored_demos": scored_demos,
                "lambda": config.lambda,
            },
        }));
    } else {
        println!(
            "{}  {}  batch={}  threads={threads}  {calls} calls in {elapsed:.2}s  \
             transitions_per_sec={tps:.0}  {gflops:.1} GFLOP/s ({flops} FLOP/transition)",
            entry.id, method, a.batch
        );
    }
    Ok(())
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
        let pool = v.step_pool();
        let mut stepping = || -> CliResult<Duration> {
            let t0 = Instant::now();
            for it in 0..iters {
                let k = it as usize % windows;
                v.step(&bank[k * batch..(k + 1) * batch])?;
            }
            Ok(t0.elapsed())
        };
        let elapsed = if a.on_pool {
            pool.install(stepping)?
        } else {
            stepping()?
        };
        (elapsed, iters * a.vec as u64, v.num_threads())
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
