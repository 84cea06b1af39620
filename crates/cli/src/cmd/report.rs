//! `wristemg report`: the HTML report of a study, and the figure of one recording for
//! `inspect --plot`. The drawing is in wristemg-report; this reads the inputs.

use super::read_args::ReadArgs;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use wristemg_pipeline::{Model, PredictionRow, StudyResult, predict_recording};

/// Arguments of `wristemg report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A study's JSON (from `wristemg study --json`).
    pub study: PathBuf,
    /// The folder to write `report.html` and its figures (SVG and PNG) into.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Models (from `wristemg train`) whose predictions on `--recording` are added as time
    /// courses (Figures 5-7), all of one task.
    #[arg(long, value_name = "MODEL", num_args = 1.., requires = "recording")]
    pub predict: Vec<PathBuf>,
    /// Recordings to predict on with the `--predict` models (one figure each).
    #[arg(long, value_name = "FILE", requires = "predict")]
    pub recording: Vec<PathBuf>,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// One recording's predictions: the figure's title and each model's (name, rows).
type Predictions = (String, Vec<(String, Vec<PredictionRow>)>);

/// Reads a study JSON: every scheme's result (`schemes`) and the settings, if recorded.
pub fn read_study(path: &Path) -> Result<(Vec<StudyResult>, Option<serde_json::Value>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let doc: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let schemes = match doc.get("schemes") {
        Some(s) => s.clone(),
        None => serde_json::Value::Array(vec![doc.clone()]),
    };
    let results: Vec<StudyResult> = serde_path_to_error::deserialize(schemes).map_err(|e| {
        anyhow::anyhow!(
            "{}: field schemes{}: {} (expected a study written by `wristemg study --json`)",
            path.display(),
            match e.path().to_string().as_str() {
                "." => String::new(),
                p => p.to_string(),
            },
            e.inner()
        )
    })?;
    if results.is_empty() {
        bail!(
            "{}: field schemes: expected at least one scheme's result, found none",
            path.display()
        );
    }
    Ok((results, doc.get("settings").cloned()))
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let (results, settings) = read_study(&args.study)?;
    let mut models = Vec::new();
    for p in &args.predict {
        let m = Model::load(p)?;
        if let Some((q, first)) = models
            .first()
            .map(|(q, m): &(PathBuf, Model)| (q.clone(), m))
        {
            if first.task != m.task {
                bail!(
                    "--predict {}: a {} model, {} is {}",
                    p.display(),
                    m.task.name(),
                    q.display(),
                    first.task.name()
                );
            }
        }
        models.push((p.clone(), m));
    }
    // Predictions per recording: (title, [(model name, rows)]).
    let mut predictions: Vec<Predictions> = Vec::new();
    for rec_path in &args.recording {
        let mut runs = Vec::new();
        let mut task_name = "";
        for (p, m) in &models {
            let rec = args.read.read_recording(rec_path, &m.config.preprocess)?;
            let rows = predict_recording(m, &rec).with_context(|| {
                format!("predicting {} with {}", rec_path.display(), p.display())
            })?;
            let n = m.fitted.channels.len();
            let stem = p
                .file_stem()
                .map_or_else(|| "model".into(), |s| s.to_string_lossy());
            runs.push((
                format!("{stem} ({n} channel{})", if n == 1 { "" } else { "s" }),
                rows,
            ));
            task_name = match m.task {
                wristemg_pipeline::Task::Gr => "Gesture recognition",
                wristemg_pipeline::Task::Fe => "Force estimation",
            };
        }
        predictions.push((
            format!("{task_name} on {}", wristemg_report::display_name(rec_path)),
            runs,
        ));
    }
    let page = write(
        &results,
        settings,
        &args.study.display().to_string(),
        &predictions,
        &args.out,
    )?;
    eprintln!("wrote {}", page.display());
    Ok(())
}

fn write(
    results: &[StudyResult],
    settings: Option<serde_json::Value>,
    source: &str,
    predictions: &[Predictions],
    dir: &Path,
) -> Result<PathBuf> {
    let input = wristemg_report::ReportInput {
        results,
        source: source.to_string(),
        settings,
        timecourses: predictions
            .iter()
            .map(|(title, runs)| wristemg_report::Timecourse {
                title: title.clone(),
                runs: runs
                    .iter()
                    .map(|(name, rows)| wristemg_report::Run {
                        name: name.clone(),
                        rows,
                    })
                    .collect(),
            })
            .collect(),
    };
    Ok(wristemg_report::write_report(&input, dir)?.page)
}

/// `study --report DIR`: the report of results just computed.
pub fn write_report(
    results: &[StudyResult],
    settings: Option<serde_json::Value>,
    source: &str,
    dir: &Path,
) -> Result<PathBuf> {
    write(results, settings, source, &[], dir)
}

/// `inspect RECORDING --plot OUT`: the figure of the one recording `ds` holds.
pub fn plot_recording(ds: &wristemg_core::Dataset, path: &Path, out: &Path) -> Result<()> {
    wristemg_report::ImageFormat::from_path(out)?;
    let rec = match ds.recordings.as_slice() {
        [rec] => rec,
        recs => bail!(
            "--plot {}: expected one recording file, {} holds {}",
            out.display(),
            path.display(),
            recs.len()
        ),
    };
    let cfg = wristemg_pipeline::ChainConfig::reference();
    let fig = wristemg_report::recording_figure(rec, &cfg.preprocess, out)?;
    eprintln!("wrote {} ({} panels)", out.display(), fig.panels.len());
    Ok(())
}
