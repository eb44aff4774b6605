//! Block-sparse truncated signed distance field (TSDF), nvblox/voxblox style.
//!
//! Voxels are grouped in blocks of 8 x 8 x 8, allocated only where a depth frame observed the
//! truncation band (and, if [`TsdfConfig::free_space_carving`] > 0, the free space in front of it),
//! hashed by their integer block index. Integration is projective: every voxel of every candidate
//! block is projected into the depth image and updated with the projective signed distance
//! `sdf = depth(u, v) - z_voxel`, truncated to `±truncation`, with a weight that trusts near
//! observations more (`1 / z_voxel^2`) and drops off linearly behind the surface, capped at
//! `max_weight`.

use crate::hash::{FxHashMap, FxHashSet};
use crate::msgs::DepthImage;
use crate::SignedDistanceField;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Voxels per block side.
pub const BLOCK_SIDE: usize = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = BLOCK_SIDE * BLOCK_SIDE * BLOCK_SIDE;

/// Integer index of a block: `floor(p / block_size)` per axis.
pub type BlockIndex = [i32; 3];
/// Integer index of a voxel in the whole grid: `floor(p / voxel_size)` per axis.
pub type VoxelIndex = [i32; 3];

/// Linear index of a voxel inside its block (x fastest).
#[inline]
pub fn local_linear(x: usize, y: usize, z: usize) -> usize {
    x + BLOCK_SIDE * (y + BLOCK_SIDE * z)
}

/// Split a global voxel index into its block index and linear index inside the block.
#[inline]
pub fn split_voxel_index(v: VoxelIndex) -> (BlockIndex, usize) {
    let s = BLOCK_SIDE as i32;
    let b = [v[0].div_euclid(s), v[1].div_euclid(s), v[2].div_euclid(s)];
    let l = local_linear(
        v[0].rem_euclid(s) as usize,
        v[1].rem_euclid(s) as usize,
        v[2].rem_euclid(s) as usize,
    );
    (b, l)
}

/// Global voxel index of local voxel `l` of block `b`.
#[inline]
pub fn voxel_index_of(b: BlockIndex, l: usize) -> VoxelIndex {
    let s = BLOCK_SIDE as i32;
    let x = (l % BLOCK_SIDE) as i32;
    let y = ((l / BLOCK_SIDE) % BLOCK_SIDE) as i32;
    let z = (l / (BLOCK_SIDE * BLOCK_SIDE)) as i32;
    [b[0] * s + x, b[1] * s + y, b[2] * s + z]
}

/// How a depth measurement's weight depends on its depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TsdfWeighting {
    /// Weight 1 per observation.
    Constant,
    /// Weight `1 / z^2` with `z` the voxel's depth in the camera (m; equal to the measured depth at
    /// the surface): trusts near observations more (nvblox's inverse-square mode), and free
    /// space seen close to the camera clears old obstacles quickly.
    InverseSquare,
}

/// TSDF parameters (nvblox defaults where they exist).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TsdfConfig {
    /// Voxel edge length (m).
    pub voxel_size: f64,
    /// Truncation distance in voxels (nvblox: 4).
    pub truncation_voxels: f64,
    /// Weight cap per voxel (nvblox: 5).
    pub max_weight: f32,
    /// Depth readings beyond this (m) are ignored.
    pub max_integration_distance: f64,
    /// Depth readings below this (m) are ignored.
    pub min_integration_distance: f64,
    /// Measurement weighting.
    pub weighting: TsdfWeighting,
    /// Extra distance (m) in front of the truncation band whose blocks are allocated and carved as
    /// free space. 0 = allocate the truncation band only (Open3D's VoxelBlockGrid behaviour).
    pub free_space_carving: f64,
    /// Skip behind-surface updates in the shadow of occluding edges (silhouettes), which
    /// otherwise fatten objects sideways by up to the truncation distance ("phantom" obstacle
    /// cells beside box edges). Off by default: it also drops true interior values just behind
    /// edges, so the ESDF there overestimates distance (measured on the bench room: ESDF within
    /// one voxel 97.1 % off, 94.6 % on; phantom slice cells 22 off, 6 on). Off errs on the safe
    /// side (obstacles slightly too big).
    pub silhouette_check: bool,
    /// Block allocation casts rays from a pixel subset spaced so that neighbouring rays are at most
    /// this far apart (m) at the maximum integration distance; every voxel of an allocated block is
    /// still integrated against the full image.
    pub allocation_ray_spacing: f64,
}

impl Default for TsdfConfig {
    fn default() -> Self {
        Self {
            voxel_size: 0.05,
            truncation_voxels: 4.0,
            max_weight: 5.0,
            max_integration_distance: 5.0,
            min_integration_distance: 0.1,
            weighting: TsdfWeighting::InverseSquare,
            free_space_carving: 0.0,
            silhouette_check: false,
            allocation_ray_spacing: 0.15,
        }
    }
}

impl TsdfConfig {
    /// Truncation distance (m).
    pub fn truncation(&self) -> f64 {
        self.truncation_voxels * self.voxel_size
    }
    /// Block edge length (m).
    pub fn block_size(&self) -> f64 {
        self.voxel_size * BLOCK_SIDE as f64
    }
}

/// One TSDF voxel's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TsdfVoxel {
    /// Truncated signed distance (m), positive in front of the surface (free side).
    pub distance: f32,
    /// Accumulated weight; 0 = never observed.
    pub weight: f32,
}

/// 8^3 voxels, structure-of-arrays, x fastest.
#[derive(Debug, Clone, PartialEq)]
pub struct TsdfBlock {
    /// Truncated signed distances (m).
    pub distance: [f32; BLOCK_VOXELS],
    /// Weights (0 = unobserved).
    pub weight: [f32; BLOCK_VOXELS],
}

impl Default for TsdfBlock {
    fn default() -> Self {
        Self {
            distance: [0.0; BLOCK_VOXELS],
            weight: [0.0; BLOCK_VOXELS],
        }
    }
}

impl TsdfBlock {
    /// Voxel `l` (linear index).
    #[inline]
    pub fn voxel(&self, l: usize) -> TsdfVoxel {
        TsdfVoxel {
            distance: self.distance[l],
            weight: self.weight[l],
        }
    }
}

/// What one integration did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct IntegrationStats {
    /// Blocks whose voxels were projected.
    pub candidate_blocks: usize,
    /// Blocks newly allocated by this frame.
    pub new_blocks: usize,
    /// Blocks with at least one voxel updated.
    pub updated_blocks: usize,
    /// Voxels updated.
    pub updated_voxels: usize,
}

/// The block-sparse TSDF layer.
#[derive(Debug, Clone, Default)]
pub struct TsdfLayer {
    config: TsdfConfig,
    blocks: FxHashMap<BlockIndex, Box<TsdfBlock>>,
    /// Blocks changed since the last [`TsdfLayer::take_updated_blocks`].
    updated: FxHashSet<BlockIndex>,
    candidates: FxHashSet<BlockIndex>,
    candidate_list: Vec<BlockIndex>,
}

impl TsdfLayer {
    /// An empty layer.
    pub fn new(config: TsdfConfig) -> Self {
        Self {
            config,
            ..Default::default()
        }
    }

    /// The layer's parameters.
    pub fn config(&self) -> &TsdfConfig {
        &self.config
    }

    /// Voxel size (m).
    pub fn voxel_size(&self) -> f64 {
        self.config.voxel_size
    }

    /// Number of allocated blocks.
    pub fn num_blocks(&self) -> usize {
        self.blocks.len()
    }

    /// Iterate over allocated blocks (arbitrary order).
    pub fn blocks(&self) -> impl Iterator<Item = (&BlockIndex, &TsdfBlock)> {
        self.blocks.iter().map(|(k, v)| (k, v.as_ref()))
    }

    /// Allocated block indices, sorted (deterministic order).
    pub fn sorted_block_indices(&self) -> Vec<BlockIndex> {
        let mut v: Vec<BlockIndex> = self.blocks.keys().copied().collect();
        v.sort_unstable();
        v
    }

    /// The block at `idx`, if allocated.
    pub fn block(&self, idx: &BlockIndex) -> Option<&TsdfBlock> {
        self.blocks.get(idx).map(|b| b.as_ref())
    }

    /// Insert (or replace) a block, marking it updated (used by map loading).
    pub fn insert_block(&mut self, idx: BlockIndex, block: TsdfBlock) {
        self.blocks.insert(idx, Box::new(block));
        self.updated.insert(idx);
    }

    /// Remove every block.
    pub fn clear(&mut self) {
        self.blocks.clear();
        self.updated.clear();
    }

    /// Blocks changed since the last call (sorted), and forget them.
    pub fn take_updated_blocks(&mut self) -> Vec<BlockIndex> {
        let mut v: Vec<BlockIndex> = self.updated.drain().collect();
        v.sort_unstable();
        v
    }

    /// Mark blocks as changed again (e.g. ones an ESDF update deferred).
    pub fn mark_updated(&mut self, blocks: &[BlockIndex]) {
        self.updated.extend(blocks.iter().copied());
    }

    /// Global voxel index containing world point `p`.
    #[inline]
    pub fn voxel_index(&self, p: &Point3<f64>) -> VoxelIndex {
        let inv = 1.0 / self.config.voxel_size;
        [
            (p.x * inv).floor() as i32,
            (p.y * inv).floor() as i32,
            (p.z * inv).floor() as i32,
        ]
    }

    /// World coordinates of a voxel's centre.
    #[inline]
    pub fn voxel_center(&self, v: VoxelIndex) -> Point3<f64> {
        let s = self.config.voxel_size;
        Point3::new(
            (v[0] as f64 + 0.5) * s,
            (v[1] as f64 + 0.5) * s,
            (v[2] as f64 + 0.5) * s,
        )
    }

    /// Voxel at a global index, if its block is allocated.
    #[inline]
    pub fn voxel(&self, v: VoxelIndex) -> Option<TsdfVoxel> {
        let (b, l) = split_voxel_index(v);
        self.blocks.get(&b).map(|blk| blk.voxel(l))
    }

    /// Voxel containing world point `p`, if its block is allocated.
    pub fn voxel_at(&self, p: &Point3<f64>) -> Option<TsdfVoxel> {
        self.voxel(self.voxel_index(p))
    }

    /// Integrate one depth frame taken from camera pose `t_world_cam` (optical frame).
    pub fn integrate(
        &mut self,
        depth: &DepthImage,
        t_world_cam: &Isometry3<f64>,
    ) -> IntegrationStats {
        let intr = &depth.intrinsics;
        let (w, h) = (intr.width, intr.height);
        let mut stats = IntegrationStats::default();
        let intr_ok = intr.fx.is_finite() && intr.fy.is_finite() && intr.fx > 0.0 && intr.fy > 0.0;
        let pose_ok = t_world_cam.translation.vector.iter().all(|x| x.is_finite())
            && t_world_cam.rotation.coords.iter().all(|x| x.is_finite());
        if !intr_ok || !pose_ok {
            tracing::warn!(
                intr_ok,
                pose_ok,
                "invalid intrinsics or camera pose; frame skipped"
            );
            return stats;
        }
        if w == 0 || h == 0 || depth.depth.len() < w * h {
            tracing::warn!(
                w,
                h,
                len = depth.depth.len(),
                "depth image size mismatch; frame skipped"
            );
            return stats;
        }
        let cfg = self.config;
        let trunc = cfg.truncation();
        let bs = cfg.block_size();
        let (dmin, dmax) = (cfg.min_integration_distance, cfg.max_integration_distance);

        // 1. Candidate blocks: block-level DDA along each subsampled ray over
        //    [depth - truncation - carving, depth + truncation].
        let footprint = dmax / intr.fx.max(1e-9);
        let stride = ((cfg.allocation_ray_spacing / footprint).floor() as usize).clamp(1, 64);
        self.candidates.clear();
        let mut last: Option<BlockIndex> = None;
        let mut push = |c: BlockIndex, set: &mut FxHashSet<BlockIndex>| {
            if last != Some(c) {
                set.insert(c);
                last = Some(c);
            }
        };
        let mut rows: Vec<usize> = (0..h).step_by(stride).collect();
        if rows.last() != Some(&(h - 1)) {
            rows.push(h - 1);
        }
        let mut cols: Vec<usize> = (0..w).step_by(stride).collect();
        if cols.last() != Some(&(w - 1)) {
            cols.push(w - 1);
        }
        let inv_bs = 1.0 / bs;
        for &v in &rows {
            for &u in &cols {
                let d = depth.depth[v * w + u] as f64;
                if !(d >= dmin && d <= dmax) {
                    continue;
                }
                let ray = Vector3::new(
                    (u as f64 - intr.cx) / intr.fx,
                    (v as f64 - intr.cy) / intr.fy,
                    1.0,
                );
                let z0 = (d - trunc - cfg.free_space_carving).max(dmin);
                let z1 = d + trunc;
                let a = t_world_cam * Point3::from(ray * z0);
                let b = t_world_cam * Point3::from(ray * z1);
                block_dda(&(a.coords * inv_bs), &(b.coords * inv_bs), |c| {
                    push(c, &mut self.candidates)
                });
            }
        }
        self.candidate_list.clear();
        self.candidate_list.extend(self.candidates.iter().copied());
        stats.candidate_blocks = self.candidate_list.len();

        // 2. Projective update of every voxel of every candidate block.
        let t_cam_world = t_world_cam.inverse();
        let r = t_cam_world.rotation.to_rotation_matrix();
        let rm = r.matrix();
        let vs = cfg.voxel_size;
        let params = ProjParams {
            fx: intr.fx as f32,
            fy: intr.fy as f32,
            cx: intr.cx as f32,
            cy: intr.cy as f32,
            w,
            h,
            dmin: dmin as f32,
            dmax: dmax as f32,
            trunc: trunc as f32,
            vs: vs as f32,
            max_weight: cfg.max_weight,
            weighting: cfg.weighting,
            silhouette_check: cfg.silhouette_check,
            dx: [
                (rm[(0, 0)] * vs) as f32,
                (rm[(1, 0)] * vs) as f32,
                (rm[(2, 0)] * vs) as f32,
            ],
            dy: [
                (rm[(0, 1)] * vs) as f32,
                (rm[(1, 1)] * vs) as f32,
                (rm[(2, 1)] * vs) as f32,
            ],
            dz: [
                (rm[(0, 2)] * vs) as f32,
                (rm[(1, 2)] * vs) as f32,
                (rm[(2, 2)] * vs) as f32,
            ],
        };
        let list = std::mem::take(&mut self.candidate_list);
        for &bi in &list {
            let c0 = Point3::new(
                (bi[0] as f64 * BLOCK_SIDE as f64 + 0.5) * vs,
                (bi[1] as f64 * BLOCK_SIDE as f64 + 0.5) * vs,
                (bi[2] as f64 * BLOCK_SIDE as f64 + 0.5) * vs,
            );
            let p0 = t_cam_world * c0;
            let p0 = [p0.x as f32, p0.y as f32, p0.z as f32];
            let n = match self.blocks.get_mut(&bi) {
                Some(blk) => integrate_block(blk, p0, &params, &depth.depth),
                None => {
                    let mut blk = Box::<TsdfBlock>::default();
                    let n = integrate_block(&mut blk, p0, &params, &depth.depth);
                    if n > 0 {
                        self.blocks.insert(bi, blk);
                        stats.new_blocks += 1;
                    }
                    n
                }
            };
            if n > 0 {
                stats.updated_blocks += 1;
                stats.updated_voxels += n;
                self.updated.insert(bi);
            }
        }
        self.candidate_list = list;
        stats
    }

    /// Trilinear interpolation of the TSDF at `p` over the 8 surrounding voxel centres; `None`
    /// unless all 8 are observed. Returns the value and its analytic gradient.
    pub fn interpolate(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let inv = 1.0 / self.config.voxel_size;
        let g = p.coords * inv - Vector3::repeat(0.5);
        let base = [g.x.floor() as i32, g.y.floor() as i32, g.z.floor() as i32];
        let f = Vector3::new(
            g.x - base[0] as f64,
            g.y - base[1] as f64,
            g.z - base[2] as f64,
        );
        let mut vals = [0.0f64; 8];
        let mut cache: Option<(BlockIndex, &TsdfBlock)> = None;
        for (k, val) in vals.iter_mut().enumerate() {
            let v = [
                base[0] + (k & 1) as i32,
                base[1] + ((k >> 1) & 1) as i32,
                base[2] + ((k >> 2) & 1) as i32,
            ];
            let (bi, l) = split_voxel_index(v);
            let blk = match cache {
                Some((cb, blk)) if cb == bi => blk,
                _ => {
                    let blk = self.blocks.get(&bi)?.as_ref();
                    cache = Some((bi, blk));
                    blk
                }
            };
            if blk.weight[l] <= 0.0 {
                return None;
            }
            *val = blk.distance[l] as f64;
        }
        Some(trilinear(&vals, &f, inv))
    }
}

/// Trilinear value and gradient (per metre, `inv` = 1 / voxel size) of corner values `c`
/// (index bit 0 = +x, bit 1 = +y, bit 2 = +z) at fractional position `f`.
pub(crate) fn trilinear(c: &[f64; 8], f: &Vector3<f64>, inv: f64) -> (f64, Vector3<f64>) {
    let (fx, fy, fz) = (f.x, f.y, f.z);
    let c00 = c[0] * (1.0 - fx) + c[1] * fx;
    let c10 = c[2] * (1.0 - fx) + c[3] * fx;
    let c01 = c[4] * (1.0 - fx) + c[5] * fx;
    let c11 = c[6] * (1.0 - fx) + c[7] * fx;
    let c0 = c00 * (1.0 - fy) + c10 * fy;
    let c1 = c01 * (1.0 - fy) + c11 * fy;
    let val = c0 * (1.0 - fz) + c1 * fz;
    // Derivatives.
    let dz = c1 - c0;
    let dy = (c10 - c00) * (1.0 - fz) + (c11 - c01) * fz;
    let dx0 = (c[1] - c[0]) * (1.0 - fy) + (c[3] - c[2]) * fy;
    let dx1 = (c[5] - c[4]) * (1.0 - fy) + (c[7] - c[6]) * fy;
    let dx = dx0 * (1.0 - fz) + dx1 * fz;
    (val, Vector3::new(dx, dy, dz) * inv)
}

impl SignedDistanceField for TsdfLayer {
    fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        self.interpolate(p).map(|(d, _)| d)
    }
    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (d, g) = self.interpolate(p)?;
        if g.norm_squared() < 1e-12 {
            return None;
        }
        Some((d, g))
    }
}

struct ProjParams {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    w: usize,
    h: usize,
    dmin: f32,
    dmax: f32,
    trunc: f32,
    vs: f32,
    max_weight: f32,
    weighting: TsdfWeighting,
    silhouette_check: bool,
    dx: [f32; 3],
    dy: [f32; 3],
    dz: [f32; 3],
}

/// Whether pixel (u, v) of depth `d` lies within a truncation footprint of a depth discontinuity
/// (second difference of inverse depth along u or v at that radius above half the jump a
/// truncation distance would cause, with the farther neighbour beyond the truncation band).
#[inline]
fn silhouette(depth: &[f32], q: &ProjParams, u: usize, v: usize, d: f32) -> bool {
    let r = ((0.5 * q.trunc * q.fx / d).ceil() as usize).clamp(1, 16);
    let inv = |x: f32| {
        if x >= q.dmin && x <= q.dmax {
            1.0 / x
        } else {
            0.0
        }
    };
    let id = 1.0 / d;
    let tau = 0.5 * q.trunc / (d * (d + q.trunc));
    let far = 1.0 / (d + q.trunc);
    if u >= r && u + r < q.w {
        let a = inv(depth[v * q.w + u - r]);
        let b = inv(depth[v * q.w + u + r]);
        if a + b - 2.0 * id < -tau && a.min(b) < far {
            return true;
        }
    }
    if v >= r && v + r < q.h {
        let a = inv(depth[(v - r) * q.w + u]);
        let b = inv(depth[(v + r) * q.w + u]);
        if a + b - 2.0 * id < -tau && a.min(b) < far {
            return true;
        }
    }
    false
}

/// Project every voxel of one block; returns the number of voxels updated.
#[inline(never)]
fn integrate_block(blk: &mut TsdfBlock, p0: [f32; 3], q: &ProjParams, depth: &[f32]) -> usize {
    let mut n = 0usize;
    let wmax = q.w as f32 - 0.5;
    let hmax = q.h as f32 - 0.5;
    let dropoff_start = -q.vs;
    let dropoff_inv = 1.0 / (q.trunc - q.vs).max(1e-6);
    for k in 0..BLOCK_SIDE {
        for j in 0..BLOCK_SIDE {
            let kf = k as f32;
            let jf = j as f32;
            let mut px = p0[0] + jf * q.dy[0] + kf * q.dz[0];
            let mut py = p0[1] + jf * q.dy[1] + kf * q.dz[1];
            let mut pz = p0[2] + jf * q.dy[2] + kf * q.dz[2];
            let row = BLOCK_SIDE * (j + BLOCK_SIDE * k);
            for i in 0..BLOCK_SIDE {
                let z = pz;
                if z > q.dmin {
                    let inv = 1.0 / z;
                    let u = q.fx * px * inv + q.cx;
                    let v = q.fy * py * inv + q.cy;
                    if u >= -0.5 && u < wmax && v >= -0.5 && v < hmax {
                        let ui = (u + 0.5) as usize;
                        let vi = (v + 0.5) as usize;
                        let d = depth[vi * q.w + ui];
                        if d >= q.dmin && d <= q.dmax {
                            let sdf = d - z;
                            // Behind the surface: skip voxels in the shadow of a depth
                            // discontinuity (silhouette edge), where "occluded" does not mean
                            // "inside": the inverse depth is affine in (u, v) on any plane, so
                            // its second difference is ~0 except at discontinuities.
                            let shadow =
                                sdf < 0.0 && q.silhouette_check && silhouette(depth, q, ui, vi, d);
                            if sdf >= -q.trunc && !shadow {
                                let mut wt = match q.weighting {
                                    TsdfWeighting::Constant => 1.0,
                                    TsdfWeighting::InverseSquare => 1.0 / (z * z),
                                };
                                if sdf < dropoff_start {
                                    wt *= (q.trunc + sdf) * dropoff_inv;
                                }
                                if wt > 0.0 {
                                    let s = sdf.min(q.trunc);
                                    let l = row + i;
                                    let w0 = blk.weight[l];
                                    let nw = w0 + wt;
                                    blk.distance[l] = (blk.distance[l] * w0 + s * wt) / nw;
                                    blk.weight[l] = nw.min(q.max_weight);
                                    n += 1;
                                }
                            }
                        }
                    }
                }
                px += q.dx[0];
                py += q.dx[1];
                pz += q.dx[2];
            }
        }
    }
    n
}

/// Visit every block (unit grid) that the segment `a -> b` (in block units) passes through
/// (Amanatides-Woo traversal).
pub(crate) fn block_dda(a: &Vector3<f64>, b: &Vector3<f64>, mut visit: impl FnMut(BlockIndex)) {
    let mut cell = [a.x.floor() as i32, a.y.floor() as i32, a.z.floor() as i32];
    let end = [b.x.floor() as i32, b.y.floor() as i32, b.z.floor() as i32];
    let dir = b - a;
    let mut step = [0i32; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for ax in 0..3 {
        let d = dir[ax];
        if d > 0.0 {
            step[ax] = 1;
            t_delta[ax] = 1.0 / d;
            t_max[ax] = (cell[ax] as f64 + 1.0 - a[ax]) / d;
        } else if d < 0.0 {
            step[ax] = -1;
            t_delta[ax] = -1.0 / d;
            t_max[ax] = (cell[ax] as f64 - a[ax]) / d;
        }
    }
    let max_steps: i64 = (0..3)
        .map(|k| (end[k] as i64 - cell[k] as i64).abs())
        .sum::<i64>()
        .min(1 << 20);
    for _ in 0..=max_steps {
        visit(cell);
        if cell == end {
            break;
        }
        let ax = if t_max[0] < t_max[1] {
            if t_max[0] < t_max[2] {
                0
            } else {
                2
            }
        } else if t_max[1] < t_max[2] {
            1
        } else {
            2
        };
        if t_max[ax] > 1.0 {
            break;
        }
        cell[ax] = cell[ax].saturating_add(step[ax]);
        t_max[ax] += t_delta[ax];
    }
}
