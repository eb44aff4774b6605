//! `quadwheel train locomotion`.

use crate::train::{run_training, TrainArgs};
use anyhow::{Context, Result};
use quadwheel_robot::RobotConfig;
use quadwheel_tasks::locomotion::{LocomotionEnv, LocomotionTrainConfig};
use std::path::{Path, PathBuf};

use crate::evalshard::{self, ShardFile};
use quadwheel_eval::locomotion::{TerrainEval, TrackingEval};
use quadwheel_tasks::shard::Shard;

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
    /// Run shard I of N (0 <= I < N, e.g. 3/8) of the episodes: episode u goes to shard u % N,
    /// with the seed an unsharded run gives it. With --json it prints its per-episode records, the
    /// run's settings and input hashes, for `quadwheel merge` to print the unsharded run's table
    /// and JSON from (and, with its --plot, to draw the scatter plots); a shard draws none.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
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
    /// Run shard I of N (0 <= I < N, e.g. 3/8) of the trials (every level's of every curve, in order): trial u goes to shard u % N,
    /// with the seed an unsharded run gives it. With --json it prints its per-trial records, the
    /// run's settings and input hashes, for `quadwheel merge` to print the unsharded run's table
    /// and JSON from (and, with its --plot, to draw the plot); a shard draws none.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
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

/// The settings of a tracking or terrain run that change its numbers (the paths as given, the
/// arguments, the merged task config and the robot) and the hashes of its inputs.
fn loco_run(
    policy: &Path,
    config: &Path,
    cfg: &LocomotionTrainConfig,
    robot: &RobotConfig,
    args: serde_json::Value,
) -> Result<(serde_json::Value, serde_json::Value)> {
    let mut settings = serde_json::json!({
        "policy": policy.display().to_string(),
        "config": config.display().to_string(),
        "config_toml": toml::to_string(cfg)?,
        "robot_toml": toml::to_string(robot)?,
    });
    if let (Some(m), serde_json::Value::Object(x)) = (settings.as_object_mut(), args) {
        m.extend(x);
    }
    let inputs = evalshard::hashes(&[("policy", Some(policy)), ("config", Some(config))])?;
    Ok((settings, inputs))
}

/// `eval tracking`: the paper's flat-arena velocity-tracking protocol, R^2 per axis.
pub fn eval_tracking(a: TrackingArgs, robot: &RobotConfig) -> Result<()> {
    let cfg = load_config(&a.config)?;
    let policy = load_policy(&a.policy, &cfg, robot)?;
    let opts = quadwheel_eval::locomotion::TrackingOptions::default();
    let records = quadwheel_eval::locomotion::tracking_episodes(
        &policy,
        &cfg,
        robot.clone(),
        &opts,
        a.episodes,
        a.seed,
        a.threads,
        a.shard.unwrap_or(Shard::ALL),
    )?;
    let e = quadwheel_eval::locomotion::summarise_tracking(&cfg, &opts, a.seed, &records);
    if let Some(s) = a.shard {
        let (settings, inputs) = loco_run(
            &a.policy,
            &a.config,
            &cfg,
            robot,
            serde_json::json!({ "episodes": a.episodes, "units": a.episodes, "seed": a.seed }),
        )?;
        let file = ShardFile {
            kind: evalshard::TRACKING.into(),
            shard: s,
            settings,
            inputs,
            records,
        };
        evalshard::print_shard(&file, a.json)?;
        if a.json {
            return Ok(());
        }
        return report_tracking(&e, None, false);
    }
    let plots = quadwheel_eval::locomotion::write_tracking_plots(&e, &a.out)?;
    report_tracking(&e, Some(&plots), a.json)
}

/// `eval tracking`'s report (and `quadwheel merge`'s of a sharded run's): the fits per axis and
/// the plots written (`None`: none drawn), or with `json` one JSON object (without the samples).
pub fn report_tracking(e: &TrackingEval, plots: Option<&[PathBuf]>, json: bool) -> Result<()> {
    if json {
        let mut v = serde_json::to_value(e)?;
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
        let plots = plots.map_or_else(
            || "none drawn".to_string(),
            |p| {
                p.iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        );
        println!("episodes {}; plots: {plots}", e.episodes);
    }
    Ok(())
}

/// `eval terrain`: success against difficulty for slopes and steps, ascent and descent.
pub fn eval_terrain(a: TerrainArgs, robot: &RobotConfig) -> Result<()> {
    let cfg = load_config(&a.config)?;
    let policy = load_policy(&a.policy, &cfg, robot)?;
    let opts = quadwheel_eval::locomotion::TerrainOptions::default();
    let records = quadwheel_eval::locomotion::terrain_trials(
        &policy,
        &cfg,
        robot.clone(),
        &opts,
        a.trials_per_level,
        a.seed,
        a.threads,
        a.shard.unwrap_or(Shard::ALL),
    )?;
    let e = quadwheel_eval::locomotion::summarise_terrain(
        &cfg,
        &opts,
        a.trials_per_level,
        a.seed,
        &records,
    )?;
    if let Some(s) = a.shard {
        let units = quadwheel_eval::locomotion::terrain_trial_count(&opts, a.trials_per_level);
        let (settings, inputs) = loco_run(
            &a.policy,
            &a.config,
            &cfg,
            robot,
            serde_json::json!({
                "trials_per_level": a.trials_per_level,
                "units": units,
                "seed": a.seed,
            }),
        )?;
        let file = ShardFile {
            kind: evalshard::TERRAIN.into(),
            shard: s,
            settings,
            inputs,
            records,
        };
        evalshard::print_shard(&file, a.json)?;
        if a.json {
            return Ok(());
        }
        return report_terrain(&e, None, false);
    }
    write_terrain_plot(&e, &a.plot)?;
    report_terrain(&e, Some(&a.plot), a.json)
}

/// Writes `eval terrain`'s plot to `png` (its folder created if needed).
pub fn write_terrain_plot(e: &TerrainEval, png: &Path) -> Result<()> {
    if let Some(dir) = png.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    quadwheel_eval::locomotion::write_terrain_plot(e, png)?;
    Ok(())
}

/// `eval terrain`'s report (and `quadwheel merge`'s of a sharded run's): each curve's success by
/// level and the plot written (`None`: none drawn), or with `json` one JSON object.
pub fn report_terrain(e: &TerrainEval, plot: Option<&Path>, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(e)?);
    } else {
        for c in &e.curves {
            let cells: Vec<String> = c
                .levels
                .iter()
                .map(|l| format!("{:.3}{}:{:.0}%", l.value, c.unit, 100.0 * l.success_rate))
                .collect();
            println!("{:<5} {:<8} {}", c.terrain, c.direction, cells.join("  "));
        }
        match plot {
            Some(p) => println!("plot: {}", p.display()),
            None => println!("plot: none drawn"),
        }
    }
    Ok(())
}
