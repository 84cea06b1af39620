//! The paper's figures, drawn from wristemg's results.
//!
//! - [`channel_figure`]: a channel study's metric against the number of channels, one line
//!   per subject and their mean (Pitzalis et al., Figure 4 for GR accuracy; the same layout
//!   for FE's MdAPE and RMSE, which the paper reports in its text), one column per
//!   cross-validation scheme. SVG, drawn with `plotters`.
//! - [`timecourse_figure`]: one or more models' per-sample predictions on one recording
//!   against its ground truth (Figure 5 for GR: a panel per model, the label as a line and the
//!   predicted gesture as dots; Figures 6-7 for FE: the measured force and each model's
//!   estimate on one panel).
//!
//! ```no_run
//! # fn results() -> Vec<wristemg_pipeline::StudyResult> { unimplemented!() }
//! let summary = wristemg_report::channel_figure(&results(), "fig4.svg".as_ref()).unwrap();
//! assert_eq!(summary.panels.len(), 2); // e.g. shuffled5 and blocked5, GR
//! ```
#![forbid(unsafe_code)]

use plotters::prelude::*;
use std::path::Path;
use wristemg_core::Gesture;
use wristemg_pipeline::{Metric, PredictionRow, StudyResult};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Nothing to draw.
    #[error("{what}: nothing to draw ({reason})")]
    Empty {
        /// What was asked for.
        what: &'static str,
        /// Why it is empty.
        reason: String,
    },
    /// Drawing or writing the file failed.
    #[error("{path}: {reason}")]
    Draw {
        /// The output file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// What a figure holds, for callers and tests.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureSummary {
    /// One entry per panel, row by row.
    pub panels: Vec<PanelSummary>,
}

/// One panel of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelSummary {
    /// Panel title.
    pub title: String,
    /// The metric on the y axis.
    pub metric: &'static str,
    /// The lines drawn, in drawing order: the subjects, then `mean`.
    pub lines: Vec<String>,
    /// Fixed channel sets drawn as single markers (their mean), e.g. `{2,5,8}`.
    pub markers: Vec<String>,
}

/// Width and height of one panel, pixels.
const PANEL: (u32, u32) = (520, 380);
/// Above this many subjects the legend shows one entry for all of them.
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
            Quantity::AccuracyPct => "accuracy %",
            Quantity::MdapePct => "MdAPE %",
            Quantity::Rmse => "RMSE (fraction of the 95th-percentile force)",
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

/// Points `(k, value)` of the top-k entries of a by-set map (keys `"1"`..`"8"`), in k order.
fn by_k(points: impl Iterator<Item = (usize, Metric)>, q: Quantity) -> Vec<(f64, f64)> {
    let mut v: Vec<(usize, f64)> = points.filter_map(|(k, m)| Some((k, q.of(&m)?))).collect();
    v.sort_by_key(|p| p.0);
    v.into_iter().map(|(k, y)| (k as f64, y)).collect()
}

/// Draws a channel study (one [`StudyResult`] per scheme, all of one task) as an SVG file:
/// a column per scheme; a row per metric (GR: accuracy; FE: MdAPE and RMSE). Each panel has
/// a thin line per subject, their mean as a thick black line with dots, and each fixed
/// channel set's mean as a diamond at its size.
///
/// Errors: no results, results of different tasks, no top-k values, or a file that cannot
/// be written (named in the error).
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
        "Gesture recognition (KNN) against the number of channels (mRMR top k; cf. Pitzalis et al., Fig. 4)"
    } else {
        "Force estimation (regression tree) against the number of channels (mRMR top k; cf. Pitzalis et al., section 4)"
    };
    let (rows, cols) = (quantities.len(), results.len());
    let draw_err = |e: &dyn std::fmt::Display| ReportError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let root = SVGBackend::new(path, (PANEL.0 * cols as u32, PANEL.1 * rows as u32 + 40))
        .into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let body = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| draw_err(&e))?;
    let areas = body.split_evenly((rows, cols));
    let mut panels = Vec::new();
    for (idx, area) in areas.iter().enumerate() {
        let (row, col) = (idx / cols, idx % cols);
        let (q, res) = (quantities[row], &results[col]);
        let subjects: Vec<(String, Vec<(f64, f64)>)> = res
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
        let mean = by_k(res.mean_by_k.iter().map(|(&k, &m)| (k, m)), q);
        if mean.is_empty() {
            return Err(ReportError::Empty {
                what,
                reason: format!("scheme {} has no top-k {}", res.cv, q.name()),
            });
        }
        let markers: Vec<(String, f64, f64)> = res
            .fixed
            .iter()
            .filter_map(|(set, m)| Some((set.to_string(), set.len() as f64, q.of(m)?)))
            .collect();
        let k_max = mean
            .iter()
            .chain(subjects.iter().flat_map(|s| &s.1))
            .map(|p| p.0)
            .chain(markers.iter().map(|m| m.1))
            .fold(1.0, f64::max);
        let all_y = || {
            mean.iter()
                .chain(subjects.iter().flat_map(|s| &s.1))
                .map(|p| p.1)
                .chain(markers.iter().map(|m| m.2))
        };
        // Accuracy: from the tens below the lowest value (so the lines are not squeezed at
        // the top) to 100; errors: from 0 to 10% above the highest.
        let y_min = match q {
            Quantity::AccuracyPct => {
                let lo = all_y().fold(100.0, f64::min);
                (((lo - 2.0) / 10.0).floor() * 10.0).clamp(0.0, 90.0)
            }
            _ => 0.0,
        };
        let y_max = match q {
            Quantity::AccuracyPct => 100.0,
            _ => {
                let top = all_y().fold(0.0, f64::max);
                if top > 0.0 { top * 1.1 } else { 1.0 }
            }
        };
        let title = format!(
            "{}{}",
            res.cv,
            if res.leakage_free {
                ""
            } else {
                " (samples shuffled: optimistic)"
            }
        );
        let mut chart = ChartBuilder::on(area)
            .caption(&title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.5..k_max + 0.5, y_min..y_max)
            .map_err(|e| draw_err(&e))?;
        chart
            .configure_mesh()
            .x_labels(k_max as usize)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| match q {
                Quantity::Rmse => format!("{v:.2}"),
                _ => format!("{v:.0}"),
            })
            .x_desc("channels")
            .y_desc(q.name())
            .draw()
            .map_err(|e| draw_err(&e))?;
        let named = subjects.len() <= MAX_NAMED_SUBJECTS;
        let mut lines = Vec::new();
        for (i, (name, pts)) in subjects.iter().enumerate() {
            let colour = if named {
                Palette99::pick(i).to_rgba()
            } else {
                RGBColor(160, 160, 160).to_rgba()
            };
            let drawn = chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(1)))
                .map_err(|e| draw_err(&e))?;
            if named || i == 0 {
                let label = if named {
                    name.clone()
                } else {
                    format!("{} subjects", subjects.len())
                };
                drawn.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            }
            lines.push(name.clone());
        }
        chart
            .draw_series(LineSeries::new(mean.iter().copied(), BLACK.stroke_width(3)))
            .map_err(|e| draw_err(&e))?
            .label("mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(3)));
        chart
            .draw_series(mean.iter().map(|&p| Circle::new(p, 4, BLACK.filled())))
            .map_err(|e| draw_err(&e))?;
        lines.push("mean".into());
        for (label, x, y) in &markers {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    diamond(*x, *y, k_max, y_max - y_min),
                    RED.mix(0.8).filled(),
                )))
                .map_err(|e| draw_err(&e))?
                .label(format!("{label} (mean)"))
                .legend(|(x, y)| {
                    Polygon::new(
                        vec![(x + 9, y - 5), (x + 14, y), (x + 9, y + 5), (x + 4, y)],
                        RED.mix(0.8).filled(),
                    )
                });
        }
        let corner = match q {
            Quantity::AccuracyPct => SeriesLabelPosition::LowerRight,
            _ => SeriesLabelPosition::UpperRight,
        };
        legend(&mut chart, corner).map_err(|e| draw_err(&e))?;
        panels.push(PanelSummary {
            title,
            metric: q.name(),
            lines,
            markers: markers.into_iter().map(|m| m.0).collect(),
        });
    }
    root.present().map_err(|e| draw_err(&e))?;
    Ok(FigureSummary { panels })
}

type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The legend of every panel: a translucent white box with a thin border in one corner.
fn legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    corner: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<<SVGBackend<'static> as DrawingBackend>::ErrorType>> {
    chart
        .configure_series_labels()
        .position(corner)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
}

/// A small diamond around `(x, y)` in data units, sized relative to the axes' spans.
fn diamond(x: f64, y: f64, k_max: f64, y_span: f64) -> Vec<(f64, f64)> {
    let (dx, dy) = (0.012 * k_max, 0.025 * y_span);
    vec![(x, y + dy), (x + dx, y), (x, y - dy), (x - dx, y)]
}

/// One model's predictions on a recording, for [`timecourse_figure`].
#[derive(Debug, Clone)]
pub struct Run<'a> {
    /// Legend name (e.g. `8 channels`).
    pub name: String,
    /// Its rows from `predict_recording`.
    pub rows: &'a [PredictionRow],
}

const TRUTH: RGBColor = RGBColor(0, 150, 60);
const RUN_COLOURS: [RGBColor; 4] = [
    RGBColor(20, 40, 140),
    RGBColor(230, 170, 0),
    RGBColor(200, 30, 30),
    RGBColor(120, 60, 160),
];

/// Splits `(t, y)` points into runs where `y` is defined (a line is not drawn across gaps).
fn segments(points: impl Iterator<Item = (f64, Option<f64>)>) -> Vec<Vec<(f64, f64)>> {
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

/// Draws per-sample predictions of one or more models on one recording against its ground
/// truth, as an SVG file. GR runs (rows with a gesture) get a panel each: the recording's
/// label as a green step line and the predicted gesture as dots, titled with the agreement.
/// FE runs share one panel: the measured force (normalised as the training targets) in green
/// and each model's estimate, with its RMSE against the measurement in the legend.
///
/// Errors: no runs, runs of both tasks or without rows, or a file that cannot be written.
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
    let draw_err = |e: &dyn std::fmt::Display| ReportError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let n_panels = if gr { runs.len() } else { 1 };
    let (w, h) = (PANEL.0 * 2, PANEL.1 * 3 / 4);
    let root = SVGBackend::new(path, (w, h * n_panels as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(&e))?;
    let body = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| draw_err(&e))?;
    let areas = body.split_evenly((n_panels, 1));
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
    let mut panels = Vec::new();
    if gr {
        // The gestures on the y axis: those labelled or predicted, in code order.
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
        let level = |name: Option<&String>| {
            name.and_then(|n| names.iter().position(|m| m == n))
                .map(|i| i as f64)
        };
        for (area, (i, run)) in areas.iter().zip(runs.iter().enumerate()) {
            let labelled: Vec<&PredictionRow> = run
                .rows
                .iter()
                .filter(|p| p.label.is_some() && p.gesture.is_some())
                .collect();
            let agree = (!labelled.is_empty()).then(|| {
                labelled.iter().filter(|p| p.label == p.gesture).count() as f64
                    / labelled.len() as f64
            });
            let panel_title = match agree {
                Some(a) => format!("{}: {:.1}% agreement with the labels", run.name, 100.0 * a),
                None => run.name.clone(),
            };
            let mut chart = ChartBuilder::on(area)
                .caption(&panel_title, ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(32)
                .y_label_area_size(130)
                .build_cartesian_2d(t0..t1, -0.5..names.len() as f64 - 0.5)
                .map_err(|e| draw_err(&e))?;
            chart
                .configure_mesh()
                .y_labels(names.len())
                .y_label_formatter(&|v| {
                    let i = v.round();
                    if (v - i).abs() < 1e-6 && i >= 0.0 {
                        names.get(i as usize).copied().unwrap_or("").to_string()
                    } else {
                        String::new()
                    }
                })
                .x_desc("time (s)")
                .draw()
                .map_err(|e| draw_err(&e))?;
            let colour = RUN_COLOURS[i % RUN_COLOURS.len()];
            let mut truth_labelled = false;
            for seg in segments(run.rows.iter().map(|p| (p.t_s, level(p.label.as_ref())))) {
                let drawn = chart
                    .draw_series(LineSeries::new(seg, TRUTH.stroke_width(2)))
                    .map_err(|e| draw_err(&e))?;
                if !truth_labelled {
                    drawn.label("label (ground truth)").legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], TRUTH.stroke_width(2))
                    });
                    truth_labelled = true;
                }
            }
            chart
                .draw_series(run.rows.iter().filter_map(|p| {
                    Some(Circle::new(
                        (p.t_s, level(p.gesture.as_ref())?),
                        2,
                        colour.filled(),
                    ))
                }))
                .map_err(|e| draw_err(&e))?
                .label("predicted")
                .legend(move |(x, y)| Circle::new((x + 9, y), 3, colour.filled()));
            legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(|e| draw_err(&e))?;
            panels.push(PanelSummary {
                title: panel_title,
                metric: "gesture",
                lines: vec!["label".into(), run.name.clone()],
                markers: Vec::new(),
            });
        }
    } else {
        let truth: Vec<(f64, Option<f64>)> = runs[0]
            .rows
            .iter()
            .map(|p| (p.t_s, p.force_measured))
            .collect();
        // The y range spans 0..1 at least, and every finite force drawn (5% headroom above).
        let (y_min, y_max) = runs
            .iter()
            .flat_map(|r| r.rows.iter().flat_map(|p| [p.force, p.force_measured]))
            .flatten()
            .filter(|v| v.is_finite())
            .fold((0.0, 1.0), |(lo, hi): (f64, f64), v| (lo.min(v), hi.max(v)));
        let y_max = y_max * 1.05;
        let mut chart = ChartBuilder::on(&areas[0])
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(t0..t1, y_min..y_max)
            .map_err(|e| draw_err(&e))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("force (fraction of the 95th percentile)")
            .draw()
            .map_err(|e| draw_err(&e))?;
        let mut lines = Vec::new();
        let mut first = true;
        for seg in segments(truth.iter().copied()) {
            let drawn = chart
                .draw_series(LineSeries::new(seg, TRUTH.stroke_width(2)))
                .map_err(|e| draw_err(&e))?;
            if first {
                drawn.label("measured").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], TRUTH.stroke_width(2))
                });
                first = false;
            }
        }
        if !first {
            lines.push("measured".to_string());
        }
        for (i, run) in runs.iter().enumerate() {
            let colour = RUN_COLOURS[i % RUN_COLOURS.len()];
            let pairs: Vec<(f64, f64)> = run
                .rows
                .iter()
                .filter_map(|p| Some((p.force?, p.force_measured?)))
                .collect();
            let label = if pairs.is_empty() {
                run.name.clone()
            } else {
                let mse =
                    pairs.iter().map(|(a, b)| (a - b).powi(2)).sum::<f64>() / pairs.len() as f64;
                format!("{} (RMSE {:.3})", run.name, mse.sqrt())
            };
            let mut labelled = false;
            for seg in segments(run.rows.iter().map(|p| (p.t_s, p.force))) {
                let drawn = chart
                    .draw_series(LineSeries::new(seg, colour.stroke_width(1)))
                    .map_err(|e| draw_err(&e))?;
                if !labelled {
                    drawn.label(label.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                    });
                    labelled = true;
                }
            }
            lines.push(label);
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(|e| draw_err(&e))?;
        panels.push(PanelSummary {
            title: title.to_string(),
            metric: "force",
            lines,
            markers: Vec::new(),
        });
    }
    root.present().map_err(|e| draw_err(&e))?;
    Ok(FigureSummary { panels })
}
