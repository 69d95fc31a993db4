//! `mpg`: the command line of the MPG system.
//!
//! Every command takes `--json` for machine-readable output (progress bars stay silent then).
//! Errors print one line on stderr and exit with status 2.

#![warn(missing_docs)]

mod bench;
mod demos;
mod envs;
mod eval;
mod experiment;
mod heatmap;
mod inspect;
mod progress;
mod render;
mod report;
mod rollout;
mod serve;
mod study;
mod train;

use clap::{Parser, Subcommand};

/// The one error type of the CLI: a message for the user, and where it came from.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// From the environment core.
    #[error(transparent)]
    Env(#[from] mpg_envs::EnvError),
    /// A bad argument combination.
    #[error("{0}")]
    Usage(String),
    /// Writing output failed.
    #[error("output: {0}")]
    Io(#[from] std::io::Error),
}

/// Result of a command.
pub type CliResult<T = ()> = Result<T, CliError>;

#[derive(Parser)]
#[command(
    name = "mpg",
    version = concat!(env!("CARGO_PKG_VERSION"), " (commit ", env!("MPG_BUILD_COMMIT"), ")"),
    about = "Few-shot inverse RL with multi-task demonstrations (MPG)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List every registered environment with its spaces, horizon and family.
    Envs(envs::Args),
    /// Generate demonstrations with the scripted experts.
    Demos(demos::Args),
    /// Evaluate a policy (the expert or random actions) over seeded episodes.
    Eval(eval::Args),
    /// Load a dataset (validating it) and summarise it.
    Inspect(inspect::Args),
    /// Draw an episode: a PNG frame or an animated GIF.
    Render(render::Args),
    /// Print one episode's observations (for parity checks across front doors).
    Rollout(rollout::Args),
    /// Serve environments (and rewards) over HTTP; with `--runs DIR`, the dashboard too.
    Serve(serve::Args),
    /// Serve the live dashboard of the runs under DIR on 127.0.0.1 and print its address.
    Dashboard(serve::DashboardArgs),
    /// Measure speed.
    #[command(subcommand)]
    Bench(bench::Command),
    /// Train a policy with a learned reward (the main job: demos, pretraining, PPO, results).
    Train(train::Args),
    /// Run a grid of training runs (methods × seeds) on one env, then report.
    Experiment(experiment::Args),
    /// The paper's analyses (demos, pool tasks, λ, ζ, ablations, ample data) as grids of runs.
    Study(study::Args),
    /// Tabulate runs: mean success ± 95% CI over seeds, curves as PNG.
    Report(report::Args),
    /// Grid-corners reward maps (d and p per cell) as PNG heatmaps and JSON.
    Heatmap(heatmap::Args),
}

fn main() {
    if let c @ ("" | "unknown") = env!("MPG_BUILD_COMMIT") {
        let _ = c;
    } else {
        mpg_train::set_build_commit(env!("MPG_BUILD_COMMIT"));
    }
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Serve(_) | Command::Dashboard(_)) {
        default_sigpipe();
    }
    let result = match cli.command {
        Command::Envs(a) => envs::run(a),
        Command::Demos(a) => demos::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Rollout(a) => rollout::run(a),
        Command::Render(a) => render::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Dashboard(a) => serve::dashboard(a),
        Command::Bench(c) => bench::run(c),
        Command::Train(a) => train::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Study(a) => study::run(a),
        Command::Report(a) => report::run(a),
        Command::Heatmap(a) => heatmap::run(a),
    };
    if let Err(e) = result {
        eprintln!("mpg: error: {e}");
        std::process::exit(2);
    }
}

/// Let a closed stdout end the process quietly, as it does `cat` or `grep`, instead of the
/// panic Rust's ignored SIGPIPE turns every later `println!` into (`mpg rollout … | head`).
/// Not for the servers: a client that hangs up must not kill them.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called once at start, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Print a JSON value on stdout, one line.
pub fn print_json(v: &serde_json::Value) {
    println!("{v}");
}

/// What `--policy` names: the scripted expert, uniform random actions, or a policy saved by
/// `mpg train` (its `policy.safetensors`, with the `policy.json` beside it).
#[derive(Clone)]
pub enum PolicyChoice {
    /// The env's scripted expert.
    Expert,
    /// Uniform random actions.
    Random,
    /// A trained policy (deterministic, as in the trainer's evaluation).
    Saved(Box<mpg_train::SavedPolicy>),
    /// A Transformer-BC policy (`transformer_bc_policy.safetensors` of a run), conditioned
    /// on the target demos it trained with; with the env it trained on and that env's spec.
    Conditioned(
        Box<mpg_train::transformer_bc::TransformerBcPolicy>,
        String,
        Box<mpg_envs::EnvSpec>,
    ),
}

impl PolicyChoice {
    /// Parse `--policy`: `expert`, `random`, or a path to a saved policy.
    pub fn parse(s: &str) -> CliResult<PolicyChoice> {
        match s {
            "expert" => Ok(PolicyChoice::Expert),
            "random" => Ok(PolicyChoice::Random),
            path => {
                let p = std::path::Path::new(path);
                if !p.with_extension("safetensors").exists() {
                    return Err(CliError::Usage(format!(
                        "--policy `{path}`: neither `expert`, `random` nor a saved policy (`policy.safetensors` of a run)"
                    )));
                }
                if is_transformer_bc(p) {
                    let (policy, env, options) =
                        mpg_train::transformer_bc::load(p).map_err(train::train_err)?;
                    let spec = mpg_envs::registry::spec(&env, &options)?;
                    return Ok(PolicyChoice::Conditioned(
                        Box::new(policy),
                        env,
                        Box::new(spec),
                    ));
                }
                let saved = mpg_train::SavedPolicy::load(p).map_err(train::train_err)?;
                Ok(PolicyChoice::Saved(Box::new(saved)))
            }
        }
    }

    /// An instance for one episode of `env`. A saved policy must observe and act in the
    /// env's spaces (it may come from another variant of the same family).
    pub fn make(&self, env: &dyn mpg_envs::Env) -> CliResult<Box<dyn mpg_envs::Policy>> {
        let spec = env.spec();
        match self {
            PolicyChoice::Expert => Ok(env.expert()?),
            PolicyChoice::Random => Ok(Box::new(mpg_envs::RandomPolicy::new(spec))),
            PolicyChoice::Saved(p) => {
                let theirs = p.spec();
                if theirs.obs_dim() != spec.obs_dim() || theirs.action_space != spec.action_space {
                    return Err(CliError::Usage(format!(
                        "the policy was trained on `{}`, whose spaces differ from `{}`'s",
                        p.env(),
                        spec.id
                    )));
                }
                Ok(Box::new((**p).clone()))
            }
            PolicyChoice::Conditioned(p, env, theirs) => {
                if theirs.obs_dim() != spec.obs_dim() || theirs.action_space != spec.action_space {
                    return Err(CliError::Usage(format!(
                        "the policy was trained on `{env}`, whose spaces differ from `{}`'s",
                        spec.id
                    )));
                }
                Ok(Box::new((**p).clone()))
            }
        }
    }
}

/// Whether the metadata beside `path` is a Transformer-BC policy's (any other, or none, is
/// left to [`mpg_train::SavedPolicy::load`] and its errors).
fn is_transformer_bc(path: &std::path::Path) -> bool {
    std::fs::read(path.with_extension("json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v["format"] == mpg_train::transformer_bc::FORMAT)
}

/// Parse `--options` JSON.
pub fn parse_options(s: &Option<String>) -> CliResult<mpg_envs::EnvOptions> {
    Ok(mpg_envs::EnvOptions::from_json(s.as_deref().unwrap_or(""))?)
}
