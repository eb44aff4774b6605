//! The top-level localizer: registration of each depth frame against the prior map, started from
//! the filter's prediction; correction of the filter; loss detection (misaligned or gated frames in a
//! row, too many untrusted frames, or the pose uncertainty growing past a bound) and relocalisation
//! by a widening search around the prediction and the last good pose.

use crate::eskf::{ConstantVelocityConfig, EskfConfig, FusionMode, PoseFilter};
use crate::registration::{
    register_points, Fitness, FitnessVerdict, RegistrationConfig, RegistrationResult,
};
use crate::{CameraMount, LocError};
use nalgebra::{Isometry3, Matrix6, Point3, UnitQuaternion, Vector3};
use quadwheel_map::{angle_diff, DepthImage, ImuSample, OdometrySample, SignedDistanceField};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Relocalisation search settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RelocalizationConfig {
    /// Search radius (x, y) of the first attempt (m).
    pub initial_radius: f64,
    /// Largest search radius (m).
    pub max_radius: f64,
    /// Yaw half-range of the first attempt (rad).
    pub initial_yaw: f64,
    /// Largest yaw half-range (rad).
    pub max_yaw: f64,
    /// Inertial mode: the search keeps to the gyro's heading, the filter's yaw (the search centre
    /// at the last good pose takes it, with that pose's roll and pitch), within this yaw
    /// half-range at most (rad). The gyro follows the heading through a fall's tumble or a
    /// tracking loss to far better than this over a few seconds, while the place may look alike
    /// at another heading (seen: after a fall in a corridor with boxes, the search from the pre-fall heading
    /// with `max_yaw` = pi took the pose turned 180 degrees about a point 0.9 m off, 2 m wrong,
    /// and the robot drove the wrong way). A candidate whose registration turned it further from
    /// the gyro's heading than this is dropped. pi = off; vision-only mode has no gyro and ignores it.
    pub gyro_yaw_range: f64,
    /// Radius and yaw range multiply by this after each failed attempt (one attempt per frame).
    pub growth: f64,
    /// Random candidates per search centre and attempt (the centres themselves are always tried).
    pub candidates: usize,
    /// Global search, for a robot carried off (kidnapped) beyond `max_radius` of where it was
    /// lost: from this many failed attempts in a row on, each attempt also seeds
    /// `global_candidates` poses spread uniformly over the map's horizontal extent
    /// ([`SignedDistanceField::horizontal_bounds`]), at the last good pose's height and the gyro's
    /// heading (within the search's yaw range); the same acceptance, ambiguity and uniqueness tests
    /// apply. Inertial mode only (vision-only has no heading to keep). 0 = off (the search keeps
    /// within `max_radius`).
    pub global_after: usize,
    /// Seeds per attempt of the global search.
    pub global_candidates: usize,
    /// Points used to score a candidate.
    pub coarse_points: usize,
    /// LM iterations per candidate.
    pub coarse_iterations: usize,
    /// Best candidates refined with all points.
    pub refine_best: usize,
    /// A relocalisation is accepted only if trusted with at least this inlier ratio, overall and
    /// on structure.
    pub min_inlier_ratio: f64,
    /// Refused as ambiguous when another distinct refined candidate scores within this margin.
    pub ambiguity_margin: f64,
    /// An accepted candidate must then track (trusted, not gated) this many frames before the
    /// relocalisation is reported; a failure sends the search back, wider. 0 = report at once.
    pub confirm_frames: usize,
    /// Velocity std after a relocalisation (velocity reset to zero), m/s.
    pub velocity_std: f64,
    /// A relocalisation is accepted only when the candidate's range-scaled Hessian condition number
    /// is below this: every direction of the pose constrained by the frame, whatever the tracking's
    /// `registration.max_condition` / `degenerate_condition` allow (tracking has the filter's prior
    /// for a weak direction; a relocalisation has none). Infinite = off.
    pub max_condition: f64,
    /// Uniqueness test of an accepted candidate (m; 0 = off): the frame is registered again from
    /// the candidate shifted this far in each of `uniqueness_directions` horizontal directions;
    /// if a registration ends more than half this far from the candidate and still passes the
    /// acceptance's inlier ratios (`min_inlier_ratio`, overall and on structure), the view does
    /// not fix the position (a flat wall with the floor) and the candidate is refused. A view
    /// that constrains the position weakly but truly (the hall seen along its length, a box far
    /// off) pulls the shifted registrations back and passes. The condition number alone missed it:
    /// the map's voxel ripple along a wall gives the along-wall direction a curvature that kept the
    /// range-scaled condition near 1e3 (seen: pushed trial 40 of `eval nav --push`, relocalised
    /// facing the hall's side wall 1.5 m off along it with 100 % inliers and condition 993; the
    /// box ahead then fell among the outliers and the estimate slid away down the hall).
    pub uniqueness_shift: f64,
    /// Horizontal directions of the uniqueness test, evenly spread over a half turn (each is tried
    /// both ways).
    pub uniqueness_directions: usize,
    /// After [`Localizer::on_upright`] the robot stands still (turning in place at most) until the
    /// relocalisation is reported: each depth frame until then applies a zero-velocity update with
    /// this std (m/s). Without it, the first frames after the relocalisation's re-seed (velocity
    /// zero, `velocity_std`) turn the registration's few-cm jitter into a velocity (a 9 cm
    /// innovation one frame after the re-seed became 0.67 m/s), which frames that barely
    /// constrain a direction (a wall ahead) then never correct. 0 or infinite = off.
    pub upright_velocity_std: f64,
}

impl Default for RelocalizationConfig {
    fn default() -> Self {
        Self {
            initial_radius: 0.3,
            max_radius: 2.5,
            initial_yaw: 0.25,
            max_yaw: std::f64::consts::PI,
            gyro_yaw_range: 0.5,
            growth: 1.6,
            candidates: 40,
            global_after: 0,
            global_candidates: 120,
            coarse_points: 300,
            coarse_iterations: 8,
            refine_best: 4,
            min_inlier_ratio: 0.93,
            ambiguity_margin: 0.03,
            confirm_frames: 2,
            velocity_std: 0.5,
            max_condition: 1e3,
            uniqueness_shift: 0.3,
            uniqueness_directions: 8,
            upright_velocity_std: 0.15,
        }
    }
}

/// Localizer settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerConfig {
    /// Visual-inertial or vision-only.
    pub mode: FusionMode,
    /// Depth camera extrinsic.
    pub camera: CameraMount,
    /// Registration settings.
    pub registration: RegistrationConfig,
    /// ESKF settings (inertial mode).
    pub eskf: EskfConfig,
    /// Constant-velocity settings (vision-only mode).
    pub constant_velocity: ConstantVelocityConfig,
    /// Innovation gate: squared Mahalanobis distance (chi-square, 6 dof) above which a trusted
    /// registration is refused as a jump. `None` = no gating.
    pub gate_chi2: Option<f64>,
    /// Lost after this many frames in a row that say the prior is wrong (a frame with enough
    /// points and constraining geometry that still fits badly, or a gated registration).
    pub lost_after_misaligned: usize,
    /// Lost after this many untrusted or gated frames in a row of any kind (also empty ones).
    pub lost_after_untrusted: usize,
    /// A frame that fits badly (low inlier ratio, high residual) while the filter's position std
    /// is under this (m) and odometry backs the prediction (a sample applied within 0.5 s) does
    /// not count towards `lost_after_misaligned`: with such a prediction a view the prior map
    /// cannot explain is the map that changed (an obstacle absent from it filling the view), not a wrong pose. Such frames
    /// still coast (no correction) and count towards `lost_after_untrusted`, and the
    /// position-std loss still applies. 0: every such frame counts.
    pub unexplained_max_position_std: f64,
    /// Lost when the position standard deviation (largest axis) grows past this (m).
    pub max_position_std: f64,
    /// Whether the position-std loss also applies on frames that corrected the filter. With
    /// degeneracy-aware registration (`registration.degenerate_condition`) a frame can correct the
    /// observed directions while the uncertainty along an unobserved one (along a corridor) grows:
    /// that is not a loss, and a relocalisation there would be ambiguous. Off = only frames that
    /// did not correct the filter (coasting) can declare a loss by uncertainty.
    pub lost_on_std_when_corrected: bool,
    /// Relocalisation search.
    pub relocalization: RelocalizationConfig,
    /// Seed of the relocalisation sampler.
    pub seed: u64,
    /// How late (s) a depth frame may arrive relative to the IMU and still be applied at its own
    /// time (inertial mode keeps this much IMU history). 0 = apply late frames at the current time.
    pub max_latency: f64,
    /// When the registration from the prediction fits badly (low inlier ratio or high residual),
    /// register again from the prediction's position with the last corrected orientation, and use
    /// that result if it is trusted (still gated by the filter).
    pub retry_from_last_good: bool,
    /// Odometry gate: squared Mahalanobis distance (chi-square, 3 dof) above which an odometry
    /// sample ([`Localizer::on_odometry`]) is refused (wheels slipping, or a velocity the filter
    /// rules out). `None` = no gating.
    pub odometry_gate_chi2: Option<f64>,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        Self {
            mode: FusionMode::Inertial,
            camera: CameraMount::default(),
            registration: RegistrationConfig::default(),
            eskf: EskfConfig::default(),
            constant_velocity: ConstantVelocityConfig::default(),
            gate_chi2: Some(60.0),
            lost_after_misaligned: 5,
            lost_after_untrusted: 45,
            unexplained_max_position_std: 0.05,
            max_position_std: 0.5,
            lost_on_std_when_corrected: true,
            relocalization: RelocalizationConfig::default(),
            seed: 0,
            max_latency: 0.25,
            retry_from_last_good: false,
            odometry_gate_chi2: Some(16.3),
        }
    }
}

impl LocalizerConfig {
    /// Check ranges.
    pub fn validate(&self) -> Result<(), LocError> {
        let r = &self.registration;
        let checks: [(&'static str, f64, bool, &'static str); 14] = [
            (
                "registration.max_points",
                r.max_points as f64,
                r.max_points >= 6,
                ">= 6",
            ),
            (
                "registration.max_range",
                r.max_range,
                r.max_range > r.min_range && r.min_range >= 0.0,
                "> min_range >= 0",
            ),
            (
                "registration.max_residual",
                r.max_residual,
                r.max_residual > 0.0,
                "> 0",
            ),
            (
                "registration.inlier_threshold",
                r.inlier_threshold,
                r.inlier_threshold > 0.0,
                "> 0",
            ),
            (
                "eskf.gravity",
                self.eskf.gravity,
                self.eskf.gravity > 0.0,
                "> 0",
            ),
            (
                "eskf.max_dt",
                self.eskf.max_dt,
                self.eskf.max_dt > 0.0,
                "> 0",
            ),
            (
                "max_position_std",
                self.max_position_std,
                self.max_position_std > 0.0,
                "> 0",
            ),
            (
                "unexplained_max_position_std",
                self.unexplained_max_position_std,
                self.unexplained_max_position_std >= 0.0,
                ">= 0",
            ),
            (
                "relocalization.growth",
                self.relocalization.growth,
                self.relocalization.growth >= 1.0,
                ">= 1",
            ),
            (
                "relocalization.max_radius",
                self.relocalization.max_radius,
                self.relocalization.max_radius >= self.relocalization.initial_radius
                    && self.relocalization.initial_radius > 0.0,
                ">= initial_radius > 0",
            ),
            (
                "relocalization.gyro_yaw_range",
                self.relocalization.gyro_yaw_range,
                self.relocalization.gyro_yaw_range > 0.0,
                "> 0",
            ),
            (
                "relocalization.uniqueness_shift",
                self.relocalization.uniqueness_shift,
                self.relocalization.uniqueness_shift >= 0.0,
                ">= 0 (0 = off)",
            ),
            (
                "odometry_gate_chi2",
                self.odometry_gate_chi2.unwrap_or(1.0),
                self.odometry_gate_chi2.is_none_or(|g| g > 0.0),
                "> 0 (or absent: no gate)",
            ),
            (
                "relocalization.global_candidates",
                self.relocalization.global_candidates as f64,
                self.relocalization.global_after == 0 || self.relocalization.global_candidates > 0,
                ">= 1 when global_after is on",
            ),
        ];
        for (field, value, ok, reason) in checks {
            if !ok || !value.is_finite() {
                return Err(LocError::InvalidConfig {
                    field,
                    value,
                    reason,
                });
            }
        }
        Ok(())
    }
}

/// Localization health.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LocalizationStatus {
    /// The last frame corrected the pose.
    Tracking,
    /// The last frame could not be used (untrusted or gated); the pose is the prediction.
    Coasting,
    /// Localization is lost; each new frame tries a relocalisation.
    Lost,
}

/// An event of this frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LocalizationEvent {
    /// Localization was declared lost.
    Lost,
    /// A relocalisation succeeded.
    Relocalized,
}

/// What one depth frame did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalizationUpdate {
    /// Frame time (s).
    pub stamp: f64,
    /// `T_world_body` after this frame.
    pub pose: Isometry3<f64>,
    /// Pose covariance over `[dp world, dtheta body]`.
    pub covariance: Matrix6<f64>,
    /// World-frame velocity estimate (m/s).
    pub velocity: Vector3<f64>,
    /// Status after this frame.
    pub status: LocalizationStatus,
    /// Fitness of the registration used (the best candidate when relocalising).
    pub fitness: Fitness,
    /// Whether the filter was corrected (or re-seeded) by this frame.
    pub corrected: bool,
    /// Squared Mahalanobis distance of the innovation, when a trusted registration was tested.
    pub mahalanobis2: Option<f64>,
    /// Loss or relocalisation, if one happened on this frame.
    pub event: Option<LocalizationEvent>,
}

/// Running counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct LocalizerStats {
    /// Depth frames seen.
    pub frames: usize,
    /// Frames whose registration was trusted.
    pub trusted_frames: usize,
    /// Corrections applied.
    pub corrections: usize,
    /// Trusted registrations refused by the innovation gate.
    pub gated: usize,
    /// Times localization was declared lost.
    pub losses: usize,
    /// Successful relocalisations.
    pub relocalizations: usize,
    /// Relocalisation searches (frames searched while lost).
    pub relocalization_attempts: usize,
    /// Frames rescued by the retry from the last corrected orientation.
    pub retries: usize,
    /// Falls reported with [`Localizer::on_fall`].
    pub falls: usize,
    /// Depth frames left unused because the robot lay fallen.
    pub fallen_frames: usize,
    /// Odometry samples applied.
    pub odometry_applied: usize,
    /// Odometry samples refused by the gate (or malformed).
    pub odometry_refused: usize,
    /// Frames that fit badly under a confident prediction (`unexplained_max_position_std`): not
    /// counted as misaligned.
    pub unexplained: usize,
}

/// A sample kept in the history for late depth frames, in arrival order.
#[derive(Debug, Clone, Copy)]
enum Sample {
    Imu(ImuSample),
    Odometry(OdometrySample),
}

impl Sample {
    fn stamp(&self) -> f64 {
        match self {
            Sample::Imu(s) => s.stamp,
            Sample::Odometry(s) => s.stamp,
        }
    }
}

/// What tracking one frame did.
struct TrackStep {
    fitness: Fitness,
    corrected: bool,
    misaligned: bool,
    mahalanobis2: Option<f64>,
}

/// Candidate score: the worse of the overall and the structure inlier ratios, minus the RMS residual.
fn reloc_score(f: &Fitness) -> f64 {
    f.inlier_ratio.min(f.structure_inlier_ratio) - f.rms_residual.min(1.0)
}

/// Depth + IMU localization in a prior map.
#[derive(Debug, Clone)]
pub struct Localizer {
    cfg: LocalizerConfig,
    body_cam: Isometry3<f64>,
    filter: PoseFilter,
    status: LocalizationStatus,
    misaligned_run: usize,
    untrusted_run: usize,
    last_good: Isometry3<f64>,
    attempt: usize,
    /// A relocalisation candidate being confirmed: frames left, and the filter before it.
    probation: Option<(usize, Box<PoseFilter>)>,
    rng: ChaCha8Rng,
    /// Recent IMU and odometry samples with the filter state after each (inertial mode), for late
    /// frames.
    history: VecDeque<(Sample, PoseFilter)>,
    /// While fallen (between [`Localizer::on_fall`] and [`Localizer::on_upright`]): the position
    /// held, the last pose a depth frame corrected.
    fallen: Option<Vector3<f64>>,
    /// Between [`Localizer::on_upright`] and the relocalisation: the robot stands still.
    still: bool,
    stats: LocalizerStats,
    /// Stamp of the last odometry sample applied.
    last_odometry: Option<f64>,
}

impl Localizer {
    /// A localizer at `initial_pose` (`T_world_body`), at rest.
    pub fn new(cfg: LocalizerConfig, initial_pose: Isometry3<f64>) -> Result<Self, LocError> {
        cfg.validate()?;
        let finite = initial_pose
            .translation
            .vector
            .iter()
            .chain(initial_pose.rotation.coords.iter())
            .all(|x| x.is_finite());
        if !finite {
            return Err(LocError::NonFinitePose);
        }
        Ok(Self {
            body_cam: cfg.camera.body_cam(),
            filter: PoseFilter::new(cfg.mode, cfg.eskf, cfg.constant_velocity, &initial_pose),
            status: LocalizationStatus::Tracking,
            misaligned_run: 0,
            untrusted_run: 0,
            last_good: initial_pose,
            attempt: 0,
            probation: None,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            history: VecDeque::new(),
            fallen: None,
            still: false,
            stats: LocalizerStats::default(),
            last_odometry: None,
            cfg,
        })
    }

    /// Feed one IMU sample (ignored in vision-only mode). Samples must come in time order.
    pub fn on_imu(&mut self, sample: &ImuSample) {
        self.filter.on_imu(sample);
        if let Some(p) = &self.fallen {
            // Orientation keeps integrating the gyro; position and velocity do not integrate the
            // accelerations of a tumble (impacts, saturated samples, an unseen push).
            self.filter.hold_translation(p);
        }
        if let Some((_, backup)) = &mut self.probation {
            // Keep the pre-relocalisation filter current, to fall back on.
            backup.on_imu(sample);
        }
        self.remember(Sample::Imu(*sample));
    }

    /// Keep `sample` and the filter state after it for late depth frames (inertial mode).
    fn remember(&mut self, sample: Sample) {
        if matches!(self.filter, PoseFilter::Inertial(_)) && self.cfg.max_latency > 0.0 {
            let stamp = sample.stamp();
            self.history.push_back((sample, self.filter.clone()));
            while self
                .history
                .front()
                .is_some_and(|(s, _)| s.stamp() < stamp - self.cfg.max_latency)
            {
                self.history.pop_front();
            }
        }
    }

    /// Feed one odometry sample: the body's linear velocity from its joints (leg-wheel odometry),
    /// in time order with the IMU. The filter is predicted to its stamp and corrected with it
    /// (refused past `odometry_gate_chi2`: slipping wheels). It corrects velocity and position, never
    /// the attitude or the IMU's biases. Ignored in vision-only mode (a body velocity needs the
    /// gyro's orientation to say where the body went: fed to the constant-velocity filter through a
    /// blind stretch, the measurement turned its free heading and the error grew about as fast as
    /// without it, 0.37 against 0.43 m RMSE over the run), while fallen (wheels in the air say
    /// nothing of the base) and while held still for a relocalisation after
    /// [`Localizer::on_upright`] or [`Localizer::on_standing`] (the zero-velocity updates hold it
    /// then); refused when malformed (a non-finite value, a std not > 0). Returns whether it was
    /// applied.
    pub fn on_odometry(&mut self, sample: &OdometrySample) -> bool {
        match self.apply_odometry(sample) {
            Some(true) => {
                self.stats.odometry_applied += 1;
                self.last_odometry = Some(sample.stamp);
                true
            }
            Some(false) => {
                self.stats.odometry_refused += 1;
                false
            }
            None => false,
        }
    }

    /// [`Localizer::on_odometry`] without the counts: `None` when ignored (fallen, held still,
    /// vision-only), else whether it was applied.
    fn apply_odometry(&mut self, sample: &OdometrySample) -> Option<bool> {
        if self.fallen.is_some() || self.still {
            return None;
        }
        // Vision-only: no gyro says which way a body velocity points (and no prediction step is
        // taken for it, so the filter's steps stay the camera's).
        let PoseFilter::Inertial(filter) = &mut self.filter else {
            return None;
        };
        let finite = sample.velocity.iter().all(|v| v.is_finite())
            && sample.std.iter().all(|s| s.is_finite() && *s > 0.0)
            && sample.stamp.is_finite();
        if !finite {
            return Some(false);
        }
        let (z, std) = (Vector3::from(sample.velocity), Vector3::from(sample.std));
        let gate = self.cfg.odometry_gate_chi2;
        filter.predict_to(sample.stamp);
        let out = filter.correct_body_velocity(&z, &std, gate);
        if let Some((_, backup)) = &mut self.probation {
            if let PoseFilter::Inertial(b) = backup.as_mut() {
                b.predict_to(sample.stamp);
                b.correct_body_velocity(&z, &std, gate);
            }
        }
        self.remember(Sample::Odometry(*sample));
        Some(out.applied)
    }

    /// Process one depth frame against the prior map `sdf`. A frame older than the IMU already
    /// integrated (camera latency) is applied at its own time: the filter is rewound to the frame
    /// stamp (within `max_latency`), corrected, and the later IMU samples are integrated again.
    /// The returned update is at the frame's stamp; [`Localizer::pose`] is the latest state.
    pub fn on_depth(
        &mut self,
        depth: &DepthImage,
        sdf: &dyn SignedDistanceField,
    ) -> LocalizationUpdate {
        let replay = self.rewind_to(depth.stamp);
        let update = self.process_frame(depth, sdf);
        // States before this frame are stale now (they lack its correction).
        self.history.clear();
        for s in replay {
            match s {
                Sample::Imu(s) => self.on_imu(&s),
                // Counted once, when it arrived.
                Sample::Odometry(s) => {
                    self.apply_odometry(&s);
                }
            }
        }
        update
    }

    /// Restore the filter state at `stamp` from the history; returns the samples to apply again
    /// afterwards (empty when the frame is not late or the history does not reach back).
    fn rewind_to(&mut self, stamp: f64) -> Vec<Sample> {
        let late = self.filter.stamp().is_some_and(|t| t > stamp + 1e-9);
        if !late || self.history.is_empty() {
            return Vec::new();
        }
        let Some(i) = self
            .history
            .iter()
            .rposition(|(s, _)| s.stamp() <= stamp + 1e-9)
        else {
            tracing::debug!(
                stamp,
                "depth frame older than the IMU history: applied late"
            );
            return Vec::new();
        };
        let later: Vec<(Sample, PoseFilter)> = self.history.drain(i + 1..).collect();
        self.filter = self.history[i].1.clone();
        later.into_iter().map(|(s, _)| s).collect()
    }

    fn process_frame(
        &mut self,
        depth: &DepthImage,
        sdf: &dyn SignedDistanceField,
    ) -> LocalizationUpdate {
        self.stats.frames += 1;
        self.filter.predict_to(depth.stamp);
        let pts =
            crate::registration::extract_points(depth, &self.body_cam, &self.cfg.registration);
        if let Some(p) = &self.fallen {
            // A tumbling or lying robot's frames are not registered: from a prior this far off
            // they do not fit, and a frame that happens to fit a wrong pose must not correct.
            self.filter.hold_translation(p);
            self.stats.fallen_frames += 1;
            return LocalizationUpdate {
                stamp: depth.stamp,
                pose: self.filter.pose(),
                covariance: self.filter.pose_covariance(),
                velocity: self.filter.velocity(),
                status: self.status,
                fitness: Fitness::not_registered(pts.len()),
                corrected: false,
                mahalanobis2: None,
                event: None,
            };
        }
        let cam = Point3::from(self.body_cam.translation.vector);
        let mut event = None;
        let mut corrected = false;
        let mut mahalanobis2 = None;
        let fitness;
        let searchable = pts.len() >= self.cfg.registration.min_valid_points.max(6);
        // Standing still after the fall's recovery, until the relocalisation is reported (this
        // frame's report included).
        let still = self.still;
        if self.status == LocalizationStatus::Lost && self.probation.is_some() {
            // A relocalisation candidate on probation: it must track for a few frames.
            let step = self.track(&pts, &cam, sdf, depth.stamp);
            fitness = step.fitness;
            mahalanobis2 = step.mahalanobis2;
            corrected = step.corrected;
            if let Some((left, backup)) = self.probation.take() {
                if step.corrected && left <= 1 {
                    self.finish_relocalization(depth.stamp, &fitness);
                    event = Some(LocalizationEvent::Relocalized);
                } else if step.corrected {
                    self.probation = Some((left - 1, backup));
                } else if searchable {
                    // The candidate does not hold: back to the search, wider.
                    tracing::debug!(stamp = depth.stamp, "relocalisation candidate refused");
                    self.filter = *backup;
                    self.filter.predict_to(depth.stamp);
                    self.attempt += 1;
                } else {
                    self.probation = Some((left, backup));
                }
            }
        } else if self.status == LocalizationStatus::Lost && !searchable {
            // Nothing to search with (blank frame): keep coasting, do not widen the search.
            fitness = register_points(&pts, &cam, sdf, &self.filter.pose(), &self.cfg.registration)
                .fitness;
        } else if self.status == LocalizationStatus::Lost {
            self.stats.relocalization_attempts += 1;
            let (best, accepted) = self.relocalize(&pts, &cam, sdf);
            fitness = best.fitness;
            if accepted {
                let backup = Box::new(self.filter.clone());
                self.filter.reset_pose(
                    &best.pose,
                    &best.covariance,
                    self.cfg.relocalization.velocity_std,
                );
                corrected = true;
                if self.cfg.relocalization.confirm_frames == 0 {
                    self.finish_relocalization(depth.stamp, &fitness);
                    event = Some(LocalizationEvent::Relocalized);
                } else {
                    self.probation = Some((self.cfg.relocalization.confirm_frames, backup));
                }
            } else {
                self.attempt += 1;
            }
        } else {
            let cov0 = self.filter.pose_covariance();
            let pos_std0 = (0..3).map(|i| cov0[(i, i)]).fold(0.0f64, f64::max).sqrt();
            let mut step = self.track(&pts, &cam, sdf, depth.stamp);
            // Only a prediction the wheels back (odometry within the last half second) is
            // confident enough to outvote the view: vision's own or the IMU's alone is not.
            let odometry_backed = self
                .last_odometry
                .is_some_and(|t| (depth.stamp - t).abs() < 0.5);
            if step.misaligned
                && !step.corrected
                && step.mahalanobis2.is_none()
                && odometry_backed
                && pos_std0 < self.cfg.unexplained_max_position_std
            {
                // A bad fit under a confident prediction: the view holds what the map lacks.
                step.misaligned = false;
                self.stats.unexplained += 1;
            }
            fitness = step.fitness;
            mahalanobis2 = step.mahalanobis2;
            corrected = step.corrected;
            if corrected {
                self.status = LocalizationStatus::Tracking;
                self.misaligned_run = 0;
                self.untrusted_run = 0;
                self.last_good = self.filter.pose();
            } else {
                self.status = LocalizationStatus::Coasting;
                self.untrusted_run += 1;
                self.misaligned_run = if step.misaligned {
                    self.misaligned_run + 1
                } else {
                    0
                };
            }
            let cov = self.filter.pose_covariance();
            let pos_std = (0..3).map(|i| cov[(i, i)]).fold(0.0f64, f64::max).sqrt();
            if self.misaligned_run >= self.cfg.lost_after_misaligned.max(1)
                || self.untrusted_run >= self.cfg.lost_after_untrusted.max(1)
                || (pos_std > self.cfg.max_position_std
                    && (!corrected || self.cfg.lost_on_std_when_corrected))
            {
                self.status = LocalizationStatus::Lost;
                self.stats.losses += 1;
                self.attempt = 0;
                event = Some(LocalizationEvent::Lost);
                tracing::warn!(
                    stamp = depth.stamp,
                    misaligned = self.misaligned_run,
                    untrusted = self.untrusted_run,
                    pos_std,
                    "localization lost"
                );
            }
        }
        let zupt = self.cfg.relocalization.upright_velocity_std;
        if still && zupt > 0.0 && zupt.is_finite() {
            self.filter.correct_zero_velocity(zupt);
            if let Some((_, backup)) = &mut self.probation {
                backup.predict_to(depth.stamp);
                backup.correct_zero_velocity(zupt);
            }
        }
        let covariance = self.filter.pose_covariance();
        let velocity = self.filter.velocity();
        tracing::trace!(
            stamp = depth.stamp,
            status = ?self.status,
            corrected,
            verdict = ?fitness.verdict,
            inliers = fitness.inlier_ratio,
            structure = fitness.structure_points,
            valid = fitness.valid_points,
            condition = fitness.condition_number,
            d2 = ?mahalanobis2,
            velocity = ?[velocity.x, velocity.y, velocity.z],
            pos_std = ?[covariance[(0, 0)].sqrt(), covariance[(1, 1)].sqrt()],
            accel_bias = ?match &self.filter {
                PoseFilter::Inertial(f) => Some(f.accel_bias()),
                _ => None,
            },
            "depth frame"
        );
        LocalizationUpdate {
            stamp: depth.stamp,
            pose: self.filter.pose(),
            covariance,
            velocity,
            status: self.status,
            fitness,
            corrected,
            mahalanobis2,
            event,
        }
    }

    /// Register from the prediction and correct the filter (gated).
    fn track(
        &mut self,
        pts: &[Point3<f64>],
        cam: &Point3<f64>,
        sdf: &dyn SignedDistanceField,
        stamp: f64,
    ) -> TrackStep {
        let prior = self.filter.pose();
        let mut res = register_points(pts, cam, sdf, &prior, &self.cfg.registration);
        if self.cfg.retry_from_last_good
            && matches!(
                res.fitness.verdict,
                FitnessVerdict::LowInlierRatio | FitnessVerdict::HighResidual
            )
        {
            // The prediction may sit outside the registration's basin (an extrapolated tilt rate
            // of a shaking body): retry with the orientation of the last corrected pose.
            let seed = Isometry3::from_parts(prior.translation, self.last_good.rotation);
            let retry = register_points(pts, cam, sdf, &seed, &self.cfg.registration);
            if retry.fitness.trusted {
                self.stats.retries += 1;
                res = retry;
            }
        }
        let mut step = TrackStep {
            fitness: res.fitness,
            corrected: false,
            misaligned: false,
            mahalanobis2: None,
        };
        if res.fitness.trusted {
            self.stats.trusted_frames += 1;
            let out = self
                .filter
                .correct_pose(&res.pose, &res.covariance, self.cfg.gate_chi2);
            step.mahalanobis2 = Some(out.mahalanobis2);
            if out.applied {
                step.corrected = true;
                self.stats.corrections += 1;
            } else {
                self.stats.gated += 1;
                step.misaligned = true;
                tracing::debug!(stamp, d2 = out.mahalanobis2, "registration gated");
            }
        } else {
            step.misaligned = matches!(
                res.fitness.verdict,
                FitnessVerdict::LowInlierRatio | FitnessVerdict::HighResidual
            );
        }
        step
    }

    fn finish_relocalization(&mut self, stamp: f64, fitness: &Fitness) {
        self.status = LocalizationStatus::Tracking;
        self.misaligned_run = 0;
        self.untrusted_run = 0;
        self.attempt = 0;
        self.probation = None;
        self.still = false;
        self.last_good = self.filter.pose();
        self.stats.relocalizations += 1;
        tracing::info!(stamp, inliers = fitness.inlier_ratio, "relocalized");
    }

    /// One relocalisation attempt: candidates around the prediction and the last good pose within
    /// the current (widening) radius and yaw range, scored by a coarse registration; the best few are
    /// refined. Returns the best result and whether it is accepted.
    fn relocalize(
        &mut self,
        pts: &[Point3<f64>],
        cam: &Point3<f64>,
        sdf: &dyn SignedDistanceField,
    ) -> (RegistrationResult, bool) {
        let rc = self.cfg.relocalization;
        let grow = rc.growth.powi(self.attempt.min(64) as i32);
        let radius = (rc.initial_radius * grow).min(rc.max_radius);
        let inertial = self.cfg.mode == FusionMode::Inertial;
        let max_yaw = if inertial {
            rc.max_yaw.min(rc.gyro_yaw_range)
        } else {
            rc.max_yaw
        };
        let yaw_range = (rc.initial_yaw * grow).min(max_yaw);
        let step = (pts.len() / rc.coarse_points.max(1)).max(1);
        let coarse: Vec<Point3<f64>> = pts.iter().step_by(step).copied().collect();
        let coarse_cfg = RegistrationConfig {
            max_iterations: rc.coarse_iterations,
            min_valid_points: self
                .cfg
                .registration
                .min_valid_points
                .min(coarse.len() / 2)
                .max(6),
            ..self.cfg.registration
        };
        // The gyro's heading: the filter's yaw, with the last good pose's roll and pitch (the
        // robot stands again; after a scripted stand-up, a teleport the gyro never saw, the
        // filter's own roll and pitch may still be those of the robot lying down).
        let predicted = self.filter.pose();
        let gyro_yaw = predicted.rotation.euler_angles().2;
        let (roll, pitch, _) = self.last_good.rotation.euler_angles();
        let heading = UnitQuaternion::from_euler_angles(roll, pitch, gyro_yaw);
        // A registration may turn its seed far: in inertial mode a result off the gyro's heading
        // by more than the search range is dropped (seen: a seed within 0.5 rad converged 1.6 rad
        // off, onto a wall that fit 88 % of the points).
        let heading_ok = |pose: &Isometry3<f64>| {
            !inertial || angle_diff(pose.rotation.euler_angles().2, gyro_yaw).abs() <= max_yaw
        };
        let centres = if inertial {
            [
                predicted,
                Isometry3::from_parts(self.last_good.translation, heading),
            ]
        } else {
            [predicted, self.last_good]
        };
        let mut seeds = Vec::new();
        for c in centres {
            seeds.push(c);
            for _ in 0..rc.candidates {
                let r = radius * self.rng.gen::<f64>().sqrt();
                let a = self
                    .rng
                    .gen_range(-std::f64::consts::PI..std::f64::consts::PI);
                let dyaw = self.rng.gen_range(-yaw_range..=yaw_range);
                let t = c.translation.vector + Vector3::new(r * a.cos(), r * a.sin(), 0.0);
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw) * c.rotation;
                seeds.push(Isometry3::from_parts(t.into(), q));
            }
        }
        // Inertial mode only: without the gyro's heading every yaw is a candidate too, and over a
        // whole map that finds look-alikes (seen: vision-only, `eval localization`, 3 of 10 routes
        // relocalised 2.8-8 m off where the local search had stayed lost).
        let global = inertial && rc.global_after > 0 && self.attempt >= rc.global_after;
        if let Some([x0, y0, x1, y1]) = sdf.horizontal_bounds().filter(|_| global) {
            let c = centres[1];
            for _ in 0..rc.global_candidates {
                let (x, y) = (self.rng.gen_range(x0..=x1), self.rng.gen_range(y0..=y1));
                let dyaw = self.rng.gen_range(-yaw_range..=yaw_range);
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw) * c.rotation;
                let t = Vector3::new(x, y, c.translation.vector.z);
                seeds.push(Isometry3::from_parts(t.into(), q));
            }
        }
        let mut scored: Vec<(f64, Isometry3<f64>)> = Vec::new();
        for s in seeds {
            let res = register_points(&coarse, cam, sdf, &s, &coarse_cfg);
            let f = res.fitness;
            let coverage = if f.points > 0 {
                f.valid_points as f64 / f.points as f64
            } else {
                0.0
            };
            if heading_ok(&res.pose) {
                scored.push((reloc_score(&f) * coverage, res.pose));
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut refined: Vec<RegistrationResult> = scored
            .iter()
            .take(rc.refine_best.max(1))
            .map(|(_, pose)| register_points(pts, cam, sdf, pose, &self.cfg.registration))
            .filter(|r| heading_ok(&r.pose))
            .collect();
        refined.sort_by(|a, b| {
            (b.fitness.trusted, reloc_score(&b.fitness))
                .partial_cmp(&(a.fitness.trusted, reloc_score(&a.fitness)))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let Some(best) = refined.first().copied() else {
            let res = register_points(pts, cam, sdf, &self.filter.pose(), &self.cfg.registration);
            return (res, false);
        };
        let best_score = reloc_score(&best.fitness);
        // Ambiguity: another trusted, distinct pose that fits about as well (a self-similar place).
        let rival = refined.iter().skip(1).find(|r| {
            r.fitness.trusted
                && reloc_score(&r.fitness) >= best_score - rc.ambiguity_margin
                && ((r.pose.translation.vector - best.pose.translation.vector).norm() > 0.15
                    || r.pose.rotation.angle_to(&best.pose.rotation) > 5f64.to_radians())
        });
        let ambiguous = rival.is_some();
        // A candidate that leaves a direction unobserved (a corridor) is not unique either.
        let ok = best.fitness.trusted
            && !ambiguous
            && best.fitness.unobserved_directions == 0
            && best.fitness.condition_number <= rc.max_condition
            && best.fitness.inlier_ratio >= rc.min_inlier_ratio
            && best.fitness.structure_inlier_ratio >= rc.min_inlier_ratio;
        let ok = ok && self.fixes_position(&best.pose, pts, cam, sdf);
        if let Some(r) = rival {
            tracing::debug!(
                best_score,
                rival_score = reloc_score(&r.fitness),
                rival_off_m = (r.pose.translation.vector - best.pose.translation.vector).norm(),
                rival_turn_rad = r.pose.rotation.angle_to(&best.pose.rotation),
                "relocalisation ambiguous"
            );
        }
        if best.fitness.trusted && best.fitness.condition_number > rc.max_condition {
            tracing::debug!(
                condition = best.fitness.condition_number,
                "relocalisation candidate weakly constrained"
            );
        }
        (best, ok)
    }

    /// The uniqueness test of [`RelocalizationConfig::uniqueness_shift`]: whether every
    /// registration from `pose` shifted horizontally by that distance comes back to it, or ends
    /// where the frame fits worse than the relocalisation's inlier ratios.
    fn fixes_position(
        &self,
        pose: &Isometry3<f64>,
        pts: &[Point3<f64>],
        cam: &Point3<f64>,
        sdf: &dyn SignedDistanceField,
    ) -> bool {
        let rc = self.cfg.relocalization;
        if rc.uniqueness_shift <= 0.0 || rc.uniqueness_directions == 0 {
            return true;
        }
        let n = rc.uniqueness_directions;
        for k in 0..2 * n {
            let a = std::f64::consts::PI * k as f64 / n as f64;
            let shift = Vector3::new(a.cos(), a.sin(), 0.0) * rc.uniqueness_shift;
            let seed =
                Isometry3::from_parts((pose.translation.vector + shift).into(), pose.rotation);
            let res = register_points(pts, cam, sdf, &seed, &self.cfg.registration);
            let f = res.fitness;
            let moved = (res.pose.translation.vector - pose.translation.vector).norm();
            if moved > 0.5 * rc.uniqueness_shift
                && f.inlier_ratio >= rc.min_inlier_ratio
                && f.structure_inlier_ratio >= rc.min_inlier_ratio
            {
                tracing::debug!(
                    direction_deg = a.to_degrees(),
                    off = moved,
                    inliers = f.inlier_ratio,
                    structure = f.structure_inlier_ratio,
                    "relocalisation candidate does not fix the position"
                );
                return false;
            }
        }
        true
    }

    /// The robot fell (a supervisor's fall detection). Until [`Localizer::on_upright`]: depth
    /// frames are not registered, and the position is held at the last pose a frame corrected
    /// (the accelerations of a tumble, past a real IMU's range and with impacts between samples,
    /// integrate to a velocity that says nothing; seen: an estimate flying off at 3 m/s while
    /// the robot lay still) while the orientation keeps following the gyro. The status becomes
    /// [`LocalizationStatus::Lost`]. A second call while fallen does nothing.
    pub fn on_fall(&mut self, stamp: f64) {
        if self.fallen.is_some() {
            return;
        }
        let p = self.last_good.translation.vector;
        self.filter.hold_translation(&p);
        self.fallen = Some(p);
        self.still = false;
        self.status = LocalizationStatus::Lost;
        self.probation = None;
        self.history.clear();
        self.stats.falls += 1;
        tracing::info!(stamp, "fallen: vision gated, position held");
    }

    /// The robot stands again (the recovery's success test passed) and is about still: a
    /// zero-velocity update, then relocalisation (status stays [`LocalizationStatus::Lost`]; the
    /// next frames search around the held pre-fall position with the gyro's orientation and
    /// around the last corrected pose, widening) until a candidate is confirmed and
    /// [`LocalizationEvent::Relocalized`] is reported. Until then the caller keeps the robot
    /// still (turning in place at most): each depth frame applies a zero-velocity update
    /// (`relocalization.upright_velocity_std`). Does nothing unless fallen.
    pub fn on_upright(&mut self, stamp: f64) {
        let Some(p) = self.fallen.take() else {
            return;
        };
        self.filter.hold_translation(&p);
        self.still = true;
        self.status = LocalizationStatus::Lost;
        self.attempt = 0;
        self.misaligned_run = 0;
        self.untrusted_run = 0;
        self.probation = None;
        self.history.clear();
        tracing::info!(stamp, "upright: relocalising from the pre-fall position");
    }

    /// The robot has stopped while localization is lost after a tracking loss (the caller holds
    /// it still, turning in place at most, until the relocalisation): as after
    /// [`Localizer::on_upright`], each depth frame until the relocalisation is reported applies a
    /// zero-velocity update (`relocalization.upright_velocity_std`), so the estimate does not
    /// drift off with the filter's velocity while the search runs around it. Does nothing unless
    /// lost, or while fallen (the fall's own sequence holds the position then).
    pub fn on_standing(&mut self, stamp: f64) {
        if self.status != LocalizationStatus::Lost || self.fallen.is_some() || self.still {
            return;
        }
        self.still = true;
        tracing::info!(
            stamp,
            "standing while lost: zero-velocity updates until relocalised"
        );
    }

    /// Whether the robot is marked fallen ([`Localizer::on_fall`] without
    /// [`Localizer::on_upright`] since).
    pub fn is_fallen(&self) -> bool {
        self.fallen.is_some()
    }

    /// Current `T_world_body` (the filter's state at its last input).
    pub fn pose(&self) -> Isometry3<f64> {
        self.filter.pose()
    }
    /// The pose predicted at time `t` (IMU hold / constant velocity from the current state),
    /// without changing the localizer: for consumers running faster than the depth camera.
    pub fn predict_pose(&self, t: f64) -> Isometry3<f64> {
        let mut f = self.filter.clone();
        f.predict_to(t);
        f.pose()
    }
    /// Current pose covariance over `[dp world, dtheta body]`.
    pub fn covariance(&self) -> Matrix6<f64> {
        self.filter.pose_covariance()
    }
    /// World-frame velocity estimate (m/s).
    pub fn velocity(&self) -> Vector3<f64> {
        self.filter.velocity()
    }
    /// Current status.
    pub fn status(&self) -> LocalizationStatus {
        self.status
    }
    /// Running counts (losses, relocalisations, ...).
    pub fn stats(&self) -> LocalizerStats {
        self.stats
    }
    /// The filter (biases of the inertial one, etc.).
    pub fn filter(&self) -> &PoseFilter {
        &self.filter
    }
    /// The configuration.
    pub fn config(&self) -> &LocalizerConfig {
        &self.cfg
    }
}
