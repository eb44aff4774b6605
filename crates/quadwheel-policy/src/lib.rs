//! quadwheel-policy: the policies as the robot runs them. No MuJoCo and no simulator truth: what
//! turns the robot's state into a policy's observation and its action into joint targets lives
//! here, once, for the training environments (which fill [`Proprio`] from the simulator), the
//! evaluations and the onboard stack (which fills it from its IMU, joint states and velocity
//! estimate).
//!
//! - [`obs`]: the proprioceptive state ([`Proprio`]), the observation noise and scales, and the
//!   writers of the recovery and locomotion actors' observations (paper Table I).
//! - [`action`]: the action-to-joint-target maps ([`ActionMap`]).
//! - [`actor`]: [`LocomotionActor`] (a velocity tracker on a trained policy), [`WheelTracker`] (legs
//!   locked, skid-steer wheels), [`RecoveryActor`] (the fall-recovery policy) and [`Policies`], the
//!   set the onboard stack runs.

pub mod action;
pub mod actor;
pub mod obs;

pub use action::{action_to_targets, ActionMap};
pub use actor::{
    LocomotionActor, LocomotionSpec, Policies, RecoveryActor, RecoverySpec, Tracker, TrackerKind,
    WheelTracker,
};
pub use obs::{ObsNoise, ObsScales, Proprio, PROPRIO_OBS};
pub use quadwheel_robot::JointTargets;
