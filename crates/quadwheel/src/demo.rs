//! `quadwheel demo`: the full stack on the default world, with a report.

use crate::nav::{load_world, make_tracker, prior_map, StackArgs};
use anyhow::{Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct DemoArgs {
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    #[arg(long)]
    pub world: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Knock the robot over once mid-route (it must recover with the recovery policy): 0 = no, 1 = yes.
    #[arg(long, default_value_t = 1)]
    pub push: u8,
    /// Run trial N of `eval nav` (with the same --seed and --push) instead of trial 0, e.g. to look at
    /// one failure of a long evaluation in the report and the recording.
    #[arg(long, default_value_t = 0)]
    pub trial: usize,
    #[command(flatten)]
    pub stack: StackArgs,
}

pub fn run(a: DemoArgs, robot: &quadwheel_robot::RobotConfig) -> Result<()> {
    let world = load_world(a.world.as_deref())?;
    let t0 = std::time::Instant::now();
    let map = prior_map(
        &world,
        &PathBuf::from(format!("out/maps/{}.qwmap", world.name)),
    )?;
    let tracker = make_tracker(&a.stack, robot, Some(a.seed))?;
    let rc = a.stack.recovery_controller(a.push != 0, robot)?;
    let recovery = rc.as_ref();
    let mut cfg = a.stack.nav_config(robot)?;
    // Live progress line: mode, distance to goal, sim time, real-time factor.
    let pb = indicatif::ProgressBar::new_spinner();
    let started = std::time::Instant::now();
    let line = pb.clone();
    cfg.progress = quadwheel_eval::nav::ProgressHook(Some(std::sync::Arc::new(
        move |p: &quadwheel_eval::nav::NavProgress| {
            let wall = started.elapsed().as_secs_f64().max(1e-9);
            line.set_message(format!(
                "{:?}  {:.1} m to goal  sim {:.1} s  {:.1}x real time",
                p.mode,
                p.distance_to_goal_m,
                p.time_s,
                p.time_s / wall
            ));
            line.tick();
        },
    )));
    eprintln!(
        "demo: world `{}`, A ({:.1}, {:.1}) -> B ({:.1}, {:.1}), tracker {}, push {}, trial {}",
        world.name,
        world.start.x,
        world.start.y,
        world.goal.x,
        world.goal.y,
        a.stack.tracker,
        a.push,
        a.trial
    );
    let e = quadwheel_eval::nav::eval_nav_trials(
        &world,
        &map,
        &tracker,
        recovery,
        &cfg,
        a.trial..a.trial + 1,
        a.push != 0,
        a.seed,
    )?;
    let trial = e
        .per_trial
        .first()
        .context("the navigation run returned no trial")?;
    let summary = serde_json::to_value(&e)?;
    let report = quadwheel_eval::report::write_demo_report(
        &a.out,
        &world,
        &map.global_costmap(),
        trial,
        &summary,
    )?;
    quadwheel_tasks::write_atomic(
        &a.out.join("trial.json"),
        serde_json::to_string(trial)?.as_bytes(),
    )?;
    // A recording for Foxglove Studio: poses, plans, depth points, map grid, modes, velocities.
    let rec = quadwheel_eval::recording::write_mcap(
        &a.out.join("run.mcap"),
        &world,
        &map.global_costmap(),
        trial,
    )?;
    eprintln!(
        "recording: {} ({:.1} MB, {} messages; open it in Foxglove Studio)",
        rec.path.display(),
        rec.bytes as f64 / 1e6,
        rec.messages
    );
    let ok = e.success_rate >= 1.0;
    println!(
        "demo: {} in {:.1} s of sim ({:.1} s wall); falls {}, failures {}",
        if ok {
            "goal reached"
        } else {
            "goal NOT reached"
        },
        e.mean_time_s,
        t0.elapsed().as_secs_f64(),
        e.falls,
        serde_json::to_string(&e.failures)?
    );
    println!(
        "report: {}",
        report
            .files
            .iter()
            .find(|p| p.extension().is_some_and(|x| x == "html"))
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    );
    if !ok {
        anyhow::bail!("the robot did not reach the goal");
    }
    Ok(())
}
