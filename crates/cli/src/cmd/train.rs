//! `wristemg train`: one model file holding the whole pipeline.

use super::chain_args::{ChainArgs, SelectArgs, parse_channel_list};
use super::read_args::ReadArgs;
use anyhow::{Context, Result};
use std::path::PathBuf;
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
    pub chain: ChainArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let cfg = args.chain.config()?;
    let task = args.select.task()?;
    let ds = args.read.read(&args.data, &cfg.preprocess)?;
    let mut sel = args.select.selection()?;
    // `train` uses the training tasks only; test tasks are for `study --cv tasks`.
    if !args.select.train_tasks.is_empty() {
        sel.tasks = Some(args.select.train_tasks.clone());
    }
    let cv = if args.cv == "none" {
        None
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
    let model = wristemg_pipeline::train(&cfg, &ds, &sel, &opts)
        .with_context(|| format!("training on {}", args.data.display()))?;
    model.save(&args.out)?;
    let t = &model.training;
    outln!(
        "{} model: channels {:?} ({}), {} instances from {} recordings of {:?}, {} PCA components, \
         normalisation from {}",
        model.task.name(),
        model
            .fitted
            .channels
            .iter()
            .map(|c| c + 1)
            .collect::<Vec<_>>(),
        t.channel_choice,
        t.instances,
        t.recordings,
        t.subjects,
        t.pca_components,
        t.normalisation
    );
    if let Some(cv) = &model.cv {
        outln!("cross-validated ({}): {}", cv["cv"], cv["mean"]);
    }
    outln!("wrote {}", args.out.display());
    Ok(())
}
