//! The demo report (issue 9, part 2): a hand-built trial on the default world, and a real pushed
//! trial of the whole stack (kept in `QW_REPORT_DIR` when set).

use std::path::{Path, PathBuf};

use quadwheel_eval::nav::NavTrial;
use quadwheel_eval::report::{write_demo_report, DemoReport, REPORT_FILES};
use quadwheel_map::costmap::{LETHAL, UNKNOWN};
use quadwheel_map::Costmap2D;
use quadwheel_nav::supervisor::Transition;
use quadwheel_nav::Mode;
use quadwheel_robot::World;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qw_report_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A costmap of the world's boxes (lethal inside, a linear inflation ramp 0.4 m wide), unknown
/// beyond the hall.
fn box_costmap(world: &World) -> Costmap2D {
    let (res, origin) = (0.05, [-2.0, -4.0]);
    let (w, h) = (400, 160);
    let mut data = vec![0u8; w * h];
    for cy in 0..h {
        for cx in 0..w {
            let (x, y) = (
                origin[0] + (cx as f64 + 0.5) * res,
                origin[1] + (cy as f64 + 0.5) * res,
            );
            let d = world
                .boxes
                .iter()
                .map(|b| quadwheel_eval::mapbuild::footprint_distance(b, x, y))
                .fold(f64::INFINITY, f64::min);
            data[cy * w + cx] = if y.abs() > 3.5 {
                UNKNOWN
            } else if d <= 0.0 {
                LETHAL
            } else if d < 0.4 {
                (252.0 * (1.0 - d / 0.4)) as u8
            } else {
                0
            };
        }
    }
    Costmap2D {
        origin,
        resolution: res,
        width: w,
        height: h,
        data,
    }
}

fn tr(t: f64, from: Mode, to: Mode, reason: &str) -> Transition {
    Transition {
        time_s: t,
        from,
        to,
        reason: reason.into(),
    }
}

/// A 20 s trial straight from A to B with a fall at 8 s.
fn hand_trial(world: &World) -> NavTrial {
    let (a, b) = ((world.start.x, world.start.y), (world.goal.x, world.goal.y));
    let n = 200;
    let lerp = |f: f64| (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
    let plan: Vec<(f64, f64)> = (0..=20).map(|i| lerp(i as f64 / 20.0)).collect();
    let mut driven = Vec::new();
    let mut estimated = Vec::new();
    let mut velocity = Vec::new();
    for i in 1..=n {
        let t = i as f64 * 0.1;
        let p = lerp(i as f64 / n as f64);
        let wiggle = 0.3 * (t * 0.7).sin();
        driven.push([p.0, p.1 + wiggle, 0.0]);
        estimated.push([p.0 + 0.03 * t.cos(), p.1 + wiggle + 0.02, 0.0]);
        let cmd = if (8.0..11.0).contains(&t) {
            [0.0; 3]
        } else {
            [0.7, 0.0, 0.2 * (t * 0.7).cos()]
        };
        velocity.push((t, cmd, [cmd[0] - 0.05, 0.02 * t.sin(), cmd[2] + 0.03]));
    }
    NavTrial {
        trial: 0,
        success: true,
        failure: None,
        time_s: 20.0,
        time_limit_s: 60.0,
        route_m: 14.2,
        final_distance_m: 0.12,
        start: [a.0, a.1, 0.0],
        pushed_at_s: Some(7.9),
        recovered: true,
        loc_rmse_m: 0.04,
        loc_max_error_m: 0.11,
        loc_losses: 0,
        loc_relocalizations: 1,
        odometry_applied_refused: [0, 0],
        loc_error: (0..200)
            .map(|i| [i as f64 * 0.1, 0.03 + 0.02 * (i as f64 * 0.3).sin().abs()])
            .collect(),
        replans: 21,
        mppi_ms: 3.2,
        driven,
        estimated,
        first_plan: plan.clone(),
        last_plan: plan,
        modes: vec![
            tr(8.0, Mode::Navigate, Mode::Recover, "fall: tilt"),
            tr(10.5, Mode::Recover, Mode::Relocalize, "clearance passed"),
            tr(11.0, Mode::Relocalize, Mode::Navigate, "relocalized"),
            tr(20.0, Mode::Navigate, Mode::Succeeded, "goal reached"),
        ],
        velocity,
        plans: Vec::new(),
        depth_points: Vec::new(),
    }
}

/// All files exist; PNGs decode to the expected size; the HTML embeds the four images and refers
/// to nothing outside itself. Returns the HTML.
fn check_report(r: &DemoReport, dir: &Path) -> String {
    assert_eq!(r.files.len(), REPORT_FILES.len());
    for (f, name) in r.files.iter().zip(REPORT_FILES) {
        assert_eq!(f, &dir.join(name));
        let len = std::fs::metadata(f).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{} is {len} bytes", f.display());
        if name.ends_with(".png") {
            let file = std::fs::File::open(f).expect("open png");
            let mut reader = png::Decoder::new(file).read_info().expect("png header");
            let mut buf = vec![0; reader.output_buffer_size()];
            let info = reader.next_frame(&mut buf).expect("png decodes");
            assert!(info.width >= 1000 && info.height >= 250, "{name}: {info:?}");
            // Not a blank canvas: a real share of non-white pixels.
            let px = buf.chunks(info.color_type.samples()).count();
            let ink = buf
                .chunks(info.color_type.samples())
                .filter(|c| c.iter().take(3).any(|&v| v < 200))
                .count();
            let frac = ink as f64 / px as f64;
            eprintln!("{name}: {}x{} ink {frac:.3}", info.width, info.height);
            assert!(frac > 0.01, "{name}: only {frac} of pixels drawn");
        }
    }
    // No leftover temp files.
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let html = std::fs::read_to_string(dir.join("report.html")).expect("html");
    assert_eq!(html.matches("data:image/png;base64,").count(), 4);
    assert!(!html.contains("http"), "the HTML refers to the network");
    assert!(!html.contains(" href="), "the HTML links out");
    html
}

#[test]
fn hand_built_trial_report_has_all_files_and_a_self_contained_html() {
    let world = World::default_world();
    let dir = temp_dir("hand");
    let summary = serde_json::json!({
        "success_rate": 1.0,
        "falls": 1,
        "localization": "localizer_fused",
        "failures": {"collision": 0, "timeout": 0}
    });
    let t0 = std::time::Instant::now();
    let r = write_demo_report(
        &dir,
        &world,
        &box_costmap(&world),
        &hand_trial(&world),
        &summary,
    )
    .expect("report writes");
    eprintln!("report in {:.2}s", t0.elapsed().as_secs_f64());
    let html = check_report(&r, &dir);
    let md = std::fs::read_to_string(dir.join("report.md")).expect("md");
    for s in [&html, &md] {
        assert!(
            s.contains("RECOVER") && s.contains("RELOCALIZE"),
            "transitions table"
        );
        assert!(s.contains("failures.collision"), "summary flattened");
        assert!(s.contains("goal reached"));
    }
    for f in &REPORT_FILES[..4] {
        assert!(md.contains(&format!("]({f})")), "md links {f}");
    }
    // Rewriting over an existing report works (atomic renames onto existing files).
    write_demo_report(
        &dir,
        &world,
        &box_costmap(&world),
        &hand_trial(&world),
        &summary,
    )
    .expect("report rewrites");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A real pushed trial (wheel tracker, teleport recovery) on the default world (~10 s: the prior
/// map survey and one 45 s trial); the report goes to `QW_REPORT_DIR` (default: a temp dir,
/// removed afterwards) to be looked at.
#[test]
fn real_pushed_trial_report() {
    use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
    use quadwheel_eval::nav::{eval_nav, NavEvalConfig};
    use quadwheel_eval::nav_tracker::WheelTracker;
    let world = World::default_world();
    let (map, _) = build_prior_map(&world, &MapBuildConfig::default()).expect("map builds");
    let tracker = quadwheel_policy::TrackerKind::Wheels(WheelTracker::new(
        &quadwheel_robot::RobotConfig::default(),
    ));
    let rec =
        quadwheel_eval::nav::NavRecovery::Scripted(quadwheel_eval::nav::ScriptedStandUp::new(0));
    let r = eval_nav(
        &world,
        &map,
        &tracker,
        Some(&rec),
        &NavEvalConfig::default(),
        1,
        true,
        5,
    )
    .expect("eval runs");
    let keep = std::env::var("QW_REPORT_DIR").ok().map(PathBuf::from);
    let dir = keep.clone().unwrap_or_else(|| temp_dir("real"));
    let summary = serde_json::to_value(&r).expect("summary");
    let trial = &r.per_trial[0];
    assert!(!trial.velocity.is_empty() && trial.velocity.len() == trial.driven.len());
    let rep = write_demo_report(&dir, &world, &map.global_costmap(), trial, &summary)
        .expect("report writes");
    check_report(&rep, &dir);
    eprintln!("report in {}", dir.display());
    assert_eq!(r.success_rate, 1.0, "{:?}", trial.failure);
    assert_eq!(r.falls, 1);
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
