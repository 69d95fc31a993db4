//! `MpgEnv` and `MpgPolicy`: one environment, and a policy (the scripted expert or random).

use std::ffi::c_char;

use mpg_envs::{Env, Policy};

use crate::handle::{Castable, OwnershipBox, free_box, set_boxed, try_mut, try_ref};
use crate::{
    FfiError, MpgStatus, check_len, opt_str_arg, out_arg, slice_arg, slice_out, str_arg, write_str,
};

/// One environment. Not safe for concurrent use: one thread at a time per handle.
pub struct MpgEnv {
    _private: [u8; 0],
}

/// What an [`MpgEnv`] points to.
pub(crate) struct EnvInner {
    env: Box<dyn Env>,
    /// Steps are computed here first, so the caller's buffer is written only on success.
    scratch: Vec<f32>,
}

impl Castable for MpgEnv {
    type RustType = EnvInner;
    type Ownership = OwnershipBox;
    const NAME: &'static str = "env";
}

/// What a step returned besides the observation.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct MpgStepInfo {
    /// The env's own reward.
    pub reward: f32,
    /// The episode ended inside the MDP.
    pub terminated: bool,
    /// The episode was cut at the horizon.
    pub truncated: bool,
    /// The state reached solves the task.
    pub success: bool,
}

/// A policy acting on observations. Not safe for concurrent use.
pub struct MpgPolicy {
    _private: [u8; 0],
}

/// What an [`MpgPolicy`] points to.
pub(crate) struct PolicyInner {
    policy: Box<dyn Policy>,
    obs_dim: usize,
    act_dim: usize,
}

impl Castable for MpgPolicy {
    type RustType = PolicyInner;
    type Ownership = OwnershipBox;
    const NAME: &'static str = "policy";
}

/// Make environment `id` with options as JSON (`options_json` may be NULL or "" for the
/// defaults; unknown fields are an error). On success `*out` owns the env: free it with
/// [`mpg_env_free`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_new(
    id: *const c_char,
    options_json: *const c_char,
    out: *mut *mut MpgEnv,
) -> MpgStatus {
    ffi_boundary! {{
        let out = out_arg(out, "out")?;
        // SAFETY: forwarded caller promises.
        let id = unsafe { str_arg(id, "id")? };
        let opts = unsafe { opt_str_arg(options_json, "options_json")? };
        let env = mpg_envs::make_json(id, opts)?;
        let scratch = vec![0.0; env.spec().obs_dim()];
        set_boxed(out, EnvInner { env, scratch });
        Ok(())
    }}
}

/// Free an env made by [`mpg_env_new`]. NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_free(env: *mut MpgEnv) {
    // SAFETY: the handle came from mpg_env_new and is freed once (caller's promise).
    unsafe { free_box(env) }
}

/// Sizes of an env's buffers.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct MpgEnvDims {
    /// Observation length (floats).
    pub obs_dim: usize,
    /// Action length (floats; 1 for a discrete action holding the index).
    pub act_dim: usize,
    /// Number of extra info values ([`mpg_env_info`]).
    pub info_dim: usize,
    /// Number of discrete actions, or 0 for a continuous (box) action space.
    pub num_actions: usize,
    /// Steps before truncation.
    pub horizon: u32,
}

/// Write the buffer sizes of `env` into `*out`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_dims(env: *const MpgEnv, out: *mut MpgEnvDims) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let out = out_arg(out, "out")?;
        let s = e.env.spec();
        *out = MpgEnvDims {
            obs_dim: s.obs_dim(),
            act_dim: s.act_dim(),
            info_dim: s.info_keys.len(),
            num_actions: match s.action_space {
                mpg_envs::Space::Discrete { n } => n as usize,
                mpg_envs::Space::Box { .. } => 0,
            },
            horizon: s.horizon,
        };
        Ok(())
    }}
}

/// Copy the env's spec as JSON into `buf` (see [`crate::mpg_registry_spec_json`]).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_spec_json(
    env: *const MpgEnv,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let json = serde_json::to_string(e.env.spec())
            .map_err(|err| FfiError::new(MpgStatus::Format, err.to_string()))?;
        // SAFETY: forwarded caller promises.
        unsafe { write_str(&json, buf, len, out_len) }
    }}
}

/// Start an episode seeded with `seed`; write the first observation into `obs`
/// (`obs_len` must equal `obs_dim`).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_reset(
    env: *mut MpgEnv,
    seed: u64,
    obs: *mut f32,
    obs_len: usize,
) -> MpgStatus {
    // SAFETY: forwarded caller promises.
    unsafe { reset(env, Some(seed), obs, obs_len) }
}

/// Start an episode continuing the env's random stream (no new seed).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_reset_unseeded(
    env: *mut MpgEnv,
    obs: *mut f32,
    obs_len: usize,
) -> MpgStatus {
    // SAFETY: forwarded caller promises.
    unsafe { reset(env, None, obs, obs_len) }
}

unsafe fn reset(env: *mut MpgEnv, seed: Option<u64>, obs: *mut f32, obs_len: usize) -> MpgStatus {
    ffi_boundary! {{
        let e = try_mut(env)?;
        check_len("obs_len", e.scratch.len(), obs_len)?;
        // SAFETY: forwarded caller promises.
        let obs = unsafe { slice_out(obs, obs_len, "obs")? };
        e.env.reset(seed, &mut e.scratch)?;
        obs.copy_from_slice(&e.scratch);
        Ok(())
    }}
}

/// Apply `action` (`action_len == act_dim`; a discrete action is its index as a float). On
/// success the next observation is written into `obs` and `*info` is filled. Stepping after
/// the episode ended (terminated or truncated) is `MPG_STATUS_INVALID_STATE`: reset first.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_step(
    env: *mut MpgEnv,
    action: *const f32,
    action_len: usize,
    obs: *mut f32,
    obs_len: usize,
    info: *mut MpgStepInfo,
) -> MpgStatus {
    ffi_boundary! {{
        let e = try_mut(env)?;
        let info = out_arg(info, "info")?;
        check_len("obs_len", e.scratch.len(), obs_len)?;
        // SAFETY: forwarded caller promises.
        let action = unsafe { slice_arg(action, action_len, "action")? };
        let obs = unsafe { slice_out(obs, obs_len, "obs")? };
        let r = e.env.step(action, &mut e.scratch)?;
        obs.copy_from_slice(&e.scratch);
        *info = MpgStepInfo {
            reward: r.reward,
            terminated: r.terminated,
            truncated: r.truncated,
            success: r.success,
        };
        Ok(())
    }}
}

/// Write the extra info values of the last reset or step (`len == info_dim`, see
/// [`mpg_env_info_key`] for their names).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_info(env: *const MpgEnv, out: *mut f32, len: usize) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let n = e.env.spec().info_keys.len();
        check_len("info len", n, len)?;
        let mut tmp = vec![0.0; n];
        e.env.info(&mut tmp)?;
        // SAFETY: forwarded caller promises.
        unsafe { slice_out(out, len, "out")? }.copy_from_slice(&tmp);
        Ok(())
    }}
}

/// Copy the name of info value `index` into `buf`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_info_key(
    env: *const MpgEnv,
    index: usize,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let keys = &e.env.spec().info_keys;
        let k = keys.get(index).ok_or_else(|| {
            FfiError::new(MpgStatus::InvalidArgument, format!("info index {index} is past the {} keys", keys.len()))
        })?;
        // SAFETY: forwarded caller promises.
        unsafe { write_str(k, buf, len, out_len) }
    }}
}

/// Draw the current state into `rgb` (`len == width * height * 3`, row-major from the top
/// left). `MPG_STATUS_NOT_IMPLEMENTED` for envs that do not render.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_env_render_rgb(
    env: *const MpgEnv,
    width: u32,
    height: u32,
    rgb: *mut u8,
    len: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let need = width as usize * height as usize * 3;
        if len < need {
            return Err(FfiError::new(MpgStatus::BufferTooSmall, format!("RGB buffer of {len} bytes, need {need}")));
        }
        let mut tmp = vec![0u8; need];
        e.env.render_rgb(width, height, &mut tmp)?;
        // SAFETY: forwarded caller promises.
        unsafe { slice_out(rgb, need, "rgb")? }.copy_from_slice(&tmp);
        Ok(())
    }}
}

/// A new instance of `env`'s scripted expert, or (with `random` true) a uniformly random policy
/// for its action space. Free with [`mpg_policy_free`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_policy_new(
    env: *const MpgEnv,
    random: bool,
    out: *mut *mut MpgPolicy,
) -> MpgStatus {
    ffi_boundary! {{
        let e = try_ref(env)?;
        let out = out_arg(out, "out")?;
        let spec = e.env.spec();
        let policy: Box<dyn Policy> = if random {
            Box::new(mpg_envs::RandomPolicy::new(spec))
        } else {
            e.env.expert()?
        };
        set_boxed(out, PolicyInner { policy, obs_dim: spec.obs_dim(), act_dim: spec.act_dim() });
        Ok(())
    }}
}

/// Reseed a policy at the start of an episode (use the env's reset seed to reproduce the
/// datasets and the CLI exactly).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_policy_reset(policy: *mut MpgPolicy, seed: u64) -> MpgStatus {
    ffi_boundary! {{
        let p = try_mut(policy)?;
        p.policy.reset(seed);
        Ok(())
    }}
}

/// Write the policy's action for `obs` into `action`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_policy_act(
    policy: *mut MpgPolicy,
    obs: *const f32,
    obs_len: usize,
    action: *mut f32,
    action_len: usize,
) -> MpgStatus {
    ffi_boundary! {{
        let p = try_mut(policy)?;
        check_len("obs_len", p.obs_dim, obs_len)?;
        check_len("action_len", p.act_dim, action_len)?;
        // SAFETY: forwarded caller promises.
        let obs = unsafe { slice_arg(obs, obs_len, "obs")? };
        if obs.iter().any(|v| !v.is_finite()) {
            return Err(FfiError::new(MpgStatus::InvalidArgument, "obs contains NaN or infinity"));
        }
        let mut tmp = vec![0.0; p.act_dim];
        p.policy.act(obs, &mut tmp)?;
        unsafe { slice_out(action, action_len, "action")? }.copy_from_slice(&tmp);
        Ok(())
    }}
}

/// Free a policy. NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_policy_free(policy: *mut MpgPolicy) {
    // SAFETY: the handle came from mpg_policy_new and is freed once (caller's promise).
    unsafe { free_box(policy) }
}
