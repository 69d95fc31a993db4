//! Checkpoints: a directory with the weights (safetensors), the demos the model was built
//! from (the envs' `.npz` + JSON format) and a JSON manifest naming them.
//!
//! Each save writes a new *generation* of files (`weights.g7.safetensors`, `target.g7.npz`,
//! ...), each atomically (temporary file, fsync, rename), and only then replaces
//! `checkpoint.json`, also atomically; files of older generations are deleted last. A crash
//! at any point therefore leaves the previous manifest pointing at its intact files. Loading
//! checks the manifest's sizes and CRC-32 of the weights, every tensor's name and shape, and
//! (with [`load_for`]) the env's observation and action sizes.
//!
//! Optimiser moments and policy buffers are not saved: a loaded model scores exactly like
//! the saved one, and training resumes with fresh Adam state and empty buffers.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mpg_envs::EnvSpec;
use mpg_envs::dataset::{self, Dataset, write_atomic};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::config::RewardConfig;
use crate::error::{Result, RewardError};
use crate::model::RewardModel;

/// Version of the checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 1;
/// Name of the manifest in a checkpoint directory.
pub const MANIFEST: &str = "checkpoint.json";

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    format_version: u32,
    generator: String,
    generation: u64,
    config: RewardConfig,
    spec: EnvSpec,
    seed: u64,
    updates: u64,
    weights_file: String,
    weights_bytes: u64,
    weights_crc32: u32,
    target_stem: String,
    pool_stem: Option<String>,
    tensors: Vec<(String, Vec<usize>)>,
}

fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST);
    let bytes = std::fs::read(&path).map_err(|e| RewardError::Io {
        path: path.clone(),
        source: e,
    })?;
    let m: Manifest = serde_json::from_slice(&bytes)
        .map_err(|e| RewardError::ckpt(&path, format!("bad manifest: {e}")))?;
    if m.format_version != CHECKPOINT_VERSION {
        return Err(RewardError::ckpt(
            &path,
            format!(
                "checkpoint format {} is not {CHECKPOINT_VERSION}",
                m.format_version
            ),
        ));
    }
    Ok(m)
}

/// A dataset file pair a checkpoint wrote, with what identifies the bytes written.
#[derive(Debug, Clone)]
pub(crate) struct SavedDemo {
    role: String,
    files: [(PathBuf, u64, std::time::SystemTime); 2],
}

impl SavedDemo {
    fn record(role: &str, json: &Path, npz: &Path) -> Option<Self> {
        let stat = |p: &Path| -> Option<(PathBuf, u64, std::time::SystemTime)> {
            let m = std::fs::metadata(p).ok()?;
            Some((p.to_path_buf(), m.len(), m.modified().ok()?))
        };
        Some(SavedDemo {
            role: role.to_string(),
            files: [stat(json)?, stat(npz)?],
        })
    }

    /// Hard-link both files to `json` and `npz`; `false` (nothing left behind) when a
    /// source is gone or changed, or the file system cannot link.
    fn link_to(&self, json: &Path, npz: &Path) -> bool {
        let unchanged = self.files.iter().all(|(p, len, t)| {
            std::fs::metadata(p)
                .ok()
                .is_some_and(|m| m.len() == *len && m.modified().ok().as_ref() == Some(t))
        });
        if !unchanged {
            return false;
        }
        for (src, dst) in [(&self.files[0].0, json), (&self.files[1].0, npz)] {
            let _ = std::fs::remove_file(dst);
            if std::fs::hard_link(src, dst).is_err() {
                let _ = std::fs::remove_file(json);
                let _ = std::fs::remove_file(npz);
                return false;
            }
        }
        true
    }
}

/// Save `model` into `dir` (created if missing); see the module docs for the guarantees.
pub fn save(model: &RewardModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| RewardError::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let generation = read_manifest(dir).map(|m| m.generation + 1).unwrap_or(0);
    let mut named: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, shape, v) in model.params().named() {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        named.push((name.to_string(), shape.to_vec(), bytes));
    }
    let views = named
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| RewardError::ckpt(dir, format!("safetensors: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    let weights = safetensors::tensor::serialize(views, None)
        .map_err(|e| RewardError::ckpt(dir, format!("safetensors: {e}")))?;
    let weights_file = format!("weights.g{generation}.safetensors");
    write_atomic(&dir.join(&weights_file), &weights)?;
    // The demos are the bulk of a checkpoint (16 MB compressed for the FactorWorld pool)
    // and never change: after the first save they are hard-linked from where the last
    // checkpoint put them, when those files are still exactly what was written.
    let mut saved = model
        .saved_demos
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut save_data = |d: &Dataset, role: &str| -> Result<String> {
        let stem = format!("{role}.g{generation}");
        let (json, npz) = dataset::paths(&dir.join(&stem));
        if let Some(prev) = saved.iter_mut().find(|p| p.role == role)
            && prev.link_to(&json, &npz)
        {
            // The new names carry the same inode: the next save links from here, whatever
            // happens to this checkpoint's predecessor.
            prev.files[0].0 = json;
            prev.files[1].0 = npz;
            return Ok(stem);
        }
        dataset::save(
            d,
            &dir.join(&stem),
            &model.spec.options,
            "demos",
            model.seed,
            false,
        )?;
        saved.retain(|p| p.role != role);
        if let Some(rec) = SavedDemo::record(role, &json, &npz) {
            saved.push(rec);
        }
        Ok(stem)
    };
    let target_stem = save_data(&model.target, "target")?;
    let pool_stem = if model.pool.num_steps() > 0 {
        Some(save_data(&model.pool, "pool")?)
    } else {
        None
    };
    let manifest = Manifest {
        format_version: CHECKPOINT_VERSION,
        generator: format!("mpg-reward {}", env!("CARGO_PKG_VERSION")),
        generation,
        config: model.config.clone(),
        spec: model.spec.clone(),
        seed: model.seed,
        updates: model.updates,
        weights_file: weights_file.clone(),
        weights_bytes: weights.len() as u64,
        weights_crc32: crc32fast::hash(&weights),
        target_stem: target_stem.clone(),
        pool_stem: pool_stem.clone(),
        tensors: named
            .iter()
            .map(|(n, s, _)| (n.clone(), s.clone()))
            .collect(),
    };
    let mut json =
        serde_json::to_vec_pretty(&manifest).map_err(|e| RewardError::ckpt(dir, e.to_string()))?;
    json.push(b'\n');
    write_atomic(&dir.join(MANIFEST), &json)?;
    // Older generations are unreferenced now; failing to delete one is harmless.
    let keep = [
        weights_file,
        format!("{target_stem}.npz"),
        format!("{target_stem}.json"),
        pool_stem
            .clone()
            .map(|p| format!("{p}.npz"))
            .unwrap_or_default(),
        pool_stem.map(|p| format!("{p}.json")).unwrap_or_default(),
    ];
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let ours = name.starts_with("weights.g")
                || name.starts_with("target.g")
                || name.starts_with("pool.g");
            if ours && !keep.contains(&name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Load a checkpoint saved by [`save`].
pub fn load(dir: &Path) -> Result<RewardModel> {
    let m = read_manifest(dir)?;
    let wpath = dir.join(&m.weights_file);
    let bytes = std::fs::read(&wpath).map_err(|e| RewardError::Io {
        path: wpath.clone(),
        source: e,
    })?;
    if bytes.len() as u64 != m.weights_bytes {
        return Err(RewardError::ckpt(
            &wpath,
            format!(
                "file has {} bytes but the manifest says {} (truncated or replaced)",
                bytes.len(),
                m.weights_bytes
            ),
        ));
    }
    if crc32fast::hash(&bytes) != m.weights_crc32 {
        return Err(RewardError::ckpt(
            &wpath,
            "checksum does not match the manifest (corrupted or replaced)",
        ));
    }
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| RewardError::ckpt(&wpath, format!("not a valid safetensors file: {e}")))?;
    let mut tensors: HashMap<String, (Vec<usize>, Vec<f32>)> = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(RewardError::ckpt(
                &wpath,
                format!("tensor `{name}` is {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        tensors.insert(name, (view.shape().to_vec(), data));
    }
    let (target, _) = dataset::load(&dir.join(&m.target_stem))?;
    let pool = match &m.pool_stem {
        Some(p) => dataset::load(&dir.join(p))?.0,
        None => Dataset::default(),
    };
    let mut model = RewardModel::new(m.config.clone(), &m.spec, &target, &pool, m.seed)?;
    if tensors.len() != model.params().len() {
        return Err(RewardError::ckpt(
            &wpath,
            format!(
                "{} tensors, the model of this config has {}",
                tensors.len(),
                model.params().len()
            ),
        ));
    }
    model
        .set_weights(&|name| tensors.get(name).cloned())
        .map_err(|e| RewardError::ckpt(&wpath, e.to_string()))?;
    model.updates = m.updates;
    Ok(model)
}

/// Load a checkpoint and check that it was made for an env with `spec`'s id and spaces.
pub fn load_for(dir: &Path, spec: &EnvSpec) -> Result<RewardModel> {
    let model = load(dir)?;
    let s = model.spec();
    if s.observation_space != spec.observation_space || s.action_space != spec.action_space {
        return Err(RewardError::ckpt(
            dir.join(MANIFEST),
            format!(
                "checkpoint is for {} (obs {}, action {}), not {} (obs {}, action {})",
                s.id,
                s.obs_dim(),
                s.act_dim(),
                spec.id,
                spec.obs_dim(),
                spec.act_dim()
            ),
        ));
    }
    Ok(model)
}
