//! The localizer end to end on recorded synthetic sensor data in the box world.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use quadwheel_loc::eval::{compare, replay, Scenario};
use quadwheel_loc::synthetic::{render_depth, BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use quadwheel_loc::{
    FusionMode, LocError, LocalizationEvent, LocalizationStatus, Localizer, LocalizerConfig,
    PoseFilter,
};
use quadwheel_map::{CameraIntrinsics, DepthImage};

fn intr() -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians())
}

/// Filter noise densities matched to a simulated IMU's per-sample noise at 200 Hz.
fn config(mode: FusionMode, imu: &ImuNoise) -> LocalizerConfig {
    quadwheel_loc::eval::config_for_imu(mode, imu, 200.0)
}

#[test]
fn fused_beats_vision_only_on_a_shaking_trajectory() {
    let world = BoxWorld::test_room();
    let sc = Scenario::shaking_circle(6.0, 11);
    let trials = vec![(sc.record(&world), sc.truth(0.0))];
    // The first second is left out: velocity converging from rest.
    let c = compare(
        &trials,
        &config(FusionMode::Inertial, &sc.imu_noise),
        &world,
        25,
    )
    .expect("config");
    eprintln!(
        "RMSE fused {:.2} mm, vision-only {:.2} mm, improvement {:.1} %, {:.2} ms per frame; {c:?}",
        c.rmse_fused_m * 1e3,
        c.rmse_vision_m * 1e3,
        100.0 * c.improvement,
        c.mean_frame_ms_fused
    );
    assert!(c.improvement > 0.2, "expected fused >= 20 % better: {c:?}");
    assert!(c.rmse_fused_m < 0.01, "fused RMSE {c:?}");
    assert_eq!(
        c.losses_fused + c.losses_vision + c.unrecovered_fused + c.unrecovered_vision,
        0,
        "{c:?}"
    );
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
    let sc = Scenario {
        duration: 8.0,
        imu_noise,
        depth_noise: Some(DepthNoise {
            per_pixel_sigma_at_1m: 0.002,
            frame_scale_sigma: 0.0,
            dropout: 0.0,
        }),
        seed: 5,
        ..Scenario::shaking_circle(8.0, 5)
    };
    let log = sc.record(&world);
    let run = replay(
        &log,
        config(FusionMode::Inertial, &imu_noise),
        sc.truth(0.0),
        &world,
    )
    .expect("config");
    let PoseFilter::Inertial(f) = run.localizer.filter() else {
        panic!("inertial filter expected")
    };
    let (ea, eg) = (
        (f.accel_bias() - imu_noise.accel_bias).norm(),
        (f.gyro_bias() - imu_noise.gyro_bias).norm(),
    );
    eprintln!(
        "bias estimates after 8 s: accel {:?} (err {:.4} m/s^2), gyro {:?} (err {:.5} rad/s); rmse {:.2} mm",
        f.accel_bias().as_slice(),
        ea,
        f.gyro_bias().as_slice(),
        eg,
        run.rmse(50) * 1e3,
    );
    assert!(ea < 0.03, "accel bias error {ea}");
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
        let mut loc = Localizer::new(config(mode, &ImuNoise::perfect()), start).expect("config");
        let body_cam = loc.config().camera.body_cam();
        let at_rest = start.rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let mut k = 0;
        for j in 1..=10 {
            let t = j as f64 * 0.04;
            while (k as f64) * 0.005 <= t + 1e-9 {
                let s = quadwheel_map::ImuSample {
                    stamp: k as f64 * 0.005,
                    gyro: [0.0; 3],
                    accel: at_rest.into(),
                };
                loc.on_imu(&s);
                k += 1;
            }
            let img = render_depth(&world, &intr(), &(start * body_cam), 6.0, t);
            let u = loc.on_depth(&img, &world);
            assert_eq!(
                u.status,
                LocalizationStatus::Tracking,
                "{mode:?} frame {j}: {:?}",
                u.fitness
            );
        }
        let before = loc.pose();
        let ahead = loc.predict_pose(0.44);
        assert!(
            (ahead.translation.vector - before.translation.vector).norm() < 1e-3,
            "{mode:?}: prediction at rest moved"
        );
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
    // At t = 2 s the robot is carried 0.4 m and turned 20 deg, unseen by the IMU.
    let p2 = traj.state(2.0).pose.translation.vector;
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 20f64.to_radians());
    let offset = Isometry3::from_parts((p2 - rot * p2 + Vector3::new(0.3, -0.25, 0.0)).into(), rot);
    let sc = Scenario {
        traj,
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
        kidnap: Some((2.0, offset)),
        ..Scenario::shaking_circle(5.0, 3)
    };
    let log = sc.record(&world);
    let run = replay(
        &log,
        config(FusionMode::Inertial, &sc.imu_noise),
        sc.truth(0.0),
        &world,
    )
    .expect("config");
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
    // No false relocalisation: whatever the localizer calls Tracking is right.
    let worst_tracking = run
        .updates
        .iter()
        .zip(&run.errors)
        .filter(|(u, _)| u.status == LocalizationStatus::Tracking)
        .fold(0.0f64, |a, (_, &e)| a.max(e));
    assert!(
        worst_tracking < 0.05,
        "a Tracking pose {worst_tracking} m off"
    );
    let before = run.errors[10..49].iter().fold(0.0f64, |a, &b| a.max(b));
    assert!(before < 0.02, "worst error before the kidnap {before}");
}

#[test]
fn blind_stretch_is_coasted_and_recovered_in_both_modes() {
    let world = BoxWorld::test_room();
    // 1.5 s without depth (2.0 .. 3.5 s) while walking the shaking circle.
    let sc = Scenario {
        blind: Some((2.0, 3.5)),
        ..Scenario::shaking_circle(6.0, 21)
    };
    let log = sc.record(&world);
    for mode in [FusionMode::Inertial, FusionMode::VisionOnly] {
        let run = replay(&log, config(mode, &sc.imu_noise), sc.truth(0.0), &world).expect("config");
        let s = run.localizer.stats();
        let at_end_of_blind = run.errors[86]; // t = 3.48 s
        let last_second = run.errors[125..].iter().fold(0.0f64, |a, &b| a.max(b));
        eprintln!("{mode:?}: error at the end of the blind stretch {:.1} mm, worst in the last second {:.1} mm; {s:?}", at_end_of_blind * 1e3, last_second * 1e3);
        assert!(last_second < 0.03, "{mode:?}: not recovered: {last_second}");
        let worst_tracking = run
            .updates
            .iter()
            .zip(&run.errors)
            .filter(|(u, _)| u.status == LocalizationStatus::Tracking)
            .fold(0.0f64, |a, (_, &e)| a.max(e));
        assert!(
            worst_tracking < 0.05,
            "{mode:?}: a Tracking pose {worst_tracking} m off"
        );
        assert_eq!(run.localizer.status(), LocalizationStatus::Tracking);
        assert_eq!(s.losses, s.relocalizations, "{mode:?}: an unrecovered loss");
        if mode == FusionMode::Inertial {
            assert!(
                at_end_of_blind < 0.25,
                "IMU dead reckoning over 1.5 s drifted {at_end_of_blind}"
            );
        }
    }
}

#[test]
fn bad_config_is_refused() {
    let mut cfg = LocalizerConfig::default();
    cfg.registration.max_range = 0.0;
    let e = Localizer::new(cfg, Isometry3::identity()).err();
    assert!(
        matches!(
            e,
            Some(LocError::InvalidConfig {
                field: "registration.max_range",
                ..
            })
        ),
        "{e:?}"
    );
    let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert_eq!(
        Localizer::new(LocalizerConfig::default(), nan).err(),
        Some(LocError::NonFinitePose)
    );
}

#[test]
fn late_depth_frames_are_applied_at_their_own_time() {
    // The same log, with the IMU fed 48 ms (~1.2 frames) ahead of each depth frame.
    let world = BoxWorld::test_room();
    let sc = Scenario::shaking_circle(4.0, 17);
    let log = sc.record(&world);
    let cfg = config(FusionMode::Inertial, &sc.imu_noise);
    let on_time = replay(&log, cfg, sc.truth(0.0), &world).expect("config");
    let run_late = |cfg: LocalizerConfig| {
        let mut loc = Localizer::new(cfg, sc.truth(0.0)).expect("config");
        let mut k = 0;
        let mut errors = Vec::new();
        for (img, truth) in log.frames.iter().zip(&log.truth) {
            while k < log.imu.len() && log.imu[k].stamp <= img.stamp + 0.048 + 1e-9 {
                loc.on_imu(&log.imu[k]);
                k += 1;
            }
            let u = loc.on_depth(img, &world);
            errors.push((u.pose.translation.vector - truth.translation.vector).norm());
        }
        quadwheel_loc::eval::rmse(&errors[25..])
    };
    let late = run_late(cfg);
    let naive = run_late(LocalizerConfig {
        max_latency: 0.0,
        ..cfg
    });
    let r0 = on_time.rmse(25);
    eprintln!(
        "RMSE on time {:.2} mm, 48 ms late with rewind {:.2} mm, without {:.2} mm",
        r0 * 1e3,
        late * 1e3,
        naive * 1e3
    );
    assert!((late - r0).abs() < 0.0005, "rewound {late} vs on time {r0}");
    assert!(naive > late, "the rewind should matter: {naive} vs {late}");
}

/// A single long wall along world x (x along it unobservable from beside it) on a floor, and the
/// true pose beside it.
fn long_wall_and_pose_beside_it() -> (BoxWorld, Isometry3<f64>) {
    use quadwheel_loc::synthetic::OrientedBox;
    let wall = BoxWorld {
        floor: true,
        boxes: vec![OrientedBox::new([4.0, 1.5, 0.6], [100.0, 0.1, 1.2], 0.0)],
        known_bounds: None,
    };
    let truth = Isometry3::from_parts(
        Vector3::new(4.0, 0.0, 0.3).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6),
    );
    (wall, truth)
}

/// The scene of the relocalisation-refusal tests: [`long_wall_and_pose_beside_it`], the test room,
/// and a start 0.5 m and 25 deg off the true pose (the registration from there fails: the
/// localizer is lost).
fn wall_room_truth_start() -> (BoxWorld, BoxWorld, Isometry3<f64>, Isometry3<f64>) {
    let (wall, truth) = long_wall_and_pose_beside_it();
    let start = Isometry3::from_parts(
        Vector3::new(4.3, -0.4, 0.3).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6 + 25f64.to_radians()),
    );
    (wall, BoxWorld::test_room(), truth, start)
}

/// Relocalisation along a single long wall is not unique (any x fits): with degeneracy-aware
/// registration the localizer stays lost there rather than accepting a pose, and relocalises at
/// once from the same start offset in the observable room.
#[test]
fn relocalization_is_refused_where_a_direction_is_unobserved() {
    let (wall, room, truth, start) = wall_room_truth_start();
    let mut cfg = LocalizerConfig {
        mode: FusionMode::VisionOnly,
        ..Default::default()
    };
    cfg.registration.degenerate_condition = 500.0;
    cfg.registration.max_condition = f64::INFINITY;
    // The candidates' ambiguity and uniqueness tests off: the refusal must come from the
    // unobserved direction.
    cfg.relocalization.ambiguity_margin = -1.0;
    cfg.relocalization.uniqueness_shift = 0.0;
    let run = |world: &BoxWorld| {
        let mut loc = Localizer::new(cfg, start).expect("config");
        let cam = loc.config().camera.body_cam();
        let mut events = Vec::new();
        let mut err = f64::INFINITY;
        for k in 0..40 {
            let mut img = render_depth(world, &intr(), &(truth * cam), 6.0, 0.1 * k as f64);
            img.stamp = 0.1 * k as f64;
            let u = loc.on_depth(&img, world);
            events.extend(u.event);
            err = (u.pose.translation.vector - truth.translation.vector).norm();
        }
        (events, loc.status(), err)
    };
    let (ev_wall, status_wall, _) = run(&wall);
    let (ev_room, status_room, err_room) = run(&room);
    eprintln!("wall {ev_wall:?} {status_wall:?}; room {ev_room:?} {status_room:?} {err_room:.4} m");
    assert!(ev_wall.contains(&LocalizationEvent::Lost), "{ev_wall:?}");
    assert!(
        !ev_wall.contains(&LocalizationEvent::Relocalized),
        "{ev_wall:?}"
    );
    assert_eq!(status_wall, LocalizationStatus::Lost);
    assert!(
        ev_room.contains(&LocalizationEvent::Relocalized),
        "{ev_room:?}"
    );
    assert_eq!(status_room, LocalizationStatus::Tracking);
    assert!(err_room < 0.02, "{err_room}");
}

/// Standing beside a single long wall, vision-only: x is unobserved, its variance grows with the
/// constant-velocity model while y, z and the rotation are corrected every frame. By default that
/// growth declares a loss; with `lost_on_std_when_corrected` off the localizer keeps tracking (and
/// the pose stays right).
#[test]
fn uncertainty_along_an_unobserved_direction_is_not_a_loss_when_corrected() {
    let (wall, truth) = long_wall_and_pose_beside_it();
    let run = |lost_on_std_when_corrected: bool| {
        let mut cfg = LocalizerConfig {
            mode: FusionMode::VisionOnly,
            lost_on_std_when_corrected,
            ..Default::default()
        };
        cfg.registration.degenerate_condition = 500.0;
        cfg.registration.max_condition = f64::INFINITY;
        let mut loc = Localizer::new(cfg, truth).expect("config");
        let cam = loc.config().camera.body_cam();
        let (mut losses, mut worst, mut x_std) = (0, 0.0f64, 0.0);
        for k in 1..=40 {
            let mut img = render_depth(&wall, &intr(), &(truth * cam), 6.0, 0.0);
            img.stamp = 0.1 * k as f64;
            let u = loc.on_depth(&img, &wall);
            losses += (u.event == Some(LocalizationEvent::Lost)) as usize;
            worst = worst.max((u.pose.translation.vector - truth.translation.vector).norm());
            x_std = u.covariance[(0, 0)].sqrt();
        }
        (losses, loc.status(), worst, x_std)
    };
    let strict = run(true);
    let lenient = run(false);
    eprintln!("strict {strict:?}; lenient {lenient:?}");
    assert!(strict.0 >= 1, "{strict:?}");
    assert_eq!(lenient.0, 0, "{lenient:?}");
    assert_eq!(lenient.1, LocalizationStatus::Tracking);
    assert!(lenient.2 < 0.01, "{lenient:?}");
    assert!(
        lenient.3 > 0.5,
        "x is unobserved: its std grows {lenient:?}"
    );
}

/// Beside a single long wall with every direction solved (no degeneracy-aware registration, the
/// trust test's condition bound off: a navigation configuration), the frames "constrain" x along
/// the wall only through a near-singular Hessian; the relocalisation's own condition bound
/// refuses such a candidate (seen in a pushed A-to-B trial: a candidate facing a wall accepted
/// 0.55 m off along it, with a 3 cm std), while the room relocalises at once.
#[test]
fn relocalization_is_refused_where_the_frame_is_ill_conditioned() {
    let (wall, room, truth, start) = wall_room_truth_start();
    let run = |world: &BoxWorld, reloc_max_condition: f64| {
        let mut cfg = LocalizerConfig {
            mode: FusionMode::VisionOnly,
            ..Default::default()
        };
        cfg.registration.max_condition = f64::INFINITY;
        cfg.relocalization.ambiguity_margin = -1.0;
        cfg.relocalization.max_condition = reloc_max_condition;
        // The uniqueness test (a shifted candidate scored) off: this is the condition bound's test
        // (the uniqueness test refuses the wall's candidates too; tests/fall.rs).
        cfg.relocalization.uniqueness_shift = 0.0;
        let mut loc = Localizer::new(cfg, start).expect("config");
        let cam = loc.config().camera.body_cam();
        let mut events = Vec::new();
        let mut err = f64::INFINITY;
        for k in 0..40 {
            let mut img = render_depth(world, &intr(), &(truth * cam), 6.0, 0.1 * k as f64);
            img.stamp = 0.1 * k as f64;
            let u = loc.on_depth(&img, world);
            events.extend(u.event);
            err = (u.pose.translation.vector - truth.translation.vector).norm();
        }
        (events, loc.status(), err)
    };
    let default_bound = LocalizerConfig::default().relocalization.max_condition;
    let (ev_wall, status_wall, _) = run(&wall, default_bound);
    let (ev_room, status_room, err_room) = run(&room, default_bound);
    let (ev_off, _, err_off) = run(&wall, f64::INFINITY);
    eprintln!(
        "wall {ev_wall:?} {status_wall:?}; room {ev_room:?} {status_room:?} {err_room:.4} m; \
         wall without the bound {ev_off:?} {err_off:.3} m"
    );
    assert!(
        !ev_wall.contains(&LocalizationEvent::Relocalized),
        "{ev_wall:?}"
    );
    assert_eq!(status_wall, LocalizationStatus::Lost);
    assert!(
        ev_room.contains(&LocalizationEvent::Relocalized),
        "{ev_room:?}"
    );
    assert_eq!(status_room, LocalizationStatus::Tracking);
    assert!(err_room < 0.02, "{err_room}");
    // The gap the bound closes: without it the wall's candidates are accepted, off along the wall.
    assert!(
        ev_off.contains(&LocalizationEvent::Relocalized),
        "{ev_off:?}"
    );
    assert!(err_off > 0.1, "{err_off}");
}

/// The IMU of a robot standing still whose specific force in the body frame is `f`, with 0.15
/// m/s^2 of accelerometer bias along body x that the filter does not know.
fn still_imu_with_bias(f: &Vector3<f64>, t: f64) -> quadwheel_map::ImuSample {
    quadwheel_map::ImuSample {
        stamp: t,
        gyro: [0.0; 3],
        accel: [f.x + 0.15, f.y, f.z],
    }
}

/// Standing still after a fall's recovery, where the relocalisation cannot succeed yet (a single
/// wall in view) and with an accelerometer bias the filter does not know: the zero-velocity
/// updates after `on_upright` keep the velocity near zero and the estimate near the held pose;
/// without them the bias integrates into a drift.
#[test]
fn standing_still_after_upright_does_not_drift() {
    let (wall, truth) = long_wall_and_pose_beside_it();
    let run = |upright_velocity_std: f64| {
        let mut cfg = LocalizerConfig::default();
        cfg.relocalization.upright_velocity_std = upright_velocity_std;
        let mut loc = Localizer::new(cfg, truth).expect("config");
        let cam = loc.config().camera.body_cam();
        let f = truth.rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let (mut drift, mut speed) = (0.0f64, 0.0f64);
        for i in 0..=800 {
            let t = i as f64 / 200.0;
            if i == 100 {
                loc.on_fall(t);
            }
            if i == 200 {
                loc.on_upright(t);
            }
            // 0.6 m in the 3 s after standing.
            loc.on_imu(&still_imu_with_bias(&f, t));
            if i % 20 == 0 {
                let mut img = render_depth(&wall, &intr(), &(truth * cam), 6.0, t);
                img.stamp = t;
                let u = loc.on_depth(&img, &wall);
                if i > 200 {
                    drift =
                        drift.max((u.pose.translation.vector - truth.translation.vector).norm());
                    speed = speed.max(u.velocity.norm());
                }
            }
        }
        (loc.status(), drift, speed)
    };
    let with = run(0.15);
    let without = run(0.0);
    eprintln!("with zero-velocity updates {with:?}; without {without:?}");
    assert_eq!(with.0, LocalizationStatus::Lost, "{with:?}");
    assert!(with.1 < 0.1 && with.2 < 0.1, "{with:?}");
    assert!(without.1 > 2.0 * with.1, "{without:?} vs {with:?}");
}

/// Lost while moving (the frames go blank: a tracking loss, not a fall), then stopped by the
/// caller, with an accelerometer bias the filter does not know: after `on_standing` the
/// zero-velocity updates keep the estimate near where the robot stopped; without the call the
/// bias integrates into a drift while the search has nothing to register.
#[test]
fn standing_while_lost_does_not_drift() {
    let (wall, truth) = long_wall_and_pose_beside_it();
    let run = |report_standing: bool| {
        let mut loc = Localizer::new(LocalizerConfig::default(), truth).expect("config");
        let cam = loc.config().camera.body_cam();
        let f = truth.rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let (mut drift, mut lost_at) = (0.0f64, None);
        for i in 0..=1600 {
            let t = i as f64 / 200.0;
            loc.on_imu(&still_imu_with_bias(&f, t));
            if i % 20 == 0 {
                // Blank frames from 0.5 s on: nothing to register, the localizer declares a loss.
                let mut img = render_depth(&wall, &intr(), &(truth * cam), 6.0, t);
                if t >= 0.5 {
                    img.depth.iter_mut().for_each(|d| *d = 0.0);
                }
                img.stamp = t;
                let u = loc.on_depth(&img, &wall);
                if u.event == Some(LocalizationEvent::Lost) && lost_at.is_none() {
                    lost_at = Some(t);
                    if report_standing {
                        loc.on_standing(t);
                    }
                }
                if lost_at.is_some() {
                    drift =
                        drift.max((u.pose.translation.vector - truth.translation.vector).norm());
                }
            }
        }
        (lost_at, loc.status(), drift)
    };
    let with = run(true);
    let without = run(false);
    eprintln!("standing reported {with:?}; not {without:?}");
    assert!(with.0.is_some(), "never lost: {with:?}");
    assert_eq!(with.1, LocalizationStatus::Lost);
    assert!(without.2 > 3.0 * with.2, "{without:?} vs {with:?}");
    assert!(with.2 < 0.5, "{with:?}");
}
