//! Adam on flat buffers, with the AVX and AVX-512 update loops.
//!
//! One optimiser for every network of the workspace: the reward networks step with
//! [`Adam::step`], the policy with [`Adam::step_clipped`] (global-norm clipping), and a
//! loop over candle variables with [`Adam::begin`] / [`Adam::update`].
//!
//! ```
//! let mut adam = mpg_nn::Adam::new([2], 0.1);
//! let mut w = vec![vec![1.0f32, -1.0]];
//! for _ in 0..100 {
//!     let g = vec![w[0].iter().map(|x| 2.0 * x).collect()];
//!     adam.step(&mut w, &g)?;
//! }
//! assert!(w[0].iter().all(|x| x.abs() < 0.1));
//! assert_eq!(adam.t, 100);
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

use crate::error::{NnError, Result};
use crate::fp::join_flushed;
use crate::reduce::{all_finite, sum_squares};

/// β₁, β₂ and ε: PyTorch's defaults.
const BETAS: (f32, f32, f32) = (0.9, 0.999, 1e-8);

/// Adam without weight decay on flat buffers (PyTorch's defaults: β = 0.9, 0.999; ε = 1e-8),
/// the same update as candle's `AdamW` with zero decay.
#[derive(Debug, Clone)]
pub struct Adam {
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    /// Steps taken (the bias corrections' exponent; a checkpoint saves it with the moments).
    pub t: u64,
    /// Learning rate.
    pub lr: f64,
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
        self.check(params, grads)?;
        if !grads.iter().all(|g| all_finite(g)) {
            return Err(NnError::NonFinite(
                "a gradient is NaN or infinite: training diverged".into(),
            ));
        }
        let (step, inv_bc2) = self.advance();
        let (b1, b2, eps) = BETAS;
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

    /// Count a step; its step size `lr / (1 − β₁ᵗ)` and `1 / (1 − β₂ᵗ)`.
    fn advance(&mut self) -> (f32, f32) {
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        // f64 literals, not the f32 betas widened: these are the bits every run used.
        let bc1 = 1.0 - 0.9f64.powi(t);
        let bc2 = 1.0 - 0.999f64.powi(t);
        ((self.lr / bc1) as f32, (1.0 / bc2) as f32)
    }

    /// One step with the gradients first scaled so that their global norm is at most
    /// `max_norm`, on one thread; returns the norm before clipping. A non-finite norm changes
    /// nothing and is an error.
    pub fn step_clipped(
        &mut self,
        params: &mut [Vec<f32>],
        grads: &[Vec<f32>],
        max_norm: Option<f64>,
    ) -> Result<f64> {
        self.check(params, grads)?;
        let sq: f64 = grads.iter().map(|g| sum_squares(g)).sum();
        let norm = sq.sqrt();
        let (step, inv_bc2, scale) = self.begin(norm, max_norm)?;
        for (k, (w, g)) in params.iter_mut().zip(grads).enumerate() {
            self.update(k, w, g, step, inv_bc2, scale);
        }
        Ok(norm)
    }

    /// The start of a step taken buffer by buffer ([`Adam::update`]) for gradients whose
    /// global norm is `norm`: counts the step and returns its step size, `1 / (1 − β₂ᵗ)` and
    /// the clipping scale. A non-finite norm is an error and counts nothing.
    pub fn begin(&mut self, norm: f64, max_norm: Option<f64>) -> Result<(f32, f32, f32)> {
        if !norm.is_finite() {
            return Err(NnError::NonFinite(format!("gradient norm is {norm}")));
        }
        let scale = match max_norm {
            Some(c) if norm > c => (c / (norm + 1e-6)) as f32,
            _ => 1.0,
        };
        let (step, inv_bc2) = self.advance();
        Ok((step, inv_bc2, scale))
    }

    /// Update buffer `k` with the scalars of [`Adam::begin`].
    ///
    /// # Panics
    /// If `k` is not a buffer of this optimiser or `w`, `g` are not its length.
    pub fn update(
        &mut self,
        k: usize,
        w: &mut [f32],
        g: &[f32],
        step: f32,
        inv_bc2: f32,
        scale: f32,
    ) {
        let (m, v) = (&mut self.m[k], &mut self.v[k]);
        assert!(w.len() == m.len() && g.len() == m.len());
        adam_update(w, g, m, v, BETAS, step, inv_bc2, scale);
    }

    fn check(&self, params: &[Vec<f32>], grads: &[Vec<f32>]) -> Result<()> {
        if params.len() != self.m.len()
            || grads.len() != self.m.len()
            || (0..self.m.len())
                .any(|k| params[k].len() != self.m[k].len() || grads[k].len() != self.m[k].len())
        {
            return Err(NnError::Shape(
                "Adam buffers do not fit its parameters".into(),
            ));
        }
        Ok(())
    }

    /// The first and second moment estimates of buffer `k`.
    ///
    /// # Panics
    /// If `k` is not a buffer of this optimiser.
    pub fn moments(&self, k: usize) -> (&[f32], &[f32]) {
        (&self.m[k], &self.v[k])
    }

    /// Replace the moments of buffer `k` (from a checkpoint); they must keep its length.
    pub fn set_moments(&mut self, k: usize, m: Vec<f32>, v: Vec<f32>) -> Result<()> {
        match self.m.get(k) {
            Some(old) if old.len() == m.len() && m.len() == v.len() => {
                self.m[k] = m;
                self.v[k] = v;
                Ok(())
            }
            _ => Err(NnError::Shape(format!(
                "Adam has no buffer {k} of {} values",
                m.len()
            ))),
        }
    }

    /// Number of parameter buffers.
    pub fn num_buffers(&self) -> usize {
        self.m.len()
    }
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
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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
    fn adam_matches_candle() {
        use candle_nn::{AdamW, Optimizer, ParamsAdamW};
        let dev = candle_core::Device::Cpu;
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
        for (a, b) in x.as_tensor().to_vec1::<f32>().unwrap().iter().zip(&mine[0]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(adam.step(&mut mine, &[vec![f32::NAN; 3]]).is_err());
    }
}
