//! Block Stacking unit tests that are cheap in debug builds; the physics-heavy ones are in
//! `envs/tests/stacking_release.rs`.

use super::*;
use crate::Space;

fn target_env() -> crate::TaskEnv<BlockStacking> {
    make_task_env(IDS[20], TARGET, &EnvOptions::default()).unwrap()
}

#[test]
fn every_id_is_registered_with_a_valid_spec() {
    let ids = crate::registry::ids();
    for (i, id) in IDS.iter().enumerate() {
        assert!(ids.contains(id), "{id}");
        let env = crate::make(id, &EnvOptions::default()).unwrap();
        let s = env.spec();
        assert_eq!(s.family, Family::BlockStacking);
        assert_eq!((s.obs_dim(), s.act_dim(), s.horizon), (43, 3, 500));
        assert_eq!(s.info_keys, ["grasp_success", "obj_to_target"]);
        assert_eq!(pair_for_id(id).map(|p| p.name()), Some(s.task.clone()));
        if i < 20 {
            assert_eq!(s.id, Pair::all()[i].id());
        }
        let Space::Box { low, high } = &s.observation_space else {
            panic!("box expected");
        };
        assert!(
            low.iter()
                .zip(high)
                .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
        );
    }
    assert_eq!(pair_for_id("MPG-BlockStacking-v0"), Some(TARGET));
    assert_eq!(
        crate::registry::lookup("MPG-BlockStacking").unwrap().id,
        IDS[20]
    );
    assert!(pair_for_id("MPG-DoorLock-v0").is_none());
}

#[test]
fn the_start_state_is_laid_out_as_documented() {
    let mut env = target_env();
    let mut obs = vec![0.0; OBS_DIM];
    for seed in 0..5 {
        env.reset(Some(seed), &mut obs).unwrap();
        assert_eq!(obs[1], 0.0);
        assert!((obs[2] - 0.3).abs() < 1e-6 && obs[0].abs() <= 0.4);
        assert_eq!(&obs[3..6], &[0.0; 3]);
        assert!(
            (obs[7] - crate::sim::FINGER_OPEN).abs() < 1e-3,
            "{}",
            obs[7]
        );
        for i in 0..5 {
            let p = &obs[8 + 3 * i..11 + 3 * i];
            assert!((p[2] - blocks::HALF).abs() < 1e-4 && p[1] == 0.0, "{p:?}");
            assert_eq!(&obs[23 + 4 * i..27 + 4 * i], &[1.0, 0.0, 0.0, 0.0]);
        }
        let ep = env.task().episode().unwrap();
        assert!(!ep.evaluate(TARGET).success);
    }
    let mut info = [0.0; 2];
    env.info(&mut info).unwrap();
    assert_eq!(info[0], 0.0);
    assert!(info[1] > 0.1);
}

#[test]
fn the_hand_moves_in_the_plane() {
    let mut env = target_env();
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(Some(1), &mut obs).unwrap();
    let x0 = obs[0];
    let dir = if x0 > 0.0 { -1.0 } else { 1.0 };
    env.step(&[dir, 0.5, 1.0], &mut obs).unwrap();
    assert!((obs[0] - x0 - 0.01 * dir).abs() < 1e-5, "{}", obs[0]);
    assert!((obs[2] - 0.305).abs() < 1e-5 && obs[1] == 0.0);
    assert!((obs[3] - 0.8 * dir).abs() < 1e-3 && (obs[5] - 0.4).abs() < 1e-3);
}

#[test]
fn bad_input_is_rejected() {
    let mut env = crate::make(IDS[0], &EnvOptions::default()).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    assert!(env.step(&[0.0; 3], &mut obs).is_err(), "step before reset");
    assert!(env.reset(Some(0), &mut [0.0; 42]).is_err());
    env.reset(Some(0), &mut obs).unwrap();
    assert!(env.step(&[0.0; 4], &mut obs).is_err());
    assert!(env.step(&[0.0, f32::NAN, 0.0], &mut obs).is_err());
    assert!(env.step(&[f32::INFINITY, 0.0, 0.0], &mut obs).is_err());
    let mut expert = env.expert().unwrap();
    let mut a = [0.0; 3];
    assert!(expert.act(&obs[..40], &mut a).is_err());
    assert!(expert.act(&obs, &mut [0.0; 2]).is_err());
    let mut nan = obs.clone();
    nan[9] = f32::NAN;
    assert!(expert.act(&nan, &mut a).is_err());
    assert!(env.step(&[5.0, -7.0, 3.0], &mut obs).is_ok());
    for bad in [
        r#"{"observe_goal": true}"#,
        r#"{"success_radius": 2.0}"#,
        r#"{"factors": {}}"#,
    ] {
        let e = crate::make_json(IDS[3], bad).err().unwrap();
        assert!(e.to_string().contains("does not apply"), "{bad}: {e}");
    }
}

#[test]
fn terminates_on_success_only_when_asked() {
    let o = EnvOptions {
        terminate_on_success: true,
        ..EnvOptions::default()
    };
    let env = make(IDS[5], Pair::all()[5], &o).unwrap();
    assert!(env.spec().options.terminate_on_success);
    assert!(!target_env().spec().options.terminate_on_success);
}

#[test]
fn renders_the_blocks_in_their_colours() {
    let mut env = target_env();
    let (w, h) = (96u32, 64u32);
    let mut img = vec![0u8; (w * h * 3) as usize];
    assert!(
        env.render_rgb(w, h, &mut img).is_err(),
        "render before reset"
    );
    let mut obs = vec![0.0; OBS_DIM];
    env.reset(Some(0), &mut obs).unwrap();
    env.render_rgb(w, h, &mut img).unwrap();
    // Each block's hue shows: a pixel whose channels are ordered as the colour's are.
    let px: Vec<[u8; 3]> = img.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let purple = px.iter().any(|p| p[2] > 100 && p[0] > 60 && p[1] < 40);
    let blue = px
        .iter()
        .any(|p| p[2] > 120 && p[0] < 40 && p[1] > 40 && p[1] < 90);
    let green = px.iter().any(|p| p[1] > 100 && p[0] < 40 && p[2] < 70);
    let black = px.iter().any(|p| p.iter().all(|&v| v < 20));
    assert!(
        purple && blue && green && black,
        "{purple} {blue} {green} {black}"
    );
    assert!(env.render_rgb(w, h, &mut img[3..]).is_err());
}
