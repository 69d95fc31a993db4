//! Integration tests of the environment core: experts, walls, determinism, bad input.
#![allow(clippy::unwrap_used)]

use mpg_envs::maze::{BALL_RADIUS, MazeMap};
use mpg_envs::{AutoReset, EnvOptions, VecEnv, VecEnvConfig, make, make_json, registry};
use rand::{RngExt, SeedableRng};

fn expert_success(id: &str, episodes: u64) -> f64 {
    let mut ok = 0;
    for seed in 0..episodes {
        let mut env = make(id, &EnvOptions::default()).unwrap();
        let mut pol = env.expert().unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let mut act = vec![0.0; env.spec().act_dim()];
        env.reset(Some(seed), &mut obs).unwrap();
        pol.reset(seed);
        loop {
            pol.act(&obs, &mut act).unwrap();
            let out = env.step(&act, &mut obs).unwrap();
            if out.success {
                ok += 1;
                break;
            }
            if out.truncated || out.terminated {
                break;
            }
        }
    }
    ok as f64 / episodes as f64
}

#[test]
fn experts_reach_95_percent_on_maze_and_grid() {
    for id in registry::ids() {
        if id.starts_with("MPG-Maze2D") || id.starts_with("MPG-GridCorners") {
            let rate = expert_success(id, 100);
            assert!(rate >= 0.95, "{id}: expert success {rate}");
        }
    }
}

#[test]
fn a_thousand_random_episodes_never_enter_a_wall() {
    let map = MazeMap::get();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let mut env = make("MPG-Maze2D-v0", &EnvOptions::default()).unwrap();
    let mut obs = vec![0.0; 12];
    let mut worst = f32::INFINITY;
    let mut contacts = 0u64;
    for ep in 0..1000u64 {
        env.reset(Some(ep), &mut obs).unwrap();
        // Full force in one direction for a while, then another: the ball slams into walls at
        // top speed, head-on, at corners, and sliding.
        let mut a = [1.0f32, 1.0];
        loop {
            if rng.random_range(0..60) == 0 {
                a = [
                    [-1.0, 0.0, 1.0][rng.random_range(0..3)],
                    [-1.0, 0.0, 1.0][rng.random_range(0..3)],
                ];
            }
            let out = env.step(&a, &mut obs).unwrap();
            let c = map.clearance([obs[0], obs[1]]);
            worst = worst.min(c);
            if c < BALL_RADIUS + 1e-3 {
                contacts += 1;
            }
            assert!(
                c >= BALL_RADIUS - 1e-4,
                "episode {ep}: ball at ({}, {}) overlaps a wall by {}",
                obs[0],
                obs[1],
                BALL_RADIUS - c
            );
            if out.truncated {
                break;
            }
        }
    }
    // The test is only meaningful if the ball really hit walls, often.
    assert!(contacts > 100_000, "only {contacts} contact steps");
    assert!(worst >= BALL_RADIUS - 1e-4);
}

fn trajectory(id: &str, seed: u64, steps: usize) -> Vec<u32> {
    let mut env = make(id, &EnvOptions::default()).unwrap();
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim()];
    let mut act = vec![0.0; spec.act_dim()];
    let mut pol = mpg_envs::RandomPolicy::new(&spec);
    mpg_envs::Policy::reset(&mut pol, seed);
    env.reset(Some(seed), &mut obs).unwrap();
    let mut bits: Vec<u32> = obs.iter().map(|x| x.to_bits()).collect();
    for _ in 0..steps {
        mpg_envs::Policy::act(&mut pol, &obs, &mut act).unwrap();
        let out = env.step(&act, &mut obs).unwrap();
        bits.extend(obs.iter().map(|x| x.to_bits()));
        bits.push(out.reward.to_bits());
        if out.truncated || out.terminated {
            env.reset(None, &mut obs).unwrap();
            bits.extend(obs.iter().map(|x| x.to_bits()));
        }
    }
    bits
}

#[test]
fn same_seed_same_actions_bit_identical() {
    for id in ["MPG-Maze2D-v0", "MPG-GridCorners-BottomLeft-v0"] {
        assert_eq!(trajectory(id, 11, 3000), trajectory(id, 11, 3000));
        assert_ne!(trajectory(id, 11, 3000), trajectory(id, 12, 3000));
    }
}

#[test]
fn vec_env_matches_single_envs() {
    let o = EnvOptions {
        horizon: Some(40),
        ..Default::default()
    };
    let n = 4;
    let cfg = VecEnvConfig {
        autoreset: AutoReset::SameStep,
        num_threads: 2,
        serial: Some(false),
    };
    let mut v = VecEnv::new("MPG-Maze2D-Green-v0", &o, n, cfg).unwrap();
    v.reset(Some(100)).unwrap();
    let mut singles: Vec<_> = (0..n)
        .map(|i| {
            let mut e = make("MPG-Maze2D-Green-v0", &o).unwrap();
            let mut obs = vec![0.0; 12];
            e.reset(Some(100 + i as u64), &mut obs).unwrap();
            (e, obs)
        })
        .collect();
    for (i, (_, obs)) in singles.iter().enumerate() {
        assert_eq!(&v.buffers().obs[i * 12..(i + 1) * 12], &obs[..]);
    }
    for t in 0..100 {
        let actions: Vec<f32> = (0..2 * n)
            .map(|k| (((t * 13 + k * 7) % 9) as f32 - 4.0) / 4.0)
            .collect();
        let b = v.step(&actions).unwrap().clone();
        for (i, (e, obs)) in singles.iter_mut().enumerate() {
            let out = e.step(&actions[2 * i..2 * i + 2], obs).unwrap();
            assert_eq!(b.truncated[i], out.truncated);
            if out.truncated {
                assert!(b.has_final[i]);
                assert_eq!(&b.final_obs[i * 12..(i + 1) * 12], &obs[..]);
                e.reset(None, obs).unwrap();
            }
            assert_eq!(&b.obs[i * 12..(i + 1) * 12], &obs[..], "env {i} step {t}");
        }
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let mut env = make("MPG-Maze2D-v0", &EnvOptions::default()).unwrap();
    let mut obs = vec![0.0; 12];
    let e = env.step(&[0.0, 0.0], &mut obs).unwrap_err();
    assert!(e.to_string().contains("before reset"), "{e}");
    env.reset(Some(0), &mut obs).unwrap();
    let e = env.step(&[0.0], &mut obs).unwrap_err();
    assert!(e.to_string().contains("expected length 2"), "{e}");
    let e = env.step(&[f32::NAN, 0.0], &mut obs).unwrap_err();
    assert!(e.to_string().contains("finite"), "{e}");
    let e = env.reset(Some(0), &mut [0.0; 3]).unwrap_err();
    assert!(e.to_string().contains("observation buffer"), "{e}");
    let mut g = make("MPG-GridCorners-TopRight-v0", &EnvOptions::default()).unwrap();
    let mut o = vec![0.0; 3];
    g.reset(Some(0), &mut o).unwrap();
    assert!(g.step(&[4.0], &mut o).is_err());
    assert!(g.step(&[0.5], &mut o).is_err());
}

#[test]
fn an_option_of_another_family_is_refused_by_name() {
    let cases = [
        (
            "MPG-Maze2D-v0",
            r#"{"observe_goal": true}"#,
            "observe_goal",
            "Maze2D",
        ),
        ("MPG-Maze2D-v0", r#"{"factors": {}}"#, "factors", "Maze2D"),
        (
            "MPG-GridCorners-TopLeft-v0",
            r#"{"observe_goal": false}"#,
            "observe_goal",
            "GridCorners",
        ),
        (
            "MPG-GridCorners-TopLeft-v0",
            r#"{"factors": {}}"#,
            "factors",
            "GridCorners",
        ),
        (
            "MPG-GridCorners-TopLeft-v0",
            r#"{"success_radius": 1.0}"#,
            "success_radius",
            "GridCorners",
        ),
        // Two foreign fields: the first in field order is named.
        (
            "MPG-GridCorners-TopLeft-v0",
            r#"{"success_radius": 1.0, "observe_goal": true}"#,
            "observe_goal",
            "GridCorners",
        ),
        (
            "MPG-DoorLock-v0",
            r#"{"success_radius": 1.0}"#,
            "success_radius",
            "FactorWorld",
        ),
    ];
    for (id, json, field, family) in cases {
        let e = make_json(id, json).err().unwrap().to_string();
        let want = format!("option `{field}` does not apply to {family} environments");
        assert!(e.contains(&want), "{id} {json}: {e}");
    }
    for (id, json) in [
        ("MPG-Maze2D-v0", r#"{"success_radius": 2.0, "horizon": 10}"#),
        (
            "MPG-DoorLock-v0",
            r#"{"observe_goal": true, "factors": {"distractors": 0}}"#,
        ),
        (
            "MPG-GridCorners-TopLeft-v0",
            r#"{"horizon": 10, "terminate_on_success": true}"#,
        ),
    ] {
        make_json(id, json).unwrap();
    }
    let e = make_json("MPG-Maze2D-v0", r#"{"success_radius": 0, "horizon": 0}"#)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("success_radius must be in (0, 64], got 0"),
        "{e}"
    );
}

#[test]
fn episodes_end_at_the_horizon_and_on_success_when_asked() {
    let o = EnvOptions {
        terminate_on_success: true,
        ..Default::default()
    };
    let mut env = make("MPG-GridCorners-BottomLeft-v0", &o).unwrap();
    let mut pol = env.expert().unwrap();
    let mut obs = vec![0.0; 3];
    let mut act = vec![0.0; 1];
    env.reset(Some(3), &mut obs).unwrap();
    let mut steps = 0;
    loop {
        pol.act(&obs, &mut act).unwrap();
        let out = env.step(&act, &mut obs).unwrap();
        steps += 1;
        if out.terminated {
            assert!(out.success && !out.truncated);
            break;
        }
        assert!(!out.truncated);
    }
    assert!(steps <= 10);
    assert!(
        env.step(&act, &mut obs).is_err(),
        "stepping an ended episode must fail"
    );
}

#[test]
fn renders_are_not_blank() {
    for id in ["MPG-Maze2D-v0", "MPG-GridCorners-BottomLeft-v0"] {
        let mut env = make(id, &EnvOptions::default()).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        env.reset(Some(0), &mut obs).unwrap();
        let mut img = vec![0u8; 64 * 48 * 3];
        env.render_rgb(64, 48, &mut img).unwrap();
        let distinct: std::collections::HashSet<_> = img.chunks(3).collect();
        assert!(distinct.len() >= 3, "{id}: {} colours", distinct.len());
        assert!(env.render_rgb(64, 48, &mut img[..10]).is_err());
    }
}
