//! Construction: the networks, their training state and the SQIL index from an env spec and
//! the demos.

use std::collections::HashMap;

use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::state::{DiscTrain, Flat, GoalTrain, ProxTrain, Training};
use super::{FastNets, RewardModel};
use crate::config::{Method, ObsScaling, RewardConfig};
use crate::data::{Demos, InputEncoder, Ring};
use crate::error::Result;
use crate::losses;
use crate::nets::{DiscConfig, Discriminator, Proximity};
use crate::nn::{LstmConfig, ParamStore};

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
/// store's parameter order: discriminator, proximity, GoalPro's members.
struct Nets {
    store: ParamStore,
    disc: Option<Discriminator>,
    prox: Option<Proximity>,
    goal: Vec<Proximity>,
    /// Store variables of the discriminator, then of the discriminator and proximity.
    n_disc: usize,
    n_prox: usize,
}

impl Nets {
    fn init(config: &RewardConfig, enc: &InputEncoder, rng: &mut ChaCha8Rng) -> Result<Self> {
        let m = config.method;
        let mut store = ParamStore::default();
        let (h, od) = (config.hidden, enc.obs_dim);
        let disc = if m.has_discriminator() {
            let lstm = m.conditioned().then(|| LstmConfig {
                input: enc.sa_in(),
                hidden: config.lstm_hidden,
                layers: config.lstm_layers,
            });
            Some(Discriminator::init(
                &DiscConfig {
                    sa_in: enc.sa_in(),
                    hidden: h,
                    lstm,
                },
                &mut store,
                rng,
            )?)
        } else {
            None
        };
        let n_disc = store.vars().len();
        let prox = if m.has_proximity() {
            Some(Proximity::init(od, h, &mut store, "prox", rng)?.with_head(config.prox_head))
        } else {
            None
        };
        let n_prox = store.vars().len();
        let mut goal = Vec::new();
        if m == Method::GoalPro {
            for i in 0..config.goalpro_ensemble {
                goal.push(Proximity::init(
                    od,
                    h,
                    &mut store,
                    &format!("goal{i}"),
                    rng,
                )?);
            }
        }
        Ok(Nets {
            store,
            disc,
            prox,
            goal,
            n_disc,
            n_prox,
        })
    }

    /// The hand-written training state over the networks' variables.
    fn training(&self, config: &RewardConfig, enc: &InputEncoder) -> Result<Training> {
        let m = config.method;
        let (h, od) = (config.hidden, enc.obs_dim);
        let vars = self.store.vars();
        let (n_disc, n_prox) = (self.n_disc, self.n_prox);
        let disc = match &self.disc {
            Some(_) => Some(DiscTrain::new(
                losses::DiscShape {
                    sa_in: enc.sa_in(),
                    hidden: h,
                    lstm: m.conditioned().then_some(mpg_nn::LstmShape {
                        input: enc.sa_in(),
                        hidden: config.lstm_hidden,
                        layers: config.lstm_layers,
                    }),
                },
                vars[..n_disc].to_vec(),
                config.lr,
            )?),
            None => None,
        };
        let prox = self.prox.as_ref().map(|_| ProxTrain {
            flat: Flat::new(vars[n_disc..n_prox].to_vec(), config.lr),
            sizes: vec![od, h, h, 1],
            ws: losses::ProxScratch::default(),
            x: Vec::new(),
        });
        let per = if self.goal.is_empty() {
            0
        } else {
            (vars.len() - n_prox) / self.goal.len()
        };
        let goal = (0..self.goal.len())
            .map(|i| GoalTrain {
                flat: Flat::new(
                    vars[n_prox + i * per..n_prox + (i + 1) * per].to_vec(),
                    config.lr,
                ),
                sizes: vec![od, h, h, 1],
                tape: Default::default(),
                d: Vec::new(),
            })
            .collect();
        Ok(Training { disc, prox, goal })
    }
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
        let nets = Nets::init(&config, &enc, &mut rng)?;
        let training = nets.training(&config, &enc)?;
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
            store: nets.store,
            disc: nets.disc,
            prox: nets.prox,
            goal: nets.goal,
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
