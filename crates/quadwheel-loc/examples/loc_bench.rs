//! Registration timing on one thread: `cargo run -p quadwheel-loc --release --example loc_bench [frames]`.

use quadwheel_loc::bench::registration_bench_in;
use quadwheel_loc::synthetic::{BoxWorld, DepthNoise};
use quadwheel_loc::RegistrationConfig;

fn main() {
    let frames = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(100);
    let world = BoxWorld::test_room();
    let cfg = RegistrationConfig::default();
    let noises = [
        (
            "noiseless",
            DepthNoise {
                per_pixel_sigma_at_1m: 0.0,
                frame_scale_sigma: 0.0,
                dropout: 0.0,
            },
        ),
        (
            "1 mm at 1 m",
            DepthNoise {
                per_pixel_sigma_at_1m: 0.001,
                ..Default::default()
            },
        ),
        ("3 mm at 1 m", DepthNoise::default()),
    ];
    println!(
        "{:<12} {:>12} {:>9} {:>8} {:>8} {:>7} {:>6} {:>8} {:>9} {:>6}",
        "depth noise",
        "init offset",
        "size",
        "mean ms",
        "max ms",
        "points",
        "iters",
        "trusted",
        "err mm",
        "false"
    );
    for (w, h) in [(320, 240), (160, 120)] {
        for (oname, off) in [
            ("10cm/5deg", (0.1, 5f64.to_radians())),
            ("2cm/1deg", (0.02, 1f64.to_radians())),
        ] {
            for (name, n) in &noises {
                let b = registration_bench_in(&world, n, off, frames, w, h, &cfg, 1);
                println!(
                    "{:<12} {:>12} {:>9} {:>8.2} {:>8.2} {:>7.0} {:>6.1} {:>8.2} {:>9.2} {:>6}",
                    name,
                    oname,
                    format!("{w}x{h}"),
                    b.mean_ms,
                    b.max_ms,
                    b.mean_points,
                    b.mean_iterations,
                    b.trusted_ratio,
                    b.mean_translation_error_m * 1e3,
                    b.false_trusts
                );
            }
        }
    }
}
