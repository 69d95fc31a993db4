//! Transformer-BC's tests: shapes, the whole loss's gradient against finite differences, a
//! task only the conditioning can solve, the config, saving, determinism.

use rand::{RngExt, SeedableRng};

use super::*;
use crate::conditioned::Step;
use crate::config::{EVAL_SEED, SuccessCriterion};
use crate::eval::Evaluator;
use crate::test_grid::{CORNERS, demos};
use mpg_envs::{Policy, registry};

fn small() -> TransformerBcConfig {
    TransformerBcConfig {
        pool_steps: 40,
        finetune_steps: 20,
        batch_size: 16,
        d_model: 8,
        heads: 2,
        blocks: 2,
        ff: 16,
        demo_len: 6,
        hidden: vec![16],
        ..Default::default()
    }
}

/// A grid target with a pool of two other corners.
fn grid_data() -> (EnvSpec, Dataset, Dataset) {
    let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
    let mut pool = demos(CORNERS[3], 4, 100);
    pool.extend(&demos(CORNERS[2], 4, 200)).unwrap();
    (spec, demos(CORNERS[0], 3, 0), pool)
}

fn random_policy(
    spec: &EnvSpec,
    c: &TransformerBcConfig,
    seed: u64,
) -> Conditioned<TransformerEncoder> {
    let od = spec.obs_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let stats = (vec![0.0; od], vec![1.0; od]);
    let mut p = Conditioned::new(spec, |inp| c.encoder(inp), &c.hidden, stats, &mut rng).unwrap();
    // Away from the initialisation's symmetries (unit norms, zero biases) so that every
    // buffer's gradient is exercised.
    for b in &mut p.params {
        for v in b.iter_mut() {
            *v += rng.random_range(-0.2f32..0.2);
        }
    }
    p
}

#[test]
fn shapes() {
    let spec = registry::spec("MPG-Maze2D-v0", &EnvOptions::default()).unwrap();
    let c = small();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let enc = c.encoder(od + ad);
    let params = enc.init(&mut ChaCha8Rng::seed_from_u64(0));
    assert_eq!(params.len(), 3 + 12 * c.blocks + 2);
    assert_eq!(params[POS].len(), c.demo_len * c.d_model);
    assert_eq!(params[FIRST_BLOCK + 2].len(), c.d_model * 3 * c.d_model);
    let rows: Vec<f32> = (0..c.demo_len * (od + ad))
        .map(|i| (i as f32 * 0.37).sin())
        .collect();
    let mut tape = TransformerTape::default();
    let e = enc.forward(&params, &rows, c.demo_len, &mut tape).unwrap();
    assert_eq!(e.len(), c.d_model);
    assert!(e.iter().all(|v| v.is_finite()));
    // Another sequence length than the positional table's, or a short demo, is an error.
    assert!(
        enc.forward(&params, &rows, c.demo_len - 1, &mut tape)
            .is_err()
    );
    assert!(
        enc.forward(&params, &rows[1..], c.demo_len, &mut tape)
            .is_err()
    );
    let mut p = random_policy(&spec, &c, 1);
    let mut a = vec![0.0; ad];
    p.act(&vec![0.5; od], &mut a).unwrap();
    let Space::Box { low, high } = &spec.action_space else {
        panic!("Maze2D acts in a box")
    };
    for j in 0..ad {
        assert!(a[j] >= low[j] && a[j] <= high[j], "{a:?}");
    }
    assert!(p.act(&vec![0.5; od - 1], &mut a).is_err());
}

/// The hand-written backward of the whole loss (policy, embedding, every encoder block) is
/// its derivative: along a random direction within each buffer, the analytic directional
/// derivative matches central differences.
#[test]
fn the_whole_loss_gradient_matches_finite_differences() {
    let spec = registry::spec("MPG-Maze2D-v0", &EnvOptions::default()).unwrap();
    let c = small();
    let (od, ad, b) = (spec.obs_dim(), spec.act_dim(), 8);
    let p = random_policy(&spec, &c, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut noise =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let rows = noise(c.demo_len * (od + ad));
    let (obs, acts) = (noise(b * od), noise(b * ad));
    let loss_of = |p: &Conditioned<TransformerEncoder>| -> (f64, Vec<Vec<f32>>) {
        let mut s = Step::new(p, 1e-3);
        s.rows = rows.clone();
        s.obs = obs.clone();
        s.acts = acts.clone();
        let l = s.loss_grads(p, c.demo_len).unwrap();
        (l, s.grads)
    };
    let (_, grads) = loss_of(&p);
    let eps = 1e-3f32;
    for (i, g) in grads.iter().enumerate() {
        let u = noise(g.len());
        let analytic: f64 = g.iter().zip(&u).map(|(&a, &b)| a as f64 * b as f64).sum();
        let at = |s: f32| {
            let mut q = p.clone();
            q.params[i]
                .iter_mut()
                .zip(&u)
                .for_each(|(v, &d)| *v += s * d);
            loss_of(&q).0
        };
        let numeric = (at(eps) - at(-eps)) / (2.0 * eps as f64);
        let tol = 2e-2 * analytic.abs().max(numeric.abs()) + 2e-4;
        assert!(
            (analytic - numeric).abs() < tol,
            "buffer {i}: analytic {analytic} vs numeric {numeric}"
        );
        assert!(
            analytic.abs() > 1e-6,
            "buffer {i} gets no gradient: {analytic}"
        );
    }
}

fn success(id: &str, p: &mut TransformerBcPolicy) -> f64 {
    let mut ev = Evaluator::new(
        id,
        &EnvOptions::default(),
        20,
        EVAL_SEED,
        SuccessCriterion::Any,
        1,
    )
    .unwrap();
    ev.run_policy(p).unwrap().success_rate
}

/// The embedding carries the task: conditioned on a corner's demos, the policy goes to that
/// corner, and conditioned on another corner's it does not.
#[test]
fn the_demo_embedding_selects_the_task() {
    let spec = registry::spec(CORNERS[0], &EnvOptions::default()).unwrap();
    let mut pool = Dataset::default();
    for (k, id) in CORNERS[1..].iter().enumerate() {
        pool.extend(&demos(id, 20, 100 + 1000 * k as u64)).unwrap();
    }
    let target = demos(CORNERS[0], 3, 0);
    let config = TransformerBcConfig {
        pool_steps: 1500,
        finetune_steps: 0,
        hidden: vec![64, 64],
        d_model: 16,
        heads: 2,
        ff: 32,
        demo_len: 20,
        ..Default::default()
    };
    let (mut p, st) = train(&spec, &target, &pool, &config, 1).unwrap();
    assert!(st.pool.final_loss < st.pool.initial_loss, "{st:?}");
    let (right, top) = (demos(CORNERS[1], 3, 7), demos(CORNERS[2], 3, 8));
    p.condition_on(&right, config.demo_len).unwrap();
    let on_right = success(CORNERS[1], &mut p);
    let right_on_top = success(CORNERS[2], &mut p);
    p.condition_on(&top, config.demo_len).unwrap();
    let on_top = success(CORNERS[2], &mut p);
    assert!(on_right >= 0.8 && on_top >= 0.8, "{on_right} {on_top}");
    assert!(right_on_top <= 0.3, "{right_on_top}");
}

#[test]
fn the_config_round_trips_and_bad_values_are_errors() {
    let c = TransformerBcConfig::default();
    c.validate().unwrap();
    let json = serde_json::to_string(&c).unwrap();
    assert_eq!(
        serde_json::from_str::<TransformerBcConfig>(&json).unwrap(),
        c
    );
    let partial: TransformerBcConfig = serde_json::from_str(r#"{"blocks": 3}"#).unwrap();
    assert_eq!((partial.blocks, partial.d_model), (3, c.d_model));
    assert!(serde_json::from_str::<TransformerBcConfig>(r#"{"layers": 3}"#).is_err());
    let bad = |f: fn(&mut TransformerBcConfig), what: &str| {
        let mut c = TransformerBcConfig::default();
        f(&mut c);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    };
    bad(|c| c.heads = 3, "heads");
    bad(|c| c.heads = 0, "heads");
    bad(|c| c.blocks = 0, "blocks");
    bad(|c| c.d_model = 0, "d_model");
    bad(|c| c.demo_len = 0, "demo_len");
    bad(|c| c.lr = f64::NAN, "lr");
    bad(|c| c.hidden = vec![0], "hidden");
    let (spec, target, pool) = grid_data();
    let mut c = small();
    c.heads = 3;
    assert!(matches!(
        train(&spec, &target, &pool, &c, 0),
        Err(TrainError::Config(_))
    ));
    let family = mpg_envs::Family::GridCorners;
    let e = crate::run::RunConfig::from_json_over(family, r#"{"transformer_bc": {"heads": 5}}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("heads"), "{e}");
    let ok = crate::run::RunConfig::from_json_over(family, r#"{"transformer_bc": {"blocks": 1}}"#)
        .unwrap();
    assert_eq!(ok.transformer_bc.blocks, 1);
}

#[test]
fn a_family_without_a_pool_is_an_error() {
    let (spec, target, _) = grid_data();
    let err = train(&spec, &target, &Dataset::default(), &small(), 0);
    assert!(matches!(err, Err(TrainError::InvalidInput(_))));
}

/// Same seed, same bits; another seed, other weights.
#[test]
fn training_is_deterministic() {
    let (spec, target, pool) = grid_data();
    let c = small();
    let (a, sa) = train(&spec, &target, &pool, &c, 4).unwrap();
    let (b, sb) = train(&spec, &target, &pool, &c, 4).unwrap();
    let bits = |p: &TransformerBcPolicy| -> Vec<u32> {
        p.params()
            .iter()
            .flatten()
            .chain(p.embedding())
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(
        sa.finetune.final_loss.to_bits(),
        sb.finetune.final_loss.to_bits()
    );
    let (other, _) = train(&spec, &target, &pool, &c, 5).unwrap();
    assert_ne!(bits(&a), bits(&other));
}

/// A saved and reloaded policy is the same policy: the same actions, bit for bit.
#[test]
fn a_saved_policy_reloads_and_acts_identically() {
    let (spec, target, pool) = grid_data();
    let c = small();
    let (mut p, _) = train(&spec, &target, &pool, &c, 6).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("tbc");
    save(&p, &c, CORNERS[0], &EnvOptions::default(), &stem).unwrap();
    let (mut q, env, options) = load(&stem).unwrap();
    assert_eq!(
        (env.as_str(), &options),
        (CORNERS[0], &EnvOptions::default())
    );
    assert_eq!(p.params(), q.params());
    assert_eq!(p.embedding(), q.embedding());
    let od = spec.obs_dim();
    let (mut a, mut b) = (vec![0.0; 1], vec![0.0; 1]);
    for k in 0..20 {
        let obs: Vec<f32> = (0..od)
            .map(|j| ((k * od + j) as f32 * 0.61).sin())
            .collect();
        p.act(&obs, &mut a).unwrap();
        q.act(&obs, &mut b).unwrap();
        assert_eq!(a[0].to_bits(), b[0].to_bits());
    }
    assert_eq!(success(CORNERS[0], &mut p), success(CORNERS[0], &mut q));
    // A truncated weights file, or another format's metadata, is an error, not a policy.
    let w = stem.with_extension("safetensors");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    assert!(load(&stem).is_err());
    std::fs::write(&w, &bytes).unwrap();
    let m = stem.with_extension("json");
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(&m, text.replace(FORMAT, "other")).unwrap();
    assert!(load(&stem).is_err());
}
