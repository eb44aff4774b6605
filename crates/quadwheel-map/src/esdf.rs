//! Euclidean signed distance field (ESDF) from the TSDF, updated incrementally.
//!
//! Sites are the free-side voxels (TSDF > 0) of every observed 6-neighbour pair whose TSDF changes
//! sign: robust to the projective TSDF's overestimate at grazing angles, and stable from frame to
//! frame (a site changes only when the zero crossing moves past a voxel centre), which keeps the
//! incremental update cheap. A site is on average half a voxel in front of the surface, so
//! reported distances add half a voxel on the free side and subtract it inside. Every ESDF
//! voxel stores a handle to its nearest site and the squared distance to it in voxel units; a
//! dynamic brushfire over a bucket queue (Lau, Sprunk & Burgard 2013, "Efficient grid-based
//! spatial representations for robot navigation in dynamic environments", extended to 3D and to
//! a block-sparse grid) propagates "lower" waves from new sites and "raise" waves from removed
//! ones, so a frame costs time proportional to what it changed, not to the map size. ESDF blocks
//! mirror the TSDF's allocated blocks; distances saturate at `max_distance`.

use crate::hash::FxHashMap;
use crate::tsdf::{
    local_linear, trilinear, BlockIndex, TsdfBlock, TsdfLayer, VoxelIndex, BLOCK_SIDE, BLOCK_VOXELS,
};
use crate::SignedDistanceField;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

const NONE: u32 = u32::MAX;
const INF: i32 = i32::MAX;

const F_SITE: u8 = 1;
const F_RAISE: u8 = 2;
const F_OBSERVED: u8 = 4;
const F_INSIDE: u8 = 8;
const Q_MASK: u8 = 0x30;
const Q_FW_QUEUED: u8 = 0x10;
const Q_FW_PROCESSED: u8 = 0x20;
const Q_BW_PROCESSED: u8 = 0x30;

/// ESDF parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EsdfConfig {
    /// Distances saturate here (m).
    pub max_distance: f64,
    /// TSDF weight at or above which a voxel counts as observed.
    pub min_weight: f32,
    /// Propagate over the 26-neighbourhood (more exact) instead of the 6-neighbourhood (faster).
    pub connectivity_26: bool,
}

impl Default for EsdfConfig {
    fn default() -> Self {
        Self {
            max_distance: 2.0,
            min_weight: 1e-4,
            connectivity_26: false,
        }
    }
}

/// Sites of one TSDF block: observed voxels with TSDF > 0 that have an observed 6-neighbour with
/// TSDF <= 0 (`nb` = neighbour blocks in [`N6`] order).
fn site_mask(tb: &TsdfBlock, nb: &[Option<&TsdfBlock>; 6], min_w: f32) -> [bool; BLOCK_VOXELS] {
    let mut neg = [false; BLOCK_VOXELS];
    let mut pos = [false; BLOCK_VOXELS];
    for l in 0..BLOCK_VOXELS {
        let o = tb.weight[l] >= min_w;
        let d = tb.distance[l];
        neg[l] = o && d <= 0.0;
        pos[l] = o && d > 0.0;
    }
    let ext_neg =
        |k: usize, l: usize| nb[k].is_some_and(|b| b.weight[l] >= min_w && b.distance[l] <= 0.0);
    let s = BLOCK_SIDE;
    let mut site = [false; BLOCK_VOXELS];
    for z in 0..s {
        for y in 0..s {
            for x in 0..s {
                let l = local_linear(x, y, z);
                if !pos[l] {
                    continue;
                }
                site[l] = (if x + 1 < s {
                    neg[l + 1]
                } else {
                    ext_neg(0, local_linear(0, y, z))
                }) || (if x > 0 {
                    neg[l - 1]
                } else {
                    ext_neg(1, local_linear(s - 1, y, z))
                }) || (if y + 1 < s {
                    neg[l + s]
                } else {
                    ext_neg(2, local_linear(x, 0, z))
                }) || (if y > 0 {
                    neg[l - s]
                } else {
                    ext_neg(3, local_linear(x, s - 1, z))
                }) || (if z + 1 < s {
                    neg[l + s * s]
                } else {
                    ext_neg(4, local_linear(x, y, 0))
                }) || (if z > 0 {
                    neg[l - s * s]
                } else {
                    ext_neg(5, local_linear(x, y, s - 1))
                });
            }
        }
    }
    site
}

/// One ESDF voxel (array-of-structs: one cache line holds several whole voxels).
#[derive(Debug, Clone, Copy)]
struct EsdfVoxel {
    /// Squared distance to the site in voxel units; [`INF`] = none within range.
    dist2: i32,
    /// Nearest site: block id ([`NONE`] = none) and local index.
    site_block: u32,
    site_local: u16,
    flags: u8,
}

const EMPTY_VOXEL: EsdfVoxel = EsdfVoxel {
    dist2: INF,
    site_block: NONE,
    site_local: 0,
    flags: 0,
};

/// Per-block ESDF state.
#[derive(Debug, Clone)]
struct EsdfBlock {
    index: BlockIndex,
    /// Neighbouring block ids, `(dx+1) + 3 (dy+1) + 9 (dz+1)`; [`NONE`] where not allocated.
    nbr: [u32; 27],
    vox: [EsdfVoxel; BLOCK_VOXELS],
}

impl EsdfBlock {
    fn new(index: BlockIndex) -> Self {
        Self {
            index,
            nbr: [NONE; 27],
            vox: [EMPTY_VOXEL; BLOCK_VOXELS],
        }
    }
}

/// Bucket priority queue over integer squared distances.
#[derive(Debug, Clone, Default)]
struct BucketQueue {
    buckets: Vec<Vec<(u32, u16)>>,
    cur: usize,
    len: usize,
    /// Every item pushed since the last reset (their queue states are cleared afterwards).
    touched: Vec<(u32, u16)>,
}

impl BucketQueue {
    fn reset(&mut self, max_key: usize) {
        if self.buckets.len() != max_key + 1 {
            self.buckets = vec![Vec::new(); max_key + 1];
        }
        for b in &mut self.buckets {
            b.clear();
        }
        self.cur = 0;
        self.len = 0;
        self.touched.clear();
    }
    #[inline]
    fn push(&mut self, key: i32, item: (u32, u16)) {
        let k = (key.max(0) as usize).min(self.buckets.len() - 1);
        self.buckets[k].push(item);
        self.touched.push(item);
        if k < self.cur {
            self.cur = k;
        }
        self.len += 1;
    }
    #[inline]
    fn pop(&mut self) -> Option<(u32, u16)> {
        if self.len == 0 {
            return None;
        }
        while self.buckets[self.cur].is_empty() {
            self.cur += 1;
        }
        self.len -= 1;
        self.buckets[self.cur].pop()
    }
}

/// What one ESDF update did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct EsdfUpdateStats {
    /// TSDF blocks scanned for site changes.
    pub scanned_blocks: usize,
    /// ESDF blocks newly allocated.
    pub new_blocks: usize,
    /// Sites added / removed.
    pub sites_added: usize,
    /// Sites removed.
    pub sites_removed: usize,
    /// Queue entries processed.
    pub processed: usize,
    /// Microseconds spent scanning blocks for site changes.
    pub scan_us: u64,
    /// Microseconds spent propagating.
    pub propagate_us: u64,
}

/// The incremental ESDF layer.
#[derive(Debug, Clone)]
pub struct EsdfLayer {
    config: EsdfConfig,
    voxel_size: f64,
    blocks: Vec<EsdfBlock>,
    index: FxHashMap<BlockIndex, u32>,
    queue: BucketQueue,
    max_d2: i32,
}

const N6: [[i32; 3]; 6] = [
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
];

fn n26() -> Vec<[i32; 3]> {
    let mut v = Vec::with_capacity(26);
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                if dx != 0 || dy != 0 || dz != 0 {
                    v.push([dx, dy, dz]);
                }
            }
        }
    }
    v
}

#[inline]
fn local_coords(l: u16) -> [i32; 3] {
    let l = l as usize;
    [
        (l % BLOCK_SIDE) as i32,
        ((l / BLOCK_SIDE) % BLOCK_SIDE) as i32,
        (l / (BLOCK_SIDE * BLOCK_SIDE)) as i32,
    ]
}

impl EsdfLayer {
    /// An empty ESDF for a TSDF of voxel size `voxel_size` (m).
    pub fn new(config: EsdfConfig, voxel_size: f64) -> Self {
        let r = (config.max_distance / voxel_size).ceil() as i32;
        Self {
            config,
            voxel_size,
            blocks: Vec::new(),
            index: FxHashMap::default(),
            queue: BucketQueue::default(),
            max_d2: r * r,
        }
    }

    /// The layer's parameters.
    pub fn config(&self) -> &EsdfConfig {
        &self.config
    }

    /// Number of allocated ESDF blocks.
    pub fn num_blocks(&self) -> usize {
        self.blocks.len()
    }

    fn alloc(&mut self, bi: BlockIndex) -> (u32, bool) {
        if let Some(&id) = self.index.get(&bi) {
            return (id, false);
        }
        let id = self.blocks.len() as u32;
        let mut blk = EsdfBlock::new(bi);
        blk.nbr[13] = id;
        for dz in -1..=1i32 {
            for dy in -1..=1i32 {
                for dx in -1..=1i32 {
                    if dx == 0 && dy == 0 && dz == 0 {
                        continue;
                    }
                    let nb = [bi[0] + dx, bi[1] + dy, bi[2] + dz];
                    if let Some(&m) = self.index.get(&nb) {
                        let o = ((dx + 1) + 3 * (dy + 1) + 9 * (dz + 1)) as usize;
                        blk.nbr[o] = m;
                        self.blocks[m as usize].nbr[26 - o] = id;
                    }
                }
            }
        }
        self.blocks.push(blk);
        self.index.insert(bi, id);
        (id, true)
    }

    /// Global voxel index of handle (block id, local).
    #[inline]
    fn global(&self, b: u32, l: u16) -> [i32; 3] {
        let bi = self.blocks[b as usize].index;
        let c = local_coords(l);
        let s = BLOCK_SIDE as i32;
        [bi[0] * s + c[0], bi[1] * s + c[1], bi[2] * s + c[2]]
    }

    #[inline]
    fn neighbor(&self, b: u32, c: [i32; 3], d: [i32; 3]) -> Option<(u32, u16, [i32; 3])> {
        let s = BLOCK_SIDE as i32;
        let n = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
        let off = |x: i32| {
            if x < 0 {
                -1
            } else if x >= s {
                1
            } else {
                0
            }
        };
        let (ox, oy, oz) = (off(n[0]), off(n[1]), off(n[2]));
        let nb = if ox == 0 && oy == 0 && oz == 0 {
            b
        } else {
            let m = self.blocks[b as usize].nbr[((ox + 1) + 3 * (oy + 1) + 9 * (oz + 1)) as usize];
            if m == NONE {
                return None;
            }
            m
        };
        let lc = [n[0] - ox * s, n[1] - oy * s, n[2] - oz * s];
        Some((
            nb,
            local_linear(lc[0] as usize, lc[1] as usize, lc[2] as usize) as u16,
            lc,
        ))
    }

    #[inline]
    fn is_site(&self, b: u32, l: u16) -> bool {
        b != NONE && self.blocks[b as usize].vox[l as usize].flags & F_SITE != 0
    }

    /// Bring the ESDF up to date with the TSDF blocks listed in `changed` (e.g. from
    /// [`TsdfLayer::take_updated_blocks`]).
    pub fn update(&mut self, tsdf: &TsdfLayer, changed: &[BlockIndex]) -> EsdfUpdateStats {
        let mut stats = EsdfUpdateStats::default();
        let t0 = std::time::Instant::now();
        self.queue.reset(self.max_d2 as usize);
        let min_w = self.config.min_weight;
        let mut new_ids = Vec::new();
        // A voxel's site status depends on its face neighbours, so blocks next to a changed
        // block are rescanned too.
        let mut scan: crate::hash::FxHashSet<BlockIndex> = changed.iter().copied().collect();
        for bi in changed {
            for d in N6 {
                let nb = [bi[0] + d[0], bi[1] + d[1], bi[2] + d[2]];
                if self.index.contains_key(&nb) {
                    scan.insert(nb);
                }
            }
        }
        let mut scan: Vec<BlockIndex> = scan.into_iter().collect();
        scan.sort_unstable();
        for bi in &scan {
            let Some(tb) = tsdf.block(bi) else { continue };
            stats.scanned_blocks += 1;
            let (id, fresh) = self.alloc(*bi);
            if fresh {
                stats.new_blocks += 1;
                new_ids.push(id);
            }
            // Face-neighbour TSDF blocks for zero-crossing tests across block borders.
            let nbr_blocks: [Option<&TsdfBlock>; 6] = std::array::from_fn(|k| {
                let d = N6[k];
                tsdf.block(&[bi[0] + d[0], bi[1] + d[1], bi[2] + d[2]])
            });
            let mask = site_mask(tb, &nbr_blocks, min_w);
            let eb = &mut self.blocks[id as usize];
            for (l, &site) in mask.iter().enumerate() {
                let w = tb.weight[l];
                let d = tb.distance[l];
                let observed = w >= min_w;
                let f = eb.vox[l].flags;
                let mut nf = f & !(F_OBSERVED | F_INSIDE);
                if observed {
                    nf |= F_OBSERVED;
                    if d < 0.0 {
                        nf |= F_INSIDE;
                    }
                }
                let was_site = f & F_SITE != 0;
                if site && !was_site {
                    nf = (nf | F_SITE) & !(F_RAISE | Q_MASK) | Q_FW_QUEUED;
                    eb.vox[l].dist2 = 0;
                    eb.vox[l].site_block = id;
                    eb.vox[l].site_local = l as u16;
                    self.queue.push(0, (id, l as u16));
                    stats.sites_added += 1;
                } else if !site && was_site {
                    nf = (nf & !(F_SITE | Q_MASK)) | F_RAISE | Q_FW_QUEUED;
                    eb.vox[l].dist2 = INF;
                    eb.vox[l].site_block = NONE;
                    self.queue.push(0, (id, l as u16));
                    stats.sites_removed += 1;
                }
                eb.vox[l].flags = nf;
            }
        }
        // Seed new blocks from the faces of their existing neighbours.
        for &id in &new_ids {
            for d in N6 {
                let o = ((d[0] + 1) + 3 * (d[1] + 1) + 9 * (d[2] + 1)) as usize;
                let m = self.blocks[id as usize].nbr[o];
                if m == NONE {
                    continue;
                }
                // Face of m adjacent to id: coordinate along the axis = 0 if d positive else 7.
                let ax = if d[0] != 0 {
                    0
                } else if d[1] != 0 {
                    1
                } else {
                    2
                };
                let fixed = if d[ax] > 0 { 0 } else { BLOCK_SIDE - 1 };
                for a in 0..BLOCK_SIDE {
                    for b in 0..BLOCK_SIDE {
                        let lc = match ax {
                            0 => [fixed, a, b],
                            1 => [a, fixed, b],
                            _ => [a, b, fixed],
                        };
                        let l = local_linear(lc[0], lc[1], lc[2]);
                        let mb = &mut self.blocks[m as usize];
                        if mb.vox[l].site_block != NONE && mb.vox[l].flags & F_RAISE == 0 {
                            mb.vox[l].flags = (mb.vox[l].flags & !Q_MASK) | Q_FW_QUEUED;
                            let k = mb.vox[l].dist2;
                            self.queue.push(k, (m, l as u16));
                        }
                    }
                }
            }
        }
        let t1 = std::time::Instant::now();
        stats.processed = self.propagate();
        stats.scan_us = (t1 - t0).as_micros() as u64;
        stats.propagate_us = t1.elapsed().as_micros() as u64;
        stats
    }

    fn propagate(&mut self) -> usize {
        let nbrs: Vec<[i32; 3]> = if self.config.connectivity_26 {
            n26()
        } else {
            N6.to_vec()
        };
        let mut processed = 0usize;
        while let Some((b, l)) = self.queue.pop() {
            let (bu, lu) = (b as usize, l as usize);
            let f = self.blocks[bu].vox[lu].flags;
            if f & Q_MASK == Q_FW_PROCESSED {
                continue;
            }
            processed += 1;
            let c = local_coords(l);
            if f & F_RAISE != 0 {
                for d in &nbrs {
                    let Some((nb, nl, _)) = self.neighbor(b, c, *d) else {
                        continue;
                    };
                    let (nbu, nlu) = (nb as usize, nl as usize);
                    let nblk = &self.blocks[nbu];
                    let nsb = nblk.vox[nlu].site_block;
                    let nf = nblk.vox[nlu].flags;
                    if nsb != NONE && nf & F_RAISE == 0 {
                        let nsl = nblk.vox[nlu].site_local;
                        let k = nblk.vox[nlu].dist2;
                        if !self.is_site(nsb, nsl) {
                            let nblk = &mut self.blocks[nbu];
                            nblk.vox[nlu].flags = (nf & !Q_MASK) | Q_FW_QUEUED | F_RAISE;
                            nblk.vox[nlu].site_block = NONE;
                            nblk.vox[nlu].dist2 = INF;
                            self.queue.push(k, (nb, nl));
                        } else if nf & Q_MASK != Q_FW_QUEUED {
                            self.blocks[nbu].vox[nlu].flags = (nf & !Q_MASK) | Q_FW_QUEUED;
                            self.queue.push(k, (nb, nl));
                        }
                    }
                }
                let blk = &mut self.blocks[bu];
                blk.vox[lu].flags = (blk.vox[lu].flags & !(F_RAISE | Q_MASK)) | Q_BW_PROCESSED;
            } else {
                let sb = self.blocks[bu].vox[lu].site_block;
                let sl = self.blocks[bu].vox[lu].site_local;
                if sb == NONE || !self.is_site(sb, sl) {
                    continue;
                }
                self.blocks[bu].vox[lu].flags = (f & !Q_MASK) | Q_FW_PROCESSED;
                let sg = self.global(sb, sl);
                let me = self.global(b, l);
                for d in &nbrs {
                    let Some((nb, nl, _)) = self.neighbor(b, c, *d) else {
                        continue;
                    };
                    let (nbu, nlu) = (nb as usize, nl as usize);
                    let nf = self.blocks[nbu].vox[nlu].flags;
                    if nf & F_RAISE != 0 {
                        continue;
                    }
                    let g = [
                        me[0] + d[0] - sg[0],
                        me[1] + d[1] - sg[1],
                        me[2] + d[2] - sg[2],
                    ];
                    let nd2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                    if nd2 > self.max_d2 {
                        continue;
                    }
                    let cur = self.blocks[nbu].vox[nlu].dist2;
                    let mut overwrite = nd2 < cur;
                    if !overwrite && nd2 == cur {
                        let nsb = self.blocks[nbu].vox[nlu].site_block;
                        let nsl = self.blocks[nbu].vox[nlu].site_local;
                        overwrite = nsb == NONE || !self.is_site(nsb, nsl);
                    }
                    if overwrite {
                        let nblk = &mut self.blocks[nbu];
                        nblk.vox[nlu].flags = (nf & !Q_MASK) | Q_FW_QUEUED;
                        nblk.vox[nlu].dist2 = nd2;
                        nblk.vox[nlu].site_block = sb;
                        nblk.vox[nlu].site_local = sl;
                        self.queue.push(nd2, (nb, nl));
                    }
                }
            }
        }
        // Every update starts with clean queue states.
        for &(b, l) in &self.queue.touched {
            self.blocks[b as usize].vox[l as usize].flags &= !Q_MASK;
        }
        processed
    }

    /// Voxel lookup: (observed, inside, squared distance in voxels or `None` beyond range).
    #[inline]
    fn lookup(&self, v: VoxelIndex) -> Option<(bool, bool, Option<i32>)> {
        let (bi, l) = crate::tsdf::split_voxel_index(v);
        let id = *self.index.get(&bi)?;
        let blk = &self.blocks[id as usize];
        let f = blk.vox[l].flags;
        let d2 = blk.vox[l].dist2;
        Some((
            f & F_OBSERVED != 0,
            f & F_INSIDE != 0,
            (d2 != INF).then_some(d2),
        ))
    }

    /// Signed ESDF value (m) of the voxel with global index `v`: `None` if unobserved; saturates
    /// at `max_distance`; negative behind surfaces (inside objects).
    pub fn voxel_distance(&self, v: VoxelIndex) -> Option<f64> {
        let (obs, inside, d2) = self.lookup(v)?;
        if !obs {
            return None;
        }
        let half = 0.5 * self.voxel_size;
        let d = match d2 {
            Some(d2) => (d2 as f64).sqrt() * self.voxel_size,
            None => self.config.max_distance,
        };
        Some(if inside {
            -(d - half).max(0.0)
        } else {
            (d + half).min(self.config.max_distance)
        })
    }

    /// Signed ESDF value of the voxel containing `p` (nearest voxel, no interpolation).
    pub fn distance_at(&self, p: &Point3<f64>) -> Option<f64> {
        let inv = 1.0 / self.voxel_size;
        self.voxel_distance([
            (p.x * inv).floor() as i32,
            (p.y * inv).floor() as i32,
            (p.z * inv).floor() as i32,
        ])
    }

    /// Trilinear interpolation (value and gradient) of the signed ESDF; `None` unless all 8
    /// surrounding voxel centres are observed.
    pub fn interpolate(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let inv = 1.0 / self.voxel_size;
        let g = p.coords * inv - Vector3::repeat(0.5);
        let base = [g.x.floor() as i32, g.y.floor() as i32, g.z.floor() as i32];
        let f = Vector3::new(
            g.x - base[0] as f64,
            g.y - base[1] as f64,
            g.z - base[2] as f64,
        );
        let mut vals = [0.0; 8];
        for (k, val) in vals.iter_mut().enumerate() {
            let v = [
                base[0] + (k & 1) as i32,
                base[1] + ((k >> 1) & 1) as i32,
                base[2] + ((k >> 2) & 1) as i32,
            ];
            *val = self.voxel_distance(v)?;
        }
        Some(trilinear(&vals, &f, inv))
    }

    /// Every observed voxel: (global index, signed distance in m). For tests and visualisation.
    pub fn observed_voxels(&self) -> Vec<(VoxelIndex, f64)> {
        let mut out = Vec::new();
        for blk in &self.blocks {
            for l in 0..BLOCK_VOXELS {
                if blk.vox[l].flags & F_OBSERVED == 0 {
                    continue;
                }
                let v = crate::tsdf::voxel_index_of(blk.index, l);
                if let Some(d) = self.voxel_distance(v) {
                    out.push((v, d));
                }
            }
        }
        out
    }
}

impl SignedDistanceField for EsdfLayer {
    fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        self.interpolate(p).map(|(d, _)| d)
    }
    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (d, g) = self.interpolate(p)?;
        (g.norm_squared() > 1e-12).then_some((d, g))
    }
}
