//! One recording at a glance (`wristemg inspect RECORDING --plot`): the raw EMG channels,
//! their envelope, the force and the labels over time, with the quirks marked.

use super::timecourse::gesture_label;
use super::{
    Area, FigureSummary, LegendEntry, PanelSummary, Swatch, draw_err, draw_legend, draw_lines,
    draw_marker, font, legend_layout, plot_rect, render, title_lines,
};
use crate::ReportError;
use crate::layout::{AXIS_PX, MARGIN, TICK_PX, figure_width, line_height, text_width, wrap};
use crate::palette::{self, Marker};
use plotters::prelude::*;
use std::path::Path;
use wristemg_core::{EmgUnit, Gesture, Recording};
use wristemg_pipeline::config::PreprocessConfig;

/// Chart heights, SVG px.
const EMG_H: f64 = 420.0;
const ENV_H: f64 = 420.0;
const FORCE_H: f64 = 200.0;
const LABEL_H: f64 = 170.0;
/// Most points drawn per channel: longer recordings are reduced to the minimum and maximum
/// of each of this many / 2 time bins, which keeps every peak visible.
const MAX_POINTS: usize = 2400;

/// A time gap is a step between timestamps above this many times the median step.
const GAP_FACTOR: f64 = 3.0;

/// The time of each sample, s: the recorded timestamps or the nominal rate.
fn times(rec: &Recording) -> Vec<f64> {
    match &rec.time_s {
        Some(t) if t.len() == rec.len() => t.clone(),
        _ => (0..rec.len()).map(|i| i as f64 / rec.rate_hz).collect(),
    }
}

/// Gaps in the timestamps: (start, end) times of each step above 3 × the median step.
pub fn time_gaps(t: &[f64]) -> Vec<(f64, f64)> {
    let mut steps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if steps.is_empty() {
        return Vec::new();
    }
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    t.windows(2)
        .filter(|w| w[1] - w[0] > GAP_FACTOR * median)
        .map(|w| (w[0], w[1]))
        .collect()
}

/// Reduces `(t, y)` to at most [`MAX_POINTS`] points: per time bin, its minimum and its
/// maximum, in time order.
fn reduce(t: &[f64], y: impl Fn(usize) -> f64) -> Vec<(f64, f64)> {
    let n = t.len();
    if n <= MAX_POINTS {
        return (0..n).map(|i| (t[i], y(i))).collect();
    }
    let bins = MAX_POINTS / 2;
    let mut out = Vec::with_capacity(MAX_POINTS);
    for b in 0..bins {
        let (lo, hi) = (b * n / bins, ((b + 1) * n / bins).max(b * n / bins + 1));
        let (mut imin, mut imax) = (lo, lo);
        for i in lo..hi {
            if y(i) < y(imin) {
                imin = i;
            }
            if y(i) > y(imax) {
                imax = i;
            }
        }
        let (a, b) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push((t[a], y(a)));
        if b != a {
            out.push((t[b], y(b)));
        }
    }
    out
}

/// Draws one recording to `path` (SVG or PNG by extension), page wide: the raw EMG, one
/// row per channel; the envelope (rectified, low-passed forward and backward with `cfg`'s
/// envelope filter), one row per channel on one common scale; the first force channel, if
/// any; the gesture labels, if any. Clipped samples (at the Myo's int8 limits) are marked
/// with vermilion crosses, gaps in the timestamps with vermilion bands on every panel, and
/// every quirk the reader reported is listed under the figure.
///
/// Errors: an empty recording, an envelope filter the recording's rate cannot take, an
/// extension other than svg or png, or a file that cannot be written.
pub fn recording_figure(
    rec: &Recording,
    cfg: &PreprocessConfig,
    path: &Path,
) -> Result<FigureSummary, ReportError> {
    let what = "recording figure";
    if rec.is_empty() {
        return Err(ReportError::Empty {
            what,
            reason: format!("{} has no samples", rec.meta.source.display()),
        });
    }
    let name = super::display_name(&rec.meta.source);
    let env = wristemg_pipeline::prepare::zero_phase_envelope(&rec.emg, rec.rate_hz, cfg, &name)
        .map_err(|e| ReportError::Empty {
            what,
            reason: e.to_string(),
        })?;
    let t = times(rec);
    let (t0, t1) = (t[0], t[t.len() - 1].max(t[0] + 1e-3));
    let gaps = time_gaps(&t);
    let ch = rec.emg.channels;
    let counts = rec.meta.emg_unit == EmgUnit::MyoCounts;
    let clipped: Vec<(usize, usize)> = if counts {
        (0..rec.len())
            .flat_map(|i| (0..ch).map(move |c| (i, c)))
            .filter(|&(i, c)| {
                let v = rec.emg.data[i * ch + c];
                v <= -128.0 || v >= 127.0
            })
            .collect()
    } else {
        Vec::new()
    };
    let gestures = rec.labels.gesture.as_ref();
    let gesture_names: Vec<&'static str> = Gesture::ALL
        .iter()
        .filter(|g| gestures.is_some_and(|l| l.contains(&Some(**g))))
        .map(|g| g.name())
        .collect();
    let gesture_w = gesture_names
        .iter()
        .map(|n| text_width(&gesture_label(n), TICK_PX))
        .fold(text_width("ch88", TICK_PX), f64::max);
    let force = rec.force.first();

    let width = figure_width(2);
    let inner_w = width - 2.0 * MARGIN;
    let title = format!(
        "{name}: {} {} hand, task {}, {:.1} s at {:.0} Hz ({})",
        rec.meta.subject,
        rec.meta.hand.name(),
        rec.meta.task,
        t1 - t0,
        rec.rate_hz,
        rec.meta.format
    );
    let (title, title_h) = title_lines(&title, width);
    let mut heights = vec![EMG_H, ENV_H];
    if force.is_some() {
        heights.push(FORCE_H);
    }
    heights.push(LABEL_H);
    let mut entries = vec![LegendEntry {
        label: "EMG / envelope of one channel per row".into(),
        swatch: Swatch {
            colour: palette::BLUE,
            line: 2,
            dash: None,
            marker: None,
        },
    }];
    if !clipped.is_empty() {
        entries.push(LegendEntry {
            label: format!("clipped sample ({})", clipped.len()),
            swatch: Swatch {
                colour: palette::VERMILION,
                line: 0,
                dash: None,
                marker: Some(Marker::Cross),
            },
        });
    }
    if !gaps.is_empty() {
        entries.push(LegendEntry {
            label: format!("gap in the timestamps ({})", gaps.len()),
            swatch: Swatch {
                colour: palette::VERMILION,
                line: 6,
                dash: None,
                marker: None,
            },
        });
    }
    let (legend_pos, legend_h) = legend_layout(&entries, inner_w);
    let mut notes: Vec<String> = rec
        .quirks
        .iter()
        .flat_map(|q| wrap(&format!("{}: {}", q.kind, q.detail), TICK_PX, inner_w))
        .collect();
    if notes.is_empty() {
        notes.push("no quirks reported by the reader".into());
    }
    notes.insert(0, "Quirks:".into());
    let top = MARGIN + title_h;
    let legend_top = top + heights.iter().sum::<f64>() + 6.0;
    let notes_top = legend_top + legend_h + 4.0;
    let height = notes_top + notes.len() as f64 * line_height(TICK_PX) + MARGIN;
    let size = (width as u32, height.ceil() as u32);

    let draw = |root: &Area<'_>| -> Result<Vec<PanelSummary>, ReportError> {
        let e = draw_err(path);
        let s = |m: &dyn std::fmt::Display| e(m);
        draw_lines(root, &title, width / 2.0, MARGIN, crate::layout::TITLE_PX)
            .map_err(|m| e(&m))?;
        let mut panels = Vec::new();
        let mut y = top;
        let mut next = |h: f64| {
            let a = root
                .clone()
                .shrink((MARGIN as u32, y as u32), (inner_w as u32, h as u32));
            y += h;
            a
        };
        let ch_labels: Vec<String> = (1..=ch).map(|c| format!("ch{c}")).collect();
        // One y label area for every panel, so their time axes line up.
        let y_area = (gesture_w + AXIS_PX + 30.0) as u32;
        let x_area = (TICK_PX + AXIS_PX + 20.0) as u32;

        // Raw EMG, one row per channel, channel 1 on top.
        let half = if counts {
            128.0
        } else {
            rec.emg.data.iter().map(|v| v.abs()).fold(1e-12, f64::max)
        };
        let row = |c: usize| (ch - 1 - c) as f64 * 2.0 * half;
        let y_range = (-half, row(0) + half);
        let area = next(EMG_H);
        let mut chart = ChartBuilder::on(&area)
            .margin_right(14)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(t0..t1, y_range.0..y_range.1)
            .map_err(|m| s(&m))?;
        let unit = if counts { "Myo counts" } else { "as recorded" };
        let desc = format!("raw EMG ({unit}, rows ±{half:.0})");
        mesh_rows(&mut chart, &desc).map_err(|m| s(&m))?;
        row_labels(root, &chart, &ch_labels, row).map_err(|m| s(&m))?;
        mark_gaps(&mut chart, &gaps, y_range).map_err(|m| s(&m))?;
        for c in 0..ch {
            let pts = reduce(&t, |i| rec.emg.data[i * ch + c] + row(c));
            chart
                .draw_series(LineSeries::new(pts, palette::BLUE.stroke_width(1)))
                .map_err(|m| s(&m))?;
        }
        for &(i, c) in &clipped {
            let (px, py) = chart.backend_coord(&(t[i], rec.emg.data[i * ch + c] + row(c)));
            draw_marker(
                root,
                (f64::from(px), f64::from(py)),
                Marker::Cross,
                palette::VERMILION,
                5.0,
            )
            .map_err(|m| s(&m))?;
        }
        panels.push(panel("raw EMG", &chart, (t0, t1), y_range, &ch_labels));

        // Envelope, one row per channel on one common scale.
        let env_max = env.data.iter().copied().fold(1e-12, f64::max);
        let span = env_max * 1.05;
        let erow = |c: usize| (ch - 1 - c) as f64 * span;
        let y_range = (0.0, erow(0) + span);
        let area = next(ENV_H);
        let mut chart = ChartBuilder::on(&area)
            .margin_right(14)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(t0..t1, y_range.0..y_range.1)
            .map_err(|m| s(&m))?;
        let desc = format!("envelope ({unit}, rows 0..{env_max:.1})");
        mesh_rows(&mut chart, &desc).map_err(|m| s(&m))?;
        row_labels(root, &chart, &ch_labels, |c| erow(c) + span * 0.3).map_err(|m| s(&m))?;
        mark_gaps(&mut chart, &gaps, y_range).map_err(|m| s(&m))?;
        for c in 0..ch {
            let pts = reduce(&t, |i| env.data[i * ch + c] + erow(c));
            chart
                .draw_series(LineSeries::new(pts, palette::BLUE.stroke_width(2)))
                .map_err(|m| s(&m))?;
        }
        panels.push(panel("envelope", &chart, (t0, t1), y_range, &ch_labels));

        if let Some(f) = force {
            let (lo, hi) = f
                .values
                .iter()
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let (lo, hi) = if lo.is_finite() && hi > lo {
                (lo.min(0.0), hi + 0.05 * (hi - lo))
            } else {
                (0.0, 1.0)
            };
            let area = next(FORCE_H);
            let mut chart = ChartBuilder::on(&area)
                .margin_right(14)
                .x_label_area_size(x_area)
                .y_label_area_size(y_area)
                .build_cartesian_2d(t0..t1, lo..hi)
                .map_err(|m| s(&m))?;
            mesh(&mut chart, &format!("{} ({})", f.name, f.unit)).map_err(|m| s(&m))?;
            mark_gaps(&mut chart, &gaps, (lo, hi)).map_err(|m| s(&m))?;
            let pts = reduce(&t, |i| f.values.get(i).copied().unwrap_or(f64::NAN));
            for seg in super::timecourse::segments(pts.into_iter().map(|(t, v)| (t, Some(v)))) {
                chart
                    .draw_series(LineSeries::new(seg, palette::BLUISH_GREEN.stroke_width(2)))
                    .map_err(|m| s(&m))?;
            }
            panels.push(panel("force", &chart, (t0, t1), (lo, hi), &[]));
        }

        // Labels: the gesture at each sample as a step line on a gesture axis.
        let names = &gesture_names;
        let labels: Vec<String> = names.iter().map(|n| gesture_label(n)).collect();
        let y_range = (-0.5, names.len().max(1) as f64 - 0.5);
        let area = next(LABEL_H);
        let mut chart = ChartBuilder::on(&area)
            .margin_right(14)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(t0..t1, y_range.0..y_range.1)
            .map_err(|m| s(&m))?;
        let caption = if names.is_empty() {
            "labels (none)".to_string()
        } else {
            format!("labels ({})", label_source(rec))
        };
        mesh_rows_plain(&mut chart, &labels, &caption).map_err(|m| s(&m))?;
        mark_gaps(&mut chart, &gaps, y_range).map_err(|m| s(&m))?;
        if let Some(g) = gestures {
            let lvl = |i: usize| {
                g.get(i)
                    .copied()
                    .flatten()
                    .and_then(|x| names.iter().position(|n| *n == x.name()))
                    .map(|p| p as f64)
            };
            for seg in super::timecourse::segments((0..t.len()).map(|i| (t[i], lvl(i)))) {
                chart
                    .draw_series(LineSeries::new(seg, palette::BLUISH_GREEN.stroke_width(3)))
                    .map_err(|m| s(&m))?;
            }
        }
        panels.push(panel("labels", &chart, (t0, t1), y_range, &labels));

        draw_legend(root, &entries, &legend_pos, MARGIN, legend_top).map_err(|m| e(&m))?;
        for (i, n) in notes.iter().enumerate() {
            root.draw(&Text::new(
                n.clone(),
                (
                    MARGIN as i32,
                    (notes_top + i as f64 * line_height(TICK_PX)) as i32,
                ),
                font(TICK_PX),
            ))
            .map_err(|m| s(&m))?;
        }
        Ok(panels)
    };
    let (panels, format, _) = render(path, size, draw)?;
    Ok(FigureSummary::laid_out(
        panels,
        size,
        width,
        title,
        title_h,
        Some((legend_top, legend_h)),
        format,
    ))
}

/// Where the labels came from, in words for the axis title.
fn label_source(rec: &Recording) -> &'static str {
    use wristemg_core::LabelSource as L;
    match rec.labels.source {
        L::None => "none",
        L::FileName => "from the file name",
        L::ProtocolTiming => "protocol timing",
        L::Onset => "onset detection",
        L::Stored => "stored in the file",
    }
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;
type DrawResult = Result<(), DrawingAreaErrorKind<std::io::Error>>;

fn panel(
    name: &str,
    chart: &Chart<'_, '_>,
    x_range: (f64, f64),
    y_range: (f64, f64),
    lines: &[String],
) -> PanelSummary {
    PanelSummary {
        title: name.to_string(),
        metric: "",
        lines: lines.to_vec(),
        markers: Vec::new(),
        plot_area: plot_rect(chart),
        x_range,
        y_range,
    }
}

fn mesh(chart: &mut Chart<'_, '_>, y_desc: &str) -> DrawResult {
    let span = chart.y_range().end - chart.y_range().start;
    let decimals = if span >= 10.0 { 0 } else { 2 };
    chart
        .configure_mesh()
        .y_labels(5)
        .y_label_formatter(&|v| format!("{v:.decimals$}"))
        .light_line_style(palette::GRID.mix(0.0))
        .bold_line_style(palette::GRID)
        .axis_style(palette::INK)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
}

/// A mesh without y ticks (the rows are channels, named by [`row_labels`]).
fn mesh_rows(chart: &mut Chart<'_, '_>, y_desc: &str) -> DrawResult {
    chart
        .configure_mesh()
        .y_labels(0)
        .disable_y_mesh()
        .light_line_style(palette::GRID.mix(0.0))
        .bold_line_style(palette::GRID)
        .axis_style(palette::INK)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|_| String::new())
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
}

/// Writes each row's name left of the plot area at the height `at(row)` (data units).
fn row_labels(
    root: &Area<'_>,
    chart: &Chart<'_, '_>,
    names: &[String],
    at: impl Fn(usize) -> f64,
) -> Result<(), String> {
    let x0 = chart.x_range().start;
    for (c, name) in names.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(x0, at(c)));
        root.draw(&Text::new(
            name.clone(),
            (px - 8, py),
            font(TICK_PX).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Right,
                plotters::style::text_anchor::VPos::Center,
            )),
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// A mesh whose y ticks at 0, 1, ... name categories.
fn mesh_rows_plain(chart: &mut Chart<'_, '_>, names: &[String], y_desc: &str) -> DrawResult {
    chart
        .configure_mesh()
        .y_labels(names.len().max(1))
        .light_line_style(palette::GRID.mix(0.0))
        .bold_line_style(palette::GRID)
        .axis_style(palette::INK)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
}

/// Shades each time gap across the whole panel.
fn mark_gaps(chart: &mut Chart<'_, '_>, gaps: &[(f64, f64)], (lo, hi): (f64, f64)) -> DrawResult {
    chart
        .draw_series(gaps.iter().map(|&(a, b)| {
            // At least a visible sliver: a short gap is still a quirk to see.
            Rectangle::new([(a, lo), (b, hi)], palette::VERMILION.mix(0.35).filled())
        }))
        .map(|_| ())
}
