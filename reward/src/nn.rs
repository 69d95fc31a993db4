//! Networks on candle: a named parameter store with seeded initialisation, linear layers,
//! tanh MLPs, a multi-layer LSTM, and the losses. Test-only: the autodiff reference of the
//! hand-written passes ([`crate::losses`]) and of the scoring path.
//!
//! Every module follows Config → `init(config, store, prefix, rng)` → `forward`, with the
//! shapes in each `forward`'s docs. Weights are stored `(in, out)` so that a row-major batch
//! `(n, in)` multiplies them directly, as in [`crate::params::Params`].

use candle_core::{DType, Device, IndexOp, Tensor, Var};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, RewardError};
use crate::params::WeightLookup;

/// Named trainable parameters, in creation order.
///
/// candle's own initialisers draw from an unseeded RNG; drawing here from the model's
/// ChaCha stream makes a model a pure function of its seed.
#[derive(Debug, Default)]
pub struct ParamStore {
    names: Vec<String>,
    vars: Vec<Var>,
}

impl ParamStore {
    /// Create an `(shape)` parameter uniform in `[-bound, bound]` (PyTorch's default for
    /// linear and LSTM layers: `bound = 1/sqrt(fan_in)`).
    pub fn uniform(
        &mut self,
        name: String,
        shape: &[usize],
        bound: f32,
        rng: &mut ChaCha8Rng,
    ) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let data: Vec<f32> = (0..n).map(|_| rng.random_range(-bound..=bound)).collect();
        let var = Var::from_vec(data, shape, &Device::Cpu)?;
        let t = var.as_tensor().clone();
        self.names.push(name);
        self.vars.push(var);
        Ok(t)
    }

    /// The trainable variables (for the optimiser).
    pub fn vars(&self) -> Vec<Var> {
        self.vars.clone()
    }

    /// Parameter names with their variables.
    pub fn named(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.names.iter().map(String::as_str).zip(&self.vars)
    }

    /// Overwrite every parameter from `(name, shape, values)`; every name must be present
    /// with its exact shape.
    pub fn assign(&self, lookup: &WeightLookup<'_>) -> Result<()> {
        for (name, var) in self.named() {
            let (shape, data) = lookup(name).ok_or_else(|| {
                RewardError::InvalidConfig(format!("weights lack the tensor `{name}`"))
            })?;
            if shape != var.dims() {
                return Err(RewardError::InvalidConfig(format!(
                    "tensor `{name}` has shape {shape:?}, the model needs {:?}",
                    var.dims()
                )));
            }
            if data.iter().any(|v| !v.is_finite()) {
                return Err(RewardError::InvalidValue(format!(
                    "tensor `{name}` holds NaN or infinity"
                )));
            }
            var.set(&Tensor::from_vec(data, shape, &Device::Cpu)?)?;
        }
        Ok(())
    }
}

/// Copy a tensor's values out as a flat `Vec<f32>`.
pub fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)
}

/// A fully connected layer `y = x W + b` with `W: (in, out)`.
#[derive(Debug, Clone)]
pub struct Linear {
    /// `(in, out)`.
    pub w: Tensor,
    /// `(out)`.
    pub b: Tensor,
}

impl Linear {
    /// A layer `in → out` named `{prefix}.weight` / `{prefix}.bias`.
    pub fn init(
        input: usize,
        output: usize,
        store: &mut ParamStore,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let bound = 1.0 / (input.max(1) as f32).sqrt();
        let w = store.uniform(format!("{prefix}.weight"), &[input, output], bound, rng)?;
        let b = store.uniform(format!("{prefix}.bias"), &[output], bound, rng)?;
        Ok(Linear { w, b })
    }

    /// `(n, in) → (n, out)`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.matmul(&self.w)?.broadcast_add(&self.b)?)
    }
}

/// Shape of an MLP with tanh after every hidden layer.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpConfig {
    /// Input width.
    pub input: usize,
    /// Hidden widths (tanh after each).
    pub hidden: Vec<usize>,
    /// Width of a final linear layer with no activation; `None` makes the last hidden
    /// layer's activation the output (an encoder).
    pub output: Option<usize>,
}

/// A tanh MLP (see [`MlpConfig`]).
#[derive(Debug, Clone)]
pub struct Mlp {
    /// The layers; tanh follows each except a final `output` layer.
    pub layers: Vec<Linear>,
    /// Whether the last layer is a linear output (no tanh).
    pub linear_out: bool,
}

impl Mlp {
    /// Layers named `{prefix}.{i}`.
    pub fn init(
        c: &MlpConfig,
        store: &mut ParamStore,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let mut layers = Vec::new();
        let mut width = c.input;
        let outs = c.hidden.iter().copied().chain(c.output);
        for (i, out) in outs.enumerate() {
            layers.push(Linear::init(
                width,
                out,
                store,
                &format!("{prefix}.{i}"),
                rng,
            )?);
            width = out;
        }
        Ok(Mlp {
            layers,
            linear_out: c.output.is_some(),
        })
    }

    /// `(n, input) → (n, out)` where `out` is the output width or the last hidden width.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len().saturating_sub(1);
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if !(self.linear_out && i == last) {
                h = h.tanh()?;
            }
        }
        Ok(h)
    }
}

/// One LSTM layer with PyTorch's gate order (input, forget, cell, output) and one bias.
#[derive(Debug, Clone)]
pub struct LstmLayer {
    /// `(in, 4H)`.
    pub w_ih: Tensor,
    /// `(H, 4H)`.
    pub w_hh: Tensor,
    /// `(4H)`.
    pub b: Tensor,
    /// Hidden size `H`.
    pub hidden: usize,
}

/// Shape of a stacked LSTM.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmConfig {
    /// Input width per step.
    pub input: usize,
    /// Hidden size of every layer.
    pub hidden: usize,
    /// Number of stacked layers.
    pub layers: usize,
}

/// A stacked LSTM encoder; the output is the last layer's final hidden state.
#[derive(Debug, Clone)]
pub struct Lstm {
    /// Layers, input first.
    pub layers: Vec<LstmLayer>,
}

impl Lstm {
    /// Layers named `{prefix}.l{i}.{w_ih,w_hh,b}`.
    pub fn init(
        c: &LstmConfig,
        store: &mut ParamStore,
        prefix: &str,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let bound = 1.0 / (c.hidden.max(1) as f32).sqrt();
        let mut layers = Vec::new();
        for i in 0..c.layers {
            let input = if i == 0 { c.input } else { c.hidden };
            let h4 = 4 * c.hidden;
            layers.push(LstmLayer {
                w_ih: store.uniform(format!("{prefix}.l{i}.w_ih"), &[input, h4], bound, rng)?,
                w_hh: store.uniform(format!("{prefix}.l{i}.w_hh"), &[c.hidden, h4], bound, rng)?,
                b: store.uniform(format!("{prefix}.l{i}.b"), &[h4], bound, rng)?,
                hidden: c.hidden,
            });
        }
        Ok(Lstm { layers })
    }

    /// `(B, L, input) → (B, H)`: the final hidden state of the last layer.
    ///
    /// The input projection of a whole layer is one matmul over all `B·L` steps; only the
    /// recurrent `h W_hh` runs per step, which roughly halves the op count of a per-step
    /// cell.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        let mut seq = x.clone();
        let mut last = None;
        for (li, layer) in self.layers.iter().enumerate() {
            let hdim = layer.hidden;
            let inp = seq.dim(2)?;
            let xp = seq
                .reshape((b * l, inp))?
                .matmul(&layer.w_ih)?
                .broadcast_add(&layer.b)?
                .reshape((b, l, 4 * hdim))?;
            let mut h = Tensor::zeros((b, hdim), DType::F32, &Device::Cpu)?;
            let mut c = h.clone();
            let keep = li + 1 < self.layers.len();
            let mut outs = Vec::with_capacity(if keep { l } else { 0 });
            for t in 0..l {
                let g = (xp.i((.., t, ..))? + h.matmul(&layer.w_hh)?)?;
                let i_g = candle_nn::ops::sigmoid(&g.narrow(1, 0, hdim)?)?;
                let f_g = candle_nn::ops::sigmoid(&g.narrow(1, hdim, hdim)?)?;
                let c_g = g.narrow(1, 2 * hdim, hdim)?.tanh()?;
                let o_g = candle_nn::ops::sigmoid(&g.narrow(1, 3 * hdim, hdim)?)?;
                c = ((f_g * &c)? + (i_g * c_g)?)?;
                h = (o_g * c.tanh()?)?;
                if keep {
                    outs.push(h.clone());
                }
            }
            if keep {
                seq = Tensor::stack(&outs, 1)?;
            }
            last = Some(h);
        }
        last.ok_or_else(|| RewardError::InvalidConfig("an LSTM needs at least one layer".into()))
    }
}

/// Mean binary cross-entropy with logits, in the stable form
/// `relu(z) − z·y + ln(1 + e^−|z|)` (candle's built-in overflows to NaN for large `|z|`).
///
/// `z`, `y`: `(n)` or `(n, 1)`, same shape → scalar.
pub fn bce_with_logits(z: &Tensor, y: &Tensor) -> Result<Tensor> {
    let soft = (z.abs()?.neg()?.exp()? + 1.0)?.log()?;
    let l = ((z.relu()? - (z * y)?)? + soft)?;
    Ok(l.mean_all()?)
}

/// Eq. 3 of the paper as a loss to minimise (the negated objective):
/// `−mean p(a) + α·mean (p(s) − p(s') − ζ)^+ + β·mean (|p(e)| − slack)^+` (`slack = 0`: the
/// paper's term; see [`crate::RewardConfig::expert_slack`]).
///
/// `p_max`: `(n)` proximities of the non-expert states whose proximity is maximised;
/// `p_s`, `p_next`: `(m)` proximities of both ends of the constrained transitions;
/// `p_expert`: `(k)` proximities of expert states; then `(α, β, ζ, slack)`.
pub fn proximity_loss(
    p_max: &Tensor,
    p_s: &Tensor,
    p_next: &Tensor,
    p_expert: &Tensor,
    (alpha, beta, zeta, slack): (f64, f64, f64, f64),
) -> Result<Tensor> {
    let gain = p_max.mean_all()?;
    let violation = ((p_s - p_next)? - zeta)?.relu()?.mean_all()?;
    let anchor = (p_expert.abs()? - slack)?.relu()?.mean_all()?;
    Ok(((violation * alpha)? + (anchor * beta)? - gain)?)
}

/// Mean squared error, `(n)` and `(n)` → scalar.
pub fn mse(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    Ok((x - y)?.sqr()?.mean_all()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }

    #[test]
    fn bce_matches_hand_values_and_stays_finite() {
        // z = 0: ln 2 whatever the label; z = 2, y = 1: ln(1 + e^-2); z = -3, y = 1: 3 + ln(1 + e^-3).
        let z = t(&[0.0, 2.0, -3.0, 1000.0, -1000.0]);
        let y = t(&[1.0, 1.0, 1.0, 0.0, 0.0]);
        let l = bce_with_logits(&z, &y).unwrap().to_scalar::<f32>().unwrap();
        let want = (2f32.ln()
            + (1.0 + (-2f32).exp()).ln()
            + (3.0 + (1.0 + (-3f32).exp()).ln())
            + 1000.0
            + 0.0)
            / 5.0;
        assert!((l - want).abs() < 1e-4, "{l} vs {want}");
    }

    #[test]
    fn proximity_loss_matches_hand_values() {
        // gain 0.5; violations: (0.9 - 0.1 - 0.1)^+ = 0.7, (0.2 - 0.3 - 0.1)^+ = 0 → mean 0.35;
        // anchor mean |0.2, 0.0| = 0.1. Loss = 2·0.35 + 3·0.1 − 0.5 = 0.5.
        let l = proximity_loss(
            &t(&[0.4, 0.6]),
            &t(&[0.9, 0.2]),
            &t(&[0.1, 0.3]),
            &t(&[0.2, 0.0]),
            (2.0, 3.0, 0.1, 0.0),
        )
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
        assert!((l - 0.5).abs() < 1e-6, "{l}");
        // Slack 0.15: anchor mean (0.2 − 0.15, 0)^+ = 0.025 → 0.7 + 0.075 − 0.5 = 0.275.
        let l = proximity_loss(
            &t(&[0.4, 0.6]),
            &t(&[0.9, 0.2]),
            &t(&[0.1, 0.3]),
            &t(&[0.2, 0.0]),
            (2.0, 3.0, 0.1, 0.15),
        )
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
        assert!((l - 0.275).abs() < 1e-6, "{l}");
    }

    #[test]
    fn lstm_matches_a_scalar_cell() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut store = ParamStore::default();
        let c = LstmConfig {
            input: 2,
            hidden: 3,
            layers: 1,
        };
        let lstm = Lstm::init(&c, &mut store, "e", &mut rng).unwrap();
        let x = [0.5f32, -1.0, 0.25, 0.75];
        let xt = Tensor::from_slice(&x, (1, 2, 2), &Device::Cpu).unwrap();
        let got = to_vec(&lstm.forward(&xt).unwrap()).unwrap();
        let l = &lstm.layers[0];
        let (wi, wh, b) = (
            to_vec(&l.w_ih).unwrap(),
            to_vec(&l.w_hh).unwrap(),
            to_vec(&l.b).unwrap(),
        );
        let sig = |v: f32| 1.0 / (1.0 + (-v).exp());
        let (mut h, mut cc) = ([0f32; 3], [0f32; 3]);
        for step in 0..2 {
            let mut g = [0f32; 12];
            for (j, gj) in g.iter_mut().enumerate() {
                *gj = b[j];
                for k in 0..2 {
                    *gj += x[step * 2 + k] * wi[k * 12 + j];
                }
                for k in 0..3 {
                    *gj += h[k] * wh[k * 12 + j];
                }
            }
            for j in 0..3 {
                cc[j] = sig(g[3 + j]) * cc[j] + sig(g[j]) * g[6 + j].tanh();
                h[j] = sig(g[9 + j]) * cc[j].tanh();
            }
        }
        for j in 0..3 {
            assert!((got[j] - h[j]).abs() < 1e-6);
        }
    }
}
