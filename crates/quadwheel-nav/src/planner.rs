//! Global planner on the inflated 2D costmap (NAV2's planner server role).
//!
//! Cost-aware A* on the 8-connected grid: a step costs `distance * (1 + w * cost / 252)`; lethal
//! and inscribed cells are impassable (a start inside the inscribed band may leave it), unknown
//! cells are passable at `unknown_cost` when `allow_unknown`. The cell path is then shortcut where
//! a straight segment is no costlier than the cells it replaces, resampled at the costmap
//! resolution and relaxed by a gradient smoother that refuses to move a point into higher cost.
//! The search is bounded by `max_expansions`; goals in obstacles or unreachable give typed errors.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use quadwheel_map::Costmap2D;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::scene::{INSCRIBED, LETHAL, MAX_NON_OBSTACLE, UNKNOWN};

/// Planner parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Weight `w` of the cost term: a step costs `distance * (1 + w * cost / 252)`.
    pub cost_weight: f64,
    /// Whether unknown (255) cells may be crossed.
    pub allow_unknown: bool,
    /// The cost (0..=252) an unknown cell counts as when crossed.
    pub unknown_cost: u8,
    /// Upper bound on node expansions (the search stops with [`PlanError::SearchLimit`]).
    pub max_expansions: usize,
    /// Cost-aware line-of-sight shortcutting of the cell path.
    pub shortcut: bool,
    /// Longest shortcut tried, metres.
    pub shortcut_max_length: f64,
    /// Gradient smoother iterations (0 = off).
    pub smooth_iterations: usize,
    /// Smoother weight pulling a point to its original position.
    pub smooth_w_data: f64,
    /// Smoother weight pulling a point to the midpoint of its neighbours.
    pub smooth_w_smooth: f64,
    /// A smoothed point may enter cost at most this much higher than where it was.
    pub smooth_cost_slack: u8,
    /// A start in a lethal cell (e.g. the robot's centre over an obstacle edge after a fall)
    /// plans from the nearest free cell within this radius (m); 0 refuses it.
    pub start_escape_radius: f64,
    /// A goal in an obstacle is moved to the nearest free cell within this radius (m), as NAV2's
    /// `tolerance`; 0 refuses it with [`PlanError::GoalInObstacle`].
    pub goal_tolerance: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            cost_weight: 3.0,
            allow_unknown: true,
            unknown_cost: 128,
            max_expansions: 4_000_000,
            shortcut: true,
            shortcut_max_length: 2.5,
            smooth_iterations: 60,
            smooth_w_data: 0.2,
            smooth_w_smooth: 0.3,
            smooth_cost_slack: 8,
            start_escape_radius: 0.5,
            goal_tolerance: 0.0,
        }
    }
}

/// Why no path was found.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// The costmap is empty or its resolution is not positive.
    #[error("invalid costmap: {0}")]
    InvalidCostmap(String),
    /// The start lies outside the costmap.
    #[error("start ({x:.2}, {y:.2}) is outside the costmap")]
    StartOutsideMap { x: f64, y: f64 },
    /// The goal lies outside the costmap.
    #[error("goal ({x:.2}, {y:.2}) is outside the costmap")]
    GoalOutsideMap { x: f64, y: f64 },
    /// The start cell is an obstacle (lethal, or unknown with `allow_unknown` off).
    #[error("start ({x:.2}, {y:.2}) is in an obstacle (cost {cost})")]
    StartInObstacle { x: f64, y: f64, cost: u8 },
    /// The goal cell is lethal or inscribed (or unknown with `allow_unknown` off).
    #[error("goal ({x:.2}, {y:.2}) is in an obstacle (cost {cost})")]
    GoalInObstacle { x: f64, y: f64, cost: u8 },
    /// The search exhausted the start's free space without reaching the goal.
    #[error("goal unreachable: searched all {expanded} reachable cells")]
    Unreachable { expanded: usize },
    /// The search hit `max_expansions` first.
    #[error("search limit of {limit} expansions reached")]
    SearchLimit { limit: usize },
}

#[derive(Clone, Copy, PartialEq)]
struct Node {
    f: f64,
    idx: u32,
}
impl Eq for Node {}
impl Ord for Node {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f, ties broken by index for determinism.
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.idx.cmp(&self.idx))
    }
}
impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

struct Grid<'a> {
    cm: &'a Costmap2D,
    cfg: &'a PlannerConfig,
}

impl Grid<'_> {
    /// Effective traversal cost of a cell (0..=252), `None` if impassable.
    fn cost(&self, c: u8) -> Option<u8> {
        match c {
            UNKNOWN if self.cfg.allow_unknown => Some(self.cfg.unknown_cost.min(MAX_NON_OBSTACLE)),
            UNKNOWN | LETHAL | INSCRIBED => None,
            c => Some(c),
        }
    }
    fn factor(&self, c: u8) -> f64 {
        1.0 + self.cfg.cost_weight * f64::from(c) / f64::from(MAX_NON_OBSTACLE)
    }
    /// Cost at a world point: factor or `None` if impassable / outside.
    fn factor_at(&self, x: f64, y: f64) -> Option<f64> {
        let (cx, cy) = self.cm.world_to_cell(x, y)?;
        self.cost(self.cm.get(cx, cy)).map(|c| self.factor(c))
    }
    fn raw_at(&self, x: f64, y: f64) -> u8 {
        self.cm.at_world(x, y)
    }
}

/// Plans from `start` to `goal` (world x, y) on `costmap`; returns world points from start to goal
/// spaced about one costmap resolution apart (the first is `start`, the last `goal`).
pub fn plan(
    costmap: &Costmap2D,
    start: (f64, f64),
    goal: (f64, f64),
    cfg: &PlannerConfig,
) -> Result<Vec<(f64, f64)>, PlanError> {
    if costmap.width == 0
        || costmap.height == 0
        || costmap.data.len() != costmap.width * costmap.height
    {
        return Err(PlanError::InvalidCostmap(format!(
            "{} x {} with {} cells",
            costmap.width,
            costmap.height,
            costmap.data.len()
        )));
    }
    if costmap.resolution.is_nan() || costmap.resolution <= 0.0 {
        return Err(PlanError::InvalidCostmap(format!(
            "resolution {}",
            costmap.resolution
        )));
    }
    let grid = Grid { cm: costmap, cfg };
    let (sx, sy) = costmap
        .world_to_cell(start.0, start.1)
        .ok_or(PlanError::StartOutsideMap {
            x: start.0,
            y: start.1,
        })?;
    let (gx, gy) = costmap
        .world_to_cell(goal.0, goal.1)
        .ok_or(PlanError::GoalOutsideMap {
            x: goal.0,
            y: goal.1,
        })?;
    let s_cost = costmap.get(sx, sy);
    let mut escape_from = None;
    let (sx, sy) = if s_cost == LETHAL || (s_cost == UNKNOWN && !cfg.allow_unknown) {
        match nearest_free(&grid, (sx, sy), cfg.start_escape_radius) {
            Some(c) => {
                escape_from = Some(start);
                c
            }
            None => {
                return Err(PlanError::StartInObstacle {
                    x: start.0,
                    y: start.1,
                    cost: s_cost,
                })
            }
        }
    } else {
        (sx, sy)
    };
    let g_cost = costmap.get(gx, gy);
    let mut goal = goal;
    let (gx, gy) = if grid.cost(g_cost).is_none() {
        match nearest_free(&grid, (gx, gy), cfg.goal_tolerance) {
            Some(c) => {
                goal = costmap.cell_center(c.0, c.1);
                c
            }
            None => {
                return Err(PlanError::GoalInObstacle {
                    x: goal.0,
                    y: goal.1,
                    cost: g_cost,
                })
            }
        }
    } else {
        (gx, gy)
    };
    let start = match escape_from {
        Some(_) => costmap.cell_center(sx, sy),
        None => start,
    };
    let cells = astar(&grid, (sx, sy), (gx, gy))?;
    let mut pts: Vec<(f64, f64)> = cells
        .iter()
        .map(|&(cx, cy)| costmap.cell_center(cx, cy))
        .collect();
    // Exact endpoints.
    if let Some(p) = pts.first_mut() {
        *p = start;
    }
    if let Some(p) = pts.last_mut() {
        *p = goal;
    }
    if pts.len() < 2 {
        return Ok(vec![start, goal]);
    }
    if cfg.shortcut {
        pts = shortcut(&grid, &pts);
    }
    let res = costmap.resolution;
    let mut path = resample(&pts, res);
    if cfg.smooth_iterations > 0 {
        smooth(&grid, &mut path);
        path = resample(&path, res);
    }
    if let Some(p0) = escape_from {
        path.insert(0, p0);
    }
    tracing::debug!(
        points = path.len(),
        length_m = path_length(&path),
        "planned path"
    );
    Ok(path)
}

/// The passable cell nearest `c` within `radius` metres (Euclidean), if any.
fn nearest_free(grid: &Grid<'_>, c: (usize, usize), radius: f64) -> Option<(usize, usize)> {
    let cm = grid.cm;
    let r = (radius / cm.resolution).floor() as i64;
    let mut best: Option<((usize, usize), i64)> = None;
    for dy in -r..=r {
        for dx in -r..=r {
            let d2 = dx * dx + dy * dy;
            if d2 > r * r || best.is_some_and(|(_, b)| d2 >= b) {
                continue;
            }
            let (x, y) = (c.0 as i64 + dx, c.1 as i64 + dy);
            if x < 0 || y < 0 || x >= cm.width as i64 || y >= cm.height as i64 {
                continue;
            }
            let (x, y) = (x as usize, y as usize);
            if grid.cost(cm.get(x, y)).is_some() {
                best = Some(((x, y), d2));
            }
        }
    }
    best.map(|(c, _)| c)
}

fn astar(
    grid: &Grid<'_>,
    s: (usize, usize),
    g: (usize, usize),
) -> Result<Vec<(usize, usize)>, PlanError> {
    let cm = grid.cm;
    let (w, h) = (cm.width, cm.height);
    let n = w * h;
    let res = cm.resolution;
    let mut gcost = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    let idx = |x: usize, y: usize| y * w + x;
    let heur = |x: usize, y: usize| {
        let dx = x.abs_diff(g.0) as f64;
        let dy = y.abs_diff(g.1) as f64;
        res * (dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy))
    };
    let si = idx(s.0, s.1);
    let gi = idx(g.0, g.1);
    gcost[si] = 0.0;
    let mut open = BinaryHeap::new();
    open.push(Node {
        f: heur(s.0, s.1),
        idx: si as u32,
    });
    let mut expanded = 0usize;
    const NB: [(i64, i64); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];
    while let Some(Node { idx: ci, .. }) = open.pop() {
        let ci = ci as usize;
        if closed[ci] {
            continue;
        }
        closed[ci] = true;
        if ci == gi {
            let mut cells = vec![(g.0, g.1)];
            let mut c = ci;
            while parent[c] != u32::MAX {
                c = parent[c] as usize;
                cells.push((c % w, c / w));
            }
            cells.reverse();
            tracing::debug!(expanded, "A* reached the goal");
            return Ok(cells);
        }
        expanded += 1;
        if expanded > grid.cfg.max_expansions {
            return Err(PlanError::SearchLimit {
                limit: grid.cfg.max_expansions,
            });
        }
        let (cx, cy) = (ci % w, ci / w);
        let cur_raw = cm.data[ci];
        // Leaving the inscribed band is allowed only from within it (a start near an obstacle).
        let cur_inscribed = cur_raw == INSCRIBED;
        for &(dx, dy) in &NB {
            let nx = cx as i64 + dx;
            let ny = cy as i64 + dy;
            if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                continue;
            }
            let (nx, ny) = (nx as usize, ny as usize);
            let ni = idx(nx, ny);
            if closed[ni] {
                continue;
            }
            let passable = |i: usize| -> Option<u8> {
                let raw = cm.data[i];
                match grid.cost(raw) {
                    Some(c) => Some(c),
                    None if cur_inscribed && raw == INSCRIBED => Some(MAX_NON_OBSTACLE),
                    None => None,
                }
            };
            let Some(c) = passable(ni) else { continue };
            let diag = dx != 0 && dy != 0;
            if diag && (passable(idx(nx, cy)).is_none() || passable(idx(cx, ny)).is_none()) {
                continue; // no corner cutting
            }
            let step = if diag {
                res * std::f64::consts::SQRT_2
            } else {
                res
            };
            let ng = gcost[ci] + step * grid.factor(c);
            if ng < gcost[ni] {
                gcost[ni] = ng;
                parent[ni] = ci as u32;
                open.push(Node {
                    f: ng + heur(nx, ny),
                    idx: ni as u32,
                });
            }
        }
    }
    Err(PlanError::Unreachable { expanded })
}

/// Weighted cost of the straight segment a -> b, `None` if it crosses an impassable cell.
fn segment_cost(grid: &Grid<'_>, a: (f64, f64), b: (f64, f64)) -> Option<f64> {
    let len = (b.0 - a.0).hypot(b.1 - a.1);
    let step = 0.5 * grid.cm.resolution;
    let n = (len / step).ceil().max(1.0) as usize;
    let ds = len / n as f64;
    let mut total = 0.0;
    for i in 0..n {
        let t = (i as f64 + 0.5) / n as f64;
        let f = grid.factor_at(a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))?;
        total += f * ds;
    }
    Some(total)
}

fn shortcut(grid: &Grid<'_>, pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = pts.len();
    // Prefix weighted cost along the cell path.
    let mut cum = vec![0.0; n];
    for i in 1..n {
        let c = segment_cost(grid, pts[i - 1], pts[i]).unwrap_or(f64::INFINITY);
        cum[i] = cum[i - 1] + c;
    }
    let max_look = ((grid.cfg.shortcut_max_length / grid.cm.resolution).ceil() as usize).max(2);
    let mut out = vec![pts[0]];
    let mut i = 0;
    while i + 1 < n {
        let mut best = i + 1;
        for j in (i + 2)..n.min(i + max_look + 1) {
            if let Some(c) = segment_cost(grid, pts[i], pts[j]) {
                if c <= (cum[j] - cum[i]) * 1.0001 {
                    best = j;
                }
            }
        }
        out.push(pts[best]);
        i = best;
    }
    out
}

/// Resamples a polyline at about `spacing` (keeps both ends).
fn resample(pts: &[(f64, f64)], spacing: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(pts.len());
    let Some(&first) = pts.first() else {
        return out;
    };
    out.push(first);
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        let n = (len / spacing).round().max(1.0) as usize;
        for k in 1..=n {
            let t = k as f64 / n as f64;
            out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
        }
    }
    out
}

fn smooth(grid: &Grid<'_>, path: &mut [(f64, f64)]) {
    let n = path.len();
    if n < 3 {
        return;
    }
    let orig = path.to_vec();
    let (wd, ws) = (grid.cfg.smooth_w_data, grid.cfg.smooth_w_smooth);
    for _ in 0..grid.cfg.smooth_iterations {
        for i in 1..n - 1 {
            let p = path[i];
            let nx =
                p.0 + wd * (orig[i].0 - p.0) + ws * (path[i - 1].0 + path[i + 1].0 - 2.0 * p.0);
            let ny =
                p.1 + wd * (orig[i].1 - p.1) + ws * (path[i - 1].1 + path[i + 1].1 - 2.0 * p.1);
            let old = grid.raw_at(p.0, p.1);
            let new = grid.raw_at(nx, ny);
            let ok = grid.factor_at(nx, ny).is_some()
                && u16::from(new) <= u16::from(old) + u16::from(grid.cfg.smooth_cost_slack);
            if ok {
                path[i] = (nx, ny);
            }
        }
    }
}

/// Length of a polyline, metres.
pub fn path_length(path: &[(f64, f64)]) -> f64 {
    path.windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .sum()
}

/// Index of the path point nearest to `p` (the first of equals; 0 for an empty path).
pub fn nearest_point_index(path: &[(f64, f64)], p: (f64, f64)) -> usize {
    let d2 = |q: &(f64, f64)| (q.0 - p.0).powi(2) + (q.1 - p.1).powi(2);
    path.iter()
        .enumerate()
        .min_by(|a, b| d2(a.1).total_cmp(&d2(b.1)))
        .map_or(0, |(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{inflate, BoxObstacle, IndoorScene};
    use crate::types::Pose2D;

    #[test]
    fn nearest_point_index_picks_the_closest_and_the_first_of_equals() {
        let path = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 0.0)];
        assert_eq!(nearest_point_index(&path, (1.9, 0.3)), 2);
        assert_eq!(nearest_point_index(&path, (1.0, 0.5)), 1);
        assert_eq!(nearest_point_index(&[], (1.0, 0.5)), 0);
    }

    fn wall_scene() -> IndoorScene {
        // A 10 x 6 m room, a wall across x = 5 from y = -3 to y = 1.5: go around its top end.
        IndoorScene {
            boxes: vec![BoxObstacle::new([5.0, -0.75], [0.2, 4.5], 0.0)],
            start: Pose2D::new(2.0, 0.0, 0.0),
            goal: Pose2D::new(8.0, 0.0, 0.0),
            bounds: [[0.0, -3.0], [10.0, 3.0]],
        }
    }

    #[test]
    fn astar_goes_around_a_wall_near_optimally() {
        let scene = wall_scene();
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        let cfg = PlannerConfig {
            cost_weight: 0.0,
            ..Default::default()
        };
        let path = plan(&cm, (2.0, 0.0), (8.0, 0.0), &cfg).expect("path");
        // Shortest path for a disc of radius 0.3 around the wall tip (5, 1.5): via (5, 1.85) or so.
        let tip = (5.0, 1.5 + 0.1 + 0.3);
        let opt = 2.0 * (3.0f64).hypot(tip.1);
        let len = path_length(&path);
        assert!(
            len >= opt * 0.98 && len <= opt * 1.06,
            "length {len:.3} vs optimal {opt:.3}"
        );
        // Never inside the inscribed band.
        for &(x, y) in &path {
            assert!(
                scene.distance(x, y) > 0.3 - 0.05,
                "({x:.2},{y:.2}) too close"
            );
        }
        // Spacing ~ resolution.
        for w in path.windows(2) {
            let d = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
            assert!(d <= 0.08, "spacing {d}");
        }
        // With the cost term the path keeps more clearance for a small length penalty.
        let path_c = plan(&cm, (2.0, 0.0), (8.0, 0.0), &PlannerConfig::default()).expect("path");
        let min_clear = |p: &[(f64, f64)]| {
            p.iter()
                .map(|&(x, y)| scene.distance(x, y))
                .fold(f64::INFINITY, f64::min)
        };
        assert!(
            min_clear(&path_c) > min_clear(&path) + 0.05,
            "{} vs {}",
            min_clear(&path_c),
            min_clear(&path)
        );
        assert!(path_length(&path_c) < opt * 1.3);
    }

    #[test]
    fn maze_takes_the_open_corridor_not_the_dead_end() {
        // Two corridors from the start area to the goal area; the direct (lower) one is closed at
        // its end, so the shortest path is the upper one: known length within a few percent.
        let walls = vec![
            BoxObstacle::new([5.0, 0.0], [6.0, 0.2], 0.0), // divider between corridors
            BoxObstacle::new([8.1, -1.5], [0.2, 3.0], 0.0), // closes the lower corridor's end
            BoxObstacle::new([5.0, 3.1], [12.0, 0.2], 0.0),
            BoxObstacle::new([5.0, -3.1], [12.0, 0.2], 0.0),
        ];
        let scene = IndoorScene {
            boxes: walls,
            start: Pose2D::new(1.0, -1.5, 0.0),
            goal: Pose2D::new(9.5, -1.5, 0.0),
            bounds: [[-1.0, -3.2], [11.0, 3.2]],
        };
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        let cfg = PlannerConfig {
            cost_weight: 0.0,
            ..Default::default()
        };
        let path = plan(&cm, (1.0, -1.5), (9.5, -1.5), &cfg).expect("path");
        // It must go through the upper corridor (y > 0 between the divider's ends)...
        let mid = path
            .iter()
            .filter(|p| p.0 > 3.0 && p.0 < 7.0)
            .collect::<Vec<_>>();
        assert!(
            !mid.is_empty() && mid.iter().all(|p| p.1 > 0.3),
            "took the dead end"
        );
        // ...around both ends of the divider (x = 2 and x = 8, clearance 0.3 + 0.1 thickness).
        let c = 0.1 + 0.3;
        let a = (2.0 - c, c);
        let b = (8.0 + c, c);
        let opt = (a.0 - 1.0f64).hypot(a.1 + 1.5) + (b.0 - a.0) + (9.5 - b.0).hypot(b.1 + 1.5);
        let len = path_length(&path);
        assert!(
            len >= opt * 0.97 && len <= opt * 1.06,
            "length {len:.3} vs {opt:.3}"
        );
    }

    #[test]
    fn goal_in_obstacle_and_unreachable_are_typed_and_bounded() {
        let scene = IndoorScene::paper();
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        let cfg = PlannerConfig::default();
        let e = plan(&cm, (0.0, 0.0), (3.5, 0.2), &cfg).unwrap_err();
        assert!(matches!(e, PlanError::GoalInObstacle { .. }), "{e}");
        let e = plan(&cm, (7.0, -0.6), (0.0, 0.0), &cfg).unwrap_err();
        assert!(matches!(e, PlanError::StartInObstacle { .. }), "{e}");
        let e = plan(&cm, (0.0, 0.0), (40.0, 0.0), &cfg).unwrap_err();
        assert!(matches!(e, PlanError::GoalOutsideMap { .. }), "{e}");
        // A closed box around the goal: unreachable, after searching the free space only.
        let mut walled = scene.clone();
        walled
            .boxes
            .push(BoxObstacle::new([13.0, 0.0], [0.2, 6.4], 0.0));
        let cm2 = inflate(&walled.distance_map(0.05), 0.3, 0.8, 3.0);
        let e = plan(&cm2, (0.0, 0.0), (14.0, 0.0), &cfg).unwrap_err();
        let PlanError::Unreachable { expanded } = e else {
            panic!("expected Unreachable, got {e}");
        };
        // The search gives up after expanding each reachable free cell at most once.
        let free = cm2
            .data
            .iter()
            .filter(|&&c| !matches!(c, UNKNOWN | LETHAL | INSCRIBED))
            .count();
        assert!(
            expanded > 0 && expanded <= free,
            "{expanded} of {free} free cells"
        );
        let lim = PlannerConfig {
            max_expansions: 1000,
            ..Default::default()
        };
        let e = plan(&cm2, (0.0, 0.0), (14.0, 0.0), &lim).unwrap_err();
        assert_eq!(e, PlanError::SearchLimit { limit: 1000 });
    }

    #[test]
    fn paper_route_plans_clear_of_obstacles() {
        let scene = IndoorScene::paper();
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        let path = plan(&cm, (0.0, 0.0), (14.0, 0.0), &PlannerConfig::default()).expect("path");
        let len = path_length(&path);
        assert!(len > 14.0 && len < 15.5, "length {len}");
        let clear = path
            .iter()
            .map(|&(x, y)| scene.distance(x, y))
            .fold(f64::INFINITY, f64::min);
        assert!(clear > 0.45, "min clearance {clear}");
    }

    #[test]
    fn lethal_start_escapes_and_goal_tolerance_moves_the_goal() {
        let scene = IndoorScene::paper();
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        // Just inside the first rhombus's corner: lethal, but free space is 0.35 m away.
        let s = (3.5 + 0.5, 0.2);
        assert_eq!(cm.at_world(s.0, s.1), LETHAL);
        let path = plan(&cm, s, (14.0, 0.0), &PlannerConfig::default()).expect("escape");
        assert_eq!(path[0], s);
        assert!(scene.distance(path[1].0, path[1].1) > 0.3 - 0.05);
        let strict = PlannerConfig {
            start_escape_radius: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            plan(&cm, s, (14.0, 0.0), &strict),
            Err(PlanError::StartInObstacle { .. })
        ));
        // Goal in the third rhombus with a 0.9 m tolerance: moved out to the nearest free cell.
        let tol = PlannerConfig {
            goal_tolerance: 0.9,
            ..Default::default()
        };
        let path = plan(&cm, (0.0, 0.0), (10.5, 0.5), &tol).expect("tolerant goal");
        let end = *path.last().expect("non-empty");
        let moved = (end.0 - 10.5).hypot(end.1 - 0.5);
        assert!(
            moved <= 0.9 + 1e-9 && scene.distance(end.0, end.1) > 0.3,
            "end {end:?}"
        );
    }

    #[test]
    fn start_in_inscribed_band_can_leave_it() {
        let scene = IndoorScene::paper();
        let cm = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
        // 0.15 m right of the first rhombus's corner.
        let s = (3.5 + 0.566 + 0.15, 0.2);
        assert_eq!(cm.at_world(s.0, s.1), INSCRIBED);
        let path = plan(&cm, s, (14.0, 0.0), &PlannerConfig::default()).expect("path");
        assert!(path_length(&path) < 12.0);
    }
}
