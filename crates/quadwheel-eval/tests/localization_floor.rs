//! The localization evaluation where the depth camera sees the floor everywhere. (MuJoCo's
//! `mj_multiRay` culls a geom by the distance to its centre; with the camera's range as the
//! cutoff the infinite floor, centred at the origin, vanished beyond 8 m from the origin and the
//! height estimate drifted. The camera now casts with no cutoff.)

use quadwheel_eval::localization::{eval_localization, LocalizationEvalConfig};
use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
use quadwheel_eval::nav_tracker::WheelTracker;
use quadwheel_robot::{RobotConfig, World};

/// Two wheel-tracker trials (A to B and back) on a freshly surveyed map: both modes track to
/// centimetres without a loss, and the IMU improves on vision-only by at least the 40 %.
/// Measured: fused 1.6 cm, vision-only 4.9 cm (one loss, relocalised), improvement 66 %.
#[test]
fn localization_with_the_floor_in_view_meets_the_targets() {
    let world = World::default_world();
    let (map, _) = build_prior_map(&world, &MapBuildConfig::default()).expect("map builds");
    let mut tracker = WheelTracker::new(&RobotConfig::default());
    let cfg = LocalizationEvalConfig::default();
    let t0 = std::time::Instant::now();
    let r = eval_localization(&world, &map, &mut tracker, &cfg, 2, 0).expect("eval runs");
    eprintln!(
        "{} in {:.1}s",
        serde_json::to_string(&r).unwrap_or_default(),
        t0.elapsed().as_secs_f64()
    );
    assert!(r.distance_m > 20.0, "{r:?}");
    assert!(r.rmse_fused_m < 0.03, "{r:?}");
    assert!(r.rmse_vision_m < 0.08, "{r:?}");
    assert!(r.improvement >= 0.4, "{r:?}");
    // Fused never loses itself; vision-only may (measured: one loss, relocalised) but not for good.
    assert_eq!(r.losses_fused, 0, "{r:?}");
    assert_eq!(r.unrecovered_fused + r.unrecovered_vision, 0, "{r:?}");
}

/// The floor seen from 9 m beyond the origin (camera range 8 m), robot standing at x = 9,
/// y = -1.8 facing +x: the bottom quarter of the image (the floor ahead) returns depth.
#[test]
fn the_camera_sees_the_floor_far_from_the_origin() {
    use quadwheel_sim::sensors::DepthCamera;
    use quadwheel_sim::{Ground, PhysicsConfig, SimWorld};
    use rand::SeedableRng;
    let world = World::default_world();
    let robot = RobotConfig::default();
    let sw = SimWorld::new(
        robot.clone(),
        Ground::World(world),
        PhysicsConfig::default(),
    )
    .expect("sim world");
    let mut sim = sw.make_sim().expect("sim");
    sim.set_pose(
        [9.0, -1.8, robot.nominal_base_height()],
        [1.0, 0.0, 0.0, 0.0],
        &robot.default_joint_pos(),
    );
    let cfg = LocalizationEvalConfig::default().camera;
    let (w, h) = (cfg.width, cfg.height);
    let mut cam = DepthCamera::new(cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut depth = vec![0.0f32; w * h];
    cam.capture(&mut sim, &mut rng, &mut depth);
    let floor = depth[w * h * 3 / 4..].iter().filter(|&&z| z > 0.0).count();
    assert!(
        floor as f64 > 0.9 * (w * h / 4) as f64,
        "{floor} of {}",
        w * h / 4
    );
}
