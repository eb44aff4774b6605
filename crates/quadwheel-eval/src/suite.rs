//! `quadwheel eval nav-suite`: the A-to-B evaluation over many worlds (generated or a folder of
//! world files), one [`crate::nav::eval_nav`] per world, summarised per world and overall with a
//! 95 % interval.

use serde::{Deserialize, Serialize};

use crate::nav::{NavEval, NavFailures};
use crate::nav_records::NavTrialRecord;
use quadwheel_tasks::recovery::wilson_ci95;

/// One world's row of the suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteWorld {
    /// The world's name.
    pub name: String,
    /// Its kind (`office`, `corridor`, `warehouse`, `clutter`, or `file` for a world file of
    /// unknown kind).
    pub kind: String,
    /// Length of the first plan of trial 0 (m).
    pub route_m: f64,
    /// Trials run.
    pub trials: usize,
    /// Fraction that reached B.
    pub success_rate: f64,
    /// Failures by cause.
    pub failures: NavFailures,
    /// Mean time of the successful trials (s; NaN if none).
    pub mean_time_s: f64,
    /// Localization RMSE over the world's trials (m).
    pub loc_rmse_m: f64,
    /// Trials in which the robot fell / falls recovered.
    pub falls: usize,
    /// Falls followed by a passed recovery test.
    pub recoveries: usize,
    /// Floor friction.
    pub friction: f64,
}

/// What `eval nav-suite --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavSuite {
    /// Trials over all worlds.
    pub trials: usize,
    /// Fraction that reached B.
    pub success_rate: f64,
    /// Wilson 95 % interval of `success_rate`.
    pub success_ci95: [f64; 2],
    /// Failures by cause, all worlds.
    pub failures: NavFailures,
    /// Mean time of the successful trials (s).
    pub mean_time_s: f64,
    /// Median over the worlds of their localization RMSE (m).
    pub median_loc_rmse_m: f64,
    /// Lowest per-world success rate.
    pub min_world_success_rate: f64,
    /// Whether each trial was pushed over once.
    pub push: bool,
    /// The pose source ("localizer_fused_odometry" or "localizer_fused").
    pub localization: String,
    /// One row per world.
    pub worlds: Vec<SuiteWorld>,
}

/// A world's row from its evaluation and its trials' records (in trial order).
pub fn suite_world(
    name: &str,
    kind: &str,
    friction: f64,
    e: &NavEval,
    records: &[NavTrialRecord],
) -> SuiteWorld {
    SuiteWorld {
        name: name.to_string(),
        kind: kind.to_string(),
        route_m: records
            .iter()
            .find(|t| t.trial == 0)
            .map_or(f64::NAN, |t| t.route_m),
        trials: e.trials,
        success_rate: e.success_rate,
        failures: e.failures,
        mean_time_s: e.mean_time_s,
        loc_rmse_m: e.loc_rmse_m,
        falls: e.falls,
        recoveries: e.recoveries,
        friction,
    }
}

/// The suite's summary of the worlds' rows (`rows` pairs a row with its trials' records, for the
/// successful trials' times).
pub fn summarise(
    rows: Vec<(SuiteWorld, &[NavTrialRecord])>,
    push: bool,
    localization: &str,
) -> NavSuite {
    let trials: usize = rows.iter().map(|(w, _)| w.trials).sum();
    let ok_times: Vec<f64> = rows
        .iter()
        .flat_map(|(_, r)| r.iter().filter(|t| t.success).map(|t| t.time_s))
        .collect();
    let ok = ok_times.len();
    let mut failures = NavFailures::default();
    for (w, _) in &rows {
        failures.collision += w.failures.collision;
        failures.timeout += w.failures.timeout;
        failures.fall_unrecovered += w.failures.fall_unrecovered;
        failures.localization_lost += w.failures.localization_lost;
        failures.no_plan += w.failures.no_plan;
        failures.sim_unstable += w.failures.sim_unstable;
    }
    let mut rmse: Vec<f64> = rows.iter().map(|(w, _)| w.loc_rmse_m).collect();
    rmse.sort_by(f64::total_cmp);
    let median = match rmse.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => rmse[n / 2],
        n => 0.5 * (rmse[n / 2 - 1] + rmse[n / 2]),
    };
    let worlds: Vec<SuiteWorld> = rows.into_iter().map(|(w, _)| w).collect();
    NavSuite {
        trials,
        success_rate: ok as f64 / trials.max(1) as f64,
        success_ci95: wilson_ci95(ok, trials),
        failures,
        mean_time_s: if ok == 0 {
            f64::NAN
        } else {
            ok_times.iter().sum::<f64>() / ok as f64
        },
        median_loc_rmse_m: median,
        min_world_success_rate: worlds
            .iter()
            .map(|w| w.success_rate)
            .fold(f64::INFINITY, f64::min),
        push,
        localization: localization.to_string(),
        worlds,
    }
}

/// The suite as a table (one line per world, then the overall line).
pub fn table(s: &NavSuite) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<22} {:<10} {:>7} {:>5} {:>8} {:>6} {:>6} {:>6} {:>6} {:>8} {:>9}",
        "world",
        "kind",
        "route m",
        "fric",
        "success",
        "coll",
        "tmout",
        "fall",
        "loc",
        "time s",
        "loc rmse"
    );
    for w in &s.worlds {
        let _ = writeln!(
            out,
            "{:<22} {:<10} {:>7.1} {:>5.2} {:>7.0}% {:>6} {:>6} {:>6} {:>6} {:>6} {:>7} {:>8.1} {:>7.1}cm",
            w.name,
            w.kind,
            w.route_m,
            w.friction,
            100.0 * w.success_rate,
            w.failures.collision,
            w.failures.timeout,
            w.failures.fall_unrecovered,
            w.failures.localization_lost,
            w.failures.no_plan,
            format!("{}/{}", w.falls, w.recoveries),
            w.mean_time_s,
            100.0 * w.loc_rmse_m
        );
    }
    let falls: usize = s.worlds.iter().map(|w| w.falls).sum();
    let up: usize = s.worlds.iter().map(|w| w.recoveries).sum();
    let _ = writeln!(
        out,
        "{} worlds, {} trials{} ({falls} fell, {up} stood up): success {:.1}% (95% CI {:.1}-{:.1}%), lowest world {:.0}%, \
         mean time {:.1} s, median loc RMSE {:.1} cm",
        s.worlds.len(),
        s.trials,
        if s.push { ", pushed" } else { "" },
        100.0 * s.success_rate,
        100.0 * s.success_ci95[0],
        100.0 * s.success_ci95[1],
        100.0 * s.min_world_success_rate,
        s.mean_time_s,
        100.0 * s.median_loc_rmse_m
    );
    let f = &s.failures;
    let _ = writeln!(
        out,
        "failures: collision {}, timeout {}, fall_unrecovered {}, localization_lost {}, no_plan {}, \
         sim_unstable {}",
        f.collision, f.timeout, f.fall_unrecovered, f.localization_lost, f.no_plan, f.sim_unstable
    );
    out
}
