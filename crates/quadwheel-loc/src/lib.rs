//! quadwheel-loc: cuVSLAM's role in "localization only mode". Localization of the robot in a
//! PRIOR map from depth frames and the IMU, pure Rust, no MuJoCo:
//!
//! - [`registration`]: scan-to-map alignment of a depth frame's back-projected points against a
//!   [`SignedDistanceField`](quadwheel_map::SignedDistanceField) (residual = distance at the
//!   transformed point, Jacobian from the field's gradient), robust Levenberg-Marquardt on right
//!   se(3) increments of `T_world_body`, and a [`Fitness`] report whose `trusted` flag refuses empty,
//!   degenerate or misaligned frames; optionally degeneracy-aware (directions the frame does not
//!   constrain are left at the prediction and carry no information to the filter).
//! - [`eskf`]: an error-state Kalman filter propagated with the IMU (biases estimated, gravity
//!   aligned) and a vision-only constant-velocity filter, both corrected with registered poses
//!   ([`FusionMode`] selects; same API through [`PoseFilter`]).
//! - [`localizer`]: the [`Localizer`] (registration from the filter's prediction, innovation
//!   gating, loss detection, widening relocalisation search around the gyro's heading confirmed
//!   over frames, late frames applied at their own time).
//! - [`synthetic`], [`eval`], [`mod@bench`]: an analytic box world (exact SDF + depth ray-caster),
//!   IMU/depth noise, a shaking circular trajectory with its exact IMU, record/replay, timing.
//!
//! Frames (REP-103): world `z` up, body `x` forward / `y` left / `z` up, camera optical frame `z`
//! forward / `x` right / `y` down. Poses are `T_world_body` ([`nalgebra::Isometry3<f64>`]); pose
//! covariances are 6x6 over `[dp (world, m), dtheta (body, rad)]`, `T = (p + dp, R Exp(dtheta))`.
//!
//! ```
//! use nalgebra::{Isometry3, Vector3};
//! use quadwheel_loc::synthetic::{render_depth, BoxWorld};
//! use quadwheel_loc::{LocalizationStatus, Localizer, LocalizerConfig};
//! use quadwheel_map::{CameraIntrinsics, ImuSample};
//!
//! let map = BoxWorld::test_room(); // any SignedDistanceField, e.g. quadwheel_map's VoxelMap
//! let start = Isometry3::translation(4.0, 0.0, 0.3);
//! let mut loc = Localizer::new(LocalizerConfig::default(), start)?;
//! let intr = CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians());
//! let body_cam = loc.config().camera.body_cam();
//! for k in 0..=8 {
//!     // 200 Hz IMU at rest: specific force +9.81 on z.
//!     loc.on_imu(&ImuSample { stamp: k as f64 * 0.005, gyro: [0.0; 3], accel: [0.0, 0.0, 9.81] });
//! }
//! let frame = render_depth(&map, &intr, &(start * body_cam), 6.0, 0.04);
//! let update = loc.on_depth(&frame, &map);
//! assert_eq!(update.status, LocalizationStatus::Tracking);
//! assert!((update.pose.translation.vector - Vector3::new(4.0, 0.0, 0.3)).norm() < 0.01);
//! # Ok::<(), quadwheel_loc::LocError>(())
//! ```

pub mod bench;
pub mod eskf;
pub mod eval;
pub mod localizer;
pub mod registration;
pub mod se3;
pub mod synthetic;

pub use bench::{registration_bench, RegistrationBench};
pub use eskf::{
    gravity_aligned_rotation, ConstantVelocityConfig, ConstantVelocityFilter, CorrectionOutcome,
    Eskf, EskfConfig, FusionMode, PoseFilter, VelocityOutcome,
};
pub use localizer::{
    LocalizationEvent, LocalizationStatus, LocalizationUpdate, Localizer, LocalizerConfig,
    LocalizerStats, RelocalizationConfig,
};
pub use registration::{
    extract_points, register, register_points, Fitness, FitnessVerdict, RegistrationConfig,
    RegistrationResult, RobustLoss,
};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Errors of this crate (configuration validation; the runtime paths report through statuses).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LocError {
    /// A configuration field is out of its valid range.
    #[error("invalid localization config: {field} = {value} ({reason})")]
    InvalidConfig {
        /// Field name (dotted path).
        field: &'static str,
        /// Offending value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
    /// The initial pose is not finite.
    #[error("initial pose is not finite")]
    NonFinitePose,
}

/// The rotation from the camera optical frame (z forward, x right, y down) to a body-aligned frame
/// (x forward, y left, z up): columns are the optical axes in the body frame.
pub fn optical_to_body() -> UnitQuaternion<f64> {
    let m = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Where the depth camera sits on the body: translation (body frame, m) and the camera's
/// roll/pitch/yaw relative to the body axes (rad, ZYX; positive pitch looks down), on top of the
/// fixed optical-to-body axis swap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraMount {
    /// Camera origin in the body frame (m).
    pub translation: [f64; 3],
    /// Roll, pitch, yaw of the camera relative to the body (rad).
    pub rpy: [f64; 3],
}

impl Default for CameraMount {
    /// A forward camera 0.3 m ahead and 0.1 m above the base origin, pitched 15 deg down.
    fn default() -> Self {
        Self {
            translation: [0.3, 0.0, 0.1],
            rpy: [0.0, 15f64.to_radians(), 0.0],
        }
    }
}

impl CameraMount {
    /// The extrinsic `T_body_cam` (camera optical frame to body).
    pub fn body_cam(&self) -> Isometry3<f64> {
        let r = UnitQuaternion::from_euler_angles(self.rpy[0], self.rpy[1], self.rpy[2]);
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            r * optical_to_body(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optical_axes_map_to_body_axes() {
        let q = optical_to_body();
        assert!(
            (q * Vector3::z() - Vector3::x()).norm() < 1e-12,
            "optical z is body x"
        );
        assert!(
            (q * Vector3::x() + Vector3::y()).norm() < 1e-12,
            "optical x is body -y"
        );
        assert!(
            (q * Vector3::y() + Vector3::z()).norm() < 1e-12,
            "optical y is body -z"
        );
        let down = CameraMount {
            translation: [0.0; 3],
            rpy: [0.0, 0.3, 0.0],
        }
        .body_cam();
        let fwd = down.rotation * Vector3::z();
        assert!(
            fwd.z < -0.29 && fwd.x > 0.9,
            "positive pitch looks down: {fwd:?}"
        );
    }
}
