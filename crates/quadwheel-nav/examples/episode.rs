//! `cargo run -p quadwheel-nav --release --example episode [SEED] [MPPI_JSON]`: one kinematic planner + MPPI
//! run on the paper's hall; prints the summary and the robot's (t, x, y, yaw, speed) every 0.5 s.

use quadwheel_nav::kinematic::{run_episode, EpisodeConfig};
use quadwheel_nav::scene::IndoorScene;
use quadwheel_nav::{MppiConfig, PlannerConfig};

fn main() {
    let seed = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let ep = EpisodeConfig {
        seed,
        ..Default::default()
    };
    // Optional overrides as JSON, e.g. '{"gamma": 0.0}'.
    let cfg: MppiConfig = match std::env::args().nth(2) {
        Some(j) => match serde_json::from_str(&j) {
            Ok(c) => c,
            Err(e) => return eprintln!("bad MPPI config: {e}"),
        },
        None => MppiConfig::default(),
    };
    match run_episode(&IndoorScene::paper(), &PlannerConfig::default(), &cfg, &ep) {
        Ok(r) => {
            println!(
                "reached {} time {:.1} s clearance {:.3} m compute {:.2} ms replans {}",
                r.reached, r.time_s, r.min_clearance, r.mean_compute_ms, r.replans
            );
            for (i, w) in r.trajectory.windows(2).enumerate().step_by(10) {
                let v = w[0].distance(&w[1]) / ep.control_dt;
                println!(
                    "{:5.1} {:6.2} {:6.2} {:6.2} {:5.2}",
                    i as f64 * ep.control_dt,
                    w[1].x,
                    w[1].y,
                    w[1].yaw,
                    v
                );
            }
        }
        Err(e) => eprintln!("plan failed: {e}"),
    }
}
