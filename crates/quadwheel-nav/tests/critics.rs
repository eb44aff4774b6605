//! Each MPPI critic's cost grows in the right direction, on hand-made trajectory blocks.

use quadwheel_map::DistanceMap2D;
use quadwheel_nav::mppi::critics::{self, CriticData, GridView, LocalPath, Scratch, TrajBlock};
use quadwheel_nav::mppi::{CriticKind, MppiConfig, SpeedLimits};

const T: usize = 20;

/// Builds a time-major block from per-sample closures of the step index.
struct Block {
    n: usize,
    vx: Vec<f32>,
    vy: Vec<f32>,
    wz: Vec<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    yaw: Vec<f32>,
}

impl Block {
    fn new(samples: &[&dyn Fn(usize) -> [f32; 6]]) -> Self {
        let n = samples.len();
        let mut b = Block {
            n,
            vx: vec![0.0; n * T],
            vy: vec![0.0; n * T],
            wz: vec![0.0; n * T],
            x: vec![0.0; n * T],
            y: vec![0.0; n * T],
            yaw: vec![0.0; n * T],
        };
        for (k, f) in samples.iter().enumerate() {
            for t in 0..T {
                let [vx, vy, wz, x, y, yaw] = f(t);
                let i = t * n + k;
                (b.vx[i], b.vy[i], b.wz[i], b.x[i], b.y[i], b.yaw[i]) = (vx, vy, wz, x, y, yaw);
            }
        }
        b
    }
    fn tb(&self) -> TrajBlock<'_> {
        TrajBlock {
            n: self.n,
            steps: T,
            vx: &self.vx,
            vy: &self.vy,
            wz: &self.wz,
            x: &self.x,
            y: &self.y,
            yaw: &self.yaw,
        }
    }
}

/// Straight line along +x at height y, speed vx, heading yaw, yaw rate wz.
fn line(y: f32, vx: f32, wz: f32, yaw: f32) -> impl Fn(usize) -> [f32; 6] {
    move |t| [vx, 0.0, wz, t as f32 * vx * 0.05, y, yaw]
}

struct World {
    cfg: MppiConfig,
    esdf: DistanceMap2D,
    path: LocalPath,
    costmap: Vec<f32>,
}

fn world() -> World {
    // A wall along y = 1: ESDF distance = 1 - y (0 beyond).
    let mut esdf = DistanceMap2D::new([-1.0, -2.0], 0.05, 100, 80, 0.0);
    for cy in 0..80 {
        for cx in 0..100 {
            let (_, y) = esdf.cell_center(cx, cy);
            esdf.data[cy * 100 + cx] = (1.0 - y).max(0.0) as f32;
        }
    }
    // Path along y = 0 from x = 0, 40 points.
    let mut path = LocalPath::default();
    for i in 0..40 {
        path.x.push(i as f32 * 0.05);
        path.y.push(0.0);
        path.s.push(i as f32 * 0.05);
        path.valid.push(true);
    }
    // Costmap: cost rises with y.
    let mut costmap = vec![0.0f32; 100 * 80];
    for cy in 0..80 {
        for cx in 0..100 {
            costmap[cy * 100 + cx] = (cy * 3).min(252) as f32 / 252.0;
        }
    }
    World {
        cfg: MppiConfig::default(),
        esdf,
        path,
        costmap,
    }
}

fn data<'a>(
    w: &'a World,
    goal: [f32; 3],
    goal_dist: f32,
    pose: [f32; 3],
    furthest: usize,
) -> CriticData<'a> {
    CriticData {
        cfg: &w.cfg,
        limits: SpeedLimits::at(&w.cfg, f32::INFINITY),
        pose,
        goal,
        goal_dist,
        path: &w.path,
        furthest,
        esdf: Some(GridView {
            data: &w.esdf.data,
            ox: -1.0,
            oy: -2.0,
            inv_res: 20.0,
            width: 100,
            height: 80,
        }),
        costmap: Some(GridView {
            data: &w.costmap,
            ox: -1.0,
            oy: -2.0,
            inv_res: 20.0,
            width: 100,
            height: 80,
        }),
        dt: 0.05,
    }
}

fn costs(kind: CriticKind, d: &CriticData<'_>, b: &Block) -> Vec<f32> {
    let mut c = vec![0.0; b.n];
    critics::score(kind, d, &b.tb(), &mut c, &mut Scratch::new(b.n));
    c
}

#[test]
fn obstacles_cost_rises_closer_to_the_wall_and_collision_dominates() {
    let w = world();
    let d = data(&w, [5.0, 0.0, 0.0], 5.0, [0.0, 0.0, 0.0], 0);
    // Distances to the wall 0.9, 0.45, 0.35, 0.2 (collision, radius 0.3).
    let b = Block::new(&[
        &line(0.1, 0.5, 0.0, 0.0),
        &line(0.55, 0.5, 0.0, 0.0),
        &line(0.65, 0.5, 0.0, 0.0),
        &line(0.8, 0.5, 0.0, 0.0),
    ]);
    let c = costs(CriticKind::Obstacles, &d, &b);
    assert!(c[0] < c[1] && c[1] < c[2] && c[2] < c[3], "{c:?}");
    assert!(c[0] < 1e-6, "beyond the inflation radius: {}", c[0]);
    assert!(c[3] >= 10_000.0, "collision cost {}", c[3]);
    let mut n = vec![0.0; 4];
    let coll = critics::score(
        CriticKind::Obstacles,
        &d,
        &b.tb(),
        &mut n,
        &mut Scratch::new(4),
    );
    assert_eq!(coll, 1);
}

#[test]
fn goal_and_goal_angle_costs_fall_towards_the_goal() {
    let w = world();
    let d = data(&w, [1.0, 0.0, 0.5], 1.0, [0.0, 0.0, 0.0], 0);
    let b = Block::new(&[
        &line(0.0, 0.5, 0.0, 0.5),
        &line(0.4, 0.5, 0.0, 0.0),
        &line(0.0, 0.1, 0.0, 0.0),
    ]);
    let c = costs(CriticKind::Goal, &d, &b);
    assert!(c[0] < c[1] && c[0] < c[2], "goal {c:?}");
    // Far from the goal the critic is off.
    let far = data(&w, [1.0, 0.0, 0.5], 3.0, [0.0, 0.0, 0.0], 0);
    assert_eq!(costs(CriticKind::Goal, &far, &b), vec![0.0; 3]);
    let near = data(&w, [1.0, 0.0, 0.5], 0.4, [0.0, 0.0, 0.0], 0);
    let c = costs(CriticKind::GoalAngle, &near, &b);
    assert!(c[0] < 1e-5 && c[1] > 0.5 * 3.0 * 0.99, "goal angle {c:?}");
}

#[test]
fn path_critics_prefer_the_path() {
    let w = world();
    let d = data(&w, [5.0, 0.0, 0.0], 5.0, [0.0, 0.0, 0.0], 30);
    let b = Block::new(&[
        &line(0.0, 0.5, 0.0, 0.0),
        &line(0.3, 0.5, 0.0, 0.0),
        &line(-0.6, 0.5, 0.0, 0.0),
    ]);
    let c = costs(CriticKind::PathAlign, &d, &b);
    assert!(c[0] < 1e-4 && c[1] > c[0] && c[2] > c[1], "align {c:?}");
    assert!(
        (c[1] - 3.0).abs() < 0.05,
        "0.3 m off at weight 10: {}",
        c[1]
    );
    // Below offset_from_furthest (20) the align critic is off.
    let early = data(&w, [5.0, 0.0, 0.0], 5.0, [0.0, 0.0, 0.0], 10);
    assert_eq!(costs(CriticKind::PathAlign, &early, &b), vec![0.0; 3]);
    // Follow: end points at x = 0.475; target index 30 + 6 = 36 (x = 1.8): a faster one is closer.
    let bf = Block::new(&[
        &line(0.0, 0.5, 0.0, 0.0),
        &line(0.0, 1.5, 0.0, 0.0),
        &line(0.5, 1.5, 0.0, 0.0),
    ]);
    let c = costs(CriticKind::PathFollow, &d, &bf);
    assert!(c[1] < c[0] && c[1] < c[2], "follow {c:?}");
    // Angle: robot faces backwards (yaw pi): active; facing the path ahead costs less.
    let back = data(
        &w,
        [5.0, 0.0, 0.0],
        5.0,
        [0.0, 0.0, std::f32::consts::PI],
        0,
    );
    let ba = Block::new(&[
        &line(0.0, 0.0, 0.0, 0.0),
        &line(0.0, 0.0, 0.0, 1.5),
        &line(0.0, 0.0, 0.0, 3.0),
    ]);
    let c = costs(CriticKind::PathAngle, &back, &ba);
    assert!(c[0] < c[1] && c[1] < c[2], "angle {c:?}");
    // Facing the path already: off.
    assert_eq!(costs(CriticKind::PathAngle, &d, &ba), vec![0.0; 3]);
}

#[test]
fn constraint_forward_twirling_and_peer_costs_grow_with_their_terms() {
    let w = world();
    let d = data(&w, [5.0, 0.0, 0.0], 5.0, [0.0, 0.0, 0.0], 0);
    let fast = |t: usize| [0.9, 0.6, 0.0, t as f32 * 0.045, 0.0, 0.0];
    let b = Block::new(&[&line(0.0, 0.5, 0.0, 0.0), &fast, &line(0.0, -0.5, 0.0, 0.0)]);
    let c = costs(CriticKind::Constraint, &d, &b);
    assert!(c[0] == 0.0 && c[1] > 0.0 && c[2] > 0.0, "constraint {c:?}");
    let c = costs(CriticKind::PreferForward, &d, &b);
    assert!(c[0] == 0.0 && c[2] > 0.0, "forward {c:?}");
    let bt = Block::new(&[
        &line(0.0, 0.5, 0.0, 0.0),
        &line(0.0, 0.5, 0.5, 0.0),
        &line(0.0, 0.5, -1.2, 0.0),
    ]);
    let c = costs(CriticKind::Twirling, &d, &bt);
    assert!(c[0] == 0.0 && c[0] < c[1] && c[1] < c[2], "twirling {c:?}");
    let c = costs(
        CriticKind::GoalDistance,
        &d,
        &Block::new(&[&line(0.0, 0.5, 0.0, 0.0), &line(0.0, 0.1, 0.0, 0.0)]),
    );
    assert!(c[0] < c[1], "goal distance {c:?}");
    let c = costs(
        CriticKind::CostmapLookup,
        &d,
        &Block::new(&[&line(-1.0, 0.5, 0.0, 0.0), &line(1.0, 0.5, 0.0, 0.0)]),
    );
    assert!(c[0] < c[1], "costmap {c:?}");
}

#[test]
fn config_is_serde_with_nav2_defaults_and_refuses_unknown_fields() {
    let cfg = MppiConfig::default();
    assert_eq!((cfg.batch_size, cfg.time_steps), (2000, 56));
    assert_eq!(
        (cfg.temperature, cfg.gamma, cfg.model_dt),
        (0.3, 0.015, 0.05)
    );
    assert_eq!((cfg.vx_std, cfg.vy_std, cfg.wz_std), (0.2, 0.2, 0.4));
    assert_eq!((cfg.vx_max, cfg.vy_max, cfg.wz_max), (0.7, 0.5, 1.5));
    let s = serde_json::to_string(&cfg).expect("ser");
    let back: MppiConfig = serde_json::from_str(&s).expect("de");
    assert_eq!(back, cfg);
    let partial: MppiConfig = serde_json::from_str(
        r#"{"batch_size": 500, "critics": ["goal", "obstacles"], "goal": {"cost_weight": 2.0}}"#,
    )
    .expect("partial");
    assert_eq!(partial.batch_size, 500);
    assert_eq!(
        partial.critics,
        vec![CriticKind::Goal, CriticKind::Obstacles]
    );
    assert_eq!(partial.goal.cost_weight, 2.0);
    assert_eq!(partial.goal.threshold_to_consider, 1.4);
    let bad = serde_json::from_str::<MppiConfig>(r#"{"batch_sizee": 5}"#).unwrap_err();
    assert!(bad.to_string().contains("batch_sizee"), "{bad}");
    let invalid = MppiConfig {
        temperature: 0.0,
        ..Default::default()
    };
    assert!(quadwheel_nav::Mppi::try_new(invalid, 0)
        .unwrap_err()
        .contains("temperature"));
}

#[test]
fn row_lookup_matches_point_lookup_inside_and_outside() {
    let w = world();
    let g = GridView {
        data: &w.esdf.data,
        ox: -1.0,
        oy: -2.0,
        inv_res: 20.0,
        width: 100,
        height: 80,
    };
    let n = 300;
    let x: Vec<f32> = (0..n).map(|i| -1.5 + i as f32 * 0.0213).collect();
    let y: Vec<f32> = (0..n).map(|i| -2.3 + i as f32 * 0.0171).collect();
    let mut idx = vec![0u32; n];
    let mut out = vec![0.0f32; n];
    g.lookup_row(&x, &y, -7.0, &mut idx, &mut out);
    let mut outside = 0;
    for k in 0..n {
        let p = g.lookup(x[k], y[k], -7.0);
        assert_eq!(out[k], p, "point {k}");
        let q = w.esdf.at_world(f64::from(x[k]), f64::from(y[k]));
        if p == -7.0 {
            outside += 1;
        } else {
            assert_eq!(p, q, "point {k} vs DistanceMap2D::at_world");
        }
    }
    assert!(outside > 20 && outside < n - 20, "{outside} outside");
    assert_eq!(g.lookup(f32::NAN, 0.0, -7.0), -7.0);
}

#[test]
fn commands_stay_within_limits_when_the_robot_overshoots() {
    use quadwheel_nav::{Mppi, MppiConfig, Pose2D, Twist};
    let cfg = MppiConfig::default();
    let (vmax, wmax) = (cfg.vx_max as f64, cfg.wz_max as f64);
    let mut mppi = Mppi::new(cfg, 1);
    let dm = quadwheel_map::DistanceMap2D::new([-5.0, -5.0], 0.05, 200, 200, 10.0);
    let path: Vec<(f64, f64)> = (0..100).map(|i| (i as f64 * 0.1, 0.0)).collect();
    let goal = Pose2D {
        x: 9.9,
        y: 0.0,
        yaw: 0.0,
    };
    // The measured velocity is far above the limits (a tracker overshooting by 3x).
    let cmd = mppi.compute(
        &Pose2D {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        },
        &Twist::new(3.0 * vmax, 0.0, 3.0 * wmax),
        &path,
        &goal,
        &dm,
    );
    assert!(
        cmd.vx <= vmax + 1e-6 && cmd.wz.abs() <= wmax + 1e-6,
        "command {cmd:?} beyond the limits"
    );
}

#[test]
fn approach_scaling_shrinks_the_linear_limits_near_the_goal_down_to_the_floor() {
    let cfg = MppiConfig::default();
    let far = SpeedLimits::at(&cfg, 10.0);
    assert_eq!(
        (far.vx_min, far.vx_max, far.vy_max, far.wz_max),
        (cfg.vx_min, cfg.vx_max, cfg.vy_max, cfg.wz_max)
    );
    let d = cfg.approach_velocity_scaling_dist;
    let half = SpeedLimits::at(&cfg, 0.5 * d);
    assert!((half.vx_max - 0.5 * cfg.vx_max).abs() < 1e-6);
    assert!((half.vx_min - 0.5 * cfg.vx_min).abs() < 1e-6);
    assert_eq!(half.wz_max, cfg.wz_max, "rotation is not scaled");
    let at_goal = SpeedLimits::at(&cfg, 0.0);
    assert!((at_goal.vx_max - cfg.min_approach_linear_velocity).abs() < 1e-6);
    assert!(at_goal.vy_max >= cfg.min_approach_linear_velocity.min(cfg.vy_max) - 1e-6);
}
