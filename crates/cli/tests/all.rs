//! This crate's integration tests as one test binary: each file below is a module here
//! (`#[path]`, so the files stay where they are) and a test's name is `FILE::NAME`, e.g.
//! `cargo test -p wristemg --test all bench_watchdog::`.
//! One binary links the dependencies once, where a binary per file linked them again for
//! every file. A new file in tests/ goes here or into Cargo.toml as a `[[test]]` of its own
//! (the crate sets `autotests = false`); the testkit test `every_test_file_is_built` fails
//! when a file is in neither.
//!
//! Test binaries of their own (Cargo.toml), since they need a process to themselves:
//! - `lsl.rs`: built with the `lsl` feature only (`.ci/lsl` runs it as `--test lsl`); each
//!   of its tests re-runs this binary in a network namespace by its exact name.

// Each file keeps its own `mod common;` (a copy of tests/common per file, as when every file
// was a binary of its own), so that the files stay unchanged.
#![allow(clippy::duplicate_mod)]

#[path = "bench_watchdog.rs"]
mod bench_watchdog;
#[path = "calibrate.rs"]
mod calibrate;
#[path = "calibrated_run.rs"]
mod calibrated_run;
#[path = "cli.rs"]
mod cli;
#[path = "formats.rs"]
mod formats;
#[path = "inspect_bad_input.rs"]
mod inspect_bad_input;
#[path = "progress.rs"]
mod progress;
#[path = "record.rs"]
mod record;
#[path = "report.rs"]
mod report;
#[path = "run.rs"]
mod run;
#[path = "run_myo.rs"]
mod run_myo;
#[path = "run_safety.rs"]
mod run_safety;
#[path = "safety.rs"]
mod safety;
#[path = "selection.rs"]
mod selection;
#[path = "transfer.rs"]
mod transfer;
#[path = "view.rs"]
mod view;
#[path = "words.rs"]
mod words;
