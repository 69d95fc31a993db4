//! Env stepping: one env, and VecEnvs of several sizes (random actions, resets included).
#![allow(clippy::unwrap_used)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mpg_envs::{EnvOptions, Policy, RandomPolicy, VecEnv, VecEnvConfig, make};

fn actions(id: &str, rows: usize) -> Vec<f32> {
    let spec =
        mpg_envs::registry::spec(id, &EnvOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    let ad = spec.act_dim();
    let mut p = RandomPolicy::new(&spec);
    p.reset(0);
    let mut v = vec![0.0; rows * ad];
    for r in v.chunks_mut(ad) {
        p.act(&[], r).unwrap_or_else(|e| panic!("{e}"));
    }
    v
}

fn single(c: &mut Criterion) {
    let mut g = c.benchmark_group("single_env_step");
    // The cheap families, every FactorWorld target task and Block Stacking's target
    // (rapier3d physics).
    for id in [
        "MPG-Maze2D-v0",
        "MPG-GridCorners-BottomLeft-v0",
        "MPG-DrawerOpen-v0",
        "MPG-DoorLock-v0",
        "MPG-DoorUnlock-v0",
        "MPG-PlateSlideBack-v0",
        "MPG-DoorOpen-v0",
        "MPG-LeverPull-v0",
        "MPG-ButtonPressWall-v0",
        "MPG-BlockStacking-v0",
    ] {
        let bank = actions(id, 65_536);
        let mut env = make(id, &EnvOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        let ad = env.spec().act_dim();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        env.reset(Some(0), &mut obs)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut k = 0usize;
        g.throughput(Throughput::Elements(1));
        g.bench_function(id, |b| {
            b.iter(|| {
                k = (k + 1) % 65_536;
                let out = env
                    .step(&bank[k * ad..(k + 1) * ad], &mut obs)
                    .unwrap_or_else(|e| panic!("{e}"));
                if out.truncated || out.terminated {
                    env.reset(None, &mut obs).unwrap_or_else(|e| panic!("{e}"));
                }
            })
        });
    }
    g.finish();
}

fn vec(c: &mut Criterion) {
    let mut g = c.benchmark_group("vec_env_step");
    let id = "MPG-Maze2D-v0";
    for n in [16usize, 256, 1024] {
        let bank = actions(id, 65_536.max(4 * n));
        for threads in [1usize, 2] {
            let cfg = VecEnvConfig {
                num_threads: threads,
                serial: Some(threads == 1),
                ..Default::default()
            };
            let mut v =
                VecEnv::new(id, &EnvOptions::default(), n, cfg).unwrap_or_else(|e| panic!("{e}"));
            v.reset(Some(0)).unwrap_or_else(|e| panic!("{e}"));
            let batch = 2 * n;
            let windows = bank.len() / batch;
            let mut k = 0usize;
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(
                BenchmarkId::new(format!("{id}/threads={threads}"), n),
                &n,
                |b, _| {
                    b.iter(|| {
                        k = (k + 1) % windows;
                        v.step(&bank[k * batch..(k + 1) * batch])
                            .unwrap_or_else(|e| panic!("{e}"));
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, single, vec);
criterion_main!(benches);
