//! `eval recovery --plot`: the time-to-success PNG is written atomically, and a bad path is named.
use quadwheel_tasks::recovery::RecoveryEvalRow;

fn row(terrain: &str, times: Vec<f64>, trials: usize) -> RecoveryEvalRow {
    RecoveryEvalRow {
        terrain: terrain.into(),
        trials,
        success_rate: times.len() as f64 / trials as f64,
        mean_time_s: times.iter().sum::<f64>() / times.len() as f64,
        success_ci95: quadwheel_tasks::recovery::wilson_ci95(times.len(), trials),
        mean_time_ci95: quadwheel_tasks::recovery::mean_ci95(&times),
        median_time_s: times[times.len() / 2],
        mean_upright_s: 0.4,
        mean_travel_m: 0.5,
        skipped: 0,
        sim_unstable: 0,
        success_times_s: times,
        by_difficulty: vec![],
        by_start_relief: vec![],
        success_hold_s: 0.02,
        success_max_lin_vel: 0.0,
        success_max_ang_vel: 0.0,
        hold_s: 0.0,
        held_rate: f64::NAN,
        fell_after_rate: f64::NAN,
        hold_breaks: Default::default(),
        mean_held_s: f64::NAN,
    }
}

#[test]
fn time_to_success_plot_is_a_png_and_a_bad_path_is_named() {
    let dir = std::env::temp_dir().join(format!("qw-recplot-{}", std::process::id()));
    let png = dir.join("sub").join("times.png");
    let rows = [
        row("stairs", vec![0.4, 0.6, 0.9, 2.5], 5),
        row("flat", vec![0.3, 0.5, 0.6], 3),
        row("empty", vec![1.0], 1),
    ];
    quadwheel_eval::recovery::write_time_to_success_plot(&rows, 4.0, &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // Nothing but the PNG in its folder: the temp file was renamed.
    let names: Vec<_> = std::fs::read_dir(png.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("times.png")]);
    // A folder that cannot be made (a file is in the way): the error names it.
    let blocked = dir.join("file");
    std::fs::write(&blocked, b"x").unwrap();
    let e =
        quadwheel_eval::recovery::write_time_to_success_plot(&rows, 4.0, &blocked.join("p.png"))
            .unwrap_err()
            .to_string();
    assert!(e.contains("file"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
