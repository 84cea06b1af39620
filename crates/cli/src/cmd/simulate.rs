//! `wristemg simulate`: the paper's protocol, simulated, written as .wemg files.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use wristemg_core::Recording;
use wristemg_sim::SimConfig;

/// Arguments of `wristemg simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (created if missing). One `.wemg` file per recording.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of simulated subjects (each recorded on both hands).
    #[arg(long, default_value_t = 6)]
    pub subjects: usize,
    /// Random seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let recs = simulate(args.subjects, args.seed)?;
    let n = write_all(&recs, &args.out)?;
    outln!(
        "wrote {n} recordings of {} subjects to {}",
        args.subjects,
        args.out.display()
    );
    Ok(())
}

/// Simulates a cohort with the default settings.
pub fn simulate(subjects: usize, seed: u64) -> Result<Vec<Recording>> {
    let cfg = SimConfig {
        subjects,
        seed,
        ..SimConfig::default()
    };
    wristemg_sim::simulate_cohort(&cfg).context("simulating the cohort")
}

/// The file name of a simulated recording: `<subject>_<hand>_<task>.wemg`.
pub fn file_name(r: &Recording) -> String {
    format!("{}_{}_{}.wemg", r.meta.subject, r.meta.hand, r.meta.task)
}

/// Writes each recording into `dir`; returns how many were written.
pub fn write_all(recs: &[Recording], dir: &Path) -> Result<usize> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for r in recs {
        let p = dir.join(file_name(r));
        wristemg_io::wemg::write(&p, r).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(recs.len())
}
