//! Products against a matrix packed once and read many times: the LSTM's recurrent
//! weights, multiplied by a few rows at every time step.

use super::sgemm::{SMALL_W, madd, scale_rows};

/// A `k × n` matrix repacked for [`panel_gemm`]: panels of 16 columns, each
/// stored `k × 16` contiguously (the last one zero-padded).
///
/// Why: the LSTM multiplies the same `H × 4H` recurrent weights by a few rows at every time
/// step. Read in place, each step walks the matrix column tile by column tile with a row
/// stride of `4H` floats, a cache line from a different row at every multiply-add; packed,
/// every tile is one sequential stream. One packing serves all the steps of a pass.
#[derive(Debug, Default, Clone)]
pub struct Panels {
    k: usize,
    n: usize,
    data: Vec<f32>,
}

impl Panels {
    /// Pack `b (k × n)`, row-major with row stride `rsb`, or with `transposed` the
    /// transpose of `b (n × k)` (row stride `rsb`).
    pub fn pack(&mut self, b: &[f32], rsb: usize, k: usize, n: usize, transposed: bool) {
        let panels = n.div_ceil(SMALL_W);
        self.k = k;
        self.n = n;
        self.data.clear();
        self.data.resize(panels * k * SMALL_W, 0.0);
        if k == 0 {
            return;
        }
        for (p, panel) in self.data.chunks_exact_mut(k * SMALL_W).enumerate() {
            let j0 = p * SMALL_W;
            let w = SMALL_W.min(n - j0);
            if transposed {
                // Column jj of the panel is row j0 + jj of `b`: read rows, write strided
                // within the panel (which stays in L1).
                for jj in 0..w {
                    let src = &b[(j0 + jj) * rsb..(j0 + jj) * rsb + k];
                    for (dst, &v) in panel.chunks_exact_mut(SMALL_W).zip(src) {
                        dst[jj] = v;
                    }
                }
            } else {
                for (kk, dst) in panel.chunks_exact_mut(SMALL_W).enumerate() {
                    dst[..w].copy_from_slice(&b[kk * rsb + j0..kk * rsb + j0 + w]);
                }
            }
        }
    }
}

/// `c = a·b + beta·c` for `m` rows of `a` (row stride `rsa`, `m × k`) and a packed `b`:
/// the same sums, in the same order, as [`gemm()`](crate::gemm())'s small-`m` path, so the same bits.
///
/// # Panics
/// If `a` or `c` is too short.
pub fn panel_gemm(
    m: usize,
    a: &[f32],
    rsa: usize,
    b: &Panels,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    if m == 0 {
        return;
    }
    let (k, n) = (b.k, b.n);
    assert!((m - 1) * rsa + k <= a.len() && (m - 1) * rsc + n <= c.len() && rsc >= n);
    if k == 0 {
        // An empty sum: only the scaling.
        scale_rows(m, n, beta, c, rsc);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports every feature the function was compiled for.
            unsafe { panel_gemm_fma(m, a, rsa, b, beta, c, rsc) };
            return;
        }
    }
    panel_gemm_body::<false>(m, a, rsa, b, beta, c, rsc)
}

/// The AVX2 path with the tile's sixteen columns of every row in two registers: written
/// with intrinsics because the compiler's vectorisation of the portable loop kept the
/// accumulators in memory (8× slower).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn panel_gemm_fma(
    m: usize,
    a: &[f32],
    rsa: usize,
    b: &Panels,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    scale_rows(m, b.n, beta, c, rsc);
    for i0 in (0..m).step_by(4) {
        match m - i0 {
            // SAFETY (each arm): `panel_gemm` asserted that rows `i0..m` of `a` hold `k`
            // values and those of `c` hold `n`; this function's features are enabled.
            1 => unsafe { panel_rows_fma::<1>(i0, a, rsa, b, c, rsc) },
            2 => unsafe { panel_rows_fma::<2>(i0, a, rsa, b, c, rsc) },
            3 => unsafe { panel_rows_fma::<3>(i0, a, rsa, b, c, rsc) },
            _ => unsafe { panel_rows_fma::<4>(i0, a, rsa, b, c, rsc) },
        }
    }
}

/// # Safety
/// Rows `i0..i0 + R` of `a` (stride `rsa`) hold `b.k` values, those of `c` (stride `rsc`)
/// `b.n`; the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn panel_rows_fma<const R: usize>(
    i0: usize,
    a: &[f32],
    rsa: usize,
    b: &Panels,
    c: &mut [f32],
    rsc: usize,
) {
    use std::arch::x86_64::*;
    let (k, n) = (b.k, b.n);
    let ap = a.as_ptr();
    for (p, panel) in b.data.chunks_exact(k * SMALL_W).enumerate() {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        let bp = panel.as_ptr();
        for kk in 0..k {
            // SAFETY: `panel` holds `k × SMALL_W` values and `kk < k`; the caller vouches
            // for the rows of `a`.
            let (b0, b1) = unsafe {
                (
                    _mm256_loadu_ps(bp.add(kk * SMALL_W)),
                    _mm256_loadu_ps(bp.add(kk * SMALL_W + 8)),
                )
            };
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = _mm256_set1_ps(unsafe { *ap.add((i0 + r) * rsa + kk) });
                acc_r[0] = _mm256_fmadd_ps(x, b0, acc_r[0]);
                acc_r[1] = _mm256_fmadd_ps(x, b1, acc_r[1]);
            }
        }
        let j0 = p * SMALL_W;
        let w = SMALL_W.min(n - j0);
        for (r, acc_r) in acc.iter().enumerate() {
            let mut v = [0.0f32; SMALL_W];
            // SAFETY: `v` holds sixteen floats.
            unsafe {
                _mm256_storeu_ps(v.as_mut_ptr(), acc_r[0]);
                _mm256_storeu_ps(v.as_mut_ptr().add(8), acc_r[1]);
            }
            let out = &mut c[(i0 + r) * rsc + j0..(i0 + r) * rsc + j0 + w];
            out.iter_mut().zip(v).for_each(|(o, v)| *o += v);
        }
    }
}

#[inline(always)]
fn panel_gemm_body<const FMA: bool>(
    m: usize,
    a: &[f32],
    rsa: usize,
    b: &Panels,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
) {
    scale_rows(m, b.n, beta, c, rsc);
    for i0 in (0..m).step_by(4) {
        match m - i0 {
            1 => panel_rows::<1, FMA>(i0, a, rsa, b, c, rsc),
            2 => panel_rows::<2, FMA>(i0, a, rsa, b, c, rsc),
            3 => panel_rows::<3, FMA>(i0, a, rsa, b, c, rsc),
            _ => panel_rows::<4, FMA>(i0, a, rsa, b, c, rsc),
        }
    }
}

#[inline(always)]
fn panel_rows<const R: usize, const FMA: bool>(
    i0: usize,
    a: &[f32],
    rsa: usize,
    b: &Panels,
    c: &mut [f32],
    rsc: usize,
) {
    let (k, n) = (b.k, b.n);
    let rows: [&[f32]; R] = std::array::from_fn(|r| &a[(i0 + r) * rsa..(i0 + r) * rsa + k]);
    for (p, panel) in b.data.chunks_exact(k * SMALL_W).enumerate() {
        let mut acc = [[0.0f32; SMALL_W]; R];
        for (kk, bt) in panel.chunks_exact(SMALL_W).enumerate() {
            for (acc_r, row) in acc.iter_mut().zip(&rows) {
                let x = row[kk];
                for (v, &y) in acc_r.iter_mut().zip(bt) {
                    *v = madd::<FMA>(*v, x, y);
                }
            }
        }
        let j0 = p * SMALL_W;
        let w = SMALL_W.min(n - j0);
        for (r, acc_r) in acc.iter().enumerate() {
            let out = &mut c[(i0 + r) * rsc + j0..(i0 + r) * rsc + j0 + w];
            out.iter_mut().zip(acc_r).for_each(|(o, &v)| *o += v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::kernels::gemm;

    #[test]
    fn panel_gemm_gives_the_small_m_bits_of_gemm() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        // n = 16·j, tails (17, 37, 130), k = 1, every row count of a 4-row tile and two.
        for &(m, k, n) in &[
            (1, 5, 16),
            (2, 1, 17),
            (3, 7, 37),
            (4, 128, 512),
            (4, 512, 128),
            (7, 9, 130),
            (8, 3, 48),
        ] {
            for transposed in [false, true] {
                for beta in [0.0f32, 1.0, 0.5] {
                    let rsa = k + 2;
                    let a: Vec<f32> = (0..m * rsa).map(|_| rng.random_range(-1.0..1.0)).collect();
                    // `b (k × n)` itself, and the `(n × k)` matrix whose transpose it is.
                    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let mut bt = vec![0.0f32; n * k];
                    for kk in 0..k {
                        for j in 0..n {
                            bt[j * k + kk] = b[kk * n + j];
                        }
                    }
                    let mut p = Panels::default();
                    if transposed {
                        p.pack(&bt, k, k, n, true);
                    } else {
                        p.pack(&b, n, k, n, false);
                    }
                    let rsc = n + 3;
                    let c0: Vec<f32> = (0..m * rsc).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let (mut want, mut got) = (c0.clone(), c0.clone());
                    if beta == 0.0 {
                        // Overwritten, not scaled: NaN does not survive (padding keeps it).
                        got.iter_mut().for_each(|v| *v = f32::NAN);
                        want.iter_mut().for_each(|v| *v = f32::NAN);
                    }
                    gemm(m, k, n, &a, (rsa, 1), &b, (n, 1), beta, &mut want, rsc);
                    panel_gemm(m, &a, rsa, &p, beta, &mut got, rsc);
                    let bits = |c: &[f32]| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(&got),
                        bits(&want),
                        "m={m} k={k} n={n} t={transposed} beta={beta}"
                    );
                }
            }
        }
    }

    #[test]
    fn panel_gemm_of_an_empty_sum_only_scales() {
        let mut p = Panels::default();
        p.pack(&[], 20, 0, 20, false);
        let mut c = vec![2.0f32; 3 * 20];
        panel_gemm(3, &[], 0, &p, 0.5, &mut c, 20);
        assert!(c.iter().all(|&v| v == 1.0));
    }
}
