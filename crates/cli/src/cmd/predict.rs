//! `wristemg predict`: per-sample predictions of a model on a recording.

use super::read_args::ReadArgs;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;
use wristemg_pipeline::{Model, PredictionRow, predict_recording};

/// Arguments of `wristemg predict`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file (from `wristemg train`).
    pub model: PathBuf,
    /// A recording file in any format wristemg reads.
    pub recording: PathBuf,
    /// Write the predictions as CSV here instead of stdout.
    #[arg(long, value_name = "CSV")]
    pub out: Option<PathBuf>,
    /// Draw the predictions against the recording's ground truth as a figure, SVG or PNG by
    /// the extension (GR: the label and the predicted gesture over time, the paper's
    /// Figure 5; FE: measured and estimated force, Figures 6-7).
    #[arg(long, value_name = "OUT.svg|OUT.png")]
    pub plot: Option<PathBuf>,
    /// More models of the same task to draw beside the first in `--plot` (repeatable; e.g. an
    /// 8-channel and a 3-channel model, as in the paper). The CSV holds the first model's.
    #[arg(long, value_name = "MODEL", requires = "plot")]
    pub also: Vec<PathBuf>,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let model = Model::load(&args.model)?;
    // The model's own settings: `--labels onset` relabels with the envelope it was trained on.
    let rec = args
        .read
        .read_recording(&args.recording, &model.config.preprocess)?;
    let rows = predict_recording(&model, &rec)?;
    if let Some(p) = &args.plot {
        plot(&args, &model, &rec, &rows, p)?;
    }
    match &args.out {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("writing {}", p.display()))?;
            write_csv(&rows, f)?;
            let duration = rows.last().map_or(0.0, |r| r.t_s);
            let score = match (agreement(&rows), force_error(&rows)) {
                (Some(a), _) => {
                    format!("; agreement with the recording's labels: {:.1}%", 100.0 * a)
                }
                (None, Some((rmse, mae))) => format!(
                    "; error against the measured force: RMSE {rmse:.3}, mean absolute {mae:.3} \
                     (units of the recording's 95th-percentile force above its minimum)"
                ),
                _ => String::new(),
            };
            eprintln!(
                "wrote {} predictions ({duration:.1} s) to {}{score}",
                rows.len(),
                p.display(),
            );
        }
        None => write_csv(&rows, std::io::stdout().lock())?,
    }
    Ok(())
}

/// The legend name of a model: its file name and channel count.
fn run_name(path: &std::path::Path, model: &Model) -> String {
    let stem = path
        .file_stem()
        .map_or_else(|| "model".into(), |s| s.to_string_lossy());
    let n = model.fitted.channels.len();
    format!("{stem} ({n} channel{})", if n == 1 { "" } else { "s" })
}

fn plot(
    args: &Args,
    model: &Model,
    rec: &wristemg_core::Recording,
    rows: &[PredictionRow],
    out: &std::path::Path,
) -> Result<()> {
    let mut others = Vec::new();
    for p in &args.also {
        let m = Model::load(p)?;
        if m.task != model.task {
            anyhow::bail!(
                "--also {}: a {} model, the first is {}",
                p.display(),
                m.task.name(),
                model.task.name()
            );
        }
        let r = predict_recording(&m, rec)
            .with_context(|| format!("predicting with {}", p.display()))?;
        others.push((run_name(p, &m), r));
    }
    let mut runs = vec![wristemg_report::Run {
        name: run_name(&args.model, model),
        rows,
    }];
    runs.extend(others.iter().map(|(name, r)| wristemg_report::Run {
        name: name.clone(),
        rows: r,
    }));
    let title = format!(
        "{} on {}",
        match model.task {
            wristemg_pipeline::Task::Gr => "Gesture recognition",
            wristemg_pipeline::Task::Fe => "Force estimation",
        },
        wristemg_report::display_name(&args.recording)
    );
    let fig = wristemg_report::timecourse_figure(&runs, &title, out)?;
    eprintln!(
        "wrote {} ({})",
        out.display(),
        fig.panels
            .iter()
            .map(|p| p.title.clone())
            .collect::<Vec<_>>()
            .join("; ")
    );
    Ok(())
}

/// Share of rows whose predicted gesture equals the recording's label (GR, labelled rows).
pub fn agreement(rows: &[PredictionRow]) -> Option<f64> {
    let labelled: Vec<&PredictionRow> = rows
        .iter()
        .filter(|r| r.label.is_some() && r.gesture.is_some())
        .collect();
    if labelled.is_empty() {
        return None;
    }
    let ok = labelled.iter().filter(|r| r.label == r.gesture).count();
    Some(ok as f64 / labelled.len() as f64)
}

/// FE: RMSE and mean absolute error of the filtered estimate against the measured force, over
/// the rows that have both (`None` when none has).
pub fn force_error(rows: &[PredictionRow]) -> Option<(f64, f64)> {
    let d: Vec<f64> = rows
        .iter()
        .filter_map(|r| Some(r.force? - r.force_measured?))
        .collect();
    if d.is_empty() {
        return None;
    }
    let n = d.len() as f64;
    Some((
        (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
        d.iter().map(|x| x.abs()).sum::<f64>() / n,
    ))
}

fn write_csv(rows: &[PredictionRow], w: impl Write) -> Result<()> {
    let mut w = csv::Writer::from_writer(w);
    w.write_record([
        "sample",
        "t_s",
        "gesture",
        "share",
        "force",
        "force_raw",
        "force_measured",
        "label",
    ])?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for r in rows {
        w.write_record([
            r.sample.to_string(),
            r.t_s.to_string(),
            r.gesture.clone().unwrap_or_default(),
            opt(r.share),
            opt(r.force),
            opt(r.force_raw),
            opt(r.force_measured),
            r.label.clone().unwrap_or_default(),
        ])?;
    }
    w.flush()?;
    Ok(())
}
