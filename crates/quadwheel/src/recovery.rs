//! `quadwheel train recovery` and `quadwheel eval recovery`.

use anyhow::{Context, Result};

use crate::train::{run_training, TrainArgs};
use quadwheel_robot::RobotConfig;
use quadwheel_sim::TerrainKind;
use quadwheel_tasks::poses::PoseDataset;
use quadwheel_tasks::recovery::{
    recovery_layout, run_recovery_trials, shard_trials, summarise_recovery, EvalStarts,
    RecoveryEnv, RecoveryEvalOptions, RecoveryEvalRow, RecoveryShardFile, RECOVERY_SHARD_KIND,
};
use quadwheel_tasks::shard::{file_hash, Shard};
use std::path::PathBuf;
use std::sync::Arc;

/// `eval recovery`'s default task config: Isaac Lab's sub-terrains (the paper trained in Isaac Lab with
/// robot_lab and does not give its geometry, so the test is laid out as the field's generator lays it).
pub const EVAL_CONFIG: &str = "configs/recovery-eval-isaaclab.toml";

#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(long, default_value = "policies/recovery.safetensors")]
    pub policy: PathBuf,
    /// Task config: its [terrain] and [drop] set where the trials run. The default is Isaac Lab's
    /// sub-terrains, where the paper trained and evaluated (8 m tiles, drops anywhere on a tile);
    /// configs/recovery.toml is the training layout (4 m tiles, drops within 1 m of the centre).
    #[arg(long, default_value = EVAL_CONFIG)]
    pub config: PathBuf,
    /// flat | slopes | stairs | discrete | all (the paper's rows), or stairs_up | stairs_down (the stairs row's halves).
    /// A row drops on the tiles of its kinds the config's [terrain] columns hold (slopes: ramps, or
    /// slope_pyramid and slope_pit)
    #[arg(long, default_value = "all")]
    pub terrain: String,
    /// Trials per terrain. The default is the paper's 100,000 in all (25,000 x 4 terrains): ~66 min on
    /// 2 cores here on the default layout, 17-54 min on the training layout, by the day (4 x 1,000: 3 min).
    #[arg(long, default_value_t = 25_000, value_parser = crate::positive::<usize>)]
    pub trials: usize,
    #[arg(long)]
    pub json: bool,
    /// Also write a PNG: the share of each terrain's trials recovered by time t.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Start the trials from the states of this pose file instead of fresh drops (e.g. one made by
    /// `collect-poses --push-falls`; each state once, up to --trials); --terrain is then ignored.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Keep the policy in control this long after each success (s) and report how many of the
    /// successes then held the success test throughout (`held_rate`) and how many fell
    /// (`fell_after_rate`). 0, the default, ends each trial at its success, as the paper's episodes.
    #[arg(long, default_value_t = 0.0)]
    pub hold: f64,
    /// Run shard I of N (0 <= I < N, e.g. 3/8) of the trials: the trials go in chunks of 32 by
    /// index, chunk c to shard c % N, each trial with the seed an unsharded run gives it. With
    /// --json it prints its per-trial records, the run's settings and input hashes, for
    /// `quadwheel merge` to print the unsharded run's table and JSON from.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
}

pub fn train(mut a: TrainArgs, robot: &RobotConfig) -> Result<()> {
    a.out.get_or_insert_with(|| PathBuf::from("runs/recovery"));
    let mut cfg = crate::poses::load_train_config(
        a.config
            .as_deref()
            .unwrap_or(std::path::Path::new("configs/recovery.toml")),
    )?;
    if let Some(n) = a.envs {
        cfg.num_envs = n;
    }
    if let Some(s) = a.seed {
        cfg.ppo.seed = s;
    }
    let until = a.iterations.unwrap_or(cfg.ppo.max_iterations);
    let world = cfg.world(robot.clone())?;
    let mut poses: Option<PoseDataset> = None;
    for path in &a.poses {
        let d = PoseDataset::load(path, &world).with_context(|| {
            format!(
                "loading the pose dataset (make it with `quadwheel collect-poses --out {}`)",
                path.display()
            )
        })?;
        tracing::info!(
            "{} start states ({}) from {}",
            d.poses.len(),
            d.header.source,
            path.display()
        );
        match poses.as_mut() {
            None => poses = Some(d),
            Some(all) => {
                all.poses.extend(d.poses);
                all.header.count = all.poses.len();
            }
        }
    }
    let poses = poses.context("train recovery needs at least one --poses file")?;
    let env = RecoveryEnv::new(
        cfg.task.clone(),
        world,
        Arc::new(poses),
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
        "recovery",
        robot,
    )
}

/// The tile kinds each `--terrain` row drops on. A row draws among the tiles of its kinds that the
/// config's `[terrain] columns` hold: the default layout's slopes row is its planar ramps, an Isaac
/// Lab layout's (`configs/recovery-eval-isaaclab.toml`) its pyramids and pits.
pub fn terrain_kinds(name: &str) -> Result<Vec<(&'static str, Vec<TerrainKind>)>> {
    let all = [
        (
            "stairs",
            vec![TerrainKind::StairsUp, TerrainKind::StairsDown],
        ),
        (
            "slopes",
            vec![
                TerrainKind::Slope,
                TerrainKind::SlopePyramid,
                TerrainKind::SlopePit,
            ],
        ),
        ("discrete", vec![TerrainKind::Discrete]),
        ("flat", vec![TerrainKind::Flat]),
    ];
    if name == "all" {
        return Ok(all.to_vec());
    }
    // The two halves of the stairs row, apart (not in `all`).
    let halves = [
        ("stairs_up", vec![TerrainKind::StairsUp]),
        ("stairs_down", vec![TerrainKind::StairsDown]),
    ];
    all.iter()
        .chain(halves.iter())
        .find(|(n, _)| *n == name)
        .map(|x| vec![x.clone()])
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--terrain `{name}` is not one of flat, slopes, stairs, discrete, all (or stairs_up, stairs_down)"
            )
        })
}

/// Refuses a row whose kinds the layout has no tile of (its trials would all go unsettled, silently).
fn rows_have_tiles(
    terrain: &quadwheel_sim::Terrain,
    rows: &[(&str, Vec<TerrainKind>)],
    config: &std::path::Path,
) -> Result<()> {
    fn names(ks: &[TerrainKind]) -> String {
        ks.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
    }
    for (name, ks) in rows {
        anyhow::ensure!(
            terrain.tiles.iter().any(|tile| ks.contains(&tile.kind)),
            "--terrain {name}: {} has no tile of its kinds ({}) in its [terrain] columns ({})",
            config.display(),
            names(ks),
            names(&terrain.config.columns)
        );
    }
    Ok(())
}

pub fn eval(a: EvalArgs, robot: &RobotConfig) -> Result<()> {
    anyhow::ensure!(a.trials > 0, "--trials must be at least 1, got 0");
    anyhow::ensure!(
        a.hold.is_finite() && a.hold >= 0.0,
        "--hold must be a duration >= 0 s, got {}",
        a.hold
    );
    anyhow::ensure!(
        a.shard.is_none() || a.plot.is_none(),
        "--plot needs every trial: give it to `quadwheel merge` with the shards' files, not to --shard"
    );
    let shard = a.shard.unwrap_or(Shard::ALL);
    let cfg = crate::poses::load_train_config(&a.config)?;
    let kinds = terrain_kinds(&a.terrain)?;
    let world = cfg.world(robot.clone())?;
    let policy = quadwheel_rl::policy::Policy::load(&a.policy, &recovery_layout(&cfg.task))
        .with_context(|| format!("loading recovery policy {}", a.policy.display()))?;
    crate::warn_if_other_robot(policy.task_meta(), robot, &a.policy);
    let mut rows = Vec::new();
    if let Some(path) = &a.poses {
        let d = PoseDataset::load(path, &world)
            .with_context(|| format!("loading start states {}", path.display()))?;
        let n = a.trials.min(d.poses.len());
        let pb = crate::progress_bar(
            shard_trials(n, shard) as u64,
            &format!("eval {}", d.header.source),
        );
        rows.push(run_recovery_trials(
            &world,
            &cfg.task,
            EvalStarts::Poses(&d.poses[..n]),
            &policy,
            RecoveryEvalOptions {
                name: &d.header.source,
                trials: n,
                seed: a.seed,
                threads: a.threads,
                hold_s: a.hold,
            },
            shard,
            &|n| pb.set_position(n as u64),
        )?);
        pb.finish_and_clear();
    }
    if let (quadwheel_sim::Ground::Terrain(t), None) = (world.ground.as_ref(), &a.poses) {
        rows_have_tiles(t, &kinds, &a.config)?;
    }
    for (name, ks) in kinds.into_iter().filter(|_| a.poses.is_none()) {
        let pb = crate::progress_bar(
            shard_trials(a.trials, shard) as u64,
            &format!("eval {name}"),
        );
        let row = run_recovery_trials(
            &world,
            &cfg.task,
            EvalStarts::Drops {
                drop: &cfg.drop,
                kinds: &ks,
            },
            &policy,
            RecoveryEvalOptions {
                name,
                trials: a.trials,
                seed: a.seed,
                threads: a.threads,
                hold_s: a.hold,
            },
            shard,
            &|n| pb.set_position(n as u64),
        )?;
        pb.finish_and_clear();
        rows.push(row);
    }
    if let Some(s) = a.shard {
        let file = RecoveryShardFile {
            kind: RECOVERY_SHARD_KIND.into(),
            shard: s,
            settings: settings(&a, &cfg, robot)?,
            inputs: inputs(&a)?,
            rows,
        };
        if a.json {
            println!("{}", serde_json::to_string(&file)?);
        } else {
            eprintln!(
                "shard {s}: the table of its {} trials only (--json prints its records for `quadwheel merge`)",
                file.rows.iter().map(|r| r.records.len()).sum::<usize>()
            );
            let rows: Vec<RecoveryEvalRow> = file.rows.iter().map(summarise_recovery).collect();
            report(&rows, false, &a.policy.display().to_string(), a.seed);
        }
        return Ok(());
    }
    let rows: Vec<RecoveryEvalRow> = rows.iter().map(summarise_recovery).collect();
    if let Some(png) = &a.plot {
        quadwheel_eval::recovery::write_time_to_success_plot(&rows, cfg.task.episode_s, png)?;
    }
    report(&rows, a.json, &a.policy.display().to_string(), a.seed);
    Ok(())
}

/// Everything of an `eval recovery` run that changes its numbers: the arguments (the paths as
/// given: the policy's is in the report) and the merged task config and robot. `--threads`, `--json`
/// and `--plot` change none.
fn settings(
    a: &EvalArgs,
    cfg: &quadwheel_tasks::recovery::RecoveryTrainConfig,
    robot: &RobotConfig,
) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "policy": a.policy.display().to_string(),
        "config": a.config.display().to_string(),
        "terrain": a.terrain,
        "trials": a.trials,
        "seed": a.seed,
        "poses": a.poses.as_ref().map(|p| p.display().to_string()),
        "hold": a.hold,
        "config_toml": toml::to_string(cfg)?,
        "robot_toml": toml::to_string(robot)?,
    }))
}

/// FNV-1a 64 of the input files' bytes: the policy, the config (its merged text is in the
/// settings), the pose file.
fn inputs(a: &EvalArgs) -> Result<serde_json::Value> {
    Ok(serde_json::json!({
        "policy_fnv1a": file_hash(&a.policy)?,
        "config_fnv1a": file_hash(&a.config)?,
        "poses_fnv1a": a.poses.as_deref().map(file_hash).transpose()?,
    }))
}

/// `eval recovery`'s report of its rows (and `quadwheel merge`'s of a sharded run's): the table, or
/// with `json` one JSON object.
pub fn report(rows: &[RecoveryEvalRow], json: bool, policy: &str, seed: u64) {
    if json {
        println!(
            "{}",
            serde_json::json!({ "terrains": rows, "policy": policy, "seed": seed })
        );
    } else {
        println!(
            "{:<10} {:>7} {:>12} {:>11} {:>13} {:>11} {:>10} {:>11} {:>10}   by difficulty (5 bins): success % (avg time s)",
            "terrain", "trials", "success (%)", "95 % CI", "avg time (s)", "95 % CI", "median (s)", "upright (s)", "travel (m)"
        );
        // an empty bin (or one without a success) has no rate (time) to print
        let bin_text =
            |b: &quadwheel_tasks::recovery::TrialBin| match (b.trials, b.mean_time_s.is_finite()) {
                (0, _) => "- (-)".to_string(),
                (_, false) => format!("{:.0} (-)", 100.0 * b.success_rate),
                _ => format!("{:.0} ({:.2})", 100.0 * b.success_rate, b.mean_time_s),
            };
        for r in rows {
            let bins: Vec<String> = r.by_difficulty.iter().map(bin_text).collect();
            let ci = format!(
                "{:.1}-{:.1}",
                100.0 * r.success_ci95[0],
                100.0 * r.success_ci95[1]
            );
            let time_ci = format!("{:.2}-{:.2}", r.mean_time_ci95[0], r.mean_time_ci95[1]);
            println!(
                "{:<10} {:>7} {:>12.1} {:>11} {:>13.2} {:>11} {:>10.2} {:>11.2} {:>10.2}   {}",
                r.terrain,
                r.trials,
                100.0 * r.success_rate,
                ci,
                r.mean_time_s,
                time_ci,
                r.median_time_s,
                r.mean_upright_s,
                r.mean_travel_m,
                bins.join(" / ")
            );
            let open_bin = r.by_start_relief.len().saturating_sub(1);
            let relief: Vec<String> = r
                .by_start_relief
                .iter()
                .enumerate()
                .map(|(i, b)| {
                    // the last bin also takes every relief past its top edge: no top to print
                    let top = if i == open_bin {
                        String::new()
                    } else {
                        format!("{:.2}", b.hi)
                    };
                    let upright = if b.mean_upright_s.is_finite() {
                        format!("up at {:.2} s", b.mean_upright_s)
                    } else {
                        "up at -".to_string()
                    };
                    format!(
                        "{:.2}-{top} m: {} trials, {}, {upright}",
                        b.lo,
                        b.trials,
                        bin_text(b),
                    )
                })
                .collect();
            println!(
                "{:<10} by the start's relief (ground under the robot): {}",
                "",
                relief.join(" / ")
            );
            if r.sim_unstable > 0 {
                println!(
                    "{:<10} {} trials went unstable in simulation (sim_unstable; failures)",
                    "", r.sim_unstable
                );
            }
            if r.hold_s > 0.0 {
                println!(
                    "{:<10} after a {:.2} s hold: success test held {:.1} % (for {:.2} s on average), fell {:.1} % (of the successes)",
                    "",
                    r.hold_s,
                    100.0 * r.held_rate,
                    r.mean_held_s,
                    100.0 * r.fell_after_rate
                );
                let b = &r.hold_breaks;
                println!(
                    "{:<10} first broken tick failed: clearance {}, contacts {}, orientation {}, speed {}",
                    "", b.clearance, b.contacts, b.orientation, b.speed
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default eval layout is Isaac Lab's pyramid stairs tile (8 m, a 3 m platform, a 1 m border,
    /// 0.3 m treads, steps to the paper's 0.4 m), drops anywhere on it, and the training config's task:
    /// the same success test, episode length and observations as the policy was trained with.
    #[test]
    fn the_default_eval_layout_is_isaac_labs_with_the_training_task() {
        use quadwheel_tasks::recovery::RecoveryTrainConfig;
        let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let eval = RecoveryTrainConfig::from_file(&repo.join(EVAL_CONFIG)).unwrap();
        let train = RecoveryTrainConfig::from_file(&repo.join("configs/recovery.toml")).unwrap();
        let t = &eval.terrain;
        assert_eq!(
            (t.tile_size, t.platform, t.border, t.step_width),
            (8.0, 3.0, 1.0, 0.3)
        );
        assert_eq!(t.max_step_height, 0.4);
        assert!(t.columns.contains(&TerrainKind::StairsUp));
        assert!(t.columns.contains(&TerrainKind::SlopePyramid));
        assert_eq!(eval.drop.spread, t.tile_size / 2.0);
        assert_eq!(
            toml::to_string(&eval.task).unwrap(),
            toml::to_string(&train.task).unwrap()
        );
    }

    #[test]
    fn terrain_names_pick_the_paper_rows_or_the_stairs_halves() {
        let all = terrain_kinds("all").unwrap();
        let names: Vec<&str> = all.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["stairs", "slopes", "discrete", "flat"]);
        assert_eq!(
            terrain_kinds("stairs_up").unwrap()[0].1,
            vec![TerrainKind::StairsUp]
        );
        assert_eq!(terrain_kinds("stairs").unwrap()[0].1.len(), 2);
        // The slopes row is the layout's ramps or, on Isaac Lab's, its pyramids and pits.
        let slopes = &terrain_kinds("slopes").unwrap()[0].1;
        for k in [
            TerrainKind::Slope,
            TerrainKind::SlopePyramid,
            TerrainKind::SlopePit,
        ] {
            assert!(slopes.contains(&k), "{k:?}");
        }
        // A row the layout has no tile for is refused by name, not left empty.
        let cfg = quadwheel_sim::TerrainConfig {
            columns: vec![TerrainKind::Flat, TerrainKind::StairsUp],
            rows: 2,
            ..Default::default()
        };
        let t = quadwheel_sim::Terrain::generate(&cfg);
        let path = std::path::Path::new("c.toml");
        assert!(rows_have_tiles(&t, &terrain_kinds("stairs").unwrap(), path).is_ok());
        let e = rows_have_tiles(&t, &all, path).unwrap_err().to_string();
        assert!(
            e.contains("--terrain slopes: c.toml") && e.contains("(flat, stairs_up)"),
            "{e}"
        );
        let e = terrain_kinds("stair").unwrap_err().to_string();
        assert!(e.contains("`stair`") && e.contains("stairs_down"), "{e}");
    }
}
