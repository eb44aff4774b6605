//! The demo's report (issue 9, part 2): one navigation trial of the full stack drawn as four PNGs
//! (`route.png`, `velocity.png`, `modes.png`, `localization.png`) and summarised in `report.md`
//! and a self-contained `report.html` (the PNGs embedded as base64 data URIs, inline CSS, no
//! external resources: it opens from disk).
//!
//! Every file is written to a temp file in `dir` first and renamed onto its name.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use quadwheel_map::costmap::{INSCRIBED, LETHAL, UNKNOWN};
use quadwheel_map::Costmap2D;
use quadwheel_nav::Mode;
use quadwheel_robot::World;

use crate::mapbuild::EvalError;
use crate::nav::NavTrial;

/// The file names the report writes, in the order of [`DemoReport::files`].
pub const REPORT_FILES: [&str; 6] = [
    "route.png",
    "velocity.png",
    "modes.png",
    "localization.png",
    "report.md",
    "report.html",
];

/// What [`write_demo_report`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoReport {
    /// The files, in the order of [`REPORT_FILES`].
    pub files: Vec<PathBuf>,
}

/// Key numbers of one trial, as the report's first table shows them.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialNumbers {
    /// Distance driven along the true path (m).
    pub distance_m: f64,
    /// Transitions into RECOVER.
    pub falls: usize,
    /// Transitions out of RECOVER into a mode other than ABORTED.
    pub recoveries: usize,
    /// Times of the falls (s).
    pub fall_times_s: Vec<f64>,
}

impl TrialNumbers {
    /// Computes the numbers from a trial.
    pub fn of(trial: &NavTrial) -> Self {
        let mut prev = [trial.start[0], trial.start[1]];
        let mut distance_m = 0.0;
        for p in &trial.driven {
            distance_m += (p[0] - prev[0]).hypot(p[1] - prev[1]);
            prev = [p[0], p[1]];
        }
        let fall_times_s: Vec<f64> = trial
            .modes
            .iter()
            .filter(|m| m.to == Mode::Recover && m.from != Mode::Recover)
            .map(|m| m.time_s)
            .collect();
        let recoveries = trial
            .modes
            .iter()
            .filter(|m| m.from == Mode::Recover && !matches!(m.to, Mode::Recover | Mode::Aborted))
            .count();
        Self {
            distance_m,
            falls: fall_times_s.len(),
            recoveries,
            fall_times_s,
        }
    }
}

/// Mode bands over `[0, end_s]`: (mode, start s, end s); the trial starts in NAVIGATE.
pub fn mode_segments(trial: &NavTrial) -> Vec<(Mode, f64, f64)> {
    let end = trial
        .time_s
        .max(trial.modes.last().map_or(0.0, |m| m.time_s));
    let mut out = Vec::new();
    let (mut mode, mut since) = (trial.modes.first().map_or(Mode::Navigate, |m| m.from), 0.0);
    for m in &trial.modes {
        if m.time_s > since {
            out.push((mode, since, m.time_s));
        }
        mode = m.to;
        since = m.time_s.max(since);
    }
    if end > since {
        out.push((mode, since, end));
    }
    out
}

/// The colour of a mode in every plot.
pub fn mode_color(mode: Mode) -> RGBColor {
    match mode {
        Mode::Navigate => RGBColor(70, 170, 70),
        Mode::Recover => RGBColor(220, 50, 40),
        Mode::Relocalize => RGBColor(240, 150, 30),
        Mode::ClearCostmaps => RGBColor(150, 90, 200),
        Mode::Spin => RGBColor(60, 120, 220),
        Mode::Wait => RGBColor(150, 150, 150),
        Mode::BackUp => RGBColor(140, 90, 50),
        Mode::Succeeded => RGBColor(0, 100, 0),
        Mode::Aborted => RGBColor(0, 0, 0),
    }
}

fn hex(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// [`quadwheel_robot::fsutil::write_atomic`] with the error naming `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    quadwheel_robot::fsutil::write_atomic(path, bytes).map_err(|e| EvalError::io(path, e))
}

use crate::plot::Area;

/// Draws into a temp PNG and renames it onto `path` ([`crate::plot::draw_png`]).
fn draw_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), String>,
) -> Result<(), EvalError> {
    crate::plot::draw_png(path, size, draw).map_err(|e| match e {
        crate::plot::PlotError::Io { path, source } => EvalError::Io { path, source },
        crate::plot::PlotError::Draw { path, msg } => EvalError::Output {
            path,
            msg: format!("report plot: {msg}"),
        },
    })
}

fn s(e: &dyn std::fmt::Display) -> String {
    e.to_string()
}

/// Times of the `driven` / `estimated` samples: the velocity record's when it matches, else
/// spread evenly over the trial.
fn sample_times(trial: &NavTrial) -> Vec<f64> {
    let n = trial.driven.len();
    if trial.velocity.len() == n {
        trial.velocity.iter().map(|v| v.0).collect()
    } else {
        (0..n)
            .map(|i| (i + 1) as f64 / n.max(1) as f64 * trial.time_s)
            .collect()
    }
}

/// True pose (x, y) nearest in time to `t`.
fn pose_at(trial: &NavTrial, times: &[f64], t: f64) -> (f64, f64) {
    times
        .iter()
        .zip(&trial.driven)
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map_or((trial.start[0], trial.start[1]), |(_, p)| (p[0], p[1]))
}

fn cost_color(c: u8) -> RGBColor {
    match c {
        UNKNOWN => RGBColor(205, 205, 215),
        LETHAL => RGBColor(40, 40, 40),
        INSCRIBED => RGBColor(95, 95, 95),
        c => {
            let v = (245.0 - f64::from(c) / 252.0 * 125.0) as u8;
            RGBColor(v, v, v)
        }
    }
}

fn box_corners(b: &quadwheel_robot::WorldBox) -> Vec<(f64, f64)> {
    let (sn, cs) = b.yaw.sin_cos();
    let (hx, hy) = (b.size[0] / 2.0, b.size[1] / 2.0);
    [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy), (hx, hy)]
        .iter()
        .map(|&(lx, ly)| {
            (
                b.center[0] + cs * lx - sn * ly,
                b.center[1] + sn * lx + cs * ly,
            )
        })
        .collect()
}

fn draw_route(
    path: &Path,
    world: &World,
    cm: &Costmap2D,
    trial: &NavTrial,
    nums: &TrialNumbers,
) -> Result<(), EvalError> {
    // Extent: the costmap, A, B and every path point.
    let (mut x0, mut x1) = (cm.origin[0], cm.origin[0] + cm.width as f64 * cm.resolution);
    let (mut y0, mut y1) = (
        cm.origin[1],
        cm.origin[1] + cm.height as f64 * cm.resolution,
    );
    let pts = trial
        .driven
        .iter()
        .chain(&trial.estimated)
        .map(|p| (p[0], p[1]))
        .chain(trial.first_plan.iter().copied())
        .chain(trial.last_plan.iter().copied())
        .chain([(world.start.x, world.start.y), (world.goal.x, world.goal.y)]);
    for (x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        (x0, x1, y0, y1) = (
            x0.min(x - 0.3),
            x1.max(x + 0.3),
            y0.min(y - 0.3),
            y1.max(y + 0.3),
        );
    }
    if x1 - x0 < 1.0 || y1 - y0 < 1.0 {
        (x0, x1, y0, y1) = (x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0);
    }
    let plot_w = 1300.0;
    let plot_h = (plot_w * (y1 - y0) / (x1 - x0)).clamp(250.0, 1300.0);
    let size = (1400u32, (plot_h + 110.0) as u32);
    let times = sample_times(trial);
    let falls: Vec<(f64, f64)> = nums
        .fall_times_s
        .iter()
        .map(|&t| pose_at(trial, &times, t))
        .collect();
    let push = trial.pushed_at_s.map(|t| pose_at(trial, &times, t));
    let caption = format!(
        "{}: route ({}, {:.1} s, {:.1} m driven)",
        world.name,
        if trial.success {
            "goal reached"
        } else {
            "goal NOT reached"
        },
        trial.time_s,
        nums.distance_m
    );
    draw_png(path, size, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| s(&e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()
            .map_err(|e| s(&e))?;
        // The prior map's costmap as a grey image (free cells stay white).
        let r = cm.resolution;
        chart
            .draw_series((0..cm.height).flat_map(|cy| {
                (0..cm.width).filter_map(move |cx| {
                    let c = cm.data[cy * cm.width + cx];
                    (c != 0).then(|| {
                        let (x, y) = (cm.origin[0] + cx as f64 * r, cm.origin[1] + cy as f64 * r);
                        Rectangle::new([(x, y), (x + r, y + r)], cost_color(c).filled())
                    })
                })
            }))
            .map_err(|e| s(&e))?;
        // World boxes outlined.
        let mut first_prior = true;
        let mut first_live = true;
        for b in &world.boxes {
            let color = if b.in_prior_map {
                RGBColor(20, 60, 200)
            } else {
                RGBColor(200, 0, 200)
            };
            let series = chart
                .draw_series(LineSeries::new(box_corners(b), color.stroke_width(2)))
                .map_err(|e| s(&e))?;
            let first = if b.in_prior_map {
                &mut first_prior
            } else {
                &mut first_live
            };
            if std::mem::take(first) {
                series
                    .label(if b.in_prior_map {
                        "obstacle (world box)"
                    } else {
                        "obstacle not in the prior map"
                    })
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.stroke_width(2))
                    });
            }
        }
        let line = |pts: Vec<(f64, f64)>, color: RGBColor, w: u32, label: &str| {
            (pts, color, w, label.to_string())
        };
        let mut lines = vec![line(
            trial.first_plan.clone(),
            RGBColor(30, 120, 255),
            2,
            "planned path (first)",
        )];
        if trial.last_plan != trial.first_plan && !trial.last_plan.is_empty() {
            lines.push(line(
                trial.last_plan.clone(),
                RGBColor(0, 190, 210),
                2,
                "planned path (last)",
            ));
        }
        let start = (trial.start[0], trial.start[1]);
        lines.push(line(
            std::iter::once(start)
                .chain(trial.driven.iter().map(|p| (p[0], p[1])))
                .collect(),
            RGBColor(0, 140, 0),
            3,
            "driven (true) path",
        ));
        lines.push(line(
            trial.estimated.iter().map(|p| (p[0], p[1])).collect(),
            RGBColor(255, 130, 0),
            1,
            "estimated path",
        ));
        for (pts, color, w, label) in lines {
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(w)))
                .map_err(|e| s(&e))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(w.max(2)))
                });
        }
        let font = ("sans-serif", 18).into_font();
        for (p, name, color) in [
            ((world.start.x, world.start.y), "A", RGBColor(30, 120, 255)),
            ((world.goal.x, world.goal.y), "B", RGBColor(200, 0, 0)),
        ] {
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(p)
                        + Circle::new((0, 0), 8, color.filled())
                        + Text::new(name, (10, -22), font.clone()),
                ))
                .map_err(|e| s(&e))?;
        }
        if let Some(p) = push {
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(p)
                        + TriangleMarker::new((0, 0), 9, RGBColor(200, 0, 200).filled())
                        + Text::new("push", (10, 6), font.clone()),
                ))
                .map_err(|e| s(&e))?
                .label("push")
                .legend(|(x, y)| {
                    TriangleMarker::new((x + 10, y), 6, RGBColor(200, 0, 200).filled())
                });
        }
        if !falls.is_empty() {
            chart
                .draw_series(falls.iter().map(|&p| {
                    EmptyElement::at(p)
                        + Cross::new((0, 0), 10, RED.stroke_width(4))
                        + Text::new("fall", (12, -24), font.clone())
                }))
                .map_err(|e| s(&e))?
                .label("fall (into RECOVER)")
                .legend(|(x, y)| Cross::new((x + 10, y), 6, RED.stroke_width(3)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| s(&e))?;
        Ok(())
    })
}

/// Light mode bands (all but NAVIGATE) behind a time plot.
fn mode_band_rects(segs: &[(Mode, f64, f64)], lo: f64, hi: f64) -> Vec<Rectangle<(f64, f64)>> {
    segs.iter()
        .filter(|(m, _, _)| *m != Mode::Navigate)
        .map(|&(m, a, b)| Rectangle::new([(a, lo), (b, hi)], mode_color(m).mix(0.18).filled()))
        .collect()
}

fn finite_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(0.05);
    (lo - pad, hi + pad)
}

fn draw_velocity(
    path: &Path,
    trial: &NavTrial,
    segs: &[(Mode, f64, f64)],
) -> Result<(), EvalError> {
    let t_end = trial.time_s.max(1e-3);
    draw_png(path, (1200, 900), |root| {
        let root = root
            .titled(
                "commanded vs measured base velocity (shaded: modes other than NAVIGATE)",
                ("sans-serif", 20),
            )
            .map_err(|e| s(&e))?;
        let panels = root.split_evenly((3, 1));
        for (k, (area, (name, unit))) in panels
            .iter()
            .zip([("vx", "m/s"), ("vy", "m/s"), ("wz", "rad/s")])
            .enumerate()
        {
            let (lo, hi) = finite_range(trial.velocity.iter().flat_map(|v| [v.1[k], v.2[k]]));
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(|e| s(&e))?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(format!("{name} ({unit})"))
                .draw()
                .map_err(|e| s(&e))?;
            chart
                .draw_series(mode_band_rects(segs, lo, hi))
                .map_err(|e| s(&e))?;
            if trial.velocity.is_empty() {
                chart
                    .draw_series(std::iter::once(Text::new(
                        "no velocity recorded",
                        (0.4 * t_end, 0.5 * (lo + hi)),
                        ("sans-serif", 18).into_font(),
                    )))
                    .map_err(|e| s(&e))?;
                continue;
            }
            chart
                .draw_series(LineSeries::new(
                    trial.velocity.iter().map(|v| (v.0, v.1[k])),
                    BLUE.stroke_width(2),
                ))
                .map_err(|e| s(&e))?
                .label(format!("commanded {name}"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            chart
                .draw_series(LineSeries::new(
                    trial.velocity.iter().map(|v| (v.0, v.2[k])),
                    RED.stroke_width(1),
                ))
                .map_err(|e| s(&e))?
                .label(format!("measured {name}"))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| s(&e))?;
        }
        Ok(())
    })
}

fn draw_modes(path: &Path, trial: &NavTrial, segs: &[(Mode, f64, f64)]) -> Result<(), EvalError> {
    let t_end = trial.time_s.max(1e-3);
    let mut present: Vec<Mode> = Vec::new();
    for (m, _, _) in segs {
        if !present.contains(m) {
            present.push(*m);
        }
    }
    let min_w = 0.004 * t_end;
    // NAVIGATE first, so the other (usually short) modes are drawn over it.
    present.sort_by_key(|m| *m != Mode::Navigate);
    draw_png(path, (1200, 300), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("supervisor mode timeline", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(20)
            .build_cartesian_2d(0.0..t_end, 0.0..1.0)
            .map_err(|e| s(&e))?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .x_desc("time (s)")
            .draw()
            .map_err(|e| s(&e))?;
        for m in present {
            let c = mode_color(m);
            chart
                .draw_series(
                    segs.iter()
                        .filter(|(mm, _, _)| *mm == m)
                        // At least 0.4 % of the axis wide, so a short RECOVER stays visible.
                        .map(|&(_, a, b)| {
                            let b = b.max(a + min_w);
                            Rectangle::new([(a, 0.15), (b, 0.55)], c.filled())
                        }),
                )
                .map_err(|e| s(&e))?
                .label(m.to_string())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.filled()));
        }
        for tr in &trial.modes {
            chart
                .draw_series(LineSeries::new(
                    [(tr.time_s, 0.1), (tr.time_s, 0.6)],
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| s(&e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperMiddle)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| s(&e))?;
        Ok(())
    })
}

fn draw_localization(
    path: &Path,
    trial: &NavTrial,
    segs: &[(Mode, f64, f64)],
) -> Result<(), EvalError> {
    let t_end = trial.time_s.max(1e-3);
    let hi = trial
        .loc_error
        .iter()
        .map(|e| e[1])
        .filter(|v| v.is_finite())
        .fold(trial.loc_rmse_m, f64::max)
        .max(0.05)
        * 1.1;
    let caption = format!(
        "localization error (fused depth + IMU vs truth): RMSE {:.3} m, max after 1 s {:.3} m",
        trial.loc_rmse_m, trial.loc_max_error_m
    );
    draw_png(path, (1200, 420), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, 0.0..hi)
            .map_err(|e| s(&e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("translation error (m)")
            .draw()
            .map_err(|e| s(&e))?;
        chart
            .draw_series(mode_band_rects(segs, 0.0, hi))
            .map_err(|e| s(&e))?;
        chart
            .draw_series(LineSeries::new(
                trial
                    .loc_error
                    .iter()
                    .filter(|e| e[1].is_finite())
                    .map(|e| (e[0], e[1])),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| s(&e))?
            .label("error per depth frame")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        if trial.loc_rmse_m.is_finite() {
            chart
                .draw_series(DashedLineSeries::new(
                    [(0.0, trial.loc_rmse_m), (t_end, trial.loc_rmse_m)],
                    8,
                    5,
                    BLACK.stroke_width(1),
                ))
                .map_err(|e| s(&e))?
                .label("RMSE")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
        }
        if let Some(tp) = trial.pushed_at_s {
            let c = RGBColor(200, 0, 200);
            chart
                .draw_series(LineSeries::new([(tp, 0.0), (tp, hi)], c.stroke_width(2)))
                .map_err(|e| s(&e))?
                .label("push")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| s(&e))?;
        Ok(())
    })
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64_encode(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(A[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// `summary` flattened to (dotted key, value text) rows.
fn flatten_summary(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_summary(&key, v, out);
            }
        }
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        serde_json::Value::Number(n) => out.push((
            prefix.to_string(),
            match n.as_f64() {
                Some(f) if n.is_f64() => format!("{f:.4}"),
                _ => n.to_string(),
            },
        )),
        serde_json::Value::Null => {}
        other => {
            let mut t = other.to_string();
            if t.len() > 200 {
                let cut = (0..=200)
                    .rev()
                    .find(|&i| t.is_char_boundary(i))
                    .unwrap_or(0);
                t.truncate(cut);
                t.push_str("...");
            }
            out.push((prefix.to_string(), t));
        }
    }
}

fn fmt_opt(v: Option<f64>, unit: &str) -> String {
    v.map_or("none".into(), |v| format!("{v:.2} {unit}"))
}

/// The key-number rows of the report.
fn key_rows(trial: &NavTrial, nums: &TrialNumbers) -> Vec<(String, String)> {
    let result = if trial.success {
        "goal reached".to_string()
    } else {
        format!(
            "failed ({})",
            trial.failure.map_or("unknown".to_string(), |f| {
                serde_json::to_value(f)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_else(|| format!("{f:?}"))
            })
        )
    };
    vec![
        ("result".into(), result),
        ("time".into(), format!("{:.2} s", trial.time_s)),
        (
            "distance driven".into(),
            format!("{:.2} m", nums.distance_m),
        ),
        (
            "final distance to B".into(),
            format!("{:.3} m", trial.final_distance_m),
        ),
        ("push at".into(), fmt_opt(trial.pushed_at_s, "s")),
        ("falls".into(), nums.falls.to_string()),
        ("recoveries".into(), nums.recoveries.to_string()),
        (
            "localization RMSE".into(),
            format!("{:.3} m", trial.loc_rmse_m),
        ),
        (
            "localization max error (after 1 s)".into(),
            format!("{:.3} m", trial.loc_max_error_m),
        ),
        (
            "localization losses / relocalisations".into(),
            format!("{} / {}", trial.loc_losses, trial.loc_relocalizations),
        ),
        ("global plans".into(), trial.replans.to_string()),
        (
            "MPPI compute (mean)".into(),
            format!("{:.2} ms", trial.mppi_ms),
        ),
    ]
}

const CAPTIONS: [&str; 4] = [
    "Route on the prior map's 2D costmap (grey: inflated cost, dark: lethal, blue-grey: unknown), \
     world boxes outlined, planned / driven / estimated paths, A, B, push and fall.",
    "Commanded (MPPI, through the velocity tracker) vs measured (true body-frame) velocity.",
    "Supervisor mode timeline.",
    "Localization translation error per depth frame.",
];

fn render_md(
    world: &World,
    trial: &NavTrial,
    keys: &[(String, String)],
    summary: &[(String, String)],
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# quadwheel demo report: {}\n", md_escape(&world.name));
    let _ = writeln!(md, "## Key numbers\n\n| quantity | value |\n|---|---|");
    for (k, v) in keys {
        let _ = writeln!(md, "| {} | {} |", md_escape(k), md_escape(v));
    }
    if !summary.is_empty() {
        let _ = writeln!(md, "\n## Summary\n\n| key | value |\n|---|---|");
        for (k, v) in summary {
            let _ = writeln!(md, "| {} | {} |", md_escape(k), md_escape(v));
        }
    }
    let _ = writeln!(md, "\n## Plots\n");
    for (f, c) in REPORT_FILES[..4].iter().zip(CAPTIONS) {
        let _ = writeln!(md, "![{f}]({f})\n\n*{c}*\n");
    }
    let _ = writeln!(md, "## Mode transitions\n");
    if trial.modes.is_empty() {
        let _ = writeln!(md, "None (NAVIGATE throughout).");
    } else {
        let _ = writeln!(md, "| time (s) | from | to | reason |\n|---|---|---|---|");
        for m in &trial.modes {
            let _ = writeln!(
                md,
                "| {:.2} | {} | {} | {} |",
                m.time_s,
                m.from,
                m.to,
                md_escape(&m.reason)
            );
        }
    }
    md
}

const CSS: &str =
    "body{font-family:'DejaVu Sans',Arial,sans-serif;max-width:1240px;margin:24px auto;\
padding:0 16px;color:#222;background:#fff}h1{font-size:1.6em;border-bottom:2px solid #ccc;\
padding-bottom:6px}h2{font-size:1.25em;margin-top:1.6em}table{border-collapse:collapse;\
margin:8px 0}td,th{border:1px solid #bbb;padding:4px 10px;text-align:left;font-size:0.95em}\
th{background:#eee}tr:nth-child(even) td{background:#f8f8f8}.ok{color:#060;font-weight:bold}\
.fail{color:#b00;font-weight:bold}figure{margin:12px 0 24px 0}figure img{max-width:100%;\
border:1px solid #ddd}figcaption{font-size:0.9em;color:#555;margin-top:4px}\
.swatch{display:inline-block;width:12px;height:12px;margin-right:6px;vertical-align:middle;\
border:1px solid #555}.grid{display:flex;gap:32px;flex-wrap:wrap}";

fn render_html(
    world: &World,
    trial: &NavTrial,
    keys: &[(String, String)],
    summary: &[(String, String)],
    pngs: &[Vec<u8>],
) -> String {
    let mut h = String::new();
    let title = format!("quadwheel demo report: {}", html_escape(&world.name));
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{title}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{title}</h1>\n"
    );
    let _ = write!(
        h,
        "<div class=\"grid\">\n<div>\n<h2>Key numbers</h2>\n<table>\n"
    );
    for (i, (k, v)) in keys.iter().enumerate() {
        let class = match (i, trial.success) {
            (0, true) => " class=\"ok\"",
            (0, false) => " class=\"fail\"",
            _ => "",
        };
        let _ = writeln!(
            h,
            "<tr><th>{}</th><td{class}>{}</td></tr>",
            html_escape(k),
            html_escape(v)
        );
    }
    h.push_str("</table>\n</div>\n");
    if !summary.is_empty() {
        h.push_str("<div>\n<h2>Summary</h2>\n<table>\n");
        for (k, v) in summary {
            let _ = writeln!(
                h,
                "<tr><th>{}</th><td>{}</td></tr>",
                html_escape(k),
                html_escape(v)
            );
        }
        h.push_str("</table>\n</div>\n");
    }
    h.push_str("</div>\n<h2>Plots</h2>\n");
    for ((f, c), bytes) in REPORT_FILES[..4].iter().zip(CAPTIONS).zip(pngs) {
        let _ = writeln!(
            h,
            "<figure><img alt=\"{f}\" src=\"data:image/png;base64,{}\">\
             <figcaption>{}</figcaption></figure>",
            base64_encode(bytes),
            html_escape(c)
        );
    }
    h.push_str("<h2>Mode transitions</h2>\n");
    if trial.modes.is_empty() {
        h.push_str("<p>None (NAVIGATE throughout).</p>\n");
    } else {
        let _ = write!(
            h,
            "<table>\n<tr><th>time (s)</th><th>from</th><th>to</th><th>reason</th></tr>\n"
        );
        let cell = |m: Mode| {
            format!(
                "<td><span class=\"swatch\" style=\"background:{}\"></span>{m}</td>",
                hex(mode_color(m))
            )
        };
        for m in &trial.modes {
            let _ = writeln!(
                h,
                "<tr><td>{:.2}</td>{}{}<td>{}</td></tr>",
                m.time_s,
                cell(m.from),
                cell(m.to),
                html_escape(&m.reason)
            );
        }
        h.push_str("</table>\n");
    }
    h.push_str("</body>\n</html>\n");
    h
}

/// Writes the demo report of one navigation `trial` on `world` into `dir` (created if needed):
/// `route.png` (drawn on `costmap`, the prior map's global costmap, e.g.
/// `VoxelMap::global_costmap()`), `velocity.png`, `modes.png`, `localization.png`, `report.md`
/// (images linked by relative name) and `report.html` (self-contained). `summary` (any JSON; an
/// object is flattened to dotted keys) is shown as a table next to the trial's own key numbers.
pub fn write_demo_report(
    dir: &Path,
    world: &World,
    costmap: &Costmap2D,
    trial: &NavTrial,
    summary: &serde_json::Value,
) -> Result<DemoReport, EvalError> {
    std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, e))?;
    let files: Vec<PathBuf> = REPORT_FILES.iter().map(|f| dir.join(f)).collect();
    let nums = TrialNumbers::of(trial);
    let segs = mode_segments(trial);
    draw_route(&files[0], world, costmap, trial, &nums)?;
    draw_velocity(&files[1], trial, &segs)?;
    draw_modes(&files[2], trial, &segs)?;
    draw_localization(&files[3], trial, &segs)?;
    let pngs = files[..4]
        .iter()
        .map(|p| std::fs::read(p).map_err(|e| EvalError::io(p, e)))
        .collect::<Result<Vec<_>, _>>()?;
    let keys = key_rows(trial, &nums);
    let mut sum = Vec::new();
    flatten_summary("", summary, &mut sum);
    write_atomic(&files[4], render_md(world, trial, &keys, &sum).as_bytes())?;
    write_atomic(
        &files[5],
        render_html(world, trial, &keys, &sum, &pngs).as_bytes(),
    )?;
    tracing::info!(dir = %dir.display(), "demo report written");
    Ok(DemoReport { files })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64_encode(i.as_bytes()), o);
        }
    }
}
