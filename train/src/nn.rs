//! The policy's networks as candle variables, their inference copy ([`FastMlp`], the one of
//! [`mpg_nn`]), and a checkpointable [`Adam`] over the variables.
//!
//! Rollouts and evaluation run the weights through [`FastMlp`]: plain `f32` buffers and one
//! `sgemm` per layer, batched across envs. Per env step that is the hot path of the trainer,
//! and candle's per-op dispatch would cost more than the arithmetic at these batch sizes.

use candle_core::{DType, Device, Tensor, Var};
use mpg_nn::{Act, NnError};
use rand::RngExt;

use crate::error::{Result, TrainError};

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

/// A fully connected network: hidden layers with relu, a linear output.
#[derive(Debug)]
pub struct Mlp {
    /// `(weight [in, out], bias [out])` per layer.
    layers: Vec<(Var, Var)>,
}

impl Mlp {
    /// A network `sizes[0] → … → sizes[last]`. Weights are uniform in `±1/√fan_in`
    /// (PyTorch's `nn.Linear` default); the output layer is scaled by `out_scale` (a small
    /// value makes a fresh policy's mean ≈ 0, as SB3's orthogonal init with gain 0.01 does).
    pub fn new(
        sizes: &[usize],
        out_scale: f64,
        rng: &mut impl rand::Rng,
        dev: &Device,
    ) -> Result<Self> {
        if sizes.len() < 2 {
            return Err(TrainError::Config(
                "a network needs at least one layer".into(),
            ));
        }
        let mut layers = Vec::with_capacity(sizes.len() - 1);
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
            layers.push((
                Var::from_tensor(&Tensor::from_vec(wv, (fan_in, fan_out), dev)?)?,
                Var::from_tensor(&Tensor::from_vec(bv, fan_out, dev)?)?,
            ));
        }
        Ok(Mlp { layers })
    }

    /// Forward `x [batch, in]` to `[batch, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (l, (w, b)) in self.layers.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if l < last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s: Vec<usize> = self.layers.iter().map(|(w, _)| w.dims()[0]).collect();
        s.extend(self.layers.last().map(|(w, _)| w.dims()[1]));
        s
    }

    /// The trainable variables, weight then bias per layer.
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// Named tensors for a checkpoint: `{prefix}.{layer}.weight` / `.bias`.
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (l, (w, b)) in self.layers.iter().enumerate() {
            out.push((format!("{prefix}.{l}.weight"), w.as_tensor().clone()));
            out.push((format!("{prefix}.{l}.bias"), b.as_tensor().clone()));
        }
        out
    }

    /// Load weights saved by [`Mlp::named`]; shapes must match.
    pub fn load(
        &self,
        prefix: &str,
        tensors: &std::collections::HashMap<String, Tensor>,
    ) -> Result<()> {
        for (name, t) in self.named(prefix) {
            let v = self.var_named(prefix, &name);
            let src = tensors
                .get(&name)
                .ok_or_else(|| TrainError::InvalidInput(format!("checkpoint lacks `{name}`")))?;
            if src.dims() != t.dims() {
                return Err(TrainError::InvalidInput(format!(
                    "`{name}` has shape {:?} in the checkpoint, {:?} here",
                    src.dims(),
                    t.dims()
                )));
            }
            if let Some(v) = v {
                v.set(&src.to_dtype(DType::F32)?)?;
            }
        }
        Ok(())
    }

    fn var_named(&self, prefix: &str, name: &str) -> Option<&Var> {
        self.layers.iter().enumerate().find_map(|(l, (w, b))| {
            if name == format!("{prefix}.{l}.weight") {
                Some(w)
            } else if name == format!("{prefix}.{l}.bias") {
                Some(b)
            } else {
                None
            }
        })
    }

    /// A copy of the current weights for fast inference: relu hidden layers, a linear
    /// output.
    pub fn snapshot(&self) -> Result<FastMlp> {
        let sizes = self.sizes();
        let mut params = Vec::with_capacity(2 * self.layers.len());
        for (w, b) in &self.layers {
            params.push(w.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            params.push(b.as_tensor().to_vec1::<f32>()?);
        }
        let mut acts = vec![Act::Relu; self.layers.len()];
        if let Some(a) = acts.last_mut() {
            *a = Act::Identity;
        }
        Ok(FastMlp::new(sizes, acts, params)?)
    }
}

/// Hidden-layer buffers of a [`FastMlp`] forward, reused across calls.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Scratch {
    /// Forward `batch` rows of `x` (`batch × input_dim`) through `net` into `y`
    /// (`batch × output_dim`).
    pub fn forward(&mut self, net: &FastMlp, x: &[f32], batch: usize, y: &mut [f32]) -> Result<()> {
        net.forward_checked(x, batch, y, &mut self.a, &mut self.b)
            .map_err(invalid_input)
    }
}

/// Adam (no weight decay) over candle variables whose moment estimates can be saved and
/// restored, so a resumed run continues exactly where it stopped; candle's own optimiser
/// keeps its state private.
///
/// The update is [`mpg_nn::Adam`]'s (its fields, such as the step count `t`, read through
/// this type): one pass per variable on plain `f32` buffers instead of a dozen candle ops,
/// each allocating a tensor, which dominated small-network updates.
#[derive(Debug)]
pub struct Adam {
    vars: Vec<Var>,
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
    /// Adam over `vars` with PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(vars: Vec<Var>, lr: f64) -> Result<Self> {
        let opt = mpg_nn::Adam::new(vars.iter().map(|v| v.elem_count()), lr);
        Ok(Adam { vars, opt })
    }

    /// One Adam step; gradients are first scaled so their global norm is at most `max_norm`.
    /// Returns the norm before clipping. A non-finite norm changes nothing and is an error.
    pub fn step(
        &mut self,
        grads: &candle_core::backprop::GradStore,
        max_norm: Option<f64>,
    ) -> Result<f64> {
        let mut gs: Vec<Option<Vec<f32>>> = Vec::with_capacity(self.vars.len());
        let mut sq = 0.0f64;
        for var in &self.vars {
            match grads.get(var.as_tensor()) {
                Some(g) => {
                    let g = g.flatten_all()?.to_vec1::<f32>()?;
                    sq += mpg_nn::sum_squares(&g);
                    gs.push(Some(g));
                }
                None => gs.push(None),
            }
        }
        let norm = sq.sqrt();
        let (step, inv_bc2, scale) = self.opt.begin(norm, max_norm).map_err(diverged)?;
        for (k, g) in gs.into_iter().enumerate() {
            let Some(g) = g else { continue };
            let var = self.vars[k].clone();
            let mut w = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            self.opt.update(k, &mut w, &g, step, inv_bc2, scale);
            let t = Tensor::from_vec(w, var.as_tensor().shape(), var.as_tensor().device())?;
            var.set(&t)?;
        }
        Ok(norm)
    }

    /// One Adam step on plain buffers holding the variables' values (in the order of the
    /// variables, see [`Adam::values`]) with their gradients; the same update as
    /// [`Adam::step`], for training loops that compute gradients by hand. The variables
    /// themselves change only at [`Adam::store`].
    pub fn step_buffers(
        &mut self,
        params: &mut [Vec<f32>],
        grads: &[Vec<f32>],
        max_norm: Option<f64>,
    ) -> Result<f64> {
        let fits = |k: usize| {
            let n = self.vars[k].elem_count();
            params[k].len() == n && grads[k].len() == n
        };
        if params.len() != self.vars.len()
            || grads.len() != self.vars.len()
            || !(0..self.vars.len()).all(fits)
        {
            return Err(TrainError::InvalidInput(
                "Adam buffers do not match its variables".into(),
            ));
        }
        self.opt
            .step_clipped(params, grads, max_norm)
            .map_err(diverged)
    }

    /// The variables' current values, flattened, in order.
    pub fn values(&self) -> Result<Vec<Vec<f32>>> {
        self.vars
            .iter()
            .map(|v| Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }

    /// Write buffers from [`Adam::values`] / [`Adam::step_buffers`] back into the variables.
    pub fn store(&self, params: &[Vec<f32>]) -> Result<()> {
        if params.len() != self.vars.len() {
            return Err(TrainError::InvalidInput(
                "Adam buffers do not match its variables".into(),
            ));
        }
        for (var, w) in self.vars.iter().zip(params) {
            let t = Tensor::from_slice(w, var.as_tensor().shape(), var.as_tensor().device())?;
            var.set(&t)?;
        }
        Ok(())
    }

    /// Named moment tensors for a checkpoint.
    pub fn named(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (i, var) in self.vars.iter().enumerate() {
            let shape = var.as_tensor().shape();
            let dev = var.as_tensor().device();
            let (m, v) = self.opt.moments(i);
            out.push((
                format!("{prefix}.m.{i}"),
                Tensor::from_slice(m, shape, dev)?,
            ));
            out.push((
                format!("{prefix}.v.{i}"),
                Tensor::from_slice(v, shape, dev)?,
            ));
        }
        Ok(out)
    }

    /// Restore moments saved by [`Adam::named`] (and the step count from elsewhere).
    pub fn load(
        &mut self,
        prefix: &str,
        tensors: &std::collections::HashMap<String, Tensor>,
        t: u64,
    ) -> Result<()> {
        for (i, var) in self.vars.iter().enumerate() {
            let mut mv = Vec::with_capacity(2);
            for kind in ["m", "v"] {
                let name = format!("{prefix}.{kind}.{i}");
                let src = tensors.get(&name).ok_or_else(|| {
                    TrainError::InvalidInput(format!("checkpoint lacks `{name}`"))
                })?;
                if src.dims() != var.as_tensor().dims() {
                    return Err(TrainError::InvalidInput(format!(
                        "`{name}` has shape {:?} in the checkpoint, {:?} here",
                        src.dims(),
                        var.as_tensor().dims()
                    )));
                }
                mv.push(src.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?);
            }
            let v = mv.pop().unwrap_or_default();
            let m = mv.pop().unwrap_or_default();
            self.opt.set_moments(i, m, v)?;
        }
        self.opt.t = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fast_path_matches_candle() {
        let dev = Device::Cpu;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::new(&[5, 16, 7, 3], 1.0, &mut rng, &dev).unwrap();
        let x: Vec<f32> = (0..4 * 5).map(|i| (i as f32 * 0.37).sin()).collect();
        let want = net
            .forward(&Tensor::from_vec(x.clone(), (4, 5), &dev).unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let fast = net.snapshot().unwrap();
        let mut y = vec![0.0; 12];
        let mut s = Scratch::default();
        s.forward(&fast, &x, 4, &mut y).unwrap();
        for (a, b) in want.iter().zip(&y) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(s.forward(&fast, &x, 3, &mut y).is_err());
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &dev).unwrap()).unwrap();
        let mut opt = Adam::new(vec![x.clone()], 0.1).unwrap();
        for _ in 0..300 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, Some(1.0)).unwrap();
        }
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
    }
}
