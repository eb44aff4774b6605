//! The fallen-pose dataset (paper Sec. II-A): the robot is dropped from a random height in [1, 2] m
//! with a uniformly random orientation, position and joint configuration onto every terrain kind at
//! random difficulty, simulated until it settles, and the settled state is kept. Recovery episodes
//! reset from these states.
//!
//! File format (little endian): magic `QWPOSES1`, u32 header length, JSON header ([`PoseHeader`]),
//! then `count` records of (u32 tile index, nq f64 qpos, nv f64 qvel). Written atomically; a partial
//! file is a valid smaller dataset, so a killed run resumes from it.

use crate::shard::{check_one_run, first_difference, ShardHeader};
use crate::{write_atomic, TaskError};
use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use quadwheel_sim::{Ground, JointTargets, RobotSim, SimWorld, Terrain};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"QWPOSES1";
pub const FORMAT_VERSION: u32 = 1;

/// What made a dataset; a dataset for another robot or terrain is refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseHeader {
    pub format: String,
    pub version: u32,
    pub robot: String,
    /// FNV-1a of the robot parameters and the terrain config (TOML/JSON text).
    pub robot_hash: u64,
    pub terrain_hash: u64,
    pub nq: usize,
    pub nv: usize,
    pub seed: u64,
    pub count: usize,
    /// Drop attempts used so far (attempt i draws from stream i of the seed): resuming continues here.
    pub attempts: u64,
    pub made_by: String,
    /// How the states were made: `drops` (settled after a drop, the paper's dataset) or `push-falls`
    /// (caught as a walking robot, pushed, starts to fall). Files without the field are drops.
    #[serde(default = "drops_source")]
    pub source: String,
    /// Set on a shard's file (`collect-poses --shard I/N`): the run it belongs to and which of its
    /// attempts it ran; `quadwheel merge` puts the shards back together into the file the unsharded
    /// run writes. Absent from an unsharded file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<PoseShardInfo>,
}

/// What a shard of a collection ran. Attempts go in blocks of `block` (block b is attempts
/// `b * block .. (b + 1) * block`), the blocks round robin over the shards; a shard runs its blocks
/// in turn until, by its own yield, the run's collection will not reach them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseShardInfo {
    /// The run (`kind` `collect-poses`), this shard, the settings and input hashes.
    pub run: ShardHeader,
    /// The run's `--count`.
    pub target: usize,
    /// Attempts per block.
    pub block: u64,
    /// This shard's blocks run so far: its first `blocks` (block `index + k * count`, k < `blocks`).
    pub blocks: u64,
    /// The attempt each pose of the file came from, ascending (the others of its blocks gave none).
    pub pose_attempts: Vec<u64>,
}

/// The `kind` of a pose shard's run.
pub const POSE_SHARD_KIND: &str = "collect-poses";

/// Attempts a block of a sharded collection of `target` poses holds (the same for every shard and
/// the merge): small runs still spread over their shards, big ones go in blocks of 64.
pub fn shard_block(target: usize) -> u64 {
    (target as u64).div_ceil(64).clamp(4, 64)
}

/// Poses an unsharded collection asks for per round (it saves after each).
const COLLECT_ROUND: usize = 2000;

/// Attempts an unsharded round that still wants `want` poses runs: some attempts give nothing
/// (~10% of drops do not settle in time), so a little more than needed.
fn round_attempts(want: usize) -> u64 {
    (want as u64) * 11 / 10 + 8
}

fn drops_source() -> String {
    "drops".into()
}

/// One attempt at a start state: `(sim, attempt index)` -> the state, or `None` when the attempt
/// gave none (a drop that did not settle, a push that did not topple).
pub type PoseSampler<'a> = Box<dyn FnMut(&mut RobotSim, u64) -> Option<Pose> + 'a>;

/// One settled pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    pub tile: u32,
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

#[derive(Debug, Clone)]
pub struct PoseDataset {
    pub header: PoseHeader,
    pub poses: Vec<Pose>,
}

pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

pub fn robot_hash(robot: &RobotConfig) -> u64 {
    fnv1a(format!("{robot:?}").as_bytes())
}

pub fn terrain_hash(terrain: &Terrain) -> u64 {
    // Fields that came after the first datasets, as their unset value prints: left out of the text
    // while unset, a config hashes as it did before them, so those datasets still load.
    let c = &terrain.config;
    let later_fields = [
        (c.border == 0.0, ", border: 0.0"),
        (c.slope_platform.is_none(), ", slope_platform: None"),
        (c.slope_border.is_none(), ", slope_border: None"),
    ];
    let mut text = format!("{c:?}");
    for (unset, printed) in later_fields {
        if unset {
            text = text.replace(printed, "");
        }
    }
    fnv1a(text.as_bytes())
}

/// Drop parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DropConfig {
    pub min_height: f64,
    pub max_height: f64,
    /// Horizontal spread around the tile centre, m.
    pub spread: f64,
    /// PD gain scale during the fall (a loosely held random posture).
    pub gain_scale: f64,
    pub max_settle_s: f64,
    pub settle_speed: f64,
}

impl Default for DropConfig {
    fn default() -> Self {
        DropConfig {
            min_height: 1.0,
            max_height: 2.0,
            spread: 1.0,
            gain_scale: 0.3,
            max_settle_s: 3.0,
            settle_speed: 0.05,
        }
    }
}

/// A uniformly random rotation (Shoemake), quaternion (w, x, y, z).
pub fn random_quat<R: Rng>(rng: &mut R) -> [f64; 4] {
    let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
    let tau = std::f64::consts::TAU;
    [
        (1.0 - u1).sqrt() * (tau * u2).sin(),
        (1.0 - u1).sqrt() * (tau * u2).cos(),
        u1.sqrt() * (tau * u3).sin(),
        u1.sqrt() * (tau * u3).cos(),
    ]
}

/// Drops the robot once with pose-index-derived randomness and returns the settled state
/// (`None` if the sim went unstable or did not settle).
pub fn drop_once(
    sim: &mut RobotSim,
    terrain: &Terrain,
    cfg: &DropConfig,
    seed: u64,
    index: u64,
) -> Option<Pose> {
    drop_on(sim, terrain, cfg, seed, index, None)
}

/// A uniformly drawn tile among those `accept` takes, and a point within `spread` of its centre
/// (each axis): `(tile index, x, y)`, `None` when no tile is accepted.
pub fn random_tile_point<R: Rng>(
    terrain: &Terrain,
    rng: &mut R,
    spread: f64,
    accept: impl Fn(&quadwheel_sim::terrain::Tile) -> bool,
) -> Option<(usize, f64, f64)> {
    let candidates: Vec<usize> = (0..terrain.tiles.len())
        .filter(|&i| accept(&terrain.tiles[i]))
        .collect();
    if candidates.is_empty() {
        return None;
    }
    let tile_ix = candidates[rng.gen_range(0..candidates.len())];
    let c = terrain.tiles[tile_ix].center;
    let x = c[0] + rng.gen_range(-spread..=spread);
    let y = c[1] + rng.gen_range(-spread..=spread);
    Some((tile_ix, x, y))
}

/// As [`drop_once`], restricted to tiles of the given kinds.
pub fn drop_on(
    sim: &mut RobotSim,
    terrain: &Terrain,
    cfg: &DropConfig,
    seed: u64,
    index: u64,
    kinds: Option<&[quadwheel_sim::TerrainKind]>,
) -> Option<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let (tile_ix, x, y) = random_tile_point(terrain, &mut rng, cfg.spread, |t| {
        kinds.is_none_or(|k| k.contains(&t.kind))
    })?;
    let z = terrain.height_at(x, y) + rng.gen_range(cfg.min_height..=cfg.max_height);
    let limits = sim.robot.joint_limits();
    let q: [f64; NUM_JOINTS] = std::array::from_fn(|i| {
        let [lo, hi] = limits[i];
        if lo.is_finite() {
            rng.gen_range(lo..hi)
        } else {
            rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI)
        }
    });
    sim.set_pose([x, y, z], random_quat(&mut rng), &q);
    let saved = sim.scale;
    sim.scale.kp = cfg.gain_scale;
    let targets = JointTargets {
        leg_pos: std::array::from_fn(|i| q[i]),
        wheel_vel: [0.0; 4],
        wheel_hold: None,
    };
    let steps = (cfg.max_settle_s / sim.physics_cfg.control_dt()).ceil() as usize;
    let mut still = 0;
    let mut result = None;
    for step in 0..steps {
        if !sim.control_step(&targets) {
            break;
        }
        let v = sim.base_lin_vel_world();
        let w = sim.base_ang_vel();
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let spin = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        still = if speed < cfg.settle_speed && spin < 4.0 * cfg.settle_speed {
            still + 1
        } else {
            0
        };
        if step >= 25 && still >= 10 {
            let (qpos, qvel) = sim.state();
            result = Some(Pose {
                tile: tile_ix as u32,
                qpos,
                qvel,
            });
            break;
        }
    }
    sim.scale = saved;
    result
}

impl PoseDataset {
    pub fn new_header(world: &SimWorld, seed: u64) -> Result<PoseHeader, TaskError> {
        let Ground::Terrain(terrain) = world.ground.as_ref() else {
            return Err(TaskError::Config {
                origin: "collect-poses".into(),
                msg: "needs a terrain ground".into(),
            });
        };
        Ok(PoseHeader {
            format: "quadwheel-poses".into(),
            version: FORMAT_VERSION,
            robot: world.robot.name.clone(),
            robot_hash: robot_hash(&world.robot),
            terrain_hash: terrain_hash(terrain),
            nq: world.index.nq,
            nv: world.index.nv,
            seed,
            count: 0,
            attempts: 0,
            made_by: format!("quadwheel {} collect-poses", env!("CARGO_PKG_VERSION")),
            source: drops_source(),
            shard: None,
        })
    }

    /// Collects drop poses `have..target` in parallel chunks, calling `progress(done)` and saving to
    /// `out` after every chunk (so a kill loses at most one chunk).
    pub fn collect(
        world: &SimWorld,
        drop: &DropConfig,
        dataset: PoseDataset,
        target: usize,
        out: &Path,
        threads: usize,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<PoseDataset, TaskError> {
        let Ground::Terrain(terrain) = world.ground.as_ref() else {
            return Err(TaskError::Config {
                origin: "collect-poses".into(),
                msg: "needs a terrain ground".into(),
            });
        };
        let seed = dataset.header.seed;
        Self::collect_with(world, dataset, target, out, threads, progress, &|| {
            Ok(Box::new(move |sim: &mut RobotSim, i: u64| {
                drop_once(sim, terrain, drop, seed, i)
            }))
        })
    }

    /// As [`collect`](Self::collect) with any sampler: `make_sampler` gives each worker its own
    /// (a policy to run, say); attempt `i` must depend only on `i` and the dataset's seed, so the
    /// result is the same whatever the thread count or resume point.
    pub fn collect_with<'a>(
        world: &SimWorld,
        mut dataset: PoseDataset,
        target: usize,
        out: &Path,
        threads: usize,
        progress: &(dyn Fn(usize) + Sync),
        make_sampler: &(dyn Fn() -> Result<PoseSampler<'a>, TaskError> + Sync),
    ) -> Result<PoseDataset, TaskError> {
        let pool = quadwheel_sim::vec::thread_pool(threads);
        let mut next_attempt = dataset.header.attempts;
        while dataset.poses.len() < target {
            let want = (target - dataset.poses.len()).min(COLLECT_ROUND);
            // The loop goes on until `target`.
            let n = round_attempts(want);
            let attempts: Vec<u64> = (next_attempt..next_attempt + n).collect();
            next_attempt += attempts.len() as u64;
            dataset.header.attempts = next_attempt;
            let results = Self::run_attempts_in(&pool, world, &attempts, make_sampler)?;
            for p in results.into_iter().flatten() {
                if dataset.poses.len() < target {
                    dataset.poses.push(p);
                }
            }
            dataset.header.count = dataset.poses.len();
            dataset.save(out)?;
            progress(dataset.poses.len());
        }
        Ok(dataset)
    }

    /// Runs the given attempts in parallel (chunks of 64, a simulator and a sampler each) and
    /// returns what each gave, in order.
    pub fn run_attempts<'a>(
        world: &SimWorld,
        attempts: &[u64],
        threads: usize,
        make_sampler: &(dyn Fn() -> Result<PoseSampler<'a>, TaskError> + Sync),
    ) -> Result<Vec<Option<Pose>>, TaskError> {
        let pool = quadwheel_sim::vec::thread_pool(threads);
        Self::run_attempts_in(&pool, world, attempts, make_sampler)
    }

    fn run_attempts_in<'a>(
        pool: &rayon::ThreadPool,
        world: &SimWorld,
        attempts: &[u64],
        make_sampler: &(dyn Fn() -> Result<PoseSampler<'a>, TaskError> + Sync),
    ) -> Result<Vec<Option<Pose>>, TaskError> {
        pool.install(|| {
            attempts
                .par_chunks(64)
                .map(|ixs| {
                    let mut sim = world.make_sim()?;
                    let mut sample = make_sampler()?;
                    Ok(ixs.iter().map(|&i| sample(&mut sim, i)).collect::<Vec<_>>())
                })
                .collect::<Result<Vec<Vec<_>>, TaskError>>()
                .map(|v| v.into_iter().flatten().collect())
        })
    }

    /// Collects a shard's share of a run (`dataset.header.shard` says which, and how far it got:
    /// a killed shard resumes from its file): its blocks of attempts in turn, saving to `out` after
    /// each batch, until the run's collection, at this shard's yield (plus a margin), will not reach
    /// its next block. The attempts are those an unsharded run makes (attempt `i` depends only on
    /// `i` and the seed), so [`merge_pose_shards`] gives the unsharded run's file.
    pub fn collect_shard<'a>(
        world: &SimWorld,
        mut dataset: PoseDataset,
        out: &Path,
        threads: usize,
        progress: &(dyn Fn(usize) + Sync),
        make_sampler: &(dyn Fn() -> Result<PoseSampler<'a>, TaskError> + Sync),
    ) -> Result<PoseDataset, TaskError> {
        let Some(mut info) = dataset.header.shard.clone() else {
            return Err(TaskError::Config {
                origin: "collect-poses --shard".into(),
                msg: "the dataset has no shard record".into(),
            });
        };
        let pool = quadwheel_sim::vec::thread_pool(threads);
        let (shard, block) = (info.run.shard, info.block);
        let per_batch = (COLLECT_ROUND as u64).div_ceil(block).max(1);
        loop {
            // The attempts the whole run needs, at this shard's yield so far (all of the first
            // `target` before any), with a margin: 2 % and two blocks.
            let done = info.blocks * block;
            let need = if done == 0 {
                info.target as f64
            } else {
                let succ = (dataset.poses.len() as f64).max(1.0);
                info.target as f64 * done as f64 / succ * 1.02 + 2.0 * block as f64
            };
            let batch: Vec<u64> = (info.blocks..info.blocks + per_batch)
                .map(|k| shard.index as u64 + k * shard.count as u64)
                .take_while(|&b| ((b * block) as f64) < need)
                .collect();
            if batch.is_empty() {
                break;
            }
            let attempts: Vec<u64> = batch
                .iter()
                .flat_map(|&b| b * block..(b + 1) * block)
                .collect();
            let results = Self::run_attempts_in(&pool, world, &attempts, make_sampler)?;
            for (&i, p) in attempts.iter().zip(results) {
                if let Some(p) = p {
                    dataset.poses.push(p);
                    info.pose_attempts.push(i);
                }
            }
            info.blocks += batch.len() as u64;
            dataset.header.count = dataset.poses.len();
            dataset.header.attempts = info.blocks * block;
            dataset.header.shard = Some(info.clone());
            dataset.save(out)?;
            progress(dataset.poses.len());
        }
        Ok(dataset)
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let header = serde_json::to_vec(&self.header).unwrap_or_default();
        let mut b = Vec::with_capacity(
            12 + header.len() + self.poses.len() * (4 + 8 * (self.header.nq + self.header.nv)),
        );
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&(header.len() as u32).to_le_bytes());
        b.extend_from_slice(&header);
        for p in &self.poses {
            b.extend_from_slice(&p.tile.to_le_bytes());
            for v in p.qpos.iter().chain(p.qvel.iter()) {
                b.extend_from_slice(&v.to_le_bytes());
            }
        }
        b
    }

    pub fn save(&self, path: &Path) -> Result<(), TaskError> {
        write_atomic(path, &self.to_bytes())
    }

    /// Loads and checks a dataset against the robot and terrain it will be used with: the header's
    /// hashes and every record ([`check_record`]; a bad record is refused naming its index, the
    /// field and the value).
    pub fn load(path: &Path, world: &SimWorld) -> Result<PoseDataset, TaskError> {
        let d = Self::read(path)?;
        let (header, p) = (&d.header, path.display().to_string());
        let bad = |msg: String| TaskError::BadFile {
            path: p.clone(),
            msg,
        };
        let expect = Self::new_header(world, header.seed)?;
        if header.robot_hash != expect.robot_hash
            || header.nq != expect.nq
            || header.nv != expect.nv
        {
            return Err(bad(format!(
                "made for robot `{}` with other parameters than `{}`",
                header.robot, expect.robot
            )));
        }
        if header.terrain_hash != expect.terrain_hash {
            return Err(bad("made for another terrain config".into()));
        }
        for (i, pose) in d.poses.iter().enumerate() {
            check_record(pose, world).map_err(|msg| bad(format!("record {i}: {msg}")))?;
        }
        Ok(d)
    }

    /// Reads a dataset file, checking its format only (not the robot or terrain it is for).
    pub fn read(path: &Path) -> Result<PoseDataset, TaskError> {
        let p = path.display().to_string();
        let bad = |msg: String| TaskError::BadFile {
            path: p.clone(),
            msg,
        };
        let bytes = std::fs::read(path).map_err(|source| TaskError::Io {
            path: p.clone(),
            source,
        })?;
        if bytes.len() < 12 || &bytes[..8] != MAGIC {
            return Err(bad("not a quadwheel pose dataset (bad magic)".into()));
        }
        let hl = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
        let header: PoseHeader = bytes
            .get(12..12 + hl)
            .ok_or_else(|| bad("truncated header".into()))
            .and_then(|h| serde_json::from_slice(h).map_err(|e| bad(format!("bad header: {e}"))))?;
        if header.version != FORMAT_VERSION {
            return Err(bad(format!(
                "format version {} (this build reads {FORMAT_VERSION})",
                header.version
            )));
        }
        let rec = 4 + 8 * (header.nq + header.nv);
        let body = &bytes[12 + hl..];
        if body.len() != header.count * rec {
            return Err(bad(format!(
                "truncated: header says {} poses, file holds {} bytes of records",
                header.count,
                body.len()
            )));
        }
        let poses = body
            .chunks_exact(rec)
            .map(|r| {
                let tile = u32::from_le_bytes([r[0], r[1], r[2], r[3]]);
                let vals: Vec<f64> = r[4..]
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                    .collect();
                Pose {
                    tile,
                    qpos: vals[..header.nq].to_vec(),
                    qvel: vals[header.nq..].to_vec(),
                }
            })
            .collect();
        Ok(PoseDataset { header, poses })
    }
}

/// How far a record's base quaternion may be from unit norm.
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;
/// How far (rad) a record's leg joint may be beyond its limit: MuJoCo's limits are soft, and a hard
/// landing presses a joint past its stop (up to 0.25 rad in 1,000 drops on the Isaac Lab layout).
pub const JOINT_LIMIT_TOLERANCE: f64 = 0.5;
/// The base height (world z, m) a record may have: from this far below the ground plane (z = 0,
/// under every terrain) to this far above the terrain's highest point (drops start at most 2 m
/// above the ground).
pub const BASE_HEIGHT_MARGIN_M: [f64; 2] = [0.5, 3.0];
/// The largest speed (m/s, rad/s) of any velocity of a record: a settled or falling robot moves at
/// a few m/s, its wheels at tens of rad/s.
pub const MAX_RECORD_SPEED: f64 = 100.0;

/// Checks one record against the robot and ground of `world`: every value finite, the tile one of
/// the terrain's, the base height within [`BASE_HEIGHT_MARGIN_M`] of the ground's range, the
/// base quaternion unit (within [`QUAT_NORM_TOLERANCE`]), each leg joint within its limits (plus
/// [`JOINT_LIMIT_TOLERANCE`]), each velocity within [`MAX_RECORD_SPEED`]. The error names the field
/// and its value.
pub fn check_record(pose: &Pose, world: &SimWorld) -> Result<(), String> {
    let ix = &world.index;
    if pose.qpos.len() != ix.nq || pose.qvel.len() != ix.nv {
        return Err(format!(
            "{} qpos and {} qvel values, the model has {} and {}",
            pose.qpos.len(),
            pose.qvel.len(),
            ix.nq,
            ix.nv
        ));
    }
    if let Some((k, v)) = pose.qpos.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(format!("qpos[{k}] is {v} (not finite)"));
    }
    if let Some((k, v)) = pose.qvel.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(format!("qvel[{k}] is {v} (not finite)"));
    }
    if let Ground::Terrain(t) = world.ground.as_ref() {
        if pose.tile as usize >= t.tiles.len() {
            return Err(format!(
                "tile is {} (the terrain has {} tiles)",
                pose.tile,
                t.tiles.len()
            ));
        }
    }
    let r = ix.root_qpos;
    let z = pose.qpos[r + 2];
    let top = match world.ground.as_ref() {
        Ground::Terrain(t) => t.max_height(),
        Ground::World(w) => w
            .boxes
            .iter()
            .map(|b| b.center[2] + b.size[2] / 2.0)
            .fold(0.0, f64::max),
    };
    let (lo, hi) = (-BASE_HEIGHT_MARGIN_M[0], top + BASE_HEIGHT_MARGIN_M[1]);
    if !(lo..=hi).contains(&z) {
        return Err(format!(
            "base height (qpos[{}]) is {z} m, outside {lo} to {hi} m (the ground plane less \
             {} m to the terrain's top, {top} m, plus {} m)",
            r + 2,
            BASE_HEIGHT_MARGIN_M[0],
            BASE_HEIGHT_MARGIN_M[1]
        ));
    }
    let q = &pose.qpos[r + 3..r + 7];
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
        return Err(format!(
            "base quaternion (qpos[{}..{}]) is {q:?}, norm {norm} (not unit within \
             {QUAT_NORM_TOLERANCE})",
            r + 3,
            r + 7
        ));
    }
    for (j, [lo, hi]) in world.robot.joint_limits().into_iter().enumerate() {
        let a = ix.joint_qpos[j];
        let v = pose.qpos[a];
        if v < lo - JOINT_LIMIT_TOLERANCE || v > hi + JOINT_LIMIT_TOLERANCE {
            return Err(format!(
                "joint {} (qpos[{a}]) is {v} rad, outside its limits [{lo}, {hi}] \
                 (+/- {JOINT_LIMIT_TOLERANCE})",
                quadwheel_robot::JOINT_NAMES[j]
            ));
        }
    }
    if let Some((k, v)) = pose
        .qvel
        .iter()
        .enumerate()
        .find(|(_, v)| v.abs() > MAX_RECORD_SPEED)
    {
        return Err(format!(
            "qvel[{k}] is {v} (beyond the {MAX_RECORD_SPEED} a settled or falling robot reaches)"
        ));
    }
    Ok(())
}

/// The merge's top-up: given attempts no shard ran, what each gives (see [`merge_pose_shards`]).
pub type TopUp<'a> = dyn FnMut(&[u64]) -> Result<Vec<Option<Pose>>, TaskError> + 'a;

/// Where an attempt of a sharded run stands: run by a shard (and what it gave), or by none.
enum Attempt<'p> {
    Ran(Option<&'p Pose>),
    NotRun,
}

/// Puts the shard files of one `collect-poses --shard I/N` run (`files`: a name for the messages and
/// the file as [`PoseDataset::read`] gives it) back together into the file the unsharded run writes,
/// byte for byte: the same poses (the first `--count` attempts that gave one, in attempt order) and
/// the same header (the attempts its rounds used). Refuses files of another run, a shard missing or
/// given twice, by name. Attempts the run needs that no shard ran (a shard that stopped early, at a
/// yield below the others') are run by `top_up` (given the attempts, it returns what each gave);
/// returns the dataset and how many attempts that took.
pub fn merge_pose_shards(
    files: &[(&str, PoseDataset)],
    top_up: &mut TopUp<'_>,
) -> Result<(PoseDataset, usize), TaskError> {
    let err = |m: String| TaskError::Merge(m);
    let mut infos = Vec::with_capacity(files.len());
    for (name, d) in files {
        let Some(info) = &d.header.shard else {
            return Err(err(format!(
                "{name} is not a shard file (no shard record): an unsharded collection needs no merge"
            )));
        };
        if info.run.kind != POSE_SHARD_KIND {
            return Err(err(format!(
                "{name} is a shard of `{}`, not of `{POSE_SHARD_KIND}`",
                info.run.kind
            )));
        }
        if info.pose_attempts.len() != d.poses.len() {
            return Err(err(format!(
                "{name}: {} poses but {} attempts recorded for them",
                d.poses.len(),
                info.pose_attempts.len()
            )));
        }
        infos.push(info);
    }
    let named: Vec<(&str, &ShardHeader)> = files
        .iter()
        .zip(&infos)
        .map(|((n, _), i)| (*n, &i.run))
        .collect();
    // What the file says of its run besides the settings: the same robot, terrain, seed, source,
    // program version, size and blocks in every shard.
    let about = |d: &PoseDataset, i: &PoseShardInfo| {
        let h = &d.header;
        serde_json::json!({
            "robot": h.robot, "robot_hash": h.robot_hash, "terrain_hash": h.terrain_hash,
            "nq": h.nq, "nv": h.nv, "seed": h.seed, "source": h.source, "made_by": h.made_by,
            "format": h.format, "version": h.version, "target": i.target, "block": i.block,
        })
    };
    let about0 = about(&files[0].1, infos[0]);
    for ((name, d), i) in files.iter().zip(&infos).skip(1) {
        if let Some((key, a, b)) = first_difference(&about0, &about(d, i), "header") {
            return Err(err(format!(
                "{name} is not of the same run as {}: {key} is {b} there, {a} in {}",
                files[0].0, files[0].0
            )));
        }
    }
    let order = check_one_run(&named)?;
    let n = infos[0].run.shard.count as u64;
    let (block, target) = (infos[0].block, infos[0].target);
    for &k in &order {
        let (name, i) = (files[k].0, infos[k]);
        let own =
            |a: u64| (a / block) % n == i.run.shard.index as u64 && (a / block) / n < i.blocks;
        if let Some(a) = i.pose_attempts.iter().find(|&&a| !own(a)) {
            return Err(err(format!(
                "{name} (shard {}) holds a pose of attempt {a}, which it did not run",
                i.run.shard
            )));
        }
        if i.pose_attempts.windows(2).any(|w| w[0] >= w[1]) {
            return Err(err(format!("{name}: its poses are not in attempt order")));
        }
    }
    let lookup = |a: u64| -> Attempt<'_> {
        let b = a / block;
        let k = order[(b % n) as usize];
        let (d, i) = (&files[k].1, infos[k]);
        if b / n >= i.blocks {
            return Attempt::NotRun;
        }
        Attempt::Ran(i.pose_attempts.binary_search(&a).ok().map(|j| &d.poses[j]))
    };
    // The unsharded run's rounds, replayed over the shards' attempts.
    let mut extra: std::collections::HashMap<u64, Option<Pose>> = Default::default();
    let mut poses: Vec<Pose> = Vec::with_capacity(target);
    let mut next = 0u64;
    while poses.len() < target {
        let n_round = round_attempts((target - poses.len()).min(COLLECT_ROUND));
        let (start, end) = (next, next + n_round);
        next = end;
        let mut a = start;
        while a < end && poses.len() < target {
            match lookup(a) {
                Attempt::Ran(p) => {
                    poses.extend(p.cloned());
                    a += 1;
                }
                Attempt::NotRun => match extra.get(&a) {
                    Some(p) => {
                        poses.extend(p.clone());
                        a += 1;
                    }
                    None => {
                        let missing: Vec<u64> = (a..end)
                            .filter(|&x| matches!(lookup(x), Attempt::NotRun))
                            .collect();
                        let got = top_up(&missing)?;
                        if got.len() != missing.len() {
                            return Err(err(format!(
                                "the top-up gave {} results for {} attempts",
                                got.len(),
                                missing.len()
                            )));
                        }
                        extra.extend(missing.into_iter().zip(got));
                    }
                },
            }
        }
    }
    let mut header = files[order[0]].1.header.clone();
    header.shard = None;
    header.count = poses.len();
    header.attempts = next;
    Ok((PoseDataset { header, poses }, extra.len()))
}
