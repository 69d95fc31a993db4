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
    version,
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
    /// Serve environments (and rewards) over HTTP.
    Serve(serve::Args),
    /// Measure speed.
    #[command(subcommand)]
    Bench(bench::Command),
    /// Train a policy with a learned reward (the main job: demos, pretraining, PPO, results).
    Train(train::Args),
    /// Run a grid of training runs (methods × seeds) on one env, then report.
    Experiment(experiment::Args),
    /// Tabulate runs: mean success ± 95% CI over seeds, curves as PNG.
    Report(report::Args),
    /// Grid-corners reward maps (d and p per cell) as PNG heatmaps and JSON.
    Heatmap(heatmap::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Envs(a) => envs::run(a),
        Command::Demos(a) => demos::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Rollout(a) => rollout::run(a),
        Command::Render(a) => render::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Bench(c) => bench::run(c),
        Command::Train(a) => train::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Report(a) => report::run(a),
        Command::Heatmap(a) => heatmap::run(a),
    };
    if let Err(e) = result {
        eprintln!("mpg: error: {e}");
        std::process::exit(2);
    }
}

/// Print a JSON value on stdout, one line.
pub fn print_json(v: &serde_json::Value) {
    println!("{v}");
}

/// Parse `--options` JSON.
pub fn parse_options(s: &Option<String>) -> CliResult<mpg_envs::EnvOptions> {
    Ok(mpg_envs::EnvOptions::from_json(s.as_deref().unwrap_or(""))?)
}
