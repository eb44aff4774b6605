//! The demo's MCAP recording (issue 9, part 3): written from a hand-built trial and from a real
//! pushed trial of the whole stack, read back with `mcap::MessageStream`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use quadwheel_eval::nav::{NavTrial, DEPTH_POINTS_PER_FRAME};
use quadwheel_eval::recording::{base64, to_ns, write_mcap, RecordingStats};
use quadwheel_map::Costmap2D;
use quadwheel_nav::supervisor::Transition;
use quadwheel_nav::Mode;
use quadwheel_robot::World;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qw_recording_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// What was read back, per topic: (schema name, schema encoding, message encoding, log times,
/// parsed messages).
#[derive(Default)]
struct Topic {
    schema: String,
    schema_encoding: String,
    encoding: String,
    times: Vec<u64>,
    msgs: Vec<serde_json::Value>,
}

fn read_back(path: &Path) -> BTreeMap<String, Topic> {
    let buf = std::fs::read(path).expect("read mcap");
    let mut out: BTreeMap<String, Topic> = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).expect("mcap header") {
        let m = m.expect("message decodes");
        let t = out.entry(m.channel.topic.clone()).or_default();
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        t.schema = s.name.clone();
        t.schema_encoding = s.encoding.clone();
        serde_json::from_slice::<serde_json::Value>(&s.data).expect("schema is JSON");
        t.encoding = m.channel.message_encoding.clone();
        t.times.push(m.log_time);
        t.msgs
            .push(serde_json::from_slice(&m.data).expect("message is JSON"));
    }
    // The summary section is there too (Foxglove seeks with it).
    let summary = mcap::Summary::read(&buf)
        .expect("summary reads")
        .expect("summary present");
    assert_eq!(summary.channels.len(), out.len());
    out
}

/// Checks what every recording must satisfy against its trial; returns the topics.
fn check(
    path: &Path,
    stats: &RecordingStats,
    trial: &NavTrial,
    costmap: &Costmap2D,
) -> BTreeMap<String, Topic> {
    let topics = read_back(path);
    let n = trial.driven.len();
    let mut expect: Vec<(&str, &str, usize)> = vec![
        ("/robot/pose", "foxglove.PoseInFrame", n),
        (
            "/robot/pose_estimate",
            "foxglove.PoseInFrame",
            trial.estimated.len(),
        ),
        ("/tf", "foxglove.FrameTransform", n),
        ("/map", "foxglove.Grid", 1),
        ("/obstacles", "foxglove.SceneUpdate", 1),
        ("/goal", "foxglove.PoseInFrame", 1),
        (
            "/supervisor/mode",
            "quadwheel.SupervisorMode",
            trial.modes.len() + 1,
        ),
        ("/cmd_vel", "quadwheel.Twist2D", trial.velocity.len()),
        ("/measured_vel", "quadwheel.Twist2D", trial.velocity.len()),
        (
            "/localization/error",
            "quadwheel.LocalizationError",
            trial.loc_error.len(),
        ),
    ];
    if !trial.plans.is_empty() {
        expect.push(("/plan", "foxglove.PosesInFrame", trial.plans.len()));
    }
    if !trial.depth_points.is_empty() {
        expect.push((
            "/depth_points",
            "foxglove.PointCloud",
            trial.depth_points.len(),
        ));
    }
    for (topic, schema, count) in &expect {
        let t = topics
            .get(*topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(&t.schema, schema, "{topic}");
        assert_eq!(t.schema_encoding, "jsonschema", "{topic}");
        assert_eq!(t.encoding, "json", "{topic}");
        assert_eq!(t.msgs.len(), *count, "{topic} message count");
        assert_eq!(stats.per_topic.get(*topic), Some(count), "{topic} stats");
        assert!(
            t.times.windows(2).all(|w| w[0] <= w[1]),
            "{topic}: log times not monotone"
        );
    }
    let total: usize = topics.values().map(|t| t.msgs.len()).sum();
    assert_eq!(total, stats.messages);
    assert_eq!(stats.bytes, std::fs::metadata(path).expect("meta").len());
    // Poses: the true pose at its time, yaw as a unit quaternion about z.
    let poses = &topics["/robot/pose"];
    for (k, (m, p)) in poses.msgs.iter().zip(&trial.driven).enumerate() {
        let pos = &m["pose"]["position"];
        assert!((pos["x"].as_f64().expect("x") - p[0]).abs() < 1e-9);
        assert!((pos["y"].as_f64().expect("y") - p[1]).abs() < 1e-9);
        let q = &m["pose"]["orientation"];
        let yaw = 2.0
            * q["z"]
                .as_f64()
                .expect("qz")
                .atan2(q["w"].as_f64().expect("qw"));
        assert!((yaw - p[2]).sin().abs() < 1e-9 && (yaw - p[2]).cos() > 0.0);
        assert_eq!(m["frame_id"], "world");
        let ts = &m["timestamp"];
        let ns =
            ts["sec"].as_u64().expect("sec") * 1_000_000_000 + ts["nsec"].as_u64().expect("nsec");
        assert_eq!(ns, poses.times[k]);
        if let Some(v) = trial.velocity.get(k) {
            assert_eq!(ns, to_ns(v.0));
        }
    }
    // The grid carries the costmap byte for byte.
    let g = &topics["/map"].msgs[0];
    assert_eq!(g["column_count"].as_u64(), Some(costmap.width as u64));
    assert_eq!(g["data"].as_str(), Some(base64(&costmap.data).as_str()));
    assert_eq!(
        g["data"].as_str().map(str::len),
        Some(costmap.data.len().div_ceil(3) * 4)
    );
    // Modes: NAVIGATE first, then each transition's target mode.
    let modes: Vec<&str> = topics["/supervisor/mode"]
        .msgs
        .iter()
        .map(|m| m["mode"].as_str().expect("mode"))
        .collect();
    assert_eq!(modes[0], "NAVIGATE");
    for (m, tr) in modes[1..].iter().zip(&trial.modes) {
        assert_eq!(*m, tr.to.to_string());
    }
    // Point clouds: 12-byte xyz points, as many as recorded.
    if let Some(t) = topics.get("/depth_points") {
        for (m, (_, pts)) in t.msgs.iter().zip(&trial.depth_points) {
            assert_eq!(m["point_stride"].as_u64(), Some(12));
            let b64 = m["data"].as_str().expect("data");
            assert_eq!(b64.len(), (pts.len() * 12).div_ceil(3) * 4);
        }
    }
    // No temp file left behind.
    let dir = path.parent().expect("dir");
    let left: Vec<_> = std::fs::read_dir(dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    topics
}

fn tr(t: f64, from: Mode, to: Mode, reason: &str) -> Transition {
    Transition {
        time_s: t,
        from,
        to,
        reason: reason.into(),
    }
}

#[test]
fn base64_matches_rfc4648_vectors() {
    let cases = [
        ("", ""),
        ("f", "Zg=="),
        ("fo", "Zm8="),
        ("foo", "Zm9v"),
        ("foob", "Zm9vYg=="),
        ("fooba", "Zm9vYmE="),
        ("foobar", "Zm9vYmFy"),
    ];
    for (a, b) in cases {
        assert_eq!(base64(a.as_bytes()), b);
    }
    assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
}

/// A hand-built 10 s trial with two plans, a fall and depth points: exact counts.
#[test]
fn hand_built_trial_recording_reads_back() {
    let world = World::default_world();
    let costmap = Costmap2D {
        origin: [-2.0, -4.0],
        resolution: 0.1,
        width: 37,
        height: 20,
        data: (0..740).map(|i| (i % 256) as u8).collect(),
    };
    let (a, b) = ((world.start.x, world.start.y), (world.goal.x, world.goal.y));
    let lerp = |f: f64| (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
    let plan: Vec<(f64, f64)> = (0..=10).map(|i| lerp(i as f64 / 10.0)).collect();
    let n = 100;
    let driven: Vec<[f64; 3]> = (1..=n)
        .map(|i| {
            let p = lerp(i as f64 / n as f64 * 0.5);
            [p.0, p.1, 0.1 * i as f64]
        })
        .collect();
    let estimated = driven.iter().map(|p| [p[0] + 0.02, p[1], p[2]]).collect();
    let velocity = (1..=n)
        .map(|i| (i as f64 * 0.1, [0.5, 0.0, 0.1], [0.45, 0.01, 0.12]))
        .collect();
    let trial = NavTrial {
        trial: 0,
        success: false,
        failure: None,
        time_s: 10.0,
        time_limit_s: 60.0,
        route_m: 14.0,
        final_distance_m: 7.0,
        start: [a.0, a.1, 0.0],
        pushed_at_s: Some(4.0),
        recovered: true,
        loc_rmse_m: 0.03,
        loc_max_error_m: 0.08,
        loc_losses: 0,
        loc_relocalizations: 1,
        odometry_applied_refused: [0, 0],
        loc_error: (0..100).map(|i| [i as f64 * 0.1, 0.03]).collect(),
        replans: 2,
        mppi_ms: 2.0,
        driven,
        estimated,
        first_plan: plan.clone(),
        last_plan: plan[2..].to_vec(),
        modes: vec![
            tr(4.1, Mode::Navigate, Mode::Recover, "fall: tilt"),
            tr(6.0, Mode::Recover, Mode::Relocalize, "clearance passed"),
            tr(6.5, Mode::Relocalize, Mode::Navigate, "relocalized"),
        ],
        velocity,
        plans: vec![(0.0, plan.clone()), (6.5, plan[2..].to_vec())],
        depth_points: (0..100)
            .map(|i| {
                let k = i % 7;
                (
                    i as f64 * 0.1,
                    (0..k * 40).map(|j| [j as f32, 1.0, 0.5]).collect(),
                )
            })
            .collect(),
    };
    let dir = temp_dir("hand");
    let path = dir.join("run.mcap");
    let stats = write_mcap(&path, &world, &costmap, &trial).expect("writes");
    eprintln!("{stats:?}");
    let topics = check(&path, &stats, &trial, &costmap);
    assert_eq!(topics.len(), 12, "{:?}", topics.keys().collect::<Vec<_>>());
    assert_eq!(stats.end_ns, 10_000_000_000);
    let plans = &topics["/plan"];
    assert_eq!(plans.times, vec![0, 6_500_000_000]);
    assert_eq!(plans.msgs[1]["poses"].as_array().map(Vec::len), Some(9));
    let cubes = &topics["/obstacles"].msgs[0]["entities"][0]["cubes"];
    assert_eq!(cubes.as_array().map(Vec::len), Some(world.boxes.len()));
    // Rewrites atomically over an existing file.
    let again = write_mcap(&path, &world, &costmap, &trial).expect("rewrites");
    assert_eq!(again.bytes, stats.bytes);
    // A costmap whose data does not match its size is refused.
    let bad = Costmap2D {
        data: vec![0; 3],
        ..costmap
    };
    assert!(write_mcap(&dir.join("bad.mcap"), &world, &bad, &trial).is_err());
    assert!(!dir.join("bad.mcap").exists());
    // A directory that cannot be made (its parent is a file) is an I/O error naming the path.
    let blocked = path.join("sub").join("run.mcap");
    match write_mcap(&blocked, &world, &costmap, &trial) {
        Err(e @ quadwheel_eval::mapbuild::EvalError::Io { .. }) => {
            assert!(e.to_string().contains("run.mcap"), "{e}")
        }
        other => panic!("expected an I/O error, got {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A real pushed trial (wheel tracker, teleport recovery, seed 5 as in tests/report.rs) on the
/// default world, recorded (kept in `QW_RECORDING_DIR` when set).
#[test]
fn real_pushed_trial_recording() {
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
    let cfg = NavEvalConfig::default();
    let r = eval_nav(&world, &map, &tracker, Some(&rec), &cfg, 1, true, 5).expect("eval runs");
    let trial = &r.per_trial[0];
    let keep = std::env::var("QW_RECORDING_DIR").ok().map(PathBuf::from);
    let dir = keep.clone().unwrap_or_else(|| temp_dir("real"));
    let path = dir.join("run.mcap");
    let costmap = map.global_costmap();
    let t0 = std::time::Instant::now();
    let stats = write_mcap(&path, &world, &costmap, trial).expect("writes");
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "{}: {} bytes, {} messages in {secs:.2}s, {:?}",
        path.display(),
        stats.bytes,
        stats.messages,
        stats.per_topic
    );
    assert!(secs < 5.0);
    // The trial recorded what the recording shows: plans (first + replans) and depth frames.
    assert_eq!(trial.plans.len(), trial.replans);
    assert_eq!(trial.plans[0].0, 0.0);
    assert_eq!(trial.depth_points.len(), trial.loc_error.len());
    let frames_with_points = trial
        .depth_points
        .iter()
        .filter(|f| !f.1.is_empty())
        .count();
    assert!(
        frames_with_points * 10 >= trial.depth_points.len() * 9,
        "{frames_with_points}"
    );
    for (t, pts) in &trial.depth_points {
        assert!(
            pts.len() <= DEPTH_POINTS_PER_FRAME,
            "{t}: {} points",
            pts.len()
        );
        assert!(pts.iter().flatten().all(|c| c.is_finite()));
    }
    // Depth points lie in the hall: above the floor (less noise and estimate error) and
    // below the tallest box.
    let top = world
        .boxes
        .iter()
        .map(|b| b.center[2] + b.size[2] / 2.0)
        .fold(0.0, f64::max);
    let all: Vec<&[f32; 3]> = trial.depth_points.iter().flat_map(|f| &f.1).collect();
    let inside = all
        .iter()
        .filter(|p| f64::from(p[2]) > -0.15 && f64::from(p[2]) < top + 0.15)
        .count();
    assert!(
        inside as f64 >= 0.95 * all.len() as f64,
        "{inside} of {}",
        all.len()
    );
    let topics = check(&path, &stats, trial, &costmap);
    assert!(topics.contains_key("/depth_points") && topics.contains_key("/plan"));
    let modes = &topics["/supervisor/mode"].msgs;
    assert!(
        modes.iter().any(|m| m["mode"] == "RECOVER"),
        "the push shows"
    );
    // The file stays small enough to share: under 20 MB for a 45 s trial.
    assert!(stats.bytes < 20_000_000, "{} bytes", stats.bytes);
    if keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
