//! NAV2's `RotationShimController`, for a robot that cannot side-step: when the path ahead (or the
//! goal, once it is near) lies far off the robot's heading, rotate in place towards it first, then
//! hand back to the primary controller (MPPI). A legged policy turning on the spot is quicker and
//! safer than MPPI's slow arcs towards a point beside or behind the robot.

use serde::{Deserialize, Serialize};

use crate::types::{angle_diff, Pose2D, Twist};

/// The shim's parameters (NAV2 names and defaults unless noted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotationShimConfig {
    /// Rotate in place when the heading error exceeds this (rad).
    pub angular_dist_threshold: f64,
    /// ... and keep rotating until it is under this (rad; ours: hysteresis so the hand-over
    /// does not chatter).
    pub release_threshold: f64,
    /// The point the heading is measured to: this far along the path from its nearest point (m).
    pub forward_sampling_distance: f64,
    /// Rotation speed (rad/s).
    pub rotate_to_heading_angular_vel: f64,
    /// Within this distance of the goal the heading is measured to the goal itself (m).
    pub goal_dist: f64,
    /// Closer than this to the goal the shim stays out (the goal checker's business, m).
    pub min_goal_dist: f64,
}

impl Default for RotationShimConfig {
    fn default() -> Self {
        Self {
            angular_dist_threshold: 0.785,
            release_threshold: 0.25,
            forward_sampling_distance: 0.5,
            rotate_to_heading_angular_vel: 1.0,
            goal_dist: 1.0,
            min_goal_dist: 0.1,
        }
    }
}

/// The shim's state: whether it is rotating.
#[derive(Debug, Clone, Default)]
pub struct RotationShim {
    pub cfg: RotationShimConfig,
    rotating: bool,
}

impl RotationShim {
    pub fn new(cfg: RotationShimConfig) -> Self {
        Self {
            cfg,
            rotating: false,
        }
    }

    /// Whether the last [`filter`](Self::filter) call rotated in place.
    pub fn rotating(&self) -> bool {
        self.rotating
    }

    /// Forget the state (a new route, or after a recovery).
    pub fn reset(&mut self) {
        self.rotating = false;
    }

    /// The heading error to the shim's target point (rad), or `None` when the shim stays out.
    pub fn heading_error(&self, pose: &Pose2D, path: &[(f64, f64)], goal: &Pose2D) -> Option<f64> {
        let c = &self.cfg;
        let goal_d = (goal.x - pose.x).hypot(goal.y - pose.y);
        if goal_d < c.min_goal_dist {
            return None;
        }
        let target = if goal_d < c.goal_dist || path.len() < 2 {
            (goal.x, goal.y)
        } else {
            sample_ahead(path, (pose.x, pose.y), c.forward_sampling_distance)
        };
        let (dx, dy) = (target.0 - pose.x, target.1 - pose.y);
        if dx.hypot(dy) < 1e-6 {
            return None;
        }
        Some(angle_diff(dy.atan2(dx), pose.yaw))
    }

    /// The primary controller's `cmd`, or a rotation in place when the heading error calls for one.
    pub fn filter(
        &mut self,
        pose: &Pose2D,
        path: &[(f64, f64)],
        goal: &Pose2D,
        cmd: Twist,
    ) -> Twist {
        let Some(err) = self.heading_error(pose, path, goal) else {
            self.rotating = false;
            return cmd;
        };
        let c = &self.cfg;
        let limit = if self.rotating {
            c.release_threshold
        } else {
            c.angular_dist_threshold
        };
        self.rotating = err.abs() > limit;
        if !self.rotating {
            return cmd;
        }
        // Slow down over the last 0.5 rad so the hand-over does not overshoot.
        let w = c.rotate_to_heading_angular_vel * (err.abs() / 0.5).clamp(0.3, 1.0);
        Twist::new(0.0, 0.0, w.copysign(err))
    }
}

/// The point `dist` metres along `path` from the path point nearest `p`.
fn sample_ahead(path: &[(f64, f64)], p: (f64, f64), dist: f64) -> (f64, f64) {
    let nearest = crate::planner::nearest_point_index(path, p);
    let mut left = dist;
    for w in path[nearest..].windows(2) {
        let seg = (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1);
        if seg >= left && seg > 0.0 {
            let f = left / seg;
            return (
                w[0].0 + f * (w[1].0 - w[0].0),
                w[0].1 + f * (w[1].1 - w[0].1),
            );
        }
        left -= seg;
    }
    path[path.len() - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotates_towards_a_goal_behind_and_hands_back_when_aligned() {
        let mut shim = RotationShim::default();
        let goal = Pose2D::new(0.0, 0.0, 0.0);
        let path = [(0.5, 0.0), (0.0, 0.0)];
        let mppi = Twist::new(0.3, 0.0, 0.1);
        // Robot 0.5 m east of the goal, facing east: the goal is behind, turn on the spot.
        let out = shim.filter(&Pose2D::new(0.5, 0.0, 0.0), &path, &goal, mppi);
        assert!(shim.rotating());
        assert_eq!(out.vx, 0.0);
        assert!(out.wz.abs() >= 0.99, "rotation speed {}", out.wz);
        // Nearly round (error 0.3 rad, under the 0.785 trigger): still rotating (hysteresis), slower.
        let out = shim.filter(&Pose2D::new(0.5, 0.0, 2.84), &path, &goal, mppi);
        assert!(shim.rotating() && out.wz > 0.0 && out.wz < 1.0);
        // Facing the goal within the release threshold: MPPI's command goes through.
        let out = shim.filter(&Pose2D::new(0.5, 0.0, 3.0), &path, &goal, mppi);
        assert!(!shim.rotating());
        assert_eq!(out, mppi);
    }

    #[test]
    fn follows_the_path_heading_far_from_the_goal_and_stays_out_at_the_goal() {
        let mut shim = RotationShim::default();
        let goal = Pose2D::new(10.0, 0.0, 0.0);
        let path: Vec<(f64, f64)> = (0..=100).map(|i| (i as f64 * 0.1, 0.0)).collect();
        let mppi = Twist::new(0.5, 0.0, 0.0);
        // Aligned with the path: untouched.
        assert_eq!(
            shim.filter(&Pose2D::new(2.0, 0.0, 0.2), &path, &goal, mppi),
            mppi
        );
        // Facing across the path (90 deg): rotate clockwise.
        let out = shim.filter(&Pose2D::new(2.0, 0.0, 1.57), &path, &goal, mppi);
        assert!(out.wz < 0.0 && out.vx == 0.0);
        // At the goal: stays out.
        let mut shim = RotationShim::default();
        let at = Pose2D::new(9.95, 0.0, 3.0);
        assert_eq!(shim.filter(&at, &path, &goal, mppi), mppi);
    }
}
