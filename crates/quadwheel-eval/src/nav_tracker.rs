//! The interface through which the navigation stack's body velocity command (vx, vy, wz) reaches
//! the simulated robot: a [`VelocityTracker`] turns it into joint targets every control tick
//! (50 Hz). [`WheelTracker`] is a scripted differential (skid-steer) base with the legs held at the
//! default pose; [`ShakeTracker`] wraps any tracker and superimposes a trot-like periodic leg
//! motion so the trunk (and with it the depth camera and the IMU) shakes as a legged gait does.

use quadwheel_robot::{RobotConfig, NUM_LEG_JOINTS};
use quadwheel_sim::{JointTargets, RobotSim};

/// Turns a body velocity command into joint targets, once per control tick.
pub trait VelocityTracker {
    /// Joint targets for this tick, tracking `cmd` = (vx m/s, vy m/s, wz rad/s) in the body frame.
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets;
    /// Forget internal state (last action, phase) at the start of an episode or after a fall.
    fn reset(&mut self);
    /// Restart any random stream (e.g. observation noise) from `seed`, at the start of each trial,
    /// so a trial's result does not depend on the trials before it. No-op for a noiseless tracker.
    fn reseed(&mut self, _seed: u64) {}
    /// Whether the tracker realises lateral velocity `vy` (an omnidirectional base). The
    /// navigation loop limits MPPI's `vy` when it does not.
    fn omnidirectional(&self) -> bool {
        true
    }
}

/// Legs held at the default pose, wheels as a skid-steer base: wheel speed
/// `(vx -/+ w * track / 2) / wheel_radius` (left / right), `vy` ignored, where `w` is the
/// commanded yaw rate plus a PI correction on the measured yaw rate (the base gyro): a four-wheel
/// skid-steer must overcome the wheels' lateral friction before it turns at all (measured: a
/// commanded 0.13 rad/s turned the robot at ~0.02 rad/s open loop), so the yaw rate is closed.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelTracker {
    default_leg: [f64; NUM_LEG_JOINTS],
    /// Lateral distance between the left and right wheel centres (m).
    pub track: f64,
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// Proportional gain on the yaw-rate error (1).
    pub yaw_kp: f64,
    /// Integral gain on the yaw-rate error (1/s).
    pub yaw_ki: f64,
    /// Proportional gain on the forward-speed error (1).
    pub speed_kp: f64,
    /// Bound of the integral term (rad/s of extra commanded yaw rate).
    pub yaw_i_max: f64,
    /// Period between `targets` calls (s): the 50 Hz control tick.
    pub dt: f64,
    yaw_i: f64,
}

impl WheelTracker {
    /// A tracker for `robot`: track from the leg geometry (hip + thigh offsets + the wheel's
    /// lateral offset on the calf, as the MJCF places it).
    pub fn new(robot: &RobotConfig) -> Self {
        let l = &robot.leg;
        let wheel_y =
            l.hip_offset[1] + l.thigh_offset_y + l.link_radius + robot.wheel.width / 2.0 + 0.005;
        let q = robot.default_joint_pos();
        Self {
            default_leg: std::array::from_fn(|i| q[i]),
            track: 2.0 * wheel_y,
            wheel_radius: robot.wheel.radius,
            yaw_kp: 3.0,
            yaw_ki: 10.0,
            speed_kp: 1.0,
            yaw_i_max: 6.0,
            dt: quadwheel_sim::PhysicsConfig::default().control_dt(),
            yaw_i: 0.0,
        }
    }
}

impl VelocityTracker for WheelTracker {
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets {
        let wz = sim.base_ang_vel()[2];
        let vx = sim.base_lin_vel()[0];
        let err = cmd[2] - wz;
        self.yaw_i =
            (self.yaw_i + self.yaw_ki * err * self.dt).clamp(-self.yaw_i_max, self.yaw_i_max);
        let w = cmd[2] + self.yaw_kp * err + self.yaw_i;
        let v = cmd[0] + self.speed_kp * (cmd[0] - vx);
        let half = w * self.track / 2.0;
        let left = (v - half) / self.wheel_radius;
        let right = (v + half) / self.wheel_radius;
        // Project order FL, FR, RL, RR: left wheels are 0 and 2.
        JointTargets {
            leg_pos: self.default_leg,
            wheel_vel: [left, right, left, right],
            wheel_hold: None,
        }
    }
    fn reset(&mut self) {
        self.yaw_i = 0.0;
    }
    fn omnidirectional(&self) -> bool {
        false
    }
}

/// Wraps a tracker and adds a trot-like periodic offset to the leg targets (diagonal pairs FL+RR
/// and FR+RL in antiphase): hip flexion `+a sin(phi)`, knee `-2a sin(phi)`, so each leg shortens and
/// lengthens and the trunk pitches, rolls and bobs at the gait frequency, as a legged robot's does.
pub struct ShakeTracker<'a> {
    /// The wrapped tracker.
    pub inner: &'a mut dyn VelocityTracker,
    /// Hip-flexion amplitude (rad); the knee moves twice as much in the other direction.
    pub amplitude: f64,
    /// Gait frequency (Hz).
    pub frequency: f64,
    /// Control period (s).
    pub dt: f64,
    phase: f64,
}

impl<'a> ShakeTracker<'a> {
    /// A shaking wrapper around `inner`.
    pub fn new(
        inner: &'a mut dyn VelocityTracker,
        amplitude: f64,
        frequency: f64,
        dt: f64,
    ) -> Self {
        Self {
            inner,
            amplitude,
            frequency,
            dt,
            phase: 0.0,
        }
    }
}

impl VelocityTracker for ShakeTracker<'_> {
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets {
        let mut t = self.inner.targets(sim, cmd);
        self.phase += std::f64::consts::TAU * self.frequency * self.dt;
        for leg in 0..4 {
            // FL (0) and RR (3) together, FR (1) and RL (2) in antiphase.
            let sign = if leg == 0 || leg == 3 { 1.0 } else { -1.0 };
            let s = sign * self.amplitude * self.phase.sin();
            t.leg_pos[3 * leg + 1] += s;
            t.leg_pos[3 * leg + 2] -= 2.0 * s;
        }
        t
    }
    fn reset(&mut self) {
        self.phase = 0.0;
        self.inner.reset();
    }
    fn reseed(&mut self, seed: u64) {
        self.inner.reseed(seed);
    }
    fn omnidirectional(&self) -> bool {
        self.inner.omnidirectional()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_tracker_geometry_and_reset() {
        let robot = RobotConfig::default();
        let mut w = WheelTracker::new(&robot);
        // Wheel centres: hip 0.0465 + thigh 0.0955 + link 0.022 + half width 0.02 + 0.005 = 0.189 m.
        assert!((w.track - 0.378).abs() < 1e-9, "{}", w.track);
        w.yaw_i = 1.0;
        w.reset();
        assert_eq!(w.yaw_i, 0.0);
        assert!(!w.omnidirectional());
    }
}
