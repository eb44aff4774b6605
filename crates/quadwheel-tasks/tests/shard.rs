//! Sharded pose collection: the shards of a run merge into the unsharded run's file, byte for byte,
//! whatever the shard count and when a shard stopped short (the merge runs what no shard ran); the
//! merge refuses a shard of another run, a missing or a doubled shard, by name. A synthetic sampler
//! (attempt i gives a pose made of i, or none) stands in for the drops, so the runs are large (several
//! of the unsharded run's rounds) and quick; `quadwheel`'s tests run the real drops.

use quadwheel_robot::RobotConfig;
use quadwheel_sim::{RobotSim, SimWorld};
use quadwheel_tasks::poses::{
    merge_pose_shards, shard_block, Pose, PoseDataset, PoseSampler, PoseShardInfo, POSE_SHARD_KIND,
};
use quadwheel_tasks::recovery::RecoveryTrainConfig;
use quadwheel_tasks::shard::{Shard, ShardHeader};
use quadwheel_tasks::TaskError;
use std::path::{Path, PathBuf};

fn world() -> SimWorld {
    let mut c = RecoveryTrainConfig::default();
    c.terrain.rows = 2;
    c.world(RobotConfig::default()).unwrap()
}

/// Attempt i gives a pose unless its hash says not (a yield of about `1 - 1/fail_every`).
fn sampler(nq: usize, nv: usize, fail_every: u64) -> PoseSampler<'static> {
    Box::new(move |_: &mut RobotSim, i: u64| {
        let h = quadwheel_tasks::poses::fnv1a(&i.to_le_bytes());
        (!h.is_multiple_of(fail_every)).then(|| Pose {
            tile: (i % 7) as u32,
            qpos: (0..nq).map(|k| i as f64 + k as f64 / 3.0).collect(),
            qvel: (0..nv).map(|k| -(i as f64) * 0.1 - k as f64).collect(),
        })
    })
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qw-shard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn shard_dataset(world: &SimWorld, seed: u64, target: usize, shard: Shard) -> PoseDataset {
    let mut header = PoseDataset::new_header(world, seed).unwrap();
    header.shard = Some(PoseShardInfo {
        run: ShardHeader {
            kind: POSE_SHARD_KIND.into(),
            shard,
            settings: serde_json::json!({"count": target, "seed": seed}),
            inputs: serde_json::json!({"config_fnv1a": "0123"}),
        },
        target,
        block: shard_block(target),
        blocks: 0,
        pose_attempts: Vec::new(),
    });
    PoseDataset {
        header,
        poses: Vec::new(),
    }
}

fn collect_shards(
    world: &SimWorld,
    dir: &Path,
    target: usize,
    n: usize,
) -> Vec<(String, PoseDataset)> {
    let (nq, nv) = (world.index.nq, world.index.nv);
    (0..n)
        .map(|i| {
            let out = dir.join(format!("shard-{i}.qwposes"));
            let d = shard_dataset(world, 3, target, Shard { index: i, count: n });
            PoseDataset::collect_shard(world, d, &out, 2, &|_| {}, &|| Ok(sampler(nq, nv, 9)))
                .unwrap();
            // What the merge reads is the file.
            (out.display().to_string(), PoseDataset::read(&out).unwrap())
        })
        .collect()
}

fn refuse_top_up(_: &[u64]) -> Result<Vec<Option<Pose>>, TaskError> {
    panic!("the shards ran every attempt the run needs")
}

#[test]
fn pose_shards_merge_into_the_unsharded_file_byte_for_byte() {
    let world = world();
    let (nq, nv) = (world.index.nq, world.index.nv);
    let dir = tmp("poses");
    let target = 4_500; // three of the unsharded run's rounds (2,000 poses each at most)
    let full = dir.join("full.qwposes");
    let empty = PoseDataset {
        header: PoseDataset::new_header(&world, 3).unwrap(),
        poses: Vec::new(),
    };
    PoseDataset::collect_with(&world, empty, target, &full, 2, &|_| {}, &|| {
        Ok(sampler(nq, nv, 9))
    })
    .unwrap();
    let want = std::fs::read(&full).unwrap();
    for n in [1, 3, 8] {
        let shards = collect_shards(&world, &dir, target, n);
        let files: Vec<(&str, PoseDataset)> = shards
            .iter()
            .map(|(p, d)| (p.as_str(), d.clone()))
            .collect();
        let (merged, topped) = merge_pose_shards(&files, &mut refuse_top_up).unwrap();
        assert_eq!(topped, 0, "{n} shards");
        let out = dir.join(format!("merged-{n}.qwposes"));
        merged.save(&out).unwrap();
        assert!(std::fs::read(&out).unwrap() == want, "{n} shards");
        // In any order.
        let rev: Vec<(&str, PoseDataset)> = files.iter().rev().cloned().collect();
        assert_eq!(
            merge_pose_shards(&rev, &mut refuse_top_up)
                .unwrap()
                .0
                .to_bytes(),
            want
        );
    }
    // A shard that stopped before blocks the run needs (its yield ran higher than the others', say;
    // faked by taking its last 8 blocks away): the merge runs them itself.
    let mut shards = collect_shards(&world, &dir, target, 3);
    let d = &mut shards[1].1;
    let info = d.header.shard.as_mut().unwrap();
    info.blocks -= 8;
    let end = (1 + info.blocks * 3) * info.block;
    let keep = info.pose_attempts.iter().filter(|&&a| a < end).count();
    info.pose_attempts.truncate(keep);
    d.poses.truncate(keep);
    let files: Vec<(&str, PoseDataset)> = shards
        .iter()
        .map(|(p, d)| (p.as_str(), d.clone()))
        .collect();
    let mut asked = 0;
    let mut top_up = |a: &[u64]| {
        asked += a.len();
        PoseDataset::run_attempts(&world, a, 2, &|| Ok(sampler(nq, nv, 9)))
    };
    let (merged, topped) = merge_pose_shards(&files, &mut top_up).unwrap();
    assert!(topped > 0 && asked == topped, "{topped} {asked}");
    assert!(merged.to_bytes() == want);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_pose_merge_refuses_another_runs_shard_a_missing_and_a_doubled_one_by_name() {
    let world = world();
    let dir = tmp("refuse");
    let shards = collect_shards(&world, &dir, 200, 3);
    let err = |v: Vec<(String, PoseDataset)>| {
        let files: Vec<(&str, PoseDataset)> =
            v.iter().map(|(p, d)| (p.as_str(), d.clone())).collect();
        merge_pose_shards(&files, &mut refuse_top_up)
            .unwrap_err()
            .to_string()
    };
    // Missing.
    let e = err(vec![shards[0].clone(), shards[2].clone()]);
    assert!(e.contains("1/3") && e.contains("missing"), "{e}");
    // Doubled (under another name).
    let mut v = shards.clone();
    v.push(("copy.qwposes".into(), shards[1].1.clone()));
    let e = err(v);
    assert!(
        e.contains("twice") && e.contains(&shards[1].0) && e.contains("copy.qwposes"),
        "{e}"
    );
    // Another run: another seed in the settings, and another seed in the header.
    let mut v = shards.clone();
    v[2].0 = "other.qwposes".into();
    v[2].1.header.shard.as_mut().unwrap().run.settings["seed"] = 4.into();
    let e = err(v);
    assert!(
        e.contains("other.qwposes") && e.contains("settings.seed") && e.contains('4'),
        "{e}"
    );
    let mut v = shards.clone();
    v[1].0 = "other.qwposes".into();
    v[1].1.header.seed = 4;
    let e = err(v);
    assert!(
        e.contains("other.qwposes") && e.contains("header.seed"),
        "{e}"
    );
    // An unsharded file.
    let mut v = shards.clone();
    v[0].1.header.shard = None;
    let e = err(v);
    assert!(e.contains(&shards[0].0) && e.contains("not a shard"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
