//! The fallen-pose dataset (paper Sec. II-A): the robot is dropped from a random height in [1, 2] m
//! with a uniformly random orientation, position and joint configuration onto every terrain kind at
//! random difficulty, simulated until it settles, and the settled state is kept. Recovery episodes
//! reset from these states.
//!
//! File format (little endian): magic `QWPOSES1`, u32 header length, JSON header ([`PoseHeader`]),
//! then `count` records of (u32 tile index, nq f64 qpos, nv f64 qvel). Written atomically; a partial
//! file is a valid smaller dataset, so a killed run resumes from it.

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
        let chunk = 2000;
        let mut next_attempt = dataset.header.attempts;
        while dataset.poses.len() < target {
            let want = (target - dataset.poses.len()).min(chunk);
            // Some attempts give nothing (~10% of drops do not settle in time); ask for a little more
            // than needed (the loop goes on until `target`).
            let n = (want as u64) * 11 / 10 + 8;
            let attempts: Vec<u64> = (next_attempt..next_attempt + n).collect();
            next_attempt += attempts.len() as u64;
            dataset.header.attempts = next_attempt;
            let results: Vec<Option<Pose>> = pool.install(|| {
                attempts
                    .par_chunks(64)
                    .map(|ixs| {
                        let mut sim = world.make_sim()?;
                        let mut sample = make_sampler()?;
                        Ok(ixs.iter().map(|&i| sample(&mut sim, i)).collect::<Vec<_>>())
                    })
                    .collect::<Result<Vec<Vec<_>>, TaskError>>()
                    .map(|v| v.into_iter().flatten().collect())
            })?;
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

    /// Loads and checks a dataset against the robot and terrain it will be used with.
    pub fn load(path: &Path, world: &SimWorld) -> Result<PoseDataset, TaskError> {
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
