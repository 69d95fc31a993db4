//! The observation layout (42 values, see the [`super`] docs) and its bounds.

use super::factors::TABLE_RANGE;
use super::parts::TABLE_DEFAULT;

/// Observation length.
pub const OBS_DIM: usize = 42;
/// Info keys, in order.
pub const INFO_KEYS: [&str; 3] = ["near_object", "grasp_success", "obj_to_target"];

/// The bounds of the observation box.
pub fn obs_bounds() -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![0.0f32; OBS_DIM];
    let mut hi = vec![0.0f32; OBS_DIM];
    let mut set = |i: usize, l: [f32; 3], h: [f32; 3]| {
        lo[i..i + 3].copy_from_slice(&l);
        hi[i..i + 3].copy_from_slice(&h);
    };
    for base in [0, 18] {
        set(base, [-0.6, 0.25, -0.1], [0.6, 1.15, 0.6]);
        set(base + 4, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
        set(base + 11, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
    }
    set(36, [-1.0, -0.5, -1.0], [1.0, 1.6, 1.0]);
    let (tlo, thi) = TABLE_RANGE;
    let t0 = TABLE_DEFAULT + tlo;
    let t1 = TABLE_DEFAULT + thi;
    set(39, t0.to_array(), t1.to_array());
    for base in [0, 18] {
        lo[base + 3] = 0.0;
        hi[base + 3] = 1.0;
        for k in [7, 8, 9, 10, 14, 15, 16, 17] {
            lo[base + k] = -1.0;
            hi[base + k] = 1.0;
        }
    }
    (lo, hi)
}

/// [`obs_bounds`], computed once.
pub(crate) fn bounds() -> &'static (Vec<f32>, Vec<f32>) {
    static B: std::sync::OnceLock<(Vec<f32>, Vec<f32>)> = std::sync::OnceLock::new();
    B.get_or_init(obs_bounds)
}
