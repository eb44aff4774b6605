//! Recovery task tests: the clearance test, the reward table and the pose dataset.
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use quadwheel_robot::RobotConfig;
use quadwheel_tasks::poses::{DropConfig, PoseDataset};
use quadwheel_tasks::recovery::{
    clearance, reward_terms, HoldBreaks, RecoveryConfig, RecoveryTrainConfig, REWARD_TERMS,
};

fn small_config() -> RecoveryTrainConfig {
    let mut c = RecoveryTrainConfig::default();
    c.terrain.rows = 2;
    c
}

/// The robot set down in its default pose on the first (flat) tile and held there for 50 control
/// steps: (sim, h*, default joint positions, the holding targets, the tile's centre).
fn stood_on_the_first_tile() -> (
    quadwheel_sim::RobotSim,
    f64,
    [f64; 16],
    quadwheel_sim::JointTargets,
    [f64; 2],
) {
    let cfg = small_config();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let mut sim = world.make_sim().unwrap();
    let h = world.robot.nominal_base_height();
    let q = world.robot.default_joint_pos();
    let quadwheel_sim::Ground::Terrain(t) = world.ground.as_ref() else {
        panic!()
    };
    let c = t.tiles[0].center;
    sim.set_pose([c[0], c[1], h + 0.01], [1.0, 0.0, 0.0, 0.0], &q);
    let targets = quadwheel_sim::JointTargets {
        leg_pos: std::array::from_fn(|i| q[i]),
        wheel_vel: [0.0; 4],
        wheel_hold: Some([0.0; 4]),
    };
    for _ in 0..50 {
        sim.control_step(&targets);
    }
    (sim, h, q, targets, c)
}

/// `success_max_lin_vel` / `success_max_ang_vel`: a still stand passes the gated test; the same pose
/// with the base moving up at 1 m/s (a leap through the clearance band) or spinning at 2 rad/s passes
/// the paper's test but not the gated one; off (0), the gate changes nothing.
#[test]
fn the_speed_gate_fails_a_pass_through_the_test_and_keeps_a_still_stand() {
    let (mut sim, h, q, _, _) = stood_on_the_first_tile();
    let mut gated = RecoveryConfig::default();
    gated.success_max_lin_vel = 0.5;
    gated.success_max_ang_vel = 1.0;
    let paper = RecoveryConfig::default();
    assert!(paper.success_test(&sim, h) && clearance(&sim, h, 0.1).1);
    assert!(gated.success_test(&sim, h), "a still stand passes the gate");
    assert_eq!(gated.success_test_failures(&sim, h), HoldBreaks::default());
    let (qpos, qvel) = sim.state();
    for (index, speed) in [(2, 1.0), (5, 2.0)] {
        let mut v = qvel.clone();
        v[index] = speed;
        sim.set_state(&qpos, &v).unwrap();
        assert!(
            paper.success_test(&sim, h),
            "the paper's test ignores speed (qvel[{index}] = {speed})"
        );
        assert!(
            !gated.success_test(&sim, h),
            "the gate fails a moving base (qvel[{index}] = {speed})"
        );
        let terms = reward_terms(&sim, [0.0, 0.0], &[0.0; 16], &[0.0; 16], h, &gated, &q);
        assert_eq!(terms[6], 0.0, "no r_standing for a pass through the test");
        let speed_only = HoldBreaks {
            speed: 1,
            ..HoldBreaks::default()
        };
        assert_eq!(gated.success_test_failures(&sim, h), speed_only);
        assert_eq!(paper.success_test_failures(&sim, h), HoldBreaks::default());
    }
}

#[test]
fn r_base_displacement_counts_the_distance_from_the_start_beyond_the_free_radius() {
    let (sim, h, q, _, _) = stood_on_the_first_tile();
    let p = sim.base_pos();
    let mut cfg = RecoveryConfig::default();
    assert_eq!(REWARD_TERMS[7], "r_base_displacement");
    assert_eq!(
        cfg.rewards.base_displacement, 0.0,
        "not in the paper's table: off"
    );
    let at = |start: [f64; 2], cfg: &RecoveryConfig| {
        reward_terms(&sim, start, &[0.0; 16], &[0.0; 16], h, cfg, &q)[7]
    };
    // Started where it stands: nothing. 0.29 m away, inside the 0.3 m free radius: nothing.
    assert_eq!(at([p[0], p[1]], &cfg), 0.0);
    assert_eq!(at([p[0] - 0.29, p[1]], &cfg), 0.0);
    // 0.6 m and 0.8 m away (1.0 m): 1.0 - 0.3 = 0.7 m beyond the free radius.
    let d = at([p[0] - 0.6, p[1] + 0.8], &cfg);
    assert!((d - 0.7).abs() < 1e-9, "r_base_displacement = {d}");
    cfg.rewards.displacement_free = 0.0;
    let d = at([p[0] - 0.6, p[1] + 0.8], &cfg);
    assert!((d - 1.0).abs() < 1e-9, "no free radius: {d}");
}

#[test]
fn standing_robot_passes_the_clearance_test_and_a_fallen_one_does_not() {
    let (mut sim, h, q, t, centre) = stood_on_the_first_tile();
    let paper = RecoveryConfig::default();
    let (c, ok) = clearance(&sim, h, 0.1);
    assert!(
        ok,
        "standing robot: c = {c:?}, feet {}",
        sim.contacts.feet_in_contact()
    );
    let terms = reward_terms(&sim, [0.0, 0.0], &[0.0; 16], &[0.0; 16], h, &paper, &q);
    assert_eq!(terms[6], 1.0, "r_standing fires when standing");
    assert!(
        (terms[4] - 1.0).abs() < 0.01,
        "r_orientation = exp(0) upright: {}",
        terms[4]
    );
    assert!(
        terms[5] > 0.5,
        "r_joint_track high in the (PD-sagged) default pose: {}",
        terms[5]
    );
    // Upside down: no success, no standing bonus, orientation term exp(-2).
    sim.set_pose([centre[0], centre[1], 0.3], [0.0, 1.0, 0.0, 0.0], &q);
    for _ in 0..50 {
        sim.control_step(&t);
    }
    let (_, ok) = clearance(&sim, h, 0.1);
    assert!(!ok);
    let f = paper.success_test_failures(&sim, h);
    assert_eq!((f.orientation, f.speed), (1, 0), "upside down: {f:?}");
    let terms = reward_terms(&sim, [0.0, 0.0], &[0.0; 16], &[0.0; 16], h, &paper, &q);
    assert_eq!(terms[6], 0.0);
    assert!((terms[4] - (-2.0f64).exp()).abs() < 0.02, "{}", terms[4]);
    assert_eq!(terms[5], 0.0, "joint tracking is gated on g_bz < -3/4");
}

#[test]
fn pose_dataset_round_trips_resumes_and_refuses_foreign_files() {
    let cfg = small_config();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("qw-poses-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("p.qwposes");
    let empty = PoseDataset {
        header: PoseDataset::new_header(&world, 5).unwrap(),
        poses: vec![],
    };
    let drop = DropConfig::default();
    let a = PoseDataset::collect(&world, &drop, empty.clone(), 24, &path, 2, &|_| {}).unwrap();
    assert_eq!(a.poses.len(), 24);
    let loaded = PoseDataset::load(&path, &world).unwrap();
    assert_eq!(loaded.poses, a.poses);
    // Settled and fallen-ish: every pose is finite and at rest.
    for p in &a.poses {
        assert!(p.qpos.iter().chain(&p.qvel).all(|v| v.is_finite()));
        let speed = (p.qvel[0].powi(2) + p.qvel[1].powi(2) + p.qvel[2].powi(2)).sqrt();
        assert!(speed < 0.1, "pose not settled: {speed} m/s");
    }
    // Resume: 12 then on to 24 gives the same poses as one run of 24... with 1 thread.
    let path2 = dir.join("q.qwposes");
    let half = PoseDataset::collect(&world, &drop, empty, 12, &path2, 1, &|_| {}).unwrap();
    let resumed = PoseDataset::collect(
        &world,
        &drop,
        PoseDataset::load(&path2, &world).unwrap(),
        24,
        &path2,
        1,
        &|_| {},
    )
    .unwrap();
    assert_eq!(half.poses[..], resumed.poses[..12]);
    // Truncated file refused.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(dir.join("t.qwposes"), &bytes[..bytes.len() - 10]).unwrap();
    let e = PoseDataset::load(&dir.join("t.qwposes"), &world)
        .unwrap_err()
        .to_string();
    assert!(e.contains("truncated"), "{e}");
    // Another robot refused.
    let mut other = RobotConfig::default();
    other.trunk.mass += 1.0;
    let w2 = cfg.world(other).unwrap();
    let e = PoseDataset::load(&path, &w2).unwrap_err().to_string();
    assert!(e.contains("robot"), "{e}");
    // A header from before the `source` field reads as drops; a set source survives the round trip.
    assert_eq!(loaded.header.source, "drops");
    let mut json = serde_json::to_value(&loaded.header).unwrap();
    json.as_object_mut().unwrap().remove("source");
    let old: quadwheel_tasks::poses::PoseHeader = serde_json::from_value(json).unwrap();
    assert_eq!(old.source, "drops");
    let mut pf = a.clone();
    pf.header.source = "push-falls".into();
    pf.save(&dir.join("pf.qwposes")).unwrap();
    let back = PoseDataset::load(&dir.join("pf.qwposes"), &world).unwrap();
    assert_eq!(back.header.source, "push-falls");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reset_sampler_draws_failing_tiles_more_often_and_keeps_a_uniform_share() {
    use quadwheel_tasks::poses::Pose;
    use quadwheel_tasks::recovery::ResetSampler;
    use rand::SeedableRng;
    let cfg = small_config();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let pose = |tile| Pose {
        tile,
        qpos: vec![],
        qvel: vec![],
    };
    // 100 poses on tile 0, 100 on tile 1.
    let poses = PoseDataset {
        header: PoseDataset::new_header(&world, 0).unwrap(),
        poses: (0..200)
            .map(|i| pose(if i < 100 { 0 } else { 1 }))
            .collect(),
    };
    let count_tile1 = |s: &ResetSampler| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        (0..4000).filter(|_| s.sample(&mut rng, 200) >= 100).count() as f64 / 4000.0
    };
    // Uniform (the paper's): half the draws on each tile, whatever the success rates.
    let mut uniform = ResetSampler::new(&poses, 2, 0.0);
    for _ in 0..200 {
        uniform.record(0, true, 0.05);
        uniform.record(1, false, 0.05);
    }
    let u = count_tile1(&uniform);
    assert!((u - 0.5).abs() < 0.03, "uniform share on tile 1: {u}");
    // Weighted half and half: tile 0 always succeeds, tile 1 always fails, so tile 1 gets the whole
    // weighted half and its uniform quarter: ~75 %.
    let mut weighted = ResetSampler::new(&poses, 2, 0.5);
    for _ in 0..200 {
        weighted.record(0, true, 0.05);
        weighted.record(1, false, 0.05);
    }
    assert!(weighted.tile_success[0] > 0.99 && weighted.tile_success[1] < 0.01);
    // The sampler's weights are refreshed by the env after each step; refresh them here.
    let weighted = ResetSampler::with_success(&poses, 2, 0.5, weighted.tile_success.clone());
    let w = count_tile1(&weighted);
    assert!((w - 0.75).abs() < 0.03, "weighted share on tile 1: {w}");
}

#[test]
fn pose_weighting_draws_failed_and_slow_poses_in_proportion_to_regret_squared() {
    use quadwheel_tasks::poses::Pose;
    use quadwheel_tasks::recovery::{ResetSampler, UNSEEN_POSE_WEIGHT};
    use rand::SeedableRng;
    let cfg = small_config();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let poses = PoseDataset {
        header: PoseDataset::new_header(&world, 0).unwrap(),
        poses: (0..100)
            .map(|_| Pose {
                tile: 0,
                qpos: vec![],
                qvel: vec![],
            })
            .collect(),
    };
    // The whole share per pose: pose 0 failed, pose 1 succeeded at half the episode, pose 2 at a
    // tenth; the other 97 were never tried.
    let mut s = ResetSampler::new(&poses, 1, 0.0).with_pose_weighting(1.0);
    s.record_pose(0, false, 0.3);
    s.record_pose(1, true, 0.5);
    s.record_pose(2, true, 0.1);
    s.update_cdf();
    let (w0, w1, w2) = (1.0, 0.25, 0.01);
    assert_eq!((s.pose_weight(0), s.pose_weight(1)), (w0, w1));
    assert!((s.pose_weight(2) - w2).abs() < 1e-12);
    assert_eq!(s.pose_weight(50), UNSEEN_POSE_WEIGHT);
    let total = w0 + w1 + w2 + 97.0 * UNSEEN_POSE_WEIGHT;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let n = 40_000;
    let mut counts = [0usize; 3];
    for _ in 0..n {
        let i = s.sample(&mut rng, 100);
        if i < 3 {
            counts[i] += 1;
        }
    }
    for (i, w) in [w0, w1, w2].iter().enumerate() {
        let expect = w / total;
        let got = counts[i] as f64 / n as f64;
        assert!(
            (got - expect).abs() < 0.15 * expect + 0.002,
            "pose {i}: {got} vs {expect}"
        );
    }
    // A share of 0 draws uniformly whatever the record.
    let mut u = ResetSampler::new(&poses, 1, 0.0);
    u.record_pose(0, false, 0.0);
    u.update_cdf();
    let zeros = (0..n).filter(|_| u.sample(&mut rng, 100) == 0).count() as f64 / n as f64;
    assert!(
        (zeros - 0.01).abs() < 0.003,
        "uniform share of pose 0: {zeros}"
    );
}

/// A config with 1 s episodes and no observation noise, its world, and a one-pose dataset: a
/// settled stand in the default pose on the first (flat) tile.
fn standing_start() -> (
    RecoveryTrainConfig,
    quadwheel_sim::SimWorld,
    std::sync::Arc<PoseDataset>,
) {
    use quadwheel_tasks::poses::Pose;
    let mut cfg = small_config();
    cfg.task.episode_s = 1.0;
    cfg.task.noise.enabled = false;
    let world = cfg.world(RobotConfig::default()).unwrap();
    let mut sim = world.make_sim().unwrap();
    let (h, q) = (
        world.robot.nominal_base_height(),
        world.robot.default_joint_pos(),
    );
    let quadwheel_sim::Ground::Terrain(terrain) = world.ground.as_ref() else {
        panic!("terrain world")
    };
    let c = terrain.tiles[0].center;
    sim.set_pose([c[0], c[1], h + 0.01], [1.0, 0.0, 0.0, 0.0], &q);
    let hold = quadwheel_sim::JointTargets {
        leg_pos: std::array::from_fn(|i| q[i]),
        wheel_vel: [0.0; 4],
        wheel_hold: None,
    };
    for _ in 0..50 {
        sim.control_step(&hold);
    }
    assert!(clearance(&sim, h, 0.1).1, "the start state stands");
    let (qpos, qvel) = sim.state();
    let poses = std::sync::Arc::new(PoseDataset {
        header: PoseDataset::new_header(&world, 1).unwrap(),
        poses: vec![Pose {
            tile: 0,
            qpos,
            qvel,
        }],
    });
    (cfg, world, poses)
}

/// `success_hold_s`: the episode of a robot standing from its first tick ends as a success on the
/// hold's last tick, not the first; its time to success is the first tick's, and r_standing is paid
/// on each of the hold's ticks. With no hold (the paper's test) it ends on the first tick.
#[test]
fn a_held_success_ends_after_the_hold_and_pays_r_standing_each_tick() {
    use quadwheel_rl::{StepResult, VecEnv};
    use quadwheel_tasks::recovery::RecoveryEnv;
    let (cfg, world, poses) = standing_start();
    let dt = world.physics.control_dt();
    let standing_bonus = cfg.task.rewards.standing
        * if cfg.task.rewards.scale_by_dt {
            dt
        } else {
            1.0
        };
    for (hold_s, ticks) in [(0.0, 1u32), (5.0 * dt, 5)] {
        let mut task = cfg.task.clone();
        task.success_hold_s = hold_s;
        let mut env = RecoveryEnv::new(task, world.clone(), poses.clone(), 1, 1, 3).unwrap();
        let actions = vec![0.0; env.layout().action_dim()];
        let mut out = StepResult::new(1);
        let mut ended = None;
        for _ in 0..20 {
            out.episodes.clear();
            env.step(&actions, &mut out);
            if let Some(ep) = out.episodes.first() {
                ended = Some(ep.clone());
                break;
            }
        }
        let ep = ended.expect("the episode ends");
        assert_eq!(ep.success, Some(true), "hold {hold_s}");
        assert_eq!(
            ep.length, ticks,
            "hold {hold_s}: ends on the hold's last tick"
        );
        let time = *ep.extras.last().unwrap() as f64;
        assert!(
            (time - dt).abs() < 1e-6,
            "hold {hold_s}: time {time}, the first tick's"
        );
        let bonus = ep.extras[6] as f64;
        let paid = standing_bonus * ticks as f64;
        assert!(
            (bonus - paid).abs() < 1e-4,
            "hold {hold_s}: r_standing {bonus}, paid on each of {ticks} ticks ({paid})"
        );
    }
}

/// `success_hold_curriculum`: the hold starts at one tick and grows a tick at a time, at most every
/// `HOLD_CURRICULUM_MIN_EPISODES` episodes, while the success rate is above the share, to the full hold.
#[test]
fn the_hold_curriculum_lengthens_the_hold_a_tick_at_a_time() {
    use quadwheel_rl::{StepResult, VecEnv};
    use quadwheel_tasks::recovery::{RecoveryEnv, HOLD_CURRICULUM_MIN_EPISODES};
    let (mut cfg, world, poses) = standing_start();
    let dt = world.physics.control_dt();
    cfg.task.success_hold_s = 4.0 * dt;
    cfg.task.success_hold_curriculum = 0.5;
    let n = 16;
    let mut env = RecoveryEnv::new(cfg.task.clone(), world, poses, n, 2, 3).unwrap();
    assert_eq!(env.hold_ticks, 1);
    let actions = vec![0.0; n * env.layout().action_dim()];
    let mut out = StepResult::new(n);
    let (mut episodes, mut steps_at) = (0u64, vec![(1u32, 0u64)]);
    for _ in 0..2000 {
        env.step(&actions, &mut out);
        for ep in &out.episodes {
            assert_eq!(ep.success, Some(true), "a stand succeeds at every hold");
        }
        episodes += out.episodes.len() as u64;
        if env.hold_ticks != steps_at.last().unwrap().0 {
            steps_at.push((env.hold_ticks, episodes));
        }
        if env.hold_ticks == 4 {
            break;
        }
    }
    let ticks: Vec<u32> = steps_at.iter().map(|s| s.0).collect();
    assert_eq!(ticks, [1, 2, 3, 4], "{steps_at:?}");
    // (counted per step of all envs: up to n episodes end in the step of a change)
    for w in steps_at.windows(2) {
        assert!(
            w[1].1 - w[0].1 + n as u64 >= HOLD_CURRICULUM_MIN_EPISODES,
            "{steps_at:?}"
        );
    }
    // A checkpoint carries the curriculum's step.
    let state = env.save_state().unwrap();
    let (cfg2, world2, poses2) = standing_start();
    let mut task = cfg2.task.clone();
    task.success_hold_s = cfg.task.success_hold_s;
    task.success_hold_curriculum = 0.5;
    let mut again = RecoveryEnv::new(task, world2, poses2, n, 2, 3).unwrap();
    again.load_state(&state).unwrap();
    assert_eq!(again.hold_ticks, 4);
}

/// With a hold, a training episode ends at its first streak: a robot thrown upwards from a stand
/// passes the test on its first tick and is airborne on the next, and that ends the episode as a
/// failure (terminal, not a time-out) with one tick of r_standing.
#[test]
fn a_streak_that_breaks_ends_the_training_episode_as_a_failure() {
    use quadwheel_rl::{StepResult, VecEnv};
    use quadwheel_tasks::recovery::RecoveryEnv;
    let (mut cfg, world, poses) = standing_start();
    let dt = world.physics.control_dt();
    cfg.task.success_hold_s = 5.0 * dt;
    let mut thrown = (*poses).clone();
    thrown.poses[0].qvel[2] = 1.5; // the free joint's vertical velocity, m/s
    let mut env = RecoveryEnv::new(
        cfg.task.clone(),
        world,
        std::sync::Arc::new(thrown),
        1,
        1,
        3,
    )
    .unwrap();
    let actions = vec![0.0; env.layout().action_dim()];
    let mut out = StepResult::new(1);
    for tick in 1..=20u32 {
        env.step(&actions, &mut out);
        if let Some(ep) = out.episodes.first() {
            assert_eq!(ep.success, Some(false));
            assert!(out.dones[0] && !out.time_outs[0], "a terminal failure");
            assert!(
                tick < 5,
                "ended on tick {tick}, before the hold could complete"
            );
            let standing = cfg.task.rewards.standing
                * if cfg.task.rewards.scale_by_dt {
                    dt
                } else {
                    1.0
                };
            assert!(
                ep.extras[6] as f64 > 0.5 * standing,
                "the streak's ticks were paid"
            );
            return;
        }
    }
    panic!("the episode did not end on a broken streak");
}

/// The robot standing on the first tile, as a record.
fn standing_record(world: &quadwheel_sim::SimWorld) -> quadwheel_tasks::poses::Pose {
    let mut sim = world.make_sim().unwrap();
    let quadwheel_sim::Ground::Terrain(t) = world.ground.as_ref() else {
        panic!()
    };
    let c = t.tiles[0].center;
    let h = world.robot.nominal_base_height();
    sim.set_pose(
        [c[0], c[1], h + 0.01],
        [1.0, 0.0, 0.0, 0.0],
        &world.robot.default_joint_pos(),
    );
    let (qpos, qvel) = sim.state();
    quadwheel_tasks::poses::Pose {
        tile: 0,
        qpos,
        qvel,
    }
}

#[test]
fn a_corrupt_pose_record_is_refused_naming_the_file_record_field_and_value() {
    use quadwheel_tasks::poses::Pose;
    let cfg = small_config();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("qw-bad-poses-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = standing_record(&world);
    let ix = world.index.clone();
    let (r, hip) = (ix.root_qpos, ix.joint_qpos[0]);
    let nan_field = [format!("qpos[{}] is NaN", r + 2)];
    let nan_field = [nan_field[0].as_str()];
    type Corrupt = Box<dyn Fn(&mut Pose)>;
    let cases: Vec<(&str, Corrupt, &[&str])> = vec![
        (
            "nan",
            Box::new(move |p| p.qpos[r + 2] = f64::NAN),
            &nan_field,
        ),
        (
            "quat",
            Box::new(move |p| p.qpos[r + 3] = 0.9),
            &["base quaternion", "norm 0.9 "],
        ),
        (
            "joint",
            Box::new(move |p| p.qpos[hip] = 3.0),
            &["joint FL_hip_abduction", "is 3 rad", "outside its limits"],
        ),
        (
            "height",
            Box::new(move |p| p.qpos[r + 2] = 1e12),
            &["base height", "is 1000000000000 m"],
        ),
        (
            "speed",
            Box::new(|p| p.qvel[3] = -5e3),
            &["qvel[3] is -5000"],
        ),
        (
            "tile",
            Box::new(|p| p.tile = 999),
            &["tile is 999", "has 10 tiles"],
        ),
    ];
    for (name, corrupt, want) in cases {
        let mut bad = good.clone();
        corrupt(&mut bad);
        let mut d = PoseDataset {
            header: PoseDataset::new_header(&world, 0).unwrap(),
            poses: vec![good.clone(), bad, good.clone()],
        };
        d.header.count = 3;
        let path = dir.join(format!("{name}.qwposes"));
        d.save(&path).unwrap();
        let e = PoseDataset::load(&path, &world).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()), "{name}: {e}");
        assert!(e.contains("record 1:"), "{name}: {e}");
        for w in want {
            assert!(e.contains(w), "{name}: `{w}` not in {e}");
        }
    }
    // The good records load.
    let d = PoseDataset {
        header: PoseDataset::new_header(&world, 0).unwrap(),
        poses: vec![good.clone()],
    };
    let mut d = d;
    d.header.count = 1;
    d.save(&dir.join("good.qwposes")).unwrap();
    PoseDataset::load(&dir.join("good.qwposes"), &world).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trial_whose_simulation_goes_unstable_is_a_sim_unstable_failure() {
    use quadwheel_tasks::recovery::{
        recovery_layout, run_recovery_trials, summarise_recovery, EvalStarts, RecoveryEvalOptions,
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = RecoveryTrainConfig::from_file(&root.join("configs/recovery.toml")).unwrap();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let policy = quadwheel_rl::policy::Policy::load(
        &root.join("policies/recovery.safetensors"),
        &recovery_layout(&cfg.task),
    )
    .unwrap();
    // Standing: the policy succeeds at once. The same with a NaN base height (MuJoCo resets the
    // robot to its spawn pose, standing) or a huge velocity: unstable, a failure.
    let good = standing_record(&world);
    let mut nan = good.clone();
    nan.qpos[world.index.root_qpos + 2] = f64::NAN;
    let mut fast = good.clone();
    fast.qvel[world.index.root_dof] = 1e12;
    let starts = [good, nan, fast];
    let rows = run_recovery_trials(
        &world,
        &cfg.task,
        EvalStarts::Poses(&starts),
        &policy,
        RecoveryEvalOptions {
            name: "unstable",
            trials: 3,
            seed: 0,
            threads: 1,
            hold_s: 0.2,
        },
        quadwheel_tasks::shard::Shard::ALL,
        &|_| {},
    )
    .unwrap();
    let o: Vec<_> = rows.records.iter().map(|r| r.outcome.unwrap()).collect();
    assert!(o[0].success && !o[0].sim_unstable, "{:?}", o[0]);
    for r in &o[1..] {
        assert!(!r.success && r.sim_unstable && !r.held, "{r:?}");
    }
    let row = summarise_recovery(&rows);
    assert_eq!((row.trials, row.sim_unstable), (3, 2));
    assert!((row.success_rate - 1.0 / 3.0).abs() < 1e-12);
    let json = serde_json::to_value(&row).unwrap();
    assert_eq!(json["sim_unstable"], 2);
}
