//! `wristemg demo`: the main job on an embedded default, with no data needed.
//!
//! Simulates the paper's cohort (six subjects, both hands, the five gestures with rest /
//! hold at MVC / relax, and the step-force grip), writes it as `.wemg` files, reads it back,
//! and runs the paper's gesture-recognition and force-estimation channel studies under the
//! paper's shuffled scheme and a leakage-free blocked scheme, printing the paper-style table.

use anyhow::{Context, Result};
use std::time::Instant;
use wristemg_pipeline::{
    ChainConfig, SchemeName, SchemeSpec, Selection, StudyData, StudyOptions, Task,
    run_study_with_progress,
};

/// Arguments of `wristemg demo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of simulated subjects (each recorded on both hands).
    #[arg(long, default_value_t = 6)]
    pub subjects: usize,
    /// Random seed of the simulated cohort.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Keep every S-th instance in the studies (features are still computed on the whole
    /// stream); 10 keeps the demo well under a minute on two cores.
    #[arg(long, default_value_t = 10, value_name = "S")]
    pub instance_stride: usize,
    #[command(flatten)]
    pub quiet: super::progress::QuietArg,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    let dir = tempfile::tempdir()?;
    let recs = super::simulate::simulate(args.subjects, args.seed)?;
    super::simulate::write_all(&recs, dir.path())?;
    let cfg = ChainConfig::reference();
    let ds = wristemg_pipeline::ReadSpec::default()
        .read_dataset(dir.path(), &cfg.preprocess)
        .context("reading the simulated cohort back")?;
    let summary = wristemg_io::inspect::summarize(&ds);
    outln!(
        "Simulated the paper's protocol (seed {}): {} subjects x 2 hands, {} recordings, {:.0} s \
         of 8-channel EMG at 200 Hz with dynamometer force, written as .wemg and read back.",
        args.seed,
        summary.subjects.len(),
        ds.recordings.len(),
        summary.total_duration_s
    );
    outln!("Tasks: {}\n", summary.tasks.join(", "));
    let bar = super::progress::Bar::new(args.quiet);
    for task in [Task::Gr, Task::Fe] {
        let sel = Selection {
            task: Some(task),
            instance_stride: Some(args.instance_stride),
            ..Selection::default()
        };
        let data = StudyData::build(&ds, &cfg, &sel)?;
        let mut results = Vec::new();
        for name in [SchemeName::Shuffled(5), SchemeName::Blocked(5)] {
            let scheme = SchemeSpec::new(name, &cfg, 0, &[], &[])?;
            results.push(run_study_with_progress(
                &cfg,
                &data,
                &StudyOptions {
                    task,
                    scheme,
                    counts: (1..=8).collect(),
                    fixed: vec![vec![1, 4, 7]],
                    exhaustive: false,
                },
                &bar,
            )?);
        }
        bar.finish();
        outln!(
            "{}",
            super::study::render(&results, task, "the simulated cohort")
        );
    }
    outln!("demo finished in {:.1} s", start.elapsed().as_secs_f64());
    Ok(())
}
