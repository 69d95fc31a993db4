//! Reductions over flat buffers: squared norms, finiteness checks, column statistics.
//!
//! ```
//! assert_eq!(mpg_nn::sum_squares(&[3.0, 4.0]), 25.0);
//! assert!(!mpg_nn::all_finite(&[1.0, f32::NAN]));
//! let rows = [[1.0f32, 2.0], [3.0, 2.0]];
//! let (n, mean, sd) = mpg_nn::column_stats(rows.iter().map(|r| &r[..]), 2);
//! assert_eq!((n, mean, sd), (2, vec![2.0, 2.0], vec![1.0, 0.0]));
//! ```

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
