//! Record-and-replay harness on synthetic sensors: record IMU samples, depth frames and (optionally)
//! odometry along a trajectory in a [`BoxWorld`], replay them into a [`Localizer`] and measure the
//! translation error against ground truth. Used by the tests, and usable by `quadwheel eval localization` until the
//! simulator provides the sensor streams (the replay side works on any [`SensorLog`]).

use crate::synthetic::{render_depth, BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use crate::{CameraMount, LocError, LocalizationUpdate, Localizer, LocalizerConfig};
use nalgebra::Isometry3;
use quadwheel_map::{CameraIntrinsics, DepthImage, ImuSample, OdometrySample, SignedDistanceField};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Recorded sensor streams with the true body pose of every frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLog {
    /// IMU samples, time-ordered.
    pub imu: Vec<ImuSample>,
    /// Depth frames, time-ordered.
    pub frames: Vec<DepthImage>,
    /// True `T_world_body` at each frame.
    pub truth: Vec<Isometry3<f64>>,
    /// Odometry samples (body velocity from the joints), time-ordered; empty when not recorded.
    pub odometry: Vec<OdometrySample>,
}

/// A synthetic odometry stream: the true body-frame velocity with a scale error and white noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticOdometry {
    /// Rate (Hz).
    pub hz: f64,
    /// White noise per axis (m/s).
    pub sigma: f64,
    /// Relative scale error (e.g. 0.02: the wheels read 2 % fast).
    pub scale_error: f64,
    /// The std each sample reports (m/s per axis).
    pub reported_std: f64,
}

impl Default for SyntheticOdometry {
    /// 50 Hz (the control rate), 3 cm/s noise, 2 % scale error, 5 cm/s reported.
    fn default() -> Self {
        Self {
            hz: 50.0,
            sigma: 0.03,
            scale_error: 0.02,
            reported_std: 0.05,
        }
    }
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
    /// Odometry stream (`None` = not recorded).
    pub odometry: Option<SyntheticOdometry>,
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
            odometry: None,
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
        let odometry = match &self.odometry {
            None => Vec::new(),
            Some(o) => {
                let normal = Normal::new(0.0, o.sigma.max(0.0)).ok();
                let n = (self.duration * o.hz).round() as usize;
                (1..=n)
                    .map(|k| {
                        let t = k as f64 / o.hz;
                        let st = self.traj.state(t);
                        let v = st.pose.rotation.inverse() * st.velocity * (1.0 + o.scale_error);
                        OdometrySample {
                            stamp: t,
                            velocity: std::array::from_fn(|i| {
                                v[i] + normal.map_or(0.0, |n| n.sample(&mut rng))
                            }),
                            std: [o.reported_std; 3],
                        }
                    })
                    .collect()
            }
        };
        SensorLog {
            imu,
            frames,
            truth,
            odometry,
        }
    }
}

/// The localizer's defaults in `mode` with the ESKF's noise densities matched to a simulated IMU's
/// per-sample noise at `imu_hz` (density = per-sample std / sqrt(rate)).
pub fn config_for_imu(mode: crate::FusionMode, imu: &ImuNoise, imu_hz: f64) -> LocalizerConfig {
    let mut cfg = LocalizerConfig {
        mode,
        ..Default::default()
    };
    cfg.eskf.accel_noise_density = imu.accel_sigma / imu_hz.sqrt();
    cfg.eskf.gyro_noise_density = imu.gyro_sigma / imu_hz.sqrt();
    cfg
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
/// then the frame. The log's odometry is not used ([`replay_with_odometry`] uses it).
pub fn replay(
    log: &SensorLog,
    cfg: LocalizerConfig,
    initial: Isometry3<f64>,
    map: &dyn SignedDistanceField,
) -> Result<Replay, LocError> {
    replay_inner(log, cfg, initial, map, false)
}

/// As [`replay`], with the log's odometry samples fed in time order between the IMU samples.
pub fn replay_with_odometry(
    log: &SensorLog,
    cfg: LocalizerConfig,
    initial: Isometry3<f64>,
    map: &dyn SignedDistanceField,
) -> Result<Replay, LocError> {
    replay_inner(log, cfg, initial, map, true)
}

fn replay_inner(
    log: &SensorLog,
    cfg: LocalizerConfig,
    initial: Isometry3<f64>,
    map: &dyn SignedDistanceField,
    use_odometry: bool,
) -> Result<Replay, LocError> {
    let mut loc = Localizer::new(cfg, initial)?;
    let (mut k, mut ko) = (0, 0);
    let odometry: &[OdometrySample] = if use_odometry { &log.odometry } else { &[] };
    let mut updates = Vec::with_capacity(log.frames.len());
    let mut errors = Vec::with_capacity(log.frames.len());
    let mut total = 0.0;
    for (img, truth) in log.frames.iter().zip(&log.truth) {
        loop {
            let imu = log.imu.get(k).filter(|s| s.stamp <= img.stamp + 1e-9);
            let odo = odometry.get(ko).filter(|s| s.stamp <= img.stamp + 1e-9);
            match (imu, odo) {
                (Some(i), Some(o)) if o.stamp < i.stamp => {
                    loc.on_odometry(o);
                    ko += 1;
                }
                (Some(i), _) => {
                    loc.on_imu(i);
                    k += 1;
                }
                (None, Some(o)) => {
                    loc.on_odometry(o);
                    ko += 1;
                }
                (None, None) => break,
            }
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

/// The fused (visual-inertial) replays again with the logs' odometry fed to the localizer.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OdometryComparison {
    /// Translation RMSE, vision + IMU + odometry (m).
    pub rmse_fused_m: f64,
    /// Losses declared.
    pub losses_fused: usize,
    /// Trials that ended lost.
    pub unrecovered_fused: usize,
    /// Odometry samples applied.
    pub applied: usize,
    /// Odometry samples refused by the gate.
    pub refused: usize,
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
    /// The fused mode again with the odometry fed, when every log has odometry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub odometry: Option<OdometryComparison>,
}

/// Replay every `(log, initial pose)` in both modes (`base` with its `mode` overridden) and
/// compare; when every log holds odometry, the fused mode again with it. The first `skip` frames of
/// each trial are left out of the RMSE (filter start-up).
pub fn compare(
    trials: &[(SensorLog, Isometry3<f64>)],
    base: &LocalizerConfig,
    map: &dyn SignedDistanceField,
    skip: usize,
) -> Result<Comparison, LocError> {
    use crate::{FusionMode, LocalizationStatus};
    let with_odometry = !trials.is_empty() && trials.iter().all(|(l, _)| !l.odometry.is_empty());
    let runs: &[(FusionMode, bool)] = if with_odometry {
        &[
            (FusionMode::Inertial, false),
            (FusionMode::VisionOnly, false),
            (FusionMode::Inertial, true),
        ]
    } else {
        &[
            (FusionMode::Inertial, false),
            (FusionMode::VisionOnly, false),
        ]
    };
    #[derive(Default, Clone, Copy)]
    struct Sums {
        se: f64,
        n: usize,
        losses: usize,
        relocalizations: usize,
        unrecovered: usize,
        frame_ms: f64,
        applied: usize,
        refused: usize,
    }
    let mut sums = [Sums::default(); 3];
    for (log, init) in trials {
        for (i, &(mode, odo)) in runs.iter().enumerate() {
            let cfg = LocalizerConfig { mode, ..*base };
            let r = replay_inner(log, cfg, *init, map, odo)?;
            let s = r.localizer.stats();
            let e = r.errors.get(skip..).unwrap_or(&[]);
            let m = &mut sums[i];
            m.se += e.iter().map(|x| x * x).sum::<f64>();
            m.n += e.len();
            m.losses += s.losses;
            m.relocalizations += s.relocalizations;
            m.unrecovered += (r.localizer.status() == LocalizationStatus::Lost) as usize;
            m.frame_ms += r.mean_frame_ms;
            m.applied += s.odometry_applied;
            m.refused += s.odometry_refused;
        }
    }
    let rmse = |k: usize| (sums[k].se / sums[k].n.max(1) as f64).sqrt();
    let (f, v) = (rmse(0), rmse(1));
    Ok(Comparison {
        trials: trials.len(),
        rmse_vision_m: v,
        rmse_fused_m: f,
        improvement: if v > 0.0 { 1.0 - f / v } else { 0.0 },
        losses_fused: sums[0].losses,
        losses_vision: sums[1].losses,
        relocalizations_fused: sums[0].relocalizations,
        relocalizations_vision: sums[1].relocalizations,
        unrecovered_fused: sums[0].unrecovered,
        unrecovered_vision: sums[1].unrecovered,
        mean_frame_ms_fused: sums[0].frame_ms / trials.len().max(1) as f64,
        odometry: with_odometry.then(|| OdometryComparison {
            rmse_fused_m: rmse(2),
            losses_fused: sums[2].losses,
            unrecovered_fused: sums[2].unrecovered,
            applied: sums[2].applied,
            refused: sums[2].refused,
        }),
    })
}
