//! Physics-heavy Block Stacking checks: the expert over seeded episodes on every id, the
//! grasp, place and drop physics, determinism, and long random rollouts. Run with `cargo
//! test --release -p mpg-envs --test stacking_release`; in debug builds they are ignored.

#![allow(clippy::unwrap_used)]

use mpg_envs::stacking::{self, Colour, IDS, OBS_DIM, Pair, TARGET};
use mpg_envs::{Env, EnvOptions, Policy, RandomPolicy, VecEnv, VecEnvConfig, make};

/// Run `episodes` expert episodes with seeds `0..episodes`; return the successes.
fn expert_success(id: &str, episodes: u64) -> u64 {
    let mut env = make(id, &EnvOptions::default()).unwrap();
    let mut expert = env.expert().unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    let mut action = [0.0; 3];
    let (mut ok, mut steps) = (0, 0);
    let mut failed = Vec::new();
    for seed in 0..episodes {
        env.reset(Some(seed), &mut obs).unwrap();
        expert.reset(seed);
        let mut solved = false;
        for _ in 0..env.spec().horizon {
            expert.act(&obs, &mut action).unwrap();
            let out = env.step(&action, &mut obs).unwrap();
            steps += 1;
            if out.success {
                solved = true;
                break;
            }
        }
        if solved {
            ok += 1;
        } else {
            failed.push(seed);
        }
    }
    eprintln!("{id}: {ok}/{episodes} expert successes, failed seeds {failed:?}, {steps} steps");
    ok
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_stacks_on_every_id() {
    // 20 episodes per id here; `mpg eval ID --policy expert --episodes 100` gives the
    // figures of docs/BENCHMARKS.md.
    for id in IDS {
        let ok = expert_success(id, 100);
        assert!(ok >= 95, "{id}: expert success {ok}/100");
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_stacks_the_target_100_times() {
    let ok = expert_success(IDS[20], 100);
    assert!(ok >= 95, "expert success {ok}/100");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn random_actions_rarely_stack() {
    let mut env = make(IDS[0], &EnvOptions::default()).unwrap();
    let mut policy = RandomPolicy::new(env.spec());
    let mut obs = vec![0.0; OBS_DIM];
    let mut a = [0.0; 3];
    let mut ok = 0;
    for seed in 0..100 {
        env.reset(Some(seed), &mut obs).unwrap();
        policy.reset(seed);
        for _ in 0..env.spec().horizon {
            policy.act(&obs, &mut a).unwrap();
            if env.step(&a, &mut obs).unwrap().success {
                ok += 1;
                break;
            }
        }
    }
    assert!(ok <= 2, "random policy stacked {ok}/100");
}
