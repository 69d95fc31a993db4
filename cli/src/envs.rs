//! `mpg envs`.

use serde_json::json;

use crate::CliResult;

/// Arguments of `mpg envs`.
#[derive(clap::Args)]
pub struct Args {
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn space_str(s: &mpg_envs::Space) -> String {
    match s {
        mpg_envs::Space::Box { low, .. } => format!("Box({})", low.len()),
        mpg_envs::Space::Discrete { n } => format!("Discrete({n})"),
    }
}

/// List the registry.
pub fn run(a: Args) -> CliResult {
    let mut rows = Vec::new();
    for e in mpg_envs::registry::entries() {
        let spec = mpg_envs::registry::spec(e.id, &Default::default())?;
        rows.push(spec);
    }
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|s| {
                json!({
                    "id": s.id,
                    "family": s.family,
                    "task": s.task,
                    "observation_space": s.observation_space,
                    "action_space": s.action_space,
                    "obs_dim": s.obs_dim(),
                    "act_dim": s.act_dim(),
                    "horizon": s.horizon,
                    "expert": s.expert,
                    "renders": s.renders,
                    "info_keys": s.info_keys,
                })
            })
            .collect();
        crate::print_json(&json!(v));
    } else {
        println!(
            "{:<34} {:<12} {:<12} {:<12} {:>7}",
            "id", "family", "obs", "action", "horizon"
        );
        for s in rows {
            println!(
                "{:<34} {:<12} {:<12} {:<12} {:>7}",
                s.id,
                format!("{:?}", s.family),
                space_str(&s.observation_space),
                space_str(&s.action_space),
                s.horizon
            );
        }
    }
    Ok(())
}
