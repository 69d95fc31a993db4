//! The grid corners as unit tests use them: four tasks that differ only in the goal, which
//! the observation does not show, so only a demo (or a context from one) tells them apart.

use mpg_envs::EnvOptions;
use mpg_envs::dataset::{Dataset, GenerateConfig, generate};

/// The four corner ids, BottomLeft (the grid's target) first.
pub(crate) const CORNERS: [&str; 4] = [
    "MPG-GridCorners-BottomLeft-v0",
    "MPG-GridCorners-BottomRight-v0",
    "MPG-GridCorners-TopLeft-v0",
    "MPG-GridCorners-TopRight-v0",
];

/// `n` expert demos of `id` under `options`, reset seeds from `seed`.
pub(crate) fn demos_with(id: &str, options: &EnvOptions, n: usize, seed: u64) -> Dataset {
    let cfg = GenerateConfig {
        episodes: n,
        seed,
        ..Default::default()
    };
    generate(id, options, &cfg, &|_| {}).unwrap_or_else(|e| panic!("demos of {id}: {e}"))
}

/// `n` expert demos of `id` with the default options.
pub(crate) fn demos(id: &str, n: usize, seed: u64) -> Dataset {
    demos_with(id, &EnvOptions::default(), n, seed)
}
