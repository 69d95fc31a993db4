//! The learned reward (`mpg_reward::RewardModel`) as a Python object of `mpg._mpg`.

use std::path::PathBuf;
use std::sync::RwLock;

use mpg_envs::EnvOptions;
use mpg_envs::dataset::Dataset;
use mpg_reward::{RewardConfig, RewardModel, Scores, Stats};
use numpy::{PyArray1, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::dataset::from_dict;
use crate::env::take;
use crate::error::{Error, Result, guard};

/// A reward model. Scoring takes a read lock, so many Python threads can score at once while
/// the GIL is released; training takes the write lock.
#[pyclass(name = "RewardModel", module = "mpg._mpg", frozen)]
pub(crate) struct PyRewardModel {
    model: RwLock<RewardModel>,
    obs_dim: usize,
    act_dim: usize,
}

fn stats_json(s: &Stats) -> Result<String> {
    serde_json::to_string(s).map_err(|e| Error::InvalidValue(format!("stats: {e}")))
}

/// Transitions from Python, shape-checked and copied.
struct Batch {
    obs: Vec<f32>,
    actions: Vec<f32>,
    next_obs: Vec<f32>,
    dones: Vec<f32>,
}

impl PyRewardModel {
    fn from_model(model: RewardModel) -> Self {
        let spec = model.spec();
        PyRewardModel {
            obs_dim: spec.obs_dim(),
            act_dim: spec.act_dim(),
            model: RwLock::new(model),
        }
    }

    fn batch(
        &self,
        obs: &PyReadonlyArrayDyn<'_, f32>,
        actions: &PyReadonlyArrayDyn<'_, f32>,
        next_obs: &PyReadonlyArrayDyn<'_, f32>,
        dones: &PyReadonlyArrayDyn<'_, f32>,
    ) -> Result<Batch> {
        use numpy::PyUntypedArrayMethods;
        let n = obs.shape().first().copied().unwrap_or(0);
        Ok(Batch {
            obs: take("obs", obs, &[n, self.obs_dim])?,
            actions: take("actions", actions, &[n, self.act_dim])?,
            next_obs: take("next_obs", next_obs, &[n, self.obs_dim])?,
            dones: take("dones", dones, &[n])?,
        })
    }
}

#[pymethods]
impl PyRewardModel {
    /// A fresh model for env `id` (with env options), target demos and a multi-task pool
    /// (dataset dicts; `pool=None` for none), config as JSON, and a seed.
    #[new]
    #[pyo3(signature = (id, options_json, config_json, target, pool, seed))]
    fn new(
        py: Python<'_>,
        id: &str,
        options_json: &str,
        config_json: &str,
        target: &Bound<'_, PyDict>,
        pool: Option<&Bound<'_, PyDict>>,
        seed: u64,
    ) -> PyResult<Self> {
        let target = guard(|| from_dict(target))?;
        let pool = match pool {
            Some(p) => Some(guard(|| from_dict(p))?),
            None => None,
        };
        let model = py.detach(|| {
            guard(|| {
                let options = EnvOptions::from_json(options_json)?;
                let spec = mpg_envs::registry::spec(id, &options)?;
                let config = if config_json.trim().is_empty() {
                    RewardConfig::default()
                } else {
                    RewardConfig::from_json(config_json)?
                };
                let pool = pool.unwrap_or_else(|| Dataset {
                    obs_dim: spec.obs_dim(),
                    act_dim: spec.act_dim(),
                    ..Default::default()
                });
                Ok(RewardModel::new(config, &spec, &target, &pool, seed)?)
            })
        })?;
        Ok(Self::from_model(model))
    }

    /// Load a checkpoint directory written by `save` (or by the Rust CLI / server).
    #[staticmethod]
    fn load(py: Python<'_>, dir: PathBuf) -> PyResult<Self> {
        let model = py.detach(|| guard(|| Ok(RewardModel::load(&dir)?)))?;
        Ok(Self::from_model(model))
    }

    /// Write a checkpoint into `dir` (atomically).
    fn save(&self, py: Python<'_>, dir: PathBuf) -> PyResult<()> {
        Ok(py.detach(|| {
            guard(|| {
                let m = self.model.read().map_err(|_| Error::Poisoned)?;
                Ok(m.save(&dir)?)
            })
        })?)
    }

    /// The config, as JSON.
    #[getter]
    fn config_json(&self) -> PyResult<String> {
        Ok(guard(|| {
            Ok(self
                .model
                .read()
                .map_err(|_| Error::Poisoned)?
                .config()
                .to_json())
        })?)
    }

    /// The env spec the model was made for, as JSON.
    #[getter]
    fn spec_json(&self) -> PyResult<String> {
        Ok(guard(|| {
            let m = self.model.read().map_err(|_| Error::Poisoned)?;
            serde_json::to_string(m.spec()).map_err(|e| Error::InvalidValue(format!("spec: {e}")))
        })?)
    }

    /// The env ids of the demos' tasks.
    #[getter]
    fn tasks(&self) -> PyResult<Vec<String>> {
        Ok(guard(|| {
            Ok(self
                .model
                .read()
                .map_err(|_| Error::Poisoned)?
                .tasks()
                .to_vec())
        })?)
    }

    /// Number of trainable parameters.
    #[getter]
    fn num_params(&self) -> PyResult<usize> {
        Ok(guard(|| {
            Ok(self.model.read().map_err(|_| Error::Poisoned)?.num_params())
        })?)
    }

    /// Train on the demos alone for `steps` steps (`1..=100000`, every door's rule); returns
    /// the stats as JSON.
    fn pretrain(&self, py: Python<'_>, steps: usize) -> PyResult<String> {
        Ok(py.detach(|| {
            guard(|| {
                let mut m = self.model.write().map_err(|_| Error::Poisoned)?;
                let steps = mpg_reward::check_train_steps(steps)?;
                stats_json(&m.pretrain(steps, &mut |_, _| {})?)
            })
        })?)
    }

    /// Add policy transitions (float32 `(B, obs_dim)`, `(B, act_dim)`, `(B, obs_dim)`, `(B,)`).
    fn observe(
        &self,
        py: Python<'_>,
        obs: PyReadonlyArrayDyn<'_, f32>,
        actions: PyReadonlyArrayDyn<'_, f32>,
        next_obs: PyReadonlyArrayDyn<'_, f32>,
        dones: PyReadonlyArrayDyn<'_, f32>,
    ) -> PyResult<()> {
        let b = guard(|| self.batch(&obs, &actions, &next_obs, &dones))?;
        Ok(py.detach(|| {
            guard(|| {
                let mut m = self.model.write().map_err(|_| Error::Poisoned)?;
                Ok(m.observe(&b.obs, &b.actions, &b.next_obs, &b.dones)?)
            })
        })?)
    }

    /// `steps` online training steps (`1..=100000`); with `prox_steps`, `steps` is the
    /// discriminator's count and `prox_steps` the proximity's (each `0..=100000`, not both
    /// 0). Returns the stats as JSON.
    #[pyo3(signature = (steps, prox_steps=None))]
    fn update(&self, py: Python<'_>, steps: usize, prox_steps: Option<usize>) -> PyResult<String> {
        Ok(py.detach(|| {
            guard(|| {
                let mut m = self.model.write().map_err(|_| Error::Poisoned)?;
                let (disc, prox) = mpg_reward::update_step_counts(steps, prox_steps)?;
                stats_json(&m.update_steps(disc, prox, &|| false)?)
            })
        })?)
    }

    /// Score a batch; returns a dict of float32 `(B,)` arrays: `reward`, `discriminator`,
    /// `proximity`, `proximity_next`.
    fn score<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArrayDyn<'py, f32>,
        actions: PyReadonlyArrayDyn<'py, f32>,
        next_obs: PyReadonlyArrayDyn<'py, f32>,
        dones: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let b = guard(|| self.batch(&obs, &actions, &next_obs, &dones))?;
        let s = py.detach(|| {
            guard(|| {
                let m = self.model.read().map_err(|_| Error::Poisoned)?;
                let mut s = Scores::new();
                m.score(&b.obs, &b.actions, &b.next_obs, &b.dones, &mut s)?;
                Ok(s)
            })
        })?;
        let d = PyDict::new(py);
        d.set_item("reward", PyArray1::from_vec(py, s.reward))?;
        d.set_item("discriminator", PyArray1::from_vec(py, s.discriminator))?;
        d.set_item("proximity", PyArray1::from_vec(py, s.proximity))?;
        d.set_item("proximity_next", PyArray1::from_vec(py, s.proximity_next))?;
        Ok(d)
    }
}
