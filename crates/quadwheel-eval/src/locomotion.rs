//! Locomotion evaluations (paper Sec. III-A): velocity tracking on a flat arena and terrain
//! robustness on slopes and pyramid stairs, both with the velocity-tracking policy run as deployed
//! (deterministic mean action, observation noise on, no domain randomisation, no pushes).
//!
//! - [`eval_tracking`]: the paper's protocol. Each episode starts at the centre of a flat 8 x 8 m
//!   arena and holds random commands (vx, vy, wz uniform in the task's ranges) for ~2 s each until
//!   the robot leaves the arena (or falls / times out). Measured base-frame velocities, averaged
//!   over the second half of each hold, are fitted against the commands per axis by least squares
//!   ([`fit_line`]); the R^2 of those fits is the headline figure. [`write_tracking_plots`] draws
//!   one scatter per axis with the ideal line y = x and the fitted line.
//! - [`eval_terrain`]: the robot starts at the centre of a test tile (its own single-tile world per
//!   terrain and difficulty) and is commanded 2 m/s forward; success = it leaves the tile with no
//!   trunk contact before the timeout. Slopes are a planar ramp rising along +x (facing +x is the
//!   ascent, -x the descent); steps are pyramid stairs (`StairsUp`: the centre is the top, walking
//!   out is the descent; `StairsDown`: the centre is the pit bottom, walking out is the ascent).
//!   [`write_terrain_plot`] draws success rate against difficulty with standard-error bands.
//!
//! Every episode / trial has its own random stream derived from the seed and its index, so results
//! are identical for a seed whatever the thread count.

#![warn(missing_docs)]

use plotters::prelude::*;
use quadwheel_rl::policy::Policy;
use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use quadwheel_sim::{
    Ground, JointTargets, SimError, SimWorld, Terrain, TerrainConfig, TerrainKind,
};
use quadwheel_tasks::locomotion::{
    locomotion_layout, write_loco_obs, LocoEnvState, LocomotionConfig, LocomotionTrainConfig,
};
use quadwheel_tasks::shard::Shard;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Salt of the tracking evaluation's random streams (keeps them apart from training's).
const TRACKING_SALT: u64 = 0x7ac6_0000_e7a1_0001;
/// Salt of the terrain evaluation's random streams.
const TERRAIN_SALT: u64 = 0x7e44_0000_e7a1_0002;
/// Episodes / trials per rayon work item (fixed, so chunking never depends on the thread count).
const CHUNK: usize = 4;

/// Errors of the locomotion evaluations.
#[derive(Debug, thiserror::Error)]
pub enum LocoEvalError {
    /// The simulator could not build a world or a robot.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The policy does not fit the locomotion task.
    #[error("policy does not fit the locomotion task: {0}")]
    Policy(String),
    /// Invalid evaluation settings.
    #[error("config: {0}")]
    Config(String),
    /// A plot could not be drawn.
    #[error("plot {path}: {msg}")]
    Plot {
        /// The PNG being written.
        path: String,
        /// What went wrong.
        msg: String,
    },
    /// File-system error on a path.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

// ---------------------------------------------------------------------------------------------
// Running the policy as deployed
// ---------------------------------------------------------------------------------------------

/// Maps a raw locomotion policy action to joint targets exactly as the training env does (the
/// task's [`LocomotionConfig::action_map`]).
pub fn loco_action_to_targets(
    action: &[f32],
    cfg: &LocomotionConfig,
    default_q: &[f64; NUM_JOINTS],
    limits: &[[f64; 2]; NUM_JOINTS],
) -> JointTargets {
    cfg.action_map().targets(action, default_q, limits)
}

/// Refuses a policy whose observation/action layout differs from the locomotion task's.
pub fn check_policy(policy: &Policy, cfg: &LocomotionConfig) -> Result<(), LocoEvalError> {
    match locomotion_layout(cfg).diff(policy.layout(), false) {
        Some(d) => Err(LocoEvalError::Policy(d)),
        None => Ok(()),
    }
}

/// The locomotion policy driving one robot in one world (buffers sized once).
struct Driver<'a> {
    cfg: &'a LocomotionConfig,
    ground: &'a Ground,
    policy: Policy,
    h_star: f64,
    default_q: [f64; NUM_JOINTS],
    limits: [[f64; 2]; NUM_JOINTS],
    obs: Vec<f32>,
    critic: Vec<f32>,
    action: Vec<f32>,
}

impl<'a> Driver<'a> {
    fn new(policy: &Policy, cfg: &'a LocomotionConfig, world: &'a SimWorld) -> Self {
        let layout = locomotion_layout(cfg);
        Driver {
            cfg,
            ground: world.ground.as_ref(),
            policy: policy.clone(),
            h_star: world.robot.nominal_base_height(),
            default_q: world.robot.default_joint_pos(),
            limits: world.robot.joint_limits(),
            obs: vec![0.0; layout.obs_dim()],
            critic: vec![0.0; layout.critic_obs_dim()],
            action: vec![0.0; layout.action_dim()],
        }
    }

    /// One control step with the state's current command; `false` if the physics went unstable.
    fn step(&mut self, e: &mut LocoEnvState) -> bool {
        write_loco_obs(
            e,
            self.cfg,
            self.ground,
            self.h_star,
            &self.default_q,
            &mut self.obs,
            &mut self.critic,
        );
        self.policy.act(&self.obs, &mut self.action);
        let targets = loco_action_to_targets(&self.action, self.cfg, &self.default_q, &self.limits);
        let ok = e.sim.control_step(&targets);
        e.last_action.copy_from_slice(&self.action[..NUM_JOINTS]);
        e.step += 1;
        e.noise_step += 1;
        ok
    }

    /// Has the robot fallen (trunk contact or tilted beyond the task's fall threshold)?
    fn fell(&self, e: &LocoEnvState) -> bool {
        e.sim.contacts.trunk_contact || e.sim.projected_gravity()[2] > self.cfg.fall_gz
    }
}

/// A fresh per-robot state (nominal actuation, no added mass) with its noise stream.
fn new_state(world: &SimWorld, mut rng: ChaCha8Rng) -> Result<LocoEnvState, SimError> {
    use rand::Rng;
    let noise_seed = rng.gen();
    Ok(LocoEnvState {
        sim: world.make_sim()?,
        noise_seed,
        noise_step: 0,
        world: 0,
        rng,
        last_action: [0.0; NUM_JOINTS],
        command: [0.0; 3],
        step: 0,
        level: 0,
        start_xy: [0.0; 2],
        commanded_distance: 0.0,
        ret: 0.0,
        term_sums: [0.0; 13],
        tracking_err: [0.0; 3],
    })
}

/// Orientation with heading `yaw` on a ground tilted by `pitch_up` about world y (a ramp rising
/// along +x tilts the base normal towards -x: a rotation of -angle about y).
fn tilted_yaw_quat(yaw: f64, ramp_angle: f64) -> [f64; 4] {
    let qz = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
    let qy = [
        (-ramp_angle / 2.0).cos(),
        0.0,
        (-ramp_angle / 2.0).sin(),
        0.0,
    ];
    quadwheel_sim::sensors::quat_mul(qy, qz)
}

fn seeded(seed: u64, salt: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ salt);
    rng.set_stream(stream);
    rng
}

// ---------------------------------------------------------------------------------------------
// Least-squares fit
// ---------------------------------------------------------------------------------------------

/// Ordinary least-squares fit y = slope x + intercept and its goodness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinearFit {
    /// Coefficient of determination of the fitted line, 1 - SS_res / SS_tot (NaN if undefined:
    /// fewer than two points or no spread in y).
    pub r2: f64,
    /// Fitted slope (1 for perfect gain).
    pub slope: f64,
    /// Fitted intercept (0 for no bias).
    pub intercept: f64,
    /// R^2 of the ideal line y = x instead of the fitted one (can be negative).
    pub r2_ideal: f64,
    /// Root-mean-square of measured - commanded.
    pub rmse_ideal: f64,
    /// Number of points.
    pub n: usize,
}

/// Least-squares line through (x, y) pairs (the slices must be of equal length; extra entries of
/// the longer one are ignored). Undefined quantities are NaN (serialised as JSON `null`).
pub fn fit_line(x: &[f64], y: &[f64]) -> LinearFit {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let nf = n as f64;
    let mx = x.iter().sum::<f64>() / nf;
    let my = y.iter().sum::<f64>() / nf;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let ss_tot: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
    let (slope, intercept) = if n >= 2 && sxx > 0.0 {
        (sxy / sxx, my - sxy / sxx * mx)
    } else {
        (f64::NAN, f64::NAN)
    };
    let ss_res: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (b - (slope * a + intercept)).powi(2))
        .sum();
    let ss_ideal: f64 = x.iter().zip(y).map(|(a, b)| (b - a).powi(2)).sum();
    let defined = n >= 2 && ss_tot > 0.0;
    LinearFit {
        r2: if defined && slope.is_finite() {
            1.0 - ss_res / ss_tot
        } else {
            f64::NAN
        },
        slope,
        intercept,
        r2_ideal: if defined {
            1.0 - ss_ideal / ss_tot
        } else {
            f64::NAN
        },
        rmse_ideal: if n > 0 {
            (ss_ideal / nf).sqrt()
        } else {
            f64::NAN
        },
        n,
    }
}

// ---------------------------------------------------------------------------------------------
// Velocity tracking
// ---------------------------------------------------------------------------------------------

/// One value per velocity axis (JSON `{"vx":..,"vy":..,"wz":..}`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Axes<T> {
    /// Forward velocity axis.
    pub vx: T,
    /// Lateral velocity axis.
    pub vy: T,
    /// Yaw-rate axis.
    pub wz: T,
}

impl<T: Copy> Axes<T> {
    /// The axes as an array in (vx, vy, wz) order.
    pub fn to_array(&self) -> [T; 3] {
        [self.vx, self.vy, self.wz]
    }
}

/// Settings of the tracking protocol (defaults: the paper's).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingOptions {
    /// Edge of the square flat arena, m; an episode ends when the base leaves it.
    pub arena_m: f64,
    /// How long each command is held, s.
    pub hold_s: f64,
    /// Zero-command settling after the drop at the start, s (not recorded).
    pub settle_s: f64,
    /// Episode time limit, s.
    pub max_episode_s: f64,
    /// A hold cut short (the robot left the arena) still counts if at least this fraction of its
    /// measuring window (its second half) was observed.
    pub min_window_frac: f64,
}

impl Default for TrackingOptions {
    fn default() -> Self {
        TrackingOptions {
            arena_m: 8.0,
            hold_s: 2.0,
            settle_s: 0.5,
            max_episode_s: 30.0,
            min_window_frac: 0.5,
        }
    }
}

/// One held command and the measured response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingSample {
    /// Index of the episode the hold belongs to.
    pub episode: usize,
    /// Commanded (vx, vy, wz): m/s, m/s, rad/s.
    pub commanded: [f64; 3],
    /// Base-frame (vx, vy, wz) averaged over the second half of the hold.
    pub measured: [f64; 3],
    /// Length of the averaging window, s.
    pub window_s: f64,
}

/// How tracking episodes ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TrackingEnds {
    /// Episodes that ended by leaving the arena (the protocol's normal end).
    pub left_arena: usize,
    /// Episodes that ended in a fall (trunk contact or tilt).
    pub fell: usize,
    /// Episodes that reached the time limit.
    pub timed_out: usize,
    /// Episodes whose physics went unstable.
    pub unstable: usize,
}

/// Result of [`eval_tracking`]. JSON: `{"episodes":N,"r2":{"vx":x,"vy":x,"wz":x},"fits":{..},..}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingEval {
    /// Episodes run.
    pub episodes: usize,
    /// R^2 of the least-squares fit of measured against commanded, per axis.
    pub r2: Axes<f64>,
    /// The full fits per axis.
    pub fits: Axes<LinearFit>,
    /// Number of (commanded, measured) pairs (each hold gives one per axis).
    pub holds: usize,
    /// How the episodes ended.
    pub ends: TrackingEnds,
    /// Commanded ranges (min, max) per axis.
    pub ranges: Axes<[f64; 2]>,
    /// The protocol settings used.
    pub options: TrackingOptions,
    /// The seed used.
    pub seed: u64,
    /// Every hold's pair.
    pub samples: Vec<TrackingSample>,
}

/// How a tracking episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingEnd {
    /// Left the arena (the protocol's normal end).
    LeftArena,
    /// Fell (trunk contact or tilt).
    Fell,
    /// Reached the time limit.
    TimedOut,
    /// The physics went unstable.
    Unstable,
}

/// One tracking episode: its holds and how it ended (the record of a sharded `eval tracking`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingEpisode {
    /// Episode index (its random streams').
    pub episode: usize,
    /// How it ended.
    pub end: TrackingEnd,
    /// Its holds' pairs.
    pub samples: Vec<TrackingSample>,
}

fn tracking_episode(
    world: &SimWorld,
    cfg: &LocomotionConfig,
    policy: &Policy,
    opts: &TrackingOptions,
    seed: u64,
    ep: usize,
) -> Result<(Vec<TrackingSample>, TrackingEnd), SimError> {
    let mut cmd_rng = seeded(seed, TRACKING_SALT, 2 * ep as u64 + 1);
    let mut e = new_state(world, seeded(seed, TRACKING_SALT, 2 * ep as u64 + 2))?;
    let mut d = Driver::new(policy, cfg, world);
    let dt = world.physics.control_dt();
    let yaw: f64 = cmd_rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    e.sim.set_pose(
        [0.0, 0.0, d.h_star + 0.05],
        tilted_yaw_quat(yaw, 0.0),
        &d.default_q,
    );
    let half = opts.arena_m / 2.0;
    let max_steps = (opts.max_episode_s / dt).round() as u32;
    let hold_steps = ((opts.hold_s / dt).round() as u32).max(2);
    let window_start = hold_steps / 2;
    let min_window = ((hold_steps - window_start) as f64 * opts.min_window_frac)
        .ceil()
        .max(1.0) as u32;
    let mut samples = Vec::new();
    e.command = [0.0; 3];
    for _ in 0..(opts.settle_s / dt).round() as u32 {
        if !d.step(&mut e) {
            return Ok((samples, TrackingEnd::Unstable));
        }
        if d.fell(&e) {
            return Ok((samples, TrackingEnd::Fell));
        }
    }
    loop {
        e.command = [
            cmd_rng.gen_range(cfg.vx[0]..=cfg.vx[1]),
            cmd_rng.gen_range(cfg.vy[0]..=cfg.vy[1]),
            cmd_rng.gen_range(cfg.wz[0]..=cfg.wz[1]),
        ];
        let (mut sum, mut count) = ([0.0f64; 3], 0u32);
        let mut end = None;
        for k in 0..hold_steps {
            if !d.step(&mut e) {
                return Ok((samples, TrackingEnd::Unstable));
            }
            if d.fell(&e) {
                // The hold in progress is contaminated by the fall: dropped.
                return Ok((samples, TrackingEnd::Fell));
            }
            let p = e.sim.base_pos();
            if p[0].abs() > half || p[1].abs() > half {
                end = Some(TrackingEnd::LeftArena);
                break;
            }
            if k >= window_start {
                let (v, w) = (e.sim.base_lin_vel(), e.sim.base_ang_vel());
                for (s, m) in sum.iter_mut().zip([v[0], v[1], w[2]]) {
                    *s += m;
                }
                count += 1;
            }
            if e.step >= max_steps {
                end = Some(TrackingEnd::TimedOut);
                break;
            }
        }
        if count >= min_window {
            samples.push(TrackingSample {
                episode: ep,
                commanded: e.command,
                measured: sum.map(|s| s / count as f64),
                window_s: count as f64 * dt,
            });
        }
        if let Some(end) = end {
            return Ok((samples, end));
        }
    }
}

/// The flat arena world of the tracking protocol (one flat tile of `arena_m`).
pub fn tracking_world(
    cfg: &LocomotionTrainConfig,
    robot: RobotConfig,
    arena_m: f64,
) -> Result<SimWorld, LocoEvalError> {
    let tcfg = TerrainConfig {
        tile_size: arena_m,
        ..cfg.terrain.clone()
    };
    Ok(SimWorld::new(
        robot,
        Ground::Terrain(Terrain::single(&tcfg, TerrainKind::Flat, 0.0)),
        cfg.physics.clone(),
    )?)
}

/// The paper's velocity-tracking evaluation with the default [`TrackingOptions`] and robot:
/// `episodes` episodes on a flat 8 x 8 m arena, parallel over `threads` (0 = all cores),
/// deterministic for a `seed`.
pub fn eval_tracking(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    episodes: usize,
    seed: u64,
    threads: usize,
) -> Result<TrackingEval, LocoEvalError> {
    eval_tracking_with(
        policy,
        cfg,
        RobotConfig::default(),
        &TrackingOptions::default(),
        episodes,
        seed,
        threads,
    )
}

/// [`eval_tracking`] with explicit robot and protocol settings.
pub fn eval_tracking_with(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    robot: RobotConfig,
    opts: &TrackingOptions,
    episodes: usize,
    seed: u64,
    threads: usize,
) -> Result<TrackingEval, LocoEvalError> {
    let records = tracking_episodes(
        policy,
        cfg,
        robot,
        opts,
        episodes,
        seed,
        threads,
        Shard::ALL,
    )?;
    Ok(summarise_tracking(cfg, opts, seed, &records))
}

/// Runs `shard`'s episodes of an `episodes`-episode [`eval_tracking_with`] run (episode e is
/// shard e % N's), each as the unsharded run runs it; returns them in episode order.
#[allow(clippy::too_many_arguments)]
pub fn tracking_episodes(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    robot: RobotConfig,
    opts: &TrackingOptions,
    episodes: usize,
    seed: u64,
    threads: usize,
    shard: Shard,
) -> Result<Vec<TrackingEpisode>, LocoEvalError> {
    check_policy(policy, &cfg.task)?;
    if !(opts.arena_m > 0.0
        && opts.hold_s > 0.0
        && opts.max_episode_s > 0.0
        && opts.settle_s >= 0.0)
    {
        return Err(LocoEvalError::Config(format!(
            "tracking options must be positive: {opts:?}"
        )));
    }
    let task = &cfg.task;
    for (name, r) in [("vx", task.vx), ("vy", task.vy), ("wz", task.wz)] {
        if r[0].is_nan() || r[1].is_nan() || r[0] > r[1] {
            return Err(LocoEvalError::Config(format!(
                "task.{name} range {r:?} is empty"
            )));
        }
    }
    let world = tracking_world(cfg, robot, opts.arena_m)?;
    let pool = quadwheel_sim::vec::thread_pool(threads);
    let ids: Vec<usize> = (0..episodes).filter(|&ep| shard.owns(ep)).collect();
    let results: Vec<TrackingEpisode> = pool.install(|| {
        ids.par_chunks(CHUNK)
            .map(|chunk| {
                chunk
                    .iter()
                    .map(|&ep| {
                        tracking_episode(&world, task, policy, opts, seed, ep).map(
                            |(samples, end)| TrackingEpisode {
                                episode: ep,
                                end,
                                samples,
                            },
                        )
                    })
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<Vec<_>, SimError>>()
            .map(|v| v.into_iter().flatten().collect())
    })?;
    Ok(results)
}

/// The evaluation of the episodes `records` (in episode order) of a run seeded `seed`: the fits
/// over their holds in that order. [`eval_tracking_with`] and `quadwheel merge` both summarise
/// with it.
pub fn summarise_tracking(
    cfg: &LocomotionTrainConfig,
    opts: &TrackingOptions,
    seed: u64,
    records: &[TrackingEpisode],
) -> TrackingEval {
    let task = &cfg.task;
    let episodes = records.len();
    let mut ends = TrackingEnds::default();
    let mut samples = Vec::new();
    for r in records {
        match r.end {
            TrackingEnd::LeftArena => ends.left_arena += 1,
            TrackingEnd::Fell => ends.fell += 1,
            TrackingEnd::TimedOut => ends.timed_out += 1,
            TrackingEnd::Unstable => ends.unstable += 1,
        }
        samples.extend_from_slice(&r.samples);
    }
    let axis_fit = |k: usize| {
        let x: Vec<f64> = samples.iter().map(|s| s.commanded[k]).collect();
        let y: Vec<f64> = samples.iter().map(|s| s.measured[k]).collect();
        fit_line(&x, &y)
    };
    let fits = Axes {
        vx: axis_fit(0),
        vy: axis_fit(1),
        wz: axis_fit(2),
    };
    tracing::info!(
        episodes,
        holds = samples.len(),
        r2_vx = fits.vx.r2,
        r2_vy = fits.vy.r2,
        r2_wz = fits.wz.r2,
        "eval tracking"
    );
    TrackingEval {
        episodes,
        r2: Axes {
            vx: fits.vx.r2,
            vy: fits.vy.r2,
            wz: fits.wz.r2,
        },
        fits,
        holds: samples.len(),
        ends,
        ranges: Axes {
            vx: task.vx,
            vy: task.vy,
            wz: task.wz,
        },
        options: opts.clone(),
        seed,
        samples,
    }
}

// ---------------------------------------------------------------------------------------------
// Terrain robustness
// ---------------------------------------------------------------------------------------------

/// Settings of the terrain evaluation (defaults: the protocol).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainOptions {
    /// Slope levels, degrees (the last is difficulty 1).
    pub slope_levels_deg: Vec<f64>,
    /// Step-height levels, m (the first is difficulty 0, the last difficulty 1).
    pub step_levels_m: Vec<f64>,
    /// Forward speed command, m/s.
    pub speed: f64,
    /// Trial time limit, s.
    pub timeout_s: f64,
    /// Heading jitter, U[-j, j] rad.
    pub yaw_jitter_rad: f64,
    /// Start offset from the tile centre, U[-o, o] m in x and y.
    pub offset_m: f64,
}

impl Default for TerrainOptions {
    fn default() -> Self {
        TerrainOptions {
            slope_levels_deg: vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0],
            step_levels_m: vec![0.05, 0.075, 0.10, 0.125, 0.15, 0.20, 0.25],
            speed: 2.0,
            timeout_s: 10.0,
            yaw_jitter_rad: 0.1,
            offset_m: 0.1,
        }
    }
}

/// Failure causes of the trials of one level.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct TerrainFailures {
    /// Trials ended by a trunk contact.
    pub trunk_contact: usize,
    /// Tilted past the task's fall threshold without trunk contact.
    pub fell: usize,
    /// Trials that did not leave the tile in time.
    pub timeout: usize,
    /// Trials whose physics went unstable.
    pub unstable: usize,
}

/// One difficulty level of one curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainLevel {
    /// Difficulty in [0, 1] as the terrain generator takes it.
    pub difficulty: f64,
    /// The physical value: slope in degrees or step height in m (see the curve's `unit`).
    pub value: f64,
    /// Fraction of trials that left the tile without trunk contact in time.
    pub success_rate: f64,
    /// Trials run.
    pub trials: usize,
    /// Successful trials.
    pub successes: usize,
    /// Standard error of the success rate, sqrt(p (1 - p) / n).
    pub std_err: f64,
    /// Mean time to leave the tile over successful trials, s (NaN / null if none).
    pub mean_time_s: f64,
    /// Why the other trials failed.
    pub failures: TerrainFailures,
}

/// Success against difficulty for one terrain and direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainCurve {
    /// "slope" or "step".
    pub terrain: String,
    /// "ascent" or "descent".
    pub direction: String,
    /// Unit of the levels' `value`: "deg" or "m".
    pub unit: String,
    /// The levels, in the order of the options' level list.
    pub levels: Vec<TerrainLevel>,
}

/// Result of [`eval_terrain`]. JSON: `{"curves":[{"terrain":..,"direction":..,"levels":[..]}],..}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TerrainEval {
    /// Slope ascent, slope descent, step ascent, step descent.
    pub curves: Vec<TerrainCurve>,
    /// Trials per level.
    pub trials_per_level: usize,
    /// Edge of the test tile, m.
    pub tile_size_m: f64,
    /// The protocol settings used.
    pub options: TerrainOptions,
    /// The seed used.
    pub seed: u64,
}

/// How a terrain trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialEnd {
    /// Left the tile after this long (s).
    Success(f64),
    /// Trunk contact.
    Trunk,
    /// Tilted past the fall threshold.
    Fell,
    /// Did not leave the tile in time.
    Timeout,
    /// The physics went unstable.
    Unstable,
}

/// One terrain trial (the record of a sharded `eval terrain`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TerrainTrial {
    /// Index among the run's trials (curve, then level, then trial): shard `job % N`'s.
    pub job: usize,
    /// Curve (slope ascent, slope descent, step ascent, step descent).
    pub curve: usize,
    /// Level of the curve.
    pub level: usize,
    /// Trial of the level.
    pub trial: usize,
    /// How it ended.
    pub end: TrialEnd,
}

/// (terrain, direction, unit, tile kind, heading, levels as (difficulty, value)).
type CurveSpec = (
    &'static str,
    &'static str,
    &'static str,
    TerrainKind,
    f64,
    Vec<(f64, f64)>,
);

/// One trial on `world` (tile centred at the origin): heading `yaw0` plus jitter.
#[allow(clippy::too_many_arguments)]
fn terrain_trial(
    world: &SimWorld,
    terrain: &Terrain,
    ramp_angle: f64,
    yaw0: f64,
    cfg: &LocomotionConfig,
    policy: &Policy,
    opts: &TerrainOptions,
    mut rng: ChaCha8Rng,
) -> Result<TrialEnd, SimError> {
    let yaw = yaw0
        + if opts.yaw_jitter_rad > 0.0 {
            rng.gen_range(-opts.yaw_jitter_rad..=opts.yaw_jitter_rad)
        } else {
            0.0
        };
    let (x, y) = if opts.offset_m > 0.0 {
        (
            rng.gen_range(-opts.offset_m..=opts.offset_m),
            rng.gen_range(-opts.offset_m..=opts.offset_m),
        )
    } else {
        (0.0, 0.0)
    };
    let noise_rng = ChaCha8Rng::seed_from_u64(rng.gen());
    let mut e = new_state(world, noise_rng)?;
    let mut d = Driver::new(policy, cfg, world);
    let z = terrain.height_at(x, y) + d.h_star / ramp_angle.cos() + 0.05;
    e.sim
        .set_pose([x, y, z], tilted_yaw_quat(yaw, ramp_angle), &d.default_q);
    e.command = [opts.speed, 0.0, 0.0];
    let dt = world.physics.control_dt();
    let half = terrain.config.tile_size / 2.0;
    let max_steps = (opts.timeout_s / dt).round() as u32;
    for k in 1..=max_steps {
        if !d.step(&mut e) {
            return Ok(TrialEnd::Unstable);
        }
        if e.sim.contacts.trunk_contact {
            return Ok(TrialEnd::Trunk);
        }
        if e.sim.projected_gravity()[2] > cfg.fall_gz {
            return Ok(TrialEnd::Fell);
        }
        let p = e.sim.base_pos();
        if p[0].abs() > half || p[1].abs() > half {
            return Ok(TrialEnd::Success(k as f64 * dt));
        }
    }
    Ok(TrialEnd::Timeout)
}

/// Evaluates terrain robustness with the default [`TerrainOptions`] and robot: four curves (slope
/// ascent, slope descent, step ascent, step descent), `trials_per_level` trials per level, parallel
/// over `threads` (0 = all cores), deterministic for a `seed`.
pub fn eval_terrain(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    trials_per_level: usize,
    seed: u64,
    threads: usize,
) -> Result<TerrainEval, LocoEvalError> {
    eval_terrain_with(
        policy,
        cfg,
        RobotConfig::default(),
        &TerrainOptions::default(),
        trials_per_level,
        seed,
        threads,
    )
}

/// [`eval_terrain`] with explicit robot and protocol settings. Tiles take `cfg.terrain`'s tile
/// size, step width, platform and friction; slope and step difficulties are mapped onto
/// `max_slope_deg` = the largest slope level and `min/max_step_height` = the step-level range.
pub fn eval_terrain_with(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    robot: RobotConfig,
    opts: &TerrainOptions,
    trials_per_level: usize,
    seed: u64,
    threads: usize,
) -> Result<TerrainEval, LocoEvalError> {
    let records = terrain_trials(
        policy,
        cfg,
        robot,
        opts,
        trials_per_level,
        seed,
        threads,
        Shard::ALL,
    )?;
    summarise_terrain(cfg, opts, trials_per_level, seed, &records)
}

/// The test tiles' terrain config and the four curves of [`eval_terrain_with`].
fn terrain_specs(
    cfg: &LocomotionTrainConfig,
    opts: &TerrainOptions,
) -> Result<(TerrainConfig, Vec<CurveSpec>), LocoEvalError> {
    let bad = |m: String| Err(LocoEvalError::Config(m));
    if opts.slope_levels_deg.is_empty() || opts.step_levels_m.is_empty() {
        return bad("terrain levels must not be empty".into());
    }
    if opts
        .slope_levels_deg
        .iter()
        .any(|v| !(0.0..80.0).contains(v))
    {
        return bad(format!(
            "slope levels must be in [0, 80) degrees: {:?}",
            opts.slope_levels_deg
        ));
    }
    if opts.step_levels_m.iter().any(|v| !(*v > 0.0 && *v < 1.0)) {
        return bad(format!(
            "step levels must be in (0, 1) m: {:?}",
            opts.step_levels_m
        ));
    }
    if !(opts.timeout_s > 0.0
        && cfg.terrain.tile_size > cfg.terrain.platform
        && cfg.terrain.step_width > 0.0)
    {
        return bad("timeout, tile size (> platform) and step width must be positive".into());
    }
    let max_slope = opts.slope_levels_deg.iter().cloned().fold(0.0f64, f64::max);
    let (h_min, h_max) = opts
        .step_levels_m
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let tcfg = TerrainConfig {
        max_slope_deg: max_slope,
        min_step_height: h_min,
        max_step_height: h_max,
        ..cfg.terrain.clone()
    };
    let slope_d = |deg: f64| {
        if max_slope > 0.0 {
            deg / max_slope
        } else {
            0.0
        }
    };
    let step_d = |h: f64| {
        if h_max > h_min {
            (h - h_min) / (h_max - h_min)
        } else {
            0.0
        }
    };

    // (terrain, direction, unit, kind, heading, levels as (difficulty, value)).
    let slope_levels: Vec<(f64, f64)> = opts
        .slope_levels_deg
        .iter()
        .map(|&v| (slope_d(v), v))
        .collect();
    let step_levels: Vec<(f64, f64)> = opts.step_levels_m.iter().map(|&v| (step_d(v), v)).collect();
    let specs = vec![
        (
            "slope",
            "ascent",
            "deg",
            TerrainKind::Slope,
            0.0,
            slope_levels.clone(),
        ),
        (
            "slope",
            "descent",
            "deg",
            TerrainKind::Slope,
            std::f64::consts::PI,
            slope_levels,
        ),
        (
            "step",
            "ascent",
            "m",
            TerrainKind::StairsDown,
            0.0,
            step_levels.clone(),
        ),
        (
            "step",
            "descent",
            "m",
            TerrainKind::StairsUp,
            0.0,
            step_levels,
        ),
    ];
    Ok((tcfg, specs))
}

/// Runs `shard`'s trials of a [`eval_terrain_with`] run (trial `job` is shard `job % N`'s), each as
/// the unsharded run runs it; returns them in job order.
#[allow(clippy::too_many_arguments)]
pub fn terrain_trials(
    policy: &Policy,
    cfg: &LocomotionTrainConfig,
    robot: RobotConfig,
    opts: &TerrainOptions,
    trials_per_level: usize,
    seed: u64,
    threads: usize,
    shard: Shard,
) -> Result<Vec<TerrainTrial>, LocoEvalError> {
    check_policy(policy, &cfg.task)?;
    let (tcfg, specs) = terrain_specs(cfg, opts)?;
    // One world per (curve, level); slope ascent and descent could share theirs but compiling a
    // box world takes milliseconds.
    let mut worlds = Vec::new();
    for (ci, s) in specs.iter().enumerate() {
        for (li, &(d, _)) in s.5.iter().enumerate() {
            let terrain = Terrain::single(&tcfg, s.3, d);
            let world = SimWorld::new(
                robot.clone(),
                Ground::Terrain(terrain.clone()),
                cfg.physics.clone(),
            )?;
            let angle = if s.3 == TerrainKind::Slope {
                (d * tcfg.max_slope_deg).to_radians()
            } else {
                0.0
            };
            worlds.push((ci, li, world, terrain, angle));
        }
    }
    let jobs: Vec<(usize, usize, usize)> = (0..worlds.len())
        .flat_map(|w| (0..trials_per_level).map(move |t| (w, t)))
        .enumerate()
        .filter(|(job, _)| shard.owns(*job))
        .map(|(job, (w, t))| (job, w, t))
        .collect();
    let pool = quadwheel_sim::vec::thread_pool(threads);
    let task = &cfg.task;
    let trials: Vec<TerrainTrial> = pool.install(|| {
        jobs.par_chunks(CHUNK)
            .map(|chunk| {
                chunk
                    .iter()
                    .map(|&(job, w, t)| {
                        let (ci, li, world, terrain, angle) = &worlds[w];
                        let stream = ((*ci as u64) << 48) | ((*li as u64) << 32) | t as u64;
                        terrain_trial(
                            world,
                            terrain,
                            *angle,
                            specs[*ci].4,
                            task,
                            policy,
                            opts,
                            seeded(seed, TERRAIN_SALT, stream),
                        )
                        .map(|end| TerrainTrial {
                            job,
                            curve: *ci,
                            level: *li,
                            trial: t,
                            end,
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<Vec<_>, SimError>>()
            .map(|v| v.into_iter().flatten().collect())
    })?;
    Ok(trials)
}

/// The evaluation of the trials `records` (in job order) of a [`eval_terrain_with`] run seeded
/// `seed`: each level's figures over its trials in that order. [`eval_terrain_with`] and
/// `quadwheel merge` both summarise with it.
pub fn summarise_terrain(
    cfg: &LocomotionTrainConfig,
    opts: &TerrainOptions,
    trials_per_level: usize,
    seed: u64,
    records: &[TerrainTrial],
) -> Result<TerrainEval, LocoEvalError> {
    let (tcfg, specs) = terrain_specs(cfg, opts)?;
    let mut curves: Vec<TerrainCurve> = specs
        .iter()
        .map(|s| TerrainCurve {
            terrain: s.0.into(),
            direction: s.1.into(),
            unit: s.2.into(),
            levels: Vec::new(),
        })
        .collect();
    for (ci, s) in specs.iter().enumerate() {
        for (li, &(difficulty, value)) in s.5.iter().enumerate() {
            let mut failures = TerrainFailures::default();
            let mut times = Vec::new();
            let mut n = 0;
            for r in records.iter().filter(|r| r.curve == ci && r.level == li) {
                n += 1;
                match r.end {
                    TrialEnd::Success(t) => times.push(t),
                    TrialEnd::Trunk => failures.trunk_contact += 1,
                    TrialEnd::Fell => failures.fell += 1,
                    TrialEnd::Timeout => failures.timeout += 1,
                    TrialEnd::Unstable => failures.unstable += 1,
                }
            }
            let p = if n > 0 {
                times.len() as f64 / n as f64
            } else {
                f64::NAN
            };
            curves[ci].levels.push(TerrainLevel {
                difficulty,
                value,
                success_rate: p,
                trials: n,
                successes: times.len(),
                std_err: if n > 0 {
                    (p * (1.0 - p) / n as f64).sqrt()
                } else {
                    f64::NAN
                },
                mean_time_s: if times.is_empty() {
                    f64::NAN
                } else {
                    times.iter().sum::<f64>() / times.len() as f64
                },
                failures,
            });
        }
    }
    for c in &curves {
        let rates: Vec<String> = c
            .levels
            .iter()
            .map(|l| format!("{:.2}", l.success_rate))
            .collect();
        tracing::info!(terrain = %c.terrain, direction = %c.direction, rates = %rates.join(" "), "eval terrain");
    }
    Ok(TerrainEval {
        curves,
        trials_per_level,
        tile_size_m: tcfg.tile_size,
        options: opts.clone(),
        seed,
    })
}

/// Trials of a [`eval_terrain_with`] run: every level of the four curves, `trials_per_level` each.
pub fn terrain_trial_count(opts: &TerrainOptions, trials_per_level: usize) -> usize {
    2 * (opts.slope_levels_deg.len() + opts.step_levels_m.len()) * trials_per_level
}

// ---------------------------------------------------------------------------------------------
// Plots
// ---------------------------------------------------------------------------------------------

/// Ascent curves (the paper draws them orange).
const ASCENT_ORANGE: RGBColor = RGBColor(230, 120, 20);

impl From<crate::plot::PlotError> for LocoEvalError {
    fn from(e: crate::plot::PlotError) -> Self {
        match e {
            crate::plot::PlotError::Draw { path, msg } => LocoEvalError::Plot {
                path: path.display().to_string(),
                msg,
            },
            crate::plot::PlotError::Io { path, source } => LocoEvalError::Io {
                path: path.display().to_string(),
                source,
            },
        }
    }
}

fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&crate::plot::Area) -> Result<(), String>,
) -> Result<(), LocoEvalError> {
    Ok(crate::plot::draw_png(path, size, draw)?)
}

/// Writes `tracking_vx.png`, `tracking_vy.png`, `tracking_wz.png` into `dir` (created if needed):
/// measured against commanded, the ideal line y = x and the fitted line. Returns the paths.
pub fn write_tracking_plots(
    eval: &TrackingEval,
    dir: &Path,
) -> Result<Vec<PathBuf>, LocoEvalError> {
    let names = ["vx", "vy", "wz"];
    let units = ["m/s", "m/s", "rad/s"];
    let fits = eval.fits.to_array();
    let ranges = eval.ranges.to_array();
    let mut out = Vec::new();
    for k in 0..3 {
        let path = dir.join(format!("tracking_{}.png", names[k]));
        let pts: Vec<(f64, f64)> = eval
            .samples
            .iter()
            .map(|s| (s.commanded[k], s.measured[k]))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        let fit = fits[k];
        let (mut lo, mut hi) = (ranges[k][0], ranges[k][1]);
        for p in &pts {
            lo = lo.min(p.0).min(p.1);
            hi = hi.max(p.0).max(p.1);
        }
        if (hi - lo).is_nan() || hi - lo <= 1e-9 {
            (lo, hi) = (lo - 1.0, hi + 1.0);
        }
        let pad = 0.05 * (hi - lo);
        let (lo, hi) = (lo - pad, hi + pad);
        let caption = format!(
            "{}: R\u{b2} = {:.3} (to y = x: {:.3}), slope {:.3}, intercept {:.3}, n = {}",
            names[k], fit.r2, fit.r2_ideal, fit.slope, fit.intercept, fit.n
        );
        let (name, unit) = (names[k], units[k]);
        draw_png(&path, (640, 640), |root| {
            let s = |e: &dyn std::fmt::Display| e.to_string();
            let mut chart = ChartBuilder::on(root)
                .caption(caption, ("sans-serif", 15))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(lo..hi, lo..hi)
                .map_err(|e| s(&e))?;
            chart
                .configure_mesh()
                .x_desc(format!("commanded {name} ({unit})"))
                .y_desc(format!("measured {name} ({unit})"))
                .draw()
                .map_err(|e| s(&e))?;
            chart
                .draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, 3, BLUE.mix(0.5).filled())),
                )
                .map_err(|e| s(&e))?
                .label("holds")
                .legend(|(x, y)| Circle::new((x + 10, y), 3, BLUE.filled()));
            chart
                .draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.stroke_width(1)))
                .map_err(|e| s(&e))?
                .label("ideal y = x")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
            if fit.slope.is_finite() && fit.intercept.is_finite() {
                let f = |x: f64| fit.slope * x + fit.intercept;
                chart
                    .draw_series(LineSeries::new(
                        [(lo, f(lo)), (hi, f(hi))],
                        RED.stroke_width(2),
                    ))
                    .map_err(|e| s(&e))?
                    .label("least-squares fit")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| s(&e))?;
            Ok(())
        })?;
        out.push(path);
    }
    Ok(out)
}

/// Writes one PNG at `path`: success rate against difficulty, slopes (left, in degrees) and steps
/// (right, step height in m), ascent and descent as separate lines with standard-error bands.
pub fn write_terrain_plot(eval: &TerrainEval, path: &Path) -> Result<(), LocoEvalError> {
    draw_png(path, (1200, 480), |root| {
        let s = |e: &dyn std::fmt::Display| e.to_string();
        let panels = root.split_evenly((1, 2));
        for (area, (terrain, xdesc)) in panels
            .iter()
            .zip([("slope", "slope (deg)"), ("step", "step height (m)")])
        {
            let curves: Vec<&TerrainCurve> = eval
                .curves
                .iter()
                .filter(|c| c.terrain == terrain)
                .collect();
            let xs = curves.iter().flat_map(|c| c.levels.iter().map(|l| l.value));
            let (mut x0, mut x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            if !x0.is_finite() {
                (x0, x1) = (0.0, 1.0);
            }
            if x1 - x0 < 1e-9 {
                (x0, x1) = (x0 - 0.5 * x0.abs().max(1e-2), x1 + 0.5 * x1.abs().max(1e-2));
            }
            let pad = 0.03 * (x1 - x0);
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!(
                        "{terrain}: success rate ({} trials per level)",
                        eval.trials_per_level
                    ),
                    ("sans-serif", 18),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d((x0 - pad)..(x1 + pad), -0.02f64..1.02f64)
                .map_err(|e| s(&e))?;
            chart
                .configure_mesh()
                .x_desc(xdesc)
                .y_desc("success rate")
                .draw()
                .map_err(|e| s(&e))?;
            for c in curves {
                // The paper's colours: ascents orange, descents blue.
                let color = if c.direction == "ascent" {
                    ASCENT_ORANGE
                } else {
                    BLUE
                };
                let pts: Vec<(f64, f64, f64)> = c
                    .levels
                    .iter()
                    .filter(|l| l.success_rate.is_finite())
                    .map(|l| (l.value, l.success_rate, l.std_err))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                let mut band: Vec<(f64, f64)> =
                    pts.iter().map(|p| (p.0, (p.1 + p.2).min(1.0))).collect();
                band.extend(pts.iter().rev().map(|p| (p.0, (p.1 - p.2).max(0.0))));
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        band,
                        color.mix(0.18).filled(),
                    )))
                    .map_err(|e| s(&e))?;
                chart
                    .draw_series(LineSeries::new(
                        pts.iter().map(|p| (p.0, p.1)),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| s(&e))?
                    .label(c.direction.clone())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                    });
                chart
                    .draw_series(
                        pts.iter()
                            .map(|p| Circle::new((p.0, p.1), 3, color.filled())),
                    )
                    .map_err(|e| s(&e))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| s(&e))?;
        }
        Ok(())
    })
}
