//! [`Dataset`] and [`Episode`]: episodes of one or more tasks in step-major arrays, and the
//! check that the arrays fit together.

use std::path::Path;

use crate::error::{EnvError, Result};

/// Episodes of one or more tasks, step-major (see the module docs for the layout).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Dataset {
    /// Env ids; `task_ids` index this list.
    pub tasks: Vec<String>,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// `T × obs_dim`.
    pub observations: Vec<f32>,
    /// `T × obs_dim`.
    pub next_observations: Vec<f32>,
    /// `T × act_dim`.
    pub actions: Vec<f32>,
    /// `T`.
    pub rewards: Vec<f32>,
    /// `T`.
    pub terminals: Vec<bool>,
    /// `T`.
    pub timeouts: Vec<bool>,
    /// `T`.
    pub successes: Vec<bool>,
    /// `T`.
    pub task_ids: Vec<i32>,
    /// `E`.
    pub episode_starts: Vec<i64>,
    /// `E`.
    pub episode_lengths: Vec<i64>,
    /// `E`.
    pub episode_seeds: Vec<u64>,
}

/// One episode of a [`Dataset`], borrowed.
#[derive(Debug, Clone, Copy)]
pub struct Episode<'a> {
    /// Index of the task in the dataset's `tasks`.
    pub task: usize,
    /// The reset seed.
    pub seed: u64,
    /// `len × obs_dim`.
    pub observations: &'a [f32],
    /// `len × obs_dim`.
    pub next_observations: &'a [f32],
    /// `len × act_dim`.
    pub actions: &'a [f32],
    /// `len`.
    pub successes: &'a [bool],
}

impl Episode<'_> {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.successes.len()
    }
    /// Whether the episode has no steps.
    pub fn is_empty(&self) -> bool {
        self.successes.is_empty()
    }
}

impl Dataset {
    /// Number of steps.
    pub fn num_steps(&self) -> usize {
        self.rewards.len()
    }

    /// Number of episodes.
    pub fn num_episodes(&self) -> usize {
        self.episode_starts.len()
    }

    /// Episode `i`.
    pub fn episode(&self, i: usize) -> Episode<'_> {
        let s = self.episode_starts[i] as usize;
        let e = s + self.episode_lengths[i] as usize;
        let (od, ad) = (self.obs_dim, self.act_dim);
        Episode {
            task: self.task_ids.get(s).copied().unwrap_or(0) as usize,
            seed: self.episode_seeds[i],
            observations: &self.observations[s * od..e * od],
            next_observations: &self.next_observations[s * od..e * od],
            actions: &self.actions[s * ad..e * ad],
            successes: &self.successes[s..e],
        }
    }

    /// All episodes in order.
    pub fn episodes(&self) -> impl Iterator<Item = Episode<'_>> {
        (0..self.num_episodes()).map(|i| self.episode(i))
    }

    /// Fraction of episodes that reach success at least once.
    pub fn success_rate(&self) -> f64 {
        if self.num_episodes() == 0 {
            return 0.0;
        }
        let ok = self
            .episodes()
            .filter(|e| e.successes.iter().any(|&s| s))
            .count();
        ok as f64 / self.num_episodes() as f64
    }

    /// Append `other`, remapping its task ids into this dataset's task list.
    pub fn extend(&mut self, other: &Dataset) -> Result<()> {
        if self.tasks.is_empty() && self.num_steps() == 0 {
            self.obs_dim = other.obs_dim;
            self.act_dim = other.act_dim;
        }
        if (self.obs_dim, self.act_dim) != (other.obs_dim, other.act_dim) {
            return Err(EnvError::Shape {
                what: "dataset observation length",
                expected: self.obs_dim,
                got: other.obs_dim,
            });
        }
        let map: Vec<i32> = other
            .tasks
            .iter()
            .map(|t| match self.tasks.iter().position(|x| x == t) {
                Some(i) => i as i32,
                None => {
                    self.tasks.push(t.clone());
                    self.tasks.len() as i32 - 1
                }
            })
            .collect();
        let offset = self.num_steps() as i64;
        self.observations.extend_from_slice(&other.observations);
        self.next_observations
            .extend_from_slice(&other.next_observations);
        self.actions.extend_from_slice(&other.actions);
        self.rewards.extend_from_slice(&other.rewards);
        self.terminals.extend_from_slice(&other.terminals);
        self.timeouts.extend_from_slice(&other.timeouts);
        self.successes.extend_from_slice(&other.successes);
        self.task_ids.extend(
            other
                .task_ids
                .iter()
                .map(|&t| map.get(t as usize).copied().unwrap_or(t)),
        );
        self.episode_starts
            .extend(other.episode_starts.iter().map(|s| s + offset));
        self.episode_lengths
            .extend_from_slice(&other.episode_lengths);
        self.episode_seeds.extend_from_slice(&other.episode_seeds);
        Ok(())
    }

    /// Check every array against the sizes; `path` names the file in errors.
    pub(super) fn validate(&self, path: &Path) -> Result<()> {
        self.check_layout()
            .map_err(|msg| EnvError::format(path, msg))
    }

    /// Check that the arrays fit together: every per-step array has one value (or row) per
    /// step, the episodes tile the steps in order, task ids index `tasks`, and observations
    /// and actions are finite. Loading a file runs this; so does every consumer of datasets
    /// built in memory (the reward core, uploads), which is why it is public.
    pub fn check_layout(&self) -> std::result::Result<(), String> {
        let t = self.num_steps();
        let e = self.num_episodes();
        // Saturating: the sizes may come from a file, and no Vec is usize::MAX long, so an
        // overflowing product is a mismatch rather than a panic or a false match.
        let (tod, tad) = (
            t.saturating_mul(self.obs_dim),
            t.saturating_mul(self.act_dim),
        );
        let checks: [(&str, usize, usize); 10] = [
            ("observations", self.observations.len(), tod),
            ("next_observations", self.next_observations.len(), tod),
            ("actions", self.actions.len(), tad),
            ("terminals", self.terminals.len(), t),
            ("timeouts", self.timeouts.len(), t),
            ("successes", self.successes.len(), t),
            ("task_ids", self.task_ids.len(), t),
            ("episode_lengths", self.episode_lengths.len(), e),
            ("episode_seeds", self.episode_seeds.len(), e),
            ("episode_starts", self.episode_starts.len(), e),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(format!("array `{name}` has {got} values, expected {want}"));
            }
        }
        let mut next = 0i64;
        for (i, (&s, &l)) in self
            .episode_starts
            .iter()
            .zip(&self.episode_lengths)
            .enumerate()
        {
            let end = s.checked_add(l);
            if s != next || l <= 0 || end.is_none() {
                return Err(format!(
                    "episode {i} starts at {s} with length {l}; expected start {next} and a positive length"
                ));
            }
            next = end.unwrap_or(next);
        }
        if next as usize != t {
            return Err(format!(
                "episodes cover {next} steps but the arrays hold {t}"
            ));
        }
        if let Some(&id) = self
            .task_ids
            .iter()
            .find(|&&id| id < 0 || id as usize >= self.tasks.len())
        {
            return Err(format!(
                "task id {id} is outside the {} tasks",
                self.tasks.len()
            ));
        }
        if self
            .observations
            .iter()
            .chain(&self.next_observations)
            .chain(&self.actions)
            .any(|v| !v.is_finite())
        {
            return Err("observations or actions contain NaN or infinity".into());
        }
        Ok(())
    }
}
