//! The fall-recovery task (paper Sec. II-A, Table I).
//!
//! - actor observations (57): base linear velocity, base angular velocity, projected gravity g_b,
//!   joint positions, joint velocities, last action, with the paper's uniform noise;
//! - critic observations (244): the same without noise plus the 187 privileged terrain heights;
//! - actions (16): leg position targets (default + 0.5 a), wheel velocity targets (1.0 a);
//! - rewards: r_dof_torq, r_dof_acc, r_action_rate, r_wheel_vel, r_orientation, r_joint_track,
//!   r_standing, weighted as the paper, scaled by the control dt as Isaac Lab does;
//! - success: the clearance test c = z + g_bz h* - mean z of feet in contact, |c| < eps, four
//!   feet in contact and g_bz <= -1 + eps/2; an episode ends on success or timeout;
//! - resets sample the fallen-pose dataset.

use crate::obs::{read_proprio, ObsNoise, ObsScales, Proprio};
use crate::poses::PoseDataset;
use crate::shard::{check_one_run, Shard, ShardHeader};
use crate::TaskError;
use quadwheel_rl::{
    EpisodeStats, PolicyLayout, SignedPermutation, StepResult, Symmetry, Term, VecEnv,
};
use quadwheel_robot::{NUM_JOINTS, NUM_LEG_JOINTS};
use quadwheel_sim::sensors::{height_scan, HeightScanConfig};
use quadwheel_sim::{RobotSim, SimWorld};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Reward weights (paper Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryRewards {
    pub dof_torq: f64,
    pub dof_acc: f64,
    pub action_rate: f64,
    pub wheel_vel: f64,
    pub orientation: f64,
    pub joint_track: f64,
    pub standing: f64,
    /// Ours, not in the paper's table (0: off): r_base_displacement, how far (m) the base has
    /// moved horizontally from where the episode started, beyond `displacement_free` (a get-up
    /// in place costs nothing), paid each tick. Why: the slow tail of the stairs row is the robot
    /// going over a step edge while it gets up and tumbling down the flight, which ends far from
    /// the start. (A speed penalty, |v_xy|^2, was tried first and dropped: it pays a slow get-up.)
    pub base_displacement: f64,
    /// Horizontal displacement (m) that r_base_displacement lets pass free.
    pub displacement_free: f64,
    /// Multiply every term by the control dt (Isaac Lab's convention).
    pub scale_by_dt: bool,
}

impl Default for RecoveryRewards {
    fn default() -> Self {
        RecoveryRewards {
            dof_torq: -1e-5,
            dof_acc: -2.5e-7,
            action_rate: -0.1,
            wheel_vel: -0.01,
            orientation: 0.5,
            joint_track: 1.0,
            standing: 50.0,
            base_displacement: 0.0,
            displacement_free: 0.3,
            scale_by_dt: true,
        }
    }
}

/// Number of reward terms: the paper's seven and our optional displacement penalty.
pub const NUM_REWARD_TERMS: usize = 8;

/// Names of the reward terms, in the order of [`reward_terms`].
pub const REWARD_TERMS: [&str; NUM_REWARD_TERMS] = [
    "r_dof_torq",
    "r_dof_acc",
    "r_action_rate",
    "r_wheel_vel",
    "r_orientation",
    "r_joint_track",
    "r_standing",
    "r_base_displacement",
];

/// The recovery task's settings (everything the paper leaves open is chosen here, in one place).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryConfig {
    pub episode_s: f64,
    /// Leg action scale around the default pose (paper: 0.5).
    pub leg_action_scale: f64,
    /// Wheel velocity action scale, rad/s per unit (paper: unit-scaled).
    pub wheel_action_scale: f64,
    pub action_clip: f64,
    /// Clearance tolerance epsilon (paper: 0.1).
    pub epsilon: f64,
    pub rewards: RecoveryRewards,
    pub noise: ObsNoise,
    pub scales: ObsScales,
    pub height_scan: HeightScanConfig,
    /// PPO bootstraps the value through a success end (a success is not the end of the robot's
    /// life: standing on would keep earning). Without it the agent is paid to avoid success.
    pub bootstrap_on_success: bool,
    /// Share of resets drawn in proportion to each terrain tile's recent failure rate; the rest
    /// are uniform over the dataset. 0 is the paper's uniform sampling. Our curriculum: the tiles the
    /// policy fails on (high stairs) are seen more often, and none is forgotten.
    pub reset_weighting: f64,
    /// Per-episode smoothing of each tile's success rate for `reset_weighting` (EMA weight).
    pub reset_ema: f64,
    /// Share of resets drawn per pose by its last outcome (prioritised start states, our curriculum,
    /// after prioritised level replay): weight = regret^2 with regret 1 for a failure and
    /// time to success / episode_s for a success; poses not yet tried weigh
    /// [`UNSEEN_POSE_WEIGHT`]. Drawn before `reset_weighting`, which applies to the rest. It aims at
    /// the slow successes too (mean time to success), which failure rates do not see.
    pub pose_weighting: f64,
    /// A success must hold: the success test has to pass on consecutive control ticks for this
    /// long (s) before the episode ends as a success; its time to success is the streak's first
    /// tick. 0 is the paper's test, one tick. Ours: a policy trained on the one-tick test learns to
    /// pass it mid-leap (base rising through the clearance band with four wheels still down, then
    /// airborne), which counts as a success but is no stand. In training the episode ends at the
    /// first streak: a success if it lasts the hold, a failure if it breaks; r_standing is paid on
    /// each of its ticks. In evaluation any streak that lasts the hold is a success.
    pub success_hold_s: f64,
    /// Curriculum on the hold (0: off, the hold is `success_hold_s` from the first iteration).
    /// Otherwise training starts at a one-tick hold and lengthens it by one tick whenever the
    /// training success rate (EMA over ~100 episodes) is above this share, at most every
    /// [`HOLD_CURRICULUM_MIN_EPISODES`] episodes, up to `success_hold_s`. Evaluation always
    /// holds the full `success_hold_s`.
    pub success_hold_curriculum: f64,
    /// Ours (0: off, the paper's test): the success test also needs the base to be nearly still,
    /// its linear speed (m/s, world frame) below this. A leap through the clearance band (base
    /// rising at > 1 m/s with four wheels still down) fails it; a stand passes. One tick is
    /// still enough, so the sparse r_standing stays as dense as the paper's.
    pub success_max_lin_vel: f64,
    /// Ours (0: off): likewise the base's angular speed (rad/s).
    pub success_max_ang_vel: f64,
    /// Ours (0: off, the paper's 57-value actor): the actor also sees its last this many
    /// [`PROPRIO_OBS`]-value observations, most recent first (as observed: noisy), after the
    /// current one; the critic's input is unchanged. Before a history is full its missing frames
    /// repeat the current one. Contact timing over a few ticks is what a blind actor can tell a
    /// step edge by.
    pub actor_history: usize,
}

/// Values in the actor's proprioceptive observation (paper Table I).
pub use quadwheel_policy::PROPRIO_OBS;
/// The most frames [`RecoveryConfig::actor_history`] accepts.
pub const MAX_ACTOR_HISTORY: usize = 16;

/// Episodes between two steps of [`RecoveryConfig::success_hold_curriculum`] at least.
pub const HOLD_CURRICULUM_MIN_EPISODES: u64 = 500;
/// EMA weight of one episode in the hold curriculum's success rate.
const HOLD_CURRICULUM_EMA: f64 = 0.01;

impl RecoveryConfig {
    /// What the actor needs at run time (observation, action map, success test), for
    /// [`quadwheel_policy::RecoveryActor`].
    pub fn actor_spec(&self) -> quadwheel_policy::RecoverySpec {
        quadwheel_policy::RecoverySpec {
            noise: self.noise.clone(),
            scales: self.scales.clone(),
            actor_history: self.actor_history,
            action: quadwheel_policy::ActionMap {
                clip: self.action_clip,
                leg_scale: self.leg_action_scale,
                hip_scale: None,
                wheel_scale: self.wheel_action_scale,
            },
            epsilon: self.epsilon,
            success_max_ang_vel: self.success_max_ang_vel,
        }
    }

    /// Consecutive control ticks the success test must pass (at least 1).
    pub fn success_hold_ticks(&self, control_dt: f64) -> u32 {
        ((self.success_hold_s / control_dt).round() as u32).max(1)
    }

    /// The task's success test on one tick: the paper's [`clearance`] test and, where set, the
    /// base speed gates (`success_max_lin_vel`, `success_max_ang_vel`).
    pub fn success_test(&self, sim: &RobotSim, h_star: f64) -> bool {
        self.success_test_failures(sim, h_star) == HoldBreaks::default()
    }

    /// Which parts of [`Self::success_test`] fail on this tick, as [`HoldBreaks`] counts of 0 or 1
    /// (several may fail at once; all zero exactly when the test passes). The first three are
    /// [`clearance`]'s test, the last the speed gates.
    pub fn success_test_failures(&self, sim: &RobotSim, h_star: f64) -> HoldBreaks {
        let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let speed_ok = (self.success_max_lin_vel <= 0.0
            || norm(sim.base_lin_vel_world()) < self.success_max_lin_vel)
            && (self.success_max_ang_vel <= 0.0
                || norm(sim.base_ang_vel()) < self.success_max_ang_vel);
        HoldBreaks {
            speed: usize::from(!speed_ok),
            ..clearance_failures(sim, h_star, self.epsilon).1
        }
    }

    /// The hold a run starts at: one tick under the hold curriculum, else the full hold.
    pub fn initial_hold_ticks(&self, control_dt: f64) -> u32 {
        if self.success_hold_curriculum > 0.0 {
            1
        } else {
            self.success_hold_ticks(control_dt)
        }
    }
}

/// Weight of a pose not yet tried under [`RecoveryConfig::pose_weighting`] (that of a success at
/// ~32 % of the episode, about 1.3 s of 4 s).
pub const UNSEEN_POSE_WEIGHT: f64 = 0.1;

impl Default for RecoveryConfig {
    fn default() -> Self {
        RecoveryConfig {
            episode_s: 4.0,
            leg_action_scale: 0.5,
            wheel_action_scale: 1.0,
            action_clip: 5.0,
            epsilon: 0.1,
            rewards: RecoveryRewards::default(),
            noise: ObsNoise::default(),
            scales: ObsScales::default(),
            height_scan: HeightScanConfig::default(),
            bootstrap_on_success: true,
            reset_weighting: 0.0,
            reset_ema: 0.05,
            pose_weighting: 0.0,
            success_hold_s: 0.0,
            success_hold_curriculum: 0.0,
            success_max_lin_vel: 0.0,
            success_max_ang_vel: 0.0,
            actor_history: 0,
        }
    }
}

/// Draws reset poses: uniformly over the dataset, or partly by tile failure rate
/// ([`RecoveryConfig::reset_weighting`]).
#[derive(Debug, Clone)]
pub struct ResetSampler {
    weighting: f64,
    /// Pose indices of each terrain tile.
    by_tile: Vec<Vec<usize>>,
    /// Smoothed success rate per tile (starts at 0.5).
    pub tile_success: Vec<f64>,
    /// Cumulative tile weights (failure rate, tiles without poses weigh 0).
    cdf: Vec<f64>,
    pose_weighting: f64,
    /// Per pose: regret of its last episode (NaN: not tried yet), see
    /// [`RecoveryConfig::pose_weighting`].
    pub pose_regret: Vec<f64>,
    /// Cumulative pose weights; empty when `pose_weighting` is 0.
    pose_cdf: Vec<f64>,
    pose_dirty: bool,
}

impl ResetSampler {
    pub fn new(poses: &PoseDataset, num_tiles: usize, weighting: f64) -> Self {
        let mut by_tile = vec![Vec::new(); num_tiles];
        for (i, p) in poses.poses.iter().enumerate() {
            if let Some(t) = by_tile.get_mut(p.tile as usize) {
                t.push(i);
            }
        }
        let mut s = ResetSampler {
            weighting: weighting.clamp(0.0, 1.0),
            by_tile,
            tile_success: vec![0.5; num_tiles],
            cdf: Vec::new(),
            pose_weighting: 0.0,
            pose_regret: vec![f64::NAN; poses.poses.len()],
            pose_cdf: Vec::new(),
            pose_dirty: false,
        };
        s.update_cdf();
        s
    }

    /// Draws this share of the resets per pose by its last outcome
    /// ([`RecoveryConfig::pose_weighting`]).
    pub fn with_pose_weighting(mut self, share: f64) -> Self {
        self.pose_weighting = share.clamp(0.0, 1.0);
        self.pose_dirty = true;
        self.update_cdf();
        self
    }

    /// Weight of pose `i` under the per-pose share.
    pub fn pose_weight(&self, i: usize) -> f64 {
        match self.pose_regret.get(i) {
            Some(r) if r.is_finite() => r * r,
            _ => UNSEEN_POSE_WEIGHT,
        }
    }

    /// A sampler with the given per-tile success rates (as restored from a checkpoint).
    pub fn with_success(
        poses: &PoseDataset,
        num_tiles: usize,
        weighting: f64,
        tile_success: Vec<f64>,
    ) -> Self {
        let mut s = Self::new(poses, num_tiles, weighting);
        if tile_success.len() == num_tiles {
            s.tile_success = tile_success;
            s.update_cdf();
        }
        s
    }

    /// Recomputes the tile weights from the success rates (after [`record`](Self::record)).
    pub fn update_cdf(&mut self) {
        let mut acc = 0.0;
        self.cdf = self
            .by_tile
            .iter()
            .zip(&self.tile_success)
            .map(|(t, s)| {
                if !t.is_empty() {
                    acc += (1.0 - s).max(0.0) + 1e-3;
                }
                acc
            })
            .collect();
        if self.pose_weighting > 0.0 && self.pose_dirty {
            let mut acc = 0.0;
            self.pose_cdf = (0..self.pose_regret.len())
                .map(|i| {
                    acc += self.pose_weight(i);
                    acc
                })
                .collect();
            self.pose_dirty = false;
        }
    }

    /// Records an episode's end on `tile`.
    pub fn record(&mut self, tile: usize, success: bool, ema: f64) {
        if let Some(s) = self.tile_success.get_mut(tile) {
            *s += ema * (success as u8 as f64 - *s);
        }
    }

    /// Records the outcome of an episode started from pose `i`: `time_frac` is the time to success
    /// over the episode length (ignored for a failure).
    pub fn record_pose(&mut self, i: usize, success: bool, time_frac: f64) {
        if let Some(r) = self.pose_regret.get_mut(i) {
            *r = if success {
                time_frac.clamp(0.0, 1.0)
            } else {
                1.0
            };
            self.pose_dirty = true;
        }
    }

    /// Index of the next reset pose.
    pub fn sample(&self, rng: &mut ChaCha8Rng, n_poses: usize) -> usize {
        if self.pose_weighting > 0.0 && rng.gen::<f64>() < self.pose_weighting {
            let total = self.pose_cdf.last().copied().unwrap_or(0.0);
            if total > 0.0 && self.pose_cdf.len() == n_poses {
                let u = rng.gen::<f64>() * total;
                return self.pose_cdf.partition_point(|&c| c <= u).min(n_poses - 1);
            }
        }
        if self.weighting <= 0.0 {
            return rng.gen_range(0..n_poses);
        }
        let total = self.cdf.last().copied().unwrap_or(0.0);
        if rng.gen::<f64>() >= self.weighting || total <= 0.0 {
            return rng.gen_range(0..n_poses);
        }
        let u = rng.gen::<f64>() * total;
        let tile = self
            .cdf
            .partition_point(|&c| c <= u)
            .min(self.cdf.len() - 1);
        let t = &self.by_tile[tile];
        if t.is_empty() {
            return rng.gen_range(0..n_poses);
        }
        t[rng.gen_range(0..t.len())]
    }
}

/// The paper's clearance metric and success test. Returns (c, success).
pub fn clearance(sim: &RobotSim, h_star: f64, epsilon: f64) -> (Option<f64>, bool) {
    let (c, failures) = clearance_failures(sim, h_star, epsilon);
    (c, failures == HoldBreaks::default())
}

/// [`clearance`]'s c and which parts of its test fail (`speed` always 0): |c| < epsilon (c is
/// None with no foot in contact), exactly four feet in contact, g_bz <= -1 + epsilon / 2.
fn clearance_failures(sim: &RobotSim, h_star: f64, epsilon: f64) -> (Option<f64>, HoldBreaks) {
    let gz = sim.projected_gravity()[2];
    let c = sim
        .contacts
        .mean_contact_foot_z()
        .map(|zf| sim.base_pos()[2] + gz * h_star - zf);
    let failures = HoldBreaks {
        clearance: usize::from(!c.is_some_and(|c| c.is_finite() && c.abs() < epsilon)),
        contacts: usize::from(sim.contacts.feet_in_contact() != 4),
        orientation: usize::from(gz.is_nan() || gz > -1.0 + epsilon / 2.0),
        speed: 0,
    };
    (c, failures)
}

/// Per-env state.
pub struct RecoveryEnvState {
    pub sim: RobotSim,
    /// Observation noise is drawn from (noise_seed, control step count): observing is a pure
    /// function of the state, so the trainer may observe again after a resume.
    pub noise_seed: u64,
    pub noise_step: u64,
    pub rng: ChaCha8Rng,
    pub last_action: [f32; NUM_JOINTS],
    pub step: u32,
    pub ret: f32,
    pub term_sums: [f32; NUM_REWARD_TERMS],
    pub pose_index: usize,
    /// Consecutive control ticks the success test has passed (see `success_hold_s`).
    pub success_streak: u32,
    /// The actor's past observations, most recent first (`actor_history` frames of
    /// [`PROPRIO_OBS`]); the first `history_len` are valid.
    pub history: Vec<f32>,
    pub history_len: usize,
}

impl RecoveryEnvState {
    /// A fresh state on `sim`: no last action, no history, step 0.
    pub fn new(sim: RobotSim, noise_seed: u64, rng: ChaCha8Rng) -> Self {
        RecoveryEnvState {
            sim,
            noise_seed,
            noise_step: 0,
            rng,
            last_action: [0.0; NUM_JOINTS],
            step: 0,
            ret: 0.0,
            term_sums: [0.0; NUM_REWARD_TERMS],
            pose_index: 0,
            success_streak: 0,
            history: Vec::new(),
            history_len: 0,
        }
    }

    /// Starts a new episode's observations: no last action, no history.
    pub fn clear_memory(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
        self.history_len = 0;
    }

    /// Pushes the actor's current observation (the frame [`write_obs`] gives now) into the history;
    /// call it once per control step, after the policy has acted on that observation and before
    /// the step. Nothing without `actor_history`.
    pub fn record_history(&mut self, cfg: &RecoveryConfig, default_q: &[f64; NUM_JOINTS]) {
        let k = cfg.actor_history;
        if k == 0 {
            return;
        }
        self.history.resize(k * PROPRIO_OBS, 0.0);
        self.history
            .copy_within(0..(k - 1) * PROPRIO_OBS, PROPRIO_OBS);
        let mut frame = [0.0f32; PROPRIO_OBS];
        actor_frame(self, cfg, default_q, &mut frame);
        self.history[..PROPRIO_OBS].copy_from_slice(&frame);
        self.history_len = (self.history_len + 1).min(k);
    }
}

/// Reward terms of one step, unweighted (paper formulas, then ours). `start_xy` is the base's
/// horizontal position at the episode's start (for r_base_displacement).
pub fn reward_terms(
    sim: &RobotSim,
    start_xy: [f64; 2],
    action: &[f32],
    last: &[f32],
    h_star: f64,
    cfg: &RecoveryConfig,
    default_q: &[f64; NUM_JOINTS],
) -> [f64; NUM_REWARD_TERMS] {
    let tau2: f64 = sim.torques.iter().map(|t| t * t).sum();
    let acc2: f64 = sim.joint_acc().iter().map(|a| a * a).sum();
    let rate: f64 = action
        .iter()
        .zip(last)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum();
    let qd = sim.joint_vel();
    let wheel: f64 = qd[NUM_LEG_JOINTS..].iter().map(|v| v.abs()).sum();
    let gz = sim.projected_gravity()[2].clamp(-1.0, 1.0);
    let orientation = (-gz - 1.0).exp();
    let q = sim.joint_pos();
    let l1: f64 = (0..NUM_LEG_JOINTS)
        .map(|i| (q[i] - default_q[i]).abs())
        .sum();
    let joint_track = if gz < -0.75 { (-l1).exp() } else { 0.0 };
    // r_standing: the paper's clearance + contacts condition. Its table gates g_bz at -1 + eps, its
    // success test at -1 + eps/2; we grant the bonus on the success test itself, so the sparse bonus
    // is paid once, at the success that ends the episode. With the looser gate a policy can hover
    // tilted between the two thresholds and collect +50 every step without ever succeeding (seen
    // here after ~300 iterations).
    let standing = cfg.success_test(sim, h_star) as u8 as f64;
    let p = sim.base_pos();
    let moved = (p[0] - start_xy[0]).hypot(p[1] - start_xy[1]);
    let displacement = (moved - cfg.rewards.displacement_free).max(0.0);
    [
        tau2,
        acc2,
        rate,
        wheel,
        orientation,
        joint_track,
        standing,
        displacement,
    ]
}

/// The vectorised recovery environment.
pub struct RecoveryEnv {
    pub cfg: RecoveryConfig,
    pub world: SimWorld,
    pub poses: Arc<PoseDataset>,
    pub envs: Vec<RecoveryEnvState>,
    pool: rayon::ThreadPool,
    h_star: f64,
    default_q: [f64; NUM_JOINTS],
    max_steps: u32,
    /// Results of the last step per env: (reward, done, time_out, success, episode stats).
    scratch: Vec<StepScratch>,
    pub unstable_resets: u64,
    pub sampler: ResetSampler,
    /// Consecutive ticks a success must hold now (the curriculum's current step).
    pub hold_ticks: u32,
    /// The hold curriculum's success-rate EMA and the episodes since its last step.
    hold_ema: f64,
    episodes_since_hold: u64,
}

#[derive(Debug, Clone, Default)]
struct StepScratch {
    reward: f32,
    done: bool,
    time_out: bool,
    episode: Option<EpisodeStats>,
    /// (tile, pose, success, time to success / episode length) of an episode that ended this step.
    finished: Option<(usize, usize, bool, f64)>,
}

pub fn recovery_layout(cfg: &RecoveryConfig) -> PolicyLayout {
    let proprio = vec![
        Term::new("base_lin_vel", 3),
        Term::new("base_ang_vel", 3),
        Term::new("projected_gravity", 3),
        Term::new("joint_pos", NUM_JOINTS),
        Term::new("joint_vel", NUM_JOINTS),
        Term::new("last_action", NUM_JOINTS),
    ];
    let mut critic = proprio.clone();
    critic.push(Term::new("height_scan", cfg.height_scan.len()));
    let mut actor = proprio;
    for j in 1..=cfg.actor_history {
        actor.push(Term::new(&format!("history_{j}"), PROPRIO_OBS));
    }
    PolicyLayout {
        obs_terms: actor,
        critic_obs_terms: critic,
        action_terms: vec![
            Term::new("leg_pos", NUM_LEG_JOINTS),
            Term::new("wheel_vel", 4),
        ],
    }
}

impl RecoveryEnv {
    /// The hold curriculum's step after an episode's end (in env order: deterministic).
    fn record_hold(&mut self, success: bool) {
        let threshold = self.cfg.success_hold_curriculum;
        let target = self.cfg.success_hold_ticks(self.world.physics.control_dt());
        if threshold <= 0.0 || self.hold_ticks >= target {
            return;
        }
        let x = f64::from(u8::from(success));
        self.hold_ema += HOLD_CURRICULUM_EMA * (x - self.hold_ema);
        self.episodes_since_hold += 1;
        if self.hold_ema > threshold && self.episodes_since_hold >= HOLD_CURRICULUM_MIN_EPISODES {
            self.hold_ticks += 1;
            self.episodes_since_hold = 0;
            tracing::info!(
                hold_ticks = self.hold_ticks,
                hold_s = f64::from(self.hold_ticks) * self.world.physics.control_dt(),
                success_ema = self.hold_ema,
                "success hold lengthened"
            );
        }
    }

    pub fn new(
        cfg: RecoveryConfig,
        world: SimWorld,
        poses: Arc<PoseDataset>,
        num_envs: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, TaskError> {
        if poses.poses.is_empty() {
            return Err(TaskError::Config {
                origin: "recovery".into(),
                msg: "the pose dataset is empty".into(),
            });
        }
        let h_star = world.robot.nominal_base_height();
        let default_q = world.robot.default_joint_pos();
        let max_steps = (cfg.episode_s / world.physics.control_dt()).round() as u32;
        let hold_ticks = cfg.initial_hold_ticks(world.physics.control_dt());
        let num_tiles = match world.ground.as_ref() {
            quadwheel_sim::Ground::Terrain(t) => t.tiles.len(),
            _ => 0,
        };
        let sampler = ResetSampler::new(&poses, num_tiles, cfg.reset_weighting)
            .with_pose_weighting(cfg.pose_weighting);
        let mut envs = Vec::with_capacity(num_envs);
        for i in 0..num_envs {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(i as u64 + 1);
            envs.push(RecoveryEnvState::new(
                world.make_sim()?,
                seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(i as u64 + 1)),
                rng,
            ));
        }
        let mut env = RecoveryEnv {
            cfg,
            world,
            poses,
            envs,
            pool: quadwheel_sim::vec::thread_pool(threads),
            h_star,
            default_q,
            max_steps,
            scratch: vec![StepScratch::default(); num_envs],
            unstable_resets: 0,
            sampler,
            hold_ticks,
            hold_ema: 0.0,
            episodes_since_hold: 0,
        };
        let poses = env.poses.clone();
        for e in env.envs.iter_mut() {
            reset_env(e, &poses, &env.sampler);
        }
        Ok(env)
    }

    pub fn h_star(&self) -> f64 {
        self.h_star
    }
}

fn reset_env(e: &mut RecoveryEnvState, poses: &PoseDataset, sampler: &ResetSampler) {
    let i = sampler.sample(&mut e.rng, poses.poses.len());
    let p = &poses.poses[i];
    // Poses were validated against this model when loaded; a size mismatch cannot happen here.
    let _ = e.sim.set_state(&p.qpos, &p.qvel);
    e.pose_index = i;
    e.clear_memory();
    e.step = 0;
    e.ret = 0.0;
    e.term_sums = [0.0; NUM_REWARD_TERMS];
    e.success_streak = 0;
}

/// The proprioceptive block (paper Table I, 57 values), as [`quadwheel_policy::obs::recovery_frame`]
/// writes it with the task's noise and scales. Returns the number of values written.
fn proprio_obs(
    p: &Proprio,
    last_action: &[f32; NUM_JOINTS],
    cfg: &RecoveryConfig,
    noise: Option<&mut ChaCha8Rng>,
    out: &mut [f32],
) -> usize {
    quadwheel_policy::obs::recovery_frame(p, last_action, &cfg.noise, &cfg.scales, noise, out)
}

/// The observation noise of this control step: a pure function of (noise_seed, noise_step), so
/// every reader of the step's observation draws the same noise.
fn obs_noise(e: &RecoveryEnvState) -> ChaCha8Rng {
    let mut noise = ChaCha8Rng::seed_from_u64(e.noise_seed);
    noise.set_stream(e.noise_step);
    noise
}

/// The actor's current proprioceptive frame, as [`write_obs`] writes it (the same noise draws).
fn actor_frame(
    e: &RecoveryEnvState,
    cfg: &RecoveryConfig,
    default_q: &[f64; NUM_JOINTS],
    out: &mut [f32; PROPRIO_OBS],
) {
    let p = read_proprio(&e.sim, default_q);
    proprio_obs(&p, &e.last_action, cfg, Some(&mut obs_noise(e)), out);
}

/// Writes the actor (noisy, then its history when `actor_history` is set) and critic (clean +
/// height scan) observations of one env.
pub fn write_obs(
    e: &mut RecoveryEnvState,
    cfg: &RecoveryConfig,
    world: &SimWorld,
    default_q: &[f64; NUM_JOINTS],
    obs: &mut [f32],
    critic: &mut [f32],
) {
    let p = read_proprio(&e.sim, default_q);
    let n = &cfg.noise;
    let mut noise = obs_noise(e);
    let k = proprio_obs(&p, &e.last_action, cfg, Some(&mut noise), obs);
    for j in 0..cfg.actor_history {
        let o = k * (j + 1);
        if j < e.history_len {
            obs[o..o + k].copy_from_slice(&e.history[j * k..(j + 1) * k]);
        } else {
            obs.copy_within(0..k, o);
        }
    }
    // Critic: the same terms without noise, then the privileged height scan.
    let c = proprio_obs(&p, &e.last_action, cfg, None, critic);
    let scan = &mut critic[c..c + cfg.height_scan.len()];
    height_scan(
        &cfg.height_scan,
        &world.ground,
        e.sim.base_pos(),
        e.sim.yaw(),
        scan,
    );
    if n.enabled && n.height_scan > 0.0 {
        for v in scan.iter_mut() {
            *v += noise.gen_range(-n.height_scan..=n.height_scan);
        }
    }
}

pub use quadwheel_policy::action::action_to_targets;

/// The robot's left-right mirror on the 16 joints (project order): FL <-> FR and RL <-> RR; hip
/// abduction (axis x) changes sign, hip flexion, knee and wheel (axis y) keep it.
pub fn joint_mirror() -> SignedPermutation {
    const PARTNER: [usize; 4] = [1, 0, 3, 2];
    let mut index = vec![0; NUM_JOINTS];
    let mut sign = vec![1.0; NUM_JOINTS];
    for leg in 0..4 {
        for j in 0..3 {
            index[3 * leg + j] = 3 * PARTNER[leg] + j;
        }
        sign[3 * leg] = -1.0;
        index[NUM_LEG_JOINTS + leg] = NUM_LEG_JOINTS + PARTNER[leg];
    }
    SignedPermutation { index, sign }
}

/// The recovery task's mirror in the robot's x-z plane (for `symmetry_augmentation`): velocities,
/// gravity and joints as the reflection maps them (a linear vector keeps x and z and negates y; an
/// angular one, a pseudovector, negates x and z), the height scan with its lateral index reversed.
pub fn recovery_symmetry(cfg: &RecoveryConfig) -> Symmetry {
    let joints = joint_mirror();
    let mut index = Vec::new();
    let mut sign = Vec::new();
    let push_vec3 = |index: &mut Vec<usize>, sign: &mut Vec<f32>, s: [f32; 3]| {
        let base = index.len();
        index.extend([base, base + 1, base + 2]);
        sign.extend(s);
    };
    let linear = [1.0, -1.0, 1.0];
    let angular = [-1.0, 1.0, -1.0];
    push_vec3(&mut index, &mut sign, linear); // base_lin_vel
    push_vec3(&mut index, &mut sign, angular); // base_ang_vel
    push_vec3(&mut index, &mut sign, linear); // projected_gravity
    for _ in 0..3 {
        // joint_pos, joint_vel, last_action
        let base = index.len();
        index.extend(joints.index.iter().map(|&i| base + i));
        sign.extend(&joints.sign);
    }
    // The actor's history frames mirror as its current frame does.
    let (mut actor_index, mut actor_sign) = (index.clone(), sign.clone());
    for j in 1..=cfg.actor_history {
        let base = j * PROPRIO_OBS;
        actor_index.extend(index.iter().map(|&i| base + i));
        actor_sign.extend(&sign);
    }
    let obs = SignedPermutation {
        index: actor_index,
        sign: actor_sign,
    };
    let (nx, ny) = (cfg.height_scan.nx, cfg.height_scan.ny);
    let base = index.len();
    for ix in 0..nx {
        for iy in 0..ny {
            index.push(base + ix * ny + (ny - 1 - iy));
            sign.push(1.0);
        }
    }
    Symmetry {
        obs,
        critic_obs: SignedPermutation { index, sign },
        action: joints,
    }
}

impl VecEnv for RecoveryEnv {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn symmetry(&self) -> Option<Symmetry> {
        Some(recovery_symmetry(&self.cfg))
    }

    fn layout(&self) -> PolicyLayout {
        recovery_layout(&self.cfg)
    }

    fn episode_extra_names(&self) -> Vec<String> {
        REWARD_TERMS.iter().map(|s| s.to_string()).collect()
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        let mut w = crate::StateBytes::default();
        w.put_u64(self.envs.len() as u64);
        for e in &self.envs {
            w.put_f64s(&e.sim.snapshot());
            w.put_rng(&e.rng);
            w.put_f32s(&e.last_action);
            w.put_f32s(&e.term_sums);
            w.put_f64s(&[
                e.step as f64,
                e.ret as f64,
                e.pose_index as f64,
                e.noise_step as f64,
            ]);
        }
        w.put_f64s(&self.sampler.tile_success);
        w.put_f64s(&self.sampler.pose_regret);
        let streaks: Vec<f64> = self.envs.iter().map(|e| e.success_streak as f64).collect();
        w.put_f64s(&streaks);
        w.put_f64s(&[
            f64::from(self.hold_ticks),
            self.hold_ema,
            self.episodes_since_hold as f64,
        ]);
        for e in &self.envs {
            w.put_u64(e.history_len as u64);
            w.put_f32s(&e.history);
        }
        Some(w.bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), String> {
        let mut r = crate::StateBytes::from_bytes(state);
        if r.u64()? as usize != self.envs.len() {
            return Err("env state holds another number of envs".into());
        }
        for e in self.envs.iter_mut() {
            e.sim.restore(&r.f64s()?).map_err(|x| x.to_string())?;
            e.rng = r.rng()?;
            r.f32s_into(&mut e.last_action)?;
            // Checkpoints from before r_base_displacement hold the paper's seven sums.
            let sums = r.f64s()?;
            if sums.len() != NUM_REWARD_TERMS && sums.len() != NUM_REWARD_TERMS - 1 {
                return Err(format!(
                    "env state: expected {NUM_REWARD_TERMS} reward sums, found {}",
                    sums.len()
                ));
            }
            e.term_sums = [0.0; NUM_REWARD_TERMS];
            for (o, x) in e.term_sums.iter_mut().zip(sums) {
                *o = x as f32;
            }
            let v = r.f64s()?;
            if v.len() != 4 {
                return Err("env state corrupt".into());
            }
            (e.step, e.ret, e.pose_index, e.noise_step) =
                (v[0] as u32, v[1] as f32, v[2] as usize, v[3] as u64);
        }
        // Checkpoints from before the reset curriculum end here; theirs starts afresh.
        if !r.at_end() {
            let ts = r.f64s()?;
            if ts.len() != self.sampler.tile_success.len() {
                return Err("env state holds another number of terrain tiles".into());
            }
            self.sampler.tile_success = ts;
            self.sampler.update_cdf();
        }
        // Checkpoints from before the per-pose curriculum end here, and a run resumed on another pose
        // dataset has other poses: in both the per-pose record starts afresh.
        if !r.at_end() {
            let pr = r.f64s()?;
            if pr.len() == self.sampler.pose_regret.len() {
                self.sampler.pose_regret = pr;
                self.sampler.pose_dirty = true;
                self.sampler.update_cdf();
            }
        }
        // Checkpoints from before the success hold end here: their streaks start at 0.
        if !r.at_end() {
            let streaks = r.f64s()?;
            if streaks.len() != self.envs.len() {
                return Err("env state corrupt (success streaks)".into());
            }
            for (e, k) in self.envs.iter_mut().zip(streaks) {
                e.success_streak = k as u32;
            }
        }
        // The hold curriculum's state; a run resumed under another hold setting takes that one's.
        self.hold_ticks = self.cfg.initial_hold_ticks(self.world.physics.control_dt());
        if !r.at_end() {
            let h = r.f64s()?;
            if h.len() != 3 {
                return Err("env state corrupt (success hold)".into());
            }
            if self.cfg.success_hold_curriculum > 0.0 {
                let target = self.cfg.success_hold_ticks(self.world.physics.control_dt());
                self.hold_ticks = (h[0] as u32).clamp(1, target);
                (self.hold_ema, self.episodes_since_hold) = (h[1], h[2] as u64);
            }
        }
        // Checkpoints from before the actor history (or without one) end here: no history yet.
        if !r.at_end() {
            let k = self.cfg.actor_history * PROPRIO_OBS;
            for e in self.envs.iter_mut() {
                let len = r.u64()? as usize;
                let h = r.f64s()?;
                if h.len() == k {
                    e.history = h.into_iter().map(|x| x as f32).collect();
                    e.history_len = len.min(self.cfg.actor_history);
                } else {
                    e.history_len = 0;
                }
            }
        }
        // Resumed on a smaller pose dataset (e.g. a 100,000-drop run continued on the first
        // 16,220): an episode begun from a pose the new dataset does not hold starts afresh from
        // one it does, so that its end is recorded against a pose that exists.
        let (poses, sampler) = (&self.poses, &self.sampler);
        let mut restarted = 0;
        for e in self.envs.iter_mut() {
            if e.pose_index >= poses.poses.len() {
                reset_env(e, poses, sampler);
                restarted += 1;
            }
        }
        if restarted > 0 {
            tracing::info!(
                restarted,
                poses = poses.poses.len(),
                "resumed on a smaller pose dataset: episodes from poses it lacks start afresh"
            );
        }
        Ok(())
    }

    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        let layout = recovery_layout(&self.cfg);
        let (od, cd) = (layout.obs_dim(), layout.critic_obs_dim());
        let (cfg, world, dq) = (&self.cfg, &self.world, &self.default_q);
        self.pool.install(|| {
            use rayon::prelude::*;
            self.envs
                .par_iter_mut()
                .zip(obs.par_chunks_mut(od).zip(critic_obs.par_chunks_mut(cd)))
                .for_each(|(e, (o, c))| write_obs(e, cfg, world, dq, o, c));
        });
    }

    fn step(&mut self, actions: &[f32], out: &mut StepResult) {
        let ad = NUM_JOINTS;
        let cfg = &self.cfg;
        let (h_star, dq, max_steps) = (self.h_star, self.default_q, self.max_steps);
        let limits = self.world.robot.joint_limits();
        let dt = self.world.physics.control_dt();
        let hold = self.hold_ticks;
        let poses = self.poses.clone();
        let sampler = &self.sampler;
        let w = &cfg.rewards;
        let weights = [
            w.dof_torq,
            w.dof_acc,
            w.action_rate,
            w.wheel_vel,
            w.orientation,
            w.joint_track,
            w.standing,
            w.base_displacement,
        ];
        let scale = if w.scale_by_dt { dt } else { 1.0 };
        self.pool.install(|| {
            use rayon::prelude::*;
            self.envs
                .par_iter_mut()
                .zip(actions.par_chunks(ad))
                .zip(self.scratch.par_iter_mut())
                .for_each(|((e, a), s)| {
                    e.record_history(cfg, &dq);
                    let targets = action_to_targets(
                        a,
                        cfg.action_clip,
                        cfg.leg_action_scale,
                        cfg.wheel_action_scale,
                        &dq,
                        &limits,
                    );
                    let stable = e.sim.control_step(&targets);
                    e.step += 1;
                    e.noise_step += 1;
                    if !stable {
                        // Unstable physics: end the episode (as a timeout, no blame), reset, count it.
                        e.sim.unstable_resets += 1;
                        *s = StepScratch {
                            reward: 0.0,
                            done: true,
                            time_out: true,
                            episode: None,
                            finished: None,
                        };
                        reset_env(e, &poses, sampler);
                        return;
                    }
                    let q0 = &poses.poses[e.pose_index].qpos;
                    let terms =
                        reward_terms(&e.sim, [q0[0], q0[1]], a, &e.last_action, h_star, cfg, &dq);
                    // r_standing is the tick's test (the reward table's indicator), paid on each
                    // tick it passes. With a hold the episode ends at the first streak: a success
                    // if it lasts the hold, else a failure (terminal) on the tick it breaks, so a
                    // stand cut short still earns its ticks but a leap cannot pass the test again
                    // and again. (Paid once at the held success, a 4050 resumed under a five-tick
                    // hold lost every success within 100 iterations, and its get-up with them;
                    // paid per tick with the episode going on, it learned to hop through the test
                    // ~20 times an episode, success 2-10 %.)
                    let broken = e.success_streak > 0 && terms[6] == 0.0;
                    e.success_streak = if terms[6] > 0.0 {
                        e.success_streak + 1
                    } else {
                        0
                    };
                    let success = e.success_streak >= hold;
                    let mut r = 0.0;
                    for k in 0..NUM_REWARD_TERMS {
                        let v = weights[k] * terms[k] * scale;
                        e.term_sums[k] += v as f32;
                        r += v;
                    }
                    e.last_action.copy_from_slice(a);
                    // Time to success: the first tick of the held streak.
                    let success_step = e.step + 1 - e.success_streak.min(e.step);
                    let time_out = e.step >= max_steps && !broken;
                    let done = success || broken || time_out;
                    e.ret += r as f32;
                    let mut episode = None;
                    let mut finished = None;
                    if done {
                        finished = Some((
                            poses.poses[e.pose_index].tile as usize,
                            e.pose_index,
                            success,
                            success_step as f64 / max_steps as f64,
                        ));
                        let mut extras = e.term_sums.to_vec();
                        extras.push(if success {
                            success_step as f32 * dt as f32
                        } else {
                            f32::NAN
                        });
                        episode = Some(EpisodeStats {
                            ret: e.ret,
                            length: e.step,
                            success: Some(success),
                            extras,
                        });
                        reset_env(e, &poses, sampler);
                    }
                    *s = StepScratch {
                        reward: r as f32,
                        done,
                        time_out: time_out || (success && cfg.bootstrap_on_success),
                        episode,
                        finished,
                    };
                });
        });
        out.episodes.clear();
        let mut finished_successes = Vec::new();
        for (i, s) in self.scratch.iter_mut().enumerate() {
            out.rewards[i] = s.reward;
            out.dones[i] = s.done;
            out.time_outs[i] = s.time_out;
            if let Some(ep) = s.episode.take() {
                out.episodes.push(ep);
            }
            // In env order after the parallel step: the same numbers for any thread count.
            if let Some((tile, pose, success, time_frac)) = s.finished.take() {
                self.sampler.record(tile, success, self.cfg.reset_ema);
                self.sampler.record_pose(pose, success, time_frac);
                finished_successes.push(success);
            }
        }
        for success in finished_successes {
            self.record_hold(success);
        }
        if self.cfg.reset_weighting > 0.0 || self.cfg.pose_weighting > 0.0 {
            self.sampler.update_cdf();
        }
        self.unstable_resets = self.envs.iter().map(|e| e.sim.unstable_resets).sum();
    }
}

/// Everything `quadwheel train recovery` needs, in one TOML file (`configs/recovery.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecoveryTrainConfig {
    pub num_envs: usize,
    pub terrain: quadwheel_sim::TerrainConfig,
    pub physics: quadwheel_sim::PhysicsConfig,
    pub task: RecoveryConfig,
    pub drop: crate::poses::DropConfig,
    pub ppo: quadwheel_rl::PpoConfig,
}

impl Default for RecoveryTrainConfig {
    fn default() -> Self {
        RecoveryTrainConfig {
            num_envs: 256,
            terrain: quadwheel_sim::TerrainConfig::default(),
            physics: quadwheel_sim::PhysicsConfig::default(),
            task: RecoveryConfig::default(),
            drop: crate::poses::DropConfig::default(),
            ppo: quadwheel_rl::PpoConfig::default(),
        }
    }
}

impl RecoveryTrainConfig {
    pub fn from_file(path: &std::path::Path) -> Result<Self, TaskError> {
        let cfg: Self = crate::config::load_layered(path)?;
        cfg.validate().map_err(|msg| TaskError::Config {
            origin: path.display().to_string(),
            msg,
        })?;
        Ok(cfg)
    }

    /// Checks the values a TOML file can get wrong, naming the field.
    pub fn validate(&self) -> Result<(), String> {
        let (t, d) = (&self.terrain, &self.drop);
        let checks: [(bool, String); 13] = [
            (self.num_envs > 0, "num_envs must be at least 1".into()),
            (
                self.task.epsilon > 0.0 && self.task.epsilon <= 2.0,
                format!(
                    "task.epsilon must be in (0, 2] (the clearance tolerance, m; the orientation \
                     test is g_bz <= -1 + epsilon / 2), got {}",
                    self.task.epsilon
                ),
            ),
            (
                self.task.actor_history <= MAX_ACTOR_HISTORY,
                format!(
                    "task.actor_history must be at most {MAX_ACTOR_HISTORY} frames, got {}",
                    self.task.actor_history
                ),
            ),
            (
                self.task.success_max_lin_vel >= 0.0 && self.task.success_max_ang_vel >= 0.0,
                format!(
                    "task.success_max_lin_vel and success_max_ang_vel must be >= 0 (0: off), got {} and {}",
                    self.task.success_max_lin_vel, self.task.success_max_ang_vel
                ),
            ),
            (
                (0.0..self.task.episode_s).contains(&self.task.success_hold_s),
                format!(
                    "task.success_hold_s must be in [0, episode_s), got {}",
                    self.task.success_hold_s
                ),
            ),
            (
                (0.0..1.0).contains(&self.task.success_hold_curriculum),
                format!(
                    "task.success_hold_curriculum must be a success share in [0, 1), got {}",
                    self.task.success_hold_curriculum
                ),
            ),
            (
                t.tile_size > 0.0 && t.rows > 0 && !t.columns.is_empty(),
                "terrain: tile_size must be > 0, rows and columns non-empty".into(),
            ),
            (
                t.step_width > 0.0 && t.platform >= 0.0 && t.border >= 0.0,
                "terrain: step_width must be > 0, platform and border >= 0".into(),
            ),
            (
                t.platform + 2.0 * t.border < t.tile_size,
                format!(
                    "terrain: platform ({}) + 2 x border ({}) leaves no room for steps in a {} m tile",
                    t.platform, t.border, t.tile_size
                ),
            ),
            (
                self.task.episode_s > 0.0,
                format!("task.episode_s must be > 0, got {}", self.task.episode_s),
            ),
            (
                d.min_height >= 0.0 && d.min_height <= d.max_height,
                format!(
                    "drop: need 0 <= min_height <= max_height, got {} and {}",
                    d.min_height, d.max_height
                ),
            ),
            (
                d.spread >= 0.0 && d.spread <= t.tile_size / 2.0,
                format!(
                    "drop.spread ({}) must be in [0, tile_size / 2 = {}]: drops stay on their tile",
                    d.spread,
                    t.tile_size / 2.0
                ),
            ),
            (
                d.max_settle_s > 0.0 && d.settle_speed > 0.0,
                "drop: max_settle_s and settle_speed must be > 0".into(),
            ),
        ];
        match checks.into_iter().find(|(ok, _)| !ok) {
            Some((_, msg)) => Err(msg),
            None => Ok(()),
        }
    }

    /// The terrain world the task runs on.
    pub fn world(&self, robot: quadwheel_robot::RobotConfig) -> Result<SimWorld, TaskError> {
        let terrain = quadwheel_sim::Terrain::generate(&self.terrain);
        Ok(SimWorld::new(
            robot,
            quadwheel_sim::Ground::Terrain(terrain),
            self.physics.clone(),
        )?)
    }
}

/// Result of evaluating recovery on one terrain kind.
#[derive(Debug, Clone, Serialize)]
pub struct RecoveryEvalRow {
    pub terrain: String,
    pub trials: usize,
    pub success_rate: f64,
    /// Mean time to success over successful trials, s.
    pub mean_time_s: f64,
    /// 95 % confidence interval of `success_rate` (Wilson score interval), to compare with the paper.
    pub success_ci95: [f64; 2],
    /// 95 % confidence interval of `mean_time_s` (normal approximation, 1.96 standard errors).
    pub mean_time_ci95: [f64; 2],
    /// Median time to success, s: the mean is pulled up by a tail of slow successes.
    pub median_time_s: f64,
    /// Mean time from release to the first upright tick (the success test's orientation part,
    /// g_bz <= -1 + epsilon / 2), s, over the successes: `mean_time_s` less this is the settling
    /// (four wheels down, clearance) once up.
    pub mean_upright_s: f64,
    /// Mean horizontal distance the base moved from release to success, m, over the successes
    /// (how much room a recovery needs: a fall in a corridor has little).
    pub mean_travel_m: f64,
    /// Trials whose drop did not settle (not counted).
    pub skipped: usize,
    /// Trials whose simulation went unstable ([`RobotSim::is_stable`]): counted, as failures.
    pub sim_unstable: usize,
    /// Time to success of each successful trial, s, ascending (for plots; not in the JSON).
    #[serde(skip)]
    pub success_times_s: Vec<f64>,
    /// The same trials split by the tile's difficulty, in five equal bins over [0, 1].
    pub by_difficulty: Vec<TrialBin>,
    /// The same trials split by the terrain's relief under the robot where it starts (m: highest
    /// less lowest ground within [`START_RELIEF_HALF_WIDTH`] of the base, each axis), bins edged
    /// by [`START_RELIEF_EDGES`]: a start on a level tread or platform against one across a step
    /// edge. Where the stairs row's time goes.
    pub by_start_relief: Vec<TrialBin>,
    /// How long the success test had to hold for a success (s; one control tick is the paper's
    /// test, see `RecoveryConfig::success_hold_s`).
    pub success_hold_s: f64,
    /// The success test's base speed gates (m/s, rad/s; 0: off, the paper's test; see
    /// `RecoveryConfig::success_max_lin_vel`).
    pub success_max_lin_vel: f64,
    pub success_max_ang_vel: f64,
    /// After a success the policy is kept in control this long (s; 0: the trial ends at the
    /// success, as the paper's episodes do) to see whether the robot stays standing.
    pub hold_s: f64,
    /// Share of the successes whose success test then held on every control tick of `hold_s`
    /// (NaN when `hold_s` is 0 or nothing succeeded): a stand, not a pass through the test.
    pub held_rate: f64,
    /// Share of the successes after which the robot fell within `hold_s` (projected gravity z
    /// above -0.5 or trunk contact, the navigation supervisor's fall test; NaN as `held_rate`).
    pub fell_after_rate: f64,
    /// Of the successes whose test broke during the hold, which parts failed on the first broken
    /// tick (counts; all zero without a hold).
    pub hold_breaks: HoldBreaks,
    /// Mean time the success test kept passing after the success, before its first break or the
    /// end of the hold (s, over the successes; NaN as `held_rate`).
    pub mean_held_s: f64,
}

/// Why the success test stopped holding after a success (`eval recovery --hold`): for each part of
/// the test, how many of the successes had it failing on the first tick the test failed (a tick can
/// fail several parts, so the counts may sum to more than the breaks). A trial that ends on a fall
/// during the hold before its test broke counts in none.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HoldBreaks {
    /// |clearance| >= epsilon, or no foot in contact.
    pub clearance: usize,
    /// Not exactly four feet in contact.
    pub contacts: usize,
    /// g_bz above -1 + epsilon / 2 (the base tilted more than ~18 deg).
    pub orientation: usize,
    /// The base speed gates (`success_max_lin_vel`, `success_max_ang_vel`), when on.
    pub speed: usize,
}

impl std::ops::AddAssign for HoldBreaks {
    fn add_assign(&mut self, o: Self) {
        self.clearance += o.clearance;
        self.contacts += o.contacts;
        self.orientation += o.orientation;
        self.speed += o.speed;
    }
}

/// Projected gravity z above which a robot counts as fallen after a success (the navigation
/// supervisor's default `fall_gravity_z`).
pub const FALLEN_GRAVITY_Z: f64 = -0.5;

/// Success over the trials whose key (the tile's difficulty, or the start's relief) falls in
/// `[lo, hi)`; the last bin of a split also takes every key at or above its `hi`.
#[derive(Debug, Clone, Serialize)]
pub struct TrialBin {
    pub lo: f64,
    pub hi: f64,
    pub trials: usize,
    pub success_rate: f64,
    /// Mean time to success over this bin's successful trials, s (NaN when none succeeded).
    pub mean_time_s: f64,
    /// Mean time to the first upright tick over the same successes, s: `mean_time_s` less this
    /// is the settling once up.
    pub mean_upright_s: f64,
}

/// Number of difficulty bins in [`RecoveryEvalRow::by_difficulty`].
pub const DIFFICULTY_BINS: usize = 5;

/// Bin edges (m) of [`RecoveryEvalRow::by_start_relief`]: level (under 2 cm), a low step or
/// block, a step to 0.2 m, higher.
pub const START_RELIEF_EDGES: [f64; 5] = [0.0, 0.02, 0.1, 0.2, 2.0];

/// Half width (m) of the square around the base over which a start's relief is taken: the
/// wheelbase (wheels ~0.2 m ahead of and behind the base, ~0.15 m to its sides) with a margin.
pub const START_RELIEF_HALF_WIDTH: f64 = 0.3;

/// Highest less lowest terrain height over the axis-aligned square of half width `half` around
/// `(x, y)`, sampled every 5 cm.
pub fn terrain_relief(terrain: &quadwheel_sim::Terrain, x: f64, y: f64, half: f64) -> f64 {
    let n = (2.0 * half / 0.05).round().max(1.0) as usize;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..=n {
        for j in 0..=n {
            let h = terrain.height_at(
                x - half + 2.0 * half * i as f64 / n as f64,
                y - half + 2.0 * half * j as f64 / n as f64,
            );
            lo = lo.min(h);
            hi = hi.max(h);
        }
    }
    hi - lo
}

/// One eval trial of a drop that settled (the record of a sharded run; NaN is `null` in JSON).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct TrialOutcome {
    pub success: bool,
    /// Time to success, s (NaN for a failure).
    #[serde(with = "crate::shard::nan_null")]
    pub time_s: f64,
    /// Time to the first upright tick (the test's orientation part), s (NaN if never upright).
    #[serde(with = "crate::shard::nan_null")]
    pub upright_s: f64,
    /// The tile's difficulty in [0, 1] (NaN off the tiles).
    #[serde(with = "crate::shard::nan_null")]
    pub difficulty: f64,
    /// The terrain's relief under the start (see [`RecoveryEvalRow::by_start_relief`]), m.
    #[serde(with = "crate::shard::nan_null")]
    pub start_relief_m: f64,
    /// Horizontal travel of the base from release to the success (or the end), m.
    #[serde(with = "crate::shard::nan_null")]
    pub travel_m: f64,
    /// The success test held through the hold (success and a hold only).
    pub held: bool,
    /// The robot fell during the hold (success and a hold only).
    pub fell_after: bool,
    /// The parts of the success test that failed on its first broken tick of the hold.
    pub first_break: HoldBreaks,
    /// Control ticks of the hold the test passed before its first break (all of them if none).
    pub held_ticks: u32,
    /// The simulation went unstable ([`RobotSim::is_stable`]): the trial ended there, a failure
    /// whatever the success test said.
    #[serde(default)]
    pub sim_unstable: bool,
}

/// One trial of a row: its index in the row and its outcome (`None`: the drop did not settle).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct TrialRecord {
    pub trial: usize,
    pub outcome: Option<TrialOutcome>,
}

/// Trials are run in chunks of this many, by trial index (each chunk one simulator and one
/// observation-noise seed, `eval_seed ^ first trial`, its trials in turn): a trial's outcome is a
/// function of the run seed and its index, and the chunk is the unit a shard takes (chunk c goes to
/// shard c % N).
pub const EVAL_CHUNK: usize = 32;

/// The trials of one row (all of them, or a shard's chunks) and what its summary needs besides
/// them: [`summarise_recovery`] turns them into the row's figures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RecoveryRowRecords {
    pub terrain: String,
    /// Trials in the whole row (a shard's records are its chunks' share of them).
    pub trials: usize,
    pub control_dt: f64,
    /// Control ticks the success test must hold.
    pub success_hold_ticks: u32,
    /// Control ticks of the watch after a success (`--hold`).
    pub hold_steps: u32,
    pub success_max_lin_vel: f64,
    pub success_max_ang_vel: f64,
    /// The trials, by index.
    pub records: Vec<TrialRecord>,
}

/// One trial as the splits see it: success, time to success, time to upright (both NaN when
/// they did not happen) and the key the split bins it by.
#[derive(Debug, Clone, Copy)]
struct BinnedTrial {
    success: bool,
    time_s: f64,
    upright_s: f64,
    key: f64,
}

fn difficulty_bins(valid: &[BinnedTrial]) -> Vec<TrialBin> {
    let edges: Vec<f64> = (0..=DIFFICULTY_BINS)
        .map(|b| b as f64 / DIFFICULTY_BINS as f64)
        .collect();
    trial_bins(valid, &edges)
}

/// Splits trials into the bins between consecutive `edges` by their key; the last bin also
/// takes keys at or above the last edge. NaN keys fall in no bin.
fn trial_bins(valid: &[BinnedTrial], edges: &[f64]) -> Vec<TrialBin> {
    let bins = edges.len().saturating_sub(1);
    (0..bins)
        .map(|b| {
            let (lo, hi) = (edges[b], edges[b + 1]);
            let last = b + 1 == bins;
            let inside: Vec<&BinnedTrial> = valid
                .iter()
                .filter(|r| r.key >= lo && (r.key < hi || last))
                .collect();
            let ok: Vec<&&BinnedTrial> = inside.iter().filter(|r| r.success).collect();
            let times: Vec<f64> = ok.iter().map(|r| r.time_s).collect();
            let upright: Vec<f64> = ok.iter().map(|r| r.upright_s).collect();
            TrialBin {
                lo,
                hi,
                trials: inside.len(),
                success_rate: if inside.is_empty() {
                    f64::NAN
                } else {
                    times.len() as f64 / inside.len() as f64
                },
                mean_time_s: mean(&times),
                mean_upright_s: mean(&upright),
            }
        })
        .collect()
}

/// Where an eval trial starts.
pub enum EvalStarts<'a> {
    /// Fresh held-out drops on tiles of these kinds (the paper's evaluation).
    Drops {
        drop: &'a crate::poses::DropConfig,
        kinds: &'a [quadwheel_sim::TerrainKind],
    },
    /// The states of a pose file, in order (e.g. push-falls), cycled when `trials` exceeds them.
    Poses(&'a [crate::poses::Pose]),
}

/// How a recovery evaluation runs (the row's name, its size, seed and threads, the watch after a
/// success), apart from what it runs on.
#[derive(Debug, Clone, Copy)]
pub struct RecoveryEvalOptions<'a> {
    /// The row's name (a terrain kind, or the pose file's source).
    pub name: &'a str,
    pub trials: usize,
    pub seed: u64,
    pub threads: usize,
    /// After a success the policy stays in control this long (s; 0: the trial ends there).
    pub hold_s: f64,
}

/// Evaluates a recovery policy: fresh held-out drops (seed stream disjoint from any dataset: the
/// `seed` is offset) on tiles of `kinds`, the policy run deterministically with observation noise on,
/// until the task's success test passes (held `success_hold_s`) or the episode times out; with
/// `opts.hold_s` > 0 the policy then stays in control that long, to see whether the robot keeps standing.
pub fn evaluate_recovery(
    world: &SimWorld,
    cfg: &RecoveryConfig,
    drop: &crate::poses::DropConfig,
    kinds: &[quadwheel_sim::TerrainKind],
    policy: &quadwheel_rl::policy::Policy,
    opts: RecoveryEvalOptions<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<RecoveryEvalRow, TaskError> {
    evaluate_recovery_from(
        world,
        cfg,
        EvalStarts::Drops { drop, kinds },
        policy,
        opts,
        progress,
    )
}

/// As [`evaluate_recovery`], from any [`EvalStarts`]: [`run_recovery_trials`] then
/// [`summarise_recovery`].
pub fn evaluate_recovery_from(
    world: &SimWorld,
    cfg: &RecoveryConfig,
    starts: EvalStarts<'_>,
    policy: &quadwheel_rl::policy::Policy,
    opts: RecoveryEvalOptions<'_>,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<RecoveryEvalRow, TaskError> {
    let records = run_recovery_trials(world, cfg, starts, policy, opts, Shard::ALL, progress)?;
    Ok(summarise_recovery(&records))
}

/// Trials in `shard`'s chunks of a row of `trials` (what its progress counts to).
pub fn shard_trials(trials: usize, shard: Shard) -> usize {
    (0..trials.div_ceil(EVAL_CHUNK))
        .filter(|&c| shard.owns(c))
        .map(|c| EVAL_CHUNK.min(trials - c * EVAL_CHUNK))
        .sum()
}

/// Runs the trials of `shard`'s chunks of a row (all of them with [`Shard::ALL`]) and returns their
/// records, by trial index; each trial's outcome is the one an unsharded run gives it.
pub fn run_recovery_trials(
    world: &SimWorld,
    cfg: &RecoveryConfig,
    starts: EvalStarts<'_>,
    policy: &quadwheel_rl::policy::Policy,
    opts: RecoveryEvalOptions<'_>,
    shard: Shard,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<RecoveryRowRecords, TaskError> {
    let RecoveryEvalOptions {
        name,
        trials,
        seed,
        threads,
        hold_s,
    } = opts;
    use rayon::prelude::*;
    let quadwheel_sim::Ground::Terrain(terrain) = world.ground.as_ref() else {
        return Err(TaskError::Config {
            origin: "eval recovery".into(),
            msg: "needs a terrain world".into(),
        });
    };
    if let EvalStarts::Poses(p) = &starts {
        if p.is_empty() {
            return Err(TaskError::Config {
                origin: "eval recovery".into(),
                msg: "the pose file holds no states".into(),
            });
        }
    }
    let pool = quadwheel_sim::vec::thread_pool(threads);
    let h_star = world.robot.nominal_base_height();
    let default_q = world.robot.default_joint_pos();
    let limits = world.robot.joint_limits();
    let max_steps = (cfg.episode_s / world.physics.control_dt()).round() as u32;
    let dt = world.physics.control_dt();
    let hold_steps = (hold_s.max(0.0) / dt).round() as u32;
    let success_hold = cfg.success_hold_ticks(dt);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let layout = recovery_layout(cfg);
    let eval_seed = seed ^ 0x5eed_0000_e7a1_0000;
    let records: Vec<TrialRecord> = pool.install(|| {
        (0..trials)
            .collect::<Vec<_>>()
            .par_chunks(EVAL_CHUNK)
            .enumerate()
            .filter(|(c, _)| shard.owns(*c))
            .map(|(_, chunk)| -> Result<Vec<TrialRecord>, TaskError> {
                let mut pol = policy.clone();
                let mut state = RecoveryEnvState::new(
                    world.make_sim()?,
                    eval_seed ^ chunk[0] as u64,
                    ChaCha8Rng::seed_from_u64(eval_seed),
                );
                let mut obs = vec![0.0f32; layout.obs_dim()];
                let mut critic = vec![0.0f32; layout.critic_obs_dim()];
                let mut action = vec![0.0f32; layout.action_dim()];
                let mut out = Vec::with_capacity(chunk.len());
                for &t in chunk {
                    state.rng.set_stream(t as u64 + 1);
                    let tile = match &starts {
                        EvalStarts::Drops { drop, kinds } => {
                            match crate::poses::drop_on(
                                &mut state.sim,
                                terrain,
                                drop,
                                eval_seed,
                                t as u64,
                                Some(kinds),
                            ) {
                                Some(pose) => pose.tile,
                                None => {
                                    out.push(TrialRecord {
                                        trial: t,
                                        outcome: None,
                                    });
                                    continue;
                                }
                            }
                        }
                        EvalStarts::Poses(poses) => {
                            let p = &poses[t % poses.len()];
                            state.sim.set_state(&p.qpos, &p.qvel)?;
                            p.tile
                        }
                    };
                    state.clear_memory();
                    let start = state.sim.base_pos();
                    let start_relief_m =
                        terrain_relief(terrain, start[0], start[1], START_RELIEF_HALF_WIDTH);
                    let mut result = (false, f64::NAN);
                    let mut stepped =
                        |state: &mut RecoveryEnvState, pol: &mut quadwheel_rl::policy::Policy| {
                            state.noise_step += 1;
                            write_obs(state, cfg, world, &default_q, &mut obs, &mut critic);
                            pol.act(&obs, &mut action);
                            state.record_history(cfg, &default_q);
                            let targets = action_to_targets(
                                &action,
                                cfg.action_clip,
                                cfg.leg_action_scale,
                                cfg.wheel_action_scale,
                                &default_q,
                                &limits,
                            );
                            if !state.sim.control_step(&targets) {
                                return false;
                            }
                            state.last_action.copy_from_slice(&action);
                            true
                        };
                    let mut streak = 0;
                    // First tick the base was upright (the orientation part of the test).
                    let mut upright_s = f64::NAN;
                    for step in 1..=max_steps {
                        if !stepped(&mut state, &mut pol) {
                            break;
                        }
                        let failures = cfg.success_test_failures(&state.sim, h_star);
                        if failures.orientation == 0 && upright_s.is_nan() {
                            upright_s = step as f64 * dt;
                        }
                        streak = if failures == HoldBreaks::default() {
                            streak + 1
                        } else {
                            0
                        };
                        if streak >= success_hold {
                            // Time to success: the first tick of the held streak.
                            result = (true, (step + 1 - streak) as f64 * dt);
                            break;
                        }
                    }
                    let end = state.sim.base_pos();
                    // The hold: the policy keeps control after its success.
                    let (mut held, mut fell_after) = (result.0, false);
                    let (mut first_break, mut held_ticks) = (HoldBreaks::default(), 0);
                    if result.0 {
                        for _ in 0..hold_steps {
                            if !stepped(&mut state, &mut pol) {
                                (held, fell_after) = (false, true);
                                break;
                            }
                            if held {
                                first_break = cfg.success_test_failures(&state.sim, h_star);
                                held = first_break == HoldBreaks::default();
                                held_ticks += u32::from(held);
                            }
                            fell_after |= state.sim.projected_gravity()[2] > FALLEN_GRAVITY_Z
                                || state.sim.contacts.trunk_contact;
                        }
                    }
                    // An unstable simulation ends the trial as a failure, during the hold too.
                    let sim_unstable = !state.sim.is_stable();
                    if sim_unstable {
                        result = (false, f64::NAN);
                        (held, fell_after) = (false, false);
                        (first_break, held_ticks) = (HoldBreaks::default(), 0);
                    }
                    let difficulty = terrain
                        .tiles
                        .get(tile as usize)
                        .map_or(f64::NAN, |t| t.difficulty);
                    out.push(TrialRecord {
                        trial: t,
                        outcome: Some(TrialOutcome {
                            success: result.0,
                            time_s: result.1,
                            upright_s,
                            difficulty,
                            start_relief_m,
                            travel_m: (end[0] - start[0]).hypot(end[1] - start[1]),
                            held,
                            fell_after,
                            first_break,
                            held_ticks,
                            sim_unstable,
                        }),
                    });
                    progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                }
                Ok(out)
            })
            .collect::<Result<Vec<_>, TaskError>>()
            .map(|v| v.into_iter().flatten().collect())
    })?;
    Ok(RecoveryRowRecords {
        terrain: name.to_string(),
        trials,
        control_dt: dt,
        success_hold_ticks: success_hold,
        hold_steps,
        success_max_lin_vel: cfg.success_max_lin_vel,
        success_max_ang_vel: cfg.success_max_ang_vel,
        records,
    })
}

/// A row's figures from its trials' records (taken in the order given: by trial index, as a run
/// or [`merge_recovery_rows`] gives them). The one summary of an unsharded run and of a merge.
pub fn summarise_recovery(rows: &RecoveryRowRecords) -> RecoveryEvalRow {
    let dt = rows.control_dt;
    let hold_steps = rows.hold_steps;
    let results: Vec<Option<TrialOutcome>> = rows.records.iter().map(|r| r.outcome).collect();
    let valid: Vec<(bool, f64, f64)> = results
        .iter()
        .flatten()
        .map(|r| (r.success, r.time_s, r.difficulty))
        .collect();
    let ok: Vec<f64> = valid.iter().filter(|r| r.0).map(|r| r.1).collect();
    let successes: Vec<&TrialOutcome> = results.iter().flatten().filter(|r| r.success).collect();
    // Mean over the successes of a per-success figure of the hold (NaN without a hold).
    let hold_mean = |f: &dyn Fn(&TrialOutcome) -> f64| {
        if hold_steps == 0 || successes.is_empty() {
            f64::NAN
        } else {
            successes.iter().map(|r| f(r)).sum::<f64>() / successes.len() as f64
        }
    };
    let share = |f: &dyn Fn(&TrialOutcome) -> bool| hold_mean(&|r| f64::from(u8::from(f(r))));
    let binned = |key: &dyn Fn(&TrialOutcome) -> f64| -> Vec<BinnedTrial> {
        results
            .iter()
            .flatten()
            .map(|r| BinnedTrial {
                success: r.success,
                time_s: r.time_s,
                upright_s: r.upright_s,
                key: key(r),
            })
            .collect()
    };
    let ok_travel: Vec<f64> = successes.iter().map(|r| r.travel_m).collect();
    let ok_upright: Vec<f64> = successes.iter().map(|r| r.upright_s).collect();
    RecoveryEvalRow {
        terrain: rows.terrain.clone(),
        trials: valid.len(),
        mean_upright_s: mean(&ok_upright),
        mean_travel_m: mean(&ok_travel),
        success_rate: if valid.is_empty() {
            0.0
        } else {
            ok.len() as f64 / valid.len() as f64
        },
        mean_time_s: mean(&ok),
        success_ci95: wilson_ci95(ok.len(), valid.len()),
        mean_time_ci95: mean_ci95(&ok),
        median_time_s: median(&ok),
        skipped: results.len() - valid.len(),
        sim_unstable: results.iter().flatten().filter(|r| r.sim_unstable).count(),
        success_times_s: {
            let mut t = ok.clone();
            t.sort_by(f64::total_cmp);
            t
        },
        by_difficulty: difficulty_bins(&binned(&|r| r.difficulty)),
        by_start_relief: trial_bins(&binned(&|r| r.start_relief_m), &START_RELIEF_EDGES),
        success_hold_s: rows.success_hold_ticks as f64 * dt,
        success_max_lin_vel: rows.success_max_lin_vel,
        success_max_ang_vel: rows.success_max_ang_vel,
        hold_s: hold_steps as f64 * dt,
        held_rate: share(&|r| r.held),
        fell_after_rate: share(&|r| r.fell_after),
        hold_breaks: successes.iter().fold(HoldBreaks::default(), |mut a, r| {
            a += r.first_break;
            a
        }),
        mean_held_s: hold_mean(&|r| f64::from(r.held_ticks) * dt),
    }
}

/// The JSON a sharded `eval recovery --shard I/N --json` prints: the [`ShardHeader`] fields, then
/// each row's records (its chunks' trials).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RecoveryShardFile {
    pub kind: String,
    pub shard: Shard,
    pub settings: serde_json::Value,
    pub inputs: serde_json::Value,
    pub rows: Vec<RecoveryRowRecords>,
}

/// The `kind` of a recovery shard file.
pub const RECOVERY_SHARD_KIND: &str = "eval recovery";

impl RecoveryShardFile {
    pub fn header(&self) -> ShardHeader {
        ShardHeader {
            kind: self.kind.clone(),
            shard: self.shard,
            settings: self.settings.clone(),
            inputs: self.inputs.clone(),
        }
    }
}

/// Puts the shards of one `eval recovery` run back together (`files`: a name for the messages and
/// the parsed file): checks they are one run ([`check_one_run`]), that each holds exactly its own
/// chunks' trials of the same rows, and returns the rows' records, every trial once, by index, for
/// [`summarise_recovery`] (and the header of shard 0).
pub fn merge_recovery_rows(
    files: &[(&str, RecoveryShardFile)],
) -> Result<(ShardHeader, Vec<RecoveryRowRecords>), TaskError> {
    let err = |m: String| TaskError::Merge(m);
    let headers: Vec<ShardHeader> = files.iter().map(|(_, f)| f.header()).collect();
    let named: Vec<(&str, &ShardHeader)> =
        files.iter().map(|(n, _)| *n).zip(headers.iter()).collect();
    if let Some((name, h)) = named.iter().find(|(_, h)| h.kind != RECOVERY_SHARD_KIND) {
        return Err(err(format!(
            "{name} is a shard of `{}`, not of `{RECOVERY_SHARD_KIND}`",
            h.kind
        )));
    }
    let order = check_one_run(&named)?;
    let (first, f0) = (files[order[0]].0, &files[order[0]].1);
    let mut rows = Vec::with_capacity(f0.rows.len());
    for (j, r0) in f0.rows.iter().enumerate() {
        let mut all: Vec<(TrialRecord, &str)> = Vec::with_capacity(r0.trials);
        for &k in &order {
            let (name, f) = (files[k].0, &files[k].1);
            let Some(r) = f.rows.get(j) else {
                return Err(err(format!(
                    "{name} holds {} rows, {first} {}",
                    f.rows.len(),
                    f0.rows.len()
                )));
            };
            let meta = |r: &RecoveryRowRecords| {
                serde_json::json!([
                    r.terrain,
                    r.trials,
                    r.control_dt,
                    r.success_hold_ticks,
                    r.hold_steps,
                    r.success_max_lin_vel,
                    r.success_max_ang_vel
                ])
            };
            if meta(r) != meta(r0) {
                return Err(err(format!(
                    "{name}'s row {j} ({} of {} trials) is not {first}'s ({} of {} trials)",
                    r.terrain, r.trials, r0.terrain, r0.trials
                )));
            }
            for rec in &r.records {
                let owner = (rec.trial / EVAL_CHUNK) % f.shard.count;
                if rec.trial >= r.trials || owner != f.shard.index {
                    return Err(err(format!(
                        "{name} (shard {}) holds trial {} of {}, which is not its own",
                        f.shard, rec.trial, r.terrain
                    )));
                }
                all.push((*rec, name));
            }
        }
        all.sort_by_key(|(r, _)| r.trial);
        for w in all.windows(2) {
            if w[0].0.trial == w[1].0.trial {
                return Err(err(format!(
                    "trial {} of {} is in {} twice{}",
                    w[0].0.trial,
                    r0.terrain,
                    w[0].1,
                    if w[0].1 == w[1].1 {
                        String::new()
                    } else {
                        format!(" and {}", w[1].1)
                    }
                )));
            }
        }
        if let Some(t) = (0..r0.trials).find(|&t| all.get(t).is_none_or(|(r, _)| r.trial != t)) {
            let owner = (t / EVAL_CHUNK) % f0.shard.count;
            let name = files[order[owner]].0;
            return Err(err(format!(
                "trial {t} of {} is missing from {name} (shard {owner}/{})",
                r0.terrain, f0.shard.count
            )));
        }
        rows.push(RecoveryRowRecords {
            records: all.into_iter().map(|(r, _)| r).collect(),
            ..r0.clone()
        });
    }
    Ok((headers[order[0]].clone(), rows))
}

/// Wilson score interval (95 %) of a success rate of `k` in `n` trials; `[0, 1]` when `n` is 0.
pub fn wilson_ci95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n_f) = (1.959_964, n as f64);
    let p = k as f64 / n_f;
    let d = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / d;
    let half = z / d * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// 95 % confidence interval of the mean of `v` (normal approximation; NaN when fewer than 2 values).
pub fn mean_ci95(v: &[f64]) -> [f64; 2] {
    if v.len() < 2 {
        return [f64::NAN; 2];
    }
    let (n, m) = (v.len() as f64, mean(v));
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    let half = 1.959_964 * (var / n).sqrt();
    [m - half, m + half]
}

/// Mean of `v` (NaN when empty).
fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// Median of `v` (NaN when empty).
fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn variant_configs_are_their_base_with_only_their_own_changes() {
        let load = |f: &str| {
            let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../configs")
                .join(f);
            RecoveryTrainConfig::from_file(&p).unwrap_or_else(|e| panic!("{f}: {e}"))
        };
        let base = load("recovery.toml");
        let mut want = base.clone();
        want.ppo.desired_kl = 0.005;
        want.ppo.min_lr = 1e-6;
        assert_eq!(load("recovery-finetune.toml"), want);
        want.ppo.entropy_coef = 0.0;
        assert_eq!(load("recovery-sharpen.toml"), want);
        let mut want = base.clone();
        want.task.reset_weighting = 0.0;
        want.ppo.symmetry_augmentation = true;
        assert_eq!(load("recovery-symmetry.toml"), want);
        want.task.success_max_lin_vel = 0.5;
        want.task.success_max_ang_vel = 1.0;
        assert_eq!(load("recovery-settled.toml"), want);
        want.task.reset_weighting = 0.5;
        assert_eq!(load("recovery-settled-stage2.toml"), want);
        let mut want = load("recovery-settled-time-big.toml");
        want.task.actor_history = 3;
        assert_eq!(load("recovery-settled-time-big-history.toml"), want);
        let mut want = base.clone();
        want.task.actor_history = 3;
        assert_eq!(load("recovery-history-eval.toml"), want);
    }

    #[test]
    fn every_shipped_recovery_config_loads_and_bad_values_are_named() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        let mut n = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("recovery") && name.ends_with(".toml") {
                RecoveryTrainConfig::from_file(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
                n += 1;
            }
        }
        assert!(n >= 2, "found {n} recovery configs");
        let bad = |f: &dyn Fn(&mut RecoveryTrainConfig)| {
            let mut c = RecoveryTrainConfig::default();
            f(&mut c);
            c.validate().unwrap_err()
        };
        assert!(bad(&|c| c.drop.spread = 2.5).contains("drop.spread (2.5)"));
        assert!(bad(&|c| c.terrain.border = 1.6).contains("border (1.6)"));
        assert!(bad(&|c| c.drop.min_height = 3.0).contains("min_height"));
        assert!(bad(&|c| c.num_envs = 0).contains("num_envs"));
        assert!(bad(&|c| c.task.success_hold_s = -0.1).contains("success_hold_s"));
        assert!(bad(&|c| c.task.success_hold_curriculum = 1.5).contains("success_hold_curriculum"));
        assert!(bad(&|c| c.task.success_max_lin_vel = -1.0).contains("success_max_lin_vel"));
        assert!(bad(&|c| c.task.actor_history = 17).contains("actor_history"));
        assert!(RecoveryTrainConfig::default().validate().is_ok());
    }

    #[test]
    fn wilson_interval_and_median_match_hand_values() {
        // 90 of 100: centre (0.9 + z^2/200) / (1 + z^2/100), half-width z/(1 + z^2/100) * sqrt(0.0009 + z^2/40000).
        let [lo, hi] = wilson_ci95(90, 100);
        assert!(
            (lo - 0.8256).abs() < 5e-4 && (hi - 0.9448).abs() < 5e-4,
            "{lo} {hi}"
        );
        assert_eq!(wilson_ci95(0, 0), [0.0, 1.0]);
        let [lo, hi] = wilson_ci95(10, 10);
        assert!(
            (hi - 1.0).abs() < 1e-12 && (lo - 0.7225).abs() < 5e-4,
            "{lo} {hi}"
        );
        // mean 2, sample sd 1, n 3: 2 -/+ 1.96 / sqrt(3)
        let [lo, hi] = mean_ci95(&[1.0, 2.0, 3.0]);
        assert!(
            (lo - (2.0 - 1.959_964 / 3f64.sqrt())).abs() < 1e-12 && (hi + lo - 4.0).abs() < 1e-12
        );
        assert!(mean_ci95(&[1.0])[0].is_nan());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
    }

    /// Observations of a random state and of its mirror image (robot reflected in the x-z plane
    /// through the flat tile's centre), noise off.
    #[allow(clippy::type_complexity)]
    fn obs_pair(
        seed: u64,
    ) -> (
        Vec<f32>,
        Vec<f32>,
        Vec<f32>,
        Vec<f32>,
        RecoveryConfig,
        [Vec<[f64; 3]>; 2],
        f64,
    ) {
        let mut tc = RecoveryTrainConfig::default();
        tc.terrain.rows = 2;
        tc.task.noise.enabled = false;
        let world = tc.world(quadwheel_robot::RobotConfig::default()).unwrap();
        let quadwheel_sim::Ground::Terrain(terrain) = world.ground.as_ref() else {
            panic!("terrain world")
        };
        let flat = terrain
            .tiles
            .iter()
            .find(|t| t.kind == quadwheel_sim::TerrainKind::Flat)
            .unwrap()
            .center;
        let default_q = world.robot.default_joint_pos();
        let limits = world.robot.joint_limits();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut quat: [f64; 4] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        let norm = quat.iter().map(|v| v * v).sum::<f64>().sqrt();
        quat.iter_mut().for_each(|v| *v /= norm);
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|i| {
            let [lo, hi] = limits[i];
            rng.gen_range(lo.max(-3.0)..hi.min(3.0))
        });
        let last: [f32; NUM_JOINTS] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        let mirror_j = joint_mirror();
        let mirror = |v: &[f64; NUM_JOINTS]| -> [f64; NUM_JOINTS] {
            std::array::from_fn(|i| mirror_j.sign[i] as f64 * v[mirror_j.index[i]])
        };
        let dy = 0.3;
        let make = |mirrored: bool| {
            let mut sim = world.make_sim().unwrap();
            let ix = sim.index.clone();
            let (pos, qt, qj) = if mirrored {
                (
                    [flat[0], flat[1] - dy, 0.6],
                    [quat[0], -quat[1], quat[2], -quat[3]],
                    mirror(&q),
                )
            } else {
                ([flat[0], flat[1] + dy, 0.6], quat, q)
            };
            sim.set_pose(pos, qt, &qj);
            let (qpos, mut qvel) = sim.state();
            let mut r = ChaCha8Rng::seed_from_u64(seed ^ 1);
            let lin: [f64; 3] = std::array::from_fn(|_| r.gen_range(-1.0..1.0));
            let ang: [f64; 3] = std::array::from_fn(|_| r.gen_range(-2.0..2.0));
            let qd: [f64; NUM_JOINTS] = std::array::from_fn(|_| r.gen_range(-5.0..5.0));
            let (lin, ang, qd) = if mirrored {
                (
                    [lin[0], -lin[1], lin[2]],
                    [-ang[0], ang[1], -ang[2]],
                    mirror(&qd),
                )
            } else {
                (lin, ang, qd)
            };
            qvel[ix.root_dof..ix.root_dof + 3].copy_from_slice(&lin);
            qvel[ix.root_dof + 3..ix.root_dof + 6].copy_from_slice(&ang);
            for i in 0..NUM_JOINTS {
                qvel[ix.joint_dof[i]] = qd[i];
            }
            sim.set_state(&qpos, &qvel).unwrap();
            // world positions of the base and the 16 leg bodies (FL, FR, RL, RR: hip, thigh, calf, wheel)
            let bodies: Vec<[f64; 3]> = (0..17)
                .map(|k| sim.physics.xpos(ix.base_body + k))
                .collect();
            let la: [f32; NUM_JOINTS] = if mirrored {
                std::array::from_fn(|i| mirror_j.sign[i] * last[mirror_j.index[i]])
            } else {
                last
            };
            let mut st = RecoveryEnvState::new(sim, 0, ChaCha8Rng::seed_from_u64(0));
            st.last_action = la;
            let layout = recovery_layout(&tc.task);
            let mut obs = vec![0.0f32; layout.obs_dim()];
            let mut critic = vec![0.0f32; layout.critic_obs_dim()];
            write_obs(&mut st, &tc.task, &world, &default_q, &mut obs, &mut critic);
            (obs, critic, bodies)
        };
        let (oa, ca, ba) = make(false);
        let (ob, cb, bb) = make(true);
        (oa, ca, ob, cb, tc.task.clone(), [ba, bb], flat[1])
    }

    #[test]
    fn the_mirror_maps_match_the_mirrored_robot() {
        for seed in 0..4 {
            let (oa, ca, ob, cb, cfg, [ba, bb], yc) = obs_pair(seed);
            // The mirrored joint configuration is the robot's mirror image: each body of leg l sits
            // where the reflection puts the same body of its partner leg.
            const PARTNER: [usize; 4] = [1, 0, 3, 2];
            for k in 0..17 {
                let mk = if k == 0 {
                    0
                } else {
                    1 + 4 * PARTNER[(k - 1) / 4] + (k - 1) % 4
                };
                let (a, b) = (ba[k], bb[mk]);
                let reflected = [a[0], 2.0 * yc - a[1], a[2]];
                for d in 0..3 {
                    assert!(
                        (reflected[d] - b[d]).abs() < 1e-9,
                        "seed {seed} body {k}: {a:?} mirrored {reflected:?}, got {b:?}"
                    );
                }
            }
            let sym = recovery_symmetry(&cfg);
            sym.validate(oa.len(), ca.len(), NUM_JOINTS).unwrap();
            let mut m = vec![0.0f32; oa.len()];
            sym.obs.apply_rows(&oa, &mut m);
            for (i, (x, y)) in m.iter().zip(&ob).enumerate() {
                assert!((x - y).abs() < 1e-4, "seed {seed} obs {i}: {x} vs {y}");
            }
            let mut mc = vec![0.0f32; ca.len()];
            sym.critic_obs.apply_rows(&ca, &mut mc);
            for (i, (x, y)) in mc.iter().zip(&cb).enumerate() {
                assert!(
                    (x - y).abs() < 1e-4,
                    "seed {seed} critic obs {i}: {x} vs {y}"
                );
            }
        }
    }

    #[test]
    fn the_actor_history_holds_the_last_observations_most_recent_first() {
        let mut tc = RecoveryTrainConfig::default();
        tc.terrain.rows = 2;
        tc.task.actor_history = 2;
        let cfg = &tc.task;
        let world = tc.world(quadwheel_robot::RobotConfig::default()).unwrap();
        let default_q = world.robot.default_joint_pos();
        let limits = world.robot.joint_limits();
        let layout = recovery_layout(cfg);
        assert_eq!(layout.obs_dim(), 3 * PROPRIO_OBS);
        assert_eq!(
            layout.critic_obs_dim(),
            PROPRIO_OBS + cfg.height_scan.len(),
            "the critic's input is unchanged"
        );
        let mut sim = world.make_sim().unwrap();
        sim.set_pose([0.0, 0.0, 0.8], [0.9, 0.3, 0.2, 0.1], &default_q);
        let mut st = RecoveryEnvState::new(sim, 5, ChaCha8Rng::seed_from_u64(5));
        let k = PROPRIO_OBS;
        let mut frames: Vec<Vec<f32>> = Vec::new();
        let mut critic = vec![0.0f32; layout.critic_obs_dim()];
        for tick in 0..4 {
            let mut obs = vec![0.0f32; layout.obs_dim()];
            write_obs(&mut st, cfg, &world, &default_q, &mut obs, &mut critic);
            let current = obs[..k].to_vec();
            for j in 0..2 {
                // frame j + 1: the observation j + 1 ticks ago, or the current one before there was one
                let want = if tick > j {
                    &frames[tick - 1 - j]
                } else {
                    &current
                };
                assert_eq!(
                    &obs[k * (j + 1)..k * (j + 2)],
                    &want[..],
                    "tick {tick} frame {j}"
                );
            }
            frames.push(current);
            st.record_history(cfg, &default_q);
            let action: Vec<f32> = (0..NUM_JOINTS).map(|i| 0.1 * i as f32 - 0.5).collect();
            let targets = action_to_targets(&action, 5.0, 0.5, 1.0, &default_q, &limits);
            assert!(st.sim.control_step(&targets));
            st.last_action.copy_from_slice(&action);
            st.noise_step += 1;
        }
        assert_ne!(frames[0], frames[1], "the frames move");
        // A new episode starts with no history.
        st.clear_memory();
        let mut obs = vec![0.0f32; layout.obs_dim()];
        write_obs(&mut st, cfg, &world, &default_q, &mut obs, &mut critic);
        assert_eq!(&obs[k..2 * k], &obs[..k]);
        assert_eq!(&obs[2 * k..], &obs[..k]);
        // Each history frame mirrors as the current frame does.
        let sym = recovery_symmetry(cfg);
        sym.validate(layout.obs_dim(), layout.critic_obs_dim(), NUM_JOINTS)
            .unwrap();
        let plain = recovery_symmetry(&RecoveryConfig::default()).obs;
        let row: Vec<f32> = frames[..3].concat();
        let mut m = vec![0.0f32; row.len()];
        sym.obs.apply_rows(&row, &mut m);
        for j in 0..3 {
            let mut f = vec![0.0f32; k];
            plain.apply_rows(&frames[j], &mut f);
            assert_eq!(&m[j * k..(j + 1) * k], &f[..], "frame {j}");
        }
    }

    #[test]
    fn the_height_scan_mirror_reverses_the_lateral_index() {
        let cfg = RecoveryConfig::default();
        let sym = recovery_symmetry(&cfg);
        let proprio = sym.obs.dim();
        let (nx, ny) = (cfg.height_scan.nx, cfg.height_scan.ny);
        // a scan whose value is its lateral index: mirrored, ny - 1 - iy
        let mut row = vec![0.0f32; sym.critic_obs.dim()];
        for ix in 0..nx {
            for iy in 0..ny {
                row[proprio + ix * ny + iy] = iy as f32;
            }
        }
        let mut out = vec![0.0f32; row.len()];
        sym.critic_obs.apply_rows(&row, &mut out);
        for ix in 0..nx {
            for iy in 0..ny {
                assert_eq!(out[proprio + ix * ny + iy], (ny - 1 - iy) as f32);
            }
        }
    }

    #[test]
    fn difficulty_bins_split_success_and_time_by_tile_difficulty() {
        // (success, time to success, difficulty): bin 0 has one success of two, bin 4 holds d = 1.0.
        let t = |success, time_s: f64, key| BinnedTrial {
            success,
            time_s,
            upright_s: 0.5 * time_s,
            key,
        };
        let trials = [
            t(true, 0.5, 0.1),
            t(false, f64::NAN, 0.15),
            t(true, 1.0, 0.9),
            t(true, 2.0, 1.0),
        ];
        let bins = difficulty_bins(&trials);
        assert_eq!(bins.len(), DIFFICULTY_BINS);
        assert_eq!((bins[0].trials, bins[0].success_rate), (2, 0.5));
        assert_eq!(bins[0].mean_time_s, 0.5);
        assert_eq!((bins[4].trials, bins[4].success_rate), (2, 1.0));
        assert_eq!((bins[4].mean_time_s, bins[4].mean_upright_s), (1.5, 0.75));
        assert_eq!(bins[2].trials, 0);
        assert!(bins[2].success_rate.is_nan() && bins[2].mean_time_s.is_nan());
        // The last bin of any split takes what lies past its top edge.
        let relief = trial_bins(
            &[
                t(true, 0.5, 0.0),
                t(true, 1.5, 0.05),
                t(false, f64::NAN, 3.0),
            ],
            &START_RELIEF_EDGES,
        );
        assert_eq!(relief.len(), START_RELIEF_EDGES.len() - 1);
        assert_eq!(
            relief.iter().map(|b| b.trials).collect::<Vec<_>>(),
            [1, 1, 0, 1]
        );
        assert_eq!((relief[3].success_rate, relief[1].mean_time_s), (0.0, 1.5));
    }

    #[test]
    fn terrain_relief_is_zero_on_flat_ground_and_the_step_across_a_stair_edge() {
        let tc = RecoveryTrainConfig::from_file(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/recovery.toml"
        )))
        .unwrap();
        let terrain = quadwheel_sim::Terrain::generate(&tc.terrain);
        let tile = |kind| {
            terrain
                .tiles
                .iter()
                .filter(|t| t.kind == kind)
                .max_by(|a, b| a.difficulty.total_cmp(&b.difficulty))
                .unwrap()
        };
        let flat = tile(quadwheel_sim::TerrainKind::Flat);
        assert_eq!(
            terrain_relief(&terrain, flat.center[0], flat.center[1], 0.3),
            0.0
        );
        // The hardest pyramid: its platform is level, and a square across the platform's edge
        // spans a step or two, each at most the config's highest step.
        let stairs = tile(quadwheel_sim::TerrainKind::StairsUp);
        let [cx, cy] = stairs.center;
        assert!(terrain_relief(&terrain, cx, cy, 0.3) < 1e-9);
        let edge = terrain_relief(&terrain, cx + 0.8, cy, 0.3);
        let step = tc.terrain.max_step_height;
        assert!(
            edge > 0.5 * step && edge <= 2.0 * step + 1e-9,
            "{edge} vs step {step}"
        );
    }
}
