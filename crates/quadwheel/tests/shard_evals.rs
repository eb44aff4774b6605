//! `--shard I/N` and `quadwheel merge` end to end for `eval tracking`, `eval terrain`, `eval
//! localization`, `eval nav` and `eval nav-suite`, each small: the shards of a run merge into the
//! unsharded run's JSON, number for number (less the wall-clock timings `mppi_ms` and
//! `mean_frame_ms_fused`, which differ from one run to the next); the merge refuses another run's
//! shard, a missing and a doubled one, and another command's, by name.

mod common;

use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Runs `args` with `--json --shard i/n` for each i, writes each output to `dir`, checks its
/// header and returns the files.
fn shards(dir: &Path, args: &[&str], n: usize, kind: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let spec = format!("{i}/{n}");
            let out = ok(&[args, &["--json", "--shard", &spec]].concat());
            let v: Value = serde_json::from_str(&out).expect("one JSON object");
            assert_eq!(v["kind"], kind);
            assert_eq!(v["shard"], serde_json::json!({"index": i, "count": n}));
            assert!(v["settings"]["units"].is_u64(), "{}", v["settings"]);
            assert!(v["records"].is_array());
            let f = dir.join(format!("shard-{i}.json"));
            std::fs::write(&f, out).unwrap();
            f
        })
        .collect()
}

/// `quadwheel merge --json FILES` (in reverse order: the order of the files does not matter).
fn merge_json(files: &[PathBuf]) -> String {
    let mut args = vec!["merge", "--json"];
    args.extend(files.iter().rev().map(|f| path(f)));
    ok(&args)
}

/// `v` with the wall-clock timings taken out, wherever they are.
fn without_timings(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.remove("mppi_ms");
                m.remove("mean_frame_ms_fused");
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

fn same_run(full: &str, merged: &str) {
    let (f, m): (Value, Value) = (
        serde_json::from_str(full).unwrap(),
        serde_json::from_str(merged).unwrap(),
    );
    let (f, m) = (without_timings(f), without_timings(m));
    assert!(
        f == m,
        "the merged run differs from the unsharded one:\n{f}\n{m}"
    );
}

/// A 6 x 3 m hall with one box: A to B is 3 m (a short route to drive and survey).
const HALL: &str = r#"name = "shard_hall"
start = { x = 0.0, y = 0.0, yaw = 0.0 }
goal = { x = 3.0, y = 0.0 }

[ground]
friction = 1.0

[[box]]
center = [1.5, 1.6, 0.75]
size = [6.2, 0.2, 1.5]
[[box]]
center = [1.5, -1.6, 0.75]
size = [6.2, 0.2, 1.5]
[[box]]
center = [-1.6, 0.0, 0.75]
size = [0.2, 3.4, 1.5]
[[box]]
center = [4.6, 0.0, 0.75]
size = [0.2, 3.4, 1.5]
[[box]]
center = [1.5, 1.0, 0.3]
size = [0.5, 0.5, 0.6]
"#;

#[test]
fn tracking_shards_merge_to_the_unsharded_numbers_and_other_runs_are_refused() {
    let dir = tmp("tracking");
    let plots = dir.join("plots");
    let args = [
        "eval",
        "tracking",
        "--episodes",
        "5",
        "--threads",
        "2",
        "--out",
        path(&plots),
    ];
    let full = ok(&[&args[..], &["--json"]].concat());
    let files = shards(&dir, &args, 3, "eval tracking");
    let merged = merge_json(&files);
    // Tracking has no wall-clock figure: byte for byte.
    assert_eq!(merged, full);
    let v: Value = serde_json::from_str(&full).unwrap();
    assert_eq!(v["episodes"], 5);
    assert!(v["holds"].as_u64().unwrap() > 0, "{v}");
    // The table and the plots, from the merge.
    let merged_plots = dir.join("merged-plots");
    let table = ok(&[
        "merge",
        path(&files[0]),
        path(&files[1]),
        path(&files[2]),
        "--plot",
        path(&merged_plots),
    ]);
    assert!(table.contains("episodes 5"), "{table}");
    for axis in ["vx", "vy", "wz"] {
        let png = format!("tracking_{axis}.png");
        assert_eq!(
            std::fs::read(merged_plots.join(&png)).unwrap(),
            std::fs::read(plots.join(&png)).unwrap(),
            "{png}"
        );
    }
    let [s0, s1, s2] = [path(&files[0]), path(&files[1]), path(&files[2])];
    // Another run's shard (another seed), a missing one, a doubled one.
    let foreign = dir.join("seed1-shard-1.json");
    std::fs::write(
        &foreign,
        ok(&[&args[..], &["--json", "--shard", "1/3", "--seed", "1"]].concat()),
    )
    .unwrap();
    let (success, _, e) = quadwheel(&["merge", s0, path(&foreign), s2]);
    assert!(!success);
    assert!(
        e.contains("seed1-shard-1.json") && e.contains("settings.seed"),
        "{e}"
    );
    let (success, _, e) = quadwheel(&["merge", s0, s2]);
    assert!(
        !success && e.contains("1/3") && e.contains("missing"),
        "{e}"
    );
    let (success, _, e) = quadwheel(&["merge", s0, s1, s1, s2]);
    assert!(!success && e.contains("twice"), "{e}");
    // A shard whose records were cut short.
    let mut cut: Value = serde_json::from_str(&std::fs::read_to_string(s1).unwrap()).unwrap();
    cut["records"].as_array_mut().unwrap().pop();
    let cut_file = dir.join("cut.json");
    std::fs::write(&cut_file, cut.to_string()).unwrap();
    let (success, _, e) = quadwheel(&["merge", s0, path(&cut_file), s2]);
    assert!(
        !success && e.contains("trial 4 is missing from") && e.contains("cut.json"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn terrain_shards_merge_to_the_unsharded_numbers() {
    let dir = tmp("terrain");
    let png = dir.join("terrain.png");
    let args = [
        "eval",
        "terrain",
        "--trials-per-level",
        "1",
        "--threads",
        "2",
        "--plot",
        path(&png),
    ];
    let full = ok(&[&args[..], &["--json"]].concat());
    let files = shards(&dir, &args, 2, "eval terrain");
    assert_eq!(merge_json(&files), full);
    let merged_png = dir.join("merged.png");
    let table = ok(&[
        "merge",
        path(&files[1]),
        path(&files[0]),
        "--plot",
        path(&merged_png),
    ]);
    assert!(table.contains("slope ascent"), "{table}");
    assert_eq!(
        std::fs::read(&merged_png).unwrap(),
        std::fs::read(&png).unwrap()
    );
    // Another command's shard is refused by name.
    let tracking = dir.join("tracking.json");
    std::fs::write(
        &tracking,
        ok(&[
            "eval",
            "tracking",
            "--episodes",
            "1",
            "--json",
            "--shard",
            "0/2",
        ]),
    )
    .unwrap();
    let (success, _, e) = quadwheel(&["merge", path(&files[0]), path(&tracking)]);
    assert!(
        !success && e.contains("tracking.json") && e.contains("`eval tracking`"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `eval localization` and `eval nav` on the small hall, one prior map for both.
#[test]
fn localization_and_nav_shards_merge_to_the_unsharded_numbers() {
    let dir = tmp("nav");
    let world = dir.join("hall.toml");
    std::fs::write(&world, HALL).unwrap();
    let map = dir.join("hall.qwmap");
    let loc = [
        "eval",
        "localization",
        "--world",
        path(&world),
        "--map",
        path(&map),
        "--trials",
        "2",
    ];
    let full = ok(&[&loc[..], &["--json"]].concat());
    let loc_dir = dir.join("loc");
    std::fs::create_dir_all(&loc_dir).unwrap();
    let files = shards(&loc_dir, &loc, 2, "eval localization");
    same_run(&full, &merge_json(&files));
    let v: Value = serde_json::from_str(&full).unwrap();
    assert_eq!(v["trials"], 2);
    assert_eq!(v["per_trial"].as_array().unwrap().len(), 2);

    let nav = [
        "eval",
        "nav",
        "--world",
        path(&world),
        "--map",
        path(&map),
        "--trials",
        "2",
    ];
    let full = ok(&[&nav[..], &["--json"]].concat());
    let nav_dir = dir.join("nav");
    std::fs::create_dir_all(&nav_dir).unwrap();
    let files = shards(&nav_dir, &nav, 2, "eval nav");
    same_run(&full, &merge_json(&files));
    let v: Value = serde_json::from_str(&full).unwrap();
    assert_eq!(v["trials"], 2);
    assert_eq!(v["trial_summaries"].as_array().unwrap().len(), 2);
    // The table: one line per trial, then the totals.
    let table = ok(&["merge", path(&files[0]), path(&files[1])]);
    assert!(table.contains("trials 2: success"), "{table}");
    // A localization shard is not a nav shard.
    let (success, _, e) = quadwheel(&[
        "merge",
        path(&files[0]),
        path(&loc_dir.join("shard-1.json")),
    ]);
    assert!(!success && e.contains("`eval localization`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two generated office worlds, one trial each, in three shards: one shard has no trial (and
/// surveys nothing), each of the others drives in one world.
#[test]
fn nav_suite_shards_merge_to_the_unsharded_numbers() {
    let dir = tmp("suite");
    let maps = dir.join("maps");
    let args = [
        "eval",
        "nav-suite",
        "--generate",
        "2",
        "--kind",
        "office",
        "--world-seed",
        "6",
        "--trials-per-world",
        "1",
        "--map-dir",
        path(&maps),
    ];
    let full = ok(&[&args[..], &["--json"]].concat());
    let files = shards(&dir, &args, 3, "eval nav-suite");
    let records = |f: &Path| -> usize {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        v["records"].as_array().unwrap().len()
    };
    assert_eq!(
        files.iter().map(|f| records(f)).collect::<Vec<_>>(),
        [0, 1, 1]
    );
    let merged = merge_json(&files);
    // The suite's JSON holds no timing: byte for byte.
    assert_eq!(merged, full);
    let v: Value = serde_json::from_str(&full).unwrap();
    assert_eq!(v["trials"], 2);
    assert_eq!(v["worlds"].as_array().unwrap().len(), 2);
    let table = ok(&["merge", path(&files[2]), path(&files[0]), path(&files[1])]);
    assert!(table.contains("2 worlds, 2 trials"), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}
