//! `data.target_demos` and `data.pool_tasks`: the selections `mpg study` makes are nested,
//! share the preset's files, and refuse what cannot be honoured.

#![allow(clippy::unwrap_used)]

use mpg_envs::Family;
use mpg_train::run::{DataConfig, RunConfig, prepare_data, prepare_data_with};

const ID: &str = "MPG-GridCorners-BottomLeft-v0";

fn quiet(_: &str, _: usize, _: usize) {}

#[test]
fn fewer_target_demos_are_the_first_of_more() {
    let dir = tempfile::tempdir().unwrap();
    let small = DataConfig {
        target_demos: Some(3),
        pool_tasks: None,
    };
    let large = DataConfig {
        target_demos: Some(7),
        pool_tasks: None,
    };
    let a = prepare_data_with(dir.path(), ID, &small, &quiet).unwrap();
    let b = prepare_data_with(dir.path(), ID, &large, &quiet).unwrap();
    assert_eq!(a.target.num_episodes(), 3);
    assert_eq!(b.target.num_episodes(), 7);
    let n = a.target.num_steps() * a.target.obs_dim;
    assert_eq!(a.target.observations[..], b.target.observations[..n]);
    // Each count has its own file; the pool is the preset's, shared.
    assert_ne!(a.target_stem, b.target_stem);
    assert_eq!(a.pool_stems, b.pool_stems);
    let default = prepare_data(dir.path(), ID, &quiet).unwrap();
    assert_eq!(default.pool.observations, a.pool.observations);
}

#[test]
fn pools_of_t_are_nested_in_the_family_order() {
    let dir = tempfile::tempdir().unwrap();
    let pool = |t| {
        let sel = DataConfig {
            target_demos: None,
            pool_tasks: Some(t),
        };
        prepare_data_with(dir.path(), ID, &sel, &quiet).unwrap()
    };
    let (one, two) = (pool(1), pool(2));
    assert_eq!(one.pool_stems.len(), 1);
    assert_eq!(two.pool_stems.len(), 2);
    assert!(two.pool_stems.contains(&one.pool_stems[0]));
    let order = mpg_envs::dataset::pool_order(Family::GridCorners).unwrap();
    let first: Vec<&String> = order.iter().filter(|p| p.as_str() != ID).take(2).collect();
    for s in &two.pool_stems {
        let name = s.file_name().unwrap().to_str().unwrap();
        assert!(first.iter().any(|p| name.starts_with(p.as_str())), "{name}");
    }
}

#[test]
fn selections_that_cannot_be_honoured_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bad = |json: &str| RunConfig::from_json_over(Family::GridCorners, json).unwrap_err();
    assert!(
        bad(r#"{"data": {"target_demos": 0}}"#)
            .to_string()
            .contains("target_demos")
    );
    assert!(
        bad(r#"{"data": {"pool_tasks": 99}}"#)
            .to_string()
            .contains("pool_tasks")
    );
    assert!(
        bad(r#"{"data": {"demos": 5}}"#)
            .to_string()
            .contains("demos")
    );
    // A file another selection wrote under the same name is not silently reused: here a
    // 3-demo file renamed to where the 4-demo selection looks.
    let three = DataConfig {
        target_demos: Some(3),
        pool_tasks: None,
    };
    let a = prepare_data_with(dir.path(), ID, &three, &quiet).unwrap();
    let (j, z) = mpg_envs::dataset::paths(&a.target_stem);
    for from in [j, z] {
        let name = from
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .replace("target3", "target4");
        std::fs::copy(&from, dir.path().join(name)).unwrap();
    }
    let four = DataConfig {
        target_demos: Some(4),
        pool_tasks: None,
    };
    let e = prepare_data_with(dir.path(), ID, &four, &quiet).unwrap_err();
    assert!(e.to_string().contains("holds 3 episodes"), "{e}");
}
