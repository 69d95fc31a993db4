//! Physics-heavy FactorWorld checks: expert success over 100 seeded episodes per task, long
//! random rollouts, determinism. Run with `cargo test --release -p mpg-envs --test
//! factorworld_release`; in debug builds they are ignored.

#![allow(clippy::unwrap_used)]

use mpg_envs::factorworld::PoolTask;
use mpg_envs::factorworld::tasks::TaskKind;
use mpg_envs::{Env, EnvOptions, Policy, RandomPolicy, make};

/// Run `episodes` expert episodes with seeds `0..episodes`; return (successes, steps taken).
fn expert_success(id: &str, episodes: u64) -> (u64, u64) {
    let mut env = make(id, &EnvOptions::default()).unwrap();
    let mut expert = env.expert().unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim()];
    let mut action = vec![0.0; 4];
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
    (ok, steps)
}

fn check_expert(kind: TaskKind) {
    let (ok, _) = expert_success(kind.id(), 100);
    assert!(ok >= 95, "{}: expert success {ok}/100", kind.id());
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_drawer_open() {
    check_expert(TaskKind::DrawerOpen);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_door_lock() {
    check_expert(TaskKind::DoorLock);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_door_unlock() {
    check_expert(TaskKind::DoorUnlock);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_plate_slide_back() {
    check_expert(TaskKind::PlateSlideBack);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_door_open() {
    check_expert(TaskKind::DoorOpen);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_lever_pull() {
    check_expert(TaskKind::LeverPull);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn expert_button_press_wall() {
    check_expert(TaskKind::ButtonPressWall);
}

/// Every pool task's expert, the same bar as the targets.
macro_rules! pool_expert_tests {
    ($($test:ident => $task:ident),* $(,)?) => {$(
        #[test]
        #[cfg_attr(
            debug_assertions,
            ignore = "physics-heavy: run with cargo test --release"
        )]
        fn $test() {
            check_expert(TaskKind::Pool(PoolTask::$task));
        }
    )*};
}

pool_expert_tests!(
    expert_reach => Reach,
    expert_push => Push,
    expert_pick_place => PickPlace,
    expert_dial_turn => DialTurn,
    expert_drawer_close => DrawerClose,
    expert_button_press => ButtonPress,
    expert_peg_insert_side => PegInsertSide,
    expert_window_open => WindowOpen,
    expert_sweep_into => SweepInto,
    expert_basketball => Basketball,
    expert_door_close => DoorClose,
    expert_faucet_open => FaucetOpen,
    expert_hammer => Hammer,
    expert_handle_press_side => HandlePressSide,
    expert_pick_out_of_hole => PickOutOfHole,
    expert_plate_slide => PlateSlide,
    expert_plate_slide_side => PlateSlideSide,
    expert_handle_pull => HandlePull,
);

/// The target tasks and the registered pool tasks.
fn every_kind() -> Vec<TaskKind> {
    TaskKind::ALL
        .into_iter()
        .chain(
            mpg_envs::factorworld::POOL_REGISTERED
                .iter()
                .map(|&p| TaskKind::Pool(p)),
        )
        .collect()
}

#[test]
fn every_registered_pool_task_is_in_the_registry_and_has_a_test() {
    let ids = mpg_envs::registry::ids();
    for &p in mpg_envs::factorworld::POOL_REGISTERED {
        assert!(ids.contains(&p.id()), "{} is not registered", p.id());
    }
    // The expert tests above name every registered task.
    assert_eq!(mpg_envs::factorworld::POOL_REGISTERED.len(), 18);
}

/// Random actions rarely solve a task and never blow the physics up.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn random_rollouts_stay_finite_and_mostly_fail() {
    for kind in every_kind() {
        let mut env = make(kind.id(), &EnvOptions::default()).unwrap();
        let mut policy = RandomPolicy::new(env.spec());
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let mut action = vec![0.0; 4];
        let mut info = vec![0.0; env.spec().info_keys.len()];
        let (lo, hi) = match &env.spec().observation_space {
            mpg_envs::Space::Box { low, high } => (low.clone(), high.clone()),
            _ => unreachable!(),
        };
        let mut episodes_solved = 0;
        let episodes = 100;
        for ep in 0..episodes {
            env.reset(Some(1000 + ep), &mut obs).unwrap();
            policy.reset(ep);
            let mut solved = false;
            for _ in 0..500 {
                policy.act(&obs, &mut action).unwrap();
                let out = env.step(&action, &mut obs).unwrap();
                solved |= out.success;
                env.info(&mut info).unwrap();
                assert!(obs.iter().all(|x| x.is_finite()), "{kind:?}: {obs:?}");
                assert!(info.iter().all(|x| x.is_finite()), "{kind:?}: {info:?}");
                for (i, x) in obs.iter().enumerate() {
                    assert!(*x >= lo[i] && *x <= hi[i], "{kind:?} obs[{i}] = {x}");
                }
                if out.truncated || out.terminated {
                    break;
                }
            }
            episodes_solved += u32::from(solved);
        }
        eprintln!("{kind:?}: random solved {episodes_solved}/{episodes}");
        // The targets are held to issue 4's ≤ 5 %. Some pool tasks are easy for a random walk
        // of 500 steps from a random start (Reach only asks the hand to pass near a point,
        // DrawerClose to bump an open drawer 8.5 cm), as they are in Meta-World; the pool
        // only supplies demonstrations, so they are held to ≤ 15 %.
        let limit = if matches!(kind, TaskKind::Pool(_)) {
            15
        } else {
            2
        };
        assert!(
            episodes_solved <= limit,
            "{kind:?}: random solved {episodes_solved}/{episodes}"
        );
    }
}

/// Same seed and same actions give bit-identical observations, across two env instances.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn same_seed_same_actions_same_bits() {
    for kind in every_kind() {
        let run = || {
            let mut env = make(kind.id(), &EnvOptions::default()).unwrap();
            let mut expert = env.expert().unwrap();
            let mut obs = vec![0.0; env.spec().obs_dim()];
            let mut action = vec![0.0; 4];
            let mut trace: Vec<u32> = Vec::new();
            for seed in [3u64, 4] {
                env.reset(Some(seed), &mut obs).unwrap();
                expert.reset(seed);
                for _ in 0..200 {
                    expert.act(&obs, &mut action).unwrap();
                    env.step(&action, &mut obs).unwrap();
                    trace.extend(obs.iter().map(|x| x.to_bits()));
                }
            }
            trace
        };
        assert!(run() == run(), "{kind:?} is not deterministic");
    }
}

/// Control steps per second of one env, Meta-World's `metaworld_bench.py` protocol: 5000
/// steps with a reset every 500 (reset time included), policy time included, median of 3.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn throughput_report() {
    for kind in every_kind() {
        let mut env = make(kind.id(), &EnvOptions::default()).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        let mut action = vec![0.0; 4];
        let mut rates = [Vec::new(), Vec::new()];
        for (k, rate) in rates.iter_mut().enumerate() {
            for rep in 0..3u64 {
                let mut policy: Box<dyn Policy> = if k == 0 {
                    Box::new(RandomPolicy::new(env.spec()))
                } else {
                    env.expert().unwrap()
                };
                let t = std::time::Instant::now();
                for i in 0..5000u64 {
                    if i % 500 == 0 {
                        env.reset(Some(rep * 10 + i / 500), &mut obs).unwrap();
                        policy.reset(i);
                    }
                    policy.act(&obs, &mut action).unwrap();
                    env.step(&action, &mut obs).unwrap();
                }
                rate.push(5000.0 / t.elapsed().as_secs_f64());
            }
            rate.sort_by(f64::total_cmp);
        }
        eprintln!(
            "{kind:?}: random {:.0} steps/s (runs {:.0?}), expert {:.0} steps/s (runs {:.0?})",
            rates[0][1], rates[0], rates[1][1], rates[1]
        );
    }
}

/// A debugging aid: `FW_TRACE=DoorOpen:1 cargo test --release -p mpg-envs --test
/// factorworld_release trace -- --ignored --nocapture` prints an expert episode.
#[test]
#[ignore = "debugging aid; set FW_TRACE=<Task>:<seed>"]
fn trace() {
    let Ok(spec) = std::env::var("FW_TRACE") else {
        return;
    };
    let (name, seed) = spec.split_once(':').unwrap();
    let seed: u64 = seed.parse().unwrap();
    let kind = by_name(name);
    // Through the task kind, so that a task not registered yet can be traced too.
    let mut env = mpg_envs::factorworld::make(kind, &EnvOptions::default()).unwrap();
    let mut expert = env.expert().unwrap();
    let mut obs = vec![0.0; env.spec().obs_dim()];
    let mut action = vec![0.0; 4];
    let mut info = vec![0.0; 3];
    env.reset(Some(seed), &mut obs).unwrap();
    expert.reset(seed);
    {
        let mut te = mpg_envs::factorworld::make_task_env(kind, &EnvOptions::default()).unwrap();
        te.reset(Some(seed), &mut obs).unwrap();
        let task = te.task();
        let scene = task.scene().unwrap();
        for d in task.distractors() {
            let b = &scene.world.bodies[d.body];
            eprintln!(
                "distractor {} scale {:.2} at {:?}",
                d.prototype,
                d.scale,
                b.translation()
            );
        }
        eprintln!("fixture {:?}", task.fixture().unwrap());
    }
    for t in 0..500 {
        expert.act(&obs, &mut action).unwrap();
        let out = env.step(&action, &mut obs).unwrap();
        env.info(&mut info).unwrap();
        if t % 5 == 0 || out.success {
            eprintln!(
                "t={t:3} hand=({:.3},{:.3},{:.3}) obj=({:.3},{:.3},{:.3}) q=({:.3},{:.3},{:.3},{:.3}) a=({:.2},{:.2},{:.2}) info={info:.3?} ok={}",
                obs[0],
                obs[1],
                obs[2],
                obs[4],
                obs[5],
                obs[6],
                obs[7],
                obs[8],
                obs[9],
                obs[10],
                action[0],
                action[1],
                action[2],
                out.success
            );
        }
        if out.success {
            break;
        }
    }
}

/// A debugging aid: which random-action episodes of a task succeed, and how.
#[test]
#[ignore = "debugging aid; set FW_RANDOM=<Task>"]
fn trace_random() {
    let Ok(name) = std::env::var("FW_RANDOM") else {
        return;
    };
    let kind = by_name(&name);
    let mut env = make(kind.id(), &EnvOptions::default()).unwrap();
    let mut policy = RandomPolicy::new(env.spec());
    let mut obs = vec![0.0; env.spec().obs_dim()];
    let mut action = vec![0.0; 4];
    for ep in 0..100u64 {
        env.reset(Some(1000 + ep), &mut obs).unwrap();
        policy.reset(ep);
        let start = obs.clone();
        for t in 0..500 {
            policy.act(&obs, &mut action).unwrap();
            if env.step(&action, &mut obs).unwrap().success {
                eprintln!(
                    "ep {ep} solved at t={t}: start hand {:?} obj {:?}; now hand {:?} obj {:?}",
                    &start[0..3],
                    &start[4..7],
                    &obs[0..3],
                    &obs[4..7]
                );
                break;
            }
        }
    }
}

/// A VecEnv of 4 gives the same bits as 4 single envs seeded `seed + i`.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn vec_env_matches_single_envs() {
    use mpg_envs::{VecEnv, VecEnvConfig};
    let id = TaskKind::DoorOpen.id();
    let opts = EnvOptions::default();
    let mut v = VecEnv::new(id, &opts, 4, VecEnvConfig::default()).unwrap();
    v.reset(Some(100)).unwrap();
    let mut singles: Vec<Box<dyn Env>> = (0..4).map(|_| make(id, &opts).unwrap()).collect();
    let mut obs = vec![vec![0.0f32; 42]; 4];
    for (i, e) in singles.iter_mut().enumerate() {
        e.reset(Some(100 + i as u64), &mut obs[i]).unwrap();
    }
    let mut experts: Vec<Box<dyn Policy>> = singles.iter().map(|e| e.expert().unwrap()).collect();
    for (i, x) in experts.iter_mut().enumerate() {
        x.reset(i as u64);
    }
    let mut actions = vec![0.0f32; 16];
    for _ in 0..150 {
        for i in 0..4 {
            experts[i]
                .act(&obs[i], &mut actions[i * 4..i * 4 + 4])
                .unwrap();
        }
        let b = v.step(&actions).unwrap();
        let batched = b.obs.clone();
        for i in 0..4 {
            singles[i]
                .step(&actions[i * 4..i * 4 + 4], &mut obs[i])
                .unwrap();
            let row = &batched[i * 42..(i + 1) * 42];
            assert!(
                row.iter()
                    .zip(&obs[i])
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "env {i} differs"
            );
        }
    }
}

/// A debugging aid: `FW_RENDER_DIR=/tmp/fw cargo test --release -p mpg-envs --test
/// factorworld_release render_frames -- --ignored` writes PPM frames of every task (start,
/// mid-episode, end of the expert's episode).
#[test]
#[ignore = "debugging aid; set FW_RENDER_DIR"]
fn render_frames() {
    let Ok(dir) = std::env::var("FW_RENDER_DIR") else {
        return;
    };
    std::fs::create_dir_all(&dir).unwrap();
    let (w, h) = (256u32, 192u32);
    for kind in TaskKind::ALL {
        let mut env = make(kind.id(), &EnvOptions::default()).unwrap();
        let mut expert = env.expert().unwrap();
        let mut obs = vec![0.0; 42];
        let mut action = vec![0.0; 4];
        let mut img = vec![0u8; (w * h * 3) as usize];
        env.reset(Some(5), &mut obs).unwrap();
        expert.reset(5);
        let mut save = |env: &dyn Env, tag: &str| {
            env.render_rgb(w, h, &mut img).unwrap();
            let mut bytes = format!("P6\n{w} {h}\n255\n").into_bytes();
            bytes.extend_from_slice(&img);
            std::fs::write(format!("{dir}/{}_{tag}.ppm", kind.name()), bytes).unwrap();
        };
        save(env.as_ref(), "0start");
        for t in 0..500 {
            expert.act(&obs, &mut action).unwrap();
            let out = env.step(&action, &mut obs).unwrap();
            if t == 40 {
                save(env.as_ref(), "1mid");
            }
            if out.success {
                break;
            }
        }
        save(env.as_ref(), "2end");
    }
}

/// 10,000 random steps per task (20 episodes): every body's pose and velocity stays finite
/// and nothing leaves the floor's reach (the observation clipping cannot hide a blow-up here).
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "physics-heavy: run with cargo test --release"
)]
fn ten_thousand_random_steps_keep_the_state_finite() {
    for kind in every_kind() {
        let mut env = mpg_envs::factorworld::make_task_env(kind, &EnvOptions::default()).unwrap();
        let mut policy = RandomPolicy::new(env.spec());
        let mut obs = vec![0.0; 42];
        let mut action = vec![0.0; 4];
        for i in 0..10_000u64 {
            if i % 500 == 0 {
                env.reset(Some(7_000 + i), &mut obs).unwrap();
                policy.reset(i);
            }
            policy.act(&obs, &mut action).unwrap();
            env.step(&action, &mut obs).unwrap();
            let scene = env.task().scene().unwrap();
            assert!(scene.is_finite(), "{kind:?}: non-finite state at step {i}");
            for (_, b) in scene.world.bodies.iter() {
                let p = b.translation();
                assert!(
                    p.z > -1.0 && p.x.abs() < 3.0 && p.y.abs() < 3.5,
                    "{kind:?}: a body escaped to {p:?} at step {i}"
                );
            }
        }
    }
}

/// A target or pool task by its name in ids.
fn by_name(name: &str) -> TaskKind {
    TaskKind::ALL
        .into_iter()
        .chain(PoolTask::ALL.into_iter().map(TaskKind::Pool))
        .find(|k| k.name() == name)
        .unwrap()
}

/// A debugging aid: `FW_SURVEY=20 cargo test --release -p mpg-envs --test factorworld_release
/// pool_survey -- --ignored --nocapture` runs every pool task's expert for that many seeds
/// (`FW_ONLY=Push,Reach` to pick tasks).
#[test]
#[ignore = "debugging aid; set FW_SURVEY=<episodes>"]
fn pool_survey() {
    let Ok(n) = std::env::var("FW_SURVEY") else {
        return;
    };
    let n: u64 = n.parse().unwrap();
    let only = std::env::var("FW_ONLY").unwrap_or_default();
    for p in PoolTask::ALL {
        if !only.is_empty() && !only.split(',').any(|s| s == p.name()) {
            continue;
        }
        let kind = TaskKind::Pool(p);
        let mut env = mpg_envs::factorworld::make(kind, &EnvOptions::default()).unwrap();
        let t = std::time::Instant::now();
        let mut expert = env.expert().unwrap();
        let mut obs = vec![0.0; 42];
        let mut action = vec![0.0; 4];
        let (mut ok, mut steps, mut failed) = (0, 0u64, Vec::new());
        for seed in 0..n {
            env.reset(Some(seed), &mut obs).unwrap();
            expert.reset(seed);
            let mut solved = false;
            for _ in 0..500 {
                expert.act(&obs, &mut action).unwrap();
                steps += 1;
                if env.step(&action, &mut obs).unwrap().success {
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
        eprintln!(
            "{}: {ok}/{n}, failed {failed:?}, {:.0} steps/s",
            p.name(),
            steps as f64 / t.elapsed().as_secs_f64()
        );
    }
}

/// The FactorWorld preset follows the paper: 10 registered pool tasks, 200 demos each, drawn
/// with the seed its note records.
#[test]
fn factorworld_preset_draws_ten_pool_tasks() {
    let p = mpg_envs::dataset::preset("factorworld").unwrap();
    eprintln!("{}", p.note);
    assert_eq!(p.pool.len(), 10);
    let ids = mpg_envs::registry::ids();
    let mut seen = std::collections::HashSet::new();
    for (id, n) in &p.pool {
        assert_eq!(*n, 200);
        assert!(ids.contains(&id.as_str()), "{id} is not registered");
        assert!(
            TaskKind::ALL.iter().all(|k| k.id() != id),
            "{id} is a target"
        );
        assert!(seen.insert(id.clone()), "{id} drawn twice");
    }
    assert!(p.note.contains("seed 2023"), "{}", p.note);
    assert_eq!(p, mpg_envs::dataset::preset("factorworld").unwrap());
}
