//! `wristemg demo`: the main job on an embedded default, with no data needed.

use anyhow::Result;

/// Arguments of `wristemg demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of simulated subjects.
    #[arg(long, default_value_t = 6)]
    pub subjects: usize,
    /// Random seed of the simulated cohort.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let recs = super::simulate::simulate(args.subjects, args.seed)?;
    super::simulate::write_all(&recs, dir.path())?;
    println!(
        "Simulated the paper's protocol: {} subjects x 2 hands, {} recordings (seed {}).\n",
        args.subjects,
        recs.len(),
        args.seed
    );
    let ds = wristemg_io::read_path(dir.path(), &wristemg_io::ReadOptions::default())?;
    print!("{}", wristemg_io::inspect::summarize(&ds));
    Ok(())
}
