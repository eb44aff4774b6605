//! The ESKF alone: IMU dead reckoning with a perfect IMU.

use nalgebra::Vector3;
use quadwheel_loc::synthetic::ShakingCircle;
use quadwheel_loc::{Eskf, EskfConfig};

#[test]
fn perfect_imu_tracks_a_shaking_circle_without_vision() {
    let traj = ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.6).with_legged_shake();
    let s0 = traj.state(0.0);
    let mut f = Eskf::new(EskfConfig::default(), &s0.pose);
    f.set_velocity(s0.velocity);
    let rate = 200.0;
    let mut worst_p: f64 = 0.0;
    let mut worst_r: f64 = 0.0;
    for k in 0..=(4.0 * rate) as usize {
        let t = k as f64 / rate;
        f.on_imu(&traj.imu(t));
        let truth = traj.state(t).pose;
        worst_p = worst_p.max((f.pose().translation.vector - truth.translation.vector).norm());
        worst_r = worst_r.max(f.pose().rotation.angle_to(&truth.rotation));
    }
    eprintln!(
        "4 s dead reckoning at {rate} Hz: worst position error {:.2} mm, rotation {:.4} deg",
        worst_p * 1e3,
        worst_r.to_degrees()
    );
    assert!(worst_p < 0.02, "position error {worst_p}");
    assert!(worst_r < 0.1f64.to_radians(), "rotation error {worst_r}");
}

/// The constant-velocity filter's vertical acceleration density: with it ten times smaller than
/// the horizontal one, the height's uncertainty after a second without frames is about ten times
/// smaller too (initial velocity std 0: the process noise is the only growth).
#[test]
fn vertical_acceleration_density_shrinks_the_height_uncertainty() {
    use quadwheel_loc::{ConstantVelocityConfig, ConstantVelocityFilter};
    let pose = nalgebra::Isometry3::translation(1.0, 2.0, 0.3);
    let base = ConstantVelocityConfig {
        initial_velocity_std: 0.0,
        ..Default::default()
    };
    let grow = |cfg: ConstantVelocityConfig| {
        let mut f = ConstantVelocityFilter::new(cfg, &pose);
        f.predict_to(0.0);
        f.predict_to(1.0);
        let c = f.pose_covariance();
        (c[(0, 0)].sqrt(), c[(2, 2)].sqrt())
    };
    let (x_iso, z_iso) = grow(base);
    let (x, z) = grow(ConstantVelocityConfig {
        vertical_accel_noise_density: Some(base.accel_noise_density / 10.0),
        ..base
    });
    eprintln!("isotropic x {x_iso:.4} z {z_iso:.4}; vertical /10: x {x:.4} z {z:.4}");
    assert!((x - x_iso).abs() < 1e-12 && (z_iso - x_iso).abs() < 1e-12);
    // Position std = sqrt(p0^2 + q t^3 / 3): the process share shrinks tenfold.
    let p0 = base.initial_position_std;
    let share = |s: f64| (s * s - p0 * p0).sqrt();
    assert!((share(z) / share(x) - 0.1).abs() < 1e-6, "{z} vs {x}");
}
