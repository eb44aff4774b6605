//! Plots (PNG, plotters' bitmap backend). Text uses DejaVu Sans from the system's fonts.

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// Registers the sans-serif font once; plots without a font would fail to draw their labels.
pub fn ensure_font() {
    quadwheel_eval::plot::ensure_plot_font();
}

/// Reads a CSV written by the trainer into (header, rows); empty cells become NaN.
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(|s| s.to_string())
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    Ok((header, rows))
}

/// Learning curves: mean reward, success rate and episode length against iteration.
pub fn learning_curves(csv: &Path, png: &Path, title: &str) -> Result<()> {
    ensure_font();
    let (header, rows) = read_csv(csv)?;
    let col = |name: &str| header.iter().position(|h| h == name);
    let it = col("iteration").context("no iteration column")?;
    let panels: Vec<(&str, usize)> = ["mean_reward", "success_rate", "mean_episode_length"]
        .iter()
        .filter_map(|n| col(n).map(|c| (*n, c)))
        .collect();
    let tmp = png.with_extension("png.tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (900, 300 * panels.len() as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((panels.len(), 1));
        for ((name, c), area) in panels.iter().zip(areas.iter()) {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|r| Some((*r.get(it)?, *r.get(*c)?)))
                .filter(|p| p.1.is_finite())
                .collect();
            let (x0, x1) = (
                pts.first().map_or(0.0, |p| p.0),
                pts.last().map_or(1.0, |p| p.0).max(1.0),
            );
            let (mut y0, mut y1) = pts
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.1), b.max(p.1))
                });
            if !y0.is_finite() {
                (y0, y1) = (0.0, 1.0);
            }
            if y1 - y0 < 1e-9 {
                y1 = y0 + 1.0;
            }
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{title}: {name}"), ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            chart.configure_mesh().x_desc("iteration").draw()?;
            chart.draw_series(LineSeries::new(pts, &BLUE))?;
        }
        root.present()?;
    }
    std::fs::rename(&tmp, png).with_context(|| format!("writing {}", png.display()))?;
    Ok(())
}
