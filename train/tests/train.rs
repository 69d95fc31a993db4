//! End-to-end tests of the trainer on the grid world: BC from expert demos, PPO with the
//! env's reward, and checkpoint/resume.
#![allow(clippy::unwrap_used)]

use mpg_envs::EnvOptions;
use mpg_envs::dataset::{GenerateConfig, generate};
use mpg_train::Absorbing;
use mpg_train::{
    ActOutput, EnvReward, RewardSource, RewardStats, SavedPolicy, TrainConfig, Trainer, Transitions,
};
use rand::SeedableRng;

const GRID: &str = "MPG-GridCorners-BottomLeft-v0";

fn demos(n: usize) -> mpg_envs::dataset::Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed: 0,
        ..Default::default()
    };
    generate(GRID, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
}

/// A trainer on the grid with the env's own reward, configured by `json`.
fn grid_trainer(json: &str, demos: Option<&mpg_envs::dataset::Dataset>) -> Trainer {
    Trainer::new(
        TrainConfig::from_json(json).unwrap(),
        GRID,
        &EnvOptions::default(),
        demos,
        Box::new(EnvReward::new()),
    )
    .unwrap()
}

/// The policy's log-probabilities (of its deterministic actions) and values on four fixed
/// grid observations: a fingerprint of its weights.
fn probe(t: &Trainer) -> (Vec<f32>, Vec<f32>) {
    let obs: Vec<f32> = (0..12).map(|i| 1.0 + (i % 6) as f32 * 0.5).collect();
    let mut p = t.policy().unwrap();
    let mut out = ActOutput::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    p.act(&obs, 4, true, false, &mut rng, &mut out).unwrap();
    let mut v = vec![0.0; 4];
    p.values(&obs, 4, &mut v).unwrap();
    (out.log_prob, v)
}

#[test]
fn bc_on_twenty_expert_demos_solves_the_grid() {
    let d = demos(20);
    let mut t = grid_trainer(
        r#"{"total_env_steps": 0, "bc": {"pretrain_steps": 400}, "eval": {"episodes": 50}}"#,
        Some(&d),
    );
    let r = t.run(&mut |_| {}).unwrap();
    let bc = r.bc.unwrap();
    assert!(bc.final_loss < bc.initial_loss, "{bc:?}");
    assert!(r.success_rate >= 0.9, "BC success {}", r.success_rate);
    assert_eq!(r.env_steps, 0);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "run with --release")]
fn ppo_with_the_env_reward_improves_on_the_grid() {
    let mut t = grid_trainer(
        r#"{"total_env_steps": 40960, "num_envs": 8, "rollout_steps": 128,
            "ppo": {"entropy_coef": 0.01},
            "eval": {"episodes": 50, "every_iterations": 10}}"#,
        None,
    );
    let r = t.run(&mut |_| {}).unwrap();
    let start = t.curve()[0].eval.clone().unwrap().success_rate;
    assert!(
        r.success_rate >= 0.9 && r.success_rate > start,
        "PPO success {} from {start}",
        r.success_rate
    );
    let last = t.curve().last().unwrap();
    assert!(last.env_steps_per_s > 0.0 && last.update_s > 0.0);
}

/// Nothing per step; the absorbing state, when the trainer asks, 1 per step.
struct OnlyTheEnd;

impl RewardSource for OnlyTheEnd {
    fn name(&self) -> &str {
        "only-the-end"
    }
    fn observe(&mut self, batch: &Transitions<'_>) -> mpg_train::Result<()> {
        batch.validate()
    }
    fn update(&mut self) -> mpg_train::Result<RewardStats> {
        Ok(RewardStats::new())
    }
    fn relabel(&mut self, _batch: &Transitions<'_>, out: &mut [f32]) -> mpg_train::Result<()> {
        out.fill(0.0);
        Ok(())
    }
    fn absorbing_reward(&mut self, _kind: Absorbing) -> mpg_train::Result<Option<f32>> {
        Ok(Some(1.0))
    }
    fn save(&self, _dir: &std::path::Path) -> mpg_train::Result<()> {
        Ok(())
    }
    fn load(&mut self, _dir: &std::path::Path) -> mpg_train::Result<()> {
        Ok(())
    }
}

#[test]
#[cfg_attr(debug_assertions, ignore = "run with --release")]
fn a_termination_is_worth_the_absorbing_states_value() {
    // The grid terminates at its goal and the per-step reward is 0: all the signal there is
    // comes from the value of the state after a termination.
    let options = EnvOptions {
        terminate_on_success: true,
        ..Default::default()
    };
    let run = |absorbing: &str| {
        let json = format!(
            r#"{{"total_env_steps": 40960, "num_envs": 8, "rollout_steps": 128,
                "ppo": {{"entropy_coef": 0.01}}, "absorbing": "{absorbing}",
                "eval": {{"episodes": 50, "every_iterations": 10}}}}"#
        );
        let mut t = Trainer::new(
            TrainConfig::from_json(&json).unwrap(),
            GRID,
            &options,
            None,
            Box::new(OnlyTheEnd),
        )
        .unwrap();
        let r = t.run(&mut |_| {}).unwrap();
        let asked = t.curve()[1..]
            .iter()
            .all(|row| row.reward_stats.contains_key("absorbing_reward"));
        (r.success_rate, asked)
    };
    let (expert, asked) = run("expert");
    let (_, best_asked) = run("expert_best");
    let (zero, not_asked) = run("zero");
    assert!(asked && best_asked && !not_asked);
    assert!(
        expert >= 0.9 && expert > zero,
        "absorbing `expert`: {expert}, `zero`: {zero}"
    );
}

#[test]
fn critic_warmup_leaves_the_bc_policy_alone() {
    let d = demos(4);
    let mut t = grid_trainer(
        r#"{"total_env_steps": 128, "num_envs": 4, "rollout_steps": 16,
            "bc": {"pretrain_steps": 50},
            "ppo": {"critic_warmup_iterations": 2},
            "eval": {"episodes": 2, "every_iterations": 1}}"#,
        Some(&d),
    );
    t.pretrain().unwrap();
    let (lp0, v0) = probe(&t);
    let r = t.run(&mut |_| {}).unwrap();
    assert_eq!(r.iterations, 2);
    let (lp1, v1) = probe(&t);
    assert_eq!(lp0, lp1, "the policy moved during the critic warm-up");
    assert_ne!(v0, v1, "the critic did not train");
    // The auxiliary BC weight waits for the policy's first update.
    assert!(
        t.curve()
            .iter()
            .all(|row| row.bc_weight == t.curve()[0].bc_weight)
    );
}

#[test]
fn the_final_evaluation_has_its_own_episode_count() {
    let d = demos(4);
    let run = |final_episodes: usize| {
        let mut t = grid_trainer(
            &format!(
                r#"{{"total_env_steps": 64, "num_envs": 4, "rollout_steps": 16,
                     "bc": {{"pretrain_steps": 20}},
                     "eval": {{"episodes": 3, "final_episodes": {final_episodes},
                               "every_iterations": 1}}}}"#
            ),
            Some(&d),
        );
        let r = t.run(&mut |_| {}).unwrap();
        (r, t.curve().last().unwrap().eval.clone().unwrap())
    };
    let (r, last) = run(7);
    assert_eq!((last.episodes, r.final_eval.episodes), (3, 7));
    assert_eq!(r.final_eval.seed, last.seed);
    assert_eq!(r.success_rate, r.final_eval.success_rate);
    // 0 (and a count equal to the curve's) keeps the curve's last evaluation as the result.
    for n in [0, 3] {
        let (r, last) = run(n);
        assert_eq!(r.final_eval, last);
    }
}

#[test]
fn staggered_episodes_stop_ending_together() {
    // The grid truncates at 50 steps and never terminates early by default, so the episode
    // ends of 4 envs over two 128-step rollouts are exact.
    let episodes = |stagger: bool| {
        let mut t = grid_trainer(
            &format!(
                r#"{{"total_env_steps": 1024, "num_envs": 4, "rollout_steps": 128,
                     "stagger_episodes": {stagger}, "bc": {{"pretrain_steps": 0}},
                     "eval": {{"episodes": 2, "final_episodes": 0, "every_iterations": 8}}}}"#
            ),
            None,
        );
        t.run(&mut |_| {}).unwrap();
        let rows: Vec<usize> = t.curve()[1..3].iter().map(|r| r.train_episodes).collect();
        (rows, t.curve().last().unwrap().reward_mean)
    };
    let (together, _) = episodes(false);
    assert_eq!(
        together,
        vec![8, 12],
        "every env ends at 50, 100, 150, 200, 250"
    );
    // Cut at 0, 12, 25 and 37 steps (not counted): ends at 50/100, 62/112, 75/125, 87 in
    // the first rollout; 150/200/250, 162/212, 175/225, 137/187/237 in the second.
    let (staggered, r) = episodes(true);
    assert_eq!(staggered, vec![7, 10]);
    assert_eq!(episodes(true).1, r, "not deterministic");
}

#[test]
fn checkpoints_resume_where_they_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let json = |steps: u64| {
        format!(
            r#"{{"total_env_steps": {steps}, "num_envs": 4, "rollout_steps": 16,
                 "checkpoint_every": 1, "bc": {{"pretrain_steps": 20}},
                 "eval": {{"episodes": 4, "every_iterations": 1}}}}"#
        )
    };
    let d = demos(4);
    let make = |steps| grid_trainer(&json(steps), Some(&d)).with_output_dir(dir.path());
    let mut a = make(128);
    assert!(!a.resume().unwrap());
    let ra = a.run(&mut |_| {}).unwrap();
    assert_eq!((ra.iterations, ra.env_steps), (2, 128));
    assert!(dir.path().join("result.json").exists());
    assert!(dir.path().join("curve.csv").exists());
    assert!(dir.path().join("policy.safetensors").exists());

    // A longer budget continues from iteration 2 with the saved weights.
    let mut b = make(256);
    assert!(b.resume().unwrap());
    assert_eq!(b.iteration(), 2);
    let obs: Vec<f32> = (0..12).map(|i| 1.0 + (i % 6) as f32 * 0.5).collect();
    let (mut va, mut vb) = (vec![0.0; 4], vec![0.0; 4]);
    a.policy().unwrap().values(&obs, 4, &mut va).unwrap();
    b.policy().unwrap().values(&obs, 4, &mut vb).unwrap();
    assert_eq!(va, vb);
    let mut iters = vec![];
    let rb = b.run(&mut |row| iters.push(row.iteration)).unwrap();
    assert_eq!(iters, vec![3, 4]);
    assert_eq!((rb.iterations, rb.env_steps), (4, 256));
    assert_eq!(b.curve().len(), 5);

    // A different config is refused.
    let mut c = grid_trainer(r#"{"num_envs": 2}"#, None).with_output_dir(dir.path());
    assert!(c.resume().is_err());

    // A checkpoint written before `ppo.bound_coef` existed trained without the penalty: it
    // resumes only with the penalty off, not with today's default.
    let state = dir.path().join("checkpoint").join("state.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&state).unwrap()).unwrap();
    let ppo = v
        .pointer_mut("/config/ppo")
        .unwrap()
        .as_object_mut()
        .unwrap();
    assert_eq!(ppo.remove("bound_coef"), Some(1.0.into()));
    std::fs::write(&state, serde_json::to_vec(&v).unwrap()).unwrap();
    assert!(make(384).resume().is_err());
    let off = json(384).replacen("{", r#"{"ppo": {"bound_coef": 0.0}, "#, 1);
    let mut e = grid_trainer(&off, Some(&d)).with_output_dir(dir.path());
    assert!(e.resume().unwrap());
}

#[test]
fn the_policy_average_is_evaluated_saved_and_resumed() {
    let json = |steps: u64, avg: f64| {
        format!(
            r#"{{"total_env_steps": {steps}, "num_envs": 4, "rollout_steps": 16,
                 "checkpoint_every": 1, "bc": {{"pretrain_steps": 20}}, "policy_average": {avg},
                 "eval": {{"episodes": 4, "every_iterations": 1}}}}"#
        )
    };
    let d = demos(4);
    let (dl, da) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut latest = grid_trainer(&json(128, 0.0), Some(&d)).with_output_dir(dl.path());
    let mut averaged = grid_trainer(&json(128, 0.5), Some(&d)).with_output_dir(da.path());
    latest.run(&mut |_| {}).unwrap();
    let r = averaged.run(&mut |_| {}).unwrap();
    // Training itself is the same run; only the evaluated (and saved) policy differs.
    let train = |t: &Trainer| -> Vec<(f64, f64)> {
        t.curve()
            .iter()
            .map(|row| (row.reward_mean, row.policy_loss))
            .collect()
    };
    assert_eq!(train(&latest), train(&averaged));
    assert_ne!(probe(&latest).0, probe(&averaged).0);
    let saved = SavedPolicy::load(&da.path().join("policy.safetensors")).unwrap();
    let mut saved_eval = mpg_train::Evaluator::new(
        GRID,
        &EnvOptions::default(),
        r.final_eval.episodes,
        r.final_eval.seed,
        mpg_train::SuccessCriterion::Any,
        0,
    )
    .unwrap();
    let mut snap = saved.snapshot().clone();
    assert_eq!(saved_eval.run(&mut snap).unwrap(), r.final_eval);

    // Resuming restores the average, not only the latest weights.
    let mut resumed = grid_trainer(&json(256, 0.5), Some(&d)).with_output_dir(da.path());
    assert!(resumed.resume().unwrap());
    assert_eq!(probe(&resumed), probe(&averaged));
}

#[test]
fn a_saved_policy_acts_as_the_trainer_did() {
    let dir = tempfile::tempdir().unwrap();
    let d = demos(4);
    let mut t = grid_trainer(
        r#"{"total_env_steps": 0, "bc": {"pretrain_steps": 50}, "eval": {"episodes": 2}}"#,
        Some(&d),
    )
    .with_output_dir(dir.path());
    t.run(&mut |_| {}).unwrap();
    let path = dir.path().join("policy.safetensors");
    let mut saved = SavedPolicy::load(&path).unwrap();
    assert_eq!(saved.env(), GRID);
    let mut live = t.policy().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut out = ActOutput::default();
    let mut act = [0.0f32; 1];
    for i in 0..12 {
        let obs = [i as f32 * 0.5, (11 - i) as f32 * 0.5, 1.0];
        let obs = &obs[..live.obs_dim()];
        live.act(obs, 1, true, false, &mut rng, &mut out).unwrap();
        mpg_envs::Policy::act(&mut saved, obs, &mut act[..out.env.len()]).unwrap();
        assert_eq!(&act[..out.env.len()], &out.env[..], "obs {obs:?}");
    }
    // A truncated weights file, or a missing metadata file, is an error naming the file.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = SavedPolicy::load(&path).unwrap_err().to_string();
    assert!(e.contains("policy.safetensors"), "{e}");
    std::fs::remove_file(dir.path().join("policy.json")).unwrap();
    let e = SavedPolicy::load(&path).unwrap_err().to_string();
    assert!(e.contains("policy.json"), "{e}");
}

#[test]
fn bad_inputs_are_errors() {
    let d = demos(2);
    let cfg = TrainConfig::default();
    // Grid demos do not fit the maze.
    assert!(
        Trainer::new(
            cfg.clone(),
            "MPG-Maze2D-v0",
            &EnvOptions::default(),
            Some(&d),
            Box::new(EnvReward::new())
        )
        .is_err()
    );
    assert!(
        Trainer::new(
            cfg,
            "MPG-Nope-v0",
            &EnvOptions::default(),
            None,
            Box::new(EnvReward::new())
        )
        .is_err()
    );
}
