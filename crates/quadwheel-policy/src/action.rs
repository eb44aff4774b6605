//! From a policy's action to joint targets.

use quadwheel_robot::{JointTargets, NUM_JOINTS, NUM_LEG_JOINTS};
use serde::{Deserialize, Serialize};

/// Maps a policy action to joint targets (clipped to the action clip and the joint limits): leg
/// position `default_q + leg_scale * a`, wheel velocity `wheel_scale * a`.
pub fn action_to_targets(
    action: &[f32],
    clip: f64,
    leg_scale: f64,
    wheel_scale: f64,
    default_q: &[f64; NUM_JOINTS],
    limits: &[[f64; 2]; NUM_JOINTS],
) -> JointTargets {
    let a = |i: usize| (action[i] as f64).clamp(-clip, clip);
    JointTargets {
        leg_pos: std::array::from_fn(|i| {
            (default_q[i] + leg_scale * a(i)).clamp(limits[i][0], limits[i][1])
        }),
        wheel_vel: std::array::from_fn(|w| wheel_scale * a(NUM_LEG_JOINTS + w)),
        wheel_hold: None,
    }
}

/// A task's action map: the clip and the scales its environment applies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionMap {
    /// Actions are clipped to [-clip, clip] first.
    pub clip: f64,
    /// Leg position offset per unit action (rad).
    pub leg_scale: f64,
    /// The hip abduction joints' scale when it differs from `leg_scale` (robot_lab's Go2W: 0.125
    /// against 0.25); folded into the action before the map, as the locomotion task does.
    pub hip_scale: Option<f64>,
    /// Wheel velocity per unit action (rad/s).
    pub wheel_scale: f64,
}

impl ActionMap {
    /// Joint targets for `action` (at least [`NUM_JOINTS`] values).
    pub fn targets(
        &self,
        action: &[f32],
        default_q: &[f64; NUM_JOINTS],
        limits: &[[f64; 2]; NUM_JOINTS],
    ) -> JointTargets {
        match self.hip_scale {
            None => action_to_targets(
                action,
                self.clip,
                self.leg_scale,
                self.wheel_scale,
                default_q,
                limits,
            ),
            Some(hip) => {
                let mut scaled = [0.0f32; NUM_JOINTS];
                scaled.copy_from_slice(&action[..NUM_JOINTS]);
                for leg in 0..4 {
                    scaled[3 * leg] *= (hip / self.leg_scale) as f32;
                }
                action_to_targets(
                    &scaled,
                    self.clip,
                    self.leg_scale,
                    self.wheel_scale,
                    default_q,
                    limits,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipped_scaled_and_within_limits() {
        let dq = [0.0; NUM_JOINTS];
        let lim = [[-0.3, 0.3]; NUM_JOINTS];
        let mut a = [0.0f32; NUM_JOINTS];
        a[0] = 0.4;
        a[1] = 100.0;
        a[12] = -100.0;
        let m = ActionMap {
            clip: 5.0,
            leg_scale: 0.25,
            hip_scale: Some(0.125),
            wheel_scale: 5.0,
        };
        let t = m.targets(&a, &dq, &lim);
        assert!((t.leg_pos[0] - 0.05).abs() < 1e-6, "hip scale 0.125");
        assert_eq!(t.leg_pos[1], 0.3, "joint limit");
        assert_eq!(t.wheel_vel[0], -25.0, "clip 5 x wheel scale 5");
        let plain = ActionMap {
            hip_scale: None,
            ..m
        };
        assert!((plain.targets(&a, &dq, &lim).leg_pos[0] - 0.1).abs() < 1e-6);
    }
}
