//! The learned rewards of `mpg-reward` behind [`RewardSource`]: the MPG reward and every
//! baseline reward ([`Method`]), plus [`TrainMethod`], the `--method` names of the trainer
//! (the reward methods and `bc`, BC alone without RL).
//!
//! Per iteration the trainer calls `observe` (policy transitions into the replay and
//! proximity buffers), `update` (d, then relabelling, then p) and `relabel` (rewards from
//! `R̃`); the adapter adds the paper's warm-up (appendix C: 2000 policy steps are collected
//! before the first reward update).

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::config::Absorbing;
use crate::diagnostics::{self, Probe, ProbeRows};
use crate::error::{Result, TrainError};
use crate::reward::{RewardSource, RewardStats, Transitions};
use mpg_envs::EnvSpec;
use mpg_envs::dataset::Dataset;
pub use mpg_reward::{Method, RewardConfig, RewardModel, Scores, Stats};

impl From<mpg_reward::RewardError> for TrainError {
    fn from(e: mpg_reward::RewardError) -> Self {
        TrainError::Reward(Box::new(e))
    }
}

/// What the trainer learns with: a reward method of `mpg-reward` under PPO, or BC alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrainMethod {
    /// PPO (with BC initialisation and the auxiliary BC loss) on a learned reward.
    Reward(Method),
    /// Behaviour cloning on the target demos, no RL.
    Bc,
    /// DemoConditioned-BC: a demo-conditioned policy pretrained on the pool, then fine-tuned.
    DemoCondBc,
    /// Transformer-BC: DemoConditioned-BC with a transformer over the demo's steps as the
    /// demo encoder.
    TransformerBc,
    /// PEMIRL: meta-IRL over the target's and the pool's envs with a context inferred from
    /// demos ([`crate::pemirl`]).
    Pemirl,
}

impl TrainMethod {
    /// Every method, in the paper's order (the reward methods, then the BC baselines).
    pub fn all() -> Vec<TrainMethod> {
        let mut v: Vec<TrainMethod> = Method::ALL.into_iter().map(TrainMethod::Reward).collect();
        v.push(TrainMethod::Bc);
        v.push(TrainMethod::DemoCondBc);
        v.push(TrainMethod::TransformerBc);
        v.push(TrainMethod::Pemirl);
        v
    }

    /// The canonical name (`mpg`, `gail`, ..., `bc`, `democond-bc`, `transformer-bc`).
    pub fn name(self) -> &'static str {
        match self {
            TrainMethod::Reward(m) => m.name(),
            TrainMethod::Bc => "bc",
            TrainMethod::DemoCondBc => "democond-bc",
            TrainMethod::TransformerBc => "transformer-bc",
            TrainMethod::Pemirl => "pemirl",
        }
    }

    /// The reward method, for methods that learn a reward.
    pub fn reward_method(self) -> Option<Method> {
        match self {
            TrainMethod::Reward(m) => Some(m),
            _ => None,
        }
    }
}

impl fmt::Display for TrainMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TrainMethod {
    type Err = TrainError;

    /// Case-insensitive; `_` and `-` are interchangeable. The error lists every name.
    ///
    /// ```
    /// use mpg_train::learned::TrainMethod;
    /// assert_eq!("MT_AIRL".parse::<TrainMethod>().unwrap().name(), "mt-airl");
    /// let e = "mgp".parse::<TrainMethod>().unwrap_err().to_string();
    /// assert!(e.contains("unknown method `mgp`") && e.contains("no-multitask"));
    /// ```
    fn from_str(s: &str) -> Result<Self> {
        let norm = s.trim().to_ascii_lowercase().replace('_', "-");
        TrainMethod::all()
            .into_iter()
            .find(|m| m.name() == norm)
            .ok_or_else(|| {
                let names: Vec<&str> = TrainMethod::all().iter().map(|m| m.name()).collect();
                TrainError::Config(format!(
                    "unknown method `{s}`; expected one of {}",
                    names.join(", ")
                ))
            })
    }
}

/// How the adapter drives the reward model inside the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// Reward-network steps of pretraining on the demos alone, before any policy data (DVD
    /// trains only here; the paper gives it 200).
    pub pretrain_steps: usize,
    /// Policy transitions collected before the first online reward update (appendix C:
    /// 2000). Until then the pretrained reward labels the rollouts.
    pub warmup_steps: usize,
    /// Discriminator and proximity steps of each online update (one update per iteration).
    pub updates_per_iteration: usize,
    /// Proximity steps of each online update, when they differ from the discriminator's
    /// (`null`: `updates_per_iteration`). At a minibatch of 128, ten steps read a fraction of
    /// a rollout's states; the paper trains the proximity on the current policy's samples.
    pub prox_updates_per_iteration: Option<usize>,
    /// Held-out expert episodes of the target the reward is probed with at each evaluation
    /// (`crate::diagnostics`); 0 turns the probe off. Probing only reads the model.
    pub probe_episodes: usize,
    /// Pool transitions in the probe (evenly spaced over the pool).
    pub probe_pool_rows: usize,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            pretrain_steps: 200,
            warmup_steps: 2000,
            updates_per_iteration: 10,
            prox_updates_per_iteration: None,
            probe_episodes: 10,
            probe_pool_rows: 2048,
        }
    }
}

/// A [`RewardModel`] as the trainer's reward: `observe` → `update` → `relabel` with `R̃`.
pub struct LearnedReward {
    model: RewardModel,
    config: LoopConfig,
    name: String,
    observed: u64,
    updates: u64,
    scores: Scores,
    dones: Vec<f32>,
    pretrain: Option<Stats>,
    probe: Option<Probe>,
    probe_scores: Scores,
}

impl fmt::Debug for LearnedReward {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LearnedReward")
            .field("method", &self.name)
            .field("observed", &self.observed)
            .field("updates", &self.updates)
            .finish()
    }
}

impl LearnedReward {
    /// A fresh model for `spec` with the target demos and the multi-task pool (which must not
    /// contain the target task; empty for none). Not yet pretrained.
    pub fn new(
        reward: RewardConfig,
        config: LoopConfig,
        spec: &EnvSpec,
        target: &Dataset,
        pool: &Dataset,
        seed: u64,
    ) -> Result<Self> {
        let model = RewardModel::new(reward, spec, target, pool, seed)?;
        Ok(Self::from_model(model, config))
    }

    /// Wrap an existing model (e.g. one loaded from a checkpoint).
    pub fn from_model(model: RewardModel, config: LoopConfig) -> Self {
        LearnedReward {
            name: model.method().name().to_string(),
            model,
            config,
            observed: 0,
            updates: 0,
            scores: Scores::new(),
            dones: Vec::new(),
            pretrain: None,
            probe: None,
            probe_scores: Scores::new(),
        }
    }

    /// Probe the reward with `probe` at every [`RewardSource::diagnose`] (see
    /// [`crate::diagnostics`]).
    pub fn set_probe(&mut self, probe: Probe) {
        self.probe = Some(probe);
    }

    /// Pretrain on the demos alone (`config.pretrain_steps` steps); `progress(step, steps)`
    /// after every step.
    pub fn pretrain(&mut self, progress: &mut dyn FnMut(usize, usize)) -> Result<Stats> {
        let st = self.model.pretrain(self.config.pretrain_steps, progress)?;
        self.pretrain = Some(st.clone());
        Ok(st)
    }

    /// The pretraining stats, once it ran.
    pub fn pretrain_stats(&self) -> Option<&Stats> {
        self.pretrain.as_ref()
    }

    /// The reward model.
    pub fn model(&self) -> &RewardModel {
        &self.model
    }

    /// Policy transitions observed so far.
    pub fn observed(&self) -> u64 {
        self.observed
    }

    fn fill_dones(&mut self, batch: &Transitions<'_>) {
        self.dones.clear();
        self.dones
            .extend(batch.dones.iter().map(|&d| if d { 1.0 } else { 0.0 }));
    }
}

fn stats_json(st: &Stats) -> RewardStats {
    match serde_json::to_value(st) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => RewardStats::new(),
    }
}

/// Score `rows` with `model` into `out`; empty rows give empty scores.
fn score_rows<'a>(
    model: &RewardModel,
    rows: &ProbeRows,
    out: &'a mut Scores,
) -> Result<&'a Scores> {
    if rows.is_empty() {
        out.reward.clear();
        out.discriminator.clear();
        out.proximity.clear();
        out.proximity_next.clear();
        return Ok(out);
    }
    model.score(&rows.obs, &rows.actions, &rows.next_obs, &rows.dones, out)?;
    Ok(out)
}

/// Written beside the model's checkpoint: the adapter's own counters.
#[derive(Debug, Serialize, Deserialize)]
struct AdapterState {
    method: String,
    observed: u64,
    updates: u64,
    config: LoopConfig,
}

impl RewardSource for LearnedReward {
    fn name(&self) -> &str {
        &self.name
    }

    fn observe(&mut self, batch: &Transitions<'_>) -> Result<()> {
        batch.validate()?;
        self.fill_dones(batch);
        self.model
            .observe(batch.obs, batch.actions, batch.next_obs, &self.dones)?;
        self.observed += batch.len as u64;
        Ok(())
    }

    fn update(&mut self) -> Result<RewardStats> {
        if self.observed < self.config.warmup_steps as u64 {
            let mut m = RewardStats::new();
            m.insert("warmup".into(), true.into());
            m.insert("policy_transitions".into(), self.observed.into());
            return Ok(m);
        }
        let disc = self.config.updates_per_iteration;
        let prox = self.config.prox_updates_per_iteration.unwrap_or(disc);
        let st = self.model.update_steps(disc, prox, &|| false)?;
        self.updates += 1;
        let mut m = stats_json(&st);
        m.insert("warmup".into(), false.into());
        Ok(m)
    }

    fn relabel(&mut self, batch: &Transitions<'_>, out: &mut [f32]) -> Result<()> {
        batch.validate()?;
        if out.len() != batch.len {
            return Err(TrainError::InvalidInput(format!(
                "relabel: {} outputs for {} transitions",
                out.len(),
                batch.len
            )));
        }
        self.fill_dones(batch);
        self.model.score(
            batch.obs,
            batch.actions,
            batch.next_obs,
            &self.dones,
            &mut self.scores,
        )?;
        out.copy_from_slice(&self.scores.reward);
        Ok(())
    }

    fn diagnose(&mut self, batch: &Transitions<'_>) -> Result<RewardStats> {
        let mut m = RewardStats::new();
        let method = self.model.method();
        let c = self.model.config().clone();
        let put = |m: &mut RewardStats, k: &str, v: Option<f64>| {
            if let Some(v) = v.filter(|v| v.is_finite()) {
                m.insert(k.into(), v.into());
            }
        };
        // The proximity's distance reading: MPG's p grows away from the expert's states,
        // GoalPro's p (a discounted progress) shrinks, so one is read with its sign flipped.
        let distance_sign = if method.has_proximity() {
            Some(1.0)
        } else if method == Method::GoalPro {
            Some(-1.0)
        } else {
            None
        };
        let sc = &self.scores;
        let fresh = sc.len() == batch.len && batch.len > 0;
        if fresh && method.has_proximity() {
            let broken = sc
                .proximity
                .iter()
                .zip(&sc.proximity_next)
                .filter(|&(&p, &q)| p - q - c.zeta > 0.0)
                .count();
            put(
                &mut m,
                "prox_violation_share",
                Some(broken as f64 / sc.len() as f64),
            );
        }
        // The reward's two components over this rollout, so that curves can show which
        // one moves: the shaping term λ·(p(s) − p(s')) and the discriminator's term (the
        // reward less the shaping: d, −ln(1 − d) or the logit, as the method reads d).
        let shaping: Option<Vec<f64>> = (fresh && method.has_proximity()).then(|| {
            (sc.proximity.iter().zip(&sc.proximity_next))
                .map(|(&p, &q)| (c.lambda * (p - q)) as f64)
                .collect()
        });
        if let Some(sh) = &shaping {
            put(&mut m, "shaping_mean", diagnostics::mean(sh));
        }
        if fresh && method.has_discriminator() {
            let d_term: Vec<f64> = (sc.reward.iter().enumerate())
                .map(|(i, &r)| r as f64 - shaping.as_ref().map_or(0.0, |s| s[i]))
                .collect();
            put(&mut m, "d_term_mean", diagnostics::mean(&d_term));
        }
        if fresh && matches!(method, Method::Mpg | Method::NoMultitask | Method::GailProx) {
            let shaping = shaping.unwrap_or_default();
            let d: Vec<f64> = sc.discriminator.iter().map(|&v| v as f64).collect();
            let ratio = match (diagnostics::std_dev(&shaping), diagnostics::std_dev(&d)) {
                (Some(a), Some(b)) if b > 0.0 => Some(a / b),
                _ => None,
            };
            put(&mut m, "shaping_std_ratio", ratio);
        }
        if fresh && let Some(sign) = distance_sign {
            let to_go =
                diagnostics::rollout_steps_to_success(batch.num_envs, batch.dones, batch.successes);
            let dist: Vec<f32> = sc.proximity.iter().map(|&p| sign * p).collect();
            let (x, y) = diagnostics::known_pairs(&dist, &to_go);
            put(&mut m, "prox_rank_policy", diagnostics::spearman(&x, &y));
        }
        let Some(probe) = &self.probe else {
            return Ok(m);
        };
        if fresh && let (Some(sign), Some(truth)) = (distance_sign, &probe.truth) {
            let od = batch.obs_dim;
            let to_go: Vec<Option<f64>> = batch.obs.chunks_exact(od).map(|o| truth(o)).collect();
            let dist: Vec<f32> = sc.proximity.iter().map(|&p| sign * p).collect();
            let (x, y) = diagnostics::known_pairs(&dist, &to_go);
            put(&mut m, "prox_rank_true", diagnostics::spearman(&x, &y));
        }
        if fresh
            && method.has_proximity()
            && let Some(opt) = &probe.optimum
        {
            let od = batch.obs_dim;
            let star: Vec<Option<f64>> = batch.obs.chunks_exact(od).map(|o| opt(o)).collect();
            put(
                &mut m,
                "prox_lp_mae",
                diagnostics::mean_abs_error(&sc.proximity, &star),
            );
        }
        let expert = score_rows(&self.model, &probe.expert, &mut self.probe_scores)?;
        if let Some(sign) = distance_sign {
            let dist: Vec<f32> = expert.proximity.iter().map(|&p| sign * p).collect();
            let (x, y) = diagnostics::known_pairs(&dist, &probe.expert_to_go);
            put(&mut m, "prox_rank_expert", diagnostics::spearman(&x, &y));
        }
        if method.has_discriminator() {
            let pos = expert.discriminator.clone();
            if fresh {
                put(
                    &mut m,
                    "disc_auc_policy",
                    diagnostics::auc(&pos, &self.scores.discriminator),
                );
            }
            if !probe.pool.is_empty() {
                let pool = score_rows(&self.model, &probe.pool, &mut self.probe_scores)?;
                put(
                    &mut m,
                    "disc_auc_pool",
                    diagnostics::auc(&pos, &pool.discriminator),
                );
            }
        }
        Ok(m)
    }

    fn absorbing_reward(&mut self, kind: Absorbing) -> Result<Option<f32>> {
        Ok(match kind {
            Absorbing::Zero => None,
            Absorbing::Expert => Some(self.model.stationary_demo_reward()?),
            Absorbing::ExpertBest => {
                let r = self.model.stationary_demo_rewards()?;
                let best = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                // `f32::max` drops NaN; a diverged reward must reach the trainer's check.
                Some(if r.iter().any(|v| v.is_nan()) {
                    f32::NAN
                } else {
                    best
                })
            }
        })
    }

    fn save(&self, dir: &Path) -> Result<()> {
        self.model.save(&dir.join("model"))?;
        let st = AdapterState {
            method: self.name.clone(),
            observed: self.observed,
            updates: self.updates,
            config: self.config.clone(),
        };
        let path = dir.join("adapter.json");
        let json =
            serde_json::to_vec_pretty(&st).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
        mpg_envs::dataset::write_atomic(&path, &json)?;
        Ok(())
    }

    fn load(&mut self, dir: &Path) -> Result<()> {
        let path = dir.join("adapter.json");
        let bytes = std::fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
        let st: AdapterState =
            serde_json::from_slice(&bytes).map_err(|e| TrainError::format(&path, e.to_string()))?;
        if st.method != self.name {
            return Err(TrainError::format(
                &path,
                format!(
                    "the checkpoint is of reward `{}`, not `{}`",
                    st.method, self.name
                ),
            ));
        }
        self.model = RewardModel::load(&dir.join("model"))?;
        self.observed = st.observed;
        self.updates = st.updates;
        Ok(())
    }
}

/// The reward of the `bc` method, which runs no RL: the trainer runs it with a budget of
/// zero env steps, so it is never asked for a reward, and says so if it is.
#[derive(Debug, Clone, Default)]
pub struct NoRl;

impl NoRl {
    fn refuse() -> TrainError {
        TrainError::Config("method `bc` trains no RL policy; its budget must be 0 env steps".into())
    }
}

impl RewardSource for NoRl {
    fn name(&self) -> &str {
        "bc"
    }
    fn observe(&mut self, _batch: &Transitions<'_>) -> Result<()> {
        Err(Self::refuse())
    }
    fn update(&mut self) -> Result<RewardStats> {
        Err(Self::refuse())
    }
    fn relabel(&mut self, _batch: &Transitions<'_>, _out: &mut [f32]) -> Result<()> {
        Err(Self::refuse())
    }
    fn save(&self, _dir: &Path) -> Result<()> {
        Ok(())
    }
    fn load(&mut self, _dir: &Path) -> Result<()> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpg_envs::{EnvOptions, dataset, registry};

    fn demos(id: &str, n: usize, seed: u64) -> Dataset {
        let cfg = dataset::GenerateConfig {
            episodes: n,
            seed,
            ..Default::default()
        };
        dataset::generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
    }

    #[test]
    fn method_names_parse_and_errors_list_every_name() {
        for m in TrainMethod::all() {
            assert_eq!(m.name().parse::<TrainMethod>().unwrap(), m);
        }
        assert_eq!(
            "Disc_Only".parse::<TrainMethod>().unwrap(),
            TrainMethod::Reward(Method::DiscOnly)
        );
        let e = "ppo".parse::<TrainMethod>().unwrap_err();
        assert!(matches!(e, TrainError::Config(_)));
        let msg = e.to_string();
        for m in TrainMethod::all() {
            assert!(msg.contains(m.name()), "{msg}");
        }
    }

    /// The rewards the trainer gets are the model's `R̃`, not the env's.
    #[test]
    fn relabel_calls_the_model_not_the_env_reward() {
        let id = "MPG-GridCorners-BottomLeft-v0";
        let o = EnvOptions::default();
        let spec = registry::spec(id, &o).unwrap();
        let target = demos(id, 2, 0);
        let pool = demos("MPG-GridCorners-TopRight-v0", 4, 100);
        let rc = RewardConfig {
            hidden: 32,
            lstm_hidden: 16,
            demo_len: 8,
            batch_size: 32,
            ..Default::default()
        };
        let lc = LoopConfig {
            pretrain_steps: 3,
            warmup_steps: 4,
            updates_per_iteration: 2,
            prox_updates_per_iteration: Some(3),
            ..Default::default()
        };
        let mut r = LearnedReward::new(rc, lc, &spec, &target, &pool, 0).unwrap();
        r.pretrain(&mut |_, _| {}).unwrap();
        // Two transitions; the env reward is a marker value the model cannot produce.
        let obs = [3.0, 3.0, 0.0, 2.0, 1.0, 2.0];
        let act = [1.0, 2.0];
        let next = [3.0, 2.0, 1.0, 1.0, 1.0, 2.0];
        let env_rewards = [1234.5, -999.0];
        let tr = Transitions {
            len: 2,
            obs_dim: 3,
            act_dim: 1,
            num_envs: 2,
            obs: &obs,
            actions: &act,
            next_obs: &next,
            dones: &[false, true],
            terminated: &[false, true],
            env_rewards: &env_rewards,
            successes: &[false, false],
        };
        r.observe(&tr).unwrap();
        let st = r.update().unwrap();
        assert_eq!(st["warmup"], true, "2 < 4 warm-up steps: no update yet");
        r.observe(&tr).unwrap();
        let st = r.update().unwrap();
        assert_eq!(st["warmup"], false);
        assert_eq!(st["disc_steps"], 2);
        assert_eq!(st["prox_steps"], 3);
        let mut out = [0.0f32; 2];
        r.relabel(&tr, &mut out).unwrap();
        let mut want = Scores::new();
        r.model()
            .score(&obs, &act, &next, &[0.0, 1.0], &mut want)
            .unwrap();
        assert_eq!(out.to_vec(), want.reward);
        assert!(out.iter().zip(&env_rewards).all(|(a, b)| a != b));

        // The absorbing state's reward: the mean or the best of the demos' stationary steps.
        let each = r.model().stationary_demo_rewards().unwrap();
        let mean = r.absorbing_reward(Absorbing::Expert).unwrap().unwrap();
        let best = r.absorbing_reward(Absorbing::ExpertBest).unwrap().unwrap();
        assert_eq!(best, each.iter().copied().fold(f32::NEG_INFINITY, f32::max));
        assert!(best > mean, "the demos' steps differ: {best} vs {mean}");
        assert_eq!(r.absorbing_reward(Absorbing::Zero).unwrap(), None);

        // A checkpoint restores the same reward.
        let dir = tempfile::tempdir().unwrap();
        r.save(dir.path()).unwrap();
        let mut r2 = LearnedReward::new(
            RewardConfig {
                hidden: 32,
                lstm_hidden: 16,
                demo_len: 8,
                batch_size: 32,
                ..Default::default()
            },
            LoopConfig::default(),
            &spec,
            &target,
            &pool,
            7,
        )
        .unwrap();
        r2.load(dir.path()).unwrap();
        let mut out2 = [0.0f32; 2];
        r2.relabel(&tr, &mut out2).unwrap();
        assert_eq!(out, out2);
        assert_eq!(r2.observed(), 4);
    }

    /// The probe reads the model against held-out truth and changes nothing it scores.
    #[test]
    fn diagnose_reports_the_probe_and_only_reads_the_model() {
        let id = "MPG-GridCorners-BottomLeft-v0";
        let spec = registry::spec(id, &EnvOptions::default()).unwrap();
        let target = demos(id, 3, 0);
        let pool = demos("MPG-GridCorners-TopRight-v0", 4, 100);
        let heldout = demos(id, 3, 5_000);
        let rc = RewardConfig {
            hidden: 32,
            lstm_hidden: 16,
            demo_len: 8,
            batch_size: 32,
            ..Default::default()
        };
        let lc = LoopConfig {
            pretrain_steps: 20,
            ..Default::default()
        };
        let mut r = LearnedReward::new(rc.clone(), lc.clone(), &spec, &target, &pool, 0).unwrap();
        r.pretrain(&mut |_, _| {}).unwrap();
        // The rollout: the held-out expert episodes laid out as one env.
        let n = heldout.num_steps();
        let dones: Vec<bool> = (0..n)
            .map(|i| heldout.terminals[i] || heldout.timeouts[i])
            .collect();
        let tr = Transitions {
            len: n,
            obs_dim: heldout.obs_dim,
            act_dim: heldout.act_dim,
            num_envs: 1,
            obs: &heldout.observations,
            actions: &heldout.actions,
            next_obs: &heldout.next_observations,
            dones: &dones,
            terminated: &heldout.terminals,
            env_rewards: &heldout.rewards,
            successes: &heldout.successes,
        };
        let mut before = vec![0.0f32; n];
        r.relabel(&tr, &mut before).unwrap();
        let bare = r.diagnose(&tr).unwrap();
        assert!(bare.contains_key("prox_violation_share") && bare.contains_key("prox_rank_policy"));
        assert!(
            !bare.contains_key("disc_auc_pool"),
            "no probe, no probe figures: {bare:?}"
        );

        r.set_probe(Probe::new(&heldout, &pool, 64));
        let m = r.diagnose(&tr).unwrap();
        for k in ["disc_auc_pool", "disc_auc_policy"] {
            let v = m[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{k} = {v}");
        }
        // The rollout is the probe's own episodes: the policy-state ranking is the expert one.
        assert_eq!(m["prox_rank_expert"], m["prox_rank_policy"]);
        let rank = m["prox_rank_expert"].as_f64().unwrap();
        assert!((-1.0..=1.0).contains(&rank), "{rank}");
        let share = m["prox_violation_share"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&share), "{share}");
        assert!(m["shaping_std_ratio"].as_f64().unwrap() >= 0.0);
        // The two components add up to the reward the rollout was labelled with.
        let mean = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        let parts = m["d_term_mean"].as_f64().unwrap() + m["shaping_mean"].as_f64().unwrap();
        assert!(
            (parts - mean(&before)).abs() < 1e-5,
            "{parts} vs {}",
            mean(&before)
        );
        // Against the same rows as positives and negatives the AUC is exactly one half.
        assert_eq!(m["disc_auc_policy"].as_f64().unwrap(), 0.5);

        let mut after = vec![0.0f32; n];
        r.relabel(&tr, &mut after).unwrap();
        assert_eq!(before, after, "diagnose must not change the reward");

        // GAIL has no proximity: no proximity figures, the discriminator's still.
        let gail = RewardConfig {
            method: Method::Gail,
            ..rc
        };
        let mut g = LearnedReward::new(gail, lc, &spec, &target, &pool, 0).unwrap();
        g.pretrain(&mut |_, _| {}).unwrap();
        g.set_probe(Probe::new(&heldout, &pool, 64));
        g.relabel(&tr, &mut before).unwrap();
        let gm = g.diagnose(&tr).unwrap();
        assert!(gm.contains_key("disc_auc_pool"), "{gm:?}");
        let d_term = gm["d_term_mean"].as_f64().unwrap();
        assert!(
            (d_term - mean(&before)).abs() < 1e-5,
            "GAIL's reward is all d term"
        );
        assert!(
            !gm.keys()
                .any(|k| k.starts_with("prox_") || k.starts_with("shaping")),
            "{gm:?}"
        );
    }
}
