//! The one panic boundary every exported function body runs in.

/// Run a body returning `FfiResult<()>` so that no panic unwinds into C: a panic becomes
/// `MPG_STATUS_PANIC`, an error becomes its status; either sets the thread's last error
/// ([`crate::error::report`], [`crate::error::report_panic`]).
macro_rules! ffi_boundary {
    ($body:block) => {{
        let r =
            ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| -> $crate::FfiResult {
                $body
            }));
        match r {
            Ok(Ok(())) => $crate::MpgStatus::Ok,
            Ok(Err(e)) => $crate::error::report(e),
            Err(p) => $crate::error::report_panic(p),
        }
    }};
}
