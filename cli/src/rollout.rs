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
    /// `expert`, `random`, or a saved policy (a run's `policy.safetensors`).
    #[arg(long, default_value = "expert")]
    policy: String,
    /// Env options as JSON.
    #[arg(long)]
    options: Option<String>,
    /// `bits` (each float as 8 hex digits of its IEEE-754 bits, one observation per line) or
    /// `json` (one JSON object with the observations).
    #[arg(long, default_value = "bits")]
    format: String,
    /// Score every step with a reward checkpoint (a run's `checkpoint/` folder or a reward
    /// model folder): `json` output gains the per-step discriminator, proximity and reward,
    /// and the episode's proximity diagnostics (Spearman with the steps still to go to
    /// success, the share of transitions breaking `p(s) ≤ p(s') + ζ`).
    #[arg(long)]
    reward: Option<std::path::PathBuf>,
}

/// Print the rollout.
pub fn run(a: Args) -> CliResult {
    let o = crate::parse_options(&a.options)?;
    let mut env = mpg_envs::make(&a.id, &o)?;
    let spec = env.spec().clone();
    let mut pol = crate::PolicyChoice::parse(&a.policy)?.make(env.as_ref())?;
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
    let (mut actions, mut dones, mut successes) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..a.steps {
        pol.act(&obs, &mut act)?;
        let out = env.step(&act, &mut obs)?;
        rows.push(obs.clone());
        actions.extend_from_slice(&act);
        let end = out.terminated || out.truncated;
        dones.push(if end { 1.0 } else { 0.0 });
        successes.push(out.success);
        if end {
            break;
        }
    }
    let scores = match &a.reward {
        None => None,
        Some(path) => {
            if a.format != "json" {
                return Err(CliError::Usage("--reward needs --format json".into()));
            }
            let reward_err = |e: mpg_train::mpg_reward::RewardError| CliError::Usage(e.to_string());
            let dir = crate::heatmap::reward_model_dir(path)?;
            let model =
                mpg_train::mpg_reward::checkpoint::load_for(&dir, &spec).map_err(reward_err)?;
            let n = dones.len();
            let od = spec.obs_dim();
            let flat: Vec<f32> = rows.iter().flatten().copied().collect();
            let mut s = mpg_train::mpg_reward::Scores::new();
            model
                .score(&flat[..n * od], &actions, &flat[od..], &dones, &mut s)
                .map_err(reward_err)?;
            // The run's per-evaluation diagnostics, over this one episode.
            let ends: Vec<bool> = dones.iter().map(|&d| d > 0.0).collect();
            let to_go = mpg_train::diagnostics::rollout_steps_to_success(1, &ends, &successes);
            let (x, y) = mpg_train::diagnostics::known_pairs(&s.proximity, &to_go);
            let zeta = model.config().zeta;
            let broken = (s.proximity.iter().zip(&s.proximity_next))
                .filter(|&(&p, &q)| p - q - zeta > 0.0)
                .count();
            let diagnostics = model.method().has_proximity().then(|| {
                serde_json::json!({
                    "prox_rank_to_success": mpg_train::diagnostics::spearman(&x, &y),
                    "steps_ranked": x.len(),
                    "prox_violation_share": broken as f64 / n.max(1) as f64,
                })
            });
            Some(serde_json::json!({
                "reward": s.reward,
                "discriminator": s.discriminator,
                "proximity": s.proximity,
                "proximity_next": s.proximity_next,
                "diagnostics": diagnostics,
            }))
        }
    };
    if a.format == "bits" {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::io::stdout().lock());
        for r in &rows {
            let line: Vec<String> = r.iter().map(|x| format!("{:08x}", x.to_bits())).collect();
            writeln!(w, "{}", line.join(" "))?;
        }
    } else {
        let mut doc = serde_json::json!({"id": spec.id, "seed": a.seed, "observations": rows});
        if let Some(sc) = scores {
            doc["scores"] = sc;
        }
        crate::print_json(&doc);
    }
    Ok(())
}
