//! The Rust-batched vector env as a Python object of `mpg._mpg`.

use std::sync::Mutex;

use mpg_envs::{EnvOptions, VecEnv, VecEnvConfig};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::env::take;
use crate::error::{Error, Result, guard};

/// Owned copies of one step's outputs, made while the GIL is released so that the numpy
/// arrays built afterwards are fresh objects (gymnasium's checker rejects reused ones).
struct Outputs {
    obs: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    success: Vec<bool>,
    info: Vec<f32>,
    final_obs: Vec<f32>,
    final_info: Vec<f32>,
    has_final: Vec<bool>,
    was_reset: Vec<bool>,
}

/// N envs of one id stepped together by the core's thread pool (`mpg_envs::VecEnv`).
#[pyclass(name = "VecEnv", module = "mpg._mpg", frozen)]
pub(crate) struct PyVecEnv {
    inner: Mutex<VecEnv>,
    num_envs: usize,
    obs_dim: usize,
    act_dim: usize,
    info_dim: usize,
}

impl PyVecEnv {
    fn lock(&self) -> Result<std::sync::MutexGuard<'_, VecEnv>> {
        self.inner.lock().map_err(|_| Error::Poisoned)
    }

    fn outputs(v: &VecEnv) -> Outputs {
        let b = v.buffers();
        Outputs {
            obs: b.obs.clone(),
            rewards: b.rewards.iter().map(|&r| f64::from(r)).collect(),
            terminated: b.terminated.clone(),
            truncated: b.truncated.clone(),
            success: b.success.clone(),
            info: b.info.clone(),
            final_obs: b.final_obs.clone(),
            final_info: b.final_info.clone(),
            has_final: b.has_final.clone(),
            was_reset: b.was_reset.clone(),
        }
    }

    fn to_dict<'py>(&self, py: Python<'py>, o: Outputs) -> PyResult<Bound<'py, PyDict>> {
        let (n, od, id) = (self.num_envs, self.obs_dim, self.info_dim);
        let d = PyDict::new(py);
        d.set_item("obs", PyArray1::from_vec(py, o.obs).reshape([n, od])?)?;
        d.set_item("rewards", PyArray1::from_vec(py, o.rewards))?;
        d.set_item("terminated", PyArray1::from_vec(py, o.terminated))?;
        d.set_item("truncated", PyArray1::from_vec(py, o.truncated))?;
        d.set_item("success", PyArray1::from_vec(py, o.success))?;
        d.set_item("info", PyArray1::from_vec(py, o.info).reshape([n, id])?)?;
        d.set_item(
            "final_obs",
            PyArray1::from_vec(py, o.final_obs).reshape([n, od])?,
        )?;
        d.set_item(
            "final_info",
            PyArray1::from_vec(py, o.final_info).reshape([n, id])?,
        )?;
        d.set_item("has_final", PyArray1::from_vec(py, o.has_final))?;
        d.set_item("was_reset", PyArray1::from_vec(py, o.was_reset))?;
        Ok(d)
    }
}

#[pymethods]
impl PyVecEnv {
    /// `num_envs` envs of `id`; options and the `VecEnvConfig` (autoreset, num_threads,
    /// serial) as JSON objects.
    #[new]
    fn new(id: &str, options_json: &str, num_envs: usize, config_json: &str) -> PyResult<Self> {
        Ok(guard(|| {
            let options = EnvOptions::from_json(options_json)?;
            let config: VecEnvConfig = if config_json.trim().is_empty() {
                VecEnvConfig::default()
            } else {
                mpg_envs::json::from_object_str(config_json).map_err(|e| {
                    mpg_envs::EnvError::InvalidOptions(format!("vector env config: {e}"))
                })?
            };
            let v = VecEnv::new(id, &options, num_envs, config)?;
            let spec = v.spec();
            Ok(PyVecEnv {
                num_envs,
                obs_dim: spec.obs_dim(),
                act_dim: spec.act_dim(),
                info_dim: spec.info_keys.len(),
                inner: Mutex::new(v),
            })
        })?)
    }

    /// The spec shared by every env, as JSON.
    #[getter]
    fn spec_json(&self) -> PyResult<String> {
        Ok(guard(|| {
            serde_json::to_string(self.lock()?.spec())
                .map_err(|e| Error::InvalidValue(format!("spec is not serialisable: {e}")))
        })?)
    }

    /// Worker threads of the pool.
    #[getter]
    fn num_threads(&self) -> PyResult<usize> {
        Ok(guard(|| Ok(self.lock()?.num_threads()))?)
    }

    /// Reset every env (env `i` seeded with `seed + i`, or continuing its stream).
    /// Returns the outputs dict (see `step`).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(&self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
        let o = py.detach(|| {
            guard(|| {
                let mut v = self.lock()?;
                v.reset(seed)?;
                Ok(Self::outputs(&v))
            })
        })?;
        self.to_dict(py, o)
    }

    /// Reset the envs where `mask` (bool, `(num_envs,)`) is true.
    #[pyo3(signature = (mask, seed=None))]
    fn reset_masked<'py>(
        &self,
        py: Python<'py>,
        mask: Vec<bool>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let o = py.detach(|| {
            guard(|| {
                let mut v = self.lock()?;
                v.reset_masked(&mask, seed)?;
                Ok(Self::outputs(&v))
            })
        })?;
        self.to_dict(py, o)
    }

    /// Step every env with its row of `actions` (float32, `(num_envs, act_dim)`), the GIL
    /// released. Returns a dict of fresh arrays: `obs`, `rewards` (float64), `terminated`,
    /// `truncated`, `success`, `info` (`(num_envs, len(info_keys))`), `final_obs`,
    /// `final_info`, `has_final` (SAME_STEP) and `was_reset` (NEXT_STEP).
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let actions = take("actions", &actions, &[self.num_envs, self.act_dim])?;
        let o = py.detach(|| {
            guard(|| {
                let mut v = self.lock()?;
                v.step(&actions)?;
                Ok(Self::outputs(&v))
            })
        })?;
        self.to_dict(py, o)
    }
}
