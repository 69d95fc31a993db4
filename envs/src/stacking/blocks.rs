//! The five blocks, the 20 ordered pairs that name the tasks, and the geometry they share.

use rand::RngExt;
use rapier3d::math::Vector;

use crate::env::Rng;
use crate::sim::rgb;

/// Half the edge of a block (the edge is 0.08, SPiRL's `block_size`).
pub const HALF: f32 = 0.04;
/// Mass of a block, kg: the mass the rig's grasp was tuned for (`rapier-notes.md`; a block
/// of water's density, 0.512 kg, slipped several millimetres in the fingers).
pub const MASS: f32 = 0.1;
/// Centres are drawn along x within ± this.
pub const PLACE_RANGE: f32 = 0.45;
/// Least distance between two block centres: a block's width, the open fingers' reach
/// beyond it on either side, and a margin, so the open gripper can come down on any block
/// without touching its neighbours.
pub const MIN_SPACING: f32 = 0.14;

/// A block's colour; also its index in the observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Colour {
    /// Purple.
    Purple,
    /// Blue.
    Blue,
    /// Green.
    Green,
    /// Black.
    Black,
    /// White.
    White,
}

impl Colour {
    /// The five colours in observation order.
    pub const ALL: [Colour; 5] = [
        Colour::Purple,
        Colour::Blue,
        Colour::Green,
        Colour::Black,
        Colour::White,
    ];

    /// The colour's name as it appears in ids (`Purple`).
    pub fn name(self) -> &'static str {
        match self {
            Colour::Purple => "Purple",
            Colour::Blue => "Blue",
            Colour::Green => "Green",
            Colour::Black => "Black",
            Colour::White => "White",
        }
    }

    /// The block's index in [`Colour::ALL`] and in the observation.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The colour the renderer draws, packed for a collider's `user_data`.
    pub fn rgb(self) -> u128 {
        match self {
            Colour::Purple => rgb(130, 40, 170),
            Colour::Blue => rgb(35, 90, 225),
            Colour::Green => rgb(40, 170, 70),
            Colour::Black => rgb(22, 22, 26),
            Colour::White => rgb(245, 245, 245),
        }
    }
}

/// A task: put block `top` on block `bottom`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Pair {
    /// The block to pick up.
    pub top: Colour,
    /// The block to place it on.
    pub bottom: Colour,
}

/// Registered ids: the 20 ordered pairs (top colour outer, bottom inner, in
/// [`Colour::ALL`]'s order), then the family's default id.
pub const IDS: [&str; 21] = [
    "MPG-BlockStacking-PurpleOnBlue-v0",
    "MPG-BlockStacking-PurpleOnGreen-v0",
    "MPG-BlockStacking-PurpleOnBlack-v0",
    "MPG-BlockStacking-PurpleOnWhite-v0",
    "MPG-BlockStacking-BlueOnPurple-v0",
    "MPG-BlockStacking-BlueOnGreen-v0",
    "MPG-BlockStacking-BlueOnBlack-v0",
    "MPG-BlockStacking-BlueOnWhite-v0",
    "MPG-BlockStacking-GreenOnPurple-v0",
    "MPG-BlockStacking-GreenOnBlue-v0",
    "MPG-BlockStacking-GreenOnBlack-v0",
    "MPG-BlockStacking-GreenOnWhite-v0",
    "MPG-BlockStacking-BlackOnPurple-v0",
    "MPG-BlockStacking-BlackOnBlue-v0",
    "MPG-BlockStacking-BlackOnGreen-v0",
    "MPG-BlockStacking-BlackOnWhite-v0",
    "MPG-BlockStacking-WhiteOnPurple-v0",
    "MPG-BlockStacking-WhiteOnBlue-v0",
    "MPG-BlockStacking-WhiteOnGreen-v0",
    "MPG-BlockStacking-WhiteOnBlack-v0",
    "MPG-BlockStacking-v0",
];

/// The paper's target task.
pub const TARGET: Pair = Pair {
    top: Colour::Purple,
    bottom: Colour::Blue,
};

impl Pair {
    /// The 20 ordered pairs in [`IDS`]'s order.
    pub fn all() -> [Pair; 20] {
        let mut out = [TARGET; 20];
        let mut k = 0;
        for top in Colour::ALL {
            for bottom in Colour::ALL {
                if top != bottom {
                    out[k] = Pair { top, bottom };
                    k += 1;
                }
            }
        }
        out
    }

    /// The task's name within the family (`PurpleOnBlue`).
    pub fn name(self) -> String {
        format!("{}On{}", self.top.name(), self.bottom.name())
    }

    /// The task's own id (`MPG-BlockStacking-PurpleOnBlue-v0`).
    pub fn id(self) -> String {
        format!("MPG-BlockStacking-{}-v0", self.name())
    }
}

/// Draw the five block centres' x coordinates, in [`Colour::ALL`]'s order: uniform over
/// every arrangement in ±[`PLACE_RANGE`] with neighbours at least [`MIN_SPACING`] apart
/// (sorted uniform gaps plus the spacing, then a random order of the colours), so no
/// rejection loop is needed.
pub fn place(rng: &mut Rng) -> [f32; 5] {
    let slack = 2.0 * PLACE_RANGE - 4.0 * MIN_SPACING;
    let mut u = [0.0f32; 5];
    for v in &mut u {
        *v = rng.random_range(0.0..slack);
    }
    u.sort_by(f32::total_cmp);
    let mut order = [0usize, 1, 2, 3, 4];
    for i in (1..order.len()).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    let mut xs = [0.0f32; 5];
    for (slot, &c) in order.iter().enumerate() {
        xs[c] = -PLACE_RANGE + u[slot] + slot as f32 * MIN_SPACING;
    }
    xs
}

/// SPiRL's `stacked_on`: `top` is centred on `bottom` within a half edge in x and y, at the
/// stacked height within 5 mm.
pub fn stacked_on(top: Vector, bottom: Vector) -> bool {
    let d = top - bottom;
    d.x.abs() < HALF && d.y.abs() < HALF && (d.z - 2.0 * HALF).abs() < 0.005
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn pairs_match_the_ids() {
        let pairs = Pair::all();
        for (p, id) in pairs.iter().zip(IDS) {
            assert_eq!(p.id(), id);
            assert_ne!(p.top, p.bottom);
        }
        assert_eq!(pairs[0], TARGET);
        let mut uniq: Vec<String> = pairs.iter().map(|p| p.id()).collect();
        uniq.sort();
        uniq.dedup();
        assert_eq!(uniq.len(), 20);
    }

    #[test]
    fn placements_keep_apart_and_in_range() {
        let mut rng = Rng::seed_from_u64(4);
        let mut seen_first = [false; 5];
        for _ in 0..500 {
            let xs = place(&mut rng);
            for (i, a) in xs.iter().enumerate() {
                assert!(a.abs() <= PLACE_RANGE, "{xs:?}");
                for b in &xs[i + 1..] {
                    assert!((a - b).abs() >= MIN_SPACING - 1e-5, "{xs:?}");
                }
            }
            let leftmost = (0..5).min_by(|&i, &j| xs[i].total_cmp(&xs[j])).unwrap_or(0);
            seen_first[leftmost] = true;
        }
        assert!(
            seen_first.iter().all(|&s| s),
            "the colour order never varies"
        );
    }
}
