//! `--shard I/N` and `quadwheel merge` end to end with the shipped recovery policy: the shards of a
//! small `eval recovery` merge into the unsharded run's JSON and table, byte for byte; the merge
//! refuses a shard of another run (another seed), a missing and a doubled shard, by name; the shards
//! of a small `collect-poses` merge into the unsharded run's pose file, byte for byte.

mod common;

use common::*;

/// Three terrains' worth of trials: 66 a row is chunks of 32, 32 and 2 (one per shard of 3); the
/// hold is on, so every figure of the table is computed; the stairs row has drops that do not settle.
const EVAL: [&str; 10] = [
    "eval",
    "recovery",
    "--terrain",
    "all",
    "--trials",
    "66",
    "--hold",
    "0.2",
    "--threads",
    "2",
];

#[test]
fn recovery_shards_merge_to_the_unsharded_numbers_and_a_foreign_missing_or_doubled_shard_is_refused(
) {
    let dir = tmp("recovery");
    let full = ok(&[&EVAL[..], &["--json"]].concat());
    let mut shards = Vec::new();
    for i in 0..3 {
        let spec = format!("{i}/3");
        let out = ok(&[&EVAL[..], &["--json", "--shard", &spec]].concat());
        let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
        assert_eq!(v["shard"], serde_json::json!({"index": i, "count": 3}));
        assert_eq!(v["settings"]["trials"], 66);
        assert!(v["inputs"]["policy_fnv1a"].is_string());
        let f = dir.join(format!("shard-{i}.json"));
        std::fs::write(&f, out).unwrap();
        shards.push(f);
    }
    let [s0, s1, s2] = [path(&shards[0]), path(&shards[1]), path(&shards[2])];
    // The JSON: byte for byte, in any order of the files.
    let merged = ok(&["merge", "--json", s2, s0, s1]);
    assert_eq!(merged, full);
    let v: serde_json::Value = serde_json::from_str(&full).unwrap();
    let rows = v["terrains"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let stairs = &rows[0];
    assert_eq!(
        stairs["trials"].as_u64().unwrap() + stairs["skipped"].as_u64().unwrap(),
        66
    );
    // The table: the unsharded run's report of the same rows (one function prints both).
    let table = ok(&["merge", s0, s1, s2]);
    for r in rows {
        let line = table
            .lines()
            .find(|l| l.starts_with(r["terrain"].as_str().unwrap()))
            .unwrap_or_else(|| panic!("no row for {} in\n{table}", r["terrain"]));
        let n: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(n[1], r["trials"].to_string(), "{line}");
        assert_eq!(
            n[2],
            format!("{:.1}", 100.0 * r["success_rate"].as_f64().unwrap()),
            "{line}"
        );
    }
    // Another run's shard: the seed differs.
    let foreign = dir.join("seed1-shard-1.json");
    std::fs::write(
        &foreign,
        ok(&[&EVAL[..], &["--json", "--shard", "1/3", "--seed", "1"]].concat()),
    )
    .unwrap();
    let (success, _, e) = quadwheel(&["merge", s0, path(&foreign), s2]);
    assert!(!success);
    assert!(
        e.contains("seed1-shard-1.json") && e.contains("settings.seed") && e.contains("is 1 there"),
        "{e}"
    );
    // A missing shard.
    let (success, _, e) = quadwheel(&["merge", s0, s2]);
    assert!(
        !success && e.contains("1/3") && e.contains("missing"),
        "{e}"
    );
    // A doubled one (the same file twice, or a copy).
    let copy = dir.join("copy.json");
    std::fs::copy(s1, &copy).unwrap();
    let (success, _, e) = quadwheel(&["merge", s0, s1, path(&copy), s2]);
    assert!(!success, "{e}");
    assert!(
        e.contains("twice") && e.contains("shard-1.json") && e.contains("copy.json"),
        "{e}"
    );
    // A shard with its records cut short (a truncated transfer, an edited file).
    let mut cut: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s1).unwrap()).unwrap();
    cut["rows"][2]["records"].as_array_mut().unwrap().pop();
    let cut_file = dir.join("cut.json");
    std::fs::write(&cut_file, cut.to_string()).unwrap();
    let (success, _, e) = quadwheel(&["merge", s0, path(&cut_file), s2]);
    assert!(!success, "{e}");
    assert!(
        e.contains("trial 63 of discrete") && e.contains("cut.json"),
        "{e}"
    );
    // --plot needs every trial: refused on a shard, given to the merge.
    let (success, _, e) = quadwheel(&[&EVAL[..], &["--shard", "0/3", "--plot", "x.png"]].concat());
    assert!(!success && e.contains("--plot"), "{e}");
    let png = dir.join("merged.png");
    ok(&["merge", s0, s1, s2, "--plot", path(&png)]);
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn collect_poses_shards_merge_into_the_unsharded_file_byte_for_byte() {
    let dir = tmp("poses");
    let full = dir.join("full.qwposes");
    let common = ["collect-poses", "--count", "150", "--threads", "2"];
    ok(&[&common[..], &["--out", path(&full)]].concat());
    let mut shards = Vec::new();
    for i in 0..3 {
        let f = dir.join(format!("shard-{i}.qwposes"));
        let spec = format!("{i}/3");
        ok(&[&common[..], &["--out", path(&f), "--shard", &spec]].concat());
        shards.push(f);
    }
    let merged = dir.join("merged.qwposes");
    let out = ok(&[
        "merge",
        path(&shards[1]),
        path(&shards[2]),
        path(&shards[0]),
        "--out",
        path(&merged),
    ]);
    assert!(out.contains("150 poses"), "{out}");
    assert!(
        std::fs::read(&merged).unwrap() == std::fs::read(&full).unwrap(),
        "the merged pose file differs from the unsharded one"
    );
    // A shard file resumes as that shard, and is not taken for an unsharded collection's file.
    ok(&[&common[..], &["--out", path(&shards[0]), "--shard", "0/3"]].concat());
    let (success, _, e) = quadwheel(&[&common[..], &["--out", path(&shards[0])]].concat());
    assert!(!success && e.contains("shard 0/3"), "{e}");
    let (success, _, e) = quadwheel(&[
        "merge",
        path(&shards[0]),
        path(&shards[2]),
        "--out",
        path(&merged),
    ]);
    assert!(
        !success && e.contains("1/3") && e.contains("missing"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
