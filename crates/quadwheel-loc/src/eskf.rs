//! State estimation for the body pose: an error-state Kalman filter (ESKF) propagated with the IMU
//! and corrected with registered poses ([`Eskf`]), and a vision-only constant-velocity filter with
//! the same correction ([`ConstantVelocityFilter`]), selected by [`FusionMode`] behind one API
//! ([`PoseFilter`]).
//!
//! ESKF (Sola, "Quaternion kinematics for the error-state Kalman filter", 2017): nominal state
//! position `p`, velocity `v` (world), orientation `q` (`R_world_body`), accelerometer bias `b_a`,
//! gyro bias `b_g` (body); gravity-aligned world with `g = (0, 0, -9.81)`. Error state
//! `[dp, dv, dtheta, db_a, db_g]` (15) with a local (body) orientation error, `q = q_hat Exp(dtheta)`.

use crate::se3::{skew, so3_exp, so3_log};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use quadwheel_map::ImuSample;
use serde::{Deserialize, Serialize};

/// Which motion model predicts between depth frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum FusionMode {
    /// Visual-inertial: IMU propagation (ESKF with bias states) + registration corrections.
    #[default]
    Inertial,
    /// Vision only: constant-velocity prediction + registration corrections; IMU samples are ignored.
    VisionOnly,
}

/// ESKF noise and initial uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EskfConfig {
    /// Gravity magnitude (m/s^2).
    pub gravity: f64,
    /// Accelerometer white-noise density (m/s^2/sqrt(Hz)); per-sample std = density * sqrt(rate).
    pub accel_noise_density: f64,
    /// Gyro white-noise density (rad/s/sqrt(Hz)).
    pub gyro_noise_density: f64,
    /// Accelerometer bias random walk (m/s^3/sqrt(Hz)).
    pub accel_bias_random_walk: f64,
    /// Gyro bias random walk (rad/s^2/sqrt(Hz)).
    pub gyro_bias_random_walk: f64,
    /// Initial position std (m).
    pub initial_position_std: f64,
    /// Initial orientation std (rad).
    pub initial_rotation_std: f64,
    /// Initial velocity std (m/s).
    pub initial_velocity_std: f64,
    /// Initial accelerometer bias std (m/s^2).
    pub initial_accel_bias_std: f64,
    /// Initial gyro bias std (rad/s).
    pub initial_gyro_bias_std: f64,
    /// Longest single integration step (s); longer IMU gaps are split.
    pub max_dt: f64,
}

impl Default for EskfConfig {
    fn default() -> Self {
        Self {
            gravity: crate::synthetic::GRAVITY,
            accel_noise_density: 0.02,
            gyro_noise_density: 0.002,
            accel_bias_random_walk: 2e-3,
            gyro_bias_random_walk: 2e-4,
            initial_position_std: 0.05,
            initial_rotation_std: 0.03,
            initial_velocity_std: 0.2,
            initial_accel_bias_std: 0.2,
            initial_gyro_bias_std: 0.02,
            max_dt: 0.01,
        }
    }
}

/// Constant-velocity (vision-only) model noise and initial uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConstantVelocityConfig {
    /// White linear-acceleration density driving the horizontal velocity (world x, y;
    /// m/s^2/sqrt(Hz)).
    pub accel_noise_density: f64,
    /// White linear-acceleration density driving the vertical velocity (world z). A ground robot's
    /// height hardly changes: a smaller density keeps a frame that barely constrains the height
    /// (a close wall filling the view) from moving it. `None` = `accel_noise_density`.
    pub vertical_accel_noise_density: Option<f64>,
    /// White angular-acceleration density driving the body rates (rad/s^2/sqrt(Hz)).
    pub angular_accel_noise_density: f64,
    /// Initial position std (m).
    pub initial_position_std: f64,
    /// Initial orientation std (rad).
    pub initial_rotation_std: f64,
    /// Initial velocity std (m/s).
    pub initial_velocity_std: f64,
    /// Initial body-rate std (rad/s).
    pub initial_rate_std: f64,
}

impl Default for ConstantVelocityConfig {
    fn default() -> Self {
        Self {
            accel_noise_density: 0.5,
            vertical_accel_noise_density: None,
            angular_accel_noise_density: 6.0,
            initial_position_std: 0.05,
            initial_rotation_std: 0.03,
            initial_velocity_std: 0.2,
            initial_rate_std: 0.3,
        }
    }
}

/// Roll and pitch from a resting accelerometer (mean specific force, body frame; reads +g on z
/// when upright), combined with a known `yaw`: the gravity-aligned orientation to start a filter
/// with when the robot may not stand level. `None` when the reading is near zero.
pub fn gravity_aligned_rotation(
    accel_at_rest: &Vector3<f64>,
    yaw: f64,
) -> Option<UnitQuaternion<f64>> {
    let n = accel_at_rest.norm();
    if n.is_nan() || n <= 1e-3 {
        return None;
    }
    let f = accel_at_rest / n;
    // f = R^T z_world for R = Rz(yaw) Ry(pitch) Rx(roll): f = (-sin p, cos p sin r, cos p cos r).
    let pitch = (-f.x).clamp(-1.0, 1.0).asin();
    let roll = f.y.atan2(f.z);
    Some(UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

/// Outcome of a pose correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionOutcome {
    /// Whether the measurement was applied (false when gated out).
    pub applied: bool,
    /// Squared Mahalanobis distance of the innovation (chi-square, 6 dof).
    pub mahalanobis2: f64,
    /// Innovation `[p_meas - p, Log(R^T R_meas)]`.
    pub innovation: Vector6<f64>,
}

const IP: usize = 0;
const IV: usize = 3;
const ITH: usize = 6;

fn pose_innovation(
    p: &Vector3<f64>,
    q: &UnitQuaternion<f64>,
    meas: &Isometry3<f64>,
) -> Vector6<f64> {
    let dp = meas.translation.vector - p;
    let dth = so3_log(&(q.inverse() * meas.rotation));
    Vector6::new(dp.x, dp.y, dp.z, dth.x, dth.y, dth.z)
}

/// `P H^T` and `S^-1 = (H P H^T + R)^-1` (`S` symmetrised) of a measurement with Jacobian `h` and
/// noise covariance `rm`; None when `S` is singular.
fn innovation<const M: usize, const N: usize>(
    cov: &SMatrix<f64, N, N>,
    h: &SMatrix<f64, M, N>,
    rm: &SMatrix<f64, M, M>,
) -> Option<(SMatrix<f64, N, M>, SMatrix<f64, M, M>)> {
    let pht = *cov * h.transpose();
    let s = h * pht + rm;
    let s = 0.5 * (s + s.transpose());
    Some((pht, s.try_inverse()?))
}

/// Squared Mahalanobis distance `y^T S^-1 y`.
fn mahalanobis2<const M: usize>(y: &SVector<f64, M>, s_inv: &SMatrix<f64, M, M>) -> f64 {
    (y.transpose() * s_inv * y)[(0, 0)]
}

/// Joseph-form covariance update for gain `k` (valid for any gain, the optimal one or not).
fn joseph_update<const M: usize, const N: usize>(
    cov: &mut SMatrix<f64, N, N>,
    k: &SMatrix<f64, N, M>,
    h: &SMatrix<f64, M, N>,
    rm: &SMatrix<f64, M, M>,
) {
    let ikh = SMatrix::<f64, N, N>::identity() - k * h;
    let new = ikh * *cov * ikh.transpose() + k * rm * k.transpose();
    *cov = 0.5 * (new + new.transpose());
}

/// Kalman update of an error state whose position error sits at 0..3 and orientation error at 6..9.
/// Returns the error-state correction (None when gated or singular) and the Mahalanobis distance.
fn pose_update<const N: usize>(
    cov: &mut SMatrix<f64, N, N>,
    y: &Vector6<f64>,
    rm: &Matrix6<f64>,
    gate: Option<f64>,
) -> (Option<SVector<f64, N>>, f64) {
    let mut h = SMatrix::<f64, 6, N>::zeros();
    for i in 0..3 {
        h[(i, IP + i)] = 1.0;
        h[(3 + i, ITH + i)] = 1.0;
    }
    let Some((pht, s_inv)) = innovation(cov, &h, rm) else {
        return (None, f64::INFINITY);
    };
    let d2 = mahalanobis2(y, &s_inv);
    if !d2.is_finite() || gate.is_some_and(|g| d2 > g) {
        return (None, d2);
    }
    let k = pht * s_inv;
    joseph_update(cov, &k, &h, rm);
    (Some(k * y), d2)
}

/// Kalman update with a measured world-frame velocity `v_meas` (isotropic std `std`) of an error
/// state whose velocity error sits at 3..6. Returns the error-state correction (None when singular).
fn velocity_update<const N: usize>(
    cov: &mut SMatrix<f64, N, N>,
    y: &Vector3<f64>,
    std: f64,
) -> Option<SVector<f64, N>> {
    let mut h = SMatrix::<f64, 3, N>::zeros();
    for i in 0..3 {
        h[(i, IV + i)] = 1.0;
    }
    let rm = Matrix3::identity() * std * std;
    let (pht, s_inv) = innovation(cov, &h, &rm)?;
    let k = pht * s_inv;
    joseph_update(cov, &k, &h, &rm);
    let dx = k * y;
    dx.iter().all(|x| x.is_finite()).then_some(dx)
}

/// Kalman update with a measured body-frame velocity `z = R^T v` (wheel odometry; per-axis std `std`)
/// of an error state with the velocity error at 3..6 and the (right, body) orientation error at
/// 6..9: `H = [0, R^T, [R^T v]x, 0...]`. The orientation's uncertainty counts in the innovation's,
/// but the gain's rows of the orientation and of every state after it (the biases) are zeroed (a
/// consider update; the Joseph form keeps the covariance right for that gain): odometry corrects
/// velocity, and through it position, never the attitude or the IMU's biases. A lateral push
/// slides the wheels sideways, which the no-slip model reads as no lateral motion; with the full
/// gain that conflict turned the heading, the heading the relocalisation after the fall searches
/// from (eval nav --push: 2.0 s from standing to relocalised instead of 1.3 s). Returns the
/// correction (None when gated or singular) and the squared Mahalanobis distance (chi-square, 3
/// dof).
fn body_velocity_update<const N: usize>(
    cov: &mut SMatrix<f64, N, N>,
    q: &UnitQuaternion<f64>,
    v: &Vector3<f64>,
    z: &Vector3<f64>,
    std: &Vector3<f64>,
    gate: Option<f64>,
) -> (Option<SVector<f64, N>>, f64) {
    let rt = q.to_rotation_matrix().into_inner().transpose();
    let h_pred = rt * v;
    let y = z - h_pred;
    let mut h = SMatrix::<f64, 3, N>::zeros();
    h.fixed_view_mut::<3, 3>(0, IV).copy_from(&rt);
    h.fixed_view_mut::<3, 3>(0, ITH).copy_from(&skew(&h_pred));
    let rm = Matrix3::from_diagonal(&std.component_mul(std));
    let Some((pht, s_inv)) = innovation(cov, &h, &rm) else {
        return (None, f64::INFINITY);
    };
    let d2 = mahalanobis2(&y, &s_inv);
    if !d2.is_finite() || gate.is_some_and(|g| d2 > g) {
        return (None, d2);
    }
    let mut k = pht * s_inv;
    // Rows from the orientation on: the attitude and what follows it (the ESKF's biases).
    for r in ITH..N {
        k.row_mut(r).fill(0.0);
    }
    joseph_update(cov, &k, &h, &rm);
    let dx = k * y;
    (dx.iter().all(|x| x.is_finite()).then_some(dx), d2)
}

/// What a body-velocity (odometry) correction did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityOutcome {
    /// Whether the measurement was applied (false when gated out or singular).
    pub applied: bool,
    /// Squared Mahalanobis distance of the innovation (chi-square, 3 dof).
    pub mahalanobis2: f64,
}

/// ESKF reset after injecting `dtheta`: `P <- G P G^T`, `G_theta = I - [dtheta / 2]x`.
fn reset_jacobian<const N: usize>(cov: &mut SMatrix<f64, N, N>, dth: &Vector3<f64>) {
    let mut g = SMatrix::<f64, N, N>::identity();
    g.fixed_view_mut::<3, 3>(ITH, ITH)
        .copy_from(&(Matrix3::identity() - skew(&(0.5 * dth))));
    *cov = g * *cov * g.transpose();
}

fn set_block3<const N: usize>(m: &mut SMatrix<f64, N, N>, r: usize, c: usize, b: &Matrix3<f64>) {
    m.fixed_view_mut::<3, 3>(r, c).copy_from(b);
}

fn pose_cov_from<const N: usize>(cov: &SMatrix<f64, N, N>) -> Matrix6<f64> {
    let idx = [IP, IP + 1, IP + 2, ITH, ITH + 1, ITH + 2];
    Matrix6::from_fn(|i, j| cov[(idx[i], idx[j])])
}

/// The visual-inertial error-state Kalman filter.
#[derive(Debug, Clone, PartialEq)]
pub struct Eskf {
    cfg: EskfConfig,
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: UnitQuaternion<f64>,
    ba: Vector3<f64>,
    bg: Vector3<f64>,
    cov: SMatrix<f64, 15, 15>,
    stamp: Option<f64>,
    last_imu: Option<ImuSample>,
}

const IBA: usize = 9;
const IBG: usize = 12;

impl Eskf {
    /// A filter at `pose` (`T_world_body`), at rest, zero biases, initial uncertainty from `cfg`.
    pub fn new(cfg: EskfConfig, pose: &Isometry3<f64>) -> Self {
        let mut cov = SMatrix::<f64, 15, 15>::zeros();
        let d = [
            (IP, cfg.initial_position_std),
            (IV, cfg.initial_velocity_std),
            (ITH, cfg.initial_rotation_std),
            (IBA, cfg.initial_accel_bias_std),
            (IBG, cfg.initial_gyro_bias_std),
        ];
        for (i, s) in d {
            set_block3(&mut cov, i, i, &(Matrix3::identity() * s * s));
        }
        Self {
            cfg,
            p: pose.translation.vector,
            v: Vector3::zeros(),
            q: pose.rotation,
            ba: Vector3::zeros(),
            bg: Vector3::zeros(),
            cov,
            stamp: None,
            last_imu: None,
        }
    }

    /// Integrate one IMU sample (trapezoidal between the previous sample and this one).
    pub fn on_imu(&mut self, s: &ImuSample) {
        let Some(t) = self.stamp else {
            self.stamp = Some(s.stamp);
            self.last_imu = Some(*s);
            return;
        };
        let dt = s.stamp - t;
        if dt > 0.0 {
            let prev = self.last_imu.unwrap_or(*s);
            let gyro = 0.5 * (Vector3::from(prev.gyro) + Vector3::from(s.gyro));
            let acc = 0.5 * (Vector3::from(prev.accel) + Vector3::from(s.accel));
            self.propagate_span(&gyro, &acc, dt);
            self.stamp = Some(s.stamp);
        }
        self.last_imu = Some(*s);
    }

    /// Propagate to time `t` holding the last IMU sample (no-op if `t` is not ahead of the state).
    /// Without any IMU sample yet, the body is assumed at rest.
    pub fn predict_to(&mut self, t: f64) {
        let Some(t0) = self.stamp else {
            self.stamp = Some(t);
            return;
        };
        let dt = t - t0;
        if dt <= 0.0 {
            return;
        }
        let (gyro, acc) = match &self.last_imu {
            Some(s) => (Vector3::from(s.gyro), Vector3::from(s.accel)),
            None => (
                self.bg,
                self.q.inverse() * Vector3::new(0.0, 0.0, self.cfg.gravity) + self.ba,
            ),
        };
        self.propagate_span(&gyro, &acc, dt);
        self.stamp = Some(t);
    }

    fn propagate_span(&mut self, gyro: &Vector3<f64>, acc: &Vector3<f64>, dt: f64) {
        let n = (dt / self.cfg.max_dt.max(1e-4)).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.propagate(gyro, acc, h);
        }
    }

    fn propagate(&mut self, gyro: &Vector3<f64>, acc: &Vector3<f64>, dt: f64) {
        let w = gyro - self.bg;
        let f = acc - self.ba;
        let g = Vector3::new(0.0, 0.0, -self.cfg.gravity);
        let dq = so3_exp(&(w * dt));
        let r0 = self.q.to_rotation_matrix().into_inner();
        let r_mid = (self.q * so3_exp(&(0.5 * w * dt)))
            .to_rotation_matrix()
            .into_inner();
        let a = r_mid * f + g;
        self.p += self.v * dt + 0.5 * a * dt * dt;
        self.v += a * dt;
        self.q *= dq;
        self.q.renormalize();

        let mut fx = SMatrix::<f64, 15, 15>::identity();
        set_block3(&mut fx, IP, IV, &(Matrix3::identity() * dt));
        set_block3(&mut fx, IV, ITH, &(-r0 * skew(&f) * dt));
        set_block3(&mut fx, IV, IBA, &(-r0 * dt));
        set_block3(
            &mut fx,
            ITH,
            ITH,
            &dq.to_rotation_matrix().into_inner().transpose(),
        );
        set_block3(&mut fx, ITH, IBG, &(-Matrix3::identity() * dt));
        let c = &self.cfg;
        let mut qd = SMatrix::<f64, 15, 15>::zeros();
        let i3 = Matrix3::identity();
        set_block3(&mut qd, IV, IV, &(i3 * c.accel_noise_density.powi(2) * dt));
        set_block3(&mut qd, ITH, ITH, &(i3 * c.gyro_noise_density.powi(2) * dt));
        set_block3(
            &mut qd,
            IBA,
            IBA,
            &(i3 * c.accel_bias_random_walk.powi(2) * dt),
        );
        set_block3(
            &mut qd,
            IBG,
            IBG,
            &(i3 * c.gyro_bias_random_walk.powi(2) * dt),
        );
        let p = fx * self.cov * fx.transpose() + qd;
        self.cov = 0.5 * (p + p.transpose());
    }

    /// Correct with a measured pose `T_world_body` of covariance `cov` (over `[dp world, dtheta body]`).
    /// With `gate = Some(chi2)`, a measurement whose squared Mahalanobis distance exceeds it is refused.
    pub fn correct_pose(
        &mut self,
        meas: &Isometry3<f64>,
        cov: &Matrix6<f64>,
        gate: Option<f64>,
    ) -> CorrectionOutcome {
        let y = pose_innovation(&self.p, &self.q, meas);
        let (dx, d2) = pose_update(&mut self.cov, &y, cov, gate);
        let Some(dx) = dx else {
            return CorrectionOutcome {
                applied: false,
                mahalanobis2: d2,
                innovation: y,
            };
        };
        self.inject(&dx);
        CorrectionOutcome {
            applied: true,
            mahalanobis2: d2,
            innovation: y,
        }
    }

    /// Inject an error-state correction into the nominal state and reset the covariance.
    fn inject(&mut self, dx: &SVector<f64, 15>) {
        let dth = Vector3::new(dx[ITH], dx[ITH + 1], dx[ITH + 2]);
        self.p += Vector3::new(dx[IP], dx[IP + 1], dx[IP + 2]);
        self.v += Vector3::new(dx[IV], dx[IV + 1], dx[IV + 2]);
        self.q *= so3_exp(&dth);
        self.ba += Vector3::new(dx[IBA], dx[IBA + 1], dx[IBA + 2]);
        self.bg += Vector3::new(dx[IBG], dx[IBG + 1], dx[IBG + 2]);
        reset_jacobian(&mut self.cov, &dth);
    }

    /// Correct with a measured body-frame velocity `v_body` (m/s; wheel odometry) of per-axis std
    /// `std`; with `gate = Some(chi2)` (3 dof) a measurement that far from the prediction is refused
    /// (a slipping or airborne wheel set). It corrects the velocity and, through the
    /// cross-covariances, the position; never the attitude or the biases (see
    /// `body_velocity_update`).
    pub fn correct_body_velocity(
        &mut self,
        v_body: &Vector3<f64>,
        std: &Vector3<f64>,
        gate: Option<f64>,
    ) -> VelocityOutcome {
        let (dx, d2) = body_velocity_update(&mut self.cov, &self.q, &self.v, v_body, std, gate);
        if let Some(dx) = &dx {
            self.inject(dx);
        }
        VelocityOutcome {
            applied: dx.is_some(),
            mahalanobis2: d2,
        }
    }

    /// Zero-velocity update (ZUPT): a measured world velocity of zero with isotropic std `std`
    /// (m/s), for a body known to stand still. Through the cross-covariances it also corrects the
    /// position, orientation and biases. Returns whether it was applied.
    pub fn correct_zero_velocity(&mut self, std: f64) -> bool {
        let y = -self.v;
        let Some(dx) = velocity_update(&mut self.cov, &y, std) else {
            return false;
        };
        self.inject(&dx);
        true
    }

    /// Re-seed the pose (relocalisation): pose and its covariance replaced, velocity zeroed with
    /// `velocity_std`, biases and their uncertainty kept, cross-covariances cleared.
    pub fn reset_pose(&mut self, pose: &Isometry3<f64>, cov: &Matrix6<f64>, velocity_std: f64) {
        self.p = pose.translation.vector;
        self.q = pose.rotation;
        self.v = Vector3::zeros();
        let mut new = SMatrix::<f64, 15, 15>::zeros();
        let idx = [IP, IP + 1, IP + 2, ITH, ITH + 1, ITH + 2];
        for i in 0..6 {
            for j in 0..6 {
                new[(idx[i], idx[j])] = cov[(i, j)];
            }
        }
        set_block3(
            &mut new,
            IV,
            IV,
            &(Matrix3::identity() * velocity_std * velocity_std),
        );
        for r in IBA..15 {
            for c in IBA..15 {
                new[(r, c)] = self.cov[(r, c)];
            }
        }
        self.cov = new;
    }

    /// Set the velocity (world, m/s), e.g. when starting on a moving trajectory.
    pub fn set_velocity(&mut self, v: Vector3<f64>) {
        self.v = v;
    }
    /// Hold the position at `p` (world) at rest: position set, velocity zeroed; orientation,
    /// biases and covariance are left as propagated. For a robot lying fallen, whose integrated
    /// accelerations (impacts past the IMU's range) say nothing about where it lies.
    pub fn hold_translation(&mut self, p: &Vector3<f64>) {
        self.p = *p;
        self.v = Vector3::zeros();
    }
    /// `T_world_body`.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.p), self.q)
    }
    /// World-frame velocity (m/s).
    pub fn velocity(&self) -> Vector3<f64> {
        self.v
    }
    /// Accelerometer bias estimate (m/s^2, body).
    pub fn accel_bias(&self) -> Vector3<f64> {
        self.ba
    }
    /// Gyro bias estimate (rad/s, body).
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.bg
    }
    /// 6x6 pose covariance over `[dp world, dtheta body]`.
    pub fn pose_covariance(&self) -> Matrix6<f64> {
        pose_cov_from(&self.cov)
    }
    /// Full 15x15 error-state covariance `[dp, dv, dtheta, db_a, db_g]`.
    pub fn covariance(&self) -> &SMatrix<f64, 15, 15> {
        &self.cov
    }
    /// Time of the state (s), `None` before any input.
    pub fn stamp(&self) -> Option<f64> {
        self.stamp
    }
}

/// The vision-only filter: constant linear velocity (world) and body rates, driven by white
/// accelerations; error state `[dp, dv, dtheta, domega]` (12).
#[derive(Debug, Clone, PartialEq)]
pub struct ConstantVelocityFilter {
    cfg: ConstantVelocityConfig,
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: UnitQuaternion<f64>,
    w: Vector3<f64>,
    cov: SMatrix<f64, 12, 12>,
    stamp: Option<f64>,
}

const IW: usize = 9;

impl ConstantVelocityFilter {
    /// A filter at `pose`, at rest.
    pub fn new(cfg: ConstantVelocityConfig, pose: &Isometry3<f64>) -> Self {
        let mut cov = SMatrix::<f64, 12, 12>::zeros();
        for (i, s) in [
            (IP, cfg.initial_position_std),
            (IV, cfg.initial_velocity_std),
            (ITH, cfg.initial_rotation_std),
            (IW, cfg.initial_rate_std),
        ] {
            set_block3(&mut cov, i, i, &(Matrix3::identity() * s * s));
        }
        Self {
            cfg,
            p: pose.translation.vector,
            v: Vector3::zeros(),
            q: pose.rotation,
            w: Vector3::zeros(),
            cov,
            stamp: None,
        }
    }

    /// Predict to `t` with the constant-velocity model.
    pub fn predict_to(&mut self, t: f64) {
        let Some(t0) = self.stamp else {
            self.stamp = Some(t);
            return;
        };
        let dt = t - t0;
        if dt <= 0.0 {
            return;
        }
        let dq = so3_exp(&(self.w * dt));
        self.p += self.v * dt;
        self.q *= dq;
        self.q.renormalize();
        let i3 = Matrix3::identity();
        let mut f = SMatrix::<f64, 12, 12>::identity();
        set_block3(&mut f, IP, IV, &(i3 * dt));
        set_block3(
            &mut f,
            ITH,
            ITH,
            &dq.to_rotation_matrix().into_inner().transpose(),
        );
        set_block3(&mut f, ITH, IW, &(i3 * dt));
        let sa = self.cfg.accel_noise_density.powi(2);
        let sv = self
            .cfg
            .vertical_accel_noise_density
            .map_or(sa, |d| d.powi(2));
        let sw = self.cfg.angular_accel_noise_density.powi(2);
        let mut qd = SMatrix::<f64, 12, 12>::zeros();
        for (a, b, s) in [
            (IP, IV, Matrix3::from_diagonal(&Vector3::new(sa, sa, sv))),
            (ITH, IW, i3 * sw),
        ] {
            set_block3(&mut qd, a, a, &(s * dt.powi(3) / 3.0));
            set_block3(&mut qd, a, b, &(s * dt.powi(2) / 2.0));
            set_block3(&mut qd, b, a, &(s * dt.powi(2) / 2.0));
            set_block3(&mut qd, b, b, &(s * dt));
        }
        let p = f * self.cov * f.transpose() + qd;
        self.cov = 0.5 * (p + p.transpose());
        self.stamp = Some(t);
    }

    /// Correct with a measured pose; see [`Eskf::correct_pose`].
    pub fn correct_pose(
        &mut self,
        meas: &Isometry3<f64>,
        cov: &Matrix6<f64>,
        gate: Option<f64>,
    ) -> CorrectionOutcome {
        let y = pose_innovation(&self.p, &self.q, meas);
        let (dx, d2) = pose_update(&mut self.cov, &y, cov, gate);
        let Some(dx) = dx else {
            return CorrectionOutcome {
                applied: false,
                mahalanobis2: d2,
                innovation: y,
            };
        };
        self.inject(&dx);
        CorrectionOutcome {
            applied: true,
            mahalanobis2: d2,
            innovation: y,
        }
    }

    /// Inject an error-state correction into the nominal state and reset the covariance.
    fn inject(&mut self, dx: &SVector<f64, 12>) {
        let dth = Vector3::new(dx[ITH], dx[ITH + 1], dx[ITH + 2]);
        self.p += Vector3::new(dx[IP], dx[IP + 1], dx[IP + 2]);
        self.v += Vector3::new(dx[IV], dx[IV + 1], dx[IV + 2]);
        self.q *= so3_exp(&dth);
        self.w += Vector3::new(dx[IW], dx[IW + 1], dx[IW + 2]);
        reset_jacobian(&mut self.cov, &dth);
    }

    /// Zero-velocity update; see [`Eskf::correct_zero_velocity`].
    pub fn correct_zero_velocity(&mut self, std: f64) -> bool {
        let y = -self.v;
        let Some(dx) = velocity_update(&mut self.cov, &y, std) else {
            return false;
        };
        self.inject(&dx);
        true
    }

    /// Hold the position at `p` (world) at rest: position set, linear velocity zeroed.
    pub fn hold_translation(&mut self, p: &Vector3<f64>) {
        self.p = *p;
        self.v = Vector3::zeros();
    }

    /// Re-seed the pose; velocity and rates zeroed (`velocity_std`, initial rate std).
    pub fn reset_pose(&mut self, pose: &Isometry3<f64>, cov: &Matrix6<f64>, velocity_std: f64) {
        self.p = pose.translation.vector;
        self.q = pose.rotation;
        self.v = Vector3::zeros();
        self.w = Vector3::zeros();
        let mut new = SMatrix::<f64, 12, 12>::zeros();
        let idx = [IP, IP + 1, IP + 2, ITH, ITH + 1, ITH + 2];
        for i in 0..6 {
            for j in 0..6 {
                new[(idx[i], idx[j])] = cov[(i, j)];
            }
        }
        set_block3(
            &mut new,
            IV,
            IV,
            &(Matrix3::identity() * velocity_std * velocity_std),
        );
        set_block3(
            &mut new,
            IW,
            IW,
            &(Matrix3::identity() * self.cfg.initial_rate_std.powi(2)),
        );
        self.cov = new;
    }

    /// `T_world_body`.
    pub fn pose(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.p), self.q)
    }
    /// World-frame velocity (m/s).
    pub fn velocity(&self) -> Vector3<f64> {
        self.v
    }
    /// 6x6 pose covariance over `[dp world, dtheta body]`.
    pub fn pose_covariance(&self) -> Matrix6<f64> {
        pose_cov_from(&self.cov)
    }
    /// Time of the state (s).
    pub fn stamp(&self) -> Option<f64> {
        self.stamp
    }
}

/// One of the two filters behind a single API (what [`crate::Localizer`] holds).
// One per localizer, never moved in a hot loop: the size difference is harmless.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum PoseFilter {
    /// IMU-propagated ESKF.
    Inertial(Eskf),
    /// Constant-velocity vision-only filter.
    VisionOnly(ConstantVelocityFilter),
}

impl PoseFilter {
    /// The filter for `mode`.
    pub fn new(
        mode: FusionMode,
        eskf: EskfConfig,
        cv: ConstantVelocityConfig,
        pose: &Isometry3<f64>,
    ) -> Self {
        match mode {
            FusionMode::Inertial => PoseFilter::Inertial(Eskf::new(eskf, pose)),
            FusionMode::VisionOnly => PoseFilter::VisionOnly(ConstantVelocityFilter::new(cv, pose)),
        }
    }
    /// Feed an IMU sample (ignored in vision-only mode).
    pub fn on_imu(&mut self, s: &ImuSample) {
        if let PoseFilter::Inertial(f) = self {
            f.on_imu(s);
        }
    }
    /// Predict to time `t`.
    pub fn predict_to(&mut self, t: f64) {
        match self {
            PoseFilter::Inertial(f) => f.predict_to(t),
            PoseFilter::VisionOnly(f) => f.predict_to(t),
        }
    }
    /// Correct with a measured pose.
    pub fn correct_pose(
        &mut self,
        meas: &Isometry3<f64>,
        cov: &Matrix6<f64>,
        gate: Option<f64>,
    ) -> CorrectionOutcome {
        match self {
            PoseFilter::Inertial(f) => f.correct_pose(meas, cov, gate),
            PoseFilter::VisionOnly(f) => f.correct_pose(meas, cov, gate),
        }
    }
    /// Hold the position at `p` (world), velocity zeroed (a fallen robot; see
    /// [`Eskf::hold_translation`]).
    pub fn hold_translation(&mut self, p: &Vector3<f64>) {
        match self {
            PoseFilter::Inertial(f) => f.hold_translation(p),
            PoseFilter::VisionOnly(f) => f.hold_translation(p),
        }
    }
    /// Zero-velocity update with isotropic std `std` (m/s), for a body known to stand still.
    pub fn correct_zero_velocity(&mut self, std: f64) -> bool {
        match self {
            PoseFilter::Inertial(f) => f.correct_zero_velocity(std),
            PoseFilter::VisionOnly(f) => f.correct_zero_velocity(std),
        }
    }
    /// Re-seed the pose after a relocalisation.
    pub fn reset_pose(&mut self, pose: &Isometry3<f64>, cov: &Matrix6<f64>, velocity_std: f64) {
        match self {
            PoseFilter::Inertial(f) => f.reset_pose(pose, cov, velocity_std),
            PoseFilter::VisionOnly(f) => f.reset_pose(pose, cov, velocity_std),
        }
    }
    /// `T_world_body`.
    pub fn pose(&self) -> Isometry3<f64> {
        match self {
            PoseFilter::Inertial(f) => f.pose(),
            PoseFilter::VisionOnly(f) => f.pose(),
        }
    }
    /// World-frame velocity.
    pub fn velocity(&self) -> Vector3<f64> {
        match self {
            PoseFilter::Inertial(f) => f.velocity(),
            PoseFilter::VisionOnly(f) => f.velocity(),
        }
    }
    /// 6x6 pose covariance over `[dp world, dtheta body]`.
    pub fn pose_covariance(&self) -> Matrix6<f64> {
        match self {
            PoseFilter::Inertial(f) => f.pose_covariance(),
            PoseFilter::VisionOnly(f) => f.pose_covariance(),
        }
    }
    /// Time of the state.
    pub fn stamp(&self) -> Option<f64> {
        match self {
            PoseFilter::Inertial(f) => f.stamp(),
            PoseFilter::VisionOnly(f) => f.stamp(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_alignment_recovers_roll_and_pitch() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let f = q.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let est = gravity_aligned_rotation(&f, 0.7).expect("non-zero");
        assert!(est.angle_to(&q) < 1e-9, "{}", est.angle_to(&q));
        assert!(gravity_aligned_rotation(&Vector3::zeros(), 0.0).is_none());
    }

    #[test]
    fn zero_velocity_update_pulls_the_velocity_to_zero() {
        let pose = Isometry3::identity();
        let mut f = Eskf::new(EskfConfig::default(), &pose);
        f.set_velocity(Vector3::new(0.5, -0.3, 0.0));
        assert!(f.correct_zero_velocity(0.05));
        let sv = f.covariance()[(IV, IV)].sqrt();
        // Prior std 0.2, measurement std 0.05: the velocity keeps about 6 % of its error.
        assert!(f.velocity().norm() < 0.05, "{:?}", f.velocity());
        assert!(sv < 0.05 && sv > 0.04, "{sv}");
        let mut cv = ConstantVelocityFilter::new(ConstantVelocityConfig::default(), &pose);
        cv.v = Vector3::new(0.5, 0.0, 0.0);
        assert!(cv.correct_zero_velocity(0.05));
        assert!(cv.velocity().norm() < 0.05, "{:?}", cv.velocity());
    }

    #[test]
    fn body_velocity_update_corrects_velocity_not_heading() {
        // The body drives forward at 1 m/s; the filter believes it faces 0.2 rad left (yaw std
        // 0.3 rad) with a velocity of zero (std 0.2 m/s at start).
        let believed = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2),
        );
        let cfg = EskfConfig {
            initial_rotation_std: 0.3,
            ..EskfConfig::default()
        };
        let mut f = Eskf::new(cfg, &believed);
        let z = Vector3::new(1.0, 0.0, 0.0);
        let std = Vector3::new(0.02, 0.02, 0.02);
        let out = f.correct_body_velocity(&z, &std, None);
        assert!(out.applied && out.mahalanobis2 > 10.0, "{out:?}");
        // Measured in the body frame: the world velocity follows the believed heading.
        let body_v = f.q.inverse() * f.velocity();
        assert!((body_v - z).norm() < 0.05, "{body_v:?}");
        // Now the world velocity is known (1 m/s along x, tight) and disagrees with the believed
        // heading: the heading is left alone (the orientation rows of the gain are zero).
        f.v = Vector3::new(1.0, 0.0, 0.0);
        for i in 0..3 {
            f.cov[(IV + i, IV + i)] = 1e-6;
        }
        let q0 = f.q;
        let out = f.correct_body_velocity(&z, &std, Some(100.0));
        assert!(out.applied, "{out:?}");
        assert!(
            f.q.angle_to(&q0) < 1e-12,
            "heading turned by {}",
            f.q.angle_to(&q0)
        );
        // The covariance stays symmetric positive definite.
        assert!(f.cov.cholesky().is_some());
        // A gate refuses a wildly inconsistent one.
        let out = f.correct_body_velocity(&Vector3::new(-3.0, 0.0, 0.0), &std, Some(16.3));
        assert!(!out.applied && out.mahalanobis2 > 16.3, "{out:?}");
    }
}
