//! The whole MPG loop (what `mpg train` runs) with the family's embedded defaults, timed:
//!
//! ```text
//! cargo run --release -p mpg-train --example mpg_loop -- [ENV_ID] [STEPS] [METHOD] [DATA_DIR] [CONFIG_JSON]
//! ```
//!
//! Prints demo-generation, reward-pretraining and loop times, and where the loop's time went.

use std::time::Instant;

use mpg_train::learned::TrainMethod;
use mpg_train::run::{self, Event, RunConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let id = args.get(1).map_or("MPG-DoorLock-v0", String::as_str);
    let steps: Option<u64> = args.get(2).map(|s| s.parse()).transpose()?;
    let method: TrainMethod = args.get(3).map_or("mpg", String::as_str).parse()?;
    let data_dir = std::path::PathBuf::from(args.get(4).map_or("data", String::as_str));
    let family = mpg_envs::registry::lookup(id)?.family;
    let mut config = RunConfig::from_json_over(family, args.get(5).map_or("", String::as_str))?;
    if let Some(s) = steps {
        config.train.total_env_steps = s;
    }
    let t0 = Instant::now();
    let data = run::prepare_data(&data_dir, id, &|_, _, _| {})?;
    let data_s = t0.elapsed().as_secs_f64();
    let out = tempfile::tempdir()?;
    let (mut roll, mut rew, mut upd, mut eval_rows) = (0.0, 0.0, 0.0, 0);
    let r = run::run(method, id, &config, &data, out.path(), false, &mut |ev| {
        if let Event::Iteration(row) = ev {
            roll += row.rollout_s;
            rew += row.reward_s;
            upd += row.update_s;
            eval_rows += row.eval.is_some() as usize;
            eprintln!(
                "it {} steps {} {:.0} steps/s success {:?} reward_mean {:.3}",
                row.iteration,
                row.env_steps,
                row.env_steps_per_s,
                row.eval.as_ref().map(|e| e.success_rate),
                row.reward_mean
            );
        }
    })?;
    println!(
        "{id} {method}: data {data_s:.1}s (generated {:?}), reward pretrain {:.1}s, total {:.1}s; \
         {} env steps, loop {:.0} env-steps/s (rollout {roll:.1}s, reward {rew:.1}s, update {upd:.1}s), \
         {eval_rows} evaluations, success {:.2}",
        data.generated,
        r.reward_pretrain_s,
        r.total_s,
        r.train.env_steps,
        r.train.env_steps_per_s,
        r.train.success_rate
    );
    Ok(())
}
