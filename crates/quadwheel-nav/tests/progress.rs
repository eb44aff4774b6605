//! The supervisor's progress checker (NAV2's `SimpleProgressChecker`): movement, not distance
//! to the goal, tells progress.

use quadwheel_nav::kinematic::{run_supervised_episode, EpisodeConfig};
use quadwheel_nav::mppi::MppiConfig;
use quadwheel_nav::planner::PlannerConfig;
use quadwheel_nav::scene::{BoxObstacle, IndoorScene};
use quadwheel_nav::supervisor::{
    LocalizationStatus, Mode, Supervisor, SupervisorConfig, SupervisorInput,
};
use quadwheel_nav::{Pose2D, Twist};

/// The supervisor's tick (50 Hz).
const DT: f64 = 0.02;

/// An upright, localised robot at `position`, 10 m from the goal, standing still.
fn input(t: f64, position: [f64; 2]) -> SupervisorInput {
    SupervisorInput {
        time_s: t,
        gravity_b: [0.0, 0.0, -1.0],
        trunk_contact: false,
        recovery_success: false,
        localization: LocalizationStatus::Ok,
        distance_to_goal: 10.0,
        position,
        velocity: Twist::ZERO,
        nav_command: Twist::new(0.5, 0.0, 0.0),
    }
}

/// The modes the supervisor switched to, NAVIGATE left out.
fn behaviours(s: &Supervisor) -> Vec<Mode> {
    s.events()
        .iter()
        .map(|e| e.to)
        .filter(|m| *m != Mode::Navigate)
        .collect()
}

#[test]
fn moving_away_from_the_goal_is_progress() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    // 0.5 m/s straight away from the goal for 20 s.
    for k in 0..=1000 {
        let t = k as f64 * DT;
        let out = s.tick(&SupervisorInput {
            distance_to_goal: 5.0 + 0.5 * t,
            velocity: Twist::new(0.5, 0.0, 0.0),
            ..input(t, [-0.5 * t, 0.0])
        });
        assert_eq!(out.mode, Mode::Navigate, "t = {t:.2} s");
    }
    assert!(s.events().is_empty(), "{:?}", s.events());
}

/// The time of the first switch out of NAVIGATE for a robot that stays at the origin, turning
/// in place at `wz` (rad/s), and the mode it switched to.
fn first_stuck(cfg: SupervisorConfig, wz: f64) -> (f64, Mode) {
    let mut s = Supervisor::new(cfg);
    for k in 0..5000 {
        let t = k as f64 * DT;
        let out = s.tick(&SupervisorInput {
            velocity: Twist::new(0.0, 0.0, wz),
            ..input(t, [0.0, 0.0])
        });
        if out.mode != Mode::Navigate {
            return (t, out.mode);
        }
    }
    panic!("never stuck");
}

#[test]
fn standing_still_is_stuck_after_the_movement_time_allowance() {
    let cfg = SupervisorConfig::default();
    assert_eq!(cfg.movement_time_allowance_s, 10.0);
    assert_eq!(cfg.required_movement_radius, 0.5);
    let (t, mode) = first_stuck(cfg.clone(), 0.0);
    assert_eq!(mode, Mode::ClearCostmaps);
    assert!(t > 10.0 && t <= 10.0 + 2.0 * DT + 1e-9, "stuck at {t:.2} s");
    let (t, _) = first_stuck(
        SupervisorConfig {
            movement_time_allowance_s: 3.0,
            ..cfg.clone()
        },
        0.0,
    );
    assert!(t > 3.0 && t <= 3.0 + 2.0 * DT + 1e-9, "stuck at {t:.2} s");
    // Turning in place is no movement (as NAV2's SimpleProgressChecker has it).
    let (t, _) = first_stuck(cfg, 1.0);
    assert!(t > 10.0 && t <= 10.0 + 2.0 * DT + 1e-9, "stuck at {t:.2} s");
}

#[test]
fn creeping_within_the_radius_is_stuck() {
    // 0.45 m in 10 s, then back: never 0.5 m from where the check reset.
    let mut s = Supervisor::new(SupervisorConfig::default());
    let mut stuck_at = None;
    for k in 0..1000 {
        let t = k as f64 * DT;
        let x = 0.45 * (1.0 - (t / 10.0 - 1.0).abs());
        let out = s.tick(&input(t, [x, 0.0]));
        if out.mode != Mode::Navigate {
            stuck_at = Some(t);
            break;
        }
    }
    let t = stuck_at.expect("stuck");
    assert!(t > 10.0 && t <= 10.0 + 2.0 * DT + 1e-9, "stuck at {t:.2} s");
}

/// Runs a robot that stands still except for `moves` seconds at 0.5 m/s in NAVIGATE right after
/// the second behaviour, until ABORTED; returns the supervisor.
fn stuck_run(max_behaviours: usize, moves: f64) -> Supervisor {
    let cfg = SupervisorConfig {
        max_behaviours,
        ..SupervisorConfig::default()
    };
    let mut s = Supervisor::new(cfg);
    let mut x = 0.0;
    let mut moving_until = None;
    for k in 0..20_000 {
        let t = k as f64 * DT;
        if moving_until.is_none() && behaviours(&s).len() == 2 && s.mode() == Mode::Navigate {
            moving_until = Some(t + moves);
        }
        let moving = moving_until.is_some_and(|u| t < u) && s.mode() == Mode::Navigate;
        if moving {
            x += 0.5 * DT;
        }
        let out = s.tick(&SupervisorInput {
            velocity: Twist::new(if moving { 0.5 } else { 0.0 }, 0.0, 0.0),
            ..input(t, [x, 0.0])
        });
        if out.mode == Mode::Aborted {
            return s;
        }
    }
    panic!("never aborted: {:?}", s.events());
}

#[test]
fn real_movement_resets_the_behaviour_count() {
    // Without movement: two behaviours, then ABORTED.
    let s = stuck_run(2, 0.0);
    assert_eq!(
        behaviours(&s),
        vec![Mode::ClearCostmaps, Mode::Spin, Mode::Aborted]
    );
    // 1 m of movement after the second: two more before ABORTED.
    let s = stuck_run(2, 2.0);
    assert_eq!(
        behaviours(&s),
        vec![
            Mode::ClearCostmaps,
            Mode::Spin,
            Mode::Wait,
            Mode::BackUp,
            Mode::Aborted
        ]
    );
    // 0.4 m is not enough.
    let s = stuck_run(2, 0.8);
    assert_eq!(
        behaviours(&s),
        vec![Mode::ClearCostmaps, Mode::Spin, Mode::Aborted]
    );
}

#[test]
fn the_check_restarts_on_entering_navigate() {
    let mut s = Supervisor::new(SupervisorConfig::default());
    // Stuck at ~10 s; CLEAR_COSTMAPS hands back at once; the next stuck is a full allowance on.
    for k in 0..2000 {
        s.tick(&input(k as f64 * DT, [0.0, 0.0]));
    }
    let ev = s.events();
    assert_eq!(ev[0].to, Mode::ClearCostmaps);
    assert_eq!(ev[1].to, Mode::Navigate);
    assert_eq!(ev[2].to, Mode::Spin);
    let gap = ev[2].time_s - ev[1].time_s;
    assert!(gap > 10.0 && gap <= 10.0 + 2.0 * DT + 1e-9, "{gap:.2} s");
    // `reset_progress` restarts it too.
    let mut s = Supervisor::new(SupervisorConfig::default());
    for k in 0..=450 {
        s.tick(&input(k as f64 * DT, [0.0, 0.0]));
    }
    s.reset_progress();
    for k in 451..=1000 {
        s.tick(&input(k as f64 * DT, [0.0, 0.0]));
    }
    // Stuck a full allowance after the reset (9 s), not at 10 s.
    assert_eq!(s.events().len(), 2, "{:?}", s.events());
    let t = s.events()[0].time_s;
    assert!(t > 19.0 && t <= 19.0 + 2.0 * DT + 1e-9, "stuck at {t:.2} s");
}

#[test]
fn old_field_names_load() {
    // Deserializing is format-independent; JSON here as quadwheel-nav has no TOML parser.
    let cfg: SupervisorConfig = serde_json::from_str(
        r#"{"stuck_timeout_s": 8.0, "progress_min_m": 0.3, "max_behaviours": 3}"#,
    )
    .expect("old names");
    assert_eq!(cfg.movement_time_allowance_s, 8.0);
    assert_eq!(cfg.required_movement_radius, 0.3);
    assert_eq!(cfg.max_behaviours, 3);
    assert_eq!(cfg.wait_s, SupervisorConfig::default().wait_s);
    // A file with an old name laid over serialized settings (`--supervisor-config`): the old
    // name is the file's, so it wins.
    let mut v = serde_json::to_value(SupervisorConfig::default()).expect("serialize");
    v["stuck_timeout_s"] = serde_json::json!(6.0);
    let cfg: SupervisorConfig = serde_json::from_value(v).expect("overlay");
    assert_eq!(cfg.movement_time_allowance_s, 6.0);
    assert_eq!(cfg.required_movement_radius, 0.5);
    // The new names, a round trip, and unknown fields refused.
    let cfg: SupervisorConfig = serde_json::from_str(
        r#"{"movement_time_allowance_s": 4.0, "required_movement_radius": 0.2}"#,
    )
    .expect("new names");
    assert_eq!(
        (cfg.movement_time_allowance_s, cfg.required_movement_radius),
        (4.0, 0.2)
    );
    let back: SupervisorConfig =
        serde_json::from_str(&serde_json::to_string(&cfg).expect("serialize")).expect("parse");
    assert_eq!(back, cfg);
    let e = serde_json::from_str::<SupervisorConfig>(r#"{"stuck_timeot_s": 8.0}"#)
        .expect_err("unknown field");
    assert!(e.to_string().contains("stuck_timeot_s"), "{e}");
}

#[test]
fn validate_names_the_field() {
    assert_eq!(SupervisorConfig::default().validate(), Ok(()));
    let bad = |f: fn(&mut SupervisorConfig)| {
        let mut c = SupervisorConfig::default();
        f(&mut c);
        c.validate().expect_err("invalid")
    };
    assert_eq!(
        bad(|c| c.required_movement_radius = f64::NAN),
        "supervisor.required_movement_radius must be > 0, got NaN"
    );
    assert_eq!(
        bad(|c| c.movement_time_allowance_s = 0.0),
        "supervisor.movement_time_allowance_s must be > 0, got 0"
    );
    assert_eq!(
        bad(|c| c.recover_timeout_s = f64::INFINITY),
        "supervisor.recover_timeout_s must be > 0, got inf"
    );
    assert_eq!(
        bad(|c| c.fall_gravity_z = 1.5),
        "supervisor.fall_gravity_z must be in [-1, 1], got 1.5"
    );
    assert_eq!(
        bad(|c| c.wait_s = -1.0),
        "supervisor.wait_s must be >= 0, got -1"
    );
    assert!(bad(|c| c.spin_speed = f64::NAN).contains("spin_speed"));
    assert!(bad(|c| c.replan_hz = 0.0).contains("replan_hz"));
    // Old names load, and their values are checked under the new ones.
    let cfg: SupervisorConfig =
        serde_json::from_str(r#"{"progress_min_m": -0.1}"#).expect("old name");
    assert!(cfg
        .validate()
        .expect_err("negative radius")
        .contains("required_movement_radius"));
}

/// A U corridor: a 12 m wall from the hall's west wall divides it into two 3 m corridors joined
/// at the east end. The start lies in the north corridor and the goal 3.2 m south of it, behind
/// the wall: the route first leads 11 m away from the goal.
fn u_corridor() -> IndoorScene {
    let wall = |c: [f64; 2], s: [f64; 2]| BoxObstacle::new(c, s, 0.0);
    IndoorScene {
        boxes: vec![
            wall([5.5, 3.2], [15.4, 0.2]),
            wall([5.5, -3.2], [15.4, 0.2]),
            wall([-2.1, 0.0], [0.2, 6.6]),
            wall([13.1, 0.0], [0.2, 6.6]),
            // The dividing wall, from the west wall to x = 10.
            wall([4.0, 0.0], [12.0, 0.2]),
        ],
        start: Pose2D::new(0.0, 1.6, 0.0),
        goal: Pose2D::new(0.0, -1.6, 0.0),
        bounds: [[-2.5, -3.6], [13.5, 3.6]],
    }
}

#[test]
fn u_route_away_from_the_goal_is_not_stuck() {
    let scene = u_corridor();
    let ep = EpisodeConfig {
        seed: 7,
        time_limit_s: 120.0,
        ..Default::default()
    };
    let r = run_supervised_episode(
        &scene,
        &PlannerConfig::default(),
        &MppiConfig::default(),
        &SupervisorConfig::default(),
        &ep,
        None,
    )
    .expect("plan");
    for e in &r.events {
        eprintln!("{:6.2} {} -> {}: {}", e.time_s, e.from, e.to, e.reason);
    }
    let far = r
        .episode
        .trajectory
        .iter()
        .map(|p| p.distance(&scene.goal))
        .fold(0.0, f64::max);
    eprintln!(
        "U route: {:?} in {:.1} s, farthest {:.1} m from the goal, clearance {:.2}",
        r.final_mode, r.episode.time_s, far, r.episode.min_clearance
    );
    // The route does lead away from the goal first.
    assert!(far > 9.0, "farthest {far:.1} m from the goal");
    let behaviours: Vec<&str> = r
        .events
        .iter()
        .filter(|e| {
            matches!(
                e.to,
                Mode::Spin | Mode::Wait | Mode::BackUp | Mode::ClearCostmaps | Mode::Aborted
            )
        })
        .map(|e| e.reason.as_str())
        .collect();
    assert!(behaviours.is_empty(), "behaviours: {behaviours:?}");
    assert_eq!(r.final_mode, Mode::Succeeded);
    assert!(r.episode.reached && !r.episode.collided);
}
