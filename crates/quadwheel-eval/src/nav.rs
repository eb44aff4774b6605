//! `quadwheel eval nav` (issue 8, part 5): the paper's A-to-B experiment on the simulated robot
//! with the whole stack in the loop.
//!
//! Per trial: the robot starts at A with a small random offset; the [`Localizer`] (fused,
//! depth + IMU) is started at the NOMINAL A pose (the offset is for it to find) and localizes
//! against the prior map; the global path is planned on the prior map's inflated 2D costmap from
//! the ESTIMATED pose (replanned at 1 Hz by the supervisor); MPPI runs every 50 ms on a local ESDF
//! slice that is the cell-wise minimum of the prior map's slice and a LIVE map's slice (live
//! depth integrated at the estimated camera pose into a second [`VoxelMap`], so obstacles absent
//! from the prior map are seen); its (vx, vy, wz) reach the robot through the
//! [`VelocityTracker`] at 50 Hz. The sim runs at decimation 1 with the targets held over
//! `imu_substeps` physics steps, so the IMU feeds the localizer at 200 Hz; depth at `camera_hz`.
//! The [`Supervisor`] watches for falls (projected gravity, trunk contact); with `push`, one
//! lateral velocity kick mid-route knocks the robot over; RECOVER runs the recovery policy (if
//! given) until the paper's clearance test passes, then RELOCALIZE and NAVIGATE resume. Without a
//! recovery policy a fall ends the trial as `fall_unrecovered`.
//!
//! Success: the supervisor reached SUCCEEDED (estimated distance within its tolerance) AND the
//! TRUE distance to B is within `goal_tolerance`, before `time_limit_s`, without a collision
//! (the trunk's footprint at the true pose overlapping a box). Failures: `collision`, `timeout`
//! (also: the supervisor aborted as stuck), `fall_unrecovered`, `localization_lost` (the
//! supervisor aborted in RELOCALIZE, or it declared the goal reached while the true pose was not),
//! `no_plan`, `sim_unstable` (the physics went unstable: NaN, huge velocities, or a MuJoCo
//! instability warning, on a state it reset or a control it zeroed).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use quadwheel_loc::{gravity_aligned_rotation, LocalizerConfig};
use quadwheel_map::{DepthImage, DistanceMap2D, VoxelMap};
use quadwheel_nav::stack::pose2;
use quadwheel_nav::supervisor::Transition;
use quadwheel_nav::{
    path_length, AbortCause, Mode, MppiConfig, NavStack, PlannerConfig, PolicyCommand, Pose2D,
    PriorMap, RecoveryCheckConfig, RotationShimConfig, StackConfig, SupervisorConfig,
};
use quadwheel_policy::{Policies, RecoveryActor, TrackerKind};
use quadwheel_robot::{RobotConfig, World};
use quadwheel_sim::sensors::{DepthCamera, DepthCameraConfig, ImuNoiseConfig};
use quadwheel_sim::{JointTargets, RobotSim};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::localization::{
    eval_camera, eval_localizer_config, localizer_config_for, make_substep_sim, yaw_quat, ImuNoise,
    ShakeConfig, WheelOdometryConfig,
};
use crate::mapbuild::{camera_intrinsics, footprint_distance, EvalError};
use crate::nav_tracker::Shake;

/// What RECOVER runs in a trial.
#[derive(Clone)]
pub enum NavRecovery {
    /// The learned recovery policy, run by the onboard stack on its own estimates.
    Learned(Box<RecoveryActor>),
    /// A scripted stand-up run by the harness (a test double, see [`ScriptedStandUp`]).
    Scripted(ScriptedStandUp),
}

/// A scripted stand-up for RECOVER, with no policy behind it: lets the robot lie for `wait_ticks`
/// control ticks, then sets it upright in the default pose where it lies (x, y and heading kept)
/// and holds that pose. A test double that exercises the loop around RECOVER (clearance test,
/// RELOCALIZE, replan, NAVIGATE again), not a policy: it moves the simulator's state.
#[derive(Debug, Clone, Default)]
pub struct ScriptedStandUp {
    /// Control ticks to lie fallen before standing up.
    pub wait_ticks: usize,
    ticks: usize,
}

impl ScriptedStandUp {
    /// Stands up after `wait_ticks` control ticks (0: at once).
    pub fn new(wait_ticks: usize) -> Self {
        Self {
            wait_ticks,
            ticks: 0,
        }
    }

    /// This tick's joint targets (and, at `wait_ticks`, the robot set upright).
    pub fn targets(&mut self, sim: &mut RobotSim, robot: &RobotConfig) -> JointTargets {
        let q = robot.default_joint_pos();
        if self.ticks == self.wait_ticks {
            let p = sim.base_pos();
            let yaw = sim.yaw();
            let h = robot.nominal_base_height();
            sim.set_pose(
                [p[0], p[1], h],
                [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
                &q,
            );
        }
        self.ticks += 1;
        JointTargets {
            leg_pos: std::array::from_fn(|i| q[i]),
            wheel_vel: [0.0; 4],
            wheel_hold: None,
        }
    }
}

/// A live view of a running trial, for a progress line.
#[derive(Debug, Clone, Copy)]
pub struct NavProgress {
    pub trial: usize,
    pub time_s: f64,
    pub mode: Mode,
    pub distance_to_goal_m: f64,
}

/// An optional callback the loop calls about twice per simulated second.
#[derive(Clone, Default)]
pub struct ProgressHook(pub Option<ProgressFn>);

/// The progress callback's type.
pub type ProgressFn = std::sync::Arc<dyn Fn(&NavProgress) + Send + Sync>;

impl std::fmt::Debug for ProgressHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "ProgressHook(set)"
        } else {
            "ProgressHook(none)"
        })
    }
}

impl PartialEq for ProgressHook {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Settings of the navigation evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavEvalConfig {
    /// Live progress callback (not part of the settings file).
    #[serde(skip)]
    pub progress: ProgressHook,
    /// The robot simulated (not part of the settings file: the CLI's `--robot`).
    #[serde(skip)]
    pub robot: quadwheel_robot::RobotConfig,
    /// Localizer (run fused; the camera extrinsic is set from `camera`).
    pub localizer: LocalizerConfig,
    /// Depth camera.
    pub camera: DepthCameraConfig,
    /// IMU noise.
    pub imu_noise: ImuNoiseConfig,
    /// Accelerometer range (m/s^2, per axis): readings saturate there, as a real IMU's do
    /// (16 g on a typical MEMS part). The sim's contact impacts spike far past it.
    pub imu_accel_range: f64,
    /// Gyro range (rad/s, per axis): readings saturate there (2000 deg/s typical).
    pub imu_gyro_range: f64,
    /// The robot's proprioceptive state estimator (a legged robot's kinematic-inertial filter),
    /// simulated: each control tick the harness sends the stack the true body-frame base velocity
    /// with uniform noise of this half-width (m/s; the recovery task's `base_lin_vel` observation
    /// noise is 0.1) through [`NavStack::on_body_velocity`]; the policies observe it. Negative:
    /// none sent, and the stack's own estimates stand in (the localizer's velocity; through a
    /// fall an IMU-integrated one, which the IMU's saturation at impacts spoils: pushed
    /// `eval nav-suite --generate 30 --world-seed 7000 --trials-per-world 5 --seed 11 --push`
    /// 86.7 %, 16 collisions while recovering).
    pub velocity_estimator_noise: f64,
    /// Depth frame rate (Hz), rounded to whole control ticks.
    pub camera_hz: f64,
    /// Physics steps per 50 Hz control tick (IMU at the physics rate).
    pub imu_substeps: usize,
    /// Global planner.
    pub planner: PlannerConfig,
    /// MPPI (its `vy` limits are cut to ~0 for a tracker that is not omnidirectional).
    pub mppi: MppiConfig,
    /// NAV2's rotation shim in front of MPPI, used when the tracker cannot side-step.
    pub rotation_shim: RotationShimConfig,
    /// Supervisor (its `goal_tolerance` is set to `goal_tolerance - goal_margin`).
    pub supervisor: SupervisorConfig,
    /// Success radius around B, true position (m).
    pub goal_tolerance: f64,
    /// The supervisor stops this much inside `goal_tolerance` (estimate error margin, m).
    pub goal_margin: f64,
    /// Shortest trial time limit (s); see [`time_limit`].
    pub time_limit_s: f64,
    /// The time limit follows the route: the first plan's length over MPPI's `vx_max`, times
    /// this ...
    pub time_limit_factor: f64,
    /// ... plus this (s).
    pub time_limit_margin_s: f64,
    /// Settling time at the start before the clock runs (s).
    pub settle_s: f64,
    /// Start offset: uniform up to this per axis (m).
    pub start_jitter: f64,
    /// Start yaw offset: uniform up to this (rad).
    pub start_yaw_jitter: f64,
    /// Side of the square local ESDF slice given to MPPI (m).
    pub local_map_size: f64,
    /// Integrate live depth into a live map and merge its slice (else the prior slice only).
    pub live_map: bool,
    /// After a tracking loss (not a fall) RELOCALIZE holds the robot still: from this long
    /// after it began (s, the robot has stopped) the localizer is told it stands
    /// ([`Localizer::on_standing`]) and applies zero-velocity updates until it relocalises.
    /// Negative = never.
    pub standing_after_loss_s: f64,
    /// Lateral push speed (m/s) with `push`.
    pub push_speed: f64,
    /// The push comes when the true distance driven reaches a fraction, uniform in this range,
    /// of the first plan's length.
    pub push_window: [f64; 2],
    /// The push waits until the side it throws the robot to is clear of boxes for this far (m),
    /// along the slide (the push plus the base's velocity) and 10 degrees either side of it.
    pub push_clearance: f64,
    /// Body shake superimposed on the tracker (0 amplitude = none; a learned gait shakes itself).
    pub shake: ShakeConfig,
    /// Trajectories are recorded every this many control ticks.
    pub record_every: usize,
    /// Leg-wheel odometry sent to the localizer every control tick while the robot is not
    /// recovering from a fall (off by default).
    pub odometry: WheelOdometryConfig,
}

impl Default for NavEvalConfig {
    fn default() -> Self {
        Self {
            progress: ProgressHook::default(),
            robot: quadwheel_robot::RobotConfig::default(),
            localizer: eval_localizer_config(),
            standing_after_loss_s: 0.5,
            camera: eval_camera(),
            imu_noise: ImuNoiseConfig::default(),
            imu_accel_range: 16.0 * 9.81,
            imu_gyro_range: 2000f64.to_radians(),
            velocity_estimator_noise: 0.1,
            camera_hz: 10.0,
            imu_substeps: 4,
            planner: PlannerConfig::default(),
            // NAV2's critics less GoalAngle: the experiment's goal B is a position (success is
            // "within 0.3 m", no heading), and a heading pulled towards the world's default goal yaw
            // made the legged robot circle B (seen: it turned away at 0.35 m and drove off).
            // PathFollow at twice NAV2's weight: with NAV2's 5.0 the sampled mean settles near
            // 0.55 m/s in the open hall once the tracker follows its command closely (a known NAV2
            // trait, navigation2#4970; the 0.7 limit was reached only while the tracker overshot);
            // at 10.0 MPPI asks for its 0.7 m/s limit on the straights (4 trials: 24.4 s -> 20.7 s).
            mppi: MppiConfig {
                critics: MppiConfig::nav2_critics()
                    .into_iter()
                    .filter(|c| *c != quadwheel_nav::mppi::CriticKind::GoalAngle)
                    .collect(),
                path_follow: quadwheel_nav::mppi::PathFollowCriticConfig {
                    cost_weight: 10.0,
                    ..Default::default()
                },
                ..MppiConfig::default()
            },
            rotation_shim: RotationShimConfig::default(),
            supervisor: SupervisorConfig::default(),
            goal_tolerance: 0.3,
            goal_margin: 0.05,
            time_limit_s: 60.0,
            time_limit_factor: 2.0,
            time_limit_margin_s: 15.0,
            settle_s: 0.5,
            start_jitter: 0.1,
            start_yaw_jitter: 0.1,
            local_map_size: 5.0,
            live_map: true,
            push_speed: 3.0,
            push_window: [0.25, 0.6],
            push_clearance: 1.5,
            shake: ShakeConfig {
                amplitude: 0.0,
                frequency: 2.5,
            },
            record_every: 5,
            // On: depth + IMU + leg-wheel odometry, the product's localization (it holds along
            // featureless shelf rows and corridors where depth alone degenerates). The paper's
            // depth + IMU is `--localization depth-imu` (`enabled = false`).
            odometry: WheelOdometryConfig::default(),
        }
    }
}

/// Why a trial failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureCause {
    /// The trunk touched an obstacle.
    Collision,
    /// Not at B in time (or the supervisor gave up as stuck).
    Timeout,
    /// Fell and was not recovered.
    FallUnrecovered,
    /// Localization was lost for good (or wrong at the goal).
    LocalizationLost,
    /// The stack found no plan from where it believes the robot is to B.
    NoPlan,
    /// The simulation went unstable ([`quadwheel_sim::RobotSim::is_stable`]): the trial ended
    /// there.
    SimUnstable,
}

/// Failure counts by cause (the CLI's JSON keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct NavFailures {
    /// Trunk contact with an obstacle.
    pub collision: usize,
    /// Out of time.
    pub timeout: usize,
    /// Fell, not recovered.
    pub fall_unrecovered: usize,
    /// Localization lost.
    pub localization_lost: usize,
    /// No plan to B.
    #[serde(default)]
    pub no_plan: usize,
    /// The simulation went unstable.
    #[serde(default)]
    pub sim_unstable: usize,
}

/// One trial, with what a report plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavTrial {
    /// Trial index.
    pub trial: usize,
    /// Reached B.
    pub success: bool,
    /// Why not.
    pub failure: Option<FailureCause>,
    /// Time from the start to the end of the trial (s).
    pub time_s: f64,
    /// The trial's time limit (s; follows the route).
    #[serde(default)]
    pub time_limit_s: f64,
    /// Length of the first plan (m).
    #[serde(default)]
    pub route_m: f64,
    /// True distance to B at the end (m).
    pub final_distance_m: f64,
    /// True start pose (x, y, yaw).
    pub start: [f64; 3],
    /// Time of the push (s), if one came.
    pub pushed_at_s: Option<f64>,
    /// The robot fell (pushed or not) and the clearance test later passed.
    pub recovered: bool,
    /// Localization translation error: RMSE over depth frames and maximum (m).
    pub loc_rmse_m: f64,
    /// Largest localization translation error after the first second (m).
    pub loc_max_error_m: f64,
    /// Losses declared by the localizer.
    pub loc_losses: usize,
    /// Relocalisations.
    pub loc_relocalizations: usize,
    /// Odometry samples the localizer applied / refused (gate).
    pub odometry_applied_refused: [usize; 2],
    /// Localization translation error per depth frame: (time s, error m).
    pub loc_error: Vec<[f64; 2]>,
    /// Global plans made.
    pub replans: usize,
    /// Mean MPPI compute time (ms).
    pub mppi_ms: f64,
    /// True base pose (x, y, yaw) every `record_every` ticks.
    pub driven: Vec<[f64; 3]>,
    /// Estimated pose (x, y, yaw) at the same instants.
    pub estimated: Vec<[f64; 3]>,
    /// First global plan.
    pub first_plan: Vec<(f64, f64)>,
    /// Last global plan.
    pub last_plan: Vec<(f64, f64)>,
    /// Supervisor mode switches (the mode timeline; the trial starts in NAVIGATE).
    pub modes: Vec<Transition>,
    /// Commanded against measured base velocity at the `driven` instants: (time s, commanded
    /// (vx, vy, wz) sent to the tracker (zero while the recovery policy acts), true body-frame
    /// (vx, vy, wz) from the sim).
    #[serde(default)]
    pub velocity: Vec<(f64, [f64; 3], [f64; 3])>,
    /// Every global plan with the time it was made (s): the first at 0, then each replan.
    #[serde(default)]
    pub plans: Vec<(f64, Vec<(f64, f64)>)>,
    /// Depth points per depth frame (time s, world-frame points at the ESTIMATED camera pose,
    /// at most [`DEPTH_POINTS_PER_FRAME`] on a regular pixel grid): what the recording shows.
    #[serde(default)]
    pub depth_points: Vec<(f64, Vec<[f32; 3]>)>,
}

/// Most depth points kept per depth frame in [`NavTrial::depth_points`].
pub const DEPTH_POINTS_PER_FRAME: usize = 300;

/// At most [`DEPTH_POINTS_PER_FRAME`] points of `img` on a regular pixel grid, in the frame of
/// `world_cam` (the camera optical frame's pose: z forward, x right, y down).
fn sample_depth_points(img: &DepthImage, world_cam: &Isometry3<f64>) -> Vec<[f32; 3]> {
    let k = &img.intrinsics;
    let stride = ((k.width * k.height) as f64 / DEPTH_POINTS_PER_FRAME as f64)
        .sqrt()
        .ceil()
        .max(1.0) as usize;
    let mut out = Vec::with_capacity(DEPTH_POINTS_PER_FRAME);
    for v in (stride / 2..k.height).step_by(stride) {
        for u in (stride / 2..k.width).step_by(stride) {
            let d = f64::from(img.depth[v * k.width + u]);
            if !(d.is_finite() && d > 0.0) || out.len() >= DEPTH_POINTS_PER_FRAME {
                continue;
            }
            let pc = nalgebra::Point3::new(
                (u as f64 - k.cx) / k.fx * d,
                (v as f64 - k.cy) / k.fy * d,
                d,
            );
            let pw = world_cam * pc;
            out.push([pw.x as f32, pw.y as f32, pw.z as f32]);
        }
    }
    out
}

/// What `eval nav --json` prints; `per_trial` holds the trajectories (not serialised: write it
/// to its own file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavEval {
    /// Trials run.
    pub trials: usize,
    /// Fraction that reached B.
    pub success_rate: f64,
    /// Mean time of the successful trials (s).
    pub mean_time_s: f64,
    /// Failures by cause.
    pub failures: NavFailures,
    /// Whether each trial was pushed over once.
    pub push: bool,
    /// Trials in which the robot fell.
    pub falls: usize,
    /// Falls followed by a passed clearance test.
    pub recoveries: usize,
    /// Pose source of the loop: "localizer_fused" (depth + IMU), "localizer_fused_odometry" (depth +
    /// IMU + leg-wheel odometry); never ground truth.
    pub localization: String,
    /// Localization RMSE over all trials' frames (m).
    pub loc_rmse_m: f64,
    /// Mean MPPI compute time (ms).
    pub mppi_ms: f64,
    /// One line per trial, to compare two evaluations trial by trial (a change that helps on
    /// average may cost some trials seconds; the mean hides which).
    #[serde(default)]
    pub trial_summaries: Vec<NavTrialSummary>,
    /// Per-trial detail.
    #[serde(skip)]
    pub per_trial: Vec<NavTrial>,
}

/// A trial's outcome without its trajectories ([`NavEval::trial_summaries`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavTrialSummary {
    pub trial: usize,
    pub success: bool,
    pub failure: Option<FailureCause>,
    pub time_s: f64,
    pub pushed_at_s: Option<f64>,
    pub recovered: bool,
    /// When RECOVER handed over (the recovery success test passed), s.
    pub stood_up_at_s: Option<f64>,
    /// When the first relocalisation after that was reported, s.
    pub relocalized_at_s: Option<f64>,
    pub loc_rmse_m: f64,
    pub loc_max_error_m: f64,
    pub loc_losses: usize,
    pub loc_relocalizations: usize,
    /// Odometry samples the localizer applied / refused.
    #[serde(default)]
    pub odometry_applied_refused: [usize; 2],
}

impl NavTrialSummary {
    /// The summary of `r`.
    pub fn of(r: &NavTrial) -> Self {
        let stood_up_at_s = r
            .modes
            .iter()
            .find(|m| m.from == Mode::Recover && m.to == Mode::Relocalize)
            .map(|m| m.time_s);
        // RELOCALIZE ends in NAVIGATE only when localization reports the relocalisation (else
        // in RECOVER, a fall again, or ABORTED).
        let relocalized_at_s = stood_up_at_s.and_then(|t| {
            r.modes
                .iter()
                .find(|m| m.time_s >= t && m.from == Mode::Relocalize)
                .filter(|m| m.to == Mode::Navigate)
                .map(|m| m.time_s)
        });
        Self {
            trial: r.trial,
            success: r.success,
            failure: r.failure,
            time_s: r.time_s,
            pushed_at_s: r.pushed_at_s,
            recovered: r.recovered,
            stood_up_at_s,
            relocalized_at_s,
            loc_rmse_m: r.loc_rmse_m,
            loc_max_error_m: r.loc_max_error_m,
            loc_losses: r.loc_losses,
            loc_relocalizations: r.loc_relocalizations,
            odometry_applied_refused: r.odometry_applied_refused,
        }
    }
}

/// Whether the strip from `pos` along heading `dir` for `len` m is clear of every box by 0.5 m
/// (the trunk's half diagonal and a margin).
fn open_along(world: &World, pos: [f64; 3], dir: f64, len: f64) -> bool {
    let (s, c) = dir.sin_cos();
    let steps = (len / 0.1).ceil().max(1.0) as usize;
    (0..=steps).all(|k| {
        let d = len * k as f64 / steps as f64;
        let (x, y) = (pos[0] + d * c, pos[1] + d * s);
        world
            .boxes
            .iter()
            .all(|b| footprint_distance(b, x, y) > 0.5)
    })
}

/// Whether a push of `push` (world-frame velocity, m/s) on a base moving at `vel` throws the
/// robot into the open: the strips along the resulting slide direction and 10 degrees either
/// side of it are clear for `len` m ([`open_along`]). The body slides where the sum of the two
/// velocities points, and tumbles across a fan around it.
fn open_slide(world: &World, pos: [f64; 3], push: [f64; 2], vel: [f64; 3], len: f64) -> bool {
    let dir = (push[1] + vel[1]).atan2(push[0] + vel[0]);
    let fan = 10f64.to_radians();
    [0.0, -fan, fan]
        .into_iter()
        .all(|o| open_along(world, pos, dir + o, len))
}

/// Trunk footprint (at the true pose) overlapping a box: "trunk contact with an obstacle".
fn trunk_hits_box(world: &World, trunk: [f64; 2], pos: [f64; 3], yaw: f64) -> bool {
    let (s, c) = yaw.sin_cos();
    let (hx, hy) = (trunk[0] / 2.0, trunk[1] / 2.0);
    let pts = [
        (hx, hy),
        (hx, -hy),
        (-hx, hy),
        (-hx, -hy),
        (hx, 0.0),
        (-hx, 0.0),
        (0.0, hy),
        (0.0, -hy),
        (0.0, 0.0),
    ];
    world.boxes.iter().any(|b| {
        // Boxes entirely below the trunk's bottom cannot touch it.
        b.center[2] + b.size[2] / 2.0 > pos[2] - 0.1
            && pts.iter().any(|&(lx, ly)| {
                footprint_distance(b, pos[0] + c * lx - s * ly, pos[1] + s * lx + c * ly) <= 0.0
            })
    })
}

/// Clamps each axis of an IMU reading to `±range` (a sensor's full scale).
fn saturate(v: &mut [f64; 3], range: f64) {
    let r = range.abs();
    for x in v.iter_mut() {
        *x = x.clamp(-r, r);
    }
}

/// The onboard stack's settings for a trial of `cfg` (the tracker side-steps or not; the recovery
/// policy's success test).
pub fn stack_config(
    cfg: &NavEvalConfig,
    omnidirectional: bool,
    recovery_check: RecoveryCheckConfig,
    seed: u64,
) -> StackConfig {
    let loc_cfg = localizer_config_for(&cfg.localizer, &cfg.camera);
    let mut supervisor = cfg.supervisor.clone();
    supervisor.goal_tolerance = (cfg.goal_tolerance - cfg.goal_margin).max(0.05);
    StackConfig {
        localizer: LocalizerConfig { seed, ..loc_cfg },
        planner: cfg.planner.clone(),
        mppi: cfg.mppi.clone(),
        rotation_shim: cfg.rotation_shim,
        supervisor,
        omnidirectional,
        local_map_size: cfg.local_map_size,
        live_map: cfg.live_map,
        standing_after_loss_s: cfg.standing_after_loss_s,
        odometry: cfg.odometry.stack(),
        recovery_check,
        ..StackConfig::default()
    }
}

/// The trial's time limit for a first plan of `route_m` metres: the route at the speed limit
/// times `time_limit_factor`, plus `time_limit_margin_s`, and never under `time_limit_s`.
pub fn time_limit(cfg: &NavEvalConfig, route_m: f64) -> f64 {
    let v = f64::from(cfg.mppi.vx_max).max(0.05);
    cfg.time_limit_s
        .max(route_m / v * cfg.time_limit_factor + cfg.time_limit_margin_s)
}

/// Runs one trial: the harness (physics, sensors, the push, the policies, scoring with truth)
/// around the onboard stack ([`NavStack`]), which sees only the sensor messages.
#[allow(clippy::too_many_arguments)]
fn run_trial(
    world: &World,
    prior_map: &VoxelMap,
    prior_slice: &DistanceMap2D,
    global_costmap: &quadwheel_map::Costmap2D,
    tracker: &TrackerKind,
    recovery: Option<&NavRecovery>,
    cfg: &NavEvalConfig,
    trial: usize,
    push: bool,
    seed: u64,
) -> Result<NavTrial, EvalError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(trial as u64 + 1);
    let (sw, sim) = make_substep_sim(world, &cfg.robot)?;
    let robot = sw.robot.clone();
    let default_q = robot.default_joint_pos();
    let h_star = robot.nominal_base_height();
    let trunk = [robot.trunk.size[0], robot.trunk.size[1]];
    let substeps = cfg.imu_substeps.max(1);
    let dt_sub = sw.physics.dt;
    let dt = dt_sub * substeps as f64;
    let mut sim = sim;
    // The sensors' noise stream (camera, IMU).
    let mut sensor_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7ec0_7e11);
    // Start pose.
    let j = cfg.start_jitter;
    let sx = world.start.x + rng.gen_range(-j..=j);
    let sy = world.start.y + rng.gen_range(-j..=j);
    let syaw = world.start.yaw + rng.gen_range(-cfg.start_yaw_jitter..=cfg.start_yaw_jitter);
    sim.set_pose([sx, sy, h_star + 0.02], yaw_quat(syaw), &default_q);
    // The policies the stack runs, fresh for this trial; trial 0's noise stream is the one the
    // tracker was made with (`seed`), so a one-trial run (the demo) and trial 0 of a long
    // evaluation agree.
    let mut policies = Policies {
        tracker: tracker.clone(),
        recovery: match recovery {
            Some(NavRecovery::Learned(a)) => Some(a.as_ref().clone()),
            _ => None,
        },
    };
    policies.reseed(seed.wrapping_add(trial as u64));
    let mut scripted = match recovery {
        Some(NavRecovery::Scripted(s)) => Some(s.clone()),
        _ => None,
    };
    let mut shake = Shake::new(cfg.shake.amplitude, cfg.shake.frequency, dt);
    let hold = JointTargets {
        leg_pos: std::array::from_fn(|i| default_q[i]),
        wheel_vel: [0.0; 4],
        wheel_hold: None,
    };
    for _ in 0..(cfg.settle_s / dt).round() as usize {
        for _ in 0..substeps {
            sim.control_step(&hold);
        }
    }
    // The stack, its localizer at the nominal A pose (roll and pitch from the resting
    // accelerometer).
    let (_, accel) = sim.imu();
    let rot = gravity_aligned_rotation(&Vector3::from(accel), world.start.yaw)
        .unwrap_or_else(|| UnitQuaternion::from_euler_angles(0.0, 0.0, world.start.yaw));
    let init = Isometry3::from_parts(
        nalgebra::Translation3::new(world.start.x, world.start.y, sim.base_pos()[2]),
        rot,
    );
    let stack_cfg = stack_config(
        cfg,
        quadwheel_policy::Tracker::omnidirectional(tracker),
        RecoveryCheckConfig::default(),
        seed ^ trial as u64,
    );
    let mut stack = NavStack::with_localizer(
        stack_cfg,
        (*robot).clone(),
        PriorMap::of_voxel_map(prior_map, prior_slice, global_costmap),
        init,
        seed.wrapping_add(trial as u64),
    )
    .map_err(|e| EvalError::Config(e.to_string()))?;
    stack.set_policies(policies);
    let body_cam = stack.body_cam();
    let noise = ImuNoise::new(&cfg.imu_noise, &mut rng);
    let mut odo_rng = WheelOdometryConfig::noise_rng(seed, trial);
    let mut vel_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e10_c17e_0000_0000 ^ trial as u64);
    let mut cam = DepthCamera::new(cfg.camera.clone());
    let intr = camera_intrinsics(&cfg.camera);
    let mut depth = vec![0.0f32; cfg.camera.width * cfg.camera.height];
    let frame_every = ((1.0 / cfg.camera_hz.max(1e-3)) / dt).round().max(1.0) as usize;
    let goal = Pose2D::new(world.goal.x, world.goal.y, world.goal.yaw);
    let no_plan = match stack.set_goal(0.0, goal) {
        Ok(()) => false,
        Err(quadwheel_nav::StackError::Plan(e)) => {
            tracing::warn!(trial, "no plan to the goal: {e}");
            true
        }
        Err(e) => return Err(EvalError::Config(e.to_string())),
    };
    let first_plan = stack.path().to_vec();
    let route_m = path_length(&first_plan);
    let push_at = push.then(|| {
        let f = rng.gen_range(cfg.push_window[0]..=cfg.push_window[1].max(cfg.push_window[0]));
        f * route_m
    });
    let push_sign = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let mut pushed_at_s = None;
    let mut depth_points = Vec::new();
    let (mut err2, mut nerr, mut max_err) = (0.0, 0usize, 0.0f64);
    let mut driven_dist = 0.0;
    let mut loc_error = Vec::new();
    let mut prev = sim.base_pos();
    let (mut driven, mut estimated) = (Vec::new(), Vec::new());
    let mut velocity = Vec::new();
    let mut recovered = false;
    let limit_s = time_limit(cfg, route_m);
    let ticks = (limit_s / dt).ceil() as usize;
    let mut failure: Option<FailureCause> = Some(if no_plan {
        FailureCause::NoPlan
    } else {
        FailureCause::Timeout
    });
    if !sim.is_stable() {
        // The settle went unstable: nothing after it is physics.
        failure = Some(FailureCause::SimUnstable);
    }
    let mut t = 0.0;
    let mut tick = 0usize;
    while tick < ticks && !no_plan && failure != Some(FailureCause::SimUnstable) {
        let truth_pos = sim.base_pos();
        let truth_yaw = sim.yaw();
        // The push.
        if let Some(at) = push_at {
            // Pushed over in the open: the side the push throws the robot to must be clear for
            // `push_clearance` (the other side is tried; with neither clear, the push waits). A
            // push that slams the trunk into a box tests the pusher, not the recovery.
            let side = (pushed_at_s.is_none() && driven_dist >= at)
                .then(|| {
                    let vel = sim.base_lin_vel_world();
                    [push_sign, -push_sign].into_iter().find(|&sg| {
                        let perp = truth_yaw + sg * std::f64::consts::FRAC_PI_2;
                        let push = [cfg.push_speed * perp.cos(), cfg.push_speed * perp.sin()];
                        open_slide(world, truth_pos, push, vel, cfg.push_clearance)
                    })
                })
                .flatten();
            if let Some(sg) = side {
                let perp = truth_yaw + sg * std::f64::consts::FRAC_PI_2;
                sim.push([
                    cfg.push_speed * perp.cos(),
                    cfg.push_speed * perp.sin(),
                    0.5,
                ]);
                pushed_at_s = Some(t);
                tracing::info!(trial, t, "push");
            }
        }
        // Depth frame: localization, live map.
        if tick.is_multiple_of(frame_every) {
            cam.capture(&mut sim, &mut sensor_rng, &mut depth);
            let img = DepthImage {
                intrinsics: intr,
                depth: depth.clone(),
                stamp: t,
            };
            let u = stack
                .on_depth(&img)
                .map_err(|e| EvalError::Config(e.to_string()))?
                .update;
            depth_points.push((t, sample_depth_points(&img, &(u.pose * body_cam))));
            if !u.fitness.trusted {
                let f = &u.fitness;
                tracing::debug!(
                    trial,
                    t,
                    verdict = ?f.verdict,
                    valid = f.valid_points,
                    inliers = f.inlier_ratio,
                    rms = f.rms_residual,
                    condition = f.condition_number,
                    "untrusted frame"
                );
            }
            let e = (u.pose.translation.vector - Vector3::from(sim.base_pos())).norm();
            err2 += e * e;
            nerr += 1;
            loc_error.push([t, e]);
            if t >= 1.0 {
                // After the first second: the start offset is the localizer's to find.
                max_err = max_err.max(e);
            }
        }
        let out = stack.tick(t);
        let est = pose2(&out.estimate);
        if let Some(hook) = &cfg.progress.0 {
            if (t / 0.5).floor() != ((t - dt_sub) / 0.5).floor() {
                hook(&NavProgress {
                    trial,
                    time_s: t,
                    mode: out.mode,
                    distance_to_goal_m: out.distance_to_goal,
                });
            }
        }
        if out.stood_up {
            recovered = true;
            shake.reset();
        }
        match out.mode {
            Mode::Succeeded => {
                let d = (truth_pos[0] - goal.x).hypot(truth_pos[1] - goal.y);
                failure = (d > cfg.goal_tolerance).then_some(FailureCause::LocalizationLost);
                break;
            }
            Mode::Aborted => {
                failure = Some(match out.abort_cause {
                    Some(AbortCause::FallUnrecovered) => FailureCause::FallUnrecovered,
                    Some(AbortCause::LocalizationLost) => FailureCause::LocalizationLost,
                    _ => FailureCause::Timeout,
                });
                break;
            }
            _ => {}
        }
        if tick.is_multiple_of(25) {
            tracing::trace!(
                trial,
                t,
                truth = ?[truth_pos[0], truth_pos[1], truth_yaw],
                estimate = ?[est.x, est.y, est.yaw],
                cmd = ?[out.cmd_vel.vx, out.cmd_vel.vy, out.cmd_vel.wz],
                loc = ?stack.localizer_status(),
                mode = ?out.mode,
                "nav tick"
            );
        }
        let cmd = [out.cmd_vel.vx, out.cmd_vel.vy, out.cmd_vel.wz];
        // Joint targets for this tick.
        // Joint targets for this tick: the stack's policies; the scripted stand-up (a test
        // double that moves the simulator) is the harness's.
        let targets = match (out.policy, out.joint_targets) {
            (PolicyCommand::Locomotion(_), Some(mut jt)) => {
                shake.apply(&mut jt);
                jt
            }
            (PolicyCommand::Recovery, Some(jt)) => jt,
            (PolicyCommand::Recovery, None) => match scripted.as_mut() {
                Some(s) => s.targets(&mut sim, &robot),
                None => {
                    failure = Some(FailureCause::FallUnrecovered);
                    break;
                }
            },
            (PolicyCommand::Locomotion(_), None) => hold,
        };
        for _ in 0..substeps {
            if !sim.control_step(&targets) {
                tracing::warn!(trial, t, "the simulation went unstable");
                failure = Some(FailureCause::SimUnstable);
                break;
            }
            t += dt_sub;
            let mut s = noise.sample(&sim, t, &mut sensor_rng);
            saturate(&mut s.accel, cfg.imu_accel_range);
            saturate(&mut s.gyro, cfg.imu_gyro_range);
            stack.on_imu(&s);
        }
        if failure == Some(FailureCause::SimUnstable) {
            break;
        }
        // The joint states the robot's driver reports, at the control rate.
        stack.on_joint_states(&cfg.odometry.joint_states(&sim, t, &mut odo_rng));
        let n = cfg.velocity_estimator_noise;
        if n >= 0.0 {
            let v = sim.base_lin_vel();
            stack.on_body_velocity(t, v.map(|x| x + n * vel_rng.gen_range(-1.0..=1.0)));
        }
        tick += 1;
        let p = sim.base_pos();
        driven_dist += (p[0] - prev[0]).hypot(p[1] - prev[1]);
        prev = p;
        if tick.is_multiple_of(cfg.record_every.max(1)) {
            driven.push([p[0], p[1], sim.yaw()]);
            let e = pose2(&stack.pose());
            estimated.push([e.x, e.y, e.yaw]);
            let (v, w) = (sim.base_lin_vel(), sim.base_ang_vel());
            velocity.push((t, cmd, [v[0], v[1], w[2]]));
        }
        if trunk_hits_box(world, trunk, p, sim.yaw()) {
            failure = Some(FailureCause::Collision);
            break;
        }
    }
    let p = sim.base_pos();
    let final_distance_m = (p[0] - goal.x).hypot(p[1] - goal.y);
    let stats = stack.localizer_stats();
    let plans = stack.plans().to_vec();
    Ok(NavTrial {
        trial,
        success: failure.is_none(),
        failure,
        time_s: t,
        time_limit_s: limit_s,
        route_m,
        final_distance_m,
        start: [sx, sy, syaw],
        pushed_at_s,
        recovered,
        loc_rmse_m: (err2 / nerr.max(1) as f64).sqrt(),
        loc_max_error_m: max_err,
        loc_losses: stats.losses,
        loc_relocalizations: stats.relocalizations,
        odometry_applied_refused: [stats.odometry_applied, stats.odometry_refused],
        loc_error,
        replans: plans.len(),
        mppi_ms: stack.mean_mppi_ms(),
        driven,
        estimated,
        first_plan,
        last_plan: stack.path().to_vec(),
        modes: stack.events().to_vec(),
        velocity,
        plans,
        depth_points,
    })
}

/// Runs `trials` A-to-B trials on `world` (sequentially; each seeded from `seed` and its index).
#[allow(clippy::too_many_arguments)]
pub fn eval_nav(
    world: &World,
    prior_map: &VoxelMap,
    tracker: &TrackerKind,
    recovery: Option<&NavRecovery>,
    cfg: &NavEvalConfig,
    trials: usize,
    push: bool,
    seed: u64,
) -> Result<NavEval, EvalError> {
    eval_nav_trials(
        world,
        prior_map,
        tracker,
        recovery,
        cfg,
        0..trials,
        push,
        seed,
    )
}

/// Runs the trials with these indices, each exactly as [`eval_nav`] runs it (a trial's start
/// offset, noise and MPPI samples come from `seed` and its index alone), e.g. to look again at
/// one trial of a long evaluation (`quadwheel demo --trial N`).
#[allow(clippy::too_many_arguments)]
pub fn eval_nav_trials(
    world: &World,
    prior_map: &VoxelMap,
    tracker: &TrackerKind,
    recovery: Option<&NavRecovery>,
    cfg: &NavEvalConfig,
    trials: std::ops::Range<usize>,
    push: bool,
    seed: u64,
) -> Result<NavEval, EvalError> {
    cfg.odometry.validate()?;
    let slice = prior_map.slice();
    let costmap = slice.costmap(prior_map.inflation());
    let mut per_trial = Vec::with_capacity(trials.len());
    for trial in trials {
        let r = run_trial(
            world,
            prior_map,
            &slice.distance,
            &costmap,
            tracker,
            recovery,
            cfg,
            trial,
            push,
            seed,
        )?;
        tracing::info!(
            trial,
            success = r.success,
            failure = ?r.failure,
            time_s = r.time_s,
            loc_rmse_m = r.loc_rmse_m,
            "nav trial"
        );
        per_trial.push(r);
    }
    let records: Vec<_> = per_trial
        .iter()
        .map(crate::nav_records::NavTrialRecord::of)
        .collect();
    let localization = crate::nav_records::localization_name(cfg.odometry.enabled);
    Ok(NavEval {
        per_trial,
        ..crate::nav_records::summarise_nav(&records, push, localization)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_limit_grows_with_the_route() {
        let cfg = NavEvalConfig::default();
        // The paper's 14 m hall keeps the 60 s floor; a 30 m route gets the speed limit's time
        // twice over plus the margin.
        assert_eq!(time_limit(&cfg, 14.0), 60.0);
        let v = f64::from(cfg.mppi.vx_max);
        let t30 = time_limit(&cfg, 30.0);
        assert!((t30 - (30.0 / v * 2.0 + 15.0)).abs() < 1e-9, "{t30}");
        assert!(t30 > 90.0 && time_limit(&cfg, 40.0) > t30);
    }

    #[test]
    fn the_stack_gets_the_eval_settings() {
        let cfg = NavEvalConfig::default();
        let s = stack_config(&cfg, false, RecoveryCheckConfig::default(), 3);
        assert!(!s.omnidirectional);
        assert!(s.odometry.enabled, "leg-wheel odometry is the default");
        assert_eq!(s.localizer.seed, 3);
        assert!((s.supervisor.goal_tolerance - 0.25).abs() < 1e-9);
        s.validate().expect("valid");
    }
}
