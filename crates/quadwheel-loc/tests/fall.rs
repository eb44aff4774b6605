//! A fall in the box world: an unseen displacement (the push), a second of tumbling with
//! saturated impact accelerations and blank depth frames, then the robot stands again. With the
//! fall reported ([`Localizer::on_fall`] / [`Localizer::on_upright`]) the estimate stays near the
//! pre-fall position and is relocalised once upright; without, the impact spikes integrate to a
//! velocity that carries the estimate away.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use quadwheel_loc::eval::{Scenario, SensorLog};
use quadwheel_loc::synthetic::{BoxWorld, DepthNoise, ImuNoise, ShakingCircle};
use quadwheel_loc::{
    FusionMode, LocalizationEvent, LocalizationStatus, Localizer, LocalizerConfig,
};

const FALL: (f64, f64) = (2.0, 3.0);

struct Run {
    /// (frame time, translation error m, status).
    errors: Vec<(f64, f64, LocalizationStatus)>,
    relocalized_at: Option<f64>,
    localizer: Localizer,
}

fn run(report_fall: bool) -> Run {
    let world = BoxWorld::test_room();
    let traj = ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 1.0, 0.4);
    // The push: 0.5 m sideways and 25 deg of yaw the IMU never sees (a velocity kick).
    let p = traj.state(FALL.0).pose.translation.vector;
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 25f64.to_radians());
    let offset = Isometry3::from_parts((p - rot * p + Vector3::new(0.2, -0.45, 0.0)).into(), rot);
    let sc = Scenario {
        traj,
        imu_noise: quiet_imu(),
        depth_noise: Some(DepthNoise {
            per_pixel_sigma_at_1m: 0.002,
            frame_scale_sigma: 0.0,
            dropout: 0.01,
        }),
        kidnap: Some((FALL.0, offset)),
        blind: Some(FALL),
        ..Scenario::shaking_circle(5.0, 5)
    };
    let mut log = sc.record(&world);
    // Impacts while tumbling: saturated (16 g) spikes, one-sided, a few samples each.
    for s in log.imu.iter_mut() {
        let k = ((s.stamp - FALL.0) * 200.0).round() as i64;
        if s.stamp >= FALL.0 && s.stamp < FALL.1 && k % 40 < 3 {
            s.accel[1] += 16.0 * 9.81;
        }
    }
    replay(
        &world,
        &sc,
        &log,
        FALL,
        report_fall,
        LocalizerConfig::default(),
    )
}

/// The scenarios' IMU: a little white noise, no bias.
fn quiet_imu() -> ImuNoise {
    ImuNoise {
        accel_sigma: 0.02,
        gyro_sigma: 0.002,
        ..ImuNoise::perfect()
    }
}

/// Replays a recording through an inertial localizer (`cfg` with the scenario's IMU noise),
/// reporting the fall at `fall.0` and the stand-up at `fall.1` when `report_fall`.
fn replay(
    world: &BoxWorld,
    sc: &Scenario,
    log: &SensorLog,
    fall: (f64, f64),
    report_fall: bool,
    mut cfg: LocalizerConfig,
) -> Run {
    cfg.mode = FusionMode::Inertial;
    cfg.eskf.accel_noise_density = sc.imu_noise.accel_sigma / 200f64.sqrt();
    cfg.eskf.gyro_noise_density = sc.imu_noise.gyro_sigma / 200f64.sqrt();
    let mut loc = Localizer::new(cfg, sc.truth(0.0)).expect("config");
    let (mut k, mut fell, mut stood) = (0, false, false);
    let mut out = Run {
        errors: Vec::new(),
        relocalized_at: None,
        localizer: loc.clone(),
    };
    for (frame, truth) in log.frames.iter().zip(&log.truth) {
        while k < log.imu.len() && log.imu[k].stamp <= frame.stamp + 1e-9 {
            let s = log.imu[k];
            if report_fall && !fell && s.stamp >= fall.0 {
                loc.on_fall(s.stamp);
                fell = true;
            }
            if report_fall && !stood && s.stamp >= fall.1 {
                loc.on_upright(s.stamp);
                stood = true;
            }
            loc.on_imu(&s);
            k += 1;
        }
        let u = loc.on_depth(frame, world);
        if u.event == Some(LocalizationEvent::Relocalized) && out.relocalized_at.is_none() {
            out.relocalized_at = Some(frame.stamp);
        }
        let e = (u.pose.translation.vector - truth.translation.vector).norm();
        out.errors.push((frame.stamp, e, u.status));
    }
    out.localizer = loc;
    out
}

fn worst(r: &Run, t0: f64, t1: f64) -> f64 {
    r.errors
        .iter()
        .filter(|(t, _, _)| *t >= t0 && *t < t1)
        .fold(0.0f64, |a, (_, e, _)| a.max(*e))
}

#[test]
fn reported_fall_holds_the_position_and_relocalises_once_upright() {
    let with = run(true);
    let without = run(false);
    let s = with.localizer.stats();
    let (held, after) = (
        worst(&with, FALL.0, FALL.1),
        worst(&with, FALL.1 + 0.6, 5.1),
    );
    let (flown, flown_after) = (
        worst(&without, FALL.0, FALL.1),
        worst(&without, FALL.1, FALL.1 + 0.6),
    );
    eprintln!(
        "with fall reported: stats {s:?}, relocalised at {:?}, worst error fallen {held:.3} m, \
         from 0.6 s after standing {:.1} mm; without: fallen {flown:.3} m, after {flown_after:.3} m",
        with.relocalized_at,
        after * 1e3
    );
    assert_eq!(s.falls, 1, "{s:?}");
    assert!(s.fallen_frames >= 20, "{s:?}");
    // Held at the last corrected pose: off by the push (0.5 m) and the path driven while fallen
    // (0.4 m in the second), not by integrated impacts.
    assert!(held < 1.0, "error while fallen {held}");
    // The cause: the same spikes, not reported, carry the estimate metres away.
    assert!(flown > 2.0 * held, "unreported fall: {flown} vs {held}");
    assert!(
        with.relocalized_at
            .is_some_and(|t| t >= FALL.1 && t < FALL.1 + 0.6),
        "relocalised at {:?}",
        with.relocalized_at
    );
    assert_eq!(with.localizer.status(), LocalizationStatus::Tracking);
    assert!(after < 0.05, "error after relocalising {after}");
    assert!(worst(&with, 0.4, FALL.0) < 0.03, "before the fall");
}

/// A room that looks the same turned 180 degrees about its centre (4, 0): the walls and three
/// pairs of boxes, each pair's second box the first turned about the centre.
fn symmetric_room() -> BoxWorld {
    use quadwheel_loc::synthetic::OrientedBox;
    let mut world = BoxWorld::test_room();
    world.boxes.truncate(4); // the walls
    for (c, s, yaw) in [
        ([2.0, 1.7, 0.4], [0.6, 0.6, 0.8], 0.785),
        ([1.5, -1.8, 0.15], [0.5, 0.5, 0.3], 0.0),
        ([3.0, 2.3, 0.3], [0.3, 0.3, 0.6], 0.2),
    ] {
        world.boxes.push(OrientedBox::new(c, s, yaw));
        world
            .boxes
            .push(OrientedBox::new([8.0 - c[0], -c[1], c[2]], s, yaw));
    }
    world
}

/// A fall like the nav demo's: pushed 1.3 m (unseen), turned 3 rad while down (the
/// gyro sees it), upright where the room looks alike turned 180 degrees about a point ~1 m off.
/// The search keeps within `relocalization.gyro_yaw_range` (0.5 rad) of the gyro's heading, so
/// it must follow the gyro through the turn: from the pre-fall heading it could not reach the
/// true pose, only the alias (~2 m off, 0.14 rad from the pre-fall heading). Returns when it
/// relocalised and the final position error. This synthetic room is easy: the search over every
/// yaw (`gyro_yaw_range = pi`) finds the true pose here too (relocalised at 3.64 s, 9 mm off);
/// the demo's prior map, where it took the alias, is not
/// reproduced.
fn symmetric_fall() -> (Option<f64>, f64) {
    let world = symmetric_room();
    let fall = (2.0, 3.5);
    // Turning on the spot at (4.8, 0.4) at 2 rad/s; the push moves it 1.3 m, unseen.
    let sc = Scenario {
        traj: ShakingCircle::smooth(Vector3::new(4.8, 0.4, 0.3), 0.0, 2.0),
        imu_noise: quiet_imu(),
        kidnap: Some((fall.0, Isometry3::translation(0.8, -1.0, 0.0))),
        blind: Some(fall),
        ..Scenario::shaking_circle(7.0, 3)
    };
    let log = sc.record(&world);
    let run = replay(&world, &sc, &log, fall, true, LocalizerConfig::default());
    let last_error = run.errors.last().map_or(f64::NAN, |e| e.1);
    (run.relocalized_at, last_error)
}

#[test]
fn relocalisation_after_a_fall_keeps_the_gyro_heading_in_a_self_similar_room() {
    let (at, error) = symmetric_fall();
    eprintln!("relocalised at {at:?}, final error {error:.3} m");
    assert!(at.is_some(), "not relocalised");
    assert!(error < 0.1, "final error {error} m");
}

/// A long wall of 0.2 m panels whose faces alternate 1.5 cm in depth (a 0.4 m period, like the
/// voxel ripple of a mapped wall), 1.5 m in front of a robot standing at (4, 0) facing +y, and
/// the floor: nothing else in view.
fn corrugated_wall() -> BoxWorld {
    use quadwheel_loc::synthetic::OrientedBox;
    let mut world = BoxWorld::test_room();
    world.boxes.clear();
    for i in 0..100 {
        let x = -6.0 + 0.2 * i as f64 + 0.1;
        let face = 1.5 + if i % 2 == 0 { 0.0 } else { 0.015 };
        world.boxes.push(OrientedBox::new(
            [x, face + 0.1, 0.75],
            [0.2, 0.2, 1.5],
            0.0,
        ));
    }
    world
}

/// The robot is pushed 0.8 m along the wall (two ripple periods, unseen) while down, and stands
/// again facing it: the held position fits the frame as well as the true one, and so does every
/// multiple of the period. Returns when it relocalised and the final position error.
fn fall_facing_a_wall(cfg: LocalizerConfig) -> (Option<f64>, f64, LocalizationStatus) {
    let world = corrugated_wall();
    let fall = (1.0, 2.0);
    let sc = Scenario {
        traj: ShakingCircle::smooth(Vector3::new(4.0, 0.0, 0.3), 0.0, 0.0),
        imu_noise: quiet_imu(),
        kidnap: Some((fall.0, Isometry3::translation(0.8, 0.0, 0.0))),
        blind: Some(fall),
        ..Scenario::shaking_circle(4.0, 3)
    };
    let log = sc.record(&world);
    let run = replay(&world, &sc, &log, fall, true, cfg);
    let (_, error, status) =
        run.errors
            .last()
            .copied()
            .unwrap_or((0.0, f64::NAN, LocalizationStatus::Lost));
    (run.relocalized_at, error, status)
}

/// Pushed trial 40 of `eval nav --push`, without the uniqueness test, relocalised facing the hall's side wall,
/// 1.5 m off along it with 100 % inliers, its condition number under the relocalisation's limit
/// (the voxel ripple gives the along-wall direction some curvature); the robot then drove off on
/// the wrong pose. The uniqueness test (`relocalization.uniqueness_shift`) registers the frame
/// again from the candidate shifted 0.3 m each way: from a shift along the wall the registration
/// stays off (the next ripple period fits as well), so the view does not fix the position and the
/// candidate is refused (the robot turns to see more; here it cannot).
#[test]
fn relocalisation_refuses_a_view_that_does_not_fix_the_position() {
    let mut off = LocalizerConfig::default();
    off.relocalization.uniqueness_shift = 0.0;
    let (at_off, error_off, _) = fall_facing_a_wall(off);
    let (at, error, status) = fall_facing_a_wall(LocalizerConfig::default());
    eprintln!(
        "uniqueness test off: relocalised at {at_off:?}, final error {error_off:.3} m; \
         on: relocalised at {at:?}, final error {error:.3} m, {status:?}"
    );
    // Without the test the held position, a ripple period multiple away, is taken.
    assert!(
        at_off.is_some() && error_off > 0.5,
        "{at_off:?} {error_off}"
    );
    assert_eq!(at, None, "relocalised {error:.3} m off");
    assert_eq!(status, LocalizationStatus::Lost);
}
