//! Locomotion task tests: layout, rewards and the curriculum bookkeeping.
#![allow(clippy::field_reassign_with_default)]

use quadwheel_rl::{StepResult, VecEnv};
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{
    locomotion_layout, LocomotionEnv, LocomotionTrainConfig, LOCO_TERMS,
};

fn small() -> LocomotionTrainConfig {
    let mut c = LocomotionTrainConfig::default();
    c.terrain.rows = 2;
    c.num_envs = 4;
    c
}

#[test]
fn layout_is_robot_labs_57_and_247() {
    let cfg = small();
    let l = locomotion_layout(&cfg.task);
    assert_eq!(l.obs_dim(), 57);
    assert_eq!(l.critic_obs_dim(), 57 + 3 + 187);
    assert_eq!(l.action_dim(), 16);
}

#[test]
fn holding_the_default_pose_on_a_zero_command_earns_tracking_reward() {
    let mut cfg = small();
    cfg.task.zero_command_prob = 1.0;
    cfg.task.domain_rand.push_vel = 0.0;
    cfg.task.domain_rand.added_mass = [0.0, 0.0];
    cfg.task.max_init_level = 0;
    cfg.terrain.columns = vec![quadwheel_sim::TerrainKind::Flat];
    let mut env = LocomotionEnv::new(
        cfg.task.clone(),
        RobotConfig::default(),
        &cfg.terrain,
        cfg.physics.clone(),
        2,
        1,
        3,
    )
    .unwrap();
    let l = env.layout();
    let (mut obs, mut critic) = (
        vec![0.0; 2 * l.obs_dim()],
        vec![0.0; 2 * l.critic_obs_dim()],
    );
    env.observe(&mut obs, &mut critic);
    // The command block (after ang vel 3 and gravity 3) is zero.
    assert_eq!(&obs[6..9], &[0.0, 0.0, 0.0]);
    let mut out = StepResult::new(2);
    let actions = vec![0.0f32; 2 * 16];
    let mut total = 0.0;
    for _ in 0..100 {
        env.step(&actions, &mut out);
        total += out.rewards[0] as f64;
        assert!(!out.dones[0], "a standing robot must not terminate");
    }
    // Max tracking reward per step is (3.0 + 1.5) * dt = 0.09; standing still should earn most of it.
    let per_step = total / 100.0;
    assert!(per_step > 0.06, "per-step reward {per_step}");
    assert_eq!(LOCO_TERMS.len(), 13);
}
