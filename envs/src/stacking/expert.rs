//! The scripted expert: over the top block, down, grasp, lift, carry over the bottom block,
//! down, release, retreat.
//!
//! Closed loop on the observation, as SPiRL's `ClosedLoopBlockStackDemoPolicy`, and
//! memoryless: each action is a function of the current observation alone (plus the
//! episode's sub-goal noise), so a clone never sees one state answered two ways. The grasp
//! is judged from the finger reading (the fingers stop at a block's faces) rather than a
//! squeeze counter, the release from the block resting on its place rather than a latch.
//! Horizontal and vertical motion blend smoothly: the hand descends in a funnel as it
//! closes in on the block (or the place), and lifts before it travels when low, so the
//! movement changes gradually with the state; only the grip switches, on tolerances of
//! 6–8 mm, looser than the 2.5 mm the expert before it descended on.
//! The sub-goals carry noise drawn per episode (travel heights, where over the bottom block
//! it lets go) and every movement gets a little Gaussian noise, so demos differ beyond the
//! start state.

use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use rapier3d::math::Vector;

use super::blocks::{HALF, Pair};
use super::env::{OBS_DIM, OPEN_FINGER};
use crate::env::{Policy, Rng};
use crate::error::{EnvError, Result};
use crate::sim::{ACTION_SCALE, PALM_HALF};

/// Standard deviation of the Gaussian noise on the movement actions.
pub const EXPERT_NOISE: f32 = 0.02;
/// The hand stops this far above a block's top face when grasping it: the palm must not
/// touch the block, so the finger pads hold its upper part.
const GRASP_CLEARANCE: f32 = 0.004;
/// When placing, the carried block is let go this far above its resting height.
const DROP_GAP: f32 = 0.003;
/// Closed on a block the fingers stop at its faces (a reading of about `HALF` plus a
/// finger's half width, 0.048); below this reading the grip has settled and the lift begins.
const SETTLED: f32 = 0.0495;
/// The last centimetres of a descent onto a block (the fingertips pass its top face in
/// them), taken at [`SLOW_SPEED`] at most.
const SLOW_ZONE: f32 = 0.05;
/// Action magnitude of the slow part of a descent.
const SLOW_SPEED: f32 = 0.4;
/// Horizontal gain: moves slow down linearly over the last 1 / (100 × this) metres, since
/// a held block sways with the fingers when the hand stops short.
const BRAKE: f32 = 0.25;
/// Vertical gain toward the funnel's height.
const LIFT: f32 = 0.5;
/// Width of the fetch funnel: the hand starts down when this close to the block (beyond
/// a 2 mm core), and is at grasp height over its centre. The fingers clear a block's
/// sides by 12 mm when centred, so the funnel is narrow.
const FETCH_FUNNEL: f32 = 0.03;
/// Width of the place funnel (beyond a 4 mm core): the carried block starts down when
/// this close to its place, still above the bottom block's top face while they overlap.
const PLACE_FUNNEL: f32 = 0.07;
/// The grasp closes when the hand is this close to grasp height and to the block's centre
/// horizontally (a grasp 1 cm off either way still lifts the block; see RESULTS).
const GRASP_TOL: f32 = 0.008;
/// The release opens when the carried block is this close to its place horizontally and
/// within [`RELEASE_TOL_Z`] above its resting height.
const RELEASE_TOL_X: f32 = 0.006;
/// See [`RELEASE_TOL_X`].
const RELEASE_TOL_Z: f32 = 0.008;
/// Hand height of the retreat (the success test wants the hand 0.2 over the top block).
const RETREAT_Z: f32 = 0.4;

/// The Block Stacking expert for one pair.
pub struct StackingExpert {
    pair: Pair,
    noise: f32,
    rng: Rng,
    goals: SubGoals,
}

/// One episode's noisy sub-goals.
#[derive(Debug, Clone, Copy)]
struct SubGoals {
    travel_empty: f32,
    travel_carry: f32,
    place_dx: f32,
}

impl SubGoals {
    fn draw(rng: &mut Rng) -> SubGoals {
        SubGoals {
            travel_empty: rng.random_range(0.17..0.22),
            travel_carry: rng.random_range(0.2..0.25),
            place_dx: rng.random_range(-0.004..0.004),
        }
    }
}

fn v3(o: &[f32], i: usize) -> Vector {
    Vector::new(o[i], o[i + 1], o[i + 2])
}

/// 0 below 0, 1 above 1, a cubic with zero slope at both ends between: the blend of the
/// funnels, so the movement has no step in it.
fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A hand displacement as an action component, within the action bounds.
fn toward(d: f32) -> f32 {
    (d / ACTION_SCALE).clamp(-1.0, 1.0)
}

impl StackingExpert {
    /// The expert for `pair` with the default noise.
    pub fn new(pair: Pair) -> Self {
        Self::with_noise(pair, EXPERT_NOISE)
    }

    /// The expert with movement noise of standard deviation `noise` (0 for none; the
    /// per-episode sub-goal noise stays).
    pub fn with_noise(pair: Pair, noise: f32) -> Self {
        let mut rng = Rng::seed_from_u64(0);
        let goals = SubGoals::draw(&mut rng);
        StackingExpert {
            pair,
            noise,
            rng,
            goals,
        }
    }

    /// The action (dx, dz, grip) for an observation already checked.
    fn command(&self, obs: &[f32]) -> [f32; 3] {
        const OPEN: f32 = -1.0;
        const CLOSE: f32 = 1.0;
        let g = self.goals;
        let hand = v3(obs, 0);
        let finger = obs[7];
        let top = v3(obs, 8 + 3 * self.pair.top.index());
        let bottom = v3(obs, 8 + 3 * self.pair.bottom.index());
        // Where the hand holds a block: the palm just above its top face.
        let hold_dz = HALF + PALM_HALF.z + GRASP_CLEARANCE;
        let holding = finger < OPEN_FINGER - 0.0015
            && (top.x - hand.x).abs() < 0.015
            && (top.z + hold_dz - hand.z).abs() < 0.015;
        if holding {
            // Carrying: over the bottom block, down, let go.
            let place_x = bottom.x + g.place_dx;
            let rest_z = bottom.z + 2.0 * HALF + DROP_GAP;
            let ex = place_x - top.x;
            if ex.abs() < RELEASE_TOL_X && top.z - rest_z < RELEASE_TOL_Z {
                return [0.0, 0.0, OPEN];
            }
            if finger > SETTLED {
                return [0.0, 0.0, CLOSE];
            }
            let s = smoothstep((ex.abs() - 0.004) / PLACE_FUNNEL);
            let h = rest_z + hold_dz + (g.travel_carry - hold_dz - rest_z).max(0.0) * s;
            // Lift before travelling: a block lifted sideways off the table sweeps into its
            // neighbours, so horizontal speed grows with the height gained (full within
            // the funnel, where the blocks below are the bottom one).
            let gate = smoothstep((hand.z - (hold_dz + 2.0 * HALF)) / 0.07).max(1.0 - s);
            let dz = h - hand.z;
            let az = toward(LIFT * dz);
            let az = if dz < 0.0 {
                az.max(-SLOW_SPEED - 0.6 * s)
            } else {
                az
            };
            return [toward(ex * BRAKE) * gate, az, CLOSE];
        }
        if super::blocks::stacked_on(top, bottom) {
            // Placed: open fully, then straight up.
            if finger > OPEN_FINGER {
                return [0.0, toward(RETREAT_Z - hand.z), OPEN];
            }
            return [0.0, 0.0, OPEN];
        }
        // Fetching: over the top block, down with open fingers, close.
        let gz = top.z + hold_dz;
        if finger < OPEN_FINGER - 0.004 && hand.z - gz > 0.012 {
            // Closed away from the block (a missed or lost grasp): open, rising.
            return [0.0, toward(g.travel_empty - hand.z).max(0.0), OPEN];
        }
        let ex = top.x - hand.x;
        if ex.abs() < GRASP_TOL && hand.z - gz < GRASP_TOL {
            return [toward(ex * BRAKE), toward(LIFT * (gz - hand.z)), CLOSE];
        }
        let s = smoothstep((ex.abs() - 0.002) / FETCH_FUNNEL);
        let mut h = gz + (g.travel_empty - gz).max(0.0) * s;
        if finger < OPEN_FINGER {
            // Not open yet: stay high enough that the fingers cannot land on the block.
            h = h.max(gz + SLOW_ZONE);
        }
        let gate = smoothstep((hand.z - (gz + 0.03)) / 0.05).max(1.0 - s);
        let dz = h - hand.z;
        let az = toward(LIFT * dz);
        // Rapier's speculative contacts push on a corner the fingers only pass close to
        // when they sweep past it fast.
        let az = if dz < 0.0 && hand.z - gz < SLOW_ZONE {
            az.max(-SLOW_SPEED)
        } else {
            az
        };
        [toward(ex * BRAKE) * gate, az, OPEN]
    }
}

impl Policy for StackingExpert {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
        self.goals = SubGoals::draw(&mut self.rng);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != OBS_DIM {
            return Err(EnvError::Shape {
                what: "observation",
                expected: OBS_DIM,
                got: obs.len(),
            });
        }
        if action.len() != 3 {
            return Err(EnvError::Shape {
                what: "action buffer",
                expected: 3,
                got: action.len(),
            });
        }
        if obs.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::InvalidValue(
                "observation holds a NaN or infinity".into(),
            ));
        }
        let a = self.command(obs);
        let normal = Normal::new(0.0f32, self.noise.max(0.0))
            .map_err(|e| EnvError::InvalidValue(e.to_string()))?;
        action[0] = (a[0] + normal.sample(&mut self.rng)).clamp(-1.0, 1.0);
        action[1] = (a[1] + normal.sample(&mut self.rng)).clamp(-1.0, 1.0);
        action[2] = a[2];
        Ok(())
    }
}
