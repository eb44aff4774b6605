//! Regression guards on the policies shipped in `policies/` (fixed seeds, measured thresholds).

use quadwheel_eval::nav_policy::PolicyTracker;
use quadwheel_eval::nav_tracker::VelocityTracker;
use quadwheel_robot::RobotConfig;
use quadwheel_sim::{Ground, PhysicsConfig, SimWorld, Terrain, TerrainConfig, TerrainKind};
use quadwheel_tasks::locomotion::LocomotionTrainConfig;
use quadwheel_tasks::recovery::{
    evaluate_recovery, recovery_layout, RecoveryEvalOptions, RecoveryTrainConfig,
};
use std::path::Path;

fn repo(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

/// The shipped locomotion policy (fixed noise seed 7) and a sim of the built-in robot standing on a
/// 40 m flat tile.
fn locomotion_on_flat_ground() -> (PolicyTracker, quadwheel_sim::RobotSim, RobotConfig) {
    let cfg = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).unwrap();
    let robot = RobotConfig::default();
    let tracker = quadwheel_eval::nav_policy::load_tracker(
        &repo("policies/locomotion.safetensors"),
        &cfg.task,
        &robot,
        Some(7),
    )
    .unwrap();
    let tc = TerrainConfig {
        tile_size: 40.0,
        ..TerrainConfig::default()
    };
    let world = SimWorld::new(
        robot.clone(),
        Ground::Terrain(Terrain::single(&tc, TerrainKind::Flat, 0.0)),
        PhysicsConfig::default(),
    )
    .unwrap();
    let mut sim = world.make_sim().unwrap();
    sim.set_pose(
        [0.0, 0.0, robot.nominal_base_height() + 0.02],
        [1.0, 0.0, 0.0, 0.0],
        &robot.default_joint_pos(),
    );
    (tracker, sim, robot)
}

/// The shipped locomotion policy follows a 0.5 m/s forward command on flat ground after 2 s, within
/// the locomotion issue's 0.1 m/s (fixed seed). Measured at shipping (iteration 3600): 0.578 m/s.
#[test]
fn shipped_locomotion_policy_follows_half_a_metre_per_second() {
    let (mut tracker, mut sim, _) = locomotion_on_flat_ground();
    let mut vx = Vec::new();
    for step in 0..150 {
        let t = tracker.targets(&sim, [0.5, 0.0, 0.0]);
        assert!(sim.control_step(&t));
        if step >= 100 {
            vx.push(sim.base_lin_vel()[0]);
        }
    }
    let mean = vx.iter().sum::<f64>() / vx.len() as f64;
    assert!(
        (mean - 0.5).abs() < 0.1,
        "mean vx {mean:.3} m/s over 2-3 s for a 0.5 m/s command"
    );
}

/// The shipped recovery policy on fresh flat-ground drops (fixed seed), with the success test held
/// 0.2 s (configs/recovery-held-eval.toml): it must stand, not pass the paper's one-tick test on the
/// way up (the drop-tuned 4050 passed that on 100 % of flat drops and held 0.2 s on none). A
/// regression guard, not the paper's target (see the recovery issue for that).
#[test]
fn shipped_recovery_policy_regression_guard() {
    let cfg = RecoveryTrainConfig::from_file(&repo("configs/recovery-held-eval.toml")).unwrap();
    assert!(cfg.task.success_hold_s >= 0.2);
    let world = cfg.world(RobotConfig::default()).unwrap();
    let policy = quadwheel_rl::policy::Policy::load(
        &repo("policies/recovery.safetensors"),
        &recovery_layout(&cfg.task),
    )
    .unwrap();
    let row = evaluate_recovery(
        &world,
        &cfg.task,
        &cfg.drop,
        &[TerrainKind::Flat],
        &policy,
        RecoveryEvalOptions {
            name: "flat",
            trials: 200,
            seed: 11,
            threads: 2,
            hold_s: 0.0,
        },
        &|_| {},
    )
    .unwrap();
    eprintln!(
        "flat: {:.1}% over {} trials, mean time {:.2} s",
        100.0 * row.success_rate,
        row.trials,
        row.mean_time_s
    );
    assert!(
        row.trials >= 180,
        "only {} of 200 drops settled",
        row.trials
    );
    assert!(
        row.success_rate >= RECOVERY_FLOOR,
        "flat success {:.3} below the shipped floor {RECOVERY_FLOOR}",
        row.success_rate
    );
    // The success test includes the orientation part, so every success was upright by then.
    assert!(
        row.mean_upright_s > 0.0 && row.mean_upright_s <= row.mean_time_s,
        "mean time to upright {:.3} s, to success {:.3} s",
        row.mean_upright_s,
        row.mean_time_s
    );
    // Flat ground has no relief: every start falls in the split's first (level) bin.
    let level = &row.by_start_relief[0];
    assert_eq!((level.lo, level.trials), (0.0, row.trials));
    assert_eq!(level.success_rate, row.success_rate);
}

/// The issue's own guard is 85 % (on the one-tick test); held 0.2 s, the shipped settled-run 3000: 99.5 % of
/// these 196 settled drops of 200 (seed 11), mean 0.80 s (iteration 1225, `policies/recovery-nav.safetensors`: 99.5 %, 1.10 s).
const RECOVERY_FLOOR: f64 = 0.85;

/// Push-falls: the shipped locomotion policy walks, a push throws the robot over, and the state at the
/// supervisor's fall test is kept (deterministic per attempt); the shipped recovery policy stands the
/// robot up from those. Measured when written: 98.7 % of 1,000 such states (seed 99, 1.28 s mean);
/// here 60 states of seed 5, floor 85 % (the settled-run 3000: 100 %, 1.38 s).
#[test]
fn push_fall_states_are_falls_and_the_shipped_recovery_policy_gets_up_from_them() {
    use quadwheel_eval::push_falls::{push_fall_once, PushFallConfig};
    use quadwheel_tasks::recovery::{evaluate_recovery_from, EvalStarts};
    let cfg = RecoveryTrainConfig::from_file(&repo("configs/recovery.toml")).unwrap();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let loco = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).unwrap();
    let mut walker = quadwheel_eval::nav_policy::load_tracker(
        &repo("policies/locomotion.safetensors"),
        &loco.task,
        &world.robot,
        Some(5),
    )
    .unwrap();
    let pcfg = PushFallConfig::default();
    let mut sim = world.make_sim().unwrap();
    let mut poses = Vec::new();
    let mut attempts = 0;
    while poses.len() < 60 && attempts < 120 {
        if let Some(p) = push_fall_once(&mut sim, &world, &mut walker, &pcfg, 5, attempts) {
            // the supervisor's fall test holds at the kept state
            assert!(
                sim.projected_gravity()[2] > pcfg.fall_gravity_z || sim.contacts.trunk_contact,
                "attempt {attempts}: kept a state that is no fall"
            );
            poses.push(p);
        }
        attempts += 1;
    }
    assert!(
        poses.len() >= 60,
        "{} states from {attempts} pushes",
        poses.len()
    );
    // the same attempt gives the same state, whatever ran before it
    let again = push_fall_once(&mut sim, &world, &mut walker, &pcfg, 5, 0);
    let first = push_fall_once(&mut sim, &world, &mut walker, &pcfg, 5, 0);
    assert_eq!(again, first);
    let policy = quadwheel_rl::policy::Policy::load(
        &repo("policies/recovery.safetensors"),
        &recovery_layout(&cfg.task),
    )
    .unwrap();
    let row = evaluate_recovery_from(
        &world,
        &cfg.task,
        EvalStarts::Poses(&poses),
        &policy,
        RecoveryEvalOptions {
            name: "push-falls",
            trials: poses.len(),
            seed: 0,
            threads: 2,
            hold_s: 0.0,
        },
        &|_| {},
    )
    .unwrap();
    eprintln!(
        "push-falls: {:.1}% of {}, mean {:.2} s, travel {:.2} m",
        100.0 * row.success_rate,
        row.trials,
        row.mean_time_s,
        row.mean_travel_m
    );
    assert_eq!(row.trials, poses.len());
    assert!(row.success_rate >= 0.85, "{:.3}", row.success_rate);
}

/// Leg-wheel odometry (`quadwheel_robot::odometry`) against the simulator's base velocity while the
/// shipped locomotion policy drives forward, turns, and its legs pump at a trot's 2 Hz (the nav
/// eval's shake), contacts from the simulator. Measured here: RMSE 0.068 / 0.025 / 0.022 m/s (x / y /
/// z) against 0.86 / 0.09 / 0.11 m/s RMS of motion, 0.017 m/s forward on the 82 % of ticks whose wheels
/// agree within 5 cm/s, reading 1.4 % high there (the calibration of `WheelOdometryConfig`); 99.3 %
/// or more of the errors within two of `velocity_std(0.03, 1.5)` on every axis (the localizer's
/// measurement model).
#[test]
fn leg_wheel_odometry_follows_the_simulated_base_velocity() {
    use quadwheel_eval::nav_tracker::ShakeTracker;
    use quadwheel_robot::odometry::leg_wheel_odometry;
    let (mut policy, mut sim, robot) = locomotion_on_flat_ground();
    let dt = PhysicsConfig::default().control_dt();
    let mut tracker = ShakeTracker::new(&mut policy, 0.08, 2.0, dt);
    let (mut se, mut motion, mut within, mut n) = ([0.0; 3], [0.0; 3], [0usize; 3], 0usize);
    let (mut se_agree, mut n_agree) = (0.0, 0usize);
    let (mut scale_num, mut scale_den) = (0.0, 0.0);
    for step in 0..300 {
        // 0-2 s forward 0.8 m/s, 2-4 s forward 0.5 m/s turning 0.8 rad/s, 4-6 s forward 1.2 m/s.
        let cmd = match step {
            0..=99 => [0.8, 0.0, 0.0],
            100..=199 => [0.5, 0.0, 0.8],
            _ => [1.2, 0.0, 0.0],
        };
        let t = tracker.targets(&sim, cmd);
        assert!(sim.control_step(&t));
        if step < 25 {
            continue; // settling onto the wheels
        }
        let Some(o) = leg_wheel_odometry(
            &robot,
            &sim.joint_pos(),
            &sim.joint_vel(),
            sim.base_ang_vel(),
            sim.projected_gravity(),
            sim.contacts.foot_contact,
        ) else {
            continue;
        };
        let v = sim.base_lin_vel();
        let std = o.velocity_std(0.03, 1.5);
        for k in 0..3 {
            let e = o.velocity[k] - v[k];
            se[k] += e * e;
            motion[k] += v[k] * v[k];
            within[k] += (e.abs() < 2.0 * std[k]) as usize;
        }
        if o.spread[0] < 0.05 {
            se_agree += (o.velocity[0] - v[0]).powi(2);
            n_agree += 1;
            scale_num += o.velocity[0] * v[0];
            scale_den += v[0] * v[0];
        }
        n += 1;
    }
    assert!(n > 250, "an estimate on {n} of 275 ticks");
    let rmse = se.map(|s| (s / n as f64).sqrt());
    let rms_motion = motion.map(|s| (s / n as f64).sqrt());
    let within = within.map(|w| w as f64 / n as f64);
    let agree = (se_agree / n_agree.max(1) as f64).sqrt();
    eprintln!(
        "odometry RMSE {rmse:.4?} m/s, motion {rms_motion:.3?} m/s RMS, within 2 std {within:.3?}, \
         forward {agree:.4} m/s on {n_agree} of {n} ticks that agree, reading {:.4} of the truth there",
        scale_num / scale_den.max(1e-9)
    );
    assert!(rms_motion[0] > 0.5, "the policy drove: {rms_motion:?}");
    assert!(
        rmse[0] < 0.1 && rmse[1] < 0.05 && rmse[2] < 0.05,
        "RMSE {rmse:?} m/s"
    );
    assert!(
        agree < 0.03 && n_agree * 10 > 7 * n,
        "{agree} m/s on {n_agree} of {n}"
    );
    assert!(
        within.iter().all(|w| *w > 0.97),
        "within two std: {within:?}"
    );
}
