//! The files: `NAME.npz` with D4RL-style keys and `NAME.json` with [`DatasetMeta`], written
//! atomically and checked on load (see [`crate::dataset`] for the layout).

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};

use npyz::WriterBuilder;
use serde::{Deserialize, Serialize};

use super::{Dataset, write_atomic};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;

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
    #[serde(deserialize_with = "crate::json::object")]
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

/// Check that the directory a dataset at `stem` would be written into exists.
///
/// [`save`] creates missing directories, as the CLI's `--out runs/x/demos` wants; a front
/// door that saves where a library user asked (C's `mpg_dataset_save`, Python's
/// `mpg.save_dataset`) calls this first, so a mistyped directory is an error naming it
/// rather than a new tree of directories somewhere under the process's working directory.
pub fn require_parent_dir(stem: &Path) -> Result<()> {
    let (npz, _) = paths(stem);
    let dir = npz
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if dir.is_dir() {
        return Ok(());
    }
    Err(EnvError::io(
        dir,
        std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "the directory to save the dataset into does not exist (create it first)",
        ),
    ))
}

fn read_npy<T: npyz::Deserialize>(
    zip: &mut zip::ZipArchive<Cursor<&[u8]>>,
    name: &str,
    shape: &[u64],
    path: &Path,
) -> Result<Vec<T>> {
    let bad = |msg: String| EnvError::format(path, format!("array `{name}`: {msg}"));
    let f = zip
        .by_name(&format!("{name}.npy"))
        .map_err(|e| bad(e.to_string()))?;
    // The shape (from the metadata) fixes the array's size: read no more than that plus an
    // npy header, and reserve no more than what the entry says, so neither the zip header's
    // declared size nor a deflate stream that inflates without end can allocate unbounded.
    let data_bytes = shape
        .iter()
        .try_fold(std::mem::size_of::<T>() as u64, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(format!("shape {shape:?} is larger than any file")))?;
    let limit = data_bytes.saturating_add(NPY_HEADER_MAX);
    let mut bytes = Vec::with_capacity(f.size().min(limit).min(1 << 26) as usize);
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| bad(e.to_string()))?;
    if bytes.len() as u64 > limit {
        return Err(bad(format!(
            "holds more than the {data_bytes} bytes of shape {shape:?}"
        )));
    }
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(e.to_string()))?;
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
    // The data must be there before it is read: the reader sizes its vector from the shape.
    if (bytes.len() as u64) < data_bytes {
        return Err(bad(format!(
            "holds {} bytes, fewer than the {data_bytes} of shape {shape:?}",
            bytes.len()
        )));
    }
    npy.into_vec().map_err(|e| bad(e.to_string()))
}

/// The largest npy header [`read_npy`] accepts (the format pads headers to 64 bytes; version
/// 2 allows 4 GiB, which no file of ours needs).
const NPY_HEADER_MAX: u64 = 1 << 16;

/// Load `STEM.npz` with its `STEM.json`, checking sizes, checksum and every array.
pub fn load(stem: &Path) -> Result<(Dataset, DatasetMeta)> {
    let (npz_path, json_path) = paths(stem);
    let json = std::fs::read(&json_path).map_err(|e| EnvError::io(&json_path, e))?;
    let npz = std::fs::read(&npz_path).map_err(|e| EnvError::io(&npz_path, e))?;
    load_bytes(&json, &npz, stem)
}

/// [`load`] on the two files' bytes already in memory (`json` the metadata, `npz` the
/// arrays); `stem` only names the files in errors. Every check of [`load`] applies.
pub fn load_bytes(json: &[u8], bytes: &[u8], stem: &Path) -> Result<(Dataset, DatasetMeta)> {
    let (npz_path, json_path) = paths(stem);
    let meta: DatasetMeta = serde_json::from_slice(json)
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
    if crc32fast::hash(bytes) != meta.npz_crc32 {
        return Err(EnvError::format(
            &npz_path,
            "checksum does not match its metadata (corrupted or replaced)",
        ));
    }
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes))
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
