//! MPPI critics: each a small function adding its cost to a block of sampled trajectories.
//!
//! A block holds `n` samples x `steps` steps, time-major (`index = t * n + k`), in f32 SoA
//! buffers. Critics that need the furthest reached path point (path align, follow, angle) run in a
//! second pass once every block's end point is known, as NAV2 computes it over all samples.

use super::config::{CriticKind, MppiConfig};
use super::fastmath::{atan2, wrap};

/// A world-aligned f32 grid view (ESDF distances or costs mapped to f32).
#[derive(Debug, Clone, Copy)]
pub struct GridView<'a> {
    pub data: &'a [f32],
    pub ox: f32,
    pub oy: f32,
    pub inv_res: f32,
    pub width: usize,
    pub height: usize,
}

impl GridView<'_> {
    /// Nearest-cell value at (x, y), `outside` beyond the grid. Branch-free with a provably
    /// in-bounds index, so loops over it vectorise (gathers). `data` must not be empty.
    #[inline(always)]
    pub fn lookup(&self, x: f32, y: f32, outside: f32) -> f32 {
        const MAGIC: f32 = 8_388_608.0; // 2^23: an integral float in [0, 2^23) -> its bits.
        let fx = ((x - self.ox) * self.inv_res).floor();
        let fy = ((y - self.oy) * self.inv_res).floor();
        let (wf, hf) = (self.width as f32, self.height as f32);
        let inside = fx >= 0.0 && fy >= 0.0 && fx < wf && fy < hf;
        // f32::max/min return the non-NaN operand, so NaN lands in cell 0 (and is "outside").
        let cx = fx.max(0.0).min(wf - 1.0);
        let cy = fy.max(0.0).min(hf - 1.0);
        let ix = ((cx + MAGIC).to_bits() & 0x007f_ffff) as usize;
        let iy = ((cy + MAGIC).to_bits() & 0x007f_ffff) as usize;
        let idx = (iy * self.width + ix).min(self.data.len().saturating_sub(1));
        let v = self.data[idx];
        if inside {
            v
        } else {
            outside
        }
    }

    /// [`GridView::lookup`] over a row of points into `out`, in three passes (vectorised index
    /// computation, scalar gather, vectorised select) since LLVM will not vectorise the gather
    /// itself here. `idx` is scratch of the same length.
    #[inline]
    pub fn lookup_row(&self, x: &[f32], y: &[f32], outside: f32, idx: &mut [u32], out: &mut [f32]) {
        const MAGIC: f32 = 8_388_608.0;
        let n = x.len().min(y.len()).min(idx.len()).min(out.len());
        let (x, y, idx, out) = (&x[..n], &y[..n], &mut idx[..n], &mut out[..n]);
        let (wf, hf) = (self.width as f32, self.height as f32);
        let w = self.width as u32;
        for k in 0..n {
            let fx = ((x[k] - self.ox) * self.inv_res).floor();
            let fy = ((y[k] - self.oy) * self.inv_res).floor();
            let inside = fx >= 0.0 && fy >= 0.0 && fx < wf && fy < hf;
            let cx = fx.max(0.0).min(wf - 1.0);
            let cy = fy.max(0.0).min(hf - 1.0);
            let ix = (cx + MAGIC).to_bits() & 0x007f_ffff;
            let iy = (cy + MAGIC).to_bits() & 0x007f_ffff;
            // Outside: the top bit marks it (grids are far below 2^31 cells).
            idx[k] = (iy * w + ix) | if inside { 0 } else { 0x8000_0000 };
        }
        let last = self.data.len().saturating_sub(1);
        for k in 0..n {
            out[k] = self.data[((idx[k] & 0x7fff_ffff) as usize).min(last)];
        }
        for k in 0..n {
            out[k] = if idx[k] & 0x8000_0000 != 0 {
                outside
            } else {
                out[k]
            };
        }
    }
}

/// The pruned local path: points from the robot's nearest path point forward, with arc length
/// and a validity flag (not in collision on the ESDF).
#[derive(Debug, Clone, Default)]
pub struct LocalPath {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    /// Arc length from the first point.
    pub s: Vec<f32>,
    pub valid: Vec<bool>,
}

impl LocalPath {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// Everything a critic may read for one control cycle.
#[derive(Debug, Clone, Copy)]
pub struct CriticData<'a> {
    pub cfg: &'a MppiConfig,
    /// This cycle's speed limits (approach scaling applied).
    pub limits: super::SpeedLimits,
    /// Robot pose (x, y, yaw).
    pub pose: [f32; 3],
    /// Goal pose (x, y, yaw).
    pub goal: [f32; 3],
    /// Robot's distance to the goal.
    pub goal_dist: f32,
    pub path: &'a LocalPath,
    /// Index of the furthest path point reached by any trajectory (second pass only).
    pub furthest: usize,
    pub esdf: Option<GridView<'a>>,
    /// The 2D costmap as f32 costs (peer problem), from the cost table.
    pub costmap: Option<GridView<'a>>,
    pub dt: f32,
}

/// One block of sampled trajectories (time-major).
#[derive(Debug, Clone, Copy)]
pub struct TrajBlock<'a> {
    pub n: usize,
    pub steps: usize,
    pub vx: &'a [f32],
    pub vy: &'a [f32],
    pub wz: &'a [f32],
    pub x: &'a [f32],
    pub y: &'a [f32],
    pub yaw: &'a [f32],
}

impl TrajBlock<'_> {
    #[inline(always)]
    fn row(a: &[f32], t: usize, n: usize) -> &[f32] {
        &a[t * n..(t + 1) * n]
    }
}

/// Per-block scratch (three accumulators of block size), reused every cycle.
#[derive(Debug, Clone)]
pub struct Scratch {
    pub a: Vec<f32>,
    pub b: Vec<f32>,
    pub c: Vec<f32>,
    /// Grid lookups of one row.
    pub d: Vec<f32>,
    /// Cell indices of one row.
    pub idx: Vec<u32>,
}

impl Scratch {
    /// Scratch for blocks of up to `n` samples.
    pub fn new(n: usize) -> Self {
        Self {
            a: vec![0.0; n],
            b: vec![0.0; n],
            c: vec![0.0; n],
            d: vec![0.0; n],
            idx: vec![0; n],
        }
    }
    fn zeroed(&mut self, n: usize) -> (&mut [f32], &mut [f32], &mut [f32]) {
        let (a, b, c, _, _) = self.zeroed_with_row(n);
        (a, b, c)
    }
    #[allow(clippy::type_complexity)]
    fn zeroed_with_row(
        &mut self,
        n: usize,
    ) -> (&mut [f32], &mut [f32], &mut [f32], &mut [f32], &mut [u32]) {
        let (a, b, c) = (&mut self.a[..n], &mut self.b[..n], &mut self.c[..n]);
        a.fill(0.0);
        b.fill(0.0);
        c.fill(0.0);
        (a, b, c, &mut self.d[..n], &mut self.idx[..n])
    }
}

#[inline(always)]
fn powi(v: f32, p: u32) -> f32 {
    match p {
        1 => v,
        2 => v * v,
        p => v.powi(p as i32),
    }
}

/// Whether the critic needs the furthest reached path point (second pass).
pub fn needs_furthest(kind: CriticKind) -> bool {
    matches!(
        kind,
        CriticKind::PathAlign | CriticKind::PathFollow | CriticKind::PathAngle
    )
}

/// Adds `kind`'s cost for every sample of `tb` to `costs` (length `tb.n`). Returns the number of
/// samples in collision (obstacle critic), 0 for the others.
pub fn score(
    kind: CriticKind,
    d: &CriticData<'_>,
    tb: &TrajBlock<'_>,
    costs: &mut [f32],
    s: &mut Scratch,
) -> usize {
    match kind {
        CriticKind::Constraint => {
            constraint(d, tb, costs, s);
            0
        }
        CriticKind::Obstacles => obstacles(d, tb, costs, s),
        CriticKind::Goal => {
            goal(d, tb, costs, s);
            0
        }
        CriticKind::GoalAngle => {
            goal_angle(d, tb, costs, s);
            0
        }
        CriticKind::PathAlign => {
            path_align(d, tb, costs, s);
            0
        }
        CriticKind::PathFollow => {
            path_follow(d, tb, costs);
            0
        }
        CriticKind::PathAngle => {
            path_angle(d, tb, costs, s);
            0
        }
        CriticKind::PreferForward => {
            prefer_forward(d, tb, costs, s);
            0
        }
        CriticKind::Twirling => {
            twirling(d, tb, costs, s);
            0
        }
        CriticKind::GoalDistance => {
            goal_distance(d, tb, costs);
            0
        }
        CriticKind::CostmapLookup => {
            costmap_lookup(d, tb, costs, s);
            0
        }
    }
}

/// ConstraintCritic: sum over steps of the signed speed's excess over the limits, times dt.
pub fn constraint(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.constraint;
    let lim = d.limits;
    let vmax = (lim.vx_max * lim.vx_max + lim.vy_max * lim.vy_max).sqrt();
    let vmin = lim.vx_min;
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    for t in 0..tb.steps {
        let vx = TrajBlock::row(tb.vx, t, n);
        let vy = TrajBlock::row(tb.vy, t, n);
        for k in 0..n {
            let sp = (vx[k] * vx[k] + vy[k] * vy[k]).sqrt();
            let v = if vx[k] > 0.0 { sp } else { -sp };
            acc[k] += (v - vmax).max(0.0) + (vmin - v).max(0.0);
        }
    }
    for k in 0..n {
        costs[k] += powi(acc[k] * d.dt * c.cost_weight, c.cost_power);
    }
}

/// ObstaclesCritic on the ESDF: a trajectory whose centre comes within `robot_radius` of an
/// obstacle collides (`collision_cost`); before that, clearance under `collision_margin_distance`
/// costs `critical_weight * (margin - clearance)` and, away from the goal, distance under
/// `inflation_radius` costs `repulsion_weight * (inflation_radius - d) / steps`.
pub fn obstacles(
    d: &CriticData<'_>,
    tb: &TrajBlock<'_>,
    costs: &mut [f32],
    s: &mut Scratch,
) -> usize {
    let Some(map) = d.esdf else { return 0 };
    let c = &d.cfg.obstacles;
    let n = tb.n;
    let (collided, margin, repulse, dist_row, idx) = s.zeroed_with_row(n);
    let outside = if c.outside_is_collision {
        0.0
    } else {
        f32::INFINITY
    };
    let near_goal = d.goal_dist < c.near_goal_distance;
    let rep_on = if near_goal { 0.0 } else { 1.0 };
    let (r, m, infl) = (
        c.robot_radius,
        c.collision_margin_distance,
        c.inflation_radius,
    );
    for t in 0..tb.steps {
        let x = TrajBlock::row(tb.x, t, n);
        let y = TrajBlock::row(tb.y, t, n);
        map.lookup_row(x, y, outside, idx, dist_row);
        for k in 0..n {
            let dist = dist_row[k];
            let alive = 1.0 - collided[k];
            let clearance = dist - r;
            margin[k] += alive * (m - clearance).max(0.0);
            repulse[k] += alive * rep_on * (infl - dist).max(0.0);
            if clearance < 0.0 {
                collided[k] = 1.0;
            }
        }
    }
    let mut n_coll = 0;
    let inv_t = 1.0 / tb.steps as f32;
    for k in 0..n {
        let raw = if collided[k] > 0.0 {
            n_coll += 1;
            c.collision_cost
        } else {
            margin[k]
        };
        costs[k] += powi(
            c.critical_weight * raw + c.repulsion_weight * repulse[k] * inv_t,
            c.cost_power,
        );
    }
    n_coll
}

/// GoalCritic: mean distance to the goal, once the robot is within `threshold_to_consider`.
pub fn goal(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.goal;
    if d.goal_dist >= c.threshold_to_consider {
        return;
    }
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    let [gx, gy, _] = d.goal;
    for t in 0..tb.steps {
        let x = TrajBlock::row(tb.x, t, n);
        let y = TrajBlock::row(tb.y, t, n);
        for k in 0..n {
            acc[k] += ((x[k] - gx) * (x[k] - gx) + (y[k] - gy) * (y[k] - gy)).sqrt();
        }
    }
    let inv_t = 1.0 / tb.steps as f32;
    for k in 0..n {
        costs[k] += powi(acc[k] * inv_t * c.cost_weight, c.cost_power);
    }
}

/// GoalAngleCritic: mean |yaw - goal yaw|, once within `threshold_to_consider`.
pub fn goal_angle(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.goal_angle;
    if d.goal_dist >= c.threshold_to_consider {
        return;
    }
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    let gyaw = d.goal[2];
    for t in 0..tb.steps {
        let yaw = TrajBlock::row(tb.yaw, t, n);
        for k in 0..n {
            acc[k] += wrap(yaw[k] - gyaw).abs();
        }
    }
    let inv_t = 1.0 / tb.steps as f32;
    for k in 0..n {
        costs[k] += powi(acc[k] * inv_t * c.cost_weight, c.cost_power);
    }
}

/// NAV2's `findClosestPathPt`: the path index whose arc length is nearest `dist`, searching
/// forward from `init`.
#[inline]
fn closest_by_arclength(s: &[f32], dist: f32, init: usize) -> usize {
    let size = s.len();
    let mut prev = if init != 0 { s[init] } else { 0.0 };
    for (i, &si) in s.iter().enumerate().skip(init + 1) {
        if si > dist {
            if dist - prev < si - dist {
                return i - 1;
            }
            return i;
        }
        prev = si;
    }
    size.saturating_sub(1)
}

/// Whether the path align critic applies this cycle (NAV2's gates).
pub fn path_align_active(d: &CriticData<'_>) -> bool {
    let c = &d.cfg.path_align;
    if d.goal_dist < c.threshold_to_consider || d.path.len() < 2 {
        return false;
    }
    let seg = d.furthest;
    if seg < c.offset_from_furthest {
        return false;
    }
    let mut invalid = 0.0f32;
    for &v in &d.path.valid[..seg.min(d.path.len())] {
        if !v {
            invalid += 1.0;
        }
        if invalid / seg as f32 > c.max_path_occupancy_ratio && invalid > 2.0 {
            return false;
        }
    }
    true
}

/// PathAlignCritic: mean distance from every `trajectory_point_step`-th trajectory point to the
/// valid path point at the same arc length (up to the furthest reached point).
pub fn path_align(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    if !path_align_active(d) {
        return;
    }
    let c = &d.cfg.path_align;
    let n = tb.n;
    let upto = (d.furthest + 1).min(d.path.len());
    let (px, py, ps, pv) = (
        &d.path.x[..upto],
        &d.path.y[..upto],
        &d.path.s[..upto],
        &d.path.valid[..upto],
    );
    let step = c.trajectory_point_step;
    // Per-sample state, walked row by row (contiguous) rather than sample by sample.
    let (summed, count, traj_s, _, pt) = s.zeroed_with_row(n);
    pt.fill(0);
    let mut p = step;
    while p < tb.steps {
        let (x0, y0) = (
            TrajBlock::row(tb.x, p - step, n),
            TrajBlock::row(tb.y, p - step, n),
        );
        let (x1, y1) = (TrajBlock::row(tb.x, p, n), TrajBlock::row(tb.y, p, n));
        for k in 0..n {
            traj_s[k] +=
                ((x1[k] - x0[k]) * (x1[k] - x0[k]) + (y1[k] - y0[k]) * (y1[k] - y0[k])).sqrt();
        }
        for k in 0..n {
            let j = closest_by_arclength(ps, traj_s[k], pt[k] as usize);
            pt[k] = j as u32;
            if pv[j] {
                let (x, y) = (x1[k], y1[k]);
                summed[k] += ((px[j] - x) * (px[j] - x) + (py[j] - y) * (py[j] - y)).sqrt();
                count[k] += 1.0;
            }
        }
        p += step;
    }
    for k in 0..n {
        if count[k] > 0.0 {
            costs[k] += powi(summed[k] / count[k] * c.cost_weight, c.cost_power);
        }
    }
}

/// The path point ahead of the furthest reached one by `offset`, skipping blocked points.
fn target_ahead(d: &CriticData<'_>, offset: usize) -> usize {
    let last = d.path.len() - 1;
    let mut idx = (d.furthest + offset).min(last);
    while idx + 1 < last && !d.path.valid[idx] {
        idx += 1;
    }
    idx
}

/// PathFollowCritic: distance from the trajectory's end to the (valid) path point
/// `offset_from_furthest` past the furthest reached one, away from the goal.
pub fn path_follow(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32]) {
    let c = &d.cfg.path_follow;
    if d.path.len() < 2 || d.goal_dist < c.threshold_to_consider {
        return;
    }
    let idx = target_ahead(d, c.offset_from_furthest);
    let (gx, gy) = (d.path.x[idx], d.path.y[idx]);
    let n = tb.n;
    let x = TrajBlock::row(tb.x, tb.steps - 1, n);
    let y = TrajBlock::row(tb.y, tb.steps - 1, n);
    for k in 0..n {
        let dist = ((x[k] - gx) * (x[k] - gx) + (y[k] - gy) * (y[k] - gy)).sqrt();
        costs[k] += powi(c.cost_weight * dist, c.cost_power);
    }
}

/// Whether the path angle critic applies: away from the goal and the robot's heading more than
/// `max_angle_to_furthest` off the direction to its target point. Returns the target.
pub fn path_angle_target(d: &CriticData<'_>) -> Option<(f32, f32)> {
    let c = &d.cfg.path_angle;
    if d.path.len() < 2 || d.goal_dist < c.threshold_to_consider {
        return None;
    }
    let idx = (d.furthest + c.offset_from_furthest).min(d.path.len() - 1);
    let (gx, gy) = (d.path.x[idx], d.path.y[idx]);
    let [x, y, yaw] = d.pose;
    let ang = wrap(atan2(gy - y, gx - x) - yaw).abs();
    (ang >= c.max_angle_to_furthest).then_some((gx, gy))
}

/// PathAngleCritic (forward preference): mean |yaw - bearing to the target path point|.
pub fn path_angle(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.path_angle;
    let Some((gx, gy)) = path_angle_target(d) else {
        return;
    };
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    for t in 0..tb.steps {
        let x = TrajBlock::row(tb.x, t, n);
        let y = TrajBlock::row(tb.y, t, n);
        let yaw = TrajBlock::row(tb.yaw, t, n);
        for k in 0..n {
            acc[k] += wrap(atan2(gy - y[k], gx - x[k]) - yaw[k]).abs();
        }
    }
    let inv_t = 1.0 / tb.steps as f32;
    for k in 0..n {
        costs[k] += powi(acc[k] * inv_t * c.cost_weight, c.cost_power);
    }
}

/// PreferForwardCritic: sum of backward speed times dt, away from the goal.
pub fn prefer_forward(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.prefer_forward;
    if d.goal_dist < c.threshold_to_consider {
        return;
    }
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    for t in 0..tb.steps {
        let vx = TrajBlock::row(tb.vx, t, n);
        for k in 0..n {
            acc[k] += (-vx[k]).max(0.0);
        }
    }
    for k in 0..n {
        costs[k] += powi(acc[k] * d.dt * c.cost_weight, c.cost_power);
    }
}

/// TwirlingCritic: mean |wz|, except within the goal tolerance.
pub fn twirling(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let c = &d.cfg.twirling;
    if d.goal_dist < c.goal_tolerance {
        return;
    }
    let n = tb.n;
    let (acc, _, _) = s.zeroed(n);
    for t in 0..tb.steps {
        let wz = TrajBlock::row(tb.wz, t, n);
        for k in 0..n {
            acc[k] += wz[k].abs();
        }
    }
    let inv_t = 1.0 / tb.steps as f32;
    for k in 0..n {
        costs[k] += powi(acc[k] * inv_t * c.cost_weight, c.cost_power);
    }
}

/// Peer problem: `goal_weight * sum_t |p_t - goal|`.
pub fn goal_distance(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32]) {
    let w = d.cfg.peer.goal_weight;
    let [gx, gy, _] = d.goal;
    let n = tb.n;
    for t in 0..tb.steps {
        let x = TrajBlock::row(tb.x, t, n);
        let y = TrajBlock::row(tb.y, t, n);
        for k in 0..n {
            costs[k] += w * ((x[k] - gx) * (x[k] - gx) + (y[k] - gy) * (y[k] - gy)).sqrt();
        }
    }
}

/// Peer problem: `costmap_weight * sum_t cost(p_t)` from the 2D costmap's table.
pub fn costmap_lookup(d: &CriticData<'_>, tb: &TrajBlock<'_>, costs: &mut [f32], s: &mut Scratch) {
    let Some(map) = d.costmap else { return };
    let w = d.cfg.peer.costmap_weight;
    let lethal = d.cfg.peer.lethal_cost;
    let n = tb.n;
    let (_, _, _, row, idx) = s.zeroed_with_row(n);
    for t in 0..tb.steps {
        let x = TrajBlock::row(tb.x, t, n);
        let y = TrajBlock::row(tb.y, t, n);
        map.lookup_row(x, y, lethal, idx, row);
        for k in 0..n {
            costs[k] += w * row[k];
        }
    }
}

/// Index of the path point nearest each trajectory's end, maximised over samples (NAV2's
/// furthest reached path point).
pub fn furthest_reached(path: &LocalPath, x_end: &[f32], y_end: &[f32]) -> usize {
    const C: usize = 64;
    let np = path.len();
    if np == 0 {
        return 0;
    }
    let mut best = 0u32;
    // Chunks of samples against every path point: the inner loop runs over samples (vectorises).
    for (xs, ys) in x_end.chunks(C).zip(y_end.chunks(C)) {
        let m = xs.len().min(ys.len());
        let mut dmin = [f32::INFINITY; C];
        let mut imin = [0u32; C];
        for j in 0..np {
            let (px, py) = (path.x[j], path.y[j]);
            for k in 0..m {
                let dx = px - xs[k];
                let dy = py - ys[k];
                let dd = dx * dx + dy * dy;
                let closer = dd < dmin[k];
                dmin[k] = if closer { dd } else { dmin[k] };
                imin[k] = if closer { j as u32 } else { imin[k] };
            }
        }
        best = best.max(imin[..m].iter().copied().max().unwrap_or(0));
    }
    best as usize
}
