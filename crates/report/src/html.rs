//! The study report: one self-contained HTML page (figures inlined as PNG `data:` URIs; no
//! external script, font, style or image) with every figure also written beside it as SVG
//! and PNG.
//!
//! The page holds Figure 4 for every scheme side by side, the mRMR scores per channel and
//! subject, the PCA components kept, the confusion matrices (GR, summed over subjects), the
//! settings and the data summary, and optionally time courses (Figures 5-7). A small inline
//! script records, once the page has loaded, how many images decoded and how many resources
//! were fetched from anywhere but the page itself, into `data-` attributes of `<body>`, so a
//! headless browser can check the page without a debugging protocol.

use crate::figure::heatmap::{Grid, heatmap_figure};
use crate::figure::timecourse::{Run, gesture_label};
use crate::{ReportError, channel_figure, output, timecourse_figure};
use base64::Engine as _;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use wristemg_pipeline::{ChannelSet, StudyResult};

/// One time-course figure of the report (Figures 5-7): the models' runs on one recording.
#[derive(Debug, Clone)]
pub struct Timecourse<'a> {
    /// Figure title (e.g. `Gesture recognition on dm_log_..._dynamic.dat.csv`).
    pub title: String,
    /// The models' predictions.
    pub runs: Vec<Run<'a>>,
}

/// What the report is made of.
#[derive(Debug, Clone)]
pub struct ReportInput<'a> {
    /// The study's results, one per scheme, all of one task.
    pub results: &'a [StudyResult],
    /// Where the study came from (data folder or study JSON), for the page's heading.
    pub source: String,
    /// The chain settings that produced it, if known (printed as JSON).
    pub settings: Option<serde_json::Value>,
    /// Time courses to add.
    pub timecourses: Vec<Timecourse<'a>>,
}

/// What [`write_report`] wrote.
#[derive(Debug, Clone)]
pub struct ReportSummary {
    /// The HTML page.
    pub page: PathBuf,
    /// The figures beside it, SVG and PNG of each, in page order.
    pub figures: Vec<PathBuf>,
}

/// Most classes a confusion matrix may have.
const MAX_CLASSES: usize = 64;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes `name.svg` and `name.png` in `dir` with `draw`, returns the `<figure>` markup.
fn figure(
    dir: &Path,
    name: &str,
    caption: &str,
    files: &mut Vec<PathBuf>,
    draw: impl FnOnce(&Path) -> Result<(), ReportError>,
) -> Result<String, ReportError> {
    let svg = dir.join(format!("{name}.svg"));
    draw(&svg)?;
    let text = std::fs::read_to_string(&svg).map_err(|e| ReportError::Draw {
        path: svg.display().to_string(),
        reason: e.to_string(),
    })?;
    let png = dir.join(format!("{name}.png"));
    // Shown at its design size (one CSS pixel per SVG pixel), so a column figure is not
    // blown up to the page's width.
    let width = output::parse_svg(&text)
        .map(|t| t.size().width().round())
        .unwrap_or(1080.0);
    let bytes =
        output::svg_to_png(&text, output::PNG_SCALE).map_err(|reason| ReportError::Draw {
            path: png.display().to_string(),
            reason,
        })?;
    std::fs::write(&png, &bytes).map_err(|e| ReportError::Draw {
        path: png.display().to_string(),
        reason: e.to_string(),
    })?;
    files.push(svg);
    files.push(png);
    let b64 = base64::engine::general_purpose::STANDARD.encode(&bytes);
    Ok(format!(
        "<figure><img width=\"{width}\" alt=\"{alt}\" src=\"data:image/png;base64,{b64}\">\
         <figcaption>{cap} <span class=\"files\">(files: {name}.svg, {name}.png)</span></figcaption></figure>\n",
        alt = esc(caption),
        cap = esc(caption),
    ))
}

/// Writes the report into `dir` (created if missing): `report.html` and the figures.
///
/// Errors: no results, results of two tasks, a figure that cannot be drawn, or a file that
/// cannot be written (named in the error).
pub fn write_report(input: &ReportInput<'_>, dir: &Path) -> Result<ReportSummary, ReportError> {
    let results = input.results;
    let first = results.first().ok_or_else(|| ReportError::Empty {
        what: "report",
        reason: "no study results".into(),
    })?;
    std::fs::create_dir_all(dir).map_err(|e| ReportError::Draw {
        path: dir.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut files = Vec::new();
    let mut body = String::new();
    let gr = first.task == "gr";
    let task = if gr {
        "gesture recognition (GR, KNN)"
    } else {
        "force estimation (FE, regression tree)"
    };
    let _ = writeln!(
        body,
        "<h1>wristemg channel study: {}</h1>\n<p>Source: <code>{}</code>. Schemes: {}.</p>",
        esc(task),
        esc(&input.source),
        esc(&results
            .iter()
            .map(|r| {
                format!(
                    "{}{}",
                    r.cv,
                    if r.leakage_free {
                        " (leakage-free)"
                    } else {
                        " (optimistic: samples shuffled)"
                    }
                )
            })
            .collect::<Vec<_>>()
            .join(", "))
    );

    // Data summary and settings.
    body += "<h2>Data</h2>\n<table><tr><th>scheme</th><th>subjects</th><th>recordings</th>\
             <th>instances</th><th>stride</th><th>normalisation</th><th>envelope</th></tr>\n";
    for r in results {
        let d = &r.data;
        let _ = writeln!(
            body,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&r.cv),
            d.subjects,
            d.recordings,
            d.instances,
            d.stride,
            esc(&d.normalisation),
            esc(&r.envelope)
        );
    }
    body += "</table>\n";

    body += "<h2>Metric against the number of channels (Figure 4)</h2>\n";
    body += &figure(
        dir,
        "fig4",
        "Each scheme side by side, one line per subject and their mean; the shuffled scheme \
         (the paper's) lets neighbouring windows leak between training and test folds.",
        &mut files,
        |p| channel_figure(results, p).map(|_| ()),
    )?;

    // mRMR scores per channel and subject.
    body += "<h2>mRMR scores per channel and subject</h2>\n";
    let k = first.ranking.scores.len();
    let mut rows: Vec<(String, Vec<f64>)> = first
        .per_subject
        .iter()
        .map(|s| (s.subject.clone(), s.ranking.scores.clone()))
        .collect();
    rows.push(("pooled".into(), first.ranking.scores.clone()));
    if k > 0 && rows.iter().all(|r| r.1.len() == k) {
        let max = rows
            .iter()
            .flat_map(|r| r.1.iter().copied())
            .filter(|v| v.is_finite())
            .fold(1e-12, f64::max);
        let grid = Grid {
            title: "Normalised mRMR score of each channel (each row sums to 1)".into(),
            rows: rows.iter().map(|r| r.0.clone()).collect(),
            cols: (1..=k).map(|c| c.to_string()).collect(),
            row_axis: "subject".into(),
            col_axis: "channel (score, unitless)".into(),
            shade: rows
                .iter()
                .flat_map(|r| r.1.iter().map(|v| v.is_finite().then(|| v / max)))
                .collect(),
            text: rows
                .iter()
                .flat_map(|r| r.1.iter().map(|v| format!("{v:.2}")))
                .collect(),
        };
        body += &figure(
            dir,
            "mrmr",
            "mRMR score per channel, per subject (on all the subject's instances) and pooled.",
            &mut files,
            |p| heatmap_figure(&grid, p).map(|_| ()),
        )?;
    }
    body += "<table><tr><th>subject</th><th>ranking, best first (1-based)</th></tr>\n";
    for (name, order) in first
        .per_subject
        .iter()
        .map(|s| (s.subject.as_str(), &s.ranking.order))
        .chain(std::iter::once(("pooled", &first.ranking.order)))
    {
        let _ = writeln!(body, "<tr><td>{}</td><td>{:?}</td></tr>", esc(name), order);
    }
    body += "</table>\n";

    // PCA components kept.
    body += "<h2>PCA components kept (mean over folds and subjects)</h2>\n";
    let sets: Vec<ChannelSet> = {
        let mut v: Vec<ChannelSet> = results
            .iter()
            .flat_map(|r| r.pca_components.keys().cloned())
            .collect();
        v.sort();
        v.dedup();
        v
    };
    body += "<table><tr><th>scheme</th>";
    for s in &sets {
        let _ = write!(body, "<th>{}</th>", esc(&s.label()));
    }
    body += "</tr>\n";
    for r in results {
        let _ = write!(body, "<tr><td>{}</td>", esc(&r.cv));
        for s in &sets {
            let _ = write!(
                body,
                "<td>{}</td>",
                r.pca_components
                    .get(s)
                    .map_or("-".to_string(), |v| format!("{v:.1}"))
            );
        }
        body += "</tr>\n";
    }
    body += "</table>\n";

    // Confusion matrices (GR), summed over subjects, at the largest channel count.
    if gr {
        body += "<h2>Confusion matrices (summed over subjects)</h2>\n";
        for r in results {
            let Some(set) = r
                .per_subject
                .iter()
                .flat_map(|s| s.confusion_by_set.keys())
                .filter(|s| s.top_k().is_some())
                .max()
                .cloned()
            else {
                continue;
            };
            let mut classes: Vec<String> = Vec::new();
            for s in &r.per_subject {
                if let Some(c) = s.confusion_by_set.get(&set) {
                    for n in &c.classes {
                        if !classes.contains(n) {
                            classes.push(n.clone());
                        }
                    }
                }
            }
            let m = classes.len();
            // The classes come from the study file: check their number before the m x m
            // table is allocated (GR has at most seven gestures).
            if m > MAX_CLASSES {
                return Err(ReportError::Empty {
                    what: "confusion matrix",
                    reason: format!(
                        "scheme {}: field confusion_by_set.classes names {m} classes, expected at most {MAX_CLASSES}",
                        r.cv
                    ),
                });
            }
            let mut counts = vec![0u64; m * m];
            for s in &r.per_subject {
                if let Some(c) = s.confusion_by_set.get(&set) {
                    for (i, row) in c.counts.iter().enumerate() {
                        for (j, n) in row.iter().enumerate() {
                            let (Some(a), Some(b)) = (
                                classes.iter().position(|x| Some(x) == c.classes.get(i)),
                                classes.iter().position(|x| Some(x) == c.classes.get(j)),
                            ) else {
                                continue;
                            };
                            counts[a * m + b] += n;
                        }
                    }
                }
            }
            if m == 0 {
                continue;
            }
            let totals: Vec<u64> = (0..m)
                .map(|i| counts[i * m..(i + 1) * m].iter().sum())
                .collect();
            let grid = Grid {
                title: format!("Confusion matrix, {}, top {} channels", r.cv, set.label()),
                rows: classes.iter().map(|c| gesture_label(c)).collect(),
                cols: classes.iter().map(|c| gesture_label(c)).collect(),
                row_axis: "true gesture".into(),
                col_axis: "predicted gesture (share of the row, %)".into(),
                shade: (0..m * m)
                    .map(|i| {
                        let t = totals[i / m];
                        (t > 0).then(|| counts[i] as f64 / t as f64)
                    })
                    .collect(),
                text: (0..m * m)
                    .map(|i| {
                        let t = totals[i / m];
                        if t == 0 {
                            "-".into()
                        } else {
                            format!("{:.0}", 100.0 * counts[i] as f64 / t as f64)
                        }
                    })
                    .collect(),
            };
            body += &figure(
                dir,
                &format!("confusion_{}", r.cv),
                &format!(
                    "{}: true gesture (rows) against predicted (columns), % of each row, top {} channels.",
                    r.cv,
                    set.label()
                ),
                &mut files,
                |p| heatmap_figure(&grid, p).map(|_| ()),
            )?;
        }
    }

    for (i, tc) in input.timecourses.iter().enumerate() {
        if i == 0 {
            body += "<h2>Predictions over time (Figures 5-7)</h2>\n";
        }
        body += &figure(
            dir,
            &format!("timecourse_{}", i + 1),
            &tc.title,
            &mut files,
            |p| timecourse_figure(&tc.runs, &tc.title, p).map(|_| ()),
        )?;
    }

    body += "<h2>Settings</h2>\n";
    match &input.settings {
        Some(s) => {
            let text = serde_json::to_string_pretty(s).unwrap_or_default();
            let _ = writeln!(body, "<pre>{}</pre>", esc(&text));
        }
        None => body += "<p>The study file does not record its chain settings.</p>\n",
    }

    let page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width\">\
         <title>wristemg study report</title>\n<style>{STYLE}</style></head>\n\
         <body>\n{body}<script>{SCRIPT}</script>\n</body></html>\n"
    );
    let path = dir.join("report.html");
    std::fs::write(&path, page).map_err(|e| ReportError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    Ok(ReportSummary {
        page: path,
        figures: files,
    })
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#333}\
figure{margin:1em 0}img{max-width:100%;height:auto;border:1px solid #eee}\
figcaption{font-size:0.9em}.files{color:#777}table{border-collapse:collapse;margin:0.5em 0}\
td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}pre{background:#f6f6f6;padding:0.5em;overflow:auto}";

/// Records into `<body>` whether the images decoded and whether anything was fetched.
const SCRIPT: &str = "window.addEventListener('load',function(){\
var imgs=Array.prototype.slice.call(document.images);\
var ok=imgs.filter(function(i){return i.complete&&i.naturalWidth>0;}).length;\
var fetched=performance.getEntriesByType('resource').filter(function(e){return e.name.indexOf('data:')!==0;}).length;\
document.body.setAttribute('data-images',String(imgs.length));\
document.body.setAttribute('data-images-ok',String(ok));\
document.body.setAttribute('data-fetched',String(fetched));\
document.body.setAttribute('data-checked','yes');});";
