//! The onboard stack ([`NavStack`]) with its OWN localizer, driven by synthetic sensor messages on
//! a kinematic robot, no simulator: it localizes itself from depth + IMU (+ leg-wheel odometry)
//! against a prior TSDF map built from synthetic frames, and reaches a goal round an obstacle.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use quadwheel_loc::synthetic::{DepthNoise, ImuNoise};
use quadwheel_loc::LocalizerConfig;
use quadwheel_map::synthetic::{render_depth, Scene, SceneBox};
use quadwheel_map::{
    CameraIntrinsics, DepthImage, DistanceMap2D, ImuSample, MapConfig, TsdfConfig, VoxelMap,
};
use quadwheel_nav::kinematic::OmniRobot;
use quadwheel_nav::{
    JointStates, Mode, NavStack, OdometryConfig, Pose2D, PoseSource, PriorMap, StackConfig,
    StackError, Twist,
};
use quadwheel_robot::odometry::wheel_centres;
use quadwheel_robot::{RobotConfig, NUM_JOINTS, NUM_LEG_JOINTS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const GRAVITY: f64 = 9.81;
/// Room interior: x in [-1.5, 6.5], y in [-2.5, 2.5] (8 x 5 m), walls 1.5 m tall.
const ROOM: [f64; 4] = [-1.5, -2.5, 6.5, 2.5];
/// The obstacle between start (0, 0) and goal (5, 0): a 0.8 m cube.
const OBSTACLE: ([f64; 3], [f64; 3]) = ([2.5, 0.0, 0.4], [0.8, 0.8, 0.8]);
const ROBOT_RADIUS: f64 = 0.3;

/// The room: floor, four walls, the obstacle, and a few asymmetric boxes and pillars so that
/// every view constrains the registration.
fn scene() -> Scene {
    let (h, t) = (1.5, 0.1);
    let [x0, y0, x1, y1] = ROOM;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (lx, ly) = (x1 - x0, y1 - y0);
    Scene {
        floor_z: Some(0.0),
        boxes: vec![
            SceneBox::new([x0 - t / 2.0, cy, h / 2.0], [t, ly + 2.0 * t, h]),
            SceneBox::new([x1 + t / 2.0, cy, h / 2.0], [t, ly + 2.0 * t, h]),
            SceneBox::new([cx, y0 - t / 2.0, h / 2.0], [lx, t, h]),
            SceneBox::new([cx, y1 + t / 2.0, h / 2.0], [lx, t, h]),
            SceneBox::new(OBSTACLE.0, OBSTACLE.1),
            // A pillar near the start's left, a low yawed box on the right half-way, a pillar
            // near the goal's left and a box before the end wall right of the goal (without it
            // the view from the goal is the end wall and the floor, which does not fix y).
            SceneBox::new([0.8, 1.9, 0.75], [0.3, 0.3, 1.5]),
            SceneBox::yawed([3.8, -1.9, 0.3], [0.7, 0.4, 0.6], 0.5),
            SceneBox::yawed([5.3, 1.7, 0.6], [0.4, 0.6, 1.2], -0.4),
            SceneBox::new([6.1, -0.9, 0.45], [0.5, 0.5, 0.9]),
        ],
    }
}

/// Horizontal distance from (x, y) to a box's footprint (axis-aligned or yawed).
fn footprint_distance(b: &SceneBox, x: f64, y: f64) -> f64 {
    let (s, c) = b.yaw.sin_cos();
    let (dx, dy) = (x - b.center[0], y - b.center[1]);
    let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
    let qx = (lx.abs() - b.size[0] / 2.0).max(0.0);
    let qy = (ly.abs() - b.size[1] / 2.0).max(0.0);
    qx.hypot(qy)
}

fn camera() -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians())
}

/// A depth frame of `scene` from `world_cam`, cut at `max_range` (m) like a real sensor.
fn frame(scene: &Scene, world_cam: &Isometry3<f64>, max_range: f32, stamp: f64) -> DepthImage {
    let mut img = render_depth(scene, &camera(), world_cam);
    for z in img.depth.iter_mut() {
        if *z > max_range {
            *z = 0.0;
        }
    }
    img.stamp = stamp;
    img
}

/// The body pose (level, at height `z`) of a planar pose.
fn body_pose(p: &Pose2D, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, p.yaw),
    )
}

/// The prior map: a survey of the room with the camera at `body_cam` on a body at height `z`,
/// 8 headings on a 0.75 m grid (positions clear of the boxes), with free-space carving so that the
/// open floor is known free in the slice.
fn prior_map(scene: &Scene, body_cam: &Isometry3<f64>, z: f64) -> VoxelMap {
    let mut map = VoxelMap::new(MapConfig {
        tsdf: TsdfConfig {
            free_space_carving: 5.0,
            ..TsdfConfig::default()
        },
        ..MapConfig::default()
    });
    let (margin, spacing) = (0.4, 0.75);
    let [x0, y0, x1, y1] = ROOM;
    let nx = ((x1 - x0 - 2.0 * margin) / spacing).floor() as usize + 1;
    let ny = ((y1 - y0 - 2.0 * margin) / spacing).floor() as usize + 1;
    for j in 0..ny {
        for i in 0..nx {
            let x = x0 + margin + i as f64 * spacing;
            let y = y0 + margin + j as f64 * spacing;
            if scene.boxes[4..]
                .iter()
                .any(|b| footprint_distance(b, x, y) < 0.4)
            {
                continue;
            }
            for k in 0..8 {
                let yaw = std::f64::consts::TAU * k as f64 / 8.0;
                let cam = body_pose(&Pose2D::new(x, y, yaw), z) * body_cam;
                map.integrate(&frame(scene, &cam, 6.0, 0.0), &cam);
            }
        }
    }
    map.update_esdf();
    map
}

/// What one run measured.
#[derive(Debug)]
struct Run {
    final_mode: Mode,
    aborted: bool,
    time_s: f64,
    final_distance: f64,
    min_clearance_obstacle: f64,
    min_clearance_any: f64,
    loc_rmse: f64,
    /// Largest error after the first second (the start offset is the localizer's to find).
    loc_max_after_1s: f64,
    yaw_rmse_deg: f64,
    max_lateral: f64,
    frames: usize,
    trusted: usize,
    corrections: usize,
    losses: usize,
    relocalizations: usize,
    odometry_applied: usize,
    odometry_refused: usize,
    integrated: usize,
    mean_mppi_ms: f64,
    /// The supervisor's mode switches (to, time, reason).
    transitions: Vec<(Mode, f64, String)>,
}

/// Drives the stack on the kinematic robot for up to `limit_s`: IMU at 200 Hz, joint states at
/// 50 Hz, depth at 10 Hz rendered from the TRUE pose; the robot integrates `cmd_vel`.
fn run(cfg: StackConfig, seed: u64, limit_s: f64) -> Run {
    let scene = scene();
    let robot_cfg = RobotConfig::default();
    let z = robot_cfg.nominal_base_height();
    let body_cam = cfg.localizer.camera.body_cam();
    let t0 = Instant::now();
    let map = prior_map(&scene, &body_cam, z);
    let slice = map.slice();
    let costmap = slice.costmap(map.inflation());
    eprintln!(
        "prior map: {} frames, {} blocks, built in {:.2} s",
        map.frames_integrated(),
        map.tsdf.num_blocks(),
        t0.elapsed().as_secs_f64()
    );
    let prior = PriorMap::of_voxel_map(&map, &slice.distance, &costmap);

    let start = Pose2D::new(0.0, 0.0, 0.0);
    let goal = Pose2D::new(5.0, 0.0, 0.0);
    // The localizer starts 5 cm and 2 degrees off the truth, level, at the right height.
    let init = body_pose(&Pose2D::new(0.04, -0.03, 2f64.to_radians()), z);
    let odo = cfg.odometry;
    let mut stack =
        NavStack::with_localizer(cfg.clone(), robot_cfg.clone(), prior, init, seed).expect("stack");
    stack.set_goal(0.0, goal).expect("first plan");

    let mut robot = OmniRobot::new(start);
    robot.accel = f64::from(cfg.mppi.ax_max);
    robot.ang_accel = f64::from(cfg.mppi.az_max);
    let q = robot_cfg.default_joint_pos();
    let centres = wheel_centres(&robot_cfg, &q);
    // The wheels roll on the calibrated effective radius.
    let r_eff = robot_cfg.wheel.radius * odo.rolling_radius_scale;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let imu_noise = ImuNoise {
        accel_sigma: 0.02,
        gyro_sigma: 0.002,
        ..ImuNoise::perfect()
    };
    let depth_noise = DepthNoise {
        per_pixel_sigma_at_1m: 0.002,
        frame_scale_sigma: 0.0,
        dropout: 0.01,
    };

    let (dt, imu_per_tick, frame_every) = (0.02, 4usize, 5usize);
    let ticks = (limit_s / dt).ceil() as usize;
    let obstacle = scene.boxes[4];
    let clearance = |p: &Pose2D| {
        let o = footprint_distance(&obstacle, p.x, p.y);
        let any = scene.boxes[4..]
            .iter()
            .map(|b| footprint_distance(b, p.x, p.y))
            .fold(f64::INFINITY, f64::min);
        (o, any)
    };
    let (mut min_obs, mut min_any) = clearance(&robot.pose);
    let (mut err2, mut yaw2, mut n_err, mut max_err) = (0.0, 0.0, 0usize, 0.0f64);
    let mut max_lateral = 0.0f64;
    let mut integrated = 0usize;
    let mut aborted = false;
    let mut time_s = 0.0;
    for tick in 0..ticks {
        let t = tick as f64 * dt;
        time_s = t;
        if tick % frame_every == 0 {
            let cam = body_pose(&robot.pose, z) * body_cam;
            let mut img = frame(&scene, &cam, 6.0, t);
            depth_noise.apply(&mut img, &mut rng);
            let d = stack.on_depth(&img).expect("a localizer stack takes depth");
            integrated += usize::from(d.integrated);
            if !d.update.fitness.trusted {
                let f = &d.update.fitness;
                eprintln!(
                    "untrusted t {t:.1} at ({:.2}, {:.2}, {:.0} deg): {:?} valid {} struct {} \
                     inl {:.2} sinl {:.2} rms {:.3} cond {:.0}",
                    robot.pose.x,
                    robot.pose.y,
                    robot.pose.yaw.to_degrees(),
                    f.verdict,
                    f.valid_points,
                    f.structure_points,
                    f.inlier_ratio,
                    f.structure_inlier_ratio,
                    f.rms_residual,
                    f.condition_number
                );
            }
        }
        let out = stack.tick(t);
        // Localization error of the estimate this tick used, against the truth at that time.
        let e = out.estimate.translation.vector - Vector3::new(robot.pose.x, robot.pose.y, z);
        let (_, _, est_yaw) = out.estimate.rotation.euler_angles();
        let ey = quadwheel_nav::angle_diff(est_yaw, robot.pose.yaw);
        err2 += e.norm_squared();
        yaw2 += ey * ey;
        n_err += 1;
        if t >= 1.0 {
            max_err = max_err.max(e.norm());
        }
        if tick % 100 == 0 {
            eprintln!(
                "t {t:5.2} mode {:?} truth ({:.2}, {:.2}, {:.1} deg) err {:.3} m {:.2} deg \
                 cmd ({:.2}, {:.2}, {:.2}) loc {:?}",
                out.mode,
                robot.pose.x,
                robot.pose.y,
                robot.pose.yaw.to_degrees(),
                e.norm(),
                ey.to_degrees(),
                out.cmd_vel.vx,
                out.cmd_vel.vy,
                out.cmd_vel.wz,
                stack.localizer_status()
            );
        }
        match out.mode {
            Mode::Succeeded => break,
            Mode::Aborted => {
                aborted = true;
                eprintln!("ABORTED: {:?}", out.abort_cause);
                break;
            }
            _ => {}
        }
        // The robot tracks the command over the tick; the IMU sees the change of body velocity
        // spread over the tick, plus the centripetal term, on top of gravity.
        let v0 = robot.vel;
        robot.step(&out.cmd_vel, dt);
        let v1 = robot.vel;
        let w = v1.wz;
        let accel = [
            (v1.vx - v0.vx) / dt - w * v1.vy,
            (v1.vy - v0.vy) / dt + w * v1.vx,
            GRAVITY,
        ];
        for k in 0..imu_per_tick {
            let s = ImuSample {
                stamp: t + (k + 1) as f64 * dt / imu_per_tick as f64,
                gyro: [0.0, 0.0, w],
                accel,
            };
            stack.on_imu(&imu_noise.apply(&s, &mut rng));
        }
        // Wheel rates of a body moving at (vx, wz): wheel i's centre moves forward at
        // vx - wz * y_i (side-steps are the legs' business, not the wheels').
        let mut velocity = [0.0; NUM_JOINTS];
        for (i, c) in centres.iter().enumerate() {
            velocity[NUM_LEG_JOINTS + i] = (v1.vx - w * c[1]) / r_eff;
        }
        stack.on_joint_states(&JointStates {
            stamp: t + dt,
            position: q,
            velocity,
            wheel_contact: Some([true; 4]),
        });
        let (o, a) = clearance(&robot.pose);
        min_obs = min_obs.min(o);
        min_any = min_any.min(a);
        max_lateral = max_lateral.max(robot.pose.y.abs());
    }
    let st = stack.localizer_stats();
    Run {
        final_mode: stack.mode(),
        aborted,
        time_s,
        final_distance: robot.pose.distance(&goal),
        min_clearance_obstacle: min_obs,
        min_clearance_any: min_any,
        loc_rmse: (err2 / n_err.max(1) as f64).sqrt(),
        loc_max_after_1s: max_err,
        yaw_rmse_deg: (yaw2 / n_err.max(1) as f64).sqrt().to_degrees(),
        max_lateral,
        frames: st.frames,
        trusted: st.trusted_frames,
        corrections: st.corrections,
        losses: st.losses,
        relocalizations: st.relocalizations,
        odometry_applied: st.odometry_applied,
        odometry_refused: st.odometry_refused,
        integrated,
        mean_mppi_ms: stack.mean_mppi_ms(),
        transitions: stack
            .events()
            .iter()
            .map(|e| (e.to, e.time_s, e.reason.clone()))
            .collect(),
    }
}

/// Prints the figures and checks what every navigation run must show.
fn check(name: &str, r: &Run, wall: Instant) {
    eprintln!("{name}: {r:#?}");
    eprintln!(
        "{name}: {:?} in {:.1} s; true final distance {:.3} m; loc RMSE {:.4} m (max after 1 s \
         {:.3} m, yaw RMSE {:.2} deg); min clearance {:.3} m to the obstacle ({:.3} m to any \
         box); MPPI {:.2} ms; {:.1} s wall",
        r.final_mode,
        r.time_s,
        r.final_distance,
        r.loc_rmse,
        r.loc_max_after_1s,
        r.yaw_rmse_deg,
        r.min_clearance_obstacle,
        r.min_clearance_any,
        r.mean_mppi_ms,
        wall.elapsed().as_secs_f64()
    );
    assert!(!r.aborted, "{name}: aborted: {r:?}");
    assert_eq!(r.final_mode, Mode::Succeeded, "{name}: {r:?}");
    // Navigating all the way: no recovery behaviour, no relocalisation, no abort.
    assert!(
        r.transitions.iter().all(|(m, _, _)| *m == Mode::Succeeded),
        "{name}: {:?}",
        r.transitions
    );
    assert!(r.time_s < 30.0, "{name}: {r:?}");
    assert!(r.final_distance < 0.35, "{name}: {r:?}");
    assert!(
        r.min_clearance_obstacle > ROBOT_RADIUS && r.min_clearance_any > ROBOT_RADIUS,
        "{name}: {r:?}"
    );
    assert!(r.max_lateral > 0.5, "{name}: went round the box: {r:?}");
    assert!(r.loc_rmse < 0.1, "{name}: {r:?}");
    assert!(r.loc_max_after_1s < 0.1, "{name}: {r:?}");
    assert!(r.yaw_rmse_deg < 2.0, "{name}: {r:?}");
    assert_eq!((r.losses, r.relocalizations), (0, 0), "{name}: {r:?}");
    assert!(
        r.trusted * 10 >= r.frames * 9 && r.corrections * 10 >= r.frames * 9,
        "{name}: {r:?}"
    );
    assert!(r.integrated * 10 >= r.frames * 9, "{name}: live map: {r:?}");
}

/// Locked legs (the tracker cannot side-step; the rotation shim turns the robot towards the path)
/// with leg-wheel odometry: the wheels report all of the body's motion, so depth, IMU and
/// odometry all agree.
#[test]
fn stack_localizes_itself_and_reaches_the_goal_round_a_box() {
    let wall = Instant::now();
    let cfg = StackConfig {
        localizer: LocalizerConfig::default(),
        live_map: true,
        omnidirectional: false,
        odometry: OdometryConfig {
            enabled: true,
            ..OdometryConfig::default()
        },
        ..StackConfig::default()
    };
    let r = run(cfg, 7, 40.0);
    check("unicycle + odometry", &r, wall);
    assert!(r.odometry_applied > 500 && r.odometry_refused == 0, "{r:?}");
}

/// The side-stepping tracker on depth + IMU alone (odometry off: the synthetic wheels could not
/// report a side-step).
#[test]
fn omnidirectional_stack_on_depth_and_imu_reaches_the_goal() {
    let wall = Instant::now();
    let cfg = StackConfig {
        localizer: LocalizerConfig::default(),
        live_map: true,
        omnidirectional: true,
        odometry: OdometryConfig {
            enabled: false,
            ..OdometryConfig::default()
        },
        ..StackConfig::default()
    };
    let r = run(cfg, 11, 40.0);
    check("omnidirectional, depth + IMU", &r, wall);
    assert_eq!(r.odometry_applied, 0, "{r:?}");
}

#[test]
fn stack_refuses_inconsistent_use() {
    let robot = RobotConfig::default();
    let dm = DistanceMap2D::new([-1.0, -1.0], 0.05, 40, 40, 10.0);
    let costmap = quadwheel_map::costmap::inflate(&dm, None, &Default::default());
    let external = PriorMap {
        sdf: None,
        live_map: None,
        slice: &dm,
        costmap: &costmap,
        inflation: None,
    };
    let pose = Isometry3::translation(0.0, 0.0, robot.nominal_base_height());

    // Depth on a stack whose pose comes from outside.
    let mut ext =
        NavStack::with_external_pose(StackConfig::default(), robot.clone(), external, pose, 1)
            .expect("external stack");
    let img = DepthImage {
        intrinsics: camera(),
        depth: vec![1.0; 160 * 120],
        stamp: 0.0,
    };
    let e = ext
        .on_depth(&img)
        .expect_err("depth on an external-pose stack");
    assert!(matches!(e, StackError::Source(_)), "{e:?}");
    eprintln!("on_depth (external): {e}");
    assert!(ext.on_pose(pose, Twist::ZERO, true).is_ok());

    // A localizer without the prior map's distance field.
    let loc = quadwheel_loc::Localizer::new(LocalizerConfig::default(), pose).expect("localizer");
    let e = NavStack::new(
        StackConfig::default(),
        robot.clone(),
        external,
        PoseSource::Localizer(Box::new(loc)),
        1,
    )
    .err()
    .expect("a localizer stack without a distance field");
    assert!(matches!(e, StackError::Source(_)), "{e:?}");
    eprintln!("localizer without sdf: {e}");

    // A pose from outside on a stack that localizes itself.
    let map = VoxelMap::new(MapConfig::default());
    let with_sdf = PriorMap {
        sdf: Some(&map),
        ..external
    };
    let mut own =
        NavStack::with_localizer(StackConfig::default(), robot.clone(), with_sdf, pose, 1)
            .expect("localizer stack");
    let e = own
        .on_pose(pose, Twist::ZERO, true)
        .expect_err("on_pose on a localizer stack");
    assert!(matches!(e, StackError::Source(_)), "{e:?}");
    eprintln!("on_pose (localizer): {e}");

    // Settings out of range, named.
    for (field, cfg) in [
        (
            "local_map_size",
            StackConfig {
                local_map_size: f64::NAN,
                ..StackConfig::default()
            },
        ),
        (
            "local_map_size",
            StackConfig {
                local_map_size: -1.0,
                ..StackConfig::default()
            },
        ),
        (
            "odometry.std_floor",
            StackConfig {
                odometry: OdometryConfig {
                    std_floor: 0.0,
                    ..OdometryConfig::default()
                },
                ..StackConfig::default()
            },
        ),
    ] {
        let e = NavStack::with_external_pose(cfg, robot.clone(), external, pose, 1)
            .err()
            .expect("refused");
        assert!(matches!(e, StackError::Config(_)), "{e:?}");
        assert!(e.to_string().contains(field), "`{e}` names {field}");
        eprintln!("{field}: {e}");
    }
    // The localizer's own settings are checked too, naming the field.
    let mut bad = StackConfig::default();
    bad.localizer.max_position_std = f64::NAN;
    let e = NavStack::with_localizer(bad, robot, with_sdf, pose, 1)
        .err()
        .expect("refused");
    assert!(matches!(e, StackError::Localizer(_)), "{e:?}");
    assert!(e.to_string().contains("max_position_std"), "{e}");
    eprintln!("localizer.max_position_std: {e}");
}
