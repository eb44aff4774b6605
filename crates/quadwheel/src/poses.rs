//! `quadwheel collect-poses` and the interim `demo` (drop the robot on each terrain).

use anyhow::{Context, Result};
use quadwheel_eval::nav_policy::PolicyTracker;
use quadwheel_eval::push_falls::PushFallConfig;
use quadwheel_robot::RobotConfig;
use quadwheel_sim::{Ground, RobotSim, SimWorld, Terrain, TerrainConfig, TerrainKind};
use quadwheel_tasks::poses::{
    drop_once, shard_block, DropConfig, Pose, PoseDataset, PoseSampler, PoseShardInfo,
    POSE_SHARD_KIND,
};
use quadwheel_tasks::recovery::RecoveryTrainConfig;
use quadwheel_tasks::shard::{file_hash, first_difference, Shard, ShardHeader};
use quadwheel_tasks::TaskError;
use std::path::{Path, PathBuf};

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

/// How `collect-poses` makes an attempt: a sampler per worker, for [`PoseDataset::collect_with`],
/// [`PoseDataset::collect_shard`] and the merge's top-up (attempt `i` depends only on `i` and the seed).
struct Sampling<'w> {
    world: &'w SimWorld,
    drop: DropConfig,
    seed: u64,
    push: Option<(PolicyTracker, PushFallConfig)>,
}

impl<'w> Sampling<'w> {
    fn new(
        world: &'w SimWorld,
        cfg: &RecoveryTrainConfig,
        seed: u64,
        robot: &RobotConfig,
        source: &PoseSource<'_>,
    ) -> Result<Self> {
        let push = match *source {
            PoseSource::Drops => None,
            PoseSource::PushFalls {
                locomotion_policy,
                lateral_push,
            } => {
                let loco = crate::locomotion::load_config(Path::new(LOCOMOTION_CONFIG))?;
                let walker = quadwheel_eval::nav_policy::load_tracker(
                    locomotion_policy,
                    &loco.task,
                    &world.robot,
                    Some(seed),
                )
                .with_context(|| {
                    format!("loading locomotion policy {}", locomotion_policy.display())
                })?;
                crate::warn_if_other_robot(walker.task_meta(), robot, locomotion_policy);
                let mut pcfg = PushFallConfig::default();
                if let Some(v) = lateral_push {
                    if !(v.is_finite() && v > 0.0) {
                        anyhow::bail!("--lateral-push must be a speed > 0 m/s, got {v}");
                    }
                    pcfg.lateral = true;
                    pcfg.push_speed = [v, v];
                }
                Some((walker, pcfg))
            }
        };
        Ok(Sampling {
            world,
            drop: cfg.drop.clone(),
            seed,
            push,
        })
    }

    fn make(&self) -> std::result::Result<PoseSampler<'_>, TaskError> {
        let (world, seed) = (self.world, self.seed);
        match &self.push {
            None => {
                let Ground::Terrain(terrain) = world.ground.as_ref() else {
                    return Err(TaskError::Config {
                        origin: "collect-poses".into(),
                        msg: "needs a terrain ground".into(),
                    });
                };
                let drop = &self.drop;
                Ok(Box::new(move |sim: &mut RobotSim, i: u64| {
                    drop_once(sim, terrain, drop, seed, i)
                }))
            }
            Some((walker, pcfg)) => {
                let mut w = walker.clone();
                Ok(Box::new(move |sim: &mut RobotSim, i: u64| {
                    quadwheel_eval::push_falls::push_fall_once(sim, world, &mut w, pcfg, seed, i)
                }))
            }
        }
    }
}

/// The locomotion config whose task walks the robot for `--push-falls`.
const LOCOMOTION_CONFIG: &str = "configs/locomotion.toml";

/// Everything of a `collect-poses` run that changes its file (`--threads` changes nothing), and
/// FNV-1a 64 hashes of its input files: what a shard records and the merge checks.
fn run_record(
    count: usize,
    config: &Path,
    cfg: &RecoveryTrainConfig,
    seed: u64,
    robot: &RobotConfig,
    source: &PoseSource<'_>,
) -> Result<(serde_json::Value, serde_json::Value)> {
    let (name, loco, lateral, loco_toml, loco_hash) = match *source {
        PoseSource::Drops => ("drops", None, None, None, None),
        PoseSource::PushFalls {
            locomotion_policy,
            lateral_push,
        } => (
            "push-falls",
            Some(locomotion_policy.display().to_string()),
            lateral_push,
            Some(toml::to_string(&crate::locomotion::load_config(
                Path::new(LOCOMOTION_CONFIG),
            )?)?),
            Some(file_hash(locomotion_policy)?),
        ),
    };
    Ok((
        serde_json::json!({
            "count": count,
            "config": config.display().to_string(),
            "config_toml": toml::to_string(cfg)?,
            "seed": seed,
            "source": name,
            "robot_toml": toml::to_string(robot)?,
            "locomotion_policy": loco,
            "lateral_push": lateral,
            "locomotion_toml": loco_toml,
        }),
        serde_json::json!({
            "config_fnv1a": file_hash(config)?,
            "locomotion_policy_fnv1a": loco_hash,
        }),
    ))
}

#[allow(clippy::too_many_arguments)]
pub fn collect(
    count: usize,
    out: &Path,
    config: &Path,
    seed: u64,
    threads: usize,
    robot: &RobotConfig,
    source: PoseSource<'_>,
    shard: Option<Shard>,
) -> Result<()> {
    let cfg = load_train_config(config)?;
    let world = cfg.world(robot.clone())?;
    let source_name = match source {
        PoseSource::Drops => "drops",
        PoseSource::PushFalls { .. } => "push-falls",
    };
    if let Some(s) = shard {
        return collect_shard(
            count, out, config, &cfg, &world, seed, threads, robot, &source, s,
        );
    }
    let dataset = if out.exists() {
        let d = PoseDataset::load(out, &world)
            .with_context(|| format!("resuming from {}", out.display()))?;
        if let Some(i) = &d.header.shard {
            anyhow::bail!(
                "{} is shard {} of a sharded collection: pick another --out (`quadwheel merge` puts shards together)",
                out.display(),
                i.run.shard
            );
        }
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
    let sampling = Sampling::new(&world, &cfg, seed, robot, &source)?;
    let pb = crate::progress_bar(count as u64, "collect-poses");
    pb.set_position(dataset.poses.len() as u64);
    let t0 = std::time::Instant::now();
    let have = dataset.poses.len();
    let progress = |n: usize| pb.set_position(n as u64);
    let d = PoseDataset::collect_with(&world, dataset, count, out, threads, &progress, &|| {
        sampling.make()
    })?;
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

/// `collect-poses --shard I/N`: this shard's blocks of attempts, into its own file at `out`
/// (resumed when it is this shard's).
#[allow(clippy::too_many_arguments)]
fn collect_shard(
    count: usize,
    out: &Path,
    config: &Path,
    cfg: &RecoveryTrainConfig,
    world: &SimWorld,
    seed: u64,
    threads: usize,
    robot: &RobotConfig,
    source: &PoseSource<'_>,
    s: Shard,
) -> Result<()> {
    let (settings, inputs) = run_record(count, config, cfg, seed, robot, source)?;
    let run = ShardHeader {
        kind: POSE_SHARD_KIND.into(),
        shard: s,
        settings,
        inputs,
    };
    let dataset = if out.exists() {
        let d = PoseDataset::load(out, world)
            .with_context(|| format!("resuming from {}", out.display()))?;
        match &d.header.shard {
            Some(i) if i.run == run => {
                tracing::info!(
                    "resuming shard {s}: {} poses from {} blocks already in {}",
                    d.poses.len(),
                    i.blocks,
                    out.display()
                );
                d
            }
            Some(i) => {
                let what = first_difference(
                    &serde_json::to_value(&i.run)?,
                    &serde_json::to_value(&run)?,
                    "run",
                )
                .map(|(k, a, b)| format!("{k} is {a} there, {b} here"))
                .unwrap_or_default();
                anyhow::bail!(
                    "{} is a shard of another run ({what}): pick another --out",
                    out.display()
                )
            }
            None => anyhow::bail!(
                "{} is an unsharded pose file: pick another --out for shard {s}",
                out.display()
            ),
        }
    } else {
        let mut header = PoseDataset::new_header(world, seed)?;
        header.source = match source {
            PoseSource::Drops => "drops",
            PoseSource::PushFalls { .. } => "push-falls",
        }
        .into();
        header.shard = Some(PoseShardInfo {
            run,
            target: count,
            block: shard_block(count),
            blocks: 0,
            pose_attempts: Vec::new(),
        });
        PoseDataset {
            header,
            poses: Vec::new(),
        }
    };
    let sampling = Sampling::new(world, cfg, seed, robot, source)?;
    let pb = crate::progress_bar(
        count.div_ceil(s.count) as u64,
        &format!("collect-poses {s}"),
    );
    pb.set_position(dataset.poses.len() as u64);
    let t0 = std::time::Instant::now();
    let progress = |n: usize| pb.set_position(n as u64);
    let d =
        PoseDataset::collect_shard(world, dataset, out, threads, &progress, &|| sampling.make())?;
    pb.finish_and_clear();
    println!(
        "shard {s}: {} poses from {} attempts in {} ({:.1} s); `quadwheel merge` its run's shard files --out F",
        d.poses.len(),
        d.header.attempts,
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The merge's top-up: runs `attempts` of the sharded collection whose settings and input hashes
/// are `run`'s, as its shards would have (the config and locomotion policy must be unchanged).
pub fn rerun_attempts(
    run: &ShardHeader,
    attempts: &[u64],
    threads: usize,
) -> Result<Vec<Option<Pose>>> {
    let st = &run.settings;
    let text = |k: &str| st[k].as_str().map(str::to_string);
    let config = PathBuf::from(text("config").context("the shard's settings have no config")?);
    let cfg = load_train_config(&config)?;
    anyhow::ensure!(
        st["config_toml"].as_str() == Some(toml::to_string(&cfg)?.as_str()),
        "{} has changed since the shards ran: the merge cannot run the attempts they left",
        config.display()
    );
    let robot = RobotConfig::from_toml_str(
        &text("robot_toml").context("the shard's settings have no robot")?,
        "the shards' robot",
    )?;
    let seed = st["seed"]
        .as_u64()
        .context("the shard's settings have no seed")?;
    let loco = text("locomotion_policy").map(PathBuf::from);
    let source = match (text("source").as_deref(), &loco) {
        (Some("drops"), _) => PoseSource::Drops,
        (Some("push-falls"), Some(p)) => {
            anyhow::ensure!(
                run.inputs["locomotion_policy_fnv1a"].as_str() == Some(file_hash(p)?.as_str()),
                "{} has changed since the shards ran: the merge cannot run the attempts they left",
                p.display()
            );
            PoseSource::PushFalls {
                locomotion_policy: p,
                lateral_push: st["lateral_push"].as_f64(),
            }
        }
        (s, _) => anyhow::bail!("the shards' source {s:?} is not drops or push-falls"),
    };
    let world = cfg.world(robot.clone())?;
    let sampling = Sampling::new(&world, &cfg, seed, &robot, &source)?;
    Ok(PoseDataset::run_attempts(
        &world,
        attempts,
        threads,
        &|| sampling.make(),
    )?)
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
