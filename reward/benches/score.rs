//! Batched scoring throughput of the MPG reward (fast path) and, for comparison, the
//! reference forward on the training passes' layers; plus one training step of each network.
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
            g.bench_with_input(BenchmarkId::new("reference", n), &n, |b, _| {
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

/// One thread's share of a discriminator step's demo encoder at the paper's sizes (4 of
/// the 8 demos, 50 steps, 2 layers of 128, DoorLock's 46-wide (s, a) rows): forward and
/// backward on one core, which the two-thread disc step hides behind the other half.
fn lstm(c: &mut Criterion) {
    use mpg_nn::{LstmShape, LstmTape, lstm_backward, lstm_forward};
    let shape = LstmShape {
        input: 46,
        hidden: 128,
        layers: 2,
    };
    let (b, t) = (4usize, 50usize);
    let mut x = 0.25f32;
    let mut next = move || {
        // A fixed pseudo-random sequence: the values' size, not their order, matters here.
        x = (x * 3.7 + 0.1).fract();
        x - 0.5
    };
    let params: Vec<Vec<f32>> = (0..shape.layers)
        .flat_map(|l| {
            let inp = if l == 0 { shape.input } else { shape.hidden };
            [inp * 512, 128 * 512, 512]
        })
        .map(|n| (0..n).map(|_| 0.2 * next()).collect())
        .collect();
    let seqs: Vec<f32> = (0..b * t * shape.input).map(|_| 2.0 * next()).collect();
    let d_final: Vec<f32> = (0..b * 128).map(|_| 0.1 * next()).collect();
    let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
    let mut tape = LstmTape::default();
    let mut g = c.benchmark_group("lstm_one_thread");
    g.bench_function("fwd_bwd_4x50_h128_l2", |bench| {
        bench.iter(|| {
            lstm_forward(&shape, &params, &seqs, b, t, &mut tape).expect("forward");
            lstm_backward(&shape, &params, &mut tape, &d_final, &mut grads).expect("backward");
        })
    });
    g.finish();
}

criterion_group!(benches, scoring, training, lstm);
criterion_main!(benches);
