//! Construction: the networks, their training state and the SQIL index from an env spec and
//! the demos.

use std::collections::HashMap;

use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::state::{DiscTrain, Flat, GoalTrain, ProxTrain, Training};
use super::{FastNets, Nets, RewardModel};
use crate::config::{Method, ObsScaling, RewardConfig};
use crate::data::{Demos, InputEncoder, Ring};
use crate::error::Result;
use crate::losses;
use crate::params::Params;

pub(super) fn row_hash(bits: impl Iterator<Item = u32>) -> u64 {
    // FNV-1a: deterministic across runs and platforms, unlike std's RandomState.
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bits {
        for byte in b.to_le_bytes() {
            h ^= byte as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
    }
    h
}

pub(super) fn raw_bits<'a>(s: &'a [f32], a: &'a [f32]) -> impl Iterator<Item = u32> + 'a {
    s.iter().chain(a).map(|v| (v + 0.0).to_bits())
}

/// The networks of a method, initialised in the order that fixes their weights and the
/// buffers' order: discriminator, proximity, GoalPro's members.
pub(super) fn init_nets(
    config: &RewardConfig,
    enc: &InputEncoder,
    rng: &mut ChaCha8Rng,
) -> (Params, Nets) {
    let m = config.method;
    let mut params = Params::default();
    let (h, od) = (config.hidden, enc.obs_dim);
    let disc = m.has_discriminator().then(|| {
        let shape = losses::DiscShape {
            sa_in: enc.sa_in(),
            hidden: h,
            lstm: m.conditioned().then_some(mpg_nn::LstmShape {
                input: enc.sa_in(),
                hidden: config.lstm_hidden,
                layers: config.lstm_layers,
            }),
        };
        (shape, params.discriminator(&shape, rng))
    });
    let prox = m
        .has_proximity()
        .then(|| params.proximity(od, h, "prox", rng));
    let mut goal = Vec::new();
    if m == Method::GoalPro {
        for i in 0..config.goalpro_ensemble {
            goal.push(params.proximity(od, h, &format!("goal{i}"), rng));
        }
    }
    let nets = Nets {
        disc,
        prox,
        goal,
        prox_sizes: [od, h, h, 1],
    };
    (params, nets)
}

/// The hand-written training state over the networks' buffers.
fn training(params: &Params, nets: &Nets, config: &RewardConfig) -> Result<Training> {
    let sizes = nets.prox_sizes.to_vec();
    let disc = match &nets.disc {
        Some((shape, range)) => Some(DiscTrain::new(*shape, params, range.clone(), config.lr)?),
        None => None,
    };
    let prox = nets.prox.as_ref().map(|r| ProxTrain {
        flat: Flat::new(params, r.clone(), config.lr),
        alpha: config.alpha,
        sizes: sizes.clone(),
        ws: losses::ProxScratch::default(),
        x: Vec::new(),
    });
    let goal = nets
        .goal
        .iter()
        .map(|r| GoalTrain {
            flat: Flat::new(params, r.clone(), config.lr),
            sizes: sizes.clone(),
            tape: Default::default(),
            d: Vec::new(),
        })
        .collect();
    Ok(Training { disc, prox, goal })
}

/// SQIL's lookup of the target demos' raw (s, a) rows: by [`row_hash`], the row indices
/// into the returned rows.
fn sqil_index(target: &Dataset, enc: &InputEncoder) -> (HashMap<u64, Vec<usize>>, Vec<f32>) {
    let (mut index, mut rows) = (HashMap::new(), Vec::new());
    let (od, ad, w) = (enc.obs_dim, enc.act_dim, enc.obs_dim + enc.act_dim);
    for i in 0..target.num_steps() {
        let s = &target.observations[i * od..(i + 1) * od];
        let a = &target.actions[i * ad..(i + 1) * ad];
        index
            .entry(row_hash(raw_bits(s, a)))
            .or_insert_with(Vec::new)
            .push(rows.len() / w);
        rows.extend_from_slice(s);
        rows.extend_from_slice(a);
    }
    (index, rows)
}

impl RewardModel {
    /// A fresh model for the env `spec` with target-task demos `target` and the multi-task
    /// pool `pool` (which must not contain the target task; pass an empty dataset for none).
    ///
    /// The same arguments and `seed` give the same weights and the same training.
    pub fn new(
        config: RewardConfig,
        spec: &EnvSpec,
        target: &Dataset,
        pool: &Dataset,
        seed: u64,
    ) -> Result<Self> {
        config.validate()?;
        let m = config.method;
        let mut enc = InputEncoder::new(spec)?;
        if config.obs_norm == ObsScaling::Data {
            let od = enc.obs_dim;
            let pool_rows: &[f32] = if m.uses_pool() {
                &pool.observations
            } else {
                &[]
            };
            enc.fit_obs(
                target
                    .observations
                    .chunks_exact(od)
                    .chain(pool_rows.chunks_exact(od)),
                config.obs_std_floor,
            );
        }
        let demos = Demos::new(
            &enc,
            target,
            pool,
            m.uses_pool(),
            config.demo_len,
            config.goalpro_gamma,
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (params, nets) = init_nets(&config, &enc, &mut rng);
        let training = training(&params, &nets, &config)?;
        let (sqil_index, sqil_rows) = if m == Method::Sqil {
            sqil_index(target, &enc)
        } else {
            (HashMap::new(), Vec::new())
        };
        let (cap, od) = (config.buffer_capacity, enc.obs_dim);
        let mut model = RewardModel {
            policy_sa: Ring::new(enc.sa_in(), cap),
            non_expert: Ring::new(2 * od, cap),
            relabelled: Ring::new(od, cap),
            pending: Ring::new(2 * od + enc.act_dim, cap),
            config,
            spec: spec.clone(),
            seed,
            target: target.clone(),
            pool: pool.clone(),
            enc,
            demos,
            params,
            nets,
            training,
            rng,
            sqil_index,
            sqil_rows,
            fast: FastNets::default(),
            routed: None,
            updates: 0,
            saved_demos: Default::default(),
        };
        model.refresh_fast()?;
        Ok(model)
    }
}
