//! The channel figure (Pitzalis et al., Figure 4): a study's metric against the number of
//! channels, one line per subject and their mean, a column per cross-validation scheme.

use super::{
    Area, FigureSummary, LegendEntry, PanelSummary, Swatch, draw_err, draw_legend, draw_lines,
    draw_marker, font, legend_layout, plot_rect, render, title_lines,
};
use crate::ReportError;
use crate::layout::{AXIS_PX, CAPTION_PX, MARGIN, TICK_PX, figure_width, line_height, wrap};
use crate::palette::{self, Marker};
use plotters::prelude::*;
use std::path::Path;
use wristemg_pipeline::{Metric, StudyResult};

/// Height of one panel's chart (axes included), SVG px.
const CHART_H: f64 = 380.0;
/// Above this many subjects the legend shows one grey entry for all of them.
const MAX_NAMED_SUBJECTS: usize = 8;

/// The y-axis quantities a study result can give.
#[derive(Debug, Clone, Copy)]
enum Quantity {
    AccuracyPct,
    MdapePct,
    Rmse,
}

impl Quantity {
    fn name(self) -> &'static str {
        match self {
            Quantity::AccuracyPct => "accuracy (%)",
            Quantity::MdapePct => "MdAPE (%)",
            Quantity::Rmse => "RMSE (× 95th-pct. force)",
        }
    }

    fn of(self, m: &Metric) -> Option<f64> {
        let v = match (self, m) {
            (Quantity::AccuracyPct, Metric::Accuracy(a)) => 100.0 * a,
            (Quantity::MdapePct, Metric::Force { mdape, .. }) => *mdape,
            (Quantity::Rmse, Metric::Force { rmse, .. }) => *rmse,
            _ => return None,
        };
        v.is_finite().then_some(v)
    }
}

/// Points `(k, value)` of the top-k entries, in k order.
fn by_k(points: impl Iterator<Item = (usize, Metric)>, q: Quantity) -> Vec<(f64, f64)> {
    let mut v: Vec<(usize, f64)> = points.filter_map(|(k, m)| Some((k, q.of(&m)?))).collect();
    v.sort_by_key(|p| p.0);
    v.into_iter().map(|(k, y)| (k as f64, y)).collect()
}

/// One panel's data.
struct PanelData {
    subjects: Vec<(String, Vec<(f64, f64)>)>,
    mean: Vec<(f64, f64)>,
    markers: Vec<(String, f64, f64)>,
}

fn panel_data(res: &StudyResult, q: Quantity) -> PanelData {
    let subjects = res
        .per_subject
        .iter()
        .map(|s| {
            let top_k = s
                .by_set
                .iter()
                .filter_map(|(set, m)| Some((set.top_k()?, *m)));
            (s.subject.clone(), by_k(top_k, q))
        })
        .filter(|(_, pts)| !pts.is_empty())
        .collect();
    PanelData {
        subjects,
        mean: by_k(res.mean_by_k.iter().map(|(&k, &m)| (k, m)), q),
        markers: res
            .fixed
            .iter()
            .filter_map(|(set, m)| Some((set.to_string(), set.len() as f64, q.of(m)?)))
            .collect(),
    }
}

/// The panel caption of a scheme's result.
fn caption(res: &StudyResult) -> String {
    format!(
        "{}{}",
        res.cv,
        if res.leakage_free {
            " (leakage-free)"
        } else {
            " (samples shuffled: optimistic)"
        }
    )
}

/// Draws a channel study (one [`StudyResult`] per scheme, all of one task) to `path`, SVG
/// or PNG by its extension: a column per scheme; a row per metric (GR: accuracy; FE: MdAPE
/// and RMSE). Each panel has a thin line with markers per subject, their mean as a thick
/// black line with dots, and each fixed channel set's mean as a vermilion diamond at its
/// size. Panels of one row share their y range; the legend is a band below the panels.
///
/// Errors: no results, results of different tasks, no top-k values, an extension other than
/// svg or png, or a file that cannot be written (named in the error).
pub fn channel_figure(results: &[StudyResult], path: &Path) -> Result<FigureSummary, ReportError> {
    let what = "channel figure";
    let first = results.first().ok_or_else(|| ReportError::Empty {
        what,
        reason: "no study results".into(),
    })?;
    if let Some(r) = results.iter().find(|r| r.task != first.task) {
        return Err(ReportError::Empty {
            what,
            reason: format!("results of two tasks ({} and {})", first.task, r.task),
        });
    }
    let quantities: &[Quantity] = if first.task == "gr" {
        &[Quantity::AccuracyPct]
    } else {
        &[Quantity::MdapePct, Quantity::Rmse]
    };
    let title = if first.task == "gr" {
        "Gesture recognition (KNN) against the number of channels (mRMR top k; cf. Pitzalis et al., Fig.\u{a0}4)"
    } else {
        "Force estimation (regression tree) against the number of channels (mRMR top k; cf. Pitzalis et al., section\u{a0}4)"
    };
    let (rows, cols) = (quantities.len(), results.len());
    let data: Vec<Vec<PanelData>> = quantities
        .iter()
        .map(|&q| results.iter().map(|r| panel_data(r, q)).collect())
        .collect();
    for (row, q) in data.iter().zip(quantities) {
        for (d, r) in row.iter().zip(results) {
            if d.mean.is_empty() {
                return Err(ReportError::Empty {
                    what,
                    reason: format!("scheme {} has no top-k {}", r.cv, q.name()),
                });
            }
        }
    }

    // Layout: title, then per row the panel captions and charts, then the legend band.
    let width = figure_width(cols);
    let (title, title_h) = title_lines(title, width);
    let panel_w = (width - 2.0 * MARGIN) / cols as f64;
    let captions: Vec<Vec<String>> = results
        .iter()
        .map(|r| wrap(&caption(r), CAPTION_PX, panel_w - 16.0))
        .collect();
    let caption_h =
        captions.iter().map(Vec::len).max().unwrap_or(1) as f64 * line_height(CAPTION_PX) + 4.0;
    let row_h = caption_h + CHART_H;
    let entries = legend_entries(&data[0]);
    let single_subject = subject_names(&data[0]).len() == 1;
    let (legend_pos, legend_h) = legend_layout(&entries, width - 2.0 * MARGIN);
    let panels_top = MARGIN + title_h;
    let legend_top = panels_top + rows as f64 * row_h + 8.0;
    let height = legend_top + legend_h + MARGIN;
    let size = (width as u32, height.ceil() as u32);
    let k_max = data
        .iter()
        .flatten()
        .flat_map(|d| {
            d.mean
                .iter()
                .chain(d.subjects.iter().flat_map(|s| &s.1))
                .map(|p| p.0)
                .chain(d.markers.iter().map(|m| m.1))
        })
        .fold(1.0, f64::max);

    let draw = |root: &Area<'_>| -> Result<Vec<PanelSummary>, ReportError> {
        let e = draw_err(path);
        draw_lines(root, &title, width / 2.0, MARGIN, crate::layout::TITLE_PX)
            .map_err(|m| e(&m))?;
        let mut panels = Vec::new();
        for (row, (&q, row_data)) in quantities.iter().zip(&data).enumerate() {
            let (y_min, y_max) = y_range(q, row_data);
            for (col, (d, res)) in row_data.iter().zip(results).enumerate() {
                let x0 = MARGIN + col as f64 * panel_w;
                let y0 = panels_top + row as f64 * row_h;
                draw_lines(root, &captions[col], x0 + panel_w / 2.0, y0, CAPTION_PX)
                    .map_err(|m| e(&m))?;
                let area = root.clone().shrink(
                    (x0 as u32, (y0 + caption_h) as u32),
                    (panel_w as u32, CHART_H as u32),
                );
                let summary = draw_panel(root, &area, q, d, k_max, (y_min, y_max), single_subject)
                    .map_err(|m| e(&m))?;
                panels.push(PanelSummary {
                    title: caption(res),
                    metric: q.name(),
                    ..summary
                });
            }
        }
        draw_legend(root, &entries, &legend_pos, MARGIN, legend_top).map_err(|m| e(&m))?;
        Ok(panels)
    };
    let (panels, format, _) = render(path, size, draw)?;
    Ok(FigureSummary::laid_out(
        panels,
        size,
        width,
        title,
        title_h,
        (!entries.is_empty()).then_some((legend_top, legend_h)),
        format,
    ))
}

/// One y range for a row of panels: accuracy from the tens below the lowest value (the
/// lines are not squeezed at the top) to 100; errors from 0 to 10% above the highest.
fn y_range(q: Quantity, row: &[PanelData]) -> (f64, f64) {
    let all_y = || {
        row.iter().flat_map(|d| {
            d.mean
                .iter()
                .chain(d.subjects.iter().flat_map(|s| &s.1))
                .map(|p| p.1)
                .chain(d.markers.iter().map(|m| m.2))
        })
    };
    match q {
        Quantity::AccuracyPct => {
            let lo = all_y().fold(100.0, f64::min);
            ((((lo - 2.0) / 10.0).floor() * 10.0).clamp(0.0, 90.0), 100.0)
        }
        _ => {
            let top = all_y().fold(0.0, f64::max);
            (0.0, if top > 0.0 { top * 1.1 } else { 1.0 })
        }
    }
}

/// The style of subject `i` of `n`.
fn subject_style(i: usize, n: usize) -> Swatch {
    if n > MAX_NAMED_SUBJECTS {
        return Swatch {
            colour: palette::CROWD,
            line: 1,
            dash: None,
            marker: None,
        };
    }
    let (colour, marker, dash) = palette::series(i);
    Swatch {
        colour,
        line: 2,
        dash,
        marker: Some(marker),
    }
}

/// The subjects by name over all schemes of a row, in first-seen order.
fn subject_names(row: &[PanelData]) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for d in row {
        for (n, _) in &d.subjects {
            if !names.contains(&n.as_str()) {
                names.push(n);
            }
        }
    }
    names
}

fn legend_entries(row: &[PanelData]) -> Vec<LegendEntry> {
    let names = subject_names(row);
    let mut out = Vec::new();
    // One subject: its line is the mean, so it is drawn once, as the thick black line under
    // the subject's name (a thin line under the mean would be hidden by it).
    let single = names.len() == 1;
    if single {
        out.push(LegendEntry {
            label: names[0].to_string(),
            swatch: Swatch {
                colour: palette::BLACK,
                line: 3,
                dash: None,
                marker: Some(Marker::Circle),
            },
        });
    } else if names.len() > MAX_NAMED_SUBJECTS {
        out.push(LegendEntry {
            label: format!("{} subjects, one line each", names.len()),
            swatch: subject_style(0, names.len()),
        });
    } else {
        for (i, n) in names.iter().enumerate() {
            out.push(LegendEntry {
                label: (*n).to_string(),
                swatch: subject_style(i, names.len()),
            });
        }
    }
    if !single {
        out.push(LegendEntry {
            label: "mean of subjects".into(),
            swatch: Swatch {
                colour: palette::BLACK,
                line: 3,
                dash: None,
                marker: Some(Marker::Circle),
            },
        });
    }
    let mut fixed: Vec<&str> = Vec::new();
    for d in row {
        for (l, ..) in &d.markers {
            if !fixed.contains(&l.as_str()) {
                fixed.push(l);
            }
        }
    }
    for l in fixed {
        out.push(LegendEntry {
            label: if single {
                format!("channels {l}")
            } else {
                format!("channels {l}, mean")
            },
            swatch: Swatch {
                colour: palette::VERMILION,
                line: 0,
                dash: None,
                marker: Some(Marker::Diamond),
            },
        });
    }
    out
}

/// Draws one panel's chart into `area`; the summary's title and metric are filled by the
/// caller.
fn draw_panel(
    root: &Area<'_>,
    area: &Area<'_>,
    q: Quantity,
    d: &PanelData,
    k_max: f64,
    (y_min, y_max): (f64, f64),
    single_subject: bool,
) -> Result<PanelSummary, String> {
    let s = |e: &dyn std::fmt::Display| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .margin_right(14)
        .margin_top(6)
        .x_label_area_size((TICK_PX + AXIS_PX + 22.0) as u32)
        .y_label_area_size((TICK_PX * 2.6 + AXIS_PX + 16.0) as u32)
        .build_cartesian_2d(0.5..k_max + 0.5, y_min..y_max)
        .map_err(|e| s(&e))?;
    chart
        .configure_mesh()
        .x_labels(k_max as usize)
        .y_labels(6)
        .disable_x_mesh()
        .light_line_style(palette::GRID.mix(0.0))
        .bold_line_style(palette::GRID)
        .axis_style(palette::INK)
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_PX))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| match q {
            Quantity::Rmse => format!("{v:.2}"),
            _ => format!("{v:.0}"),
        })
        .x_desc("number of channels (mRMR top k)")
        .y_desc(q.name())
        .draw()
        .map_err(|e| s(&e))?;
    let n = d.subjects.len();
    let mut lines = Vec::new();
    // With one subject in the whole figure the mean is that subject's line: draw it once
    // (below, in black, under the subject's name).
    let single = single_subject && n == 1;
    let shown = if single {
        &d.subjects[..0]
    } else {
        &d.subjects[..]
    };
    for (i, (name, pts)) in shown.iter().enumerate() {
        let st = subject_style(i, n);
        let style = st.colour.stroke_width(st.line);
        match st.dash {
            None => chart
                .draw_series(LineSeries::new(pts.iter().copied(), style))
                .map(|_| ()),
            Some((on, off)) => chart
                .draw_series(DashedLineSeries::new(pts.iter().copied(), on, off, style))
                .map(|_| ()),
        }
        .map_err(|e| s(&e))?;
        if let Some(m) = st.marker {
            for p in pts {
                let (x, y) = chart.backend_coord(p);
                draw_marker(root, (f64::from(x), f64::from(y)), m, st.colour, 4.0)?;
            }
        }
        lines.push(name.clone());
    }
    chart
        .draw_series(LineSeries::new(
            d.mean.iter().copied(),
            palette::BLACK.stroke_width(3),
        ))
        .map_err(|e| s(&e))?;
    for p in &d.mean {
        let (x, y) = chart.backend_coord(p);
        draw_marker(
            root,
            (f64::from(x), f64::from(y)),
            Marker::Circle,
            palette::BLACK,
            5.0,
        )?;
    }
    lines.push(match &d.subjects[..] {
        [(name, _)] if single => name.clone(),
        _ => "mean".into(),
    });
    for (_, x, y) in &d.markers {
        let (px, py) = chart.backend_coord(&(*x, *y));
        draw_marker(
            root,
            (f64::from(px), f64::from(py)),
            Marker::Diamond,
            palette::VERMILION,
            7.0,
        )?;
    }
    Ok(PanelSummary {
        title: String::new(),
        metric: "",
        lines,
        markers: d.markers.iter().map(|m| m.0.clone()).collect(),
        plot_area: plot_rect(&chart),
        x_range: (0.5, k_max + 0.5),
        y_range: (y_min, y_max),
    })
}
