//! Prior-map building (`quadwheel map build`): the robot is placed at the poses of a scripted survey
//! sweep over the world (grid positions x several headings, with `RobotSim::set_pose`), the
//! simulated depth camera captures a frame at each, and every frame is integrated into a
//! [`VoxelMap`] with the TRUE camera pose (a survey with known poses). Only boxes with
//! `in_prior_map = true` exist in the surveyed world, so obstacles marked otherwise are seen only
//! by the live map during navigation.

use std::time::Instant;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use quadwheel_map::{CameraIntrinsics, DepthImage, MapConfig, TsdfConfig, VoxelMap};
use quadwheel_robot::{RobotConfig, World, WorldBox};
use quadwheel_sim::sensors::{DepthCamera, DepthCameraConfig};
use quadwheel_sim::{Ground, PhysicsConfig, SimWorld};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Errors of the evaluation glue.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The simulator refused the world or robot.
    #[error(transparent)]
    Sim(#[from] quadwheel_sim::SimError),
    /// The localizer refused its configuration.
    #[error(transparent)]
    Loc(#[from] quadwheel_loc::LocError),
    /// The global planner found no path.
    #[error("planning failed: {0}")]
    Plan(#[from] quadwheel_nav::PlanError),
    /// A policy file could not be loaded.
    #[error(transparent)]
    Policy(#[from] quadwheel_rl::RlError),
    /// An invalid setting or input.
    #[error("{0}")]
    Config(String),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    /// An output (report plot, recording) could not be produced.
    #[error("{}: {msg}", path.display())]
    Output {
        path: std::path::PathBuf,
        msg: String,
    },
}

impl EvalError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> EvalError {
        EvalError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Version of the survey's position layout ([`survey_positions`]): a map cache keyed by it is
/// rebuilt when the layout changes.
pub const SURVEY_VERSION: u32 = 3;

/// Survey settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapBuildConfig {
    /// Mapping layers.
    pub map: MapConfig,
    /// The survey camera (mount as on the robot; resolution and noise as wanted).
    pub camera: DepthCameraConfig,
    /// Grid spacing of survey positions (m).
    pub spacing: f64,
    /// Headings per position, evenly over 360 degrees.
    pub headings: usize,
    /// Survey positions are kept this far inside the world's bounding box of boxes (m).
    pub margin: f64,
    /// Positions whose centre is closer than this to a box footprint are skipped (m).
    pub clearance: f64,
    /// Seed of the depth noise.
    pub seed: u64,
}

impl Default for MapBuildConfig {
    fn default() -> Self {
        Self {
            // Carve free space along every ray so the open floor is KNOWN free in the 2D slice (the
            // default allocates only the truncation band, leaving it unknown).
            map: MapConfig {
                tsdf: TsdfConfig {
                    free_space_carving: 5.0,
                    ..TsdfConfig::default()
                },
                ..MapConfig::default()
            },
            camera: DepthCameraConfig {
                width: 160,
                height: 120,
                ..DepthCameraConfig::default()
            },
            spacing: 1.0,
            headings: 8,
            margin: 0.5,
            clearance: 0.45,
            seed: 0,
        }
    }
}

/// What a survey did (`map build --json` adds the map crate's file report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapBuildReport {
    /// World name.
    pub world: String,
    /// Depth frames integrated.
    pub frames: usize,
    /// Survey positions used (after skipping those inside or next to boxes).
    pub positions: usize,
    /// TSDF blocks allocated.
    pub blocks: usize,
    /// Boxes in the prior map / in the world.
    pub boxes_in_map: usize,
    /// Boxes in the world file.
    pub boxes_total: usize,
    /// Wall time of the whole survey (s).
    pub seconds: f64,
}

/// 2D distance from `(x, y)` to a yawed box's footprint (0 inside).
pub fn footprint_distance(b: &WorldBox, x: f64, y: f64) -> f64 {
    let (s, c) = b.yaw.sin_cos();
    let (dx, dy) = (x - b.center[0], y - b.center[1]);
    let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
    let ex = (lx.abs() - b.size[0] / 2.0).max(0.0);
    let ey = (ly.abs() - b.size[1] / 2.0).max(0.0);
    ex.hypot(ey)
}

/// World-axis bounding box `[min_x, min_y, max_x, max_y]` of the boxes' footprints, `None` for no boxes.
pub fn world_bounds(world: &World) -> Option<[f64; 4]> {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for w in &world.boxes {
        let (s, c) = w.yaw.sin_cos();
        let hx = (c * w.size[0]).abs() / 2.0 + (s * w.size[1]).abs() / 2.0;
        let hy = (s * w.size[0]).abs() / 2.0 + (c * w.size[1]).abs() / 2.0;
        b[0] = b[0].min(w.center[0] - hx);
        b[1] = b[1].min(w.center[1] - hy);
        b[2] = b[2].max(w.center[0] + hx);
        b[3] = b[3].max(w.center[1] + hy);
    }
    b[0].is_finite().then_some(b)
}

/// Camera intrinsics of the simulated depth camera.
pub fn camera_intrinsics(cfg: &DepthCameraConfig) -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(cfg.width, cfg.height, cfg.hfov_deg.to_radians())
}

/// `(position, quaternion w,x,y,z)` to an isometry.
pub fn iso_from(pos: [f64; 3], q: [f64; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(pos)),
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
    )
}

/// The world as the prior map knows it: only boxes with `in_prior_map`.
pub fn prior_world(world: &World) -> World {
    World {
        boxes: world
            .boxes
            .iter()
            .filter(|b| b.in_prior_map)
            .copied()
            .collect(),
        ..world.clone()
    }
}

/// The survey's positions: a serpentine grid at `spacing` over the boxes' bounding box (less
/// `margin`), skipping positions within `clearance` of a box; then the start, the goal and the
/// points of a grid four times finer that lie farther than 1.5 `spacing` from every position so
/// far, so passages narrower than the grid (a corridor between two grid lines) are surveyed too.
pub fn survey_positions(world: &World, bounds: [f64; 4], cfg: &MapBuildConfig) -> Vec<(f64, f64)> {
    let clear = |x: f64, y: f64| {
        world
            .boxes
            .iter()
            .all(|b| footprint_distance(b, x, y) >= cfg.clearance)
    };
    let serpentine = |step: f64| {
        let (x0, y0) = (bounds[0] + cfg.margin, bounds[1] + cfg.margin);
        let (x1, y1) = (bounds[2] - cfg.margin, bounds[3] - cfg.margin);
        let nx = ((x1 - x0) / step).floor().max(0.0) as usize + 1;
        let ny = ((y1 - y0) / step).floor().max(0.0) as usize + 1;
        (0..ny).flat_map(move |j| {
            (0..nx).map(move |i| {
                // Serpentine, as a robot would drive it.
                let ii = if j % 2 == 0 { i } else { nx - 1 - i };
                (x0 + ii as f64 * step, y0 + j as f64 * step)
            })
        })
    };
    let mut spots: Vec<(f64, f64)> = serpentine(cfg.spacing)
        .filter(|&(x, y)| clear(x, y))
        .collect();
    let fill = 1.5 * cfg.spacing;
    let ends = [(world.start.x, world.start.y), (world.goal.x, world.goal.y)];
    for (x, y) in ends.into_iter().chain(serpentine(cfg.spacing / 4.0)) {
        if clear(x, y) && spots.iter().all(|&(a, b)| (x - a).hypot(y - b) > fill) {
            spots.push((x, y));
        }
    }
    spots
}

/// The most survey grid positions a map build takes (before skipping those next to boxes): at the
/// default 1 m spacing a world 50 m by 50 m across, some minutes of survey (the shipped worlds
/// hold 50 to 130). A bigger world is refused before the survey, naming its bounds.
pub const MAX_SURVEY_POSITIONS: usize = 2_500;

/// Survey grid positions over `bounds` at `cfg.spacing` (what [`survey_positions`]'s coarse grid
/// holds before skipping those next to boxes), as a float so a huge world does not overflow.
fn survey_grid_size(bounds: [f64; 4], cfg: &MapBuildConfig) -> f64 {
    let n = |lo: f64, hi: f64| {
        ((hi - lo - 2.0 * cfg.margin) / cfg.spacing)
            .floor()
            .max(0.0)
            + 1.0
    };
    n(bounds[0], bounds[2]) * n(bounds[1], bounds[3])
}

/// Survey `world` with the simulated depth camera and build the prior map (ESDF up to date). A
/// world whose survey grid would exceed [`MAX_SURVEY_POSITIONS`] is refused before the survey.
pub fn build_prior_map(
    world: &World,
    cfg: &MapBuildConfig,
) -> Result<(VoxelMap, MapBuildReport), EvalError> {
    let t0 = Instant::now();
    if !(cfg.spacing > 0.0 && cfg.spacing.is_finite()) || cfg.headings == 0 {
        return Err(EvalError::Config(format!(
            "map build: spacing must be > 0 and headings >= 1 (got {} and {})",
            cfg.spacing, cfg.headings
        )));
    }
    let surveyed = prior_world(world);
    let bounds = world_bounds(world).ok_or_else(|| {
        EvalError::Config(format!("world `{}` has no boxes to survey", world.name))
    })?;
    let grid = survey_grid_size(bounds, cfg);
    if grid > MAX_SURVEY_POSITIONS as f64 {
        return Err(EvalError::Config(format!(
            "map build: world `{}` spans x {:.1} to {:.1} m, y {:.1} to {:.1} m: {grid:.0} survey \
             positions at {} m spacing, more than the {MAX_SURVEY_POSITIONS} a map build takes",
            world.name, bounds[0], bounds[2], bounds[1], bounds[3], cfg.spacing
        )));
    }
    let robot = RobotConfig::default();
    let h = robot.nominal_base_height();
    let q = robot.default_joint_pos();
    let sim_world = SimWorld::new(
        robot,
        Ground::World(surveyed.clone()),
        PhysicsConfig::default(),
    )?;
    let mut sim = sim_world.make_sim()?;
    let mut cam = DepthCamera::new(cfg.camera.clone());
    let intr = camera_intrinsics(&cfg.camera);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut map = VoxelMap::new(cfg.map);
    let mut depth = vec![0.0f32; cfg.camera.width * cfg.camera.height];
    let spots = survey_positions(world, bounds, cfg);
    let mut frames = 0usize;
    for &(x, y) in &spots {
        for k in 0..cfg.headings {
            let yaw = std::f64::consts::TAU * k as f64 / cfg.headings as f64;
            let quat = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
            sim.set_pose([x, y, h], quat, &q);
            let (p, qc) = cam.capture(&mut sim, &mut rng, &mut depth);
            let img = DepthImage {
                intrinsics: intr,
                depth: depth.clone(),
                stamp: frames as f64,
            };
            map.integrate(&img, &iso_from(p, qc));
            frames += 1;
        }
    }
    let positions = spots.len();
    map.update_esdf();
    let report = MapBuildReport {
        world: world.name.clone(),
        frames,
        positions,
        blocks: map.tsdf.num_blocks(),
        boxes_in_map: surveyed.boxes.len(),
        boxes_total: world.boxes.len(),
        seconds: t0.elapsed().as_secs_f64(),
    };
    tracing::info!(
        frames,
        positions,
        blocks = report.blocks,
        seconds = report.seconds,
        "prior map built"
    );
    Ok((map, report))
}
