//! `MpgDataset`: expert demonstrations, generated, saved, loaded and read into caller buffers.

use std::ffi::c_char;
use std::path::Path;

use mpg_envs::dataset::{self, Dataset, DatasetMeta, GenerateConfig};

use crate::handle::{Castable, OwnershipBox, free_box, set_boxed, try_ref};
use crate::{FfiError, FfiResult, MpgStatus, opt_str_arg, out_arg, slice_out, str_arg};

/// A dataset in memory. Immutable after creation: safe to read from several threads at once.
pub struct MpgDataset {
    _private: [u8; 0],
}

/// What an [`MpgDataset`] points to.
pub(crate) struct DatasetInner {
    pub(crate) data: Dataset,
    options: mpg_envs::EnvOptions,
    policy: String,
    seed: u64,
}

impl Castable for MpgDataset {
    type RustType = DatasetInner;
    type Ownership = OwnershipBox;
    const NAME: &'static str = "dataset";
}

/// Generate `episodes` successful expert episodes of `id` (options JSON may be NULL); attempt
/// `j` uses seed `seed + j`; episodes end at their first success. Runs on all cores.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_generate(
    id: *const c_char,
    options_json: *const c_char,
    episodes: usize,
    seed: u64,
    out: *mut *mut MpgDataset,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let id = unsafe { str_arg(id, "id")? };
        let mut options = mpg_envs::EnvOptions::from_json(unsafe { opt_str_arg(options_json, "options_json")? })?;
        let cfg = GenerateConfig { episodes, seed, ..Default::default() };
        let data = dataset::generate(id, &options, &cfg, &|_| {})?;
        options.terminate_on_success = true;
        let spec = mpg_envs::registry::spec(id, &options)?;
        set_boxed(out, DatasetInner { data, options, policy: format!("expert:{}", spec.expert), seed });
        Ok(())
    }}
}

/// Load `path` (`DIR/NAME`, `.npz` or `.json`) with full validation.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_load(
    path: *const c_char,
    out: *mut *mut MpgDataset,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let path = unsafe { str_arg(path, "path")? };
        let (data, meta): (Dataset, DatasetMeta) = dataset::load(Path::new(path))?;
        set_boxed(out, DatasetInner { data, options: meta.options, policy: meta.policy, seed: meta.seed });
        Ok(())
    }}
}

/// Save as `path.npz` + `path.json`, atomically, into a directory that exists (a missing one
/// is `MPG_STATUS_IO` naming it; nothing is created).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_save(ds: *const MpgDataset, path: *const c_char) -> MpgStatus {
    ffi_boundary! {{
        let d = try_ref(ds)?;
        // SAFETY: forwarded caller promises.
        let path = unsafe { str_arg(path, "path")? };
        dataset::require_parent_dir(Path::new(path))?;
        dataset::save(&d.data, Path::new(path), &d.options, &d.policy, d.seed, true)?;
        Ok(())
    }}
}

/// Sizes of a dataset.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct MpgDatasetDims {
    /// Episodes.
    pub num_episodes: usize,
    /// Steps over all episodes.
    pub num_steps: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
}

/// Write the sizes of `ds` into `*out`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_dims(
    ds: *const MpgDataset,
    out: *mut MpgDatasetDims,
) -> MpgStatus {
    ffi_boundary! {{
        let d = try_ref(ds)?;
        let out = out_arg(out, "out")?;
        *out = MpgDatasetDims {
            num_episodes: d.data.num_episodes(),
            num_steps: d.data.num_steps(),
            obs_dim: d.data.obs_dim,
            act_dim: d.data.act_dim,
        };
        Ok(())
    }}
}

/// Length of episode `index` into `*len`, and its reset seed into `*seed` (may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_episode_len(
    ds: *const MpgDataset,
    index: usize,
    len: *mut usize,
    seed: *mut u64,
) -> MpgStatus {
    ffi_boundary! {{
        let d = try_ref(ds)?;
        let len = out_arg(len, "len")?;
        if index >= d.data.num_episodes() {
            return Err(FfiError::new(MpgStatus::InvalidArgument, format!("episode {index} is past the {} episodes", d.data.num_episodes())));
        }
        let e = d.data.episode(index);
        *len = e.len();
        // SAFETY: optional out-pointer from the caller.
        if let Some(s) = unsafe { seed.as_mut() } {
            *s = e.seed;
        }
        Ok(())
    }}
}

/// Copy episode `index` into caller buffers: `obs` (`len * obs_dim`), `actions`
/// (`len * act_dim`) and optionally `next_obs` (`len * obs_dim`, may be NULL with length 0).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_episode_read(
    ds: *const MpgDataset,
    index: usize,
    obs: *mut f32,
    obs_len: usize,
    actions: *mut f32,
    actions_len: usize,
    next_obs: *mut f32,
    next_obs_len: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let d = try_ref(ds)?;
        if index >= d.data.num_episodes() {
            return Err(FfiError::new(MpgStatus::InvalidArgument, format!("episode {index} is past the {} episodes", d.data.num_episodes())));
        }
        let e = d.data.episode(index);
        let need = |what: &str, want: usize, got: usize| -> FfiResult {
            if got < want {
                return Err(FfiError::new(MpgStatus::BufferTooSmall, format!("{what} holds {got} floats, need {want}")));
            }
            Ok(())
        };
        need("obs", e.observations.len(), obs_len)?;
        need("actions", e.actions.len(), actions_len)?;
        if !next_obs.is_null() {
            need("next_obs", e.next_observations.len(), next_obs_len)?;
        }
        // SAFETY: forwarded caller promises; lengths checked above.
        unsafe {
            slice_out(obs, obs_len, "obs")?[..e.observations.len()].copy_from_slice(e.observations);
            slice_out(actions, actions_len, "actions")?[..e.actions.len()].copy_from_slice(e.actions);
            if !next_obs.is_null() {
                slice_out(next_obs, next_obs_len, "next_obs")?[..e.next_observations.len()].copy_from_slice(e.next_observations);
            }
        }
        Ok(())
    }}
}

/// Free a dataset. NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_dataset_free(ds: *mut MpgDataset) {
    // SAFETY: the handle came from mpg_dataset_generate/load and is freed once (caller's promise).
    unsafe { free_box(ds) }
}
