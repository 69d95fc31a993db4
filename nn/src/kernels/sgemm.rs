//! `c = op(a)·op(b) + beta·c` on strided `f32` views: the `gemm` crate for large products,
//! a register-tiled kernel of its own for a few rows.
//!
//! Every product of the workspace goes through [`gemm()`], so one kernel choice decides the
//! bits of every run. The `gemm` crate is built without its `x86-v4` feature: its AVX2 + FMA
//! kernels run on every x86-64 host that has them, AVX-512 or not, so a run on an AVX-512
//! host rounds as on an AVX2 one.
//!
//! ```
//! // (2 × 3) · (3 × 2) into a 2 × 2 row-major `c`.
//! let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
//! let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
//! let mut c = [0.0f32; 4];
//! mpg_nn::gemm(2, 3, 2, &a, (3, 1), &b, (2, 1), 0.0, &mut c, 2);
//! assert_eq!(c, [4.0, 5.0, 10.0, 11.0]);
//! ```

/// `c = op(a)·op(b) + beta·c` on strided views: `a` is `m × k` with row/column strides
/// `sa`, `b` is `k × n` with strides `sb`, `c` is `m × n` with row stride `rsc`.
///
/// # Panics
/// If a view reaches past its slice.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: (usize, usize),
    b: &[f32],
    sb: (usize, usize),
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    let last =
        |rows: usize, cols: usize, (rs, cs): (usize, usize)| (rows - 1) * rs + (cols - 1) * cs;
    if k == 0 {
        for r in 0..m {
            for v in &mut c[r * rsc..r * rsc + n] {
                *v *= beta;
            }
        }
        return;
    }
    assert!(last(m, k, sa) < a.len() && last(k, n, sb) < b.len());
    assert!(rsc >= n && (m - 1) * rsc + n <= c.len());
    if m <= SMALL_M && sb.1 == 1 && n >= SMALL_W {
        let op = SmallOperands {
            m,
            k,
            n,
            a,
            sa,
            b,
            rsb: sb.0,
        };
        small_m(op, beta, c, rsc);
        return;
    }
    // SAFETY: the asserts bound every index the kernel reads in `a` and `b` and writes in
    // `c`; `c` is borrowed mutably, so it aliases neither input. The crate computes
    // `dst = alpha·dst + beta·lhs·rhs` (`alpha` ignored unless `read_dst`); one thread,
    // since callers already split work across the cores.
    unsafe {
        ::gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            rsc as isize,
            beta != 0.0,
            a.as_ptr(),
            sa.1 as isize,
            sa.0 as isize,
            b.as_ptr(),
            sb.1 as isize,
            sb.0 as isize,
            beta,
            1.0,
            false,
            false,
            false,
            ::gemm::Parallelism::None,
        );
    }
}

/// Most rows [`gemm()`] multiplies without packing.
pub const SMALL_M: usize = 8;
/// Columns per register tile of the small-`m` kernel (two AVX2 vectors).
pub(super) const SMALL_W: usize = 16;

/// The inputs of the small-`m` kernel: `a` is `m × k` with strides `sa`, `b` is `k × n`
/// row-major with row stride `rsb`.
#[derive(Clone, Copy)]
struct SmallOperands<'a> {
    m: usize,
    k: usize,
    n: usize,
    a: &'a [f32],
    sa: (usize, usize),
    b: &'a [f32],
    rsb: usize,
}

/// `c = a·b + beta·c` for few rows of `a` and a row-major `b`: the LSTM's recurrent
/// products (a handful of sequences × 4H) and a policy's forward over a few envs.
/// A packing SGEMM copies all of `b` on every call, and at `m ≤ 8` that copy costs more than
/// the product (perf: packing was half of the kernel's time in a training run); here `b`
/// streams through once and each 4×16 tile of `c` (4×32 with AVX-512) stays in registers.
fn small_m(op: SmallOperands<'_>, beta: f32, c: &mut [f32], rsc: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports every feature the function was compiled for.
                unsafe { small_m_avx512(op, beta, c, rsc) };
            } else {
                // SAFETY: as above.
                unsafe { small_m_fma(op, beta, c, rsc) };
            }
            return;
        }
    }
    small_m_body::<false, SMALL_W>(op, beta, c, rsc)
}

/// Tiles of 32 columns (two 512-bit vectors a row). Every element of `c` is the same chain
/// of fused multiply-adds over `k` as on the AVX2 path, so both give the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn small_m_avx512(op: SmallOperands<'_>, beta: f32, c: &mut [f32], rsc: usize) {
    small_m_body::<true, { 2 * SMALL_W }>(op, beta, c, rsc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn small_m_fma(op: SmallOperands<'_>, beta: f32, c: &mut [f32], rsc: usize) {
    small_m_body::<true, SMALL_W>(op, beta, c, rsc)
}

/// `W`: columns per tile on the first pass; the rest in tiles of [`SMALL_W`], then one by
/// one.
#[inline(always)]
fn small_m_body<const FMA: bool, const W: usize>(
    op: SmallOperands<'_>,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    scale_rows(op.m, op.n, beta, c, rsc);
    for i0 in (0..op.m).step_by(4) {
        match op.m - i0 {
            1 => small_rows::<1, FMA, W>(i0, op, c, rsc),
            2 => small_rows::<2, FMA, W>(i0, op, c, rsc),
            3 => small_rows::<3, FMA, W>(i0, op, c, rsc),
            _ => small_rows::<4, FMA, W>(i0, op, c, rsc),
        }
    }
}

/// Rows `i0..i0 + R` of the small-`m` product, added into `c`.
#[inline(always)]
fn small_rows<const R: usize, const FMA: bool, const W: usize>(
    i0: usize,
    op: SmallOperands<'_>,
    c: &mut [f32],
    rsc: usize,
) {
    let mut j0 = small_tiles::<R, FMA, W>(i0, 0, op, c, rsc);
    if W > SMALL_W {
        j0 = small_tiles::<R, FMA, SMALL_W>(i0, j0, op, c, rsc);
    }
    let SmallOperands {
        k,
        n,
        a,
        sa,
        b,
        rsb,
        ..
    } = op;
    // The last columns, one at a time.
    for j in j0..n {
        for r in 0..R {
            let mut v = 0.0f32;
            for kk in 0..k {
                v = madd::<FMA>(v, a[(i0 + r) * sa.0 + kk * sa.1], b[kk * rsb + j]);
            }
            c[(i0 + r) * rsc + j] += v;
        }
    }
}

#[inline(always)]
pub(super) fn madd<const FMA: bool>(acc: f32, x: f32, y: f32) -> f32 {
    if FMA { x.mul_add(y, acc) } else { acc + x * y }
}

/// Columns `j0..` of rows `i0..i0 + R` in tiles of `W` held in registers; returns the first
/// column left over.
#[inline(always)]
fn small_tiles<const R: usize, const FMA: bool, const W: usize>(
    i0: usize,
    mut j0: usize,
    op: SmallOperands<'_>,
    c: &mut [f32],
    rsc: usize,
) -> usize {
    let SmallOperands {
        k,
        n,
        a,
        sa,
        b,
        rsb,
        ..
    } = op;
    while j0 + W <= n {
        let mut acc = [[0.0f32; W]; R];
        for kk in 0..k {
            let bt = &b[kk * rsb + j0..kk * rsb + j0 + W];
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = a[(i0 + r) * sa.0 + kk * sa.1];
                for (v, &y) in acc_r.iter_mut().zip(bt) {
                    *v = madd::<FMA>(*v, x, y);
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            let out = &mut c[(i0 + r) * rsc + j0..(i0 + r) * rsc + j0 + W];
            out.iter_mut().zip(acc_r).for_each(|(o, &v)| *o += v);
        }
        j0 += W;
    }
    j0
}

/// `c = beta·c` on `m` rows of `n` (beta 0 overwrites, as BLAS, so NaN does not survive).
#[inline(always)]
pub(super) fn scale_rows(m: usize, n: usize, beta: f32, c: &mut [f32], rsc: usize) {
    for i in 0..m {
        let row = &mut c[i * rsc..i * rsc + n];
        if beta == 0.0 {
            row.fill(0.0);
        } else if beta != 1.0 {
            row.iter_mut().for_each(|v| *v *= beta);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A product with one output column (the critic's value head, every logit) goes through
    /// the `gemm` crate's horizontal kernels, whose partial sums are as many as a vector has
    /// lanes. Built without its `x86-v4` feature the crate runs its AVX2 kernels on every
    /// x86-64 host with AVX2 + FMA, AVX-512 or not: 8 lanes everywhere. With the AVX-512
    /// kernels (16 lanes) a run on an AVX-512 host rounds differently from the same run on
    /// an AVX2 host and becomes another run (docs/RESULTS.md); this holds the 8.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn one_column_products_reduce_in_eight_lanes_on_every_avx2_host() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            eprintln!("skipped: this CPU lacks AVX2 or FMA");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for &(m, k) in &[(128usize, 256usize), (40, 64), (256, 128)] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut c = vec![0.0f32; m];
            gemm(m, k, 1, &a, (k, 1), &b, (1, 1), 0.0, &mut c, 1);
            for (row, &got) in a.chunks_exact(k).zip(&c) {
                let mut acc = [0.0f32; 8];
                for (j, (&x, &y)) in row.iter().zip(&b).enumerate() {
                    acc[j % 8] = x.mul_add(y, acc[j % 8]);
                }
                // The lanes summed pairwise, halves first, as the kernels do.
                let mut w = 8;
                while w > 1 {
                    w /= 2;
                    for t in 0..w {
                        acc[t] += acc[t + w];
                    }
                }
                assert_eq!(got.to_bits(), acc[0].to_bits(), "m {m}, k {k}");
            }
        }
    }

    /// The 512-bit and 256-bit small-`m` kernels give the same bits (each element is the
    /// same FMA chain), so a run does not depend on which one the CPU picks.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn small_m_kernels_agree_bit_for_bit() {
        if !(std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            eprintln!("skipped: this CPU lacks AVX-512 or FMA");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for &(m, k, n) in &[
            (1, 3, 16),
            (4, 128, 512),
            (3, 39, 48),
            (8, 256, 256),
            (2, 9, 33),
        ] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let op = SmallOperands {
                m,
                k,
                n,
                a: &a,
                sa: (k, 1),
                b: &b,
                rsb: n,
            };
            let (mut c1, mut c2) = (c0.clone(), c0);
            // SAFETY: both features were detected above.
            unsafe {
                small_m_fma(op, 0.5, &mut c1, n);
                small_m_avx512(op, 0.5, &mut c2, n);
            }
            let bits = |c: &[f32]| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&c1), bits(&c2), "m={m} k={k} n={n}");
        }
    }

    #[test]
    fn gemm_matches_the_definition_on_both_paths() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // m ≤ 8 with a row-major b takes the small-m kernel (tails at n = 17, 37); the rest
        // the `gemm` crate; a transposed `a` and every beta on both.
        for &(m, k, n) in &[
            (1, 5, 16),
            (3, 7, 17),
            (4, 128, 512),
            (8, 3, 37),
            (9, 6, 20),
        ] {
            for a_t in [false, true] {
                for beta in [0.0f32, 1.0, 0.5] {
                    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let rsc = n + 3;
                    let c0: Vec<f32> = (0..m * rsc).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let mut c = c0.clone();
                    if beta == 0.0 {
                        c.iter_mut().for_each(|v| *v = f32::NAN);
                    }
                    let sa = if a_t { (1, m) } else { (k, 1) };
                    gemm(m, k, n, &a, sa, &b, (n, 1), beta, &mut c, rsc);
                    for i in 0..m {
                        for j in 0..n {
                            let mut want = if beta == 0.0 {
                                0.0
                            } else {
                                beta as f64 * c0[i * rsc + j] as f64
                            };
                            for kk in 0..k {
                                want += a[i * sa.0 + kk * sa.1] as f64 * b[kk * n + j] as f64;
                            }
                            let got = c[i * rsc + j] as f64;
                            assert!(
                                (got - want).abs() < 1e-4,
                                "({m}, {k}, {n}) a_t {a_t} beta {beta}: c[{i}][{j}] = {got}, want {want}"
                            );
                        }
                        // Padding between rows is left alone.
                        if beta != 0.0 {
                            assert_eq!(
                                c[i * rsc + n..(i + 1) * rsc],
                                c0[i * rsc + n..(i + 1) * rsc]
                            );
                        }
                    }
                }
            }
        }
    }
}
