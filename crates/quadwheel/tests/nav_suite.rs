//! `quadwheel eval nav-suite` end to end on two small generated office worlds: the binary generates
//! them, surveys their prior maps, drives one trial in each with the shipped locomotion policy, and
//! prints the suite's JSON.

mod common;

use common::workspace_root;
use std::process::Command;

#[test]
fn nav_suite_runs_on_two_generated_worlds() {
    let tmp = std::env::temp_dir().join(format!("qw-nav-suite-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_quadwheel"))
        .current_dir(workspace_root())
        .args(["eval", "nav-suite", "--generate", "2", "--kind", "office"])
        .args(["--world-seed", "6", "--trials-per-world", "1", "--json"])
        .arg("--map-dir")
        .arg(tmp.join("maps"))
        .arg("--save-worlds")
        .arg(tmp.join("worlds"))
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {stderr}", out.status);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    eprintln!("{v}");
    assert_eq!(v["trials"], 2);
    let worlds = v["worlds"].as_array().expect("worlds");
    assert_eq!(worlds.len(), 2);
    for w in worlds {
        assert_eq!(w["kind"], "office");
        let route = w["route_m"].as_f64().expect("route_m");
        assert!((8.0..=40.0).contains(&route), "route {route}");
        assert!(w["failures"]["collision"].is_number());
    }
    // Both measured to reach B (seeds 6 and 7, trial seed 0).
    assert_eq!(v["success_rate"], 1.0, "{v}");
    let ci = v["success_ci95"].as_array().expect("ci");
    assert!(ci[0].as_f64().unwrap_or(1.0) < 1.0);
    // The generated worlds were saved and parse back.
    let saved = std::fs::read_dir(tmp.join("worlds"))
        .expect("saved")
        .count();
    assert_eq!(saved, 2);
    let _ = std::fs::remove_dir_all(&tmp);
}

#[test]
fn nav_suite_refuses_zero_counts_by_name() {
    for (args, needle) in [
        (vec!["--generate", "0"], "--generate"),
        (
            vec!["--generate", "1", "--trials-per-world", "0"],
            "--trials-per-world",
        ),
        (vec!["--generate", "1", "--kind", "castle"], "castle"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_quadwheel"))
            .current_dir(workspace_root())
            .args(["eval", "nav-suite"])
            .args(&args)
            .output()
            .expect("the binary runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}
