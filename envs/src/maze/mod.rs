//! Maze2D: a point mass in the 42×42 `randMaze0S40` maze of SPiRL/SkiLD, reaching one of four
//! coloured balls.
//!
//! ## Description
//! A ball of radius 0.1 is pushed by a force of `100 × action` through a maze of unit wall
//! cells. Four coloured balls sit at the centres of fixed free cells; the task picks one. The
//! balls are markers, not obstacles. The dynamics are D4RL's `maze2d`: mass of a sphere of radius
//! 0.1 at density 1000 (≈ 4.19 kg), joint damping 1, timestep 0.01, one physics step per env
//! step, velocity clipped to ±5 per axis. Integration is semi-implicit Euler with the damping
//! treated implicitly (as MuJoCo's Euler integrator does).
//!
//! Walls are solid at every speed: each step sweeps the ball against the wall cells around it
//! with exact ray casts on the Minkowski sum of box and disk (parry2d), moves it to the first
//! contact (a gap of 1e-4 off the wall), removes the velocity into the wall and slides along
//! it for the rest of the step; a ball sliding along a face passes the face's end freely, as
//! a sphere passes a box's edge in MuJoCo.
//!
//! ## Coordinates
//! World position `(x, y)` = `(row, column)` of the map, D4RL's convention: cell `(i, j)` is the
//! unit square centred at `(i, j)`, so the map spans `[-0.5, 41.5]²` and the start cell
//! `(10, 24)` is the point `(10.0, 24.0)`.
//!
//! ## Observation space (12, `f32`)
//! | index | value |
//! |---|---|
//! | 0–1 | ball position (x, y), in `[0, 41]` |
//! | 2–3 | ball velocity, in `[-5, 5]` |
//! | 4–5, 6–7, 8–9, 10–11 | positions of the red, green, blue and yellow balls (constant) |
//!
//! ## Action space (2, `f32`)
//! Force direction in `[-1, 1]²`; values outside are clipped.
//!
//! ## Rewards
//! Sparse: 1 in every step that ends within 0.5 of the target ball (`success_radius`), else 0.
//!
//! ## Starting state
//! The SkiLD start `(10, 24)` plus uniform noise in `±2` per axis, resampled until the ball does
//! not overlap a wall; zero velocity.
//!
//! ## Episode end
//! Truncated at the horizon (1500). Terminated on success only with `terminate_on_success`.
//!
//! ## Arguments
//! `horizon`, `terminate_on_success`, `success_radius` (see [`crate::EnvOptions`]).

mod expert;
mod observation;
mod options;
pub(crate) mod preset;
mod render;

use std::sync::OnceLock;

use parry2d::math::Vector;
use parry2d::query::{Ray, RayCast};
use parry2d::shape::{Ball, Cuboid};
use rand::RngExt;

use crate::Env;
use crate::env::{Policy, Rng, Task, TaskEnv};
use crate::error::Result;
use crate::options::EnvOptions;
use crate::registry::Entry;
use crate::space::Space;
use crate::spec::{EnvSpec, Family};

pub use expert::MazeExpert;
pub use observation::{
    ACT_DIM, OBS_DIM, observation, observed_cell, observed_position, observed_velocity,
    write_observation,
};
use options::MazeOptions;

/// Radius of the agent ball.
pub const BALL_RADIUS: f32 = 0.1;
/// Physics timestep, seconds.
pub const DT: f32 = 0.01;
/// Mass of the agent: a sphere of radius 0.1 at density 1000.
pub const MASS: f32 = 4.0 / 3.0 * std::f32::consts::PI * 0.001 * 1000.0;
/// Joint damping (N·s/m).
pub const DAMPING: f32 = 1.0;
/// Force per unit action.
pub const GEAR: f32 = 100.0;
/// Velocity limit per axis.
pub const VMAX: f32 = 5.0;
/// Success radius around the target ball.
pub const SUCCESS_RADIUS: f32 = 0.5;
/// Default horizon.
pub const HORIZON: u32 = 1500;
/// The SkiLD start cell.
pub const START: (usize, usize) = (10, 24);
/// Half-width of the uniform start noise.
pub const START_NOISE: f32 = 2.0;

/// The four targets: name, cell (row, column), RGB colour.
pub const TARGETS: [(&str, (usize, usize), [u8; 3]); 4] = [
    ("Red", (18, 8), [220, 40, 40]),
    ("Green", (35, 33), [40, 180, 60]),
    ("Blue", (7, 37), [40, 80, 220]),
    ("Yellow", (1, 1), [230, 200, 30]),
];

/// The maze layout, shared by every instance.
pub struct MazeMap {
    /// Number of rows (first coordinate).
    pub rows: usize,
    /// Number of columns (second coordinate).
    pub cols: usize,
    walls: Vec<bool>,
    dist: [OnceLock<Vec<u16>>; 4],
}

/// Marks a cell no path reaches in [`MazeMap::distance_field`].
pub const UNREACHABLE: u16 = u16::MAX;

impl MazeMap {
    /// The `randMaze0S40` map (parsed once).
    pub fn get() -> &'static MazeMap {
        static MAP: OnceLock<MazeMap> = OnceLock::new();
        MAP.get_or_init(|| MazeMap::parse(include_str!("randMaze0S40.txt")))
    }

    fn parse(s: &str) -> MazeMap {
        let lines: Vec<&str> = s.lines().filter(|l| !l.is_empty()).collect();
        let rows = lines.len();
        let cols = lines.first().map_or(0, |l| l.len());
        let walls = lines
            .iter()
            .flat_map(|l| l.bytes().map(|b| b == b'#'))
            .collect();
        MazeMap {
            rows,
            cols,
            walls,
            dist: Default::default(),
        }
    }

    /// Whether cell `(r, c)` is a wall; cells outside the map count as walls.
    #[inline]
    pub fn is_wall(&self, r: i64, c: i64) -> bool {
        if r < 0 || c < 0 || r >= self.rows as i64 || c >= self.cols as i64 {
            return true;
        }
        self.walls[r as usize * self.cols + c as usize]
    }

    /// BFS distance (in 4-connected cell steps) from every cell to target `k`'s cell.
    pub fn distance_field(&self, k: usize) -> &[u16] {
        self.dist[k].get_or_init(|| {
            let (tr, tc) = TARGETS[k].1;
            self.distance_from(&[(tr as i64, tc as i64)])
        })
    }

    /// BFS distance (in 4-connected cell steps) from every cell to the nearest of `cells`
    /// (wall and off-map cells among them are skipped), row-major; [`UNREACHABLE`] where no
    /// path leads. The true temporal distance to a set of states, in cells: the ground truth
    /// a proximity function is measured against.
    pub fn distance_from(&self, cells: &[(i64, i64)]) -> Vec<u16> {
        let mut d = vec![UNREACHABLE; self.rows * self.cols];
        let mut queue = std::collections::VecDeque::new();
        for &(r, c) in cells {
            if !self.is_wall(r, c) {
                let i = r as usize * self.cols + c as usize;
                if d[i] == UNREACHABLE {
                    d[i] = 0;
                    queue.push_back((r, c));
                }
            }
        }
        while let Some((r, c)) = queue.pop_front() {
            let here = d[r as usize * self.cols + c as usize];
            for (dr, dc) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nr, nc) = (r + dr, c + dc);
                if !self.is_wall(nr, nc) {
                    let i = nr as usize * self.cols + nc as usize;
                    if d[i] == UNREACHABLE {
                        d[i] = here + 1;
                        queue.push_back((nr, nc));
                    }
                }
            }
        }
        d
    }

    /// The grid distance from cell `(r, c)` to target `k`.
    pub fn distance(&self, k: usize, r: i64, c: i64) -> u16 {
        if self.is_wall(r, c) {
            return UNREACHABLE;
        }
        self.distance_field(k)[r as usize * self.cols + c as usize]
    }

    /// Every free cell `(row, column)`, row by row.
    pub fn free_cells(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .filter(|&(r, c)| !self.is_wall(r as i64, c as i64))
    }

    /// The smallest distance from point `p` to any wall cell near it (only the 5×5 cells
    /// around `p` are looked at, which covers every distance below 1.5).
    pub fn clearance(&self, p: [f32; 2]) -> f32 {
        let (cr, cc) = cell_of(p);
        let mut best = f32::INFINITY;
        for r in cr - 2..=cr + 2 {
            for c in cc - 2..=cc + 2 {
                if self.is_wall(r, c) {
                    let dx = ((p[0] - r as f32).abs() - 0.5).max(0.0);
                    let dy = ((p[1] - c as f32).abs() - 0.5).max(0.0);
                    best = best.min((dx * dx + dy * dy).sqrt());
                }
            }
        }
        best
    }
}

/// The maze distance, in cells, from any observation to the nearest cell a set of
/// observations visits (e.g. a dataset's): [`MazeMap::distance_from`] read through the
/// observation layout.
#[derive(Debug, Clone)]
pub struct StateSetDistance {
    field: Vec<u16>,
}

impl StateSetDistance {
    /// The distance field of the cells of `observations` (rows of [`OBS_DIM`]).
    pub fn new(observations: &[f32]) -> Self {
        let cells: Vec<(i64, i64)> = observations
            .chunks_exact(OBS_DIM)
            .map(observed_cell)
            .collect();
        StateSetDistance {
            field: MazeMap::get().distance_from(&cells),
        }
    }

    /// Cells from `obs`'s cell to the set; `None` in a wall, off the map or unreachable.
    pub fn cells(&self, obs: &[f32]) -> Option<u16> {
        let map = MazeMap::get();
        let (r, c) = observed_cell(obs);
        if obs.len() < OBS_DIM || map.is_wall(r, c) {
            return None;
        }
        let d = self.field[r as usize * map.cols + c as usize];
        (d != UNREACHABLE).then_some(d)
    }
}

/// The cell containing point `p`.
#[inline]
pub fn cell_of(p: [f32; 2]) -> (i64, i64) {
    ((p[0] + 0.5).floor() as i64, (p[1] + 0.5).floor() as i64)
}

/// The state of one Maze2D instance: a few dozen bytes; the map is shared.
#[derive(Debug, Clone)]
pub struct Maze2D {
    target: usize,
    pos: [f32; 2],
    vel: [f32; 2],
    success_radius: f32,
}

impl Maze2D {
    /// A task reaching target `k` (index into [`TARGETS`]).
    pub fn new(target: usize) -> Self {
        Maze2D {
            target,
            pos: [START.0 as f32, START.1 as f32],
            vel: [0.0; 2],
            success_radius: SUCCESS_RADIUS,
        }
    }

    /// The same task with another success radius.
    pub fn with_success_radius(mut self, r: f32) -> Self {
        self.success_radius = r;
        self
    }

    /// The agent's position.
    pub fn position(&self) -> [f32; 2] {
        self.pos
    }

    /// Put the agent at `pos` with velocity `vel` (tests, scripted starts).
    pub fn set_state(&mut self, pos: [f32; 2], vel: [f32; 2]) {
        self.pos = pos;
        self.vel = vel;
    }

    /// The target's index into [`TARGETS`].
    pub fn target(&self) -> usize {
        self.target
    }

    fn target_pos(&self) -> [f32; 2] {
        let (r, c) = TARGETS[self.target].1;
        [r as f32, c as f32]
    }

    fn success(&self) -> bool {
        let t = self.target_pos();
        let (dx, dy) = (self.pos[0] - t[0], self.pos[1] - t[1]);
        (dx * dx + dy * dy).sqrt() <= self.success_radius
    }

    fn write_obs(&self, obs: &mut [f32]) {
        write_observation(self.pos, self.vel, obs);
    }

    /// Move the ball by `d` this step, stopping at walls and sliding along them.
    fn sweep(&mut self, map: &MazeMap) {
        let mut remaining = [self.vel[0] * DT, self.vel[1] * DT];
        // Three passes resolve a hit on one wall and a slide into a second (a corner).
        for _ in 0..3 {
            let len = (remaining[0] * remaining[0] + remaining[1] * remaining[1]).sqrt();
            if len <= 0.0 {
                break;
            }
            match first_hit(map, self.pos, remaining) {
                None => {
                    self.pos[0] += remaining[0];
                    self.pos[1] += remaining[1];
                    break;
                }
                Some((t, n)) => {
                    // Stop a hair before the contact along the motion, which keeps the ball
                    // off every wall it was moving towards (two at once in a concave corner),
                    // and a hair off the hit wall along its normal. The motion alone leaves
                    // a ball sliding along a face within ~1e-7 of it (the motion is almost
                    // parallel to the face), and at the face's end the corner disk, tangent
                    // to that motion, stops it at t = 0 in every pass: the ball hung on
                    // convex corners until an action pulled it off the face.
                    let back = (CONTACT_SKIN / len).min(t);
                    let t = t - back;
                    self.pos[0] += remaining[0] * t + CONTACT_SKIN * n[0];
                    self.pos[1] += remaining[1] * t + CONTACT_SKIN * n[1];
                    let rest = [remaining[0] * (1.0 - t), remaining[1] * (1.0 - t)];
                    let vn = self.vel[0] * n[0] + self.vel[1] * n[1];
                    if vn < 0.0 {
                        self.vel[0] -= vn * n[0];
                        self.vel[1] -= vn * n[1];
                    }
                    let rn = rest[0] * n[0] + rest[1] * n[1];
                    remaining = if rn < 0.0 {
                        [rest[0] - rn * n[0], rest[1] - rn * n[1]]
                    } else {
                        rest
                    };
                }
            }
        }
    }
}

/// Gap kept between the ball and a wall after a contact.
const CONTACT_SKIN: f32 = 1e-4;

/// The first contact of the ball moving from `p` by `d` (fraction of `d` in `[0, 1]`, and the
/// wall's outward normal), if any, among the 3×3 cells around `p`.
fn first_hit(map: &MazeMap, p: [f32; 2], d: [f32; 2]) -> Option<(f32, [f32; 2])> {
    // The swept disk of a step never leaves the 3×3 cells around its start: |d| ≤ 0.0708 and
    // r = 0.1, far less than half a cell.
    let (cr, cc) = cell_of(p);
    let r = BALL_RADIUS;
    let slab_x = Cuboid::new(Vector::new(0.5 + r, 0.5));
    let slab_y = Cuboid::new(Vector::new(0.5, 0.5 + r));
    let corner = Ball::new(r);
    let mut best: Option<(f32, [f32; 2])> = None;
    for wr in cr - 1..=cr + 1 {
        for wc in cc - 1..=cc + 1 {
            if !map.is_wall(wr, wc) {
                continue;
            }
            let rel = Vector::new(p[0] - wr as f32, p[1] - wc as f32);
            // Cheap reject: the swept disk cannot reach this cell.
            let reach = 0.5 + r + d[0].abs().max(d[1].abs());
            if rel.x.abs() > reach || rel.y.abs() > reach {
                continue;
            }
            let dir = Vector::new(d[0], d[1]);
            let max_t = best.map_or(1.0, |b| b.0);
            // The Minkowski sum of the cell and the disk: two slabs and four corner disks.
            let mut consider = |hit: Option<parry2d::query::RayIntersection>| {
                if let Some(h) = hit {
                    let n = [h.normal.x, h.normal.y];
                    let moving_in = n[0] * d[0] + n[1] * d[1] < 0.0;
                    if moving_in && best.is_none_or(|b| h.time_of_impact < b.0) {
                        best = Some((h.time_of_impact, n));
                    }
                }
            };
            let ray = Ray::new(rel, dir);
            consider(slab_x.cast_local_ray_and_get_normal(&ray, max_t, false));
            consider(slab_y.cast_local_ray_and_get_normal(&ray, max_t, false));
            for (sx, sy) in [(0.5, 0.5), (0.5, -0.5), (-0.5, 0.5), (-0.5, -0.5)] {
                let ray = Ray::new(rel - Vector::new(sx, sy), dir);
                consider(corner.cast_local_ray_and_get_normal(&ray, max_t, false));
            }
        }
    }
    best
}

impl Task for Maze2D {
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let map = MazeMap::get();
        loop {
            let p = [
                START.0 as f32 + rng.random_range(-START_NOISE..=START_NOISE),
                START.1 as f32 + rng.random_range(-START_NOISE..=START_NOISE),
            ];
            let (r, c) = cell_of(p);
            if !map.is_wall(r, c) && map.clearance(p) > BALL_RADIUS + CONTACT_SKIN {
                self.pos = p;
                break;
            }
        }
        self.vel = [0.0; 2];
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        let map = MazeMap::get();
        for (v, a) in self.vel.iter_mut().zip(action) {
            let f = GEAR * a.clamp(-1.0, 1.0);
            let next = (*v + DT * f / MASS) / (1.0 + DT * DAMPING / MASS);
            *v = next.clamp(-VMAX, VMAX);
        }
        self.sweep(map);
        self.write_obs(obs);
        let success = self.success();
        (if success { 1.0 } else { 0.0 }, success)
    }

    fn info(&self, out: &mut [f32]) {
        out[0] = self.distance_to_target();
    }

    fn expert(&self) -> Result<Box<dyn Policy>> {
        Ok(Box::new(MazeExpert::new(self.target)))
    }

    fn render_rgb(&self, width: u32, height: u32, out: &mut [u8]) -> Result<()> {
        render::draw(self, width, height, out);
        Ok(())
    }
}

fn spec(id: &str, target: usize, resolved: MazeOptions, options: &EnvOptions) -> EnvSpec {
    let map = MazeMap::get();
    let (low, high) = observation::bounds((map.rows.max(map.cols) - 1) as f32);
    let balls: Vec<serde_json::Value> = TARGETS
        .iter()
        .map(|(name, (r, c), rgb)| serde_json::json!({"name": name, "cell": [r, c], "rgb": rgb}))
        .collect();
    EnvSpec {
        id: id.to_string(),
        family: Family::Maze2D,
        task: TARGETS[target].0.to_string(),
        observation_space: Space::Box { low, high },
        action_space: Space::uniform_box(ACT_DIM, -1.0, 1.0),
        horizon: resolved.horizon,
        info_keys: vec!["distance".into()],
        expert: "maze-planner".into(),
        renders: true,
        metadata: serde_json::json!({
            "map": "randMaze0S40",
            "start_cell": [START.0, START.1],
            "start_noise": START_NOISE,
            "target": TARGETS[target].0,
            "target_cell": [TARGETS[target].1.0, TARGETS[target].1.1],
            "balls": balls,
            "success_radius": resolved.success_radius,
            "coordinates": "x = row, y = column; cell (i, j) is the unit square centred at (i, j)",
        }),
        options: options.clone(),
    }
}

impl Maze2D {
    fn distance_to_target(&self) -> f32 {
        let t = self.target_pos();
        ((self.pos[0] - t[0]).powi(2) + (self.pos[1] - t[1]).powi(2)).sqrt()
    }
}

/// Make the Maze2D task with target index `k` under the id `id`.
pub fn make(id: &str, k: usize, options: &EnvOptions) -> Result<Box<dyn Env>> {
    let resolved = MazeOptions::parse(options)?;
    let spec = crate::spec::shared_spec(id, options, || Ok(spec(id, k, resolved, options)))?;
    Ok(Box::new(TaskEnv::new(
        spec,
        Maze2D::new(k).with_success_radius(resolved.success_radius),
    )))
}

pub(crate) fn entries() -> Vec<Entry> {
    fn red(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-Maze2D-Red-v0", 0, o)
    }
    fn green(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-Maze2D-Green-v0", 1, o)
    }
    fn blue(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-Maze2D-Blue-v0", 2, o)
    }
    fn yellow(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-Maze2D-Yellow-v0", 3, o)
    }
    fn default(o: &EnvOptions) -> Result<Box<dyn Env>> {
        make("MPG-Maze2D-v0", 0, o)
    }
    vec![
        Entry::new("MPG-Maze2D-v0", Family::Maze2D, default),
        Entry::new("MPG-Maze2D-Red-v0", Family::Maze2D, red),
        Entry::new("MPG-Maze2D-Green-v0", Family::Maze2D, green),
        Entry::new("MPG-Maze2D-Blue-v0", Family::Maze2D, blue),
        Entry::new("MPG-Maze2D-Yellow-v0", Family::Maze2D, yellow),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_a_state_set_is_the_nearest_sources_bfs() {
        let m = MazeMap::get();
        let (red, green) = (TARGETS[0].1, TARGETS[1].1);
        let cell = |(r, c): (usize, usize)| (r as i64, c as i64);
        // One source: the target's own field.
        assert_eq!(m.distance_from(&[cell(red)]), m.distance_field(0));
        // Two sources: the nearer one everywhere; walls in the list are skipped.
        let both = m.distance_from(&[cell(red), (0, 0), cell(green)]);
        for (i, &d) in both.iter().enumerate() {
            assert_eq!(d, m.distance_field(0)[i].min(m.distance_field(1)[i]));
        }
        // Through observations: 0 on a visited cell, the field elsewhere, None in a wall.
        let at = |(r, c): (usize, usize)| observation([r as f32, c as f32], [0.0, 0.0]);
        let set = StateSetDistance::new(&at(red));
        assert_eq!(set.cells(&at(red)), Some(0));
        assert_eq!(
            set.cells(&at(START)),
            Some(m.distance(0, START.0 as i64, START.1 as i64))
        );
        assert_eq!(set.cells(&observation([0.0, 0.0], [0.0, 0.0])), None);
    }

    #[test]
    fn map_matches_the_spec() {
        let m = MazeMap::get();
        assert_eq!((m.rows, m.cols), (42, 42));
        assert!(!m.is_wall(START.0 as i64, START.1 as i64));
        let free = (0..42)
            .flat_map(|r| (0..42).map(move |c| (r, c)))
            .filter(|&(r, c)| !m.is_wall(r, c))
            .count();
        assert_eq!(free, 1182);
        // suite.md: 34, 40, 40 and 40 cells from the start cell.
        let d: Vec<u16> = (0..4)
            .map(|k| m.distance(k, START.0 as i64, START.1 as i64))
            .collect();
        assert_eq!(d, vec![34, 40, 40, 40]);
    }

    #[test]
    fn the_success_radius_option_sets_what_counts_as_reached() {
        let o = EnvOptions {
            success_radius: Some(2.0),
            ..Default::default()
        };
        let mut env = make("MPG-Maze2D-v0", 0, &o).unwrap();
        assert_eq!(env.spec().metadata["success_radius"], 2.0);
        let default = make("MPG-Maze2D-v0", 0, &EnvOptions::default()).unwrap();
        assert_eq!(
            default.spec().metadata["success_radius"],
            SUCCESS_RADIUS as f64
        );
        // 1.5 from the red ball, at rest: inside 2.0, outside 0.5.
        let (r, c) = TARGETS[0].1;
        let near = [r as f32 - 1.5, c as f32];
        for (radius, want) in [(2.0, true), (SUCCESS_RADIUS, false)] {
            let mut t = Maze2D::new(0).with_success_radius(radius);
            t.set_state(near, [0.0, 0.0]);
            let mut obs = [0.0; 12];
            let (reward, success) = t.step(&[0.0, 0.0], &mut obs);
            assert_eq!(success, want, "radius {radius}");
            assert_eq!(reward, if want { 1.0 } else { 0.0 });
        }
        let mut obs = vec![0.0; 12];
        env.reset(Some(0), &mut obs).unwrap();
    }

    #[test]
    fn ball_stops_at_a_wall_head_on() {
        // Row 8, column 7 is a wall; drive the ball from (8, 5) towards +y at full force.
        let m = MazeMap::get();
        assert!(m.is_wall(8, 7) && !m.is_wall(8, 6));
        let mut t = Maze2D::new(0);
        t.set_state([8.0, 6.0], [0.0, VMAX]);
        let mut obs = [0.0; 12];
        for _ in 0..200 {
            t.step(&[0.0, 1.0], &mut obs);
            assert!(
                t.pos[1] <= 6.5 - BALL_RADIUS + 1e-5,
                "tunnelled to {:?}",
                t.pos
            );
        }
        assert!(
            t.pos[1] > 6.5 - BALL_RADIUS - 1e-3,
            "stopped short at {:?}",
            t.pos
        );
        assert!(t.vel[1].abs() < 1e-6);
    }

    #[test]
    fn a_ball_sliding_along_a_wall_rounds_its_end() {
        // Wall (16, 7) spans x 15.5–16.5, y 6.5–7.5; (16, 8) and (17, 8) are free. A ball
        // pressed onto its top face (y = 7.5) and pushed along it in +x must pass its end at
        // x = 16.5 as a sphere passes a box's edge in MuJoCo, not hang on the corner.
        let m = MazeMap::get();
        assert!(m.is_wall(16, 7) && !m.is_wall(16, 8) && !m.is_wall(17, 8));
        for (push_y, start) in [
            (-0.2, [15.7, 7.65]),
            (0.0, [16.4998, 7.6]),
            (-1.0, [16.0, 7.61]),
        ] {
            let mut t = Maze2D::new(0);
            t.set_state(start, [0.0, 0.0]);
            let mut obs = [0.0; 12];
            for _ in 0..60 {
                t.step(&[1.0, push_y], &mut obs);
                assert!(
                    m.clearance(t.pos) > BALL_RADIUS - 1e-5,
                    "into the wall at {:?}",
                    t.pos
                );
            }
            assert!(t.pos[0] > 17.0, "push {push_y}: hung at {:?}", t.pos);
        }
    }
}
