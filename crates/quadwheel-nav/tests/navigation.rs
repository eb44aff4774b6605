//! Closed-loop kinematic tests: planner + MPPI on the paper's hall and a unicycle-like variant.

use quadwheel_nav::kinematic::{run_episode, EpisodeConfig};
use quadwheel_nav::scene::{BoxObstacle, IndoorScene};
use quadwheel_nav::{Mppi, MppiConfig, PlannerConfig, Pose2D, Twist};

#[test]
fn paper_hall_a_to_b_without_collision_on_fixed_seeds() {
    let scene = IndoorScene::paper();
    assert!((scene.start.distance(&scene.goal) - 14.0).abs() < 1e-9);
    for (seed, dy) in [(1u64, 0.0), (2, 0.25), (3, -0.25)] {
        let mut s = scene.clone();
        s.start.y += dy;
        let ep = EpisodeConfig {
            seed,
            time_limit_s: 45.0,
            ..Default::default()
        };
        let r =
            run_episode(&s, &PlannerConfig::default(), &MppiConfig::default(), &ep).expect("plan");
        eprintln!(
            "seed {seed}: reached {} in {:.1} s, min clearance {:.3} m, {:.2} ms/cycle, {} replans",
            r.reached, r.time_s, r.min_clearance, r.mean_compute_ms, r.replans
        );
        assert!(
            r.reached,
            "seed {seed}: not reached, {:.2} m left after {:.1} s",
            r.final_distance, r.time_s
        );
        assert!(
            !r.collided && r.min_clearance > 0.3,
            "seed {seed}: clearance {:.3}",
            r.min_clearance
        );
        // 14 m at up to 0.7 m/s: at least 20 s; around three obstacles well within 40 s.
        assert!(
            r.time_s > 19.0 && r.time_s < 40.0,
            "seed {seed}: {:.1} s",
            r.time_s
        );
        assert!(r.replans >= 19);
    }
}

#[test]
fn unicycle_like_robot_goes_around_an_obstacle() {
    // No lateral motion to speak of: a unicycle. One box between start and goal.
    let scene = IndoorScene {
        boxes: vec![BoxObstacle::new([2.5, 0.0], [0.6, 1.0], 0.0)],
        start: Pose2D::new(0.0, 0.0, 0.0),
        goal: Pose2D::new(5.0, 0.0, 0.0),
        bounds: [[-1.5, -3.0], [6.5, 3.0]],
    };
    let cfg = MppiConfig {
        vy_max: 1e-3,
        vy_std: 1e-3,
        ..Default::default()
    };
    let ep = EpisodeConfig {
        seed: 7,
        time_limit_s: 30.0,
        ..Default::default()
    };
    let r = run_episode(&scene, &PlannerConfig::default(), &cfg, &ep).expect("plan");
    eprintln!(
        "unicycle: reached {} in {:.1} s, clearance {:.3}",
        r.reached, r.time_s, r.min_clearance
    );
    assert!(r.reached, "{:.2} m left", r.final_distance);
    assert!(r.min_clearance > 0.3, "clearance {:.3}", r.min_clearance);
    let max_lat = r.trajectory.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
    assert!(max_lat > 0.5, "went around: max |y| {max_lat:.2}");
}

#[test]
fn mppi_is_deterministic_for_a_seed_and_respects_limits() {
    let scene = IndoorScene::paper();
    let esdf = scene.local_distance_map(2.0, 0.0, 5.0, 0.05);
    let path: Vec<(f64, f64)> = (0..=100).map(|i| (2.0 + i as f64 * 0.05, 0.0)).collect();
    let pose = Pose2D::new(2.0, 0.0, 0.0);
    let vel = Twist::new(0.3, 0.0, 0.0);
    let run = |seed: u64| {
        let mut m = Mppi::new(
            MppiConfig {
                regenerate_noises: true,
                ..Default::default()
            },
            seed,
        );
        let mut out = Vec::new();
        for _ in 0..5 {
            out.push(m.compute(&pose, &vel, &path, &scene.goal, &esdf));
        }
        (out, m.optimal_trajectory().to_vec())
    };
    let (a, ta) = run(11);
    let (b, tb) = run(11);
    let (c, _) = run(12);
    assert_eq!(a, b);
    assert_eq!(ta, tb);
    assert_ne!(a, c);
    // Commands respect the limits and head forward, towards the obstacle-free side.
    for t in &a {
        assert!(
            t.vx <= 0.7 + 1e-6
                && t.vx >= -0.35 - 1e-6
                && t.vy.abs() <= 0.5 + 1e-6
                && t.wz.abs() <= 1.5 + 1e-6
        );
    }
    assert!(a[4].vx > 0.1, "vx {}", a[4].vx);
    assert_eq!(ta.len(), 56);
}

#[test]
fn goal_behind_the_robot_is_reached_turning_round() {
    // Facing away from a goal 4 m behind, in an empty corridor.
    let scene = IndoorScene {
        boxes: vec![
            BoxObstacle::new([2.0, 2.6], [8.0, 0.2], 0.0),
            BoxObstacle::new([2.0, -2.6], [8.0, 0.2], 0.0),
        ],
        start: Pose2D::new(0.0, 0.0, std::f64::consts::PI),
        goal: Pose2D::new(4.0, 0.0, 0.0),
        bounds: [[-2.5, -3.0], [6.5, 3.0]],
    };
    let ep = EpisodeConfig {
        seed: 5,
        time_limit_s: 30.0,
        ..Default::default()
    };
    let run = |cfg: MppiConfig| {
        let r = run_episode(&scene, &PlannerConfig::default(), &cfg, &ep).expect("plan");
        let yaw = r.trajectory.last().map_or(std::f64::consts::PI, |p| p.yaw);
        eprintln!(
            "behind: reached {} in {:.1} s, final yaw {yaw:.2}",
            r.reached, r.time_s
        );
        (r, quadwheel_nav::angle_diff(yaw, 0.0).abs())
    };
    // NAV2 weights: the twirling critic (10) resists turning, the path angle critic (2.2) turns
    // the robot until it is about 45-60 degrees off, then it strafes the rest.
    let (r, yaw) = run(MppiConfig::default());
    assert!(
        r.reached && r.time_s < 15.0,
        "reached {} in {:.1} s",
        r.reached,
        r.time_s
    );
    assert!(yaw < 1.2, "final |yaw| {yaw:.2}");
    // A lighter twirling weight lets it face the way it goes (the depth camera looks forward).
    let mut cfg = MppiConfig::default();
    cfg.twirling.cost_weight = 1.0;
    let (r2, yaw2) = run(cfg);
    assert!(
        r2.reached && r2.time_s < 15.0,
        "reached {} in {:.1} s",
        r2.reached,
        r2.time_s
    );
    assert!(
        yaw2 < yaw && yaw2 < 0.8,
        "final |yaw| {yaw2:.2} vs {yaw:.2}"
    );
}

#[test]
fn supervised_run_recovers_from_a_push_and_still_arrives() {
    use quadwheel_nav::kinematic::{run_supervised_episode, Push};
    use quadwheel_nav::supervisor::{Mode, SupervisorConfig};
    let scene = IndoorScene::paper();
    let ep = EpisodeConfig {
        seed: 4,
        time_limit_s: 60.0,
        ..Default::default()
    };
    let push = Push {
        time_s: 12.0,
        displacement: [0.3, -0.4, 2.0],
        recovery_s: 1.2,
        lost_s: 0.6,
    };
    let r = run_supervised_episode(
        &scene,
        &PlannerConfig::default(),
        &MppiConfig::default(),
        &SupervisorConfig::default(),
        &ep,
        Some(push),
    )
    .expect("plan");
    for e in &r.events {
        eprintln!("{:6.2} {} -> {}: {}", e.time_s, e.from, e.to, e.reason);
    }
    eprintln!(
        "supervised: {:?} in {:.1} s, clearance {:.3}",
        r.final_mode, r.episode.time_s, r.episode.min_clearance
    );
    assert_eq!(r.final_mode, Mode::Succeeded);
    assert!(r.episode.final_distance <= 0.3 && r.episode.min_clearance > 0.3);
    let seq: Vec<(Mode, Mode)> = r.events.iter().map(|e| (e.from, e.to)).collect();
    assert_eq!(
        seq,
        vec![
            (Mode::Navigate, Mode::Recover),
            (Mode::Recover, Mode::Relocalize),
            (Mode::Relocalize, Mode::Navigate),
            (Mode::Navigate, Mode::Succeeded)
        ]
    );
    // The fall at 12 s, recovery 1.2 s later, relocalised 0.6 s after that.
    assert!((r.events[0].time_s - 12.0).abs() < 0.03);
    assert!((r.events[1].time_s - 13.2).abs() < 0.05);
    assert!((r.events[2].time_s - 13.8).abs() < 0.05);
    assert!(r.episode.time_s < 45.0);
}

#[test]
fn pushes_along_the_route_are_all_recovered_from() {
    use quadwheel_nav::kinematic::{run_supervised_episode, Push};
    use quadwheel_nav::supervisor::{Mode, SupervisorConfig};
    use rand::{Rng, SeedableRng};
    let scene = IndoorScene::paper();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let mut ok = 0;
    let trials = 8;
    for i in 0..trials {
        let push = Push {
            time_s: rng.gen_range(3.0..22.0),
            displacement: [
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-3.1..3.1),
            ],
            recovery_s: rng.gen_range(0.5..2.0),
            lost_s: rng.gen_range(0.0..1.5),
        };
        let ep = EpisodeConfig {
            seed: 100 + i,
            time_limit_s: 60.0,
            ..Default::default()
        };
        let r = run_supervised_episode(
            &scene,
            &PlannerConfig::default(),
            &MppiConfig::default(),
            &SupervisorConfig::default(),
            &ep,
            Some(push),
        )
        .expect("plan");
        let arrived = r.final_mode == Mode::Succeeded && !r.episode.collided;
        eprintln!(
            "push {i} at {:.1} s {:?}: {:?} in {:.1} s, clearance {:.2}, {} switches",
            push.time_s,
            push.displacement,
            r.final_mode,
            r.episode.time_s,
            r.episode.min_clearance,
            r.events.len()
        );
        ok += usize::from(arrived);
    }
    assert_eq!(ok, trials as usize, "{ok}/{trials} arrived");
}
