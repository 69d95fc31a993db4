//! The one panic boundary every exported function body runs in.

/// Run a body returning `FfiResult<()>` so that no panic unwinds into C: a panic becomes
/// `MPG_STATUS_PANIC`, an error becomes its status; either sets the thread's last error.
macro_rules! ffi_boundary {
    ($body:block) => {{
        let r =
            ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| -> $crate::FfiResult {
                $body
            }));
        match r {
            Ok(Ok(())) => $crate::MpgStatus::Ok,
            Ok(Err(e)) => {
                $crate::set_last_error(&e.message);
                e.status
            }
            Err(p) => {
                let what = p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".to_string());
                $crate::set_last_error(&format!("internal panic (a bug in MPG): {what}"));
                $crate::MpgStatus::Panic
            }
        }
    }};
}
