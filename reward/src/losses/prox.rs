//! The proximity's loss (the Lagrangian of Eq. 3) and its gradient.

use mpg_nn::fp::join_flushed;
use mpg_nn::{Act, Dense, Tape, sigmoid};

use crate::config::ProxHead;
use crate::error::{Result, RewardError};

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

/// The Lagrangian of Eq. 3 as a loss (as the tests' candle reference:
/// `−mean p(a) + α·mean (p(s) − p(s') − ζ)⁺ + β·mean (p(e) − slack)⁺`) with `p = σ(mlp(x))`
/// or `clamp(mlp(x), 0, 1)` by `head` (`slack` absolute: [`crate::RewardConfig::expert_slack`]
/// times ζ), and its gradient added into `grads` (for the clamp, the gradient that
/// [`ProxHead::Clamp`] describes). `x` holds the groups' rows in [`ProxGroups`] order; `sizes`
/// are the MLP's widths (tanh hidden layers, a linear logit). Returns the loss and the
/// batch's mean violation `mean (p(s) − p(s') − ζ)⁺` (what dual ascent on α reads).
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
) -> Result<(f64, f64)> {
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
    Ok((alpha as f64 * viol + beta as f64 * anchor - gain, viol))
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

/// GoalPro's regression, `mean (σ(mlp(x)) − y)²` over `n` rows of `x` with labels `y (n)`,
/// and its gradient written into `grads` (no zeroing needed first). `sizes` are the MLP's
/// widths (tanh hidden layers, a linear logit), `tape` and `d` reusable buffers.
pub fn goal_grads(
    sizes: &[usize],
    params: &[Vec<f32>],
    x: &[f32],
    y: &[f32],
    (tape, d): (&mut Tape, &mut Vec<f32>),
    grads: &mut [Vec<f32>],
) -> Result<f64> {
    let layers = sizes.len().saturating_sub(1);
    let mut acts = vec![Act::Tanh; layers];
    if let Some(a) = acts.last_mut() {
        *a = Act::Identity;
    }
    let net = Dense::new(sizes, &acts, params)?;
    let n = y.len();
    if n == 0 || x.len() != n * sizes[0] || sizes[layers] != 1 {
        return Err(RewardError::InvalidConfig(
            "GoalPro batch does not fit its rows".into(),
        ));
    }
    net.forward(x, n, tape);
    d.clear();
    let mut loss = 0.0f64;
    for (&z, &t) in tape.output().iter().zip(y) {
        let p = sigmoid(z);
        let e = p - t;
        loss += (e as f64) * (e as f64);
        d.push(2.0 * e / n as f32 * p * (1.0 - p));
    }
    net.backward_set(tape, d, grads, None);
    Ok(loss / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{ParamStore, to_vec};
    use candle_core::{Device, Tensor};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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
        let (got, viol) = prox_grads(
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
        let want_viol = ((g(m, c) - g(m + c, c)).unwrap() - zeta as f64)
            .unwrap()
            .relu()
            .unwrap()
            .mean_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap() as f64;
        assert!(
            want_viol > 0.0,
            "the test batch should break the constraint somewhere"
        );
        assert!(
            (viol - want_viol).abs() < 1e-6,
            "violation {viol} vs {want_viol}"
        );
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
        .0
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
    fn goal_gradients_match_candle() {
        use crate::nets::Proximity;
        use crate::nn::mse;
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (od, h, n) = (3usize, 6usize, 7usize);
        let mut store = ParamStore::default();
        let net = Proximity::init(od, h, &mut store, "goal0", &mut rng).unwrap();
        let x: Vec<f32> = (0..n * od)
            .map(|_| rng.random_range(-2.0f32..2.0))
            .collect();
        let y: Vec<f32> = (0..n).map(|i| 0.95f32.powi(i as i32)).collect();
        let dev = Device::Cpu;
        let loss = mse(
            &net.forward(&Tensor::from_slice(&x, (n, od), &dev).unwrap())
                .unwrap(),
            &Tensor::from_slice(&y, n, &dev).unwrap(),
        )
        .unwrap();
        let want_grads = loss.backward().unwrap();
        let vars = store.vars();
        let params: Vec<Vec<f32>> = vars
            .iter()
            .map(|v| to_vec(v.as_tensor()).unwrap())
            .collect();
        // Stale values in the gradient buffers: they are overwritten.
        let mut grads: Vec<Vec<f32>> = params.iter().map(|p| vec![7.0; p.len()]).collect();
        let (mut tape, mut d) = (Tape::default(), Vec::new());
        let got = goal_grads(
            &[od, h, h, 1],
            &params,
            &x,
            &y,
            (&mut tape, &mut d),
            &mut grads,
        )
        .unwrap();
        let want = loss.to_scalar::<f32>().unwrap() as f64;
        assert!((got - want).abs() < 1e-6, "loss {got} vs {want}");
        for (i, v) in vars.iter().enumerate() {
            let want = to_vec(want_grads.get(v.as_tensor()).unwrap()).unwrap();
            let scale = want.iter().fold(1e-4f32, |s, &x| s.max(x.abs()));
            for (a, b) in want.iter().zip(&grads[i]) {
                assert!((a - b).abs() <= 2e-4 * scale, "buffer {i}: {a} vs {b}");
            }
        }
    }
}
