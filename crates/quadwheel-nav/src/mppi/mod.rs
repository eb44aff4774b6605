//! NAV2's MPPI controller (`nav2_mppi_controller`), omnidirectional motion model.
//!
//! Each cycle: shift the previous control sequence (warm start), sample `batch_size` noised
//! control sequences, bound them by the acceleration limits from the current velocity, integrate
//! the omni model (x, y, yaw) over `time_steps` of `model_dt`, score every trajectory with the
//! configured critics plus NAV2's control cost `gamma / std^2 * u . (v - u)`, and replace the
//! sequence by the softmax(-cost / temperature) weighted average of the samples; the first control
//! is the command.
//!
//! Performance: all buffers are f32 structure-of-arrays allocated once in [`Mppi::new`]; samples
//! are processed in blocks of [`BLOCK`] so a block's trajectories stay in cache while the
//! block-local critics score it; the hot loops are branch-free and vectorise (fast sin/cos,
//! lane-parallel Gaussian noise). One thread.

// The SoA hot loops index several equal-length slices by sample; iterator zips of six or more
// slices read worse and vectorise no better.
#![allow(clippy::needless_range_loop)]

mod config;
pub mod critics;
pub mod fastmath;

pub use config::*;

use quadwheel_map::{Costmap2D, DistanceMap2D};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::types::{Pose2D, Twist};
use critics::{CriticData, GridView, LocalPath, Scratch, TrajBlock};
use fastmath::{sin_cos, NormalGen};

/// Samples per block.
pub const BLOCK: usize = 256;

/// Outcome of the last cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MppiStatus {
    /// Every sampled trajectory collided (NAV2's fail flag): the command is zero and the
    /// sequence was reset.
    pub all_collide: bool,
    /// Samples in collision.
    pub collisions: usize,
    /// Lowest trajectory cost.
    pub min_cost: f32,
    /// Furthest reached local path point.
    pub furthest_path_point: usize,
    /// Points in the pruned local path.
    pub local_path_points: usize,
}

/// Inputs of one control cycle.
#[derive(Debug, Clone, Copy)]
pub struct MppiInputs<'a> {
    /// Robot pose in the world.
    pub pose: &'a Pose2D,
    /// Current body velocity.
    pub velocity: &'a Twist,
    /// Global path (world points), as from [`crate::planner::plan`].
    pub path: &'a [(f64, f64)],
    /// Goal pose (the goal angle critic reads its yaw).
    pub goal: &'a Pose2D,
    /// Local ESDF slice for the obstacles critic.
    pub esdf: Option<&'a DistanceMap2D>,
    /// 2D costmap for the peer problem's lookup critic.
    pub costmap: Option<&'a Costmap2D>,
}

/// The speed limits of one control cycle: the configured ones, shrunk near the goal by the approach
/// scaling ([`MppiConfig::approach_velocity_scaling_dist`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedLimits {
    pub vx_min: f32,
    pub vx_max: f32,
    pub vy_max: f32,
    pub wz_max: f32,
}

impl SpeedLimits {
    /// The limits at `goal_dist` from the goal (m).
    pub fn at(cfg: &MppiConfig, goal_dist: f32) -> Self {
        let mut l = SpeedLimits {
            vx_min: cfg.vx_min,
            vx_max: cfg.vx_max,
            vy_max: cfg.vy_max,
            wz_max: cfg.wz_max,
        };
        let d = cfg.approach_velocity_scaling_dist;
        if d > 0.0 {
            let min_v = cfg.min_approach_linear_velocity;
            let floor = (min_v / cfg.vx_max).clamp(0.0, 1.0);
            let scale = (goal_dist / d).clamp(floor, 1.0);
            l.vx_max *= scale;
            l.vx_min *= scale;
            l.vy_max *= scale.max(min_v / cfg.vy_max).min(1.0);
        }
        l
    }
}

/// The MPPI controller. Create once; call [`Mppi::compute`] every `model_dt`.
#[derive(Debug, Clone)]
pub struct Mppi {
    cfg: MppiConfig,
    /// This cycle's speed limits.
    limits: SpeedLimits,
    noise_gen: NormalGen,
    // Control sequence (time_steps).
    u_vx: Vec<f32>,
    u_vy: Vec<f32>,
    u_wz: Vec<f32>,
    // Noise, sampled controls, trajectories: batch x steps, block-contiguous, time-major inside.
    n_vx: Vec<f32>,
    n_vy: Vec<f32>,
    n_wz: Vec<f32>,
    c_vx: Vec<f32>,
    c_vy: Vec<f32>,
    c_wz: Vec<f32>,
    t_x: Vec<f32>,
    t_y: Vec<f32>,
    t_yaw: Vec<f32>,
    costs: Vec<f32>,
    x_end: Vec<f32>,
    y_end: Vec<f32>,
    // Per-block rollout state.
    s_x: Vec<f32>,
    s_y: Vec<f32>,
    s_yaw: Vec<f32>,
    s_vx: Vec<f32>,
    s_vy: Vec<f32>,
    s_wz: Vec<f32>,
    scratch: Scratch,
    path: LocalPath,
    cost_lut: [f32; 256],
    /// The peer costmap converted to f32 costs each cycle (grown, never shrunk).
    cost_f32: Vec<f32>,
    optimal: Vec<[f32; 3]>,
    /// The last four applied controls, oldest first (Savitzky-Golay padding).
    history: [[f32; 3]; 4],
    sg_buf: Vec<f32>,
    status: MppiStatus,
    seeded_noise: bool,
}

impl Mppi {
    /// A controller; `seed` fixes the noise stream. Panics only if `cfg` fails
    /// [`MppiConfig::validate`] (use [`Mppi::try_new`] for user configs).
    pub fn new(cfg: MppiConfig, seed: u64) -> Self {
        match Self::try_new(cfg, seed) {
            Ok(m) => m,
            Err(e) => panic!("invalid MPPI config: {e}"),
        }
    }

    /// A controller, refusing an invalid config with the field's name.
    pub fn try_new(cfg: MppiConfig, seed: u64) -> Result<Self, String> {
        cfg.validate()?;
        let (k, t) = (cfg.batch_size, cfg.time_steps);
        let kt = k * t;
        let b = BLOCK.min(k);
        let mut seeder = ChaCha8Rng::seed_from_u64(seed);
        let noise_gen = NormalGen::new(seeder.next_u64());
        let mut lut = [0.0f32; 256];
        for (c, v) in lut.iter_mut().enumerate() {
            *v = if c >= 253 {
                cfg.peer.lethal_cost
            } else {
                c as f32 / 252.0
            };
        }
        let mut m = Self {
            u_vx: vec![0.0; t],
            u_vy: vec![0.0; t],
            u_wz: vec![0.0; t],
            n_vx: vec![0.0; kt],
            n_vy: vec![0.0; kt],
            n_wz: vec![0.0; kt],
            c_vx: vec![0.0; kt],
            c_vy: vec![0.0; kt],
            c_wz: vec![0.0; kt],
            t_x: vec![0.0; kt],
            t_y: vec![0.0; kt],
            t_yaw: vec![0.0; kt],
            costs: vec![0.0; k],
            x_end: vec![0.0; k],
            y_end: vec![0.0; k],
            s_x: vec![0.0; b],
            s_y: vec![0.0; b],
            s_yaw: vec![0.0; b],
            s_vx: vec![0.0; b],
            s_vy: vec![0.0; b],
            s_wz: vec![0.0; b],
            scratch: Scratch::new(b),
            path: LocalPath {
                x: Vec::with_capacity(256),
                y: Vec::with_capacity(256),
                s: Vec::with_capacity(256),
                valid: Vec::with_capacity(256),
            },
            cost_lut: lut,
            cost_f32: Vec::new(),
            optimal: vec![[0.0; 3]; t],
            history: [[0.0; 3]; 4],
            sg_buf: vec![0.0; t + 8],
            status: MppiStatus::default(),
            seeded_noise: false,
            limits: SpeedLimits::at(&cfg, f32::INFINITY),
            noise_gen,
            cfg,
        };
        m.draw_noise_all();
        Ok(m)
    }

    /// The configuration.
    pub fn config(&self) -> &MppiConfig {
        &self.cfg
    }

    /// Zeroes the control sequence (NAV2's reset), e.g. on a new goal or after a recovery.
    pub fn reset(&mut self) {
        self.u_vx.fill(0.0);
        self.u_vy.fill(0.0);
        self.u_wz.fill(0.0);
        self.history = [[0.0; 3]; 4];
        if !self.cfg.regenerate_noises {
            self.draw_noise_all();
        }
    }

    /// The last cycle's outcome.
    pub fn status(&self) -> MppiStatus {
        self.status
    }

    /// The optimal trajectory of the last cycle: (x, y, yaw) at each step (for plotting).
    pub fn optimal_trajectory(&self) -> &[[f32; 3]] {
        &self.optimal
    }

    /// The current control sequence (vx, vy, wz), after the last cycle's update.
    pub fn control_sequence(&self) -> (&[f32], &[f32], &[f32]) {
        (&self.u_vx, &self.u_vy, &self.u_wz)
    }

    /// Sampled trajectory `k`'s (x, y) points from the last cycle (for plotting).
    pub fn sampled_trajectory(&self, k: usize) -> Vec<(f32, f32)> {
        let t = self.cfg.time_steps;
        if k >= self.cfg.batch_size {
            return Vec::new();
        }
        let (base, n, kk) = self.block_of(k);
        (0..t)
            .map(|s| (self.t_x[base + s * n + kk], self.t_y[base + s * n + kk]))
            .collect()
    }

    fn block_of(&self, k: usize) -> (usize, usize, usize) {
        let b = k / BLOCK;
        let start = b * BLOCK;
        let n = BLOCK.min(self.cfg.batch_size - start);
        (start * self.cfg.time_steps, n, k - start)
    }

    fn draw_noise_all(&mut self) {
        self.noise_gen.fill(&mut self.n_vx, self.cfg.vx_std);
        self.noise_gen.fill(&mut self.n_vy, self.cfg.vy_std);
        self.noise_gen.fill(&mut self.n_wz, self.cfg.wz_std);
        self.seeded_noise = true;
    }

    /// One control cycle with the ESDF slice (the full critic set). Returns the command.
    pub fn compute(
        &mut self,
        pose: &Pose2D,
        velocity: &Twist,
        path: &[(f64, f64)],
        goal: &Pose2D,
        local_esdf: &DistanceMap2D,
    ) -> Twist {
        self.compute_with(&MppiInputs {
            pose,
            velocity,
            path,
            goal,
            esdf: Some(local_esdf),
            costmap: None,
        })
    }

    /// One control cycle on general inputs. Returns the command.
    pub fn compute_with(&mut self, inp: &MppiInputs<'_>) -> Twist {
        let cfg_t = self.cfg.time_steps;
        let dt = self.cfg.model_dt;
        let pose = [inp.pose.x as f32, inp.pose.y as f32, inp.pose.yaw as f32];
        let vel = [
            inp.velocity.vx as f32,
            inp.velocity.vy as f32,
            inp.velocity.wz as f32,
        ];
        let goal = [inp.goal.x as f32, inp.goal.y as f32, inp.goal.yaw as f32];
        let goal_dist = ((pose[0] - goal[0]).powi(2) + (pose[1] - goal[1]).powi(2)).sqrt();
        // Approach scaling: this cycle's linear speed limits shrink near the goal.
        let goal_dist_m = (inp.pose.x - inp.goal.x).hypot(inp.pose.y - inp.goal.y) as f32;
        self.limits = SpeedLimits::at(&self.cfg, goal_dist_m);
        let esdf = inp.esdf.and_then(grid_view);
        self.prepare_path(inp.pose, inp.path, inp.goal, esdf.as_ref());

        if !self.seeded_noise {
            self.draw_noise_all();
        }
        // Fresh noise is drawn block by block, just before the block's rollout, so it is still in
        // cache when read.
        let regenerate = self.cfg.regenerate_noises;

        // Pass 1: rollout and block-local critics.
        self.costs.fill(0.0);
        let k_total = self.cfg.batch_size;
        // Moved out for the cycle (no allocation) so the view does not borrow `self`.
        let mut cost_buf = std::mem::take(&mut self.cost_f32);
        let costview = match inp.costmap {
            Some(cm) if self.cfg.critics.contains(&CriticKind::CostmapLookup) => {
                convert_costmap(cm, &self.cost_lut, &mut cost_buf)
            }
            _ => None,
        };
        let mut collisions = 0usize;
        let mut start = 0;
        while start < k_total {
            let n = BLOCK.min(k_total - start);
            let base = start * cfg_t;
            if regenerate {
                let r = base..base + n * cfg_t;
                self.noise_gen
                    .fill(&mut self.n_vx[r.clone()], self.cfg.vx_std);
                self.noise_gen
                    .fill(&mut self.n_vy[r.clone()], self.cfg.vy_std);
                self.noise_gen.fill(&mut self.n_wz[r], self.cfg.wz_std);
            }
            self.rollout_block(base, n, pose, vel, start);
            let data = CriticData {
                cfg: &self.cfg,
                limits: self.limits,
                pose,
                goal,
                goal_dist,
                path: &self.path,
                furthest: 0,
                esdf,
                costmap: costview,
                dt,
            };
            let r = base..base + n * cfg_t;
            let tb = TrajBlock {
                n,
                steps: cfg_t,
                vx: &self.c_vx[r.clone()],
                vy: &self.c_vy[r.clone()],
                wz: &self.c_wz[r.clone()],
                x: &self.t_x[r.clone()],
                y: &self.t_y[r.clone()],
                yaw: &self.t_yaw[r],
            };
            let costs = &mut self.costs[start..start + n];
            for &kind in &self.cfg.critics {
                if !critics::needs_furthest(kind) {
                    collisions += critics::score(kind, &data, &tb, costs, &mut self.scratch);
                }
            }
            let last = (cfg_t - 1) * n;
            self.x_end[start..start + n].copy_from_slice(&tb.x[last..last + n]);
            self.y_end[start..start + n].copy_from_slice(&tb.y[last..last + n]);
            start += n;
        }

        // Pass 2: path critics, which need the furthest reached path point over all samples.
        let mut furthest = 0;
        if self.cfg.critics.iter().any(|&k| critics::needs_furthest(k)) {
            furthest = critics::furthest_reached(&self.path, &self.x_end, &self.y_end);
            let data = CriticData {
                cfg: &self.cfg,
                limits: self.limits,
                pose,
                goal,
                goal_dist,
                path: &self.path,
                furthest,
                esdf,
                costmap: costview,
                dt,
            };
            let mut start = 0;
            while start < k_total {
                let n = BLOCK.min(k_total - start);
                let base = start * cfg_t;
                let r = base..base + n * cfg_t;
                let tb = TrajBlock {
                    n,
                    steps: cfg_t,
                    vx: &self.c_vx[r.clone()],
                    vy: &self.c_vy[r.clone()],
                    wz: &self.c_wz[r.clone()],
                    x: &self.t_x[r.clone()],
                    y: &self.t_y[r.clone()],
                    yaw: &self.t_yaw[r],
                };
                let costs = &mut self.costs[start..start + n];
                for &kind in &self.cfg.critics {
                    if critics::needs_furthest(kind) {
                        critics::score(kind, &data, &tb, costs, &mut self.scratch);
                    }
                }
                start += n;
            }
        }

        self.cost_f32 = cost_buf;
        let all_collide = self.cfg.critics.contains(&CriticKind::Obstacles)
            && esdf.is_some()
            && collisions == k_total;
        let min_cost = self.costs.iter().copied().fold(f32::INFINITY, f32::min);
        self.status = MppiStatus {
            all_collide,
            collisions,
            min_cost,
            furthest_path_point: furthest,
            local_path_points: self.path.len(),
        };
        if all_collide {
            tracing::warn!("MPPI: every sampled trajectory collides; stopping and resetting");
            self.reset();
            self.roll_optimal(pose, vel);
            return Twist::ZERO;
        }
        self.update_sequence(min_cost, vel);
        self.roll_optimal(pose, vel);
        self.history.rotate_left(1);
        self.history[3] = [self.u_vx[0], self.u_vy[0], self.u_wz[0]];
        let cmd = Twist::new(
            f64::from(self.u_vx[0]),
            f64::from(self.u_vy[0]),
            f64::from(self.u_wz[0]),
        );
        self.shift();
        cmd
    }

    /// Noised controls -> acceleration-bounded velocities -> poses, for one block; adds the
    /// control cost (gamma term) to `costs`.
    fn rollout_block(
        &mut self,
        base: usize,
        n: usize,
        pose: [f32; 3],
        vel: [f32; 3],
        start: usize,
    ) {
        let cfg = &self.cfg;
        let t_steps = cfg.time_steps;
        let dt = cfg.model_dt;
        let (dvx_up, dvx_dn) = (cfg.ax_max * dt, cfg.ax_min * dt); // dn < 0
        let dvy = cfg.ay_max * dt;
        let dwz = cfg.az_max * dt;
        let gx = cfg.gamma / (cfg.vx_std * cfg.vx_std);
        let gy = cfg.gamma / (cfg.vy_std * cfg.vy_std);
        let gw = cfg.gamma / (cfg.wz_std * cfg.wz_std);
        let sx = &mut self.s_x[..n];
        let sy = &mut self.s_y[..n];
        let syaw = &mut self.s_yaw[..n];
        let svx = &mut self.s_vx[..n];
        let svy = &mut self.s_vy[..n];
        let swz = &mut self.s_wz[..n];
        sx.fill(pose[0]);
        sy.fill(pose[1]);
        syaw.fill(pose[2]);
        svx.fill(vel[0]);
        svy.fill(vel[1]);
        swz.fill(vel[2]);
        let costs = &mut self.costs[start..start + n];
        for t in 0..t_steps {
            let r = base + t * n..base + (t + 1) * n;
            let nvx = &self.n_vx[r.clone()];
            let nvy = &self.n_vy[r.clone()];
            let nwz = &self.n_wz[r.clone()];
            let cvx = &mut self.c_vx[r.clone()];
            let cvy = &mut self.c_vy[r.clone()];
            let cwz = &mut self.c_wz[r.clone()];
            let tx = &mut self.t_x[r.clone()];
            let ty = &mut self.t_y[r.clone()];
            let tyaw = &mut self.t_yaw[r];
            let (ux, uy, uw) = (self.u_vx[t], self.u_vy[t], self.u_wz[t]);
            for k in 0..n {
                // Acceleration bounds from the previous velocity (NAV2 motion model).
                let (pvx, pvy, pwz) = (svx[k], svy[k], swz[k]);
                let (lo, hi) = if pvx > 0.0 {
                    (pvx + dvx_dn, pvx + dvx_up)
                } else {
                    (pvx - dvx_up, pvx - dvx_dn)
                };
                let vx = (ux + nvx[k]).max(lo).min(hi);
                let vy = (uy + nvy[k]).max(pvy - dvy).min(pvy + dvy);
                let wz = (uw + nwz[k]).max(pwz - dwz).min(pwz + dwz);
                costs[k] += gx * ux * (vx - ux) + gy * uy * (vy - uy) + gw * uw * (wz - uw);
                let (s, c) = sin_cos(syaw[k]);
                let x = sx[k] + (vx * c - vy * s) * dt;
                let y = sy[k] + (vx * s + vy * c) * dt;
                let yaw = syaw[k] + wz * dt;
                svx[k] = vx;
                svy[k] = vy;
                swz[k] = wz;
                sx[k] = x;
                sy[k] = y;
                syaw[k] = yaw;
                cvx[k] = vx;
                cvy[k] = vy;
                cwz[k] = wz;
                tx[k] = x;
                ty[k] = y;
                tyaw[k] = yaw;
            }
        }
    }

    /// Softmax-weighted average of the sampled controls, then the sequence's limits.
    fn update_sequence(&mut self, min_cost: f32, vel: [f32; 3]) {
        let inv_temp = 1.0 / self.cfg.temperature;
        let mut sum = 0.0f32;
        for c in self.costs.iter_mut() {
            let w = (-(*c - min_cost) * inv_temp).exp();
            *c = w;
            sum += w;
        }
        let inv_sum = 1.0 / sum;
        for w in self.costs.iter_mut() {
            *w *= inv_sum;
        }
        let t_steps = self.cfg.time_steps;
        self.u_vx.fill(0.0);
        self.u_vy.fill(0.0);
        self.u_wz.fill(0.0);
        let k_total = self.cfg.batch_size;
        let mut start = 0;
        while start < k_total {
            let n = BLOCK.min(k_total - start);
            let base = start * t_steps;
            let w = &self.costs[start..start + n];
            for t in 0..t_steps {
                let r = base + t * n..base + (t + 1) * n;
                let (cvx, cvy, cwz) = (&self.c_vx[r.clone()], &self.c_vy[r.clone()], &self.c_wz[r]);
                self.u_vx[t] += dot(w, cvx);
                self.u_vy[t] += dot(w, cvy);
                self.u_wz[t] += dot(w, cwz);
            }
            start += n;
        }
        if self.cfg.savitzky_golay {
            self.savitzky_golay();
        }
        // applyControlSequenceConstraints: velocity limits, then acceleration from the current
        // velocity along the sequence.
        let (cfg, lim) = (&self.cfg, self.limits);
        let dt = cfg.model_dt;
        let (mut pvx, mut pvy, mut pwz) = (vel[0], vel[1], vel[2]);
        for t in 0..t_steps {
            let vx = self.u_vx[t].clamp(lim.vx_min, lim.vx_max);
            let (lo, hi) = if pvx > 0.0 {
                (pvx + cfg.ax_min * dt, pvx + cfg.ax_max * dt)
            } else {
                (pvx - cfg.ax_max * dt, pvx - cfg.ax_min * dt)
            };
            let vx = vx.max(lo).min(hi);
            let vy = self.u_vy[t]
                .clamp(-lim.vy_max, lim.vy_max)
                .max(pvy - cfg.ay_max * dt)
                .min(pvy + cfg.ay_max * dt);
            let wz = self.u_wz[t]
                .clamp(-lim.wz_max, lim.wz_max)
                .max(pwz - cfg.az_max * dt)
                .min(pwz + cfg.az_max * dt);
            // The velocity limits win over the acceleration window: when the measured velocity
            // is above a limit (a tracker overshooting the command), the window alone would keep
            // the command above it and the overshoot would feed on itself.
            let vx = vx.clamp(lim.vx_min, lim.vx_max);
            let vy = vy.clamp(-lim.vy_max, lim.vy_max);
            let wz = wz.clamp(-lim.wz_max, lim.wz_max);
            self.u_vx[t] = vx;
            self.u_vy[t] = vy;
            self.u_wz[t] = wz;
            (pvx, pvy, pwz) = (vx, vy, wz);
        }
    }

    /// NAV2's `savitskyGolayFilter`: 9-point quadratic smoothing of each control channel,
    /// padded in front with the last four applied controls and at the end with the last control.
    fn savitzky_golay(&mut self) {
        const C: [f32; 9] = [-21.0, 14.0, 39.0, 54.0, 59.0, 54.0, 39.0, 14.0, -21.0];
        const NORM: f32 = 1.0 / 231.0;
        let t_steps = self.cfg.time_steps;
        let buf = &mut self.sg_buf;
        for (ch, u) in [&mut self.u_vx, &mut self.u_vy, &mut self.u_wz]
            .into_iter()
            .enumerate()
        {
            for i in 0..4 {
                buf[i] = self.history[i][ch];
            }
            buf[4..4 + t_steps].copy_from_slice(u);
            let last = u[t_steps - 1];
            for v in &mut buf[4 + t_steps..] {
                *v = last;
            }
            for (t, out) in u.iter_mut().enumerate() {
                let w = &buf[t..t + 9];
                *out = NORM * (0..9).map(|j| C[j] * w[j]).sum::<f32>();
            }
        }
    }

    fn roll_optimal(&mut self, pose: [f32; 3], _vel: [f32; 3]) {
        let dt = self.cfg.model_dt;
        let [mut x, mut y, mut yaw] = pose;
        for t in 0..self.cfg.time_steps {
            let (s, c) = sin_cos(yaw);
            let (vx, vy, wz) = (self.u_vx[t], self.u_vy[t], self.u_wz[t]);
            x += (vx * c - vy * s) * dt;
            y += (vx * s + vy * c) * dt;
            yaw += wz * dt;
            self.optimal[t] = [x, y, yaw];
        }
    }

    /// Warm start: drop the applied control, repeat the last.
    fn shift(&mut self) {
        for u in [&mut self.u_vx, &mut self.u_vy, &mut self.u_wz] {
            u.rotate_left(1);
            let n = u.len();
            u[n - 1] = u[n - 2];
        }
    }

    /// Prunes the global path to the local one: from the robot's nearest point forward
    /// `prune_distance` of arc length (the goal alone when the path is empty).
    fn prepare_path(
        &mut self,
        pose: &Pose2D,
        path: &[(f64, f64)],
        goal: &Pose2D,
        esdf: Option<&GridView<'_>>,
    ) {
        let lp = &mut self.path;
        lp.x.clear();
        lp.y.clear();
        lp.s.clear();
        lp.valid.clear();
        let fallback = [(goal.x, goal.y)];
        let path = if path.is_empty() { &fallback[..] } else { path };
        let mut best = 0;
        let mut dbest = f64::INFINITY;
        for (i, &(x, y)) in path.iter().enumerate() {
            let d = (x - pose.x).powi(2) + (y - pose.y).powi(2);
            if d < dbest {
                dbest = d;
                best = i;
            }
        }
        let prune = f64::from(self.cfg.prune_distance);
        let r = self.cfg.obstacles.robot_radius;
        let mut s = 0.0f64;
        let mut prev = path[best];
        for &(x, y) in &path[best..] {
            s += (x - prev.0).hypot(y - prev.1);
            if s > prune && !lp.x.is_empty() {
                break;
            }
            prev = (x, y);
            lp.x.push(x as f32);
            lp.y.push(y as f32);
            lp.s.push(s as f32);
            let ok = esdf.is_none_or(|m| m.lookup(x as f32, y as f32, f32::INFINITY) > r);
            lp.valid.push(ok);
        }
    }
}

fn grid_view(dm: &DistanceMap2D) -> Option<GridView<'_>> {
    (dm.width > 0 && dm.height > 0 && dm.resolution > 0.0 && dm.data.len() == dm.width * dm.height)
        .then(|| GridView {
            data: &dm.data,
            ox: dm.origin[0] as f32,
            oy: dm.origin[1] as f32,
            inv_res: (1.0 / dm.resolution) as f32,
            width: dm.width,
            height: dm.height,
        })
}

/// Dot product with 16 independent partial sums (vectorises; a single running sum would be a
/// serial chain under strict float semantics).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; L];
    let (ca, cb) = (a.chunks_exact(L), b.chunks_exact(L));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..L {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

/// Converts `cm` to f32 costs through `lut` into `buf`; a view on `buf`.
fn convert_costmap<'a>(
    cm: &Costmap2D,
    lut: &[f32; 256],
    buf: &'a mut Vec<f32>,
) -> Option<GridView<'a>> {
    if cm.width == 0
        || cm.height == 0
        || cm.resolution <= 0.0
        || cm.data.len() != cm.width * cm.height
    {
        return None;
    }
    buf.clear();
    buf.extend(cm.data.iter().map(|&c| lut[c as usize]));
    Some(GridView {
        data: buf,
        ox: cm.origin[0] as f32,
        oy: cm.origin[1] as f32,
        inv_res: (1.0 / cm.resolution) as f32,
        width: cm.width,
        height: cm.height,
    })
}
