//! The model's tests: training, scoring against the candle reference, errors.

use super::*;
use crate::RewardError;
use mpg_envs::EnvOptions;
use mpg_envs::dataset::{GenerateConfig, generate};
use rand::{RngExt, SeedableRng};

fn _assert_send_sync() {
    fn f<T: Send + Sync>() {}
    f::<RewardModel>();
}

fn demos(id: &str, n: usize, seed: u64) -> Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
}

pub(crate) fn grid_model(method: Method) -> RewardModel {
    let target = demos("MPG-GridCorners-BottomLeft-v0", 3, 0);
    let mut pool = demos("MPG-GridCorners-TopRight-v0", 4, 10);
    pool.extend(&demos("MPG-GridCorners-TopLeft-v0", 4, 20))
        .unwrap();
    let spec =
        mpg_envs::registry::spec("MPG-GridCorners-BottomLeft-v0", &EnvOptions::default()).unwrap();
    let config = RewardConfig {
        method,
        hidden: 24,
        lstm_hidden: 12,
        demo_len: 6,
        batch_size: 16,
        demos_per_step: 3,
        ..Default::default()
    };
    RewardModel::new(config, &spec, &target, &pool, 3).unwrap()
}

#[test]
fn the_gradient_penalty_is_trained_down_and_reported() {
    for method in [Method::Mpg, Method::Gail] {
        let mut off = grid_model(method);
        off.config.grad_penalty = Some(0.0);
        assert_eq!(off.pretrain(5, &mut |_, _| {}).unwrap().disc_penalty, None);
        let mut m = grid_model(method);
        m.config.grad_penalty = Some(10.0);
        let first = m
            .pretrain(20, &mut |_, _| {})
            .unwrap()
            .disc_penalty
            .unwrap();
        m.pretrain(400, &mut |_, _| {}).unwrap();
        let last = m
            .pretrain(20, &mut |_, _| {})
            .unwrap()
            .disc_penalty
            .unwrap();
        assert!(first.is_finite() && last.is_finite() && last >= 0.0);
        assert!(last < first, "{method}: penalty {first} -> {last}");
    }
}

fn random_batch(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut o, mut a, mut n2) = (vec![], vec![], vec![]);
    for _ in 0..n {
        let (x, y) = (rng.random_range(1..=6), rng.random_range(1..=6));
        let act = rng.random_range(0..4usize);
        let (x2, y2) = mpg_envs::grid::GridCorners::transition(x, y, act);
        o.extend([x as f32, y as f32, rng.random_range(0..4) as f32]);
        a.push(act as f32);
        n2.extend([x2 as f32, y2 as f32, act as f32]);
    }
    (o, a, n2, vec![0.0; n])
}

#[test]
fn every_parameter_receives_gradient() {
    for m in [Method::Mpg, Method::Gail] {
        let mut model = grid_model(m);
        let (nets, losses) = model.losses_for_test().unwrap();
        let mut seen = std::collections::HashSet::new();
        for loss in losses {
            let grads = loss.backward().unwrap();
            for (name, var) in nets.store.named() {
                if let Some(g) = grads.get(var.as_tensor()) {
                    let norm = g
                        .sqr()
                        .unwrap()
                        .sum_all()
                        .unwrap()
                        .to_scalar::<f32>()
                        .unwrap();
                    if norm > 0.0 {
                        seen.insert(name.to_string());
                    }
                }
            }
        }
        for (name, _, _) in model.params().named() {
            assert!(seen.contains(name), "{m}: `{name}` got no gradient");
        }
    }
}

#[test]
fn scoring_the_routed_rows_reuses_their_discriminator_bit_for_bit() {
    let (o, a, n2, d) = random_batch(300, 2);
    let mut model = grid_model(Method::Mpg);
    model.pretrain(3, &mut |_, _| {}).unwrap();
    model.observe(&o, &a, &n2, &d).unwrap();
    model.update(2).unwrap();
    let routed = model.routed.as_ref().unwrap();
    assert!(routed.matches(&o, &a, 3, 1));
    let mut a2 = a.clone();
    a2[299] = (a2[299] + 1.0) % 4.0;
    assert!(!routed.matches(&o, &a2, 3, 1), "one action differs");
    let mut cached = Scores::new();
    model.score(&o, &a, &n2, &d, &mut cached).unwrap();
    model.routed = None;
    let mut fresh = Scores::new();
    model.score(&o, &a, &n2, &d, &mut fresh).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&cached.discriminator), bits(&fresh.discriminator));
    assert_eq!(bits(&cached.reward), bits(&fresh.reward));
    // A new discriminator invalidates them.
    model.observe(&o, &a, &n2, &d).unwrap();
    model.refresh_fast().unwrap();
    assert!(model.routed.is_none());
}

#[test]
fn fast_forward_equals_candle_forward() {
    let (o, a, n2, d) = random_batch(300, 1);
    for m in Method::ALL {
        if m == Method::Sqil {
            continue;
        }
        let mut model = grid_model(m);
        model.pretrain(3, &mut |_, _| {}).unwrap();
        model.observe(&o, &a, &n2, &d).unwrap();
        model.update(2).unwrap();
        let mut s = Scores::new();
        model.score(&o, &a, &n2, &d, &mut s).unwrap();
        let (rd, rp, rpn) = model.score_candle(&o, &a, &n2).unwrap();
        let (td, tp, tpn) = model.score_reference(&o, &a, &n2).unwrap();
        for i in 0..d.len() {
            assert!((s.discriminator[i] - rd[i]).abs() < 1e-5, "{m} d[{i}]");
            assert!((s.proximity[i] - rp[i]).abs() < 1e-5, "{m} p[{i}]");
            assert!((s.proximity_next[i] - rpn[i]).abs() < 1e-5, "{m} p'[{i}]");
            // The reference forward on the training passes' layers agrees with candle too.
            assert!((td[i] - rd[i]).abs() < 1e-5, "{m} reference d[{i}]");
            assert!((tp[i] - rp[i]).abs() < 1e-5, "{m} reference p[{i}]");
            assert!((tpn[i] - rpn[i]).abs() < 1e-5, "{m} reference p'[{i}]");
        }
        // Large batches take the parallel path: same numbers.
        let (o2, a2, n22, d2) = random_batch(2500, 2);
        model.score(&o2, &a2, &n22, &d2, &mut s).unwrap();
        let r = s.reward.clone();
        let mut one = Scores::new();
        for i in [0usize, 1023, 1024, 2499] {
            model
                .score(
                    &o2[i * 3..i * 3 + 3],
                    &a2[i..i + 1],
                    &n22[i * 3..i * 3 + 3],
                    &d2[i..i + 1],
                    &mut one,
                )
                .unwrap();
            assert!((one.reward[0] - r[i]).abs() < 1e-4, "{m} row {i}");
        }
    }
}

#[test]
fn rewards_combine_components() {
    let (o, a, n2, d) = random_batch(50, 4);
    let model = grid_model(Method::Mpg);
    let mut s = Scores::new();
    model.score(&o, &a, &n2, &d, &mut s).unwrap();
    for i in 0..50 {
        let want = s.discriminator[i] + 100.0 * (s.proximity[i] - s.proximity_next[i]);
        assert!((s.reward[i] - want).abs() < 1e-4);
    }
    let gail = grid_model(Method::Gail);
    gail.score(&o, &a, &n2, &d, &mut s).unwrap();
    assert!(s.proximity.iter().all(|&p| p == 0.0));
    assert!((s.reward[0] + (1.0 - s.discriminator[0]).ln()).abs() < 1e-4);
}

/// The model's scores of its own target demos' transitions.
fn score_demos(model: &RewardModel) -> Scores {
    let t = &model.target;
    let mut s = Scores::new();
    let n = t.num_steps();
    model
        .score(
            &t.observations,
            &t.actions,
            &t.next_observations,
            &vec![0.0; n],
            &mut s,
        )
        .unwrap();
    s
}

#[test]
fn sqil_labels_demo_transitions() {
    let model = grid_model(Method::Sqil);
    let mut s = score_demos(&model);
    assert!(s.reward.iter().all(|&r| r == 1.0));
    let (o, a, n2, d) = random_batch(40, 5);
    model.score(&o, &a, &n2, &d, &mut s).unwrap();
    assert!(s.reward.contains(&0.0));
}

#[test]
fn the_stationary_demo_reward_is_the_discriminator_part_on_the_demos() {
    for method in [Method::Mpg, Method::Gail, Method::ProxOnly, Method::Sqil] {
        let mut model = grid_model(method);
        model.pretrain(30, &mut |_, _| {}).unwrap();
        let n = model.target.num_steps();
        let s = score_demos(&model);
        // What a demo step earns without its shaping term.
        let part = |d: f32| match method {
            Method::Mpg | Method::Sqil => d,
            Method::Gail => -(1.0 - d.clamp(EPS, 1.0 - EPS)).ln(),
            _ => 0.0,
        };
        let want = s.discriminator.iter().map(|&d| part(d) as f64).sum::<f64>() / n as f64;
        let got = model.stationary_demo_reward().unwrap() as f64;
        assert!((got - want).abs() < 1e-5, "{method:?}: {got} vs {want}");
        let each = model.stationary_demo_rewards().unwrap();
        assert_eq!(each.len(), n);
        for (r, &d) in each.iter().zip(&s.discriminator) {
            assert!((r - part(d)).abs() < 1e-5, "{method:?}: {r} vs {}", part(d));
        }
        if method == Method::Mpg {
            // Not a constant: the trained discriminator puts the demos above a coin.
            assert!(got > 0.5 && got < 1.0, "{got}");
        }
    }
}

#[test]
fn malformed_datasets_are_errors() {
    let mut target = demos("MPG-GridCorners-BottomLeft-v0", 2, 0);
    let spec =
        mpg_envs::registry::spec("MPG-GridCorners-BottomLeft-v0", &EnvOptions::default()).unwrap();
    target.episode_lengths[1] += 5;
    let e = RewardModel::new(
        RewardConfig::default(),
        &spec,
        &target,
        &Dataset::default(),
        0,
    )
    .unwrap_err();
    assert!(matches!(e, RewardError::Data(_)), "{e}");
}

#[test]
fn bad_inputs_are_clear_errors() {
    let mut model = grid_model(Method::Mpg);
    let mut s = Scores::new();
    let e = model
        .score(&[1.0; 5], &[0.0], &[1.0; 3], &[0.0], &mut s)
        .unwrap_err();
    assert!(matches!(e, RewardError::Shape { .. }), "{e}");
    let e = model
        .score(&[1.0, f32::NAN, 0.0], &[0.0], &[1.0; 3], &[0.0], &mut s)
        .unwrap_err();
    assert!(e.to_string().contains("obs[1]"), "{e}");
    let e = model
        .observe(&[1.0; 3], &[4.0], &[1.0; 3], &[0.0])
        .unwrap_err();
    assert!(e.to_string().contains("discrete"), "{e}");
    let e = model
        .observe(&[1.0; 3], &[0.0], &[1.0; 3], &[f32::INFINITY])
        .unwrap_err();
    assert!(matches!(e, RewardError::InvalidValue(_)));
    // An empty batch is fine.
    model.score(&[], &[], &[], &[], &mut s).unwrap();
    assert!(s.is_empty());
}

#[test]
fn flat_init_draws_the_candle_init_bit_for_bit() {
    let spec =
        mpg_envs::registry::spec("MPG-GridCorners-BottomLeft-v0", &EnvOptions::default()).unwrap();
    let enc = InputEncoder::new(&spec).unwrap();
    for method in Method::ALL {
        let config = RewardConfig {
            method,
            hidden: 24,
            lstm_hidden: 12,
            lstm_layers: 2,
            ..Default::default()
        };
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(7), ChaCha8Rng::seed_from_u64(7));
        let cn = super::candle_ref::candle_init(&config, &enc, &mut r1).unwrap();
        let (params, _) = super::build::init_nets(&config, &enc, &mut r2);
        let want: Vec<_> = cn.store.named().collect();
        assert_eq!(want.len(), params.len(), "{method}");
        for ((name, var), (n, shape, v)) in want.into_iter().zip(params.named()) {
            assert_eq!(name, n, "{method}");
            assert_eq!(var.dims(), shape, "{method} {n}");
            let c = crate::nn::to_vec(var.as_tensor()).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&c), bits(v), "{method} {n}");
        }
        // The stream is left where the candle init left it: training draws the same.
        assert_eq!(r1.random::<u64>(), r2.random::<u64>(), "{method}");
    }
}

/// Target-demo rows (which a pretrained discriminator scores high) and random ones.
fn expert_and_random_rows() -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let ds = demos("MPG-GridCorners-BottomLeft-v0", 3, 0);
    let (mut o, mut a, mut n2, mut d) = random_batch(40, 5);
    o.extend_from_slice(&ds.observations);
    a.extend_from_slice(&ds.actions);
    n2.extend_from_slice(&ds.next_observations);
    d.extend(std::iter::repeat_n(0.0, ds.num_steps()));
    (o, a, n2, d)
}

#[test]
fn relabelling_reads_the_discriminator_its_config_names() {
    let (o, a, n2, d) = expert_and_random_rows();
    let count = |s: &Scores, c: f32| s.discriminator.iter().filter(|&&v| v > c).count();
    for early in [false, true] {
        let mut model = grid_model(Method::Mpg);
        model.config.relabel_before_update = early;
        model.pretrain(80, &mut |_, _| {}).unwrap();
        let mut before = Scores::new();
        model.score(&o, &a, &n2, &d, &mut before).unwrap();
        // A threshold that splits the rows, so that either count can be wrong.
        let mut sorted = before.discriminator.clone();
        sorted.sort_by(f32::total_cmp);
        let c = sorted[sorted.len() / 2];
        model.config.c_thresh = c;
        model.observe(&o, &a, &n2, &d).unwrap();
        let st = model.update(5).unwrap();
        let mut after = Scores::new();
        model.score(&o, &a, &n2, &d, &mut after).unwrap();
        assert_ne!(
            before.discriminator, after.discriminator,
            "the update trains d"
        );
        let want = if early {
            count(&before, c)
        } else {
            count(&after, c)
        };
        assert!(count(&before, c) > 0);
        assert_eq!(st.relabelled, want, "relabel_before_update = {early}");
    }
}

#[test]
fn discriminator_and_proximity_steps_can_differ() {
    let (o, a, n2, d) = random_batch(200, 3);
    let mut model = grid_model(Method::Mpg);
    model.pretrain(3, &mut |_, _| {}).unwrap();
    model.observe(&o, &a, &n2, &d).unwrap();
    let st = model.update_steps(2, 7, &|| false).unwrap();
    assert_eq!((st.steps, st.disc_steps, st.prox_steps), (7, 2, 7));
    let st = model.update_steps(4, 0, &|| false).unwrap();
    assert_eq!((st.steps, st.disc_steps, st.prox_steps), (4, 4, 0));
}

#[test]
fn dual_ascent_moves_alpha_with_the_violation() {
    let rate = 0.05f32;
    let steps = 20;
    // ε = tolerance·ζ: 1e-6 lies below what an untrained proximity violates (α rises every
    // step); 1.0 lies above any violation a p in [0, 1] can make (α falls every step).
    for (tolerance, rises) in [(1e-3f32, true), (1e3, false)] {
        let mut model = grid_model(Method::Mpg);
        model.config.prox_dual_rate = rate;
        model.config.prox_dual_tolerance = tolerance;
        let a0 = model.prox_alpha().unwrap();
        assert_eq!(a0, model.config.alpha);
        let st = model.pretrain(steps, &mut |_, _| {}).unwrap();
        let a = st.prox_alpha.expect("reported with dual ascent on");
        assert_eq!(Some(a), model.prox_alpha());
        let bound = (rate * st.prox_steps as f32).exp();
        assert!(st.prox_steps > 0);
        if rises {
            assert!(a > a0 && a <= a0 * bound * 1.001, "α {a0} → {a}");
        } else {
            assert!(a < a0 && a >= a0 / bound / 1.001, "α {a0} → {a}");
        }
    }
    let mut model = grid_model(Method::Mpg);
    let st = model.pretrain(steps, &mut |_, _| {}).unwrap();
    assert_eq!(st.prox_alpha, None, "off by default, and not reported");
    assert_eq!(model.prox_alpha(), Some(model.config.alpha));
}
