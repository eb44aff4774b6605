//! `quadwheel bench ...`

use anyhow::Result;

#[derive(clap::Args)]
pub struct SimArgs {
    #[arg(long)]
    json: bool,
    #[arg(long, default_value_t = 64)]
    envs: usize,
    /// Control steps per env per case.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn sim(a: SimArgs) -> Result<()> {
    let r = quadwheel_sim::bench::run(a.envs, a.steps, a.threads)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("{:<8} {:>8} {:>16} {:>18} {:>7}", "ground", "threads", "env steps/s", "bare mj_step/s", "ratio");
        for (name, c) in [("flat", &r.flat), ("rough", &r.rough), ("flat", &r.flat_1thread), ("rough", &r.rough_1thread)] {
            println!("{:<8} {:>8} {:>16.0} {:>18.0} {:>7.3}", name, c.threads, c.env_steps_per_s, c.bare_mj_steps_per_s, c.ratio);
        }
    }
    Ok(())
}
