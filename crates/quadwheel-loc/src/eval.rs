//! Record-and-replay harness on synthetic sensors: record IMU samples and depth frames along a
//! trajectory in a [`BoxWorld`], replay them into a [`Localizer`] and measure the translation error
//! against ground truth. Used by the tests, and usable by `quadwheel eval localization` until the
//! simulator provides the sensor streams (the replay side works on any [`SensorLog`]).

use crate::synthetic::{render_depth, BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use crate::{CameraMount, LocError, LocalizationUpdate, Localizer, LocalizerConfig};
use nalgebra::Isometry3;
use quadwheel_map::{CameraIntrinsics, DepthImage, ImuSample, SignedDistanceField};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Recorded sensor streams with the true body pose of every frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLog {
    /// IMU samples, time-ordered.
    pub imu: Vec<ImuSample>,
    /// Depth frames, time-ordered.
    pub frames: Vec<DepthImage>,
    /// True `T_world_body` at each frame.
    pub truth: Vec<Isometry3<f64>>,
}

/// How to record a [`SensorLog`].
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The trajectory (and exact IMU).
    pub traj: ShakingCircle,
    /// Length (s).
    pub duration: f64,
    /// IMU rate (Hz).
    pub imu_hz: f64,
    /// Depth rate (Hz).
    pub cam_hz: f64,
    /// Depth camera intrinsics.
    pub intr: CameraIntrinsics,
    /// Depth camera mount.
    pub mount: CameraMount,
    /// IMU noise and biases.
    pub imu_noise: ImuNoise,
    /// Depth noise (`None` = noiseless).
    pub depth_noise: Option<DepthNoise>,
    /// Depth frames in `[t0, t1)` are blank (camera blinded / looking at nothing).
    pub blind: Option<(f64, f64)>,
    /// From `kidnap.0` on, the true pose is `kidnap.1 * trajectory pose` (a push unseen by the IMU).
    pub kidnap: Option<(f64, Isometry3<f64>)>,
    /// Depth render range (m).
    pub max_range: f64,
    /// Noise seed.
    pub seed: u64,
}

impl Scenario {
    /// A default scenario in [`BoxWorld::test_room`]: the 1 m circle around (4, 0) at 0.5 rad/s
    /// with legged shake, IMU 200 Hz, depth 160 x 120 at 25 Hz, noisy IMU and depth.
    pub fn shaking_circle(duration: f64, seed: u64) -> Self {
        use nalgebra::Vector3;
        Self {
            traj: ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.5).with_legged_shake(),
            duration,
            imu_hz: 200.0,
            cam_hz: 25.0,
            intr: CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians()),
            mount: CameraMount::default(),
            imu_noise: ImuNoise {
                accel_sigma: 0.08,
                gyro_sigma: 0.004,
                accel_bias: Vector3::new(0.05, -0.04, 0.03),
                gyro_bias: Vector3::new(0.003, -0.002, 0.004),
            },
            depth_noise: Some(DepthNoise {
                per_pixel_sigma_at_1m: 0.003,
                frame_scale_sigma: 0.004,
                dropout: 0.02,
            }),
            blind: None,
            kidnap: None,
            max_range: 6.0,
            seed,
        }
    }

    /// The true body pose at `t`.
    pub fn truth(&self, t: f64) -> Isometry3<f64> {
        let p = self.traj.state(t).pose;
        match self.kidnap {
            Some((tk, off)) if t >= tk => off * p,
            _ => p,
        }
    }

    /// Record the sensor streams in `world` (deterministic for the seed).
    pub fn record(&self, world: &BoxWorld) -> SensorLog {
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
        let mut frames = Vec::with_capacity(n_cam);
        let mut truth = Vec::with_capacity(n_cam);
        for j in 1..=n_cam {
            let t = j as f64 / self.cam_hz;
            let body = self.truth(t);
            let blind = self.blind.is_some_and(|(a, b)| t >= a && t < b);
            let img = if blind {
                DepthImage {
                    intrinsics: self.intr,
                    depth: vec![0.0; self.intr.width * self.intr.height],
                    stamp: t,
                }
            } else {
                let mut img =
                    render_depth(world, &self.intr, &(body * body_cam), self.max_range, t);
                if let Some(n) = &self.depth_noise {
                    n.apply(&mut img, &mut rng);
                }
                img
            };
            frames.push(img);
            truth.push(body);
        }
        SensorLog { imu, frames, truth }
    }
}

/// The outcome of a replay.
#[derive(Debug, Clone)]
pub struct Replay {
    /// One update per frame.
    pub updates: Vec<LocalizationUpdate>,
    /// Translation error (m) per frame.
    pub errors: Vec<f64>,
    /// The localizer after the last frame.
    pub localizer: Localizer,
    /// Mean wall time of `on_depth` (ms).
    pub mean_frame_ms: f64,
}

impl Replay {
    /// Translation RMSE (m) over frames `skip..`.
    pub fn rmse(&self, skip: usize) -> f64 {
        rmse(self.errors.get(skip..).unwrap_or(&[]))
    }
}

/// Root mean square of `errors` (0 for none).
pub fn rmse(errors: &[f64]) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

/// Feed a log into a new localizer started at `initial`: every IMU sample up to a frame's stamp,
/// then the frame.
pub fn replay(
    log: &SensorLog,
    cfg: LocalizerConfig,
    initial: Isometry3<f64>,
    map: &dyn SignedDistanceField,
) -> Result<Replay, LocError> {
    let mut loc = Localizer::new(cfg, initial)?;
    let mut k = 0;
    let mut updates = Vec::with_capacity(log.frames.len());
    let mut errors = Vec::with_capacity(log.frames.len());
    let mut total = 0.0;
    for (img, truth) in log.frames.iter().zip(&log.truth) {
        while k < log.imu.len() && log.imu[k].stamp <= img.stamp + 1e-9 {
            loc.on_imu(&log.imu[k]);
            k += 1;
        }
        let t0 = std::time::Instant::now();
        let u = loc.on_depth(img, map);
        total += t0.elapsed().as_secs_f64() * 1e3;
        errors.push((u.pose.translation.vector - truth.translation.vector).norm());
        updates.push(u);
    }
    let mean_frame_ms = total / log.frames.len().max(1) as f64;
    Ok(Replay {
        updates,
        errors,
        localizer: loc,
        mean_frame_ms,
    })
}

/// Fused vs vision-only over several recorded trials: what `quadwheel eval localization` reports
/// (field names follow the CLI contract's JSON keys, plus loss counts).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Comparison {
    /// Trials run.
    pub trials: usize,
    /// Translation RMSE of the vision-only mode over all trials' frames (m).
    pub rmse_vision_m: f64,
    /// Translation RMSE of the fused (visual-inertial) mode (m).
    pub rmse_fused_m: f64,
    /// `1 - fused / vision`.
    pub improvement: f64,
    /// Losses declared, fused.
    pub losses_fused: usize,
    /// Losses declared, vision-only.
    pub losses_vision: usize,
    /// Successful relocalisations, fused.
    pub relocalizations_fused: usize,
    /// Successful relocalisations, vision-only.
    pub relocalizations_vision: usize,
    /// Trials that ended lost, fused.
    pub unrecovered_fused: usize,
    /// Trials that ended lost, vision-only.
    pub unrecovered_vision: usize,
    /// Mean `on_depth` wall time, fused (ms).
    pub mean_frame_ms_fused: f64,
}

/// Replay every `(log, initial pose)` in both modes (`base` with its `mode` overridden) and
/// compare. The first `skip` frames of each trial are left out of the RMSE (filter start-up).
pub fn compare(
    trials: &[(SensorLog, Isometry3<f64>)],
    base: &LocalizerConfig,
    map: &dyn SignedDistanceField,
    skip: usize,
) -> Result<Comparison, LocError> {
    use crate::{FusionMode, LocalizationStatus};
    let mut sums = [(0.0f64, 0usize, 0usize, 0usize, 0usize, 0.0f64); 2];
    for (log, init) in trials {
        for (i, mode) in [FusionMode::Inertial, FusionMode::VisionOnly]
            .into_iter()
            .enumerate()
        {
            let r = replay(log, LocalizerConfig { mode, ..*base }, *init, map)?;
            let s = r.localizer.stats();
            let e = r.errors.get(skip..).unwrap_or(&[]);
            sums[i].0 += e.iter().map(|x| x * x).sum::<f64>();
            sums[i].1 += e.len();
            sums[i].2 += s.losses;
            sums[i].3 += s.relocalizations;
            sums[i].4 += (r.localizer.status() == LocalizationStatus::Lost) as usize;
            sums[i].5 += r.mean_frame_ms;
        }
    }
    let rmse = |k: usize| (sums[k].0 / sums[k].1.max(1) as f64).sqrt();
    let (f, v) = (rmse(0), rmse(1));
    Ok(Comparison {
        trials: trials.len(),
        rmse_vision_m: v,
        rmse_fused_m: f,
        improvement: if v > 0.0 { 1.0 - f / v } else { 0.0 },
        losses_fused: sums[0].2,
        losses_vision: sums[1].2,
        relocalizations_fused: sums[0].3,
        relocalizations_vision: sums[1].3,
        unrecovered_fused: sums[0].4,
        unrecovered_vision: sums[1].4,
        mean_frame_ms_fused: sums[0].5 / trials.len().max(1) as f64,
    })
}
