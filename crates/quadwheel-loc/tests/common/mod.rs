//! Shared simulation harness: record IMU + depth along a trajectory, replay into a localizer.
#![allow(dead_code)]

use nalgebra::Isometry3;
use quadwheel_loc::synthetic::{render_depth, BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use quadwheel_loc::{CameraMount, LocalizationUpdate, Localizer, LocalizerConfig};
use quadwheel_map::{CameraIntrinsics, DepthImage, ImuSample};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Recorded sensor data with ground truth.
pub struct SensorLog {
    pub imu: Vec<ImuSample>,
    pub frames: Vec<DepthImage>,
    pub truth: Vec<Isometry3<f64>>,
}

pub struct Recording<'a> {
    pub traj: ShakingCircle,
    pub duration: f64,
    pub imu_hz: f64,
    pub cam_hz: f64,
    pub intr: CameraIntrinsics,
    pub mount: CameraMount,
    pub imu_noise: ImuNoise,
    pub depth_noise: Option<DepthNoise>,
    pub seed: u64,
    /// Truth pose = traj pose composed with this offset (world frame, left) from `kidnap.0` on.
    pub kidnap: Option<(f64, Isometry3<f64>)>,
    pub world: &'a BoxWorld,
}

impl Recording<'_> {
    pub fn truth(&self, t: f64) -> Isometry3<f64> {
        let p = self.traj.state(t).pose;
        match self.kidnap {
            Some((tk, off)) if t >= tk => off * p,
            _ => p,
        }
    }

    pub fn record(&self) -> SensorLog {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let n_imu = (self.duration * self.imu_hz).round() as usize;
        let imu = (0..=n_imu)
            .map(|k| {
                self.imu_noise
                    .apply(&self.traj.imu(k as f64 / self.imu_hz), &mut rng)
            })
            .collect();
        let n_cam = (self.duration * self.cam_hz).round() as usize;
        let body_cam = self.mount.body_cam();
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        for j in 1..=n_cam {
            let t = j as f64 / self.cam_hz;
            let body = self.truth(t);
            let mut img = render_depth(self.world, &self.intr, &(body * body_cam), 6.0, t);
            if let Some(n) = &self.depth_noise {
                n.apply(&mut img, &mut rng);
            }
            frames.push(img);
            truth.push(body);
        }
        SensorLog { imu, frames, truth }
    }
}

pub struct Replay {
    pub updates: Vec<LocalizationUpdate>,
    pub errors: Vec<f64>,
    pub localizer: Localizer,
}

pub fn replay(
    log: &SensorLog,
    cfg: LocalizerConfig,
    initial: Isometry3<f64>,
    world: &BoxWorld,
) -> Replay {
    let mut loc = Localizer::new(cfg, initial).expect("valid config");
    let mut k = 0;
    let mut updates = Vec::new();
    let mut errors = Vec::new();
    for (img, truth) in log.frames.iter().zip(&log.truth) {
        while k < log.imu.len() && log.imu[k].stamp <= img.stamp + 1e-9 {
            loc.on_imu(&log.imu[k]);
            k += 1;
        }
        let u = loc.on_depth(img, world);
        errors.push((u.pose.translation.vector - truth.translation.vector).norm());
        updates.push(u);
    }
    Replay {
        updates,
        errors,
        localizer: loc,
    }
}

pub fn rmse(errors: &[f64]) -> f64 {
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt()
}
