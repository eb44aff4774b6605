//! Keeps the start states of a pose file that lie across a step edge: the terrain's relief under the
//! base (highest less lowest ground within 0.3 m, as `eval recovery`'s `by_start_relief`) at least
//! MIN metres. Pooled with the whole file (`train recovery --poses ALL --poses THIS`), it raises
//! the share of such starts among the resets.
//! `cargo run --release -p quadwheel-tasks --example relief_poses -- IN OUT [MIN] [CONFIG]`
use anyhow::Context;
use quadwheel_robot::RobotConfig;
use quadwheel_sim::Ground;
use quadwheel_tasks::poses::PoseDataset;
use quadwheel_tasks::recovery::{terrain_relief, RecoveryTrainConfig, START_RELIEF_HALF_WIDTH};
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(input), Some(out)) = (args.get(1), args.get(2)) else {
        anyhow::bail!("usage: relief_poses IN OUT [MIN_RELIEF_M] [CONFIG]");
    };
    let min: f64 = match args.get(3) {
        Some(s) => s
            .parse()
            .with_context(|| format!("MIN_RELIEF_M: not a number: {s}"))?,
        None => 0.2,
    };
    let config = args.get(4).map_or("configs/recovery.toml", String::as_str);
    let cfg = RecoveryTrainConfig::from_file(Path::new(config))?;
    let world = cfg.world(RobotConfig::default())?;
    let Ground::Terrain(terrain) = world.ground.as_ref() else {
        anyhow::bail!("{config}: not a terrain world");
    };
    let all = PoseDataset::load(Path::new(input), &world)?;
    let mut kept = PoseDataset {
        header: all.header.clone(),
        poses: all
            .poses
            .iter()
            .filter(|p| {
                terrain_relief(terrain, p.qpos[0], p.qpos[1], START_RELIEF_HALF_WIDTH) >= min
            })
            .cloned()
            .collect(),
    };
    kept.header.count = kept.poses.len();
    kept.header.made_by = format!(
        "{}; relief_poses: the states of {input} with a start relief of at least {min} m",
        all.header.made_by
    );
    kept.save(Path::new(out))?;
    println!(
        "{} of {} states ({:.1} %) have a start relief of at least {min} m: {out}",
        kept.poses.len(),
        all.poses.len(),
        100.0 * kept.poses.len() as f64 / all.poses.len().max(1) as f64
    );
    Ok(())
}
