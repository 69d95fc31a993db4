//! Hand-written training passes: forward and backward of dense layers and of the stacked
//! LSTM on plain `f32` buffers, the discriminator's loss gradient, and Adam.
//!
//! At the paper's sizes (batch 128, 2×256, an LSTM over 8 demos × 50 steps) candle's
//! autodiff spends most of a step in per-op dispatch, allocation and page faults rather than
//! in the products: an LSTM step is ~10 tiny ops per time step forward and more backward.
//! Here every layer is one `sgemm` forward and two backward (strides make the transposes
//! free), an LSTM layer's input projection and weight gradients are one product over all
//! time steps, and buffers are reused between steps. The candle modules stay the reference:
//! the tests hold every gradient here equal to candle's autodiff of the same loss.
//!
//! Parameters are flat buffers in the order of the [`crate::nn::ParamStore`] that created
//! them: per dense layer `weight (in, out)` row-major then `bias (out)`; per LSTM layer
//! `w_ih (in, 4H)`, `w_hh (H, 4H)`, `b (4H)` with PyTorch's gate order (i, f, g, o).

use crate::config::ProxHead;
use crate::error::{Result, RewardError};
use crate::fast::{sigmoid, sigmoid_inplace, tanh_inplace};

pub use mpg_envs::fp::flush_subnormals;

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
const SMALL_W: usize = 16;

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
fn madd<const FMA: bool>(acc: f32, x: f32, y: f32) -> f32 {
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
/// the same sums, in the same order, as [`gemm()`]'s small-`m` path, so the same bits.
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

/// `c = beta·c` on `m` rows of `n` (beta 0 overwrites, as BLAS, so NaN does not survive).
#[inline(always)]
fn scale_rows(m: usize, n: usize, beta: f32, c: &mut [f32], rsc: usize) {
    for i in 0..m {
        let row = &mut c[i * rsc..i * rsc + n];
        if beta == 0.0 {
            row.fill(0.0);
        } else if beta != 1.0 {
            row.iter_mut().for_each(|v| *v *= beta);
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

/// A layer's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    /// None (a linear output).
    Identity,
    /// `max(0, x)`.
    Relu,
    /// `tanh x`.
    Tanh,
}

impl Act {
    fn forward(self, y: &mut [f32]) {
        match self {
            Act::Identity => {}
            Act::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Act::Tanh => tanh_inplace(y),
        }
    }

    /// Turn the gradient wrt the output `y` into the gradient wrt the pre-activation.
    fn backward(self, y: &[f32], g: &mut [f32]) {
        match self {
            Act::Identity => {}
            // A select, not a branch: this form vectorises (the branch compiled to scalar
            // code and was 5% of a training run).
            Act::Relu => g
                .iter_mut()
                .zip(y)
                .for_each(|(g, &y)| *g = if y <= 0.0 { 0.0 } else { *g }),
            Act::Tanh => g.iter_mut().zip(y).for_each(|(g, &y)| *g *= 1.0 - y * y),
        }
    }
}

/// A stack of dense layers `sizes[0] → … → sizes[L]`, layer `l` followed by `acts[l]`,
/// over borrowed parameters.
#[derive(Debug, Clone, Copy)]
pub struct Dense<'a> {
    sizes: &'a [usize],
    acts: &'a [Act],
    params: &'a [Vec<f32>],
}

/// Activations of a [`Dense`] forward, kept for its backward; reusable across calls.
#[derive(Debug, Default)]
pub struct Tape {
    acts: Vec<Vec<f32>>,
    grad: Vec<f32>,
    grad_in: Vec<f32>,
    batch: usize,
}

impl Tape {
    /// The output of the last forward, `batch × sizes[L]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map_or(&[], |v| v.as_slice())
    }
}

impl<'a> Dense<'a> {
    /// Check the parameters against the sizes (`2·L` buffers of the right lengths).
    pub fn new(sizes: &'a [usize], acts: &'a [Act], params: &'a [Vec<f32>]) -> Result<Self> {
        let layers = sizes.len().saturating_sub(1);
        let ok = layers > 0
            && acts.len() == layers
            && params.len() == 2 * layers
            && (0..layers).all(|l| {
                params[2 * l].len() == sizes[l] * sizes[l + 1]
                    && params[2 * l + 1].len() == sizes[l + 1]
            });
        if !ok {
            return Err(RewardError::InvalidConfig(format!(
                "{} parameter buffers do not fit the layer sizes {sizes:?}",
                params.len()
            )));
        }
        Ok(Dense {
            sizes,
            acts,
            params,
        })
    }

    /// Forward `x (batch × sizes[0])`, recording the activations in `tape`.
    pub fn forward(&self, x: &[f32], batch: usize, tape: &mut Tape) {
        let layers = self.sizes.len() - 1;
        tape.acts.resize_with(layers + 1, Vec::new);
        tape.batch = batch;
        tape.acts[0].clear();
        tape.acts[0].extend_from_slice(&x[..batch * self.sizes[0]]);
        for l in 0..layers {
            let (inp, out) = (self.sizes[l], self.sizes[l + 1]);
            let (done, rest) = tape.acts.split_at_mut(l + 1);
            let y = &mut rest[0];
            y.clear();
            for _ in 0..batch {
                y.extend_from_slice(&self.params[2 * l + 1]);
            }
            let w = &self.params[2 * l];
            gemm(
                batch,
                inp,
                out,
                &done[l],
                (inp, 1),
                w,
                (out, 1),
                1.0,
                y,
                out,
            );
            self.acts[l].forward(y);
        }
    }

    /// Backward from `d_out` (the loss's gradient wrt the last forward's output), adding
    /// each parameter's gradient into `grads` (laid out as the parameters) and, when given,
    /// writing the gradient wrt the input into `d_in`.
    pub fn backward(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        d_in: Option<&mut Vec<f32>>,
    ) {
        self.backward_with(tape, d_out, grads, d_in, false)
    }

    /// [`Dense::backward`] writing the parameter gradients instead of adding them: the
    /// buffers need no zeroing first (a PPO update zeroes 0.6 MB of them per minibatch
    /// otherwise), and the values are those of adding into zeros.
    pub fn backward_set(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        d_in: Option<&mut Vec<f32>>,
    ) {
        self.backward_with(tape, d_out, grads, d_in, true)
    }

    fn backward_with(
        &self,
        tape: &mut Tape,
        d_out: &[f32],
        grads: &mut [Vec<f32>],
        mut d_in: Option<&mut Vec<f32>>,
        overwrite: bool,
    ) {
        let beta = if overwrite { 0.0 } else { 1.0 };
        let layers = self.sizes.len() - 1;
        let batch = tape.batch;
        tape.grad.clear();
        tape.grad
            .extend_from_slice(&d_out[..batch * self.sizes[layers]]);
        for l in (0..layers).rev() {
            let (inp, out) = (self.sizes[l], self.sizes[l + 1]);
            self.acts[l].backward(&tape.acts[l + 1], &mut tape.grad);
            let (h, dz) = (&tape.acts[l], &tape.grad);
            // d weight (in, out) += hᵀ · dz (or = with `overwrite`)
            gemm(
                inp,
                batch,
                out,
                h,
                (1, inp),
                dz,
                (out, 1),
                beta,
                &mut grads[2 * l],
                out,
            );
            let db = &mut grads[2 * l + 1];
            if overwrite {
                db.fill(0.0);
            }
            for row in dz.chunks_exact(out) {
                db.iter_mut().zip(row).for_each(|(g, &d)| *g += d);
            }
            let target = if l == 0 {
                match d_in.as_deref_mut() {
                    Some(v) => v,
                    None => break,
                }
            } else {
                &mut tape.grad_in
            };
            // d h (batch, in) = dz · weightᵀ; beta = 0 overwrites, so no zeroing first.
            target.resize(batch * inp, 0.0);
            let w = &self.params[2 * l];
            gemm(batch, out, inp, dz, (out, 1), w, (1, out), 0.0, target, inp);
            if l > 0 {
                std::mem::swap(&mut tape.grad, &mut tape.grad_in);
            }
        }
    }
}

/// Shape of a stacked LSTM for [`lstm_forward`] / [`lstm_backward`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LstmShape {
    /// Input width of the first layer.
    pub input: usize,
    /// Hidden size `H` of every layer.
    pub hidden: usize,
    /// Stacked layers.
    pub layers: usize,
}

impl LstmShape {
    /// Number of parameter buffers (three per layer).
    pub fn num_buffers(&self) -> usize {
        3 * self.layers
    }

    fn check(&self, params: &[Vec<f32>]) -> Result<()> {
        let h4 = 4 * self.hidden;
        let ok = self.layers > 0
            && params.len() == self.num_buffers()
            && (0..self.layers).all(|l| {
                let inp = if l == 0 { self.input } else { self.hidden };
                params[3 * l].len() == inp * h4
                    && params[3 * l + 1].len() == self.hidden * h4
                    && params[3 * l + 2].len() == h4
            });
        if ok {
            Ok(())
        } else {
            Err(RewardError::InvalidConfig(format!(
                "{} parameter buffers do not fit the LSTM {self:?}",
                params.len()
            )))
        }
    }
}

/// Per-layer activations of an LSTM forward, time-major (row `t·B + b`).
#[derive(Debug, Default)]
struct LstmLayerTape {
    /// Gates after their nonlinearity, `(L·B, 4H)`: σ(i), σ(f), tanh(g), σ(o).
    gates: Vec<f32>,
    /// Cell states `(L·B, H)`.
    c: Vec<f32>,
    /// `tanh(c)`.
    tc: Vec<f32>,
    /// Hidden states, the next layer's input.
    h: Vec<f32>,
}

/// Activations of an LSTM forward and the backward's buffers; reusable across calls.
#[derive(Debug, Default)]
pub struct LstmTape {
    x: Vec<f32>,
    layers: Vec<LstmLayerTape>,
    d_gates: Vec<f32>,
    d_seq: Vec<f32>,
    d_seq_lower: Vec<f32>,
    carry: Vec<f32>,
    dc: Vec<f32>,
    /// The recurrent weights packed for the per-step products: `w_hh` in the forward, its
    /// transpose in the backward.
    panels: Panels,
    batch: usize,
    steps: usize,
}

impl LstmTape {
    /// The last layer's final hidden state `(B, H)` of the last [`lstm_forward`] (empty
    /// before one).
    fn final_hidden(&self) -> &[f32] {
        match self.layers.last() {
            Some(top) if self.steps > 0 => &top.h[(self.steps - 1) * top.h.len() / self.steps..],
            _ => &[],
        }
    }
}

/// Forward a batch of sequences `x (B, L, input)` (batch-major, as stored) through the LSTM;
/// returns the last layer's final hidden state `(B, H)`.
pub fn lstm_forward<'t>(
    shape: &LstmShape,
    params: &[Vec<f32>],
    x: &[f32],
    batch: usize,
    steps: usize,
    tape: &'t mut LstmTape,
) -> Result<&'t [f32]> {
    shape.check(params)?;
    let (hd, h4, inp0) = (shape.hidden, 4 * shape.hidden, shape.input);
    if steps == 0 || batch == 0 || x.len() != batch * steps * inp0 {
        return Err(RewardError::InvalidConfig(format!(
            "LSTM input has {} values, not {batch}×{steps}×{inp0}",
            x.len()
        )));
    }
    tape.batch = batch;
    tape.steps = steps;
    // Time-major copy: every step's rows are contiguous (each written below).
    tape.x.resize(steps * batch * inp0, 0.0);
    for b in 0..batch {
        for t in 0..steps {
            let src = &x[(b * steps + t) * inp0..(b * steps + t + 1) * inp0];
            tape.x[(t * batch + b) * inp0..(t * batch + b + 1) * inp0].copy_from_slice(src);
        }
    }
    tape.layers
        .resize_with(shape.layers, LstmLayerTape::default);
    let n = steps * batch;
    for li in 0..shape.layers {
        let inp = if li == 0 { inp0 } else { hd };
        let (w_ih, w_hh, bias) = (&params[3 * li], &params[3 * li + 1], &params[3 * li + 2]);
        let (lower, rest) = tape.layers.split_at_mut(li);
        let lt = &mut rest[0];
        let xs: &[f32] = if li == 0 { &tape.x } else { &lower[li - 1].h };
        lt.gates.clear();
        for _ in 0..n {
            lt.gates.extend_from_slice(bias);
        }
        gemm(
            n,
            inp,
            h4,
            xs,
            (inp, 1),
            w_ih,
            (h4, 1),
            1.0,
            &mut lt.gates,
            h4,
        );
        lt.c.resize(n * hd, 0.0);
        lt.tc.resize(n * hd, 0.0);
        lt.h.resize(n * hd, 0.0);
        if steps > 1 {
            tape.panels.pack(w_hh, h4, hd, h4, false);
        }
        for t in 0..steps {
            let rows = t * batch..(t + 1) * batch;
            if t > 0 {
                let (hp, _) = lt.h.split_at(t * batch * hd);
                let hprev = &hp[(t - 1) * batch * hd..];
                let g = &mut lt.gates[rows.start * h4..rows.end * h4];
                panel_gemm(batch, hprev, hd, &tape.panels, 1.0, g, h4);
            }
            for r in rows {
                let g = &mut lt.gates[r * h4..(r + 1) * h4];
                sigmoid_inplace(&mut g[..2 * hd]);
                tanh_inplace(&mut g[2 * hd..3 * hd]);
                sigmoid_inplace(&mut g[3 * hd..]);
                for j in 0..hd {
                    let cprev = if t > 0 {
                        lt.c[(r - batch) * hd + j]
                    } else {
                        0.0
                    };
                    lt.c[r * hd + j] = g[hd + j] * cprev + g[j] * g[2 * hd + j];
                }
                lt.tc[r * hd..(r + 1) * hd].copy_from_slice(&lt.c[r * hd..(r + 1) * hd]);
                tanh_inplace(&mut lt.tc[r * hd..(r + 1) * hd]);
                for j in 0..hd {
                    lt.h[r * hd + j] = g[3 * hd + j] * lt.tc[r * hd + j];
                }
            }
        }
    }
    let top = &tape.layers[shape.layers - 1].h;
    Ok(&top[(steps - 1) * batch * hd..])
}

/// Backward of the last [`lstm_forward`] from `d_final (B, H)`, the gradient wrt the final
/// hidden state; adds the parameter gradients into `grads`.
pub fn lstm_backward(
    shape: &LstmShape,
    params: &[Vec<f32>],
    tape: &mut LstmTape,
    d_final: &[f32],
    grads: &mut [Vec<f32>],
) -> Result<()> {
    shape.check(params)?;
    let (hd, h4) = (shape.hidden, 4 * shape.hidden);
    let (batch, steps) = (tape.batch, tape.steps);
    let n = batch * steps;
    if d_final.len() != batch * hd || tape.layers.len() != shape.layers {
        return Err(RewardError::InvalidConfig(
            "LSTM backward without its forward".into(),
        ));
    }
    // Gradient wrt each step's hidden output of the current layer (from above).
    tape.d_seq.clear();
    tape.d_seq.resize(n * hd, 0.0);
    tape.d_seq[(steps - 1) * batch * hd..].copy_from_slice(d_final);
    for li in (0..shape.layers).rev() {
        let inp = if li == 0 { shape.input } else { hd };
        let (w_ih, w_hh) = (&params[3 * li], &params[3 * li + 1]);
        let lt = &tape.layers[li];
        // Every element of d_gates and w_hh_t is written below: resized, not zeroed.
        tape.d_gates.resize(n * h4, 0.0);
        tape.carry.clear();
        tape.carry.resize(batch * hd, 0.0);
        tape.dc.clear();
        tape.dc.resize(batch * hd, 0.0);
        if steps > 1 {
            tape.panels.pack(w_hh, h4, h4, hd, true);
        }
        fn row(v: &[f32], i: usize, hd: usize) -> &[f32] {
            &v[i * hd..(i + 1) * hd]
        }
        for t in (0..steps).rev() {
            for b in 0..batch {
                let r = t * batch + b;
                let g = &lt.gates[r * h4..(r + 1) * h4];
                let (gi, gf, gg, go) = (&g[..hd], &g[hd..2 * hd], &g[2 * hd..3 * hd], &g[3 * hd..]);
                let (tc, d_seq, carry) = (
                    row(&lt.tc, r, hd),
                    row(&tape.d_seq, r, hd),
                    row(&tape.carry, b, hd),
                );
                let cprev = (t > 0).then(|| row(&lt.c, r - batch, hd));
                let dg = &mut tape.d_gates[r * h4..(r + 1) * h4];
                let (dgi, rest) = dg.split_at_mut(hd);
                let (dgf, rest) = rest.split_at_mut(hd);
                let (dgg, dgo) = rest.split_at_mut(hd);
                let dcs = &mut tape.dc[b * hd..(b + 1) * hd];
                // Sliced to one length, so the loop vectorises.
                for j in 0..hd {
                    let dh = d_seq[j] + carry[j];
                    let (i, f, gv, o) = (gi[j], gf[j], gg[j], go[j]);
                    let cp = cprev.map_or(0.0, |c| c[j]);
                    let dc = dcs[j] + dh * o * (1.0 - tc[j] * tc[j]);
                    dgi[j] = dc * gv * i * (1.0 - i);
                    dgf[j] = dc * cp * f * (1.0 - f);
                    dgg[j] = dc * i * (1.0 - gv * gv);
                    dgo[j] = dh * tc[j] * o * (1.0 - o);
                    dcs[j] = dc * f;
                }
            }
            if t > 0 {
                let dg = &tape.d_gates[t * batch * h4..(t + 1) * batch * h4];
                panel_gemm(batch, dg, h4, &tape.panels, 0.0, &mut tape.carry, hd);
            }
        }
        let xs: &[f32] = if li == 0 {
            &tape.x
        } else {
            &tape.layers[li - 1].h
        };
        // Weight gradients over all steps at once: W_ih from the inputs, W_hh from h_{t−1}.
        gemm(
            inp,
            n,
            h4,
            xs,
            (1, inp),
            &tape.d_gates,
            (h4, 1),
            1.0,
            &mut grads[3 * li],
            h4,
        );
        if steps > 1 {
            let m = (steps - 1) * batch;
            gemm(
                hd,
                m,
                h4,
                &lt.h[..m * hd],
                (1, hd),
                &tape.d_gates[batch * h4..],
                (h4, 1),
                1.0,
                &mut grads[3 * li + 1],
                h4,
            );
        }
        let db = &mut grads[3 * li + 2];
        for row in tape.d_gates.chunks_exact(h4) {
            db.iter_mut().zip(row).for_each(|(g, &d)| *g += d);
        }
        if li > 0 {
            tape.d_seq_lower.resize(n * hd, 0.0);
            gemm(
                n,
                h4,
                hd,
                &tape.d_gates,
                (h4, 1),
                w_ih,
                (1, h4),
                0.0,
                &mut tape.d_seq_lower,
                hd,
            );
            std::mem::swap(&mut tape.d_seq, &mut tape.d_seq_lower);
        }
    }
    Ok(())
}

/// Shape of a discriminator for [`disc_grads`]: optional LSTM demo encoder, tanh MLP
/// `sa_in → hidden → hidden`, head `[emb, sa] → hidden (tanh) → 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiscShape {
    /// Encoded (s, a) width.
    pub sa_in: usize,
    /// MLP width.
    pub hidden: usize,
    /// The demo encoder, if any.
    pub lstm: Option<LstmShape>,
}

impl DiscShape {
    /// Number of parameter buffers, in [`crate::nets::Discriminator::init`]'s order.
    pub fn num_buffers(&self) -> usize {
        self.lstm.map_or(0, |l| l.num_buffers()) + 4 + 4
    }
}

/// One discriminator minibatch for [`disc_grads`].
#[derive(Debug, Clone, Copy)]
pub struct DiscBatch<'a> {
    /// Demo sequences `(K, L, sa_in)`, batch-major; empty without an encoder.
    pub demos: &'a [f32],
    /// `K`.
    pub num_demos: usize,
    /// `L`.
    pub demo_len: usize,
    /// Row `r` is conditioned on demo `demo_idx[r]`.
    pub demo_idx: &'a [u32],
    /// `(n, sa_in)` encoded (s, a) rows.
    pub sa: &'a [f32],
    /// `(n)` labels in {0, 1}.
    pub labels: &'a [f32],
}

/// Buffers of [`disc_grads`], reusable across steps.
#[derive(Debug, Default)]
pub struct DiscWorkspace {
    /// One per thread, each with its share of the demos and of the rows.
    sides: [DiscSide; 2],
    emb: Vec<f32>,
    /// The second thread's gradients, summed into the caller's after: the LSTM's buffers,
    /// the (s, a) MLP's, then the head's weight rows that read the (s, a) features.
    g_side: Vec<Vec<f32>>,
    /// The embeddings through the head's first layer, `(K, hidden)`.
    e: Vec<f32>,
    /// Per-demo sums of the head's pre-activation gradient, `(K, hidden)`.
    s: Vec<f32>,
    d_emb: Vec<f32>,
    /// The logits of the last step, `(n)`.
    pub logits: Vec<f32>,
}

/// One thread's share of a [`disc_grads`] step.
#[derive(Debug, Default)]
struct DiscSide {
    lstm: LstmTape,
    sa: Tape,
    /// The head's hidden layer on this side's rows: the (s, a) part of the pre-activation,
    /// then (with the demo part added) its tanh.
    z: Vec<f32>,
    /// Gradient wrt the head's pre-activation.
    dpre: Vec<f32>,
    /// Gradient wrt the (s, a) features.
    d_h: Vec<f32>,
}

/// The discriminator's mean BCE-with-logits loss on a batch (the stable form of
/// [`crate::nn::bce_with_logits`]) and its gradient, added into `grads` (laid out as
/// `params`). The logits are left in `ws.logits`.
///
/// The head's first layer reads `[emb_j, h(s, a)]`, so its pre-activation splits into a
/// demo part, one product per demo (`K` rows, not `n`), and an (s, a) part. Two threads
/// each take half the demos' LSTM pass (the costly, sequential part) and half the rows'
/// (s, a) MLP and (s, a) part of the head; between the passes, one thread joins the halves
/// (a few `K × hidden` products and the loss).
pub fn disc_grads(
    shape: &DiscShape,
    params: &[Vec<f32>],
    batch: &DiscBatch<'_>,
    ws: &mut DiscWorkspace,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    if params.len() != shape.num_buffers() || grads.len() != params.len() {
        return Err(RewardError::InvalidConfig(
            "discriminator buffers do not fit its shape".into(),
        ));
    }
    let n = batch.labels.len();
    let (w, hd) = (shape.sa_in, shape.hidden);
    if n == 0 || batch.sa.len() != n * w {
        return Err(RewardError::InvalidConfig(
            "discriminator batch is empty or ragged".into(),
        ));
    }
    let nl = shape.lstm.map_or(0, |l| l.num_buffers());
    let emb_w = shape.lstm.map_or(0, |l| l.hidden);
    let (lstm_p, rest) = params.split_at(nl);
    let (sa_p, head_p) = rest.split_at(4);
    let sa_sizes = [w, hd, hd];
    let sa_net = Dense::new(&sa_sizes, &[Act::Tanh, Act::Tanh], sa_p)?;
    let (w3, b3, w4, b4) = (&head_p[0], &head_p[1], &head_p[2], &head_p[3]);
    if w3.len() != (emb_w + hd) * hd || b3.len() != hd || w4.len() != hd || b4.len() != 1 {
        return Err(RewardError::InvalidConfig(
            "discriminator head buffers do not fit its shape".into(),
        ));
    }
    let (w3_e, w3_h) = w3.split_at(emb_w * hd);
    let k = batch.num_demos;
    let l_steps = batch.demo_len;
    if let Some(l) = &shape.lstm {
        if k == 0 || batch.demo_idx.len() != n || batch.demo_idx.iter().any(|&i| i as usize >= k) {
            return Err(RewardError::InvalidConfig(
                "demo indices do not fit the batch".into(),
            ));
        }
        if batch.demos.len() != k * l_steps * l.input {
            return Err(RewardError::InvalidConfig(format!(
                "demos have {} values, not {k}×{l_steps}×{}",
                batch.demos.len(),
                l.input
            )));
        }
    }
    // Side 0 takes demos 0..ka and rows 0..ra, side 1 the rest.
    let ka = if shape.lstm.is_some() { k / 2 } else { 0 };
    let kb = if shape.lstm.is_some() { k - ka } else { 0 };
    let ra = n / 2;
    let per = shape.lstm.map_or(0, |l| l_steps * l.input);
    let (demos_a, demos_b) = batch.demos.split_at((ka * per).min(batch.demos.len()));
    let DiscWorkspace {
        sides,
        emb,
        g_side,
        e,
        s,
        d_emb,
        logits,
    } = ws;
    let [side_a, side_b] = sides;

    let forward = |side: &mut DiscSide, demos: &[f32], kd: usize, lo: usize, hi: usize| {
        if let (Some(l), true) = (&shape.lstm, kd > 0) {
            lstm_forward(l, lstm_p, demos, kd, l_steps, &mut side.lstm)?;
        }
        let m = hi - lo;
        side.z.clear();
        if m > 0 {
            sa_net.forward(&batch.sa[lo * w..hi * w], m, &mut side.sa);
            for _ in 0..m {
                side.z.extend_from_slice(b3);
            }
            let h = side.sa.output();
            gemm(m, hd, hd, h, (hd, 1), w3_h, (hd, 1), 1.0, &mut side.z, hd);
        }
        Ok::<(), RewardError>(())
    };
    let (fa, fb) = join_flushed(
        || forward(side_a, demos_a, ka, 0, ra),
        || forward(side_b, demos_b, kb, ra, n),
    );
    fa?;
    fb?;

    emb.clear();
    if shape.lstm.is_some() {
        if ka > 0 {
            emb.extend_from_slice(side_a.lstm.final_hidden());
        }
        emb.extend_from_slice(side_b.lstm.final_hidden());
    }
    e.clear();
    e.resize(k * hd, 0.0);
    if emb_w > 0 {
        gemm(k, emb_w, hd, emb, (emb_w, 1), w3_e, (hd, 1), 0.0, e, hd);
    }
    // The head's hidden layer, the logits and the loss: mean of relu(z) − z·y +
    // ln(1 + e^−|z|), whose derivative is σ(z) − y.
    let mut loss = 0.0f64;
    logits.clear();
    s.clear();
    s.resize(k * hd, 0.0);
    let (g_lstm, g_rest) = grads.split_at_mut(nl);
    let (g_sa, g_head) = g_rest.split_at_mut(4);
    let (g_w3, g_rest) = g_head.split_at_mut(1);
    let (g_b3, g_rest) = g_rest.split_at_mut(1);
    let (g_w4, g_b4) = g_rest.split_at_mut(1);
    let (g_w3_e, g_w3_h) = g_w3[0].split_at_mut(emb_w * hd);
    for (side, lo, hi) in [(&mut *side_a, 0, ra), (&mut *side_b, ra, n)] {
        side.dpre.clear();
        side.dpre.resize((hi - lo) * hd, 0.0);
        for (i, r) in (lo..hi).enumerate() {
            let j = if emb_w > 0 {
                batch.demo_idx[r] as usize
            } else {
                0
            };
            let zr = &mut side.z[i * hd..(i + 1) * hd];
            if emb_w > 0 {
                zr.iter_mut()
                    .zip(&e[j * hd..(j + 1) * hd])
                    .for_each(|(a, &b)| *a += b);
            }
            tanh_inplace(zr);
            let logit = zr
                .iter()
                .zip(w4.iter())
                .fold(b4[0], |v, (&a, &b)| a.mul_add(b, v));
            let y = batch.labels[r];
            loss += (logit.max(0.0) - logit * y + (-logit.abs()).exp().ln_1p()) as f64;
            let dz = (sigmoid(logit) - y) / n as f32;
            logits.push(logit);
            g_b4[0][0] += dz;
            let dp = &mut side.dpre[i * hd..(i + 1) * hd];
            for c in 0..hd {
                g_w4[0][c] += zr[c] * dz;
                dp[c] = dz * w4[c] * (1.0 - zr[c] * zr[c]);
                g_b3[0][c] += dp[c];
            }
            if emb_w > 0 {
                s[j * hd..(j + 1) * hd]
                    .iter_mut()
                    .zip(dp.iter())
                    .for_each(|(a, &b)| *a += b);
            }
        }
    }
    loss /= n as f64;
    d_emb.clear();
    if emb_w > 0 {
        gemm(emb_w, k, hd, emb, (1, emb_w), s, (hd, 1), 1.0, g_w3_e, hd);
        d_emb.resize(k * emb_w, 0.0);
        gemm(k, hd, emb_w, s, (hd, 1), w3_e, (1, hd), 0.0, d_emb, emb_w);
    }

    g_side.resize_with(nl + 5, Vec::new);
    for (i, g) in g_side.iter_mut().enumerate() {
        let len = if i < nl + 4 { params[i].len() } else { hd * hd };
        g.clear();
        g.resize(len, 0.0);
    }
    let (dea, deb) = d_emb.split_at(ka * emb_w);
    let backward = |side: &mut DiscSide,
                    kd: usize,
                    d_emb: &[f32],
                    g_sa: &mut [Vec<f32>],
                    g_w3_h: &mut [f32],
                    g_lstm: &mut [Vec<f32>]| {
        let DiscSide {
            lstm,
            sa,
            dpre,
            d_h,
            ..
        } = side;
        let m = dpre.len() / hd.max(1);
        if m > 0 {
            gemm(
                hd,
                m,
                hd,
                sa.output(),
                (1, hd),
                dpre,
                (hd, 1),
                1.0,
                g_w3_h,
                hd,
            );
            d_h.resize(m * hd, 0.0);
            gemm(m, hd, hd, dpre, (hd, 1), w3_h, (1, hd), 0.0, d_h, hd);
            sa_net.backward(sa, d_h, g_sa, None);
        }
        if let (Some(l), true) = (&shape.lstm, kd > 0) {
            lstm_backward(l, lstm_p, lstm, d_emb, g_lstm)?;
        }
        Ok::<(), RewardError>(())
    };
    let (gb_lstm, gb_rest) = g_side.split_at_mut(nl);
    let (gb_sa, gb_w3_h) = gb_rest.split_at_mut(4);
    let (ba, bb) = join_flushed(
        || backward(side_a, ka, dea, g_sa, g_w3_h, g_lstm),
        || backward(side_b, kb, deb, gb_sa, &mut gb_w3_h[0], gb_lstm),
    );
    ba?;
    bb?;
    let targets = g_lstm
        .iter_mut()
        .chain(g_sa.iter_mut())
        .map(|g| g.as_mut_slice());
    for (g, h) in targets.chain(std::iter::once(g_w3_h)).zip(g_side.iter()) {
        g.iter_mut().zip(h).for_each(|(a, &b)| *a += b);
    }
    Ok(loss)
}

impl DiscWorkspace {
    /// The demo embeddings of the last [`disc_grads`] call, `(K, H)` (empty without an
    /// encoder).
    pub fn demo_embeddings(&self) -> &[f32] {
        &self.emb
    }
}

/// Buffers of [`disc_grad_penalty`], reusable across steps.
#[derive(Debug, Default)]
pub struct PenaltyWorkspace {
    a: [Vec<f32>; 3],
    g: [Vec<f32>; 4],
    u: [Vec<f32>; 3],
    r: Vec<f32>,
    ru: Vec<f32>,
    q: [Vec<f32>; 3],
    dz: Vec<f32>,
    delta: Vec<f32>,
    in3: Vec<f32>,
}

/// The gradient penalty of the robot-learning GAIL the paper builds on, `coef · mean_i
/// (‖∇ₓ f(x̂ᵢ)‖ − 1)²` with `f` the discriminator's logit and `x̂` rows of (s, a) input
/// (interpolates of expert and negative rows), and its gradient — a second-order one,
/// through the input gradient's own backward pass — added into the (s, a) MLP's and the
/// head's buffers of `grads`. Each row is conditioned on its embedding in `emb (n, H)`,
/// held constant: the penalty smooths the discriminator in (s, a), not the demo encoder.
#[allow(clippy::too_many_arguments)]
pub fn disc_grad_penalty(
    shape: &DiscShape,
    params: &[Vec<f32>],
    x: &[f32],
    emb: &[f32],
    coef: f32,
    ws: &mut PenaltyWorkspace,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let (w, hd) = (shape.sa_in, shape.hidden);
    let e_w = shape.lstm.map_or(0, |l| l.hidden);
    let nl = shape.lstm.map_or(0, |l| l.num_buffers());
    let n = x.len() / w.max(1);
    if params.len() != shape.num_buffers()
        || grads.len() != params.len()
        || n == 0
        || x.len() != n * w
        || emb.len() != n * e_w
    {
        return Err(RewardError::InvalidConfig(
            "gradient-penalty inputs do not fit the discriminator".into(),
        ));
    }
    let p = &params[nl..];
    let (w1, b1, w2, b2, w3, b3, w4) = (&p[0], &p[1], &p[2], &p[3], &p[4], &p[5], &p[6]);
    let i3 = e_w + hd;
    let PenaltyWorkspace {
        a,
        g,
        u,
        r,
        ru,
        q,
        dz,
        delta,
        in3,
    } = ws;
    let sq = |v: &[f32], out: &mut Vec<f32>| {
        out.clear();
        out.extend(v.iter().map(|&t| 1.0 - t * t));
    };
    // Forward: a1, a2 (the (s, a) MLP), a3 (the head's hidden layer on [e, a2]).
    let layer = |inp: &[f32], k: usize, wt: &[f32], b: &[f32], out: &mut Vec<f32>| {
        out.clear();
        for _ in 0..n {
            out.extend_from_slice(b);
        }
        gemm(n, k, hd, inp, (k, 1), wt, (hd, 1), 1.0, out, hd);
        tanh_inplace(out);
    };
    let [a1, a2, a3] = a;
    layer(x, w, w1, b1, a1);
    layer(a1, hd, w2, b2, a2);
    in3.clear();
    for i in 0..n {
        in3.extend_from_slice(&emb[i * e_w..(i + 1) * e_w]);
        in3.extend_from_slice(&a2[i * hd..(i + 1) * hd]);
    }
    layer(in3, i3, w3, b3, a3);
    // The input gradient: g3 = w4 on every row, u = g ⊙ (1 − a²), back through W3's (s, a)
    // rows, W2, W1.
    let [g0, g1, g2, g3] = g;
    g3.clear();
    for _ in 0..n {
        g3.extend_from_slice(&w4[..hd]);
    }
    let w3g = &w3[e_w * hd..];
    let [u1, u2, u3] = u;
    // One layer of the input gradient: s = 1 − a², u = g ⊙ s, then g_prev = u·Wᵀ for a
    // row-major W of `k × hd` (its transpose has strides (1, hd)).
    let step = |g: &[f32],
                a_l: &[f32],
                wt: &[f32],
                k: usize,
                s: &mut Vec<f32>,
                u: &mut Vec<f32>,
                prev: &mut Vec<f32>| {
        sq(a_l, s);
        u.clear();
        u.extend(g.iter().zip(s.iter()).map(|(&gv, &sv)| gv * sv));
        prev.resize(n * k, 0.0);
        gemm(n, hd, k, u, (hd, 1), wt, (1, hd), 0.0, prev, k);
    };
    let (mut s1, mut s2, mut s3) = (Vec::new(), Vec::new(), Vec::new());
    step(g3, a3, w3g, hd, &mut s3, u3, g2);
    step(g2, a2, w2, hd, &mut s2, u2, g1);
    step(g1, a1, w1, w, &mut s1, u1, g0);
    // The penalty and its gradient with respect to g0.
    let mut loss = 0.0f64;
    r.clear();
    r.resize(n * w, 0.0);
    for i in 0..n {
        let row = &g0[i * w..(i + 1) * w];
        let norm = row
            .iter()
            .map(|&v| (v as f64) * (v as f64))
            .sum::<f64>()
            .sqrt();
        loss += (norm - 1.0).powi(2);
        let k = (coef as f64 * 2.0 * (norm - 1.0) / norm.max(1e-12) / n as f64) as f32;
        for (o, &v) in r[i * w..(i + 1) * w].iter_mut().zip(row) {
            *o = k * v;
        }
    }
    loss *= coef as f64 / n as f64;
    let (g_sa, g_head) = grads[nl..].split_at_mut(4);
    // Back through the input-gradient pass, first layer first. At each layer: the weight's
    // share from g_{l−1} = u_l·W_lᵀ, the adjoint of u_l, then of g_l (through 1 − a²) and
    // of a_l (q_l, for the forward pass below).
    let mut back = |r_in: &[f32],
                    k: usize,
                    wt: &[f32],
                    rs: (usize, usize),
                    u_l: &[f32],
                    g_l: &[f32],
                    a_l: &[f32],
                    s_l: &[f32],
                    dw: &mut [f32],
                    q_l: &mut Vec<f32>,
                    r_out: &mut Vec<f32>| {
        // dW (k × hd, or its transpose view for W3g) += r_inᵀ · u_l.
        gemm(k, n, hd, r_in, (1, k), u_l, (hd, 1), 1.0, dw, rs.0);
        // ru = r_in · W (n × hd).
        ru.resize(n * hd, 0.0);
        gemm(n, k, hd, r_in, (k, 1), wt, rs, 0.0, ru, hd);
        r_out.clear();
        q_l.clear();
        for j in 0..n * hd {
            r_out.push(ru[j] * s_l[j]);
            q_l.push(-2.0 * a_l[j] * ru[j] * g_l[j]);
        }
    };
    let [q1, q2, q3] = q;
    let mut r1 = Vec::new();
    back(
        r,
        w,
        w1,
        (hd, 1),
        u1,
        g1,
        a1,
        &s1,
        &mut g_sa[0],
        q1,
        &mut r1,
    );
    let mut r2 = Vec::new();
    back(
        &r1,
        hd,
        w2,
        (hd, 1),
        u2,
        g2,
        a2,
        &s2,
        &mut g_sa[2],
        q2,
        &mut r2,
    );
    let mut r3 = Vec::new();
    back(
        &r2,
        hd,
        w3g,
        (hd, 1),
        u3,
        g3,
        a3,
        &s3,
        &mut g_head[0][e_w * hd..],
        q3,
        &mut r3,
    );
    // g3 is w4 broadcast: its adjoint sums into w4.
    for i in 0..n {
        for (gw, &v) in g_head[2][..hd].iter_mut().zip(&r3[i * hd..(i + 1) * hd]) {
            *gw += v;
        }
    }
    // The forward pass backward, with the q's injected at every hidden layer.
    let mut fwd_back = |d_a: &[f32],
                        s_l: &[f32],
                        inp: &[f32],
                        k: usize,
                        dw: &mut [f32],
                        db: &mut [f32]|
     -> Vec<f32> {
        dz.clear();
        dz.extend(d_a.iter().zip(s_l).map(|(&d, &sv)| d * sv));
        gemm(k, n, hd, inp, (1, k), dz, (hd, 1), 1.0, dw, hd);
        for row in dz.chunks_exact(hd) {
            db.iter_mut().zip(row).for_each(|(b, &v)| *b += v);
        }
        dz.clone()
    };
    let (gw3, rest) = g_head.split_at_mut(1);
    let dz3 = fwd_back(q3, &s3, in3, i3, &mut gw3[0], &mut rest[0]);
    // δ2 = dz3 · W3gᵀ + q2 (the embedding's share is dropped: it is held constant).
    delta.resize(n * hd, 0.0);
    gemm(n, hd, hd, &dz3, (hd, 1), w3g, (1, hd), 0.0, delta, hd);
    delta.iter_mut().zip(q2.iter()).for_each(|(d, &v)| *d += v);
    let d2 = delta.clone();
    let (gw1, rest) = g_sa.split_at_mut(2);
    let (gw2, gb2) = rest.split_at_mut(1);
    let dz2 = fwd_back(&d2, &s2, a1, hd, &mut gw2[0], &mut gb2[0]);
    gemm(n, hd, hd, &dz2, (hd, 1), w2, (1, hd), 0.0, delta, hd);
    delta.iter_mut().zip(q1.iter()).for_each(|(d, &v)| *d += v);
    let d1 = delta.clone();
    let (gw1a, gb1) = gw1.split_at_mut(1);
    fwd_back(&d1, &s1, x, w, &mut gw1a[0], &mut gb1[0]);
    Ok(loss)
}

/// Sizes of the four row groups of a proximity batch for [`prox_grads`], in this order:
/// states whose proximity is maximised, both ends of the constrained transitions (`s`,
/// then `s'`, equal counts), expert states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProxGroups {
    /// Non-expert states of the maximisation term.
    pub max: usize,
    /// Constrained transitions.
    pub pairs: usize,
    /// Expert states.
    pub expert: usize,
}

/// The Lagrangian of Eq. 3 as a loss (as [`crate::nn::proximity_loss`]:
/// `−mean p(a) + α·mean (p(s) − p(s') − ζ)⁺ + β·mean (p(e) − slack)⁺`) with `p = σ(mlp(x))`
/// or `clamp(mlp(x), 0, 1)` by `head` (`slack` absolute: [`crate::RewardConfig::expert_slack`]
/// times ζ), and its gradient added into `grads` (for the clamp, the gradient that
/// [`ProxHead::Clamp`] describes). `x` holds the groups' rows in [`ProxGroups`] order; `sizes`
/// are the MLP's widths (tanh hidden layers, a linear logit).
#[allow(clippy::too_many_arguments)]
pub fn prox_grads(
    sizes: &[usize],
    params: &[Vec<f32>],
    x: &[f32],
    groups: ProxGroups,
    (alpha, beta, zeta, slack): (f32, f32, f32, f32),
    head: ProxHead,
    ws: &mut ProxScratch,
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let layers = sizes.len().saturating_sub(1);
    let mut acts = vec![Act::Tanh; layers];
    if let Some(a) = acts.last_mut() {
        *a = Act::Identity;
    }
    let net = Dense::new(sizes, &acts, params)?;
    let ProxGroups { max, pairs, expert } = groups;
    let n = max + 2 * pairs + expert;
    if max == 0 || pairs == 0 || expert == 0 || x.len() != n * sizes[0] || sizes[layers] != 1 {
        return Err(RewardError::InvalidConfig(
            "proximity batch groups do not fit its rows".into(),
        ));
    }
    // The rows are independent until the loss pairs them: each half of the batch goes
    // through the network on its own core, forward and backward.
    let half = n / 2;
    let (xa, xb) = x.split_at(half * sizes[0]);
    let ProxScratch {
        tapes: [ta, tb],
        d,
        z,
        grads_b,
    } = ws;
    join_flushed(
        || net.forward(xa, half, ta),
        || net.forward(xb, n - half, tb),
    );
    z.clear();
    z.extend_from_slice(ta.output());
    z.extend_from_slice(tb.output());
    let p: Vec<f32> = z.iter().map(|&z| head.apply(z)).collect();
    d.clear();
    d.resize(n, 0.0);
    let (gain, viol, anchor);
    {
        let (pm, rest) = p.split_at(max);
        let (ps, rest) = rest.split_at(pairs);
        let (pn, pe) = rest.split_at(pairs);
        gain = pm.iter().map(|&v| v as f64).sum::<f64>() / max as f64;
        let mut v = 0.0f64;
        for i in 0..pairs {
            let e = ps[i] - pn[i] - zeta;
            if e > 0.0 {
                v += e as f64;
                d[max + i] += alpha / pairs as f32;
                d[max + pairs + i] -= alpha / pairs as f32;
            }
        }
        viol = v / pairs as f64;
        // p = σ(z) > 0, so (p − slack)⁺ is |p| when slack = 0.
        anchor = pe.iter().map(|&v| (v - slack).max(0.0) as f64).sum::<f64>() / expert as f64;
        d[..max].fill(-1.0 / max as f32);
        for (i, &v) in pe.iter().enumerate() {
            if v > slack {
                d[max + 2 * pairs + i] = beta / expert as f32;
            }
        }
    }
    match head {
        ProxHead::Sigmoid => {
            for (g, &q) in d.iter_mut().zip(&p) {
                *g *= q * (1.0 - q);
            }
        }
        // Outside [0, 1] only the part of the gradient that leads back in passes (descent
        // raises z when g < 0): a state below 0 still rises where Eq. 3 wants it higher.
        ProxHead::Clamp => {
            for (g, &z) in d.iter_mut().zip(z.iter()) {
                if (z < 0.0 && *g > 0.0) || (z > 1.0 && *g < 0.0) {
                    *g = 0.0;
                }
            }
        }
    }
    grads_b.resize_with(grads.len(), Vec::new);
    for (b, g) in grads_b.iter_mut().zip(grads.iter()) {
        b.clear();
        b.resize(g.len(), 0.0);
    }
    let (da, db) = d.split_at(half);
    join_flushed(
        || net.backward(ta, da, grads, None),
        || net.backward(tb, db, grads_b, None),
    );
    for (g, b) in grads.iter_mut().zip(grads_b.iter()) {
        g.iter_mut().zip(b).for_each(|(g, &b)| *g += b);
    }
    Ok(alpha as f64 * viol + beta as f64 * anchor - gain)
}

/// Buffers [`prox_grads`] reuses between calls: one tape per half of the batch, the loss
/// gradient, the logits, the second half's parameter gradients.
#[derive(Debug, Default)]
pub struct ProxScratch {
    tapes: [Tape; 2],
    d: Vec<f32>,
    z: Vec<f32>,
    grads_b: Vec<Vec<f32>>,
}

/// Per-column mean and standard deviation (population, in f64) of `dim`-wide rows, and
/// how many rows there were: the z-score statistics every input scaling here is fitted
/// with (the reward networks', the demo-conditioned policy's).
pub fn column_stats<'a>(
    rows: impl Iterator<Item = &'a [f32]> + Clone,
    dim: usize,
) -> (usize, Vec<f64>, Vec<f64>) {
    let mut n = 0usize;
    let mut mean = vec![0.0f64; dim];
    for r in rows.clone() {
        n += 1;
        mean.iter_mut().zip(r).for_each(|(m, &v)| *m += v as f64);
    }
    if n == 0 {
        return (0, mean, vec![0.0; dim]);
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut var = vec![0.0f64; dim];
    for r in rows {
        for ((s, &v), &m) in var.iter_mut().zip(r).zip(&mean) {
            *s += (v as f64 - m).powi(2);
        }
    }
    let sd = var.iter().map(|&v| (v / n as f64).sqrt()).collect();
    (n, mean, sd)
}

/// Adam without weight decay on flat buffers (PyTorch's defaults: β = 0.9, 0.999; ε = 1e-8),
/// the same update as candle's `AdamW` with zero decay.
#[derive(Debug, Clone)]
pub struct Adam {
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    t: u64,
    lr: f64,
}

impl Adam {
    /// Zero moments for buffers of the given lengths.
    pub fn new(lens: impl IntoIterator<Item = usize>, lr: f64) -> Self {
        let m: Vec<Vec<f32>> = lens.into_iter().map(|n| vec![0.0; n]).collect();
        Adam {
            v: m.clone(),
            m,
            t: 0,
            lr,
        }
    }

    /// One step: `params -= lr · m̂ / (√v̂ + ε)`. A non-finite gradient changes nothing and is
    /// an error.
    pub fn step(&mut self, params: &mut [Vec<f32>], grads: &[Vec<f32>]) -> Result<()> {
        if params.len() != self.m.len()
            || grads.len() != self.m.len()
            || (0..self.m.len())
                .any(|k| params[k].len() != self.m[k].len() || grads[k].len() != self.m[k].len())
        {
            return Err(RewardError::InvalidConfig(
                "Adam buffers do not fit its parameters".into(),
            ));
        }
        if !grads.iter().all(|g| all_finite(g)) {
            return Err(RewardError::InvalidValue(
                "a gradient is NaN or infinite: training diverged".into(),
            ));
        }
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
        let bc1 = 1.0 - 0.9f64.powi(t);
        let bc2 = 1.0 - 0.999f64.powi(t);
        let step = (self.lr / bc1) as f32;
        let inv_bc2 = (1.0 / bc2) as f32;
        let run = |params: &mut [Vec<f32>],
                   grads: &[Vec<f32>],
                   m: &mut [Vec<f32>],
                   v: &mut [Vec<f32>]| {
            for (((w, g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
                adam_update(w, g, m, v, (b1, b2, eps), step, inv_bc2, 1.0);
            }
        };
        // Each value's update is its own, so the buffers split across two threads at the
        // first one that passes half the values, with the same bits as one thread. A
        // discriminator's 400 000 values stream params and moments from L3: 0.4 ms a step.
        let total: usize = grads.iter().map(|g| g.len()).sum();
        let mut seen = 0;
        let cut = grads
            .iter()
            .position(|g| {
                seen += g.len();
                2 * seen >= total
            })
            .map_or(0, |i| i + 1);
        if total < PARALLEL_ADAM || cut == 0 || cut == grads.len() {
            run(params, grads, &mut self.m, &mut self.v);
        } else {
            let (pa, pb) = params.split_at_mut(cut);
            let (ga, gb) = grads.split_at(cut);
            let (ma, mb) = self.m.split_at_mut(cut);
            let (va, vb) = self.v.split_at_mut(cut);
            join_flushed(|| run(pa, ga, ma, va), || run(pb, gb, mb, vb));
        }
        Ok(())
    }
}

/// `Σ x²` in `f64`, over eight independent partial sums so that the loop vectorises (a
/// single running sum is one dependent add per element): 44 → 12 µs for the 76 000
/// gradient values of a 2×256 actor, a norm every PPO minibatch takes.
pub fn sum_squares(xs: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let mut chunks = xs.chunks_exact(8);
    for c in &mut chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += x as f64 * x as f64;
        }
    }
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&x| x as f64 * x as f64)
        .sum();
    acc.iter().sum::<f64>() + tail
}

/// Whether every value is finite, without an early exit so that the check vectorises.
pub fn all_finite(xs: &[f32]) -> bool {
    xs.iter().fold(true, |ok, x| ok & x.is_finite())
}

/// One Adam update of a buffer: moments `m`, `v` from the gradient `g · scale`, then
/// `w -= step · m / (√(v · inv_bc2) + eps)` (`step` already divided by β₁'s bias
/// correction). Shared by every hand-written optimiser of the workspace.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn adam_update(
    w: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    (b1, b2, eps): (f32, f32, f32),
    step: f32,
    inv_bc2: f32,
    scale: f32,
) {
    let args = AdamArgs {
        betas: (b1, b2, eps),
        step,
        inv_bc2,
        scale,
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the feature the function was compiled for.
            unsafe { adam_update_avx512(w, g, m, v, args) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: as above.
            unsafe { adam_update_avx(w, g, m, v, args) };
            return;
        }
    }
    adam_update_body(w, g, m, v, args)
}

/// The scalars of one [`adam_update`].
#[derive(Clone, Copy)]
struct AdamArgs {
    betas: (f32, f32, f32),
    step: f32,
    inv_bc2: f32,
    scale: f32,
}

/// Values an [`Adam::step`] needs before it splits across two threads.
const PARALLEL_ADAM: usize = 1 << 15;

/// Eight lanes instead of the baseline's four, for CPUs without AVX-512. The same
/// correctly rounded operations (no fused multiply-add), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn adam_update_avx(w: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], a: AdamArgs) {
    adam_update_body(w, g, m, v, a)
}

/// Sixteen lanes instead of the baseline's four. Every operation is a correctly rounded
/// IEEE one (no fused multiply-add), so the bits are those of the baseline loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn adam_update_avx512(w: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], a: AdamArgs) {
    adam_update_body(w, g, m, v, a)
}

#[inline(always)]
fn adam_update_body(w: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], a: AdamArgs) {
    let AdamArgs {
        betas: (b1, b2, eps),
        step,
        inv_bc2,
        scale,
    } = a;
    for (((w, &g), m), v) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = g * scale;
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *w -= step * *m / ((*v * inv_bc2).sqrt() + eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{DiscConfig, Discriminator};
    use crate::nn::{LstmConfig, ParamStore, bce_with_logits, to_vec};
    use candle_core::{Device, Tensor};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The second-order gradient of [`disc_grad_penalty`] against central differences of
    /// its loss, with and without a demo embedding.
    #[test]
    fn gradient_penalty_gradients_match_finite_differences() {
        for e_w in [0usize, 2] {
            let mut rng = ChaCha8Rng::seed_from_u64(21 + e_w as u64);
            let (w, hd, n) = (3usize, 5usize, 4usize);
            let shape = DiscShape {
                sa_in: w,
                hidden: hd,
                lstm: (e_w > 0).then_some(LstmShape {
                    input: w,
                    hidden: e_w,
                    layers: 1,
                }),
            };
            let nl = shape.lstm.map_or(0, |l| l.num_buffers());
            let mut sizes = vec![1; nl];
            sizes.extend([w * hd, hd, hd * hd, hd, (e_w + hd) * hd, hd, hd, 1]);
            let mut params: Vec<Vec<f32>> = sizes
                .iter()
                .map(|&k| (0..k).map(|_| rng.random_range(-0.8f32..0.8)).collect())
                .collect();
            let x: Vec<f32> = (0..n * w).map(|_| rng.random_range(-1.5f32..1.5)).collect();
            let emb: Vec<f32> = (0..n * e_w)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let mut ws = PenaltyWorkspace::default();
            let zeros = |p: &[Vec<f32>]| -> Vec<Vec<f32>> {
                p.iter().map(|v| vec![0.0; v.len()]).collect()
            };
            let mut grads = zeros(&params);
            let coef = 3.0;
            disc_grad_penalty(&shape, &params, &x, &emb, coef, &mut ws, &mut grads).unwrap();
            let mut worst = 0.0f64;
            for b in nl..params.len() {
                for k in 0..params[b].len() {
                    let h = 1e-3f32;
                    let mut f = |v: f32, params: &mut Vec<Vec<f32>>| {
                        params[b][k] = v;
                        let mut g = zeros(params);
                        disc_grad_penalty(&shape, params, &x, &emb, coef, &mut ws, &mut g).unwrap()
                    };
                    let v0 = params[b][k];
                    let num = (f(v0 + h, &mut params) - f(v0 - h, &mut params)) / (2.0 * h as f64);
                    params[b][k] = v0;
                    let got = grads[b][k] as f64;
                    let err = (got - num).abs() / (1e-2 + num.abs());
                    worst = worst.max(err);
                    assert!(err < 3e-2, "e_w {e_w} buffer {b}[{k}]: {got} vs {num}");
                }
            }
            // The penalised quantity is the logit's input gradient: the loss against central
            // differences of a plain forward in x.
            let logit = |xr: &[f32], er: &[f32]| -> f64 {
                let p = &params[nl..];
                let dense = |inp: &[f32], wt: &[f32], b: &[f32]| -> Vec<f32> {
                    (0..hd)
                        .map(|j| {
                            let z: f32 = b[j]
                                + inp
                                    .iter()
                                    .enumerate()
                                    .map(|(i, &v)| v * wt[i * hd + j])
                                    .sum::<f32>();
                            z.tanh()
                        })
                        .collect()
                };
                let a1 = dense(xr, &p[0], &p[1]);
                let a2 = dense(&a1, &p[2], &p[3]);
                let in3: Vec<f32> = er.iter().chain(&a2).copied().collect();
                let a3 = dense(&in3, &p[4], &p[5]);
                (p[7][0] + a3.iter().zip(&p[6]).map(|(a, b)| a * b).sum::<f32>()) as f64
            };
            let mut want = 0.0f64;
            for i in 0..n {
                let (xr, er) = (&x[i * w..(i + 1) * w], &emb[i * e_w..(i + 1) * e_w]);
                let mut sq = 0.0;
                for k in 0..w {
                    let (mut hi, mut lo) = (xr.to_vec(), xr.to_vec());
                    hi[k] += 1e-3;
                    lo[k] -= 1e-3;
                    let d = (logit(&hi, er) - logit(&lo, er)) / 2e-3;
                    sq += d * d;
                }
                want += (sq.sqrt() - 1.0).powi(2);
            }
            want *= coef as f64 / n as f64;
            let mut g = zeros(&params);
            let got = disc_grad_penalty(&shape, &params, &x, &emb, coef, &mut ws, &mut g).unwrap();
            assert!(
                (got - want).abs() < 1e-2 * want.max(1e-2),
                "penalty {got} vs {want}"
            );
            // The LSTM's buffers get nothing: the embedding is held constant.
            assert!(grads[..nl].iter().flatten().all(|&g| g == 0.0));
            eprintln!("gradient penalty, embedding width {e_w}: worst relative error {worst:.2e}");
        }
    }

    #[test]
    fn sum_squares_and_all_finite_match_their_definitions() {
        for n in [0usize, 1, 7, 8, 9, 100] {
            let xs: Vec<f32> = (0..n).map(|i| i as f32 * 0.25 - 3.0).collect();
            let want: f64 = xs.iter().map(|&x| (x as f64).powi(2)).sum();
            assert!(
                (sum_squares(&xs) - want).abs() <= 1e-12 * want.max(1.0),
                "n={n}"
            );
            assert!(all_finite(&xs));
        }
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut xs = vec![1.0f32; 19];
            xs[17] = bad;
            assert!(!all_finite(&xs));
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn adam_update_gives_the_baseline_bits_on_every_path() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 1000 + 13;
        let mut r = |s: f32| -> Vec<f32> { (0..n).map(|_| rng.random_range(-s..s)).collect() };
        let (w0, g, m0) = (r(1.0), r(1e-2), r(1e-3));
        let v0: Vec<f32> = r(1e-4).iter().map(|x| x.abs()).collect();
        let args = AdamArgs {
            betas: (0.9, 0.999, 1e-8),
            step: 3e-4,
            inv_bc2: 1.7,
            scale: 0.8,
        };
        let (mut w1, mut m1, mut v1) = (w0.clone(), m0.clone(), v0.clone());
        adam_update_body(&mut w1, &g, &mut m1, &mut v1, args);
        let (mut w2, mut m2, mut v2) = (w0, m0, v0);
        adam_update(
            &mut w2,
            &g,
            &mut m2,
            &mut v2,
            (0.9, 0.999, 1e-8),
            3e-4,
            1.7,
            0.8,
        );
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&w1), bits(&w2));
        assert_eq!(bits(&m1), bits(&m2));
        assert_eq!(bits(&v1), bits(&v2));
    }

    #[test]
    fn adam_step_split_across_threads_gives_one_threads_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // Past the threshold, cut inside the buffer list: the two-thread path.
        let lens = [30_000usize, 7, 20_000, 512];
        let params: Vec<Vec<f32>> = lens
            .iter()
            .map(|&n| (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect())
            .collect();
        let mut split = params.clone();
        let mut adam = Adam::new(lens, 1e-3);
        let mut one = params.clone();
        let (mut m, mut v): (Vec<Vec<f32>>, Vec<Vec<f32>>) = (
            lens.iter().map(|&n| vec![0.0; n]).collect(),
            lens.iter().map(|&n| vec![0.0; n]).collect(),
        );
        for t in 1..=3 {
            let grads: Vec<Vec<f32>> = lens
                .iter()
                .map(|&n| (0..n).map(|_| rng.random_range(-1e-2f32..1e-2)).collect())
                .collect();
            adam.step(&mut split, &grads).unwrap();
            let step = (1e-3 / (1.0 - 0.9f64.powi(t))) as f32;
            let inv_bc2 = (1.0 / (1.0 - 0.999f64.powi(t))) as f32;
            for k in 0..lens.len() {
                adam_update_body(
                    &mut one[k],
                    &grads[k],
                    &mut m[k],
                    &mut v[k],
                    AdamArgs {
                        betas: (0.9, 0.999, 1e-8),
                        step,
                        inv_bc2,
                        scale: 1.0,
                    },
                );
            }
        }
        let bits = |x: &[Vec<f32>]| x.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&split), bits(&one));
        assert_ne!(bits(&split), bits(&params));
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

    fn check_disc(with_lstm: bool) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (sa_in, hidden, lh, k, l, n) = (5usize, 16usize, 6usize, 3usize, 4usize, 10usize);
        let lstm = with_lstm.then_some(LstmConfig {
            input: sa_in,
            hidden: lh,
            layers: 2,
        });
        let mut store = ParamStore::default();
        let disc = Discriminator::init(
            &DiscConfig {
                sa_in,
                hidden,
                lstm: lstm.clone(),
            },
            &mut store,
            &mut rng,
        )
        .unwrap();
        let demos: Vec<f32> = (0..k * l * sa_in)
            .map(|_| rng.random_range(-1.5f32..1.5))
            .collect();
        let sa: Vec<f32> = (0..n * sa_in)
            .map(|_| rng.random_range(-1.5f32..1.5))
            .collect();
        let labels: Vec<f32> = (0..n).map(|i| (i % 2) as f32).collect();
        let idx: Vec<u32> = (0..n).map(|i| (i % k) as u32).collect();
        let dev = Device::Cpu;
        let emb = disc
            .encode(&Tensor::from_slice(&demos, (k, l, sa_in), &dev).unwrap())
            .unwrap();
        let z = disc
            .logits(
                emb.as_ref(),
                &Tensor::from_slice(&idx, n, &dev).unwrap(),
                &Tensor::from_slice(&sa, (n, sa_in), &dev).unwrap(),
            )
            .unwrap();
        let loss = bce_with_logits(&z, &Tensor::from_slice(&labels, n, &dev).unwrap()).unwrap();
        let want_grads = loss.backward().unwrap();
        let vars = store.vars();
        let params: Vec<Vec<f32>> = vars
            .iter()
            .map(|v| to_vec(v.as_tensor()).unwrap())
            .collect();
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let shape = DiscShape {
            sa_in,
            hidden,
            lstm: lstm.map(|c| LstmShape {
                input: c.input,
                hidden: c.hidden,
                layers: c.layers,
            }),
        };
        let mut ws = DiscWorkspace::default();
        let got = disc_grads(
            &shape,
            &params,
            &DiscBatch {
                demos: if with_lstm { &demos } else { &[] },
                num_demos: k,
                demo_len: l,
                demo_idx: &idx,
                sa: &sa,
                labels: &labels,
            },
            &mut ws,
            &mut grads,
        )
        .unwrap();
        let want = loss.to_scalar::<f32>().unwrap() as f64;
        assert!((got - want).abs() < 1e-5, "loss {got} vs {want}");
        for (a, b) in to_vec(&z).unwrap().iter().zip(&ws.logits) {
            assert!((a - b).abs() < 1e-5, "logit {a} vs {b}");
        }
        for (i, v) in vars.iter().enumerate() {
            let want = want_grads
                .get(v.as_tensor())
                .map(|g| to_vec(g).unwrap())
                .unwrap_or_else(|| vec![0.0; v.elem_count()]);
            let scale = want.iter().fold(1e-4f32, |s, &x| s.max(x.abs()));
            assert!(want.iter().any(|&x| x != 0.0), "buffer {i} has no gradient");
            for (a, b) in want.iter().zip(&grads[i]) {
                assert!((a - b).abs() <= 2e-4 * scale, "buffer {i}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn demo_conditioned_discriminator_gradients_match_candle() {
        check_disc(true);
    }

    #[test]
    fn plain_discriminator_gradients_match_candle() {
        check_disc(false);
    }

    #[test]
    fn proximity_gradients_match_candle() {
        use crate::nets::Proximity;
        use crate::nn::proximity_loss;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (od, h) = (4usize, 8usize);
        let mut store = ParamStore::default();
        let prox = Proximity::init(od, h, &mut store, "prox", &mut rng).unwrap();
        let groups = ProxGroups {
            max: 5,
            pairs: 6,
            expert: 3,
        };
        let n = groups.max + 2 * groups.pairs + groups.expert;
        let x: Vec<f32> = (0..n * od)
            .map(|_| rng.random_range(-2.0f32..2.0))
            .collect();
        let (alpha, beta, zeta, slack) = (3.0f32, 2.0f32, 0.01f32, 0.3f32);
        let dev = Device::Cpu;
        let p = prox
            .forward(&Tensor::from_slice(&x, (n, od), &dev).unwrap())
            .unwrap();
        let g = |a: usize, len: usize| p.narrow(0, a, len).unwrap();
        let (m, c) = (groups.max, groups.pairs);
        let loss = proximity_loss(
            &g(0, m),
            &g(m, c),
            &g(m + c, c),
            &g(m + 2 * c, groups.expert),
            (alpha as f64, beta as f64, zeta as f64, slack as f64),
        )
        .unwrap();
        let want_grads = loss.backward().unwrap();
        let vars = store.vars();
        let params: Vec<Vec<f32>> = vars
            .iter()
            .map(|v| to_vec(v.as_tensor()).unwrap())
            .collect();
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let got = prox_grads(
            &[od, h, h, 1],
            &params,
            &x,
            groups,
            (alpha, beta, zeta, slack),
            ProxHead::Sigmoid,
            &mut ProxScratch::default(),
            &mut grads,
        )
        .unwrap();
        let want = loss.to_scalar::<f32>().unwrap() as f64;
        assert!((got - want).abs() < 1e-5, "loss {got} vs {want}");
        for (i, v) in vars.iter().enumerate() {
            let want = to_vec(want_grads.get(v.as_tensor()).unwrap()).unwrap();
            let scale = want.iter().fold(1e-4f32, |s, &x| s.max(x.abs()));
            for (a, b) in want.iter().zip(&grads[i]) {
                assert!((a - b).abs() <= 2e-4 * scale, "buffer {i}: {a} vs {b}");
            }
        }
    }

    /// A proximity net whose output bias is `bias` and whose last layer's weights are
    /// scaled by `w_scale`, as flat parameter buffers.
    fn clamp_net(bias: f32, w_scale: f32) -> Vec<Vec<f32>> {
        use crate::nets::Proximity;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut store = ParamStore::default();
        Proximity::init(4, 8, &mut store, "prox", &mut rng).unwrap();
        let mut params: Vec<Vec<f32>> = store
            .vars()
            .iter()
            .map(|v| to_vec(v.as_tensor()).unwrap())
            .collect();
        let k = params.len();
        params[k - 2].iter_mut().for_each(|w| *w *= w_scale);
        params[k - 1] = vec![bias];
        params
    }

    /// [`prox_grads`] of a [`clamp_net`] with fixed multipliers (α 3, β 2, ζ 0.01, no slack).
    fn head_loss(
        head: ProxHead,
        params: &[Vec<f32>],
        x: &[f32],
        groups: ProxGroups,
        grads: &mut [Vec<f32>],
    ) -> f64 {
        prox_grads(
            &[4, 8, 8, 1],
            params,
            x,
            groups,
            (3.0, 2.0, 0.01, 0.0),
            head,
            &mut ProxScratch::default(),
            grads,
        )
        .unwrap()
    }

    fn clamp_loss(
        params: &[Vec<f32>],
        x: &[f32],
        groups: ProxGroups,
        grads: &mut [Vec<f32>],
    ) -> f64 {
        head_loss(ProxHead::Clamp, params, x, groups, grads)
    }

    #[test]
    fn clamped_proximity_gradients_match_finite_differences_inside_the_bounds() {
        // Outputs within 0.5 ± 0.1, where the clamp is the identity and its gradient exact.
        let params = clamp_net(0.5, 0.02);
        let groups = ProxGroups {
            max: 5,
            pairs: 6,
            expert: 3,
        };
        let n = groups.max + 2 * groups.pairs + groups.expert;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-2.0f32..2.0)).collect();
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        clamp_loss(&params, &x, groups, &mut grads);
        let h = 1e-2f32;
        let mut checked = 0;
        for (k, buf) in params.iter().enumerate() {
            for j in (0..buf.len()).step_by(7) {
                let mut up = params.clone();
                up[k][j] += h;
                let mut down = params.clone();
                down[k][j] -= h;
                let mut scratch: Vec<Vec<f32>> =
                    params.iter().map(|p| vec![0.0; p.len()]).collect();
                let fd = (clamp_loss(&up, &x, groups, &mut scratch)
                    - clamp_loss(&down, &x, groups, &mut scratch))
                    / (2.0 * h as f64);
                let g = grads[k][j] as f64;
                assert!(
                    (fd - g).abs() <= 2e-3 * (1.0 + g.abs()),
                    "buffer {k}[{j}]: analytic {g} vs finite difference {fd}"
                );
                checked += 1;
            }
        }
        assert!(checked > 20);
    }

    #[test]
    fn clamped_proximity_below_zero_still_rises_and_above_one_still_falls() {
        let groups = ProxGroups {
            max: 4,
            pairs: 3,
            expert: 2,
        };
        let n = groups.max + 2 * groups.pairs + groups.expert;
        let x: Vec<f32> = (0..n * 4).map(|i| (i as f32 * 0.37).sin()).collect();
        let last = |g: &[Vec<f32>]| g[g.len() - 1][0];
        // Every output far below 0: p ≡ 0, the loss is 0, and only the maximisation's
        // gradient passes: exactly −1 on the output bias (−1/max on each of max rows).
        let params = clamp_net(-5.0, 0.01);
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        assert_eq!(clamp_loss(&params, &x, groups, &mut grads), 0.0);
        assert!(
            (last(&grads) + 1.0).abs() < 1e-6,
            "bias grad {}",
            last(&grads)
        );
        // The sigmoid at the same logits has all but lost that gradient.
        let mut sig: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        head_loss(ProxHead::Sigmoid, &params, &x, groups, &mut sig);
        assert!(last(&sig).abs() < 0.01, "sigmoid bias grad {}", last(&sig));
        // Every output far above 1: p ≡ 1 and the expert anchor (β = 2 over 2 rows) is the
        // only gradient that points back into [0, 1]: +2 on the bias; the maximisation's
        // push further up is cut.
        let params = clamp_net(5.0, 0.01);
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let loss = clamp_loss(&params, &x, groups, &mut grads);
        assert!((loss - (2.0 * 1.0 - 1.0)).abs() < 1e-6, "loss {loss}");
        assert!(
            (last(&grads) - 2.0).abs() < 1e-5,
            "bias grad {}",
            last(&grads)
        );
    }

    #[test]
    fn column_stats_match_hand_values() {
        let rows = [[1.0f32, 5.0], [3.0, 5.0], [5.0, 5.0]];
        let (n, mean, sd) = column_stats(rows.iter().map(|r| &r[..]), 2);
        assert_eq!(n, 3);
        assert_eq!(mean, vec![3.0, 5.0]);
        assert!((sd[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12 && sd[1] == 0.0);
        let (n, _, sd) = column_stats(std::iter::empty(), 2);
        assert_eq!((n, sd), (0, vec![0.0, 0.0]));
    }

    #[test]
    fn adam_matches_candle() {
        use candle_nn::{AdamW, Optimizer, ParamsAdamW};
        let dev = Device::Cpu;
        let x = candle_core::Var::from_slice(&[0.5f32, -1.0, 2.0], 3, &dev).unwrap();
        let mut opt = AdamW::new(
            vec![x.clone()],
            ParamsAdamW {
                lr: 0.01,
                weight_decay: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let mut mine = vec![vec![0.5f32, -1.0, 2.0]];
        let mut adam = Adam::new([3], 0.01);
        for _ in 0..5 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.backward_step(&loss).unwrap();
            let g: Vec<f32> = mine[0].iter().map(|v| 2.0 * v).collect();
            adam.step(&mut mine, &[g]).unwrap();
        }
        for (a, b) in to_vec(x.as_tensor()).unwrap().iter().zip(&mine[0]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(adam.step(&mut mine, &[vec![f32::NAN; 3]]).is_err());
    }
}
