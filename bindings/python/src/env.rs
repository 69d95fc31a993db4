//! One environment and one expert policy, as Python objects of `mpg._mpg`.
//!
//! These are the raw, gymnasium-free layer: flat `float32` arrays in, fresh arrays out. The
//! gymnasium semantics (spaces, seeding through `np_random`, info dicts) live in `mpg/envs.py`,
//! where they can be read next to the gymnasium docs they follow.

use std::sync::Mutex;

use mpg_envs::{Env, Policy, Space};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::{Error, Result, guard};

/// Copy an array from Python into an owned vector after checking its shape, so the core never
/// reads memory that another Python thread may write while the GIL is released.
pub(crate) fn take(
    what: &'static str,
    a: &PyReadonlyArrayDyn<'_, f32>,
    expected: &[usize],
) -> Result<Vec<f32>> {
    if a.shape() != expected {
        return Err(Error::Shape {
            what,
            expected: expected.to_vec(),
            got: a.shape().to_vec(),
        });
    }
    Ok(a.as_array().iter().copied().collect())
}

/// The shape of one action as numpy sees it: `(act_dim,)` for a box, `(1,)` for a discrete
/// index (the Python layer turns an `int` into that).
pub(crate) fn action_shape(space: &Space) -> Vec<usize> {
    vec![space.flat_dim()]
}

fn lock<T: ?Sized>(m: &Mutex<Box<T>>) -> Result<std::sync::MutexGuard<'_, Box<T>>> {
    m.lock().map_err(|_| Error::Poisoned)
}

/// A single environment (`mpg_envs::Env`).
///
/// The env sits behind a mutex: pyo3 classes must be `Sync`, and the GIL is released while
/// the env steps, so two Python threads could otherwise step it at once.
#[pyclass(name = "Env", module = "mpg._mpg", frozen)]
pub(crate) struct PyEnv {
    env: Mutex<Box<dyn Env>>,
    spec_json: String,
    obs_dim: usize,
    act_shape: Vec<usize>,
    info_dim: usize,
}

#[pymethods]
impl PyEnv {
    /// Build env `id` with options as a JSON object (`""` for the defaults).
    #[new]
    fn new(id: &str, options_json: &str) -> PyResult<Self> {
        Ok(guard(|| {
            let env = mpg_envs::make_json(id, options_json)?;
            let spec = env.spec();
            let spec_json = serde_json::to_string(spec)
                .map_err(|e| Error::InvalidValue(format!("spec is not serialisable: {e}")))?;
            Ok(PyEnv {
                obs_dim: spec.obs_dim(),
                act_shape: action_shape(&spec.action_space),
                info_dim: spec.info_keys.len(),
                spec_json,
                env: Mutex::new(env),
            })
        })?)
    }

    /// The env's `EnvSpec` as JSON.
    #[getter]
    fn spec_json(&self) -> &str {
        &self.spec_json
    }

    /// Start an episode: `seed` restarts the env's random stream, `None` continues it.
    /// Returns the first observation.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let obs = py.detach(|| {
            guard(|| {
                let mut obs = vec![0.0; self.obs_dim];
                lock(&self.env)?.reset(seed, &mut obs)?;
                Ok(obs)
            })
        })?;
        Ok(PyArray1::from_vec(py, obs))
    }

    /// Apply `action` (a float32 array of the action shape). Returns
    /// `(obs, reward, terminated, truncated, success)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, bool)> {
        let action = take("action", &action, &self.act_shape)?;
        let (obs, out) = py.detach(|| {
            guard(|| {
                let mut obs = vec![0.0; self.obs_dim];
                let out = lock(&self.env)?.step(&action, &mut obs)?;
                Ok((obs, out))
            })
        })?;
        Ok((
            PyArray1::from_vec(py, obs),
            f64::from(out.reward),
            out.terminated,
            out.truncated,
            out.success,
        ))
    }

    /// The extra info values of the last reset or step, in the order of the spec's `info_keys`.
    fn info(&self) -> PyResult<Vec<f64>> {
        Ok(guard(|| {
            let mut out = vec![0.0; self.info_dim];
            lock(&self.env)?.info(&mut out)?;
            Ok(out.into_iter().map(f64::from).collect())
        })?)
    }

    /// Draw the current state as a `(height, width, 3)` uint8 array.
    fn render<'py>(
        &self,
        py: Python<'py>,
        width: u32,
        height: u32,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let rgb = py.detach(|| {
            guard(|| {
                let n = (width as usize)
                    .checked_mul(height as usize)
                    .and_then(|n| n.checked_mul(3))
                    .ok_or_else(|| Error::InvalidValue("render size overflows".into()))?;
                // The core rejects sizes over 4096x4096 before touching the buffer, so this
                // allocation is bounded by what it then accepts.
                let mut rgb = vec![0u8; n.min(4096 * 4096 * 3)];
                lock(&self.env)?.render_rgb(width, height, &mut rgb)?;
                Ok(rgb)
            })
        })?;
        let arr = PyArray1::from_vec(py, rgb);
        arr.reshape([height as usize, width as usize, 3])
    }

    /// A fresh instance of the task's scripted expert.
    fn expert(&self) -> PyResult<PyPolicy> {
        Ok(guard(|| {
            let policy = lock(&self.env)?.expert()?;
            Ok(PyPolicy {
                policy: Mutex::new(policy),
                obs_dim: self.obs_dim,
                act_dim: self.act_shape[0],
            })
        })?)
    }
}

/// A policy from the core (the scripted experts).
#[pyclass(name = "Policy", module = "mpg._mpg", frozen)]
pub(crate) struct PyPolicy {
    policy: Mutex<Box<dyn Policy>>,
    obs_dim: usize,
    act_dim: usize,
}

#[pymethods]
impl PyPolicy {
    /// Start of an episode; reseeds the policy's noise.
    fn reset(&self, seed: u64) -> PyResult<()> {
        Ok(guard(|| {
            lock(&self.policy)?.reset(seed);
            Ok(())
        })?)
    }

    /// The action for `obs` as a flat float32 array.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let obs = take("observation", &obs, &[self.obs_dim])?;
        let action = py.detach(|| {
            guard(|| {
                let mut action = vec![0.0; self.act_dim];
                lock(&self.policy)?.act(&obs, &mut action)?;
                Ok(action)
            })
        })?;
        Ok(PyArray1::from_vec(py, action))
    }
}
