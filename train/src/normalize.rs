//! Observation scaling (see [`ObsNorm`]).

use serde::{Deserialize, Serialize};

use crate::config::ObsNorm;
use crate::error::{Result, TrainError};
use mpg_envs::Space;

/// Clip of running-normalised observations, in standard deviations (robot-learning's 5).
const RUNNING_CLIP: f32 = 5.0;

/// Scales raw observations into the networks' inputs: `(x − shift) · scale`, clipped for the
/// running mode. Serialisable, so a saved policy carries the scaling it was trained with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    mode: ObsNorm,
    shift: Vec<f32>,
    scale: Vec<f32>,
    /// Running statistics (running mode only), in f64 so long runs do not lose precision.
    mean: Vec<f64>,
    m2: Vec<f64>,
    count: f64,
    /// Floor of the standard deviation the statistics divide by, in observation units
    /// (see [`ObsNormalizer::with_std_floor`]).
    #[serde(default = "default_std_floor")]
    std_floor: f64,
}

/// The floor every normaliser had before it could be set: `1 / sqrt(var + 1e-8)`.
fn default_std_floor() -> f64 {
    1e-4
}

impl ObsNormalizer {
    /// A normaliser of `mode` for an observation space.
    pub fn new(mode: ObsNorm, space: &Space) -> Result<Self> {
        let dim = space.flat_dim();
        let (mut shift, mut scale) = (vec![0.0; dim], vec![1.0; dim]);
        if mode == ObsNorm::Bounds {
            let Space::Box { low, high } = space else {
                return Err(TrainError::Config(
                    "obs_norm `bounds` needs a Box observation space".into(),
                ));
            };
            for i in 0..dim {
                let (l, h) = (low[i], high[i]);
                if !(l.is_finite() && h.is_finite()) {
                    return Err(TrainError::Config(format!(
                        "obs_norm `bounds`: element {i} has bounds [{l}, {h}]"
                    )));
                }
                shift[i] = 0.5 * (l + h);
                // A degenerate (constant) element passes through centred.
                scale[i] = if h > l { 2.0 / (h - l) } else { 1.0 };
            }
        }
        Ok(ObsNormalizer {
            mode,
            shift,
            scale,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            count: 0.0,
            std_floor: default_std_floor(),
        })
    }

    /// Divide by `sqrt(var + floor²)` instead of the standard deviation alone, so an element
    /// that barely moves in the demos (a resting block's quaternion, a coordinate the task
    /// never changes) is not blown up to unit spread and read as a feature. In observation
    /// units; the default is 1e-4. Set it before [`ObsNormalizer::fit`].
    pub fn with_std_floor(mut self, floor: f64) -> Result<Self> {
        if !(floor.is_finite() && floor >= 0.0) {
            return Err(TrainError::Config(format!(
                "obs_std_floor must be finite and >= 0, got {floor}"
            )));
        }
        self.std_floor = floor;
        Ok(self)
    }

    /// The scaling mode.
    pub fn mode(&self) -> ObsNorm {
        self.mode
    }

    /// Observation width.
    pub fn dim(&self) -> usize {
        self.shift.len()
    }

    /// Fold a batch of raw observations (`rows × dim`) into the running statistics; a no-op
    /// for the fixed modes.
    pub fn update(&mut self, obs: &[f32]) {
        if self.mode != ObsNorm::Running {
            return;
        }
        self.fold(obs);
    }

    /// The initial statistics: the running modes start from `obs` (the demos), `demos`
    /// keeps them for good (elements constant in `obs` pass through centred); a no-op for
    /// `none` and `bounds`.
    pub fn fit(&mut self, obs: &[f32]) {
        if !matches!(self.mode, ObsNorm::Running | ObsNorm::Demos) {
            return;
        }
        self.fold(obs);
        if self.mode == ObsNorm::Demos {
            for i in 0..self.dim() {
                if self.count > 0.0 && self.m2[i] / self.count < 1e-12 {
                    self.scale[i] = 1.0;
                }
            }
        }
    }

    fn fold(&mut self, obs: &[f32]) {
        if self.dim() == 0 {
            return;
        }
        let d = self.dim();
        let n = (obs.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        // Chan et al.'s parallel merge of (count, mean, M2).
        let mut bmean = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for (m, &x) in bmean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        bmean.iter_mut().for_each(|m| *m /= n);
        let mut bm2 = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for ((s, &x), m) in bm2.iter_mut().zip(row).zip(&bmean) {
                let e = x as f64 - m;
                *s += e * e;
            }
        }
        let tot = self.count + n;
        for i in 0..d {
            let delta = bmean[i] - self.mean[i];
            self.mean[i] += delta * n / tot;
            self.m2[i] += bm2[i] + delta * delta * self.count * n / tot;
        }
        self.count = tot;
        for i in 0..d {
            let var = self.m2[i] / self.count;
            self.shift[i] = self.mean[i] as f32;
            let floor2 = self.std_floor * self.std_floor;
            self.scale[i] = (1.0 / (var + floor2).sqrt()) as f32;
        }
    }

    /// Scale `rows × dim` raw observations into `out`.
    pub fn apply(&self, raw: &[f32], out: &mut [f32]) {
        let d = self.dim();
        let clip = matches!(self.mode, ObsNorm::Running | ObsNorm::Demos);
        for (o_row, r_row) in out.chunks_exact_mut(d).zip(raw.chunks_exact(d)) {
            for i in 0..d {
                let v = (r_row[i] - self.shift[i]) * self.scale[i];
                o_row[i] = if clip {
                    v.clamp(-RUNNING_CLIP, RUNNING_CLIP)
                } else {
                    v
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_map_to_unit_box() {
        let s = Space::Box {
            low: vec![1.0, 0.0],
            high: vec![6.0, 3.0],
        };
        let n = ObsNormalizer::new(ObsNorm::Bounds, &s).unwrap();
        let mut out = [0.0; 4];
        n.apply(&[1.0, 3.0, 3.5, 1.5], &mut out);
        assert_eq!(out, [-1.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn running_stats_match_batch_stats() {
        let s = Space::uniform_box(1, -10.0, 10.0);
        let mut n = ObsNormalizer::new(ObsNorm::Running, &s).unwrap();
        n.update(&[1.0, 2.0, 3.0]);
        n.update(&[4.0, 5.0]);
        // mean 3, population variance 2
        let mut out = [0.0; 1];
        n.apply(&[3.0 + 2f32.sqrt()], &mut out);
        assert!((out[0] - 1.0).abs() < 1e-4, "{}", out[0]);
    }

    #[test]
    fn demo_stats_are_fixed_and_constant_elements_pass_centred() {
        let s = Space::uniform_box(2, -10.0, 10.0);
        let mut n = ObsNormalizer::new(ObsNorm::Demos, &s).unwrap();
        n.fit(&[1.0, 7.0, 3.0, 7.0]);
        n.update(&[100.0, 100.0]);
        let mut out = [0.0; 2];
        n.apply(&[3.0, 8.0], &mut out);
        // Element 0: mean 2, sd 1; element 1: constant 7, scale 1.
        assert!(
            (out[0] - 1.0).abs() < 1e-4 && (out[1] - 1.0).abs() < 1e-6,
            "{out:?}"
        );
    }

    #[test]
    fn std_floor_keeps_a_barely_moving_element_small() {
        let s = Space::uniform_box(1, -10.0, 10.0);
        let rows = [1.0, 1.0 + 1e-3, 1.0 - 1e-3, 1.0];
        let mut plain = ObsNormalizer::new(ObsNorm::Demos, &s).unwrap();
        plain.fit(&rows);
        let mut floored = ObsNormalizer::new(ObsNorm::Demos, &s)
            .unwrap()
            .with_std_floor(0.1)
            .unwrap();
        floored.fit(&rows);
        let (mut a, mut b) = ([0.0; 1], [0.0; 1]);
        plain.apply(&[1.01], &mut a);
        floored.apply(&[1.01], &mut b);
        // sd ≈ 7e-4: unfloored, a 1 cm move is clipped at 5 sd; floored it is ~0.1.
        assert_eq!(a[0], 5.0);
        assert!((b[0] - 0.1).abs() < 0.01, "{b:?}");
        assert!(
            ObsNormalizer::new(ObsNorm::Demos, &s)
                .unwrap()
                .with_std_floor(f64::NAN)
                .is_err()
        );
    }
}
