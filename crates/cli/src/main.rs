//! The `wristemg` command-line program: forearm surface EMG to wrist-exoskeleton commands.
//!
//! Each subcommand lives in its own module under `cmd/`; this file only parses the arguments,
//! dispatches, and turns errors into a message and an exit code.
//!
//! Exit codes: 0 success (also when stdout is closed early, e.g. piped into `head`, except
//! for `run`, whose output drives an actuator), 1 an error (the message names the file, line
//! or field), 2 a usage error (from clap); `run` adds 3 (a fault was latched), 4 (the source
//! failed), 5 (a sink failed or closed), 6 (the engine hung), see `cmd/run.rs`.

/// `println!` that never panics: `println!` panics when stdout is a closed pipe
/// (`wristemg train ... | head -1`). A closed pipe ends the program with exit code 0, any
/// other write error with a message and exit code 1.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout().lock(), $($arg)*) {
            $crate::stdout_failed(e)
        }
    }};
}
mod cmd;

/// A failed allocation that no `try_reserve` handles ends the program with a message and exit
/// code 1 instead of an abort (`wristemg_core::alloc`); the large ones name what they are.
#[global_allocator]
static ALLOC: wristemg_core::alloc::ReportingAlloc =
    wristemg_core::alloc::ReportingAlloc::new("wristemg: error: ");

/// Ends the program after a failed write to stdout (see `outln!`).
fn stdout_failed(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("wristemg: error: writing to stdout: {e}");
    std::process::exit(1);
}

use clap::{Parser, Subcommand};

/// Forearm surface EMG (Myo Armband) to commands for a wrist exoskeleton.
///
/// Reads the real recording formats (the acquisition logger's CSV, the Myo data set's raw
/// int16 .dat, MATLAB 5.0 MAT-files, generic CSV, wristemg's own .wemg), simulates the
/// paper's protocol, and runs the paper's processing chain (Pitzalis et al.).
#[derive(Parser, Debug)]
#[command(name = "wristemg", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Show what a recording file or a data-set folder holds: format, subjects, hands,
    /// sessions, tasks, durations, rates, channels, labels and quirks.
    Inspect(cmd::inspect::Args),
    /// Simulate the paper's protocol (both hands, five gestures, step-force grip) into a
    /// folder of .wemg recordings.
    Simulate(cmd::simulate::Args),
    /// The main job on an embedded default, no data needed: simulate the paper's cohort and
    /// run the GR and FE channel studies on it (paper-style table).
    Demo(cmd::demo::Args),
    /// The paper's channel study: accuracy (GR) or RMSE and MdAPE (FE) against the number of
    /// mRMR-ranked channels, per subject, under one or more cross-validation schemes.
    Study(cmd::study::Args),
    /// Train one model (GR or FE) on a data set and write it, with the whole pipeline, to a
    /// model file.
    Train(cmd::train::Args),
    /// Per-sample predictions of a model on a recording (gesture with vote share, or force).
    Predict(cmd::predict::Args),
    /// The real-time engine: models and controller sample by sample, from a source (replay,
    /// stdin, UDP, the simulator) to sinks (JSON lines, UDP, CSV).
    Run(cmd::run::Args),
    /// A guided, crash-safe recording session from the devices (or the simulators): what to
    /// do now, a countdown, the next step, a level bar per channel; one labelled .wemg file
    /// per task and forearm, synced every second.
    Record(cmd::record::Args),
    /// A new wearer's normalisation constants from a short rest + MVC recording, as a
    /// calibration file for `wristemg run --calibration`.
    Calibrate(cmd::calibrate::Args),
    /// The HTML report of a study (`study --json`): Figure 4 for every scheme, mRMR scores,
    /// PCA components, confusion matrices, settings; with `--predict`, Figures 5-7. Every
    /// figure also as SVG and PNG beside the page.
    Report(cmd::report::Args),
    /// Benchmarks: `bench latency` prints the per-sample compute of the whole chain.
    Bench(cmd::bench::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Study(a) => cmd::study::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Predict(a) => cmd::predict::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Report(a) => cmd::report::run(a),
    };
    if let Err(err) = result {
        if let Some(f) = err.downcast_ref::<cmd::run::RunFailure>() {
            eprintln!("wristemg run: {f}");
            std::process::exit(f.code);
        }
        if is_broken_pipe(&err) {
            std::process::exit(0);
        }
        eprintln!("wristemg: error: {}", message(&err));
        std::process::exit(1);
    }
}

/// The error and its causes, `: ` separated, as `{:#}` prints them, except that a cause whose
/// text its parent's message already ends with is not repeated (several library errors put
/// their cause in their own message and also report it as the source).
fn message(err: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut last = String::new();
    for e in err.chain() {
        let text = e.to_string();
        if !last.is_empty() && last.ends_with(&text) {
            last = text;
            continue;
        }
        if !out.is_empty() {
            out += ": ";
        }
        out += &text;
        last = text;
    }
    out
}

/// True when the error chain ends in a closed stdout (`wristemg inspect ... | head`).
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
