//! A kinematic harness: a point robot with the omni model integrating MPPI's commands on a
//! synthetic indoor scene, with the planner replanning at 1 Hz and MPPI reading a local ESDF
//! slice around the robot. No physics: it tests the planner + controller loop.

use std::time::Instant;

use quadwheel_map::DistanceMap2D;
use serde::{Deserialize, Serialize};

use crate::mppi::{Mppi, MppiConfig};
use crate::planner::{plan, PlanError, PlannerConfig};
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

/// Runs planner (replanning at `replan_hz`) + MPPI (every `control_dt`) on the omni point robot
/// from the scene's start to its goal. Fails only if the first plan fails; a later failed replan
/// keeps the previous path.
pub fn run_episode(
    scene: &IndoorScene,
    planner_cfg: &PlannerConfig,
    mppi_cfg: &MppiConfig,
    ep: &EpisodeConfig,
) -> Result<EpisodeResult, PlanError> {
    let global_esdf = scene.distance_map(ep.resolution);
    let costmap = inflate(
        &global_esdf,
        ep.robot_radius,
        ep.inflation_radius,
        ep.cost_scaling_factor,
    );
    let mut robot = OmniRobot::new(scene.start);
    robot.accel = f64::from(mppi_cfg.ax_max);
    robot.ang_accel = f64::from(mppi_cfg.az_max);
    let goal = scene.goal;
    let mut path = plan(
        &costmap,
        (robot.pose.x, robot.pose.y),
        (goal.x, goal.y),
        planner_cfg,
    )?;
    let mut replans = 1usize;
    let mut mppi = Mppi::new(mppi_cfg.clone(), ep.seed);
    let mut local = DistanceMap2D::new([0.0, 0.0], ep.resolution, 0, 0, 0.0);
    let steps = (ep.time_limit_s / ep.control_dt).ceil() as usize;
    let replan_every = ((1.0 / ep.replan_hz) / ep.control_dt).round().max(1.0) as usize;
    let mut traj = Vec::with_capacity(steps + 1);
    traj.push(robot.pose);
    let mut min_clear = scene.distance(robot.pose.x, robot.pose.y);
    let mut compute_s = 0.0;
    let mut n_compute = 0usize;
    let mut reached = false;
    let mut time = 0.0;
    for step in 0..steps {
        let dist = robot.pose.distance(&goal);
        if dist <= ep.goal_tolerance {
            reached = true;
            break;
        }
        if step > 0 && step % replan_every == 0 {
            match plan(
                &costmap,
                (robot.pose.x, robot.pose.y),
                (goal.x, goal.y),
                planner_cfg,
            ) {
                Ok(p) => {
                    path = p;
                    replans += 1;
                }
                Err(e) => tracing::warn!("replan failed: {e}; keeping the previous path"),
            }
        }
        crop_into(
            &global_esdf,
            robot.pose.x,
            robot.pose.y,
            ep.local_map_size,
            &mut local,
        );
        let t0 = Instant::now();
        let cmd = mppi.compute(&robot.pose, &robot.vel, &path, &goal, &local);
        compute_s += t0.elapsed().as_secs_f64();
        n_compute += 1;
        robot.step(&cmd, ep.control_dt);
        time += ep.control_dt;
        traj.push(robot.pose);
        min_clear = min_clear.min(scene.distance(robot.pose.x, robot.pose.y));
    }
    if !reached && robot.pose.distance(&goal) <= ep.goal_tolerance {
        reached = true;
    }
    Ok(EpisodeResult {
        reached,
        collided: min_clear < ep.robot_radius,
        time_s: time,
        min_clearance: min_clear,
        final_distance: robot.pose.distance(&goal),
        trajectory: traj,
        mean_compute_ms: if n_compute > 0 {
            compute_s * 1000.0 / n_compute as f64
        } else {
            0.0
        },
        replans,
    })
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

/// Like [`run_episode`], with the [`crate::supervisor::Supervisor`] in the loop at 50 Hz (MPPI at
/// 20 Hz, its command held between cycles), and an optional scripted fall.
pub fn run_supervised_episode(
    scene: &IndoorScene,
    planner_cfg: &PlannerConfig,
    mppi_cfg: &MppiConfig,
    sup_cfg: &crate::supervisor::SupervisorConfig,
    ep: &EpisodeConfig,
    push: Option<Push>,
) -> Result<SupervisedResult, PlanError> {
    use crate::supervisor::{LocalizationStatus, Mode, PolicyCommand, Supervisor, SupervisorInput};
    let tick_dt = 0.02;
    let mppi_every = (ep.control_dt / tick_dt).round().max(1.0) as usize;
    let global_esdf = scene.distance_map(ep.resolution);
    let costmap = inflate(
        &global_esdf,
        ep.robot_radius,
        ep.inflation_radius,
        ep.cost_scaling_factor,
    );
    let mut robot = OmniRobot::new(scene.start);
    robot.accel = f64::from(mppi_cfg.ax_max);
    robot.ang_accel = f64::from(mppi_cfg.az_max);
    let goal = scene.goal;
    let mut path = plan(
        &costmap,
        (robot.pose.x, robot.pose.y),
        (goal.x, goal.y),
        planner_cfg,
    )?;
    let mut replans = 1usize;
    let mut mppi = Mppi::new(mppi_cfg.clone(), ep.seed);
    let mut sup = Supervisor::new(sup_cfg.clone());
    let mut local = DistanceMap2D::new([0.0, 0.0], ep.resolution, 0, 0, 0.0);
    let ticks = (ep.time_limit_s / tick_dt).ceil() as usize;
    let mut traj = vec![robot.pose];
    let mut min_clear = scene.distance(robot.pose.x, robot.pose.y);
    let (mut compute_s, mut n_compute) = (0.0, 0usize);
    let mut nav_cmd = Twist::ZERO;
    let mut fallen_at: Option<f64> = None;
    let mut recovered_at: Option<f64> = None;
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
        if tick % mppi_every == 0 && sup.mode() == Mode::Navigate {
            crop_into(
                &global_esdf,
                robot.pose.x,
                robot.pose.y,
                ep.local_map_size,
                &mut local,
            );
            let t0 = Instant::now();
            nav_cmd = mppi.compute(&robot.pose, &robot.vel, &path, &goal, &local);
            compute_s += t0.elapsed().as_secs_f64();
            n_compute += 1;
        }
        let inp = SupervisorInput {
            time_s: time,
            gravity_b: if down {
                [0.9, 0.0, -0.2]
            } else {
                [0.0, 0.0, -1.0]
            },
            trunk_contact: down,
            recovery_success: fallen_at.is_some() && !down,
            localization: if lost {
                LocalizationStatus::Lost
            } else {
                LocalizationStatus::Ok
            },
            distance_to_goal: robot.pose.distance(&goal),
            position: [robot.pose.x, robot.pose.y],
            velocity: robot.vel,
            nav_command: nav_cmd,
        };
        let out = sup.tick(&inp);
        if out.reset_controller {
            mppi.reset();
        }
        if out.replan && tick > 0 {
            match plan(
                &costmap,
                (robot.pose.x, robot.pose.y),
                (goal.x, goal.y),
                planner_cfg,
            ) {
                Ok(p) => {
                    path = p;
                    replans += 1;
                }
                Err(e) => tracing::warn!("replan failed: {e}; keeping the previous path"),
            }
        }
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
            reached: sup.mode() == Mode::Succeeded,
            collided: min_clear < ep.robot_radius,
            time_s: time,
            min_clearance: min_clear,
            final_distance,
            trajectory: traj,
            mean_compute_ms: if n_compute > 0 {
                compute_s * 1000.0 / n_compute as f64
            } else {
                0.0
            },
            replans,
        },
        events: sup.events().to_vec(),
        final_mode: sup.mode(),
    })
}
