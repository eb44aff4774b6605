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

/// The shipped locomotion policy follows a 0.5 m/s forward command on flat ground after 2 s, within
/// the locomotion issue's 0.1 m/s (fixed seed). Measured at shipping (iteration 3600): 0.578 m/s.
#[test]
fn shipped_locomotion_policy_follows_half_a_metre_per_second() {
    let cfg = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).unwrap();
    let robot = RobotConfig::default();
    let mut tracker = PolicyTracker::load(
        &repo("policies/locomotion.safetensors"),
        cfg.task.clone(),
        &robot,
        7,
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
}

/// The issue's own guard is 85 % (on the one-tick test); held 0.2 s, the shipped settled-run 3000: 99.5 % of
/// these 196 settled drops of 200 (seed 11), mean 0.80 s (1225, shipped in session 10: 99.5 %, 1.10 s).
const RECOVERY_FLOOR: f64 = 0.85;

/// Push-falls: the shipped locomotion policy walks, a push throws the robot over, and the state at the
/// supervisor's fall test is kept (deterministic per attempt); the shipped recovery policy stands the
/// robot up from those. Measured when written: 98.7 % of 1,000 such states (seed 99, 1.28 s mean);
/// here 60 states of seed 5, floor 85 % (session 11, the settled-run 3000: 100 %, 1.38 s).
#[test]
fn push_fall_states_are_falls_and_the_shipped_recovery_policy_gets_up_from_them() {
    use quadwheel_eval::push_falls::{push_fall_once, PushFallConfig};
    use quadwheel_tasks::recovery::{evaluate_recovery_from, EvalStarts};
    let cfg = RecoveryTrainConfig::from_file(&repo("configs/recovery.toml")).unwrap();
    let world = cfg.world(RobotConfig::default()).unwrap();
    let loco = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).unwrap();
    let mut walker = PolicyTracker::load(
        &repo("policies/locomotion.safetensors"),
        loco.task,
        &world.robot,
        5,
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
