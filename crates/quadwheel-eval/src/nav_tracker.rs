//! The interface through which a body velocity command (vx, vy, wz) reaches the simulated robot
//! when the harness (not the onboard stack) drives it: a [`VelocityTracker`] turns it into joint
//! targets every control tick (50 Hz), reading proprioception from the simulator. Every
//! [`quadwheel_policy::Tracker`] (the learned [`quadwheel_policy::LocomotionActor`], the scripted
//! [`WheelTracker`]) is one. [`ShakeTracker`] wraps any tracker and superimposes a trot-like
//! periodic leg motion ([`Shake`]) so the trunk (and with it the depth camera and the IMU) shakes
//! as a legged gait does.

pub use quadwheel_policy::{Tracker, WheelTracker};
use quadwheel_sim::{JointTargets, RobotSim};
use quadwheel_tasks::obs::read_proprio;

/// Turns a body velocity command into joint targets, once per control tick, from the simulator's
/// state.
pub trait VelocityTracker {
    /// Joint targets for this tick, tracking `cmd` = (vx m/s, vy m/s, wz rad/s) in the body frame.
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets;
    /// Forget internal state (last action, phase) at the start of an episode or after a fall.
    fn reset(&mut self);
    /// Restart any random stream (e.g. observation noise) from `seed`, at the start of each trial,
    /// so a trial's result does not depend on the trials before it. No-op for a noiseless tracker.
    fn reseed(&mut self, _seed: u64) {}
    /// Whether the tracker realises lateral velocity `vy` (an omnidirectional base).
    fn omnidirectional(&self) -> bool {
        true
    }
}

impl<T: Tracker> VelocityTracker for T {
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets {
        let p = read_proprio(sim, &self.default_joint_pos());
        Tracker::targets(self, &p, cmd)
    }
    fn reset(&mut self) {
        Tracker::reset(self)
    }
    fn reseed(&mut self, seed: u64) {
        Tracker::reseed(self, seed)
    }
    fn omnidirectional(&self) -> bool {
        Tracker::omnidirectional(self)
    }
}

/// A trot-like periodic offset on the leg targets (diagonal pairs FL+RR and FR+RL in antiphase):
/// hip flexion `+a sin(phi)`, knee `-2a sin(phi)`, so each leg shortens and lengthens and the
/// trunk pitches, rolls and bobs at the gait frequency, as a legged robot's does.
#[derive(Debug, Clone, PartialEq)]
pub struct Shake {
    /// Hip-flexion amplitude (rad); the knee moves twice as much in the other direction.
    pub amplitude: f64,
    /// Gait frequency (Hz).
    pub frequency: f64,
    /// Control period (s).
    pub dt: f64,
    phase: f64,
}

impl Shake {
    /// A shake of `amplitude` rad at `frequency` Hz, applied every `dt` s.
    pub fn new(amplitude: f64, frequency: f64, dt: f64) -> Self {
        Self {
            amplitude,
            frequency,
            dt,
            phase: 0.0,
        }
    }
    /// Advances the phase one tick and adds the offset to `t`.
    pub fn apply(&mut self, t: &mut JointTargets) {
        self.phase += std::f64::consts::TAU * self.frequency * self.dt;
        for leg in 0..4 {
            // FL (0) and RR (3) together, FR (1) and RL (2) in antiphase.
            let sign = if leg == 0 || leg == 3 { 1.0 } else { -1.0 };
            let s = sign * self.amplitude * self.phase.sin();
            t.leg_pos[3 * leg + 1] += s;
            t.leg_pos[3 * leg + 2] -= 2.0 * s;
        }
    }
    /// Back to phase 0.
    pub fn reset(&mut self) {
        self.phase = 0.0;
    }
}

/// Wraps a tracker and adds a [`Shake`] to its leg targets.
pub struct ShakeTracker<'a> {
    /// The wrapped tracker.
    pub inner: &'a mut dyn VelocityTracker,
    /// The offset added.
    pub shake: Shake,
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
            shake: Shake::new(amplitude, frequency, dt),
        }
    }
}

impl VelocityTracker for ShakeTracker<'_> {
    fn targets(&mut self, sim: &RobotSim, cmd: [f64; 3]) -> JointTargets {
        let mut t = self.inner.targets(sim, cmd);
        self.shake.apply(&mut t);
        t
    }
    fn reset(&mut self) {
        self.shake.reset();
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
    use quadwheel_robot::RobotConfig;

    #[test]
    fn wheel_tracker_geometry_and_reset() {
        let robot = RobotConfig::default();
        let mut w = WheelTracker::new(&robot);
        // Wheel centres: hip 0.0465 + thigh 0.0955 + link 0.022 + half width 0.02 + 0.005 = 0.189 m.
        assert!((w.track - 0.378).abs() < 1e-9, "{}", w.track);
        w.yaw_i = 1.0;
        Tracker::reset(&mut w);
        assert_eq!(w.yaw_i, 0.0);
        assert!(!Tracker::omnidirectional(&w));
    }
}
