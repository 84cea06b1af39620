//! Time courses of model predictions on one recording (Pitzalis et al., Figures 5-7).

use super::{
    Area, FigureSummary, LegendEntry, PanelSummary, Swatch, draw_err, draw_legend, draw_lines,
    draw_marker, font, legend_layout, plot_rect, render, title_lines,
};
use crate::ReportError;
use crate::layout::{
    AXIS_PX, CAPTION_PX, MARGIN, TICK_PX, figure_width, line_height, text_width, wrap,
};
use crate::palette::{self, Marker};
use plotters::prelude::*;
use std::path::Path;
use wristemg_core::Gesture;
use wristemg_pipeline::PredictionRow;

/// One model's predictions on a recording, for [`timecourse_figure`].
#[derive(Debug, Clone)]
pub struct Run<'a> {
    /// Legend name (e.g. `8 channels`).
    pub name: String,
    /// Its rows from `predict_recording`.
    pub rows: &'a [PredictionRow],
}

/// The ground truth's colour and width (label or measured force).
const TRUTH: RGBColor = palette::BLUISH_GREEN;
/// Model colours: the series palette without the truth's green.
const MODEL_COLOURS: [RGBColor; 4] = [
    palette::BLUE,
    palette::VERMILION,
    palette::PURPLE,
    palette::ORANGE,
];
const MODEL_MARKERS: [Marker; 4] = [
    Marker::Circle,
    Marker::Square,
    Marker::Triangle,
    Marker::Diamond,
];
const MODEL_DASHES: [Option<(u32, u32)>; 4] = [None, Some((10, 5)), Some((3, 4)), Some((14, 4))];

/// Height of a GR panel's chart and of the FE chart, SVG px.
const GR_CHART_H: f64 = 300.0;
const FE_CHART_H: f64 = 420.0;

/// Splits `(t, y)` points into runs where `y` is defined (a line is not drawn across gaps).
pub(crate) fn segments(points: impl Iterator<Item = (f64, Option<f64>)>) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (t, y) in points {
        match y {
            Some(y) if y.is_finite() => out.last_mut().expect("never empty").push((t, y)),
            _ => {
                if !out.last().expect("never empty").is_empty() {
                    out.push(Vec::new());
                }
            }
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// A gesture's name for an axis: words, not the code's identifier.
pub(crate) fn gesture_label(name: &str) -> String {
    name.replace('_', " ")
}

/// Draws per-sample predictions of one or more models on one recording against its ground
/// truth, to `path` (SVG or PNG by extension), page wide. GR runs (rows with a gesture) get a
/// panel each on one shared gesture axis: the recording's label as a green step line and the
/// predicted gesture as dots, captioned with the agreement. FE runs share one panel: the
/// measured force (normalised as the training targets) in green and each model's estimate,
/// with its RMSE against the measurement in the legend. The legend is a band below.
///
/// Errors: no runs, runs of both tasks or without rows, an extension other than svg or png,
/// or a file that cannot be written.
pub fn timecourse_figure(
    runs: &[Run<'_>],
    title: &str,
    path: &Path,
) -> Result<FigureSummary, ReportError> {
    let what = "time-course figure";
    if runs.is_empty() || runs.iter().any(|r| r.rows.is_empty()) {
        return Err(ReportError::Empty {
            what,
            reason: "no predictions".into(),
        });
    }
    let is_gr = |r: &Run| r.rows.iter().any(|p| p.gesture.is_some());
    let gr = is_gr(&runs[0]);
    if runs.iter().any(|r| is_gr(r) != gr) {
        return Err(ReportError::Empty {
            what,
            reason: "GR and FE predictions mixed in one figure".into(),
        });
    }
    let width = figure_width(2);
    let (title_lines, title_h) = title_lines(title, width);
    let t_range = runs
        .iter()
        .flat_map(|r| r.rows.iter().map(|p| p.t_s))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
            (a.min(t), b.max(t))
        });
    let (t0, t1) = if t_range.1 > t_range.0 {
        t_range
    } else {
        (t_range.0, t_range.0 + 1.0)
    };
    let inner_w = width - 2.0 * MARGIN;
    let top = MARGIN + title_h;
    let mut entries = Vec::new();
    let fe_labels: Vec<String> = runs.iter().map(fe_label).collect();
    if gr {
        entries.push(LegendEntry {
            label: "label (ground truth)".into(),
            swatch: Swatch {
                colour: TRUTH,
                line: 3,
                dash: None,
                marker: None,
            },
        });
        for (i, r) in runs.iter().enumerate() {
            entries.push(LegendEntry {
                label: format!("{}: predicted", r.name),
                swatch: Swatch {
                    colour: MODEL_COLOURS[i % 4],
                    line: 0,
                    dash: None,
                    marker: Some(MODEL_MARKERS[i % 4]),
                },
            });
        }
    } else {
        entries.push(LegendEntry {
            label: "measured".into(),
            swatch: Swatch {
                colour: TRUTH,
                line: 3,
                dash: None,
                marker: None,
            },
        });
        for (i, l) in fe_labels.iter().enumerate() {
            entries.push(LegendEntry {
                label: l.clone(),
                swatch: Swatch {
                    colour: MODEL_COLOURS[i % 4],
                    line: 2,
                    dash: MODEL_DASHES[i % 4],
                    marker: None,
                },
            });
        }
    }
    let (legend_pos, legend_h) = legend_layout(&entries, inner_w);

    // GR: panel captions (one per model), each wrapped to the width.
    let captions: Vec<Vec<String>> = if gr {
        runs.iter()
            .map(|r| wrap(&gr_caption(r), CAPTION_PX, inner_w))
            .collect()
    } else {
        Vec::new()
    };
    let panel_heights: Vec<f64> = if gr {
        captions
            .iter()
            .map(|c| c.len() as f64 * line_height(CAPTION_PX) + 4.0 + GR_CHART_H)
            .collect()
    } else {
        vec![FE_CHART_H]
    };
    let legend_top = top + panel_heights.iter().sum::<f64>() + 8.0;
    let height = legend_top + legend_h + MARGIN;
    let size = (width as u32, height.ceil() as u32);

    let draw = |root: &Area<'_>| -> Result<Vec<PanelSummary>, ReportError> {
        let e = draw_err(path);
        draw_lines(
            root,
            &title_lines,
            width / 2.0,
            MARGIN,
            crate::layout::TITLE_PX,
        )
        .map_err(|m| e(&m))?;
        let panels = if gr {
            draw_gr(root, runs, &captions, top, inner_w, (t0, t1)).map_err(|m| e(&m))?
        } else {
            let area = root.clone().shrink(
                (MARGIN as u32, top as u32),
                (inner_w as u32, FE_CHART_H as u32),
            );
            vec![draw_fe(root, &area, runs, &fe_labels, title, (t0, t1)).map_err(|m| e(&m))?]
        };
        draw_legend(root, &entries, &legend_pos, MARGIN, legend_top).map_err(|m| e(&m))?;
        Ok(panels)
    };
    let (panels, format, _) = render(path, size, draw)?;
    Ok(FigureSummary::laid_out(
        panels,
        size,
        width,
        title_lines,
        title_h,
        Some((legend_top, legend_h)),
        format,
    ))
}

/// Share of labelled rows where the prediction equals the label.
fn agreement(run: &Run<'_>) -> Option<f64> {
    let labelled: Vec<&PredictionRow> = run
        .rows
        .iter()
        .filter(|p| p.label.is_some() && p.gesture.is_some())
        .collect();
    (!labelled.is_empty()).then(|| {
        labelled.iter().filter(|p| p.label == p.gesture).count() as f64 / labelled.len() as f64
    })
}

fn gr_caption(run: &Run<'_>) -> String {
    match agreement(run) {
        Some(a) => format!("{}: {:.1}% agreement with the labels", run.name, 100.0 * a),
        None => run.name.clone(),
    }
}

fn fe_label(run: &Run<'_>) -> String {
    let pairs: Vec<(f64, f64)> = run
        .rows
        .iter()
        .filter_map(|p| Some((p.force?, p.force_measured?)))
        .collect();
    if pairs.is_empty() {
        run.name.clone()
    } else {
        let mse = pairs.iter().map(|(a, b)| (a - b).powi(2)).sum::<f64>() / pairs.len() as f64;
        let rmse = format!("RMSE {:.3}", mse.sqrt());
        // A name that ends in its own parenthesis ("fe (3 channels)") takes the error
        // inside it, not in a second pair of brackets.
        match run.name.strip_suffix(')') {
            Some(open) if open.contains('(') => format!("{open}, {rmse})"),
            _ => format!("{} ({rmse})", run.name),
        }
    }
}

fn draw_gr(
    root: &Area<'_>,
    runs: &[Run<'_>],
    captions: &[Vec<String>],
    top: f64,
    inner_w: f64,
    (t0, t1): (f64, f64),
) -> Result<Vec<PanelSummary>, String> {
    let s = |e: &dyn std::fmt::Display| e.to_string();
    // The gestures on the y axis: those labelled or predicted, in code order, shared by
    // every panel.
    let present = |name: &str| {
        runs.iter().any(|r| {
            r.rows
                .iter()
                .any(|p| p.gesture.as_deref() == Some(name) || p.label.as_deref() == Some(name))
        })
    };
    let names: Vec<&'static str> = Gesture::ALL
        .iter()
        .map(|g| g.name())
        .filter(|n| present(n))
        .collect();
    let labels: Vec<String> = names.iter().map(|n| gesture_label(n)).collect();
    let label_w = labels
        .iter()
        .map(|l| text_width(l, TICK_PX))
        .fold(0.0, f64::max);
    let level = |name: Option<&String>| {
        name.and_then(|n| names.iter().position(|m| m == n))
            .map(|i| i as f64)
    };
    let mut y = top;
    let mut panels = Vec::new();
    for (i, (run, cap)) in runs.iter().zip(captions).enumerate() {
        let cap_h = draw_lines(root, cap, MARGIN + inner_w / 2.0, y, CAPTION_PX)? + 4.0;
        let area = root.clone().shrink(
            (MARGIN as u32, (y + cap_h) as u32),
            (inner_w as u32, GR_CHART_H as u32),
        );
        y += cap_h + GR_CHART_H;
        let y_range = (-0.5, names.len() as f64 - 0.5);
        let mut chart = ChartBuilder::on(&area)
            .margin_right(14)
            .x_label_area_size((TICK_PX + AXIS_PX + 22.0) as u32)
            .y_label_area_size((label_w + 16.0) as u32)
            .build_cartesian_2d(t0..t1, y_range.0..y_range.1)
            .map_err(|e| s(&e))?;
        chart
            .configure_mesh()
            .y_labels(names.len())
            .light_line_style(palette::GRID.mix(0.0))
            .bold_line_style(palette::GRID)
            .axis_style(palette::INK)
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_PX))
            .y_label_formatter(&|v| {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .x_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("time (s)")
            .draw()
            .map_err(|e| s(&e))?;
        // Dots first, the label line over them: where they agree both stay visible.
        let colour = MODEL_COLOURS[i % 4];
        let marker = MODEL_MARKERS[i % 4];
        for p in run.rows {
            if let Some(l) = level(p.gesture.as_ref()) {
                let (x, y) = chart.backend_coord(&(p.t_s, l));
                draw_marker(root, (f64::from(x), f64::from(y)), marker, colour, 2.5)?;
            }
        }
        for seg in segments(run.rows.iter().map(|p| (p.t_s, level(p.label.as_ref())))) {
            chart
                .draw_series(LineSeries::new(seg, TRUTH.stroke_width(3)))
                .map_err(|e| s(&e))?;
        }
        panels.push(PanelSummary {
            title: gr_caption(run),
            metric: "gesture",
            lines: vec!["label".into(), run.name.clone()],
            markers: Vec::new(),
            plot_area: plot_rect(&chart),
            x_range: (t0, t1),
            y_range,
        });
    }
    Ok(panels)
}

fn draw_fe(
    _root: &Area<'_>,
    area: &Area<'_>,
    runs: &[Run<'_>],
    labels: &[String],
    title: &str,
    (t0, t1): (f64, f64),
) -> Result<PanelSummary, String> {
    let s = |e: &dyn std::fmt::Display| e.to_string();
    // The y range spans 0..1 at least, and every finite force drawn (5% headroom above).
    let (y_min, y_max) = runs
        .iter()
        .flat_map(|r| r.rows.iter().flat_map(|p| [p.force, p.force_measured]))
        .flatten()
        .filter(|v| v.is_finite())
        .fold((0.0, 1.0), |(lo, hi): (f64, f64), v| (lo.min(v), hi.max(v)));
    let y_max = y_max * 1.05;
    let mut chart = ChartBuilder::on(area)
        .margin_right(14)
        .x_label_area_size((TICK_PX + AXIS_PX + 22.0) as u32)
        .y_label_area_size((TICK_PX * 2.2 + AXIS_PX + 16.0) as u32)
        .build_cartesian_2d(t0..t1, y_min..y_max)
        .map_err(|e| s(&e))?;
    chart
        .configure_mesh()
        .light_line_style(palette::GRID.mix(0.0))
        .bold_line_style(palette::GRID)
        .axis_style(palette::INK)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.1}"))
        .x_desc("time (s)")
        .y_desc("force (× 95th-pct. force)")
        .draw()
        .map_err(|e| s(&e))?;
    let mut lines = Vec::new();
    let truth = segments(runs[0].rows.iter().map(|p| (p.t_s, p.force_measured)));
    if !truth.is_empty() {
        lines.push("measured".to_string());
    }
    for seg in truth {
        chart
            .draw_series(LineSeries::new(seg, TRUTH.stroke_width(3)))
            .map_err(|e| s(&e))?;
    }
    for (i, (run, label)) in runs.iter().zip(labels).enumerate() {
        let style = MODEL_COLOURS[i % 4].stroke_width(2);
        for seg in segments(run.rows.iter().map(|p| (p.t_s, p.force))) {
            match MODEL_DASHES[i % 4] {
                None => chart.draw_series(LineSeries::new(seg, style)).map(|_| ()),
                Some((on, off)) => chart
                    .draw_series(DashedLineSeries::new(seg, on, off, style))
                    .map(|_| ()),
            }
            .map_err(|e| s(&e))?;
        }
        lines.push(label.clone());
    }
    Ok(PanelSummary {
        title: title.to_string(),
        metric: "force",
        lines,
        markers: Vec::new(),
        plot_area: plot_rect(&chart),
        x_range: (t0, t1),
        y_range: (y_min, y_max),
    })
}
