//! Input encoding (scaling, one-hot actions), input validation, the demos in the form the
//! networks read, and the policy buffers.

use std::collections::HashSet;

use mpg_envs::dataset::Dataset;
use mpg_envs::{EnvSpec, Space};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, RewardError};

/// Maps raw env observations and actions to network inputs: box values scaled to `[-1, 1]`
/// by the space's bounds (so learning rates mean the same on every task), discrete actions
/// one-hot.
#[derive(Debug, Clone)]
pub struct InputEncoder {
    obs_mid: Vec<f32>,
    obs_inv_half: Vec<f32>,
    act: ActEncoding,
    /// Raw observation length.
    pub obs_dim: usize,
    /// Raw action length (1 for a discrete action).
    pub act_dim: usize,
    /// Encoded action width.
    pub act_in: usize,
}

#[derive(Debug, Clone)]
enum ActEncoding {
    Box { mid: Vec<f32>, inv_half: Vec<f32> },
    OneHot { n: usize },
}

fn scale(low: &[f32], high: &[f32]) -> (Vec<f32>, Vec<f32>) {
    low.iter()
        .zip(high)
        .map(|(&l, &h)| {
            let half = 0.5 * (h - l);
            let inv = if half > 1e-12 && half.is_finite() {
                1.0 / half
            } else {
                1.0
            };
            (0.5 * (h + l), inv)
        })
        .unzip()
}

impl InputEncoder {
    /// The encoder of an env's spaces.
    pub fn new(spec: &EnvSpec) -> Result<Self> {
        let (obs_mid, obs_inv_half) = match &spec.observation_space {
            Space::Box { low, high } => scale(low, high),
            Space::Discrete { .. } => {
                return Err(RewardError::InvalidConfig(format!(
                    "{}: discrete observation spaces are not supported",
                    spec.id
                )));
            }
        };
        let (act, act_in) = match &spec.action_space {
            Space::Box { low, high } => {
                let (mid, inv_half) = scale(low, high);
                let n = mid.len();
                (ActEncoding::Box { mid, inv_half }, n)
            }
            Space::Discrete { n } => (ActEncoding::OneHot { n: *n as usize }, *n as usize),
        };
        if obs_mid.is_empty() || act_in == 0 {
            return Err(RewardError::InvalidConfig(format!(
                "{}: empty observation or action space",
                spec.id
            )));
        }
        Ok(InputEncoder {
            obs_dim: obs_mid.len(),
            act_dim: spec.act_dim(),
            obs_mid,
            obs_inv_half,
            act,
            act_in,
        })
    }

    /// Replace the observation scaling by the z-score of `rows` (each `obs_dim` long),
    /// dividing by `sqrt(sd² + floor²)`; a dimension with (near) zero spread in `rows` keeps
    /// its bounds scaling.
    pub fn fit_obs<'a>(&mut self, rows: impl Iterator<Item = &'a [f32]> + Clone, floor: f32) {
        let od = self.obs_dim;
        let (n, mean, sd) = mpg_nn::column_stats(rows, od);
        if n < 2 {
            return;
        }
        for (j, &sd) in sd.iter().enumerate() {
            // "Constant" relative to the dimension's bounds, when those are finite.
            let half = (1.0 / self.obs_inv_half[j] as f64).max(1e-12);
            if sd > 1e-6 * half.max(1.0) {
                self.obs_mid[j] = mean[j] as f32;
                let f = floor as f64;
                self.obs_inv_half[j] = (1.0 / (sd * sd + f * f).sqrt()) as f32;
            }
        }
    }

    /// Width of an encoded (s, a) row.
    pub fn sa_in(&self) -> usize {
        self.obs_dim + self.act_in
    }

    /// Encode one observation into `out` (`obs_dim`).
    #[inline]
    pub fn obs(&self, raw: &[f32], out: &mut [f32]) {
        for ((o, &r), (&m, &s)) in out
            .iter_mut()
            .zip(raw)
            .zip(self.obs_mid.iter().zip(&self.obs_inv_half))
        {
            *o = (r - m) * s;
        }
    }

    /// Encode one action into `out` (`act_in`). Discrete indices are clamped into range
    /// here; [`validate`] rejects out-of-range ones first on every public path.
    #[inline]
    pub fn act(&self, raw: &[f32], out: &mut [f32]) {
        match &self.act {
            ActEncoding::Box { mid, inv_half } => {
                for ((o, &r), (&m, &s)) in out.iter_mut().zip(raw).zip(mid.iter().zip(inv_half)) {
                    *o = (r - m) * s;
                }
            }
            ActEncoding::OneHot { n } => {
                out.fill(0.0);
                let i = (raw[0].max(0.0) as usize).min(n - 1);
                out[i] = 1.0;
            }
        }
    }

    /// Encode an (s, a) row into `out` (`sa_in`).
    #[inline]
    pub fn sa(&self, s: &[f32], a: &[f32], out: &mut [f32]) {
        let (o, r) = out.split_at_mut(self.obs_dim);
        self.obs(s, o);
        self.act(a, r);
    }

    /// Check a batch of transitions: lengths, finiteness, discrete action range. Returns
    /// the number of rows.
    pub fn validate(
        &self,
        obs: &[f32],
        actions: &[f32],
        next_obs: &[f32],
        dones: &[f32],
    ) -> Result<usize> {
        let n = dones.len();
        // Saturating: `n` comes from the caller, and no slice of f32 is usize::MAX long, so
        // an overflowing product is a shape error and never a false match.
        let check = |what: &'static str, len: usize, width: usize| {
            let expected = n.saturating_mul(width);
            if len != expected {
                Err(RewardError::Shape {
                    what,
                    expected,
                    got: len,
                })
            } else {
                Ok(())
            }
        };
        check(
            "obs (rows × obs_dim, rows = dones.len())",
            obs.len(),
            self.obs_dim,
        )?;
        check("actions (rows × act_dim)", actions.len(), self.act_dim)?;
        check("next_obs (rows × obs_dim)", next_obs.len(), self.obs_dim)?;
        for (what, xs) in [
            ("obs", obs),
            ("actions", actions),
            ("next_obs", next_obs),
            ("dones", dones),
        ] {
            if let Some(i) = xs.iter().position(|v| !v.is_finite()) {
                return Err(RewardError::InvalidValue(format!(
                    "{what}[{i}] is {} (inputs must be finite)",
                    xs[i]
                )));
            }
        }
        if let ActEncoding::OneHot { n: k } = &self.act
            && let Some(i) = actions
                .iter()
                .position(|&a| a.fract() != 0.0 || a < 0.0 || a >= *k as f32)
        {
            return Err(RewardError::InvalidValue(format!(
                "actions[{i}] = {} is not a discrete action in 0..{k}",
                actions[i]
            )));
        }
        Ok(n)
    }
}

/// Indices of `demo_len` evenly spaced steps of an episode of `len` steps, first and last
/// included (the LSTM's subsampling).
pub fn resample_indices(len: usize, demo_len: usize) -> impl Iterator<Item = usize> {
    (0..demo_len).map(move |j| {
        if demo_len == 1 || len <= 1 {
            len.saturating_sub(1)
        } else {
            (j * (len - 1) + (demo_len - 1) / 2) / (demo_len - 1)
        }
    })
}

/// The demos, encoded. Task 0 is the target task; the pool's tasks follow.
#[derive(Debug, Clone, Default)]
pub struct Demos {
    /// Env id per task.
    pub tasks: Vec<String>,
    /// `demo_len × sa_in` per demo, concatenated.
    pub seqs: Vec<f32>,
    /// Task of each demo.
    pub demo_task: Vec<usize>,
    /// Demo indices per task.
    pub task_demos: Vec<Vec<usize>>,
    /// Encoded (s, a) rows of every step, per task.
    pub task_sa: Vec<Vec<f32>>,
    /// Encoded target states (every `s` and each episode's final `s'`): the expert anchor.
    pub target_states: Vec<f32>,
    /// Encoded target states with GoalPro's label `γ^(T−t)` (`t` from 1 to `T`).
    pub target_goal_labels: Vec<f32>,
    /// Encoded pool transitions `(s, s')`: the non-expert data of pretraining.
    pub pool_s: Vec<f32>,
    /// The matching `s'`.
    pub pool_next: Vec<f32>,
    /// Bit patterns of raw target (s, a) rows, for SQIL's labels.
    pub target_keys: HashSet<Vec<u32>>,
}

/// The bit pattern of a raw (s, a) row (SQIL's exact-match key).
pub fn key(s: &[f32], a: &[f32]) -> Vec<u32> {
    // +0.0 and −0.0 are the same state.
    s.iter().chain(a).map(|v| (v + 0.0).to_bits()).collect()
}

impl Demos {
    /// Encode the target demos and (if `use_pool`) the pool.
    pub fn new(
        enc: &InputEncoder,
        target: &Dataset,
        pool: &Dataset,
        use_pool: bool,
        demo_len: usize,
        gamma: f32,
    ) -> Result<Self> {
        for (what, d) in [("target", target), ("pool", pool)] {
            if d.num_steps() == 0 && what == "target" {
                return Err(RewardError::Data("the target dataset has no steps".into()));
            }
            d.check_layout()
                .map_err(|m| RewardError::Data(format!("{what} dataset: {m}")))?;
            if d.num_steps() > 0 && (d.obs_dim, d.act_dim) != (enc.obs_dim, enc.act_dim) {
                return Err(RewardError::Data(format!(
                    "{what} dataset has obs/action lengths ({}, {}), the env has ({}, {})",
                    d.obs_dim, d.act_dim, enc.obs_dim, enc.act_dim
                )));
            }
            let z = vec![0.0; d.num_steps()];
            enc.validate(&d.observations, &d.actions, &d.next_observations, &z)
                .map_err(|e| RewardError::Data(format!("{what} dataset: {e}")))?;
        }
        let target_name = target
            .tasks
            .first()
            .cloned()
            .unwrap_or_else(|| "target".into());
        let mut demos = Demos {
            tasks: vec![target_name.clone()],
            task_demos: vec![vec![]],
            task_sa: vec![vec![]],
            ..Default::default()
        };
        demos.add(enc, target, None, demo_len);
        let (od, ad) = (enc.obs_dim, enc.act_dim);
        let mut buf = vec![0.0; od];
        for ep in target.episodes() {
            let t = ep.len();
            for i in 0..t {
                let s = &ep.observations[i * od..(i + 1) * od];
                enc.obs(s, &mut buf);
                demos.target_states.extend_from_slice(&buf);
                demos.target_goal_labels.push(gamma.powi((t - i) as i32));
                demos
                    .target_keys
                    .insert(key(s, &ep.actions[i * ad..(i + 1) * ad]));
            }
            enc.obs(&ep.next_observations[(t - 1) * od..t * od], &mut buf);
            demos.target_states.extend_from_slice(&buf);
            demos.target_goal_labels.push(1.0);
        }
        if use_pool && pool.num_steps() > 0 {
            if pool.tasks.iter().any(|t| target.tasks.contains(t)) {
                return Err(RewardError::Data(format!(
                    "the pool contains the target task `{target_name}`: leave it out of the pool"
                )));
            }
            let mut map = Vec::new();
            for t in &pool.tasks {
                map.push(demos.tasks.len());
                demos.tasks.push(t.clone());
                demos.task_demos.push(vec![]);
                demos.task_sa.push(vec![]);
            }
            demos.add(enc, pool, Some(&map), demo_len);
            for i in 0..pool.num_steps() {
                enc.obs(&pool.observations[i * od..(i + 1) * od], &mut buf);
                demos.pool_s.extend_from_slice(&buf);
                enc.obs(&pool.next_observations[i * od..(i + 1) * od], &mut buf);
                demos.pool_next.extend_from_slice(&buf);
            }
            // A pool task without steps cannot be sampled.
            let keep: Vec<bool> = demos.task_demos.iter().map(|d| !d.is_empty()).collect();
            if keep.iter().skip(1).any(|k| !k) {
                return Err(RewardError::Data("a pool task has no episodes".into()));
            }
        }
        Ok(demos)
    }

    fn add(&mut self, enc: &InputEncoder, d: &Dataset, map: Option<&[usize]>, demo_len: usize) {
        let (od, ad, w) = (enc.obs_dim, enc.act_dim, enc.sa_in());
        let mut row = vec![0.0; w];
        for ep in d.episodes() {
            let task = match map {
                Some(m) => m.get(ep.task).copied().unwrap_or(1),
                None => 0,
            };
            let idx = self.demo_task.len();
            self.demo_task.push(task);
            self.task_demos[task].push(idx);
            for j in resample_indices(ep.len(), demo_len) {
                enc.sa(
                    &ep.observations[j * od..(j + 1) * od],
                    &ep.actions[j * ad..(j + 1) * ad],
                    &mut row,
                );
                self.seqs.extend_from_slice(&row);
            }
            for j in 0..ep.len() {
                enc.sa(
                    &ep.observations[j * od..(j + 1) * od],
                    &ep.actions[j * ad..(j + 1) * ad],
                    &mut row,
                );
                self.task_sa[task].extend_from_slice(&row);
            }
        }
    }

    /// Number of tasks with demos.
    pub fn num_tasks(&self) -> usize {
        self.tasks.len()
    }
}

/// A ring buffer of fixed-width f32 rows.
#[derive(Debug, Clone)]
pub struct Ring {
    width: usize,
    cap: usize,
    data: Vec<f32>,
    next: usize,
}

impl Ring {
    /// An empty buffer of `cap` rows of `width`.
    pub fn new(width: usize, cap: usize) -> Self {
        Ring {
            width,
            cap,
            data: Vec::new(),
            next: 0,
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.data.len() / self.width
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Append a row, overwriting the oldest when full.
    pub fn push(&mut self, row: &[f32]) {
        if self.len() < self.cap {
            self.data.extend_from_slice(row);
        } else {
            let w = self.width;
            self.data[self.next * w..(self.next + 1) * w].copy_from_slice(row);
            self.next = (self.next + 1) % self.cap;
        }
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.width..(i + 1) * self.width]
    }

    /// A uniformly random row index; the buffer must not be empty.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> usize {
        rng.random_range(0..self.len())
    }
}

/// A random row of a flat `width`-wide array.
pub fn sample_row<'a>(data: &'a [f32], width: usize, rng: &mut ChaCha8Rng) -> (usize, &'a [f32]) {
    let i = rng.random_range(0..data.len() / width);
    (i, &data[i * width..(i + 1) * width])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_keeps_ends_and_strides() {
        let v: Vec<usize> = resample_indices(101, 5).collect();
        assert_eq!(v, vec![0, 25, 50, 75, 100]);
        let v: Vec<usize> = resample_indices(3, 5).collect();
        assert_eq!(v, vec![0, 1, 1, 2, 2]);
        assert_eq!(resample_indices(7, 1).collect::<Vec<_>>(), vec![6]);
    }

    #[test]
    fn ring_overwrites_oldest() {
        let mut r = Ring::new(2, 2);
        r.push(&[1.0, 1.0]);
        r.push(&[2.0, 2.0]);
        r.push(&[3.0, 3.0]);
        assert_eq!(r.len(), 2);
        assert_eq!(r.row(0), &[3.0, 3.0]);
        assert_eq!(r.row(1), &[2.0, 2.0]);
    }

    #[test]
    fn the_std_floor_bounds_the_scale_of_a_barely_moving_dimension() {
        let spec = mpg_envs::registry::spec("MPG-Maze2D-v0", &Default::default()).unwrap();
        let od = spec.obs_dim();
        // Dimension 0 moves by ±1e-3 around 1, every other one by ±1.
        let rows: Vec<Vec<f32>> = (0..4)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                (0..od)
                    .map(|j| if j == 0 { 1.0 + 1e-3 * s } else { s })
                    .collect()
            })
            .collect();
        let fit = |floor: f32| {
            let mut e = InputEncoder::new(&spec).unwrap();
            e.fit_obs(rows.iter().map(|r| r.as_slice()), floor);
            let mut out = vec![0.0; od];
            let mut probe = rows[0].clone();
            probe[0] = 1.01;
            e.obs(&probe, &mut out);
            (out[0], out[1])
        };
        let (plain0, plain1) = fit(0.0);
        let (floored0, floored1) = fit(0.1);
        assert!((plain0 - 10.0).abs() < 1e-2, "{plain0}"); // 1 cm = 10 sd
        assert!(floored0 < 0.11 && floored0 > 0.09, "{floored0}");
        // A dimension with unit spread is hardly touched: 1 / sqrt(1 + 0.01).
        assert!((plain1 - 1.0).abs() < 1e-5 && (floored1 - 0.995).abs() < 1e-3);
    }
}
