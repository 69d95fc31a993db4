//! # mpg-py
//!
//! The native half of the `mpg` Python package: the extension module `mpg._mpg`, built by
//! maturin as one abi3 wheel. It is deliberately thin: it converts numpy arrays and JSON
//! options, calls `mpg-envs` and `mpg-reward`, and maps every error to the exception tree of `mpg.errors` in
//! one place (`src/error.rs`). No panic reaches the interpreter.
//!
//! The gymnasium layer (spaces, seeding through `np_random`, info dicts, registration,
//! autoreset infos) is Python, in `python/mpg/`.
//!
//! ```text
//! >>> import gymnasium, mpg
//! >>> env = gymnasium.make("MPG-Maze2D-v0")
//! >>> obs, info = env.reset(seed=0)
//! ```

#![warn(missing_docs)]

mod dataset;
mod env;
mod error;
mod reward;
mod vec_env;

use pyo3::prelude::*;

/// Every registered env id, in the registry's order.
#[pyfunction]
fn ids() -> Vec<&'static str> {
    mpg_envs::ids()
}

/// Every reward method's name, in the order `mpg train --help` lists them (the core's
/// `Method::ALL`): the one list `mpg.reward.METHODS` reads.
#[pyfunction]
fn methods() -> Vec<&'static str> {
    mpg_reward::Method::ALL.iter().map(|m| m.name()).collect()
}

/// The registered id that `id` names (accepts the id without its `-v0` suffix).
#[pyfunction]
fn canonical_id(id: &str) -> PyResult<&'static str> {
    Ok(error::guard(|| Ok(mpg_envs::registry::lookup(id)?.id))?)
}

/// The `EnvSpec` of `id` made with `options_json`, as JSON.
#[pyfunction]
fn spec_json(id: &str, options_json: &str) -> PyResult<String> {
    Ok(error::guard(|| {
        let spec = mpg_envs::make_json(id, options_json)?.spec().clone();
        serde_json::to_string(&spec)
            .map_err(|e| error::Error::InvalidValue(format!("spec is not serialisable: {e}")))
    })?)
}

/// The extension module.
#[pymodule]
fn _mpg(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("CORE_VERSION", mpg_envs::VERSION)?;
    m.add_function(wrap_pyfunction!(ids, m)?)?;
    m.add_function(wrap_pyfunction!(methods, m)?)?;
    m.add_function(wrap_pyfunction!(canonical_id, m)?)?;
    m.add_function(wrap_pyfunction!(spec_json, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::generate, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::save, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::preset_data, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::load, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::preset_json, m)?)?;
    m.add_class::<env::PyEnv>()?;
    m.add_class::<env::PyPolicy>()?;
    m.add_class::<vec_env::PyVecEnv>()?;
    m.add_class::<reward::PyRewardModel>()?;
    Ok(())
}
