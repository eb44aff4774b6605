//! `quadwheel collect-poses` and the interim `demo` (drop the robot on each terrain).

use anyhow::{Context, Result};
use quadwheel_robot::RobotConfig;
use quadwheel_sim::{Ground, Terrain, TerrainConfig, TerrainKind};
use quadwheel_tasks::poses::{drop_once, PoseDataset};
use quadwheel_tasks::recovery::RecoveryTrainConfig;
use std::path::Path;

pub fn load_train_config(path: &Path) -> Result<RecoveryTrainConfig> {
    if path.exists() {
        Ok(RecoveryTrainConfig::from_file(path)?)
    } else {
        anyhow::bail!("config file {} not found", path.display())
    }
}

/// Where `collect-poses` gets its states: the paper's drops, or falls of the walking robot pushed
/// over (the locomotion policy file walks it).
pub enum PoseSource<'a> {
    Drops,
    PushFalls {
        locomotion_policy: &'a Path,
        /// Push square to the heading at this speed, m/s (else 2-4 m/s in any direction).
        lateral_push: Option<f64>,
    },
}

pub fn collect(
    count: usize,
    out: &Path,
    config: &Path,
    seed: u64,
    threads: usize,
    robot: &RobotConfig,
    source: PoseSource<'_>,
) -> Result<()> {
    let cfg = load_train_config(config)?;
    let world = cfg.world(robot.clone())?;
    let source_name = match source {
        PoseSource::Drops => "drops",
        PoseSource::PushFalls { .. } => "push-falls",
    };
    let dataset = if out.exists() {
        let d = PoseDataset::load(out, &world)
            .with_context(|| format!("resuming from {}", out.display()))?;
        if d.header.seed != seed {
            anyhow::bail!(
                "{} was made with seed {}, not {seed}: pick another --out or the same --seed",
                out.display(),
                d.header.seed
            );
        }
        if d.header.source != source_name {
            anyhow::bail!(
                "{} holds {}, not {source_name}: pick another --out",
                out.display(),
                d.header.source
            );
        }
        tracing::info!(
            "resuming: {} poses already in {}",
            d.poses.len(),
            out.display()
        );
        d
    } else {
        let mut header = PoseDataset::new_header(&world, seed)?;
        header.source = source_name.into();
        PoseDataset {
            header,
            poses: Vec::new(),
        }
    };
    let pb = crate::progress_bar(count as u64, "collect-poses");
    pb.set_position(dataset.poses.len() as u64);
    let t0 = std::time::Instant::now();
    let have = dataset.poses.len();
    let progress = |n: usize| pb.set_position(n as u64);
    let d = match source {
        PoseSource::Drops => {
            PoseDataset::collect(&world, &cfg.drop, dataset, count, out, threads, &progress)?
        }
        PoseSource::PushFalls {
            locomotion_policy,
            lateral_push,
        } => {
            let loco = crate::locomotion::load_config(Path::new("configs/locomotion.toml"))?;
            let walker = quadwheel_eval::nav_policy::PolicyTracker::load(
                locomotion_policy,
                loco.task,
                &world.robot,
                seed,
            )
            .with_context(|| {
                format!("loading locomotion policy {}", locomotion_policy.display())
            })?;
            crate::warn_if_other_robot(walker.task_meta(), robot, locomotion_policy);
            let mut pcfg = quadwheel_eval::push_falls::PushFallConfig::default();
            if let Some(v) = lateral_push {
                if !(v.is_finite() && v > 0.0) {
                    anyhow::bail!("--lateral-push must be a speed > 0 m/s, got {v}");
                }
                pcfg.lateral = true;
                pcfg.push_speed = [v, v];
            }
            let (world, pcfg, walker) = (&world, &pcfg, &walker);
            PoseDataset::collect_with(world, dataset, count, out, threads, &progress, &|| {
                let mut w = walker.clone();
                Ok(Box::new(
                    move |sim: &mut quadwheel_sim::RobotSim, i: u64| {
                        quadwheel_eval::push_falls::push_fall_once(
                            sim, world, &mut w, pcfg, seed, i,
                        )
                    },
                ))
            })?
        }
    };
    pb.finish();
    let secs = t0.elapsed().as_secs_f64();
    let mut per_kind = std::collections::BTreeMap::new();
    let Ground::Terrain(t) = world.ground.as_ref() else {
        unreachable!("recovery worlds are terrains")
    };
    for p in &d.poses {
        *per_kind
            .entry(t.tiles[p.tile as usize].kind.name())
            .or_insert(0usize) += 1;
    }
    println!(
        "{} poses in {} ({:.1} s for {} new, {:.0} poses/s, {} attempts); per terrain: {:?}",
        d.poses.len(),
        out.display(),
        secs,
        d.poses.len() - have,
        (d.poses.len() - have) as f64 / secs.max(1e-9),
        d.header.attempts,
        per_kind
    );
    Ok(())
}

/// Interim demo: drop the robot from 2 m onto each terrain kind and report how it settled.
pub fn demo_drop(out: &Path, seed: u64, robot: &RobotConfig) -> Result<()> {
    let kinds = [
        TerrainKind::Flat,
        TerrainKind::Slope,
        TerrainKind::StairsUp,
        TerrainKind::StairsDown,
        TerrainKind::Discrete,
        TerrainKind::Rough,
    ];
    let tc = TerrainConfig {
        columns: kinds.to_vec(),
        rows: 3,
        seed,
        ..TerrainConfig::default()
    };
    let terrain = Terrain::generate(&tc);
    let world = quadwheel_sim::SimWorld::new(
        robot.clone(),
        Ground::Terrain(terrain.clone()),
        quadwheel_sim::PhysicsConfig::default(),
    )?;
    let mut sim = world.make_sim()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    println!(
        "{:<12} {:>5} {:>10} {:>10} {:>8} {:>6}",
        "terrain", "diff", "settled", "g_b.z", "feet", "upright"
    );
    let drop = quadwheel_tasks::poses::DropConfig {
        min_height: 2.0,
        max_height: 2.0,
        ..Default::default()
    };
    let mut lines = Vec::new();
    for (i, tile) in terrain.tiles.iter().enumerate() {
        let p = drop_once(&mut sim, &terrain, &drop, seed, i as u64);
        let (settled, gz, feet) = match &p {
            Some(_) => (
                "yes",
                sim.projected_gravity()[2],
                sim.contacts.feet_in_contact(),
            ),
            None => ("no", f64::NAN, 0),
        };
        let line = format!(
            "{:<12} {:>5.2} {:>10} {:>10.3} {:>8} {:>6}",
            tile.kind.name(),
            tile.difficulty,
            settled,
            gz,
            feet,
            gz < -0.9
        );
        println!("{line}");
        lines.push(line);
    }
    quadwheel_tasks::write_atomic(&out.join("drops.txt"), lines.join("\n").as_bytes())?;
    Ok(())
}
