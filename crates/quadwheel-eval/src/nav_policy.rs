//! Loading the learned policies for the navigation stack: the locomotion policy as a velocity
//! tracker (the MPPI's (vx, vy, wz) become its velocity command, as on the paper's robot) and the
//! recovery policy as the RECOVER actor. The actors themselves live in the MuJoCo-free
//! [`quadwheel_policy`].

use quadwheel_policy::{LocomotionActor, RecoveryActor};
use quadwheel_rl::policy::Policy;
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{locomotion_layout, LocomotionConfig};
use quadwheel_tasks::recovery::{recovery_layout, RecoveryConfig};
use std::path::Path;

/// The learned locomotion tracker (mean action).
pub type PolicyTracker = LocomotionActor;

/// Loads a locomotion policy, refusing one whose observation/action layout is not the task's.
/// With `obs_noise_seed` the actor adds the task's observation noise from that stream (as the
/// navigation stack runs it, see [`LocomotionActor`]).
pub fn load_tracker(
    path: &Path,
    cfg: &LocomotionConfig,
    robot: &RobotConfig,
    obs_noise_seed: Option<u64>,
) -> Result<LocomotionActor, quadwheel_rl::RlError> {
    let policy = Policy::load(path, &locomotion_layout(cfg))?;
    let a = LocomotionActor::new(policy, cfg.actor_spec(), robot);
    Ok(match obs_noise_seed {
        Some(seed) => a.with_obs_noise(seed),
        None => a,
    })
}

/// Loads a recovery policy, refusing one whose layout does not match `cfg`'s; with
/// `obs_noise_seed` the actor adds the task's observation noise from that stream.
pub fn load_recovery(
    path: &Path,
    cfg: &RecoveryConfig,
    robot: &RobotConfig,
    obs_noise_seed: Option<u64>,
) -> Result<RecoveryActor, quadwheel_rl::RlError> {
    let policy = Policy::load(path, &recovery_layout(cfg))?;
    let a = RecoveryActor::new(policy, cfg.actor_spec(), robot);
    Ok(match obs_noise_seed {
        Some(seed) => a.with_obs_noise(seed),
        None => a,
    })
}
