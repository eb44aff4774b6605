//! Sensors with noise models: the height scan (read from the terrain's own height function), the
//! depth camera (cast with `mj_multiRay`), and IMU noise.

use crate::model::Ground;
use crate::robot_sim::{rotate, RobotSim};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// The privileged height scan: a yaw-aligned grid around the base (paper: 187 = 17 x 11 points
/// over 1.6 x 1.0 m at 0.1 m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeightScanConfig {
    pub nx: usize,
    pub ny: usize,
    pub resolution: f64,
}

impl Default for HeightScanConfig {
    fn default() -> Self {
        HeightScanConfig {
            nx: 17,
            ny: 11,
            resolution: 0.1,
        }
    }
}

impl HeightScanConfig {
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Writes, for each scan point, the terrain height below it relative to the base: `base_z - h`.
/// Points are yaw-aligned around the base, x-major (x forward, then y left).
pub fn height_scan(
    cfg: &HeightScanConfig,
    ground: &Ground,
    base: [f64; 3],
    yaw: f64,
    out: &mut [f32],
) {
    let (s, c) = yaw.sin_cos();
    let x0 = -((cfg.nx - 1) as f64) * cfg.resolution / 2.0;
    let y0 = -((cfg.ny - 1) as f64) * cfg.resolution / 2.0;
    let mut k = 0;
    for ix in 0..cfg.nx {
        let lx = x0 + ix as f64 * cfg.resolution;
        for iy in 0..cfg.ny {
            let ly = y0 + iy as f64 * cfg.resolution;
            let wx = base[0] + c * lx - s * ly;
            let wy = base[1] + s * lx + c * ly;
            out[k] = (base[2] - ground.height_at(wx, wy)) as f32;
            k += 1;
        }
    }
}

/// A RealSense-like depth camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthCameraConfig {
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    pub min_range: f64,
    pub max_range: f64,
    /// Noise std = `noise_k * z^2` (m), RealSense-like.
    pub noise_k: f64,
    /// Probability that a pixel returns nothing.
    pub dropout: f64,
    /// Camera position in the base frame (x forward, y left, z up), m.
    pub mount_pos: [f64; 3],
    /// Downward pitch of the camera, degrees.
    pub mount_pitch_deg: f64,
}

impl Default for DepthCameraConfig {
    fn default() -> Self {
        DepthCameraConfig {
            width: 80,
            height: 60,
            hfov_deg: 87.0,
            min_range: 0.2,
            max_range: 6.0,
            noise_k: 0.002,
            dropout: 0.01,
            mount_pos: [0.28, 0.0, 0.05],
            mount_pitch_deg: 10.0,
        }
    }
}

/// Casts a depth frame. `depth` gets z-depth along the optical axis (m; 0 = no return), row-major.
/// Pose of the camera's optical frame (z forward, x right, y down) in the world is returned as
/// (position, quaternion w,x,y,z) so mapping can integrate the frame.
pub struct DepthCamera {
    pub config: DepthCameraConfig,
    /// Unit ray directions in the camera optical frame, and their z components.
    rays_cam: Vec<[f64; 3]>,
    dirs_world: Vec<f64>,
    dist: Vec<f64>,
    geomid: Vec<i32>,
}

/// The cutoff handed to `mj_multiRay` (m): large enough that it culls nothing in a world.
const RAY_CUTOFF: f64 = 1e6;

impl DepthCamera {
    pub fn new(config: DepthCameraConfig) -> Self {
        let (w, h) = (config.width, config.height);
        let fx = (w as f64 / 2.0) / (config.hfov_deg.to_radians() / 2.0).tan();
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let mut rays_cam = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let d = [(u as f64 - cx) / fx, (v as f64 - cy) / fx, 1.0];
                let n = (d[0] * d[0] + d[1] * d[1] + 1.0).sqrt();
                rays_cam.push([d[0] / n, d[1] / n, d[2] / n]);
            }
        }
        DepthCamera {
            config,
            rays_cam,
            dirs_world: vec![0.0; 3 * w * h],
            dist: vec![0.0; w * h],
            geomid: vec![0; w * h],
        }
    }

    /// Focal length in pixels (square pixels).
    pub fn fx(&self) -> f64 {
        (self.config.width as f64 / 2.0) / (self.config.hfov_deg.to_radians() / 2.0).tan()
    }

    /// Camera optical-frame orientation relative to the base: optical z = base x (pitched down), x = -base y, y = -base z.
    pub fn optical_in_base(&self) -> [f64; 4] {
        // Base-from-optical rotation: columns are optical axes in base coordinates.
        let p = self.config.mount_pitch_deg.to_radians();
        let (sp, cp) = p.sin_cos();
        // optical z (forward, pitched down), optical x = right = -y_base, optical y = down.
        let zc = [cp, 0.0, -sp];
        let xc = [0.0, -1.0, 0.0];
        let yc = [-sp, 0.0, -cp];
        mat_to_quat([
            [xc[0], yc[0], zc[0]],
            [xc[1], yc[1], zc[1]],
            [xc[2], yc[2], zc[2]],
        ])
    }

    /// World pose of the optical frame given the base pose.
    pub fn world_pose(&self, base_pos: [f64; 3], base_quat: [f64; 4]) -> ([f64; 3], [f64; 4]) {
        let off = rotate(base_quat, self.config.mount_pos);
        let pos = [
            base_pos[0] + off[0],
            base_pos[1] + off[1],
            base_pos[2] + off[2],
        ];
        (pos, quat_mul(base_quat, self.optical_in_base()))
    }

    /// Renders into `depth` (len width*height) from the robot's current pose, adding noise.
    pub fn capture<R: Rng>(
        &mut self,
        sim: &mut RobotSim,
        rng: &mut R,
        depth: &mut [f32],
    ) -> ([f64; 3], [f64; 4]) {
        let (pos, q) = self.world_pose(sim.base_pos(), sim.base_quat());
        for (k, r) in self.rays_cam.iter().enumerate() {
            let d = rotate(q, *r);
            self.dirs_world[3 * k..3 * k + 3].copy_from_slice(&d);
        }
        sim.physics.multi_ray(
            pos,
            &self.dirs_world,
            &mut self.dist,
            &mut self.geomid,
            // Not `max_range`: mj_multiRay's cutoff culls geoms by the distance to their *centre*,
            // so the infinite floor (centred at the origin) vanished from every frame taken more
            // than `max_range` from the origin. Returns past `max_range` are dropped below.
            RAY_CUTOFF,
        );
        let c = &self.config;
        for (k, r) in self.rays_cam.iter().enumerate() {
            let t = self.dist[k];
            let mut z = if self.geomid[k] >= 0 && t >= 0.0 {
                t * r[2]
            } else {
                0.0
            };
            if z > 0.0 {
                if z < c.min_range || z > c.max_range || rng.gen::<f64>() < c.dropout {
                    z = 0.0;
                } else if c.noise_k > 0.0 {
                    let sd = c.noise_k * z * z;
                    if let Ok(n) = Normal::new(0.0, sd) {
                        z += n.sample(rng);
                    }
                }
            }
            depth[k] = z.max(0.0) as f32;
        }
        (pos, q)
    }
}

/// IMU noise: white noise plus a constant bias per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuNoiseConfig {
    pub gyro_std: f64,
    pub accel_std: f64,
    pub gyro_bias_std: f64,
    pub accel_bias_std: f64,
}

impl Default for ImuNoiseConfig {
    fn default() -> Self {
        ImuNoiseConfig {
            gyro_std: 0.01,
            accel_std: 0.05,
            gyro_bias_std: 0.005,
            accel_bias_std: 0.05,
        }
    }
}

/// An IMU with white noise and a constant per-episode bias on gyro and accelerometer (base frame).
pub struct ImuSensor {
    pub config: ImuNoiseConfig,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
}

impl ImuSensor {
    /// A sensor whose biases are drawn from `rng` (call again per episode for new biases).
    pub fn new<R: Rng>(config: ImuNoiseConfig, rng: &mut R) -> Self {
        let draw = |rng: &mut R, sd: f64| -> [f64; 3] {
            match Normal::new(0.0, sd.max(0.0)) {
                Ok(n) if sd > 0.0 => std::array::from_fn(|_| n.sample(rng)),
                _ => [0.0; 3],
            }
        };
        let gyro_bias = draw(rng, config.gyro_bias_std);
        let accel_bias = draw(rng, config.accel_bias_std);
        ImuSensor {
            config,
            gyro_bias,
            accel_bias,
        }
    }

    /// The true biases (for tests and for judging an estimator).
    pub fn biases(&self) -> ([f64; 3], [f64; 3]) {
        (self.gyro_bias, self.accel_bias)
    }

    /// (gyro rad/s, specific force m/s^2) with bias and white noise, from MuJoCo's IMU sensors.
    pub fn read<R: Rng>(&self, sim: &RobotSim, rng: &mut R) -> ([f64; 3], [f64; 3]) {
        let (g, a) = sim.imu();
        let noisy = |v: [f64; 3], b: [f64; 3], sd: f64, rng: &mut R| -> [f64; 3] {
            let n = Normal::new(0.0, sd.max(0.0)).ok().filter(|_| sd > 0.0);
            std::array::from_fn(|k| v[k] + b[k] + n.map_or(0.0, |n| n.sample(rng)))
        };
        (
            noisy(g, self.gyro_bias, self.config.gyro_std, rng),
            noisy(a, self.accel_bias, self.config.accel_std, rng),
        )
    }
}

/// Uniform noise U[-n, n] added in place (the paper's observation noise model).
pub fn add_uniform_noise<R: Rng>(rng: &mut R, values: &mut [f32], n: f32) {
    if n > 0.0 {
        for v in values {
            *v += rng.gen_range(-n..=n);
        }
    }
}

/// Hamilton product of quaternions (w, x, y, z): the project's one quaternion product.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rotation matrix (row-major) to unit quaternion (w, x, y, z).
pub fn mat_to_quat(m: [[f64; 3]; 3]) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}
