//! Physics tests of the robot in MuJoCo (the foundation issue's required tests).
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use quadwheel_sim::terrain::TileShape;
use quadwheel_sim::{
    Ground, JointTargets, PhysicsConfig, SimWorld, Terrain, TerrainConfig, TerrainKind,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The built-in robot on `terrain`, default physics.
fn terrain_world(terrain: &Terrain) -> SimWorld {
    SimWorld::new(
        RobotConfig::default(),
        Ground::Terrain(terrain.clone()),
        PhysicsConfig::default(),
    )
    .expect("world")
}

fn flat_world() -> SimWorld {
    let mut tc = TerrainConfig::default();
    tc.columns = vec![TerrainKind::Flat];
    tc.rows = 1;
    terrain_world(&Terrain::generate(&tc))
}

fn default_targets(robot: &RobotConfig) -> JointTargets {
    let q = robot.default_joint_pos();
    JointTargets {
        leg_pos: std::array::from_fn(|i| q[i]),
        wheel_vel: [0.0; 4],
        wheel_hold: None,
    }
}

#[test]
fn holds_default_pose_on_flat_ground() {
    let world = flat_world();
    let mut sim = world.make_sim().unwrap();
    let h = world.robot.nominal_base_height();
    sim.set_pose(
        [2.0, 2.0, h + 0.01],
        [1.0, 0.0, 0.0, 0.0],
        &world.robot.default_joint_pos(),
    );
    // Legs at the default pose, wheels braked where they are (a parked robot).
    let mut t = default_targets(&world.robot);
    t.wheel_hold = Some([0.0; 4]);
    // Let it settle for 1 s, then it must hold within 2 cm for 5 s.
    for _ in 0..50 {
        assert!(sim.control_step(&t));
    }
    let mut worst = 0.0f64;
    for _ in 0..250 {
        assert!(sim.control_step(&t));
        worst = worst.max((sim.base_pos()[2] - h).abs());
    }
    eprintln!(
        "nominal {h:.3} m, final {:.3} m, worst deviation {worst:.4} m, q {:?} pos {:?}",
        sim.base_pos()[2],
        sim.joint_pos(),
        sim.base_pos()
    );
    assert!(
        worst < 0.02,
        "base height deviates {worst} m from nominal {h}"
    );
    assert_eq!(sim.contacts.feet_in_contact(), 4);
    assert!(sim.projected_gravity()[2] < -0.99);
}

#[test]
fn torques_never_exceed_caps() {
    let world = flat_world();
    let mut sim = world.make_sim().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    sim.set_pose(
        [2.0, 2.0, 0.5],
        [1.0, 0.0, 0.0, 0.0],
        &world.robot.default_joint_pos(),
    );
    let caps = world.robot.torque_limits();
    for _ in 0..300 {
        let t = JointTargets {
            leg_pos: std::array::from_fn(|_| rng.gen_range(-3.0..3.0)),
            wheel_vel: std::array::from_fn(|_| rng.gen_range(-50.0..50.0)),
            wheel_hold: None,
        };
        assert!(sim.control_step(&t));
        for i in 0..NUM_JOINTS {
            assert!(
                sim.torques[i].abs() <= caps[i] + 1e-12,
                "joint {i}: {} > {}",
                sim.torques[i],
                caps[i]
            );
        }
        // What MuJoCo applied equals what we commanded (the motor ctrlrange is the same cap).
        let applied = sim.physics.qfrc_actuator();
        for i in 0..NUM_JOINTS {
            let a = applied[sim.index.joint_dof[i]];
            assert!(a.abs() <= caps[i] + 1e-9, "applied joint {i}: {a}");
        }
    }
}

fn random_quat(rng: &mut ChaCha8Rng) -> [f64; 4] {
    // Uniform over rotations (Shoemake).
    let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
    let tau = std::f64::consts::TAU;
    [
        (1.0 - u1).sqrt() * (tau * u2).sin(),
        (1.0 - u1).sqrt() * (tau * u2).cos(),
        u1.sqrt() * (tau * u3).sin(),
        u1.sqrt() * (tau * u3).cos(),
    ]
}

#[test]
fn dropped_from_two_metres_settles_on_every_terrain() {
    let mut tc = TerrainConfig::default();
    tc.columns = vec![
        TerrainKind::Flat,
        TerrainKind::Slope,
        TerrainKind::StairsUp,
        TerrainKind::StairsDown,
        TerrainKind::Discrete,
        TerrainKind::Rough,
        TerrainKind::SlopePyramid,
        TerrainKind::SlopePit,
    ];
    tc.rows = 3;
    let terrain = Terrain::generate(&tc);
    let world = terrain_world(&terrain);
    let mut sim = world.make_sim().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let limits = world.robot.joint_limits();
    for tile in &terrain.tiles {
        let (x, y) = (
            tile.center[0] + rng.gen_range(-0.5..0.5),
            tile.center[1] + rng.gen_range(-0.5..0.5),
        );
        let z = terrain.height_at(x, y) + 2.0;
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|i| {
            let [lo, hi] = limits[i];
            if lo.is_finite() {
                rng.gen_range(lo..hi)
            } else {
                0.0
            }
        });
        sim.set_pose([x, y, z], random_quat(&mut rng), &q);
        let t = JointTargets {
            leg_pos: std::array::from_fn(|i| q[i]),
            wheel_vel: [0.0; 4],
            wheel_hold: None,
        };
        for _ in 0..150 {
            assert!(
                sim.control_step(&t),
                "unstable on {:?} row {}",
                tile.kind,
                tile.row
            );
        }
        let v = sim.base_lin_vel_world();
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let zb = sim.base_pos()[2];
        assert!(
            zb.is_finite() && zb > terrain.height_at(sim.base_pos()[0], sim.base_pos()[1]) - 0.05,
            "fell through {:?}",
            tile.kind
        );
        let sloped = matches!(
            tile.kind,
            TerrainKind::Slope | TerrainKind::SlopePyramid | TerrainKind::SlopePit
        );
        assert!(
            speed < 1.0 || sloped,
            "{:?} still moving at {speed} m/s",
            tile.kind
        );
    }
}

/// A sim of `terrain` with the robot parked far off it, for ray casts at the ground.
fn ground_probe(terrain: &Terrain) -> quadwheel_sim::RobotSim {
    let world = terrain_world(terrain);
    let mut sim = world.make_sim().unwrap();
    sim.set_pose(
        [50.0, 50.0, 0.5],
        [1.0, 0.0, 0.0, 0.0],
        &world.robot.default_joint_pos(),
    );
    sim
}

/// Height of the first surface a ray cast straight down from (x, y, from_z) meets.
fn ray_height(sim: &mut quadwheel_sim::RobotSim, x: f64, y: f64, from_z: f64) -> f64 {
    let (mut dist, mut gid) = ([0.0f64; 1], [0i32; 1]);
    sim.physics
        .multi_ray([x, y, from_z], &[0.0, 0.0, -1.0], &mut dist, &mut gid, 20.0);
    from_z - dist[0]
}

#[test]
fn stairs_and_blocks_have_the_heights_their_difficulty_asks_for() {
    let tc = TerrainConfig::default();
    for d in [0.0, 0.5, 1.0] {
        let t = Terrain::single(&tc, TerrainKind::StairsUp, d);
        let mut sim = ground_probe(&t);
        let TileShape::Stairs { step_height, .. } = &t.tiles[0].shape else {
            panic!("not stairs")
        };
        let want = tc.min_step_height + d * (tc.max_step_height - tc.min_step_height);
        assert!((step_height - want).abs() < 1e-12);
        // Cast rays down at the centre of the first two steps: the difference is one step height.
        let probe = |sim: &mut quadwheel_sim::RobotSim, x: f64| ray_height(sim, x, 0.0, 10.0);
        let x1 = tc.tile_size / 2.0 - 0.5 * tc.step_width;
        let x2 = x1 - tc.step_width;
        let (h1, h2) = (probe(&mut sim, x1), probe(&mut sim, x2));
        assert!((h1 - want).abs() < 1e-6, "first step {h1} vs {want}");
        assert!(
            (h2 - h1 - want).abs() < 1e-6,
            "second step rise {} vs {want}",
            h2 - h1
        );
        // The terrain's own height function agrees with the ray cast.
        assert!((t.height_at(x2, 0.0) - h2).abs() < 1e-6);
    }
    let t = Terrain::single(&tc, TerrainKind::Discrete, 1.0);
    let mut sim = ground_probe(&t);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut max_h = 0.0f64;
    for _ in 0..400 {
        let (x, y) = (rng.gen_range(-1.9..1.9), rng.gen_range(-1.9..1.9));
        let h = ray_height(&mut sim, x, y, 5.0);
        assert!(
            (h - t.height_at(x, y)).abs() < 1e-6,
            "ray {h} vs height function {} at ({x}, {y})",
            t.height_at(x, y)
        );
        max_h = max_h.max(h);
    }
    assert!(
        max_h <= tc.max_block_height + 1e-9 && max_h > 0.5 * tc.max_block_height,
        "block heights up to {max_h}"
    );
}

#[test]
fn slope_pyramids_and_pits_in_mujoco_are_their_height_function() {
    // Isaac Lab's sloped sub-terrains at 45 deg: the heightfield MuJoCo collides with is the surface
    // `height_at` gives, on the grid's points (between them MuJoCo's
    // triangles and our bilinear blend differ only across a cell's diagonal).
    let tc = TerrainConfig {
        tile_size: 8.0,
        slope_platform: Some(2.0),
        slope_border: Some(0.25),
        ..TerrainConfig::default()
    };
    for kind in [TerrainKind::SlopePyramid, TerrainKind::SlopePit] {
        let t = Terrain::single(&tc, kind, 1.0);
        let mut sim = ground_probe(&t);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..300 {
            let x = f64::from(rng.gen_range(-39i32..=39)) * 0.1;
            let y = f64::from(rng.gen_range(-39i32..=39)) * 0.1;
            let h = ray_height(&mut sim, x, y, 5.0);
            assert!(
                (h - t.height_at(x, y)).abs() < 2e-3,
                "{kind:?}: ray {h} vs height function {} at ({x}, {y})",
                t.height_at(x, y)
            );
            (lo, hi) = (lo.min(h), hi.max(h));
        }
        // 2.75 m faces at 45 deg: the platform 2.75 m above the border (pyramid) or below the rim (pit).
        assert!(
            lo.abs() < 2e-3 && (hi - 2.75).abs() < 2e-3,
            "{kind:?}: heights {lo}..{hi}"
        );
        let (centre, rim) = (t.height_at(0.0, 0.0), t.height_at(3.9, -3.9));
        match kind {
            TerrainKind::SlopePyramid => assert!(centre > 2.74 && rim.abs() < 1e-9),
            _ => assert!(centre.abs() < 1e-9 && rim > 2.74),
        }
    }
}

#[test]
fn height_scan_matches_known_heights() {
    let tc = TerrainConfig::default();
    let t = Terrain::single(&tc, TerrainKind::Slope, 0.5);
    let ground = Ground::Terrain(t);
    let cfg = quadwheel_sim::sensors::HeightScanConfig::default();
    let mut out = vec![0.0f32; cfg.len()];
    assert_eq!(out.len(), 187);
    let base = [0.0, 0.0, 3.0];
    quadwheel_sim::sensors::height_scan(&cfg, &ground, base, 0.0, &mut out);
    // A 22.5 degree ramp along +x through the tile: the scan's first and last x rows differ by 1.6 * tan(22.5 deg).
    let want = 1.6 * 22.5f64.to_radians().tan();
    let got = out[0] - out[out.len() - 1];
    assert!(
        (got as f64 - want).abs() < 1e-4,
        "scan rise {got} vs {want}"
    );
}

#[test]
fn same_seed_same_trajectory_with_one_and_two_threads() {
    let world = flat_world();
    let run = |threads: usize| -> Vec<f64> {
        let pool = quadwheel_sim::vec::thread_pool(threads);
        let mut envs: Vec<(quadwheel_sim::RobotSim, ChaCha8Rng)> = (0..4)
            .map(|i| {
                let mut s = world.make_sim().unwrap();
                s.set_pose(
                    [2.0, 2.0, 0.45],
                    [1.0, 0.0, 0.0, 0.0],
                    &world.robot.default_joint_pos(),
                );
                (s, ChaCha8Rng::seed_from_u64(100 + i))
            })
            .collect();
        let mut out = vec![0.0f64; 4 * 3];
        for _ in 0..1000 {
            quadwheel_sim::vec::par_for_each(&pool, &mut envs, &mut out, 3, |_, (sim, rng), o| {
                let t = JointTargets {
                    leg_pos: std::array::from_fn(|i| {
                        sim.robot.default_joint_pos()[i] + rng.gen_range(-0.3..0.3)
                    }),
                    wheel_vel: std::array::from_fn(|_| rng.gen_range(-5.0..5.0)),
                    wheel_hold: None,
                };
                sim.control_step(&t);
                o.copy_from_slice(&sim.base_pos());
            });
        }
        out
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b, "trajectories differ between 1 and 2 threads");
    assert!(a.iter().all(|v| v.is_finite()));
}

#[test]
fn a_users_own_robot_mjcf_is_loaded_and_a_wrong_one_refused_by_name() {
    let robot = RobotConfig::default();
    let dir = std::env::temp_dir().join(format!("qw-user-mjcf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A user's file: here the generated body, with its trunk made heavier (a different robot).
    let body = quadwheel_robot::mjcf::robot_body_xml(&robot, 0.45)
        .replace(r#"mass="6.500000""#, r#"mass="8.000000""#);
    let good = dir.join("robot_body.xml");
    std::fs::write(&good, &body).unwrap();
    let ground = Ground::Terrain(Terrain::single(
        &TerrainConfig::default(),
        TerrainKind::Flat,
        0.0,
    ));
    let world = SimWorld::with_user_mjcf(
        robot.clone(),
        &good,
        ground.clone(),
        PhysicsConfig::default(),
    )
    .unwrap();
    let mut sim = world.make_sim().unwrap();
    sim.set_pose(
        [0.0, 0.0, 0.42],
        [1.0, 0.0, 0.0, 0.0],
        &robot.default_joint_pos(),
    );
    let t = default_targets(&robot);
    for _ in 0..100 {
        assert!(sim.control_step(&t));
    }
    assert_eq!(sim.contacts.feet_in_contact(), 4);
    let bad = dir.join("bad.xml");
    std::fs::write(
        &bad,
        body.replace(r#"name="RR_knee""#, r#"name="rr_knee""#)
            .replace(r#"name="imu""#, r#"name="imu0""#),
    )
    .unwrap();
    let e = SimWorld::with_user_mjcf(robot, &bad, ground, PhysicsConfig::default())
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("RR_knee") && e.contains("`imu`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn imu_reads_gravity_at_rest_with_its_noise_model() {
    let world = flat_world();
    let mut sim = world.make_sim().unwrap();
    let h = world.robot.nominal_base_height();
    sim.set_pose(
        [2.0, 2.0, h + 0.01],
        [1.0, 0.0, 0.0, 0.0],
        &world.robot.default_joint_pos(),
    );
    let mut t = default_targets(&world.robot);
    t.wheel_hold = Some([0.0; 4]);
    for _ in 0..100 {
        sim.control_step(&t);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let imu = quadwheel_sim::sensors::ImuSensor::new(
        quadwheel_sim::sensors::ImuNoiseConfig::default(),
        &mut rng,
    );
    let (gb, ab) = imu.biases();
    let n = 2000;
    let (mut gm, mut am) = ([0.0f64; 3], [0.0f64; 3]);
    for _ in 0..n {
        let (g, a) = imu.read(&sim, &mut rng);
        for k in 0..3 {
            gm[k] += g[k] / n as f64;
            am[k] += a[k] / n as f64;
        }
    }
    // At rest: the accelerometer reads +g on z (specific force), the gyro ~0, each plus its bias.
    assert!((am[2] - (9.81 + ab[2])).abs() < 0.05, "accel z {}", am[2]);
    for k in 0..3 {
        assert!(
            (gm[k] - gb[k]).abs() < 0.01,
            "gyro {k}: {} vs bias {}",
            gm[k],
            gb[k]
        );
    }
}

#[test]
fn a_nan_or_a_huge_velocity_is_unstable_though_mujoco_resets_the_state() {
    let world = flat_world();
    let mut sim = world.make_sim().unwrap();
    let h = world.robot.nominal_base_height();
    let q = world.robot.default_joint_pos();
    let t = default_targets(&world.robot);
    let z = sim.index.root_qpos + 2;
    sim.set_pose([2.0, 2.0, h + 0.01], [1.0, 0.0, 0.0, 0.0], &q);
    assert!(sim.control_step(&t) && sim.is_stable());
    // A NaN base height: MuJoCo resets the state to the model's default (finite, at rest), which
    // is still unstable, and stays so over later steps.
    sim.physics.qpos_mut()[z] = f64::NAN;
    assert!(!sim.control_step(&t));
    assert!(
        sim.physics.qpos().iter().all(|v| v.is_finite()),
        "MuJoCo reset it"
    );
    assert!(!sim.is_stable());
    assert!(!sim.control_step(&t), "unstable until the next set_pose");
    sim.set_pose([2.0, 2.0, h + 0.01], [1.0, 0.0, 0.0, 0.0], &q);
    assert!(sim.control_step(&t), "a new pose clears it");
    // A huge velocity (beyond MuJoCo's 1e10, so it resets).
    sim.physics.qvel_mut()[0] = 1e12;
    assert!(!sim.control_step(&t));
    assert!(!sim.is_stable());
}
