//! The shared `quadwheel train` arguments and driver: resume or start, progress bar, log lines,
//! learning curves, checkpoint pruning.

use anyhow::{Context, Result};
use quadwheel_rl::trainer::{Trainer, TrainerOptions};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Default: configs/<task>.toml
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Train until this iteration (default: the config's ppo.max_iterations).
    #[arg(long, value_parser = crate::positive::<usize>)]
    pub iterations: Option<usize>,
    #[arg(long, value_parser = crate::positive::<usize>)]
    pub envs: Option<usize>,
    /// Default: runs/<task>
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from a checkpoint (model_<iter>.safetensors).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Recovery: the start-state files (`collect-poses`); given more than once, their states are
    /// pooled (e.g. drops and push-falls, in proportion to their counts).
    #[arg(long, default_value = "out/poses.qwposes")]
    pub poses: Vec<PathBuf>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Keep only the newest N checkpoints.
    #[arg(long, default_value_t = 3)]
    pub keep: usize,
    /// With --resume: multiply the policy's exploration noise (every action's std) by this factor
    /// before going on, e.g. to sharpen a fine-tuning phase. The policy's mean is unchanged.
    #[arg(long, requires = "resume")]
    pub noise_std_scale: Option<f32>,
}

impl TrainArgs {
    pub fn out_dir(&self) -> &std::path::Path {
        self.out.as_deref().unwrap_or(std::path::Path::new("runs"))
    }
}

/// The shared training driver: resume or start, progress bar, log lines, curves, checkpoint pruning.
pub fn run_training<E: quadwheel_rl::VecEnv + Send>(
    env: E,
    ppo: quadwheel_rl::PpoConfig,
    config_toml: &str,
    a: &TrainArgs,
    until: usize,
    name: &str,
    robot: &quadwheel_robot::RobotConfig,
) -> Result<()> {
    if let Some(f) = a.noise_std_scale.filter(|f| !(f.is_finite() && *f > 0.0)) {
        anyhow::bail!("--noise-std-scale must be a positive number, got {f}");
    }
    std::fs::create_dir_all(a.out_dir())
        .with_context(|| format!("creating {}", a.out_dir().display()))?;
    quadwheel_tasks::write_atomic(&a.out_dir().join("config.toml"), config_toml.as_bytes())?;
    // The robot trained on, beside the task config (the run's checkpoints record its name and hash).
    quadwheel_tasks::write_atomic(
        &a.out_dir().join("robot.toml"),
        toml::to_string(robot)?.as_bytes(),
    )?;
    let opts = TrainerOptions {
        out_dir: Some(a.out_dir().to_path_buf()),
    };
    let mut trainer = match &a.resume {
        Some(ckpt) => {
            let t = Trainer::resume(env, ckpt, Some(ppo), opts)
                .with_context(|| format!("resuming from {}", ckpt.display()))?;
            crate::warn_if_other_robot(t.task_meta(), robot, ckpt);
            t
        }
        None => Trainer::new(env, ppo, opts)?,
    };
    trainer.set_task_meta(quadwheel_tasks::robot_record::robot_meta(robot));
    if let Some(f) = a.noise_std_scale {
        let before = trainer.ppo.mean_std();
        for l in trainer.ppo.log_std.iter_mut() {
            *l += f.ln();
        }
        tracing::info!(
            factor = f,
            before,
            after = trainer.ppo.mean_std(),
            "exploration noise std scaled"
        );
    }
    let pool = quadwheel_sim::vec::thread_pool(a.threads);
    let pb = crate::progress_bar(until as u64, &format!("train {name}"));
    pb.set_position(trainer.iteration() as u64);
    let t0 = std::time::Instant::now();
    let out = a.out_dir().to_path_buf();
    let keep = a.keep;
    pool.install(|| {
        trainer.run(until, |s| {
            pb.set_position(s.iteration as u64);
            let extra = s
                .extras
                .iter()
                .find(|(n, _)| n == "terrain_level")
                .map(|(_, v)| format!("  level {v:.2}"))
                .unwrap_or_default();
            let msg = format!(
                "{:.0} steps/s  reward {:.3}  len {:.0}  success {:.1}%  std {:.2}{extra}",
                s.steps_per_s,
                s.mean_reward.unwrap_or(f64::NAN),
                s.mean_episode_length.unwrap_or(f64::NAN),
                100.0 * s.success_rate.unwrap_or(0.0),
                s.mean_std
            );
            pb.set_message(msg.clone());
            if s.iteration % 10 == 0 {
                tracing::info!(
                    "iter {} ({:.0} s): {msg}",
                    s.iteration,
                    t0.elapsed().as_secs_f64()
                );
                let _ = crate::plot::learning_curves(
                    &out.join("train_log.csv"),
                    &out.join("learning_curve.png"),
                    name,
                );
            }
            prune_checkpoints(&out, keep);
        })
    })?;
    pb.finish();
    // Always leave a policy file, also when resuming a checkpoint to its own iteration (an export).
    trainer.save_policy(&a.out_dir().join("policy.safetensors"))?;
    let csv = a.out_dir().join("train_log.csv");
    if csv.exists() {
        crate::plot::learning_curves(&csv, &a.out_dir().join("learning_curve.png"), name)?;
    }
    println!(
        "trained to iteration {} in {:.0} s; policy: {}",
        trainer.iteration(),
        t0.elapsed().as_secs_f64(),
        a.out_dir().join("policy.safetensors").display()
    );
    Ok(())
}

fn prune_checkpoints(dir: &std::path::Path, keep: usize) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut ckpts: Vec<(usize, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let it = name
                .strip_prefix("model_")?
                .strip_suffix(".safetensors")?
                .parse()
                .ok()?;
            Some((it, e.path()))
        })
        .collect();
    ckpts.sort();
    if ckpts.len() > keep {
        for (_, p) in &ckpts[..ckpts.len() - keep] {
            let _ = std::fs::remove_file(p);
        }
    }
}
