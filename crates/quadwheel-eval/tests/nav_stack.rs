//! End-to-end checks of the navigation glue on the default world: prior map, localization
//! evaluation, and a short A-to-B navigation trial with the wheel tracker. One prior map is built
//! and shared by all tests (the survey is the slow part).

use std::sync::OnceLock;

use quadwheel_eval::localization::{eval_localization, LocalizationEvalConfig};
use quadwheel_eval::mapbuild::{
    build_prior_map, footprint_distance, MapBuildConfig, MapBuildReport,
};
use quadwheel_eval::nav::{eval_nav, eval_nav_trials, NavEvalConfig};
use quadwheel_eval::nav_tracker::WheelTracker;
use quadwheel_map::costmap::LETHAL;
use quadwheel_map::VoxelMap;
use quadwheel_robot::{RobotConfig, World};
use quadwheel_tasks::locomotion::LocomotionTrainConfig;

fn prior() -> &'static (VoxelMap, MapBuildReport) {
    static MAP: OnceLock<(VoxelMap, MapBuildReport)> = OnceLock::new();
    MAP.get_or_init(|| {
        build_prior_map(&World::default_world(), &MapBuildConfig::default()).expect("map builds")
    })
}

#[test]
fn prior_map_marks_obstacles_and_walls() {
    let world = World::default_world();
    let (map, report) = prior();
    eprintln!("{report:?}");
    assert!(report.frames > 100, "{report:?}");
    let cm = map.global_costmap();
    // Points just inside each box's footprint edge (all four sides) are lethal, its centre is
    // never free (the interior of a solid box is unobserved: unknown or lethal).
    for b in &world.boxes {
        let (s, c) = b.yaw.sin_cos();
        let (hx, hy) = (b.size[0] / 2.0 - 0.03, b.size[1] / 2.0 - 0.03);
        let (mut lethal, mut n) = (0, 0);
        for k in 0..400 {
            let u = k as f64 / 100.0; // 4 sides, 100 points each
            let f = u.fract() * 2.0 - 1.0;
            let (lx, ly) = match k / 100 {
                0 => (hx, f * hy),
                1 => (-hx, f * hy),
                2 => (f * hx, hy),
                _ => (f * hx, -hy),
            };
            let (x, y) = (b.center[0] + c * lx - s * ly, b.center[1] + s * lx + c * ly);
            if cm.world_to_cell(x, y).is_some() {
                n += 1;
                lethal += (cm.at_world(x, y) == LETHAL) as usize;
            }
        }
        let frac = lethal as f64 / n.max(1) as f64;
        eprintln!("box {:?}: {frac:.3} of {n} edge points lethal", b.center);
        assert!(
            frac > 0.9,
            "box at {:?}: only {frac} of its footprint edge is lethal",
            b.center
        );
        assert_ne!(
            cm.at_world(b.center[0], b.center[1]),
            0,
            "box centre {:?} is free",
            b.center
        );
    }
    // Free space far from every box (> inflation radius) is free: no phantom obstacles.
    let mut free = 0;
    let mut checked = 0;
    for cy in 0..cm.height {
        for cx in 0..cm.width {
            let (x, y) = cm.cell_center(cx, cy);
            let d = world
                .boxes
                .iter()
                .map(|b| footprint_distance(b, x, y))
                .fold(f64::INFINITY, f64::min);
            if d > 1.0 && x > -1.5 && x < 15.5 && y.abs() < 2.5 {
                checked += 1;
                free += (cm.get(cx, cy) == 0) as usize;
            }
        }
    }
    let frac = free as f64 / checked.max(1) as f64;
    eprintln!("free fraction far from boxes: {frac:.4} of {checked}");
    assert!(frac > 0.99, "only {frac} of far cells are free");
}

#[test]
fn localization_eval_fused_beats_vision() {
    let world = World::default_world();
    let (map, _) = prior();
    let mut tracker =
        quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let cfg = LocalizationEvalConfig {
        duration_s: 8.0,
        ..LocalizationEvalConfig::default()
    };
    let t0 = std::time::Instant::now();
    let r = eval_localization(&world, map, &mut tracker, &cfg, 1, 7).expect("eval runs");
    eprintln!(
        "{} in {:.1}s",
        serde_json::to_string(&r).unwrap_or_default(),
        t0.elapsed().as_secs_f64()
    );
    assert!(r.frames >= 70, "{r:?}");
    assert!(r.distance_m > 2.5, "{r:?}");
    assert!(r.rmse_fused_m < 0.05, "{r:?}");
    assert!(r.rmse_fused_m <= r.rmse_vision_m, "{r:?}");
}

#[test]
fn nav_eval_reaches_the_goal_with_the_wheel_tracker() {
    let world = World::default_world();
    let (map, _) = prior();
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let cfg = NavEvalConfig::default();
    let t0 = std::time::Instant::now();
    let r = eval_nav(&world, map, &tracker, None, &cfg, 1, false, 3).expect("eval runs");
    eprintln!(
        "{} in {:.1}s",
        serde_json::to_string(&r).unwrap_or_default(),
        t0.elapsed().as_secs_f64()
    );
    for t in &r.per_trial {
        eprintln!(
            "trial {}: success {} {:?} t {:.1}s final {:.2} m loc rmse {:.3} max {:.3} replans {} modes {:?}",
            t.trial, t.success, t.failure, t.time_s, t.final_distance_m, t.loc_rmse_m, t.loc_max_error_m, t.replans, t.modes
        );
    }
    let worst = r.per_trial[0]
        .loc_error
        .iter()
        .copied()
        .fold([0.0, 0.0], |a, b| if b[1] > a[1] { b } else { a });
    eprintln!(
        "worst localization error {:.3} m at t {:.1} s",
        worst[1], worst[0]
    );
    assert_eq!(
        r.success_rate,
        1.0,
        "{}",
        serde_json::to_string(&r).unwrap_or_default()
    );
    assert!(r.mean_time_s < 50.0, "{}", r.mean_time_s);
    assert!(
        r.per_trial[0].loc_max_error_m < 0.25 && r.loc_rmse_m < 0.06,
        "{:?}",
        r.per_trial[0].loc_max_error_m
    );
}

#[test]
fn push_topples_the_robot_and_without_a_recovery_policy_the_trial_fails() {
    let world = World::default_world();
    let (map, _) = prior();
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let r = eval_nav(
        &world,
        map,
        &tracker,
        None,
        &NavEvalConfig::default(),
        1,
        true,
        5,
    )
    .expect("eval runs");
    let t = &r.per_trial[0];
    eprintln!(
        "push: {:?} failure {:?} t {:.1}s modes {:?}",
        t.pushed_at_s, t.failure, t.time_s, t.modes
    );
    assert!(t.pushed_at_s.is_some());
    assert_eq!(r.falls, 1, "the push must knock the robot over");
    assert_eq!(r.failures.fall_unrecovered, 1);
}

#[test]
fn pushed_trial_resumes_navigation_after_recovery() {
    let world = World::default_world();
    let (map, _) = prior();
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let rec =
        quadwheel_eval::nav::NavRecovery::Scripted(quadwheel_eval::nav::ScriptedStandUp::new(0));
    let r = eval_nav(
        &world,
        map,
        &tracker,
        Some(&rec),
        &NavEvalConfig::default(),
        1,
        true,
        5,
    )
    .expect("eval runs");
    let t = &r.per_trial[0];
    eprintln!(
        "{:?} t {:.1}s final {:.2} loc rmse {:.3} max {:.3} modes {:?}",
        t.failure, t.time_s, t.final_distance_m, t.loc_rmse_m, t.loc_max_error_m, t.modes
    );
    assert_eq!(r.falls, 1);
    assert_eq!(r.recoveries, 1);
    assert!(t.modes.iter().any(
        |m| m.from == quadwheel_nav::Mode::Relocalize && m.to == quadwheel_nav::Mode::Navigate
    ));
    assert_eq!(r.success_rate, 1.0, "{:?}", t.failure);
}

/// With a trained recovery policy (`QW_RECOVERY_POLICY` = policy file, `QW_RECOVERY_CONFIG` = its
/// training config TOML; or `QW_RECOVERY_CHECKPOINT` = a training checkpoint plus `QW_POSES` = the
/// pose dataset, exported to a policy first): pushed trials fall and are recovered.
#[test]
#[ignore = "needs a trained recovery policy (QW_RECOVERY_POLICY, QW_RECOVERY_CONFIG)"]
fn pushed_trial_recovers_with_the_recovery_policy() {
    use quadwheel_tasks::recovery::RecoveryTrainConfig;
    let config = std::env::var("QW_RECOVERY_CONFIG").expect("QW_RECOVERY_CONFIG");
    let train = RecoveryTrainConfig::from_file(std::path::Path::new(&config)).expect("config");
    let policy = match std::env::var("QW_RECOVERY_CHECKPOINT") {
        Ok(ckpt) => {
            use quadwheel_rl::trainer::{Trainer, TrainerOptions};
            let sw = train.world(RobotConfig::default()).expect("world");
            let poses = quadwheel_tasks::poses::PoseDataset::load(
                std::path::Path::new(&std::env::var("QW_POSES").expect("QW_POSES")),
                &sw,
            )
            .expect("poses");
            let env = quadwheel_tasks::recovery::RecoveryEnv::new(
                train.task.clone(),
                sw,
                std::sync::Arc::new(poses),
                train.num_envs,
                1,
                0,
            )
            .expect("env");
            let tr = Trainer::resume(
                env,
                std::path::Path::new(&ckpt),
                None,
                TrainerOptions { out_dir: None },
            )
            .expect("checkpoint");
            let out = std::env::temp_dir().join("qw_nav_recovery_policy.safetensors");
            tr.save_policy(&out).expect("export");
            out.display().to_string()
        }
        Err(_) => std::env::var("QW_RECOVERY_POLICY").expect("QW_RECOVERY_POLICY"),
    };
    let task = train.task;
    let rc = quadwheel_eval::nav::NavRecovery::Learned(Box::new(
        quadwheel_eval::nav_policy::load_recovery(
            std::path::Path::new(&policy),
            &task,
            &RobotConfig::default(),
            Some(0),
        )
        .expect("policy"),
    ));
    let world = World::default_world();
    let (map, _) = prior();
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let trials: usize = std::env::var("QW_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let r = eval_nav(
        &world,
        map,
        &tracker,
        Some(&rc),
        &NavEvalConfig::default(),
        trials,
        true,
        11,
    )
    .expect("eval runs");
    eprintln!("{}", serde_json::to_string(&r).unwrap_or_default());
    for t in &r.per_trial {
        eprintln!(
            "trial {}: {:?} t {:.1} recovered {} modes {:?}",
            t.trial, t.failure, t.time_s, t.recovered, t.modes
        );
    }
    assert_eq!(r.falls, trials);
    assert!(r.recoveries >= 1, "{}", r.recoveries);
}

/// The default-world figures (`QW_TRIALS`, default 10): navigation success and localization RMSE.
#[test]
#[ignore = "minutes: run with --ignored to measure"]
fn measure_default_world() {
    let world = World::default_world();
    let (map, _) = prior();
    let trials: usize = std::env::var("QW_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let mut tracker =
        quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let t0 = std::time::Instant::now();
    let mut lcfg = LocalizationEvalConfig::default();
    let ncfg = NavEvalConfig::default();
    if let Some(a) = std::env::var("QW_SHAKE").ok().and_then(|s| s.parse().ok()) {
        lcfg.shake.amplitude = a;
    }
    let l =
        eval_localization(&world, map, &mut tracker, &lcfg, trials.min(4), 1).expect("loc eval");
    eprintln!(
        "localization {} in {:.1}s",
        serde_json::to_string(&l).unwrap_or_default(),
        t0.elapsed().as_secs_f64()
    );
    let t0 = std::time::Instant::now();
    let r = eval_nav(&world, map, &tracker, None, &ncfg, trials, false, 1).expect("nav eval");
    eprintln!(
        "nav {} in {:.1}s",
        serde_json::to_string(&r).unwrap_or_default(),
        t0.elapsed().as_secs_f64()
    );
    for t in &r.per_trial {
        eprintln!(
            "  trial {} {:?} t {:.1} loc rmse {:.3} max {:.3}",
            t.trial, t.failure, t.time_s, t.loc_rmse_m, t.loc_max_error_m
        );
    }
    assert!(l.rmse_fused_m <= l.rmse_vision_m, "{l:?}");
    assert!(r.success_rate >= 0.9, "{}", r.success_rate);
}

/// A trial's result does not depend on the trials run before it: trial 1 run alone, by a tracker
/// that has already driven two trials, equals trial 1 of a two-trial run (the policy tracker's
/// observation noise restarts per trial). `quadwheel demo --trial N` relies on it to show one
/// trial of a long `eval nav`.
#[test]
fn a_nav_trial_run_alone_equals_the_same_trial_in_a_run() {
    let world = World::default_world();
    let (map, _) = prior();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let lcfg = LocomotionTrainConfig::from_file(&root.join("configs/locomotion.toml"))
        .expect("locomotion config");
    let tracker = quadwheel_policy::TrackerKind::Legged(Box::new(
        quadwheel_eval::nav_policy::load_tracker(
            &root.join("policies/locomotion.safetensors"),
            &lcfg.task,
            &RobotConfig::default(),
            Some(0),
        )
        .expect("locomotion policy"),
    ));
    let cfg = NavEvalConfig {
        time_limit_s: 4.0,
        ..NavEvalConfig::default()
    };
    let run = eval_nav(&world, map, &tracker, None, &cfg, 2, false, 0).expect("eval runs");
    let alone =
        eval_nav_trials(&world, map, &tracker, None, &cfg, 1..2, false, 0).expect("eval runs");
    let (a, b) = (&run.per_trial[1], &alone.per_trial[0]);
    assert_eq!(b.trial, 1);
    assert!(a.driven.len() >= 30, "{} poses recorded", a.driven.len());
    assert_eq!(a.driven, b.driven, "true trajectories differ");
    assert_eq!(a.loc_error, b.loc_error, "localization errors differ");
    assert_eq!(a.time_s, b.time_s);
    // And trial 1 is not trial 0 again (its start offset and noise are its own).
    assert_ne!(run.per_trial[0].driven, a.driven);
}

#[test]
fn a_nav_trial_whose_simulation_goes_unstable_is_a_sim_unstable_failure() {
    use quadwheel_eval::nav::FailureCause;
    let world = World::default_world();
    let (map, _) = prior();
    // NaN leg targets from the first control tick after the settle (the harness's gait shake with
    // a NaN amplitude): NaN torques, which MuJoCo warns of as a bad ctrl (and zeroes).
    let mut cfg = NavEvalConfig::default();
    cfg.shake.amplitude = f64::NAN;
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(&RobotConfig::default()));
    let r = eval_nav(&world, map, &tracker, None, &cfg, 1, false, 3).expect("eval runs");
    let t = &r.per_trial[0];
    assert!(!t.success, "{:?}", t.failure);
    assert_eq!(t.failure, Some(FailureCause::SimUnstable));
    assert!(
        t.time_s < 2.0,
        "the trial ends at the instability: {} s",
        t.time_s
    );
    assert_eq!((r.success_rate, r.failures.sim_unstable), (0.0, 1));
    let json = serde_json::to_value(r.failures).unwrap();
    assert_eq!(json["sim_unstable"], 1);
    assert_eq!(
        serde_json::to_value(t.failure).unwrap(),
        serde_json::json!("sim_unstable")
    );
}
