//! Physics-heavy Block Stacking checks: the expert over seeded episodes on every id, the
//! grasp, place and drop physics, determinism, and long random rollouts. Run with `cargo
//! test --release -p mpg-envs --test stacking_release`; in debug builds they are ignored.

#![allow(clippy::unwrap_used)]

use mpg_envs::stacking::{self, BlockStacking, Colour, IDS, OBS_DIM, TARGET};
use mpg_envs::{Env, EnvOptions, Policy, RandomPolicy, TaskEnv, VecEnv, VecEnvConfig, make};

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

fn target_env() -> TaskEnv<BlockStacking> {
    stacking::make_task_env(IDS[20], TARGET, &EnvOptions::default()).unwrap()
}

fn hand(obs: &[f32]) -> (f32, f32) {
    (obs[0], obs[2])
}

fn block(obs: &[f32], c: Colour) -> [f32; 3] {
    let i = 8 + 3 * c.index();
    [obs[i], obs[i + 1], obs[i + 2]]
}

/// Step with the hand driven toward (x, z) and the fingers at `grip` for `steps` steps.
fn drive(
    env: &mut TaskEnv<BlockStacking>,
    obs: &mut [f32],
    to: (f32, f32),
    grip: f32,
    steps: usize,
) {
    for _ in 0..steps {
        let (x, z) = hand(obs);
        let a = [
            ((to.0 - x) / 0.01).clamp(-1.0, 1.0),
            ((to.1 - z) / 0.01).clamp(-1.0, 1.0),
            grip,
        ];
        env.step(&a, obs).unwrap();
    }
}

/// Grasp the purple block from above and lift it to hand height `lift`; return the env
/// and its last observation.
fn grasp_purple(seed: u64, lift: f32, grip: f32) -> (TaskEnv<BlockStacking>, Vec<f32>) {
    let mut env = target_env();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(Some(seed), &mut obs).unwrap();
    let [bx, _, bz] = block(&obs, Colour::Purple);
    let hold_z = bz + 0.04 + 0.008 + 0.004;
    drive(&mut env, &mut obs, (bx, 0.2), -1.0, 80);
    // Down slowly past the block's top face.
    for k in 0..60 {
        let z = (0.2 - 0.004 * k as f32).max(hold_z);
        drive(&mut env, &mut obs, (bx, z), -1.0, 1);
    }
    drive(&mut env, &mut obs, (bx, hold_z), grip, 15);
    drive(&mut env, &mut obs, (bx, lift), grip, 40);
    (env, obs)
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn a_grasped_block_is_carried_and_held_without_slipping() {
    for seed in 0..5 {
        let (mut env, mut obs) = grasp_purple(seed, 0.25, 1.0);
        let [bx, _, bz] = block(&obs, Colour::Purple);
        assert!(bz > 0.15, "seed {seed}: the block was not lifted ({bz})");
        let dir = if bx > 0.0 { -1.0 } else { 1.0 };
        let to = (obs[0] + 0.3 * dir, 0.25);
        drive(&mut env, &mut obs, to, 1.0, 45);
        let carried = block(&obs, Colour::Purple)[0] - bx;
        assert!(
            (carried - 0.3 * dir).abs() < 0.02,
            "seed {seed}: carried {carried}"
        );
        assert!(
            (obs[0] - to.0).abs() < 1e-3,
            "seed {seed}: the hand did not get there"
        );
        // Against the fingers: the block's place relative to the point between the pads.
        // The block and fingers sway together for a few dozen steps after the stop
        // (`rapier-notes.md`); the hold is measured from then.
        let rel = |env: &TaskEnv<BlockStacking>| {
            let ep = env.task().episode().unwrap();
            ep.block(Colour::Purple) - ep.scene.tcp()
        };
        drive(&mut env, &mut obs, to, 1.0, 30);
        let start = rel(&env);
        let mut worst = 0.0f32;
        for _ in 0..100 {
            drive(&mut env, &mut obs, to, 1.0, 1);
            worst = worst.max(rel(&env).distance(start));
        }
        eprintln!("seed {seed}: slip over the hold {:.2} mm", worst * 1e3);
        assert!(
            worst < 0.005,
            "seed {seed}: slipped {worst} m against the fingers"
        );
        let mut info = [0.0; 2];
        env.info(&mut info).unwrap();
        assert_eq!(
            info[0], 1.0,
            "seed {seed}: both fingers should touch the block"
        );
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn a_block_opened_in_mid_air_falls_to_the_table() {
    for seed in 0..5 {
        let (mut env, mut obs) = grasp_purple(seed, 0.3, 1.0);
        let lifted = block(&obs, Colour::Purple)[2];
        assert!(lifted > 0.2, "seed {seed}: not lifted ({lifted})");
        let x = obs[0];
        drive(&mut env, &mut obs, (x, 0.3), -1.0, 120);
        let [_, _, z] = block(&obs, Colour::Purple);
        assert!(
            (z - 0.04).abs() < 0.005,
            "seed {seed}: the block rests at z {z}"
        );
        // At rest: a few more steps leave it where it is.
        let before = block(&obs, Colour::Purple);
        drive(&mut env, &mut obs, (x, 0.3), -1.0, 20);
        let after = block(&obs, Colour::Purple);
        let moved = (0..3)
            .map(|i| (after[i] - before[i]).abs())
            .fold(0.0, f32::max);
        assert!(moved < 1e-3, "seed {seed}: still moving ({moved})");
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn a_block_released_onto_another_rests_centred() {
    // The expert's full grip: Block Stacking's mirrored finger drive keeps the held block
    // under the palm (with independent servos, both saturated, it drifted with the fingers
    // and left with one of them; see docs/BENCHMARKS.md, Block Stacking).
    const GRIP: f32 = 1.0;
    let mut worst = 0.0f32;
    for seed in 0..20 {
        let (mut env, mut obs) = grasp_purple(seed, 0.25, GRIP);
        let bottom = block(&obs, Colour::Blue);
        // Over the blue block, let the sway die out, then lower until the purple one is
        // 0.5 mm above its stacked height, let go and back off upwards.
        let over = |o: &[f32]| o[0] + bottom[0] - block(o, Colour::Purple)[0];
        for _ in 0..120 {
            let to = (over(&obs), 0.25);
            drive(&mut env, &mut obs, to, GRIP, 1);
        }
        for _ in 0..60 {
            let gap = block(&obs, Colour::Purple)[2] - (bottom[2] + 0.0805);
            let to = (over(&obs), obs[2] - gap.min(0.004));
            drive(&mut env, &mut obs, to, GRIP, 1);
        }
        let at = hand(&obs);
        drive(&mut env, &mut obs, at, -1.0, 15);
        drive(&mut env, &mut obs, (at.0, 0.45), -1.0, 60);
        let top = block(&obs, Colour::Purple);
        let bottom = block(&obs, Colour::Blue);
        let (dx, dy) = (top[0] - bottom[0], top[1] - bottom[1]);
        eprintln!(
            "seed {seed}: placed {:.2} mm off centre (x {:+.2}, y {:+.2})",
            dx.hypot(dy) * 1e3,
            dx * 1e3,
            dy * 1e3
        );
        worst = worst.max(dx.hypot(dy));
        assert!(
            dx.hypot(dy) < 0.01,
            "seed {seed}: {dx} {dy} off the centre of the bottom block"
        );
        assert!(
            (top[2] - bottom[2] - 0.08).abs() < 0.005,
            "seed {seed}: {top:?} on {bottom:?}"
        );
        assert!(env.task().episode().unwrap().evaluate(TARGET).success);
    }
    eprintln!("worst placement over seeds 0-19: {:.2} mm", worst * 1e3);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn same_seed_and_actions_give_the_same_bits_and_vec_env_matches() {
    let run = || {
        let mut env = make(IDS[7], &EnvOptions::default()).unwrap();
        let mut p = RandomPolicy::new(env.spec());
        let mut obs = vec![0.0; OBS_DIM];
        let mut a = [0.0; 3];
        let mut trace = Vec::new();
        env.reset(Some(9), &mut obs).unwrap();
        p.reset(9);
        for _ in 0..400 {
            p.act(&obs, &mut a).unwrap();
            env.step(&a, &mut obs).unwrap();
            trace.extend(obs.iter().map(|x| x.to_bits()));
        }
        trace
    };
    assert_eq!(run(), run());
    let id = IDS[20];
    let opts = EnvOptions::default();
    let mut v = VecEnv::new(id, &opts, 4, VecEnvConfig::default()).unwrap();
    v.reset(Some(100)).unwrap();
    let mut singles: Vec<Box<dyn Env>> = (0..4).map(|_| make(id, &opts).unwrap()).collect();
    let mut obs = vec![vec![0.0f32; OBS_DIM]; 4];
    for (i, e) in singles.iter_mut().enumerate() {
        e.reset(Some(100 + i as u64), &mut obs[i]).unwrap();
    }
    let mut experts: Vec<Box<dyn Policy>> = singles.iter().map(|e| e.expert().unwrap()).collect();
    for (i, x) in experts.iter_mut().enumerate() {
        x.reset(i as u64);
    }
    let mut actions = vec![0.0f32; 12];
    for _ in 0..150 {
        for i in 0..4 {
            experts[i]
                .act(&obs[i], &mut actions[i * 3..i * 3 + 3])
                .unwrap();
        }
        let batched = v.step(&actions).unwrap().obs.clone();
        for i in 0..4 {
            singles[i]
                .step(&actions[i * 3..i * 3 + 3], &mut obs[i])
                .unwrap();
            let row = &batched[i * OBS_DIM..(i + 1) * OBS_DIM];
            assert!(
                row.iter()
                    .zip(&obs[i])
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "env {i} differs from its single twin"
            );
        }
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn ten_thousand_random_steps_per_id_stay_finite_and_bounded() {
    for id in IDS {
        let pair = stacking::pair_for_id(id).unwrap();
        let mut env = stacking::make_task_env(id, pair, &EnvOptions::default()).unwrap();
        let mut p = RandomPolicy::new(env.spec());
        let mut obs = vec![0.0; OBS_DIM];
        let mut a = [0.0; 3];
        env.reset(Some(1), &mut obs).unwrap();
        p.reset(1);
        for t in 0..10_000 {
            p.act(&obs, &mut a).unwrap();
            let out = env.step(&a, &mut obs).unwrap();
            let ep = env.task().episode().unwrap();
            assert!(ep.scene.is_finite(), "{id}: non-finite state at step {t}");
            for c in Colour::ALL {
                let b = ep.block(c);
                assert!(
                    b.abs().max_element() < 3.0,
                    "{id}: block {c:?} at {b:?}, step {t}"
                );
            }
            assert!(obs.iter().all(|x| x.is_finite()));
            if out.truncated || out.terminated {
                env.reset(None, &mut obs).unwrap();
            }
        }
    }
}
