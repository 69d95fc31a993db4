//! Integration tests of the reward core on real env data: the grid world against the exact
//! LP oracle, Maze2D ranking, checkpoints, and every method end to end.

#![allow(clippy::unwrap_used)] // A test that fails should panic where it failed.

use std::time::Instant;

use mpg_envs::dataset::{Dataset, GenerateConfig, generate};
use mpg_envs::{EnvOptions, registry};
use mpg_reward::oracle::TabularProximity;
use mpg_reward::{Method, ProxHead, RewardConfig, RewardError, RewardModel, Scores};

fn demos(id: &str, n: usize, seed: u64) -> Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
}

fn random_rollouts(id: &str, n: usize, seed: u64) -> Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        expert: false,
        only_successful: false,
        stop_on_success: false,
        ..Default::default()
    };
    generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
}

fn pool_of(ids: &[&str], n: usize, seed: u64) -> Dataset {
    let mut pool = Dataset::default();
    for (k, id) in ids.iter().enumerate() {
        pool.extend(&demos(id, n, seed + 1000 * k as u64)).unwrap();
    }
    pool
}

fn score_all(model: &RewardModel, d: &Dataset) -> Scores {
    let mut s = Scores::new();
    let dones = vec![0.0; d.num_steps()];
    model
        .score(
            &d.observations,
            &d.actions,
            &d.next_observations,
            &dones,
            &mut s,
        )
        .unwrap();
    s
}

/// Probability that a random positive outranks a random negative (ties count half).
fn auc(pos: &[f32], neg: &[f32]) -> f64 {
    let mut wins = 0.0;
    for &p in pos {
        for &n in neg {
            wins += if p > n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (pos.len() * neg.len()) as f64
}

fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        for &k in &idx[i..=j] {
            r[k] = (i + j) as f64 / 2.0;
        }
        i = j + 1;
    }
    r
}

fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

const GRID: &str = "MPG-GridCorners-BottomLeft-v0";
const GRID_POOL: [&str; 3] = [
    "MPG-GridCorners-BottomRight-v0",
    "MPG-GridCorners-TopLeft-v0",
    "MPG-GridCorners-TopRight-v0",
];

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "training to convergence: run with --release"
)]
fn grid_discriminator_separates_tasks_on_held_out_demos() {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 10, 0);
    let pool = pool_of(&GRID_POOL, 50, 100);
    let config = RewardConfig {
        method: Method::DiscOnly,
        demo_len: 10,
        ..Default::default()
    };
    let mut model = RewardModel::new(config, &spec, &target, &pool, 1).unwrap();
    let t0 = Instant::now();
    let st = model.pretrain(1500, &mut |_, _| {}).unwrap();
    eprintln!(
        "grid disc: 1500 steps in {:.1}s, {st:?}",
        t0.elapsed().as_secs_f64()
    );
    let held_target = demos(GRID, 20, 50_000);
    let held_other = pool_of(&GRID_POOL, 20, 60_000);
    let pos = score_all(&model, &held_target).discriminator;
    let neg = score_all(&model, &held_other).discriminator;
    let correct =
        pos.iter().filter(|&&d| d > 0.5).count() + neg.iter().filter(|&&d| d <= 0.5).count();
    let acc = correct as f64 / (pos.len() + neg.len()) as f64;
    let a = auc(&pos, &neg);
    eprintln!("grid disc held-out accuracy {acc:.3}, AUC {a:.3}");
    assert!(acc >= 0.9, "accuracy {acc}");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "training to convergence: run with --release"
)]
fn grid_proximity_matches_the_lp_oracle() {
    // Measured (release, 2026-12): 0.76 with bounds scaling, 0.83 with the demos' z-scores,
    // 0.91 once the expert anchor has its slack (0.906–0.928 over model seeds 1–5): the exact
    // anchor pulled the cells next to the demos to ~0 and ranked them by noise. Later
    // 0.890–0.934 over seeds 1–6, then 0.914–0.940 with the batch split over two threads:
    // one seed's figure moves with rounding, so the test takes the median of three.
    let (rho, worst) = grid_lp_median(ProxHead::Sigmoid);
    assert!(rho >= 0.9, "median Spearman {rho}");
    assert!(
        worst <= 0.05,
        "median of the max p on expert states {worst}"
    );
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "training to convergence: run with --release"
)]
fn grid_clamped_proximity_matches_the_lp_oracle() {
    // Over seeds 1–6 (2026-12-17) most runs reach 0.94–0.95 and some stop at 0.88–0.90,
    // which of them depending on rounding: a gradient summed in another order moved seed 2
    // from 0.941 to 0.895.
    let (rho, worst) = grid_lp_median(ProxHead::Clamp);
    assert!(rho >= 0.9, "median Spearman {rho}");
    assert!(
        worst <= 0.05,
        "median of the max p on expert states {worst}"
    );
}

/// [`grid_lp_agreement`] over model seeds 1–3: the median of each figure.
fn grid_lp_median(head: ProxHead) -> (f64, f32) {
    let runs: Vec<(f64, f32)> = (1..=3).map(|seed| grid_lp_agreement(head, seed)).collect();
    eprintln!("grid prox {head:?}, seeds 1-3: {runs:?}");
    let mut rho: Vec<f64> = runs.iter().map(|r| r.0).collect();
    let mut worst: Vec<f32> = runs.iter().map(|r| r.1).collect();
    rho.sort_by(f64::total_cmp);
    worst.sort_by(f32::total_cmp);
    (rho[1], worst[1])
}

/// Train a proximity with `head` on the grid corners' random rollouts and rank it against
/// the exact LP over the same transitions: (Spearman ρ over cells, max p on expert states).
fn grid_lp_agreement(head: ProxHead, seed: u64) -> (f64, f32) {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 3, 0);
    let pool = pool_of(&GRID_POOL, 20, 100);
    let zeta = 0.05;
    let config = RewardConfig {
        method: Method::ProxOnly,
        zeta,
        prox_head: head,
        ..Default::default()
    };
    let mut model = RewardModel::new(config, &spec, &target, &pool, seed).unwrap();
    let random = random_rollouts(GRID, 60, 7);
    let dones = vec![0.0; random.num_steps()];
    model
        .observe(
            &random.observations,
            &random.actions,
            &random.next_observations,
            &dones,
        )
        .unwrap();
    let t0 = Instant::now();
    model.pretrain(200, &mut |_, _| {}).unwrap();
    let st = model.update(3000).unwrap();
    eprintln!("grid prox: {:.1}s, {st:?}", t0.elapsed().as_secs_f64());
    // The LP over the same transitions, on cells: heading only records the last move and
    // does not change where a move leads, so the exact proximity is a function of (x, y).
    // Expert cells are the target demos' cells.
    let cell = |o: &[f32]| [o[0], o[1]];
    let proj = |xs: &[f32]| -> Vec<f32> { xs.chunks_exact(3).flat_map(cell).collect() };
    let mut expert = proj(&target.observations);
    expert.extend(proj(&target.next_observations));
    let oracle = TabularProximity::from_transitions(
        2,
        &proj(&random.observations),
        &proj(&random.next_observations),
        &expert,
        zeta as f64,
    )
    .unwrap();
    // Learned p of a cell: the mean over the four headings.
    let mut obs = Vec::new();
    for c in oracle.states.chunks_exact(2) {
        for h in 0..4 {
            obs.extend([c[0], c[1], h as f32]);
        }
    }
    let p = model.proximity(&obs).unwrap();
    let learned: Vec<f64> = p
        .chunks_exact(4)
        .map(|q| q.iter().map(|&v| v as f64).sum::<f64>() / 4.0)
        .collect();
    let rho = spearman(&learned, &oracle.values);
    let on_expert = model.proximity(&target.observations).unwrap();
    let worst = on_expert.iter().copied().fold(0.0f32, f32::max);
    eprintln!(
        "grid prox: Spearman {rho:.3} over {} cells, max p on expert {worst:.4}",
        learned.len()
    );
    for (c, (l, o)) in oracle
        .states
        .chunks_exact(2)
        .zip(learned.iter().zip(&oracle.values))
    {
        eprintln!("  cell {c:?}: learned {l:.4} exact {o:.4}");
    }
    (rho, worst)
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "training to convergence: run with --release"
)]
fn maze_score_ranks_target_above_other_tasks() {
    // The paper's preset: 2 target demos + 200 × 3 pool.
    let per_task = 200;
    let steps = 1000;
    let id = "MPG-Maze2D-Red-v0";
    let others = [
        "MPG-Maze2D-Green-v0",
        "MPG-Maze2D-Blue-v0",
        "MPG-Maze2D-Yellow-v0",
    ];
    let spec = registry::spec(id, &EnvOptions::default()).unwrap();
    let t0 = Instant::now();
    let target = demos(id, 2, 0);
    let pool = pool_of(&others, per_task, 100);
    eprintln!(
        "maze data: {:.1}s, {} pool steps",
        t0.elapsed().as_secs_f64(),
        pool.num_steps()
    );
    let mut model = RewardModel::new(RewardConfig::default(), &spec, &target, &pool, 3).unwrap();
    let t0 = Instant::now();
    let st = model.pretrain(steps, &mut |_, _| {}).unwrap();
    eprintln!(
        "maze pretrain: {steps} steps in {:.1}s ({:.1} ms/step), {st:?}",
        t0.elapsed().as_secs_f64(),
        1e3 * t0.elapsed().as_secs_f64() / steps as f64
    );
    let held_target = demos(id, 5, 70_000);
    let held_other = pool_of(&others, 3, 80_000);
    let (p, n) = (
        score_all(&model, &held_target),
        score_all(&model, &held_other),
    );
    let a = auc(&p.reward, &n.reward);
    let ad = auc(&p.discriminator, &n.discriminator);
    eprintln!("maze AUC reward {a:.3}, discriminator {ad:.3}");
    assert!(a >= 0.9, "AUC {a}");

    // The map over the maze: walls NaN, p in [0, 1] elsewhere, and lower on the cells the
    // target demos cross than on those only the other tasks' demos reach (pretraining's
    // non-expert states).
    let maps = mpg_reward::oracle::maze_maps(&model).unwrap();
    let map = mpg_envs::maze::MazeMap::get();
    assert_eq!((maps.proximity.len(), maps.proximity[0].len()), (42, 42));
    let cells = |d: &Dataset| -> std::collections::HashSet<(i64, i64)> {
        d.observations
            .chunks_exact(12)
            .map(|o| mpg_envs::maze::cell_of([o[0], o[1]]))
            .collect()
    };
    let (on_target, on_pool) = (cells(&target), cells(&pool));
    let (mut t, mut o) = (Vec::new(), Vec::new());
    for r in 0..42 {
        for c in 0..42 {
            let p = maps.proximity[r][c];
            if map.is_wall(r as i64, c as i64) {
                assert!(p.is_nan() && maps.discriminator[r][c].is_nan());
                continue;
            }
            assert!((0.0..=1.0).contains(&p), "p({r}, {c}) = {p}");
            let cell = (r as i64, c as i64);
            if on_target.contains(&cell) {
                t.push(p);
            } else if on_pool.contains(&cell) {
                o.push(p);
            }
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    eprintln!(
        "maze map: mean p {:.3} on {} target-demo cells, {:.3} on {} pool-only cells",
        mean(&t),
        t.len(),
        mean(&o),
        o.len()
    );
    assert!(mean(&t) < mean(&o));
}

#[test]
fn checkpoints_round_trip_and_reject_damage() {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 3, 0);
    let pool = pool_of(&GRID_POOL, 5, 100);
    let config = RewardConfig {
        hidden: 32,
        lstm_hidden: 16,
        demo_len: 8,
        batch_size: 32,
        ..Default::default()
    };
    let mut model = RewardModel::new(config, &spec, &target, &pool, 4).unwrap();
    model.pretrain(5, &mut |_, _| {}).unwrap();
    let dir = tempfile::tempdir().unwrap();
    model.save(dir.path()).unwrap();
    // A second save replaces the first generation.
    model.update(1).unwrap();
    model.save(dir.path()).unwrap();
    let files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(files.iter().all(|f| !f.contains(".g0.")), "{files:?}");
    let back = RewardModel::load(dir.path()).unwrap();
    let random = random_rollouts(GRID, 5, 9);
    let (a, b) = (score_all(&model, &random), score_all(&back, &random));
    assert_eq!(a.reward, b.reward);
    assert_eq!(a.proximity, b.proximity);
    assert_eq!(back.config(), model.config());
    let maps = mpg_reward::oracle::grid_maps(&back).unwrap();
    assert_eq!((maps.proximity.len(), maps.discriminator[5].len()), (6, 6));
    assert!(
        maps.discriminator
            .iter()
            .flatten()
            .all(|d| (0.0..=1.0).contains(d))
    );

    // Wrong env for the checkpoint.
    let maze = registry::spec("MPG-Maze2D-Red-v0", &EnvOptions::default()).unwrap();
    let e = mpg_reward::checkpoint::load_for(dir.path(), &maze).unwrap_err();
    assert!(e.to_string().contains("MPG-Maze2D-Red-v0"), "{e}");

    // A truncated weights file is a clear error naming it.
    let w = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".safetensors"))
        .unwrap();
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let e = RewardModel::load(dir.path()).err().unwrap();
    assert!(matches!(e, RewardError::Checkpoint { .. }), "{e}");
    assert!(e.to_string().contains("truncated"), "{e}");
    // A missing manifest too.
    let e = RewardModel::load(&dir.path().join("nowhere"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("checkpoint.json"), "{e}");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "trains a discriminator: run with --release"
)]
fn policy_negatives_on_the_target_train_the_target_output() {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 10, 0);
    let pool = pool_of(&GRID_POOL, 50, 100);
    let policy = random_rollouts(GRID, 40, 3);
    let dones = vec![0.0; policy.num_steps()];
    let held_target = demos(GRID, 20, 50_000);
    // d(τ_target, ·) on the policy's own rows, and on held-out target demos.
    let train = |on: bool| {
        let config = RewardConfig {
            method: Method::DiscOnly,
            demo_len: 10,
            policy_negatives_on_target: on,
            ..Default::default()
        };
        let mut model = RewardModel::new(config, &spec, &target, &pool, 1).unwrap();
        model.pretrain(200, &mut |_, _| {}).unwrap();
        model
            .observe(
                &policy.observations,
                &policy.actions,
                &policy.next_observations,
                &dones,
            )
            .unwrap();
        model.update(200).unwrap();
        let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        (
            mean(&score_all(&model, &policy).discriminator),
            mean(&score_all(&model, &held_target).discriminator),
        )
    };
    let (off, off_expert) = train(false);
    let (on, on_expert) = train(true);
    eprintln!(
        "d on policy rows: {off:.3} (any task) vs {on:.3} (target); on expert: {off_expert:.3} vs {on_expert:.3}"
    );
    assert!(
        on < off,
        "target-conditioned policy negatives: {on} vs {off}"
    );
    // What it learns is the policy, not "everything is a negative".
    assert!(on_expert > 0.5, "held-out target demos at {on_expert}");
}

#[test]
fn every_method_trains_and_scores() {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 3, 0);
    let pool = pool_of(&GRID_POOL, 5, 100);
    let random = random_rollouts(GRID, 4, 3);
    let dones = vec![0.0; random.num_steps()];
    for m in Method::ALL {
        let config = RewardConfig {
            method: m,
            hidden: 32,
            lstm_hidden: 16,
            demo_len: 8,
            batch_size: 32,
            goalpro_ensemble: 2,
            ..Default::default()
        };
        let mut model = RewardModel::new(config, &spec, &target, &pool, 5).unwrap();
        let pre = model.pretrain(3, &mut |_, _| {}).unwrap();
        model
            .observe(
                &random.observations,
                &random.actions,
                &random.next_observations,
                &dones,
            )
            .unwrap();
        let up = model.update(2).unwrap();
        let s = score_all(&model, &random);
        assert!(s.reward.iter().all(|r| r.is_finite()), "{m}");
        match m {
            Method::Sqil => assert_eq!(pre.disc_steps + up.disc_steps + up.prox_steps, 0),
            Method::Dvd => {
                assert_eq!(pre.disc_steps, 3);
                assert_eq!(up.disc_steps, 0, "DVD is frozen after pretraining");
            }
            Method::GoalPro | Method::ProxOnly => assert!(up.prox_steps > 0, "{m}"),
            _ => assert!(up.disc_steps > 0, "{m}"),
        }
        if m.has_proximity() {
            assert!(up.prox_steps > 0, "{m}");
        }
        let dir = tempfile::tempdir().unwrap();
        model.save(dir.path()).unwrap();
        let back = RewardModel::load(dir.path()).unwrap();
        assert_eq!(score_all(&back, &random).reward, s.reward, "{m}");
    }
}

#[test]
fn pool_with_the_target_task_is_rejected() {
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 2, 0);
    let pool = demos(GRID, 2, 10);
    let e = RewardModel::new(RewardConfig::default(), &spec, &target, &pool, 0)
        .err()
        .unwrap();
    assert!(matches!(e, RewardError::Data(_)), "{e}");
    let maze = registry::spec("MPG-Maze2D-Red-v0", &EnvOptions::default()).unwrap();
    let e = RewardModel::new(
        RewardConfig::default(),
        &maze,
        &target,
        &Dataset::default(),
        0,
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("lengths"), "{e}");
}

#[test]
#[cfg(unix)] // Inode numbers show the link.
fn later_checkpoints_link_the_unchanged_demos() {
    use std::os::unix::fs::MetadataExt;
    let spec = registry::spec(GRID, &EnvOptions::default()).unwrap();
    let target = demos(GRID, 2, 0);
    let pool = pool_of(&GRID_POOL, 3, 100);
    let mut model = RewardModel::new(RewardConfig::default(), &spec, &target, &pool, 0).unwrap();
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    model.save(a.path()).unwrap();
    model.pretrain(2, &mut |_, _| {}).unwrap();
    model.save(b.path()).unwrap();
    let ino = |d: &std::path::Path, f: &str| std::fs::metadata(d.join(f)).unwrap().ino();
    // The pool and target files are the same inodes: linked, not rewritten.
    for f in ["pool.g0.npz", "pool.g0.json", "target.g0.npz"] {
        assert_eq!(ino(a.path(), f), ino(b.path(), f), "{f}");
    }
    // Deleting the first checkpoint leaves the second whole and loadable, with the new
    // weights.
    drop(a);
    let loaded = RewardModel::load(b.path()).unwrap();
    let held = demos(GRID, 3, 9);
    let (s1, s2) = (score_all(&model, &held), score_all(&loaded, &held));
    assert_eq!(s1.reward, s2.reward);
    // A source file replaced since (another inode, other bytes) is not linked: written anew.
    let p = b.path().join("pool.g0.npz");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    model.save(c.path()).unwrap();
    assert_ne!(ino(b.path(), "pool.g0.npz"), ino(c.path(), "pool.g0.npz"));
    RewardModel::load(c.path()).unwrap();
}
