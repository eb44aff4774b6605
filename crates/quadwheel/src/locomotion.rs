//! `quadwheel train locomotion`.

use crate::train::{run_training, TrainArgs};
use anyhow::{Context, Result};
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{LocomotionEnv, LocomotionTrainConfig};
use std::path::{Path, PathBuf};

pub fn load_config(path: &Path) -> Result<LocomotionTrainConfig> {
    LocomotionTrainConfig::from_file(path).with_context(|| format!("loading {}", path.display()))
}

pub fn train(mut a: TrainArgs, robot: &RobotConfig) -> Result<()> {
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
        robot.clone(),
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
        robot,
    )
}

#[derive(clap::Args)]
pub struct TrackingArgs {
    #[arg(long, default_value = "policies/locomotion.safetensors")]
    pub policy: PathBuf,
    #[arg(long, default_value = "configs/locomotion.toml")]
    pub config: PathBuf,
    #[arg(long, default_value_t = 100, value_parser = crate::positive::<usize>)]
    pub episodes: usize,
    /// Where the scatter plots go.
    #[arg(long, default_value = "out/eval/tracking")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

#[derive(clap::Args)]
pub struct TerrainArgs {
    #[arg(long, default_value = "policies/locomotion.safetensors")]
    pub policy: PathBuf,
    #[arg(long, default_value = "configs/locomotion.toml")]
    pub config: PathBuf,
    #[arg(long, default_value_t = 20, value_parser = crate::positive::<usize>)]
    pub trials_per_level: usize,
    #[arg(long, default_value = "out/eval/terrain.png")]
    pub plot: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

/// The locomotion policy at `path` (warned about when trained for another robot than `robot`).
fn load_policy(
    path: &Path,
    cfg: &LocomotionTrainConfig,
    robot: &RobotConfig,
) -> Result<quadwheel_rl::policy::Policy> {
    let p = quadwheel_rl::policy::Policy::load(
        path,
        &quadwheel_tasks::locomotion::locomotion_layout(&cfg.task),
    )
    .with_context(|| format!("loading locomotion policy {}", path.display()))?;
    crate::warn_if_other_robot(p.task_meta(), robot, path);
    Ok(p)
}

/// `eval tracking`: the paper's flat-arena velocity-tracking protocol, R^2 per axis.
pub fn eval_tracking(a: TrackingArgs, robot: &RobotConfig) -> Result<()> {
    let cfg = load_config(&a.config)?;
    let policy = load_policy(&a.policy, &cfg, robot)?;
    let e = quadwheel_eval::locomotion::eval_tracking_with(
        &policy,
        &cfg,
        robot.clone(),
        &quadwheel_eval::locomotion::TrackingOptions::default(),
        a.episodes,
        a.seed,
        a.threads,
    )?;
    let plots = quadwheel_eval::locomotion::write_tracking_plots(&e, &a.out)?;
    if a.json {
        let mut v = serde_json::to_value(&e)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("samples");
        }
        println!("{v}");
    } else {
        println!(
            "{:<4} {:>8} {:>8} {:>10} {:>6}",
            "axis", "R^2", "slope", "intercept", "n"
        );
        for (name, f) in ["vx", "vy", "wz"].iter().zip(e.fits.to_array()) {
            println!(
                "{:<4} {:>8.3} {:>8.3} {:>10.3} {:>6}",
                name, f.r2, f.slope, f.intercept, f.n
            );
        }
        println!(
            "episodes {}; plots: {}",
            e.episodes,
            plots
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

/// `eval terrain`: success against difficulty for slopes and steps, ascent and descent.
pub fn eval_terrain(a: TerrainArgs, robot: &RobotConfig) -> Result<()> {
    let cfg = load_config(&a.config)?;
    let policy = load_policy(&a.policy, &cfg, robot)?;
    let e = quadwheel_eval::locomotion::eval_terrain_with(
        &policy,
        &cfg,
        robot.clone(),
        &quadwheel_eval::locomotion::TerrainOptions::default(),
        a.trials_per_level,
        a.seed,
        a.threads,
    )?;
    if let Some(dir) = a.plot.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    quadwheel_eval::locomotion::write_terrain_plot(&e, &a.plot)?;
    if a.json {
        println!("{}", serde_json::to_string(&e)?);
    } else {
        for c in &e.curves {
            let cells: Vec<String> = c
                .levels
                .iter()
                .map(|l| format!("{:.3}{}:{:.0}%", l.value, c.unit, 100.0 * l.success_rate))
                .collect();
            println!("{:<5} {:<8} {}", c.terrain, c.direction, cells.join("  "));
        }
        println!("plot: {}", a.plot.display());
    }
    Ok(())
}
