//! PEMIRL's tests: the config, the data it refuses, the discriminator's and the information
//! term's gradients against finite differences, the folded policy, a task only the context
//! can solve, determinism and the saved policy.

use rand::{RngExt, SeedableRng};

use rand_chacha::ChaCha8Rng;

use super::reward::{self, Ctx, Sides, reward_step};
use super::update::fold;
use super::*;
use crate::conditioned::obs_stats;
use crate::config::{EVAL_SEED, SuccessCriterion};
use crate::eval::Evaluator;
use crate::nn::Adam;
use crate::policy::ActOutput;
use crate::test_grid::{CORNERS, demos_with};
use mpg_envs::Space;
use mpg_envs::{Policy, registry};

fn demos(id: &str, n: usize, seed: u64) -> Dataset {
    demos_with(id, &ends(), n, seed)
}

/// Episodes end at success, as the paper's runs do.
fn ends() -> EnvOptions {
    EnvOptions {
        terminate_on_success: true,
        ..Default::default()
    }
}

/// Target BottomLeft, a pool of the three other corners.
fn grid_data(n: usize) -> (Dataset, Dataset) {
    let mut pool = Dataset::default();
    for (k, id) in CORNERS[1..].iter().enumerate() {
        pool.extend(&demos(id, n, 100 + 1000 * k as u64)).unwrap();
    }
    (demos(CORNERS[0], n, 0), pool)
}

fn small() -> PemirlConfig {
    PemirlConfig {
        context_dim: 4,
        encoder_hidden: 16,
        demo_len: 8,
        policy_hidden: vec![32, 32],
        reward_hidden: vec![32, 32],
        batch_size: 32,
        groups: 4,
        ..Default::default()
    }
}

fn train_cfg(steps: u64) -> TrainConfig {
    let mut t = TrainConfig {
        total_env_steps: steps,
        num_envs: 8,
        rollout_steps: 64,
        ..Default::default()
    };
    t.eval.episodes = 20;
    t.eval.final_episodes = 20;
    t.eval.every_iterations = 1000;
    t
}

#[test]
fn the_config_is_checked() {
    assert!(PemirlConfig::default().validate().is_ok());
    for bad in [
        PemirlConfig {
            context_dim: 0,
            ..Default::default()
        },
        PemirlConfig {
            policy_hidden: vec![],
            ..Default::default()
        },
        PemirlConfig {
            reward_hidden: vec![64, 0],
            ..Default::default()
        },
        PemirlConfig {
            reward_lr: f64::NAN,
            ..Default::default()
        },
        PemirlConfig {
            groups: 200,
            ..Default::default()
        },
        PemirlConfig {
            kl_weight: -1.0,
            ..Default::default()
        },
    ] {
        assert!(
            matches!(bad.validate(), Err(TrainError::Config(_))),
            "{bad:?}"
        );
    }
    let parsed: PemirlConfig = serde_json::from_str(r#"{"context_dim": 8}"#).unwrap();
    assert_eq!(parsed.context_dim, 8);
    assert!(serde_json::from_str::<PemirlConfig>(r#"{"contxt_dim": 8}"#).is_err());
}

#[test]
fn it_refuses_a_run_without_a_pool_and_bad_demos() {
    let (target, pool) = grid_data(2);
    let run = |t: &Dataset, p: &Dataset| {
        train(
            CORNERS[0],
            &EnvOptions::default(),
            &train_cfg(512),
            &small(),
            t,
            p,
            None,
            &mut |_| {},
        )
    };
    assert!(matches!(
        run(&target, &Dataset::default()),
        Err(TrainError::InvalidInput(m)) if m.contains("multi-task pool")
    ));
    let mut nan = target.clone();
    nan.observations[3] = f32::NAN;
    assert!(matches!(run(&nan, &pool), Err(TrainError::InvalidInput(_))));
    // Maze2D demos for a grid target: other widths.
    let maze = demos("MPG-Maze2D-v0", 1, 0);
    assert!(matches!(
        run(&target, &maze),
        Err(TrainError::InvalidInput(_))
    ));
}

/// What the gradient checks share: nets, a policy, the tasks and a fake rollout.
struct Fixture {
    nets: RewardNets,
    ac: ActorCritic,
    z: Zscore,
    kind: ActionKind,
    config: PemirlConfig,
    x: Vec<f32>,
    xn: Vec<f32>,
    logp: Vec<f32>,
    metas: Vec<Meta>,
}

fn fixture(target: &Dataset, pool: &Dataset) -> Fixture {
    let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
    let kind = ActionKind::from_space(&spec.action_space).unwrap();
    let od = spec.obs_dim();
    let config = small();
    let cd = config.context_dim;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut nets = RewardNets::new(od, od + kind.head_dim(), &config, &mut rng).unwrap();
    for b in &mut nets.params {
        for v in b.iter_mut() {
            *v += rng.random_range(-0.2f32..0.2);
        }
    }
    let mut pspec = spec.clone();
    pspec.observation_space = Space::Box {
        low: vec![-1e6; od + cd],
        high: vec![1e6; od + cd],
    };
    let pcfg = TrainConfig {
        policy_hidden: vec![16],
        ..Default::default()
    };
    let mut ac = ActorCritic::new(&pspec, &pcfg, &mut rng).unwrap();
    // The actor ignores the context: `log π` is a constant of the discriminator's loss
    // (AIRL holds the policy fixed), so finite differences through the encoder must not
    // move it.
    {
        let (a, _) = ac.params_mut();
        let out = a[1].len();
        for i in od..od + cd {
            a[0][i * out..(i + 1) * out].fill(0.0);
        }
    }
    let (mean, inv_std) = obs_stats(&[target, pool], od, 0.0);
    let z = Zscore { mean, inv_std };
    // A "rollout": the pool's first transitions as if the policy had made them, each with a
    // task and demo index.
    let (mut x, mut xn, mut logp, mut metas) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for t in 0..24.min(pool.num_steps()) {
        let o = &pool.observations[t * od..(t + 1) * od];
        z.apply(o, &mut x);
        x.extend((0..cd).map(|k| 0.1 * k as f32));
        z.apply(&pool.next_observations[t * od..(t + 1) * od], &mut xn);
        xn.extend((0..cd).map(|k| 0.1 * k as f32));
        logp.push(-1.0 - 0.01 * t as f32);
        metas.push(Meta {
            task: 1 + t % 3,
            demo: t % 2,
            terminated: t % 7 == 6,
        });
    }
    Fixture {
        nets,
        ac,
        z,
        kind,
        config,
        x,
        xn,
        logp,
        metas,
    }
}

/// Every buffer of the reward and the encoder gets the gradient finite differences give,
/// for the discriminator (with the KL) and for the information term.
#[test]
fn the_gradients_match_finite_differences() {
    let (target, pool) = grid_data(3);
    let mut fx = fixture(&target, &pool);
    // Both kinds of policy-side groups and the information term are exercised.
    fx.config.mismatched_negatives = 0.5;
    fx.config.info_weight = 1.0;
    let tasks = TaskSet::new(CORNERS[0], &target, &pool).unwrap();
    let mut by_group: std::collections::BTreeMap<(usize, usize), Vec<usize>> = Default::default();
    for (i, m) in fx.metas.iter().enumerate() {
        by_group.entry((m.task, m.demo)).or_default().push(i);
    }
    let finished: Vec<Finished> = (0..3)
        .map(|k| {
            let mut rows = Vec::new();
            demo_rows(
                &fx.z,
                &fx.kind,
                tasks.demos[k + 1][0],
                fx.config.demo_len,
                &mut rows,
            );
            Finished {
                rows,
                ctx: (0..fx.config.context_dim)
                    .map(|j| 0.2 * j as f32 - 0.3)
                    .collect(),
            }
        })
        .collect();
    let loss = |nets: &RewardNets, grads: &mut Vec<Vec<f32>>| -> f64 {
        let sides = Sides {
            x: &fx.x,
            xn: &fx.xn,
            logp: &fx.logp,
            metas: &fx.metas,
            by_group: &by_group,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let cx = Ctx {
            ac: &fx.ac,
            tasks: &tasks,
            z: &fx.z,
            kind: &fx.kind,
            config: &fx.config,
            gamma: 0.99,
        };
        let d = reward::disc_grads(nets, &cx, &sides, &mut rng, grads).unwrap();
        d + reward::info_grads(nets, &fx.config, &finished, &mut rng, grads).unwrap()
    };
    let mut grads: Vec<Vec<f32>> = fx.nets.params.iter().map(|p| vec![0.0; p.len()]).collect();
    let l0 = loss(&fx.nets, &mut grads);
    assert!(l0.is_finite() && l0 > 0.0, "{l0}");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut checked = 0;
    #[allow(clippy::needless_range_loop)]
    for b in 0..fx.nets.params.len() {
        for _ in 0..3 {
            let i = rng.random_range(0..fx.nets.params[b].len());
            let h = 1e-3f32;
            let orig = fx.nets.params[b][i];
            let mut scratch: Vec<Vec<f32>> =
                fx.nets.params.iter().map(|p| vec![0.0; p.len()]).collect();
            fx.nets.params[b][i] = orig + h;
            let up = loss(&fx.nets, &mut scratch);
            fx.nets.params[b][i] = orig - h;
            let down = loss(&fx.nets, &mut scratch);
            fx.nets.params[b][i] = orig;
            let num = (up - down) / (2.0 * h as f64);
            let ana = grads[b][i] as f64;
            let tol = 2e-3 + 0.05 * num.abs().max(ana.abs());
            assert!(
                (num - ana).abs() < tol,
                "buffer {b}[{i}]: numeric {num} analytic {ana}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 3 * (fx.nets.n_enc + 2 * fx.nets.n_g));
    // The encoder is reached (through the contexts and the information term).
    assert!(
        grads[..fx.nets.n_enc]
            .iter()
            .flatten()
            .any(|g| g.abs() > 1e-6)
    );
}

/// The saved policy, with the context and the z-scoring folded into its first layers, acts
/// and values as the conditioned one does.
#[test]
fn the_folded_policy_acts_as_the_conditioned_one() {
    let (target, pool) = grid_data(2);
    let fx = fixture(&target, &pool);
    let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
    let od = spec.obs_dim();
    let mut ac = fx.ac.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    {
        let (a, c) = ac.params_mut();
        for v in a.iter_mut().chain(c.iter_mut()).flatten() {
            *v += rng.random_range(-0.3f32..0.3);
        }
    }
    let ctx: Vec<f32> = (0..fx.config.context_dim)
        .map(|k| 0.5 - 0.3 * k as f32)
        .collect();
    let pcfg = TrainConfig {
        policy_hidden: vec![16],
        critic_hidden: ac.critic_sizes()[1..ac.critic_sizes().len() - 1].to_vec(),
        ..Default::default()
    };
    let plain = fold(&ac, &spec, &pcfg, &fx.z, &ctx, &mut rng).unwrap();
    let raw_norm =
        ObsNormalizer::new(crate::config::ObsNorm::None, &spec.observation_space).unwrap();
    let mut flat = plain.snapshot(&raw_norm).unwrap();
    let identity = ObsNormalizer::new(
        crate::config::ObsNorm::None,
        &Space::Box {
            low: vec![-1e6; od + ctx.len()],
            high: vec![1e6; od + ctx.len()],
        },
    )
    .unwrap();
    let mut cond = ac.snapshot(&identity).unwrap();
    let obs = &pool.observations[..8 * od];
    let mut xs = Vec::new();
    for o in obs.chunks_exact(od) {
        fx.z.apply(o, &mut xs);
        xs.extend_from_slice(&ctx);
    }
    let (mut a, mut b) = (ActOutput::default(), ActOutput::default());
    let mut r = ChaCha8Rng::seed_from_u64(0);
    flat.act(obs, 8, true, true, &mut r, &mut a).unwrap();
    cond.act(&xs, 8, true, true, &mut r, &mut b).unwrap();
    assert_eq!(a.env, b.env, "the same choices");
    for (x, y) in a.value.iter().zip(&b.value) {
        assert!((x - y).abs() < 1e-4 * (1.0 + y.abs()), "{x} {y}");
    }
    // A context of its own changes the values: the fold is not ignoring it.
    let other = fold(&ac, &spec, &pcfg, &fx.z, &vec![2.0; ctx.len()], &mut rng).unwrap();
    let mut o = other.snapshot(&raw_norm).unwrap();
    let mut c = ActOutput::default();
    o.act(obs, 8, true, true, &mut r, &mut c).unwrap();
    assert_ne!(a.value, c.value);
}

fn success(id: &str, policy: &mut dyn Policy) -> f64 {
    let mut ev = Evaluator::new(id, &ends(), 20, EVAL_SEED, SuccessCriterion::Any, 1).unwrap();
    ev.run_policy(policy).unwrap().success_rate
}

/// Meta-trained over the four corners, conditioned on a corner's demos the policy goes to
/// that corner; the same weights conditioned on the opposite corner's demos do not. The
/// grid's corners differ only in the goal, which the observation does not show: only the
/// context can tell the policy where to go. Also: same seed, same bits; the saved policy
/// loads and succeeds as the final evaluation says.
#[test]
fn the_context_selects_the_task() {
    let (target, pool) = grid_data(10);
    let dir = tempfile::tempdir().unwrap();
    let cfg = train_cfg(120_000);
    let run = |out: Option<&Path>| {
        train(
            CORNERS[0],
            &ends(),
            &cfg,
            &small(),
            &target,
            &pool,
            out,
            &mut |_| {},
        )
        .unwrap()
    };
    let o = run(Some(dir.path()));
    assert_eq!(o.tasks.len(), 4);
    assert!(o.final_eval.success_rate >= 0.8, "{:?}", o.final_eval);
    let mut saved = crate::SavedPolicy::load(&dir.path().join("policy.safetensors")).unwrap();
    let on_target = success(CORNERS[0], &mut saved);
    assert!(
        (on_target - o.final_eval.success_rate).abs() < 1e-9,
        "{on_target}"
    );
    // The same weights conditioned on the opposite corner's demos go there instead.
    let top_right = demos(CORNERS[3], 5, 77);
    let ctx = o.model.context_of(&top_right).unwrap();
    let mut p = o.model.policy(ctx).unwrap();
    let there = success(CORNERS[3], p.as_mut());
    let not_here = success(CORNERS[0], p.as_mut());
    assert!(there >= 0.6, "{there}");
    assert!(not_here <= 0.3, "{not_here}");
    assert!(o.curve.iter().any(|r| r.eval.is_some()));
    // Same seed, same run.
    let again = run(None);
    assert_eq!(again.final_eval.success_rate, o.final_eval.success_rate);
    let key = |c: &[CurveRow]| -> Vec<(u64, u64, String)> {
        c.iter()
            .map(|r| {
                (
                    r.iteration,
                    r.env_steps,
                    format!("{:?} {:?}", r.reward_mean, r.policy_loss),
                )
            })
            .collect()
    };
    assert_eq!(key(&again.curve), key(&o.curve));
}

/// With `mismatched_negatives` the discriminator must read the context to tell a task's
/// demos from another task's under its context: the four corners' contexts move apart.
#[test]
fn mismatched_negatives_make_the_contexts_tell_the_tasks_apart() {
    let (target, pool) = grid_data(5);
    let mut fx = fixture(&target, &pool);
    fx.config.mismatched_negatives = 1.0;
    let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
    let od = spec.obs_dim();
    let mut init = ChaCha8Rng::seed_from_u64(11);
    fx.nets = RewardNets::new(od, od + fx.kind.head_dim(), &fx.config, &mut init).unwrap();
    let tasks = TaskSet::new(CORNERS[0], &target, &pool).unwrap();
    let mut by_group: std::collections::BTreeMap<(usize, usize), Vec<usize>> = Default::default();
    for (i, m) in fx.metas.iter().enumerate() {
        by_group.entry((m.task, m.demo)).or_default().push(i);
    }
    let sides = Sides {
        x: &fx.x,
        xn: &fx.xn,
        logp: &fx.logp,
        metas: &fx.metas,
        by_group: &by_group,
    };
    let closest = |nets: &RewardNets| -> f32 {
        let c: Vec<Vec<f32>> = (0..4)
            .map(|t| mean_context(nets, &tasks.demos[t], &fx.z, &fx.kind, &fx.config).unwrap())
            .collect();
        let mut min = f32::INFINITY;
        for a in 0..4 {
            for b in a + 1..4 {
                let d = c[a]
                    .iter()
                    .zip(&c[b])
                    .map(|(x, y)| (x - y).powi(2))
                    .sum::<f32>();
                min = min.min(d.sqrt());
            }
        }
        min
    };
    let before = closest(&fx.nets);
    let shapes: Vec<Vec<usize>> = fx.nets.params.iter().map(|p| vec![p.len()]).collect();
    let mut opt = Adam::new(shapes, 1e-3);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut losses = Vec::new();
    for _ in 0..1500 {
        losses.push(
            reward_step(
                &mut fx.nets,
                &mut opt,
                &Ctx {
                    ac: &fx.ac,
                    tasks: &tasks,
                    z: &fx.z,
                    kind: &fx.kind,
                    config: &fx.config,
                    gamma: 0.99,
                },
                &sides,
                &[],
                &mut rng,
            )
            .unwrap(),
        );
    }
    let after = closest(&fx.nets);
    assert!(
        after > 0.5 && after > 2.0 * before,
        "closest pair {before} -> {after}"
    );
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (first, last) = (mean(&losses[..100]), mean(&losses[1400..]));
    assert!(last < 0.75 * first, "loss {first} -> {last}");
}
