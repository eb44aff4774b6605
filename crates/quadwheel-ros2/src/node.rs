//! The onboard stack as a ROS 2 node.
//!
//! Two layers:
//! - [`NodeCore`]: the node's logic without DDS: messages in (converted by [`crate::convert`]),
//!   the stack's clock, when to build the stack and tick it, what to publish ([`Outgoing`]).
//!   Unit-tested with a synthetic prior map.
//! - [`run_node`]: one thread that owns a ros2-client `Node`, its subscriptions and publishers,
//!   and a `mio` poll loop: it drains the subscriptions, feeds the core, ticks it at `tick_hz`
//!   and publishes its outputs, until the [`StopFlag`] is set.
//!
//! Topics (names remappable in the parameters):
//!
//! | topic | type | QoS |
//! |---|---|---|
//! | in `/camera/depth/image_rect_raw` | `sensor_msgs/Image` 16UC1 (mm) or 32FC1 (m) | best effort, keep last `queues.depth` |
//! | in `/camera/depth/camera_info` | `sensor_msgs/CameraInfo` | best effort, keep last 1 |
//! | in `/imu/data` | `sensor_msgs/Imu` | best effort, keep last `queues.imu` |
//! | in `/joint_states` | `sensor_msgs/JointState` (the 16 joints by name) | best effort, keep last `queues.joint_states` |
//! | in `/goal_pose` | `geometry_msgs/PoseStamped` (map frame) | reliable, keep last 1 |
//! | in `/clock` (`use_sim_time`) | `rosgraph_msgs/Clock` | best effort, keep last 1 |
//! | out `/cmd_vel` | `geometry_msgs/Twist` | reliable, keep last 1, each tick |
//! | out `/odom` | `nav_msgs/Odometry` | reliable, keep last 10, each tick |
//! | out `/tf` | `tf2_msgs/TFMessage` (map -> odom -> base_link) | reliable, keep last 100, each tick |
//! | out `/map` | `nav_msgs/OccupancyGrid` | reliable, transient local, keep last 1 |
//! | out `/plan` | `nav_msgs/Path` | reliable, transient local, keep last 1, on each plan |
//! | out `/quadwheel/mode` | `std_msgs/String` | reliable, transient local, keep last 1 |
//!
//! A best-effort subscription matches both best-effort and reliable publishers (a RealSense driver,
//! rclpy's default); a reliable one (`/goal_pose`) needs a reliable publisher (RViz, rclpy's
//! default).
//!
//! Time: the node keeps ROS time in nanoseconds (the system clock, or `/clock` with
//! `use_sim_time`) and runs the stack on seconds since its first time (the stack's schedules start
//! at 0). A sensor message's header stamp is taken on that clock; a zero stamp means "now".
//!
//! Start-up: the stack is built at the first IMU sample (roll and pitch from its specific force,
//! x, y, yaw from `initial_pose`); before that, depth frames and joint states are dropped and a
//! goal is held. Depth frames wait for the first camera info.
//!
//! The policies: given [`Policies`] ([`NodeCore::with_policies`], [`run_node_with`]), the stack
//! runs them each tick on its own estimates (gyro, tilt filter, joint states, velocity estimate)
//! and the node publishes their joint targets on `/joint_commands` (`sensor_msgs/JointState`: leg
//! position targets, wheel velocity targets, NaN where a joint's field is not commanded) at the
//! tick rate, for the robot's joint controllers (PD on the legs, velocity loops on the wheels).
//! Without policies the node publishes `/cmd_vel` and the mode only, for a robot that runs its
//! own (`RECOVER`: the recovery policy, else locomotion tracking `/cmd_vel`).

use std::collections::{BTreeMap, VecDeque};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};
use quadwheel_loc::eskf::gravity_aligned_rotation;
use quadwheel_map::{CameraIntrinsics, Costmap2D, DistanceMap2D, MapConfig, VoxelMap};
use quadwheel_nav::{Mode, NavStack, Pose2D, PriorMap, StackError};
use quadwheel_policy::Policies;
use quadwheel_robot::{RobotConfig, JOINT_NAMES};
use serde::Serialize;

use crate::convert::{self, Frames};
use crate::msgs::{
    CameraInfo, Clock, Image, Imu, JointState, OccupancyGrid, Odometry, Path as PathMsg,
    PoseStamped, RosMessage, StringMsg, TfMessage, Time, Twist,
};
use crate::params::NodeParams;

/// Why the node could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The parameters are not valid.
    #[error(transparent)]
    Params(#[from] crate::params::ParamsError),
    /// The robot's parameters could not be loaded.
    #[error("robot config: {0}")]
    Robot(String),
    /// The prior map could not be loaded.
    #[error("prior map {path}: {message}")]
    Map {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
    /// The stack refused its settings.
    #[error(transparent)]
    Stack(#[from] StackError),
    /// ROS 2 / DDS: a context, node, topic, reader or writer could not be made.
    #[error("ROS 2: {0}")]
    Ros(String),
    /// The poll loop failed.
    #[error("poll: {0}")]
    Io(#[from] std::io::Error),
}

fn ros_err(what: &str, e: impl std::fmt::Display) -> NodeError {
    NodeError::Ros(format!("{what}: {e}"))
}

/// Loads a prior map (`quadwheel map build`'s `.qwmap`) with the mapping settings it was built
/// with, and computes its distance field; returns the map and the world name it was built for.
pub fn load_prior_map(path: &Path, config: MapConfig) -> Result<(VoxelMap, String), NodeError> {
    let (mut map, name) = VoxelMap::load(path, config).map_err(|e| NodeError::Map {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    map.update_esdf();
    Ok((map, name))
}

/// A flag that stops [`run_node`] (set it from another thread or a signal handler).
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag not set.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks the node to stop.
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Whether it was asked to stop.
    pub fn is_stopped(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Counts of one input topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct InputCounts {
    /// Messages received.
    pub received: u64,
    /// Refused by the conversion (logged with the field).
    pub refused: u64,
    /// Dropped because the node was not ready (no clock, camera info or stack yet).
    pub dropped: u64,
}

/// What the node did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct NodeReport {
    /// Stack ticks.
    pub ticks: u64,
    /// Depth images.
    pub depth: InputCounts,
    /// Camera infos.
    pub camera_info: InputCounts,
    /// IMU samples.
    pub imu: InputCounts,
    /// Joint states.
    pub joint_states: InputCounts,
    /// Goals (refused includes goals with no plan).
    pub goals: InputCounts,
    /// Clock messages.
    pub clock: InputCounts,
    /// Messages published, per output (`cmd_vel`, `odom`, `tf`, `map`, `plan`, `mode`).
    pub published: BTreeMap<String, u64>,
    /// Publishes that failed (the writer's send window full, or an I/O error).
    pub publish_errors: u64,
    /// Median time from a depth image's arrival to the next `/cmd_vel` (ms).
    pub latency_ms_median: Option<f64>,
    /// 95th percentile of the same (ms).
    pub latency_ms_p95: Option<f64>,
    /// Mean time the stack took on a depth frame (ms).
    pub mean_depth_ms: Option<f64>,
    /// Mean MPPI time per call (ms).
    pub mean_mppi_ms: f64,
    /// The supervisor's mode at the end.
    pub final_mode: Option<String>,
}

impl NodeReport {
    fn count_published(&mut self, topic: &str) {
        *self.published.entry(topic.to_string()).or_insert(0) += 1;
    }

    /// Messages published on `topic` (`cmd_vel`, ...).
    pub fn published_on(&self, topic: &str) -> u64 {
        self.published.get(topic).copied().unwrap_or(0)
    }
}

/// A message the node publishes.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// `/cmd_vel`.
    CmdVel(Twist),
    /// `/odom`.
    Odom(Box<Odometry>),
    /// `/tf`.
    Tf(TfMessage),
    /// `/map`.
    Map(Box<OccupancyGrid>),
    /// `/plan`.
    Plan(PathMsg),
    /// `/quadwheel/mode`.
    Mode(StringMsg),
    /// `/joint_commands`.
    JointCommands(Box<JointState>),
}

impl Outgoing {
    /// The output's short name (`cmd_vel`, `odom`, `tf`, `map`, `plan`, `mode`).
    pub fn topic(&self) -> &'static str {
        match self {
            Outgoing::CmdVel(_) => "cmd_vel",
            Outgoing::Odom(_) => "odom",
            Outgoing::Tf(_) => "tf",
            Outgoing::Map(_) => "map",
            Outgoing::Plan(_) => "plan",
            Outgoing::Mode(_) => "mode",
            Outgoing::JointCommands(_) => "joint_commands",
        }
    }
}

/// Logs the first refusal of a kind and then every 100th.
fn warn_refused(what: &str, n: u64, e: &dyn std::fmt::Display) {
    if n == 1 || n.is_multiple_of(100) {
        tracing::warn!("{what} refused ({n} so far): {e}");
    }
}

/// The prior map's parts the stack borrows: its 2D slice and inflated costmap.
pub struct PriorParts {
    slice: DistanceMap2D,
    costmap: Costmap2D,
}

impl PriorParts {
    /// The slice and costmap of a prior voxel map.
    pub fn of(map: &VoxelMap) -> Self {
        let s = map.slice();
        let costmap = s.costmap(map.inflation());
        Self {
            slice: s.distance,
            costmap,
        }
    }
}

/// The node's logic without DDS; see the module documentation.
pub struct NodeCore<'m> {
    params: NodeParams,
    robot: RobotConfig,
    prior: PriorMap<'m>,
    body_imu: Option<UnitQuaternion<f64>>,
    tick_ns: i64,
    t0_ns: Option<i64>,
    now_ns: Option<i64>,
    next_tick_ns: Option<i64>,
    intrinsics: Option<CameraIntrinsics>,
    stack: Option<NavStack<'m>>,
    pending_goal: Option<Pose2D>,
    last_mode: Option<Mode>,
    last_mode_ns: i64,
    last_map_ns: Option<i64>,
    last_map: Vec<u8>,
    covariance: Option<Matrix6<f64>>,
    depth_arrivals: Vec<Instant>,
    latencies_ms: Vec<f64>,
    depth_s: f64,
    outbox: VecDeque<Outgoing>,
    report: NodeReport,
    policies: Option<Policies>,
}

impl<'m> NodeCore<'m> {
    /// A core on `map` (and its `parts`) with `params` (validated here).
    pub fn new(
        params: &NodeParams,
        map: &'m VoxelMap,
        parts: &'m PriorParts,
    ) -> Result<Self, NodeError> {
        params.validate()?;
        let robot = match &params.robot_config {
            Some(p) => RobotConfig::from_file(p).map_err(|e| NodeError::Robot(e.to_string()))?,
            None => RobotConfig::default(),
        };
        let rpy = params.imu.rpy;
        let body_imu =
            (rpy != [0.0; 3]).then(|| UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]));
        Ok(Self {
            tick_ns: (1e9 / params.tick_hz).round() as i64,
            params: params.clone(),
            robot,
            prior: PriorMap::of_voxel_map(map, &parts.slice, &parts.costmap),
            body_imu,
            t0_ns: None,
            now_ns: None,
            next_tick_ns: None,
            intrinsics: None,
            stack: None,
            pending_goal: None,
            last_mode: None,
            last_mode_ns: 0,
            last_map_ns: None,
            last_map: Vec::new(),
            covariance: None,
            depth_arrivals: Vec::new(),
            latencies_ms: Vec::new(),
            depth_s: 0.0,
            outbox: VecDeque::new(),
            report: NodeReport::default(),
            policies: None,
        })
    }

    /// The same core running `policies` inside the stack and publishing `/joint_commands`.
    pub fn with_policies(mut self, policies: Policies) -> Self {
        self.policies = Some(policies);
        self
    }

    fn frames(&self) -> Frames<'_> {
        Frames {
            map: &self.params.frames.map,
            odom: &self.params.frames.odom,
            base_link: &self.params.frames.base_link,
        }
    }

    /// Sets ROS time (ns): the system clock's, or the latest `/clock`. The first time set is the
    /// stack's zero. Time going backwards (a simulator restart) is ignored with a warning.
    pub fn set_now(&mut self, ns: i64) {
        if let Some(now) = self.now_ns {
            if ns < now {
                if now - ns > 1_000_000_000 {
                    tracing::warn!(now, ns, "time went backwards by over 1 s; ignored");
                }
                return;
            }
        }
        self.now_ns = Some(ns);
        if self.t0_ns.is_none() {
            self.t0_ns = Some(ns);
            // Publish the prior costmap as soon as there is a time to stamp it with.
            self.publish_map_if_due(true);
        }
    }

    /// ROS time now (ns), once known.
    pub fn now_ns(&self) -> Option<i64> {
        self.now_ns
    }

    /// `/clock`.
    pub fn on_clock(&mut self, c: &Clock) {
        self.report.clock.received += 1;
        self.set_now(c.clock.as_nanos());
    }

    /// The stack's time (s) of a stamp; a zero stamp is now. `None` before the first time.
    fn stack_time(&self, stamp: &Time) -> Option<f64> {
        let t0 = self.t0_ns?;
        let ns = if *stamp == Time::default() {
            self.now_ns?
        } else {
            stamp.as_nanos()
        };
        Some((ns - t0) as f64 * 1e-9)
    }

    fn now_s(&self) -> Option<f64> {
        Some((self.now_ns? - self.t0_ns?) as f64 * 1e-9)
    }

    /// `/camera/depth/camera_info`.
    pub fn on_camera_info(&mut self, ci: &CameraInfo) {
        self.report.camera_info.received += 1;
        match convert::camera_intrinsics(ci) {
            Ok(k) => {
                if self.intrinsics.is_none() {
                    tracing::info!(
                        width = k.width,
                        height = k.height,
                        fx = k.fx,
                        fy = k.fy,
                        "camera info"
                    );
                }
                self.intrinsics = Some(k);
            }
            Err(e) => {
                self.report.camera_info.refused += 1;
                warn_refused("camera info", self.report.camera_info.refused, &e);
            }
        }
    }

    fn build_stack(&mut self, accel: [f64; 3], t: f64) -> Result<(), NodeError> {
        let ip = self.params.initial_pose;
        let rot = gravity_aligned_rotation(&Vector3::from(accel), ip.yaw)
            .unwrap_or_else(|| UnitQuaternion::from_euler_angles(0.0, 0.0, ip.yaw));
        let z = ip.z.unwrap_or_else(|| self.robot.nominal_base_height());
        let init = Isometry3::from_parts(Translation3::new(ip.x, ip.y, z), rot);
        let stack = NavStack::with_localizer(
            self.params.stack.clone(),
            self.robot.clone(),
            self.prior,
            init,
            self.params.seed,
        )?;
        tracing::info!(x = ip.x, y = ip.y, z, yaw = ip.yaw, t, "stack started");
        let mut stack = stack;
        if let Some(p) = self.policies.clone() {
            stack.set_policies(p);
        }
        self.stack = Some(stack);
        if let Some(g) = self.pending_goal.take() {
            self.apply_goal(g, t);
        }
        Ok(())
    }

    /// `/imu/data`. The first sample builds the stack (an error here is the stack refusing its
    /// settings).
    pub fn on_imu(&mut self, m: &Imu) -> Result<(), NodeError> {
        self.report.imu.received += 1;
        let Some(t) = self.stack_time(&m.header.stamp) else {
            self.report.imu.dropped += 1;
            return Ok(());
        };
        let s = match convert::imu_sample(m, self.body_imu.as_ref(), t) {
            Ok(s) => s,
            Err(e) => {
                self.report.imu.refused += 1;
                warn_refused("IMU sample", self.report.imu.refused, &e);
                return Ok(());
            }
        };
        if self.stack.is_none() {
            self.build_stack(s.accel, t)?;
        }
        if let Some(stack) = self.stack.as_mut() {
            stack.on_imu(&s);
        }
        Ok(())
    }

    /// `/joint_states`.
    pub fn on_joint_states(&mut self, m: &JointState) {
        self.report.joint_states.received += 1;
        let (Some(t), true) = (self.stack_time(&m.header.stamp), self.stack.is_some()) else {
            self.report.joint_states.dropped += 1;
            return;
        };
        match convert::joint_states(m, &JOINT_NAMES, t) {
            Ok(js) => {
                if let Some(stack) = self.stack.as_mut() {
                    stack.on_joint_states(&js);
                }
            }
            Err(e) => {
                self.report.joint_states.refused += 1;
                warn_refused("joint state", self.report.joint_states.refused, &e);
            }
        }
    }

    /// `/camera/depth/image_rect_raw`, arrived at `arrival` (for the latency figure).
    pub fn on_depth(&mut self, m: &Image, arrival: Instant) {
        self.report.depth.received += 1;
        let (Some(t), Some(k), true) = (
            self.stack_time(&m.header.stamp),
            self.intrinsics,
            self.stack.is_some(),
        ) else {
            self.report.depth.dropped += 1;
            return;
        };
        let img = match convert::depth_image(m, &k, t) {
            Ok(i) => i,
            Err(e) => {
                self.report.depth.refused += 1;
                warn_refused("depth image", self.report.depth.refused, &e);
                return;
            }
        };
        let Some(stack) = self.stack.as_mut() else {
            return;
        };
        let t0 = Instant::now();
        match stack.on_depth(&img) {
            Ok(o) => {
                self.covariance = Some(o.update.covariance);
                self.depth_arrivals.push(arrival);
            }
            Err(e) => {
                self.report.depth.refused += 1;
                warn_refused("depth image", self.report.depth.refused, &e);
            }
        }
        self.depth_s += t0.elapsed().as_secs_f64();
    }

    fn apply_goal(&mut self, g: Pose2D, t: f64) {
        let Some(stack) = self.stack.as_mut() else {
            self.pending_goal = Some(g);
            return;
        };
        match stack.set_goal(t, g) {
            Ok(()) => {
                tracing::info!(x = g.x, y = g.y, yaw = g.yaw, "goal set");
                self.push_plan();
            }
            Err(e) => {
                self.report.goals.refused += 1;
                tracing::warn!("goal ({}, {}) refused: {e}", g.x, g.y);
            }
        }
    }

    /// `/goal_pose` (held until the stack starts).
    pub fn on_goal(&mut self, m: &PoseStamped) {
        self.report.goals.received += 1;
        match convert::goal_pose(m, &self.params.frames.map) {
            Ok(g) => {
                let t = self.now_s().unwrap_or(0.0);
                self.apply_goal(g, t);
            }
            Err(e) => {
                self.report.goals.refused += 1;
                warn_refused("goal", self.report.goals.refused, &e);
            }
        }
    }

    fn stamp_now(&self) -> Time {
        Time::from_nanos(self.now_ns.unwrap_or(0))
    }

    fn push_plan(&mut self) {
        if let Some(stack) = &self.stack {
            let p = convert::path_msg(self.stamp_now(), stack.path(), &self.params.frames.map);
            self.outbox.push_back(Outgoing::Plan(p));
        }
    }

    fn publish_map_if_due(&mut self, force: bool) {
        let Some(now) = self.now_ns else {
            return;
        };
        let period = (self.params.map_period_s * 1e9) as i64;
        if !force && self.last_map_ns.is_some_and(|t| now - t < period) {
            return;
        }
        let cm = match &self.stack {
            Some(s) => s.global_costmap(),
            None => self.prior.costmap,
        };
        if !force && cm.data == self.last_map {
            self.last_map_ns = Some(now);
            return;
        }
        let grid = convert::occupancy_grid(cm, self.stamp_now(), &self.params.frames.map);
        self.last_map.clone_from(&cm.data);
        self.last_map_ns = Some(now);
        self.outbox.push_back(Outgoing::Map(Box::new(grid)));
    }

    /// Nanoseconds until the next tick is due (0: due now; `None`: no time yet).
    pub fn ns_until_tick(&self) -> Option<i64> {
        let now = self.now_ns?;
        Some(self.next_tick_ns.map_or(0, |n| (n - now).max(0)))
    }

    /// Ticks the stack if a tick is due at the current time (at most one tick per call: ticks
    /// missed by more than one period are skipped, not caught up). Returns whether it ticked;
    /// the outputs go to the outbox.
    pub fn maybe_tick(&mut self) -> bool {
        let Some(now) = self.now_ns else {
            return false;
        };
        if self.next_tick_ns.is_some_and(|n| now < n) {
            return false;
        }
        let next = match self.next_tick_ns {
            Some(n) if now - n < self.tick_ns => n + self.tick_ns,
            _ => now + self.tick_ns,
        };
        self.next_tick_ns = Some(next);
        self.tick();
        true
    }

    fn tick(&mut self) {
        let Some(t) = self.now_s() else {
            return;
        };
        let stamp = self.stamp_now();
        let now = self.now_ns.unwrap_or(0);
        let Some(stack) = self.stack.as_mut() else {
            return;
        };
        let out = stack.tick(t);
        let velocity = stack.velocity();
        self.report.ticks += 1;
        let cov = self
            .covariance
            .map(|c| convert::pose_covariance(&c, &out.estimate.rotation));
        let frames = self.frames();
        let cmd = convert::twist_msg(&out.cmd_vel);
        let odom = convert::odometry_msg(stamp, &out.estimate, &velocity, cov, &frames);
        let tf = convert::tf_message(stamp, &out.estimate, &convert::identity(), &frames);
        self.outbox.push_back(Outgoing::CmdVel(cmd));
        self.outbox.push_back(Outgoing::Odom(Box::new(odom)));
        self.outbox.push_back(Outgoing::Tf(tf));
        if let Some(jt) = &out.joint_targets {
            self.outbox.push_back(Outgoing::JointCommands(Box::new(
                convert::joint_command_msg(stamp, jt, &JOINT_NAMES),
            )));
        }
        let period = (self.params.mode_period_s * 1e9) as i64;
        if self.last_mode != Some(out.mode) || now - self.last_mode_ns >= period {
            if self.last_mode != Some(out.mode) {
                tracing::info!(t, mode = %out.mode, "mode");
            }
            self.last_mode = Some(out.mode);
            self.last_mode_ns = now;
            self.outbox
                .push_back(Outgoing::Mode(convert::mode_msg(out.mode)));
        }
        if out.replanned {
            self.push_plan();
        }
        self.publish_map_if_due(false);
    }

    /// Takes the next message to publish.
    pub fn pop_outgoing(&mut self) -> Option<Outgoing> {
        self.outbox.pop_front()
    }

    /// Notes that `/cmd_vel` went out at `at` (closes the latency of the depth frames before it).
    pub fn cmd_vel_sent(&mut self, at: Instant) {
        for a in self.depth_arrivals.drain(..) {
            self.latencies_ms
                .push(at.saturating_duration_since(a).as_secs_f64() * 1e3);
        }
    }

    /// Notes a published message (or a failed publish).
    pub fn count_published(&mut self, topic: &str, ok: bool) {
        if ok {
            self.report.count_published(topic);
        } else {
            self.report.publish_errors += 1;
        }
    }

    /// The stack, once started.
    pub fn stack(&self) -> Option<&NavStack<'m>> {
        self.stack.as_ref()
    }

    /// What the node did so far.
    pub fn report(&self) -> NodeReport {
        let mut r = self.report.clone();
        let mut l = self.latencies_ms.clone();
        l.sort_by(f64::total_cmp);
        let q = |p: f64| -> Option<f64> {
            (!l.is_empty()).then(|| l[((l.len() - 1) as f64 * p).round() as usize])
        };
        r.latency_ms_median = q(0.5);
        r.latency_ms_p95 = q(0.95);
        let processed = r.depth.received - r.depth.refused - r.depth.dropped;
        r.mean_depth_ms = (processed > 0).then(|| self.depth_s * 1e3 / processed as f64);
        if let Some(s) = &self.stack {
            r.mean_mppi_ms = s.mean_mppi_ms();
            r.final_mode = Some(s.mode().to_string());
        }
        r
    }
}

// ---------------------------------------------------------------------------------------------
// The DDS side

use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::{
    Context, ContextOptions, Name, Node, NodeName, NodeOptions, Publisher, Subscription,
};

/// Best effort, volatile, keep last `depth`: sensor data.
pub fn sensor_qos(depth: usize) -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth })
}

/// Reliable, keep last `depth`, `durability`; a publish never waits for a full send window
/// (the tick must not block).
pub fn reliable_qos(depth: usize, durability: Durability) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(durability)
        .history(History::KeepLast { depth })
}

/// Makes the topic `name` (absolute) of `M` on `node`.
pub fn topic_of<M: RosMessage>(
    node: &mut Node,
    name: &str,
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic, NodeError> {
    let n = Name::parse(name).map_err(|e| ros_err(&format!("topic name `{name}`"), e))?;
    node.create_topic(&n, M::type_name(), qos)
        .map_err(|e| ros_err(&format!("topic {name}"), e))
}

/// A subscription to `name` of `M` with `qos`.
pub fn subscribe<M: RosMessage>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Subscription<M>, NodeError> {
    let t = topic_of::<M>(node, name, &qos)?;
    node.create_subscription::<M>(&t, Some(qos))
        .map_err(|e| ros_err(&format!("subscription {name}"), e))
}

/// A publisher on `name` of `M` with `qos`.
pub fn advertise<M: RosMessage>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Publisher<M>, NodeError> {
    let t = topic_of::<M>(node, name, &qos)?;
    node.create_publisher::<M>(&t, Some(qos))
        .map_err(|e| ros_err(&format!("publisher {name}"), e))
}

/// A ros2-client context on `domain_id` and a node named by the parameters (rosout on, no
/// parameter services: the node has no spinner). DDS uses only the interfaces of
/// `dds_interfaces` when that is not empty.
pub fn make_node(params: &NodeParams) -> Result<(Context, Node), NodeError> {
    let ctx = if params.dds_interfaces.is_empty() {
        Context::with_options(ContextOptions::new().domain_id(params.domain_id))
            .map_err(|e| ros_err("DDS participant", e))?
    } else {
        let addrs = params
            .dds_interfaces
            .iter()
            .map(|a| a.parse::<std::net::IpAddr>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ros_err("dds_interfaces", e))?;
        let dp = DomainParticipantBuilder::new(params.domain_id)
            .with_only_networks(addrs)
            .build()
            .map_err(|e| ros_err("DDS participant", e))?;
        Context::from_domain_participant(dp).map_err(|e| ros_err("DDS participant", e))?
    };
    let name =
        NodeName::new(&params.namespace, &params.node_name).map_err(|e| ros_err("node name", e))?;
    let node = ctx
        .new_node(name, NodeOptions::new().start_parameter_services(false))
        .map_err(|e| ros_err("node", e))?;
    Ok((ctx, node))
}

struct Publishers {
    cmd_vel: Publisher<Twist>,
    odom: Publisher<Odometry>,
    tf: Publisher<TfMessage>,
    map: Publisher<OccupancyGrid>,
    plan: Publisher<PathMsg>,
    mode: Publisher<StringMsg>,
    joint_commands: Option<Publisher<JointState>>,
}

fn send<M: serde::Serialize>(p: &Publisher<M>, m: M, topic: &str, errors: &mut u64) -> bool {
    match p.publish(m) {
        Ok(()) => true,
        Err(e) => {
            *errors += 1;
            if *errors == 1 || errors.is_multiple_of(100) {
                tracing::warn!("publishing {topic} failed ({errors} so far): {e}");
            }
            false
        }
    }
}

/// Drains a subscription (at most `max` messages), handing each message to `f`.
fn drain<M: RosMessage>(
    sub: &Subscription<M>,
    max: usize,
    what: &str,
    mut f: impl FnMut(M) -> Result<(), NodeError>,
) -> Result<(), NodeError> {
    for _ in 0..max {
        match sub.take() {
            Ok(Some((m, _info))) => f(m)?,
            Ok(None) => break,
            Err(e) => {
                tracing::warn!("reading {what}: {e}");
                break;
            }
        }
    }
    Ok(())
}

fn system_now_ns() -> i64 {
    match std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        Ok(d) => i64::try_from(d.as_nanos()).unwrap_or(i64::MAX),
        Err(_) => 0,
    }
}

/// Runs the node on the prior map `map` until `stop` is set; returns what it did. See the module
/// documentation for the topics, QoS and timing. No policies: `/cmd_vel` and the mode only.
pub fn run_node(
    params: &NodeParams,
    map: &VoxelMap,
    stop: &StopFlag,
) -> Result<NodeReport, NodeError> {
    run_node_with(params, map, None, stop)
}

/// [`run_node`] with the policies the stack runs (`/joint_commands` published).
pub fn run_node_with(
    params: &NodeParams,
    map: &VoxelMap,
    policies: Option<Policies>,
    stop: &StopFlag,
) -> Result<NodeReport, NodeError> {
    let parts = PriorParts::of(map);
    let mut core = NodeCore::new(params, map, &parts)?;
    let runs_policies = policies.is_some();
    if let Some(p) = policies {
        core = core.with_policies(p);
    }
    let (_ctx, mut node) = make_node(params)?;
    let tp = |name: &str| params.topic(name);
    let topics = &params.topics;
    let q = &params.queues;

    let mut depth_sub =
        subscribe::<Image>(&mut node, &tp(&topics.depth_image), sensor_qos(q.depth))?;
    let mut info_sub = subscribe::<CameraInfo>(&mut node, &tp(&topics.camera_info), sensor_qos(1))?;
    let mut imu_sub = subscribe::<Imu>(&mut node, &tp(&topics.imu), sensor_qos(q.imu))?;
    let mut joints_sub = subscribe::<JointState>(
        &mut node,
        &tp(&topics.joint_states),
        sensor_qos(q.joint_states),
    )?;
    let mut goal_sub = subscribe::<PoseStamped>(
        &mut node,
        &tp(&topics.goal_pose),
        reliable_qos(1, Durability::Volatile),
    )?;
    let mut clock_sub = if params.use_sim_time {
        Some(subscribe::<Clock>(
            &mut node,
            &tp(&topics.clock),
            sensor_qos(1),
        )?)
    } else {
        None
    };
    let pubs = Publishers {
        cmd_vel: advertise(
            &mut node,
            &tp(&topics.cmd_vel),
            reliable_qos(1, Durability::Volatile),
        )?,
        odom: advertise(
            &mut node,
            &tp(&topics.odom),
            reliable_qos(10, Durability::Volatile),
        )?,
        tf: advertise(
            &mut node,
            &tp(&topics.tf),
            reliable_qos(100, Durability::Volatile),
        )?,
        map: advertise(
            &mut node,
            &tp(&topics.map),
            reliable_qos(1, Durability::TransientLocal),
        )?,
        plan: advertise(
            &mut node,
            &tp(&topics.plan),
            reliable_qos(1, Durability::TransientLocal),
        )?,
        mode: advertise(
            &mut node,
            &tp(&topics.mode),
            reliable_qos(1, Durability::TransientLocal),
        )?,
        joint_commands: if runs_policies {
            Some(advertise(
                &mut node,
                &tp(&topics.joint_commands),
                reliable_qos(1, Durability::Volatile),
            )?)
        } else {
            None
        },
    };

    let mut poll = Poll::new()?;
    let reg = poll.registry();
    reg.register(&mut depth_sub, Token(0), Interest::READABLE)?;
    reg.register(&mut info_sub, Token(1), Interest::READABLE)?;
    reg.register(&mut imu_sub, Token(2), Interest::READABLE)?;
    reg.register(&mut joints_sub, Token(3), Interest::READABLE)?;
    reg.register(&mut goal_sub, Token(4), Interest::READABLE)?;
    if let Some(c) = clock_sub.as_mut() {
        reg.register(c, Token(5), Interest::READABLE)?;
    }
    let mut events = Events::with_capacity(64);
    tracing::info!(
        node = %params.node_name,
        use_sim_time = params.use_sim_time,
        tick_hz = params.tick_hz,
        joint_commands = runs_policies,
        "ROS 2 node up"
    );

    let mut errors = 0u64;
    while !stop.is_stopped() {
        // Wake for a message, the next tick, or at least every 50 ms to see the stop flag.
        let wait_ns = match (params.use_sim_time, core.ns_until_tick()) {
            (false, Some(ns)) => ns.clamp(0, 50_000_000),
            _ => 50_000_000,
        };
        poll.poll(&mut events, Some(Duration::from_nanos(wait_ns as u64)))?;
        if let Some(c) = clock_sub.as_ref() {
            drain(c, 1000, "clock", |m| {
                core.on_clock(&m);
                Ok(())
            })?;
        } else {
            core.set_now(system_now_ns());
        }
        drain(&info_sub, 100, "camera info", |m| {
            core.on_camera_info(&m);
            Ok(())
        })?;
        drain(&imu_sub, 10_000, "IMU", |m| core.on_imu(&m))?;
        drain(&joints_sub, 10_000, "joint states", |m| {
            core.on_joint_states(&m);
            Ok(())
        })?;
        drain(&depth_sub, 100, "depth", |m| {
            core.on_depth(&m, Instant::now());
            Ok(())
        })?;
        drain(&goal_sub, 100, "goal", |m| {
            core.on_goal(&m);
            Ok(())
        })?;
        if !params.use_sim_time {
            core.set_now(system_now_ns());
        }
        core.maybe_tick();
        while let Some(o) = core.pop_outgoing() {
            let topic = o.topic();
            let ok = match o {
                Outgoing::CmdVel(m) => {
                    let ok = send(&pubs.cmd_vel, m, topic, &mut errors);
                    core.cmd_vel_sent(Instant::now());
                    ok
                }
                Outgoing::Odom(m) => send(&pubs.odom, *m, topic, &mut errors),
                Outgoing::Tf(m) => send(&pubs.tf, m, topic, &mut errors),
                Outgoing::Map(m) => send(&pubs.map, *m, topic, &mut errors),
                Outgoing::Plan(m) => send(&pubs.plan, m, topic, &mut errors),
                Outgoing::Mode(m) => send(&pubs.mode, m, topic, &mut errors),
                Outgoing::JointCommands(m) => match &pubs.joint_commands {
                    Some(p) => send(p, *m, topic, &mut errors),
                    None => false,
                },
            };
            core.count_published(topic, ok);
        }
    }
    let report = core.report();
    tracing::info!(?report, "ROS 2 node stopped");
    Ok(report)
}
