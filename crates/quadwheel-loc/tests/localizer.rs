//! The localizer end to end on recorded synthetic sensor data in the box world.

mod common;

use common::{replay, rmse, Recording};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use quadwheel_loc::synthetic::{BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use quadwheel_loc::{
    CameraMount, FusionMode, LocalizationEvent, LocalizationStatus, Localizer, LocalizerConfig,
    PoseFilter,
};
use quadwheel_map::{CameraIntrinsics, DepthImage, ImuSample};

fn intr() -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians())
}

fn noisy_imu() -> ImuNoise {
    // Per-sample noise at 200 Hz (a MEMS IMU on a vibrating legged body) and small biases.
    ImuNoise {
        accel_sigma: 0.08,
        gyro_sigma: 0.004,
        accel_bias: Vector3::new(0.05, -0.04, 0.03),
        gyro_bias: Vector3::new(0.003, -0.002, 0.004),
    }
}

fn noisy_depth() -> DepthNoise {
    DepthNoise {
        per_pixel_sigma_at_1m: 0.003,
        frame_scale_sigma: 0.004,
        dropout: 0.02,
    }
}

fn config(mode: FusionMode) -> LocalizerConfig {
    let mut cfg = LocalizerConfig {
        mode,
        ..Default::default()
    };
    // Match the filter's IMU noise densities to the simulated sensor (sigma / sqrt(rate)).
    cfg.eskf.accel_noise_density = 0.08 / 200f64.sqrt();
    cfg.eskf.gyro_noise_density = 0.004 / 200f64.sqrt();
    cfg
}

#[test]
fn fused_beats_vision_only_on_a_shaking_trajectory() {
    let world = BoxWorld::test_room();
    let rec = Recording {
        traj: ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.5).with_legged_shake(),
        duration: 6.0,
        imu_hz: 200.0,
        cam_hz: 25.0,
        intr: intr(),
        mount: CameraMount::default(),
        imu_noise: noisy_imu(),
        depth_noise: Some(noisy_depth()),
        seed: 11,
        kidnap: None,
        world: &world,
    };
    let log = rec.record();
    let init = rec.truth(0.0);
    let fused = replay(&log, config(FusionMode::Inertial), init, &world);
    let vision = replay(&log, config(FusionMode::VisionOnly), init, &world);
    let skip = 25; // first second: velocity converging from rest
    let (rf, rv) = (rmse(&fused.errors[skip..]), rmse(&vision.errors[skip..]));
    eprintln!(
        "RMSE fused {:.2} mm, vision-only {:.2} mm, improvement {:.1} %; stats fused {:?} vision {:?}",
        rf * 1e3,
        rv * 1e3,
        100.0 * (1.0 - rf / rv),
        fused.localizer.stats(),
        vision.localizer.stats()
    );
    assert!(rf < rv, "fused {rf} vs vision {rv}");
}

#[test]
fn biases_are_estimated_with_vision_corrections() {
    let world = BoxWorld::test_room();
    let imu_noise = ImuNoise {
        accel_sigma: 0.02,
        gyro_sigma: 0.002,
        accel_bias: Vector3::new(0.15, -0.12, 0.2),
        gyro_bias: Vector3::new(0.01, -0.015, 0.02),
    };
    let rec = Recording {
        traj: ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.5).with_legged_shake(),
        duration: 8.0,
        imu_hz: 200.0,
        cam_hz: 25.0,
        intr: intr(),
        mount: CameraMount::default(),
        imu_noise,
        depth_noise: Some(DepthNoise {
            per_pixel_sigma_at_1m: 0.002,
            frame_scale_sigma: 0.0,
            dropout: 0.0,
        }),
        seed: 5,
        kidnap: None,
        world: &world,
    };
    let log = rec.record();
    let mut cfg = config(FusionMode::Inertial);
    cfg.eskf.accel_noise_density = 0.02 / 200f64.sqrt();
    cfg.eskf.gyro_noise_density = 0.002 / 200f64.sqrt();
    let run = replay(&log, cfg, rec.truth(0.0), &world);
    let PoseFilter::Inertial(f) = run.localizer.filter() else {
        panic!("inertial")
    };
    let (ea, eg) = (
        (f.accel_bias() - imu_noise.accel_bias).norm(),
        (f.gyro_bias() - imu_noise.gyro_bias).norm(),
    );
    eprintln!(
        "bias estimates: accel {:?} (err {:.4}), gyro {:?} (err {:.5}); rmse {:.2} mm; {:?}",
        f.accel_bias().as_slice(),
        ea,
        f.gyro_bias().as_slice(),
        eg,
        rmse(&run.errors[50..]) * 1e3,
        run.localizer.stats()
    );
    assert!(ea < 0.05, "accel bias error {ea}");
    assert!(eg < 0.002, "gyro bias error {eg}");
}

#[test]
fn empty_frame_is_untrusted_and_does_not_move_the_pose() {
    let world = BoxWorld::test_room();
    let start = Isometry3::from_parts(
        Vector3::new(4.0, 0.0, 0.3).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
    );
    for mode in [FusionMode::Inertial, FusionMode::VisionOnly] {
        let mut loc = Localizer::new(config(mode), start).expect("config");
        let rest = ShakingCircle::smooth(start.translation.vector, 0.0, 0.0);
        let body_cam = loc.config().camera.body_cam();
        let mut k = 0;
        for j in 1..=10 {
            let t = j as f64 * 0.04;
            while (k as f64) * 0.005 <= t + 1e-9 {
                let mut s: ImuSample = rest.imu(k as f64 * 0.005);
                // The spot-turn trajectory has yaw 90 deg at phase 0: use the start pose's frame.
                let f = start.rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
                s.accel = f.into();
                loc.on_imu(&s);
                k += 1;
            }
            let img = quadwheel_loc::synthetic::render_depth(
                &world,
                &intr(),
                &(start * body_cam),
                6.0,
                t,
            );
            let u = loc.on_depth(&img, &world);
            assert_eq!(
                u.status,
                LocalizationStatus::Tracking,
                "{mode:?} frame {j}: {:?}",
                u.fitness
            );
        }
        let before = loc.pose();
        let empty = DepthImage {
            intrinsics: intr(),
            depth: vec![0.0; 160 * 120],
            stamp: 0.44,
        };
        let u = loc.on_depth(&empty, &world);
        let moved = (u.pose.translation.vector - before.translation.vector).norm();
        let turned = u.pose.rotation.angle_to(&before.rotation);
        eprintln!(
            "{mode:?}: empty frame moved {moved:.2e} m, {turned:.2e} rad, status {:?}",
            u.status
        );
        assert!(!u.fitness.trusted && !u.corrected);
        assert_eq!(u.status, LocalizationStatus::Coasting);
        assert!(u.event.is_none());
        assert!(
            moved < 1e-3 && turned < 1e-3,
            "{mode:?}: moved {moved} m, {turned} rad"
        );
    }
}

#[test]
fn kidnapped_robot_is_lost_then_relocalized() {
    let world = BoxWorld::test_room();
    let traj = ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.4);
    // At t = 2 s the robot is carried 0.4 m and turned 20 deg (about its own position) unseen by the IMU.
    let p2 = traj.state(2.0).pose.translation.vector;
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 20f64.to_radians());
    let offset = Isometry3::from_parts((p2 - rot * p2 + Vector3::new(0.3, -0.25, 0.0)).into(), rot);
    let rec = Recording {
        traj,
        duration: 5.0,
        imu_hz: 200.0,
        cam_hz: 25.0,
        intr: intr(),
        mount: CameraMount::default(),
        imu_noise: ImuNoise {
            accel_sigma: 0.02,
            gyro_sigma: 0.002,
            ..ImuNoise::perfect()
        },
        depth_noise: Some(DepthNoise {
            per_pixel_sigma_at_1m: 0.002,
            frame_scale_sigma: 0.0,
            dropout: 0.01,
        }),
        seed: 3,
        kidnap: Some((2.0, offset)),
        world: &world,
    };
    let log = rec.record();
    let run = replay(&log, config(FusionMode::Inertial), rec.truth(0.0), &world);
    let s = run.localizer.stats();
    let lost_at = run
        .updates
        .iter()
        .position(|u| u.event == Some(LocalizationEvent::Lost));
    let reloc_at = run
        .updates
        .iter()
        .position(|u| u.event == Some(LocalizationEvent::Relocalized));
    let final_err = *run.errors.last().expect("frames");
    eprintln!(
        "stats {s:?}; lost at frame {lost_at:?}, relocalized at {reloc_at:?}; final error {:.1} mm",
        final_err * 1e3
    );
    assert!(s.losses >= 1 && s.relocalizations >= 1, "{s:?}");
    // Frame index 49 is t = 2.0 s, the first one after the kidnap.
    assert!(
        lost_at.is_some_and(|l| l >= 49),
        "lost only after the kidnap: {lost_at:?}"
    );
    assert!(reloc_at > lost_at);
    assert_eq!(run.localizer.status(), LocalizationStatus::Tracking);
    assert!(final_err < 0.03, "final error {final_err}");
    // Before the kidnap, tracking was fine.
    let before = run.errors[10..49].iter().fold(0.0f64, |a, &b| a.max(b));
    assert!(before < 0.02, "worst error before the kidnap {before}");
}
