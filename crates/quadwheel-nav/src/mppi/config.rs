//! MPPI parameters, named and defaulted as NAV2's `nav2_mppi_controller` (omni motion model),
//! with the paper's indoor speed (vx up to 0.7 m/s).

use serde::{Deserialize, Serialize};

/// A critic, by NAV2's name. The order in [`MppiConfig::critics`] is the evaluation order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticKind {
    /// ConstraintCritic: penalises velocities outside the limits.
    Constraint,
    /// ObstaclesCritic on the local ESDF slice: collision, near-collision margin, repulsion.
    Obstacles,
    /// GoalCritic: mean distance to the goal, near the goal.
    Goal,
    /// GoalAngleCritic: mean heading error to the goal yaw, near the goal.
    GoalAngle,
    /// PathAlignCritic: mean distance to the path at equal arc length.
    PathAlign,
    /// PathFollowCritic: end point to a path point ahead of the furthest reached one.
    PathFollow,
    /// PathAngleCritic: heading towards a path point ahead, when the robot faces away.
    PathAngle,
    /// PreferForwardCritic: penalises backward motion.
    PreferForward,
    /// TwirlingCritic: penalises yaw rate (omni robots).
    Twirling,
    /// Peer problem: summed distance to the goal at every step.
    GoalDistance,
    /// Peer problem: summed 2D costmap value at every step.
    CostmapLookup,
}

impl CriticKind {
    /// NAV2's class name of the critic.
    pub fn nav2_name(self) -> &'static str {
        match self {
            CriticKind::Constraint => "ConstraintCritic",
            CriticKind::Obstacles => "ObstaclesCritic",
            CriticKind::Goal => "GoalCritic",
            CriticKind::GoalAngle => "GoalAngleCritic",
            CriticKind::PathAlign => "PathAlignCritic",
            CriticKind::PathFollow => "PathFollowCritic",
            CriticKind::PathAngle => "PathAngleCritic",
            CriticKind::PreferForward => "PreferForwardCritic",
            CriticKind::Twirling => "TwirlingCritic",
            CriticKind::GoalDistance => "GoalDistanceCritic",
            CriticKind::CostmapLookup => "CostmapLookupCritic",
        }
    }
}

/// ConstraintCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstraintCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
}
impl Default for ConstraintCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 4.0,
            cost_power: 1,
        }
    }
}

/// ObstaclesCritic, reading distances from the local ESDF slice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstaclesCriticConfig {
    /// Weight of the near-collision margin term.
    pub critical_weight: f32,
    /// Weight of the repulsion term.
    pub repulsion_weight: f32,
    pub cost_power: u32,
    /// Cost of a trajectory that collides.
    pub collision_cost: f32,
    /// Clearance (m, beyond the robot radius) under which points are punished severely.
    pub collision_margin_distance: f32,
    /// Within this distance of the goal, repulsion is off.
    pub near_goal_distance: f32,
    /// The robot's collision radius (m): ESDF distance below it is a collision (lethal).
    pub robot_radius: f32,
    /// Repulsion acts where the ESDF distance is below this (m), like the inflation radius.
    pub inflation_radius: f32,
    /// Points outside the ESDF slice count as collisions (else as free).
    pub outside_is_collision: bool,
}
impl Default for ObstaclesCriticConfig {
    fn default() -> Self {
        Self {
            critical_weight: 20.0,
            repulsion_weight: 1.5,
            cost_power: 1,
            collision_cost: 10_000.0,
            collision_margin_distance: 0.1,
            near_goal_distance: 0.5,
            robot_radius: 0.3,
            inflation_radius: 0.8,
            outside_is_collision: false,
        }
    }
}

/// GoalCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    pub threshold_to_consider: f32,
}
impl Default for GoalCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 5.0,
            cost_power: 1,
            threshold_to_consider: 1.4,
        }
    }
}

/// GoalAngleCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalAngleCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    pub threshold_to_consider: f32,
}
impl Default for GoalAngleCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 3.0,
            cost_power: 1,
            threshold_to_consider: 0.5,
        }
    }
}

/// PathAlignCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathAlignCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    /// Off when more than this share of the local path is blocked.
    pub max_path_occupancy_ratio: f32,
    /// Off until the furthest reached path point is at least this index.
    pub offset_from_furthest: usize,
    /// Stride over trajectory points.
    pub trajectory_point_step: usize,
    pub threshold_to_consider: f32,
}
impl Default for PathAlignCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 10.0,
            cost_power: 1,
            max_path_occupancy_ratio: 0.07,
            offset_from_furthest: 20,
            trajectory_point_step: 4,
            threshold_to_consider: 0.5,
        }
    }
}

/// PathFollowCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathFollowCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    pub offset_from_furthest: usize,
    pub threshold_to_consider: f32,
}
impl Default for PathFollowCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 5.0,
            cost_power: 1,
            offset_from_furthest: 6,
            threshold_to_consider: 1.4,
        }
    }
}

/// PathAngleCritic (NAV2's forward-preference mode).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathAngleCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    pub offset_from_furthest: usize,
    pub threshold_to_consider: f32,
    /// Active only when the robot's heading is off the direction to the path point by more.
    pub max_angle_to_furthest: f32,
}
impl Default for PathAngleCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 2.2,
            cost_power: 1,
            offset_from_furthest: 4,
            threshold_to_consider: 0.5,
            max_angle_to_furthest: std::f32::consts::FRAC_PI_4,
        }
    }
}

/// PreferForwardCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreferForwardCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    pub threshold_to_consider: f32,
}
impl Default for PreferForwardCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 5.0,
            cost_power: 1,
            threshold_to_consider: 0.5,
        }
    }
}

/// TwirlingCritic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwirlingCriticConfig {
    pub cost_weight: f32,
    pub cost_power: u32,
    /// Off within this distance of the goal (NAV2: the goal checker's tolerance).
    pub goal_tolerance: f32,
}
impl Default for TwirlingCriticConfig {
    fn default() -> Self {
        Self {
            cost_weight: 10.0,
            cost_power: 1,
            goal_tolerance: 0.25,
        }
    }
}

/// Peer problem critics: per-step distance to goal and per-step costmap value (0..=1, lethal and
/// unknown at `lethal_cost`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PeerCriticConfig {
    pub goal_weight: f32,
    pub costmap_weight: f32,
    pub lethal_cost: f32,
}
impl Default for PeerCriticConfig {
    fn default() -> Self {
        Self {
            goal_weight: 1.0,
            costmap_weight: 1.0,
            lethal_cost: 1000.0,
        }
    }
}

/// The MPPI controller's parameters (NAV2 names; NAV2 defaults unless noted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiConfig {
    /// Number of sampled trajectories (NAV2 `batch_size`).
    pub batch_size: usize,
    /// Horizon steps.
    pub time_steps: usize,
    /// Model step, s (call `compute` every `model_dt`: the warm start shifts one step a call).
    pub model_dt: f32,
    pub temperature: f32,
    pub gamma: f32,
    pub vx_std: f32,
    pub vy_std: f32,
    pub wz_std: f32,
    /// Paper: 0.7 m/s indoors (NAV2 0.5).
    pub vx_max: f32,
    pub vx_min: f32,
    pub vy_max: f32,
    /// 1.5 rad/s (NAV2 1.9).
    pub wz_max: f32,
    pub ax_max: f32,
    /// Negative: braking limit.
    pub ax_min: f32,
    pub ay_max: f32,
    pub az_max: f32,
    /// Keep the path from the robot's nearest point forward this far (m). NAV2's 1.7 suits its
    /// 0.5 m/s; it must cover the horizon (0.7 m/s x 2.8 s = 1.96 m) or the path critics cap the
    /// speed (~0.46 m/s measured with 1.7), hence 2.5.
    pub prune_distance: f32,
    /// Within this distance of the goal the speed limits shrink in proportion to the distance
    /// (Regulated Pure Pursuit's `approach_velocity_scaling_dist`; NAV2's MPPI has none). A robot
    /// whose tracker lags the command (a legged policy) otherwise sweeps past the goal at full speed.
    /// 0 turns it off.
    pub approach_velocity_scaling_dist: f32,
    /// The scaled speed limit never drops below this (RPP's `min_approach_linear_velocity`, m/s).
    pub min_approach_linear_velocity: f32,
    /// Resample noise every cycle (NAV2 default false: one noise set drawn at reset).
    pub regenerate_noises: bool,
    /// Smooth the optimal sequence with NAV2's 9-point Savitzky-Golay filter (padded with the
    /// last applied controls), as NAV2 does every cycle.
    pub savitzky_golay: bool,
    /// Critics, in evaluation order.
    pub critics: Vec<CriticKind>,
    pub constraint: ConstraintCriticConfig,
    pub obstacles: ObstaclesCriticConfig,
    pub goal: GoalCriticConfig,
    pub goal_angle: GoalAngleCriticConfig,
    pub path_align: PathAlignCriticConfig,
    pub path_follow: PathFollowCriticConfig,
    pub path_angle: PathAngleCriticConfig,
    pub prefer_forward: PreferForwardCriticConfig,
    pub twirling: TwirlingCriticConfig,
    pub peer: PeerCriticConfig,
}

impl Default for MppiConfig {
    fn default() -> Self {
        Self {
            batch_size: 2000,
            time_steps: 56,
            model_dt: 0.05,
            temperature: 0.3,
            gamma: 0.015,
            vx_std: 0.2,
            vy_std: 0.2,
            wz_std: 0.4,
            vx_max: 0.7,
            vx_min: -0.35,
            vy_max: 0.5,
            wz_max: 1.5,
            ax_max: 3.0,
            ax_min: -3.0,
            ay_max: 3.0,
            az_max: 3.5,
            prune_distance: 2.5,
            approach_velocity_scaling_dist: 1.0,
            min_approach_linear_velocity: 0.1,
            regenerate_noises: false,
            savitzky_golay: true,
            critics: Self::nav2_critics(),
            constraint: Default::default(),
            obstacles: Default::default(),
            goal: Default::default(),
            goal_angle: Default::default(),
            path_align: Default::default(),
            path_follow: Default::default(),
            path_angle: Default::default(),
            prefer_forward: Default::default(),
            twirling: Default::default(),
            peer: Default::default(),
        }
    }
}

impl MppiConfig {
    /// The full NAV2 critic set for an omni robot.
    pub fn nav2_critics() -> Vec<CriticKind> {
        use CriticKind::*;
        vec![
            Constraint,
            Obstacles,
            Goal,
            GoalAngle,
            PathAlign,
            PathFollow,
            PathAngle,
            PreferForward,
            Twirling,
        ]
    }

    /// The peer problem's config: same sampler, cost = distance to goal + 2D costmap lookup.
    pub fn peer() -> Self {
        Self {
            critics: vec![CriticKind::GoalDistance, CriticKind::CostmapLookup],
            regenerate_noises: true,
            ..Self::default()
        }
    }

    /// Checks the parameters; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f32| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be > 0, got {v}"))
            }
        };
        if self.batch_size == 0 {
            return Err("batch_size must be > 0".into());
        }
        if self.time_steps < 2 {
            return Err("time_steps must be >= 2".into());
        }
        pos("model_dt", self.model_dt)?;
        pos("temperature", self.temperature)?;
        pos("vx_std", self.vx_std)?;
        pos("vy_std", self.vy_std)?;
        pos("wz_std", self.wz_std)?;
        pos("vx_max", self.vx_max)?;
        pos("vy_max", self.vy_max)?;
        pos("wz_max", self.wz_max)?;
        pos("ax_max", self.ax_max)?;
        pos("ay_max", self.ay_max)?;
        pos("az_max", self.az_max)?;
        if self.vx_min > 0.0 {
            return Err(format!("vx_min must be <= 0, got {}", self.vx_min));
        }
        if self.ax_min >= 0.0 {
            return Err(format!("ax_min must be < 0, got {}", self.ax_min));
        }
        if self.path_align.trajectory_point_step == 0 {
            return Err("path_align.trajectory_point_step must be > 0".into());
        }
        Ok(())
    }
}
