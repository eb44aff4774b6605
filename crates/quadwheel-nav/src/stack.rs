//! The onboard stack: what the robot's computer runs, as one component.
//!
//! [`NavStack`] takes timestamped sensor messages (IMU samples, joint states, depth images, a goal)
//! and returns, each 50 Hz tick, what the robot does next: which policy runs and with which velocity
//! command, the joint targets of that policy (when the stack is given its [`Policies`]), the
//! supervisor's mode, the plan, the pose estimate and diagnostics. It owns the localizer (depth +
//! IMU, optionally leg-wheel odometry), the live map, the global planner, MPPI with NAV2's rotation
//! shim, the recovery-aware supervisor and the policies (locomotion tracker, recovery actor), whose
//! observations it fills from its own estimates ([`NavStack::proprio`]).
//!
//! It knows nothing of a simulator and never reads truth. What the supervisor needs about the
//! body comes from the robot's own signals:
//! - the fall test reads the projected gravity of an IMU tilt filter ([`TiltEstimator`]);
//! - the recovery's success test ([`RecoveryCheckConfig`]) is the paper's clearance test on
//!   estimates: the base height over the wheels' contact points from leg kinematics in the
//!   tilt filter's gravity frame, the four wheels' contact as the robot's driver reports it (from leg
//!   load on a real robot), the estimated attitude and the gyro's rate;
//! - the live map is gated on the tilt filter and the localizer's status.
//!
//! Drivers: the simulator harness (`quadwheel-eval`), the kinematic robot
//! ([`crate::kinematic`]) and, later, a ROS 2 node. A driver whose pose comes from elsewhere (a
//! kinematic robot, another localization system) builds the stack with
//! [`PoseSource::External`] and sends [`NavStack::on_pose`] instead of depth and IMU.
//!
//! The tick order a driver follows (what the harness does): depth frames as they come
//! ([`NavStack::on_depth`]), then [`NavStack::tick`] at 50 Hz, then the tick's joint targets are
//! applied while IMU samples ([`NavStack::on_imu`]) and joint states
//! ([`NavStack::on_joint_states`]) stream in.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use quadwheel_loc::{
    LocalizationEvent, LocalizationStatus as LocStatus, LocalizationUpdate, Localizer,
    LocalizerConfig, LocalizerStats,
};
use quadwheel_map::costmap::slice_2d;
use quadwheel_map::{
    Costmap2D, DepthImage, DistanceMap2D, ImuSample, InflationConfig, MapConfig, OdometrySample,
    SignedDistanceField, TsdfConfig, VoxelMap,
};
use quadwheel_policy::{JointTargets, Policies, Proprio};
use quadwheel_robot::odometry::{leg_wheel_odometry_with_radius, wheel_centres};
use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use crate::kinematic::crop_into;
use crate::mppi::{Mppi, MppiConfig};
use crate::planner::{plan, PlanError, PlannerConfig};
use crate::rotation_shim::{RotationShim, RotationShimConfig};
use crate::supervisor::{
    AbortCause, LocalizationStatus, Mode, PolicyCommand, Supervisor, SupervisorConfig,
    SupervisorInput, Transition,
};
use crate::types::{Pose2D, Twist};

/// Errors of the stack.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// A setting is out of range.
    #[error("stack config: {0}")]
    Config(String),
    /// The localizer refused its settings.
    #[error(transparent)]
    Localizer(#[from] quadwheel_loc::LocError),
    /// No plan to the goal.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The stack was built with an external pose source and got a depth frame, or the reverse.
    #[error("{0}")]
    Source(&'static str),
}

/// Leg-wheel odometry inside the stack: a body-frame velocity from the joint states and the gyro.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// Send leg-wheel odometry to the localizer.
    pub enabled: bool,
    /// Measurement std floor per axis (m/s).
    pub std_floor: f64,
    /// Measurement std gain on the wheels' disagreement.
    pub spread_gain: f64,
    /// The wheels' effective rolling radius as a fraction of the nominal one (a calibration).
    pub rolling_radius_scale: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            std_floor: 0.03,
            spread_gain: 1.5,
            rolling_radius_scale: 0.9865,
        }
    }
}

/// The recovery's success test on the robot's own estimates (the paper's clearance test:
/// `|c| < epsilon`, four wheels on the ground, `g_b.z <= -1 + epsilon / 2`), plus a gyro gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryCheckConfig {
    /// The clearance test's epsilon.
    pub epsilon: f64,
    /// The body's rate must be under this (rad/s; 0: no gate).
    pub max_ang_vel: f64,
    /// Without reported wheel contacts, a wheel counts as on the ground when its contact point is
    /// within this of the lowest one (m, in the gravity frame).
    pub contact_band_m: f64,
}

impl Default for RecoveryCheckConfig {
    fn default() -> Self {
        Self {
            epsilon: 0.1,
            max_ang_vel: 0.5,
            contact_band_m: 0.05,
        }
    }
}

/// The body's attitude relative to gravity from the IMU alone (a Mahony-style tilt filter): the
/// gravity direction in the body frame, propagated with the gyro and pulled towards the
/// accelerometer's direction while the specific force is near 1 g. What a robot's IMU driver or
/// AHRS gives; independent of the localizer, so it follows the body through a fall and after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltEstimator {
    g_b: Vector3<f64>,
    stamp: Option<f64>,
    gain: f64,
}

impl TiltEstimator {
    /// A filter with correction gain `gain` (1/s), upright until the first sample.
    pub fn new(gain: f64) -> Self {
        Self {
            g_b: Vector3::new(0.0, 0.0, -1.0),
            stamp: None,
            gain,
        }
    }

    /// One IMU sample.
    pub fn update(&mut self, s: &ImuSample) {
        let a = Vector3::from(s.accel);
        let an = a.norm();
        let meas = (an.is_finite() && an > 1e-6).then(|| -a / an);
        let Some(t0) = self.stamp.replace(s.stamp) else {
            if let Some(m) = meas {
                self.g_b = m;
            }
            return;
        };
        let dt = (s.stamp - t0).clamp(0.0, 0.1);
        let w = Vector3::from(s.gyro);
        if w.iter().all(|x| x.is_finite()) {
            // A world-fixed vector seen from a body turning at w: dg/dt = -w x g.
            self.g_b -= w.cross(&self.g_b) * dt;
        }
        if let Some(m) = meas {
            let g0 = quadwheel_loc::synthetic::GRAVITY;
            if (an - g0).abs() < 0.15 * g0 {
                self.g_b += (m - self.g_b) * (self.gain * dt).min(1.0);
            }
        }
        let n = self.g_b.norm();
        if n > 1e-9 {
            self.g_b /= n;
        } else {
            self.g_b = Vector3::new(0.0, 0.0, -1.0);
        }
    }

    /// The projected gravity (unit, body frame; upright is (0, 0, -1)).
    pub fn projected_gravity(&self) -> [f64; 3] {
        [self.g_b.x, self.g_b.y, self.g_b.z]
    }

    /// A yaw-free attitude with this tilt: body vectors into the gravity-aligned frame.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::rotation_between(&self.g_b, &Vector3::new(0.0, 0.0, -1.0)).unwrap_or_else(
            || {
                // Upside down: any half turn about a horizontal axis.
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            },
        )
    }
}

/// The base's body-frame linear velocity from the IMU alone, for the recovery actor while the
/// localizer holds its position through a fall: `dv/dt = f + |g| g_b - w x v` (specific force plus
/// gravity along the tilt filter's direction, less the frame's rotation), with a leak towards
/// zero (time constant `tau_s`, `tau_still_s` while the IMU reads rest) that bounds the drift of
/// the integration. Synced to the localizer's velocity while the localizer tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyVelocityEstimator {
    v_b: Vector3<f64>,
    stamp: Option<f64>,
    /// Leak time constant while moving (s).
    pub tau_s: f64,
    /// Leak time constant at rest (gyro under 0.2 rad/s, specific force within 5 % of 1 g) (s).
    pub tau_still_s: f64,
}

impl Default for BodyVelocityEstimator {
    fn default() -> Self {
        Self {
            v_b: Vector3::zeros(),
            stamp: None,
            tau_s: 1.0,
            tau_still_s: 0.2,
        }
    }
}

impl BodyVelocityEstimator {
    /// One IMU sample, with the tilt filter's gravity direction (unit, body frame) after it.
    pub fn update(&mut self, s: &ImuSample, g_b: [f64; 3]) {
        let Some(t0) = self.stamp.replace(s.stamp) else {
            return;
        };
        let dt = (s.stamp - t0).clamp(0.0, 0.1);
        let (f, w) = (Vector3::from(s.accel), Vector3::from(s.gyro));
        if !(f.iter().chain(w.iter()).all(|x| x.is_finite())) {
            return;
        }
        let g0 = quadwheel_loc::synthetic::GRAVITY;
        let a = f + Vector3::from(g_b) * g0 - w.cross(&self.v_b);
        self.v_b += a * dt;
        let still = w.norm() < 0.2 && (f.norm() - g0).abs() < 0.05 * g0;
        let tau = if still { self.tau_still_s } else { self.tau_s };
        self.v_b *= (-dt / tau.max(1e-3)).exp();
    }
    /// Restart from a known body-frame velocity.
    pub fn set(&mut self, v_b: Vector3<f64>) {
        self.v_b = v_b;
    }
    /// The estimate (m/s, body frame).
    pub fn velocity(&self) -> [f64; 3] {
        [self.v_b.x, self.v_b.y, self.v_b.z]
    }
}

/// Settings of the onboard stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StackConfig {
    /// Localizer (its camera mount is the depth camera's extrinsic).
    pub localizer: LocalizerConfig,
    /// Global planner.
    pub planner: PlannerConfig,
    /// MPPI (its `vy` limits are cut to ~0 when the tracker is not omnidirectional).
    pub mppi: MppiConfig,
    /// NAV2's rotation shim in front of MPPI, used when the tracker cannot side-step.
    pub rotation_shim: RotationShimConfig,
    /// Supervisor.
    pub supervisor: SupervisorConfig,
    /// Whether the velocity tracker side-steps (the legged policy does; locked legs do not).
    pub omnidirectional: bool,
    /// Side of the square local ESDF slice given to MPPI (m).
    pub local_map_size: f64,
    /// Integrate live depth into a live map and merge its slice into MPPI's (else the prior only).
    pub live_map: bool,
    /// A depth frame goes into the live map while localization is not lost and the position std
    /// is under this (m): also while coasting past what the prior map lacks, which is what the
    /// live map is for.
    pub live_map_max_position_std: f64,
    /// After a tracking loss (not a fall) RELOCALIZE holds the robot still: from this long after
    /// it began (s) the localizer applies zero-velocity updates until it relocalises. Negative:
    /// never.
    pub standing_after_loss_s: f64,
    /// Leg-wheel odometry.
    pub odometry: OdometryConfig,
    /// The recovery's success test on estimates.
    pub recovery_check: RecoveryCheckConfig,
    /// The tilt filter's accelerometer gain (1/s).
    pub tilt_gain: f64,
}

impl Default for StackConfig {
    fn default() -> Self {
        Self {
            localizer: LocalizerConfig::default(),
            planner: PlannerConfig::default(),
            mppi: MppiConfig::default(),
            rotation_shim: RotationShimConfig::default(),
            supervisor: SupervisorConfig::default(),
            omnidirectional: true,
            local_map_size: 5.0,
            live_map: true,
            live_map_max_position_std: 0.1,
            standing_after_loss_s: 0.5,
            odometry: OdometryConfig::default(),
            recovery_check: RecoveryCheckConfig::default(),
            tilt_gain: 2.0,
        }
    }
}

impl StackConfig {
    /// Checks the stack's own ranges, naming the first bad field.
    pub fn validate(&self) -> Result<(), StackError> {
        self.supervisor.validate().map_err(StackError::Config)?;
        let o = &self.odometry;
        let r = &self.recovery_check;
        let checks = [
            (
                "local_map_size",
                self.local_map_size,
                self.local_map_size > 0.0,
            ),
            ("tilt_gain", self.tilt_gain, self.tilt_gain >= 0.0),
            (
                "live_map_max_position_std",
                self.live_map_max_position_std,
                self.live_map_max_position_std > 0.0,
            ),
            ("standing_after_loss_s", self.standing_after_loss_s, true),
            ("odometry.std_floor", o.std_floor, o.std_floor > 0.0),
            ("odometry.spread_gain", o.spread_gain, o.spread_gain >= 0.0),
            (
                "odometry.rolling_radius_scale",
                o.rolling_radius_scale,
                o.rolling_radius_scale > 0.0,
            ),
            ("recovery_check.epsilon", r.epsilon, r.epsilon > 0.0),
            (
                "recovery_check.max_ang_vel",
                r.max_ang_vel,
                r.max_ang_vel >= 0.0,
            ),
            (
                "recovery_check.contact_band_m",
                r.contact_band_m,
                r.contact_band_m > 0.0,
            ),
        ];
        for (field, value, ok) in checks {
            if !ok || !value.is_finite() {
                return Err(StackError::Config(format!(
                    "{field} = {value} is out of range"
                )));
            }
        }
        Ok(())
    }
}

/// The joint states a robot's driver reports (the project's joint order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointStates {
    /// Time (s).
    pub stamp: f64,
    /// Joint angles (rad; wheels' angle unused).
    pub position: [f64; NUM_JOINTS],
    /// Joint rates (rad/s).
    pub velocity: [f64; NUM_JOINTS],
    /// Which wheels bear load, as the driver estimates it (from the knee's torque on a real
    /// robot); `None` when the driver gives no such estimate (then the leg kinematics decide).
    pub wheel_contact: Option<[bool; 4]>,
}

/// The map the robot navigates in: the prior map's distance field for localization, its 2D
/// slice for MPPI and its inflated costmap for the planner.
#[derive(Clone, Copy)]
pub struct PriorMap<'m> {
    /// The prior map's signed distance field (what depth frames register against); `None` for an
    /// external pose source.
    pub sdf: Option<&'m dyn SignedDistanceField>,
    /// Settings of the live map (the prior's voxel size, truncation and slice); `None`: no live map.
    pub live_map: Option<MapConfig>,
    /// The prior map's 2D distance slice (m).
    pub slice: &'m DistanceMap2D,
    /// The inflated costmap of the slice (the planner's static layer).
    pub costmap: &'m Costmap2D,
    /// The inflation that made `costmap`: the live map's obstacles are inflated the same way into
    /// the planner's costmap at each replan. `None`: the planner sees the prior only.
    pub inflation: Option<InflationConfig>,
}

impl<'m> PriorMap<'m> {
    /// The parts of a prior voxel map (`slice` and `costmap` from [`VoxelMap::slice`] and its
    /// inflation).
    pub fn of_voxel_map(
        map: &'m VoxelMap,
        slice: &'m DistanceMap2D,
        costmap: &'m Costmap2D,
    ) -> Self {
        Self {
            sdf: Some(map),
            live_map: Some(*map.config()),
            slice,
            costmap,
            inflation: Some(*map.inflation()),
        }
    }
}

/// Where the stack's pose comes from.
pub enum PoseSource {
    /// The stack's own localizer, fed by depth, IMU and odometry.
    Localizer(Box<Localizer>),
    /// A pose given from outside ([`NavStack::on_pose`]).
    External {
        /// The latest pose (map frame).
        pose: Isometry3<f64>,
        /// The latest body-frame velocity.
        velocity: Twist,
        /// Whether the outside source tracks (false: lost).
        tracking: bool,
    },
}

/// What the stack says after a depth frame.
#[derive(Debug, Clone)]
pub struct DepthOutcome {
    /// The localizer's update.
    pub update: LocalizationUpdate,
    /// Whether the frame was integrated into the live map.
    pub integrated: bool,
}

/// Per-tick diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Diagnostics {
    /// Wall time of this tick's MPPI call (ms; 0 if MPPI did not run).
    pub mppi_ms: f64,
    /// Whether MPPI ran this tick.
    pub mppi_ran: bool,
    /// The recovery's success test on estimates passed this tick (only evaluated in RECOVER).
    pub recovery_success: bool,
    /// The estimated clearance `c` (m), when wheels touch.
    pub clearance_m: Option<f64>,
    /// The estimated projected gravity.
    pub gravity_b: [f64; 3],
}

/// What the robot does next.
#[derive(Debug, Clone, PartialEq)]
pub struct StackOutput {
    /// Which policy runs, and the locomotion policy's velocity command.
    pub policy: PolicyCommand,
    /// The velocity command (zero while the recovery policy runs).
    pub cmd_vel: Twist,
    /// The supervisor's mode after this tick.
    pub mode: Mode,
    /// Why the supervisor aborted, if it did.
    pub abort_cause: Option<AbortCause>,
    /// A new global plan was made this tick.
    pub replanned: bool,
    /// The recovery handed over this tick (RECOVER ended with the success test passed).
    pub stood_up: bool,
    /// The pose estimate (map frame).
    pub estimate: Isometry3<f64>,
    /// Estimated distance to the goal (m).
    pub distance_to_goal: f64,
    /// Diagnostics.
    pub diagnostics: Diagnostics,
    /// The joint targets of the policy that runs this tick, from the stack's own proprioception
    /// estimate; `None` when the stack was given no [`Policies`] (the driver then runs them) or
    /// when it recovers without a recovery actor.
    pub joint_targets: Option<JointTargets>,
}

/// The onboard stack; see the module documentation.
pub struct NavStack<'m> {
    cfg: StackConfig,
    robot: RobotConfig,
    prior: PriorMap<'m>,
    source: PoseSource,
    live: Option<VoxelMap>,
    live_slice: Option<DistanceMap2D>,
    local: DistanceMap2D,
    /// The planner's costmap: the prior's, with the live map's obstacles laid over it.
    global: Costmap2D,
    mppi: Mppi,
    shim: Option<RotationShim>,
    sup: Supervisor,
    goal: Option<Pose2D>,
    path: Vec<(f64, f64)>,
    plans: Vec<(f64, Vec<(f64, f64)>)>,
    nav_cmd: Twist,
    next_mppi: f64,
    gyro: [f64; 3],
    tilt: TiltEstimator,
    joints: Option<JointStates>,
    loc_event: Option<LocalizationEvent>,
    mode: Mode,
    mppi_s: f64,
    mppi_n: usize,
    policies: Option<Policies>,
    /// Whether the last tick ran the recovery actor.
    recovering: bool,
    body_velocity: BodyVelocityEstimator,
    /// The last body-frame velocity from the robot's state estimator ([`NavStack::on_body_velocity`]).
    estimator_velocity: Option<(f64, [f64; 3])>,
}

/// The planar pose (x, y, yaw) of a 3D pose.
pub fn pose2(iso: &Isometry3<f64>) -> Pose2D {
    let (_, _, yaw) = iso.rotation.euler_angles();
    Pose2D::new(iso.translation.x, iso.translation.y, yaw)
}

/// Minimum of `local` (a crop of the prior slice) and a live slice, cell by cell.
fn merge_live(local: &mut DistanceMap2D, live: &DistanceMap2D) {
    for j in 0..local.height {
        for i in 0..local.width {
            let (x, y) = local.cell_center(i, j);
            if live.world_to_cell(x, y).is_some() {
                let d = live.at_world(x, y);
                let c = &mut local.data[j * local.width + i];
                *c = c.min(d);
            }
        }
    }
}

/// The projected gravity (unit, body frame; upright is (0, 0, -1)) of an attitude.
pub fn projected_gravity(rotation: &UnitQuaternion<f64>) -> [f64; 3] {
    let g = rotation.inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
    [g.x, g.y, g.z]
}

/// The paper's clearance `c = h + g_z h*` on estimates: `h` the base's height over the mean
/// contact point of the wheels in contact, from the leg kinematics rotated into the gravity frame
/// of `rotation` (the base's attitude; its yaw does not matter), and which wheels touch
/// (`contact`, else those within `band` of the lowest). Returns (c, wheels in contact).
pub fn estimated_clearance(
    robot: &RobotConfig,
    q: &[f64; NUM_JOINTS],
    rotation: &UnitQuaternion<f64>,
    h_star: f64,
    contact: Option<[bool; 4]>,
    band: f64,
) -> (Option<f64>, usize) {
    let r = robot.wheel.radius;
    let centres = wheel_centres(robot, q);
    // Contact point heights relative to the base, in the gravity-aligned frame.
    let z: [f64; 4] = std::array::from_fn(|i| {
        let c = centres[i];
        (rotation * Vector3::new(c[0], c[1], c[2])).z - r
    });
    let lowest = z.iter().copied().fold(f64::INFINITY, f64::min);
    let touching: [bool; 4] =
        contact.unwrap_or_else(|| std::array::from_fn(|i| z[i] - lowest <= band));
    let n = touching.iter().filter(|&&c| c).count();
    if n == 0 {
        return (None, 0);
    }
    let mean_z = (0..4).filter(|&i| touching[i]).map(|i| z[i]).sum::<f64>() / n as f64;
    let gz = projected_gravity(rotation)[2];
    (Some(-mean_z + gz * h_star), n)
}

impl<'m> NavStack<'m> {
    /// A stack on `prior`, its pose from `source`, for `robot`; `seed` seeds MPPI's sampling.
    pub fn new(
        cfg: StackConfig,
        robot: RobotConfig,
        prior: PriorMap<'m>,
        source: PoseSource,
        seed: u64,
    ) -> Result<Self, StackError> {
        cfg.validate()?;
        if matches!(source, PoseSource::Localizer(_)) && prior.sdf.is_none() {
            return Err(StackError::Source(
                "the stack's localizer needs the prior map's distance field",
            ));
        }
        let mut mcfg = cfg.mppi.clone();
        if !cfg.omnidirectional {
            mcfg.vy_max = 1e-3;
            mcfg.vy_std = 1e-3;
        }
        let mppi = Mppi::try_new(mcfg, seed).map_err(StackError::Config)?;
        let shim = (!cfg.omnidirectional).then(|| RotationShim::new(cfg.rotation_shim));
        let live = match (cfg.live_map, prior.live_map) {
            (true, Some(mc)) => Some(VoxelMap::new(MapConfig {
                tsdf: TsdfConfig {
                    free_space_carving: 2.0,
                    ..mc.tsdf
                },
                ..mc
            })),
            _ => None,
        };
        let sup = Supervisor::new(cfg.supervisor.clone());
        let mode = sup.mode();
        let tilt_gain = cfg.tilt_gain;
        Ok(Self {
            local: DistanceMap2D::new([0.0, 0.0], prior.slice.resolution, 0, 0, 0.0),
            global: prior.costmap.clone(),
            cfg,
            robot,
            prior,
            source,
            live,
            live_slice: None,
            mppi,
            shim,
            sup,
            goal: None,
            path: Vec::new(),
            plans: Vec::new(),
            nav_cmd: Twist::ZERO,
            next_mppi: 0.0,
            gyro: [0.0; 3],
            tilt: TiltEstimator::new(tilt_gain),
            joints: None,
            loc_event: None,
            mode,
            mppi_s: 0.0,
            mppi_n: 0,
            policies: None,
            recovering: false,
            body_velocity: BodyVelocityEstimator::default(),
            estimator_velocity: None,
        })
    }

    /// Hands the stack the policies it runs; from now on each tick's output carries their joint
    /// targets. A recovery actor's success test (epsilon, rate gate) becomes the stack's
    /// RECOVER exit test, so RECOVER ends on the test the policy was trained on.
    pub fn set_policies(&mut self, policies: Policies) {
        if let Some(r) = &policies.recovery {
            let s = r.spec();
            self.cfg.recovery_check.epsilon = s.epsilon;
            if s.success_max_ang_vel > 0.0 {
                self.cfg.recovery_check.max_ang_vel = s.success_max_ang_vel;
            }
        }
        self.policies = Some(policies);
    }

    /// A body-frame base velocity (m/s) from the robot's proprioceptive state estimator (a
    /// leg-kinematic / inertial filter such as a legged robot's driver runs), at time `t`. While
    /// such estimates arrive (the last within 0.1 s of the tick) the policies observe them as their
    /// base linear velocity; without them the stack's own estimates stand in.
    pub fn on_body_velocity(&mut self, t: f64, v_b: [f64; 3]) {
        if v_b.iter().all(|x| x.is_finite()) {
            self.estimator_velocity = Some((t, v_b));
        }
    }

    /// The pose source's base velocity in the estimated body frame.
    fn source_body_velocity(&self) -> Vector3<f64> {
        match &self.source {
            PoseSource::Localizer(loc) => loc.pose().rotation.inverse() * loc.velocity(),
            PoseSource::External { velocity, .. } => Vector3::new(velocity.vx, velocity.vy, 0.0),
        }
    }

    /// The proprioception the policies observe, from the stack's own estimates: the gyro's last
    /// sample, the tilt filter's projected gravity, the joint states, and the base velocity (the
    /// robot's state estimator's when it sends one, [`NavStack::on_body_velocity`]; else the pose
    /// source's while it tracks and, through a fall, when the localizer holds its position, the
    /// IMU-integrated [`BodyVelocityEstimator`]). `None` before the first joint states.
    pub fn proprio(&self, default_q: &[f64; NUM_JOINTS]) -> Option<Proprio> {
        let js = self.joints.as_ref()?;
        let from_estimator = self
            .estimator_velocity
            .filter(|(t, _)| (js.stamp - t).abs() <= 0.1)
            .map(|(_, v)| v);
        let v = if let Some(v) = from_estimator {
            v
        } else if self.mode == Mode::Recover {
            self.body_velocity.velocity()
        } else {
            let b = self.source_body_velocity();
            [b.x, b.y, b.z]
        };
        Some(Proprio::new(
            v,
            self.gyro,
            self.tilt.projected_gravity(),
            &js.position,
            &js.velocity,
            default_q,
        ))
    }

    /// The policies' joint targets for this tick's command.
    fn policy_targets(&mut self, policy: PolicyCommand) -> Option<JointTargets> {
        if self.mode != Mode::Recover {
            let v = self.source_body_velocity();
            self.body_velocity.set(v);
        }
        let mut pol = self.policies.take()?;
        let dq = pol.default_joint_pos();
        let out = self.proprio(&dq).and_then(|p| match policy {
            PolicyCommand::Locomotion(tw) => {
                if self.recovering {
                    pol.reset_tracker();
                }
                self.recovering = false;
                Some(pol.track(&p, [tw.vx, tw.vy, tw.wz]))
            }
            PolicyCommand::Recovery => {
                if !self.recovering {
                    pol.reset_recovery();
                }
                self.recovering = true;
                pol.recover(&p)
            }
        });
        self.policies = Some(pol);
        out
    }

    /// A stack whose pose comes from outside ([`NavStack::on_pose`]), starting at `pose`.
    pub fn with_external_pose(
        cfg: StackConfig,
        robot: RobotConfig,
        prior: PriorMap<'m>,
        pose: Isometry3<f64>,
        seed: u64,
    ) -> Result<Self, StackError> {
        let source = PoseSource::External {
            pose,
            velocity: Twist::ZERO,
            tracking: true,
        };
        Self::new(cfg, robot, prior, source, seed)
    }

    /// A stack with its own localizer started at `initial_pose`.
    pub fn with_localizer(
        cfg: StackConfig,
        robot: RobotConfig,
        prior: PriorMap<'m>,
        initial_pose: Isometry3<f64>,
        seed: u64,
    ) -> Result<Self, StackError> {
        let loc = Localizer::new(cfg.localizer, initial_pose)?;
        Self::new(
            cfg,
            robot,
            prior,
            PoseSource::Localizer(Box::new(loc)),
            seed,
        )
    }

    /// The settings.
    pub fn config(&self) -> &StackConfig {
        &self.cfg
    }

    /// Sets the goal and plans to it from the current estimate at time `t` (s).
    pub fn set_goal(&mut self, t: f64, goal: Pose2D) -> Result<(), StackError> {
        let est = pose2(&self.pose());
        self.update_global_costmap();
        let p = plan(
            &self.global,
            (est.x, est.y),
            (goal.x, goal.y),
            &self.cfg.planner,
        )?;
        self.goal = Some(goal);
        self.sup.reset_progress();
        self.plans.push((t, p.clone()));
        self.path = p;
        Ok(())
    }

    /// One IMU sample (body-frame gyro and specific force).
    pub fn on_imu(&mut self, s: &ImuSample) {
        self.gyro = s.gyro;
        self.tilt.update(s);
        self.body_velocity.update(s, self.tilt.projected_gravity());
        if let PoseSource::Localizer(loc) = &mut self.source {
            loc.on_imu(s);
        }
    }

    /// The joint states: leg-wheel odometry for the localizer (unless recovering from a fall),
    /// and the leg kinematics for the recovery's success test.
    pub fn on_joint_states(&mut self, js: &JointStates) {
        self.joints = Some(*js);
        let o = self.cfg.odometry;
        if !o.enabled || self.mode == Mode::Recover {
            return;
        }
        let g = self.tilt.projected_gravity();
        let PoseSource::Localizer(loc) = &mut self.source else {
            return;
        };
        let r = self.robot.wheel.radius * o.rolling_radius_scale;
        let contact = js.wheel_contact.unwrap_or([true; 4]);
        if let Some(odo) = leg_wheel_odometry_with_radius(
            &self.robot,
            r,
            &js.position,
            &js.velocity,
            self.gyro,
            g,
            contact,
        ) {
            loc.on_odometry(&OdometrySample {
                stamp: js.stamp,
                velocity: odo.velocity,
                std: odo.velocity_std(o.std_floor, o.spread_gain),
            });
        }
    }

    /// A pose from outside (an [`PoseSource::External`] stack): map-frame pose, body-frame
    /// velocity, and whether the source tracks (a return to tracking is a relocalisation).
    pub fn on_pose(
        &mut self,
        pose: Isometry3<f64>,
        velocity: Twist,
        tracking: bool,
    ) -> Result<(), StackError> {
        match &mut self.source {
            PoseSource::External {
                pose: p,
                velocity: v,
                tracking: k,
            } => {
                if tracking && !*k {
                    self.loc_event = Some(LocalizationEvent::Relocalized);
                }
                *p = pose;
                *v = velocity;
                *k = tracking;
                Ok(())
            }
            PoseSource::Localizer(_) => Err(StackError::Source(
                "on_pose on a stack that localizes itself",
            )),
        }
    }

    /// One depth frame (intrinsics in the image; the extrinsic is the localizer's camera mount):
    /// localization against the prior map, and the live map.
    pub fn on_depth(&mut self, img: &DepthImage) -> Result<DepthOutcome, StackError> {
        let (PoseSource::Localizer(loc), Some(sdf)) = (&mut self.source, self.prior.sdf) else {
            return Err(StackError::Source(
                "a depth frame for a stack whose pose comes from outside",
            ));
        };
        let u = loc.on_depth(img, sdf);
        if u.event.is_some() {
            self.loc_event = u.event;
        }
        let upright = self.tilt.projected_gravity()[2] < -0.9;
        let mut integrated = false;
        if let Some(live) = self.live.as_mut() {
            let pos_std = (0..3)
                .map(|i| u.covariance[(i, i)])
                .fold(0.0f64, f64::max)
                .sqrt();
            if upright
                && u.status != LocStatus::Lost
                && pos_std < self.cfg.live_map_max_position_std
                && self.mode != Mode::Recover
            {
                let world_cam = u.pose * self.cfg.localizer.camera.body_cam();
                live.integrate(img, &world_cam);
                let p = u.pose.translation.vector;
                let half = self.cfg.local_map_size / 2.0 + live.config().inflation.inflation_radius;
                self.live_slice = Some(
                    slice_2d(
                        &live.tsdf,
                        &live.config().slice,
                        Some([p.x - half, p.y - half, p.x + half, p.y + half]),
                    )
                    .distance,
                );
                integrated = true;
            }
        }
        Ok(DepthOutcome {
            update: u,
            integrated,
        })
    }

    /// The current pose estimate (map frame).
    pub fn pose(&self) -> Isometry3<f64> {
        match &self.source {
            PoseSource::Localizer(loc) => loc.pose(),
            PoseSource::External { pose, .. } => *pose,
        }
    }

    /// The estimated body-frame velocity (vx, vy from the estimate, wz from the gyro or the
    /// external source).
    pub fn velocity(&self) -> Twist {
        match &self.source {
            PoseSource::Localizer(loc) => {
                let est = pose2(&loc.pose());
                let vw = loc.velocity();
                let (s, c) = est.yaw.sin_cos();
                Twist::new(c * vw.x + s * vw.y, -s * vw.x + c * vw.y, self.gyro[2])
            }
            PoseSource::External { velocity, .. } => *velocity,
        }
    }

    fn recovery_check(&self) -> (bool, Option<f64>) {
        let rotation = &self.tilt.rotation();
        let rc = &self.cfg.recovery_check;
        let Some(js) = &self.joints else {
            return (false, None);
        };
        let h_star = self.robot.nominal_base_height();
        let (c, n) = estimated_clearance(
            &self.robot,
            &js.position,
            rotation,
            h_star,
            js.wheel_contact,
            rc.contact_band_m,
        );
        let gz = projected_gravity(rotation)[2];
        let rate = self.gyro.iter().map(|x| x * x).sum::<f64>().sqrt();
        let ok = c.is_some_and(|c| c.abs() < rc.epsilon)
            && n == 4
            && gz <= -1.0 + rc.epsilon / 2.0
            && (rc.max_ang_vel <= 0.0 || rate < rc.max_ang_vel);
        (ok, c)
    }

    /// One 50 Hz tick at time `t` (s): MPPI (every `model_dt` while navigating), the supervisor,
    /// the localizer's fall / upright / standing cues, replans and costmap clears.
    pub fn tick(&mut self, t: f64) -> StackOutput {
        let est_iso = self.pose();
        let est = pose2(&est_iso);
        let vel = self.velocity();
        let goal = self.goal.unwrap_or(est);
        let loc_status = match &self.source {
            PoseSource::Localizer(loc) => match (loc.status(), self.loc_event.take()) {
                (LocStatus::Lost, _) => LocalizationStatus::Lost,
                (_, Some(LocalizationEvent::Relocalized)) => LocalizationStatus::Relocalized,
                _ => LocalizationStatus::Ok,
            },
            PoseSource::External { tracking, .. } => match (*tracking, self.loc_event.take()) {
                (false, _) => LocalizationStatus::Lost,
                (true, Some(LocalizationEvent::Relocalized)) => LocalizationStatus::Relocalized,
                _ => LocalizationStatus::Ok,
            },
        };
        let mut diag = Diagnostics {
            gravity_b: self.tilt.projected_gravity(),
            ..Diagnostics::default()
        };
        if self.mode == Mode::Navigate && self.goal.is_some() && t + 1e-9 >= self.next_mppi {
            crop_into(
                self.prior.slice,
                est.x,
                est.y,
                self.cfg.local_map_size,
                &mut self.local,
            );
            if let Some(ls) = &self.live_slice {
                merge_live(&mut self.local, ls);
            }
            let t0 = std::time::Instant::now();
            self.nav_cmd = self
                .mppi
                .compute(&est, &vel, &self.path, &goal, &self.local);
            if let Some(shim) = self.shim.as_mut() {
                self.nav_cmd = shim.filter(&est, &self.path, &goal, self.nav_cmd);
            }
            let s = t0.elapsed().as_secs_f64();
            self.mppi_s += s;
            self.mppi_n += 1;
            diag.mppi_ms = s * 1e3;
            diag.mppi_ran = true;
            self.next_mppi += f64::from(self.mppi.config().model_dt);
        } else if self.mode != Mode::Navigate {
            self.next_mppi = t;
        }
        let in_recover = self.mode == Mode::Recover;
        if in_recover {
            let (ok, c) = self.recovery_check();
            diag.recovery_success = ok;
            diag.clearance_m = c;
        }
        let nav_command = if self.goal.is_some() {
            self.nav_cmd
        } else {
            Twist::ZERO
        };
        let out = self.sup.tick(&SupervisorInput {
            time_s: t,
            gravity_b: diag.gravity_b,
            trunk_contact: false,
            recovery_success: diag.recovery_success,
            localization: loc_status,
            // Without a goal the robot stands by: nothing to reach, no progress to make.
            distance_to_goal: if self.goal.is_some() {
                est.distance(&goal)
            } else {
                f64::INFINITY
            },
            velocity: vel,
            nav_command,
            position: [est.x, est.y],
        });
        if self.goal.is_none() {
            self.sup.reset_progress();
        }
        let stood_up = in_recover && out.mode != Mode::Recover && diag.recovery_success;
        if let PoseSource::Localizer(loc) = &mut self.source {
            // The localizer follows the supervisor: vision gated and the position held from the
            // fall on; relocalisation from the pre-fall position once the robot stands.
            if out.mode == Mode::Recover && !loc.is_fallen() {
                loc.on_fall(t);
            }
            if stood_up {
                loc.on_upright(t);
            }
            if out.mode == Mode::Relocalize
                && self.cfg.standing_after_loss_s >= 0.0
                && t - self.sup.mode_since() >= self.cfg.standing_after_loss_s
            {
                loc.on_standing(t);
            }
        }
        if out.reset_controller {
            self.mppi.reset();
            if let Some(shim) = self.shim.as_mut() {
                shim.reset();
            }
        }
        if out.clear_costmaps {
            if let Some(live) = self.live.as_mut() {
                *live = VoxelMap::new(*live.config());
            }
            self.live_slice = None;
            self.global.data.copy_from_slice(&self.prior.costmap.data);
        }
        let mut replanned = false;
        if out.replan && self.goal.is_some() {
            self.update_global_costmap();
            match plan(
                &self.global,
                (est.x, est.y),
                (goal.x, goal.y),
                &self.cfg.planner,
            ) {
                Ok(p) => {
                    self.plans.push((t, p.clone()));
                    self.path = p;
                    replanned = true;
                }
                Err(e) => tracing::warn!(t, "replan failed: {e}; keeping the previous path"),
            }
        }
        self.mode = out.mode;
        let cmd_vel = match out.policy {
            PolicyCommand::Locomotion(tw) => tw,
            PolicyCommand::Recovery => Twist::ZERO,
        };
        let joint_targets = self.policy_targets(out.policy);
        StackOutput {
            policy: out.policy,
            cmd_vel,
            mode: out.mode,
            abort_cause: out.abort_cause,
            replanned,
            stood_up,
            estimate: est_iso,
            distance_to_goal: if self.goal.is_some() {
                est.distance(&goal)
            } else {
                f64::INFINITY
            },
            diagnostics: diag,
            joint_targets,
        }
    }

    /// NAV2's layered global costmap, as the planner sees it: the prior's static layer with the
    /// live map's obstacles (everything the live map holds, inflated as the prior was) laid over
    /// it, so a replan goes round an obstacle the prior map lacks instead of through it; every
    /// cell within MPPI's robot radius of an obstacle is inscribed (the footprint the controller
    /// checks is the planner's too).
    fn update_global_costmap(&mut self) {
        use quadwheel_map::costmap::{INSCRIBED, UNKNOWN};
        self.global.data.copy_from_slice(&self.prior.costmap.data);
        let radius = f64::from(self.mppi.config().obstacles.robot_radius);
        // The controller's footprint: a cell closer than MPPI's robot radius to an obstacle is
        // one MPPI counts as a collision, so the planner treats it as inscribed too. (Adding
        // MPPI's collision margin as well closed passages the generator guarantees once the
        // ESDF's discretisation and the live map's noise shaved them.)
        let mark = |g: &mut Costmap2D, x: f64, y: f64, d: f64| {
            if let Some((ci, cj)) = g.world_to_cell(x, y) {
                let c = &mut g.data[cj * g.width + ci];
                if *c != UNKNOWN && d < radius {
                    *c = (*c).max(INSCRIBED);
                }
            }
        };
        let prior = self.prior.slice;
        for j in 0..prior.height {
            for i in 0..prior.width {
                let d = f64::from(prior.data[j * prior.width + i]);
                if d < radius {
                    let (x, y) = prior.cell_center(i, j);
                    mark(&mut self.global, x, y, d);
                }
            }
        }
        let (Some(live), Some(inf)) = (self.live.as_ref(), self.prior.inflation) else {
            return;
        };
        let slice = slice_2d(&live.tsdf, &live.config().slice, None).distance;
        for j in 0..slice.height {
            for i in 0..slice.width {
                let d = slice.data[j * slice.width + i];
                if !(d.is_finite() && f64::from(d) < inf.inflation_radius) {
                    continue;
                }
                let (x, y) = slice.cell_center(i, j);
                if let Some((ci, cj)) = self.global.world_to_cell(x, y) {
                    let c = &mut self.global.data[cj * self.global.width + ci];
                    *c = (*c).max(inf.cost(f64::from(d)));
                }
                mark(&mut self.global, x, y, f64::from(d));
            }
        }
    }

    /// The planner's costmap (the prior's with the live obstacles of the last replan).
    pub fn global_costmap(&self) -> &Costmap2D {
        &self.global
    }

    /// The IMU tilt filter (the supervisor's fall test reads it).
    pub fn tilt(&self) -> &TiltEstimator {
        &self.tilt
    }

    /// The supervisor's mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The current global plan.
    pub fn path(&self) -> &[(f64, f64)] {
        &self.path
    }

    /// Every plan with the time it was made (s).
    pub fn plans(&self) -> &[(f64, Vec<(f64, f64)>)] {
        &self.plans
    }

    /// The supervisor's mode switches.
    pub fn events(&self) -> &[Transition] {
        self.sup.events()
    }

    /// The localizer's counts (zero for an external pose source).
    pub fn localizer_stats(&self) -> LocalizerStats {
        match &self.source {
            PoseSource::Localizer(loc) => loc.stats(),
            PoseSource::External { .. } => LocalizerStats::default(),
        }
    }

    /// The localizer's status (tracking or lost for an external pose source).
    pub fn localizer_status(&self) -> LocStatus {
        match &self.source {
            PoseSource::Localizer(loc) => loc.status(),
            PoseSource::External { tracking: true, .. } => LocStatus::Tracking,
            PoseSource::External { .. } => LocStatus::Lost,
        }
    }

    /// Mean MPPI compute time so far (ms).
    pub fn mean_mppi_ms(&self) -> f64 {
        self.mppi_s * 1e3 / self.mppi_n.max(1) as f64
    }

    /// The localizer's camera extrinsic `T_body_camera` (optical frame).
    pub fn body_cam(&self) -> Isometry3<f64> {
        self.cfg.localizer.camera.body_cam()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imu(t: f64, gyro: [f64; 3], accel: [f64; 3]) -> ImuSample {
        ImuSample {
            stamp: t,
            gyro,
            accel,
        }
    }

    #[test]
    fn tilt_follows_the_gyro_through_a_fall_and_the_accelerometer_after_it() {
        let mut f = TiltEstimator::new(2.0);
        f.update(&imu(0.0, [0.0; 3], [0.0, 0.0, 9.81]));
        assert!((f.projected_gravity()[2] + 1.0).abs() < 1e-9);
        // A quarter turn about x in 0.1 s, the accelerometer saturated by the tumble (ignored
        // past 1 g +-15 %): the gyro alone carries the attitude.
        let dt = 0.005;
        for k in 1..=20 {
            f.update(&imu(
                k as f64 * dt,
                [std::f64::consts::FRAC_PI_2 / 0.1, 0.0, 0.0],
                [0.0, 40.0, 40.0],
            ));
        }
        let g = f.projected_gravity();
        assert!((g[1] + 1.0).abs() < 0.02 && g[2].abs() < 0.05, "{g:?}");
        // Set upright without a rotation the gyro saw (a teleport): the accelerometer pulls the
        // estimate back within about two seconds.
        let mut t = 0.1;
        while t < 2.6 {
            t += dt;
            f.update(&imu(t, [0.0; 3], [0.0, 0.0, 9.81]));
        }
        assert!(
            f.projected_gravity()[2] < -0.99,
            "{:?}",
            f.projected_gravity()
        );
    }

    #[test]
    fn the_default_pose_stands_at_the_nominal_height() {
        let robot = RobotConfig::default();
        let q = robot.default_joint_pos();
        let level = UnitQuaternion::identity();
        let h = robot.nominal_base_height();
        let (c, n) = estimated_clearance(&robot, &q, &level, h, None, 0.05);
        assert_eq!(n, 4);
        let c = c.expect("wheels touch");
        assert!(c.abs() < 0.02, "c = {c}");
        // Lying on its side: the wheels are not under the base, the test fails.
        let side = UnitQuaternion::from_euler_angles(1.4, 0.0, 0.0);
        let (c, _) = estimated_clearance(&robot, &q, &side, h, None, 0.05);
        assert!(c.is_none_or(|c| c.abs() > 0.1), "{c:?}");
    }
}
