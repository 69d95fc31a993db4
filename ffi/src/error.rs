//! Errors at the C boundary: the status codes, the mapping of the core's errors onto them, and
//! the calling thread's last error message.
//!
//! Every failure inside the C layer is an [`FfiError`] (a status and a message). The
//! `ffi_boundary!` macro hands it to [`report`], which stores the message for
//! `mpg_last_error_message` and returns the status; a caught panic goes through
//! [`report_panic`] the same way.

use std::any::Any;
use std::cell::RefCell;
use std::ffi::c_char;

/// Result of every fallible function. Values are stable; retired values are never reused.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpgStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullParameter = 7100,
    /// An argument is invalid (NaN, out of range, bad UTF-8).
    InvalidArgument = 7101,
    /// A buffer or batch has the wrong length.
    Shape = 7102,
    /// An output buffer is too small; the needed size is reported where the function says so.
    BufferTooSmall = 7103,
    /// No environment has this id.
    UnknownId = 7104,
    /// Options JSON is malformed or has unknown fields.
    InvalidOptions = 7105,
    /// The call is not valid now (step before reset, after the episode ended).
    InvalidState = 7106,
    /// The feature is not built yet.
    NotImplemented = 7107,
    /// A file is malformed, truncated or inconsistent.
    Format = 7108,
    /// An I/O error.
    Io = 7109,
    /// A scripted expert could not act.
    Expert = 7110,
    /// A panic was caught at the boundary (a bug in MPG; please report it).
    Panic = 7111,
}

/// The static, NUL-terminated name of a status code; "unknown status" for a value that is not
/// an [`MpgStatus`] (a C caller may pass any integer).
pub(crate) fn status_name(status: u32) -> &'static str {
    const NAMES: [(MpgStatus, &str); 13] = [
        (MpgStatus::Ok, "ok\0"),
        (MpgStatus::NullParameter, "null parameter\0"),
        (MpgStatus::InvalidArgument, "invalid argument\0"),
        (MpgStatus::Shape, "wrong length\0"),
        (MpgStatus::BufferTooSmall, "buffer too small\0"),
        (MpgStatus::UnknownId, "unknown environment id\0"),
        (MpgStatus::InvalidOptions, "invalid options\0"),
        (MpgStatus::InvalidState, "invalid call order\0"),
        (MpgStatus::NotImplemented, "not implemented\0"),
        (MpgStatus::Format, "malformed file\0"),
        (MpgStatus::Io, "i/o error\0"),
        (MpgStatus::Expert, "expert failed\0"),
        (MpgStatus::Panic, "internal panic\0"),
    ];
    NAMES
        .iter()
        .find(|(c, _)| *c as u32 == status)
        .map_or("unknown status\0", |(_, n)| n)
}

/// An error inside the C layer: a status and a message.
pub(crate) struct FfiError {
    pub status: MpgStatus,
    pub message: String,
}

impl FfiError {
    pub(crate) fn new(status: MpgStatus, message: impl Into<String>) -> Self {
        FfiError {
            status,
            message: message.into(),
        }
    }

    /// A required pointer argument, `what`, was NULL.
    pub(crate) fn null(what: &str) -> Self {
        FfiError::new(MpgStatus::NullParameter, format!("{what} is NULL"))
    }

    /// A reward model's lock, poisoned by a panic in an earlier call.
    pub(crate) fn poisoned() -> Self {
        FfiError::new(
            MpgStatus::Panic,
            "the reward model was poisoned by an earlier panic",
        )
    }
}

impl From<mpg_envs::EnvError> for FfiError {
    fn from(e: mpg_envs::EnvError) -> Self {
        use mpg_envs::EnvError as E;
        let status = match &e {
            E::UnknownId { .. } => MpgStatus::UnknownId,
            E::InvalidOptions(_) => MpgStatus::InvalidOptions,
            E::Shape { .. } => MpgStatus::Shape,
            E::InvalidValue(_) => MpgStatus::InvalidArgument,
            E::State(_) => MpgStatus::InvalidState,
            E::NotImplemented(_) => MpgStatus::NotImplemented,
            E::Format { .. } => MpgStatus::Format,
            E::Io { .. } => MpgStatus::Io,
            E::Expert(_) => MpgStatus::Expert,
        };
        FfiError::new(status, e.to_string())
    }
}

impl From<mpg_reward::RewardError> for FfiError {
    fn from(e: mpg_reward::RewardError) -> Self {
        use mpg_reward::RewardError as E;
        let status = match &e {
            E::Shape { .. } => MpgStatus::Shape,
            E::InvalidValue(_) | E::UnknownMethod(_) => MpgStatus::InvalidArgument,
            E::InvalidConfig(_) => MpgStatus::InvalidOptions,
            E::Data(_) => MpgStatus::InvalidArgument,
            E::NotImplemented(_) => MpgStatus::NotImplemented,
            E::Checkpoint { .. } => MpgStatus::Format,
            E::Io { .. } => MpgStatus::Io,
            _ => MpgStatus::InvalidArgument,
        };
        FfiError::new(status, e.to_string())
    }
}

pub(crate) type FfiResult<T = ()> = Result<T, FfiError>;

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

/// The longest last-error message in bytes, with its NUL: a buffer of this size always
/// holds the whole message. Longer messages are cut at a character boundary when stored.
pub const MPG_ERROR_MESSAGE_MAX: usize = 1024;

/// The longest prefix of `msg` that is at most `max` bytes and ends on a character boundary.
fn prefix(msg: &str, max: usize) -> &str {
    let mut end = msg.len().min(max);
    while !msg.is_char_boundary(end) {
        end -= 1;
    }
    &msg[..end]
}

fn set_last_error(msg: &str) {
    LAST_ERROR.with(|e| {
        let mut e = e.borrow_mut();
        e.clear();
        e.push_str(prefix(msg, MPG_ERROR_MESSAGE_MAX - 1));
    });
}

/// Keep `e`'s message as the thread's last error; its status is what the call returns.
pub(crate) fn report(e: FfiError) -> MpgStatus {
    set_last_error(&e.message);
    e.status
}

/// Keep the message of a panic caught at the boundary as the thread's last error.
pub(crate) fn report_panic(payload: Box<dyn Any + Send>) -> MpgStatus {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    set_last_error(&format!("internal panic (a bug in MPG): {what}"));
    MpgStatus::Panic
}

/// Copy the thread's last error message into `buf` (see `mpg_last_error_message`).
///
/// Unlike other string outputs, a short buffer still receives the message's beginning
/// (NUL-terminated, cut at a character boundary), as `snprintf` does: an error path that
/// prints whatever it got must never print an uninitialised buffer.
///
/// Not through the boundary: reporting an error must not overwrite it.
pub(crate) unsafe fn copy_last_error(
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> MpgStatus {
    let msg = LAST_ERROR.with(|e| e.borrow().clone());
    let copy = || -> FfiResult {
        // SAFETY: optional out-pointer from the caller.
        if let Some(o) = unsafe { out_len.as_mut() } {
            *o = msg.len();
        }
        if len == 0 {
            return if msg.is_empty() && buf.is_null() {
                Ok(())
            } else {
                Err(FfiError::new(MpgStatus::BufferTooSmall, ""))
            };
        }
        // SAFETY: the caller promises `len` writable bytes at `buf`.
        let out = unsafe { crate::slice_out(buf as *mut u8, len, "buffer")? };
        let part = prefix(&msg, len - 1);
        out[..part.len()].copy_from_slice(part.as_bytes());
        out[part.len()] = 0;
        if part.len() < msg.len() {
            return Err(FfiError::new(MpgStatus::BufferTooSmall, ""));
        }
        Ok(())
    };
    match std::panic::catch_unwind(copy) {
        Ok(Ok(())) => MpgStatus::Ok,
        Ok(Err(e)) => e.status,
        Err(_) => MpgStatus::Panic,
    }
}
