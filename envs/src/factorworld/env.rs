//! The FactorWorld env: one task's factors and the current episode's scene, stepped as a
//! [`Task`], with its spec.

use std::sync::Arc;

use rapier3d::math::Vector;

use super::experts::{self, FactorWorldExpert};
use super::factors::{self, Factors, Placed};
use super::kind::TaskKind;
use super::obs::{INFO_KEYS, bounds, obs_bounds};
use super::parts::{CAMERA, TABLE_DEFAULT, table};
use super::task::{Evaluation, Fixture};
use crate::Env;
use crate::env::{Policy, Rng, Task, TaskEnv};
use crate::error::{EnvError, Result};
use crate::options::EnvOptions;
use crate::sim::{self, Scene};
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

/// Default horizon (Meta-World's `max_path_length`).
pub const HORIZON: u32 = 500;

/// One FactorWorld task: the fixture, the factors, and the current episode's world.
pub struct FactorWorld {
    kind: TaskKind,
    factors: Factors,
    observe_goal: bool,
    episode: Option<Episode>,
}

struct Episode {
    kind: TaskKind,
    scene: Scene,
    fixture: Fixture,
    distractors: Vec<Placed>,
    prev: [f32; 18],
    last: Evaluation,
}

impl FactorWorld {
    /// The task `kind` with `options` (validated).
    pub fn new(kind: TaskKind, options: &EnvOptions) -> Result<Self> {
        Ok(FactorWorld {
            kind,
            factors: Factors::resolve(kind, options.factors.as_ref())?,
            observe_goal: options.observe_goal.unwrap_or(false),
            episode: None,
        })
    }

    /// Which task.
    pub fn kind(&self) -> TaskKind {
        self.kind
    }

    /// The resolved factor settings.
    pub fn factors(&self) -> &Factors {
        &self.factors
    }

    /// The current world (after the first reset).
    pub fn scene(&self) -> Option<&Scene> {
        self.episode.as_ref().map(|e| &e.scene)
    }

    /// The current fixture (after the first reset).
    pub fn fixture(&self) -> Option<&Fixture> {
        self.episode.as_ref().map(|e| &e.fixture)
    }

    /// Bodies and prototypes of the current distractors.
    pub fn distractors(&self) -> &[Placed] {
        self.episode.as_ref().map_or(&[], |e| &e.distractors)
    }

    fn build(&self, rng: &mut Rng) -> Episode {
        let delta = if self.factors.table_pos {
            factors::uniform_in(rng, factors::TABLE_RANGE)
        } else {
            Vector::ZERO
        };
        let table_pos = TABLE_DEFAULT + delta;
        let (lo, hi) = self.kind.hand_bounds();
        let (lo, hi) = (lo + delta, hi + delta);
        let default_hand = self.kind.hand_init() + delta;
        let obj = factors::sample_object(self.kind, &self.factors, rng);
        let mut hand = default_hand;
        if self.factors.arm_pos {
            // Probe the fixture once with the hand at its default, then test shifted copies of
            // the gripper's box against the fixture's colliders.
            let mut probe = Scene::new(table(table_pos), lo, hi, default_hand);
            self.kind.build_with(&mut probe, delta, &obj);
            for _ in 0..50 {
                let h = (default_hand + factors::uniform_in(rng, factors::ARM_RANGE)).clamp(lo, hi);
                if gripper_clear_at(&probe, h - default_hand)
                    && self.kind.task().hand_start_ok(h, delta)
                {
                    hand = h;
                    break;
                }
            }
        }
        let mut scene = Scene::new(table(table_pos), lo, hi, hand);
        let fixture = self.kind.build_with(&mut scene, delta, &obj);
        let keepout: &[_] = match self.factors.placement {
            crate::Placement::Clear => &fixture.keepout,
            crate::Placement::Table => &[],
        };
        let distractors = factors::place_distractors(
            &mut scene,
            keepout,
            self.factors.distractors,
            self.factors.split,
            rng,
        );
        Episode {
            kind: self.kind,
            scene,
            fixture,
            distractors,
            prev: [0.0; 18],
            last: Evaluation::default(),
        }
    }
}

/// Whether the gripper of `probe`, moved by `shift`, keeps 2 cm from every fixture collider.
fn gripper_clear_at(probe: &Scene, shift: Vector) -> bool {
    let (g0, g1) = probe.gripper_aabb();
    let g = (
        g0 + shift - Vector::splat(0.02),
        g1 + shift + Vector::splat(0.02),
    );
    probe
        .world
        .colliders
        .iter()
        .filter(|(h, c)| {
            let a = c.compute_aabb();
            !probe.gripper.colliders.contains(h) && a.maxs.x - a.mins.x < 1.0
        })
        .all(|(_, c)| {
            let a = c.compute_aabb();
            !(g.0.x < a.maxs.x
                && a.mins.x < g.1.x
                && g.0.y < a.maxs.y
                && a.mins.y < g.1.y
                && g.0.z < a.maxs.z
                && a.mins.z < g.1.z)
        })
}

impl Episode {
    fn write_obs(&mut self, observe_goal: bool, obs: &mut [f32]) {
        let s = &self.scene;
        let mut cur = [0.0f32; 18];
        cur[0..3].copy_from_slice(&s.hand().to_array());
        cur[3] = s.opening();
        let (p, q) = self.kind.reference(&self.fixture, s);
        cur[4..7].copy_from_slice(&p.to_array());
        cur[7..11].copy_from_slice(&q);
        if let Some((p2, q2)) = self.kind.second_reference(&self.fixture, s) {
            cur[11..14].copy_from_slice(&p2.to_array());
            cur[14..18].copy_from_slice(&q2);
        }
        obs[0..18].copy_from_slice(&cur);
        obs[18..36].copy_from_slice(&self.prev);
        if observe_goal {
            obs[36..39].copy_from_slice(&self.fixture.goal.to_array());
        } else {
            obs[36..39].fill(0.0);
        }
        obs[39..42].copy_from_slice(&s.table_pos.to_array());
        self.prev = cur;
        let (lo, hi) = bounds();
        for ((x, l), h) in obs.iter_mut().zip(lo).zip(hi) {
            *x = if x.is_finite() { x.clamp(*l, *h) } else { 0.0 };
        }
    }
}

impl Task for FactorWorld {
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // The scene settles under rapier at reset; see `step` for the mode.
        let mut ep = crate::fp::flush_subnormals(|| self.build(rng));
        ep.last = ep.kind.evaluate(&ep.fixture, &ep.scene);
        // At reset the previous frame is a copy of the current one (Meta-World).
        ep.write_obs(false, obs);
        let mut first = [0.0f32; 18];
        first.copy_from_slice(&obs[0..18]);
        ep.prev = first;
        ep.write_obs(self.observe_goal, obs);
        self.episode = Some(ep);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let Some(ep) = self.episode.as_mut() else {
            // TaskEnv never steps before a reset.
            obs.fill(0.0);
            return (0.0, false);
        };
        // Resting bodies' damped velocities decay into subnormals, and each operation on
        // one costs a microcode assist on x86: measured, a DoorLock step took less than
        // half the time with them flushed (`crate::fp`). Maze2D and the grid never produce
        // them, and there the mode switch itself would cost more than the step.
        crate::fp::flush_subnormals(|| {
            ep.scene.step_control(action);
            ep.last = ep.kind.evaluate(&ep.fixture, &ep.scene);
        });
        ep.write_obs(self.observe_goal, obs);
        let success = ep.last.success;
        (if success { 1.0 } else { 0.0 }, success)
    }

    fn info(&self, out: &mut [f32]) {
        out.fill(0.0);
        if let Some(ep) = &self.episode {
            let (p, _) = ep.kind.reference(&ep.fixture, &ep.scene);
            out[0] = f32::from(ep.scene.tcp().distance(p) <= 0.05);
            out[1] = f32::from(ep.scene.gripper_touches(ep.fixture.body));
            out[2] = ep.last.obj_to_target;
        }
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        Ok(Box::new(FactorWorldExpert::new(self.kind)))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        let ep = self
            .episode
            .as_ref()
            .ok_or_else(|| EnvError::State("render called before reset".into()))?;
        ep.scene.render(&CAMERA, width, height, out);
        Ok(())
    }
}

fn spec(kind: TaskKind, options: &EnvOptions, factors: &Factors) -> Result<EnvSpec> {
    super::options::check(options)?;
    let (low, high) = obs_bounds();
    let (hlo, hhi) = kind.hand_bounds();
    Ok(EnvSpec {
        id: kind.id().to_string(),
        family: Family::FactorWorld,
        task: kind.name().to_string(),
        observation_space: Space::Box { low, high },
        action_space: Space::uniform_box(4, -1.0, 1.0),
        horizon: options.horizon_or(HORIZON)?,
        info_keys: INFO_KEYS.iter().map(|s| s.to_string()).collect(),
        expert: format!("factorworld-scripted-{}", kind.metaworld_name()),
        renders: true,
        metadata: serde_json::json!({
            "metaworld_task": kind.metaworld_name(),
            "control_hz": 80,
            "physics": {
                "engine": "rapier3d 0.36",
                "pipeline_steps_per_control_step": sim::PIPELINE_STEPS,
                "solver_iterations": sim::SOLVER_ITERATIONS,
                "contact_softness_hz": sim::CONTACT_SOFTNESS_HZ,
                "grip_force_n": sim::GRIP_FORCE,
            },
            "hand_init": kind.hand_init().to_array(),
            "hand_bounds": [hlo.to_array(), hhi.to_array()],
            "table_default": TABLE_DEFAULT.to_array(),
            "observe_goal": options.observe_goal.unwrap_or(false),
            "factors": {
                "arm_pos": factors.arm_pos,
                "table_pos": factors.table_pos,
                "object_pos": factors.object_pos,
                "object_size": factors.object_size,
                "distractors": factors.distractors,
                "distractor_split": factors.split,
                "distractor_placement": factors.placement,
                "arm_range": [factors::ARM_RANGE.0.to_array(), factors::ARM_RANGE.1.to_array()],
                "table_range": [factors::TABLE_RANGE.0.to_array(), factors::TABLE_RANGE.1.to_array()],
            },
            "expert_noise": experts::EXPERT_NOISE,
        }),
        options: options.clone(),
    })
}

/// Make the FactorWorld task `kind` as an [`Env`].
pub fn make(kind: TaskKind, options: &EnvOptions) -> Result<Box<dyn Env>> {
    let task = FactorWorld::new(kind, options)?;
    let spec = Arc::new(spec(kind, options, &task.factors)?);
    Ok(Box::new(TaskEnv::new(spec, task)))
}

/// Make the FactorWorld task `kind` as a concrete [`TaskEnv`] (tests, tools).
pub fn make_task_env(kind: TaskKind, options: &EnvOptions) -> Result<TaskEnv<FactorWorld>> {
    let task = FactorWorld::new(kind, options)?;
    let spec = Arc::new(spec(kind, options, &task.factors)?);
    Ok(TaskEnv::new(spec, task))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factorworld::OBS_DIM;
    use crate::options::FactorOptions;
    use rapier3d::parry::bounding_volume::BoundingVolume;

    fn opts(f: FactorOptions) -> EnvOptions {
        EnvOptions {
            factors: Some(f),
            ..EnvOptions::default()
        }
    }

    fn no_factors() -> FactorOptions {
        FactorOptions {
            arm_pos: false,
            table_pos: false,
            distractors: 0,
            ..FactorOptions::default()
        }
    }

    #[test]
    fn every_target_task_is_registered_with_a_valid_spec() {
        for kind in TaskKind::ALL {
            let env = crate::make(kind.id(), &EnvOptions::default()).unwrap();
            let s = env.spec();
            assert_eq!(s.family, Family::FactorWorld);
            assert_eq!((s.obs_dim(), s.act_dim(), s.horizon), (OBS_DIM, 4, HORIZON));
            assert!(s.info_keys.iter().any(|k| k == "near_object"));
            let Space::Box { low, high } = &s.observation_space else {
                panic!("box expected");
            };
            assert!(
                low.iter()
                    .zip(high)
                    .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
            );
        }
    }

    #[test]
    fn table_factor_moves_fixture_goal_and_hand_bounds_together() {
        let kind = TaskKind::DrawerOpen;
        let mut obs = vec![0.0; OBS_DIM];
        let mut fixed = make_task_env(kind, &opts(no_factors())).unwrap();
        fixed.reset(Some(3), &mut obs).unwrap();
        let moving_opts = opts(FactorOptions {
            table_pos: true,
            ..no_factors()
        });
        let mut moving = make_task_env(kind, &moving_opts).unwrap();
        moving.reset(Some(3), &mut obs).unwrap();
        let (a, b) = (fixed.task(), moving.task());
        let (sa, sb) = (a.scene().unwrap(), b.scene().unwrap());
        let d = sb.table_pos - sa.table_pos;
        assert!(d.length() > 1e-3, "the table did not move");
        let (fa, fb) = (a.fixture().unwrap(), b.fixture().unwrap());
        for diff in [
            fb.origin - fa.origin,
            fb.goal - fa.goal,
            sb.hand_low - sa.hand_low,
            sb.hand_high - sa.hand_high,
            sb.hand() - sa.hand(),
            kind.reference(fb, sb).0 - kind.reference(fa, sa).0,
        ] {
            assert!((diff - d).length() < 1e-5, "{diff:?} vs {d:?}");
        }
        // The table position is in the observation.
        assert!((Vector::new(obs[39], obs[40], obs[41]) - sb.table_pos).length() < 1e-6);
    }

    #[test]
    fn table_placement_lets_distractors_into_the_tasks_way() {
        // How many distractors, over ten resets with eight each, start overlapping the
        // task's keep-out region (where its part moves).
        let in_the_way = |placement: crate::Placement| {
            let o = opts(FactorOptions {
                distractors: 8,
                distractor_placement: placement,
                ..FactorOptions::default()
            });
            let mut env = make_task_env(TaskKind::DoorLock, &o).unwrap();
            let mut obs = vec![0.0; OBS_DIM];
            let mut n = 0;
            for seed in 0..10 {
                env.reset(Some(seed), &mut obs).unwrap();
                let task = env.task();
                let scene = task.scene().unwrap();
                let keepout = &task.fixture().unwrap().keepout;
                for d in task.distractors() {
                    let c = scene.world.bodies[d.body].colliders()[0];
                    let a = scene.world.colliders[c].compute_aabb();
                    let hit = keepout
                        .iter()
                        .any(|(lo, hi)| (0..3).all(|i| a.mins[i] < hi[i] && lo[i] < a.maxs[i]));
                    n += hit as usize;
                }
            }
            n
        };
        assert_eq!(in_the_way(crate::Placement::Clear), 0);
        assert!(in_the_way(crate::Placement::Table) > 0);
    }

    #[test]
    fn distractors_are_present_apart_and_solid() {
        let o = opts(FactorOptions {
            distractors: 4,
            ..FactorOptions::default()
        });
        let mut env = make_task_env(TaskKind::DoorLock, &o).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(Some(11), &mut obs).unwrap();
        let task = env.task();
        let scene = task.scene().unwrap();
        let ds = task.distractors();
        assert_eq!(ds.len(), 4);
        let boxes: Vec<_> = ds
            .iter()
            .map(|d| scene.world.bodies[d.body].colliders()[0])
            .map(|c| scene.world.colliders[c].compute_aabb())
            .collect();
        for (i, a) in boxes.iter().enumerate() {
            for b in &boxes[i + 1..] {
                assert!(!a.intersects(b), "distractors overlap");
            }
        }
        // Train and eval draw from disjoint prototype sets.
        assert!(ds.iter().all(|d| d.prototype < factors::TRAIN_SHAPES));
        let eval = opts(FactorOptions {
            distractors: 4,
            distractor_split: crate::Split::Eval,
            ..FactorOptions::default()
        });
        let mut env2 = make_task_env(TaskKind::DoorLock, &eval).unwrap();
        env2.reset(Some(11), &mut obs).unwrap();
        assert!(
            env2.task()
                .distractors()
                .iter()
                .all(|d| d.prototype >= factors::TRAIN_SHAPES)
        );
        // Put the hand over one and lower it: the fingers push on it.
        let mut scene = Scene::new(
            table(TABLE_DEFAULT),
            Vector::new(-0.5, 0.4, 0.05),
            Vector::new(0.5, 1.0, 0.5),
            Vector::new(0.0, 0.6, 0.12),
        );
        let proto = factors::Prototype::get(0);
        let (c, _, _) = proto.collider(0.5);
        let (body, _) = scene.add_dynamic(
            rapier3d::prelude::RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.6, 0.0)),
            vec![c],
        );
        let mut touched = false;
        for _ in 0..12 {
            scene.step_control(&[0.0, 0.0, -1.0, 1.0]);
            touched |= scene.gripper_touches(body);
        }
        assert!(touched, "the gripper passed through a distractor");
    }

    #[test]
    fn options_that_do_not_apply_are_errors() {
        let bad = opts(FactorOptions {
            object_pos: Some(true),
            ..FactorOptions::default()
        });
        let e = crate::make(TaskKind::PlateSlideBack.id(), &bad)
            .err()
            .unwrap();
        assert!(e.to_string().contains("object_pos"), "{e}");
        let e = crate::make_json(
            TaskKind::DoorOpen.id(),
            r#"{"factors": {"object_size": true}}"#,
        )
        .err()
        .unwrap();
        assert!(e.to_string().contains("object_size"), "{e}");
        assert!(crate::make_json(TaskKind::DoorOpen.id(), r#"{"factors": {"bogus": 1}}"#).is_err());
        // `false` for a factor that cannot apply is fine: it says what is already true.
        assert!(
            crate::make_json(
                TaskKind::DoorOpen.id(),
                r#"{"factors": {"object_pos": false}}"#
            )
            .is_ok()
        );
    }

    #[test]
    fn goal_is_hidden_unless_asked_for() {
        let mut obs = vec![0.0; OBS_DIM];
        let mut env = crate::make(TaskKind::DoorLock.id(), &EnvOptions::default()).unwrap();
        env.reset(Some(0), &mut obs).unwrap();
        assert_eq!(&obs[36..39], &[0.0; 3]);
        assert_eq!(
            &obs[0..18],
            &obs[18..36],
            "previous frame is a copy at reset"
        );
        let o = EnvOptions {
            observe_goal: Some(true),
            ..EnvOptions::default()
        };
        let mut env = make_task_env(TaskKind::DoorLock, &o).unwrap();
        env.reset(Some(0), &mut obs).unwrap();
        let goal = env.task().fixture().unwrap().goal;
        assert!((Vector::new(obs[36], obs[37], obs[38]) - goal).length() < 1e-6);
    }

    #[test]
    fn bad_input_is_rejected() {
        let mut env = crate::make(TaskKind::DrawerOpen.id(), &EnvOptions::default()).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        assert!(env.step(&[0.0; 4], &mut obs).is_err(), "step before reset");
        assert!(env.reset(Some(0), &mut [0.0; 41]).is_err());
        env.reset(Some(0), &mut obs).unwrap();
        assert!(env.step(&[0.0; 3], &mut obs).is_err());
        assert!(env.step(&[0.0, f32::NAN, 0.0, 0.0], &mut obs).is_err());
        assert!(env.step(&[0.0, 0.0, f32::INFINITY, 0.0], &mut obs).is_err());
        assert!(env.step(&[0.0; 4], &mut [0.0; 43]).is_err());
        let mut info = vec![0.0; 2];
        assert!(env.info(&mut info).is_err());
        let mut expert = env.expert().unwrap();
        let mut a = [0.0; 4];
        assert!(expert.act(&obs[..40], &mut a).is_err());
        let mut nan = obs.clone();
        nan[5] = f32::NAN;
        assert!(expert.act(&nan, &mut a).is_err());
        // Out-of-range but finite actions are clipped, as in Meta-World.
        assert!(env.step(&[5.0, -7.0, 3.0, 2.0], &mut obs).is_ok());
    }

    #[test]
    fn renders_the_scene() {
        let mut env = crate::make(TaskKind::ButtonPressWall.id(), &EnvOptions::default()).unwrap();
        let (w, h) = (48u32, 36u32);
        let mut img = vec![0u8; (w * h * 3) as usize];
        assert!(
            env.render_rgb(w, h, &mut img).is_err(),
            "render before reset"
        );
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(Some(0), &mut obs).unwrap();
        env.render_rgb(w, h, &mut img).unwrap();
        let distinct: std::collections::HashSet<&[u8]> = img.chunks(3).collect();
        assert!(
            distinct.len() > 8,
            "a flat image: {} colours",
            distinct.len()
        );
        assert!(env.render_rgb(w, h, &mut img[3..]).is_err());
    }
}
