//! Opaque handles: how a C pointer becomes a Rust reference or box, once for every type.
//!
//! Modelled on rustls-ffi's `Castable`. Each handle C sees (`MpgEnv`, `MpgPolicy`,
//! `MpgVecEnv`, `MpgReward`, `MpgDataset`) is an empty opaque struct; [`Castable`] ties it to
//! the Rust value behind it and to how the caller owns it. Every exported function turns its
//! handle arguments into references with [`try_ref`] / [`try_mut`] (NULL is
//! `MPG_STATUS_NULL_PARAMETER` naming the argument), makes handles with [`set_boxed`], and every
//! `mpg_*_free` is [`free_box`]: freeing NULL is a no-op and a panic in a destructor never
//! unwinds into C.
//!
//! ```ignore
//! pub struct MpgThing { _private: [u8; 0] }
//! impl Castable for MpgThing {
//!     type RustType = Thing;
//!     type Ownership = OwnershipBox;
//!     const NAME: &'static str = "thing";
//! }
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::{FfiError, FfiResult};

/// An opaque C type and the Rust value its pointers point to.
pub(crate) trait Castable {
    /// The Rust value behind a handle.
    type RustType;
    /// How the C caller owns a handle ([`OwnershipBox`] for every handle so far).
    type Ownership;
    /// The argument's name in errors (`"env"` gives "env is NULL").
    const NAME: &'static str;
}

/// A handle made by [`set_boxed`] (a `Box` given to C) and released by [`free_box`].
pub(crate) struct OwnershipBox;

/// Borrow the value behind `p`, or `None` for NULL.
///
/// A non-NULL `p` must have come from [`set_boxed`] for the same `C` and not been freed (the C
/// caller's promise); the borrow must not outlive the call.
pub(crate) fn try_opt_ref<'a, C: Castable>(p: *const C) -> Option<&'a C::RustType> {
    // SAFETY: a non-NULL handle points to a live `C::RustType` (see above).
    unsafe { p.cast::<C::RustType>().as_ref() }
}

/// Borrow the value behind `p`; NULL is `MPG_STATUS_NULL_PARAMETER`. As [`try_opt_ref`].
pub(crate) fn try_ref<'a, C: Castable>(p: *const C) -> FfiResult<&'a C::RustType> {
    try_opt_ref(p).ok_or_else(|| FfiError::null(C::NAME))
}

/// Borrow the value behind `p` mutably; NULL is `MPG_STATUS_NULL_PARAMETER`. As
/// [`try_opt_ref`], and the handle is used by one thread at a time (the ABI's rule).
pub(crate) fn try_mut<'a, C: Castable>(p: *mut C) -> FfiResult<&'a mut C::RustType> {
    // SAFETY: as try_opt_ref; exclusive use of a handle is the C caller's promise.
    unsafe { p.cast::<C::RustType>().as_mut() }.ok_or_else(|| FfiError::null(C::NAME))
}

/// Box `value` and give the caller the handle through `out`; free it with [`free_box`].
pub(crate) fn set_boxed<C: Castable<Ownership = OwnershipBox>>(
    out: &mut *mut C,
    value: C::RustType,
) {
    *out = Box::into_raw(Box::new(value)).cast::<C>();
}

/// Take back the box behind `p`, or `None` for NULL.
///
/// # Safety
/// A non-NULL `p` came from [`set_boxed`] for the same `C` and is taken back once.
unsafe fn try_box<C: Castable<Ownership = OwnershipBox>>(p: *mut C) -> Option<Box<C::RustType>> {
    if p.is_null() {
        return None;
    }
    // SAFETY: the pointer came from Box::into_raw in set_boxed (see above).
    Some(unsafe { Box::from_raw(p.cast::<C::RustType>()) })
}

/// Free the handle `p`: NULL is a no-op, and a panic while dropping is caught here (there is
/// no status to return it in, so it is dropped silently rather than unwinding into C).
///
/// # Safety
/// A non-NULL `p` came from [`set_boxed`] for the same `C`, and is freed once.
pub(crate) unsafe fn free_box<C: Castable<Ownership = OwnershipBox>>(p: *mut C) {
    // SAFETY: forwarded caller promise.
    let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { try_box(p) })));
}
