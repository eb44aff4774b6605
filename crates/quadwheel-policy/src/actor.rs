//! The actors: a trained policy (or a scripted controller) with its observation and action maps,
//! turning proprioception and a command into joint targets once per control tick (50 Hz).

use crate::action::ActionMap;
use crate::obs::{locomotion_frame, recovery_frame, ObsNoise, ObsScales, Proprio, PROPRIO_OBS};
use quadwheel_rl::policy::Policy;
use quadwheel_robot::{JointTargets, RobotConfig, NUM_JOINTS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The project's control period (s): policies at 50 Hz.
pub const CONTROL_DT: f64 = 0.02;

/// Turns a body velocity command into joint targets, once per control tick.
pub trait Tracker {
    /// Joint targets for this tick, tracking `cmd` = (vx m/s, vy m/s, wz rad/s) in the body frame.
    fn targets(&mut self, p: &Proprio, cmd: [f64; 3]) -> JointTargets;
    /// Forget internal state (last action, integrators) at the start of an episode or after a fall.
    fn reset(&mut self);
    /// Restart any random stream (observation noise) from `seed`, at the start of each trial, so a
    /// trial's result does not depend on the trials before it. No-op for a noiseless tracker.
    fn reseed(&mut self, _seed: u64) {}
    /// Whether the tracker realises lateral velocity `vy` (an omnidirectional base). The
    /// navigation stack limits MPPI's `vy` when it does not.
    fn omnidirectional(&self) -> bool {
        true
    }
    /// The default joint pose that [`Proprio::joint_pos_rel`] is relative to.
    fn default_joint_pos(&self) -> [f64; NUM_JOINTS];
}

/// What the locomotion task's actor needs at run time: its observation noise and scales, the
/// command ranges it was trained within, and its action map.
#[derive(Debug, Clone, PartialEq)]
pub struct LocomotionSpec {
    /// Observation noise (drawn only when the actor is given a noise stream).
    pub noise: ObsNoise,
    /// Observation scales.
    pub scales: ObsScales,
    /// (vx, vy, wz) command ranges; commands are clamped into them.
    pub ranges: [[f64; 2]; 3],
    /// Action to joint targets.
    pub action: ActionMap,
}

/// A velocity tracker on a trained locomotion policy (mean action). With a noise stream
/// ([`LocomotionActor::with_obs_noise`]) it adds the task's training noise to what it observes, as
/// the onboard stack runs it: the shipped policy acts on noisy observations the way it was trained
/// to (measured on two generated offices, 5 trials each: 10 of 10 reach B with the noise, 8 of 10
/// without it, 2 collisions); without one it observes the readings as given.
#[derive(Clone)]
pub struct LocomotionActor {
    policy: Policy,
    spec: LocomotionSpec,
    default_q: [f64; NUM_JOINTS],
    limits: [[f64; 2]; NUM_JOINTS],
    last_action: [f32; NUM_JOINTS],
    obs: Vec<f32>,
    action: Vec<f32>,
    noise: Option<ChaCha8Rng>,
    /// Offer lateral motion to the planner.
    pub lateral: bool,
}

impl LocomotionActor {
    /// An actor for `robot` running `policy` (its layout already checked against the task's).
    pub fn new(policy: Policy, spec: LocomotionSpec, robot: &RobotConfig) -> Self {
        LocomotionActor {
            obs: vec![0.0; policy.obs_dim()],
            action: vec![0.0; policy.action_dim()],
            policy,
            spec,
            default_q: robot.default_joint_pos(),
            limits: robot.joint_limits(),
            last_action: [0.0; NUM_JOINTS],
            noise: None,
            lateral: false,
        }
    }

    /// The same actor adding the task's observation noise from a stream seeded with `seed`.
    pub fn with_obs_noise(mut self, seed: u64) -> Self {
        self.noise = Some(ChaCha8Rng::seed_from_u64(seed));
        self
    }

    /// The policy file's task record (the robot it was trained for).
    pub fn task_meta(&self) -> &quadwheel_rl::trainer::TaskMeta {
        self.policy.task_meta()
    }

    /// The action of the last tick (what the policy observes next as its last action).
    pub fn last_action(&self) -> &[f32; NUM_JOINTS] {
        &self.last_action
    }
}

impl Tracker for LocomotionActor {
    fn targets(&mut self, p: &Proprio, cmd: [f64; 3]) -> JointTargets {
        let r = &self.spec.ranges;
        let c: [f64; 3] = std::array::from_fn(|i| cmd[i].clamp(r[i][0], r[i][1]));
        locomotion_frame(
            p,
            &c,
            &self.last_action,
            &self.spec.noise,
            &self.spec.scales,
            self.noise.as_mut(),
            &mut self.obs,
        );
        self.policy.act(&self.obs, &mut self.action);
        self.last_action.copy_from_slice(&self.action[..NUM_JOINTS]);
        self.spec
            .action
            .targets(&self.action, &self.default_q, &self.limits)
    }

    fn reset(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
    }

    fn reseed(&mut self, seed: u64) {
        if self.noise.is_some() {
            self.noise = Some(ChaCha8Rng::seed_from_u64(seed));
        }
    }

    /// The policy's lateral tracking is measured by `eval tracking` (vy R^2); until it tracks vy,
    /// MPPI plans with (vx, wz) only.
    fn omnidirectional(&self) -> bool {
        self.lateral
    }

    fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        self.default_q
    }
}

/// Legs held at the default pose, wheels as a skid-steer base: wheel speed
/// `(vx -/+ w * track / 2) / wheel_radius` (left / right), `vy` ignored, where `w` is the
/// commanded yaw rate plus a PI correction on the measured yaw rate (the base gyro): a four-wheel
/// skid-steer must overcome the wheels' lateral friction before it turns at all (measured: a
/// commanded 0.13 rad/s turned the robot at ~0.02 rad/s open loop), so the yaw rate is closed.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelTracker {
    default_q: [f64; NUM_JOINTS],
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
    /// Period between `targets` calls (s): the control tick.
    pub dt: f64,
    /// The yaw-rate integrator (rad/s).
    pub yaw_i: f64,
}

impl WheelTracker {
    /// A tracker for `robot` at the project's 50 Hz control tick ([`CONTROL_DT`]; set `dt` for
    /// another): track from the leg geometry (hip + thigh offsets + the wheel's lateral offset on
    /// the calf, as the MJCF places it).
    pub fn new(robot: &RobotConfig) -> Self {
        let l = &robot.leg;
        let wheel_y =
            l.hip_offset[1] + l.thigh_offset_y + l.link_radius + robot.wheel.width / 2.0 + 0.005;
        Self {
            default_q: robot.default_joint_pos(),
            track: 2.0 * wheel_y,
            wheel_radius: robot.wheel.radius,
            yaw_kp: 3.0,
            yaw_ki: 10.0,
            speed_kp: 1.0,
            yaw_i_max: 6.0,
            dt: CONTROL_DT,
            yaw_i: 0.0,
        }
    }
}

impl Tracker for WheelTracker {
    fn targets(&mut self, p: &Proprio, cmd: [f64; 3]) -> JointTargets {
        let wz = p.base_ang_vel[2];
        let vx = p.base_lin_vel[0];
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
            leg_pos: std::array::from_fn(|i| self.default_q[i]),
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
    fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        self.default_q
    }
}

/// What the recovery task's actor needs at run time: observation noise and scales, the history
/// length, the action map, and the success test it was trained on (for the stack's RECOVER exit).
#[derive(Debug, Clone, PartialEq)]
pub struct RecoverySpec {
    /// Observation noise (drawn only when the actor is given a noise stream).
    pub noise: ObsNoise,
    /// Observation scales.
    pub scales: ObsScales,
    /// Past frames the actor also sees (0: the paper's 57-value actor).
    pub actor_history: usize,
    /// Action to joint targets.
    pub action: ActionMap,
    /// The clearance test's epsilon (m).
    pub epsilon: f64,
    /// The success test's rate gate on |angular velocity| (rad/s; 0: none).
    pub success_max_ang_vel: f64,
}

/// The fall-recovery policy (mean action) with its observation history and last action. The
/// navigation stack runs it without added noise (measured, `eval nav --trials 30 --push --seed 1`:
/// 29 of 30 reach B without, 27 of 30 with the task's training noise on top of the estimates).
#[derive(Clone)]
pub struct RecoveryActor {
    policy: Policy,
    spec: RecoverySpec,
    default_q: [f64; NUM_JOINTS],
    limits: [[f64; 2]; NUM_JOINTS],
    last_action: [f32; NUM_JOINTS],
    /// Past frames, most recent first; the first `history_len` are valid.
    history: Vec<f32>,
    history_len: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    noise: Option<ChaCha8Rng>,
}

impl RecoveryActor {
    /// An actor for `robot` running `policy` (its layout already checked against the task's).
    pub fn new(policy: Policy, spec: RecoverySpec, robot: &RobotConfig) -> Self {
        RecoveryActor {
            obs: vec![0.0; policy.obs_dim()],
            action: vec![0.0; policy.action_dim()],
            history: vec![0.0; spec.actor_history * PROPRIO_OBS],
            history_len: 0,
            policy,
            spec,
            default_q: robot.default_joint_pos(),
            limits: robot.joint_limits(),
            last_action: [0.0; NUM_JOINTS],
            noise: None,
        }
    }

    /// The same actor adding the task's observation noise from a stream seeded with `seed`.
    pub fn with_obs_noise(mut self, seed: u64) -> Self {
        self.noise = Some(ChaCha8Rng::seed_from_u64(seed));
        self
    }

    /// The policy file's task record (the robot it was trained for).
    pub fn task_meta(&self) -> &quadwheel_rl::trainer::TaskMeta {
        self.policy.task_meta()
    }

    /// The run-time settings.
    pub fn spec(&self) -> &RecoverySpec {
        &self.spec
    }

    /// The default joint pose the observation's joint positions are relative to.
    pub fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        self.default_q
    }

    /// Joint targets for this tick from the robot's proprioception.
    pub fn targets(&mut self, p: &Proprio) -> JointTargets {
        let k = recovery_frame(
            p,
            &self.last_action,
            &self.spec.noise,
            &self.spec.scales,
            self.noise.as_mut(),
            &mut self.obs,
        );
        for j in 0..self.spec.actor_history {
            let o = k * (j + 1);
            if j < self.history_len {
                self.obs[o..o + k].copy_from_slice(&self.history[j * k..(j + 1) * k]);
            } else {
                self.obs.copy_within(0..k, o);
            }
        }
        self.policy.act(&self.obs, &mut self.action);
        let h = self.spec.actor_history;
        if h > 0 {
            self.history.copy_within(0..(h - 1) * k, k);
            self.history[..k].copy_from_slice(&self.obs[..k]);
            self.history_len = (self.history_len + 1).min(h);
        }
        self.last_action.copy_from_slice(&self.action[..NUM_JOINTS]);
        self.spec
            .action
            .targets(&self.action, &self.default_q, &self.limits)
    }

    /// Restart the observation-noise stream (if the actor adds noise) from `seed`.
    pub fn reseed(&mut self, seed: u64) {
        if self.noise.is_some() {
            self.noise = Some(ChaCha8Rng::seed_from_u64(seed));
        }
    }

    /// Forget the last action and the history (at the start of each recovery).
    pub fn reset(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
        self.history_len = 0;
    }
}

/// The velocity tracker the robot drives with.
#[derive(Clone)]
pub enum TrackerKind {
    /// The learned locomotion policy.
    Legged(Box<LocomotionActor>),
    /// Legs locked, skid-steer wheels.
    Wheels(WheelTracker),
}

impl TrackerKind {
    fn get(&mut self) -> &mut dyn Tracker {
        match self {
            TrackerKind::Legged(a) => a.as_mut(),
            TrackerKind::Wheels(w) => w,
        }
    }
}

impl Tracker for TrackerKind {
    fn targets(&mut self, p: &Proprio, cmd: [f64; 3]) -> JointTargets {
        self.get().targets(p, cmd)
    }
    fn reset(&mut self) {
        self.get().reset()
    }
    fn reseed(&mut self, seed: u64) {
        self.get().reseed(seed)
    }
    fn omnidirectional(&self) -> bool {
        match self {
            TrackerKind::Legged(a) => a.omnidirectional(),
            TrackerKind::Wheels(w) => w.omnidirectional(),
        }
    }
    fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        match self {
            TrackerKind::Legged(a) => a.default_joint_pos(),
            TrackerKind::Wheels(w) => w.default_joint_pos(),
        }
    }
}

/// The policies the onboard stack runs: a velocity tracker while it navigates, the recovery
/// actor while it recovers (none: a fall cannot be recovered from).
#[derive(Clone)]
pub struct Policies {
    /// Tracks the controller's (vx, vy, wz).
    pub tracker: TrackerKind,
    /// Stands the robot up after a fall.
    pub recovery: Option<RecoveryActor>,
}

impl Policies {
    /// Joint targets tracking `cmd`.
    pub fn track(&mut self, p: &Proprio, cmd: [f64; 3]) -> JointTargets {
        self.tracker.targets(p, cmd)
    }
    /// Joint targets of the recovery actor, if there is one.
    pub fn recover(&mut self, p: &Proprio) -> Option<JointTargets> {
        self.recovery.as_mut().map(|r| r.targets(p))
    }
    /// Forget the tracker's state (after a fall, before it walks again).
    pub fn reset_tracker(&mut self) {
        self.tracker.reset();
    }
    /// Forget the recovery actor's state (before a recovery).
    pub fn reset_recovery(&mut self) {
        if let Some(r) = &mut self.recovery {
            r.reset();
        }
    }
    /// Restart both actors' observation-noise streams from `seed` (see [`Tracker::reseed`]).
    pub fn reseed(&mut self, seed: u64) {
        self.tracker.reseed(seed);
        if let Some(r) = &mut self.recovery {
            r.reseed(seed ^ 0x0b5e_7a71_0000_0000);
        }
    }
    /// The default joint pose both policies observe joint positions against.
    pub fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        self.tracker.default_joint_pos()
    }
}
