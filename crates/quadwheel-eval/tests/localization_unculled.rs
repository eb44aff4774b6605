//! The localization evaluation on consistent data: the prior map surveyed and the frames recorded
//! with the ray cutoff raised past the world ([`unculled_camera`]), so that both see the floor
//! everywhere (MuJoCo's `mj_multiRay` culls the floor plane beyond `max_range` from the origin).

use quadwheel_eval::localization::{
    clip_range, eval_localization, unculled_camera, LocalizationEvalConfig,
};
use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
use quadwheel_eval::nav_tracker::WheelTracker;
use quadwheel_robot::{RobotConfig, World};

#[test]
fn unculled_camera_reaches_past_the_world_and_clip_restores_the_range() {
    let world = World::default_world();
    let cfg = LocalizationEvalConfig::default();
    let cam = unculled_camera(&cfg.camera, &world);
    // The default world spans x -2.2..16.2, y -3.2..3.2: its far corner is 16.5 m from the origin.
    assert!(cam.max_range > 16.5, "{}", cam.max_range);
    assert_eq!(cam.width, cfg.camera.width);
    let mut d = vec![0.5f32, 7.9, 8.1, 15.0, 0.0];
    clip_range(&mut d, cfg.camera.max_range);
    assert_eq!(d, vec![0.5, 7.9, 0.0, 0.0, 0.0]);
}

/// Two wheel-tracker trials (A to B and back) on the unculled map and frames: both modes track to
/// centimetres without a loss, and the IMU improves on vision-only by at least the 40 %.
/// Measured: fused 1.7 cm (0.8 / 2.2 cm), vision-only 4.4 cm (1.2 / 6.2 cm), improvement 62 %.
#[test]
fn localization_on_an_unculled_map_meets_the_targets() {
    let world = World::default_world();
    let base = MapBuildConfig::default();
    let survey = MapBuildConfig {
        camera: unculled_camera(&base.camera, &world),
        ..base
    };
    let (map, _) = build_prior_map(&world, &survey).expect("map builds");
    let mut tracker = WheelTracker::new(&RobotConfig::default());
    let cfg = LocalizationEvalConfig {
        uncull_floor: true,
        ..LocalizationEvalConfig::default()
    };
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
    assert_eq!(r.losses_fused + r.losses_vision, 0, "{r:?}");
    assert_eq!(r.unrecovered_fused + r.unrecovered_vision, 0, "{r:?}");
}

/// The floor seen from 9 m beyond the origin (camera range 8 m), robot standing at x = 9, y = -1.8
/// facing +x: with the cutoff raised, the bottom half of the image (the floor 1-3 m ahead) returns
/// depth. (With the camera's own 8 m cutoff MuJoCo culls the floor plane there; the count is
/// printed for the record.)
#[test]
fn unculled_camera_sees_the_floor_far_from_the_origin() {
    use quadwheel_sim::sensors::DepthCamera;
    use quadwheel_sim::{Ground, PhysicsConfig, SimWorld};
    use rand::SeedableRng;
    let world = World::default_world();
    let robot = RobotConfig::default();
    let sw = SimWorld::new(
        robot.clone(),
        Ground::World(world.clone()),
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
    let mut floor_returns = |cam_cfg| {
        let mut cam = DepthCamera::new(cam_cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut depth = vec![0.0f32; w * h];
        cam.capture(&mut sim, &mut rng, &mut depth);
        clip_range(&mut depth, cfg.max_range);
        depth[w * h * 3 / 4..].iter().filter(|&&z| z > 0.0).count()
    };
    let culled = floor_returns(cfg.clone());
    let unculled = floor_returns(unculled_camera(&cfg, &world));
    eprintln!(
        "bottom-quarter returns: camera cutoff {culled}, raised cutoff {unculled} of {}",
        w * h / 4
    );
    assert!(unculled as f64 > 0.9 * (w * h / 4) as f64, "{unculled}");
}
