//! A kinematic harness: a point robot with the omni model integrating MPPI's commands on a
//! synthetic indoor scene, with the planner replanning at 1 Hz and MPPI reading a local ESDF
//! slice around the robot. No physics: it tests the planner + controller loop.

use quadwheel_map::DistanceMap2D;
use serde::{Deserialize, Serialize};

use crate::mppi::MppiConfig;
use crate::planner::PlannerConfig;
use crate::scene::{inflate, IndoorScene};
use crate::types::{Pose2D, Twist};

/// A point robot with the omnidirectional model and acceleration limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OmniRobot {
    pub pose: Pose2D,
    /// Body velocity.
    pub vel: Twist,
    /// Linear acceleration limit, m/s^2.
    pub accel: f64,
    /// Angular acceleration limit, rad/s^2.
    pub ang_accel: f64,
}

impl OmniRobot {
    /// A robot at rest at `pose`, with MPPI's default acceleration limits.
    pub fn new(pose: Pose2D) -> Self {
        Self {
            pose,
            vel: Twist::ZERO,
            accel: 3.0,
            ang_accel: 3.5,
        }
    }

    /// Tracks `cmd` within the acceleration limits for `dt`, then integrates the pose.
    pub fn step(&mut self, cmd: &Twist, dt: f64) {
        let lim = |v: f64, c: f64, a: f64| v + (c - v).clamp(-a * dt, a * dt);
        self.vel = Twist::new(
            lim(self.vel.vx, cmd.vx, self.accel),
            lim(self.vel.vy, cmd.vy, self.accel),
            lim(self.vel.wz, cmd.wz, self.ang_accel),
        );
        let (s, c) = self.pose.yaw.sin_cos();
        self.pose.x += (self.vel.vx * c - self.vel.vy * s) * dt;
        self.pose.y += (self.vel.vx * s + self.vel.vy * c) * dt;
        self.pose.yaw = crate::types::angle_diff(self.pose.yaw + self.vel.wz * dt, 0.0);
    }
}

/// Closed-loop episode parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Control period (MPPI's model_dt).
    pub control_dt: f64,
    pub time_limit_s: f64,
    pub replan_hz: f64,
    /// Side of the square local ESDF slice, m.
    pub local_map_size: f64,
    pub resolution: f64,
    pub goal_tolerance: f64,
    /// The robot's radius for the collision check (m).
    pub robot_radius: f64,
    pub inflation_radius: f64,
    pub cost_scaling_factor: f64,
    pub seed: u64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            control_dt: 0.05,
            time_limit_s: 60.0,
            replan_hz: 1.0,
            local_map_size: 5.0,
            resolution: 0.05,
            goal_tolerance: 0.3,
            robot_radius: 0.3,
            inflation_radius: 0.8,
            cost_scaling_factor: 3.0,
            seed: 0,
        }
    }
}

/// What happened in an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub reached: bool,
    /// The robot's centre came within `robot_radius` of a box.
    pub collided: bool,
    pub time_s: f64,
    /// Smallest distance from the robot's centre to a box.
    pub min_clearance: f64,
    pub final_distance: f64,
    /// Robot poses, one per control step.
    pub trajectory: Vec<Pose2D>,
    pub mean_compute_ms: f64,
    pub replans: usize,
}

/// Copies a `size` m square window of `dm` centred on (x, y) into `out` (cells outside `dm` are 0).
pub fn crop_into(dm: &DistanceMap2D, x: f64, y: f64, size: f64, out: &mut DistanceMap2D) {
    let n = (size / dm.resolution).round().max(1.0) as usize;
    // Align the window to dm's cells.
    let cx0 = ((x - dm.origin[0]) / dm.resolution).floor() as i64 - (n / 2) as i64;
    let cy0 = ((y - dm.origin[1]) / dm.resolution).floor() as i64 - (n / 2) as i64;
    out.origin = [
        dm.origin[0] + cx0 as f64 * dm.resolution,
        dm.origin[1] + cy0 as f64 * dm.resolution,
    ];
    out.resolution = dm.resolution;
    out.width = n;
    out.height = n;
    out.data.clear();
    out.data.resize(n * n, 0.0);
    for j in 0..n {
        let sy = cy0 + j as i64;
        if sy < 0 || sy >= dm.height as i64 {
            continue;
        }
        for i in 0..n {
            let sx = cx0 + i as i64;
            if sx < 0 || sx >= dm.width as i64 {
                continue;
            }
            out.data[j * n + i] = dm.data[sy as usize * dm.width + sx as usize];
        }
    }
}

/// Runs the onboard stack (planner replanning at `replan_hz`, MPPI every `control_dt`, the
/// supervisor) on the omni point robot from the scene's start to its goal: [`run_supervised_episode`]
/// without a fall. Fails only if the first plan fails; a later failed replan keeps the previous
/// path.
pub fn run_episode(
    scene: &IndoorScene,
    planner_cfg: &PlannerConfig,
    mppi_cfg: &MppiConfig,
    ep: &EpisodeConfig,
) -> Result<EpisodeResult, crate::stack::StackError> {
    let sup = crate::supervisor::SupervisorConfig {
        goal_tolerance: ep.goal_tolerance,
        ..Default::default()
    };
    Ok(run_supervised_episode(scene, planner_cfg, mppi_cfg, &sup, ep, None)?.episode)
}

/// A scripted fall for [`run_supervised_episode`]: at `time_s` the robot is knocked over, its
/// pose displaced by `displacement` (dx, dy, dyaw); the recovery policy needs `recovery_s` to pass
/// the success test, and localization is lost for `lost_s` after it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Push {
    pub time_s: f64,
    pub displacement: [f64; 3],
    pub recovery_s: f64,
    pub lost_s: f64,
}

/// What a supervised episode did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SupervisedResult {
    pub episode: EpisodeResult,
    /// The supervisor's mode switches.
    pub events: Vec<crate::supervisor::Transition>,
    pub final_mode: crate::supervisor::Mode,
}

/// Like [`run_episode`], with the whole onboard stack in the loop ([`crate::stack::NavStack`]
/// with an external pose: the point robot's), ticked at 50 Hz (MPPI at 20 Hz, its command held
/// between cycles), and an optional scripted fall. The stack sees the fall as a robot's sensors
/// would: IMU samples at 200 Hz of the body rolling onto its side (and back up when the scripted
/// recovery ends), joint states in the default pose with four wheels down, and the pose source
/// reporting lost for `lost_s` after the recovery.
pub fn run_supervised_episode(
    scene: &IndoorScene,
    planner_cfg: &PlannerConfig,
    mppi_cfg: &MppiConfig,
    sup_cfg: &crate::supervisor::SupervisorConfig,
    ep: &EpisodeConfig,
    push: Option<Push>,
) -> Result<SupervisedResult, crate::stack::StackError> {
    use crate::stack::{JointStates, NavStack, PriorMap, StackConfig};
    use crate::supervisor::{Mode, PolicyCommand};
    use quadwheel_map::ImuSample;
    let tick_dt = 0.02;
    let imu_per_tick = 4usize;
    let global_esdf = scene.distance_map(ep.resolution);
    let costmap = inflate(
        &global_esdf,
        ep.robot_radius,
        ep.inflation_radius,
        ep.cost_scaling_factor,
    );
    let robot_cfg = quadwheel_robot::RobotConfig::default();
    let q = robot_cfg.default_joint_pos();
    let mut robot = OmniRobot::new(scene.start);
    robot.accel = f64::from(mppi_cfg.ax_max);
    robot.ang_accel = f64::from(mppi_cfg.az_max);
    let goal = scene.goal;
    let prior = PriorMap {
        sdf: None,
        live_map: None,
        slice: &global_esdf,
        costmap: &costmap,
        inflation: None,
    };
    let cfg = StackConfig {
        planner: planner_cfg.clone(),
        mppi: MppiConfig {
            model_dt: ep.control_dt as f32,
            ..mppi_cfg.clone()
        },
        supervisor: crate::supervisor::SupervisorConfig {
            replan_hz: ep.replan_hz,
            ..sup_cfg.clone()
        },
        local_map_size: ep.local_map_size,
        live_map: false,
        ..StackConfig::default()
    };
    let mut stack = NavStack::with_external_pose(cfg, robot_cfg, prior, iso(&robot.pose), ep.seed)?;
    stack.set_goal(0.0, goal)?;
    let ticks = (ep.time_limit_s / tick_dt).ceil() as usize;
    let mut traj = vec![robot.pose];
    let mut min_clear = scene.distance(robot.pose.x, robot.pose.y);
    let mut fallen_at: Option<f64> = None;
    let mut recovered_at: Option<f64> = None;
    // The body's roll (rad): 0 upright, FALLEN_ROLL lying on its side.
    const FALLEN_ROLL: f64 = 1.35;
    const ROLL_RATE: f64 = 34.0;
    const STAND_UP_S: f64 = 0.06;
    let mut roll = 0.0f64;
    let mut time = 0.0;
    for tick in 0..ticks {
        time = tick as f64 * tick_dt;
        // The scripted fall.
        if let Some(p) = push {
            if fallen_at.is_none() && time >= p.time_s {
                fallen_at = Some(time);
                robot.pose.x += p.displacement[0];
                robot.pose.y += p.displacement[1];
                robot.pose.yaw = crate::types::angle_diff(robot.pose.yaw + p.displacement[2], 0.0);
                robot.vel = Twist::ZERO;
            }
        }
        let down = match (push, fallen_at) {
            (Some(p), Some(t0)) => time < t0 + p.recovery_s,
            _ => false,
        };
        if !down && fallen_at.is_some() && recovered_at.is_none() {
            recovered_at = Some(time);
        }
        let lost = match (push, recovered_at) {
            (Some(p), Some(t1)) => time < t1 + p.lost_s,
            _ => down,
        };
        // The IMU over this tick: the body rolls over at the fall, and back up as the scripted
        // recovery ends (the stand-up is the last part of `recovery_s`).
        let rolled_over = match (push, fallen_at) {
            (Some(p), Some(t0)) => time < t0 + p.recovery_s - STAND_UP_S,
            _ => false,
        };
        let target = if rolled_over { FALLEN_ROLL } else { 0.0 };
        for k in 0..imu_per_tick {
            let dt = tick_dt / imu_per_tick as f64;
            let step = (target - roll).clamp(-ROLL_RATE * dt, ROLL_RATE * dt);
            roll += step;
            let (s, c) = roll.sin_cos();
            stack.on_imu(&ImuSample {
                stamp: time - tick_dt + (k + 1) as f64 * dt,
                gyro: [step / dt, 0.0, robot.vel.wz],
                // Specific force of a body at rest rolled by `roll` about x.
                accel: [0.0, 9.81 * s, 9.81 * c],
            });
        }
        stack.on_joint_states(&JointStates {
            stamp: time,
            position: q,
            velocity: [0.0; quadwheel_robot::NUM_JOINTS],
            wheel_contact: Some([roll.abs() < 0.05; 4]),
        });
        // The pose source loses track shortly after the fall.
        let lost = lost && fallen_at.is_some_and(|t0| time >= t0 + 0.1);
        stack.on_pose(iso(&robot.pose), robot.vel, !lost)?;
        let out = stack.tick(time);
        if matches!(out.mode, Mode::Succeeded | Mode::Aborted) {
            break;
        }
        match out.policy {
            PolicyCommand::Locomotion(cmd) if !down => robot.step(&cmd, tick_dt),
            _ => robot.vel = Twist::ZERO, // the recovery policy: stands up in place
        }
        traj.push(robot.pose);
        min_clear = min_clear.min(scene.distance(robot.pose.x, robot.pose.y));
    }
    let final_distance = robot.pose.distance(&goal);
    Ok(SupervisedResult {
        episode: EpisodeResult {
            reached: stack.mode() == Mode::Succeeded,
            collided: min_clear < ep.robot_radius,
            time_s: time,
            min_clearance: min_clear,
            final_distance,
            trajectory: traj,
            mean_compute_ms: stack.mean_mppi_ms(),
            replans: stack.plans().len(),
        },
        events: stack.events().to_vec(),
        final_mode: stack.mode(),
    })
}

/// The 3D pose of a planar pose (z 0, level).
fn iso(p: &Pose2D) -> nalgebra::Isometry3<f64> {
    nalgebra::Isometry3::new(
        nalgebra::Vector3::new(p.x, p.y, 0.0),
        nalgebra::Vector3::new(0.0, 0.0, p.yaw),
    )
}
