//! Small Lie-group helpers on `nalgebra` types: SO(3)/SE(3) exponential maps and skew matrices.
//!
//! Perturbation convention (used throughout the crate): poses are `T_world_body`, increments are applied
//! on the right, `T <- T * Exp(delta)` with `delta = (rho, phi)` (translation first, then rotation), both
//! expressed in the body frame.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// The skew-symmetric matrix `[v]x` such that `[v]x w = v x w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// SO(3) exponential map (rotation vector to unit quaternion).
pub fn so3_exp(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// SO(3) logarithm (unit quaternion to rotation vector, angle in [0, pi]).
pub fn so3_log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// SE(3) exponential map of `xi = (rho, phi)` (translation part first).
pub fn se3_exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let theta2 = phi.norm_squared();
    let k = skew(&phi);
    let v = if theta2 < 1e-12 {
        Matrix3::identity() + 0.5 * k + (1.0 / 6.0) * k * k
    } else {
        let theta = theta2.sqrt();
        Matrix3::identity()
            + ((1.0 - theta.cos()) / theta2) * k
            + ((theta - theta.sin()) / (theta2 * theta)) * k * k
    };
    Isometry3::from_parts(Translation3::from(v * rho), so3_exp(&phi))
}

/// Right-perturbation of a pose: `T * Exp(xi)`.
pub fn boxplus(t: &Isometry3<f64>, xi: &Vector6<f64>) -> Isometry3<f64> {
    t * se3_exp(xi)
}

/// Yaw (rotation about world z, radians) of a rotation, ZYX convention.
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    q.euler_angles().2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip() {
        let phi = Vector3::new(0.3, -0.2, 0.5);
        let back = so3_log(&so3_exp(&phi));
        assert!((back - phi).norm() < 1e-12);
        let xi = Vector6::new(0.1, 0.2, -0.3, 0.0, 0.0, 0.0);
        let t = se3_exp(&xi);
        assert!((t.translation.vector - Vector3::new(0.1, 0.2, -0.3)).norm() < 1e-12);
    }

    #[test]
    fn se3_exp_small_angle_matches_first_order() {
        let xi = Vector6::new(0.01, -0.02, 0.03, 1e-4, -2e-4, 3e-4);
        let t = se3_exp(&xi);
        let err = (t.translation.vector - Vector3::new(0.01, -0.02, 0.03)).norm();
        assert!(err < 1e-5, "translation error {err}");
        assert!((t.rotation.scaled_axis() - Vector3::new(1e-4, -2e-4, 3e-4)).norm() < 1e-12);
    }
}
