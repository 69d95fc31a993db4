//! Floating-point mode: subnormals flushed to zero around the hot loops.
//!
//! ```
//! use std::hint::black_box;
//! let half = || black_box(black_box(f32::MIN_POSITIVE) * black_box(0.5f32));
//! let (a, b) = mpg_nn::fp::join_flushed(half, || black_box(1.0f32) * 0.5);
//! # #[cfg(target_arch = "x86_64")]
//! assert_eq!(a, 0.0);
//! assert_eq!(b, 0.5);
//! ```

/// Run `f` with subnormal floats flushed to zero (x86-64's MXCSR FTZ and DAZ bits) on the
/// calling thread, restoring the previous mode afterwards.
///
/// Physics and training both drive values into the subnormal range (a resting body's
/// damped velocities, Adam's second moments of gradients below ~1e-19), and on x86 every
/// operation that reads or produces a subnormal takes a microcode assist of ~100 cycles:
/// measured, FactorWorld stepped about twice as fast under this scope, and `perf` had put
/// nearly two thirds of Adam's samples on two such multiplies. Values that small carry no
/// information for either, so FactorWorld's physics and the trainer's updates run with
/// them read and written as zero — TensorFlow scopes its CPU kernels the same way. The
/// result is as deterministic as without it: same inputs, same bits. The mode is
/// per-thread, so work handed to other threads must enter this scope there too. Elsewhere
/// than x86-64 `f` runs unchanged.
///
/// LLVM assumes the default floating-point mode and may move arithmetic that only touches
/// registers across the switch; what `f` reads from and writes to memory (every training
/// step's buffers) stays inside it, since the switch is an opaque memory access.
pub fn flush_subnormals<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        /// MXCSR's flush-to-zero (bit 15) and denormals-are-zero (bit 6).
        const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);
        let mut old: u32 = 0;
        // SAFETY: `stmxcsr` stores the 32-bit control register into `old`; `ldmxcsr` loads
        // a value that differs from the current one only in the FTZ and DAZ bits, which
        // change results only for subnormal operands and results (no exception is
        // unmasked, no rounding mode changes).
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut old, options(nostack, preserves_flags));
            let new = old | FTZ_DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &new, options(nostack, preserves_flags));
        }
        struct Restore(u32);
        impl Drop for Restore {
            fn drop(&mut self) {
                // SAFETY: restores the value read above.
                unsafe {
                    std::arch::asm!("ldmxcsr [{}]", in(reg) &self.0, options(nostack, preserves_flags));
                }
            }
        }
        let _restore = Restore(old);
        f()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f()
    }
}

/// [`rayon::join`] with both halves under [`flush_subnormals`] (either may run on a pool
/// thread, whose mode is its own).
pub fn join_flushed<A, B, RA, RB>(a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    rayon::join(|| flush_subnormals(a), || flush_subnormals(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subnormals_flush_to_zero_only_inside_the_scope() {
        use std::hint::black_box;
        // Operands and results through `black_box` each time: LLVM assumes the default
        // floating-point mode, so it would otherwise reuse one product across scopes or
        // move a multiply past the switch (see `flush_subnormals`).
        let product = || black_box(black_box(f32::MIN_POSITIVE) * black_box(0.5f32));
        let read = || black_box(black_box(f32::from_bits(1)) * black_box(2.0f32));
        let (p, q) = (product(), read());
        assert!(p > 0.0 && p < f32::MIN_POSITIVE && q == f32::from_bits(2));
        #[cfg(target_arch = "x86_64")]
        {
            assert_eq!(flush_subnormals(|| (product(), read())), (0.0, 0.0));
            // Nested scopes restore the enclosing one, not the default.
            assert_eq!(
                flush_subnormals(|| (flush_subnormals(product), read())),
                (0.0, 0.0)
            );
        }
        // The previous mode is back.
        assert_eq!((product(), read()), (p, q));
        // Normal values are untouched.
        assert_eq!(
            flush_subnormals(|| black_box(3.0f32) * black_box(0.5f32)),
            1.5
        );
    }

    #[test]
    fn join_flushed_flushes_both_halves() {
        use std::hint::black_box;
        let product = || black_box(black_box(f32::MIN_POSITIVE) * black_box(0.5f32));
        assert!(product() > 0.0);
        #[cfg(target_arch = "x86_64")]
        assert_eq!(join_flushed(product, product), (0.0, 0.0));
        assert!(product() > 0.0);
    }
}
