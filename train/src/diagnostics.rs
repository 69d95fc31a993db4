//! What the learned reward knows, measured against ground truth while it trains.
//!
//! A success rate says whether a run worked; these say why. Each evaluation iteration the
//! trainer asks its reward for them (see [`crate::RewardSource::diagnose`]) and they land in
//! the curve row's `reward_stats`, so `curve.jsonl`, `result.json` and `mpg report` carry
//! them:
//!
//! - `prox_rank_expert`: Spearman's rank correlation between the proximity's distance
//!   reading and the number of steps still to go to success, over held-out expert episodes
//!   of the target (generated with the scripted expert on seeds no demo uses). 1 means the
//!   proximity orders every state of the expert's route correctly; 0 means it carries no
//!   ordering, which is what a saturated sigmoid head gives.
//! - `prox_rank_policy`: the same over the segments of this rollout's episodes that reach
//!   success (states up to the first success), i.e. on the states the policy visits.
//! - `prox_rank_true`: where the env knows the true temporal distance to the expert's
//!   states (Maze2D: BFS over free cells from the cells the target demos visit), Spearman's
//!   correlation of the proximity with it over this rollout's states.
//! - `prox_lp_mae`: where the exact proximity is known (grid corners: the LP of
//!   `mpg_reward::oracle` over the world's transition graph, from the cells the target demos
//!   visit, at the reward's ζ), the mean |p(s) − p*(s)| over this rollout's states: the
//!   paper's Eq. 3 solved exactly against what the network learned, while it trains.
//! - `prox_violation_share`: the share of this rollout's transitions breaking the
//!   proximity's constraint `p(s) ≤ p(s') + ζ`.
//! - `shaping_std_ratio`: std(λ·(p(s) − p(s'))) / std(d) over the rollout: near 0 the
//!   shaping term is inert, far above 1 it drowns the discriminator.
//! - `disc_auc_pool`, `disc_auc_policy`: the target discriminator's ROC AUC separating the
//!   held-out expert transitions from multi-task pool transitions and from this rollout's.
//!
//! Beside these the adapter reports the reward's two components over the rollout as
//! ordinary reward stats, `shaping_mean` (λ·(p(s) − p(s'))) and `d_term_mean` (the rest of
//! the reward: the discriminator's term), so a curve shows which of them moves.
//!
//! Only the pure statistics live here; the reward adapter (`learned.rs`) scores the probe
//! data with its model.

use mpg_envs::dataset::Dataset;

/// The diagnostics' keys in `reward_stats`, in the order reports show them.
pub const KEYS: [&str; 8] = [
    "prox_rank_expert",
    "prox_rank_policy",
    "prox_rank_true",
    "prox_lp_mae",
    "prox_violation_share",
    "shaping_std_ratio",
    "disc_auc_pool",
    "disc_auc_policy",
];

/// Spearman's rank correlation of `x` and `y` (average ranks for ties); `None` for fewer
/// than 3 pairs, different lengths, a non-finite value, or a constant side (no ordering to
/// compare).
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.len() < 3 {
        return None;
    }
    let (rx, ry) = (ranks(x)?, ranks(y)?);
    pearson(&rx, &ry)
}

/// ROC AUC of scores `pos` (should be high) against `neg`: the probability that a random
/// positive scores above a random negative, ties counted half (the Mann–Whitney U over
/// `|pos|·|neg|`). `None` when either side is empty or holds a non-finite value.
pub fn auc(pos: &[f32], neg: &[f32]) -> Option<f64> {
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let all: Vec<f64> = pos.iter().chain(neg).map(|&v| v as f64).collect();
    let r = ranks(&all)?;
    let rank_sum: f64 = r[..pos.len()].iter().sum();
    let (np, nn) = (pos.len() as f64, neg.len() as f64);
    Some((rank_sum - np * (np + 1.0) / 2.0) / (np * nn))
}

/// 1-based ranks, ties given their average rank; `None` if a value is not finite.
fn ranks(v: &[f64]) -> Option<Vec<f64>> {
    if v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = avg;
        }
        i = j + 1;
    }
    Some(r)
}

fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some(sxy / (sxx * syy).sqrt())
}

/// Mean |a − b| over the pairs where `b` is known; `None` without one.
pub fn mean_abs_error(values: &[f32], truth: &[Option<f64>]) -> Option<f64> {
    let (x, y) = known_pairs(values, truth);
    mean(
        &x.iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .collect::<Vec<_>>(),
    )
}

/// Arithmetic mean; `None` for an empty slice.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Population standard deviation; `None` for an empty slice.
pub fn std_dev(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    Some((v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt())
}

/// Steps still to go to success for every step of `d`'s episodes that end in success
/// (demos stop at success: the last step's transition reaches it, so it is 1 step away);
/// rows of other episodes get `None`.
pub fn steps_to_success(d: &Dataset) -> Vec<Option<f64>> {
    let mut out = vec![None; d.num_steps()];
    for (&start, &len) in d.episode_starts.iter().zip(&d.episode_lengths) {
        let (start, len) = (start as usize, len as usize);
        if len == 0 || !d.successes.get(start + len - 1).copied().unwrap_or(false) {
            continue;
        }
        for t in 0..len {
            out[start + t] = Some((len - t) as f64);
        }
    }
    out
}

/// Steps to go for the rows of a time-major rollout (`index = t · num_envs + env`): for each
/// env, the rows from a segment's start (the rollout's start or the step after an episode
/// end) up to the first success in it; rows after that success in the same episode, and
/// segments that never succeed, get `None`.
pub fn rollout_steps_to_success(
    num_envs: usize,
    ended: &[bool],
    successes: &[bool],
) -> Vec<Option<f64>> {
    let len = ended.len().min(successes.len());
    let mut out = vec![None; len];
    if num_envs == 0 {
        return out;
    }
    let steps = len / num_envs;
    for e in 0..num_envs {
        let mut seg_start = 0;
        let mut done_in_episode = false;
        for t in 0..steps {
            let i = t * num_envs + e;
            if successes[i] && !done_in_episode {
                for u in seg_start..=t {
                    out[u * num_envs + e] = Some((t - u + 1) as f64);
                }
                done_in_episode = true;
            }
            if ended[i] {
                seg_start = t + 1;
                done_in_episode = false;
            } else if done_in_episode {
                seg_start = t + 1;
            }
        }
    }
    out
}

/// The true temporal distance of an observation to the expert's states, where an env
/// knows it (`None` for a state it cannot tell).
pub type TrueDistance = std::sync::Arc<dyn Fn(&[f32]) -> Option<f64> + Send + Sync>;

/// The data a reward is probed with: held-out expert episodes of the target and a sample
/// of the multi-task pool, flattened the way [`mpg_reward::RewardModel::score`] takes them.
#[derive(Clone)]
pub struct Probe {
    /// Held-out expert transitions: `obs`, `actions`, `next_obs`, `dones` (0/1).
    pub expert: ProbeRows,
    /// Steps to success of each held-out expert row.
    pub expert_to_go: Vec<Option<f64>>,
    /// Pool transitions, evenly spaced over the pool.
    pub pool: ProbeRows,
    /// The env's true distance to the expert's states, if it has one.
    pub truth: Option<TrueDistance>,
    /// The exact optimum `p*(s)` of the proximity objective, where it is computable.
    pub optimum: Option<TrueDistance>,
}

impl std::fmt::Debug for Probe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Probe")
            .field("expert_rows", &self.expert.len())
            .field("pool_rows", &self.pool.len())
            .field("truth", &self.truth.is_some())
            .field("optimum", &self.optimum.is_some())
            .finish()
    }
}

/// Flat transition rows.
#[derive(Debug, Clone, Default)]
pub struct ProbeRows {
    /// `rows × obs_dim`.
    pub obs: Vec<f32>,
    /// `rows × act_dim`.
    pub actions: Vec<f32>,
    /// `rows × obs_dim`.
    pub next_obs: Vec<f32>,
    /// One 0/1 per row: the episode ended at this step.
    pub dones: Vec<f32>,
}

impl ProbeRows {
    /// Rows `idx` of `d`.
    fn take(d: &Dataset, idx: impl Iterator<Item = usize>) -> ProbeRows {
        let (od, ad) = (d.obs_dim, d.act_dim);
        let mut r = ProbeRows::default();
        for i in idx {
            r.obs
                .extend_from_slice(&d.observations[i * od..(i + 1) * od]);
            r.actions
                .extend_from_slice(&d.actions[i * ad..(i + 1) * ad]);
            r.next_obs
                .extend_from_slice(&d.next_observations[i * od..(i + 1) * od]);
            r.dones.push(if d.terminals[i] || d.timeouts[i] {
                1.0
            } else {
                0.0
            });
        }
        r
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.dones.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.dones.is_empty()
    }
}

impl Probe {
    /// All of `expert` (episodes the demos never saw) and at most `pool_rows` rows of
    /// `pool`, evenly spaced so every pool task is represented.
    pub fn new(expert: &Dataset, pool: &Dataset, pool_rows: usize) -> Probe {
        let n = pool.num_steps();
        let k = pool_rows.min(n);
        Probe {
            expert: ProbeRows::take(expert, 0..expert.num_steps()),
            expert_to_go: steps_to_success(expert),
            pool: ProbeRows::take(pool, (0..k).map(|j| j * n / k.max(1))),
            truth: None,
            optimum: None,
        }
    }

    /// The same probe, with the env's true distance to the expert's states.
    pub fn with_truth(mut self, truth: TrueDistance) -> Probe {
        self.truth = Some(truth);
        self
    }

    /// The same probe, with the exact proximity `p*(s)` (read with the model's own ζ).
    pub fn with_optimum(mut self, optimum: TrueDistance) -> Probe {
        self.optimum = Some(optimum);
        self
    }
}

/// Keep the pairs where the truth is known.
pub fn known_pairs(values: &[f32], truth: &[Option<f64>]) -> (Vec<f64>, Vec<f64>) {
    values
        .iter()
        .zip(truth)
        .filter_map(|(&v, t)| t.map(|t| (v as f64, t)))
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_reads_order_not_scale() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [1.0, 4.0, 9.0, 16.0, 1000.0];
        assert!((spearman(&x, &y).unwrap() - 1.0).abs() < 1e-12);
        let rev: Vec<f64> = y.iter().map(|v| -v).collect();
        assert!((spearman(&x, &rev).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&x, &[2.0; 5]), None);
        assert_eq!(spearman(&x[..2], &y[..2]), None);
        assert_eq!(spearman(&[1.0, f64::NAN, 3.0], &[1.0, 2.0, 3.0]), None);
    }

    #[test]
    fn spearman_with_ties_matches_the_textbook_value() {
        // Ranks of x: 1, 2.5, 2.5, 4; of y: 1, 2, 3, 4; Pearson of the ranks by hand.
        let r = spearman(&[1.0, 2.0, 2.0, 3.0], &[10.0, 20.0, 30.0, 40.0]).unwrap();
        let want = 4.5 / (4.5f64 * 5.0).sqrt();
        assert!((r - want).abs() < 1e-12, "{r} vs {want}");
    }

    #[test]
    fn auc_counts_ordered_pairs_and_half_ties() {
        assert_eq!(auc(&[0.9, 0.8], &[0.1, 0.2]), Some(1.0));
        assert_eq!(auc(&[0.1], &[0.9]), Some(0.0));
        // Pairs: (0.5 vs 0.5) tie = 0.5, (0.5 vs 0.1) = 1 → 1.5 / 2.
        assert_eq!(auc(&[0.5], &[0.5, 0.1]), Some(0.75));
        assert_eq!(auc(&[], &[0.1]), None);
        assert_eq!(auc(&[f32::NAN], &[0.1]), None);
    }

    #[test]
    fn rollout_segments_count_down_to_the_first_success() {
        // Two envs, five steps, time-major. Env 0: success at t=2, episode ends there, then
        // a segment that never succeeds. Env 1: success at t=1 without ending, then the
        // episode goes on and ends at t=4.
        let ended = [
            false, false, // t0
            false, false, // t1
            true, false, // t2
            false, false, // t3
            false, true, // t4
        ];
        let succ = [
            false, false, //
            false, true, //
            true, true, //
            false, false, //
            false, false, //
        ];
        let got = rollout_steps_to_success(2, &ended, &succ);
        let env0: Vec<_> = (0..5).map(|t| got[t * 2]).collect();
        let env1: Vec<_> = (0..5).map(|t| got[t * 2 + 1]).collect();
        assert_eq!(env0, [Some(3.0), Some(2.0), Some(1.0), None, None]);
        assert_eq!(env1, [Some(2.0), Some(1.0), None, None, None]);
    }

    #[test]
    fn std_dev_is_the_population_one() {
        assert_eq!(std_dev(&[]), None);
        assert!((std_dev(&[1.0, 3.0]).unwrap() - 1.0).abs() < 1e-12);
    }
}
