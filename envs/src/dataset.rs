//! Demonstration datasets: generation with the scripted experts, `.npz` files with D4RL-style
//! keys plus a JSON metadata file, validated loading, and the paper's presets.
//!
//! ## Files
//! `NAME.npz` holds, for `T` steps over `E` episodes:
//!
//! | key | dtype | shape | meaning |
//! |---|---|---|---|
//! | `observations` | f32 | (T, obs_dim) | observation before the action |
//! | `next_observations` | f32 | (T, obs_dim) | observation after it |
//! | `actions` | f32 | (T, act_dim) | the action |
//! | `rewards` | f32 | (T,) | the env's reward |
//! | `terminals` | bool | (T,) | the step terminated the episode |
//! | `timeouts` | bool | (T,) | the step truncated the episode |
//! | `successes` | bool | (T,) | the state reached is a success |
//! | `task_ids` | i32 | (T,) | index into the metadata's `tasks` |
//! | `episode_starts` | i64 | (E,) | first step of each episode |
//! | `episode_lengths` | i64 | (E,) | steps of each episode |
//! | `episode_seeds` | u64 | (E,) | the reset seed that produced each episode |
//!
//! `NAME.json` holds [`DatasetMeta`]: env id, options, seeds, expert, format version, sizes and
//! the CRC-32 of the `.npz` bytes, so a file that was truncated or swapped is caught on load.
//! Nothing host- or time-dependent is stored (zip entries carry the fixed 1980-01-01 time), so
//! the same seed gives byte-identical files. Both files are written atomically (temporary
//! file, fsync, rename), the `.npz` first.
//!
//! ## Seeds
//! Episode attempt `j` of a generation with seed `s` resets the env and the expert with
//! `s + j`. With `only_successful` (the default for demos) failed attempts are skipped and the
//! next seed is tried; `episode_seeds` lists exactly the seeds kept.

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};

use npyz::WriterBuilder;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::spec::Family;

/// Version of the file layout; bumped on any incompatible change.
pub const FORMAT_VERSION: u32 = 1;

/// The metadata stored beside every `.npz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetMeta {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Version of `mpg-envs` that generated the data.
    pub generator: String,
    /// Env ids of the tasks; `task_ids` index this list.
    pub tasks: Vec<String>,
    /// The options the envs were made with.
    pub options: EnvOptions,
    /// The policy that acted (`expert:<name>` or `random`).
    pub policy: String,
    /// Base seed of the generation.
    pub seed: u64,
    /// Whether failed episodes were dropped.
    pub only_successful: bool,
    /// Number of episodes.
    pub num_episodes: usize,
    /// Number of steps over all episodes.
    pub num_steps: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// CRC-32 of the `.npz` file's bytes.
    pub npz_crc32: u32,
    /// Size of the `.npz` file in bytes.
    pub npz_bytes: u64,
}

/// Episodes of one or more tasks, step-major (see the module docs for the layout).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Dataset {
    /// Env ids; `task_ids` index this list.
    pub tasks: Vec<String>,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// `T × obs_dim`.
    pub observations: Vec<f32>,
    /// `T × obs_dim`.
    pub next_observations: Vec<f32>,
    /// `T × act_dim`.
    pub actions: Vec<f32>,
    /// `T`.
    pub rewards: Vec<f32>,
    /// `T`.
    pub terminals: Vec<bool>,
    /// `T`.
    pub timeouts: Vec<bool>,
    /// `T`.
    pub successes: Vec<bool>,
    /// `T`.
    pub task_ids: Vec<i32>,
    /// `E`.
    pub episode_starts: Vec<i64>,
    /// `E`.
    pub episode_lengths: Vec<i64>,
    /// `E`.
    pub episode_seeds: Vec<u64>,
}

/// One episode of a [`Dataset`], borrowed.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// Index of the task in the dataset's `tasks`.
    pub task: usize,
    /// The reset seed.
    pub seed: u64,
    /// `len × obs_dim`.
    pub observations: &'a [f32],
    /// `len × obs_dim`.
    pub next_observations: &'a [f32],
    /// `len × act_dim`.
    pub actions: &'a [f32],
    /// `len`.
    pub successes: &'a [bool],
}

impl Episode<'_> {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.successes.len()
    }
    /// Whether the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.successes.is_empty()
    }
}

impl Dataset {
    /// Number of steps.
    pub fn num_steps(&self) -> usize {
        self.rewards.len()
    }

    /// Number of episodes.
    pub fn num_episodes(&self) -> usize {
        self.episode_starts.len()
    }

    /// Episode `i`.
    pub fn episode(&self, i: usize) -> Episode<'_> {
        let s = self.episode_starts[i] as usize;
        let e = s + self.episode_lengths[i] as usize;
        let (od, ad) = (self.obs_dim, self.act_dim);
        Episode {
            task: self.task_ids.get(s).copied().unwrap_or(0) as usize,
            seed: self.episode_seeds[i],
            observations: &self.observations[s * od..e * od],
            next_observations: &self.next_observations[s * od..e * od],
            actions: &self.actions[s * ad..e * ad],
            successes: &self.successes[s..e],
        }
    }

    /// All episodes in order.
    pub fn episodes(&self) -> impl Iterator<Item = Episode<'_>> {
        (0..self.num_episodes()).map(|i| self.episode(i))
    }

    /// Fraction of episodes that reach success at least once.
    pub fn success_rate(&self) -> f64 {
        if self.num_episodes() == 0 {
            return 0.0;
        }
        let ok = self
            .episodes()
            .filter(|e| e.successes.iter().any(|&s| s))
            .count();
        ok as f64 / self.num_episodes() as f64
    }

    /// Append `other`, remapping its task ids into this dataset's task list.
    pub fn extend(&mut self, other: &Dataset) -> Result<()> {
        if self.tasks.is_empty() && self.num_steps() == 0 {
            self.obs_dim = other.obs_dim;
            self.act_dim = other.act_dim;
        }
        if (self.obs_dim, self.act_dim) != (other.obs_dim, other.act_dim) {
            return Err(EnvError::Shape {
                what: "dataset observation length",
                expected: self.obs_dim,
                got: other.obs_dim,
            });
        }
        let map: Vec<i32> = other
            .tasks
            .iter()
            .map(|t| match self.tasks.iter().position(|x| x == t) {
                Some(i) => i as i32,
                None => {
                    self.tasks.push(t.clone());
                    self.tasks.len() as i32 - 1
                }
            })
            .collect();
        let offset = self.num_steps() as i64;
        self.observations.extend_from_slice(&other.observations);
        self.next_observations
            .extend_from_slice(&other.next_observations);
        self.actions.extend_from_slice(&other.actions);
        self.rewards.extend_from_slice(&other.rewards);
        self.terminals.extend_from_slice(&other.terminals);
        self.timeouts.extend_from_slice(&other.timeouts);
        self.successes.extend_from_slice(&other.successes);
        self.task_ids.extend(
            other
                .task_ids
                .iter()
                .map(|&t| map.get(t as usize).copied().unwrap_or(t)),
        );
        self.episode_starts
            .extend(other.episode_starts.iter().map(|s| s + offset));
        self.episode_lengths
            .extend_from_slice(&other.episode_lengths);
        self.episode_seeds.extend_from_slice(&other.episode_seeds);
        Ok(())
    }

    /// Check every array against the sizes; `path` names the file in errors.
    fn validate(&self, path: &Path) -> Result<()> {
        self.check_layout()
            .map_err(|msg| EnvError::format(path, msg))
    }

    /// Check that the arrays fit together: every per-step array has one value (or row) per
    /// step, the episodes tile the steps in order, task ids index `tasks`, and observations
    /// and actions are finite. Loading a file runs this; so does every consumer of datasets
    /// built in memory (the reward core, uploads), which is why it is public.
    pub fn check_layout(&self) -> std::result::Result<(), String> {
        let t = self.num_steps();
        let e = self.num_episodes();
        let checks: [(&str, usize, usize); 10] = [
            ("observations", self.observations.len(), t * self.obs_dim),
            (
                "next_observations",
                self.next_observations.len(),
                t * self.obs_dim,
            ),
            ("actions", self.actions.len(), t * self.act_dim),
            ("terminals", self.terminals.len(), t),
            ("timeouts", self.timeouts.len(), t),
            ("successes", self.successes.len(), t),
            ("task_ids", self.task_ids.len(), t),
            ("episode_lengths", self.episode_lengths.len(), e),
            ("episode_seeds", self.episode_seeds.len(), e),
            ("episode_starts", self.episode_starts.len(), e),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(format!("array `{name}` has {got} values, expected {want}"));
            }
        }
        let mut next = 0i64;
        for (i, (&s, &l)) in self
            .episode_starts
            .iter()
            .zip(&self.episode_lengths)
            .enumerate()
        {
            if s != next || l <= 0 {
                return Err(format!(
                    "episode {i} starts at {s} with length {l}; expected start {next} and a positive length"
                ));
            }
            next = s + l;
        }
        if next as usize != t {
            return Err(format!(
                "episodes cover {next} steps but the arrays hold {t}"
            ));
        }
        if let Some(&id) = self
            .task_ids
            .iter()
            .find(|&&id| id < 0 || id as usize >= self.tasks.len())
        {
            return Err(format!(
                "task id {id} is outside the {} tasks",
                self.tasks.len()
            ));
        }
        if self
            .observations
            .iter()
            .chain(&self.next_observations)
            .chain(&self.actions)
            .any(|v| !v.is_finite())
        {
            return Err("observations or actions contain NaN or infinity".into());
        }
        Ok(())
    }
}

/// How to generate episodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenerateConfig {
    /// Episodes to keep.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Use the scripted expert (`true`) or uniformly random actions.
    pub expert: bool,
    /// Keep only episodes that succeed (demos); otherwise keep every attempt.
    pub only_successful: bool,
    /// End each episode at its first success (the options' `terminate_on_success`).
    pub stop_on_success: bool,
    /// Give up after this many attempts per kept episode.
    pub max_attempts_factor: usize,
}

impl Default for GenerateConfig {
    fn default() -> Self {
        GenerateConfig {
            episodes: 10,
            seed: 0,
            expert: true,
            only_successful: true,
            stop_on_success: true,
            max_attempts_factor: 10,
        }
    }
}

/// One episode as generated.
struct Rollout {
    seed: u64,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    timeouts: Vec<bool>,
    successes: Vec<bool>,
}

fn rollout(id: &str, options: &EnvOptions, seed: u64, expert: bool) -> Result<Rollout> {
    let mut env = crate::registry::make(id, options)?;
    let spec = env.spec().clone();
    let (od, ad) = (spec.obs_dim(), spec.act_dim());
    let mut policy: Box<dyn crate::Policy> = if expert {
        env.expert()?
    } else {
        Box::new(crate::RandomPolicy::new(&spec))
    };
    let mut obs = vec![0.0; od];
    let mut next = vec![0.0; od];
    let mut act = vec![0.0; ad];
    env.reset(Some(seed), &mut obs)?;
    policy.reset(seed);
    let cap = spec.horizon as usize;
    let mut r = Rollout {
        seed,
        obs: Vec::with_capacity(cap * od),
        next_obs: Vec::with_capacity(cap * od),
        actions: Vec::with_capacity(cap * ad),
        rewards: Vec::with_capacity(cap),
        terminals: Vec::with_capacity(cap),
        timeouts: Vec::with_capacity(cap),
        successes: Vec::with_capacity(cap),
    };
    loop {
        policy.act(&obs, &mut act)?;
        let out = env.step(&act, &mut next)?;
        r.obs.extend_from_slice(&obs);
        r.next_obs.extend_from_slice(&next);
        r.actions.extend_from_slice(&act);
        r.rewards.push(out.reward);
        r.terminals.push(out.terminated);
        r.timeouts.push(out.truncated);
        r.successes.push(out.success);
        if out.terminated || out.truncated {
            return Ok(r);
        }
        std::mem::swap(&mut obs, &mut next);
    }
}

/// Generate episodes of `id` in parallel; deterministic for a given config whatever the
/// number of threads (attempts run in batches and are kept in seed order).
///
/// `progress` is called with the number of episodes kept so far.
pub fn generate(
    id: &str,
    options: &EnvOptions,
    config: &GenerateConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset> {
    let mut options = options.clone();
    if config.stop_on_success {
        options.terminate_on_success = true;
    }
    let spec = crate::registry::spec(id, &options)?;
    if config.episodes == 0 {
        return Err(EnvError::InvalidOptions(
            "episodes must be at least 1".into(),
        ));
    }
    let max_attempts = config
        .episodes
        .saturating_mul(config.max_attempts_factor.max(1));
    let batch = (rayon::current_num_threads() * 4).max(8);
    let mut kept: Vec<Rollout> = Vec::with_capacity(config.episodes);
    let mut next_seed = 0usize;
    while kept.len() < config.episodes {
        if next_seed >= max_attempts {
            return Err(EnvError::Expert(format!(
                "{id}: only {} of {} episodes succeeded in {max_attempts} attempts",
                kept.len(),
                config.episodes
            )));
        }
        let want = (config.episodes - kept.len()).min(batch).max(1);
        let n = if config.only_successful {
            want.max(batch.min(max_attempts - next_seed))
        } else {
            want
        };
        let n = n.min(max_attempts - next_seed);
        let results: Vec<Result<Rollout>> = (next_seed..next_seed + n)
            .into_par_iter()
            .map(|j| {
                rollout(
                    id,
                    &options,
                    config.seed.wrapping_add(j as u64),
                    config.expert,
                )
            })
            .collect();
        next_seed += n;
        for r in results {
            let r = r?;
            if kept.len() < config.episodes
                && (!config.only_successful || r.successes.iter().any(|&s| s))
            {
                kept.push(r);
            }
        }
        progress(kept.len());
    }
    let mut d = Dataset {
        tasks: vec![spec.id.clone()],
        obs_dim: spec.obs_dim(),
        act_dim: spec.act_dim(),
        ..Default::default()
    };
    for r in kept {
        d.episode_starts.push(d.rewards.len() as i64);
        d.episode_lengths.push(r.rewards.len() as i64);
        d.episode_seeds.push(r.seed);
        d.task_ids.extend(std::iter::repeat_n(0, r.rewards.len()));
        d.observations.extend(r.obs);
        d.next_observations.extend(r.next_obs);
        d.actions.extend(r.actions);
        d.rewards.extend(r.rewards);
        d.terminals.extend(r.terminals);
        d.timeouts.extend(r.timeouts);
        d.successes.extend(r.successes);
    }
    Ok(d)
}

fn npy<T: npyz::AutoSerialize + Copy>(data: &[T], shape: &[u64]) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut buf)
        .begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(buf)
}

/// Write `bytes` to `path` atomically: a temporary file in the same directory, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| EnvError::io(dir, e))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| EnvError::io(dir, e))?;
    tmp.write_all(bytes).map_err(|e| EnvError::io(path, e))?;
    tmp.as_file()
        .sync_all()
        .map_err(|e| EnvError::io(path, e))?;
    tmp.persist(path).map_err(|e| EnvError::io(path, e.error))?;
    Ok(())
}

/// The `.npz` path and the `.json` path of a dataset stem (`DIR/NAME` or `DIR/NAME.npz`).
pub fn paths(stem: &Path) -> (PathBuf, PathBuf) {
    let base = if stem.extension().is_some_and(|e| e == "npz" || e == "json") {
        stem.with_extension("")
    } else {
        stem.to_path_buf()
    };
    let mut npz = base.clone().into_os_string();
    npz.push(".npz");
    let mut json = base.into_os_string();
    json.push(".json");
    (PathBuf::from(npz), PathBuf::from(json))
}

/// Serialise the `.npz` bytes.
fn npz_bytes(d: &Dataset, path: &Path) -> Result<Vec<u8>> {
    let (t, e) = (d.num_steps() as u64, d.num_episodes() as u64);
    let (od, ad) = (d.obs_dim as u64, d.act_dim as u64);
    let io = |e: std::io::Error| EnvError::io(path, e);
    let arrays: Vec<(&str, Vec<u8>)> = vec![
        ("observations", npy(&d.observations, &[t, od]).map_err(io)?),
        (
            "next_observations",
            npy(&d.next_observations, &[t, od]).map_err(io)?,
        ),
        ("actions", npy(&d.actions, &[t, ad]).map_err(io)?),
        ("rewards", npy(&d.rewards, &[t]).map_err(io)?),
        ("terminals", npy(&d.terminals, &[t]).map_err(io)?),
        ("timeouts", npy(&d.timeouts, &[t]).map_err(io)?),
        ("successes", npy(&d.successes, &[t]).map_err(io)?),
        ("task_ids", npy(&d.task_ids, &[t]).map_err(io)?),
        ("episode_starts", npy(&d.episode_starts, &[e]).map_err(io)?),
        (
            "episode_lengths",
            npy(&d.episode_lengths, &[e]).map_err(io)?,
        ),
        ("episode_seeds", npy(&d.episode_seeds, &[e]).map_err(io)?),
    ];
    let mut zw = zip::ZipWriter::new(Cursor::new(Vec::new()));
    // A fixed timestamp keeps files byte-identical across runs. Deflate at level 1: float
    // arrays compress about as well as at the default 6, and a training checkpoint (the
    // reward's 100 000-transition buffers) is written several times a run.
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .compression_level(Some(1))
        .last_modified_time(zip::DateTime::default())
        .unix_permissions(0o644);
    let zerr = |e: zip::result::ZipError| EnvError::format(path, format!("zip: {e}"));
    for (name, bytes) in arrays {
        zw.start_file(format!("{name}.npy"), opts).map_err(zerr)?;
        zw.write_all(&bytes).map_err(io)?;
    }
    Ok(zw.finish().map_err(zerr)?.into_inner())
}

/// Save `d` as `STEM.npz` + `STEM.json`; returns the metadata written.
pub fn save(
    d: &Dataset,
    stem: &Path,
    options: &EnvOptions,
    policy: &str,
    seed: u64,
    only_successful: bool,
) -> Result<DatasetMeta> {
    let (npz_path, json_path) = paths(stem);
    d.validate(&npz_path)?;
    let bytes = npz_bytes(d, &npz_path)?;
    let meta = DatasetMeta {
        format_version: FORMAT_VERSION,
        generator: format!("mpg-envs {}", crate::VERSION),
        tasks: d.tasks.clone(),
        options: options.clone(),
        policy: policy.to_string(),
        seed,
        only_successful,
        num_episodes: d.num_episodes(),
        num_steps: d.num_steps(),
        obs_dim: d.obs_dim,
        act_dim: d.act_dim,
        npz_crc32: crc32fast::hash(&bytes),
        npz_bytes: bytes.len() as u64,
    };
    write_atomic(&npz_path, &bytes)?;
    let mut json = serde_json::to_vec_pretty(&meta)
        .map_err(|e| EnvError::format(&json_path, e.to_string()))?;
    json.push(b'\n');
    write_atomic(&json_path, &json)?;
    Ok(meta)
}

fn read_npy<T: npyz::Deserialize>(
    zip: &mut zip::ZipArchive<Cursor<&[u8]>>,
    name: &str,
    shape: &[u64],
    path: &Path,
) -> Result<Vec<T>> {
    let mut f = zip
        .by_name(&format!("{name}.npy"))
        .map_err(|e| EnvError::format(path, format!("array `{name}`: {e}")))?;
    let mut bytes = Vec::with_capacity(f.size() as usize);
    f.read_to_end(&mut bytes)
        .map_err(|e| EnvError::format(path, format!("array `{name}`: {e}")))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .map_err(|e| EnvError::format(path, format!("array `{name}`: {e}")))?;
    if npy.shape() != shape {
        return Err(EnvError::format(
            path,
            format!(
                "array `{name}` has shape {:?}, expected {:?}",
                npy.shape(),
                shape
            ),
        ));
    }
    npy.into_vec()
        .map_err(|e| EnvError::format(path, format!("array `{name}`: {e}")))
}

/// Load `STEM.npz` with its `STEM.json`, checking sizes, checksum and every array.
pub fn load(stem: &Path) -> Result<(Dataset, DatasetMeta)> {
    let (npz_path, json_path) = paths(stem);
    let json = std::fs::read(&json_path).map_err(|e| EnvError::io(&json_path, e))?;
    let meta: DatasetMeta = serde_json::from_slice(&json)
        .map_err(|e| EnvError::format(&json_path, format!("bad metadata: {e}")))?;
    if meta.format_version != FORMAT_VERSION {
        return Err(EnvError::format(
            &json_path,
            format!(
                "format version {} is not {FORMAT_VERSION}",
                meta.format_version
            ),
        ));
    }
    let bytes = std::fs::read(&npz_path).map_err(|e| EnvError::io(&npz_path, e))?;
    if bytes.len() as u64 != meta.npz_bytes {
        return Err(EnvError::format(
            &npz_path,
            format!(
                "file has {} bytes but its metadata says {} (truncated or replaced)",
                bytes.len(),
                meta.npz_bytes
            ),
        ));
    }
    if crc32fast::hash(&bytes) != meta.npz_crc32 {
        return Err(EnvError::format(
            &npz_path,
            "checksum does not match its metadata (corrupted or replaced)",
        ));
    }
    let mut zip = zip::ZipArchive::new(Cursor::new(&bytes[..]))
        .map_err(|e| EnvError::format(&npz_path, format!("not a valid npz: {e}")))?;
    let (t, e) = (meta.num_steps as u64, meta.num_episodes as u64);
    let (od, ad) = (meta.obs_dim as u64, meta.act_dim as u64);
    let p = npz_path.as_path();
    let d = Dataset {
        tasks: meta.tasks.clone(),
        obs_dim: meta.obs_dim,
        act_dim: meta.act_dim,
        observations: read_npy(&mut zip, "observations", &[t, od], p)?,
        next_observations: read_npy(&mut zip, "next_observations", &[t, od], p)?,
        actions: read_npy(&mut zip, "actions", &[t, ad], p)?,
        rewards: read_npy(&mut zip, "rewards", &[t], p)?,
        terminals: read_npy(&mut zip, "terminals", &[t], p)?,
        timeouts: read_npy(&mut zip, "timeouts", &[t], p)?,
        successes: read_npy(&mut zip, "successes", &[t], p)?,
        task_ids: read_npy(&mut zip, "task_ids", &[t], p)?,
        episode_starts: read_npy(&mut zip, "episode_starts", &[e], p)?,
        episode_lengths: read_npy(&mut zip, "episode_lengths", &[e], p)?,
        episode_seeds: read_npy(&mut zip, "episode_seeds", &[e], p)?,
    };
    d.validate(p)?;
    Ok((d, meta))
}

/// The paper's data for one family: the target demos and the multi-task pool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    /// The family.
    pub family: Family,
    /// `(env id, demos)` of the target task(s).
    pub targets: Vec<(String, usize)>,
    /// `(env id, demos)` of the multi-task pool.
    pub pool: Vec<(String, usize)>,
    /// Where the pool comes from, for the record.
    pub note: String,
}

/// The preset of a family by name (`maze2d`, `grid`, `factorworld`, `blockstacking`).
pub fn preset(name: &str) -> Result<Preset> {
    let ids = crate::registry::ids();
    let have = |id: &str| ids.contains(&id);
    let p = match name {
        "maze2d" => Preset {
            family: Family::Maze2D,
            targets: vec![("MPG-Maze2D-Red-v0".into(), 2)],
            pool: ["Green", "Blue", "Yellow"]
                .iter()
                .map(|c| (format!("MPG-Maze2D-{c}-v0"), 200))
                .collect(),
            note: "suite.md: 2 target demos; 200 demos for each other ball".into(),
        },
        "grid" => Preset {
            family: Family::GridCorners,
            targets: vec![("MPG-GridCorners-BottomLeft-v0".into(), 1)],
            pool: ["BottomRight", "TopLeft", "TopRight"]
                .iter()
                .map(|c| (format!("MPG-GridCorners-{c}-v0"), 200))
                .collect(),
            note: "suite.md: 1 target demo; 200 demos for each other corner".into(),
        },
        "factorworld" => {
            let targets: Vec<(String, usize)> = [
                ("MPG-DrawerOpen-v0", 5),
                ("MPG-DoorLock-v0", 10),
                ("MPG-DoorUnlock-v0", 5),
                ("MPG-PlateSlideBack-v0", 5),
                ("MPG-DoorOpen-v0", 2),
                ("MPG-LeverPull-v0", 25),
                ("MPG-ButtonPressWall-v0", 10),
            ]
            .iter()
            .filter(|(id, _)| have(id))
            .map(|(id, n)| (id.to_string(), *n))
            .collect();
            if targets.is_empty() {
                return Err(EnvError::NotImplemented(
                    "no FactorWorld task is registered yet".into(),
                ));
            }
            // The paper: 10 pool tasks drawn from Meta-World's 18 with a fixed seed, 200 demos
            // each. The 18 are shuffled once (Fisher-Yates on ChaCha8 seeded with
            // POOL_DRAW_SEED); the pool is the first 10 of that order that are registered, so
            // it is exactly the paper's draw once all 18 exist, and a task not built yet is
            // skipped (and named in the note) rather than faked.
            const POOL_18: [&str; 18] = [
                "MPG-Reach-v0",
                "MPG-Push-v0",
                "MPG-PickPlace-v0",
                "MPG-DialTurn-v0",
                "MPG-DrawerClose-v0",
                "MPG-ButtonPress-v0",
                "MPG-PegInsertSide-v0",
                "MPG-WindowOpen-v0",
                "MPG-SweepInto-v0",
                "MPG-Basketball-v0",
                "MPG-DoorClose-v0",
                "MPG-FaucetOpen-v0",
                "MPG-Hammer-v0",
                "MPG-HandlePressSide-v0",
                "MPG-PickOutOfHole-v0",
                "MPG-PlateSlide-v0",
                "MPG-PlateSlideSide-v0",
                "MPG-HandlePull-v0",
            ];
            const POOL_DRAW_SEED: u64 = 2023;
            const POOL_TASKS: usize = 10;
            use rand::{RngExt, SeedableRng};
            let mut order = POOL_18.to_vec();
            let mut rng = crate::env::Rng::seed_from_u64(POOL_DRAW_SEED);
            for i in (1..order.len()).rev() {
                let j = rng.random_range(0..=i);
                order.swap(i, j);
            }
            let drawn: Vec<&str> = order.iter().copied().filter(|id| have(id)).collect();
            if drawn.len() >= POOL_TASKS {
                let pool: Vec<(String, usize)> = drawn[..POOL_TASKS]
                    .iter()
                    .map(|id| (id.to_string(), 200))
                    .collect();
                let last = order
                    .iter()
                    .position(|id| *id == drawn[POOL_TASKS - 1])
                    .unwrap_or(order.len() - 1);
                let skipped: Vec<&str> = order[..=last]
                    .iter()
                    .copied()
                    .filter(|id| !have(id))
                    .collect();
                Preset {
                    family: Family::FactorWorld,
                    targets,
                    pool,
                    note: format!(
                        "paper: {POOL_TASKS} of the 18 pool tasks drawn with seed \
                         {POOL_DRAW_SEED} (Fisher-Yates, ChaCha8), 200 demos each; draw order {}; \
                         skipped as not yet registered: {}",
                        order.join(", "),
                        if skipped.is_empty() {
                            "none".to_string()
                        } else {
                            skipped.join(", ")
                        }
                    ),
                }
            } else {
                // Too few pool tasks registered: the pool is the registered target tasks
                // (each target's training leaves its own task out).
                let pool = targets.iter().map(|(id, _)| (id.clone(), 200)).collect();
                Preset {
                    family: Family::FactorWorld,
                    targets,
                    pool,
                    note: "pool drawn from the FactorWorld target tasks until 10 pool tasks exist"
                        .into(),
                }
            }
        }
        "blockstacking" => {
            return Err(EnvError::NotImplemented(
                "Block Stacking is not built yet".into(),
            ));
        }
        other => {
            return Err(EnvError::InvalidOptions(format!(
                "unknown preset `{other}` (maze2d, grid, factorworld, blockstacking)"
            )));
        }
    };
    Ok(p)
}

/// File stem of a dataset in a preset directory.
pub fn preset_stem(dir: &Path, id: &str, role: &str) -> PathBuf {
    dir.join(format!("{id}.{role}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = GenerateConfig {
            episodes: 3,
            seed: 5,
            ..Default::default()
        };
        let o = EnvOptions::default();
        let d = generate("MPG-GridCorners-TopLeft-v0", &o, &cfg, &|_| {}).unwrap();
        assert_eq!(d.num_episodes(), 3);
        assert_eq!(d.success_rate(), 1.0);
        let stem = dir.path().join("demo");
        save(&d, &stem, &o, "expert", 5, true).unwrap();
        let (back, meta) = load(&stem).unwrap();
        assert_eq!(back, d);
        assert_eq!(meta.num_steps, d.num_steps());
        let (npz, _) = paths(&stem);
        let bytes = std::fs::read(&npz).unwrap();
        std::fs::write(&npz, &bytes[..bytes.len() - 10]).unwrap();
        let err = load(&stem).unwrap_err().to_string();
        assert!(err.contains("demo.npz"), "{err}");
    }

    #[test]
    fn same_seed_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = GenerateConfig {
            episodes: 2,
            seed: 9,
            ..Default::default()
        };
        let o = EnvOptions::default();
        let mut files = vec![];
        for k in 0..2 {
            let d = generate("MPG-Maze2D-Blue-v0", &o, &cfg, &|_| {}).unwrap();
            let stem = dir.path().join(format!("run{k}"));
            save(&d, &stem, &o, "expert", 9, true).unwrap();
            files.push(std::fs::read(paths(&stem).0).unwrap());
        }
        assert_eq!(files[0], files[1]);
    }
}
