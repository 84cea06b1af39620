//! `wristemg train`: one model file holding the whole pipeline.

use super::chain_args::{ChainArgs, SelectArgs, parse_channel_list};
use super::read_args::ReadArgs;
use anyhow::{Context, Result};
use std::path::PathBuf;
use wristemg_pipeline::Metric;
use wristemg_pipeline::train::TrainOptions;

/// Arguments of `wristemg train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A data-set folder or file.
    pub data: PathBuf,
    #[command(flatten)]
    pub select: SelectArgs,
    /// Channels to use, 1-based: a list, a range or both (e.g. `2,5,8`, `1..8`, `1..3,7`).
    /// Default: the mRMR top 3 on the training data.
    #[arg(long, value_name = "LIST")]
    pub channels: Option<String>,
    /// The model file to write (JSON).
    #[arg(long, value_name = "MODEL")]
    pub out: PathBuf,
    /// Cross-validation scheme whose metrics are stored in the model (`none` to skip).
    #[arg(long, default_value = "blocked5")]
    pub cv: String,
    #[command(flatten)]
    pub calibration: super::chain_args::UserCalibrationArgs,
    #[command(flatten)]
    pub quiet: super::progress::QuietArg,
    #[command(flatten)]
    pub chain: ChainArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let task = args.select.task()?;
    let cfg = args.chain.config(task)?;
    wristemg_pipeline::start_worker_threads()?;
    let ds = args.read.read(&args.data, &cfg.preprocess)?;
    let mut sel = args.select.selection()?;
    // `train` uses the training tasks only; test tasks are for `study --cv tasks`.
    if !args.select.train_tasks.is_empty() {
        sel.tasks = Some(args.select.train_tasks.clone());
    }
    let cv = if args.cv == "none" {
        None
    } else if args.cv.trim().eq_ignore_ascii_case("transfer") {
        anyhow::bail!(
            "--cv transfer: train stores the metrics of a scheme within its own data set; \
             the transfer to another data set is measured by `wristemg study --cv transfer \
             --test-data DIR`"
        );
    } else {
        Some(super::study::cv_scheme(&args.cv, &cfg, 0, &args.select)?)
    };
    let opts = TrainOptions {
        task,
        channels: args
            .channels
            .as_deref()
            .map(parse_channel_list)
            .transpose()?,
        top: 3,
        cv,
        data_path: args.data.display().to_string(),
    };
    let bar = super::progress::Bar::new(args.quiet);
    let model = match args.calibration.calibration_s {
        Some(secs) => {
            let uc = wristemg_pipeline::UserCalibration::parse(
                secs,
                &args.calibration.calibration_steps,
            )
            .context("--calibration-s / --calibration-steps")?;
            wristemg_pipeline::adapt::train_adaptable(&cfg, &ds, &sel, &opts, &uc, &bar)
        }
        None => wristemg_pipeline::train_with_progress(&cfg, &ds, &sel, &opts, &bar),
    }
    .with_context(|| format!("training on {}", args.data.display()))?;
    bar.finish();
    model.save(&args.out)?;
    let t = &model.training;
    let chans: Vec<usize> = model.fitted.channels.iter().map(|c| c + 1).collect();
    outln!(
        "{} model on channels {} ({}): {} instances from {} recording{} of {} subject{} ({}), \
         {} PCA components, normalisation from {}",
        model.task.name(),
        super::study::channel_numbers(&chans),
        t.channel_choice,
        t.instances,
        t.recordings,
        if t.recordings == 1 { "" } else { "s" },
        t.subjects.len(),
        if t.subjects.len() == 1 { "" } else { "s" },
        t.subjects.join(", "),
        t.pca_components,
        t.normalisation
    );
    if let Some(cv) = &model.cv {
        outln!(
            "cross-validated ({}): {}",
            cv["cv"].as_str().unwrap_or("?"),
            metric_words(&cv["mean"])
        );
        if let Some(per) = cv["per_subject"].as_array().filter(|p| p.len() > 1) {
            for p in per {
                outln!(
                    "  {:<10} {}",
                    p["subject"].as_str().unwrap_or("?"),
                    metric_words(&p["metric"])
                );
            }
        }
    }
    outln!("wrote {}", args.out.display());
    Ok(())
}

/// A stored metric in words and units: `accuracy 87.9 %`, or `MdAPE 8.5 %, RMSE 0.054 ...`.
pub fn metric_words(v: &serde_json::Value) -> String {
    match serde_json::from_value::<Metric>(v.clone()) {
        Ok(Metric::Accuracy(a)) => format!("accuracy {:.1} %", 100.0 * a),
        Ok(Metric::Force { rmse, mdape, r2 }) => format!(
            "MdAPE {mdape:.1} %, RMSE {rmse:.3} (units of the 95th-percentile force), R2 {r2:.3}"
        ),
        Err(_) => "no metric (no test instance)".into(),
    }
}
