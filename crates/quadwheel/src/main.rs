//! `quadwheel`: the command line. Thin: every command parses its arguments, calls the library
//! crates and prints a human table (or, with `--json`, one JSON object on stdout; logs go to stderr).

mod bench;
mod demo;
mod evalshard;
mod locomotion;
mod merge;
mod nav;
mod plot;
mod poses;
mod recovery;
mod suite;
mod train;
mod world;

use anyhow::Result;
use clap::{Parser, Subcommand};
use quadwheel_robot::RobotConfig;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "quadwheel",
    version,
    about = "Stand, walk, navigate: a wheeled-quadruped autonomy stack on MuJoCo"
)]
struct Cli {
    /// Robot parameters: a TOML file shaped as configs/robot.toml (the built-in default). Every
    /// command simulates this robot; a pose file made for another is refused, a policy trained for
    /// another is run with a warning, and training records it in its checkpoints and policy.
    #[arg(long, global = true, value_name = "FILE")]
    robot: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: localize, plan A to B, walk there with MPPI's commands, write a report.
    Demo(demo::DemoArgs),
    /// Drop the robot from 2 m onto every terrain kind and report how it settled.
    DropTest {
        #[arg(long, default_value = "out/drops")]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Drop the robot from 1-2 m onto every terrain and keep the settled fallen poses.
    CollectPoses {
        #[arg(long, default_value_t = 100_000, value_parser = positive::<usize>)]
        count: usize,
        #[arg(long, default_value = "out/poses.qwposes")]
        out: PathBuf,
        /// Training config whose [terrain] the poses are made on.
        #[arg(long, default_value = "configs/recovery.toml")]
        config: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Worker threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Instead of drops: falls of the walking robot pushed over, caught when the navigation
        /// supervisor would call them (moving, half-fallen start states; mix them in with a second
        /// `train recovery --poses`).
        #[arg(long)]
        push_falls: bool,
        /// With --push-falls: push square to the heading at this speed (m/s), as `eval nav --push`
        /// does (3.0 there), instead of 2-4 m/s in any direction.
        #[arg(long)]
        lateral_push: Option<f64>,
        /// With --push-falls: the locomotion policy that walks the robot.
        #[arg(long, default_value = "policies/locomotion.safetensors")]
        locomotion_policy: PathBuf,
        /// Collect shard I of N (0 <= I < N) of the run into its own file at --out: the drop
        /// attempts go in blocks round robin, each attempt as the unsharded run makes it;
        /// `quadwheel merge` puts the shard files together into the unsharded run's file.
        #[arg(long, value_name = "I/N")]
        shard: Option<quadwheel_tasks::shard::Shard>,
    },
    /// Put the shards of a sharded run back together: the `--shard I/N --json` outputs of `eval
    /// recovery`, `nav`, `nav-suite`, `tracking`, `terrain` or `localization` into the unsharded
    /// run's table (or JSON), `collect-poses --shard I/N` files into its pose file.
    Merge(merge::MergeArgs),
    /// Train a policy with PPO.
    Train {
        #[command(subcommand)]
        task: TrainTask,
    },
    /// Write the deployable policy file of a training checkpoint (runs/<task>/model_<N>.safetensors).
    ExportPolicy {
        /// The checkpoint; given more than once, the policy's weights are their mean (nearby
        /// iterations of one run).
        #[arg(long, required = true)]
        checkpoint: Vec<std::path::PathBuf>,
        /// The policy file to write (atomically).
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Rewrite a recovery training checkpoint for a config whose actor sees more (`[task]
    /// actor_history`): the new inputs start at weight zero, so the widened actor acts as the
    /// checkpoint's; `train recovery --resume OUT --config CONFIG` then goes on from its iteration.
    WidenCheckpoint {
        /// The recovery training checkpoint (runs/recovery/model_<N>.safetensors).
        #[arg(long)]
        checkpoint: std::path::PathBuf,
        /// The recovery config to widen for (its actor layout must extend the checkpoint's).
        #[arg(long)]
        config: std::path::PathBuf,
        /// The checkpoint to write (atomically).
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Write a policy as ONNX for a robot's runtime (onnxruntime, TensorRT): input `obs`
    /// [batch, obs_dim], output `actions` [batch, action_dim], the mean action; the metadata holds the
    /// observation/action layout, the task config (action scales, clip, observation scales) and the
    /// robot (default pose, PD gains, torque caps) that turn its actions into joint targets.
    ExportOnnx(ExportOnnxArgs),
    /// The paper's experiments.
    Eval {
        #[command(subcommand)]
        what: EvalWhat,
    },
    /// Prior maps.
    Map {
        #[command(subcommand)]
        what: MapWhat,
    },
    /// Speed benchmarks (JSON with --json).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Navigation worlds.
    World {
        #[command(subcommand)]
        what: world::WorldWhat,
    },
    /// ROS 2 (cargo feature `ros2`): the onboard stack as a ROS 2 node.
    #[cfg(feature = "ros2")]
    Ros2 {
        #[command(subcommand)]
        what: Ros2What,
    },
}

#[derive(clap::Args)]
pub struct ExportOnnxArgs {
    /// The policy file (or a training checkpoint).
    #[arg(long)]
    policy: PathBuf,
    /// recovery | locomotion: the task the policy was trained for.
    #[arg(long)]
    task: String,
    /// The task config it was trained with (default: configs/<task>.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The ONNX file to write (atomically).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Subcommand)]
pub enum TrainTask {
    /// The fall-recovery policy (paper Sec. II-A).
    Recovery(train::TrainArgs),
    /// The velocity-tracking locomotion policy over a terrain curriculum (paper Sec. II-B).
    Locomotion(train::TrainArgs),
}

#[derive(Subcommand)]
pub enum EvalWhat {
    /// Recovery success rate and time per terrain (paper Table II).
    Recovery(recovery::EvalArgs),
    /// Velocity tracking R^2 on a flat 8 x 8 m arena (paper Fig. 3a).
    Tracking(locomotion::TrackingArgs),
    /// Success against terrain difficulty, slopes and steps, ascent and descent (paper Fig. 3b).
    Terrain(locomotion::TerrainArgs),
    /// Localization RMSE in the prior map, vision-only vs fused with the IMU.
    Localization(nav::NavArgs),
    /// A-to-B navigation trials (paper Sec. III-B).
    Nav(nav::NavArgs),
    /// A-to-B trials over many worlds (generated, or a folder of world files): per-world table
    /// and the overall success with its 95 % interval.
    NavSuite(suite::SuiteArgs),
}

#[derive(Subcommand)]
pub enum MapWhat {
    /// Survey a world with the simulated depth camera and save its TSDF map (nvblox's role).
    Build(nav::MapBuildArgs),
}

#[derive(Subcommand)]
pub enum BenchWhat {
    /// Vectorised env vs bare mj_step, flat and rough.
    Sim(bench::SimArgs),
    /// PPO network math: minibatch step, actor forward, full update.
    Ppo(bench::SimpleArgs),
    /// TSDF / ESDF / slice timings.
    Mapping(bench::SimpleArgs),
    /// MPPI control rate.
    Mppi(bench::SimpleArgs),
    /// Localization: registration of a depth frame to the prior map, one thread.
    Loc(bench::SimpleArgs),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .init();
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// One line: the error and its causes, each cause left out when the message above already says it
/// (our errors name the path and quote the OS error; anyhow's default report would say it twice,
/// with a backtrace when RUST_BACKTRACE is set).
fn error_report(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}

/// The robot of `--robot` (or the built-in one).
/// A count of at least 1 (trials, episodes, iterations, poses, worlds): clap's value parser for
/// them, so a 0 is refused naming the option rather than run as an empty evaluation.
pub fn positive<T>(s: &str) -> std::result::Result<T, String>
where
    T: std::str::FromStr + PartialOrd + From<u8>,
    T::Err: std::fmt::Display,
{
    let v: T = s.parse().map_err(|e| format!("{e}"))?;
    if v < T::from(1) {
        return Err("must be at least 1".into());
    }
    Ok(v)
}

fn load_robot(path: Option<&std::path::Path>) -> Result<RobotConfig> {
    match path {
        None => Ok(RobotConfig::default()),
        Some(p) => {
            let r = RobotConfig::from_file(p)?;
            tracing::info!(robot = %r.name, file = %p.display(), "robot");
            Ok(r)
        }
    }
}

/// Warns when the policy at `path` (its `meta`) was trained for another robot than `robot`.
pub fn warn_if_other_robot(
    meta: &quadwheel_rl::trainer::TaskMeta,
    robot: &RobotConfig,
    path: &std::path::Path,
) {
    if let Some(m) = quadwheel_tasks::robot_record::robot_mismatch(meta, robot) {
        tracing::warn!("policy {} {m}", path.display());
    }
}

fn run(cli: Cli) -> Result<()> {
    let robot = load_robot(cli.robot.as_deref())?;
    let robot = &robot;
    match cli.command {
        Command::Demo(a) => demo::run(a, robot),
        Command::DropTest { out, seed } => poses::demo_drop(&out, seed, robot),
        Command::CollectPoses {
            count,
            out,
            config,
            seed,
            threads,
            push_falls,
            lateral_push,
            locomotion_policy,
            shard,
        } => poses::collect(
            count,
            &out,
            &config,
            seed,
            threads,
            robot,
            if push_falls {
                poses::PoseSource::PushFalls {
                    locomotion_policy: &locomotion_policy,
                    lateral_push,
                }
            } else {
                poses::PoseSource::Drops
            },
            shard,
        ),
        Command::Merge(a) => merge::run(a),
        Command::Train { task } => match task {
            TrainTask::Recovery(a) => recovery::train(a, robot),
            TrainTask::Locomotion(a) => locomotion::train(a, robot),
        },
        Command::ExportPolicy { checkpoint, out } => {
            let it = quadwheel_rl::trainer::export_policy_averaged(&checkpoint, &out)?;
            let from: Vec<String> = checkpoint.iter().map(|p| p.display().to_string()).collect();
            if from.len() == 1 {
                println!(
                    "{}: policy of iteration {it} from {}",
                    out.display(),
                    from[0]
                );
            } else {
                println!(
                    "{}: mean of {} checkpoints' actors (latest iteration {it}): {}",
                    out.display(),
                    from.len(),
                    from.join(", ")
                );
            }
            Ok(())
        }
        Command::WidenCheckpoint {
            checkpoint,
            config,
            out,
        } => {
            let cfg = crate::poses::load_train_config(&config)?;
            let layout = quadwheel_tasks::recovery::recovery_layout(&cfg.task);
            let (from, to) =
                quadwheel_rl::trainer::widen_checkpoint_obs(&checkpoint, &layout, &out)?;
            println!(
                "{}: {} with the actor's input widened from {from} to {to} (new inputs at weight 0)",
                out.display(),
                checkpoint.display()
            );
            Ok(())
        }
        Command::ExportOnnx(a) => export_onnx(&a, robot),
        Command::Eval { what } => match what {
            EvalWhat::Recovery(a) => recovery::eval(a, robot),
            EvalWhat::Tracking(a) => locomotion::eval_tracking(a, robot),
            EvalWhat::Terrain(a) => locomotion::eval_terrain(a, robot),
            EvalWhat::Localization(a) => nav::eval_localization(a, robot),
            EvalWhat::Nav(a) => nav::eval_nav(a, robot),
            EvalWhat::NavSuite(a) => suite::run(a, robot),
        },
        Command::Map {
            what: MapWhat::Build(a),
        } => {
            not_for_robot(
                cli.robot.as_deref(),
                "map build (the prior map is of the world, not of a robot)",
            );
            nav::map_build(a)
        }
        Command::Bench { what } => {
            not_for_robot(cli.robot.as_deref(), "bench (the built-in robot's figures)");
            match what {
                BenchWhat::Sim(a) => bench::sim(a),
                BenchWhat::Ppo(a) => bench::ppo(a),
                BenchWhat::Mapping(a) => bench::mapping(a),
                BenchWhat::Mppi(a) => bench::mppi(a),
                BenchWhat::Loc(a) => bench::loc(a),
            }
        }
        Command::World { what } => {
            not_for_robot(
                cli.robot.as_deref(),
                "world generate (the footprint radius comes from --config)",
            );
            world::run(what)
        }
        #[cfg(feature = "ros2")]
        Command::Ros2 {
            what: Ros2What::Run(a),
        } => ros2_run(a, cli.robot.as_deref()),
    }
}

/// `export-onnx`: the policy's actor as ONNX, with what a robot needs to run it in the metadata.
fn export_onnx(a: &ExportOnnxArgs, robot: &RobotConfig) -> Result<()> {
    use anyhow::Context;
    let config = a
        .config
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("configs/{}.toml", a.task)));
    let (layout, task_config, control_dt) = match a.task.as_str() {
        "recovery" => {
            let cfg = poses::load_train_config(&config)?;
            (
                quadwheel_tasks::recovery::recovery_layout(&cfg.task),
                toml::to_string(&cfg)?,
                cfg.physics.control_dt(),
            )
        }
        "locomotion" => {
            let cfg = locomotion::load_config(&config)?;
            (
                quadwheel_tasks::locomotion::locomotion_layout(&cfg.task),
                toml::to_string(&cfg)?,
                cfg.physics.control_dt(),
            )
        }
        other => anyhow::bail!("--task `{other}` is not one of recovery, locomotion"),
    };
    let policy = quadwheel_rl::policy::Policy::load(&a.policy, &layout)
        .with_context(|| format!("loading {} policy {}", a.task, a.policy.display()))?;
    warn_if_other_robot(policy.task_meta(), robot, &a.policy);
    let joint_names: Vec<String> = quadwheel_robot::JOINT_NAMES
        .iter()
        .map(|n| n.to_string())
        .collect();
    let model = policy.onnx_model(&[
        ("quadwheel_task".into(), a.task.clone()),
        ("task_config".into(), task_config),
        ("robot_config".into(), toml::to_string(robot)?),
        ("joint_names".into(), serde_json::to_string(&joint_names)?),
        ("control_dt".into(), control_dt.to_string()),
    ])?;
    quadwheel_rl::onnx::write_model(&a.out, &model)?;
    println!(
        "{}: ONNX (opset {}) of {} (iteration {}), obs {} -> actions {}",
        a.out.display(),
        quadwheel_rl::onnx::OPSET,
        a.policy.display(),
        policy.iteration(),
        policy.obs_dim(),
        policy.action_dim()
    );
    Ok(())
}

/// Warns that `--robot` does not apply to `what`.
fn not_for_robot(robot: Option<&std::path::Path>, what: &str) {
    if let Some(p) = robot {
        tracing::warn!("--robot {} does not apply to {what}: ignored", p.display());
    }
}

/// Progress bar on stderr in the project's style.
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} ({eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_prefix(what.to_string());
    pb
}

#[cfg(test)]
mod tests {
    #[test]
    fn error_report_says_each_cause_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(quadwheel_rl::RlError::Io("a/b.safetensors".into(), io));
        assert_eq!(super::error_report(&e), "a/b.safetensors: no such file");
        let e = anyhow::anyhow!("inner cause").context("loading the policy");
        assert_eq!(super::error_report(&e), "loading the policy: inner cause");
    }

    #[test]
    fn robot_flag_loads_a_file_and_names_a_bad_one() {
        use clap::Parser;
        let dir = std::env::temp_dir().join(format!("qw-robot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let heavy = dir.join("heavy.toml");
        let text = quadwheel_robot::robot::DEFAULT_ROBOT_TOML
            .replace("name = \"quadwheel-w1\"", "name = \"heavy-w1\"")
            .replace("mass = 6.5", "mass = 8.0");
        std::fs::write(&heavy, text).unwrap();
        // Global: accepted before or after the subcommand.
        let cli = super::Cli::try_parse_from([
            "quadwheel",
            "eval",
            "recovery",
            "--robot",
            heavy.to_str().unwrap(),
        ])
        .unwrap();
        let r = super::load_robot(cli.robot.as_deref()).unwrap();
        assert_eq!((r.name.as_str(), r.trunk.mass), ("heavy-w1", 8.0));
        assert_eq!(
            super::load_robot(None).unwrap(),
            quadwheel_robot::RobotConfig::default()
        );
        let bad = dir.join("bad.toml");
        std::fs::write(
            &bad,
            quadwheel_robot::robot::DEFAULT_ROBOT_TOML.replace("mass = 6.5", "mass = -1.0"),
        )
        .unwrap();
        let e = super::error_report(&super::load_robot(Some(&bad)).unwrap_err());
        assert!(e.contains("bad.toml") && e.contains("mass"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(feature = "ros2")]
#[derive(Subcommand)]
enum Ros2What {
    /// The robot's computer: the onboard stack as a ROS 2 node (topics, QoS and frames:
    /// crates/quadwheel-ros2). Runs until killed or for --seconds, then prints what it did.
    Run(Ros2RunArgs),
}

#[cfg(feature = "ros2")]
#[derive(clap::Args)]
struct Ros2RunArgs {
    /// The prior map (`quadwheel map build`'s .qwmap).
    #[arg(long)]
    map: PathBuf,
    /// Node parameters (TOML, as crates/quadwheel-ros2/ros2-node.example.toml); default: defaults.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    seconds: Option<f64>,
    /// Seed of the stack's sampling (default: the parameters' `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// The policies the node runs and publishes `/joint_commands` for: `policy` (the learned
    /// locomotion policy and the recovery policy), `wheels` (legs locked, skid-steer wheels, and
    /// the recovery policy), or `none` (`/cmd_vel` and the mode only: the robot runs its own).
    #[arg(long, default_value = "policy")]
    policies: String,
    #[arg(long, default_value = "policies/locomotion.safetensors")]
    locomotion_policy: PathBuf,
    #[arg(long, default_value = "policies/recovery.safetensors")]
    recovery_policy: PathBuf,
    /// The recovery task config whose observation scales the recovery policy takes.
    #[arg(long, default_value = "configs/recovery.toml")]
    recovery_config: PathBuf,
    #[arg(long)]
    json: bool,
}

/// The policies `ros2 run` hands the node.
#[cfg(feature = "ros2")]
fn ros2_policies(
    a: &Ros2RunArgs,
    robot: &quadwheel_robot::RobotConfig,
) -> Result<Option<quadwheel_policy::Policies>> {
    use anyhow::Context;
    use quadwheel_policy::TrackerKind;
    let tracker = match a.policies.as_str() {
        "none" => return Ok(None),
        "wheels" => TrackerKind::Wheels(quadwheel_policy::WheelTracker::new(robot)),
        "policy" => {
            let cfg = locomotion::load_config(std::path::Path::new("configs/locomotion.toml"))?;
            let t = quadwheel_eval::nav_policy::load_tracker(
                &a.locomotion_policy,
                &cfg.task,
                robot,
                Some(a.seed.unwrap_or(0)),
            )
            .with_context(|| {
                format!(
                    "loading locomotion policy {} (or pass --policies wheels|none)",
                    a.locomotion_policy.display()
                )
            })?;
            warn_if_other_robot(t.task_meta(), robot, &a.locomotion_policy);
            TrackerKind::Legged(Box::new(t))
        }
        other => anyhow::bail!("--policies `{other}` is not one of policy, wheels, none"),
    };
    let task = poses::load_train_config(&a.recovery_config)?.task;
    let recovery =
        quadwheel_eval::nav_policy::load_recovery(&a.recovery_policy, &task, robot, None)
            .with_context(|| format!("loading recovery policy {}", a.recovery_policy.display()))?;
    warn_if_other_robot(recovery.task_meta(), robot, &a.recovery_policy);
    Ok(Some(quadwheel_policy::Policies {
        tracker,
        recovery: Some(recovery),
    }))
}

/// `ros2 run`: the prior map loaded as `nav::prior_map` loads it (the survey's mapping settings),
/// the node run on it; `--robot` overrides the parameters' `robot_config`.
#[cfg(feature = "ros2")]
fn ros2_run(a: Ros2RunArgs, robot: Option<&std::path::Path>) -> Result<()> {
    let mut params = match &a.params {
        Some(p) => quadwheel_ros2::NodeParams::load(p)?,
        None => quadwheel_ros2::NodeParams::default(),
    };
    if let Some(r) = robot {
        params.robot_config = Some(r.to_path_buf());
    }
    if let Some(s) = a.seed {
        params.seed = s;
    }
    let map_cfg = quadwheel_eval::mapbuild::MapBuildConfig::default().map;
    let (map, world) = quadwheel_ros2::load_prior_map(&a.map, map_cfg)?;
    tracing::info!("prior map {} (world `{world}`)", a.map.display());
    let stop = quadwheel_ros2::StopFlag::new();
    if let Some(s) = a.seconds {
        anyhow::ensure!(
            s.is_finite() && s > 0.0,
            "--seconds {s} is not a positive duration"
        );
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs_f64(s));
            stop.stop();
        });
    }
    let robot_cfg = match &params.robot_config {
        Some(p) => quadwheel_robot::RobotConfig::from_file(p)
            .map_err(|e| anyhow::anyhow!("robot config {}: {e}", p.display()))?,
        None => quadwheel_robot::RobotConfig::default(),
    };
    let policies = ros2_policies(&a, &robot_cfg)?;
    let r = quadwheel_ros2::run_node_with(&params, &map, policies, &stop)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "ticks {}, final mode {}",
            r.ticks,
            r.final_mode.as_deref().unwrap_or("-")
        );
        for (name, c) in [
            ("depth", r.depth),
            ("camera_info", r.camera_info),
            ("imu", r.imu),
            ("joint_states", r.joint_states),
            ("goal_pose", r.goals),
            ("clock", r.clock),
        ] {
            println!(
                "in  {name:12} {:7} received {:6} refused {:6} dropped",
                c.received, c.refused, c.dropped
            );
        }
        for (topic, n) in &r.published {
            println!("out {topic:12} {n:7}");
        }
        if let Some(m) = r.latency_ms_median {
            println!(
                "depth in -> /cmd_vel out: median {m:.1} ms, p95 {:.1} ms",
                r.latency_ms_p95.unwrap_or(m)
            );
        }
    }
    Ok(())
}
