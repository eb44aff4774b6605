//! `quadwheel bench mppi`: MPPI control rate on one thread for (a) the full critic set on a local
//! ESDF slice of an indoor scene (`hz`) and (b) the peer problem (`hz_simple`): the same
//! 2000 x 56 omni model whose cost is only distance to goal plus a lookup in a 200 x 200 costmap
//! at 0.05 m (what pytorch-mppi and a numpy MPPI ran at ~90 Hz on this machine).

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::mppi::{Mppi, MppiConfig, MppiInputs};
use crate::planner::{plan, PlannerConfig};
use crate::scene::{inflate, IndoorScene};
use crate::types::{Pose2D, Twist};

/// The bench result (JSON keys are stable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MppiBench {
    /// Control cycles per second, full critic set on the local ESDF slice.
    pub hz: f64,
    /// Control cycles per second, peer problem.
    pub hz_simple: f64,
    pub samples: usize,
    pub time_steps: usize,
    /// Mean cycle time, full critics (ms).
    pub ms_full: f64,
    /// Mean cycle time, peer problem (ms).
    pub ms_simple: f64,
    /// Cycles timed per problem.
    pub cycles: usize,
    /// `hz` from the thread's on-CPU time (Linux schedstat), when available: the rate with the
    /// core to itself, robust to other load on a shared machine.
    pub hz_cpu: Option<f64>,
    /// `hz_simple` from on-CPU time.
    pub hz_simple_cpu: Option<f64>,
}

/// Bench options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchOptions {
    /// Minimum timed duration per problem.
    pub min_duration: Duration,
    /// Minimum timed cycles per problem.
    pub min_cycles: usize,
    pub seed: u64,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            min_duration: Duration::from_secs(2),
            min_cycles: 50,
            seed: 0,
        }
    }
}

/// Runs both problems on the calling thread and returns the rates.
pub fn bench_mppi(opts: &BenchOptions) -> MppiBench {
    let cfg = MppiConfig {
        regenerate_noises: true,
        ..MppiConfig::default()
    };
    let (samples, time_steps) = (cfg.batch_size, cfg.time_steps);

    // (a) Full critics: the paper's hall, robot 1.5 m before the first obstacle, driving; local
    // ESDF slice 5 m x 5 m at 0.05 m around it; the global path from the planner.
    let scene = IndoorScene::paper();
    let costmap = inflate(&scene.distance_map(0.05), 0.3, 0.8, 3.0);
    let path =
        plan(&costmap, (0.0, 0.0), (14.0, 0.0), &PlannerConfig::default()).unwrap_or_else(|e| {
            tracing::warn!("bench: planner failed ({e}); using a straight path");
            (0..=280).map(|i| (i as f64 * 0.05, 0.0)).collect()
        });
    let pose = Pose2D::new(2.0, 0.0, 0.0);
    let vel = Twist::new(0.5, 0.0, 0.0);
    let goal = scene.goal;
    let esdf = scene.local_distance_map(pose.x, pose.y, 5.0, 0.05);
    let mut full = Mppi::new(cfg.clone(), opts.seed);
    let inputs = MppiInputs {
        pose: &pose,
        velocity: &vel,
        path: &path,
        goal: &goal,
        esdf: Some(&esdf),
        costmap: None,
    };
    let (ms_full, cpu_full, n_full) = time_cycles(&mut full, &inputs, opts);

    // (b) Peer problem: 200 x 200 costmap at 0.05 m (10 m x 10 m) with the hall's obstacles,
    // goal 3 m ahead.
    let peer_scene = IndoorScene::paper();
    let window = peer_scene.distance_map_window([-3.0, -5.0], 0.05, 200, 200);
    let peer_map = inflate(&window, 0.3, 0.8, 3.0);
    let peer_goal = Pose2D::new(5.0, 0.0, 0.0);
    let mut simple = Mppi::new(MppiConfig::peer(), opts.seed);
    let peer_inputs = MppiInputs {
        pose: &pose,
        velocity: &vel,
        path: &[],
        goal: &peer_goal,
        esdf: None,
        costmap: Some(&peer_map),
    };
    let (ms_simple, cpu_simple, n_simple) = time_cycles(&mut simple, &peer_inputs, opts);

    MppiBench {
        hz: 1000.0 / ms_full,
        hz_simple: 1000.0 / ms_simple,
        samples,
        time_steps,
        ms_full,
        ms_simple,
        cycles: n_full.min(n_simple),
        hz_cpu: cpu_full.map(|ms| 1000.0 / ms),
        hz_simple_cpu: cpu_simple.map(|ms| 1000.0 / ms),
    }
}

/// This thread's on-CPU time in ns (Linux `/proc/thread-self/schedstat`), `None` elsewhere.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Mean wall ms per cycle (after 5 warm-up cycles), mean on-CPU ms, and the cycle count.
fn time_cycles(
    m: &mut Mppi,
    inputs: &MppiInputs<'_>,
    opts: &BenchOptions,
) -> (f64, Option<f64>, usize) {
    let mut sink = 0.0;
    for _ in 0..5 {
        sink += m.compute_with(inputs).vx;
    }
    let c0 = thread_cpu_ns();
    let t0 = Instant::now();
    let mut n = 0usize;
    while n < opts.min_cycles || t0.elapsed() < opts.min_duration {
        sink += m.compute_with(inputs).vx;
        n += 1;
    }
    let ms = t0.elapsed().as_secs_f64() * 1000.0 / n as f64;
    let cpu = match (c0, thread_cpu_ns()) {
        (Some(a), Some(b)) if b > a => Some((b - a) as f64 * 1e-6 / n as f64),
        _ => None,
    };
    tracing::debug!(sink, "bench sink");
    (ms, cpu, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_reports_rates_and_json_keys() {
        let r = bench_mppi(&BenchOptions {
            min_duration: Duration::from_millis(50),
            min_cycles: 3,
            seed: 1,
        });
        assert!(r.hz > 1.0 && r.hz_simple > 1.0, "{r:?}");
        assert_eq!((r.samples, r.time_steps), (2000, 56));
        let v = serde_json::to_value(&r).expect("json");
        for key in ["hz", "hz_simple", "samples", "time_steps"] {
            assert!(v.get(key).is_some(), "missing {key}");
        }
    }
}
