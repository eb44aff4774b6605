//! Procedural indoor navigation worlds: offices, serpentine corridors, warehouses and cluttered
//! rooms, each enclosed by outer walls, deterministic for a (kind, seed) and checked solvable.
//!
//! [`generate`] seeds a `ChaCha8Rng` from the seed and draws candidates from that one stream until a
//! candidate passes the solvability check or [`GenConfig::max_attempts`] run out. The check
//! ([`shortest_route`]) rasterises every box's footprint on a grid, inflates it by the robot's
//! footprint radius and searches the shortest 8-connected path from start to goal; a candidate
//! passes when start and goal are clear of every box by [`GenConfig::endpoint_clearance_m`] (and
//! by the footprint radius) and the route's length lies in [`GenConfig::route_range_m`].
//!
//! Every box counts in the check, `in_prior_map = false` ones included: a world is solvable with
//! everything in it present.
//!
//! ```
//! use quadwheel_robot::worldgen::{generate, GenConfig, WorldKind};
//! let g = generate(WorldKind::Corridor, 7, &GenConfig::default()).unwrap();
//! let text = g.to_toml_string();
//! let back = quadwheel_robot::World::from_toml_str(&text, "corridor-s7.toml").unwrap();
//! assert_eq!(back, g.world);
//! ```

use crate::world::{Ground, Pose2, World, WorldBox};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::str::FromStr;

/// Boxes whose top is below this height (m) are not obstacles to the robot.
pub const IGNORE_BELOW_M: f64 = 0.05;

/// The most cells the solvability grid may have; a larger world has no route.
pub const MAX_GRID_CELLS: usize = 1 << 24;

/// Free width (m) that the generator keeps beyond the footprint's diameter wherever it promises a
/// passage (beside furniture, pallets, corridor features).
const PASSAGE_MARGIN_M: f64 = 0.2;

/// What kind of world [`generate`] builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WorldKind {
    /// A grid of 2-4 x 1-3 rooms joined by doorways, with furniture; start and goal in rooms far
    /// apart.
    Office,
    /// A serpentine of 2-3 long, narrow legs: the route first leads away from the goal.
    Corridor,
    /// A hall with long shelf rows and pallets in the aisles that the prior map lacks.
    Warehouse,
    /// One room strewn with 10-25 boxes at random yaw, some missing from the prior map.
    Clutter,
    /// One of the four others, picked from the seed.
    Mixed,
}

impl WorldKind {
    /// Every kind, in the order of their names.
    pub const ALL: [WorldKind; 5] = [
        WorldKind::Office,
        WorldKind::Corridor,
        WorldKind::Warehouse,
        WorldKind::Clutter,
        WorldKind::Mixed,
    ];

    /// The kinds that build a world themselves (all but [`WorldKind::Mixed`]).
    pub const CONCRETE: [WorldKind; 4] = [
        WorldKind::Office,
        WorldKind::Corridor,
        WorldKind::Warehouse,
        WorldKind::Clutter,
    ];

    /// The kind's name: `office`, `corridor`, `warehouse`, `clutter` or `mixed`.
    pub fn name(self) -> &'static str {
        match self {
            WorldKind::Office => "office",
            WorldKind::Corridor => "corridor",
            WorldKind::Warehouse => "warehouse",
            WorldKind::Clutter => "clutter",
            WorldKind::Mixed => "mixed",
        }
    }
}

impl fmt::Display for WorldKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for WorldKind {
    type Err = GenError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        WorldKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| GenError::UnknownKind(s.to_string()))
    }
}

/// Errors of the world generator.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("world kind `{0}` is not one of office, corridor, warehouse, clutter, mixed")]
    UnknownKind(String),
    #[error("world generator config: `{field}` is invalid: {reason}")]
    Config { field: &'static str, reason: String },
    #[error(
        "no solvable {kind} world for seed {seed} in {attempts} attempts; the last candidate: {reason}"
    )]
    Exhausted {
        kind: WorldKind,
        seed: u64,
        attempts: u32,
        reason: String,
    },
}

/// Settings of the generator and of its solvability check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenConfig {
    /// Radius (m) of the disk that stands for the robot in the check: the trunk's half-diagonal
    /// (about 0.3 m) plus a margin.
    pub footprint_radius_m: f64,
    /// Narrowest office doorway (m); doorways are this to max(this, 1.6) m wide.
    pub min_door_width_m: f64,
    /// Ground friction is drawn uniformly from this range.
    pub friction_range: [f64; 2],
    /// Accepted lengths (m) of the route, the shortest footprint-feasible path on the check grid.
    pub route_range_m: [f64; 2],
    /// Candidates drawn per (kind, seed) before giving up.
    pub max_attempts: u32,
    /// Height (m) of walls.
    pub wall_height_m: f64,
    /// Thickness (m) of walls.
    pub wall_thickness_m: f64,
    /// Cell size (m) of the check grid.
    pub grid_resolution_m: f64,
    /// Least distance (m) from start and goal to any box.
    pub endpoint_clearance_m: f64,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig {
            footprint_radius_m: 0.35,
            min_door_width_m: 0.9,
            friction_range: [0.4, 1.0],
            route_range_m: [8.0, 40.0],
            max_attempts: 50,
            wall_height_m: 1.5,
            wall_thickness_m: 0.2,
            grid_resolution_m: 0.05,
            endpoint_clearance_m: 0.5,
        }
    }
}

impl GenConfig {
    /// Checks that every setting is usable; the error names the field.
    pub fn validate(&self) -> Result<(), GenError> {
        let bad = |field: &'static str, reason: String| Err(GenError::Config { field, reason });
        let positive = [
            ("footprint_radius_m", self.footprint_radius_m),
            ("min_door_width_m", self.min_door_width_m),
            ("wall_height_m", self.wall_height_m),
            ("wall_thickness_m", self.wall_thickness_m),
            ("grid_resolution_m", self.grid_resolution_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be > 0, got {v}"));
            }
        }
        if !(self.endpoint_clearance_m.is_finite() && self.endpoint_clearance_m >= 0.0) {
            return bad(
                "endpoint_clearance_m",
                format!("must be >= 0, got {}", self.endpoint_clearance_m),
            );
        }
        if self.grid_resolution_m > 0.5 {
            return bad(
                "grid_resolution_m",
                format!("must be at most 0.5 m, got {}", self.grid_resolution_m),
            );
        }
        if self.min_door_width_m <= 2.0 * self.footprint_radius_m {
            return bad(
                "min_door_width_m",
                format!(
                    "{} m does not pass the footprint's {} m diameter",
                    self.min_door_width_m,
                    2.0 * self.footprint_radius_m
                ),
            );
        }
        let [f0, f1] = self.friction_range;
        if !(f0.is_finite() && f1.is_finite() && f0 > 0.0 && f0 <= f1) {
            return bad(
                "friction_range",
                format!("needs 0 < low <= high, got [{f0}, {f1}]"),
            );
        }
        let [r0, r1] = self.route_range_m;
        if !(r0.is_finite() && r1.is_finite() && r0 >= 0.0 && r0 <= r1) {
            return bad(
                "route_range_m",
                format!("needs 0 <= low <= high, got [{r0}, {r1}]"),
            );
        }
        if self.max_attempts == 0 {
            return bad("max_attempts", "must be at least 1".into());
        }
        Ok(())
    }
}

/// A generated world and what the generator knows of it.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratedWorld {
    pub world: World,
    /// The kind that built it (for [`WorldKind::Mixed`], the kind it picked).
    pub kind: WorldKind,
    /// The kind asked for.
    pub requested: WorldKind,
    pub seed: u64,
    /// Length (m) of the shortest footprint-feasible route from start to goal on the check grid.
    pub route_m: f64,
    /// Candidates drawn, this one included.
    pub attempts: u32,
}

impl GeneratedWorld {
    /// The world as TOML, headed by comment lines that name kind, seed and route length.
    pub fn to_toml_string(&self) -> String {
        let w = &self.world;
        let straight = (w.goal.x - w.start.x).hypot(w.goal.y - w.start.y);
        let asked = if self.requested == self.kind {
            String::new()
        } else {
            format!(" (asked for {})", self.requested)
        };
        format!(
            "# Generated world: kind {}{asked}, seed {}.\n# Route start to goal: {:.2} m (straight line {:.2} m).\n{}",
            self.kind,
            self.seed,
            self.route_m,
            straight,
            to_toml(w)
        )
    }
}

/// The world as TOML that [`World::from_toml_str`] reads back to an equal world.
pub fn to_toml(world: &World) -> String {
    // World holds only strings, floats, bools and arrays of them: serializing cannot fail.
    toml::to_string(world).expect("a World serializes to TOML")
}

/// Builds a world of `kind` for `seed`: the same (kind, seed, cfg) gives the same world.
pub fn generate(kind: WorldKind, seed: u64, cfg: &GenConfig) -> Result<GeneratedWorld, GenError> {
    cfg.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let built = match kind {
        WorldKind::Mixed => WorldKind::CONCRETE[rng.gen_range(0..WorldKind::CONCRETE.len())],
        k => k,
    };
    let name = if kind == built {
        format!("{built}-s{seed}")
    } else {
        format!("{kind}-{built}-s{seed}")
    };
    let mut reason = String::new();
    for attempt in 1..=cfg.max_attempts {
        let candidate = match built {
            WorldKind::Office => office(&mut rng, cfg),
            WorldKind::Corridor => corridor(&mut rng, cfg),
            WorldKind::Warehouse => warehouse(&mut rng, cfg),
            WorldKind::Clutter | WorldKind::Mixed => clutter(&mut rng, cfg),
        };
        let result = candidate.and_then(|mut layout| {
            let friction = uni(&mut rng, cfg.friction_range[0], cfg.friction_range[1]);
            let start_yaw = uni(&mut rng, -PI, PI);
            let quarter = rng.gen_range(0..4u8);
            let mirror = rng.gen_bool(0.5);
            layout.start.yaw = start_yaw;
            let world = layout.finish(&name, friction, quarter, mirror);
            accept(&world, built, cfg).map(|route| (world, route))
        });
        match result {
            Ok((world, route_m)) => {
                return Ok(GeneratedWorld {
                    world,
                    kind: built,
                    requested: kind,
                    seed,
                    route_m,
                    attempts: attempt,
                })
            }
            Err(why) if kind == built => reason = why,
            Err(why) => reason = format!("{built} (picked for {kind}): {why}"),
        }
    }
    Err(GenError::Exhausted {
        kind,
        seed,
        attempts: cfg.max_attempts,
        reason,
    })
}

/// The solvability check of [`generate`]: `Ok(route length)` or why the world fails.
fn accept(world: &World, kind: WorldKind, cfg: &GenConfig) -> Result<f64, String> {
    let need = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m);
    for (what, p) in [("start", world.start), ("goal", world.goal)] {
        let c = clearance(&world.boxes, p.x, p.y);
        if c < need {
            return Err(format!(
                "{what} is {c:.2} m from the nearest box (needs {need:.2} m)"
            ));
        }
    }
    let route =
        shortest_route(world, cfg.footprint_radius_m, cfg.grid_resolution_m).ok_or_else(|| {
            format!(
                "goal unreachable with a {} m footprint radius",
                cfg.footprint_radius_m
            )
        })?;
    let [lo, hi] = cfg.route_range_m;
    if !(lo..=hi).contains(&route.length_m) {
        return Err(format!(
            "route {:.2} m is outside [{lo}, {hi}] m",
            route.length_m
        ));
    }
    if kind == WorldKind::Corridor {
        let straight = (world.goal.x - world.start.x).hypot(world.goal.y - world.start.y);
        if route.length_m < 1.5 * straight {
            return Err(format!(
                "route {:.2} m is under 1.5 x the straight line {straight:.2} m",
                route.length_m
            ));
        }
        let p = route.point_at(3.0);
        let away = (world.goal.x - p[0]).hypot(world.goal.y - p[1]);
        if away <= straight {
            return Err("the route's first 3 m do not lead away from the goal".into());
        }
    }
    Ok(route.length_m)
}

// ---------------------------------------------------------------------------------------------
// The solvability check.

/// A route on the check grid: its length and its polyline from start to goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Length (m): the grid path (8-connected, octile steps) plus the hops from the start point to
    /// its cell's centre and from the goal's cell centre to the goal point.
    pub length_m: f64,
    /// Start point, the centres of the cells passed, goal point (x, y in m).
    pub points: Vec<[f64; 2]>,
}

impl Route {
    /// The point `s` metres along the route (the goal beyond its end).
    pub fn point_at(&self, s: f64) -> [f64; 2] {
        let mut left = s.max(0.0);
        for w in self.points.windows(2) {
            let d = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            if d >= left && d > 0.0 {
                let t = left / d;
                return [
                    w[0][0] + t * (w[1][0] - w[0][0]),
                    w[0][1] + t * (w[1][1] - w[0][1]),
                ];
            }
            left -= d;
        }
        self.points.last().copied().unwrap_or([0.0, 0.0])
    }
}

/// Length (m) of the shortest path from start to goal for a disk of `radius` among the world's
/// boxes, on a grid of `resolution`; `None` when start or goal is within `radius` of a box, when
/// no path exists, when radius or resolution is not a usable number, or when the grid would exceed
/// [`MAX_GRID_CELLS`].
pub fn route_length(world: &World, radius: f64, resolution: f64) -> Option<f64> {
    shortest_route(world, radius, resolution).map(|r| r.length_m)
}

/// The shortest route of [`route_length`], with its polyline.
///
/// Every box whose top is above [`IGNORE_BELOW_M`] is an obstacle, whatever its `in_prior_map`.
/// A cell is blocked when its centre is within `radius` of a box's footprint (the exact
/// Minkowski sum of the rotated rectangle and the disk) or lies outside the grid, which spans the
/// boxes and the two end points with a margin. Diagonal steps do not cut blocked corners. The grid
/// path overestimates the free-space shortest path by at most about 8 %.
pub fn shortest_route(world: &World, radius: f64, resolution: f64) -> Option<Route> {
    if !(radius.is_finite() && radius >= 0.0 && resolution.is_finite() && resolution > 0.0) {
        return None;
    }
    let (start, goal) = ([world.start.x, world.start.y], [world.goal.x, world.goal.y]);
    for p in [start, goal] {
        if !(p[0].is_finite() && p[1].is_finite()) || clearance(&world.boxes, p[0], p[1]) <= radius
        {
            return None;
        }
    }
    let grid = Grid::new(&world.boxes, start, goal, radius, resolution)?;
    grid.search(start, goal)
}

/// Distance (m) from (x, y) to the nearest obstacle box's footprint; 0 inside one, infinite with
/// none.
pub fn clearance(boxes: &[WorldBox], x: f64, y: f64) -> f64 {
    boxes
        .iter()
        .filter(|b| is_obstacle(b))
        .map(|b| footprint_distance(b, x, y))
        .fold(f64::INFINITY, f64::min)
}

fn is_obstacle(b: &WorldBox) -> bool {
    b.center[2] + 0.5 * b.size[2] > IGNORE_BELOW_M
}

/// Distance from (x, y) to the box's rotated footprint rectangle (0 inside).
fn footprint_distance(b: &WorldBox, x: f64, y: f64) -> f64 {
    let (s, c) = b.yaw.sin_cos();
    let (dx, dy) = (x - b.center[0], y - b.center[1]);
    let lx = c * dx + s * dy;
    let ly = -s * dx + c * dy;
    let ex = (lx.abs() - 0.5 * b.size[0]).max(0.0);
    let ey = (ly.abs() - 0.5 * b.size[1]).max(0.0);
    ex.hypot(ey)
}

/// Half extents of the box's footprint's axis-aligned bounding box.
fn aabb_half(b: &WorldBox) -> (f64, f64) {
    let (s, c) = b.yaw.sin_cos();
    let (hx, hy) = (0.5 * b.size[0], 0.5 * b.size[1]);
    (c.abs() * hx + s.abs() * hy, s.abs() * hx + c.abs() * hy)
}

/// The inflated occupancy grid of the check.
struct Grid {
    x0: f64,
    y0: f64,
    res: f64,
    nx: usize,
    ny: usize,
    blocked: Vec<bool>,
}

impl Grid {
    fn new(
        boxes: &[WorldBox],
        start: [f64; 2],
        goal: [f64; 2],
        radius: f64,
        res: f64,
    ) -> Option<Grid> {
        let obstacles: Vec<&WorldBox> = boxes.iter().filter(|b| is_obstacle(b)).collect();
        let (mut xmin, mut xmax) = (start[0].min(goal[0]), start[0].max(goal[0]));
        let (mut ymin, mut ymax) = (start[1].min(goal[1]), start[1].max(goal[1]));
        for b in &obstacles {
            let (ax, ay) = aabb_half(b);
            xmin = xmin.min(b.center[0] - ax);
            xmax = xmax.max(b.center[0] + ax);
            ymin = ymin.min(b.center[1] - ay);
            ymax = ymax.max(b.center[1] + ay);
        }
        let margin = radius + 2.0 * res;
        let (x0, y0) = (xmin - margin, ymin - margin);
        let nxf = ((xmax + margin - x0) / res).ceil();
        let nyf = ((ymax + margin - y0) / res).ceil();
        if !(nxf.is_finite() && nyf.is_finite()) || nxf * nyf > MAX_GRID_CELLS as f64 {
            return None;
        }
        let (nx, ny) = (nxf as usize, nyf as usize);
        let mut blocked = vec![false; nx * ny];
        let r2 = radius * radius;
        for b in obstacles {
            let (ax, ay) = aabb_half(b);
            let (ax, ay) = (ax + radius, ay + radius);
            let cell = |v: f64, o: f64, n: usize| (((v - o) / res - 0.5).max(0.0) as usize).min(n);
            let (i0, i1) = (
                cell(b.center[0] - ax, x0, nx),
                (cell(b.center[0] + ax, x0, nx) + 2).min(nx),
            );
            let (j0, j1) = (
                cell(b.center[1] - ay, y0, ny),
                (cell(b.center[1] + ay, y0, ny) + 2).min(ny),
            );
            let (s, c) = b.yaw.sin_cos();
            let (hx, hy) = (0.5 * b.size[0], 0.5 * b.size[1]);
            for j in j0..j1 {
                let dy = y0 + (j as f64 + 0.5) * res - b.center[1];
                for i in i0..i1 {
                    let dx = x0 + (i as f64 + 0.5) * res - b.center[0];
                    let ex = ((c * dx + s * dy).abs() - hx).max(0.0);
                    let ey = ((-s * dx + c * dy).abs() - hy).max(0.0);
                    if ex * ex + ey * ey <= r2 {
                        blocked[j * nx + i] = true;
                    }
                }
            }
        }
        Some(Grid {
            x0,
            y0,
            res,
            nx,
            ny,
            blocked,
        })
    }

    fn centre(&self, idx: usize) -> [f64; 2] {
        let (i, j) = (idx % self.nx, idx / self.nx);
        [
            self.x0 + (i as f64 + 0.5) * self.res,
            self.y0 + (j as f64 + 0.5) * self.res,
        ]
    }

    /// The free cell nearest to `p` among its own and the 8 around it.
    fn free_cell_near(&self, p: [f64; 2]) -> Option<usize> {
        let i = ((p[0] - self.x0) / self.res).floor() as i64;
        let j = ((p[1] - self.y0) / self.res).floor() as i64;
        let mut best: Option<(f64, usize)> = None;
        for dj in -1..=1 {
            for di in -1..=1 {
                let (ci, cj) = (i + di, j + dj);
                if ci < 0 || cj < 0 || ci >= self.nx as i64 || cj >= self.ny as i64 {
                    continue;
                }
                let idx = cj as usize * self.nx + ci as usize;
                if self.blocked[idx] {
                    continue;
                }
                let c = self.centre(idx);
                let d = (c[0] - p[0]).hypot(c[1] - p[1]);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, idx));
                }
            }
        }
        best.map(|(_, idx)| idx)
    }

    /// A* from the cell of `start` to the cell of `goal`, octile heuristic and costs.
    fn search(&self, start: [f64; 2], goal: [f64; 2]) -> Option<Route> {
        let s = self.free_cell_near(start)?;
        let t = self.free_cell_near(goal)?;
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let (ti, tj) = ((t % self.nx) as i64, (t / self.nx) as i64);
        let diag = std::f32::consts::SQRT_2;
        let h = |idx: usize| -> f32 {
            let di = ((idx % self.nx) as i64 - ti).unsigned_abs() as f32;
            let dj = ((idx / self.nx) as i64 - tj).unsigned_abs() as f32;
            di.max(dj) + (diag - 1.0) * di.min(dj)
        };
        let n = self.blocked.len();
        let mut g = vec![f32::INFINITY; n];
        let mut parent = vec![u32::MAX; n];
        let mut closed = vec![false; n];
        let mut heap = BinaryHeap::new();
        g[s] = 0.0;
        // Non-negative finite f32s order as their bit patterns.
        heap.push(Reverse((h(s).to_bits(), s as u32)));
        const STEPS: [(i64, i64, f32); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, std::f32::consts::SQRT_2),
            (1, -1, std::f32::consts::SQRT_2),
            (-1, 1, std::f32::consts::SQRT_2),
            (-1, -1, std::f32::consts::SQRT_2),
        ];
        let mut found = false;
        while let Some(Reverse((_, u))) = heap.pop() {
            let u = u as usize;
            if closed[u] {
                continue;
            }
            closed[u] = true;
            if u == t {
                found = true;
                break;
            }
            let (ui, uj) = ((u % self.nx) as i64, (u / self.nx) as i64);
            for (di, dj, cost) in STEPS {
                let (vi, vj) = (ui + di, uj + dj);
                if vi < 0 || vj < 0 || vi >= nx || vj >= ny {
                    continue;
                }
                let v = (vj * nx + vi) as usize;
                if self.blocked[v] || closed[v] {
                    continue;
                }
                if di != 0
                    && dj != 0
                    && (self.blocked[(uj * nx + vi) as usize]
                        || self.blocked[(vj * nx + ui) as usize])
                {
                    continue;
                }
                let gv = g[u] + cost;
                if gv < g[v] {
                    g[v] = gv;
                    parent[v] = u as u32;
                    heap.push(Reverse(((gv + h(v)).to_bits(), v as u32)));
                }
            }
        }
        if !found {
            return None;
        }
        let mut cells = vec![t];
        let mut c = t;
        while c != s {
            c = parent[c] as usize;
            cells.push(c);
        }
        cells.reverse();
        let mut points = Vec::with_capacity(cells.len() + 2);
        points.push(start);
        points.extend(cells.iter().map(|&c| self.centre(c)));
        points.push(goal);
        let (cs, ct) = (self.centre(s), self.centre(t));
        let length_m = f64::from(g[t]) * self.res
            + (cs[0] - start[0]).hypot(cs[1] - start[1])
            + (ct[0] - goal[0]).hypot(ct[1] - goal[1]);
        Some(Route { length_m, points })
    }
}

// ---------------------------------------------------------------------------------------------
// The builders. Each lays its world out in its own frame, the free floor of the enclosure from
// (0, 0) to (lx, ly) (walls' inner faces on its edges); `Layout::finish` centres it, turns it by a
// quarter turns, maybe mirrors it and rounds it to millimetres.

/// A world under construction.
struct Layout {
    boxes: Vec<WorldBox>,
    start: Pose2,
    goal: Pose2,
    t: f64,
    h: f64,
}

impl Layout {
    fn new(cfg: &GenConfig) -> Layout {
        Layout {
            boxes: Vec::new(),
            start: Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            goal: Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            t: cfg.wall_thickness_m,
            h: cfg.wall_height_m,
        }
    }

    /// A wall along x from x0 to x1 (its ends), centred on y.
    fn wall_x(&mut self, x0: f64, x1: f64, y: f64) {
        if x1 - x0 > 1e-6 {
            let h = self.h;
            self.block([0.5 * (x0 + x1), y], [x1 - x0, self.t, h], 0.0, true);
        }
    }

    /// A wall along y from y0 to y1 (its ends), centred on x.
    fn wall_y(&mut self, x: f64, y0: f64, y1: f64) {
        if y1 - y0 > 1e-6 {
            let h = self.h;
            self.block([x, 0.5 * (y0 + y1)], [self.t, y1 - y0, h], 0.0, true);
        }
    }

    /// Outer walls whose inner faces bound the floor (0, 0)-(lx, ly).
    fn enclose(&mut self, lx: f64, ly: f64) {
        let t = self.t;
        self.wall_x(-t, lx + t, -0.5 * t);
        self.wall_x(-t, lx + t, ly + 0.5 * t);
        self.wall_y(-0.5 * t, 0.0, ly);
        self.wall_y(lx + 0.5 * t, 0.0, ly);
    }

    /// An upright box standing on the floor.
    fn block(&mut self, c: [f64; 2], size: [f64; 3], yaw: f64, in_prior_map: bool) {
        self.boxes.push(WorldBox {
            center: [c[0], c[1], 0.5 * size[2]],
            size,
            yaw,
            in_prior_map,
        });
    }

    /// The world: centred on the origin, turned by `quarter` quarter turns after mirroring x when
    /// `mirror`, every number rounded (mm, 0.1 mrad, friction to 0.001).
    fn finish(self, name: &str, friction: f64, quarter: u8, mirror: bool) -> World {
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for b in &self.boxes {
            let (ax, ay) = aabb_half(b);
            xmin = xmin.min(b.center[0] - ax);
            xmax = xmax.max(b.center[0] + ax);
            ymin = ymin.min(b.center[1] - ay);
            ymax = ymax.max(b.center[1] + ay);
        }
        let (ox, oy) = if xmin.is_finite() && ymin.is_finite() {
            (mm(0.5 * (xmin + xmax)), mm(0.5 * (ymin + ymax)))
        } else {
            (0.0, 0.0)
        };
        let map = |x: f64, y: f64| -> [f64; 2] {
            let (x, y) = (x - ox, y - oy);
            let x = if mirror { -x } else { x };
            match quarter % 4 {
                0 => [x, y],
                1 => [-y, x],
                2 => [-x, -y],
                _ => [y, -x],
            }
        };
        let heading = |yaw: f64| -> f64 {
            let yaw = if mirror { PI - yaw } else { yaw };
            wrap(yaw + f64::from(quarter % 4) * FRAC_PI_2)
        };
        let boxes = self
            .boxes
            .iter()
            .map(|b| {
                let c = map(b.center[0], b.center[1]);
                let (sx, sy) = if quarter % 2 == 1 {
                    (b.size[1], b.size[0])
                } else {
                    (b.size[0], b.size[1])
                };
                let yaw = if mirror { -b.yaw } else { b.yaw };
                WorldBox {
                    center: [mm(c[0]), mm(c[1]), mm(b.center[2])],
                    size: [mm(sx), mm(sy), mm(b.size[2])],
                    yaw: round_to(yaw, 1e4),
                    in_prior_map: b.in_prior_map,
                }
            })
            .collect();
        let pose = |p: Pose2| {
            let c = map(p.x, p.y);
            Pose2 {
                x: mm(c[0]),
                y: mm(c[1]),
                yaw: round_to(heading(p.yaw), 1e4),
            }
        };
        let mut goal = pose(self.goal);
        goal.yaw = 0.0;
        World {
            name: name.to_string(),
            start: pose(self.start),
            goal,
            ground: Ground {
                friction: round_to(friction, 1e3),
            },
            boxes,
        }
    }
}

fn round_to(v: f64, scale: f64) -> f64 {
    // `+ 0.0` turns -0.0 into 0.0.
    (v * scale).round() / scale + 0.0
}

fn mm(v: f64) -> f64 {
    round_to(v, 1e3)
}

/// The angle in [-pi, pi).
fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Uniform in [lo, hi) (lo when the range is empty).
fn uni(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.gen_range(lo..hi)
    } else {
        lo
    }
}

/// An axis-aligned rectangle on the floor: centre and half extents.
#[derive(Clone, Copy)]
struct Rect {
    c: [f64; 2],
    h: [f64; 2],
}

impl Rect {
    /// Euclidean gap between two rectangles (0 when they overlap).
    fn gap(&self, o: &Rect) -> f64 {
        let ex = ((self.c[0] - o.c[0]).abs() - self.h[0] - o.h[0]).max(0.0);
        let ey = ((self.c[1] - o.c[1]).abs() - self.h[1] - o.h[1]).max(0.0);
        ex.hypot(ey)
    }

    fn dist(&self, p: [f64; 2]) -> f64 {
        self.gap(&Rect {
            c: p,
            h: [0.0, 0.0],
        })
    }
}

fn pose(x: f64, y: f64) -> Pose2 {
    Pose2 { x, y, yaw: 0.0 }
}

/// Office: a grid of rooms joined by doorways along a random spanning tree plus a few more.
fn office(rng: &mut ChaCha8Rng, cfg: &GenConfig) -> Result<Layout, String> {
    let mut l = Layout::new(cfg);
    let t = l.t;
    let (nx, ny) = (rng.gen_range(2..=4usize), rng.gen_range(1..=3usize));
    // xs[i]: centreline of the wall left of column i (outer walls' inner faces at 0 and the end).
    let mut xs = vec![-0.5 * t];
    for _ in 0..nx {
        let w = uni(rng, 3.5, 6.0);
        let last = xs[xs.len() - 1];
        xs.push(last + w);
    }
    let mut ys = vec![-0.5 * t];
    for _ in 0..ny {
        let w = uni(rng, 3.5, 6.0);
        let last = ys[ys.len() - 1];
        ys.push(last + w);
    }
    let (lx, ly) = (xs[nx] - 0.5 * t, ys[ny] - 0.5 * t);
    l.enclose(lx, ly);
    let room = |i: usize, j: usize| j * nx + i;
    // Interior floor of a room: [x0, x1] x [y0, y1].
    let interior = |r: usize| {
        let (i, j) = (r % nx, r / nx);
        (
            xs[i] + 0.5 * t,
            xs[i + 1] - 0.5 * t,
            ys[j] + 0.5 * t,
            ys[j + 1] - 0.5 * t,
        )
    };

    // Shared walls: (room a, room b, vertical?, fixed coordinate, span from, span to).
    let mut edges: Vec<(usize, usize, bool, f64, f64, f64)> = Vec::new();
    for (j, y) in ys.windows(2).enumerate() {
        for (i, &x) in xs.iter().enumerate().take(nx).skip(1) {
            edges.push((room(i - 1, j), room(i, j), true, x, y[0], y[1]));
        }
    }
    for (j, &y) in ys.iter().enumerate().take(ny).skip(1) {
        for (i, x) in xs.windows(2).enumerate() {
            edges.push((room(i, j - 1), room(i, j), false, y, x[0], x[1]));
        }
    }
    edges.shuffle(rng);
    let mut parent: Vec<usize> = (0..nx * ny).collect();
    fn root(p: &mut [usize], mut a: usize) -> usize {
        while p[a] != a {
            p[a] = p[p[a]];
            a = p[a];
        }
        a
    }
    let door_max = cfg.min_door_width_m.max(1.6);
    let door_min = cfg.min_door_width_m + 0.002; // rounding to mm never narrows below the minimum
                                                 // Doorways: (room a, room b, centre, width).
    let mut doors: Vec<(usize, usize, [f64; 2], f64)> = Vec::new();
    for &(a, b, vertical, fixed, from, to) in &edges {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        let tree = ra != rb;
        if tree {
            parent[ra] = rb;
        }
        let door = tree || rng.gen_bool(0.3);
        // The span between the faces of the walls across its ends, less a margin at each corner.
        let (lo, hi) = (from + 0.5 * t + 0.2, to - 0.5 * t - 0.2);
        let piece = |l: &mut Layout, p0: f64, p1: f64| {
            if vertical {
                l.wall_y(fixed, p0, p1)
            } else {
                l.wall_x(p0, p1, fixed)
            }
        };
        if door && hi - lo >= door_min {
            let w = uni(rng, door_min, door_max.min(hi - lo).max(door_min));
            let c = uni(rng, lo + 0.5 * w, hi - 0.5 * w);
            piece(&mut l, from - 0.5 * t, c - 0.5 * w);
            piece(&mut l, c + 0.5 * w, to + 0.5 * t);
            let centre = if vertical { [fixed, c] } else { [c, fixed] };
            doors.push((a, b, centre, w));
        } else {
            if tree {
                return Err("a wall too short for a doorway".into());
            }
            piece(&mut l, from - 0.5 * t, to + 0.5 * t);
        }
    }

    // Start and goal: in rooms as far apart as the grid allows.
    let rooms = nx * ny;
    let sr = rng.gen_range(0..rooms);
    let grid_dist = |a: usize, b: usize| (a % nx).abs_diff(b % nx) + (a / nx).abs_diff(b / nx);
    let far = (0..rooms).map(|r| grid_dist(sr, r)).max().unwrap_or(0);
    let goal_rooms: Vec<usize> = (0..rooms).filter(|&r| grid_dist(sr, r) == far).collect();
    let gr = *goal_rooms.choose(rng).ok_or("no goal room")?;
    if gr == sr {
        return Err("one room only".into());
    }
    let m = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m) + 0.15;
    let mut point_in = |r: usize| {
        let (x0, x1, y0, y1) = interior(r);
        [uni(rng, x0 + m, x1 - m), uni(rng, y0 + m, y1 - m)]
    };
    let (sp, gp) = (point_in(sr), point_in(gr));
    l.start = pose(sp[0], sp[1]);
    l.goal = pose(gp[0], gp[1]);

    // Furniture: a few boxes per room, each hugging walls or standing free, clear of doorways, of
    // the start and goal and of each other.
    let gap = 2.0 * cfg.footprint_radius_m + PASSAGE_MARGIN_M;
    let keep_off = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m) + 0.3;
    for r in 0..rooms {
        let (x0, x1, y0, y1) = interior(r);
        let mut placed: Vec<Rect> = Vec::new();
        let count = rng.gen_range(0..=2usize);
        for _ in 0..count {
            for _try in 0..10 {
                let size = [uni(rng, 0.4, 1.2), uni(rng, 0.4, 1.2), uni(rng, 0.4, 1.2)];
                let h = [0.5 * size[0], 0.5 * size[1]];
                let mut axis = |lo: f64, hi: f64, half: f64| match rng.gen_range(0..3u8) {
                    0 => lo + 0.05 + half,
                    1 => hi - 0.05 - half,
                    _ => {
                        let (a, b) = (lo + gap + half, hi - gap - half);
                        if b > a {
                            uni(rng, a, b)
                        } else {
                            lo + 0.05 + half
                        }
                    }
                };
                let c = [axis(x0, x1, h[0]), axis(y0, y1, h[1])];
                let rect = Rect { c, h };
                let clear_of_doors = doors
                    .iter()
                    .filter(|d| d.0 == r || d.1 == r)
                    .all(|d| rect.dist(d.2) >= 0.5 * d.3 + gap);
                let clear_of_ends = rect.dist(sp) >= keep_off && rect.dist(gp) >= keep_off;
                let clear_of_others = placed.iter().all(|o| o.gap(&rect) >= gap);
                if clear_of_doors && clear_of_ends && clear_of_others {
                    placed.push(rect);
                    l.block(c, size, 0.0, true);
                    break;
                }
            }
        }
    }
    Ok(l)
}

/// Corridor: a serpentine of 2-3 legs split by long dividing walls; the start is near the closed
/// end of the first leg and the goal behind it in the last, so the route first leads away.
fn corridor(rng: &mut ChaCha8Rng, cfg: &GenConfig) -> Result<Layout, String> {
    let mut l = Layout::new(cfg);
    let t = l.t;
    let legs = rng.gen_range(2..=3usize);
    let w = uni(rng, 1.6, 2.5);
    let len = uni(rng, 15.0, 18.0);
    let pitch = w + t;
    let ly = legs as f64 * pitch - t;
    l.enclose(len, ly);
    // Divider k lies between legs k and k + 1; even ones open at the far (x = len) end.
    for k in 0..legs - 1 {
        let y = k as f64 * pitch + w + 0.5 * t;
        let opening = uni(rng, w, w + 0.5);
        if k % 2 == 0 {
            l.wall_x(-t, len - opening, y);
        } else {
            l.wall_x(opening, len + t, y);
        }
    }
    let need = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m);
    let jitter = (0.5 * w - need - 0.05).max(0.0);
    let sx = uni(rng, 1.5, 4.0);
    let sy = 0.5 * w + uni(rng, -jitter, jitter);
    let gx = uni(rng, need + 0.2, sx - 1.0);
    let gy = (legs - 1) as f64 * pitch + 0.5 * w + uni(rng, -jitter, jitter);
    l.start = pose(sx, sy);
    l.goal = pose(gx, gy);
    // Few features: up to two shallow boxes against the walls, mid-leg.
    let keep_off = need + 0.3;
    for _ in 0..rng.gen_range(0..=2usize) {
        let leg = rng.gen_range(0..legs) as f64;
        let size = [uni(rng, 0.3, 0.6), uni(rng, 0.2, 0.4), uni(rng, 0.5, 1.5)];
        let x = uni(rng, w + 1.0, len - w - 1.0);
        let y = if rng.gen_bool(0.5) {
            leg * pitch + 0.5 * size[1]
        } else {
            leg * pitch + w - 0.5 * size[1]
        };
        let rect = Rect {
            c: [x, y],
            h: [0.5 * size[0], 0.5 * size[1]],
        };
        if rect.dist([sx, sy]) >= keep_off && rect.dist([gx, gy]) >= keep_off {
            l.block([x, y], size, 0.0, true);
        }
    }
    Ok(l)
}

/// Warehouse: a hall with one or two banks of long shelf rows and pallets, mostly unmapped, in the
/// aisles and along the walls, never closing a passage.
fn warehouse(rng: &mut ChaCha8Rng, cfg: &GenConfig) -> Result<Layout, String> {
    const SHELF_DEPTH: f64 = 1.0;
    const SHELF_HEIGHT: f64 = 2.0;
    const MAIN_AISLE: f64 = 2.5;
    let mut l = Layout::new(cfg);
    let lx = uni(rng, 20.0, 35.0);
    let ly = uni(rng, 12.0, 20.0);
    l.enclose(lx, ly);
    let aisle = uni(rng, 1.8, 3.0);
    let mut rows = rng.gen_range(2..=4usize);
    let block_h = |n: usize| n as f64 * SHELF_DEPTH + (n - 1) as f64 * aisle;
    while rows > 2 && block_h(rows) + 2.0 * MAIN_AISLE > ly {
        rows -= 1;
    }
    let by0 = uni(rng, MAIN_AISLE, ly - MAIN_AISLE - block_h(rows));
    // Row k spans y in [row_y(k), row_y(k) + depth].
    let row_y = |k: usize| by0 + k as f64 * (SHELF_DEPTH + aisle);
    // Banks along x, with cross aisles of at least MAIN_AISLE before, between and after them.
    let two = lx - 3.0 * MAIN_AISLE >= 16.0 && rng.gen_bool(0.7);
    let banks = if two { 2 } else { 1 };
    let max_len = ((lx - (banks + 1) as f64 * MAIN_AISLE) / banks as f64).min(14.0);
    let lens: Vec<f64> = (0..banks).map(|_| uni(rng, 8.0, max_len)).collect();
    let spare = lx - lens.iter().sum::<f64>() - (banks + 1) as f64 * MAIN_AISLE;
    let shares: Vec<f64> = (0..=banks).map(|_| uni(rng, 0.0, 1.0)).collect();
    let total: f64 = shares.iter().sum::<f64>().max(1e-9);
    let gaps: Vec<f64> = shares
        .iter()
        .map(|s| MAIN_AISLE + spare.max(0.0) * s / total)
        .collect();
    // Bank b spans x in [bank_x[b], bank_x[b] + lens[b]].
    let mut bank_x = Vec::with_capacity(banks);
    let mut x = 0.0;
    for b in 0..banks {
        x += gaps[b];
        bank_x.push(x);
        x += lens[b];
    }
    for b in 0..banks {
        for k in 0..rows {
            l.block(
                [bank_x[b] + 0.5 * lens[b], row_y(k) + 0.5 * SHELF_DEPTH],
                [lens[b], SHELF_DEPTH, SHELF_HEIGHT],
                0.0,
                true,
            );
        }
    }

    // Start in an aisle of the first bank or in the first cross aisle; goal in an aisle of the last
    // bank or in the last cross aisle.
    let need = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m);
    let m = need + 0.1;
    let jitter = (0.5 * aisle - m).max(0.0);
    let in_aisle = |rng: &mut ChaCha8Rng, b: usize| {
        let k = rng.gen_range(0..rows - 1);
        [
            uni(rng, bank_x[b] + 1.0, bank_x[b] + lens[b] - 1.0),
            row_y(k) + SHELF_DEPTH + 0.5 * aisle + uni(rng, -jitter, jitter),
        ]
    };
    let start = if rng.gen_bool(0.4) {
        in_aisle(rng, 0)
    } else {
        [uni(rng, m, gaps[0] - m), uni(rng, m, ly - m)]
    };
    let last = banks - 1;
    let goal = if rng.gen_bool(0.5) {
        in_aisle(rng, last)
    } else {
        let x0 = bank_x[last] + lens[last];
        [uni(rng, x0 + m, lx - m), uni(rng, m, ly - m)]
    };
    l.start = pose(start[0], start[1]);
    l.goal = pose(goal[0], goal[1]);

    // Pallets: hugging a shelf face inside an aisle, or an outer wall, each leaving a passage of at
    // least `gap` beside it and `gap` to every other pallet.
    let gap = 2.0 * cfg.footprint_radius_m + PASSAGE_MARGIN_M;
    let keep_off = need + 0.3;
    let mut pallets: Vec<Rect> = Vec::new();
    let count = rng.gen_range(2..=6usize);
    for _ in 0..count {
        for _try in 0..15 {
            let mut size = [uni(rng, 0.8, 1.2), uni(rng, 0.8, 1.2), uni(rng, 0.3, 1.4)];
            let c = if rng.gen_bool(0.75) {
                let depth_max = (aisle - gap - 0.05).min(1.2);
                if depth_max < 0.8 {
                    continue;
                }
                size[1] = uni(rng, 0.8, depth_max);
                let b = rng.gen_range(0..banks);
                let k = rng.gen_range(0..rows - 1);
                let x = uni(
                    rng,
                    bank_x[b] + 0.3 + 0.5 * size[0],
                    bank_x[b] + lens[b] - 0.3 - 0.5 * size[0],
                );
                let lo = row_y(k) + SHELF_DEPTH;
                let y = if rng.gen_bool(0.5) {
                    lo + 0.05 + 0.5 * size[1]
                } else {
                    lo + aisle - 0.05 - 0.5 * size[1]
                };
                [x, y]
            } else {
                // Along an outer wall: the hall margin (>= MAIN_AISLE) less the pallet leaves > gap.
                match rng.gen_range(0..4u8) {
                    0 => [uni(rng, 1.0, lx - 1.0), 0.05 + 0.5 * size[1]],
                    1 => [uni(rng, 1.0, lx - 1.0), ly - 0.05 - 0.5 * size[1]],
                    2 => [0.05 + 0.5 * size[0], uni(rng, 1.0, ly - 1.0)],
                    _ => [lx - 0.05 - 0.5 * size[0], uni(rng, 1.0, ly - 1.0)],
                }
            };
            let rect = Rect {
                c,
                h: [0.5 * size[0], 0.5 * size[1]],
            };
            let clear = rect.dist(start) >= keep_off
                && rect.dist(goal) >= keep_off
                && pallets.iter().all(|o| o.gap(&rect) >= gap);
            if clear {
                // The first pallet is always unmapped; the others mostly.
                let in_prior = !pallets.is_empty() && rng.gen_bool(0.3);
                pallets.push(rect);
                l.block(c, size, 0.0, in_prior);
                break;
            }
        }
    }
    if pallets.is_empty() {
        return Err("no pallet could be placed".into());
    }
    Ok(l)
}

/// Clutter: one room with 10-25 boxes at random yaw (fewer in small rooms: about one per 4 m^2),
/// some unmapped; start and goal near opposite corners.
fn clutter(rng: &mut ChaCha8Rng, cfg: &GenConfig) -> Result<Layout, String> {
    let mut l = Layout::new(cfg);
    let (lx, ly) = (uni(rng, 8.0, 14.0), uni(rng, 8.0, 14.0));
    l.enclose(lx, ly);
    let need = cfg.endpoint_clearance_m.max(cfg.footprint_radius_m);
    let m = need + 0.2;
    let start = [uni(rng, m, m + 1.5), uni(rng, m, m + 1.5)];
    let goal = [lx - uni(rng, m, m + 1.5), ly - uni(rng, m, m + 1.5)];
    l.start = pose(start[0], start[1]);
    l.goal = pose(goal[0], goal[1]);
    let most = ((lx * ly / 4.0) as usize).clamp(10, 25);
    let count = rng.gen_range(10..=most);
    let keep_off = need + 0.3;
    // Placed boxes' bounding circles: centre and radius.
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    for _ in 0..count {
        for _try in 0..30 {
            let size = [uni(rng, 0.3, 1.0), uni(rng, 0.3, 1.0), uni(rng, 0.3, 1.0)];
            let yaw = uni(rng, 0.0, PI);
            let r = 0.5 * size[0].hypot(size[1]);
            let c = [uni(rng, r, lx - r), uni(rng, r, ly - r)];
            let b = WorldBox {
                center: [c[0], c[1], 0.5 * size[2]],
                size,
                yaw,
                in_prior_map: true,
            };
            let clear = footprint_distance(&b, start[0], start[1]) >= keep_off
                && footprint_distance(&b, goal[0], goal[1]) >= keep_off
                && placed
                    .iter()
                    .all(|(o, orad)| (o[0] - c[0]).hypot(o[1] - c[1]) >= r + orad);
            if clear {
                placed.push((c, r));
                let in_prior = !rng.gen_bool(0.3);
                l.block(c, size, yaw, in_prior);
                break;
            }
        }
    }
    Ok(l)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SEEDS: std::ops::Range<u64> = 0..5;

    fn gen(kind: WorldKind, seed: u64) -> GeneratedWorld {
        generate(kind, seed, &GenConfig::default())
            .unwrap_or_else(|e| panic!("{kind} seed {seed}: {e}"))
    }

    #[test]
    fn every_kind_parses_back_and_is_solvable() {
        let cfg = GenConfig::default();
        for kind in WorldKind::ALL {
            for seed in SEEDS {
                let g = gen(kind, seed);
                let text = g.to_toml_string();
                let back = World::from_toml_str(&text, "generated.toml")
                    .unwrap_or_else(|e| panic!("{kind} seed {seed}: {e}\n{text}"));
                assert_eq!(back, g.world, "{kind} seed {seed}");
                assert_ne!(g.kind, WorldKind::Mixed);
                if kind != WorldKind::Mixed {
                    assert_eq!(g.kind, kind);
                }
                let route = route_length(&back, cfg.footprint_radius_m, cfg.grid_resolution_m)
                    .unwrap_or_else(|| panic!("{kind} seed {seed}: no route"));
                assert!((route - g.route_m).abs() < 1e-9, "{kind} seed {seed}");
                let [lo, hi] = cfg.route_range_m;
                assert!((lo..=hi).contains(&route), "{kind} seed {seed}: {route}");
                let [f0, f1] = cfg.friction_range;
                assert!((f0..=f1).contains(&back.ground.friction));
                let need = cfg.endpoint_clearance_m;
                assert!(clearance(&back.boxes, back.start.x, back.start.y) >= need);
                assert!(clearance(&back.boxes, back.goal.x, back.goal.y) >= need);
                assert!(text.starts_with("# Generated world"), "{text}");
                assert!(text.contains(&format!("seed {seed}")), "{text}");
            }
        }
    }

    #[test]
    fn same_seed_same_world_other_seed_other_world() {
        for kind in WorldKind::ALL {
            let worlds: Vec<GeneratedWorld> = SEEDS.map(|s| gen(kind, s)).collect();
            for (s, g) in SEEDS.zip(&worlds) {
                assert_eq!(gen(kind, s).to_toml_string(), g.to_toml_string());
            }
            for a in 0..worlds.len() {
                for b in a + 1..worlds.len() {
                    assert_ne!(worlds[a].world.boxes, worlds[b].world.boxes, "{kind}");
                    assert_ne!(worlds[a].to_toml_string(), worlds[b].to_toml_string());
                }
            }
        }
    }

    #[test]
    fn world_names_say_kind_and_seed() {
        assert_eq!(gen(WorldKind::Office, 17).world.name, "office-s17");
        let m = gen(WorldKind::Mixed, 17);
        assert_eq!(m.world.name, format!("mixed-{}-s17", m.kind));
    }

    #[test]
    fn mixed_picks_every_kind() {
        let mut seen: Vec<WorldKind> = (0..40).map(|s| gen(WorldKind::Mixed, s).kind).collect();
        seen.sort_by_key(|k| k.name());
        seen.dedup();
        assert_eq!(seen.len(), 4, "{seen:?}");
    }

    #[test]
    fn corridor_route_leads_away_from_the_goal_first() {
        let cfg = GenConfig::default();
        for seed in SEEDS {
            let w = gen(WorldKind::Corridor, seed).world;
            let r = shortest_route(&w, cfg.footprint_radius_m, cfg.grid_resolution_m)
                .expect("solvable");
            let straight = (w.goal.x - w.start.x).hypot(w.goal.y - w.start.y);
            let p = r.point_at(3.0);
            let after_3m = (w.goal.x - p[0]).hypot(w.goal.y - p[1]);
            assert!(after_3m > straight, "seed {seed}: {after_3m} vs {straight}");
            assert!(r.length_m >= 1.5 * straight, "seed {seed}");
            // Long corridors: the enclosure spans at least 15 m.
            let long = w
                .boxes
                .iter()
                .map(|b| b.size[0].max(b.size[1]))
                .fold(0.0, f64::max);
            assert!(long >= 15.0, "seed {seed}: longest wall {long}");
        }
    }

    #[test]
    fn warehouse_has_unmapped_pallets_and_shelves() {
        for seed in SEEDS {
            let w = gen(WorldKind::Warehouse, seed).world;
            assert!(w.boxes.iter().any(|b| !b.in_prior_map), "seed {seed}");
            let shelves = w
                .boxes
                .iter()
                .filter(|b| (b.size[2] - 2.0).abs() < 1e-9)
                .count();
            assert!(
                (2..=8).contains(&shelves),
                "seed {seed}: {shelves} shelf rows"
            );
        }
    }

    #[test]
    fn clutter_has_many_boxes_some_unmapped() {
        for seed in SEEDS {
            let w = gen(WorldKind::Clutter, seed).world;
            let small = w.boxes.iter().filter(|b| b.size[2] <= 1.0).count();
            assert!(small >= 8, "seed {seed}: {small} boxes");
        }
        let unmapped: usize = SEEDS
            .map(|s| gen(WorldKind::Clutter, s).world)
            .map(|w| w.boxes.iter().filter(|b| !b.in_prior_map).count())
            .sum();
        assert!(unmapped > 0);
    }

    #[test]
    fn office_start_and_goal_are_apart() {
        for seed in SEEDS {
            let g = gen(WorldKind::Office, seed);
            let w = &g.world;
            assert!(
                w.boxes.len() >= 6,
                "seed {seed}: outer walls and interior walls"
            );
            let straight = (w.goal.x - w.start.x).hypot(w.goal.y - w.start.y);
            assert!(straight >= 2.0, "seed {seed}: {straight}");
        }
    }

    fn hall() -> World {
        World::from_toml_str(
            "name = \"hall\"\nstart = { x = 0.0, y = 0.0 }\ngoal = { x = 6.0, y = 0.0 }\n\
             [[box]]\ncenter = [3.0, 2.1, 0.75]\nsize = [10.4, 0.2, 1.5]\n\
             [[box]]\ncenter = [3.0, -2.1, 0.75]\nsize = [10.4, 0.2, 1.5]\n\
             [[box]]\ncenter = [-2.1, 0.0, 0.75]\nsize = [0.2, 4.4, 1.5]\n\
             [[box]]\ncenter = [8.1, 0.0, 0.75]\nsize = [0.2, 4.4, 1.5]\n",
            "hall.toml",
        )
        .unwrap()
    }

    #[test]
    fn route_in_an_open_hall_is_the_straight_line() {
        let r = route_length(&hall(), 0.35, 0.05).unwrap();
        assert!((6.0..6.2).contains(&r), "{r}");
        let w = World::default_world();
        let r = route_length(&w, 0.35, 0.05).unwrap();
        assert!((14.0..15.5).contains(&r), "{r}");
    }

    #[test]
    fn a_blocking_box_leaves_no_route() {
        let mut w = hall();
        w.boxes.push(WorldBox {
            center: [3.0, 0.0, 0.4],
            size: [0.5, 4.0, 0.8],
            yaw: 0.0,
            in_prior_map: false,
        });
        assert_eq!(route_length(&w, 0.35, 0.05), None);
        // A 0.6 m gap beside it: too narrow for 0.35 m, wide enough for 0.25 m.
        w.boxes[4].size[1] = 3.4;
        w.boxes[4].center[1] = -0.3;
        assert_eq!(route_length(&w, 0.35, 0.05), None);
        assert!(route_length(&w, 0.25, 0.05).is_some());
        // A flat box (top below 5 cm) is no obstacle.
        w.boxes[4].center[2] = 0.01;
        w.boxes[4].size[2] = 0.02;
        assert!(route_length(&w, 0.35, 0.05).is_some());
    }

    #[test]
    fn a_rotated_box_blocks_by_its_footprint() {
        let mut w = hall();
        // A long box turned 45 degrees: its footprint, not its axis-aligned bounds, blocks.
        w.boxes.push(WorldBox {
            center: [3.0, 0.0, 0.4],
            size: [6.0, 0.3, 0.8],
            yaw: std::f64::consts::FRAC_PI_4,
            in_prior_map: true,
        });
        assert_eq!(route_length(&w, 0.35, 0.05), None);
        w.boxes[4].size[0] = 3.0;
        let r = route_length(&w, 0.35, 0.05).unwrap();
        assert!(r > 6.2, "{r}");
    }

    #[test]
    fn ends_inside_or_near_a_box_have_no_route() {
        let mut w = hall();
        w.goal = Pose2 {
            x: 7.9,
            y: 0.0,
            yaw: 0.0,
        };
        assert_eq!(route_length(&w, 0.35, 0.05), None);
        w.goal.x = 20.0;
        assert_eq!(route_length(&w, 0.35, 0.05), None, "outside the hall");
        assert_eq!(route_length(&hall(), 0.35, 0.0), None);
        assert_eq!(route_length(&hall(), f64::NAN, 0.05), None);
    }

    #[test]
    fn kinds_parse_and_print_by_name() {
        for k in WorldKind::ALL {
            assert_eq!(k.to_string().parse::<WorldKind>().unwrap(), k);
        }
        let e = "forest".parse::<WorldKind>().unwrap_err().to_string();
        assert!(e.contains("`forest`") && e.contains("office"), "{e}");
        #[derive(Deserialize)]
        struct K {
            kind: WorldKind,
        }
        let k: K = toml::from_str("kind = \"warehouse\"").unwrap();
        assert_eq!(k.kind, WorldKind::Warehouse);
    }

    #[test]
    fn config_defaults_and_errors_name_the_field() {
        let c: GenConfig = toml::from_str("footprint_radius_m = 0.3").unwrap();
        assert_eq!(c.footprint_radius_m, 0.3);
        assert_eq!(c.max_attempts, GenConfig::default().max_attempts);
        let e = toml::from_str::<GenConfig>("radius = 0.3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("radius"), "{e}");
        let cfg = GenConfig {
            min_door_width_m: 0.6,
            ..GenConfig::default()
        };
        let e = generate(WorldKind::Office, 0, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("min_door_width_m"), "{e}");
        let cfg = GenConfig {
            route_range_m: [100.0, 120.0],
            max_attempts: 3,
            ..GenConfig::default()
        };
        let e = generate(WorldKind::Clutter, 9, &cfg)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("clutter") && e.contains("seed 9") && e.contains("3 attempts"),
            "{e}"
        );
    }
}
