//! Throughput of the PPO loop (rollout + reward + policy updates) on an env with its own
//! reward, no demos:
//!
//! ```text
//! cargo run --release -p mpg-train --example ppo_throughput -- [ENV_ID] [STEPS] [CONFIG_JSON]
//! ```
//!
//! Prints env steps/s of the training loop and where its time went.

use mpg_envs::EnvOptions;
use mpg_train::{EnvReward, TrainConfig, Trainer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let id = args.get(1).map_or("MPG-Maze2D-v0", String::as_str);
    let steps: u64 = args.get(2).map_or(Ok(40_960), |s| s.parse())?;
    let mut config = TrainConfig::from_json(args.get(3).map_or("", String::as_str))?;
    config.total_env_steps = steps;
    // Evaluation is not part of the loop's throughput: evaluate once, at the end.
    config.eval.every_iterations = usize::MAX;
    config.eval.episodes = 2;
    let mut t = Trainer::new(
        config,
        id,
        &EnvOptions::default(),
        None,
        Box::new(EnvReward::new()),
    )?;
    let (mut roll, mut rew, mut upd) = (0.0, 0.0, 0.0);
    let r = t.run(&mut |row| {
        roll += row.rollout_s;
        rew += row.reward_s;
        upd += row.update_s;
    })?;
    println!(
        "{id}: {} env steps, {:.0} env-steps/s (rollout {roll:.2}s, reward {rew:.2}s, update {upd:.2}s; \
         {} envs × {} steps, {} epochs, minibatch {})",
        r.env_steps,
        r.env_steps_per_s,
        r.config.num_envs,
        r.config.rollout_steps,
        r.config.ppo.epochs,
        r.config.ppo.minibatch_size
    );
    Ok(())
}
