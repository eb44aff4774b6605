//! A navigation trial as a record (what a sharded `eval nav` / `eval nav-suite` prints) and the
//! one summary of a run's records: [`crate::nav::eval_nav`] and `quadwheel merge` both summarise
//! with [`summarise_nav`], so a merged run's figures are an unsharded run's, bit for bit.

use serde::{Deserialize, Serialize};

use crate::nav::{FailureCause, NavEval, NavFailures, NavTrial, NavTrialSummary};
use quadwheel_nav::Mode;
use quadwheel_tasks::shard::nan_null;

/// What the summary and the tables need of one trial ([`NavTrial`] without its trajectories; NaN
/// is `null` in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NavTrialRecord {
    /// Trial index (its seed's).
    pub trial: usize,
    pub success: bool,
    pub failure: Option<FailureCause>,
    #[serde(with = "nan_null")]
    pub time_s: f64,
    /// Length of the first plan (m).
    #[serde(with = "nan_null")]
    pub route_m: f64,
    /// True distance to B at the end (m).
    #[serde(with = "nan_null")]
    pub final_distance_m: f64,
    pub pushed_at_s: Option<f64>,
    /// The robot fell (the supervisor entered RECOVER).
    pub fell: bool,
    pub recovered: bool,
    pub stood_up_at_s: Option<f64>,
    pub relocalized_at_s: Option<f64>,
    #[serde(with = "nan_null")]
    pub loc_rmse_m: f64,
    #[serde(with = "nan_null")]
    pub loc_max_error_m: f64,
    pub loc_losses: usize,
    pub loc_relocalizations: usize,
    pub odometry_applied_refused: [usize; 2],
    /// Mean MPPI compute time (ms; wall clock, so it differs run to run).
    #[serde(with = "nan_null")]
    pub mppi_ms: f64,
}

impl NavTrialRecord {
    /// The record of `r`.
    pub fn of(r: &NavTrial) -> Self {
        let s = NavTrialSummary::of(r);
        Self {
            trial: r.trial,
            success: r.success,
            failure: r.failure,
            time_s: r.time_s,
            route_m: r.route_m,
            final_distance_m: r.final_distance_m,
            pushed_at_s: r.pushed_at_s,
            fell: r.modes.iter().any(|m| m.to == Mode::Recover),
            recovered: r.recovered,
            stood_up_at_s: s.stood_up_at_s,
            relocalized_at_s: s.relocalized_at_s,
            loc_rmse_m: r.loc_rmse_m,
            loc_max_error_m: r.loc_max_error_m,
            loc_losses: r.loc_losses,
            loc_relocalizations: r.loc_relocalizations,
            odometry_applied_refused: r.odometry_applied_refused,
            mppi_ms: r.mppi_ms,
        }
    }

    /// The trial's line of [`NavEval::trial_summaries`].
    pub fn summary(&self) -> NavTrialSummary {
        NavTrialSummary {
            trial: self.trial,
            success: self.success,
            failure: self.failure,
            time_s: self.time_s,
            pushed_at_s: self.pushed_at_s,
            recovered: self.recovered,
            stood_up_at_s: self.stood_up_at_s,
            relocalized_at_s: self.relocalized_at_s,
            loc_rmse_m: self.loc_rmse_m,
            loc_max_error_m: self.loc_max_error_m,
            loc_losses: self.loc_losses,
            loc_relocalizations: self.loc_relocalizations,
            odometry_applied_refused: self.odometry_applied_refused,
        }
    }
}

/// The pose source's name in [`NavEval::localization`].
pub fn localization_name(odometry_enabled: bool) -> &'static str {
    if odometry_enabled {
        "localizer_fused_odometry"
    } else {
        "localizer_fused"
    }
}

/// The evaluation of the trials `records` (in trial order; `per_trial` left empty).
pub fn summarise_nav(records: &[NavTrialRecord], push: bool, localization: &str) -> NavEval {
    let ok: Vec<f64> = records
        .iter()
        .filter(|r| r.success)
        .map(|r| r.time_s)
        .collect();
    let mut failures = NavFailures::default();
    for r in records {
        match r.failure {
            Some(FailureCause::Collision) => failures.collision += 1,
            Some(FailureCause::Timeout) => failures.timeout += 1,
            Some(FailureCause::FallUnrecovered) => failures.fall_unrecovered += 1,
            Some(FailureCause::LocalizationLost) => failures.localization_lost += 1,
            Some(FailureCause::NoPlan) => failures.no_plan += 1,
            Some(FailureCause::SimUnstable) => failures.sim_unstable += 1,
            None => {}
        }
    }
    let n = records.len().max(1) as f64;
    NavEval {
        trials: records.len(),
        success_rate: ok.len() as f64 / n,
        mean_time_s: if ok.is_empty() {
            f64::NAN
        } else {
            ok.iter().sum::<f64>() / ok.len() as f64
        },
        failures,
        push,
        falls: records.iter().filter(|r| r.fell).count(),
        recoveries: records.iter().filter(|r| r.recovered).count(),
        localization: localization.to_string(),
        loc_rmse_m: (records.iter().map(|r| r.loc_rmse_m.powi(2)).sum::<f64>() / n).sqrt(),
        mppi_ms: records.iter().map(|r| r.mppi_ms).sum::<f64>() / n,
        trial_summaries: records.iter().map(NavTrialRecord::summary).collect(),
        per_trial: Vec::new(),
    }
}
