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
