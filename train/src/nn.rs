//! Small networks on candle, a fast inference copy of them, and a checkpointable Adam.
//!
//! Training goes through candle's autodiff. Rollouts and evaluation run the same weights
//! through [`FastMlp`]: plain `f32` buffers and one `sgemm` per layer, batched across envs.
//! Per env step that is the hot path of the trainer, and candle's per-op dispatch would cost
//! more than the arithmetic at these batch sizes.

use candle_core::{DType, Device, Tensor, Var};
use rand::RngExt;

use crate::error::{Result, TrainError};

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

    /// A copy of the current weights for fast inference.
    pub fn snapshot(&self) -> Result<FastMlp> {
        let mut layers = Vec::with_capacity(self.layers.len());
        for (w, b) in &self.layers {
            let (i, o) = w.as_tensor().dims2()?;
            layers.push(FastLayer {
                inp: i,
                out: o,
                w: w.as_tensor().flatten_all()?.to_vec1::<f32>()?,
                b: b.as_tensor().to_vec1::<f32>()?,
            });
        }
        Ok(FastMlp { layers })
    }
}

#[derive(Debug, Clone)]
struct FastLayer {
    inp: usize,
    out: usize,
    /// Row-major `[inp, out]`.
    w: Vec<f32>,
    b: Vec<f32>,
}

/// An inference-only copy of an [`Mlp`]: `f32` buffers and `sgemm`, no allocation once its
/// scratch buffers have grown to the batch size.
#[derive(Debug, Clone)]
pub struct FastMlp {
    layers: Vec<FastLayer>,
}

/// Scratch space for [`FastMlp::forward`], reused across calls.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl FastMlp {
    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers[0].inp
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    /// Forward `batch` rows of `x` (`batch × input_dim`) into `y` (`batch × output_dim`).
    pub fn forward(&self, x: &[f32], batch: usize, y: &mut [f32], s: &mut Scratch) -> Result<()> {
        if x.len() != batch * self.input_dim() || y.len() != batch * self.output_dim() {
            return Err(TrainError::InvalidInput(format!(
                "forward: {} inputs and {} outputs for a batch of {batch} through {}→{}",
                x.len(),
                y.len(),
                self.input_dim(),
                self.output_dim()
            )));
        }
        let last = self.layers.len() - 1;
        let mut cur = std::mem::take(&mut s.a);
        let mut nxt = std::mem::take(&mut s.b);
        for (l, layer) in self.layers.iter().enumerate() {
            nxt.resize(batch * layer.out, 0.0);
            let input: &[f32] = if l == 0 { x } else { &cur[..batch * layer.inp] };
            layer_forward(layer, input, batch, &mut nxt[..batch * layer.out], l < last);
            std::mem::swap(&mut cur, &mut nxt);
        }
        y.copy_from_slice(&cur[..batch * self.output_dim()]);
        s.a = cur;
        s.b = nxt;
        Ok(())
    }
}

fn layer_forward(layer: &FastLayer, x: &[f32], batch: usize, y: &mut [f32], relu: bool) {
    for row in y.chunks_exact_mut(layer.out) {
        row.copy_from_slice(&layer.b);
    }
    sgemm(batch, layer.inp, layer.out, x, &layer.w, y);
    if relu {
        for v in y.iter_mut() {
            *v = v.max(0.0);
        }
    }
}

/// `c += a · b` with row-major `a [m, k]`, `b [k, n]`, `c [m, n]` (the reward crate's
/// [`gemm`](mpg_reward::grad::gemm()): a policy's forward over a few envs takes its small-m
/// path).
pub(crate) fn sgemm(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    mpg_reward::grad::gemm(m, k, n, a, (k, 1), b, (n, 1), 1.0, c, n);
}

/// Adam (no weight decay) whose moment estimates can be saved and restored, so a resumed run
/// continues exactly where it stopped; candle's own optimiser keeps its state private.
///
/// The step runs on plain `f32` buffers: one pass per variable instead of a dozen candle
/// ops, each allocating a tensor, which dominated small-network updates.
#[derive(Debug)]
pub struct Adam {
    vars: Vec<Var>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    /// Steps taken.
    pub t: u64,
    /// Learning rate.
    pub lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Adam over `vars` with PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(vars: Vec<Var>, lr: f64) -> Result<Self> {
        let m: Vec<Vec<f32>> = vars.iter().map(|v| vec![0.0; v.elem_count()]).collect();
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            t: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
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
                    sq += mpg_reward::grad::sum_squares(&g);
                    gs.push(Some(g));
                }
                None => gs.push(None),
            }
        }
        let norm = sq.sqrt();
        let (step, inv_bc2, scale) = self.begin(norm, max_norm)?;
        for (k, g) in gs.into_iter().enumerate() {
            let Some(g) = g else { continue };
            let var = self.vars[k].clone();
            let mut w = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            self.apply(k, &mut w, &g, step, inv_bc2, scale);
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
        if params.len() != self.vars.len()
            || grads.len() != self.vars.len()
            || (0..self.vars.len())
                .any(|k| params[k].len() != self.m[k].len() || grads[k].len() != self.m[k].len())
        {
            return Err(TrainError::InvalidInput(
                "Adam buffers do not match its variables".into(),
            ));
        }
        let sq: f64 = grads.iter().map(|g| mpg_reward::grad::sum_squares(g)).sum();
        let norm = sq.sqrt();
        let (step, inv_bc2, scale) = self.begin(norm, max_norm)?;
        for (k, (w, g)) in params.iter_mut().zip(grads).enumerate() {
            self.apply(k, w, g, step, inv_bc2, scale);
        }
        Ok(norm)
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

    /// Count the step and return its step size, `1/(1 − β₂ᵗ)` and the clipping scale.
    fn begin(&mut self, norm: f64, max_norm: Option<f64>) -> Result<(f32, f32, f32)> {
        if !norm.is_finite() {
            return Err(TrainError::Diverged(format!("gradient norm is {norm}")));
        }
        let scale = match max_norm {
            Some(c) if norm > c => (c / (norm + 1e-6)) as f32,
            _ => 1.0,
        };
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2 = 1.0 - self.beta2.powi(t);
        Ok(((self.lr / bc1) as f32, (1.0 / bc2) as f32, scale))
    }

    fn apply(&mut self, k: usize, w: &mut [f32], g: &[f32], step: f32, inv_bc2: f32, scale: f32) {
        let betas = (self.beta1 as f32, self.beta2 as f32, self.eps as f32);
        let (m, v) = (&mut self.m[k], &mut self.v[k]);
        mpg_reward::grad::adam_update(w, g, m, v, betas, step, inv_bc2, scale);
    }

    /// Named moment tensors for a checkpoint.
    pub fn named(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (i, var) in self.vars.iter().enumerate() {
            let shape = var.as_tensor().shape();
            let dev = var.as_tensor().device();
            out.push((
                format!("{prefix}.m.{i}"),
                Tensor::from_slice(&self.m[i], shape, dev)?,
            ));
            out.push((
                format!("{prefix}.v.{i}"),
                Tensor::from_slice(&self.v[i], shape, dev)?,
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
            for (kind, slot) in [("m", &mut self.m[i]), ("v", &mut self.v[i])] {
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
                *slot = src.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            }
        }
        self.t = t;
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
        fast.forward(&x, 4, &mut y, &mut s).unwrap();
        for (a, b) in want.iter().zip(&y) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert!(fast.forward(&x, 3, &mut y, &mut s).is_err());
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
