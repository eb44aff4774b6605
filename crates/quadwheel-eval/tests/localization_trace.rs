//! Per-frame traces of the localization evaluation (diagnostics, ignored by default):
//! `QW_LOC_TRACE=<csv>` records `QW_TRIALS` (default 4, seed `QW_SEED`) policy-tracker trials of the
//! default world and writes one line per frame and mode (error, truth, status, fitness, innovation,
//! filter height std, unobserved directions). `QW_DEGEN`, `QW_MAXCOND`,
//! `QW_STDLOSS`, `QW_RETRY`, `QW_CV_ACC`, `QW_CV_ANG` override localizer settings;
//! `QW_TRACKER=wheels` drives with the legs-locked wheel tracker.
//! `cargo test --release -p quadwheel-eval --test localization_trace -- --ignored --nocapture`

use quadwheel_eval::localization::{localizer_config_for, record_trial, LocalizationEvalConfig};
use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
use quadwheel_loc::eval::replay;
use quadwheel_loc::{FusionMode, LocalizerConfig};
use quadwheel_map::VoxelMap;
use quadwheel_robot::{RobotConfig, World};
use quadwheel_tasks::locomotion::LocomotionTrainConfig;
use std::io::Write;
use std::path::Path;

fn repo(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
}

fn prior(world: &World) -> VoxelMap {
    let cfg = MapBuildConfig::default();
    let path = repo(&format!("out/maps/{}.qwmap", world.name));
    if let Ok((mut m, name)) = VoxelMap::load(&path, cfg.map) {
        if name == world.name {
            m.update_esdf();
            return m;
        }
    }
    build_prior_map(world, &cfg).expect("map builds").0
}

#[test]
#[ignore = "diagnostics: QW_LOC_TRACE=<csv> cargo test --release --test localization_trace -- --ignored"]
fn localization_trace() {
    let out = std::env::var("QW_LOC_TRACE").unwrap_or_else(|_| "/tmp/loc_trace.csv".into());
    let trials: usize = std::env::var("QW_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let seed: u64 = std::env::var("QW_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let world = World::default_world();
    let map = prior(&world);
    let lcfg = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).expect("config");
    let mut policy = quadwheel_eval::nav_policy::load_tracker(
        &repo("policies/locomotion.safetensors"),
        &lcfg.task,
        &RobotConfig::default(),
        Some(seed),
    )
    .expect("policy");
    let mut wheels = quadwheel_eval::nav_tracker::WheelTracker::new(&RobotConfig::default());
    let tracker: &mut dyn quadwheel_eval::nav_tracker::VelocityTracker =
        if std::env::var("QW_TRACKER").is_ok_and(|v| v == "wheels") {
            &mut wheels
        } else {
            &mut policy
        };
    let mut cfg = LocalizationEvalConfig {
        ..LocalizationEvalConfig::default()
    };
    let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
    if let Some(v) = env("QW_DEGEN") {
        cfg.localizer.registration.degenerate_condition = v;
    }
    if let Some(v) = env("QW_MAXCOND") {
        cfg.localizer.registration.max_condition = v;
    }
    if let Some(v) = env("QW_CV_ACC") {
        cfg.localizer.constant_velocity.accel_noise_density = v;
    }
    if let Some(v) = env("QW_STDLOSS") {
        cfg.localizer.lost_on_std_when_corrected = v > 0.0;
    }
    if let Some(v) = env("QW_RETRY") {
        cfg.localizer.retry_from_last_good = v > 0.0;
    }
    if let Some(v) = env("QW_CV_VERT") {
        cfg.localizer.constant_velocity.vertical_accel_noise_density = Some(v);
    }
    if let Some(v) = env("QW_CV_ANG") {
        cfg.localizer.constant_velocity.angular_accel_noise_density = v;
    }
    eprintln!("{:?}", cfg.localizer.registration);
    let loc = localizer_config_for(&cfg.localizer, &cfg.camera);
    let mut f = std::fs::File::create(&out).expect("trace file");
    writeln!(f, "trial,mode,t,err,ex,ey,ez,x,y,yaw,status,verdict,cond,rms,inl,sinl,d2,corrected,event,sx,sy,valid,struct").unwrap();
    let mut worst = 0.0f64;
    for trial in 0..trials {
        let (log, init, _, _) =
            record_trial(&world, &map, tracker, &cfg, trial, seed).expect("trial");
        for mode in [FusionMode::Inertial, FusionMode::VisionOnly] {
            let r = replay(&log, LocalizerConfig { mode, ..loc }, init, &map).expect("replay");
            for ((u, e), tr) in r.updates.iter().zip(&r.errors).zip(&log.truth) {
                let d = u.pose.translation.vector - tr.translation.vector;
                let (_, _, yaw) = tr.rotation.euler_angles();
                let fit = &u.fitness;
                writeln!(
                    f,
                    "{trial},{mode:?},{:.2},{e:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:?},{:?},{:.1},{:.4},{:.3},{:.3},{:.2},{},{:?},{:.4},{},{},{}",
                    u.stamp,
                    d.x,
                    d.y,
                    d.z,
                    tr.translation.x,
                    tr.translation.y,
                    yaw,
                    u.status,
                    fit.verdict,
                    fit.condition_number,
                    fit.rms_residual,
                    fit.inlier_ratio,
                    fit.structure_inlier_ratio,
                    u.mahalanobis2.unwrap_or(-1.0),
                    u.corrected,
                    u.event,
                    u.covariance[(2, 2)].sqrt(),
                    fit.unobserved_directions,
                    fit.valid_points,
                    fit.structure_points,
                )
                .unwrap();
            }
            if mode == FusionMode::Inertial {
                worst = worst.max(r.rmse(cfg.skip_frames));
            }
        }
    }
    eprintln!("worst fused trial RMSE {worst:.4} m, trace in {out}");
    assert!(worst.is_finite() && worst < 1.0, "worst fused RMSE {worst}");
}

#[test]
#[ignore = "diagnostics"]
fn localization_frame_probe() {
    use quadwheel_loc::registration::extract_points;
    use quadwheel_map::SignedDistanceField;
    let trial: usize = std::env::var("QW_TRIAL")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let times: Vec<f64> = std::env::var("QW_TIMES")
        .unwrap_or("5,10,12,14".into())
        .split(',')
        .filter_map(|s| s.parse().ok())
        .collect();
    let world = World::default_world();
    let map = prior(&world);
    let lcfg = LocomotionTrainConfig::from_file(&repo("configs/locomotion.toml")).expect("config");
    let mut tracker = quadwheel_eval::nav_policy::load_tracker(
        &repo("policies/locomotion.safetensors"),
        &lcfg.task,
        &RobotConfig::default(),
        Some(0),
    )
    .expect("policy");
    let cfg = LocalizationEvalConfig::default();
    let loc = localizer_config_for(&cfg.localizer, &cfg.camera);
    let body_cam = loc.camera.body_cam();
    let mut log = None;
    for t in 0..=trial {
        log = Some(record_trial(&world, &map, &mut tracker, &cfg, t, 0).expect("trial"));
    }
    let (log, _, _, _) = log.expect("log");
    for &tq in &times {
        let Some(i) = log.frames.iter().position(|f| f.stamp >= tq) else {
            continue;
        };
        let pts = extract_points(&log.frames[i], &body_cam, &loc.registration);
        {
            let fr = &log.frames[i];
            let (w, h) = (fr.intrinsics.width, fr.intrinsics.height);
            let mut buf = format!("P5\n{w} {h}\n255\n").into_bytes();
            buf.extend(fr.depth.iter().map(|&z| {
                if z.is_finite() {
                    (z / 8.0 * 255.0).clamp(0.0, 255.0) as u8
                } else {
                    0
                }
            }));
            std::fs::write(format!("/tmp/loc/frame_{trial}_{tq}.pgm"), buf).unwrap();
        }
        let tr = log.truth[i];
        let (r, p, y) = tr.rotation.euler_angles();
        let mut bins = [[0usize; 4]; 6]; // by world z band: count, valid, structure, inlier
        let mut sum_d = [0.0f64; 6];
        for pb in &pts {
            let pw = tr * pb;
            let band = ((pw.z + 0.1) / 0.3).floor().clamp(0.0, 5.0) as usize;
            bins[band][0] += 1;
            if let Some((d, g)) = map.distance_and_gradient(&pw) {
                bins[band][1] += 1;
                if g.z.abs() < 0.7 * g.norm() {
                    bins[band][2] += 1;
                }
                if d.abs() < 0.04 {
                    bins[band][3] += 1;
                }
                sum_d[band] += d;
            }
        }
        eprintln!(
            "t {:.1} truth ({:.3},{:.3},{:.3}) rpy ({:.3},{:.3},{:.3}) pts {}",
            log.frames[i].stamp,
            tr.translation.x,
            tr.translation.y,
            tr.translation.z,
            r,
            p,
            y,
            pts.len()
        );
        for b in 0..6 {
            eprintln!(
                "  z band {:.1}..: n {} valid {} struct {} inl {} mean d {:.4}",
                -0.1 + 0.3 * b as f64,
                bins[b][0],
                bins[b][1],
                bins[b][2],
                bins[b][3],
                sum_d[b] / bins[b][1].max(1) as f64
            );
        }
    }
    assert!(!times.is_empty());
}

#[test]
#[ignore = "diagnostics"]
fn localization_map_probe() {
    use quadwheel_map::SignedDistanceField;
    let world = World::default_world();
    let map = prior(&world);
    for y in [-1.8, 0.0, 1.6] {
        for x in [
            -1.0, 1.0, 3.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
        ] {
            let p = nalgebra::Point3::new(x, y, 0.02);
            let q = nalgebra::Point3::new(x, y, 0.3);
            let a = map.distance_and_gradient(&p);
            let b = map.distance_and_gradient(&q);
            eprintln!(
                "({x},{y}) z0.02 {:?}  z0.3 {:?}",
                a.map(|(d, g)| (d, g.z / g.norm())),
                b.map(|(d, g)| (d, g.z / g.norm()))
            );
        }
    }
    for x in [6.0, 10.0] {
        for z in [1.2, 1.3, 1.4, 1.45, 1.5, 1.55, 1.6, 1.7] {
            let a = map.distance_and_gradient(&nalgebra::Point3::new(x, -2.98, z));
            let b = map.distance_and_gradient(&nalgebra::Point3::new(x, -3.1, z));
            eprintln!(
                "wall x {x} z {z}: face+2cm {:?}  above {:?}",
                a.map(|(d, g)| (d, g.z / g.norm())),
                b.map(|(d, g)| (d, g.z / g.norm()))
            );
        }
    }
    assert!(map
        .distance(&nalgebra::Point3::new(1.0, 0.0, 0.02))
        .is_some());
}
