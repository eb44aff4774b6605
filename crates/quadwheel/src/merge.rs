//! `quadwheel merge`: puts the shards of a sharded run back together. `eval recovery`, `eval nav`,
//! `eval nav-suite`, `eval tracking`, `eval terrain` and `eval localization` `--shard I/N --json`
//! outputs print the unsharded run's table (or JSON, with --json), number for number;
//! `collect-poses --shard I/N` files give the unsharded run's pose file, byte for byte (--out).

use anyhow::{Context, Result};
use quadwheel_tasks::poses::{merge_pose_shards, PoseDataset};
use quadwheel_tasks::recovery::{
    merge_recovery_rows, summarise_recovery, RecoveryEvalRow, RecoveryShardFile,
    RecoveryTrainConfig, RECOVERY_SHARD_KIND,
};
use std::path::PathBuf;

use crate::evalshard::{self, setting_str, setting_u64, Split};

/// JSON shards: by the first file's `kind`.
fn evaluation(a: &MergeArgs) -> Result<()> {
    anyhow::ensure!(
        a.out.is_none(),
        "--out is for pose shards; evaluation shards print their table or JSON"
    );
    let kind = evalshard::kind_of(&a.files[0])?.with_context(|| {
        format!(
            "{} has no `kind`: it is not a `--shard I/N --json` output",
            a.files[0].display()
        )
    })?;
    match kind.as_str() {
        RECOVERY_SHARD_KIND => recovery(a),
        evalshard::NAV => {
            let (st, records) = evalshard::merge::<quadwheel_eval::nav_records::NavTrialRecord>(
                &a.files,
                evalshard::NAV,
                Split::Blocks,
                |r| r.trial,
            )?;
            no_plot(a, &kind)?;
            let e = quadwheel_eval::nav_records::summarise_nav(
                &records,
                st["push"]
                    .as_bool()
                    .context("the shards' settings have no `push`")?,
                setting_str(&st, "localization")?,
            );
            crate::nav::report_nav(&e, &records, a.json)
        }
        evalshard::NAV_SUITE => {
            let (st, records) = evalshard::merge::<crate::suite::SuiteTrial>(
                &a.files,
                evalshard::NAV_SUITE,
                Split::Blocks,
                |r| r.unit,
            )?;
            no_plot(a, &kind)?;
            let infos: Vec<crate::suite::SuiteWorldInfo> =
                serde_json::from_value(st["suite"].clone())
                    .context("the shards' settings.suite (the worlds)")?;
            let s = crate::suite::suite_of(
                &infos,
                &records,
                st["push"]
                    .as_bool()
                    .context("the shards' settings have no `push`")?,
                setting_str(&st, "localization")?,
            );
            crate::suite::report(&s, a.json)
        }
        evalshard::LOCALIZATION => {
            let (_, records) = evalshard::merge::<quadwheel_eval::localization::LocalizationTrial>(
                &a.files,
                evalshard::LOCALIZATION,
                Split::Blocks,
                |r| r.trial,
            )?;
            no_plot(a, &kind)?;
            let e = quadwheel_eval::localization::summarise_localization(
                &quadwheel_eval::localization::LocalizationEvalConfig::default(),
                &records,
            );
            crate::nav::report_localization(&e, a.json)
        }
        evalshard::TRACKING => {
            let (st, records) = evalshard::merge::<quadwheel_eval::locomotion::TrackingEpisode>(
                &a.files,
                evalshard::TRACKING,
                Split::RoundRobin,
                |r| r.episode,
            )?;
            let e = quadwheel_eval::locomotion::summarise_tracking(
                &loco_config(&st)?,
                &quadwheel_eval::locomotion::TrackingOptions::default(),
                setting_u64(&st, "seed")?,
                &records,
            );
            let plots = a
                .plot
                .as_ref()
                .map(|dir| quadwheel_eval::locomotion::write_tracking_plots(&e, dir))
                .transpose()?;
            crate::locomotion::report_tracking(&e, plots.as_deref(), a.json)
        }
        evalshard::TERRAIN => {
            let (st, records) = evalshard::merge::<quadwheel_eval::locomotion::TerrainTrial>(
                &a.files,
                evalshard::TERRAIN,
                Split::RoundRobin,
                |r| r.job,
            )?;
            let e = quadwheel_eval::locomotion::summarise_terrain(
                &loco_config(&st)?,
                &quadwheel_eval::locomotion::TerrainOptions::default(),
                setting_u64(&st, "trials_per_level")? as usize,
                setting_u64(&st, "seed")?,
                &records,
            )?;
            if let Some(png) = &a.plot {
                crate::locomotion::write_terrain_plot(&e, png)?;
            }
            crate::locomotion::report_terrain(&e, a.plot.as_deref(), a.json)
        }
        other => anyhow::bail!(
            "{} is a shard of `{other}`, which `quadwheel merge` does not know",
            a.files[0].display()
        ),
    }
}

fn no_plot(a: &MergeArgs, kind: &str) -> Result<()> {
    anyhow::ensure!(
        a.plot.is_none(),
        "`{kind}` has no plot to draw: drop --plot"
    );
    Ok(())
}

/// The locomotion config a tracking or terrain run was made with (its merged text is in the
/// shards' settings).
fn loco_config(
    st: &serde_json::Value,
) -> Result<quadwheel_tasks::locomotion::LocomotionTrainConfig> {
    toml::from_str(setting_str(st, "config_toml")?).context("the shards' settings.config_toml")
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The shard files of one run, in any order: the `--shard I/N --json` outputs of an `eval`
    /// (recovery, nav, nav-suite, tracking, terrain, localization), or `collect-poses --shard I/N`
    /// pose files.
    #[arg(required = true, value_name = "FILES")]
    pub files: Vec<PathBuf>,
    /// Evaluation shards: print the unsharded run's JSON instead of its table.
    #[arg(long)]
    pub json: bool,
    /// Pose shards: the merged pose file to write (atomically).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also draw the run's plot: recovery, the time-to-success PNG (as `eval recovery --plot`);
    /// terrain, the success PNG (as `eval terrain --plot`); tracking, the scatter plots into
    /// this folder (as `eval tracking --out`).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Pose shards: worker threads for any attempts the run needs that no shard ran (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

pub fn run(a: MergeArgs) -> Result<()> {
    let mut heads = Vec::with_capacity(a.files.len());
    for f in &a.files {
        let mut b = [0u8; 8];
        let n = std::io::Read::read(
            &mut std::fs::File::open(f).with_context(|| format!("opening {}", f.display()))?,
            &mut b,
        )
        .with_context(|| format!("reading {}", f.display()))?;
        heads.push(&b[..n] == b"QWPOSES1");
    }
    match (heads.iter().all(|&p| p), heads.iter().any(|&p| p)) {
        (true, _) => poses(&a),
        (false, false) => evaluation(&a),
        _ => anyhow::bail!(
            "the files mix pose files ({}) and JSON shards ({}): give one run's shards",
            a.files[heads.iter().position(|&p| p).unwrap_or(0)].display(),
            a.files[heads.iter().position(|&p| !p).unwrap_or(0)].display()
        ),
    }
}

fn recovery(a: &MergeArgs) -> Result<()> {
    let names: Vec<String> = a.files.iter().map(|f| f.display().to_string()).collect();
    let mut parsed = Vec::with_capacity(a.files.len());
    for f in &a.files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
        let shard: RecoveryShardFile = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not an `eval recovery --shard I/N --json` output",
                f.display()
            )
        })?;
        parsed.push(shard);
    }
    let named: Vec<(&str, RecoveryShardFile)> =
        names.iter().map(String::as_str).zip(parsed).collect();
    let (header, rows) = merge_recovery_rows(&named)?;
    let rows: Vec<RecoveryEvalRow> = rows.iter().map(summarise_recovery).collect();
    let st = &header.settings;
    if let Some(png) = &a.plot {
        let cfg: RecoveryTrainConfig = toml::from_str(
            st["config_toml"]
                .as_str()
                .context("the shards' settings have no config")?,
        )
        .context("the shards' config")?;
        quadwheel_eval::recovery::write_time_to_success_plot(&rows, cfg.task.episode_s, png)?;
    }
    crate::recovery::report(
        &rows,
        a.json,
        st["policy"].as_str().unwrap_or_default(),
        st["seed"].as_u64().unwrap_or_default(),
    );
    Ok(())
}

fn poses(a: &MergeArgs) -> Result<()> {
    let out = a
        .out
        .as_ref()
        .context("pose shards merge into a pose file: give --out F")?;
    anyhow::ensure!(
        !a.json && a.plot.is_none(),
        "--json and --plot are for recovery shards; pose shards merge into --out"
    );
    let names: Vec<String> = a.files.iter().map(|f| f.display().to_string()).collect();
    let mut files = Vec::with_capacity(a.files.len());
    for (f, n) in a.files.iter().zip(&names) {
        files.push((n.as_str(), PoseDataset::read(f)?));
    }
    let run = files
        .iter()
        .find_map(|(_, d)| d.header.shard.as_ref().map(|i| i.run.clone()));
    let threads = a.threads;
    let mut top_up = |attempts: &[u64]| {
        tracing::warn!(
            "no shard ran {} attempts the collection needs (from attempt {}): running them here",
            attempts.len(),
            attempts.first().copied().unwrap_or_default()
        );
        let run = run.as_ref().expect("a shard file checked by the merge");
        crate::poses::rerun_attempts(run, attempts, threads).map_err(|e| {
            quadwheel_tasks::TaskError::Merge(format!(
                "running attempts no shard ran: {}",
                crate::error_report(&e)
            ))
        })
    };
    let (merged, topped) = merge_pose_shards(&files, &mut top_up)?;
    merged.save(out)?;
    println!(
        "{} poses in {} ({} attempts) from {} shards{}",
        merged.poses.len(),
        out.display(),
        merged.header.attempts,
        files.len(),
        if topped > 0 {
            format!(", {topped} attempts run here")
        } else {
            String::new()
        }
    );
    Ok(())
}
