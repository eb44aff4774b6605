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
        println!(
            "{:<8} {:>8} {:>16} {:>18} {:>7}",
            "ground", "threads", "env steps/s", "bare mj_step/s", "ratio"
        );
        for (name, c) in [
            ("flat", &r.flat),
            ("rough", &r.rough),
            ("flat", &r.flat_1thread),
            ("rough", &r.rough_1thread),
        ] {
            println!(
                "{:<8} {:>8} {:>16.0} {:>18.0} {:>7.3}",
                name, c.threads, c.env_steps_per_s, c.bare_mj_steps_per_s, c.ratio
            );
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct SimpleArgs {
    #[arg(long)]
    json: bool,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// `bench mapping`: TSDF integration at 160x120 and 320x240, incremental ESDF, 2D slice, one thread.
pub fn mapping(a: SimpleArgs) -> Result<()> {
    let r = quadwheel_map::bench::run_mapping_bench(40, 10);
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "TSDF 160x120   {:>7.2} ms   (Open3D CPU here ~5 ms; target <= 2.5)",
            r.tsdf_ms.r160x120
        );
        println!(
            "TSDF 320x240   {:>7.2} ms   (Open3D CPU here ~6.3-7.5 ms; target <= 3.5)",
            r.tsdf_ms.r320x240
        );
        println!("ESDF update    {:>7.2} ms   (target <= 5)", r.esdf_ms);
        println!("2D slice       {:>7.2} ms", r.slice_ms);
    }
    Ok(())
}

/// Target for one registration of a depth frame (ms, one thread): the camera's 30 Hz leaves 33 ms,
/// half of it for the rest of the pipeline.
const REGISTRATION_TARGET_MS: f64 = 15.0;

/// `bench loc`: registration of noisy 160x120 and 320x240 depth frames to the prior (box) map, each
/// from a 10 cm / 5 deg initial error, one thread; `ratio_to_target` = mean / 15 ms.
pub fn loc(a: SimpleArgs) -> Result<()> {
    let cfg = quadwheel_loc::RegistrationConfig::default();
    let benches: Vec<_> = [(160, 120), (320, 240)]
        .into_iter()
        .map(|(w, h)| quadwheel_loc::registration_bench(100, w, h, &cfg, a.seed))
        .collect();
    // The kidnapped robot, local search only and with the global search (per searching frame).
    let kidnap: Vec<_> = [0, quadwheel_loc::bench::KIDNAP_SPLIT]
        .into_iter()
        .map(|g| quadwheel_loc::bench::kidnap_run(g, a.seed))
        .collect();
    let kidnap_json = |k: &quadwheel_loc::bench::KidnapRun| {
        serde_json::json!({
            "global_after": k.global_after,
            "relocalized_at_s": k.relocalized_at,
            "final_error_m": k.final_error_m,
            "searching_frames": k.searching_frames,
            "early_search_ms": k.early_search_ms,
            "late_search_ms": k.late_search_ms,
        })
    };
    if a.json {
        let rows: Vec<_> = benches
            .iter()
            .map(|b| {
                serde_json::json!({
                    "width": b.width,
                    "height": b.height,
                    "frames": b.frames,
                    "mean_ms": b.mean_ms,
                    "max_ms": b.max_ms,
                    "target_ms": REGISTRATION_TARGET_MS,
                    "ratio_to_target": b.mean_ms / REGISTRATION_TARGET_MS,
                    "mean_points": b.mean_points,
                    "mean_iterations": b.mean_iterations,
                    "trusted_ratio": b.trusted_ratio,
                    "mean_translation_error_m": b.mean_translation_error_m,
                    "false_trusts": b.false_trusts,
                })
            })
            .collect();
        let kidnap: Vec<_> = kidnap.iter().map(kidnap_json).collect();
        println!(
            "{}",
            serde_json::json!({ "registration": rows, "kidnap_relocalization": kidnap })
        );
    } else {
        for b in &benches {
            println!(
                "registration {}x{}  {:>6.2} ms mean, {:>6.2} max  ({:.2}x the {REGISTRATION_TARGET_MS} ms target); trusted {:.0} %, error {:.1} cm, false trusts {}",
                b.width,
                b.height,
                b.mean_ms,
                b.max_ms,
                b.mean_ms / REGISTRATION_TARGET_MS,
                100.0 * b.trusted_ratio,
                100.0 * b.mean_translation_error_m,
                b.false_trusts,
            );
        }
        for k in &kidnap {
            let at = k
                .relocalized_at
                .map_or("never".into(), |t| format!("{t:.2} s"));
            println!(
                "kidnapped 6 m, global_after {:>2}: relocalised at {at}, final error {:.2} m; \
                 {} searching frames, {:.1} ms each for the first {}, {:.1} ms after",
                k.global_after,
                k.final_error_m,
                k.searching_frames,
                k.early_search_ms,
                quadwheel_loc::bench::KIDNAP_SPLIT,
                k.late_search_ms,
            );
        }
    }
    Ok(())
}

/// `bench mppi`: full critic set (hz) and the peer problem (hz_simple), one thread.
pub fn mppi(a: SimpleArgs) -> Result<()> {
    let opts = quadwheel_nav::bench::BenchOptions {
        seed: a.seed,
        ..Default::default()
    };
    let r = quadwheel_nav::bench::bench_mppi(&opts);
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "MPPI {} samples x {} steps, one thread",
            r.samples, r.time_steps
        );
        println!(
            "full critics   {:>8.0} Hz  (target >= 100; NAV2 advertises 50+)",
            r.hz
        );
        println!(
            "peer problem   {:>8.0} Hz  (pytorch-mppi ~90 Hz here; target >= 300)",
            r.hz_simple
        );
    }
    Ok(())
}

/// `bench ppo`: one 6,144-sample minibatch step and a 1,024-batch actor forward (1 and 2 threads), full update.
pub fn ppo(a: SimpleArgs) -> Result<()> {
    let r = quadwheel_rl::bench::bench_ppo(&quadwheel_rl::bench::BenchOptions::default())?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&r)?);
        println!("(PyTorch CPU here: ~174 ms per step on 1 thread, 92-98 ms on 2; actor forward ~4.4 ms)");
    }
    Ok(())
}
