//! The exact proximity oracle: on a finite transition graph the proximity objective is a
//! linear programme, solved here with clarabel.
//!
//! Maximise `Σ_s p(s)` subject to `p(s) ≤ p(s') + ζ` for every transition `(s, s')`,
//! `p(e) = 0` for every expert state `e` and `0 ≤ p ≤ 1`. Its optimum is
//! `p(s) = min(1, ζ · steps from s to the nearest expert state)` (1 where no expert state is
//! reachable): the "shortest chain" of the paper's §4.2. Tests hold the learned `p` against
//! it, and [`TabularProximity`] serves it as a tabular reward `λ [p(s) − p(s')]`.

use std::collections::{HashMap, HashSet};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use mpg_envs::grid::{self, GridCorners, SIZE};
use mpg_envs::maze::{self, MazeMap};

use crate::error::{Result, RewardError};

/// Solve the proximity LP over states `0..n` with the given transitions and expert states;
/// returns `p` per state.
pub fn solve_proximity_lp(
    n: usize,
    transitions: &[(usize, usize)],
    expert: &[usize],
    zeta: f64,
) -> Result<Vec<f64>> {
    if n == 0 {
        return Ok(Vec::new());
    }
    if !(zeta.is_finite() && zeta >= 0.0) {
        return Err(RewardError::InvalidValue(format!(
            "zeta must be ≥ 0, got {zeta}"
        )));
    }
    if let Some(&(a, b)) = transitions.iter().find(|(a, b)| *a >= n || *b >= n) {
        return Err(RewardError::InvalidValue(format!(
            "transition ({a}, {b}) names a state outside 0..{n}"
        )));
    }
    if let Some(&e) = expert.iter().find(|&&e| e >= n) {
        return Err(RewardError::InvalidValue(format!(
            "expert state {e} is outside 0..{n}"
        )));
    }
    let experts: Vec<usize> = {
        let mut v: Vec<usize> = expert.to_vec();
        v.sort_unstable();
        v.dedup();
        v
    };
    let edges: Vec<(usize, usize)> = {
        let mut v: Vec<(usize, usize)> = transitions
            .iter()
            .copied()
            .filter(|(a, b)| a != b)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let (mut rows, mut cols, mut vals, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut row = 0;
    for &e in &experts {
        rows.push(row);
        cols.push(e);
        vals.push(1.0);
        b.push(0.0);
        row += 1;
    }
    let zero_rows = row;
    for &(s, t) in &edges {
        rows.extend([row, row]);
        cols.extend([s, t]);
        vals.extend([1.0, -1.0]);
        b.push(zeta);
        row += 1;
    }
    for s in 0..n {
        rows.extend([row, row + 1]);
        cols.extend([s, s]);
        vals.extend([1.0, -1.0]);
        b.extend([1.0, 0.0]);
        row += 2;
    }
    let a = CscMatrix::new_from_triplets(row, n, rows, cols, vals);
    let p = CscMatrix::<f64>::zeros((n, n));
    let q = vec![-1.0; n];
    let mut cones = Vec::new();
    if zero_rows > 0 {
        cones.push(ZeroConeT(zero_rows));
    }
    cones.push(NonnegativeConeT(row - zero_rows));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .map_err(|e| RewardError::Solver(format!("settings: {e:?}")))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| RewardError::Solver(format!("{e:?}")))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver
            .solution
            .x
            .iter()
            .map(|v| v.clamp(0.0, 1.0))
            .collect()),
        s => Err(RewardError::Solver(format!("status {s:?}"))),
    }
}

/// An exact proximity over the observations of a finite set of transitions, keyed by the
/// observations' bit patterns: a tabular reward.
#[derive(Debug, Clone)]
pub struct TabularProximity {
    obs_dim: usize,
    index: HashMap<Vec<u32>, usize>,
    /// `p` per state, in first-seen order of [`TabularProximity::states`].
    pub values: Vec<f64>,
    /// The states, `values.len() × obs_dim`.
    pub states: Vec<f32>,
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| (v + 0.0).to_bits()).collect()
}

impl TabularProximity {
    /// Solve the LP over every observation in `obs`/`next_obs` (`rows × obs_dim` each, rows
    /// are transitions) with the states of `expert` (`k × obs_dim`) anchored at 0.
    pub fn from_transitions(
        obs_dim: usize,
        obs: &[f32],
        next_obs: &[f32],
        expert: &[f32],
        zeta: f64,
    ) -> Result<Self> {
        if obs_dim == 0
            || obs.len() != next_obs.len()
            || !obs.len().is_multiple_of(obs_dim)
            || !expert.len().is_multiple_of(obs_dim)
        {
            return Err(RewardError::Shape {
                what: "oracle transitions (obs and next_obs rows × obs_dim)",
                expected: obs.len(),
                got: next_obs.len(),
            });
        }
        if obs
            .iter()
            .chain(next_obs)
            .chain(expert)
            .any(|v| !v.is_finite())
        {
            return Err(RewardError::InvalidValue(
                "oracle inputs must be finite".into(),
            ));
        }
        let mut t = TabularProximity {
            obs_dim,
            index: HashMap::new(),
            values: Vec::new(),
            states: Vec::new(),
        };
        let id = |t: &mut TabularProximity, x: &[f32]| -> usize {
            let k = bits(x);
            if let Some(&i) = t.index.get(&k) {
                return i;
            }
            let i = t.index.len();
            t.index.insert(k, i);
            t.states.extend_from_slice(x);
            i
        };
        let mut edges = Vec::new();
        for (s, s2) in obs
            .chunks_exact(obs_dim)
            .zip(next_obs.chunks_exact(obs_dim))
        {
            let a = id(&mut t, s);
            let b = id(&mut t, s2);
            edges.push((a, b));
        }
        let ex: Vec<usize> = expert
            .chunks_exact(obs_dim)
            .map(|e| id(&mut t, e))
            .collect();
        t.values = solve_proximity_lp(t.index.len(), &edges, &ex, zeta)?;
        Ok(t)
    }

    /// `p` of an observation, `None` if it is not in the graph.
    pub fn get(&self, obs: &[f32]) -> Option<f64> {
        if obs.len() != self.obs_dim {
            return None;
        }
        self.index.get(&bits(obs)).map(|&i| self.values[i])
    }

    /// The tabular reward `λ [p(s) − p(s')]`, `None` if either state is unknown.
    pub fn reward(&self, obs: &[f32], next_obs: &[f32], lambda: f64) -> Option<f64> {
        Some(lambda * (self.get(obs)? - self.get(next_obs)?))
    }
}

/// The exact proximity of every grid-corners cell (`[y−1][x−1]`) to the expert cells, over
/// the world's full transition graph ([`GridCorners::transition`]); heading is ignored
/// because it does not change where a move leads.
pub fn grid_proximity(expert_cells: &[(i32, i32)], zeta: f64) -> Result<Vec<Vec<f64>>> {
    let s = SIZE as usize;
    let idx = |x: i32, y: i32| (y as usize - 1) * s + (x as usize - 1);
    let cells: HashSet<(i32, i32)> = GridCorners::cells().collect();
    if let Some(c) = expert_cells.iter().find(|c| !cells.contains(c)) {
        return Err(RewardError::InvalidValue(format!(
            "{c:?} is not a free cell"
        )));
    }
    let mut edges = Vec::new();
    for (x, y) in GridCorners::cells() {
        for a in 0..4 {
            let (x2, y2) = GridCorners::transition(x, y, a);
            edges.push((idx(x, y), idx(x2, y2)));
        }
    }
    let ex: Vec<usize> = expert_cells.iter().map(|&(x, y)| idx(x, y)).collect();
    let p = solve_proximity_lp(s * s, &edges, &ex, zeta)?;
    Ok(p.chunks(s).map(|r| r.to_vec()).collect())
}

/// The learned reward over every grid-corners cell, `[y−1][x−1]` like
/// [`grid_proximity`]: the data of the paper's ablation heatmaps.
#[derive(Debug, Clone, PartialEq)]
pub struct GridMaps {
    /// `d(s, a)` per cell, the mean over the four headings and the four actions.
    pub discriminator: Vec<Vec<f32>>,
    /// `p(s)` per cell, the mean over the four headings (zeros for methods without one).
    pub proximity: Vec<Vec<f32>>,
}

/// Evaluate `model` (built for a grid-corners env) on every cell.
pub fn grid_maps(model: &crate::RewardModel) -> Result<GridMaps> {
    let spec = model.spec();
    if spec.obs_dim() != grid::OBS_DIM || !spec.action_space.is_discrete() {
        return Err(RewardError::InvalidConfig(format!(
            "{} is not a grid-corners env",
            spec.id
        )));
    }
    let (mut obs, mut act) = (Vec::new(), Vec::new());
    for (x, y) in GridCorners::cells() {
        for h in 0..4u8 {
            for a in 0..4 {
                obs.extend(grid::observation(x, y, h));
                act.push(a as f32);
            }
        }
    }
    let n = act.len();
    let mut s = crate::Scores::new();
    model.score(&obs, &act, &obs, &vec![0.0; n], &mut s)?;
    let side = SIZE as usize;
    let cell_mean = |v: &[f32]| -> Vec<Vec<f32>> {
        v.chunks_exact(16)
            .map(|c| c.iter().sum::<f32>() / 16.0)
            .collect::<Vec<f32>>()
            .chunks(side)
            .map(|r| r.to_vec())
            .collect()
    };
    Ok(GridMaps {
        discriminator: cell_mean(&s.discriminator),
        proximity: cell_mean(&s.proximity),
    })
}

const H: f32 = std::f32::consts::FRAC_1_SQRT_2;

/// Directions the Maze2D discriminator map averages over: the eight unit pushes.
const MAZE_PUSHES: [[f32; 2]; 8] = [
    [1.0, 0.0],
    [-1.0, 0.0],
    [0.0, 1.0],
    [0.0, -1.0],
    [H, H],
    [H, -H],
    [-H, H],
    [-H, -H],
];

/// The learned reward over every Maze2D cell, `[row][column]` of the map (the world's
/// `(x, y)`), the agent at rest at the cell's centre; wall cells are NaN. `d` is the mean
/// over the eight unit pushes. The proximity of a policy stuck far from the demos should
/// rise towards 1 there; a map that is ≈ 0 everywhere is a proximity that has collapsed.
pub fn maze_maps(model: &crate::RewardModel) -> Result<GridMaps> {
    let spec = model.spec();
    if spec.family != mpg_envs::Family::Maze2D
        || spec.obs_dim() != maze::OBS_DIM
        || spec.act_dim() != maze::ACT_DIM
    {
        return Err(RewardError::InvalidConfig(format!(
            "{} is not a Maze2D env",
            spec.id
        )));
    }
    let map = MazeMap::get();
    let cells: Vec<(usize, usize)> = map.free_cells().collect();
    let k = MAZE_PUSHES.len();
    let (mut obs, mut act) = (Vec::new(), Vec::new());
    for &(r, c) in &cells {
        for push in MAZE_PUSHES {
            obs.extend(maze::observation([r as f32, c as f32], [0.0, 0.0]));
            act.extend(push);
        }
    }
    let n = cells.len() * k;
    let mut s = crate::Scores::new();
    model.score(&obs, &act, &obs, &vec![0.0; n], &mut s)?;
    let mut d = vec![vec![f32::NAN; map.cols]; map.rows];
    let mut p = d.clone();
    for (i, &(r, c)) in cells.iter().enumerate() {
        let block = i * k..(i + 1) * k;
        d[r][c] = s.discriminator[block.clone()].iter().sum::<f32>() / k as f32;
        p[r][c] = s.proximity[block.start];
    }
    Ok(GridMaps {
        discriminator: d,
        proximity: p,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lp_is_the_scaled_shortest_distance() {
        let g = grid_proximity(&[(1, 1)], 0.05).unwrap();
        for (x, y) in GridCorners::cells() {
            let want = (0.05 * ((x - 1) + (y - 1)) as f64).min(1.0);
            let got = g[y as usize - 1][x as usize - 1];
            assert!((got - want).abs() < 1e-6, "({x},{y}): {got} vs {want}");
        }
    }

    #[test]
    fn unreachable_states_get_one_and_caps_hold() {
        // 0 → 1 → 2 (expert); 3 isolated; a chain long enough to hit the cap.
        let p = solve_proximity_lp(4, &[(0, 1), (1, 2)], &[2], 0.6).unwrap();
        let want = [1.0, 0.6, 0.0, 1.0];
        for (a, b) in p.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{p:?}");
        }
        assert!(solve_proximity_lp(2, &[(0, 5)], &[], 0.1).is_err());
    }

    #[test]
    fn tabular_reward_from_transitions() {
        let obs = [0.0f32, 1.0, 2.0];
        let next = [1.0f32, 2.0, 2.0];
        let t = TabularProximity::from_transitions(1, &obs, &next, &[2.0], 0.1).unwrap();
        assert!((t.get(&[0.0]).unwrap() - 0.2).abs() < 1e-6);
        assert!((t.reward(&[0.0], &[1.0], 100.0).unwrap() - 10.0).abs() < 1e-4);
        assert!(t.get(&[7.0]).is_none());
    }
}
