//! The velocity-tracking locomotion task (robot_lab's wheeled Go2W style, paper Sec. II-B).
//!
//! - commands (vx, vy, wz), vx up to 2 m/s, resampled during an episode;
//! - actor observations (57): base angular velocity, projected gravity, command, joint positions
//!   relative to default (wheel entries zeroed), joint velocities, last action, with noise;
//! - critic observations (247): the same without noise plus base linear velocity and the
//!   187-point height scan;
//! - rewards: named, weighted terms (see [`LOCO_TERMS`]), scaled by the control dt;
//! - domain randomisation: friction (a few model variants), added base mass, PD gain scale, pushes;
//! - terrain curriculum: promote a robot that walked beyond half a tile, demote one that covered
//!   less than half its commanded distance.

use crate::obs::{put, read_proprio, ObsNoise, ObsScales, Proprio};
use crate::TaskError;
use quadwheel_rl::{EpisodeStats, PolicyLayout, StepResult, Term, VecEnv};
use quadwheel_robot::{RobotConfig, NUM_JOINTS, NUM_LEG_JOINTS};
use quadwheel_sim::sensors::{height_scan, HeightScanConfig};
use quadwheel_sim::{Ground, RobotSim, SimWorld, Terrain, TerrainConfig, TerrainKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Reward weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocoRewards {
    pub track_lin_vel_xy: f64,
    pub track_ang_vel_z: f64,
    /// Tracking kernel exp(-err^2 / sigma^2): sigma^2.
    pub tracking_sigma2: f64,
    pub lin_vel_z: f64,
    pub ang_vel_xy: f64,
    pub dof_torques: f64,
    pub dof_acc: f64,
    pub action_rate: f64,
    pub undesired_contacts: f64,
    pub joint_pos_limits: f64,
    pub flat_orientation: f64,
    /// Posture: L1 deviation of the legs from the default pose (always).
    pub joint_deviation: f64,
    /// Posture when the command is (near) zero: stand still on the default pose.
    pub stand_still: f64,
    pub termination: f64,
}

impl Default for LocoRewards {
    fn default() -> Self {
        LocoRewards {
            track_lin_vel_xy: 3.0,
            track_ang_vel_z: 1.5,
            tracking_sigma2: 0.25,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            dof_torques: -2.5e-5,
            dof_acc: -2.5e-7,
            action_rate: -0.01,
            undesired_contacts: -1.0,
            joint_pos_limits: -2.0,
            flat_orientation: -1.0,
            joint_deviation: -0.1,
            stand_still: -0.5,
            termination: -200.0,
        }
    }
}

pub const LOCO_TERMS: [&str; 13] = [
    "track_lin_vel_xy",
    "track_ang_vel_z",
    "lin_vel_z",
    "ang_vel_xy",
    "dof_torques",
    "dof_acc",
    "action_rate",
    "undesired_contacts",
    "joint_pos_limits",
    "flat_orientation",
    "joint_deviation",
    "stand_still",
    "termination",
];

/// Domain randomisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DomainRand {
    /// Terrain friction of each model variant (envs are spread over them).
    pub friction: Vec<f64>,
    pub added_mass: [f64; 2],
    pub gain_scale: [f64; 2],
    /// Push every `push_interval_s` by a base velocity kick up to `push_vel` m/s (xy).
    pub push_interval_s: f64,
    pub push_vel: f64,
}

impl Default for DomainRand {
    fn default() -> Self {
        DomainRand {
            friction: vec![0.6, 0.9, 1.2],
            added_mass: [-1.0, 2.0],
            gain_scale: [0.85, 1.15],
            push_interval_s: 8.0,
            push_vel: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocomotionConfig {
    pub episode_s: f64,
    pub resample_s: f64,
    pub vx: [f64; 2],
    pub vy: [f64; 2],
    pub wz: [f64; 2],
    /// Fraction of commands that are zero (stand still).
    pub zero_command_prob: f64,
    pub leg_action_scale: f64,
    pub hip_action_scale: f64,
    pub wheel_action_scale: f64,
    pub action_clip: f64,
    pub rewards: LocoRewards,
    pub noise: ObsNoise,
    pub scales: ObsScales,
    pub height_scan: HeightScanConfig,
    pub domain_rand: DomainRand,
    /// Initial curriculum level is drawn from 0..=max_init_level.
    pub max_init_level: usize,
    /// Fall termination: g_b.z above this.
    pub fall_gz: f64,
}

impl LocomotionConfig {
    /// The task's action map: the hip abduction joints at `hip_action_scale`, the other legs at
    /// `leg_action_scale`, the wheels at `wheel_action_scale`, clipped to `action_clip`.
    pub fn action_map(&self) -> quadwheel_policy::ActionMap {
        quadwheel_policy::ActionMap {
            clip: self.action_clip,
            leg_scale: self.leg_action_scale,
            hip_scale: Some(self.hip_action_scale),
            wheel_scale: self.wheel_action_scale,
        }
    }

    /// What the actor needs at run time (observation, command ranges, action map), for
    /// [`quadwheel_policy::LocomotionActor`].
    pub fn actor_spec(&self) -> quadwheel_policy::LocomotionSpec {
        quadwheel_policy::LocomotionSpec {
            noise: self.noise.clone(),
            scales: self.scales.clone(),
            ranges: [self.vx, self.vy, self.wz],
            action: self.action_map(),
        }
    }
}

impl Default for LocomotionConfig {
    fn default() -> Self {
        LocomotionConfig {
            episode_s: 20.0,
            resample_s: 10.0,
            vx: [-2.0, 2.0],
            vy: [-1.0, 1.0],
            wz: [-2.0, 2.0],
            zero_command_prob: 0.1,
            leg_action_scale: 0.25,
            hip_action_scale: 0.125,
            wheel_action_scale: 10.0,
            action_clip: 100.0,
            rewards: LocoRewards::default(),
            noise: ObsNoise::default(),
            scales: ObsScales::default(),
            height_scan: HeightScanConfig::default(),
            domain_rand: DomainRand::default(),
            max_init_level: 3,
            fall_gz: -0.5,
        }
    }
}

pub fn locomotion_layout(cfg: &LocomotionConfig) -> PolicyLayout {
    let actor = vec![
        Term::new("base_ang_vel", 3),
        Term::new("projected_gravity", 3),
        Term::new("velocity_command", 3),
        Term::new("joint_pos", NUM_JOINTS),
        Term::new("joint_vel", NUM_JOINTS),
        Term::new("last_action", NUM_JOINTS),
    ];
    let mut critic = actor.clone();
    critic.push(Term::new("base_lin_vel", 3));
    critic.push(Term::new("height_scan", cfg.height_scan.len()));
    PolicyLayout {
        obs_terms: actor,
        critic_obs_terms: critic,
        action_terms: vec![
            Term::new("leg_pos", NUM_LEG_JOINTS),
            Term::new("wheel_vel", 4),
        ],
    }
}

/// Per-env state.
pub struct LocoEnvState {
    pub sim: RobotSim,
    /// Observation noise is drawn from (noise_seed, control step count): observing is a pure
    /// function of the state, so the trainer may observe again after a resume.
    pub noise_seed: u64,
    pub noise_step: u64,
    pub world: usize,
    pub rng: ChaCha8Rng,
    pub last_action: [f32; NUM_JOINTS],
    pub command: [f64; 3],
    pub step: u32,
    pub level: usize,
    pub start_xy: [f64; 2],
    /// Integral of the commanded planar speed over the episode (m).
    pub commanded_distance: f64,
    pub ret: f32,
    pub term_sums: [f32; 13],
    pub tracking_err: [f64; 3],
}

/// The actor's observation (57) from the robot's state, the command and the last action, with the
/// task's noise drawn from `noise` (none when `None` or when noise is disabled). Shared by
/// training, evaluation and the navigation stack, so the policy sees the same thing everywhere.
pub fn loco_actor_obs(
    sim: &RobotSim,
    command: &[f64; 3],
    last_action: &[f32],
    cfg: &LocomotionConfig,
    default_q: &[f64; NUM_JOINTS],
    noise: Option<&mut ChaCha8Rng>,
    obs: &mut [f32],
) {
    let p = read_proprio(sim, default_q);
    actor_obs_from(&p, command, last_action, cfg, noise, obs);
}

/// [`loco_actor_obs`] from already-read proprioception, as
/// [`quadwheel_policy::obs::locomotion_frame`] writes it; returns the number of values written.
fn actor_obs_from(
    p: &Proprio,
    command: &[f64; 3],
    last_action: &[f32],
    cfg: &LocomotionConfig,
    noise: Option<&mut ChaCha8Rng>,
    obs: &mut [f32],
) -> usize {
    quadwheel_policy::obs::locomotion_frame(
        p,
        command,
        last_action,
        &cfg.noise,
        &cfg.scales,
        noise,
        obs,
    )
}

/// Writes the actor and critic observations of one env.
pub fn write_loco_obs(
    e: &mut LocoEnvState,
    cfg: &LocomotionConfig,
    ground: &Ground,
    h_star: f64,
    default_q: &[f64; NUM_JOINTS],
    obs: &mut [f32],
    critic: &mut [f32],
) {
    let mut noise = ChaCha8Rng::seed_from_u64(e.noise_seed);
    noise.set_stream(e.noise_step);
    // One read of the state serves both: the actor's terms with noise, the critic's without.
    let p = read_proprio(&e.sim, default_q);
    actor_obs_from(&p, &e.command, &e.last_action, cfg, Some(&mut noise), obs);
    let mut c = actor_obs_from(&p, &e.command, &e.last_action, cfg, None, critic);
    let s = &cfg.scales;
    put::<ChaCha8Rng>(critic, &mut c, &p.base_lin_vel, 0.0, s.base_lin_vel, None);
    let scan = &mut critic[c..c + cfg.height_scan.len()];
    height_scan(
        &cfg.height_scan,
        ground,
        e.sim.base_pos(),
        e.sim.yaw(),
        scan,
    );
    for v in scan.iter_mut() {
        *v = (*v - h_star as f32).clamp(-1.0, 1.0);
    }
}

/// The locomotion reward terms of one step, unweighted.
pub fn loco_terms(
    e: &LocoEnvState,
    action: &[f32],
    default_q: &[f64; NUM_JOINTS],
    limits: &[[f64; 2]; NUM_JOINTS],
    sigma2: f64,
) -> [f64; 13] {
    let sim = &e.sim;
    let v = sim.base_lin_vel();
    let w = sim.base_ang_vel();
    let cmd = e.command;
    let lin_err = (cmd[0] - v[0]).powi(2) + (cmd[1] - v[1]).powi(2);
    let ang_err = (cmd[2] - w[2]).powi(2);
    let tau2: f64 = sim.torques[..NUM_LEG_JOINTS].iter().map(|t| t * t).sum();
    let acc2: f64 = sim.joint_acc()[..NUM_LEG_JOINTS]
        .iter()
        .map(|a| a * a)
        .sum();
    let rate: f64 = action
        .iter()
        .zip(&e.last_action)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum();
    let undesired = sim.contacts.leg_link_contacts as f64 + sim.contacts.trunk_contact as u8 as f64;
    let q = sim.joint_pos();
    let mut lim = 0.0;
    for i in 0..NUM_LEG_JOINTS {
        let [lo, hi] = limits[i];
        let margin = 0.05 * (hi - lo);
        lim += (lo + margin - q[i]).max(0.0) + (q[i] - (hi - margin)).max(0.0);
    }
    let g = sim.projected_gravity();
    let dev: f64 = (0..NUM_LEG_JOINTS)
        .map(|i| (q[i] - default_q[i]).abs())
        .sum();
    let still = (cmd[0].abs() + cmd[1].abs() + cmd[2].abs()) < 0.1;
    [
        (-lin_err / sigma2).exp(),
        (-ang_err / sigma2).exp(),
        v[2] * v[2],
        w[0] * w[0] + w[1] * w[1],
        tau2,
        acc2,
        rate,
        undesired,
        lim,
        g[0] * g[0] + g[1] * g[1],
        dev,
        if still { dev } else { 0.0 },
        0.0,
    ]
}

/// The vectorised locomotion environment.
pub struct LocomotionEnv {
    pub cfg: LocomotionConfig,
    /// One world per friction variant (same geometry).
    pub worlds: Vec<SimWorld>,
    pub terrain: Terrain,
    pub envs: Vec<LocoEnvState>,
    pool: rayon::ThreadPool,
    h_star: f64,
    default_q: [f64; NUM_JOINTS],
    limits: [[f64; 2]; NUM_JOINTS],
    max_steps: u32,
    scratch: Vec<(f32, bool, bool, Option<EpisodeStats>)>,
}

fn sample_command<R: Rng>(rng: &mut R, cfg: &LocomotionConfig) -> [f64; 3] {
    if rng.gen::<f64>() < cfg.zero_command_prob {
        return [0.0; 3];
    }
    [
        rng.gen_range(cfg.vx[0]..=cfg.vx[1]),
        rng.gen_range(cfg.vy[0]..=cfg.vy[1]),
        rng.gen_range(cfg.wz[0]..=cfg.wz[1]),
    ]
}

fn reset_loco(
    e: &mut LocoEnvState,
    terrain: &Terrain,
    cfg: &LocomotionConfig,
    h_star: f64,
    default_q: &[f64; NUM_JOINTS],
) {
    let cols = terrain.config.columns.len();
    let col = e.rng.gen_range(0..cols);
    let row = e.level.min(terrain.config.rows - 1);
    let tile = terrain.tile(row, col).unwrap_or(&terrain.tiles[0]);
    let x = tile.center[0] + e.rng.gen_range(-1.0..1.0);
    let y = tile.center[1] + e.rng.gen_range(-1.0..1.0);
    let z = terrain.height_at(x, y) + h_star + 0.05;
    let yaw: f64 = e.rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    e.sim.set_pose(
        [x, y, z],
        [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
        default_q,
    );
    let dr = &cfg.domain_rand;
    e.sim.scale.kp = e.rng.gen_range(dr.gain_scale[0]..=dr.gain_scale[1]);
    e.sim.scale.kd = e.rng.gen_range(dr.gain_scale[0]..=dr.gain_scale[1]);
    let m = e.rng.gen_range(dr.added_mass[0]..=dr.added_mass[1]);
    e.sim.set_added_mass(m);
    e.command = sample_command(&mut e.rng, cfg);
    e.start_xy = [x, y];
    e.commanded_distance = 0.0;
    e.last_action = [0.0; NUM_JOINTS];
    e.step = 0;
    e.ret = 0.0;
    e.term_sums = [0.0; 13];
    e.tracking_err = [0.0; 3];
}

impl LocomotionEnv {
    pub fn new(
        cfg: LocomotionConfig,
        robot: RobotConfig,
        terrain_cfg: &TerrainConfig,
        physics: quadwheel_sim::PhysicsConfig,
        num_envs: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, TaskError> {
        let terrain = Terrain::generate(terrain_cfg);
        let frictions = if cfg.domain_rand.friction.is_empty() {
            vec![terrain_cfg.friction]
        } else {
            cfg.domain_rand.friction.clone()
        };
        let mut worlds = Vec::new();
        for f in &frictions {
            let mut t = terrain.clone();
            t.config.friction = *f;
            worlds.push(SimWorld::new(
                robot.clone(),
                Ground::Terrain(t),
                physics.clone(),
            )?);
        }
        let h_star = robot.nominal_base_height();
        let default_q = robot.default_joint_pos();
        let limits = robot.joint_limits();
        let max_steps = (cfg.episode_s / physics.control_dt()).round() as u32;
        let mut envs = Vec::with_capacity(num_envs);
        for i in 0..num_envs {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(i as u64 + 1);
            let w = i % worlds.len();
            let level =
                rng.gen_range(0..=cfg.max_init_level.min(terrain_cfg.rows.saturating_sub(1)));
            let mut e = LocoEnvState {
                sim: worlds[w].make_sim()?,
                noise_seed: seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(i as u64 + 1)),
                noise_step: 0,
                world: w,
                rng,
                last_action: [0.0; NUM_JOINTS],
                command: [0.0; 3],
                step: 0,
                level,
                start_xy: [0.0; 2],
                commanded_distance: 0.0,
                ret: 0.0,
                term_sums: [0.0; 13],
                tracking_err: [0.0; 3],
            };
            reset_loco(&mut e, &terrain, &cfg, h_star, &default_q);
            envs.push(e);
        }
        Ok(LocomotionEnv {
            cfg,
            worlds,
            terrain,
            envs,
            pool: quadwheel_sim::vec::thread_pool(threads),
            h_star,
            default_q,
            limits,
            max_steps,
            scratch: vec![(0.0, false, false, None); num_envs],
        })
    }

    /// Mean curriculum level over envs.
    pub fn mean_level(&self) -> f64 {
        self.envs.iter().map(|e| e.level as f64).sum::<f64>() / self.envs.len().max(1) as f64
    }
}

impl VecEnv for LocomotionEnv {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn layout(&self) -> PolicyLayout {
        locomotion_layout(&self.cfg)
    }

    fn episode_extra_names(&self) -> Vec<String> {
        let mut v: Vec<String> = LOCO_TERMS.iter().map(|s| s.to_string()).collect();
        v.extend(["terrain_level", "err_vx", "err_vy", "err_wz"].map(String::from));
        v
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        let mut w = crate::StateBytes::default();
        w.put_u64(self.envs.len() as u64);
        for e in &self.envs {
            w.put_f64s(&e.sim.snapshot());
            w.put_rng(&e.rng);
            w.put_f32s(&e.last_action);
            w.put_f32s(&e.term_sums);
            let mut v = vec![
                e.world as f64,
                e.step as f64,
                e.level as f64,
                e.commanded_distance,
                e.ret as f64,
                e.noise_step as f64,
            ];
            v.extend_from_slice(&e.command);
            v.extend_from_slice(&e.start_xy);
            v.extend_from_slice(&e.tracking_err);
            w.put_f64s(&v);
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
            r.f32s_into(&mut e.term_sums)?;
            let v = r.f64s()?;
            if v.len() != 14 || v[0] as usize >= self.worlds.len() {
                return Err("env state corrupt".into());
            }
            if v[0] as usize != e.world {
                return Err("env state assigns envs to other friction variants".into());
            }
            (e.step, e.level, e.commanded_distance, e.ret, e.noise_step) =
                (v[1] as u32, v[2] as usize, v[3], v[4] as f32, v[5] as u64);
            e.command.copy_from_slice(&v[6..9]);
            e.start_xy.copy_from_slice(&v[9..11]);
            e.tracking_err.copy_from_slice(&v[11..14]);
        }
        Ok(())
    }

    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        let layout = locomotion_layout(&self.cfg);
        let (od, cd) = (layout.obs_dim(), layout.critic_obs_dim());
        let (cfg, worlds, dq, h) = (&self.cfg, &self.worlds, &self.default_q, self.h_star);
        self.pool.install(|| {
            use rayon::prelude::*;
            self.envs
                .par_iter_mut()
                .zip(obs.par_chunks_mut(od).zip(critic_obs.par_chunks_mut(cd)))
                .for_each(|(e, (o, c))| {
                    let g = worlds[e.world].ground.clone();
                    write_loco_obs(e, cfg, &g, h, dq, o, c)
                });
        });
    }

    fn step(&mut self, actions: &[f32], out: &mut StepResult) {
        let cfg = &self.cfg;
        let action_map = cfg.action_map();
        let (dq, limits, h_star, max_steps) =
            (self.default_q, self.limits, self.h_star, self.max_steps);
        let dt = self.worlds[0].physics.control_dt();
        let terrain = &self.terrain;
        let r = &cfg.rewards;
        let weights = [
            r.track_lin_vel_xy,
            r.track_ang_vel_z,
            r.lin_vel_z,
            r.ang_vel_xy,
            r.dof_torques,
            r.dof_acc,
            r.action_rate,
            r.undesired_contacts,
            r.joint_pos_limits,
            r.flat_orientation,
            r.joint_deviation,
            r.stand_still,
            r.termination,
        ];
        let resample = (cfg.resample_s / dt).round().max(1.0) as u32;
        let push_every = (cfg.domain_rand.push_interval_s / dt).round().max(1.0) as u32;
        let rows = terrain.config.rows;
        let half_tile = terrain.config.tile_size / 2.0;
        self.pool.install(|| {
            use rayon::prelude::*;
            self.envs
                .par_iter_mut()
                .zip(actions.par_chunks(NUM_JOINTS))
                .zip(self.scratch.par_iter_mut())
                .for_each(|((e, a), s)| {
                    // Hip abduction joints use their own (smaller) scale.
                    let targets = action_map.targets(a, &dq, &limits);
                    let stable = e.sim.control_step(&targets);
                    e.step += 1;
                    if !stable {
                        e.sim.unstable_resets += 1;
                        reset_loco(e, terrain, cfg, h_star, &dq);
                        *s = (0.0, true, true, None);
                        return;
                    }
                    let mut terms = loco_terms(e, a, &dq, &limits, r.tracking_sigma2);
                    let fell =
                        e.sim.contacts.trunk_contact || e.sim.projected_gravity()[2] > cfg.fall_gz;
                    terms[12] = fell as u8 as f64;
                    let mut rew = 0.0;
                    for k in 0..13 {
                        let v = weights[k] * terms[k] * dt;
                        e.term_sums[k] += v as f32;
                        rew += v;
                    }
                    let v = e.sim.base_lin_vel();
                    let w = e.sim.base_ang_vel();
                    e.tracking_err[0] += (e.command[0] - v[0]).abs();
                    e.tracking_err[1] += (e.command[1] - v[1]).abs();
                    e.tracking_err[2] += (e.command[2] - w[2]).abs();
                    e.last_action.copy_from_slice(a);
                    e.ret += rew as f32;
                    e.commanded_distance +=
                        (e.command[0].powi(2) + e.command[1].powi(2)).sqrt() * dt;
                    if e.step % resample == 0 {
                        e.command = sample_command(&mut e.rng, cfg);
                    }
                    if e.step % push_every == 0 && cfg.domain_rand.push_vel > 0.0 {
                        let pv = cfg.domain_rand.push_vel;
                        let dv = [e.rng.gen_range(-pv..=pv), e.rng.gen_range(-pv..=pv), 0.0];
                        e.sim.push(dv);
                    }
                    let time_out = e.step >= max_steps;
                    let done = fell || time_out;
                    let mut episode = None;
                    if done {
                        // Curriculum: promote beyond half a tile, demote below half the commanded distance.
                        let p = e.sim.base_pos();
                        let walked = ((p[0] - e.start_xy[0]).powi(2)
                            + (p[1] - e.start_xy[1]).powi(2))
                        .sqrt();
                        let mut extras = e.term_sums.to_vec();
                        extras.push(e.level as f32);
                        for k in 0..3 {
                            extras.push((e.tracking_err[k] / e.step.max(1) as f64) as f32);
                        }
                        if walked > half_tile {
                            e.level += 1;
                            if e.level >= rows {
                                e.level = e.rng.gen_range(0..rows);
                            }
                        } else if walked < 0.5 * e.commanded_distance {
                            e.level = e.level.saturating_sub(1);
                        }
                        episode = Some(EpisodeStats {
                            ret: e.ret,
                            length: e.step,
                            success: Some(!fell),
                            extras,
                        });
                        reset_loco(e, terrain, cfg, h_star, &dq);
                    }
                    *s = (rew as f32, done, time_out, episode);
                });
        });
        out.episodes.clear();
        for (i, s) in self.scratch.iter_mut().enumerate() {
            out.rewards[i] = s.0;
            out.dones[i] = s.1;
            out.time_outs[i] = s.2;
            if let Some(ep) = s.3.take() {
                out.episodes.push(ep);
            }
        }
    }
}

/// Everything `quadwheel train locomotion` needs (`configs/locomotion.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocomotionTrainConfig {
    pub num_envs: usize,
    pub terrain: TerrainConfig,
    pub physics: quadwheel_sim::PhysicsConfig,
    pub task: LocomotionConfig,
    pub ppo: quadwheel_rl::PpoConfig,
}

impl Default for LocomotionTrainConfig {
    fn default() -> Self {
        LocomotionTrainConfig {
            num_envs: 256,
            terrain: TerrainConfig {
                tile_size: 8.0,
                rows: 10,
                columns: vec![
                    TerrainKind::Flat,
                    TerrainKind::SlopePyramid,
                    TerrainKind::StairsUp,
                    TerrainKind::Discrete,
                    TerrainKind::Rough,
                ],
                max_slope_deg: 25.0,
                max_step_height: 0.2,
                max_block_height: 0.15,
                ..TerrainConfig::default()
            },
            physics: quadwheel_sim::PhysicsConfig::default(),
            task: LocomotionConfig::default(),
            ppo: quadwheel_rl::PpoConfig::default(),
        }
    }
}

impl LocomotionTrainConfig {
    pub fn from_file(path: &std::path::Path) -> Result<Self, TaskError> {
        crate::config::load_layered(path)
    }
}
