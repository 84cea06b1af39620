//! `wristemg inspect`: what a file or a data-set folder holds.

use super::read_args::{FilterArgs, ReadArgs};
use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `wristemg inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A recording file or a data-set folder (searched recursively).
    pub path: PathBuf,
    /// Print the stable JSON summary (schema in wristemg-io's `inspect` module docs) instead
    /// of the table.
    #[arg(long)]
    pub json: bool,
    /// Draw the recording (one file) as a figure, SVG or PNG by the extension: the raw EMG
    /// channels, their envelope, the force and the labels over time, quirks marked.
    #[arg(long, value_name = "OUT.svg|OUT.png")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub filter: FilterArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    // No chain settings here: onset labels use the reference envelope low-pass.
    let ds = args.read.read(
        &args.path,
        &wristemg_pipeline::ChainConfig::reference().preprocess,
    )?;
    let ds = args
        .filter
        .selection()
        .apply(ds)
        .with_context(|| format!("selecting from {}", args.path.display()))?;
    if let Some(out) = &args.plot {
        super::report::plot_recording(&ds, &args.path, out)?;
    }
    let summary = wristemg_io::inspect::summarize(&ds);
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &summary)?;
        writeln!(out)?;
    } else {
        write!(out, "{summary}")?;
    }
    Ok(())
}
