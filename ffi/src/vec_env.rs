//! `MpgVecEnv`: N envs of one id stepped together on the thread pool.

use std::ffi::c_char;

use mpg_envs::{AutoReset, VecEnv, VecEnvConfig};

use crate::handle::{Castable, OwnershipBox, free_box, set_boxed, try_mut, try_ref};
use crate::reward::MpgReward;
use crate::{
    FfiError, FfiResult, MpgStatus, check_len, opt_str_arg, out_arg, slice_arg, slice_out, str_arg,
};

/// N envs stepped together. Not safe for concurrent use: one thread at a time per handle (the
/// handle uses its own worker threads inside each call).
pub struct MpgVecEnv {
    _private: [u8; 0],
}

/// What an [`MpgVecEnv`] points to.
pub(crate) struct VecEnvInner {
    inner: VecEnv,
    learned: Option<Learned>,
}

impl Castable for MpgVecEnv {
    type RustType = VecEnvInner;
    type Ownership = OwnershipBox;
    const NAME: &'static str = "vec_env";
}

/// A reward model attached to a VecEnv, and the buffers its scoring reuses every step.
struct Learned {
    model: std::sync::Arc<std::sync::RwLock<mpg_reward::RewardModel>>,
    prev_obs: Vec<f32>,
    next_obs: Vec<f32>,
    dones: Vec<f32>,
    scores: mpg_reward::Scores,
    rewards: Vec<f32>,
}

/// What happens to an env whose episode ended.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpgAutoreset {
    /// The step after the end resets the env and ignores its action (gymnasium's default).
    NextStep = 0,
    /// Reset inside the ending step; the last observation is kept for [`mpg_vec_env_final_obs`].
    SameStep = 1,
    /// No autoreset: reset ended envs yourself with [`mpg_vec_env_reset_masked`].
    Disabled = 2,
}

/// Creation parameters. Set `struct_size = sizeof(MpgVecEnvConfig)`: fields may be appended in
/// later minor versions, and the size tells the library which ones the caller knows.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct MpgVecEnvConfig {
    /// `sizeof(MpgVecEnvConfig)` as compiled by the caller.
    pub struct_size: u32,
    /// An [`MpgAutoreset`] value. A plain integer on purpose: a C caller can store any value
    /// in an enum field, and an out-of-range one must be an error here, not undefined behaviour.
    pub autoreset: u32,
    /// Worker threads; 0 means one per core; more than 256 is `MPG_STATUS_INVALID_OPTIONS`.
    pub num_threads: u32,
}

/// The default config (NEXT_STEP, one thread per core) with `struct_size` filled in.
#[unsafe(no_mangle)]
pub extern "C" fn mpg_vec_env_config_default() -> MpgVecEnvConfig {
    MpgVecEnvConfig {
        struct_size: std::mem::size_of::<MpgVecEnvConfig>() as u32,
        autoreset: MpgAutoreset::NextStep as u32,
        num_threads: 0,
    }
}

/// Make `num_envs` envs of `id` with options JSON (NULL for defaults) and `config` (NULL for
/// [`mpg_vec_env_config_default`]). Free with [`mpg_vec_env_free`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_new(
    id: *const c_char,
    options_json: *const c_char,
    num_envs: usize,
    config: *const MpgVecEnvConfig,
    out: *mut *mut MpgVecEnv,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let id = unsafe { str_arg(id, "id")? };
        let opts = mpg_envs::EnvOptions::from_json(unsafe { opt_str_arg(options_json, "options_json")? })?;
        // SAFETY: a non-NULL config points to at least struct_size bytes (caller's promise).
        let cfg = match unsafe { config.as_ref() } {
            None => mpg_vec_env_config_default(),
            Some(c) => {
                if (c.struct_size as usize) < std::mem::size_of::<MpgVecEnvConfig>() {
                    return Err(FfiError::new(MpgStatus::InvalidArgument, format!(
                        "config.struct_size is {}, expected at least {}", c.struct_size, std::mem::size_of::<MpgVecEnvConfig>())));
                }
                *c
            }
        };
        let autoreset = match cfg.autoreset {
            0 => AutoReset::NextStep,
            1 => AutoReset::SameStep,
            2 => AutoReset::Disabled,
            other => return Err(FfiError::new(MpgStatus::InvalidArgument, format!("unknown autoreset mode {other}"))),
        };
        let inner = VecEnv::new(id, &opts, num_envs, VecEnvConfig {
            autoreset,
            num_threads: cfg.num_threads as usize,
            serial: None,
        })?;
        set_boxed(out, VecEnvInner { inner, learned: None });
        Ok(())
    }}
}

/// Free a VecEnv. NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_free(v: *mut MpgVecEnv) {
    // SAFETY: the handle came from mpg_vec_env_new and is freed once (caller's promise).
    unsafe { free_box(v) }
}

/// Number of envs, observation and action lengths (any out-pointer may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_dims(
    v: *const MpgVecEnv,
    num_envs: *mut usize,
    obs_dim: *mut usize,
    act_dim: *mut usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_ref(v)?;
        // SAFETY: optional out-pointers from the caller.
        unsafe {
            if let Some(n) = num_envs.as_mut() { *n = v.inner.num_envs(); }
            if let Some(d) = obs_dim.as_mut() { *d = v.inner.spec().obs_dim(); }
            if let Some(d) = act_dim.as_mut() { *d = v.inner.spec().act_dim(); }
        }
        Ok(())
    }}
}

/// Reset every env (env `i` seeded with `seed + i`); write the observations
/// (`obs_len == num_envs * obs_dim`).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_reset(
    v: *mut MpgVecEnv,
    seed: u64,
    obs: *mut f32,
    obs_len: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_mut(v)?;
        check_len("obs_len", v.inner.buffers().obs.len(), obs_len)?;
        // SAFETY: forwarded caller promises.
        let obs = unsafe { slice_out(obs, obs_len, "obs")? };
        v.inner.reset(Some(seed))?;
        obs.copy_from_slice(&v.inner.buffers().obs);
        Ok(())
    }}
}

/// Reset the envs where `mask[i]` is true, continuing their random streams; write all
/// observations (rows not reset are unchanged).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_reset_masked(
    v: *mut MpgVecEnv,
    mask: *const bool,
    mask_len: usize,
    obs: *mut f32,
    obs_len: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_mut(v)?;
        check_len("obs_len", v.inner.buffers().obs.len(), obs_len)?;
        // SAFETY: forwarded caller promises.
        let mask = unsafe { slice_arg(mask, mask_len, "mask")? };
        let obs = unsafe { slice_out(obs, obs_len, "obs")? };
        v.inner.reset_masked(mask, None)?;
        obs.copy_from_slice(&v.inner.buffers().obs);
        Ok(())
    }}
}

/// Step every env with its row of `actions` (`actions_len == num_envs * act_dim`). Writes
/// `obs` (`num_envs * obs_dim`) and `n == num_envs` values into each of `rewards`,
/// `terminated`, `truncated`, `success`. A bad batch (wrong length, a NaN anywhere) is
/// rejected whole and changes no env.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_step(
    v: *mut MpgVecEnv,
    actions: *const f32,
    actions_len: usize,
    obs: *mut f32,
    obs_len: usize,
    rewards: *mut f32,
    terminated: *mut bool,
    truncated: *mut bool,
    success: *mut bool,
    n: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_mut(v)?;
        let num = v.inner.num_envs();
        check_len("obs_len", v.inner.buffers().obs.len(), obs_len)?;
        check_len("n (num_envs)", num, n)?;
        // SAFETY: forwarded caller promises.
        let actions = unsafe { slice_arg(actions, actions_len, "actions")? };
        let obs = unsafe { slice_out(obs, obs_len, "obs")? };
        let rewards = unsafe { slice_out(rewards, n, "rewards")? };
        let terminated = unsafe { slice_out(terminated, n, "terminated")? };
        let truncated = unsafe { slice_out(truncated, n, "truncated")? };
        let success = unsafe { slice_out(success, n, "success")? };
        if let Some(l) = v.learned.as_mut() {
            l.prev_obs.copy_from_slice(&v.inner.buffers().obs);
        }
        v.inner.step(actions)?;
        if let Some(l) = v.learned.as_mut() {
            score_learned(&v.inner, l, actions)?;
        }
        let b = v.inner.buffers();
        obs.copy_from_slice(&b.obs);
        rewards.copy_from_slice(&b.rewards);
        terminated.copy_from_slice(&b.terminated);
        truncated.copy_from_slice(&b.truncated);
        success.copy_from_slice(&b.success);
        Ok(())
    }}
}

/// After a SAME_STEP step: the last observation of each episode that ended in it
/// (`obs_len == num_envs * obs_dim`; rows are meaningful where `has_final[i]`), and for
/// NEXT_STEP whether each env's last step was an autoreset (`was_reset`, may be NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_final_obs(
    v: *const MpgVecEnv,
    obs: *mut f32,
    obs_len: usize,
    has_final: *mut bool,
    was_reset: *mut bool,
    n: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_ref(v)?;
        let b = v.inner.buffers();
        check_len("obs_len", b.final_obs.len(), obs_len)?;
        check_len("n (num_envs)", v.inner.num_envs(), n)?;
        // SAFETY: forwarded caller promises.
        unsafe { slice_out(obs, obs_len, "obs")? }.copy_from_slice(&b.final_obs);
        unsafe { slice_out(has_final, n, "has_final")? }.copy_from_slice(&b.has_final);
        if !was_reset.is_null() {
            unsafe { slice_out(was_reset, n, "was_reset")? }.copy_from_slice(&b.was_reset);
        }
        Ok(())
    }}
}

fn score_learned(inner: &VecEnv, l: &mut Learned, actions: &[f32]) -> FfiResult {
    let b = inner.buffers();
    let od = inner.spec().obs_dim();
    l.next_obs.copy_from_slice(&b.obs);
    for i in 0..inner.num_envs() {
        // SAME_STEP: the transition ended in the episode's last observation, not the reset one.
        if b.has_final[i] {
            l.next_obs[i * od..(i + 1) * od].copy_from_slice(&b.final_obs[i * od..(i + 1) * od]);
        }
        l.dones[i] = if b.terminated[i] { 1.0 } else { 0.0 };
    }
    let model = l.model.read().map_err(|_| FfiError::poisoned())?;
    model.score(&l.prev_obs, actions, &l.next_obs, &l.dones, &mut l.scores)?;
    for i in 0..inner.num_envs() {
        // NEXT_STEP: a reset step is no transition, so it earns no learned reward.
        l.rewards[i] = if b.was_reset[i] {
            0.0
        } else {
            l.scores.reward[i]
        };
    }
    Ok(())
}

/// Attach a reward model (NULL detaches): from then on every [`mpg_vec_env_step`] also scores
/// its transitions, read with [`mpg_vec_env_learned_rewards`]. The VecEnv keeps its own
/// reference, so the reward handle may be freed first; updates made through the handle are
/// seen by the next step.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_set_reward(
    v: *mut MpgVecEnv,
    reward: *const MpgReward,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_mut(v)?;
        if reward.is_null() {
            v.learned = None;
            return Ok(());
        }
        let r = try_ref(reward)?;
        {
            let m = r.model.read().map_err(|_| FfiError::new(MpgStatus::Panic, "the reward model was poisoned"))?;
            let (s, ms) = (v.inner.spec(), m.spec());
            if (s.obs_dim(), s.act_dim()) != (ms.obs_dim(), ms.act_dim()) {
                return Err(FfiError::new(MpgStatus::Shape, format!(
                    "reward model for {} ({}-d obs, {}-d actions) does not fit {} ({}, {})",
                    ms.id, ms.obs_dim(), ms.act_dim(), s.id, s.obs_dim(), s.act_dim())));
            }
        }
        let n = v.inner.num_envs();
        let od = v.inner.spec().obs_dim();
        v.learned = Some(Learned {
            model: r.model.clone(),
            prev_obs: vec![0.0; n * od],
            next_obs: vec![0.0; n * od],
            dones: vec![0.0; n],
            scores: mpg_reward::Scores::new(),
            rewards: vec![0.0; n],
        });
        Ok(())
    }}
}

/// The learned rewards of the last step (`n == num_envs`); `MPG_STATUS_INVALID_STATE` when no
/// reward is attached.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_vec_env_learned_rewards(
    v: *const MpgVecEnv,
    out: *mut f32,
    n: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let v = try_ref(v)?;
        let l = v.learned.as_ref().ok_or_else(|| FfiError::new(MpgStatus::InvalidState, "no reward model is attached (mpg_vec_env_set_reward)"))?;
        check_len("n (num_envs)", v.inner.num_envs(), n)?;
        // SAFETY: forwarded caller promises.
        unsafe { slice_out(out, n, "out")? }.copy_from_slice(&l.rewards);
        Ok(())
    }}
}
