//! The scripted expert: lift, move over the top block, descend, grasp, lift, carry over the
//! bottom block, descend, release, retreat.
//!
//! Closed loop on the observation, as SPiRL's `ClosedLoopBlockStackDemoPolicy`: each step
//! it reads where the hand, the fingers and the two blocks are and picks its phase from
//! that, so a block that slips or lands off target is picked up again. Its only memory is
//! how many steps the fingers have been squeezing the block (it lifts only once the grip
//! has settled) and a short latch while the fingers open over the target. The sub-goals
//! carry noise drawn per episode (travel heights, where over the bottom block it lets go) and
//! every movement gets a little Gaussian noise, so demos differ beyond the start state.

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
/// Steps the fingers squeeze before the lift.
const SQUEEZE_STEPS: u32 = 8;
/// Steps the fingers open over the target before anything else is decided.
const RELEASE_STEPS: u32 = 10;
/// The last centimetres of a descent (the fingertips pass a block's top face in them), taken at [`SLOW_SPEED`].
const SLOW_ZONE: f32 = 0.05;
/// Action magnitude of the slow part of a descent.
const SLOW_SPEED: f32 = 0.4;
/// Horizontal tolerance over a block before descending onto it.
const FETCH_TOL: f32 = 0.0025;
/// Horizontal tolerance over the bottom block before lowering the carried one.
const PLACE_TOL: f32 = 0.004;
/// Horizontal moves slow down linearly over the last 1 / (100 × this) metres: a held block
/// sways with the fingers when the hand stops short.
const BRAKE: f32 = 0.25;
/// Hand height of the retreat (the success test wants the hand 0.2 over the top block).
const RETREAT_Z: f32 = 0.4;

/// The Block Stacking expert for one pair.
pub struct StackingExpert {
    pair: Pair,
    noise: f32,
    rng: Rng,
    goals: SubGoals,
    squeeze: u32,
    release: u32,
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
            squeeze: 0,
            release: 0,
        }
    }

    /// Move the hand to `target` the way the phases do: up to `travel` first while more
    /// than `tol` away horizontally, then across, then down, slowly over the last few
    /// centimetres. Once below the travel height the tolerance widens (`tol` × 3), so a
    /// small sway on the way down is corrected there rather than by climbing back up.
    fn go(hand: Vector, target: Vector, travel: f32, tol: f32) -> (f32, f32) {
        let dx = target.x - hand.x;
        let tol = if hand.z < travel - 0.01 {
            3.0 * tol
        } else {
            tol
        };
        if dx.abs() > tol {
            if hand.z < travel - 0.02 {
                return (0.0, toward(travel - hand.z));
            }
            return (toward(dx * BRAKE), toward(travel - hand.z));
        }
        let dz = target.z - hand.z;
        let az = toward(dz);
        // Rapier's speculative contacts push on a corner the fingers only pass close to
        // when they sweep past it fast.
        let az = if dz < 0.0 && dz > -SLOW_ZONE {
            az.max(-SLOW_SPEED)
        } else {
            az
        };
        (toward(dx * BRAKE), az)
    }

    /// The action (dx, dz, grip) for an observation already checked.
    fn command(&mut self, obs: &[f32]) -> [f32; 3] {
        const OPEN: f32 = -1.0;
        const CLOSE: f32 = 1.0;
        let g = self.goals;
        let hand = v3(obs, 0);
        let finger = obs[7];
        let top = v3(obs, 8 + 3 * self.pair.top.index());
        let bottom = v3(obs, 8 + 3 * self.pair.bottom.index());
        // Where the hand holds a block: the palm just above its top face.
        let hold_dz = HALF + PALM_HALF.z + GRASP_CLEARANCE;
        if self.release > 0 {
            self.release -= 1;
            return [0.0, 0.0, OPEN];
        }
        let on_block = finger < OPEN_FINGER - 0.0015
            && (top.x - hand.x).abs() < 0.015
            && (top.z + hold_dz - hand.z).abs() < 0.015;
        self.squeeze = if on_block { self.squeeze + 1 } else { 0 };
        if on_block && self.squeeze > SQUEEZE_STEPS {
            // Carrying: bring the block over the bottom one, lower it, let go.
            let place_x = bottom.x + g.place_dx;
            let rest_z = bottom.z + 2.0 * HALF + DROP_GAP;
            let target = Vector::new(hand.x + place_x - top.x, 0.0, hand.z + rest_z - top.z);
            let (ax, az) = Self::go(hand, target, g.travel_carry, PLACE_TOL);
            if (top.x - place_x).abs() < PLACE_TOL && (top.z - rest_z).abs() < 0.0015 {
                self.release = RELEASE_STEPS;
                return [0.0, 0.0, OPEN];
            }
            return [ax, az, CLOSE];
        }
        if on_block {
            // Still squeezing: hold still until the grip settles.
            return [0.0, 0.0, CLOSE];
        }
        if super::blocks::stacked_on(top, bottom) && finger > OPEN_FINGER {
            // Placed: straight up, fingers open.
            return [0.0, toward(RETREAT_Z - hand.z), OPEN];
        }
        // Fetching: over the top block, down with open fingers, close.
        let grasp = Vector::new(top.x, 0.0, top.z + hold_dz);
        let aligned = (hand.x - grasp.x).abs() < 2.0 * FETCH_TOL;
        if aligned && (hand.z - grasp.z).abs() < 0.003 {
            return [toward(grasp.x - hand.x), 0.0, CLOSE];
        }
        if finger < OPEN_FINGER {
            // Closed away from the block (a missed or lost grasp): open before moving on.
            return [0.0, toward(g.travel_empty - hand.z).max(0.0), OPEN];
        }
        let (ax, az) = Self::go(hand, grasp, g.travel_empty, FETCH_TOL);
        [ax, az, OPEN]
    }
}

impl Policy for StackingExpert {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
        self.goals = SubGoals::draw(&mut self.rng);
        self.squeeze = 0;
        self.release = 0;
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
