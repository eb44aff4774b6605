//! `quadwheel eval localization` (issue 7, part 4): the robot drives planned A-to-B routes through
//! the world with a [`VelocityTracker`] (pure pursuit on the global path, steered from ground truth:
//! this is the data-collection driver, not the estimator), with legged-like body shake
//! ([`ShakeTracker`]), depth noise (the [`DepthCameraConfig`] model) and IMU noise (white + a
//! per-trial bias, [`ImuNoiseConfig`]) on. The sim runs with decimation 1 and the tracker's targets
//! are held over `imu_substeps` physics steps, so the IMU is sampled at the physics rate (200 Hz)
//! while the tracker runs at the control rate (50 Hz); depth frames at `camera_hz`. The SAME
//! recorded stream is replayed through the [`quadwheel_loc::Localizer`] in fused (visual-inertial)
//! and in vision-only mode ([`quadwheel_loc::eval::compare`]); translation RMSE against ground
//! truth for both, `improvement = 1 - fused / vision`, and loss / relocalisation counts.

use nalgebra::Isometry3;
use quadwheel_loc::eval::{compare, Comparison, SensorLog};
use quadwheel_loc::{CameraMount, ConstantVelocityConfig, LocalizerConfig, RegistrationConfig};
use quadwheel_map::{DepthImage, ImuSample, OdometrySample, VoxelMap};
use quadwheel_nav::{plan, PlannerConfig};
use quadwheel_robot::odometry::leg_wheel_odometry_with_radius;
use quadwheel_robot::{RobotConfig, World};
use quadwheel_sim::sensors::{DepthCamera, DepthCameraConfig, ImuNoiseConfig};
use quadwheel_sim::{Ground, PhysicsConfig, RobotSim, SimWorld};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::mapbuild::{camera_intrinsics, iso_from, EvalError};
use crate::nav_tracker::{ShakeTracker, VelocityTracker};

/// Legged-like body shake superimposed on the tracker's leg targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShakeConfig {
    /// Hip-flexion amplitude (rad; the knee moves twice this). 0 = no shake.
    pub amplitude: f64,
    /// Gait frequency (Hz).
    pub frequency: f64,
}

impl Default for ShakeConfig {
    fn default() -> Self {
        Self {
            amplitude: 0.08,
            frequency: 2.5,
        }
    }
}

/// The localizer settings of both evaluations: the crate defaults, except that points up to 7.5 m
/// are registered (default 5 m; the eval cameras reach 8 m, see [`eval_camera`]), registrations
/// are trusted up to a Hessian condition number of 1e4 (default 2e3) and an RMS residual of 6 cm (default 3 cm: the simulated camera's noise is
/// `0.002 z^2`, 3-5 cm at 4-5 m, and where the nearest structure is that far, e.g. facing the end
/// wall from x ~ 10.5 m, correctly aligned frames measured 3.3-4.3 cm and were all refused), and a
/// loss is declared after 10 s of untrusted frames (default 4.5 s). Measured on
/// the default world: along the planner's route beside the long wall (y ~ 1.5-1.7 m, x 6-10 m)
/// the frames see one wall and the floor and register with condition numbers 2e3-5e4; with the
/// defaults the localizer coasted on the IMU, declared a loss and relocalised into the hall's
/// mirror-symmetric pose, or drifted 17 cm and then refused every frame as misaligned. The
/// registration's covariance is the inverse Hessian, so the filter weighs the weak direction of
/// the frames it accepts accordingly. Frames above 1e4 (x ~ 9.4-10.3 m, y ~ 1.7 m: only the
/// side wall in view) are still refused, and the IMU coast there drifts up to ~25 cm in 3 s
/// (an accelerometer bias along x not yet observable) before a well-constrained frame snaps the
/// estimate back (accepting up to 1e6 measured the same drift).
pub fn eval_localizer_config() -> LocalizerConfig {
    let mut c = LocalizerConfig::default();
    c.registration.max_condition = 1e4;
    c.registration.max_rms = 0.06;
    c.registration.max_range = 7.5;
    c.lost_after_untrusted = 100;
    c
}

/// The depth camera of both evaluations: the sim's defaults (RealSense-like noise `0.002 z^2`,
/// 87 deg hfov, mount) at 160 x 120 with an 8 m range (default 6 m). Measured on the default
/// world (4 localization trials, seed 1): with 6 m / 5 m registration range the frames along the
/// 18 m hall see only a side wall and the floor, the pose slides along the hall and the fused RMSE
/// was 0.91 m (3 losses, one trial 1.8 m); with 8 m / 7.5 m the end walls constrain it: fused
/// RMSE 4.1 cm, no losses.
pub fn eval_camera() -> DepthCameraConfig {
    DepthCameraConfig {
        width: 160,
        height: 120,
        max_range: 8.0,
        ..DepthCameraConfig::default()
    }
}

/// Settings of the localization evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizationEvalConfig {
    /// The robot simulated (not part of the settings file: the CLI's `--robot`).
    #[serde(skip)]
    pub robot: RobotConfig,
    /// Localizer settings (`mode` is overridden per replay; `camera` is set from `camera.mount_*`).
    /// Default: [`eval_localizer_config`] with degeneracy-aware registration (directions below
    /// 1/500 of the strongest are left to the motion model; frames that see the floor, walls and
    /// an obstacle measured condition numbers 50-650, a single wall and the floor 1e3-5e4), no
    /// loss by uncertainty on frames that corrected the filter, and a retry from the last
    /// corrected orientation; the vision-only model's vertical acceleration density is 0.05
    /// m/s^2/sqrt(Hz) (horizontal 0.5: a ground robot). Measured on the default world with the
    /// floor in view of map and frames (policy tracker): vision-only slid along the long wall (x
    /// unobserved) and, once its x std passed 0.5 m, declared a loss and relocalised metres along
    /// the wall (a wall is the same everywhere), and beside a wall filling the view its height,
    /// free to wander, was pulled 0.3-2 m off by a frame that barely constrained it: 4.35 m
    /// RMSE over 4 trials. With these settings: 4.6 cm over 10 trials, no loss (fused 1.1 cm).
    pub localizer: LocalizerConfig,
    /// Depth camera (noise on by default).
    pub camera: DepthCameraConfig,
    /// IMU noise.
    pub imu_noise: ImuNoiseConfig,
    /// Depth frame rate (Hz), rounded to a whole number of control ticks.
    pub camera_hz: f64,
    /// Physics steps per control tick (the IMU rate is `imu_substeps / control_dt`).
    pub imu_substeps: usize,
    /// Length of each trial's drive (s); a trial also ends at the goal.
    pub duration_s: f64,
    /// Settling time before recording (s).
    pub settle_s: f64,
    /// Cruise speed of the route driver (m/s).
    pub speed: f64,
    /// Pure-pursuit lookahead (m).
    pub lookahead: f64,
    /// Start positions are jittered uniformly by up to this (m) per axis.
    pub start_jitter: f64,
    /// Body shake.
    pub shake: ShakeConfig,
    /// Frames of each trial left out of the RMSE (filter start-up).
    pub skip_frames: usize,
    /// Global planner for the routes.
    pub planner: PlannerConfig,
    /// Leg-wheel odometry recorded with the streams; the fused mode is then replayed a second time
    /// with it (the `odometry` rows).
    pub odometry: WheelOdometryConfig,
}

impl Default for LocalizationEvalConfig {
    fn default() -> Self {
        Self {
            robot: RobotConfig::default(),
            localizer: LocalizerConfig {
                registration: RegistrationConfig {
                    degenerate_condition: 500.0,
                    ..eval_localizer_config().registration
                },
                constant_velocity: ConstantVelocityConfig {
                    vertical_accel_noise_density: Some(0.05),
                    ..eval_localizer_config().constant_velocity
                },
                lost_on_std_when_corrected: false,
                retry_from_last_good: true,
                ..eval_localizer_config()
            },
            camera: eval_camera(),
            imu_noise: ImuNoiseConfig::default(),
            camera_hz: 10.0,
            imu_substeps: 4,
            duration_s: 25.0,
            settle_s: 0.5,
            speed: 0.6,
            lookahead: 0.6,
            start_jitter: 0.2,
            shake: ShakeConfig::default(),
            skip_frames: 3,
            planner: PlannerConfig::default(),
            odometry: WheelOdometryConfig::default(),
        }
    }
}

/// What `eval localization --json` prints (CLI keys first, then counts).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalizationEval {
    /// Trials run.
    pub trials: usize,
    /// Translation RMSE, vision-only (m).
    pub rmse_vision_m: f64,
    /// Translation RMSE, fused (m).
    pub rmse_fused_m: f64,
    /// `1 - fused / vision`.
    pub improvement: f64,
    /// Losses declared, fused / vision-only.
    pub losses_fused: usize,
    /// Losses declared, vision-only.
    pub losses_vision: usize,
    /// Relocalisations, fused.
    pub relocalizations_fused: usize,
    /// Relocalisations, vision-only.
    pub relocalizations_vision: usize,
    /// Trials that ended lost, fused.
    pub unrecovered_fused: usize,
    /// Trials that ended lost, vision-only.
    pub unrecovered_vision: usize,
    /// Depth frames recorded (all trials).
    pub frames: usize,
    /// IMU samples recorded (all trials).
    pub imu_samples: usize,
    /// IMU rate (Hz).
    pub imu_hz: f64,
    /// Depth rate (Hz).
    pub camera_hz: f64,
    /// Distance driven (m, all trials).
    pub distance_m: f64,
    /// Largest body roll/pitch rate seen (rad/s): how much the body shook.
    pub max_tilt_rate: f64,
    /// Mean `on_depth` time, fused (ms).
    pub mean_frame_ms_fused: f64,
    /// Translation RMSE, fused with leg-wheel odometry too (m); absent when odometry is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rmse_fused_odometry_m: Option<f64>,
    /// Losses declared, fused with odometry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub losses_fused_odometry: Option<usize>,
    /// Trials that ended lost, fused with odometry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unrecovered_fused_odometry: Option<usize>,
    /// Odometry samples applied / refused by the localizer's gate (all trials).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry_applied_refused: Option<[usize; 2]>,
    /// Each trial's comparison.
    pub per_trial: Vec<Comparison>,
}

/// Pure pursuit on `path` from `pose` (x, y, yaw): (vx, 0, wz) at `speed`, slowing on sharp turns
/// and near the path's end. Returns zero at the end.
pub fn pure_pursuit(path: &[(f64, f64)], pose: [f64; 3], speed: f64, lookahead: f64) -> [f64; 3] {
    let Some(&last) = path.last() else {
        return [0.0; 3];
    };
    let (x, y, yaw) = (pose[0], pose[1], pose[2]);
    // Nearest path point, then the first point at least `lookahead` beyond it.
    let near = quadwheel_nav::nearest_point_index(path, (x, y));
    let target = path[near..]
        .iter()
        .find(|p| (p.0 - x).hypot(p.1 - y) >= lookahead)
        .copied()
        .unwrap_or(last);
    let to_end = (last.0 - x).hypot(last.1 - y);
    let alpha = quadwheel_nav::angle_diff((target.1 - y).atan2(target.0 - x), yaw);
    let v = speed * alpha.cos().max(0.0).powi(2) * (to_end / 0.5).min(1.0);
    let wz = (2.0 * alpha).clamp(-1.2, 1.2);
    [v, 0.0, wz]
}

/// A sim of `robot` in `world` (all boxes) at decimation 1, for `substeps` physics steps per
/// control tick.
pub(crate) fn make_substep_sim(
    world: &World,
    robot: &RobotConfig,
) -> Result<(SimWorld, RobotSim), EvalError> {
    let physics = PhysicsConfig {
        decimation: 1,
        ..PhysicsConfig::default()
    };
    let sw = SimWorld::new(robot.clone(), Ground::World(world.clone()), physics)?;
    let sim = sw.make_sim()?;
    Ok((sw, sim))
}

/// White + bias IMU noise for one trial.
pub(crate) struct ImuNoise {
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    gyro: Option<Normal<f64>>,
    accel: Option<Normal<f64>>,
}

impl ImuNoise {
    pub(crate) fn new<R: Rng>(cfg: &ImuNoiseConfig, rng: &mut R) -> Self {
        let draw = |rng: &mut R, sd: f64| -> [f64; 3] {
            match Normal::new(0.0, sd) {
                Ok(n) if sd > 0.0 => std::array::from_fn(|_| n.sample(rng)),
                _ => [0.0; 3],
            }
        };
        let gyro_bias = draw(rng, cfg.gyro_bias_std);
        let accel_bias = draw(rng, cfg.accel_bias_std);
        Self {
            gyro_bias,
            accel_bias,
            gyro: Normal::new(0.0, cfg.gyro_std)
                .ok()
                .filter(|_| cfg.gyro_std > 0.0),
            accel: Normal::new(0.0, cfg.accel_std)
                .ok()
                .filter(|_| cfg.accel_std > 0.0),
        }
    }

    /// A noisy sample of the sim's IMU at `stamp`.
    pub(crate) fn sample<R: Rng>(&self, sim: &RobotSim, stamp: f64, rng: &mut R) -> ImuSample {
        let (g, a) = sim.imu();
        let gyro = std::array::from_fn(|k| {
            g[k] + self.gyro_bias[k] + self.gyro.map_or(0.0, |n| n.sample(rng))
        });
        let accel = std::array::from_fn(|k| {
            a[k] + self.accel_bias[k] + self.accel.map_or(0.0, |n| n.sample(rng))
        });
        ImuSample { stamp, gyro, accel }
    }
}

/// Leg-wheel odometry from the simulated joint states ([`quadwheel_robot::odometry`]): what a real
/// robot's driver would send the localizer ([`quadwheel_loc::Localizer::on_odometry`]) at the
/// control rate. Joint velocities get white encoder noise; contacts are the simulator's (a real
/// robot estimates them from the legs' load); the gyro is the noisy IMU's; the ground normal is the
/// simulator's gravity direction (the filter's roll and pitch are within a degree of it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WheelOdometryConfig {
    /// Send odometry to the localizer.
    pub enabled: bool,
    /// Measurement std floor per axis (m/s); see [`quadwheel_robot::odometry::LegWheelOdometry::velocity_std`].
    pub std_floor: f64,
    /// Measurement std gain on the wheels' disagreement.
    pub spread_gain: f64,
    /// White noise on every joint velocity (rad/s).
    pub joint_vel_noise: f64,
    /// The wheels' effective rolling radius as a fraction of the robot's nominal one (the
    /// calibration a real robot gets from a straight drive against a measured distance). 0.9865:
    /// with the nominal radius the simulated robot's odometry read 1.4 % high while driving (its soft
    /// wheel contacts sink ~1 mm; test `leg_wheel_odometry_follows_the_simulated_base_velocity`).
    pub rolling_radius_scale: f64,
}

impl Default for WheelOdometryConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            std_floor: 0.03,
            spread_gain: 1.5,
            joint_vel_noise: 0.1,
            rolling_radius_scale: 0.9865,
        }
    }
}

impl WheelOdometryConfig {
    /// Checks the ranges, naming the first bad field.
    pub fn validate(&self) -> Result<(), EvalError> {
        let checks = [
            ("std_floor", self.std_floor, self.std_floor > 0.0, "> 0"),
            (
                "spread_gain",
                self.spread_gain,
                self.spread_gain >= 0.0,
                ">= 0",
            ),
            (
                "joint_vel_noise",
                self.joint_vel_noise,
                self.joint_vel_noise >= 0.0,
                ">= 0",
            ),
            (
                "rolling_radius_scale",
                self.rolling_radius_scale,
                self.rolling_radius_scale > 0.0,
                "> 0",
            ),
        ];
        for (field, value, ok, want) in checks {
            if !ok || !value.is_finite() {
                return Err(EvalError::Config(format!(
                    "odometry.{field} = {value} (must be {want})"
                )));
            }
        }
        Ok(())
    }

    /// The encoder noise's RNG of `trial`: a stream of its own, so the other streams (IMU, depth,
    /// pushes) are the same with odometry or without.
    pub fn noise_rng(seed: u64, trial: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0d0_e7e5);
        rng.set_stream(trial as u64 + 1);
        rng
    }

    /// The onboard stack's part of these settings (the encoder noise is the harness's).
    pub fn stack(&self) -> quadwheel_nav::OdometryConfig {
        quadwheel_nav::OdometryConfig {
            enabled: self.enabled,
            std_floor: self.std_floor,
            spread_gain: self.spread_gain,
            rolling_radius_scale: self.rolling_radius_scale,
        }
    }

    /// The joint states `sim`'s driver reports at `stamp`: angles, rates with `joint_vel_noise`
    /// (encoder noise), and the wheels' contact (a real driver's estimate from the legs' load;
    /// the simulator's contacts here).
    pub fn joint_states<R: Rng>(
        &self,
        sim: &RobotSim,
        stamp: f64,
        rng: &mut R,
    ) -> quadwheel_nav::JointStates {
        let noise = Normal::new(0.0, self.joint_vel_noise)
            .ok()
            .filter(|_| self.joint_vel_noise > 0.0);
        let mut velocity = sim.joint_vel();
        for v in &mut velocity {
            *v += noise.map_or(0.0, |n| n.sample(rng));
        }
        quadwheel_nav::JointStates {
            stamp,
            position: sim.joint_pos(),
            velocity,
            wheel_contact: Some(sim.contacts.foot_contact),
        }
    }

    /// One odometry sample of `sim` at `stamp` (`None` when disabled or no wheel touches).
    pub fn sample<R: Rng>(
        &self,
        sim: &RobotSim,
        robot: &RobotConfig,
        gyro: [f64; 3],
        stamp: f64,
        rng: &mut R,
    ) -> Option<OdometrySample> {
        if !self.enabled {
            return None;
        }
        let noise = Normal::new(0.0, self.joint_vel_noise)
            .ok()
            .filter(|_| self.joint_vel_noise > 0.0);
        let mut dq = sim.joint_vel();
        for v in &mut dq {
            *v += noise.map_or(0.0, |n| n.sample(rng));
        }
        let o = leg_wheel_odometry_with_radius(
            robot,
            robot.wheel.radius * self.rolling_radius_scale,
            &sim.joint_pos(),
            &dq,
            gyro,
            sim.projected_gravity(),
            sim.contacts.foot_contact,
        )?;
        Some(OdometrySample {
            stamp,
            velocity: o.velocity,
            std: o.velocity_std(self.std_floor, self.spread_gain),
        })
    }
}

/// Localizer settings with the camera extrinsic of the simulated camera.
pub fn localizer_config_for(base: &LocalizerConfig, camera: &DepthCameraConfig) -> LocalizerConfig {
    LocalizerConfig {
        camera: CameraMount {
            translation: camera.mount_pos,
            rpy: [0.0, camera.mount_pitch_deg.to_radians(), 0.0],
        },
        ..*base
    }
}

/// Quaternion (w, x, y, z) of a yaw.
pub(crate) fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// Records one trial's sensor stream: the log, the initial pose (truth at the first frame), the
/// distance driven (m) and the largest roll/pitch rate (rad/s).
pub fn record_trial(
    world: &World,
    prior_map: &VoxelMap,
    tracker: &mut dyn VelocityTracker,
    cfg: &LocalizationEvalConfig,
    trial: usize,
    seed: u64,
) -> Result<(SensorLog, Isometry3<f64>, f64, f64), EvalError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(trial as u64 + 1);
    let (sw, mut sim) = make_substep_sim(world, &cfg.robot)?;
    let robot = sw.robot.clone();
    let substeps = cfg.imu_substeps.max(1);
    let dt_sub = sw.physics.dt;
    let dt = dt_sub * substeps as f64;
    // Alternate directions: A -> B on even trials, B -> A on odd ones.
    let (a, b) = if trial.is_multiple_of(2) {
        (
            (world.start.x, world.start.y, world.start.yaw),
            (world.goal.x, world.goal.y),
        )
    } else {
        let back = (world.start.y - world.goal.y).atan2(world.start.x - world.goal.x);
        (
            (world.goal.x, world.goal.y, back),
            (world.start.x, world.start.y),
        )
    };
    let j = cfg.start_jitter;
    let (sx, sy) = (a.0 + rng.gen_range(-j..=j), a.1 + rng.gen_range(-j..=j));
    let syaw = a.2 + rng.gen_range(-0.2..=0.2);
    let costmap = prior_map.global_costmap();
    let path = plan(&costmap, (sx, sy), b, &cfg.planner)?;
    let q0 = robot.default_joint_pos();
    sim.set_pose(
        [sx, sy, robot.nominal_base_height() + 0.02],
        yaw_quat(syaw),
        &q0,
    );
    tracker.reset();
    // As in a nav trial: trial 0 keeps the stream the tracker was made with.
    tracker.reseed(seed.wrapping_add(trial as u64));
    let mut shake = ShakeTracker::new(tracker, cfg.shake.amplitude, cfg.shake.frequency, dt);
    for _ in 0..(cfg.settle_s / dt).round() as usize {
        let t = shake.inner.targets(&sim, [0.0; 3]);
        for _ in 0..substeps {
            sim.control_step(&t);
        }
    }
    let noise = ImuNoise::new(&cfg.imu_noise, &mut rng);
    let mut odo_rng = WheelOdometryConfig::noise_rng(seed, trial);
    let mut cam = DepthCamera::new(cfg.camera.clone());
    let intr = camera_intrinsics(&cfg.camera);
    let mut depth = vec![0.0f32; cfg.camera.width * cfg.camera.height];
    let frame_every = ((1.0 / cfg.camera_hz.max(1e-3)) / dt).round().max(1.0) as usize;
    let ticks = (cfg.duration_s / dt).round() as usize;
    let mut log = SensorLog {
        imu: Vec::new(),
        frames: Vec::new(),
        truth: Vec::new(),
        odometry: Vec::new(),
    };
    let mut dist = 0.0;
    let mut prev = sim.base_pos();
    let mut max_tilt_rate: f64 = 0.0;
    let mut t = 0.0;
    for tick in 0..ticks {
        if tick.is_multiple_of(frame_every) {
            cam.capture(&mut sim, &mut rng, &mut depth);
            log.frames.push(DepthImage {
                intrinsics: intr,
                depth: depth.clone(),
                stamp: t,
            });
            log.truth.push(iso_from(sim.base_pos(), sim.base_quat()));
        }
        let p = sim.base_pos();
        let cmd = pure_pursuit(&path, [p[0], p[1], sim.yaw()], cfg.speed, cfg.lookahead);
        let targets = shake.targets(&sim, cmd);
        for _ in 0..substeps {
            if !sim.control_step(&targets) {
                return Err(EvalError::Config(format!(
                    "trial {trial}: the simulation went unstable"
                )));
            }
            t += dt_sub;
            log.imu.push(noise.sample(&sim, t, &mut rng));
        }
        let gyro = log.imu.last().map_or([0.0; 3], |s| s.gyro);
        if let Some(o) = cfg.odometry.sample(&sim, &robot, gyro, t, &mut odo_rng) {
            log.odometry.push(o);
        }
        let w = sim.base_ang_vel();
        max_tilt_rate = max_tilt_rate.max(w[0].abs()).max(w[1].abs());
        let p = sim.base_pos();
        dist += (p[0] - prev[0]).hypot(p[1] - prev[1]);
        prev = p;
        if (p[0] - b.0).hypot(p[1] - b.1) < 0.3 {
            break;
        }
    }
    let init = log
        .truth
        .first()
        .copied()
        .unwrap_or_else(Isometry3::identity);
    Ok((log, init, dist, max_tilt_rate))
}

/// One localization trial of a run: its route recorded and replayed ([`localization_trial`]),
/// what [`summarise_localization`] needs of it (the record of a sharded `eval localization`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalizationTrial {
    /// Trial index (its seed's).
    pub trial: usize,
    /// Depth frames recorded.
    pub frames: usize,
    /// Frames scored (after the skipped first ones).
    pub scored_frames: usize,
    /// IMU samples recorded.
    pub imu_samples: usize,
    /// Distance driven (m).
    pub distance_m: f64,
    /// Largest body roll/pitch rate (rad/s).
    pub max_tilt_rate: f64,
    /// The trial's replays compared.
    pub comparison: Comparison,
}

/// Records trial `trial` of a run seeded `seed` and replays it fused and vision-only against
/// `prior_map`: the same trial whatever other trials the run holds.
pub fn localization_trial(
    world: &World,
    prior_map: &VoxelMap,
    tracker: &mut dyn VelocityTracker,
    cfg: &LocalizationEvalConfig,
    trial: usize,
    seed: u64,
) -> Result<LocalizationTrial, EvalError> {
    let loc_cfg = localizer_config_for(&cfg.localizer, &cfg.camera);
    loc_cfg.validate()?;
    cfg.odometry.validate()?;
    let (log, init, d, tr) = record_trial(world, prior_map, tracker, cfg, trial, seed)?;
    tracing::info!(
        trial,
        frames = log.frames.len(),
        distance_m = d,
        "localization trial recorded"
    );
    let frames = log.frames.len();
    let imu_samples = log.imu.len();
    let comparison = compare(&[(log, init)], &loc_cfg, prior_map, cfg.skip_frames)?;
    Ok(LocalizationTrial {
        trial,
        frames,
        scored_frames: frames.saturating_sub(cfg.skip_frames),
        imu_samples,
        distance_m: d,
        max_tilt_rate: tr,
        comparison,
    })
}

/// Runs the localization evaluation: `trials` routes recorded once each, replayed fused and
/// vision-only against `prior_map`.
pub fn eval_localization(
    world: &World,
    prior_map: &VoxelMap,
    tracker: &mut dyn VelocityTracker,
    cfg: &LocalizationEvalConfig,
    trials: usize,
    seed: u64,
) -> Result<LocalizationEval, EvalError> {
    let loc_cfg = localizer_config_for(&cfg.localizer, &cfg.camera);
    loc_cfg.validate()?;
    cfg.odometry.validate()?;
    let records = (0..trials)
        .map(|t| localization_trial(world, prior_map, tracker, cfg, t, seed))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(summarise_localization(cfg, &records))
}

/// The evaluation of the trials `records` (in trial order): per trial, then pooled over all
/// frames as `compare` pools them. [`eval_localization`] and `quadwheel merge` both summarise
/// with it.
pub fn summarise_localization(
    cfg: &LocalizationEvalConfig,
    records: &[LocalizationTrial],
) -> LocalizationEval {
    let trials = records.len();
    let (mut distance, mut tilt) = (0.0, 0.0f64);
    let mut per_trial = Vec::with_capacity(trials);
    let (mut se_f, mut se_v, mut se_o, mut n_all) = (0.0, 0.0, 0.0, 0usize);
    for r in records {
        distance += r.distance_m;
        tilt = tilt.max(r.max_tilt_rate);
        let c = r.comparison;
        let n = r.scored_frames;
        se_f += c.rmse_fused_m.powi(2) * n as f64;
        se_v += c.rmse_vision_m.powi(2) * n as f64;
        se_o += c
            .odometry
            .map_or(0.0, |o| o.rmse_fused_m.powi(2) * n as f64);
        n_all += n;
        per_trial.push(c);
    }
    let sum = |f: fn(&Comparison) -> usize| per_trial.iter().map(f).sum::<usize>();
    let with_odometry = !per_trial.is_empty() && per_trial.iter().all(|c| c.odometry.is_some());
    let odo_sum = |f: fn(&quadwheel_loc::eval::OdometryComparison) -> usize| {
        with_odometry.then(|| {
            per_trial
                .iter()
                .filter_map(|c| c.odometry)
                .map(|o| f(&o))
                .sum()
        })
    };
    let (rf, rv) = (
        (se_f / n_all.max(1) as f64).sqrt(),
        (se_v / n_all.max(1) as f64).sqrt(),
    );
    let substeps = cfg.imu_substeps.max(1) as f64;
    let dt = PhysicsConfig::default().dt;
    let frame_every = ((1.0 / cfg.camera_hz.max(1e-3)) / (dt * substeps))
        .round()
        .max(1.0);
    LocalizationEval {
        trials,
        rmse_vision_m: rv,
        rmse_fused_m: rf,
        improvement: if rv > 0.0 { 1.0 - rf / rv } else { 0.0 },
        losses_fused: sum(|c| c.losses_fused),
        losses_vision: sum(|c| c.losses_vision),
        relocalizations_fused: sum(|c| c.relocalizations_fused),
        relocalizations_vision: sum(|c| c.relocalizations_vision),
        unrecovered_fused: sum(|c| c.unrecovered_fused),
        unrecovered_vision: sum(|c| c.unrecovered_vision),
        frames: records.iter().map(|r| r.frames).sum(),
        imu_samples: records.iter().map(|r| r.imu_samples).sum(),
        imu_hz: 1.0 / dt,
        camera_hz: 1.0 / (frame_every * dt * substeps),
        distance_m: distance,
        max_tilt_rate: tilt,
        mean_frame_ms_fused: per_trial.iter().map(|c| c.mean_frame_ms_fused).sum::<f64>()
            / trials.max(1) as f64,
        rmse_fused_odometry_m: with_odometry.then(|| (se_o / n_all.max(1) as f64).sqrt()),
        losses_fused_odometry: odo_sum(|o| o.losses_fused),
        unrecovered_fused_odometry: odo_sum(|o| o.unrecovered_fused),
        odometry_applied_refused: odo_sum(|o| o.applied)
            .zip(odo_sum(|o| o.refused))
            .map(|(a, r)| [a, r]),
        per_trial,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_settings_out_of_range_are_named() {
        assert!(WheelOdometryConfig::default().validate().is_ok());
        let bad = WheelOdometryConfig {
            rolling_radius_scale: 0.0,
            ..Default::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("odometry.rolling_radius_scale"), "{e}");
        let bad = WheelOdometryConfig {
            std_floor: f64::NAN,
            ..Default::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("std_floor"));
    }

    #[test]
    fn the_eval_sim_is_of_the_configured_robot() {
        let builtin = RobotConfig::default();
        let heavy = RobotConfig {
            name: "heavy-w1".into(),
            trunk: quadwheel_robot::robot::TrunkConfig {
                mass: 8.0,
                ..builtin.trunk.clone()
            },
            ..builtin
        };
        // the world the nav and localization evals simulate is built from this robot (its MJCF)
        let (sw, _) = make_substep_sim(&World::default_world(), &heavy).unwrap();
        assert_eq!(*sw.robot, heavy);
    }
}
