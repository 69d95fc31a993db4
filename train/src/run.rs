//! One complete run of a method on a target env, as `mpg train` does it: embedded defaults
//! per family ([`RunConfig::defaults_for`], data in `train/configs/`), the paper's data generated with the scripted
//! experts when missing ([`prepare_data`]), reward pretraining, training, evaluation and
//! result files ([`run`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::democond::{self, DemoCondConfig};
use crate::diagnostics::Probe;
use crate::error::{Result, TrainError};
use crate::eval::Evaluator;
use crate::learned::{LearnedReward, LoopConfig, NoRl, RewardConfig, Stats, TrainMethod};
use crate::pemirl::{self, PemirlConfig};
use crate::reward::RewardSource;
use crate::tensorboard;
use crate::trainer::{CurveRow, TrainResult, Trainer};
use crate::transformer_bc::{self, TransformerBcConfig};
use mpg_envs::dataset::{self, Dataset, GenerateConfig};
use mpg_envs::{EnvOptions, Family};

/// Seed offset between the datasets of a preset (the same as `mpg demos --preset`'s, so
/// the files of one are the files of the other).
pub const PRESET_SEED_STRIDE: u64 = 1_000_000;

/// Everything a run is configured by: the trainer, the reward and the loop between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// PPO, BC, evaluation, budget.
    pub train: TrainConfig,
    /// The reward networks and method (`reward.method` is set from `--method`).
    pub reward: RewardConfig,
    /// Reward pretraining, warm-up and updates per iteration.
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
    /// Env options of the target env (training and evaluation).
    pub options: EnvOptions,
    /// DemoConditioned-BC (`--method democond-bc`, and the policy start `start.from =
    /// "democond"`).
    pub democond: DemoCondConfig,
    /// Transformer-BC (`--method transformer-bc`).
    pub transformer_bc: TransformerBcConfig,
    /// PEMIRL (`--method pemirl`).
    pub pemirl: PemirlConfig,
    /// What the RL policy's BC initialisation (and auxiliary BC loss) learns from.
    pub start: PolicyStart,
    /// Which demos the run learns from: the family preset's unless a study varies them.
    pub data: DataConfig,
}

/// The demos a run learns from, as a selection of the family preset's ([`prepare_data_with`]).
/// The studies of `mpg study` vary them; `None` keeps the preset's.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Target demos (the preset's count when `None`). Episodes are seeded one by one, so
    /// the first N of a larger set are the N-demo set: counts are nested.
    pub target_demos: Option<usize>,
    /// Pool tasks, the first T of the family's pool order ([`dataset::pool_order`]): nested
    /// too, each larger pool adds tasks to the smaller ones (the preset's pool when `None`).
    pub pool_tasks: Option<usize>,
}

/// The most target demos a run may ask for: past it the data is no longer few-shot, and the
/// largest of the paper's studies uses 2000 (BC's oracle).
pub const MAX_TARGET_DEMOS: usize = 5000;

impl DataConfig {
    /// Checked against the bounds above and the family's pool.
    pub fn validate(&self, family: Family) -> Result<()> {
        if let Some(n) = self.target_demos
            && !(1..=MAX_TARGET_DEMOS).contains(&n)
        {
            return Err(TrainError::Config(format!(
                "data.target_demos must be 1 to {MAX_TARGET_DEMOS}, not {n}"
            )));
        }
        if let Some(t) = self.pool_tasks {
            let most = dataset::pool_order(family)?.len();
            if !(1..=most).contains(&t) {
                return Err(TrainError::Config(format!(
                    "data.pool_tasks must be 1 to {most} for {} (`--method no-multitask` \
                     trains without the pool), not {t}",
                    family.preset_name()
                )));
            }
        }
        Ok(())
    }
}

/// The data the RL policy is cloned from before RL and held to by the auxiliary BC loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyStart {
    /// Where the RL methods start (`--method bc`, which runs no RL, always clones the target
    /// demos alone). `demos`: the target demos (the paper's BC initialisation); `democond`: the target
    /// demos plus the successful episodes of a DemoConditioned-BC policy trained on the pool
    /// and the target demos (`democond` settings) — RL then starts from, and is held near,
    /// the stronger behaviour model. The reward learns from the target demos either way.
    pub from: StartFrom,
    /// DemoConditioned-BC episodes to keep (successful ones; at most 3 attempts each).
    pub episodes: usize,
}

impl Default for PolicyStart {
    fn default() -> Self {
        PolicyStart {
            from: StartFrom::Demos,
            episodes: 100,
        }
    }
}

/// See [`PolicyStart::from`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartFrom {
    /// The target demos alone.
    Demos,
    /// The target demos and DemoConditioned-BC's successful episodes.
    Democond,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig::defaults_for(Family::FactorWorld)
    }
}

impl RunConfig {
    /// The embedded defaults of a family: `train/configs/<family>.json` over the `Default`s
    /// of the parts (embedded with `include_str!`). Why each value is what it is, with the runs
    /// that decided it: `docs/RESULTS.md`, "Why the defaults are what they are".
    pub fn defaults_for(family: Family) -> RunConfig {
        // The files are part of the build and parsed by the tests, so a failure here is a
        // broken build, not bad input.
        parse_overlay(&RunConfig::base(), family_overlay(family)).unwrap_or_else(|e| {
            panic!(
                "train/configs/{}.json does not parse: {e}",
                family.preset_name()
            )
        })
    }

    /// The `Default` of every part: what the family files overlay.
    fn base() -> RunConfig {
        RunConfig {
            train: TrainConfig::default(),
            reward: RewardConfig::default(),
            loop_: LoopConfig::default(),
            options: EnvOptions::default(),
            democond: DemoCondConfig::default(),
            transformer_bc: TransformerBcConfig::default(),
            pemirl: PemirlConfig::default(),
            start: PolicyStart::default(),
            data: DataConfig::default(),
        }
    }

    /// The defaults of `family` overlaid with a JSON document (any subset of the fields;
    /// unknown fields are an error), validated.
    pub fn from_json_over(family: Family, json: &str) -> Result<RunConfig> {
        let mut base = serde_json::to_value(RunConfig::defaults_for(family))
            .map_err(|e| TrainError::Config(e.to_string()))?;
        if !json.trim().is_empty() {
            let over: serde_json::Value =
                serde_json::from_str(json).map_err(|e| TrainError::Config(e.to_string()))?;
            merge_json(&mut base, over);
        }
        let c: RunConfig =
            serde_json::from_value(base).map_err(|e| TrainError::Config(e.to_string()))?;
        c.train.validate()?;
        c.reward
            .validate()
            .map_err(|e| TrainError::Config(e.to_string()))?;
        c.data.validate(family)?;
        c.transformer_bc.validate()?;
        c.pemirl.validate()?;
        Ok(c)
    }
}

/// A family's defaults as data: a JSON overlay on [`RunConfig`]'s base (the `Default`s of
/// its parts) holding only what the family changes. The files hold no comments (JSON has
/// none, and a comment key would be an unknown field); their reasons are in
/// `docs/RESULTS.md`, "Why the defaults are what they are".
fn family_overlay(family: Family) -> &'static str {
    match family {
        Family::Maze2D => include_str!("../configs/maze2d.json"),
        Family::GridCorners => include_str!("../configs/grid.json"),
        Family::FactorWorld => include_str!("../configs/factorworld.json"),
        Family::BlockStacking => include_str!("../configs/blockstacking.json"),
    }
}

/// [`RunConfig`]'s fields, every one required. The family files parse through this rather
/// than through `RunConfig`'s own `Deserialize`, which fills a missing field from
/// `RunConfig::default()`, that is from these files.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Complete {
    train: TrainConfig,
    reward: RewardConfig,
    #[serde(rename = "loop")]
    loop_: LoopConfig,
    options: EnvOptions,
    democond: DemoCondConfig,
    transformer_bc: TransformerBcConfig,
    pemirl: PemirlConfig,
    start: PolicyStart,
    data: DataConfig,
}

/// `base` overlaid with the JSON document `json` (unknown fields are an error).
fn parse_overlay(base: &RunConfig, json: &str) -> serde_json::Result<RunConfig> {
    let mut v = serde_json::to_value(base)?;
    merge_json(&mut v, serde_json::from_str(json)?);
    let c: Complete = serde_json::from_value(v)?;
    Ok(RunConfig {
        train: c.train,
        reward: c.reward,
        loop_: c.loop_,
        options: c.options,
        democond: c.democond,
        transformer_bc: c.transformer_bc,
        pemirl: c.pemirl,
        start: c.start,
        data: c.data,
    })
}

/// Deep merge of JSON objects, the rule of every config overlay: keys of `over` replace
/// `base`'s, objects merge key by key, any other value replaces the whole slot.
///
/// ```
/// let mut b = serde_json::json!({"train": {"seed": 1, "num_envs": 8}, "method": "mpg"});
/// mpg_train::run::merge_json(&mut b, serde_json::json!({"train": {"seed": 2}}));
/// assert_eq!(b, serde_json::json!({"train": {"seed": 2, "num_envs": 8}, "method": "mpg"}));
/// ```
pub fn merge_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// The data of one target env: its demos and the multi-task pool, with where they live.
#[derive(Debug, Clone)]
pub struct RunData {
    /// Target-task demos.
    pub target: Dataset,
    /// Multi-task pool (every pool task of the family preset but the target).
    pub pool: Dataset,
    /// Stem of the target file.
    pub target_stem: PathBuf,
    /// Stems of the pool files.
    pub pool_stems: Vec<PathBuf>,
    /// Datasets generated by this call (the rest were loaded).
    pub generated: Vec<String>,
}

/// Progress of data preparation: `(dataset id, episodes kept, episodes wanted)`.
pub type DataProgress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// Load the target demos and the pool for `env_id` from `dir`, generating any missing file
/// with the scripted experts first. Counts and seeds are the family preset's (`suite.md`),
/// the same files `mpg demos --preset <family> --out DIR` writes.
pub fn prepare_data(dir: &Path, env_id: &str, progress: DataProgress<'_>) -> Result<RunData> {
    prepare_data_with(dir, env_id, &DataConfig::default(), progress)
}

/// [`prepare_data`] with another selection of the preset's demos (a study's): `select`'s
/// target count (its own file, `<id>.target<N>`, beside the preset's) and its pool of T.
/// Every file keeps its seed by position in the family's preset, so runs that differ in the
/// selection share the files they have in common.
pub fn prepare_data_with(
    dir: &Path,
    env_id: &str,
    select: &DataConfig,
    progress: DataProgress<'_>,
) -> Result<RunData> {
    let entry = mpg_envs::registry::lookup(env_id)?;
    let id = entry.id;
    select.validate(entry.family)?;
    let preset = dataset::preset(entry.family.preset_name())?;
    let full = dataset::full_preset(entry.family)?;
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    // Seeds follow the preset's order, so files agree with `mpg demos --preset`.
    let mut jobs: Vec<(String, usize, u64, String)> = Vec::new();
    let mut k = 0u64;
    let target_pos = preset.targets.iter().position(|(t, _)| t == id);
    let target_role = |preset_n: usize| match select.target_demos {
        Some(n) if n != preset_n => (n, format!("target{n}")),
        _ => (preset_n, "target".to_string()),
    };
    for (i, (t, n)) in preset.targets.iter().enumerate() {
        if Some(i) == target_pos {
            let (n, role) = target_role(*n);
            jobs.push((t.clone(), n, k * PRESET_SEED_STRIDE, role));
        }
        k += 1;
    }
    if target_pos.is_none() {
        // Not one of the preset's targets (an alias such as MPG-Maze2D-v0, or a pool task
        // used as a target): the family's first target count, seeds after the preset's.
        let (n, role) = target_role(preset.targets.first().map(|t| t.1).unwrap_or(10));
        let seed = (preset.targets.len() + preset.pool.len()) as u64 * PRESET_SEED_STRIDE;
        jobs.push((id.to_string(), n, seed, role));
    }
    let chosen: Vec<String> = match select.pool_tasks {
        None => preset.pool.iter().map(|p| p.0.clone()).collect(),
        Some(t) => {
            let order: Vec<String> = dataset::pool_order(entry.family)?
                .into_iter()
                .filter(|p| p != id)
                .collect();
            if order.len() < t {
                return Err(TrainError::Config(format!(
                    "data.pool_tasks: {id}'s family has {} pool tasks besides it, not {t}",
                    order.len()
                )));
            }
            order[..t].to_vec()
        }
    };
    for (p, n) in &full.pool {
        if p != id && chosen.contains(p) {
            jobs.push((p.clone(), *n, k * PRESET_SEED_STRIDE, "pool".to_string()));
        }
        k += 1;
    }
    // Demos are always of the default task (factors on), whatever options training uses.
    let gen_options = EnvOptions::default();
    let mut generated = Vec::new();
    let mut target = None;
    let mut target_stem = PathBuf::new();
    let mut pool: Option<Dataset> = None;
    let mut pool_stems = Vec::new();
    for (jid, n, seed, role) in jobs {
        let stem = dataset::preset_stem(dir, &jid, &role);
        let d = if dataset::paths(&stem).1.exists() {
            let d = dataset::load(&stem)?.0;
            if role != "pool" && select.target_demos.is_some() && d.num_episodes() != n {
                return Err(TrainError::InvalidInput(format!(
                    "{} holds {} episodes, not the {n} this run takes: another selection \
                     wrote it; give this run another --data directory",
                    stem.display(),
                    d.num_episodes()
                )));
            }
            d
        } else {
            let cfg = GenerateConfig {
                episodes: n,
                seed,
                ..Default::default()
            };
            let d = dataset::generate(&jid, &gen_options, &cfg, &|e| progress(&jid, e, n))?;
            let mut used = gen_options.clone();
            used.terminate_on_success = true;
            let spec = mpg_envs::registry::spec(&jid, &used)?;
            dataset::save(
                &d,
                &stem,
                &used,
                &format!("expert:{}", spec.expert),
                seed,
                true,
            )?;
            generated.push(jid.clone());
            d
        };
        if role != "pool" {
            target = Some(d);
            target_stem = stem;
        } else {
            match &mut pool {
                Some(p) => p.extend(&d)?,
                None => pool = Some(d),
            }
            pool_stems.push(stem);
        }
    }
    let target = target.ok_or_else(|| TrainError::InvalidInput("no target demos".into()))?;
    let pool = match pool {
        Some(p) => p,
        None => empty_like(&target),
    };
    Ok(RunData {
        target,
        pool,
        target_stem,
        pool_stems,
        generated,
    })
}

/// The data the reward is probed with ([`crate::diagnostics`]): held-out expert episodes
/// of `id` under the run's options, on seeds one slot past every preset file's and the
/// alias target's so that no demo shares an episode with them, and a sample of the pool.
fn probe_for(id: &str, config: &RunConfig, data: &RunData) -> Result<Probe> {
    let family = mpg_envs::registry::lookup(id)?.family;
    let preset = dataset::preset(family.preset_name())?;
    let seed = (preset.targets.len() + preset.pool.len() + 1) as u64 * PRESET_SEED_STRIDE;
    let cfg = GenerateConfig {
        episodes: config.loop_.probe_episodes,
        seed,
        ..Default::default()
    };
    // Whatever succeeds under the run's options: a probe short of episodes reports fewer
    // figures (none without successes) rather than failing a run that trains fine.
    let expert = dataset::generate_with(id, &config.options, &cfg, &|env| env.expert(), &|_| {})?;
    let probe = Probe::new(&expert, &data.pool, config.loop_.probe_pool_rows);
    Ok(match family {
        Family::Maze2D => {
            // Ground truth from the cells the target demos visit (relabelled states join the
            // expert set as training goes; the demos' cells are the part that never moves).
            let field = mpg_envs::maze::StateSetDistance::new(&data.target.observations);
            probe.with_truth(std::sync::Arc::new(move |o| field.cells(o).map(f64::from)))
        }
        Family::GridCorners => {
            // The exact optimum of Eq. 3 over the world's graph, from the cells the target
            // demos visit, at the reward's ζ: p*(s) = min(1, ζ · steps to them).
            let zeta = f64::from(config.reward.zeta);
            let mut cells: Vec<(i32, i32)> = (data.target.observations)
                .chunks_exact(data.target.obs_dim)
                .map(mpg_envs::grid::observed_cell)
                .collect();
            cells.sort_unstable();
            cells.dedup();
            let lp = std::sync::Arc::new(mpg_reward::oracle::grid_proximity(&cells, zeta)?);
            let at = move |o: &[f32]| {
                let (x, y) = mpg_envs::grid::observed_cell(o);
                let row = lp.get(usize::try_from(y - 1).ok()?)?;
                row.get(usize::try_from(x - 1).ok()?).copied()
            };
            let at = std::sync::Arc::new(at);
            let steps = at.clone();
            let probe = probe.with_optimum(at);
            if zeta > 0.0 {
                // In steps, the scale of Maze2D's truth (capped where p* reaches 1).
                probe.with_truth(std::sync::Arc::new(move |o| steps(o).map(|p| p / zeta)))
            } else {
                probe
            }
        }
        _ => probe,
    })
}

/// An empty dataset of the same widths (a family whose pool is only the target task).
fn empty_like(d: &Dataset) -> Dataset {
    Dataset {
        tasks: Vec::new(),
        obs_dim: d.obs_dim,
        act_dim: d.act_dim,
        observations: Vec::new(),
        next_observations: Vec::new(),
        actions: Vec::new(),
        rewards: Vec::new(),
        terminals: Vec::new(),
        timeouts: Vec::new(),
        successes: Vec::new(),
        task_ids: Vec::new(),
        episode_starts: Vec::new(),
        episode_lengths: Vec::new(),
        episode_seeds: Vec::new(),
    }
}

/// What [`run`] reports as it goes.
pub enum Event<'a> {
    /// Reward pretraining step `(step, steps)`.
    RewardPretrain(usize, usize),
    /// Reward pretraining finished.
    RewardPretrained(&'a Stats),
    /// The policy start `democond` began: DemoConditioned-BC trains, then its episodes are
    /// rolled out (no RL steps yet, and the longest quiet stretch of such a run).
    PolicyStart,
    /// The policy start is ready: the successful DemoConditioned-BC episodes kept.
    PolicyStarted(usize),
    /// One PPO iteration finished.
    Iteration(&'a CurveRow),
}

/// The outcome of [`run`]: the trainer's result plus the reward side and the files.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// The trainer's result (method, env, seed, success rate, env steps, wall clock, config).
    #[serde(flatten)]
    pub train: TrainResult,
    /// The whole configuration.
    pub run_config: RunConfig,
    /// Reward pretraining stats (learned-reward methods).
    pub reward_pretrain: Option<Stats>,
    /// Seconds of reward pretraining.
    pub reward_pretrain_s: f64,
    /// Seconds from the start of [`run`] to the end (pretraining included).
    pub total_s: f64,
    /// Whether the run continued from a checkpoint.
    pub resumed: bool,
    /// Target demos: episodes and steps.
    pub target_demos: (usize, usize),
    /// Pool: tasks and episodes.
    pub pool: (usize, usize),
    /// With the policy start `democond`: its episodes added to the BC data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_episodes: Option<usize>,
}

/// Train `method` on `env_id` with `data` into `out` (checkpoints, curve, result.json, the
/// TensorBoard events in `tb/`), resuming from `out`'s checkpoint when `resume` is set and there is one.
pub fn run(
    method: TrainMethod,
    env_id: &str,
    config: &RunConfig,
    data: &RunData,
    out: &Path,
    resume: bool,
    on: &mut dyn FnMut(Event<'_>),
) -> Result<RunResult> {
    let t0 = Instant::now();
    let id = mpg_envs::registry::lookup(env_id)?.id;
    let spec = mpg_envs::registry::spec(id, &config.options)?;
    let mut config = config.clone();
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let mut tb = TbLog::create(out)?;
    let has_checkpoint = out.join("checkpoint").join("state.json").exists();
    let (reward, pretrain, pretrain_s): (Box<dyn RewardSource>, Option<Stats>, f64) = match method {
        TrainMethod::Reward(m) => {
            config.reward.method = m;
            let mut r = LearnedReward::new(
                config.reward.clone(),
                config.loop_.clone(),
                &spec,
                &data.target,
                &data.pool,
                config.train.seed,
            )?;
            if config.loop_.probe_episodes > 0 {
                r.set_probe(probe_for(id, &config, data)?);
            }
            let tp = Instant::now();
            let st = if resume && has_checkpoint {
                // The checkpoint holds the trained reward; pretraining again would be lost.
                None
            } else {
                let st = r.pretrain(&mut |i, n| on(Event::RewardPretrain(i, n)))?;
                on(Event::RewardPretrained(&st));
                Some(st)
            };
            (Box::new(r), st, tp.elapsed().as_secs_f64())
        }
        TrainMethod::Bc => {
            config.train.total_env_steps = 0;
            (Box::new(NoRl), None, 0.0)
        }
        TrainMethod::DemoCondBc => {
            let (mut policy, stats) = democond::train(
                &spec,
                &data.target,
                &data.pool,
                &config.democond,
                config.train.seed,
            )?;
            let done = (&mut policy as &mut dyn mpg_envs::Policy, stats, "democond");
            let r = run_conditioned(method, id, &config, data, done, out, t0, &mut tb)?;
            return tb.finish().map(|()| r);
        }
        TrainMethod::TransformerBc => {
            let (mut policy, stats) = transformer_bc::train(
                &spec,
                &data.target,
                &data.pool,
                &config.transformer_bc,
                config.train.seed,
            )?;
            let stem = out.join(transformer_bc::POLICY_STEM);
            transformer_bc::save(&policy, &config.transformer_bc, id, &config.options, &stem)?;
            let done = (
                &mut policy as &mut dyn mpg_envs::Policy,
                stats,
                "transformer_bc",
            );
            let r = run_conditioned(method, id, &config, data, done, out, t0, &mut tb)?;
            return tb.finish().map(|()| r);
        }
        TrainMethod::Pemirl => {
            let r = run_pemirl(id, &config, data, out, t0, &mut tb, on)?;
            return tb.finish().map(|()| r);
        }
    };
    // `start` is where RL starts from; BC runs no RL and stays the baseline it is, the
    // clone of the target demos, whatever the family's start.
    let start = match config.start.from {
        StartFrom::Democond if method != TrainMethod::Bc => {
            on(Event::PolicyStart);
            let s = democond_start(id, &spec, &config, data)?;
            on(Event::PolicyStarted(s.1));
            Some(s)
        }
        _ => None,
    };
    let bc_demos = start.as_ref().map_or(&data.target, |s| &s.0);
    let mut trainer = Trainer::new(
        config.train.clone(),
        id,
        &config.options,
        Some(bc_demos),
        reward,
    )?
    .with_output_dir(out);
    let resumed = resume && trainer.resume()?;
    let train = trainer.run(&mut |row| {
        tb.row(row);
        on(Event::Iteration(row))
    })?;
    let result = RunResult {
        train,
        run_config: config,
        reward_pretrain: pretrain,
        reward_pretrain_s: pretrain_s,
        total_s: t0.elapsed().as_secs_f64(),
        resumed,
        target_demos: (data.target.num_episodes(), data.target.num_steps()),
        pool: (data.pool_stems.len(), data.pool.num_episodes()),
        start_episodes: start.as_ref().map(|s| s.1),
    };
    let json =
        serde_json::to_vec_pretty(&result).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    dataset::write_atomic(&out.join("result.json"), &json)?;
    tb.finish()?;
    Ok(result)
}

/// The run's TensorBoard log ([`crate::tensorboard`], in `<out>/tb/`): every curve row as it
/// comes. The trainer's progress callback cannot fail, so the first write error is kept,
/// writing stops, and the run reports the error once its own files are written.
struct TbLog {
    writer: Option<tensorboard::Writer>,
    error: Option<TrainError>,
}

impl TbLog {
    fn create(out: &Path) -> Result<TbLog> {
        Ok(TbLog {
            writer: Some(tensorboard::Writer::create(&out.join(tensorboard::DIR))?),
            error: None,
        })
    }

    fn row(&mut self, row: &CurveRow) {
        if let Some(w) = &mut self.writer
            && let Err(e) = w.write_row(row)
        {
            self.error = Some(e);
            self.writer = None;
        }
    }

    fn finish(self) -> Result<()> {
        self.error.map_or(Ok(()), Err)
    }
}

/// The policy start `democond`: DemoConditioned-BC trained as `--method democond-bc` trains
/// it, its successful episodes on training seeds (a range no evaluation or demo uses), and
/// the target demos with them; with how many of its episodes were kept.
fn democond_start(
    id: &str,
    spec: &mpg_envs::EnvSpec,
    config: &RunConfig,
    data: &RunData,
) -> Result<(Dataset, usize)> {
    let (policy, _) = democond::train(
        spec,
        &data.target,
        &data.pool,
        &config.democond,
        config.train.seed,
    )?;
    let cfg = GenerateConfig {
        episodes: config.start.episodes.max(1),
        seed: START_SEED + config.train.seed * PRESET_SEED_STRIDE,
        max_attempts_factor: 3,
        ..Default::default()
    };
    let make = |_: &dyn mpg_envs::Env| -> mpg_envs::Result<Box<dyn mpg_envs::Policy>> {
        Ok(Box::new(policy.clone()))
    };
    let rollouts = dataset::generate_with(id, &config.options, &cfg, &make, &|_| {})?;
    let kept = rollouts.num_episodes();
    let mut d = data.target.clone();
    if kept > 0 {
        d.extend(&rollouts)?;
    }
    Ok((d, kept))
}

/// First env seed of the policy-start episodes: far past every preset's and evaluation's.
const START_SEED: u64 = 1 << 40;

/// PEMIRL: its own meta-training loop over the target's and the pool's envs
/// ([`pemirl::train`]), then the files every run writes (`curve.jsonl`, `result.json`, the
/// policy). It has no checkpoint: a resumed run that did not finish starts again.
fn run_pemirl(
    id: &str,
    config: &RunConfig,
    data: &RunData,
    out: &Path,
    t0: Instant,
    tb: &mut TbLog,
    on: &mut dyn FnMut(Event<'_>),
) -> Result<RunResult> {
    let mut lines = Vec::new();
    let o = pemirl::train(
        id,
        &config.options,
        &config.train,
        &config.pemirl,
        &data.target,
        &data.pool,
        Some(out),
        &mut |row| {
            tb.row(row);
            on(Event::Iteration(row))
        },
    )?;
    for row in &o.curve {
        lines.extend(serde_json::to_vec(row).map_err(|e| TrainError::InvalidInput(e.to_string()))?);
        lines.push(b'\n');
    }
    dataset::write_atomic(&out.join("curve.jsonl"), &lines)?;
    let tasks = serde_json::to_vec_pretty(&serde_json::json!({ "pemirl": { "tasks": o.tasks } }))
        .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    dataset::write_atomic(&out.join("pemirl.json"), &tasks)?;
    let mut train_cfg = config.train.clone();
    train_cfg.policy_hidden = config.pemirl.policy_hidden.clone();
    train_cfg.critic_hidden = config.pemirl.policy_hidden.clone();
    let train = TrainResult {
        method: TrainMethod::Pemirl.name().into(),
        env: id.into(),
        options: config.options.clone(),
        seed: config.train.seed,
        success_rate: o.final_eval.success_rate,
        final_eval: o.final_eval,
        env_steps: o.env_steps,
        iterations: o.iterations,
        wall_clock_s: t0.elapsed().as_secs_f64(),
        env_steps_per_s: o.env_steps_per_s,
        loop_time: Default::default(),
        bc: None,
        config: train_cfg,
        commit: crate::build_commit().map(String::from),
    };
    write_result(train, config, data, t0, out)
}

/// The result of a run the trainer did not drive (PEMIRL, the demo-conditioned methods),
/// written as `out/result.json`.
fn write_result(
    train: TrainResult,
    config: &RunConfig,
    data: &RunData,
    t0: Instant,
    out: &Path,
) -> Result<RunResult> {
    let result = RunResult {
        train,
        run_config: config.clone(),
        reward_pretrain: None,
        reward_pretrain_s: 0.0,
        total_s: t0.elapsed().as_secs_f64(),
        resumed: false,
        target_demos: (data.target.num_episodes(), data.target.num_steps()),
        pool: (data.pool_stems.len(), data.pool.num_episodes()),
        start_episodes: None,
    };
    let json =
        serde_json::to_vec_pretty(&result).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    dataset::write_atomic(&out.join("result.json"), &json)?;
    Ok(result)
}

/// A demo-conditioned method (DemoConditioned-BC, Transformer-BC): no RL, so no trainer.
/// `trained` is the policy after pretraining and fine-tuning, its stats and their file's
/// key (`<key>.json`); evaluate and report.
#[allow(clippy::too_many_arguments)]
fn run_conditioned(
    method: TrainMethod,
    id: &str,
    config: &RunConfig,
    data: &RunData,
    trained: (&mut dyn mpg_envs::Policy, democond::DemoCondStats, &str),
    out: &Path,
    t0: Instant,
    tb: &mut TbLog,
) -> Result<RunResult> {
    let (policy, stats, key) = trained;
    let ev = &config.train.eval;
    let episodes = match ev.final_episodes {
        0 => ev.episodes.max(1),
        n => n,
    };
    let mut evaluator = Evaluator::new(
        id,
        &config.options,
        episodes,
        ev.seed,
        ev.success,
        config.train.env_threads,
    )?;
    let final_eval = evaluator.run_policy(policy)?;
    // A one-point learning curve (no RL: the policy after fine-tuning), so that the files of
    // a run are the same for every method.
    let row = CurveRow {
        wall_clock_s: t0.elapsed().as_secs_f64(),
        eval: Some(final_eval.clone()),
        ..CurveRow::default()
    };
    let mut line = serde_json::to_vec(&row).map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    line.push(b'\n');
    dataset::write_atomic(&out.join("curve.jsonl"), &line)?;
    tb.row(&row);
    let train = TrainResult {
        method: method.name().into(),
        env: id.into(),
        options: config.options.clone(),
        seed: config.train.seed,
        success_rate: final_eval.success_rate,
        final_eval,
        env_steps: 0,
        iterations: 0,
        wall_clock_s: t0.elapsed().as_secs_f64(),
        env_steps_per_s: 0.0,
        loop_time: Default::default(),
        bc: Some(stats.finetune.clone()),
        config: config.train.clone(),
        commit: crate::build_commit().map(String::from),
    };
    let json = serde_json::to_vec_pretty(&serde_json::json!({ key: stats }))
        .map_err(|e| TrainError::InvalidInput(e.to_string()))?;
    dataset::write_atomic(&out.join(format!("{key}.json")), &json)?;
    write_result(train, config, data, t0, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `democond` start clones DemoConditioned-BC's successful episodes beside the
    /// target demos, the same ones each time.
    #[test]
    fn the_democond_start_adds_its_successful_episodes() {
        let id = "MPG-GridCorners-BottomLeft-v0";
        let gen_ = |id: &str, n: usize, seed: u64| {
            let cfg = GenerateConfig {
                episodes: n,
                seed,
                ..Default::default()
            };
            dataset::generate(id, &EnvOptions::default(), &cfg, &|_| {}).unwrap()
        };
        let target = gen_(id, 3, 0);
        let mut pool = gen_("MPG-GridCorners-TopRight-v0", 6, 100);
        pool.extend(&gen_("MPG-GridCorners-TopLeft-v0", 6, 200))
            .unwrap();
        let data = RunData {
            target: target.clone(),
            pool,
            target_stem: PathBuf::new(),
            pool_stems: Vec::new(),
            generated: Vec::new(),
        };
        let mut config = RunConfig::defaults_for(Family::GridCorners);
        config.democond.pool_steps = 200;
        config.democond.finetune_steps = 200;
        config.democond.hidden = vec![32];
        config.start = PolicyStart {
            from: StartFrom::Democond,
            episodes: 8,
        };
        let spec = mpg_envs::registry::spec(id, &config.options).unwrap();
        let (d, kept) = democond_start(id, &spec, &config, &data).unwrap();
        assert!(kept > 0 && kept <= 8, "{kept} episodes kept");
        assert_eq!(d.num_episodes(), target.num_episodes() + kept);
        for e in target.num_episodes()..d.num_episodes() {
            assert!(
                d.episode(e).successes.iter().any(|&s| s),
                "episode {e} failed"
            );
        }
        assert_eq!(democond_start(id, &spec, &config, &data).unwrap().0, d);
        // BC stays the clone of the target demos: the start is RL's.
        config.train.bc.pretrain_steps = 20;
        config.train.eval.episodes = 2;
        let out = tempfile::tempdir().unwrap();
        let r = run(
            TrainMethod::Bc,
            id,
            &config,
            &data,
            out.path(),
            false,
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(r.start_episodes, None);
        assert_eq!(r.target_demos.0, target.num_episodes());
    }

    #[test]
    fn json_overlays_the_family_defaults() {
        let c = RunConfig::from_json_over(
            Family::GridCorners,
            r#"{"train": {"ppo": {"epochs": 3}}, "reward": {"lambda": 10}, "loop": {"warmup_steps": 0}}"#,
        )
        .unwrap();
        assert_eq!(c.train.ppo.epochs, 3);
        assert_eq!(c.train.total_env_steps, 50_000);
        assert_eq!(c.reward.lambda, 10.0);
        assert_eq!(c.loop_.warmup_steps, 0);
        assert!(
            RunConfig::from_json_over(Family::GridCorners, r#"{"train": {"epoch": 3}}"#).is_err()
        );
        assert!(RunConfig::from_json_over(Family::GridCorners, r#"{"rewrd": {}}"#).is_err());
        let fw = RunConfig::defaults_for(Family::FactorWorld);
        assert_eq!(fw.reward.c_thresh, 0.8);
        assert_eq!(fw.train.ppo.init_std, 0.5);
        assert_eq!(fw.train.ppo.bound_coef, 1.0);
        let maze = RunConfig::defaults_for(Family::Maze2D);
        assert_eq!(
            (maze.train.ppo.init_std, maze.train.rollout_steps),
            (0.2, 1024)
        );
        // The heavier BC term answers Maze2D's smaller exploration noise; FactorWorld keeps
        // robot-learning's σ and with it the weight of 1.
        assert_eq!(maze.train.bc.aux_weight, 2.5);
        assert_eq!(fw.train.bc.aux_weight, 1.0);
    }

    const FAMILIES: [Family; 4] = [
        Family::Maze2D,
        Family::GridCorners,
        Family::FactorWorld,
        Family::BlockStacking,
    ];

    /// Leaves of `v` as (path, value).
    fn leaves(v: &serde_json::Value, path: String, out: &mut Vec<(String, serde_json::Value)>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    leaves(v, format!("{path}/{k}"), out);
                }
            }
            v => out.push((path, v.clone())),
        }
    }

    #[test]
    fn every_family_file_parses_and_holds_only_changes() {
        let base = serde_json::to_value(RunConfig::base()).unwrap();
        for f in FAMILIES {
            let over: serde_json::Value = serde_json::from_str(family_overlay(f)).unwrap();
            let mut fields = Vec::new();
            leaves(&over, String::new(), &mut fields);
            assert!(!fields.is_empty(), "{f:?}");
            for (path, v) in fields {
                let was = base.pointer(&path);
                assert!(was.is_some(), "{f:?}: {path} is no field");
                assert_ne!(was, Some(&v), "{f:?}: {path} repeats the base's value");
            }
            let c = parse_overlay(&RunConfig::base(), family_overlay(f)).unwrap();
            assert_eq!(c, RunConfig::defaults_for(f));
            c.train.validate().unwrap();
            c.reward.validate().unwrap();
        }
        assert!(parse_overlay(&RunConfig::base(), r#"{"$comment": "x"}"#).is_err());
        assert!(parse_overlay(&RunConfig::base(), r#"{"train": {"epoch": 3}}"#).is_err());
    }

    #[test]
    fn the_families_differ_where_they_did() {
        assert_eq!(
            RunConfig::default(),
            RunConfig::defaults_for(Family::FactorWorld)
        );
        // Block Stacking: the paper's column (c_thresh 0.9, the base's; 100 pretraining
        // epochs against the others' 5, so 20 times the reward pretraining), and episodes
        // that end at success with the absorbing state valued as Maze2D's. Its tasks share a
        // scene, so a policy row beside another task's demo is a real negative there.
        let fw = RunConfig::defaults_for(Family::FactorWorld);
        let bs = RunConfig::defaults_for(Family::BlockStacking);
        // suite.md: the paper's runs end an episode at success, in every family of the paper.
        for c in [&fw, &bs] {
            assert!(c.options.terminate_on_success);
            assert_eq!(c.train.absorbing, crate::config::Absorbing::Expert);
        }
        assert!(fw.reward.policy_negatives_on_target);
        assert!(!bs.reward.policy_negatives_on_target);
        // FactorWorld's MPG starts from DemoConditioned-BC's behaviour with λ 10 (chosen on
        // seeds 0–9, RESULTS "Steps 3 and 4 together"); Block Stacking, unmeasured with it,
        // keeps the paper's start and weight.
        assert_eq!(
            (fw.start.from, fw.reward.lambda),
            (StartFrom::Democond, 10.0)
        );
        assert_eq!((bs.start.from, bs.reward.lambda), (StartFrom::Demos, 100.0));
        assert_eq!((bs.reward.c_thresh, fw.reward.c_thresh), (0.9, 0.8));
        assert_eq!(bs.loop_.pretrain_steps, 20 * fw.loop_.pretrain_steps);
        assert_eq!(bs.options.horizon, None, "the env's own horizon of 500");
        let maze = RunConfig::defaults_for(Family::Maze2D);
        assert!(!maze.reward.policy_negatives_on_target);
        assert!(maze.options.terminate_on_success);
        assert_eq!(maze.train.absorbing, crate::config::Absorbing::Expert);
        assert_eq!(maze.train.obs_norm, crate::config::ObsNorm::Demos);
    }
}
