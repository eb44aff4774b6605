//! `quadwheel train recovery` and `quadwheel eval recovery`.

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(long, default_value = "configs/recovery.toml")]
    pub config: PathBuf,
    #[arg(long)]
    pub iterations: Option<usize>,
    #[arg(long)]
    pub envs: Option<usize>,
    #[arg(long, default_value = "runs/recovery")]
    pub out: PathBuf,
    #[arg(long)]
    pub resume: Option<PathBuf>,
    #[arg(long, default_value = "out/poses.qwposes")]
    pub poses: PathBuf,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(long, default_value = "policies/recovery.safetensors")]
    pub policy: PathBuf,
    #[arg(long, default_value = "all")]
    pub terrain: String,
    #[arg(long, default_value_t = 1000)]
    pub trials: usize,
    #[arg(long)]
    pub json: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn train(_a: TrainArgs) -> Result<()> {
    anyhow::bail!("train recovery: not wired yet")
}

pub fn eval(_a: EvalArgs) -> Result<()> {
    anyhow::bail!("eval recovery: not wired yet")
}
