//! 2D grids in the world frame (x, y), row-major with row = y index, column = x index; cell (0, 0)'s
//! lower-left corner at `origin`. Costs follow NAV2: 0 free, 1..=252 inflated, 253 inscribed,
//! 254 lethal, 255 unknown.

use serde::{Deserialize, Serialize};

/// Free space.
pub const FREE: u8 = 0;
/// Within the robot's inscribed radius of an obstacle: certain collision.
pub const INSCRIBED: u8 = 253;
/// An obstacle cell.
pub const LETHAL: u8 = 254;
/// Never observed (NAV2's NO_INFORMATION).
pub const UNKNOWN: u8 = 255;

/// An 8-bit cost grid (NAV2 conventions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Costmap2D {
    /// World (x, y) of cell (0, 0)'s lower-left corner (m).
    pub origin: [f64; 2],
    /// Cell edge (m).
    pub resolution: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Costs, row-major (row = y).
    pub data: Vec<u8>,
}

/// A metric distance grid (the ESDF's 2D slice): metres to the nearest obstacle, `f32::INFINITY` far away.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceMap2D {
    /// World (x, y) of cell (0, 0)'s lower-left corner (m).
    pub origin: [f64; 2],
    /// Cell edge (m).
    pub resolution: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Distances (m), row-major (row = y).
    pub data: Vec<f32>,
}

macro_rules! grid_common {
    ($t:ty, $v:ty, $outside:expr) => {
        impl $t {
            /// Cell indices of a world point, `None` outside the grid.
            pub fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
                let cx = ((x - self.origin[0]) / self.resolution).floor();
                let cy = ((y - self.origin[1]) / self.resolution).floor();
                if cx < 0.0 || cy < 0.0 || cx >= self.width as f64 || cy >= self.height as f64 {
                    return None;
                }
                Some((cx as usize, cy as usize))
            }
            /// World coordinates of a cell's centre.
            pub fn cell_center(&self, cx: usize, cy: usize) -> (f64, f64) {
                (
                    self.origin[0] + (cx as f64 + 0.5) * self.resolution,
                    self.origin[1] + (cy as f64 + 0.5) * self.resolution,
                )
            }
            /// Value of cell (cx, cy) (panics outside the grid).
            pub fn get(&self, cx: usize, cy: usize) -> $v {
                self.data[cy * self.width + cx]
            }
            /// Value at a world point; outside the grid gives the type's "outside" value.
            pub fn at_world(&self, x: f64, y: f64) -> $v {
                match self.world_to_cell(x, y) {
                    Some((cx, cy)) => self.get(cx, cy),
                    None => $outside,
                }
            }
        }
    };
}
grid_common!(Costmap2D, u8, UNKNOWN);
grid_common!(DistanceMap2D, f32, 0.0);

impl Costmap2D {
    /// A grid filled with `fill`.
    pub fn new(origin: [f64; 2], resolution: f64, width: usize, height: usize, fill: u8) -> Self {
        Self {
            origin,
            resolution,
            width,
            height,
            data: vec![fill; width * height],
        }
    }
}

impl DistanceMap2D {
    /// A grid filled with `fill`.
    pub fn new(origin: [f64; 2], resolution: f64, width: usize, height: usize, fill: f32) -> Self {
        Self {
            origin,
            resolution,
            width,
            height,
            data: vec![fill; width * height],
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Layers: the ESDF's 2D slice, NAV2 inflation, global and local costmaps.

use crate::tsdf::{TsdfLayer, BLOCK_SIDE};

/// The height band whose obstacles the robot can hit (nvblox's ESDF 2D slice).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SliceConfig {
    /// Lowest height counted (m above the world z = 0): above the floor's own surface voxels.
    pub min_z: f64,
    /// Highest height counted (m): the robot's height plus a margin.
    pub max_z: f64,
    /// A voxel is an obstacle if observed and its TSDF is below this many voxels
    /// (on or behind a surface).
    pub occupied_threshold_voxels: f32,
    /// TSDF weight at or above which a voxel counts as observed.
    pub min_weight: f32,
}

impl SliceConfig {
    /// The band for a robot of height `robot_height` (m): from `floor_clearance` (m, above the
    /// floor's own surface voxels, e.g. 0.1) to the robot's top plus `margin` (m).
    pub fn for_robot(robot_height: f64, floor_clearance: f64, margin: f64) -> Self {
        Self {
            min_z: floor_clearance,
            max_z: robot_height + margin,
            ..Self::default()
        }
    }
}

impl Default for SliceConfig {
    fn default() -> Self {
        Self {
            min_z: 0.1,
            max_z: 0.6,
            occupied_threshold_voxels: 0.5,
            min_weight: 1e-4,
        }
    }
}

/// How cells never observed enter the costmap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownPolicy {
    /// Keep them [`UNKNOWN`] (255), NAV2's NO_INFORMATION; the planner decides (`allow_unknown`).
    NoInformation,
    /// Treat them as free space (inflated by nearby obstacles like any free cell).
    Free,
    /// Treat them as [`LETHAL`].
    Lethal,
}

/// NAV2 inflation layer parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InflationConfig {
    /// Cells farther than this from an obstacle are free (m). NAV2 default 0.55; ours 0.7.
    pub inflation_radius: f64,
    /// `k` in `252 exp(-k (d - r_inscribed))` (1/m). NAV2 default 10; ours 3.0.
    pub cost_scaling_factor: f64,
    /// Robot's inscribed radius (m): closer than this is a certain collision (253).
    pub inscribed_radius: f64,
    /// Unknown-space handling.
    pub unknown: UnknownPolicy,
}

impl Default for InflationConfig {
    fn default() -> Self {
        Self {
            inflation_radius: 0.7,
            cost_scaling_factor: 3.0,
            inscribed_radius: 0.2,
            unknown: UnknownPolicy::NoInformation,
        }
    }
}

impl InflationConfig {
    /// NAV2 cost of a known cell at distance `d` (m) from the nearest obstacle cell.
    pub fn cost(&self, d: f64) -> u8 {
        if d <= 0.0 {
            LETHAL
        } else if d <= self.inscribed_radius + 1e-6 {
            INSCRIBED
        } else if d > self.inflation_radius + 1e-6 {
            FREE
        } else {
            let c = (INSCRIBED as f64 - 1.0)
                * (-self.cost_scaling_factor * (d - self.inscribed_radius)).exp();
            c as u8
        }
    }
}

/// A 2D slice of the map over a height band: distance to the nearest obstacle column plus which
/// cells were observed at all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Slice2D {
    /// Metres to the nearest obstacle cell (0 on obstacles, `INFINITY` with no obstacle).
    pub distance: DistanceMap2D,
    /// Some voxel of the cell's column in the band was observed (obstacle cells included).
    pub known: Vec<bool>,
    /// The cell's column holds an obstacle voxel.
    pub obstacle: Vec<bool>,
}

impl Slice2D {
    /// Inflate into a NAV2 costmap.
    pub fn costmap(&self, cfg: &InflationConfig) -> Costmap2D {
        inflate(&self.distance, Some(&self.known), cfg)
    }
}

/// NAV2 inflation of a distance map into a costmap. `known` (same layout) marks observed cells;
/// `None` treats every cell as known.
pub fn inflate(dist: &DistanceMap2D, known: Option<&[bool]>, cfg: &InflationConfig) -> Costmap2D {
    let mut out = Costmap2D::new(dist.origin, dist.resolution, dist.width, dist.height, FREE);
    for (i, (&d, c)) in dist.data.iter().zip(out.data.iter_mut()).enumerate() {
        let is_known = known.is_none_or(|k| k.get(i).copied().unwrap_or(false));
        *c = if is_known || d <= 0.0 {
            cfg.cost(d as f64)
        } else {
            match cfg.unknown {
                UnknownPolicy::NoInformation => UNKNOWN,
                UnknownPolicy::Free => cfg.cost(d as f64),
                UnknownPolicy::Lethal => LETHAL,
            }
        };
    }
    out
}

/// The 2D slice of `tsdf` over `cfg`'s height band, on the voxel grid, within `bounds`
/// (`[min_x, min_y, max_x, max_y]`, m) or, with `None`, over every allocated block.
pub fn slice_2d(tsdf: &TsdfLayer, cfg: &SliceConfig, bounds: Option<[f64; 4]>) -> Slice2D {
    let vs = tsdf.voxel_size();
    let s = BLOCK_SIDE as i32;
    let kz0 = ((cfg.min_z / vs) - 0.5).ceil() as i32; // first voxel whose centre >= min_z
    let kz1 = ((cfg.max_z / vs) - 0.5).floor() as i32;
    let bz0 = kz0.div_euclid(s);
    let bz1 = kz1.div_euclid(s);
    // Voxel-index bounds of the grid.
    let (ix0, iy0, ix1, iy1) = match bounds {
        Some(b) => (
            (b[0] / vs).floor() as i32,
            (b[1] / vs).floor() as i32,
            (b[2] / vs).ceil() as i32 - 1,
            (b[3] / vs).ceil() as i32 - 1,
        ),
        None => {
            let mut bb = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
            for (bi, _) in tsdf.blocks() {
                if bi[2] < bz0 || bi[2] > bz1 {
                    continue;
                }
                bb.0 = bb.0.min(bi[0] * s);
                bb.1 = bb.1.min(bi[1] * s);
                bb.2 = bb.2.max(bi[0] * s + s - 1);
                bb.3 = bb.3.max(bi[1] * s + s - 1);
            }
            if bb.0 > bb.2 {
                (0, 0, 0, 0)
            } else {
                bb
            }
        }
    };
    let width = (ix1 - ix0 + 1).max(1) as usize;
    let height = (iy1 - iy0 + 1).max(1) as usize;
    let origin = [ix0 as f64 * vs, iy0 as f64 * vs];
    let mut known = vec![false; width * height];
    let mut obstacle = vec![false; width * height];
    let occ = cfg.occupied_threshold_voxels * vs as f32;
    if kz0 <= kz1 {
        for (bi, blk) in tsdf.blocks() {
            if bi[2] < bz0 || bi[2] > bz1 {
                continue;
            }
            let (bx, by) = (bi[0] * s, bi[1] * s);
            if bx + s - 1 < ix0 || bx > ix1 || by + s - 1 < iy0 || by > iy1 {
                continue;
            }
            let lz0 = (kz0 - bi[2] * s).max(0);
            let lz1 = (kz1 - bi[2] * s).min(s - 1);
            for lz in lz0..=lz1 {
                for ly in 0..s {
                    let gy = by + ly;
                    if gy < iy0 || gy > iy1 {
                        continue;
                    }
                    for lx in 0..s {
                        let gx = bx + lx;
                        if gx < ix0 || gx > ix1 {
                            continue;
                        }
                        let l = crate::tsdf::local_linear(lx as usize, ly as usize, lz as usize);
                        if blk.weight[l] < cfg.min_weight {
                            continue;
                        }
                        let c = (gy - iy0) as usize * width + (gx - ix0) as usize;
                        known[c] = true;
                        if blk.distance[l] < occ {
                            obstacle[c] = true;
                        }
                    }
                }
            }
        }
    }
    let data = edt_2d(&obstacle, width, height, vs as f32);
    Slice2D {
        distance: DistanceMap2D {
            origin,
            resolution: vs,
            width,
            height,
            data,
        },
        known,
        obstacle,
    }
}

/// Exact Euclidean distance transform (Felzenszwalb & Huttenlocher) of a binary obstacle grid:
/// metres (`res` per cell) to the nearest obstacle cell centre; `INFINITY` with no obstacle.
pub fn edt_2d(obstacle: &[bool], width: usize, height: usize, res: f32) -> Vec<f32> {
    const BIG: f32 = 1e20;
    let mut g: Vec<f32> = obstacle
        .iter()
        .map(|&o| if o { 0.0 } else { BIG })
        .collect();
    let n = width.max(height);
    let mut f = vec![0.0f32; n];
    let mut d = vec![0.0f32; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f32; n + 1];
    // Columns (along y), then rows (along x).
    for x in 0..width {
        for y in 0..height {
            f[y] = g[y * width + x];
        }
        dt_1d(&f[..height], &mut d[..height], &mut v, &mut z);
        for y in 0..height {
            g[y * width + x] = d[y];
        }
    }
    for y in 0..height {
        let row = &mut g[y * width..(y + 1) * width];
        f[..width].copy_from_slice(row);
        dt_1d(&f[..width], &mut d[..width], &mut v, &mut z);
        row.copy_from_slice(&d[..width]);
    }
    g.iter()
        .map(|&s| {
            if s >= BIG * 0.5 {
                f32::INFINITY
            } else {
                s.sqrt() * res
            }
        })
        .collect()
}

/// 1D squared distance transform of sampled function `f` (lower envelope of parabolas).
fn dt_1d(f: &[f32], d: &mut [f32], v: &mut [usize], z: &mut [f32]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s =
                ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: replace the only parabola.
                v[0] = q;
                z[0] = f32::NEG_INFINITY;
                z[1] = f32::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f32 - p as f32;
        *dq = dx * dx + f[p];
    }
}

/// The global costmap: the whole map's slice, inflated.
pub fn global_costmap(
    tsdf: &TsdfLayer,
    slice: &SliceConfig,
    inflation: &InflationConfig,
) -> Costmap2D {
    slice_2d(tsdf, slice, None).costmap(inflation)
}

/// A local costmap of `size` (m, x and y) centred on `center` (robot x, y) from a live map:
/// the slice is taken over the window padded by the inflation radius so obstacles just outside
/// still inflate into it, then cropped.
pub fn local_costmap(
    tsdf: &TsdfLayer,
    center: [f64; 2],
    size: [f64; 2],
    slice: &SliceConfig,
    inflation: &InflationConfig,
) -> Costmap2D {
    let vs = tsdf.voxel_size();
    let pad = inflation.inflation_radius + vs;
    let win = [
        center[0] - size[0] / 2.0,
        center[1] - size[1] / 2.0,
        center[0] + size[0] / 2.0,
        center[1] + size[1] / 2.0,
    ];
    let padded = slice_2d(
        tsdf,
        slice,
        Some([win[0] - pad, win[1] - pad, win[2] + pad, win[3] + pad]),
    );
    let full = padded.costmap(inflation);
    let x0 = (((win[0] - full.origin[0]) / vs).round().max(0.0)) as usize;
    let y0 = (((win[1] - full.origin[1]) / vs).round().max(0.0)) as usize;
    let w = ((size[0] / vs).round() as usize).min(full.width.saturating_sub(x0));
    let h = ((size[1] / vs).round() as usize).min(full.height.saturating_sub(y0));
    let origin = [
        full.origin[0] + x0 as f64 * vs,
        full.origin[1] + y0 as f64 * vs,
    ];
    let mut out = Costmap2D::new(origin, vs, w, h, UNKNOWN);
    for y in 0..h {
        let src = &full.data[(y0 + y) * full.width + x0..(y0 + y) * full.width + x0 + w];
        out.data[y * w..(y + 1) * w].copy_from_slice(src);
    }
    out
}

impl Costmap2D {
    /// Overlay `other` (e.g. a local costmap) onto `self` cell by cell where they overlap:
    /// known costs combine by maximum; a known cost replaces [`UNKNOWN`].
    pub fn overlay_max(&mut self, other: &Costmap2D) {
        for y in 0..self.height {
            for x in 0..self.width {
                let (wx, wy) = self.cell_center(x, y);
                let o = other.at_world(wx, wy);
                if o == UNKNOWN {
                    continue;
                }
                let c = &mut self.data[y * self.width + x];
                *c = if *c == UNKNOWN { o } else { (*c).max(o) };
            }
        }
    }
}
