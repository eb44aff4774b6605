//! Locomotion evaluations: the R^2 fit on known data, and the tracking / terrain protocols run end
//! to end with policy files made here (a 1-iteration PPO policy of the task's layout, and scripted
//! policies whose last layer is a constant: standing still, or driving all wheels forward).
#![allow(clippy::field_reassign_with_default)]

use quadwheel_eval::locomotion::*;
use quadwheel_rl::policy::Policy;
use quadwheel_rl::trainer::{Trainer, TrainerOptions};
use quadwheel_robot::{RobotConfig, NUM_LEG_JOINTS};
use quadwheel_sim::TerrainKind;
use quadwheel_tasks::locomotion::{locomotion_layout, LocomotionEnv, LocomotionTrainConfig};
use std::path::PathBuf;
use std::sync::OnceLock;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qw-eval-loco-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cfg() -> LocomotionTrainConfig {
    LocomotionTrainConfig::default()
}

/// Policies made once per test binary: (trained for 1 iteration, stand still, drive forward).
struct Policies {
    trained: Policy,
    stand: Policy,
    drive: Policy,
}

fn policies() -> &'static Policies {
    static P: OnceLock<Policies> = OnceLock::new();
    P.get_or_init(|| {
        let mut c = cfg();
        c.terrain.rows = 1;
        c.terrain.columns = vec![TerrainKind::Flat];
        c.task.domain_rand.friction = vec![1.0];
        let mut ppo = c.ppo.clone();
        ppo.actor_hidden = vec![32, 32];
        ppo.critic_hidden = vec![32, 32];
        ppo.num_steps_per_env = 8;
        ppo.num_mini_batches = 2;
        ppo.num_learning_epochs = 1;
        let dir = tmp_dir("policy");
        let env = LocomotionEnv::new(
            c.task.clone(),
            RobotConfig::default(),
            &c.terrain,
            c.physics.clone(),
            4,
            1,
            5,
        )
        .unwrap();
        let mut trainer = Trainer::new(
            env,
            ppo,
            TrainerOptions {
                out_dir: Some(dir.clone()),
            },
        )
        .unwrap();
        trainer.run(1, |_| {}).unwrap();
        let layout = locomotion_layout(&c.task);
        let trained = Policy::load(&dir.join("policy.safetensors"), &layout).unwrap();
        // Scripted policies: the last layer's weights zeroed, its bias the constant action.
        let mut scripted = |name: &str, wheel: f32| {
            let spec = trainer.ppo.actor.spec().clone();
            let l = spec.num_layers() - 1;
            let (wo, bo) = spec.layer_offsets(l);
            let fo = spec.sizes[l + 1];
            let p = trainer.ppo.actor.params_mut();
            p[wo..bo].iter_mut().for_each(|v| *v = 0.0);
            for (j, b) in p[bo..bo + fo].iter_mut().enumerate() {
                *b = if j >= NUM_LEG_JOINTS { wheel } else { 0.0 };
            }
            let path = dir.join(format!("{name}.safetensors"));
            trainer.save_policy(&path).unwrap();
            Policy::load(&path, &layout).unwrap()
        };
        let stand = scripted("stand", 0.0);
        // 1.0 x wheel scale 10 rad/s: ~0.8 m/s on 0.08 m wheels.
        let drive = scripted("drive", 1.0);
        let _ = std::fs::remove_dir_all(&dir);
        Policies {
            trained,
            stand,
            drive,
        }
    })
}

#[test]
fn fit_line_on_known_data() {
    // The textbook set: y on x = 1..5 has slope 0.6, intercept 2.2, R^2 = 0.6.
    let f = fit_line(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 5.0, 4.0, 5.0]);
    assert!((f.slope - 0.6).abs() < 1e-12, "{f:?}");
    assert!((f.intercept - 2.2).abs() < 1e-12, "{f:?}");
    assert!((f.r2 - 0.6).abs() < 1e-12, "{f:?}");
    // Against y = x: residuals 1, 2, 2, 0, 0 -> SS 9 over SS_tot 6.
    assert!((f.r2_ideal - (1.0 - 9.0 / 6.0)).abs() < 1e-12, "{f:?}");
    assert!(
        (f.rmse_ideal - (9.0f64 / 5.0).sqrt()).abs() < 1e-12,
        "{f:?}"
    );
    assert_eq!(f.n, 5);
    // An exact line.
    let x: Vec<f64> = (0..20).map(|i| i as f64 * 0.1 - 1.0).collect();
    let y: Vec<f64> = x.iter().map(|v| 0.9 * v - 0.05).collect();
    let g = fit_line(&x, &y);
    assert!(
        (g.r2 - 1.0).abs() < 1e-12
            && (g.slope - 0.9).abs() < 1e-12
            && (g.intercept + 0.05).abs() < 1e-12,
        "{g:?}"
    );
    // Undefined cases are NaN, not a panic.
    assert!(fit_line(&[1.0], &[2.0]).r2.is_nan());
    assert!(fit_line(&[], &[]).slope.is_nan());
    assert!(fit_line(&[1.0, 2.0], &[3.0, 3.0]).r2.is_nan());
}

#[test]
fn tracking_eval_is_well_formed_and_deterministic() {
    let p = policies();
    let c = cfg();
    let opts = TrackingOptions {
        max_episode_s: 8.0,
        ..TrackingOptions::default()
    };
    let a = eval_tracking_with(&p.trained, &c, RobotConfig::default(), &opts, 5, 11, 2).unwrap();
    assert_eq!(a.episodes, 5);
    let e = a.ends;
    assert_eq!(e.left_arena + e.fell + e.timed_out + e.unstable, 5, "{e:?}");
    assert_eq!(a.holds, a.samples.len());
    assert_eq!(a.fits.vx.n, a.holds);
    let ranges = [c.task.vx, c.task.vy, c.task.wz];
    for s in &a.samples {
        assert!(s.episode < 5);
        for ((c, m), r) in s.commanded.iter().zip(&s.measured).zip(&ranges) {
            assert!(*c >= r[0] && *c <= r[1], "{s:?}");
            assert!(m.is_finite(), "{s:?}");
        }
        assert!(
            s.window_s > 0.0 && s.window_s <= opts.hold_s / 2.0 + 1e-9,
            "{s:?}"
        );
    }
    for r in a.r2.to_array() {
        assert!(r.is_nan() || r <= 1.0 + 1e-12, "r2 {r}");
    }
    // The JSON has the CLI contract's keys.
    let j = serde_json::to_value(&a).unwrap();
    assert_eq!(j["episodes"], 5);
    for k in ["vx", "vy", "wz"] {
        assert!(j["r2"].get(k).is_some(), "{j}");
    }
    // Same seed, other thread count: identical; another seed: other commands.
    let b = eval_tracking_with(&p.trained, &c, RobotConfig::default(), &opts, 5, 11, 1).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    let other =
        eval_tracking_with(&p.trained, &c, RobotConfig::default(), &opts, 5, 12, 2).unwrap();
    let first = |t: &TrackingEval| t.samples.first().map(|s| s.commanded);
    if a.holds > 0 && other.holds > 0 {
        assert_ne!(first(&a), first(&other));
    }
}

#[test]
fn tracking_protocol_measures_what_the_robot_does() {
    let p = policies();
    let c = cfg();
    let opts = TrackingOptions {
        max_episode_s: 6.0,
        ..TrackingOptions::default()
    };
    // Standing still: it never leaves the arena, every hold measures ~0 whatever the command.
    let s = eval_tracking_with(&p.stand, &c, RobotConfig::default(), &opts, 2, 3, 2).unwrap();
    assert_eq!(s.ends.timed_out, 2, "{:?}", s.ends);
    assert!(s.holds >= 4, "holds {}", s.holds);
    for smp in &s.samples {
        assert!(
            smp.measured[0].abs() < 0.05
                && smp.measured[1].abs() < 0.05
                && smp.measured[2].abs() < 0.05,
            "{smp:?}"
        );
    }
    assert!(
        s.fits.vx.slope.abs() < 0.05 && s.fits.wz.slope.abs() < 0.05,
        "{:?}",
        s.fits
    );
    // Driving the wheels at a constant speed: measured vx is that speed, it leaves the 8 m arena.
    let d = eval_tracking_with(
        &p.drive,
        &c,
        RobotConfig::default(),
        &TrackingOptions::default(),
        2,
        3,
        2,
    )
    .unwrap();
    assert_eq!(d.ends.left_arena, 2, "{:?}", d.ends);
    for smp in &d.samples {
        assert!((smp.measured[0].abs() - 0.8).abs() < 0.2, "{smp:?}");
    }
}

#[test]
fn tracking_plots_are_written() {
    let p = policies();
    let opts = TrackingOptions {
        max_episode_s: 6.0,
        ..TrackingOptions::default()
    };
    let t = eval_tracking_with(&p.stand, &cfg(), RobotConfig::default(), &opts, 2, 3, 2).unwrap();
    let dir = tmp_dir("track-plots");
    let files = write_tracking_plots(&t, &dir).unwrap();
    assert_eq!(files.len(), 3);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        assert!(
            bytes.len() > 2000 && bytes.starts_with(b"\x89PNG"),
            "{} ({} bytes)",
            f.display(),
            bytes.len()
        );
    }
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(left.is_empty(), "temp files left: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn terrain_eval_is_well_formed_and_plotted() {
    let p = policies();
    let e = eval_terrain(&p.trained, &cfg(), 1, 5, 2).unwrap();
    let d = TerrainOptions::default();
    let names: Vec<(String, String)> = e
        .curves
        .iter()
        .map(|c| (c.terrain.clone(), c.direction.clone()))
        .collect();
    let want = [
        ("slope", "ascent"),
        ("slope", "descent"),
        ("step", "ascent"),
        ("step", "descent"),
    ];
    assert_eq!(
        names,
        want.map(|(a, b)| (a.to_string(), b.to_string())).to_vec()
    );
    for c in &e.curves {
        let values = if c.terrain == "slope" {
            &d.slope_levels_deg
        } else {
            &d.step_levels_m
        };
        assert_eq!(
            c.levels.iter().map(|l| l.value).collect::<Vec<_>>(),
            *values
        );
        assert_eq!(c.levels.first().unwrap().difficulty, 0.0);
        assert!((c.levels.last().unwrap().difficulty - 1.0).abs() < 1e-12);
        assert!(c
            .levels
            .windows(2)
            .all(|w| w[1].difficulty > w[0].difficulty));
        for l in &c.levels {
            assert_eq!(l.trials, 1);
            let f = l.failures;
            assert_eq!(
                l.successes + f.trunk_contact + f.fell + f.timeout + f.unstable,
                1,
                "{l:?}"
            );
            assert!((0.0..=1.0).contains(&l.success_rate));
            assert!((l.std_err - (l.success_rate * (1.0 - l.success_rate)).sqrt()).abs() < 1e-12);
        }
    }
    // 20 deg is half of the 40 deg maximum; 0.15 m is half of 0.05..0.25 m.
    let slope20 = e.curves[0].levels.iter().find(|l| l.value == 20.0).unwrap();
    assert!((slope20.difficulty - 0.5).abs() < 1e-12);
    let step15 = e.curves[2].levels.iter().find(|l| l.value == 0.15).unwrap();
    assert!((step15.difficulty - 0.5).abs() < 1e-9);
    let j = serde_json::to_value(&e).unwrap();
    assert!(
        j["curves"][0]["levels"][0].get("success_rate").is_some(),
        "{j}"
    );
    let dir = tmp_dir("terrain-plot");
    let png = dir.join("terrain.png");
    write_terrain_plot(&e, &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert!(
        bytes.len() > 5000 && bytes.starts_with(b"\x89PNG"),
        "{} bytes",
        bytes.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn terrain_protocol_succeeds_by_leaving_the_tile_and_is_deterministic() {
    let p = policies();
    let opts = TerrainOptions {
        slope_levels_deg: vec![0.0, 10.0],
        step_levels_m: vec![0.05, 0.1],
        ..TerrainOptions::default()
    };
    // Standing still never leaves the tile: every trial times out.
    let s = eval_terrain_with(&p.stand, &cfg(), RobotConfig::default(), &opts, 2, 9, 2).unwrap();
    for c in &s.curves {
        for l in &c.levels {
            assert_eq!(l.failures.timeout, 2, "{} {} {l:?}", c.terrain, c.direction);
        }
    }
    // Driving straight on flat ground (slope level 0) leaves the 8 m tile in ~5 s, both headings.
    let d = eval_terrain_with(&p.drive, &cfg(), RobotConfig::default(), &opts, 2, 9, 2).unwrap();
    for c in &d.curves[..2] {
        let flat = &c.levels[0];
        assert_eq!(flat.success_rate, 1.0, "{} {flat:?}", c.direction);
        assert!(flat.mean_time_s > 3.0 && flat.mean_time_s < 8.0, "{flat:?}");
    }
    let d1 = eval_terrain_with(&p.drive, &cfg(), RobotConfig::default(), &opts, 2, 9, 1).unwrap();
    assert_eq!(
        serde_json::to_string(&d).unwrap(),
        serde_json::to_string(&d1).unwrap()
    );
}
