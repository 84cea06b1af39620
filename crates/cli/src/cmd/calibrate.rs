//! `wristemg calibrate`: a new wearer's normalisation constants from a short recording (rest
//! and MVC, e.g. the `mvcflex`/`mvcext` tasks of `wristemg record --protocol pilot`), written
//! as a calibration file for `wristemg run --calibration`.
//!
//! The constants are computed as training computes them (`wristemg_pipeline` prepare: the
//! chain's down-sampling and envelope, then the configured percentile of each channel's
//! envelope over all the given recordings), with the pre-processing of `--model` (or the
//! reference defaults).

use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use wristemg_chain::ChainConfig;
use wristemg_chain::calibration::{CALIBRATION_FORMAT, CALIBRATION_VERSION, Calibration};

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
    /// For a model trained with `--calibration-s`: the seconds taken from the start of each
    /// recording (default: the model's). The recordings must hold labelled gestures (e.g.
    /// the Myo data set's `classe_<i>.dat` files of one cycle, one per gesture).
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
    let mut cols: Vec<Vec<f64>> = Vec::new();
    let mut unit = None;
    let mut subject = args.subject.clone();
    let mut sources = Vec::new();
    let mut recordings = Vec::new();
    for p in &args.recordings {
        let rec = wristemg_io::read_recording(p, &Default::default())
            .with_context(|| format!("reading {}", p.display()))?;
        if cols.is_empty() {
            cols = vec![Vec::new(); rec.channels()];
        } else if cols.len() != rec.channels() {
            bail!(
                "{} has {} channels, the first recording {}",
                p.display(),
                rec.channels(),
                cols.len()
            );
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
        let prep = wristemg_pipeline::prepare::prepare(0, &rec, &pre)
            .with_context(|| format!("preparing {}", p.display()))?;
        for (c, col) in cols.iter_mut().enumerate() {
            col.extend(prep.envelope.channel(c));
        }
        sources.push(p.display().to_string());
        recordings.push(rec);
    }
    let mut scales = Vec::with_capacity(cols.len());
    // A model without normalisation (the raw-signal pipelines) keeps constants of one.
    let normalises = pre.norm_source != wristemg_chain::NormSource::None;
    for (c, mut col) in cols.into_iter().enumerate() {
        if !normalises {
            scales.push(1.0);
            continue;
        }
        let s = wristemg_dsp::percentile_in_place(&mut col, pre.norm_percentile)
            .with_context(|| format!("channel {}", c + 1))?;
        if !(s.is_finite() && s > 0.0) {
            bail!(
                "channel {}: the {}th percentile of its envelope is {s}: the channel is flat or \
                 disconnected; check the armband and record again",
                c + 1,
                pre.norm_percentile
            );
        }
        scales.push(s);
    }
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
        _ => {
            if args.calibration_s.is_some() {
                bail!("--calibration-s: the model was trained without a calibration");
            }
            None
        }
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
