//! A stacked LSTM on flat buffers: forward over a batch of sequences with a tape, and its
//! backward (through time) into the parameter gradients.
//!
//! Per layer the parameters are `w_ih (in, 4H)`, `w_hh (H, 4H)`, `b (4H)` with PyTorch's
//! gate order (i, f, g, o). A layer's input projection and its weight gradients are one
//! product over all time steps; the per-step recurrent products run on the packed
//! [`Panels`] of `w_hh` (its transpose in the backward).
//!
//! ```
//! use mpg_nn::{LstmShape, LstmTape, lstm_backward, lstm_forward};
//! let shape = LstmShape { input: 2, hidden: 3, layers: 1 };
//! let params = vec![vec![0.1; 2 * 12], vec![0.05; 3 * 12], vec![0.0; 12]];
//! let mut tape = LstmTape::default();
//! // Two sequences of four steps, batch-major.
//! let x: Vec<f32> = (0..2 * 4 * 2).map(|i| i as f32 * 0.1).collect();
//! let h = lstm_forward(&shape, &params, &x, 2, 4, &mut tape)?.to_vec();
//! assert_eq!(h.len(), 2 * 3);
//! let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
//! lstm_backward(&shape, &params, &mut tape, &[1.0; 6], &mut grads)?;
//! assert!(grads[2].iter().any(|&g| g != 0.0));
//! # Ok::<(), mpg_nn::NnError>(())
//! ```

use crate::act::{sigmoid_inplace, tanh_inplace};
use crate::error::{NnError, Result};
use crate::kernels::{Panels, gemm, panel_gemm};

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
            Err(NnError::Shape(format!(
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
    pub fn final_hidden(&self) -> &[f32] {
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
        return Err(NnError::Shape(format!(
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
        return Err(NnError::Shape("LSTM backward without its forward".into()));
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
        gates_backward(
            lt,
            &tape.d_seq,
            &tape.panels,
            (&mut tape.d_gates, &mut tape.carry, &mut tape.dc),
            (hd, batch, steps),
        );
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

/// Backward through time of one layer: every step's gate gradients into `d_gates`, from
/// the gradient wrt each step's hidden output `d_seq` and the recurrent carries (`carry`,
/// `dc` zeroed by the caller; `panels` holds `w_hhᵀ`).
fn gates_backward(
    lt: &LstmLayerTape,
    d_seq: &[f32],
    panels: &Panels,
    (d_gates, carry, dc): (&mut [f32], &mut [f32], &mut [f32]),
    (hd, batch, steps): (usize, usize, usize),
) {
    let h4 = 4 * hd;
    fn row(v: &[f32], i: usize, hd: usize) -> &[f32] {
        &v[i * hd..(i + 1) * hd]
    }
    for t in (0..steps).rev() {
        for b in 0..batch {
            let r = t * batch + b;
            let g = &lt.gates[r * h4..(r + 1) * h4];
            let (gi, gf, gg, go) = (&g[..hd], &g[hd..2 * hd], &g[2 * hd..3 * hd], &g[3 * hd..]);
            let (tc, d_seq, carry) = (row(&lt.tc, r, hd), row(d_seq, r, hd), row(carry, b, hd));
            let cprev = (t > 0).then(|| row(&lt.c, r - batch, hd));
            let dg = &mut d_gates[r * h4..(r + 1) * h4];
            let (dgi, rest) = dg.split_at_mut(hd);
            let (dgf, rest) = rest.split_at_mut(hd);
            let (dgg, dgo) = rest.split_at_mut(hd);
            let dcs = &mut dc[b * hd..(b + 1) * hd];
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
            let dg = &d_gates[t * batch * h4..(t + 1) * batch * h4];
            panel_gemm(batch, dg, h4, panels, 0.0, carry, hd);
        }
    }
}
