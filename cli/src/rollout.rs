//! `mpg rollout`: print one episode's observations, for parity checks across front doors.

use crate::{CliError, CliResult};

/// Arguments of `mpg rollout`.
#[derive(clap::Args)]
pub struct Args {
    /// Environment id.
    id: String,
    /// Reset seed of the env and the policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps to take (stops early when the episode ends).
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// `expert` or `random`.
    #[arg(long, default_value = "expert")]
    policy: String,
    /// Env options as JSON.
    #[arg(long)]
    options: Option<String>,
    /// `bits` (each float as 8 hex digits of its IEEE-754 bits, one observation per line) or
    /// `json` (one JSON object with the observations).
    #[arg(long, default_value = "bits")]
    format: String,
}

/// Print the rollout.
pub fn run(a: Args) -> CliResult {
    let o = crate::parse_options(&a.options)?;
    let mut env = mpg_envs::make(&a.id, &o)?;
    let spec = env.spec().clone();
    let mut pol: Box<dyn mpg_envs::Policy> = match a.policy.as_str() {
        "expert" => env.expert()?,
        "random" => Box::new(mpg_envs::RandomPolicy::new(&spec)),
        other => {
            return Err(CliError::Usage(format!(
                "unknown policy `{other}` (expert or random)"
            )));
        }
    };
    if a.format != "bits" && a.format != "json" {
        return Err(CliError::Usage(format!(
            "unknown format `{}` (bits or json)",
            a.format
        )));
    }
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut act = vec![0.0; spec.act_dim()];
    env.reset(Some(a.seed), &mut obs)?;
    pol.reset(a.seed);
    let mut rows = vec![obs.clone()];
    for _ in 0..a.steps {
        pol.act(&obs, &mut act)?;
        let out = env.step(&act, &mut obs)?;
        rows.push(obs.clone());
        if out.terminated || out.truncated {
            break;
        }
    }
    if a.format == "bits" {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::io::stdout().lock());
        for r in &rows {
            let line: Vec<String> = r.iter().map(|x| format!("{:08x}", x.to_bits())).collect();
            writeln!(w, "{}", line.join(" "))?;
        }
    } else {
        crate::print_json(
            &serde_json::json!({"id": spec.id, "seed": a.seed, "observations": rows}),
        );
    }
    Ok(())
}
