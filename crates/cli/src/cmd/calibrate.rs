//! `wristemg calibrate`: a new wearer's normalisation constants from a short recording (rest
//! and MVC, e.g. the `mvcflex`/`mvcext` tasks of `wristemg record --protocol pilot`), written
//! as a calibration file for `wristemg run --calibration`.
//!
//! The constants are computed as training computes them (`wristemg_pipeline` prepare: the
//! chain's down-sampling and envelope, then the configured percentile of each channel's
//! envelope over all the given recordings, or their first `--calibration-s` seconds), with
//! the pre-processing of `--model` (or the reference defaults). For a force model that
//! subtracts a rest level (`rest_mvc_ridge`, `rest_mvc_linear`) the file also carries each
//! channel's rest level (its `rest_percentile`) and the model's checksum, and the scales
//! are the distances from the rest levels to the high percentile.

use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use wristemg_chain::ChainConfig;
use wristemg_chain::calibration::{
    CALIBRATION_FORMAT, CALIBRATION_VERSION, Calibration, RestLevels,
};

/// Arguments of `wristemg calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The calibration recordings of the new wearer (any format wristemg reads), e.g. rest
    /// and maximal contractions.
    #[arg(required = true, value_name = "RECORDING")]
    pub recordings: Vec<PathBuf>,
    /// The calibration file to write (refused if it exists).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Take the pre-processing (rate, envelope, percentile) from this model, so the
    /// constants match it.
    #[arg(long, value_name = "MODEL")]
    pub model: Option<PathBuf>,
    /// The wearer's id (default: the recordings' subject).
    #[arg(long, value_name = "ID")]
    pub subject: Option<String>,
    /// Also write `--model` with this calibration applied, as a model file of its own
    /// (refused if it exists): its `calibration` field names the calibration file, its
    /// SHA-256 and the trained constants it replaced, so the file says what it carries.
    #[arg(long, value_name = "FILE", requires = "model")]
    pub model_out: Option<PathBuf>,
    /// Use only the first SECONDS of each recording (default: all of it; for a model trained
    /// with `--calibration-s`, the model's seconds for its adaptation). For such a model the
    /// recordings must hold labelled gestures (e.g. the Myo data set's `classe_<i>.dat`
    /// files of one cycle, one per gesture); for a force model (`--pipeline best` of
    /// `--task fe`) they must span rest and the wearer's strongest effort (e.g. the start of
    /// a grip recording with its squeezes up to the maximum).
    #[arg(long, value_name = "SECONDS", requires = "model")]
    pub calibration_s: Option<f64>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    for (flag, out) in [
        ("--out", Some(&args.out)),
        ("--model-out", args.model_out.as_ref()),
    ] {
        if let Some(out) = out
            && out.exists()
        {
            bail!(
                "{} exists already: choose another {flag} (nothing is overwritten)",
                out.display()
            );
        }
    }
    if args.model_out.is_some() && args.model_out.as_ref() == Some(&args.out) {
        bail!("--out and --model-out name the same file");
    }
    let model = args
        .model
        .as_deref()
        .map(wristemg_stream::load_model)
        .transpose()?;
    let pre = match &model {
        Some(m) => m.config.preprocess.clone(),
        None => ChainConfig::default().preprocess,
    };
    let mut channels = None;
    let mut unit = None;
    let mut subject = args.subject.clone();
    let mut sources = Vec::new();
    let mut recordings = Vec::new();
    for p in &args.recordings {
        let rec = wristemg_io::read_recording(p, &Default::default())
            .with_context(|| format!("reading {}", p.display()))?;
        match channels {
            None => channels = Some(rec.channels()),
            Some(c) if c != rec.channels() => bail!(
                "{} has {} channels, the first recording {c}",
                p.display(),
                rec.channels(),
            ),
            _ => {}
        }
        match unit {
            None => unit = Some(rec.meta.emg_unit),
            Some(u) if u != rec.meta.emg_unit => {
                bail!(
                    "{} holds EMG in {}, the first recording in {u}",
                    p.display(),
                    rec.meta.emg_unit
                )
            }
            _ => {}
        }
        subject.get_or_insert_with(|| rec.meta.subject.clone());
        sources.push(p.display().to_string());
        recordings.push(rec);
    }
    // The constants as training computes a subject's (a model without normalisation, the
    // raw-signal pipelines, keeps constants of one); with a rest percentile (the force
    // pipelines) also each channel's rest level.
    let wc = wristemg_pipeline::adapt::wearer_constants(&pre, &recordings, args.calibration_s)
        .with_context(|| format!("computing the constants from {}", sources.join(", ")))?;
    let rest = match (&model, wc.rest) {
        (Some(m), Some(levels)) => {
            if m.calibration.is_some() {
                bail!(
                    "{} carries a calibration already: calibrate the trained model",
                    m.name()
                );
            }
            Some(RestLevels {
                model_checksum: m.checksum().to_string(),
                seconds: args.calibration_s,
                levels,
            })
        }
        (None, Some(_)) => bail!("a rest level needs --model (the calibration names its model)"),
        (_, None) => None,
    };
    let scales = wc.scales;
    let adaptation = match &model {
        Some(m) if m.fitted.adaptation.is_some() => {
            let ds = wristemg_core::Dataset {
                recordings,
                ..Default::default()
            };
            Some(
                wristemg_pipeline::adapt::user_adaptation(m, &ds, args.calibration_s)
                    .context("adapting the model to the wearer")?,
            )
        }
        _ => None,
    };
    let cal = Calibration {
        format: CALIBRATION_FORMAT.into(),
        version: CALIBRATION_VERSION,
        subject: subject.unwrap_or_default(),
        emg_unit: unit.unwrap_or_default(),
        preprocess: pre,
        scales,
        sources,
        adaptation,
        rest,
    };
    cal.save(&args.out).map_err(anyhow::Error::msg)?;
    outln!(
        "wrote {}: {} channels, constants {}",
        args.out.display(),
        cal.scales.len(),
        cal.scales
            .iter()
            .map(|s| format!("{s:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    if let Some(r) = &cal.rest {
        outln!(
            "rest levels ({}th percentile{}): {}",
            cal.preprocess.rest_percentile,
            r.seconds.map_or(String::new(), |s| format!(
                ", first {s} s of each recording"
            )),
            r.levels
                .iter()
                .map(|s| format!("{s:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    if let Some(a) = &cal.adaptation {
        outln!(
            "adaptation: channel shift {}, {}, {} class means (weight {})",
            a.channel_shift,
            if a.feature_mean.is_some() {
                "feature statistics"
            } else {
                "no feature statistics"
            },
            a.class_means.len(),
            a.weight
        );
    }
    if let (Some(mut model), Some(out)) = (model, &args.model_out) {
        // Read the calibration back as `run --calibration` would, so the recorded checksum
        // is the file's as written.
        let (cal, sha) = Calibration::load(&args.out).map_err(anyhow::Error::msg)?;
        let file = args.out.display().to_string();
        cal.apply(&mut model, &file, &sha)
            .map_err(anyhow::Error::msg)?;
        model.save(out)?;
        outln!(
            "wrote {}: the {} model with calibration {file} (sha256 {}) applied",
            out.display(),
            model.task.name(),
            &sha[..12]
        );
    }
    Ok(())
}
