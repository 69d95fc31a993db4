//! Batched scoring throughput of the MPG reward (fast path) and, for comparison, the candle
//! forward; plus one training step of each network.
//!
//! `cargo bench -p mpg-reward --bench score`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mpg_envs::dataset::{Dataset, GenerateConfig, generate};
use mpg_envs::{EnvOptions, registry};
use mpg_reward::{Method, RewardConfig, RewardModel, Scores};

fn demos(id: &str, n: usize, seed: u64) -> Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    generate(id, &EnvOptions::default(), &cfg, &|_| {}).expect("demos")
}

fn maze_model(method: Method) -> (RewardModel, Dataset) {
    let id = "MPG-Maze2D-Red-v0";
    let spec = registry::spec(id, &EnvOptions::default()).expect("spec");
    let target = demos(id, 2, 0);
    let mut pool = Dataset::default();
    for (k, c) in ["Green", "Blue", "Yellow"].iter().enumerate() {
        pool.extend(&demos(&format!("MPG-Maze2D-{c}-v0"), 10, 100 * k as u64))
            .expect("pool");
    }
    let config = RewardConfig {
        method,
        ..Default::default()
    };
    let model = RewardModel::new(config, &spec, &target, &pool, 0).expect("model");
    (model, pool)
}

fn batch(pool: &Dataset, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let (od, ad) = (pool.obs_dim, pool.act_dim);
    let (mut o, mut a, mut n2) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let j = (i * 7919) % pool.num_steps();
        o.extend_from_slice(&pool.observations[j * od..(j + 1) * od]);
        a.extend_from_slice(&pool.actions[j * ad..(j + 1) * ad]);
        n2.extend_from_slice(&pool.next_observations[j * od..(j + 1) * od]);
    }
    (o, a, n2, vec![0.0; n])
}

fn scoring(c: &mut Criterion) {
    let (model, pool) = maze_model(Method::Mpg);
    let mut g = c.benchmark_group("score_mpg_maze2d");
    for n in [1usize, 256, 4096, 16384] {
        let (o, a, n2, d) = batch(&pool, n);
        let mut s = Scores::new();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("fast", n), &n, |b, _| {
            b.iter(|| model.score(&o, &a, &n2, &d, &mut s).expect("score"))
        });
        if n == 4096 {
            g.bench_with_input(BenchmarkId::new("candle", n), &n, |b, _| {
                b.iter(|| model.score_reference(&o, &a, &n2).expect("score"))
            });
        }
    }
    g.finish();
}

fn training(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_maze2d");
    g.sample_size(10);
    let (mut model, pool) = maze_model(Method::DiscOnly);
    let (o, a, n2, d) = batch(&pool, 2000);
    model.observe(&o, &a, &n2, &d).expect("observe");
    g.bench_function("disc_step_b128_T50_K8", |b| {
        b.iter(|| model.update(1).expect("update"))
    });
    let (mut model, _) = maze_model(Method::ProxOnly);
    model.observe(&o, &a, &n2, &d).expect("observe");
    g.bench_function("prox_step_b128x4", |b| {
        b.iter(|| model.update(1).expect("update"))
    });
    g.finish();
}

criterion_group!(benches, scoring, training);
criterion_main!(benches);
