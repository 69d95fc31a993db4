//! The motions the scripted experts are made of: reaching from above, grasping and carrying
//! a free object, pushing a puck on slides, turning a part about a vertical axis.
//!
//! Each returns a hand waypoint (or a whole [`Command`]); the expert moves the hand target
//! towards it proportionally ([`super::experts`]).

use rapier3d::math::Vector;

use super::parts::PUCK_RADIUS;
use super::task::{Command, View};
use crate::sim::FINGER_DROP;

/// Half-extent of the closed fingers along y (they hook into handle slots with this).
pub const BLOCK_HALF_Y: f32 = 0.02;
/// Half-extent of the closed fingers along x.
pub const BLOCK_HALF_X: f32 = 0.018;

/// The distance between `a` and `b` in the table plane.
pub fn dist_xy(a: Vector, b: Vector) -> f32 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// Reach `target` from above: rise to `safe_z` if the hand is low and far, travel at that
/// height, then descend. Rising first keeps the fingers out of fixtures the hand starts
/// beside or behind.
pub fn from_above(hand: Vector, target: Vector, safe_z: f32) -> Vector {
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

/// Free objects: open fingers down around the object at table height, close, then carry it
/// to `goal` in the grasp (along the table when the goal is on it, else lifting it).
pub(crate) fn grasp_and_slide(v: &View, goal: Vector, max_step: f32) -> Command {
    grasp_and_carry(v, Vector::ZERO, goal, max_step, 0.012, f32::NEG_INFINITY)
}

/// As [`grasp_and_slide`], gripping the object at `grip` from its reference point (a
/// world-frame offset) and steering the reference point to `goal`; the fingers close once
/// the hand is within `centre` (xy) of the grip point, and it travels to the object at
/// least at height `safe` (over fixtures taller than the default 0.15 over the object).
pub(crate) fn grasp_and_carry(
    v: &View,
    grip: Vector,
    goal: Vector,
    max_step: f32,
    centre: f32,
    safe: f32,
) -> Command {
    let h = v.hand;
    let o = v.obj;
    let gp = o + grip;
    // Pads a little under the grip point, but never under the hand's lower bound.
    let z = (gp.z + FINGER_DROP - 0.004).max(v.delta.z + 0.052);
    let at = Vector::new(gp.x, gp.y, z);
    let dxy = (h.x - gp.x).hypot(h.y - gp.y);
    let level = (h.z - z).abs() < 0.012;
    // The two finger servos let a grasped object sit off the palm's centre (rapier-notes.md,
    // "lateral sway"), so a held object is recognised by the fingers' opening instead.
    let lift = goal.z - o.z > 0.03;
    let held = if lift {
        // Lifting before the fingers have finished squeezing lets the object slip, so wait
        // until the opening has settled (against the previous frame's, `obs[21]`).
        (h.z - z).abs() < 0.02
            && dxy < 0.035
            && v.opening < 0.85
            && v.opening > 0.3
            && (v.opening < 0.8 || (v.opening - v.prev_opening).abs() < 0.002)
            && (o.z > v.delta.z + 0.03 || (v.opening - v.prev_opening).abs() < 0.002)
    } else {
        (h.z - z).abs() < 0.02 && dxy < 0.035 && v.opening < 0.85 && v.opening > 0.3
    };
    if held {
        let to = if o.distance(goal) < 0.01 {
            h
        } else {
            // Steer the object (not the hand) onto the goal, at most `max_step` per step.
            let step = goal - o;
            let len = step.length();
            let step = if len > max_step {
                step * (max_step / len)
            } else {
                step
            };
            h + step
        };
        return Command { to, grip: 1.0 };
    }
    if dxy < centre && level {
        // In place: close (the fingers take a few steps to reach it).
        return Command { to: at, grip: 1.0 };
    }
    Command {
        to: from_above(h, at, (o.z + 0.15).max(safe)),
        grip: -1.0,
    }
}

/// A puck on slides: put the closed fingers on its far side from the goal and push, steering
/// across the push direction.
pub(crate) fn push_puck(v: &View, goal: Vector) -> Vector {
    let h = v.hand;
    let o = v.obj;
    let to_goal = Vector::new(goal.x - o.x, goal.y - o.y, 0.0);
    if to_goal.length() < 0.015 {
        return h;
    }
    let dir = to_goal.normalize();
    let z = v.delta.z + 0.052;
    let support = BLOCK_HALF_X * dir.x.abs() + BLOCK_HALF_Y * dir.y.abs();
    let behind = Vector::new(o.x, o.y, z) - dir * (PUCK_RADIUS + support + 0.006);
    let rel = h - behind;
    let along = rel.dot(dir);
    let across = (rel - dir * along).length();
    let pushing = across < 0.02 && along > -0.02 && along < 0.02 && (h.z - z).abs() < 0.02;
    if pushing {
        behind + dir * 0.05
    } else {
        from_above(h, behind, z + 0.12)
    }
}

/// Turn a part about a vertical axis at `centre` counter-clockwise: put the closed fingers
/// against the part's side at `radius`, their pads' centre at height `z`, and push along the
/// tangent.
pub(crate) fn turn(v: &View, centre: Vector, radius: f32, z: f32, part_half: f32) -> Vector {
    let h = v.hand;
    let r = Vector::new(v.obj.x - centre.x, v.obj.y - centre.y, 0.0);
    let u = r.normalize_or_zero();
    let t = Vector::new(-u.y, u.x, 0.0);
    let support = BLOCK_HALF_X * t.x.abs() + BLOCK_HALF_Y * t.y.abs();
    let q = Vector::new(centre.x, centre.y, z + FINGER_DROP) + u * radius;
    let pre = q - t * (support + part_half + 0.006);
    if h.distance(pre) < 0.015 {
        pre + t * 0.03
    } else {
        from_above(h, pre, z + 0.15)
    }
}
