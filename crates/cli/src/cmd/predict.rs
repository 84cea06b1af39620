//! `wristemg predict`: per-sample predictions of a model on a recording.

use super::common::ReadArgs;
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
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let model = Model::load(&args.model)?;
    let rec = wristemg_io::read_recording(&args.recording, &args.read.options()?)
        .with_context(|| format!("reading {}", args.recording.display()))?;
    let rows = predict_recording(&model, &rec)?;
    match &args.out {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("writing {}", p.display()))?;
            write_csv(&rows, f)?;
            let agree = agreement(&rows);
            eprintln!(
                "wrote {} predictions to {}{}",
                rows.len(),
                p.display(),
                agree.map_or(String::new(), |a| format!(
                    " (agreement with the recording's labels: {:.1}%)",
                    100.0 * a
                ))
            );
        }
        None => write_csv(&rows, std::io::stdout().lock())?,
    }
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

fn write_csv(rows: &[PredictionRow], w: impl Write) -> Result<()> {
    let mut w = csv::Writer::from_writer(w);
    w.write_record([
        "sample",
        "t_s",
        "gesture",
        "share",
        "force",
        "force_raw",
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
            r.label.clone().unwrap_or_default(),
        ])?;
    }
    w.flush()?;
    Ok(())
}
