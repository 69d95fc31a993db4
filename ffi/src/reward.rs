//! `MpgReward`: the learned reward as a plugin for a C training loop.

use std::ffi::c_char;
use std::path::Path;
use std::sync::{Arc, RwLock};

use mpg_reward::{RewardConfig, RewardModel, Scores, Stats, check_train_steps, check_update_steps};

use crate::dataset::MpgDataset;
use crate::handle::{Castable, OwnershipBox, free_box, set_boxed, try_opt_ref, try_ref};
use crate::{FfiError, FfiResult, MpgStatus, opt_str_arg, out_arg, slice_arg, slice_out, str_arg};

/// A reward model. `mpg_reward_score` may be called from several threads at once;
/// `pretrain`, `observe`, `update` and `load` need exclusive use of the handle.
pub struct MpgReward {
    _private: [u8; 0],
}

/// What an [`MpgReward`] points to. The model is shared: a VecEnv it is attached to keeps a
/// reference of its own.
pub(crate) struct RewardInner {
    pub(crate) model: Arc<RwLock<RewardModel>>,
    scores: std::sync::Mutex<Scores>,
}

impl RewardInner {
    fn new(model: RewardModel) -> RewardInner {
        RewardInner {
            model: Arc::new(RwLock::new(model)),
            scores: Default::default(),
        }
    }
}

impl Castable for MpgReward {
    type RustType = RewardInner;
    type Ownership = OwnershipBox;
    const NAME: &'static str = "reward";
}

/// What a pretraining or update call did. Losses and accuracies are NaN when the call took no
/// step of that network.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct MpgRewardStats {
    /// Discriminator gradient steps taken.
    pub disc_steps: usize,
    /// Proximity gradient steps taken.
    pub prox_steps: usize,
    /// Mean discriminator loss.
    pub disc_loss: f32,
    /// Mean discriminator accuracy.
    pub disc_accuracy: f32,
    /// Mean proximity loss.
    pub prox_loss: f32,
    /// Policy states relabelled as expert.
    pub relabelled: usize,
    /// Expert states available to the proximity.
    pub expert_states: usize,
    /// Policy transitions held.
    pub policy_transitions: usize,
    /// Wall-clock seconds of the call.
    pub seconds: f64,
}

impl From<&Stats> for MpgRewardStats {
    fn from(s: &Stats) -> Self {
        MpgRewardStats {
            disc_steps: s.disc_steps,
            prox_steps: s.prox_steps,
            disc_loss: s.disc_loss.unwrap_or(f32::NAN),
            disc_accuracy: s.disc_accuracy.unwrap_or(f32::NAN),
            prox_loss: s.prox_loss.unwrap_or(f32::NAN),
            relabelled: s.relabelled,
            expert_states: s.expert_states,
            policy_transitions: s.policy_transitions,
            seconds: s.seconds,
        }
    }
}

type Batch<'a> = (&'a [f32], &'a [f32], &'a [f32], &'a [f32]);

/// Borrow the four input buffers of a batch of transitions.
#[allow(clippy::too_many_arguments)]
unsafe fn transitions<'a>(
    obs: *const f32,
    obs_len: usize,
    actions: *const f32,
    actions_len: usize,
    next_obs: *const f32,
    next_obs_len: usize,
    dones: *const f32,
    n: usize,
) -> FfiResult<Batch<'a>> {
    // SAFETY: the caller promises each pointer has its stated length.
    unsafe {
        Ok((
            slice_arg(obs, obs_len, "obs")?,
            slice_arg(actions, actions_len, "actions")?,
            slice_arg(next_obs, next_obs_len, "next_obs")?,
            slice_arg(dones, n, "dones")?,
        ))
    }
}

/// Make a reward model of `method` (`"mpg"`, `"gail"`, ...; NULL to take the method from
/// `config_json`) for env `env_id`, with hyperparameters as JSON (NULL or "" for the paper's
/// defaults), the target-task demos `target` and the multi-task pool `pool` (NULL for none).
/// The datasets are copied; free them when you like.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_new(
    method: *const c_char,
    env_id: *const c_char,
    config_json: *const c_char,
    target: *const MpgDataset,
    pool: *const MpgDataset,
    seed: u64,
    out: *mut *mut MpgReward,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let env_id = unsafe { str_arg(env_id, "env_id")? };
        let cfg_text = unsafe { opt_str_arg(config_json, "config_json")? };
        let mut config = if cfg_text.trim().is_empty() {
            RewardConfig::default()
        } else {
            RewardConfig::from_json(cfg_text)?
        };
        if !method.is_null() {
            let m = unsafe { str_arg(method, "method")? };
            config.method = m.parse()?;
        }
        let target = &try_ref(target)?.data;
        let empty = mpg_envs::dataset::Dataset::default();
        let pool = match try_opt_ref(pool) { Some(p) => &p.data, None => &empty };
        let spec = mpg_envs::registry::spec(env_id, &Default::default())?;
        let model = RewardModel::new(config, &spec, target, pool, seed)?;
        set_boxed(out, RewardInner::new(model));
        Ok(())
    }}
}

/// Free a reward model. NULL is a no-op. A VecEnv given this reward keeps its own reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_free(r: *mut MpgReward) {
    // SAFETY: the handle came from mpg_reward_new/load and is freed once (caller's promise).
    unsafe { free_box(r) }
}

/// Pretrain on the demos for `steps` steps (`1..=100000`, else `MPG_STATUS_INVALID_ARGUMENT`);
/// `*stats` (may be NULL) receives what was done.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_pretrain(
    r: *mut MpgReward,
    steps: usize,
    stats: *mut MpgRewardStats,
) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        let steps = check_train_steps(steps)?;
        let s = r.model.write().map_err(|_| FfiError::poisoned())?.pretrain(steps, &mut |_, _| {})?;
        // SAFETY: optional out-pointer.
        if let Some(o) = unsafe { stats.as_mut() } { *o = (&s).into(); }
        Ok(())
    }}
}

/// Feed `n` policy transitions: `obs` and `next_obs` (`n * obs_dim`), `actions`
/// (`n * act_dim`), `dones` (`n`, 1.0 where the episode terminated).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_observe(
    r: *mut MpgReward,
    obs: *const f32,
    obs_len: usize,
    actions: *const f32,
    actions_len: usize,
    next_obs: *const f32,
    next_obs_len: usize,
    dones: *const f32,
    n: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        // SAFETY: forwarded caller promises.
        let (o, a, no, d) = unsafe {
            transitions(obs, obs_len, actions, actions_len, next_obs, next_obs_len, dones, n)?
        };
        r.model.write().map_err(|_| FfiError::poisoned())?.observe(o, a, no, d)?;
        Ok(())
    }}
}

/// Run `steps` update steps (`1..=100000`, as [`mpg_reward_pretrain`]) on the observed
/// transitions; `*stats` (may be NULL) receives the losses and accuracies.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_update(
    r: *mut MpgReward,
    steps: usize,
    stats: *mut MpgRewardStats,
) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        let steps = check_train_steps(steps)?;
        let s = r.model.write().map_err(|_| FfiError::poisoned())?.update(steps)?;
        // SAFETY: optional out-pointer.
        if let Some(o) = unsafe { stats.as_mut() } { *o = (&s).into(); }
        Ok(())
    }}
}

/// [`mpg_reward_update`] with separate counts: `disc_steps` discriminator steps, then the
/// relabelling, then `prox_steps` proximity steps (each `0..=100000`, not both 0). The
/// proximity may train on more of a rollout than the discriminator does, e.g. 10 and 40.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_update_steps(
    r: *mut MpgReward,
    disc_steps: usize,
    prox_steps: usize,
    stats: *mut MpgRewardStats,
) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        let (disc, prox) = check_update_steps(disc_steps, prox_steps)?;
        let s = r
            .model
            .write()
            .map_err(|_| FfiError::poisoned())?
            .update_steps(disc, prox, &|| false)?;
        // SAFETY: optional out-pointer.
        if let Some(o) = unsafe { stats.as_mut() } { *o = (&s).into(); }
        Ok(())
    }}
}

/// Score `n` transitions (inputs as [`mpg_reward_observe`]). Writes `n` values into `rewards`,
/// and into `discriminator`, `proximity` and `proximity_next` when they are not NULL.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_score(
    r: *const MpgReward,
    obs: *const f32,
    obs_len: usize,
    actions: *const f32,
    actions_len: usize,
    next_obs: *const f32,
    next_obs_len: usize,
    dones: *const f32,
    n: usize,
    rewards: *mut f32,
    discriminator: *mut f32,
    proximity: *mut f32,
    proximity_next: *mut f32,
) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        // SAFETY: forwarded caller promises.
        let (o, a, no, d) = unsafe {
            transitions(obs, obs_len, actions, actions_len, next_obs, next_obs_len, dones, n)?
        };
        let rewards = unsafe { slice_out(rewards, n, "rewards")? };
        let model = r.model.read().map_err(|_| FfiError::poisoned())?;
        // One scratch per handle; a concurrent caller gets its own instead of waiting.
        let mut local;
        let mut guard = r.scores.try_lock().ok();
        let scores: &mut Scores = match guard.as_deref_mut() {
            Some(s) => s,
            None => { local = Scores::new(); &mut local }
        };
        model.score(o, a, no, d, scores)?;
        rewards.copy_from_slice(&scores.reward);
        for (ptr, src) in [(discriminator, &scores.discriminator), (proximity, &scores.proximity), (proximity_next, &scores.proximity_next)] {
            if !ptr.is_null() {
                unsafe { slice_out(ptr, n, "component")? }.copy_from_slice(src);
            }
        }
        Ok(())
    }}
}

/// Save a checkpoint into directory `dir` (atomically; an earlier checkpoint there survives a
/// crash mid-save).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_save(r: *const MpgReward, dir: *const c_char) -> MpgStatus {
    ffi_boundary! {{
        let r = try_ref(r)?;
        // SAFETY: forwarded caller promises.
        let dir = unsafe { str_arg(dir, "dir")? };
        r.model.read().map_err(|_| FfiError::poisoned())?.save(Path::new(dir))?;
        Ok(())
    }}
}

/// Load a checkpoint saved by [`mpg_reward_save`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_reward_load(
    dir: *const c_char,
    out: *mut *mut MpgReward,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let dir = unsafe { str_arg(dir, "dir")? };
        let model = RewardModel::load(Path::new(dir))?;
        set_boxed(out, RewardInner::new(model));
        Ok(())
    }}
}
