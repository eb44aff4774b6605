//! `quadwheel eval nav-suite`: `eval nav` over many worlds, generated or read from a folder.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use quadwheel_robot::worldgen::{generate, GenConfig, WorldKind};
use quadwheel_robot::{RobotConfig, World};

use crate::evalshard::{self, ShardFile};
use crate::nav::{make_tracker, StackArgs};
use quadwheel_eval::nav::NavEval;
use quadwheel_eval::nav_records::{localization_name, summarise_nav, NavTrialRecord};
use quadwheel_tasks::shard::Shard;

#[derive(clap::Args)]
pub struct SuiteArgs {
    /// A folder of world files (`*.toml`, in name order).
    #[arg(long, conflicts_with = "generate")]
    pub worlds: Option<PathBuf>,
    /// Generate this many worlds instead (`quadwheel world generate`), seeds `--world-seed` on.
    #[arg(long, value_parser = crate::positive::<usize>)]
    pub generate: Option<usize>,
    /// Kind of the generated worlds: office, corridor, warehouse, clutter or mixed.
    #[arg(long, default_value = "mixed")]
    pub kind: String,
    /// First seed of the generated worlds (world i has seed world_seed + i).
    #[arg(long, default_value_t = 1000)]
    pub world_seed: u64,
    /// Trials per world.
    #[arg(long, default_value_t = 5, value_parser = crate::positive::<usize>)]
    pub trials_per_world: usize,
    /// Push the robot over once mid-route in every trial.
    #[arg(long)]
    pub push: bool,
    /// Where prior maps are cached (one per world, keyed by the world's content).
    #[arg(long, default_value = "out/maps/suite")]
    pub map_dir: PathBuf,
    /// Write each generated world here too (to rerun one with `eval nav --world`).
    #[arg(long)]
    pub save_worlds: Option<PathBuf>,
    #[command(flatten)]
    pub stack: StackArgs,
    #[arg(long)]
    pub json: bool,
    /// Worlds evaluated at once (0: one per core). Each world's figures are the same for any
    /// count.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Seed of the trials (start offsets, noise, pushes).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run shard I of N (0 <= I < N, e.g. 3/8) of the trials: the worlds' trials in order (world
    /// 0's, then world 1's, ...) go in N contiguous blocks, block I to shard I (so a shard surveys
    /// only the worlds it drives in), each trial with the seed an unsharded run gives it. With
    /// --json it prints its per-trial records, the run's settings and input hashes, for
    /// `quadwheel merge` to print the unsharded run's table and JSON from.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
}

/// A trial of a sharded suite: its world (index in the suite) and its record.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct SuiteTrial {
    /// Index among the suite's trials: world * trials_per_world + trial.
    pub unit: usize,
    /// The world's index in the suite.
    pub world: usize,
    #[serde(flatten)]
    pub record: NavTrialRecord,
}

/// A world of the suite as its shard files name it.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct SuiteWorldInfo {
    pub name: String,
    pub kind: String,
    pub friction: f64,
}

/// A world of the suite: its name, kind and content.
struct SuiteEntry {
    world: World,
    kind: String,
}

fn load_folder(dir: &Path) -> Result<Vec<SuiteEntry>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading world folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "world folder {} holds no *.toml world file",
        dir.display()
    );
    files
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading world file {}", p.display()))?;
            let world = World::from_toml_str(&text, &p.display().to_string())?;
            // A generated world's header names its kind.
            let kind = text
                .lines()
                .take_while(|l| l.starts_with('#'))
                .find_map(|l| {
                    l.split_whitespace()
                        .skip_while(|w| *w != "kind")
                        .nth(1)
                        .map(|k| k.trim_matches(|c: char| !c.is_alphanumeric()).to_string())
                })
                .unwrap_or_else(|| "file".into());
            Ok(SuiteEntry { world, kind })
        })
        .collect()
}

fn generated(a: &SuiteArgs, n: usize) -> Result<Vec<SuiteEntry>> {
    let kind: WorldKind = a.kind.parse().map_err(|e| anyhow::anyhow!("--kind: {e}"))?;
    let cfg = GenConfig::default();
    if let Some(dir) = &a.save_worlds {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    (0..n)
        .map(|i| {
            let seed = a.world_seed + i as u64;
            let g = generate(kind, seed, &cfg)?;
            if let Some(dir) = &a.save_worlds {
                let p = dir.join(format!("{}.toml", g.world.name));
                quadwheel_tasks::write_atomic(&p, g.to_toml_string().as_bytes())
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            Ok(SuiteEntry {
                kind: g.kind.to_string(),
                world: g.world,
            })
        })
        .collect()
}

/// A stable 64-bit FNV-1a hash of a world's content and the survey that maps it: its prior
/// map's cache key.
fn world_key(w: &World) -> String {
    let survey = quadwheel_eval::mapbuild::MapBuildConfig::default();
    let text = format!(
        "{}\n{}\n{}",
        quadwheel_robot::worldgen::to_toml(w),
        serde_json::to_string(&survey).unwrap_or_default(),
        quadwheel_eval::mapbuild::SURVEY_VERSION
    );
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

pub fn run(a: SuiteArgs, robot: &RobotConfig) -> Result<()> {
    anyhow::ensure!(
        a.trials_per_world > 0,
        "--trials-per-world must be at least 1"
    );
    let entries = match (&a.worlds, a.generate) {
        (Some(dir), _) => load_folder(dir)?,
        (None, Some(0)) => anyhow::bail!("--generate must be at least 1"),
        (None, Some(n)) => generated(&a, n)?,
        (None, None) => anyhow::bail!("give --worlds DIR or --generate N"),
    };
    let cfg = a.stack.nav_config(robot)?;
    // Fail early on a bad policy file, before any world is surveyed.
    a.stack.recovery_controller(a.push, robot)?;
    make_tracker(&a.stack, robot, Some(a.seed))?;
    let tpw = a.trials_per_world;
    let units = entries.len() * tpw;
    let block = a.shard.unwrap_or(Shard::ALL).block(units);
    let pb = crate::progress_bar(block.len() as u64, "eval nav-suite");
    let jobs = if a.jobs == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        a.jobs
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the suite's worker threads")?;
    // One world per task: its own prior map, tracker, recovery policy and trials, so a world's
    // results do not depend on the thread count. A world none of whose trials is this shard's is
    // not surveyed.
    let run_world =
        |(wi, e): (usize, &SuiteEntry)| -> Result<Option<(NavEval, Vec<NavTrialRecord>)>> {
            // This shard's block within the world's trials [lo, hi).
            let (lo, hi) = (wi * tpw, (wi + 1) * tpw);
            let trials = block.start.clamp(lo, hi) - lo..block.end.clamp(lo, hi) - lo;
            if trials.is_empty() {
                return Ok(None);
            }
            let key = world_key(&e.world);
            let map_path = a.map_dir.join(format!("{}-{key}.qwmap", e.world.name));
            let map = crate::nav::prior_map(&e.world, &map_path)?;
            let tracker = make_tracker(&a.stack, robot, Some(a.seed))?;
            let rc = a.stack.recovery_controller(false, robot)?;
            let bar = pb.clone();
            let name = e.world.name.clone();
            let mut wcfg = cfg.clone();
            wcfg.progress = quadwheel_eval::nav::ProgressHook(Some(std::sync::Arc::new(
                move |p: &quadwheel_eval::nav::NavProgress| {
                    bar.set_message(format!(
                        "{name}: {:?} {:.1} m to goal, sim {:.0} s",
                        p.mode, p.distance_to_goal_m, p.time_s
                    ));
                },
            )));
            let recovery = rc.as_ref();
            let n = trials.len();
            let ev = quadwheel_eval::nav::eval_nav_trials(
                &e.world, &map, &tracker, recovery, &wcfg, trials, a.push, a.seed,
            )
            .with_context(|| format!("world {}", e.world.name))?;
            tracing::info!(
                world = %e.world.name,
                kind = %e.kind,
                success_rate = ev.success_rate,
                failures = ?ev.failures,
                "nav-suite world"
            );
            pb.inc(n as u64);
            let records = ev.per_trial.iter().map(NavTrialRecord::of).collect();
            Ok(Some((ev, records)))
        };
    let evals: Vec<Option<(NavEval, Vec<NavTrialRecord>)>> = pool.install(|| {
        use rayon::prelude::*;
        entries
            .par_iter()
            .enumerate()
            .map(run_world)
            .collect::<Result<_>>()
    })?;
    pb.finish_and_clear();
    let localization = localization_name(cfg.odometry.enabled);
    let infos: Vec<SuiteWorldInfo> = entries
        .iter()
        .map(|e| SuiteWorldInfo {
            name: e.world.name.clone(),
            kind: e.kind.clone(),
            friction: e.world.ground.friction,
        })
        .collect();
    if let Some(s) = a.shard {
        let records: Vec<SuiteTrial> = evals
            .into_iter()
            .enumerate()
            .filter_map(|(wi, ev)| ev.map(|(_, r)| (wi, r)))
            .flat_map(|(wi, rs)| {
                rs.into_iter().map(move |r| SuiteTrial {
                    unit: wi * tpw + r.trial,
                    world: wi,
                    record: r,
                })
            })
            .collect();
        let file = ShardFile {
            kind: evalshard::NAV_SUITE.into(),
            shard: s,
            settings: serde_json::json!({
                "worlds": a.worlds.as_ref().map(|p| p.display().to_string()),
                "generate": a.generate,
                "kind": a.kind,
                "world_seed": a.world_seed,
                "suite": infos,
                "trials_per_world": tpw,
                "units": units,
                "push": a.push,
                "seed": a.seed,
                "stack": a.stack,
                "localization": localization,
                "robot_toml": toml::to_string(robot)?,
            }),
            inputs: {
                let mut v = a.stack.input_hashes()?;
                if let Some(m) = v.as_object_mut() {
                    let worlds: Vec<String> = entries
                        .iter()
                        .map(|e| crate::nav::world_hash(&e.world))
                        .collect();
                    m.insert("worlds_fnv1a".into(), serde_json::json!(worlds));
                }
                v
            },
            records,
        };
        evalshard::print_shard(&file, a.json)?;
        if a.json {
            return Ok(());
        }
        return report(
            &suite_of(&infos, &file.records, a.push, localization),
            false,
        );
    }
    let rows = entries
        .iter()
        .zip(&evals)
        .filter_map(|(e, ev)| ev.as_ref().map(|ev| (e, ev)))
        .map(|(e, (ev, records))| {
            (
                quadwheel_eval::suite::suite_world(
                    &e.world.name,
                    &e.kind,
                    e.world.ground.friction,
                    ev,
                    records,
                ),
                records.as_slice(),
            )
        })
        .collect();
    let s = quadwheel_eval::suite::summarise(rows, a.push, localization);
    report(&s, a.json)
}

/// The suite of the trials `records` (in unit order; worlds without a trial left out).
pub fn suite_of(
    infos: &[SuiteWorldInfo],
    records: &[SuiteTrial],
    push: bool,
    localization: &str,
) -> quadwheel_eval::suite::NavSuite {
    let per_world: Vec<Vec<NavTrialRecord>> = (0..infos.len())
        .map(|wi| {
            records
                .iter()
                .filter(|r| r.world == wi)
                .map(|r| r.record.clone())
                .collect()
        })
        .collect();
    let rows = infos
        .iter()
        .zip(&per_world)
        .filter(|(_, rs)| !rs.is_empty())
        .map(|(w, rs)| {
            let ev = summarise_nav(rs, push, localization);
            (
                quadwheel_eval::suite::suite_world(&w.name, &w.kind, w.friction, &ev, rs),
                rs.as_slice(),
            )
        })
        .collect();
    quadwheel_eval::suite::summarise(rows, push, localization)
}

/// `eval nav-suite`'s report (and `quadwheel merge`'s of a sharded run's): the table, or with
/// `json` one JSON object.
pub fn report(s: &quadwheel_eval::suite::NavSuite, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(s)?);
    } else {
        print!("{}", quadwheel_eval::suite::table(s));
    }
    Ok(())
}
