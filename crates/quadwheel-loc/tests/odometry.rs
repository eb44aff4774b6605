//! Odometry (the body's velocity from its joints) fused into the localizer: while the camera is
//! blind, the IMU alone integrates its accelerometer bias into a drift; with odometry the velocity
//! stays measured and the position error grows only with the odometry's own scale error.

use nalgebra::Vector3;
use quadwheel_loc::eval::{compare, replay, replay_with_odometry, Scenario, SyntheticOdometry};
use quadwheel_loc::synthetic::{BoxWorld, ImuNoise};
use quadwheel_loc::{FusionMode, Localizer, LocalizerConfig};
use quadwheel_map::OdometrySample;

/// Filter noise densities matched to a simulated IMU's per-sample noise at 200 Hz.
fn config(mode: FusionMode, imu: &ImuNoise) -> LocalizerConfig {
    quadwheel_loc::eval::config_for_imu(mode, imu, 200.0)
}

/// 5 s blind (camera covered, 2-7 s) on the shaking circle at 0.5 m/s, an accelerometer bias of
/// 0.15 m/s^2 the filter has had 2 s of frames to start estimating. Odometry at 50 Hz with 2 % scale
/// error and 3 cm/s noise. Measured: worst error while blind 4.0 cm with odometry, 35.5 cm without.
#[test]
fn odometry_holds_the_estimate_through_a_blind_stretch() {
    let world = BoxWorld::test_room();
    let mut sc = Scenario {
        blind: Some((2.0, 7.0)),
        odometry: Some(SyntheticOdometry::default()),
        ..Scenario::shaking_circle(9.0, 5)
    };
    sc.imu_noise.accel_bias = Vector3::new(0.15, -0.1, 0.03);
    let log = sc.record(&world);
    assert_eq!(log.odometry.len(), 450);
    let cfg = config(FusionMode::Inertial, &sc.imu_noise);
    let without = replay(&log, cfg, sc.truth(0.0), &world).expect("config");
    let with = replay_with_odometry(&log, cfg, sc.truth(0.0), &world).expect("config");
    // Frames 50..175 are t = 2.04-7.0 s: the blind stretch and the first frame after it.
    let worst =
        |r: &quadwheel_loc::eval::Replay| r.errors[50..175].iter().fold(0.0f64, |a, &b| a.max(b));
    let (w, wo) = (worst(&with), worst(&without));
    let s = with.localizer.stats();
    eprintln!(
        "worst error while blind: with odometry {:.1} cm, without {:.1} cm; after: {:.2} / {:.2} cm RMSE; {s:?}",
        w * 100.0,
        wo * 100.0,
        with.rmse(190) * 100.0,
        without.rmse(190) * 100.0
    );
    assert!(w < 0.08, "with odometry {w} m off while blind");
    assert!(wo > 3.0 * w, "without {wo} m, with {w} m");
    assert!(s.odometry_applied > 300 && s.odometry_refused < 10, "{s:?}");
    assert!(
        with.rmse(190) < 0.02,
        "after the blind stretch {} m",
        with.rmse(190)
    );
}

/// `compare` adds the fused mode with odometry when the logs hold it; vision-only ignores odometry
/// (it needs the gyro's orientation), so its row is the same with or without.
#[test]
fn compare_reports_the_fused_mode_with_odometry() {
    let world = BoxWorld::test_room();
    let sc = Scenario {
        blind: Some((3.0, 4.5)),
        odometry: Some(SyntheticOdometry::default()),
        ..Scenario::shaking_circle(6.0, 6)
    };
    let log = sc.record(&world);
    let cfg = config(FusionMode::Inertial, &sc.imu_noise);
    let vision = LocalizerConfig {
        mode: FusionMode::VisionOnly,
        ..cfg
    };
    let a = replay(&log, vision, sc.truth(0.0), &world).expect("config");
    let b = replay_with_odometry(&log, vision, sc.truth(0.0), &world).expect("config");
    assert_eq!(a.errors, b.errors, "vision-only ignores odometry");
    assert_eq!(b.localizer.stats().odometry_applied, 0);
    let c = compare(&[(log, sc.truth(0.0))], &cfg, &world, 25).expect("config");
    let o = c.odometry.expect("odometry row");
    eprintln!("{c:?}");
    assert_eq!(o.applied + o.refused, 300, "{o:?}");
    assert!(o.rmse_fused_m < c.rmse_fused_m, "{c:?}");
}

/// A wheel spinning on ice: a sample far from what the filter knows is refused by the gate, and a
/// malformed one (std not > 0, non-finite) is refused without touching the state.
#[test]
fn slipping_and_malformed_odometry_is_refused() {
    let pose = nalgebra::Isometry3::translation(4.0, 0.0, 0.3);
    let mut loc = Localizer::new(LocalizerConfig::default(), pose).expect("config");
    let still = |t: f64| quadwheel_map::ImuSample {
        stamp: t,
        gyro: [0.0; 3],
        accel: [0.0, 0.0, 9.81],
    };
    for k in 0..=100 {
        loc.on_imu(&still(k as f64 * 0.005));
        if k % 4 == 0 {
            let applied = loc.on_odometry(&OdometrySample {
                stamp: k as f64 * 0.005,
                velocity: [0.0; 3],
                std: [0.02; 3],
            });
            assert!(applied, "a consistent sample at {k}");
        }
    }
    let before = loc.pose();
    let slip = OdometrySample {
        stamp: 0.5,
        velocity: [3.0, 0.0, 0.0],
        std: [0.02; 3],
    };
    assert!(!loc.on_odometry(&slip), "3 m/s on a still robot");
    for bad in [
        OdometrySample {
            std: [0.0; 3],
            ..slip
        },
        OdometrySample {
            velocity: [f64::NAN, 0.0, 0.0],
            ..slip
        },
    ] {
        assert!(!loc.on_odometry(&bad));
    }
    assert_eq!(loc.pose(), before);
    assert_eq!(loc.stats().odometry_refused, 3);
    assert!(loc.velocity().norm() < 0.01);
}
