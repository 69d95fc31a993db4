//! The policy's networks as flat `f32` buffers: their initialisation, and a checkpointable
//! [`Adam`] over them.
//!
//! The buffers are laid out as [`mpg_nn::Dense`]'s (per layer `weight [in, out]` row-major,
//! then `bias [out]`): the same buffers train in place (see `backprop`), act through
//! [`mpg_nn::Dense`] views, and are saved.

use mpg_nn::NnError;
use rand::RngExt;

use crate::error::{Result, TrainError};
use crate::weights::{Named, Tensors};

pub use mpg_nn::FastMlp;

impl From<NnError> for TrainError {
    /// As the reward core's errors: these passes lived there before, and a caller sees the
    /// same error as then.
    fn from(e: NnError) -> Self {
        mpg_reward::RewardError::from(e).into()
    }
}

/// A numeric-stack error about the caller's buffers as an invalid input, with its message.
pub(crate) fn invalid_input(e: NnError) -> TrainError {
    match e {
        NnError::Shape(m) => TrainError::InvalidInput(m),
        e => e.into(),
    }
}

/// The parameters of a network `sizes[0] → … → sizes[last]`. Weights are uniform in
/// `±1/√fan_in` (PyTorch's `nn.Linear` default); the output layer is scaled by `out_scale`
/// (a small value makes a fresh policy's mean ≈ 0, as SB3's orthogonal init with gain 0.01
/// does) and its bias is zero. Draws per layer: the weights row by row, then the bias.
pub fn init_mlp(
    sizes: &[usize],
    out_scale: f64,
    rng: &mut impl rand::Rng,
) -> Result<Vec<Vec<f32>>> {
    if sizes.len() < 2 {
        return Err(TrainError::Config(
            "a network needs at least one layer".into(),
        ));
    }
    let mut params = Vec::with_capacity(2 * (sizes.len() - 1));
    for (l, w) in sizes.windows(2).enumerate() {
        let (fan_in, fan_out) = (w[0], w[1]);
        let mut bound = 1.0 / (fan_in as f64).sqrt();
        if l + 2 == sizes.len() {
            bound *= out_scale;
        }
        let b32 = bound as f32;
        let wv: Vec<f32> = (0..fan_in * fan_out)
            .map(|_| rng.random_range(-b32..=b32))
            .collect();
        let bv: Vec<f32> = if l + 2 == sizes.len() {
            vec![0.0; fan_out]
        } else {
            (0..fan_out).map(|_| rng.random_range(-b32..=b32)).collect()
        };
        params.push(wv);
        params.push(bv);
    }
    Ok(params)
}

/// The shapes of [`init_mlp`]'s buffers: `[in, out]` then `[out]` per layer.
pub fn mlp_shapes(sizes: &[usize]) -> Vec<Vec<usize>> {
    sizes
        .windows(2)
        .flat_map(|w| [vec![w[0], w[1]], vec![w[1]]])
        .collect()
}

/// Adam (no weight decay) over parameter buffers whose moment estimates can be saved and
/// restored, so a resumed run continues exactly where it stopped.
///
/// The update is [`mpg_nn::Adam`]'s (its fields, such as the step count `t`, read through
/// this type); this type adds the buffers' shapes, checked on every step and kept in the
/// checkpoint.
#[derive(Debug)]
pub struct Adam {
    shapes: Vec<Vec<usize>>,
    opt: mpg_nn::Adam,
}

impl std::ops::Deref for Adam {
    type Target = mpg_nn::Adam;

    fn deref(&self) -> &mpg_nn::Adam {
        &self.opt
    }
}

impl std::ops::DerefMut for Adam {
    fn deref_mut(&mut self) -> &mut mpg_nn::Adam {
        &mut self.opt
    }
}

/// A non-finite gradient norm as a diverged run.
fn diverged(e: NnError) -> TrainError {
    match e {
        NnError::NonFinite(m) => TrainError::Diverged(m),
        e => e.into(),
    }
}

impl Adam {
    /// Adam over buffers of `shapes` with PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(shapes: Vec<Vec<usize>>, lr: f64) -> Self {
        let opt = mpg_nn::Adam::new(shapes.iter().map(|s| s.iter().product()), lr);
        Adam { shapes, opt }
    }

    /// One Adam step on `params` (in the order of the shapes) with their gradients; the
    /// gradients are first scaled so their global norm is at most `max_norm`. Returns the
    /// norm before clipping. A non-finite norm changes nothing and is an error.
    pub fn step_buffers(
        &mut self,
        params: &mut [Vec<f32>],
        grads: &[Vec<f32>],
        max_norm: Option<f64>,
    ) -> Result<f64> {
        let fits = |k: usize| {
            let n: usize = self.shapes[k].iter().product();
            params[k].len() == n && grads[k].len() == n
        };
        if params.len() != self.shapes.len()
            || grads.len() != self.shapes.len()
            || !(0..self.shapes.len()).all(fits)
        {
            return Err(TrainError::InvalidInput(
                "Adam buffers do not match its variables".into(),
            ));
        }
        self.opt
            .step_clipped(params, grads, max_norm)
            .map_err(diverged)
    }

    /// Named moment tensors for a checkpoint.
    pub(crate) fn named(&self, prefix: &str) -> Vec<Named<'_>> {
        let mut out = Vec::with_capacity(2 * self.shapes.len());
        for (i, shape) in self.shapes.iter().enumerate() {
            let (m, v) = self.opt.moments(i);
            out.push((format!("{prefix}.m.{i}"), shape.clone(), m));
            out.push((format!("{prefix}.v.{i}"), shape.clone(), v));
        }
        out
    }

    /// Restore moments saved by [`Adam::named`] (and the step count from elsewhere).
    pub(crate) fn load(&mut self, prefix: &str, tensors: &Tensors, t: u64) -> Result<()> {
        for (i, shape) in self.shapes.iter().enumerate() {
            let m = tensors.get(&format!("{prefix}.m.{i}"), shape)?.to_vec();
            let v = tensors.get(&format!("{prefix}.v.{i}"), shape)?.to_vec();
            self.opt.set_moments(i, m, v)?;
        }
        self.opt.t = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut x = vec![vec![3.0f32, -2.0]];
        let mut opt = Adam::new(vec![vec![2]], 0.1);
        for _ in 0..300 {
            let g = vec![x[0].iter().map(|v| 2.0 * v).collect::<Vec<f32>>()];
            opt.step_buffers(&mut x, &g, Some(1.0)).unwrap();
        }
        assert!(x[0].iter().all(|a| a.abs() < 0.05), "{x:?}");
        assert!(opt.step_buffers(&mut x, &[vec![0.0; 3]], None).is_err());
    }
}
