//! # mpg-ffi: the stable C ABI of MPG
//!
//! Builds `libmpg.so` (soname `libmpg.so.<major>`) and `libmpg.a`; the header
//! `include/mpg.h` is generated from this crate by a pinned cbindgen and committed.
//!
//! Conventions (modelled on rustls-ffi):
//! - Opaque handles (`MpgEnv`, `MpgVecEnv`, `MpgPolicy`, `MpgDataset`) made by
//!   `mpg_<noun>_new`-style functions and released by `mpg_<noun>_free`; freeing NULL is a no-op.
//! - Every fallible function returns an [`MpgStatus`]; on failure
//!   [`mpg_last_error_message`] gives a thread-local message. Outputs go through out-pointers and
//!   are written only on success; every buffer comes with its length, and a short buffer is
//!   an error (`MPG_STATUS_BUFFER_TOO_SMALL` or `MPG_STATUS_SHAPE`), never an overflow.
//! - No panic crosses the boundary: every body runs inside the `ffi_boundary!` macro, and every
//!   `mpg_*_free` is the one panic-safe free of `handle.rs` (which also does every handle cast).
//! - Errors map onto statuses, and the last message is kept, in one place: `error.rs`.
//! - Threading: a handle must not be used from two threads at once; distinct handles are
//!   independent and may be used from different threads.
//!
//! ```c
//! MpgEnv *env = NULL;
//! if (mpg_env_new("MPG-Maze2D-v0", NULL, &env) != MPG_STATUS_OK) { /* mpg_last_error_message */ }
//! float obs[12]; MpgStepInfo info;
//! mpg_env_reset(env, 7, obs, 12);
//! float a[2] = {0.5f, 0.0f};
//! mpg_env_step(env, a, 2, obs, 12, &info);
//! mpg_env_free(env);
//! ```

#![warn(missing_docs)]
// Every exported function checks its pointers before use; the unsafety is in the C caller's
// promise that non-NULL pointers point to buffers of the stated length.
#![allow(clippy::missing_safety_doc)]

use std::ffi::{CStr, c_char};

#[macro_use]
mod boundary;
pub mod dataset;
pub mod env;
mod error;
mod handle;
pub mod reward;
pub mod vec_env;

pub(crate) use error::{FfiError, FfiResult};
pub use error::{MPG_ERROR_MESSAGE_MAX, MpgStatus};

/// Major version of the ABI: bumped on any incompatible change.
pub const MPG_ABI_VERSION_MAJOR: u32 = 0;
/// Minor version of the ABI: bumped when functions or fields are added.
pub const MPG_ABI_VERSION_MINOR: u32 = 2;

/// Borrow a NUL-terminated UTF-8 string argument.
pub(crate) unsafe fn str_arg<'a>(p: *const c_char, what: &str) -> FfiResult<&'a str> {
    if p.is_null() {
        return Err(FfiError::null(what));
    }
    // SAFETY: the caller promises a NUL-terminated string.
    let s = unsafe { CStr::from_ptr(p) };
    s.to_str().map_err(|_| {
        FfiError::new(
            MpgStatus::InvalidArgument,
            format!("{what} is not valid UTF-8"),
        )
    })
}

/// Borrow an optional NUL-terminated UTF-8 string (NULL means "").
pub(crate) unsafe fn opt_str_arg<'a>(p: *const c_char, what: &str) -> FfiResult<&'a str> {
    if p.is_null() {
        Ok("")
    } else {
        // SAFETY: forwarded from the caller.
        unsafe { str_arg(p, what) }
    }
}

/// A length from C that no buffer of `T` can have (more than `isize::MAX` bytes) is a shape
/// error before any slice is made of it: a slice that long does not exist.
fn check_buffer_len<T>(len: usize, what: &str) -> FfiResult {
    match len.checked_mul(std::mem::size_of::<T>()) {
        Some(bytes) if bytes <= isize::MAX as usize => Ok(()),
        _ => Err(FfiError::new(
            MpgStatus::Shape,
            format!("{what}: a length of {len} elements is larger than any buffer"),
        )),
    }
}

/// Borrow `len` elements at `p`; NULL is allowed only for `len == 0`.
pub(crate) unsafe fn slice_arg<'a, T>(p: *const T, len: usize, what: &str) -> FfiResult<&'a [T]> {
    check_buffer_len::<T>(len, what)?;
    if p.is_null() {
        if len == 0 {
            return Ok(&[]);
        }
        return Err(FfiError::null(what));
    }
    // SAFETY: the caller promises `len` readable elements.
    Ok(unsafe { std::slice::from_raw_parts(p, len) })
}

/// Borrow `len` writable elements at `p`.
pub(crate) unsafe fn slice_out<'a, T>(p: *mut T, len: usize, what: &str) -> FfiResult<&'a mut [T]> {
    check_buffer_len::<T>(len, what)?;
    if p.is_null() {
        if len == 0 {
            return Ok(&mut []);
        }
        return Err(FfiError::null(what));
    }
    // SAFETY: the caller promises `len` writable elements.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, len) })
}

/// Check an output pointer.
pub(crate) fn out_arg<'a, T>(p: *mut T, what: &str) -> FfiResult<&'a mut T> {
    // SAFETY: non-NULL out-pointers are valid for a write by the caller's promise.
    unsafe { p.as_mut() }.ok_or_else(|| FfiError::null(what))
}

/// A length argument `what` must be `expected`; anything else is `MPG_STATUS_SHAPE`.
pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> FfiResult {
    if expected != got {
        return Err(mpg_envs::EnvError::Shape {
            what,
            expected,
            got,
        }
        .into());
    }
    Ok(())
}

/// Copy `s` NUL-terminated into `buf` (`len` bytes); `out_len` (optional) receives the string
/// length without the NUL. A short buffer is `BufferTooSmall` with `out_len` still set.
pub(crate) unsafe fn write_str(
    s: &str,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> FfiResult {
    // SAFETY: optional out-pointer from the caller.
    if let Some(o) = unsafe { out_len.as_mut() } {
        *o = s.len();
    }
    if len < s.len() + 1 {
        return Err(FfiError::new(
            MpgStatus::BufferTooSmall,
            format!(
                "buffer of {len} bytes is too small for {} bytes plus NUL",
                s.len()
            ),
        ));
    }
    // SAFETY: `buf` has at least `len` bytes, checked above to fit s + NUL.
    let out = unsafe { slice_out(buf as *mut u8, len, "buffer")? };
    out[..s.len()].copy_from_slice(s.as_bytes());
    out[s.len()] = 0;
    Ok(())
}

/// `(major << 16) | minor` of the ABI this library implements. Compare the major version
/// with `MPG_ABI_VERSION_MAJOR` from the header you compiled against.
#[unsafe(no_mangle)]
pub extern "C" fn mpg_abi_version() -> u32 {
    (MPG_ABI_VERSION_MAJOR << 16) | MPG_ABI_VERSION_MINOR
}

/// The library's version string (static; never free it).
#[unsafe(no_mangle)]
pub extern "C" fn mpg_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr() as *const c_char
}

/// A static, NUL-terminated name of a status code (never free it); "unknown status" for a
/// value that is not an [`MpgStatus`]. Takes the integer, since a C caller may pass any value.
#[unsafe(no_mangle)]
pub extern "C" fn mpg_status_str(status: u32) -> *const c_char {
    error::status_name(status).as_ptr() as *const c_char
}

/// Copy the calling thread's last error message into `buf` (`len` bytes, NUL-terminated).
/// `out_len` (may be NULL) receives the message length without the NUL, also when the buffer
/// is too small. A message is never longer than `MPG_ERROR_MESSAGE_MAX - 1` bytes, so a buffer
/// of `MPG_ERROR_MESSAGE_MAX` always holds it; a shorter buffer (`len > 0`) receives the
/// message's beginning, NUL-terminated as `snprintf` does, and the call returns
/// `MPG_STATUS_BUFFER_TOO_SMALL`. The message is empty if no call on this thread has failed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_last_error_message(
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    // SAFETY: forwarded caller promises.
    unsafe { error::copy_last_error(buf, len, out_len) }
}

/// Number of registered environment ids.
#[unsafe(no_mangle)]
pub extern "C" fn mpg_registry_len() -> usize {
    std::panic::catch_unwind(|| mpg_envs::registry::entries().len()).unwrap_or(0)
}

/// Copy registered id number `index` (`0..mpg_registry_len()`) into `buf`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_registry_id(
    index: usize,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    ffi_boundary! {{
        let entries = mpg_envs::registry::entries();
        let e = entries.get(index).ok_or_else(|| {
            FfiError::new(MpgStatus::InvalidArgument, format!("index {index} is past the {} ids", entries.len()))
        })?;
        // SAFETY: forwarded caller promises.
        unsafe { write_str(e.id, buf, len, out_len) }
    }}
}

/// Copy the JSON spec of `id` made with `options_json` (NULL or "" for defaults) into `buf`:
/// spaces with bounds, horizon, info keys, metadata.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpg_registry_spec_json(
    id: *const c_char,
    options_json: *const c_char,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    ffi_boundary! {{
        // SAFETY: forwarded caller promises.
        let id = unsafe { str_arg(id, "id")? };
        let opts = unsafe { opt_str_arg(options_json, "options_json")? };
        let env = mpg_envs::make_json(id, opts)?;
        let json = serde_json::to_string(env.spec())
            .map_err(|e| FfiError::new(MpgStatus::Format, e.to_string()))?;
        unsafe { write_str(&json, buf, len, out_len) }
    }}
}
