//! Datasets as dicts of numpy arrays: generation, saving and validated loading.

use std::path::PathBuf;

use mpg_envs::EnvOptions;
use mpg_envs::dataset::{self, Dataset, GenerateConfig};
use numpy::{Element, PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::error::{Error, Result, guard};

/// The dataset as the dict `mpg.datasets` hands out: D4RL keys, one numpy array each, plus
/// `tasks` (a list of env ids that `task_ids` index).
fn to_dict<'py>(py: Python<'py>, d: Dataset) -> PyResult<Bound<'py, PyDict>> {
    let t = d.rewards.len();
    let out = PyDict::new(py);
    out.set_item("tasks", d.tasks)?;
    out.set_item(
        "observations",
        PyArray1::from_vec(py, d.observations).reshape([t, d.obs_dim])?,
    )?;
    out.set_item(
        "next_observations",
        PyArray1::from_vec(py, d.next_observations).reshape([t, d.obs_dim])?,
    )?;
    out.set_item(
        "actions",
        PyArray1::from_vec(py, d.actions).reshape([t, d.act_dim])?,
    )?;
    out.set_item("rewards", PyArray1::from_vec(py, d.rewards))?;
    out.set_item("terminals", PyArray1::from_vec(py, d.terminals))?;
    out.set_item("timeouts", PyArray1::from_vec(py, d.timeouts))?;
    out.set_item("successes", PyArray1::from_vec(py, d.successes))?;
    out.set_item("task_ids", PyArray1::from_vec(py, d.task_ids))?;
    out.set_item("episode_starts", PyArray1::from_vec(py, d.episode_starts))?;
    out.set_item("episode_lengths", PyArray1::from_vec(py, d.episode_lengths))?;
    out.set_item("episode_seeds", PyArray1::from_vec(py, d.episode_seeds))?;
    Ok(out)
}

/// One array of the dict, flattened, with its shape.
fn array<T: Element + Copy>(d: &Bound<'_, PyDict>, key: &str) -> Result<(Vec<T>, Vec<usize>)> {
    let item = d
        .get_item(key)
        .ok()
        .flatten()
        .ok_or_else(|| Error::InvalidValue(format!("the dataset has no `{key}` array")))?;
    let a: PyReadonlyArrayDyn<'_, T> = item.extract().map_err(|e| {
        Error::InvalidValue(format!(
            "`{key}` must be a numpy array of {}: {e}",
            std::any::type_name::<T>()
        ))
    })?;
    Ok((a.as_array().iter().copied().collect(), a.shape().to_vec()))
}

pub(crate) fn from_dict(d: &Bound<'_, PyDict>) -> Result<Dataset> {
    let tasks: Vec<String> = d
        .get_item("tasks")
        .ok()
        .flatten()
        .ok_or_else(|| Error::InvalidValue("the dataset has no `tasks` list".into()))?
        .extract()
        .map_err(|e| Error::InvalidValue(format!("`tasks` must be a list of str: {e}")))?;
    let (observations, os) = array::<f32>(d, "observations")?;
    let (actions, acts) = array::<f32>(d, "actions")?;
    let dim = |s: &[usize], key: &str| -> Result<usize> {
        match s {
            [_, k] => Ok(*k),
            _ => Err(Error::InvalidValue(format!(
                "`{key}` must be 2-D (steps, dim), got shape {s:?}"
            ))),
        }
    };
    Ok(Dataset {
        tasks,
        obs_dim: dim(&os, "observations")?,
        act_dim: dim(&acts, "actions")?,
        observations,
        next_observations: array(d, "next_observations")?.0,
        actions,
        rewards: array(d, "rewards")?.0,
        terminals: array(d, "terminals")?.0,
        timeouts: array(d, "timeouts")?.0,
        successes: array(d, "successes")?.0,
        task_ids: array(d, "task_ids")?.0,
        episode_starts: array(d, "episode_starts")?.0,
        episode_lengths: array(d, "episode_lengths")?.0,
        episode_seeds: array(d, "episode_seeds")?.0,
    })
}

/// Generate episodes of `id` with the scripted expert (or random actions) in parallel, the
/// GIL released. Options and `GenerateConfig` as JSON objects.
#[pyfunction]
pub(crate) fn generate<'py>(
    py: Python<'py>,
    id: &str,
    options_json: &str,
    config_json: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let d = py.detach(|| {
        guard(|| {
            let options = EnvOptions::from_json(options_json)?;
            let config: GenerateConfig = if config_json.trim().is_empty() {
                GenerateConfig::default()
            } else {
                mpg_envs::json::from_object_str(config_json).map_err(|e| {
                    mpg_envs::EnvError::InvalidOptions(format!("dataset config: {e}"))
                })?
            };
            Ok(dataset::generate(id, &options, &config, &|_| {})?)
        })
    })?;
    to_dict(py, d)
}

/// Save a dataset dict as `STEM.npz` + `STEM.json`; returns the metadata written, as JSON.
#[pyfunction]
pub(crate) fn save(
    data: &Bound<'_, PyDict>,
    stem: PathBuf,
    options_json: &str,
    policy: &str,
    seed: u64,
    only_successful: bool,
) -> PyResult<String> {
    let d = guard(|| from_dict(data))?;
    let py = data.py();
    Ok(py.detach(|| {
        guard(|| {
            let options = EnvOptions::from_json(options_json)?;
            dataset::require_parent_dir(&stem)?;
            let meta = dataset::save(&d, &stem, &options, policy, seed, only_successful)?;
            serde_json::to_string(&meta)
                .map_err(|e| Error::InvalidValue(format!("metadata is not serialisable: {e}")))
        })
    })?)
}

/// Load `STEM.npz` with its `STEM.json`, checking sizes, checksum and every array. Returns
/// `(dict, metadata JSON)`.
#[pyfunction]
pub(crate) fn load(py: Python<'_>, stem: PathBuf) -> PyResult<(Bound<'_, PyDict>, String)> {
    let (d, meta) = py.detach(|| {
        guard(|| {
            let (d, meta) = dataset::load(&stem)?;
            let meta = serde_json::to_string(&meta)
                .map_err(|e| Error::InvalidValue(format!("metadata is not serialisable: {e}")))?;
            Ok((d, meta))
        })
    })?;
    Ok((to_dict(py, d)?, meta))
}

/// The paper's data preset of a family (`maze2d`, `grid`, `factorworld`, ...), as JSON.
#[pyfunction]
pub(crate) fn preset_json(name: &str) -> PyResult<String> {
    Ok(guard(|| {
        let p = dataset::preset(name)?;
        serde_json::to_string(&p)
            .map_err(|e| Error::InvalidValue(format!("preset is not serialisable: {e}")))
    })?)
}

/// The target demos and the multi-task pool of `id` as `mpg train` uses them: the family
/// preset's counts and seeds, loaded from `dir` or generated there first
/// (`mpg_train::run::prepare_data`). Returns `(target, pool)` dicts.
#[pyfunction]
pub(crate) fn preset_data<'py>(
    py: Python<'py>,
    id: &str,
    dir: PathBuf,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    let data =
        py.detach(|| guard(|| Ok(mpg_train::run::prepare_data(&dir, id, &|_, _, _| {})?)))?;
    Ok((to_dict(py, data.target)?, to_dict(py, data.pool)?))
}
