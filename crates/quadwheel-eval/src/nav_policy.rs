//! The learned locomotion policy behind the navigation stack's [`VelocityTracker`] interface: the
//! MPPI's (vx, vy, wz) become the policy's velocity command, as on the paper's robot.

use crate::locomotion::loco_action_to_targets;
use crate::nav_tracker::VelocityTracker;
use quadwheel_rl::policy::Policy;
use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use quadwheel_sim::{JointTargets, RobotSim};
use quadwheel_tasks::locomotion::{loco_actor_obs, locomotion_layout, LocomotionConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Tracks velocity commands with a trained locomotion policy (mean action, observation noise on).
#[derive(Clone)]
pub struct PolicyTracker {
    policy: Policy,
    cfg: LocomotionConfig,
    default_q: [f64; NUM_JOINTS],
    limits: [[f64; 2]; NUM_JOINTS],
    last_action: [f32; NUM_JOINTS],
    obs: Vec<f32>,
    action: Vec<f32>,
    noise: ChaCha8Rng,
    /// Command limits of the task (the policy was trained within them).
    ranges: [[f64; 2]; 3],
    /// Offer lateral motion to the planner.
    pub lateral: bool,
}

impl PolicyTracker {
    /// Loads `path`, refusing a policy whose observation/action layout is not the task's.
    pub fn load(
        path: &Path,
        cfg: LocomotionConfig,
        robot: &RobotConfig,
        seed: u64,
    ) -> Result<Self, quadwheel_rl::RlError> {
        let policy = Policy::load(path, &locomotion_layout(&cfg))?;
        let ranges = [cfg.vx, cfg.vy, cfg.wz];
        Ok(PolicyTracker {
            obs: vec![0.0; policy.obs_dim()],
            action: vec![0.0; policy.action_dim()],
            policy,
            cfg,
            default_q: robot.default_joint_pos(),
            limits: robot.joint_limits(),
            last_action: [0.0; NUM_JOINTS],
            noise: ChaCha8Rng::seed_from_u64(seed),
            ranges,
            lateral: false,
        })
    }
}

impl PolicyTracker {
    /// The policy file's task record (the robot it was trained for).
    pub fn task_meta(&self) -> &quadwheel_rl::trainer::TaskMeta {
        self.policy.task_meta()
    }
}

impl VelocityTracker for PolicyTracker {
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets {
        let c: [f64; 3] =
            std::array::from_fn(|i| cmd[i].clamp(self.ranges[i][0], self.ranges[i][1]));
        loco_actor_obs(
            sim,
            &c,
            &self.last_action,
            &self.cfg,
            &self.default_q,
            Some(&mut self.noise),
            &mut self.obs,
        );
        self.policy.act(&self.obs, &mut self.action);
        self.last_action.copy_from_slice(&self.action[..NUM_JOINTS]);
        loco_action_to_targets(&self.action, &self.cfg, &self.default_q, &self.limits)
    }

    fn reset(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
    }

    /// Restart the observation-noise stream (per trial, so a trial's result does not depend on the
    /// ones before it).
    fn reseed(&mut self, seed: u64) {
        self.noise = ChaCha8Rng::seed_from_u64(seed);
    }

    /// The policy's lateral tracking is measured by `eval tracking` (vy R^2); until it tracks vy,
    /// MPPI plans with (vx, wz) only.
    fn omnidirectional(&self) -> bool {
        self.lateral
    }
}
