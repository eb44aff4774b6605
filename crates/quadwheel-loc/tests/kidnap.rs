//! The kidnapped robot: carried 6 m down a 14 m hall (translated, unseen by the IMU) while tracking.
//! The local relocalisation search (within `max_radius` = 2.5 m of where it was lost) cannot
//! find it; with the global search (`relocalization.global_after`) the seeds spread over the
//! map's extent do, and the estimate comes back to the truth.

use nalgebra::{Isometry3, Vector3};
use quadwheel_loc::eval::Scenario;
use quadwheel_loc::synthetic::{BoxWorld, ImuNoise, OrientedBox, ShakingCircle};
use quadwheel_loc::{FusionMode, LocalizationEvent, Localizer, LocalizerConfig};

const KIDNAP_AT: f64 = 2.0;

/// A 14 x 6 m hall (x 0..14, y -3..3) with eight asymmetric obstacles, none within 2.3 m of the
/// two circles' centres (3.5, 0) and (9.5, 0).
fn hall() -> BoxWorld {
    let (h, t) = (1.2, 0.1);
    let boxes = vec![
        OrientedBox::new([7.0, -3.0, h / 2.0], [14.0 + t, t, h], 0.0),
        OrientedBox::new([7.0, 3.0, h / 2.0], [14.0 + t, t, h], 0.0),
        OrientedBox::new([0.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
        OrientedBox::new([14.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
        OrientedBox::new([1.5, 1.8, 0.4], [0.6, 0.6, 0.8], 0.785),
        OrientedBox::new([5.8, -1.8, 0.25], [0.8, 0.4, 0.5], 0.3),
        OrientedBox::new([7.0, 1.9, 0.5], [0.5, 1.0, 1.0], -0.4),
        OrientedBox::new([11.8, -1.6, 0.2], [0.6, 0.6, 0.4], 0.0),
        OrientedBox::new([12.2, 1.7, 0.45], [0.4, 0.8, 0.9], 0.6),
        OrientedBox::new([9.0, 2.3, 0.3], [0.3, 0.3, 0.6], 0.2),
        OrientedBox::new([1.2, -2.0, 0.15], [0.5, 0.5, 0.3], 0.0),
        OrientedBox::new([8.3, -2.4, 0.25], [0.7, 0.3, 0.5], -0.2),
    ];
    BoxWorld {
        floor: true,
        boxes,
        known_bounds: Some((Vector3::new(-0.5, -3.5, -0.5), Vector3::new(14.5, 3.5, 2.0))),
    }
}

/// (first relocalisation time, final translation error m) of an inertial localizer with
/// `global_after` through the kidnap.
fn kidnapped(global_after: usize) -> (Option<f64>, f64) {
    let world = hall();
    let sc = Scenario {
        traj: ShakingCircle::smooth(Vector3::new(3.5, 0.0, 0.3), 1.0, 0.4),
        imu_noise: ImuNoise {
            accel_sigma: 0.02,
            gyro_sigma: 0.002,
            ..ImuNoise::perfect()
        },
        kidnap: Some((KIDNAP_AT, Isometry3::translation(6.0, 0.0, 0.0))),
        ..Scenario::shaking_circle(7.0, 11)
    };
    let log = sc.record(&world);
    let base = LocalizerConfig::default();
    let cfg = LocalizerConfig {
        mode: FusionMode::Inertial,
        eskf: quadwheel_loc::EskfConfig {
            accel_noise_density: sc.imu_noise.accel_sigma / 200f64.sqrt(),
            gyro_noise_density: sc.imu_noise.gyro_sigma / 200f64.sqrt(),
            ..base.eskf
        },
        relocalization: quadwheel_loc::RelocalizationConfig {
            global_after,
            ..base.relocalization
        },
        ..base
    };
    let mut loc = Localizer::new(cfg, sc.truth(0.0)).expect("config");
    let (mut k, mut relocalized, mut last_err) = (0, None, f64::NAN);
    for (frame, truth) in log.frames.iter().zip(&log.truth) {
        while k < log.imu.len() && log.imu[k].stamp <= frame.stamp + 1e-9 {
            loc.on_imu(&log.imu[k]);
            k += 1;
        }
        let u = loc.on_depth(frame, &world);
        if u.event == Some(LocalizationEvent::Relocalized) && relocalized.is_none() {
            relocalized = Some(frame.stamp);
        }
        last_err = (u.pose.translation.vector - truth.translation.vector).norm();
    }
    (relocalized, last_err)
}

#[test]
fn a_global_search_finds_a_robot_carried_beyond_the_local_search() {
    let (at, err) = kidnapped(10);
    eprintln!("global search: relocalised at {at:?} s, final error {err:.3} m");
    let at = at.expect("relocalised");
    assert!(
        at > KIDNAP_AT && at < KIDNAP_AT + 3.0,
        "relocalised at {at} s"
    );
    assert!(err < 0.1, "final error {err} m");
    // Without it the search stays within 2.5 m of where the robot was lost, 6 m off.
    let (at_off, err_off) = kidnapped(0);
    eprintln!("local search only: relocalised at {at_off:?} s, final error {err_off:.3} m");
    assert!(err_off > 1.0, "local search only: final error {err_off} m");
}
