//! `quadwheel map build`, `eval localization`, `eval nav`: the navigation side on the simulated robot.

use anyhow::{Context, Result};
use quadwheel_eval::mapbuild::{build_prior_map, MapBuildConfig};
use quadwheel_eval::nav_records::{localization_name, NavTrialRecord};
use quadwheel_map::VoxelMap;
use quadwheel_policy::{TrackerKind, WheelTracker};
use quadwheel_robot::{RobotConfig, World};
use quadwheel_tasks::shard::Shard;
use std::path::{Path, PathBuf};

use crate::evalshard::{self, ShardFile};

#[derive(clap::Args)]
pub struct MapBuildArgs {
    /// World file (default: the paper's scenario, worlds/indoor_ab.toml).
    #[arg(long)]
    pub world: Option<PathBuf>,
    #[arg(long, default_value = "out/maps/indoor_ab.qwmap")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(clap::Args)]
pub struct NavArgs {
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Prior map (built from the world and saved here if absent).
    #[arg(long)]
    pub map: Option<PathBuf>,
    #[arg(long, default_value_t = 10, value_parser = crate::positive::<usize>)]
    pub trials: usize,
    /// Push the robot over once mid-route (eval nav).
    #[arg(long)]
    pub push: bool,
    #[command(flatten)]
    pub stack: StackArgs,
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run shard I of N (0 <= I < N, e.g. 3/8) of the trials: shard I runs trials
    /// [I * trials / N, (I + 1) * trials / N), each with the seed an unsharded run gives it. With
    /// --json it prints its per-trial records, the run's settings and input hashes, for
    /// `quadwheel merge` to print the unsharded run's table and JSON from.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
}

/// What `eval nav`, `eval localization` and `demo` share: the policies and the navigation settings.
#[derive(clap::Args, Clone, Debug, serde::Serialize)]
pub struct StackArgs {
    /// What tracks the velocity commands: `policy` (the learned locomotion policy) or `wheels`
    /// (legs locked, skid-steer wheels: a baseline that needs no trained policy).
    #[arg(long, default_value = "policy")]
    pub tracker: String,
    #[arg(long, default_value = "policies/locomotion.safetensors")]
    pub locomotion_policy: PathBuf,
    /// Recovery policy used after a fall: the shipped one, iteration 8950 (`eval nav --trials 100
    /// --push --seed 1`: 100 of 100 reach B); `policies/recovery-nav.safetensors` is iteration 1225
    /// of the first run.
    #[arg(long, default_value = "policies/recovery.safetensors")]
    pub recovery_policy: PathBuf,
    /// The recovery task config whose observation scales the policy takes and whose success test
    /// ends RECOVER (epsilon; `configs/recovery-settled.toml` adds the settled run's speed gate).
    #[arg(long, default_value = "configs/recovery.toml")]
    pub recovery_config: PathBuf,
    /// MPPI settings to change (TOML, the fields of `MppiConfig`, e.g. `vx_std = 0.15` or
    /// `[path_follow]` tables); the fields not named keep the eval's values.
    #[arg(long)]
    pub mppi_config: Option<PathBuf>,
    /// Supervisor settings to change (TOML, the fields of `SupervisorConfig`, e.g.
    /// `recover_settle_s = 0.3`); the fields not named keep the eval's values.
    #[arg(long)]
    pub supervisor_config: Option<PathBuf>,
    /// Localizer settings to change (TOML, the fields of `LocalizerConfig`, e.g.
    /// `[relocalization]` with `uniqueness_shift = 0.0`, or `[registration]` with
    /// `degenerate_condition = 500.0`); the fields not named keep the eval's values (`eval
    /// localization` has its own: degeneracy-aware registration).
    #[arg(long)]
    pub localizer_config: Option<PathBuf>,
    /// The pose source: `depth-imu-odometry` (depth + IMU + leg-wheel odometry, the default) or
    /// `depth-imu` (the paper's depth + IMU).
    #[arg(long, default_value = "depth-imu-odometry")]
    pub localization: String,
    /// Leg-wheel odometry settings to change (TOML, the fields of `WheelOdometryConfig`:
    /// `enabled`, `std_floor`, `spread_gain`, `joint_vel_noise`, `rolling_radius_scale`), laid
    /// over what `--localization` chose. `eval localization` replays the fused mode a second time
    /// with it (the `*_odometry` keys; `enabled = false` leaves them out).
    #[arg(long)]
    pub odometry_config: Option<PathBuf>,
}

impl StackArgs {
    /// The navigation eval's settings with the `--mppi-config`, `--supervisor-config` and
    /// `--localizer-config` overlays.
    pub fn nav_config(&self, robot: &RobotConfig) -> Result<quadwheel_eval::nav::NavEvalConfig> {
        let mut cfg = quadwheel_eval::nav::NavEvalConfig {
            robot: robot.clone(),
            ..Default::default()
        };
        if let Some(p) = &self.mppi_config {
            cfg.mppi = mppi_with_overrides(&cfg.mppi, p)?;
        }
        if let Some(p) = &self.supervisor_config {
            cfg.supervisor = with_overrides(&cfg.supervisor, p, "supervisor config")?;
        }
        cfg.supervisor
            .validate()
            .map_err(|e| match &self.supervisor_config {
                Some(p) => anyhow::anyhow!("supervisor config {}: {e}", p.display()),
                None => anyhow::anyhow!("supervisor config: {e}"),
            })?;
        cfg.localizer = self.localizer_config(&cfg.localizer)?;
        cfg.odometry.enabled = match self.localization.as_str() {
            "depth-imu-odometry" => true,
            "depth-imu" => false,
            other => anyhow::bail!(
                "--localization `{other}` is not one of depth-imu-odometry, depth-imu"
            ),
        };
        cfg.odometry = self.odometry_config(&cfg.odometry)?;
        Ok(cfg)
    }

    /// `base` with the `--odometry-config` overlay (`base` itself without one).
    pub fn odometry_config(
        &self,
        base: &quadwheel_eval::localization::WheelOdometryConfig,
    ) -> Result<quadwheel_eval::localization::WheelOdometryConfig> {
        let Some(p) = &self.odometry_config else {
            return Ok(*base);
        };
        let cfg: quadwheel_eval::localization::WheelOdometryConfig =
            with_overrides(base, p, "odometry config")?;
        cfg.validate()
            .with_context(|| format!("odometry config {}", p.display()))?;
        Ok(cfg)
    }

    /// `base` with the `--localizer-config` overlay, validated (`base` itself without one).
    pub fn localizer_config(
        &self,
        base: &quadwheel_loc::LocalizerConfig,
    ) -> Result<quadwheel_loc::LocalizerConfig> {
        let Some(p) = &self.localizer_config else {
            return Ok(*base);
        };
        let cfg: quadwheel_loc::LocalizerConfig = with_overrides(base, p, "localizer config")?;
        cfg.validate()
            .with_context(|| format!("localizer config {}", p.display()))?;
        Ok(cfg)
    }

    /// The recovery policy RECOVER runs, or `None` (with a warning when falls are expected) when
    /// its file is absent: a fall then ends the trial.
    pub fn recovery_controller(
        &self,
        falls_expected: bool,
        robot: &RobotConfig,
    ) -> Result<Option<quadwheel_eval::nav::NavRecovery>> {
        if !self.recovery_policy.exists() {
            if falls_expected {
                tracing::warn!(
                    "no recovery policy at {}: a fall ends the trial",
                    self.recovery_policy.display()
                );
            }
            return Ok(None);
        }
        let task = crate::poses::load_train_config(&self.recovery_config)?.task;
        let rc =
            quadwheel_eval::nav_policy::load_recovery(&self.recovery_policy, &task, robot, None)
                .with_context(|| {
                    format!("loading recovery policy {}", self.recovery_policy.display())
                })?;
        crate::warn_if_other_robot(rc.task_meta(), robot, &self.recovery_policy);
        Ok(Some(quadwheel_eval::nav::NavRecovery::Learned(Box::new(
            rc,
        ))))
    }
}

impl StackArgs {
    /// FNV-1a hashes of the files the stack reads: the policies, the recovery and locomotion
    /// configs and the overlays given (`null` for an absent one).
    pub fn input_hashes(&self) -> Result<serde_json::Value> {
        let policy_tracker = self.tracker == "policy";
        evalshard::hashes(&[
            (
                "locomotion_policy",
                policy_tracker.then_some(self.locomotion_policy.as_path()),
            ),
            (
                "locomotion_config",
                policy_tracker.then_some(Path::new("configs/locomotion.toml")),
            ),
            ("recovery_policy", Some(&self.recovery_policy)),
            ("recovery_config", Some(&self.recovery_config)),
            ("mppi_config", self.mppi_config.as_deref()),
            ("supervisor_config", self.supervisor_config.as_deref()),
            ("localizer_config", self.localizer_config.as_deref()),
            ("odometry_config", self.odometry_config.as_deref()),
        ])
    }
}

/// FNV-1a 64 of a world's content (as `world generate` writes it).
pub fn world_hash(w: &World) -> String {
    quadwheel_tasks::shard::fnv1a_hex(quadwheel_robot::worldgen::to_toml(w).as_bytes())
}

/// The settings of an `eval nav` / `eval localization` run that change its numbers (the paths as
/// given, the arguments, the robot), and the hashes of its inputs (world, map, the stack's files).
fn nav_run(
    a: &NavArgs,
    world: &World,
    map: &Path,
    robot: &RobotConfig,
    extra: serde_json::Value,
) -> Result<(serde_json::Value, serde_json::Value)> {
    let mut settings = serde_json::json!({
        "world": a.world.as_ref().map(|p| p.display().to_string()),
        "world_name": world.name,
        "map": map.display().to_string(),
        "trials": a.trials,
        "units": a.trials,
        "push": a.push,
        "seed": a.seed,
        "stack": a.stack,
        "robot_toml": toml::to_string(robot)?,
    });
    if let (Some(m), serde_json::Value::Object(x)) = (settings.as_object_mut(), extra) {
        m.extend(x);
    }
    let mut inputs = a.stack.input_hashes()?;
    if let Some(m) = inputs.as_object_mut() {
        m.insert("world_fnv1a".into(), world_hash(world).into());
        m.insert(
            "map_fnv1a".into(),
            quadwheel_tasks::shard::file_hash(map)
                .with_context(|| format!("hashing prior map {}", map.display()))?
                .into(),
        );
    }
    Ok((settings, inputs))
}

/// `cfg` with the settings of the TOML file at `path` laid over it (unknown fields refused);
/// `what` names the file in errors.
fn with_overrides<T>(cfg: &T, path: &Path, what: &str) -> Result<T>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {what} {}", path.display()))?;
    let over: toml::Value =
        toml::from_str(&text).with_context(|| format!("parsing {what} {}", path.display()))?;
    quadwheel_robot::config_check::check_finite(&over)
        .map_err(|e| anyhow::anyhow!("{what} {}: {e}", path.display()))?;
    let mut base = toml::Value::try_from(cfg)?;
    match (&mut base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => quadwheel_robot::fsutil::overlay(b, o),
        (slot, v) => *slot = v,
    }
    base.try_into()
        .with_context(|| format!("{what} {}", path.display()))
}

/// `cfg` with the MPPI settings of the TOML file at `path` laid over it, validated.
pub fn mppi_with_overrides(
    cfg: &quadwheel_nav::mppi::MppiConfig,
    path: &Path,
) -> Result<quadwheel_nav::mppi::MppiConfig> {
    let out = with_overrides(cfg, path, "MPPI config")?;
    out.validate()
        .map_err(|e| anyhow::anyhow!("MPPI config {}: {e}", path.display()))?;
    Ok(out)
}

pub fn load_world(path: Option<&Path>) -> Result<World> {
    match path {
        Some(p) => Ok(World::from_file(p)?),
        None => Ok(World::default_world()),
    }
}

/// Loads the prior map for `world` from `path`, or builds it (and saves it there) when absent.
pub fn prior_map(world: &World, path: &Path) -> Result<VoxelMap> {
    let cfg = MapBuildConfig::default();
    if path.exists() {
        let (map, name) = VoxelMap::load(path, cfg.map)
            .with_context(|| format!("loading prior map {}", path.display()))?;
        if name != world.name {
            anyhow::bail!("prior map {} was built for world `{name}`, not `{}`: rebuild it with `quadwheel map build`", path.display(), world.name);
        }
        let mut map = map;
        map.update_esdf();
        return Ok(map);
    }
    tracing::info!(
        "no prior map at {}: surveying world `{}`",
        path.display(),
        world.name
    );
    let (map, report) = build_prior_map(world, &cfg)?;
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    map.save(path, &world.name)?;
    tracing::info!(
        "prior map: {} frames, {} blocks in {:.1} s -> {}",
        report.frames,
        report.blocks,
        report.seconds,
        path.display()
    );
    Ok(map)
}

fn default_map_path(world: &World) -> PathBuf {
    PathBuf::from(format!("out/maps/{}.qwmap", world.name))
}

pub fn map_build(a: MapBuildArgs) -> Result<()> {
    let world = load_world(a.world.as_deref())?;
    let (map, report) = build_prior_map(&world, &MapBuildConfig::default())?;
    if let Some(d) = a.out.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let outputs = map.write_outputs(&a.out, &world.name)?;
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "report": report, "outputs": outputs, "map": a.out.display().to_string() })
        );
    } else {
        println!(
            "surveyed `{}`: {} frames, {} blocks, {:.1} s",
            world.name, report.frames, report.blocks, report.seconds
        );
        println!(
            "map: {} (+ slice/costmap PNGs and a PLY surface beside it)",
            a.out.display()
        );
    }
    Ok(())
}

/// The velocity tracker the arguments ask for, adding the task's observation noise from
/// `obs_noise_seed` (the navigation evals restart the stream per trial).
pub fn make_tracker(
    a: &StackArgs,
    robot: &RobotConfig,
    obs_noise_seed: Option<u64>,
) -> Result<TrackerKind> {
    match a.tracker.as_str() {
        "wheels" => Ok(TrackerKind::Wheels(WheelTracker::new(robot))),
        "policy" => {
            let cfg = crate::locomotion::load_config(Path::new("configs/locomotion.toml"))?;
            let t = quadwheel_eval::nav_policy::load_tracker(
                &a.locomotion_policy,
                &cfg.task,
                robot,
                obs_noise_seed,
            )
            .with_context(|| {
                format!(
                    "loading locomotion policy {} (or pass --tracker wheels)",
                    a.locomotion_policy.display()
                )
            })?;
            crate::warn_if_other_robot(t.task_meta(), robot, &a.locomotion_policy);
            Ok(TrackerKind::Legged(Box::new(t)))
        }
        other => anyhow::bail!("--tracker `{other}` is not one of policy, wheels"),
    }
}

pub fn eval_localization(a: NavArgs, robot: &RobotConfig) -> Result<()> {
    let world = load_world(a.world.as_deref())?;
    let map_path = a.map.clone().unwrap_or_else(|| default_map_path(&world));
    let map = prior_map(&world, &map_path)?;
    let mut tracker = make_tracker(&a.stack, robot, Some(a.seed))?;
    let mut cfg = quadwheel_eval::localization::LocalizationEvalConfig {
        robot: robot.clone(),
        ..Default::default()
    };
    cfg.localizer = a.stack.localizer_config(&cfg.localizer)?;
    cfg.odometry = a.stack.odometry_config(&cfg.odometry)?;
    if a.stack.mppi_config.is_some() || a.stack.supervisor_config.is_some() {
        // Its routes are driven by pure pursuit on the global path (steered from ground truth).
        tracing::warn!(
            "eval localization has no MPPI controller or supervisor: --mppi-config and \
             --supervisor-config are ignored"
        );
    }
    let shard = a.shard.unwrap_or(Shard::ALL);
    let records = shard
        .block(a.trials)
        .map(|t| {
            quadwheel_eval::localization::localization_trial(
                &world,
                &map,
                &mut tracker,
                &cfg,
                t,
                a.seed,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let e = quadwheel_eval::localization::summarise_localization(&cfg, &records);
    if let Some(s) = a.shard {
        let (settings, inputs) = nav_run(&a, &world, &map_path, robot, serde_json::json!({}))?;
        let file = ShardFile {
            kind: evalshard::LOCALIZATION.into(),
            shard: s,
            settings,
            inputs,
            records,
        };
        evalshard::print_shard(&file, a.json)?;
        if a.json {
            return Ok(());
        }
    }
    report_localization(&e, a.json)
}

/// `eval localization`'s report (and `quadwheel merge`'s of a sharded run's): one line, or with
/// `json` one JSON object.
pub fn report_localization(
    e: &quadwheel_eval::localization::LocalizationEval,
    json: bool,
) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(e)?);
    } else {
        println!(
            "trials {}: RMSE vision-only {:.3} m, fused (IMU) {:.3} m, improvement {:.0}%",
            e.trials,
            e.rmse_vision_m,
            e.rmse_fused_m,
            100.0 * e.improvement
        );
    }
    Ok(())
}

pub fn eval_nav(a: NavArgs, robot: &RobotConfig) -> Result<()> {
    let world = load_world(a.world.as_deref())?;
    let map_path = a.map.clone().unwrap_or_else(|| default_map_path(&world));
    let map = prior_map(&world, &map_path)?;
    let tracker = make_tracker(&a.stack, robot, Some(a.seed))?;
    let mut cfg = a.stack.nav_config(robot)?;
    let trials = a.shard.unwrap_or(Shard::ALL).block(a.trials);
    let first = trials.start;
    let pb = crate::progress_bar(trials.len() as u64, "eval nav");
    let bar = pb.clone();
    cfg.progress = quadwheel_eval::nav::ProgressHook(Some(std::sync::Arc::new(
        move |p: &quadwheel_eval::nav::NavProgress| {
            bar.set_position(p.trial.saturating_sub(first) as u64);
            bar.set_message(format!(
                "{:?} {:.1} m to goal, sim {:.0} s",
                p.mode, p.distance_to_goal_m, p.time_s
            ));
        },
    )));
    let rc = a.stack.recovery_controller(a.push, robot)?;
    let recovery = rc.as_ref();
    let e = quadwheel_eval::nav::eval_nav_trials(
        &world, &map, &tracker, recovery, &cfg, trials, a.push, a.seed,
    )?;
    pb.finish_and_clear();
    let records: Vec<NavTrialRecord> = e.per_trial.iter().map(NavTrialRecord::of).collect();
    if let Some(s) = a.shard {
        let localization = localization_name(cfg.odometry.enabled);
        let (settings, inputs) = nav_run(
            &a,
            &world,
            &map_path,
            robot,
            serde_json::json!({ "localization": localization }),
        )?;
        let file = ShardFile {
            kind: evalshard::NAV.into(),
            shard: s,
            settings,
            inputs,
            records,
        };
        evalshard::print_shard(&file, a.json)?;
        if a.json {
            return Ok(());
        }
        return report_nav(&e, &file.records, false);
    }
    report_nav(&e, &records, a.json)
}

/// `eval nav`'s report of its trials (and `quadwheel merge`'s of a sharded run's): the per-trial
/// table and the totals, or with `json` one JSON object.
pub fn report_nav(
    e: &quadwheel_eval::nav::NavEval,
    records: &[NavTrialRecord],
    json: bool,
) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(e)?);
    } else {
        println!(
            "{:>5} {:>8} {:>18} {:>8} {:>12} {:>12} {:>8}",
            "trial", "success", "failure", "time (s)", "to goal (m)", "loc rmse (m)", "pushed"
        );
        for r in records {
            println!(
                "{:>5} {:>8} {:>18} {:>8.1} {:>12.2} {:>12.3} {:>8}",
                r.trial,
                r.success,
                r.failure.map(|f| format!("{f:?}")).unwrap_or_default(),
                r.time_s,
                r.final_distance_m,
                r.loc_rmse_m,
                r.pushed_at_s
                    .map(|t| format!("{t:.1} s"))
                    .unwrap_or_default()
            );
        }
        println!(
            "trials {}: success {:.0}%, mean time {:.1} s",
            e.trials,
            100.0 * e.success_rate,
            e.mean_time_s
        );
        println!("failures: {}", serde_json::to_string(&e.failures)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("qw-mppi-{}-{name}.toml", std::process::id()));
        std::fs::write(&p, text).expect("temp file");
        p
    }

    #[test]
    fn mppi_overrides_change_only_the_named_fields_and_refuse_unknown_ones() {
        let base = quadwheel_eval::nav::NavEvalConfig::default().mppi;
        let p = write(
            "ok",
            "vx_std = 0.15\n[path_follow]\noffset_from_furthest = 9\n",
        );
        let cfg = mppi_with_overrides(&base, &p).expect("valid overrides");
        assert_eq!(cfg.vx_std, 0.15);
        assert_eq!(cfg.path_follow.offset_from_furthest, 9);
        // untouched fields keep the eval's values, not MppiConfig::default()'s
        assert_eq!(cfg.path_follow.cost_weight, base.path_follow.cost_weight);
        assert_eq!(cfg.critics, base.critics);
        assert_eq!(cfg.batch_size, base.batch_size);
        let bad = write("bad", "vx_sdt = 0.1\n");
        let e = mppi_with_overrides(&base, &bad).expect_err("unknown field");
        assert!(format!("{e:#}").contains("vx_sdt"), "{e:#}");
        let invalid = write("invalid", "batch_size = 0\n");
        assert!(mppi_with_overrides(&base, &invalid).is_err());
        for p in [p, bad, invalid] {
            let _ = std::fs::remove_file(p);
        }
    }

    #[test]
    fn supervisor_overrides_change_only_the_named_fields_and_refuse_unknown_ones() {
        let base = quadwheel_eval::nav::NavEvalConfig::default().supervisor;
        let p = write("sup-ok", "recover_settle_s = 0.3\n");
        let cfg = with_overrides(&base, &p, "supervisor config").expect("valid overrides");
        assert_eq!(cfg.recover_settle_s, 0.3);
        assert_eq!(cfg.recover_timeout_s, base.recover_timeout_s);
        let bad = write("sup-bad", "recover_setle_s = 0.3\n");
        let e = with_overrides(&base, &bad, "supervisor config").expect_err("unknown field");
        assert!(format!("{e:#}").contains("recover_setle_s"), "{e:#}");
        for p in [p, bad] {
            let _ = std::fs::remove_file(p);
        }
    }

    #[test]
    fn localizer_overrides_change_only_the_named_fields_and_refuse_unknown_ones() {
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            stack: StackArgs,
        }
        let args = |path: &Path| StackArgs {
            localizer_config: Some(path.to_path_buf()),
            ..<Cli as clap::Parser>::parse_from(["stack"]).stack
        };
        let base = quadwheel_eval::nav::NavEvalConfig::default().localizer;
        let p = write(
            "loc-ok",
            "[relocalization]\nuniqueness_shift = 0.0\n[registration]\ndegenerate_condition = 500.0\n",
        );
        let cfg = args(&p)
            .nav_config(&RobotConfig::default())
            .expect("valid overrides")
            .localizer;
        assert_eq!(cfg.relocalization.uniqueness_shift, 0.0);
        assert_eq!(cfg.registration.degenerate_condition, 500.0);
        // untouched fields keep the eval's values (its 1e4 tracking condition bound, not 2e3)
        assert_eq!(
            cfg.registration.max_condition,
            base.registration.max_condition
        );
        assert_eq!(
            cfg.relocalization.max_condition,
            base.relocalization.max_condition
        );
        let bad = write("loc-bad", "[relocalization]\nuniquenes_shift = 0.0\n");
        let e = args(&bad)
            .nav_config(&RobotConfig::default())
            .expect_err("unknown field");
        assert!(format!("{e:#}").contains("uniquenes_shift"), "{e:#}");
        let invalid = write("loc-invalid", "[relocalization]\nuniqueness_shift = -1.0\n");
        let e = args(&invalid)
            .nav_config(&RobotConfig::default())
            .expect_err("out of range");
        assert!(format!("{e:#}").contains("uniqueness_shift"), "{e:#}");
        for p in [p, bad, invalid] {
            let _ = std::fs::remove_file(p);
        }
    }
}
