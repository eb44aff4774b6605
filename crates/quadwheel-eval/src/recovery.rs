//! Plot of the recovery evaluation (`quadwheel eval recovery --plot F`).

use crate::plot::{draw_png, PlotError};
use plotters::prelude::*;
use quadwheel_tasks::recovery::RecoveryEvalRow;
use std::path::Path;

/// The share of each terrain's trials that has passed the success test by time t after the policy's
/// release, t over the trial (`episode_s`): the curve's end is the success rate, its rise the speed,
/// and the gap between mean and median the tail of slow successes.
pub fn write_time_to_success_plot(
    rows: &[RecoveryEvalRow],
    episode_s: f64,
    path: &Path,
) -> Result<(), PlotError> {
    let colors = [
        RED,
        BLUE,
        RGBColor(0, 150, 60),
        RGBColor(120, 60, 160),
        BLACK,
    ];
    draw_png(path, (900, 560), |root| {
        let s = |e: &dyn std::fmt::Display| e.to_string();
        let mut chart = ChartBuilder::on(root)
            .caption(
                "fall recovery: share of trials recovered by time t",
                ("sans-serif", 20),
            )
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..episode_s, 0.0..1.0)
            .map_err(|e| s(&e))?;
        chart
            .configure_mesh()
            .x_desc("time since the policy's release (s)")
            .y_desc("recovered (share of trials)")
            .draw()
            .map_err(|e| s(&e))?;
        for (r, &color) in rows.iter().zip(colors.iter().cycle()) {
            if r.trials == 0 {
                continue;
            }
            let n = r.trials as f64;
            let mut pts = vec![(0.0, 0.0)];
            for (k, &t) in r.success_times_s.iter().enumerate() {
                pts.push((t, k as f64 / n));
                pts.push((t, (k + 1) as f64 / n));
            }
            pts.push((episode_s, r.success_times_s.len() as f64 / n));
            let label = format!(
                "{} ({} trials): {:.1} %, mean {:.2} s, median {:.2} s",
                r.terrain,
                r.trials,
                100.0 * r.success_rate,
                r.mean_time_s,
                r.median_time_s
            );
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|e| s(&e))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| s(&e))?;
        Ok(())
    })
}
