//! Fused vs vision-only on the synthetic shaking circle, over seeds, plus a sweep of the
//! vision-only motion-model noise (so the comparison is against its best setting):
//! `cargo run -p quadwheel-loc --release --example loc_eval [seeds]`.

use quadwheel_loc::eval::{replay, Scenario};
use quadwheel_loc::synthetic::BoxWorld;
use quadwheel_loc::{FusionMode, LocalizerConfig};

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(3);
    let world = BoxWorld::test_room();
    let logs: Vec<_> = (0..seeds)
        .map(|s| {
            let sc = Scenario::shaking_circle(6.0, 100 + s);
            (sc.truth(0.0), sc.imu_noise, sc.record(&world))
        })
        .collect();
    let run = |cfg: &LocalizerConfig| -> (f64, f64, usize) {
        let mut sum2 = 0.0;
        let mut n = 0;
        let mut ms = 0.0;
        let mut losses = 0;
        for (init, _, log) in &logs {
            let r = replay(log, *cfg, *init, &world).expect("config");
            for e in &r.errors[25..] {
                sum2 += e * e;
                n += 1;
            }
            ms += r.mean_frame_ms;
            losses += r.localizer.stats().losses;
        }
        ((sum2 / n as f64).sqrt(), ms / logs.len() as f64, losses)
    };
    let imu = logs[0].1;
    let mut fused = LocalizerConfig::default();
    fused.eskf.accel_noise_density = imu.accel_sigma / 200f64.sqrt();
    fused.eskf.gyro_noise_density = imu.gyro_sigma / 200f64.sqrt();
    let (rf, msf, lf) = run(&fused);
    println!(
        "fused (ESKF, matched IMU noise): RMSE {:.2} mm, {msf:.2} ms/frame, losses {lf}",
        rf * 1e3
    );
    if std::env::args().nth(2).as_deref() == Some("sweep") {
        for ts in [0.004, 0.008, 0.015] {
            for rs in [0.003, 0.006] {
                let mut f = fused;
                f.registration.min_translation_std = ts;
                f.registration.min_rotation_std = rs;
                let mut v = LocalizerConfig {
                    mode: FusionMode::VisionOnly,
                    registration: f.registration,
                    ..Default::default()
                };
                v.constant_velocity.accel_noise_density = 0.1;
                let (a, _, la) = run(&f);
                let (b, _, lb) = run(&v);
                println!("meas floor {ts} m {rs} rad: fused {:.2} mm (losses {la}), vision-only(0.1) {:.2} mm (losses {lb})", a * 1e3, b * 1e3);
            }
        }
        return;
    }
    let (rd, _, _) = run(&LocalizerConfig::default());
    println!("fused (ESKF, default noise):     RMSE {:.2} mm", rd * 1e3);
    let mut best = f64::INFINITY;
    for acc in [0.1, 0.5, 1.5, 4.0] {
        for ang in [6.0, 20.0] {
            let mut v = LocalizerConfig {
                mode: FusionMode::VisionOnly,
                ..Default::default()
            };
            v.constant_velocity.accel_noise_density = acc;
            v.constant_velocity.angular_accel_noise_density = ang;
            let (rv, msv, lv) = run(&v);
            best = best.min(rv);
            println!("vision-only accel {acc:>4} ang {ang:>4}: RMSE {:.2} mm, {msv:.2} ms/frame, losses {lv}", rv * 1e3);
        }
    }
    println!(
        "improvement over the best vision-only: {:.1} %",
        100.0 * (1.0 - rf / best)
    );
    let trials: Vec<_> = logs
        .iter()
        .map(|(init, _, log)| (log.clone(), *init))
        .collect();
    let c = quadwheel_loc::eval::compare(&trials, &fused, &world, 25).expect("config");
    println!("eval::compare with the default vision-only: {c:?}");
}
