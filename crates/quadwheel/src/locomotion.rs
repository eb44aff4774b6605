//! `quadwheel train locomotion`.

use crate::recovery::{run_training, TrainArgs};
use anyhow::{Context, Result};
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{LocomotionEnv, LocomotionTrainConfig};
use std::path::{Path, PathBuf};

pub fn load_config(path: &Path) -> Result<LocomotionTrainConfig> {
    LocomotionTrainConfig::from_file(path).with_context(|| format!("loading {}", path.display()))
}

pub fn train(mut a: TrainArgs) -> Result<()> {
    a.out
        .get_or_insert_with(|| PathBuf::from("runs/locomotion"));
    let mut cfg = load_config(
        a.config
            .as_deref()
            .unwrap_or(Path::new("configs/locomotion.toml")),
    )?;
    if let Some(n) = a.envs {
        cfg.num_envs = n;
    }
    if let Some(s) = a.seed {
        cfg.ppo.seed = s;
    }
    let until = a.iterations.unwrap_or(cfg.ppo.max_iterations);
    let env = LocomotionEnv::new(
        cfg.task.clone(),
        RobotConfig::default(),
        &cfg.terrain,
        cfg.physics.clone(),
        cfg.num_envs,
        a.threads,
        cfg.ppo.seed,
    )?;
    run_training(
        env,
        cfg.ppo.clone(),
        &toml::to_string(&cfg)?,
        &a,
        until,
        "locomotion",
    )
}
