//! Activations: [`Act`] for the layers, and the vectorised logistic and `tanh` every layer
//! and the LSTM's gates run through.
//!
//! libm's scalar `expf` and `tanhf` do not vectorise; here both come from one branch-free
//! `e^y` polynomial (Cephes'), compiled for AVX-512 and AVX2 + FMA besides the baseline and
//! dispatched to the widest the CPU has.
//!
//! ```
//! let mut x = [-1.0f32, 0.0, 2.0];
//! mpg_nn::tanh_inplace(&mut x);
//! assert!((x[2] - 2.0f32.tanh()).abs() < 3e-7);
//! mpg_nn::Act::Relu.forward(&mut x);
//! assert_eq!(x[0], 0.0);
//! ```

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
    /// Apply the activation to `y` in place.
    pub fn forward(self, y: &mut [f32]) {
        match self {
            Act::Identity => {}
            Act::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Act::Tanh => tanh_inplace(y),
        }
    }

    /// Turn the gradient wrt the output `y` into the gradient wrt the pre-activation, in
    /// place.
    pub fn backward(self, y: &[f32], g: &mut [f32]) {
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

/// The logistic function, as candle computes it.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `e^y` for `y ≤ 0` (Cephes' `expf` polynomial, relative error ≈ 1e-7), branch-free so that
/// it vectorises.
#[inline(always)]
fn exp_neg(y: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23: adding it rounds to an integer.
    let y = y.max(-87.0);
    let m = y * LOG2E + MAGIC;
    let n = m - MAGIC;
    let r = (y - n * 0.693_359_4) - n * (-2.121_944_4e-4);
    let z = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let e = p * z + r + 1.0;
    let ni = (m.to_bits() as i32).wrapping_sub(0x4B40_0000);
    e * f32::from_bits(((ni + 127) << 23) as u32)
}

#[inline(always)]
fn tanh_one(x: f32) -> f32 {
    let ax = x.abs().min(9.0);
    let t = exp_neg(-2.0 * ax);
    ((1.0 - t) / (1.0 + t)).copysign(x)
}

#[inline(always)]
fn tanh_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = tanh_one(*v);
    }
}

/// `σ(x)` from `e^−|x|`, a select instead of a branch on the sign: no overflow on either
/// side, and the loop vectorises.
#[inline(always)]
fn sigmoid_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        let t = exp_neg(-v.abs());
        let s = 1.0 / (1.0 + t);
        *v = if *v >= 0.0 { s } else { t * s };
    }
}

/// `pub fn $name(x: &mut [f32])`: `$body` over the slice in place, compiled for AVX-512 and
/// for AVX2 + FMA besides the baseline, and run in the widest the CPU has.
macro_rules! simd_inplace {
    ($(#[$doc:meta])* $name:ident = $body:ident) => {
        $(#[$doc])*
        pub fn $name(x: &mut [f32]) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512(x: &mut [f32]) {
                    $body(x)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2(x: &mut [f32]) {
                    $body(x)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the feature the function was compiled for.
                    unsafe { avx512(x) };
                    return;
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    unsafe { avx2(x) };
                    return;
                }
            }
            $body(x)
        }
    };
}

simd_inplace! {
    /// The logistic function over a slice in place; absolute error below 1e-7 everywhere (the
    /// LSTM's gates: libm's scalar `expf` was 1% of a training run).
    sigmoid_inplace = sigmoid_body
}

simd_inplace! {
    /// `tanh` over a slice in place; absolute error below 3e-7 everywhere.
    tanh_inplace = tanh_body
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_accurate() {
        let mut xs: Vec<f32> = (-40_000..=40_000).map(|i| i as f32 * 1e-3).collect();
        xs.extend([
            0.0,
            -0.0,
            1e-8,
            -1e-8,
            88.0,
            -88.0,
            -104.0,
            f32::MAX,
            -f32::MAX,
        ]);
        let mut ys = xs.clone();
        sigmoid_inplace(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let want = 1.0 / (1.0 + (-*x as f64).exp());
            assert!(
                (want - *y as f64).abs() < 1e-7,
                "sigmoid({x}) = {y}, want {want}"
            );
        }
    }

    #[test]
    fn tanh_is_accurate() {
        let mut xs: Vec<f32> = (-20_000..=20_000).map(|i| i as f32 * 1e-3).collect();
        xs.extend([0.0, -0.0, 1e-8, -1e-8, 30.0, -100.0, f32::MAX, -f32::MAX]);
        let mut ys = xs.clone();
        tanh_inplace(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            assert!(
                (x.tanh() - y).abs() < 3e-7,
                "tanh({x}) = {y}, want {}",
                x.tanh()
            );
        }
    }
}
