//! A killed training run resumes bit-identically on the robot tasks (env state in the checkpoint).
#![allow(clippy::field_reassign_with_default)]

use quadwheel_rl::trainer::{Trainer, TrainerOptions};
use quadwheel_rl::PpoConfig;
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{LocomotionEnv, LocomotionTrainConfig};
use quadwheel_tasks::poses::{DropConfig, PoseDataset};
use quadwheel_tasks::recovery::{RecoveryEnv, RecoveryTrainConfig};
use std::sync::Arc;

fn small_ppo() -> PpoConfig {
    let mut p = PpoConfig::default();
    p.actor_hidden = vec![32, 32];
    p.critic_hidden = vec![32, 32];
    p.num_steps_per_env = 8;
    p.save_interval = 2;
    p
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("qw-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn check<E: quadwheel_rl::VecEnv>(make: impl Fn() -> E, name: &str) {
    let (a, b) = (tmp(&format!("{name}-a")), tmp(&format!("{name}-b")));
    let mut t = Trainer::new(
        make(),
        small_ppo(),
        TrainerOptions {
            out_dir: Some(a.clone()),
        },
    )
    .unwrap();
    t.run(4, |_| {}).unwrap();
    let mut r = Trainer::resume(
        make(),
        &a.join("model_2.safetensors"),
        None,
        TrainerOptions {
            out_dir: Some(b.clone()),
        },
    )
    .unwrap();
    r.run(4, |_| {}).unwrap();
    // Same training statistics row for row, and the same network (weights compared through the
    // policy's outputs; the file bytes may differ in metadata order).
    let log = |d: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(d.join("train_log.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                // Drop timing columns (steps_per_s, collection_s, update_s).
                [&f[..2], &f[5..]].concat().join(",")
            })
            .collect()
    };
    let (la, lb) = (log(&a), log(&b));
    assert_eq!(
        &la[2..],
        &lb[..],
        "{name}: iterations 3-4 differ after resume"
    );
    let layout = make().layout();
    let mut pa =
        quadwheel_rl::policy::Policy::load(&a.join("policy.safetensors"), &layout).unwrap();
    let mut pb =
        quadwheel_rl::policy::Policy::load(&b.join("policy.safetensors"), &layout).unwrap();
    let obs: Vec<f32> = (0..layout.obs_dim() * 3)
        .map(|i| ((i * 37 % 17) as f32 - 8.0) / 8.0)
        .collect();
    let (mut ua, mut ub) = (
        vec![0.0; 3 * layout.action_dim()],
        vec![0.0; 3 * layout.action_dim()],
    );
    pa.act(&obs, &mut ua);
    pb.act(&obs, &mut ub);
    assert_eq!(
        ua, ub,
        "{name}: resumed policy differs from the uninterrupted run"
    );
    let _ = (std::fs::remove_dir_all(&a), std::fs::remove_dir_all(&b));
}

/// `count` drops collected for `world` in a fresh temporary folder (returned, for removal).
fn drops(
    world: &quadwheel_sim::SimWorld,
    count: usize,
    name: &str,
) -> (PoseDataset, std::path::PathBuf) {
    let dir = tmp(name);
    std::fs::create_dir_all(&dir).unwrap();
    let empty = PoseDataset {
        header: PoseDataset::new_header(world, 1).unwrap(),
        poses: vec![],
    };
    let p = PoseDataset::collect(
        world,
        &DropConfig::default(),
        empty,
        count,
        &dir.join("p.qwposes"),
        2,
        &|_| {},
    )
    .unwrap();
    (p, dir)
}

/// A recovery run (short episodes, so that some end and are recorded before the checkpoint) with
/// `tweak` applied to its config resumes bit-identically.
fn check_recovery(name: &str, tweak: impl Fn(&mut RecoveryTrainConfig)) {
    let mut cfg = RecoveryTrainConfig::default();
    cfg.terrain.rows = 2;
    cfg.task.episode_s = 0.2;
    tweak(&mut cfg);
    let world = cfg.world(RobotConfig::default()).unwrap();
    let (poses, dir) = drops(&world, 16, &format!("poses-{name}"));
    let poses = Arc::new(poses);
    check(
        || RecoveryEnv::new(cfg.task.clone(), world.clone(), poses.clone(), 6, 2, 9).unwrap(),
        name,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recovery_resume_is_bit_identical() {
    // Both reset curricula on: their records travel in the checkpoint too.
    check_recovery("recovery", |c| {
        c.task.reset_weighting = 0.5;
        c.task.pose_weighting = 0.5;
    });
}

#[test]
fn recovery_resume_with_an_actor_history_is_bit_identical() {
    // The history frames travel in the checkpoint's env state.
    check_recovery("recovery-history", |c| c.task.actor_history = 2);
}

/// A run resumed on a smaller pose dataset than it was checkpointed on (a 100,000-drop run continued
/// on the first 16,220 once panicked with an index out of bounds when an episode begun from pose
/// 30,977 ended): the episodes from poses the new dataset lacks start afresh, the rest go on.
#[test]
fn recovery_resumes_on_a_smaller_pose_dataset() {
    use quadwheel_rl::{StepResult, VecEnv};
    let mut cfg = RecoveryTrainConfig::default();
    cfg.terrain.rows = 2;
    cfg.task.episode_s = 0.2;
    let world = cfg.world(RobotConfig::default()).unwrap();
    let (full, dir) = drops(&world, 12, "smaller");
    let mut small = full.clone();
    small.poses.truncate(3);
    small.header.count = 3;
    let mut a = RecoveryEnv::new(cfg.task.clone(), world.clone(), Arc::new(full), 4, 2, 9).unwrap();
    for (i, e) in a.envs.iter_mut().enumerate() {
        e.pose_index = if i == 0 { 1 } else { 8 + i };
    }
    let state = a.save_state().unwrap();
    let mut b = RecoveryEnv::new(cfg.task.clone(), world, Arc::new(small), 4, 2, 9).unwrap();
    b.load_state(&state).unwrap();
    assert_eq!(
        b.envs[0].pose_index, 1,
        "an episode from a pose both hold goes on"
    );
    assert_eq!(b.envs[0].step, a.envs[0].step);
    assert!(
        b.envs.iter().all(|e| e.pose_index < 3),
        "{:?}",
        b.envs.iter().map(|e| e.pose_index).collect::<Vec<_>>()
    );
    // Episodes end (0.2 s) and are recorded without an out-of-range pose.
    let actions = vec![0.0; 4 * b.layout().action_dim()];
    let mut out = StepResult::new(4);
    let mut ended = 0;
    for _ in 0..30 {
        out.episodes.clear();
        b.step(&actions, &mut out);
        ended += out.episodes.len();
    }
    assert!(ended >= 4, "{ended} episodes ended");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn locomotion_resume_is_bit_identical() {
    let mut cfg = LocomotionTrainConfig::default();
    cfg.terrain.rows = 2;
    check(
        || {
            LocomotionEnv::new(
                cfg.task.clone(),
                RobotConfig::default(),
                &cfg.terrain,
                cfg.physics.clone(),
                6,
                2,
                9,
            )
            .unwrap()
        },
        "locomotion",
    );
}
