//! The [`Env`] trait, the [`Policy`] trait, and [`TaskEnv`], which gives every task the same
//! episode bookkeeping (seeding, horizon, validation, termination on success).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{EnvError, Result};
use crate::spec::EnvSpec;

/// The random number generator of every env and expert: portable and reproducible across
/// platforms, so a seed means the same episode everywhere.
pub type Rng = ChaCha8Rng;

/// What one step returns besides the observation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    /// The env's own reward (sparse success for every family of the suite).
    pub reward: f32,
    /// The episode ended inside the MDP (e.g. `terminate_on_success`).
    pub terminated: bool,
    /// The episode was cut at the horizon.
    pub truncated: bool,
    /// The task is solved in the state reached by this step.
    pub success: bool,
}

/// An environment. Outputs are written into caller-provided buffers so that a VecEnv, the C
/// ABI and numpy share one code path without copies.
///
/// Contract: `reset` must be called before the first `step` and after an episode ends;
/// `obs` buffers have length `spec().obs_dim()` and actions `spec().act_dim()`. Seeding happens
/// only in `reset`: `reset(Some(s))` restarts the env's random stream from `s`, `reset(None)`
/// continues it (an env never seeded behaves as if seeded with 0). Same seed and same actions
/// give bit-identical observations.
pub trait Env: Send {
    /// The env's description.
    fn spec(&self) -> &EnvSpec;
    /// Start a new episode and write its first observation.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()>;
    /// Apply one action and write the next observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<StepOutcome>;
    /// Write the extra info values of the last reset or step, in the order of
    /// `spec().info_keys`. `out` must have that length.
    fn info(&self, out: &mut [f32]) -> Result<()>;
    /// Whether the last step ended the episode, so the next call must be `reset`.
    fn needs_reset(&self) -> bool;
    /// A fresh instance of the task's scripted expert.
    fn expert(&self) -> Result<Box<dyn Policy>>;
    /// Draw the current state into an RGB buffer of `width * height * 3` bytes, row-major from
    /// the top-left.
    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let _ = (width, height, out);
        Err(EnvError::NotImplemented(format!(
            "{} does not render",
            self.spec().id
        )))
    }
}

/// A policy acting on observations: the scripted experts, and random or learned policies.
pub trait Policy: Send {
    /// Start of an episode; a policy with noise reseeds here.
    fn reset(&mut self, seed: u64);
    /// Write the action for `obs` into `action`.
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()>;
}

/// The physics and rules of one task, without the bookkeeping that [`TaskEnv`] adds.
pub trait Task: Send + 'static {
    /// Sample a start state from `rng` and write the first observation.
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]);
    /// Apply a validated action; write the observation; return (reward, success).
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool);
    /// Extra info values, in the order of the spec's `info_keys`.
    fn info(&self, out: &mut [f32]) {
        out.fill(0.0);
    }
    /// The task's expert.
    fn expert(&self) -> Result<Box<dyn Policy>>;
    /// Draw the state; see [`Env::render_rgb`].
    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let _ = (width, height, out);
        Err(EnvError::NotImplemented("this task does not render".into()))
    }
}

/// A [`Task`] made into an [`Env`]: validation of every input, the horizon, termination on
/// success, and the episode's random stream.
pub struct TaskEnv<T: Task> {
    spec: Arc<EnvSpec>,
    task: T,
    rng: Rng,
    t: u32,
    started: bool,
    done: bool,
}

impl<T: Task> TaskEnv<T> {
    /// Wrap a task; its spec is shared between instances.
    pub fn new(spec: Arc<EnvSpec>, task: T) -> Self {
        TaskEnv {
            spec,
            task,
            rng: Rng::seed_from_u64(0),
            t: 0,
            started: false,
            done: false,
        }
    }

    /// The task inside (for tests and experts that need privileged state).
    pub fn task(&self) -> &T {
        &self.task
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> u32 {
        self.t
    }

    fn check_obs(&self, obs: &[f32]) -> Result<()> {
        let d = self.spec.obs_dim();
        if obs.len() != d {
            return Err(EnvError::Shape {
                what: "observation buffer",
                expected: d,
                got: obs.len(),
            });
        }
        Ok(())
    }
}

impl<T: Task> Env for TaskEnv<T> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        self.check_obs(obs)?;
        if let Some(s) = seed {
            self.rng = Rng::seed_from_u64(s);
        }
        self.task.reset(&mut self.rng, obs);
        self.t = 0;
        self.started = true;
        self.done = false;
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<StepOutcome> {
        self.check_obs(obs)?;
        self.spec.action_space.validate_action(action)?;
        if !self.started {
            return Err(EnvError::State("step called before reset".into()));
        }
        if self.done {
            return Err(EnvError::State(
                "the episode is over (terminated or truncated); call reset".into(),
            ));
        }
        let (reward, success) = self.task.step(action, obs);
        self.t += 1;
        let terminated = success && self.spec.options.terminate_on_success;
        let truncated = !terminated && self.t >= self.spec.horizon;
        self.done = terminated || truncated;
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
            success,
        })
    }

    fn info(&self, out: &mut [f32]) -> Result<()> {
        let n = self.spec.info_keys.len();
        if out.len() != n {
            return Err(EnvError::Shape {
                what: "info buffer",
                expected: n,
                got: out.len(),
            });
        }
        self.task.info(out);
        Ok(())
    }

    fn needs_reset(&self) -> bool {
        !self.started || self.done
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        self.task.expert()
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let need = width as usize * height as usize * 3;
        if width == 0 || height == 0 || width > 4096 || height > 4096 {
            return Err(EnvError::InvalidValue(format!(
                "render size {width}x{height} must be between 1x1 and 4096x4096"
            )));
        }
        if out.len() != need {
            return Err(EnvError::Shape {
                what: "RGB buffer",
                expected: need,
                got: out.len(),
            });
        }
        self.task.render_rgb(width, height, out)
    }
}

/// Uniformly random actions from the action space, from a seeded stream.
pub struct RandomPolicy {
    space: crate::space::Space,
    rng: Rng,
}

impl RandomPolicy {
    /// A random policy for `spec`'s action space.
    pub fn new(spec: &EnvSpec) -> Self {
        RandomPolicy {
            space: spec.action_space.clone(),
            rng: Rng::seed_from_u64(0),
        }
    }
}

impl Policy for RandomPolicy {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
    }

    fn act(&mut self, _obs: &[f32], action: &mut [f32]) -> Result<()> {
        use rand::RngExt;
        match &self.space {
            crate::space::Space::Box { low, high } => {
                for ((a, l), h) in action.iter_mut().zip(low).zip(high) {
                    *a = self.rng.random_range(*l..=*h);
                }
            }
            crate::space::Space::Discrete { n } => {
                action[0] = self.rng.random_range(0..*n) as f32;
            }
        }
        Ok(())
    }
}
