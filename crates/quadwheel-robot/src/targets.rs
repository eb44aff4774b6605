//! What a controller sends the joints each control step, in the project's joint order.

use crate::NUM_LEG_JOINTS;

/// Joint targets for one control step: leg positions (rad) and wheel velocities (rad/s). With
/// `wheel_hold` set, wheels are instead held at those angles (a parking brake: PD with the leg gains).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTargets {
    pub leg_pos: [f64; NUM_LEG_JOINTS],
    pub wheel_vel: [f64; 4],
    pub wheel_hold: Option<[f64; 4]>,
}
