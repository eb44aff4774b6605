mod common;
use common::*;
use quadwheel_rl::trainer::{Trainer, TrainerOptions};

/// PPO solves the point-mass task: from the early policy's ~-60 mean return to better than -25 with a >90%
/// success rate within 60 iterations (64 envs x 24 steps each) on a fixed seed.
#[test]
fn ppo_learns_point_mass() {
    let env = PointMass::new(64, 7);
    let mut tr = Trainer::new(env, small_config(3), TrainerOptions::default()).unwrap();
    let mut first = None;
    let mut last = None;
    tr.run(60, |s| {
        // by iteration 5 (120 steps) the 100-episode window holds full-length episodes of the early policy
        if s.iteration == 5 {
            first = s.mean_reward;
        }
        last = Some(s.clone());
    })
    .unwrap();
    let last = last.unwrap();
    let first = first.unwrap();
    let r = last.mean_reward.unwrap();
    assert!(first < -45.0, "early mean return {first}");
    assert!(
        r > -25.0,
        "mean return after 60 iterations {r} (first {first})"
    );
    assert!(
        last.success_rate.unwrap() > 0.9,
        "success rate {:?}",
        last.success_rate
    );
    assert!((last.mean_episode_length.unwrap() - 50.0).abs() < 1.0);
}
