//! Scripted phase experts, one per task, written for this physics.
//!
//! Like Meta-World's policies they are stateless functions of the observation: they read the
//! hand (`obs[0:3]`), the task's reference point and orientation (`obs[4:11]`) and the table
//! position (`obs[39:42]`, which fixes where the fixture's goal is, as FactorWorld keeps the
//! fixture at its default place on the table). None reads privileged state. Each phase moves
//! the hand target with `p · (waypoint − hand)`, clipped to the action bounds, and Gaussian
//! noise of σ = 0.002 is added to every action component (FactorWorld's data collection).

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rapier3d::math::{Rotation, Vector};

use super::OBS_DIM;
use super::scene::{FINGER_REACH, TABLE_DEFAULT};
use super::tasks::{
    BAR_HALF, BUTTON_FACE, BUTTON_TRAVEL, DRAWER_HANDLE, DRAWER_TRAVEL, LOCK_PIVOT, LOCK_RADIUS,
    PUCK_RADIUS, TaskKind,
};
use crate::env::{Policy, Rng};
use crate::error::{EnvError, Result};

/// Action noise of FactorWorld's data collection (`1e-3 × 2`).
pub const EXPERT_NOISE: f32 = 0.002;
/// Proportional gain from waypoint error (m) to action.
const GAIN: f32 = 25.0;
/// Half-extent of the closed fingers along y (they hook into handle slots with this).
pub(super) const BLOCK_HALF_Y: f32 = 0.02;
/// Half-extent of the closed fingers along x.
pub(super) const BLOCK_HALF_X: f32 = 0.018;

/// The scripted expert of one FactorWorld task.
pub struct FactorWorldExpert {
    kind: TaskKind,
    noise: f32,
    rng: Rng,
}

impl FactorWorldExpert {
    /// The expert for `kind` with the data-collection noise.
    pub fn new(kind: TaskKind) -> Self {
        Self::with_noise(kind, EXPERT_NOISE)
    }

    /// The expert with Gaussian action noise of standard deviation `noise` (0 for none).
    pub fn with_noise(kind: TaskKind, noise: f32) -> Self {
        FactorWorldExpert {
            kind,
            noise,
            rng: Rng::seed_from_u64(0),
        }
    }
}

/// What one phase asks for: a hand waypoint and the gripper command.
pub(super) struct Command {
    /// The hand waypoint.
    pub(super) to: Vector,
    /// The gripper command, −1 open to +1 closed.
    pub(super) grip: f32,
}

/// What an expert reads from the observation.
pub(super) struct View {
    /// Hand position, `obs[0:3]`.
    pub(super) hand: Vector,
    /// Gripper opening, `obs[3]`.
    pub(super) opening: f32,
    /// The previous step's gripper opening, `obs[21]`.
    pub(super) prev_opening: f32,
    /// The task's reference point, `obs[4:7]`.
    pub(super) obj: Vector,
    /// Its orientation, `obs[7:11]`.
    pub(super) rot: Rotation,
    /// The second object's position, `obs[11:14]` (zero where there is none).
    pub(super) obj2: Vector,
    /// The table factor's offset: where the default fixture has moved.
    pub(super) delta: Vector,
}

fn v3(o: &[f32], i: usize) -> Vector {
    Vector::new(o[i], o[i + 1], o[i + 2])
}

pub(super) fn dist_xy(a: Vector, b: Vector) -> f32 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// Reach `target` from above: rise to `safe_z` if the hand is low and far, travel at that
/// height, then descend. Rising first keeps the fingers out of fixtures the hand starts
/// beside or behind.
pub(super) fn from_above(hand: Vector, target: Vector, safe_z: f32) -> Vector {
    let dxy = dist_xy(hand, target);
    if dxy <= 0.012 {
        target
    } else if hand.z < safe_z - 0.02 {
        if dxy > 0.03 {
            Vector::new(hand.x, hand.y, safe_z)
        } else {
            Vector::new(target.x, target.y, hand.z)
        }
    } else {
        Vector::new(target.x, target.y, safe_z)
    }
}

impl FactorWorldExpert {
    fn command(&self, v: &View) -> Command {
        let h = v.hand;
        let closed = 1.0;
        match self.kind {
            TaskKind::Pool(p) => super::pool::command(p, v),
            TaskKind::DrawerOpen => {
                // Closed fingers hook into the slot behind the handle bar, then pull.
                let base = Vector::new(0.0, 0.9, 0.0) + v.delta;
                let goal_y = base.y + DRAWER_HANDLE.y - DRAWER_TRAVEL;
                let slot = v.obj + Vector::new(0.0, BAR_HALF + 0.006 + BLOCK_HALF_Y, 0.025);
                let in_slot = (h.x - slot.x).abs() < 0.015
                    && (h.y - slot.y).abs() < 0.02
                    && (h.z - slot.z).abs() < 0.012;
                let to = if v.obj.y <= goal_y + 0.004 {
                    h
                } else if in_slot {
                    Vector::new(slot.x, (slot.y - 0.05).max(goal_y + 0.02), slot.z)
                } else {
                    from_above(h, slot, base.z + 0.25)
                };
                Command { to, grip: closed }
            }
            TaskKind::DoorLock => {
                let pivot = Vector::new(0.0, 0.85, 0.15) + v.delta + LOCK_PIVOT;
                let goal_z = pivot.z - LOCK_RADIUS;
                let contact = FINGER_REACH + 0.012;
                let above = v.obj + Vector::new(-0.01, 0.0, contact + 0.008);
                let pressing = dist_xy(h, v.obj) < 0.03 && h.z < v.obj.z + contact + 0.02;
                let to = if v.obj.z <= goal_z + 0.008 {
                    h
                } else if pressing {
                    v.obj + Vector::new(-0.012, 0.0, contact - 0.02)
                } else {
                    from_above(h, above, pivot.z + 0.16)
                };
                Command { to, grip: closed }
            }
            TaskKind::DoorUnlock => {
                let pivot = Vector::new(0.0, 0.85, 0.15) + v.delta + LOCK_PIVOT;
                let goal_x = pivot.x + LOCK_RADIUS;
                // 14 mm in front of the lever's plane, so the palm clears the axle behind it.
                let side = v.obj + Vector::new(-0.012 - BLOCK_HALF_X - 0.015, -0.014, 0.033);
                let pushing = (h.y - side.y).abs() < 0.01
                    && (h.z - side.z).abs() < 0.02
                    && h.x > v.obj.x - 0.07
                    && h.x < v.obj.x;
                let to = if v.obj.x >= goal_x - 0.008 {
                    h
                } else if pushing {
                    side + Vector::new(0.03, 0.0, 0.005)
                } else {
                    from_above(h, side, pivot.z + 0.16)
                };
                Command { to, grip: closed }
            }
            TaskKind::PlateSlideBack => {
                let goal = Vector::new(0.0, 0.6, 0.015) + v.delta;
                let z = v.delta.z + 0.052;
                let behind = Vector::new(v.obj.x, v.obj.y + PUCK_RADIUS + BLOCK_HALF_Y + 0.006, z);
                let dy = h.y - v.obj.y;
                let pushing =
                    (h.x - v.obj.x).abs() < 0.02 && dy > 0.04 && dy < 0.08 && h.z < z + 0.02;
                let to = if dist_xy(v.obj, goal) < 0.015 {
                    h
                } else if pushing {
                    behind + Vector::new(goal.x - v.obj.x, -0.05, 0.0)
                } else {
                    from_above(h, behind, z + 0.12)
                };
                Command { to, grip: closed }
            }
            TaskKind::DoorOpen => {
                // `out` is the door's outward normal (towards the robot when closed).
                let d = Vector::new(0.1, 0.95, 0.15) + v.delta;
                let out = v.rot * Vector::new(0.0, -1.0, 0.0);
                let angle = 2.0 * v.rot.z.atan2(v.rot.w);
                let slot =
                    v.obj - out * (BAR_HALF + 0.006 + BLOCK_HALF_Y) + Vector::new(0.0, 0.0, 0.025);
                let rel = h - slot;
                let in_slot = rel.x.abs() < 0.02 && rel.y.abs() < 0.02 && rel.z.abs() < 0.012;
                let to = if angle <= -1.22 {
                    h
                } else if in_slot {
                    slot + out * 0.05
                } else {
                    from_above(h, slot, d.z + 0.21)
                };
                Command { to, grip: closed }
            }
            TaskKind::LeverPull => Command {
                to: lever_waypoint(v),
                grip: closed,
            },
            TaskKind::ButtonPressWall => button_command(v),
        }
    }
}

/// Button presses (with or without the wall): come in from above, then push the face in +y.
pub(super) fn button_command(v: &View) -> Command {
    let h = v.hand;
    let box_pos = Vector::new(0.0, 0.9, 0.115) + v.delta;
    let goal_y = box_pos.y + BUTTON_FACE.y + BUTTON_TRAVEL;
    let pre = v.obj + Vector::new(0.0, -BLOCK_HALF_Y - 0.012, 0.028);
    let pushing = (h.x - v.obj.x).abs() < 0.015
        && (h.z - pre.z).abs() < 0.015
        && h.y > v.obj.y - 0.06
        && h.y < v.obj.y;
    let to = if v.obj.y >= goal_y - 0.012 {
        h
    } else if pushing {
        Vector::new(v.obj.x, v.obj.y + 0.02, pre.z)
    } else {
        from_above(h, pre, v.delta.z + 0.3)
    };
    Command { to, grip: 1.0 }
}

/// Lever-pull: get under the lever's tip from the front (never through the lever), then push
/// along the tip's direction of travel with the palm until the lever stands up.
fn lever_waypoint(v: &View) -> Vector {
    let h = v.hand;
    let tip = v.obj;
    let pivot_y = Vector::new(0.0, 0.7, 0.0).y + v.delta.y;
    // Direction the tip moves as the lever lifts, and the lift angle.
    let t = v.rot * Vector::Z;
    let arm = v.rot * Vector::new(0.0, -1.0, 0.0);
    let theta = arm.z.atan2(-arm.y);
    // Distance from the palm centre to its face along `t` (palm half-extents y 0.02, z 0.008).
    let support = 0.02 * theta.sin().abs() + 0.008 * theta.cos().abs();
    let ready = tip - t * (0.012 + support + 0.003);
    if h.distance(ready) < 0.025 {
        return if theta > 1.52 { h } else { ready + t * 0.03 };
    }
    let corridor = (h.x - tip.x).abs() < 0.02
        && h.z < tip.z - 0.025
        && h.y > tip.y - 0.09
        && h.y < tip.y + 0.03;
    if corridor {
        return ready - t * 0.012;
    }
    // The hand bounds leave only 0.1 m in front of the tip, so the front lane is narrow.
    if h.y > tip.y - 0.05 {
        let beside = (h.x - tip.x).abs() < 0.11;
        if beside && (h.z > tip.z - 0.07 || h.y > pivot_y + 0.005) {
            let side = if h.x >= tip.x { 1.0 } else { -1.0 };
            return Vector::new(tip.x + side * 0.12, h.y, h.z);
        }
        return Vector::new(h.x, tip.y - 0.07, h.z);
    }
    Vector::new(tip.x, tip.y - 0.07, tip.z - 0.06)
}

impl Policy for FactorWorldExpert {
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::seed_from_u64(seed);
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != OBS_DIM {
            return Err(EnvError::Shape {
                what: "FactorWorld expert observation",
                expected: OBS_DIM,
                got: obs.len(),
            });
        }
        if action.len() != 4 {
            return Err(EnvError::Shape {
                what: "FactorWorld expert action",
                expected: 4,
                got: action.len(),
            });
        }
        if obs.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::InvalidValue(
                "observation holds a non-finite value".into(),
            ));
        }
        let q = Rotation::from_xyzw(obs[8], obs[9], obs[10], obs[7]).normalize();
        let view = View {
            hand: v3(obs, 0),
            opening: obs[3],
            prev_opening: obs[21],
            obj: v3(obs, 4),
            obj2: v3(obs, 11),
            rot: q,
            delta: v3(obs, 39) - TABLE_DEFAULT,
        };
        let c = self.command(&view);
        let d = (c.to - view.hand) * GAIN;
        let raw = [d.x, d.y, d.z, c.grip];
        let normal = Normal::new(0.0f32, self.noise.max(0.0))
            .map_err(|e| EnvError::Expert(e.to_string()))?;
        for (a, r) in action.iter_mut().zip(raw) {
            let n = if self.noise > 0.0 {
                normal.sample(&mut self.rng)
            } else {
                0.0
            };
            *a = (r.clamp(-1.0, 1.0) + n).clamp(-1.0, 1.0);
        }
        Ok(())
    }
}
