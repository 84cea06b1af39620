//! Test support shared by the wristemg crates' tests and benches. Not for production code:
//! every crate takes it as a dev-dependency only, and it is never published.
//!
//! - [`tol`]: closeness checks with tolerances, and an assertion that names the first
//!   offending element.
//! - [`golden`]: readers for the golden files of `shared/golden` (CSV tables, JSON, the
//!   Butterworth sections), panicking with the file and row on anything unexpected.
//! - [`data`]: real data sets read from `../shared/data`, pilot P1's recordings, and the
//!   command that trains P1's GR model (shared by the pipeline and CLI tests).
//! - [`myo`]: the raw Myo armband `.dat` files of the real data.
//! - [`reference`](mod@reference): an envelope written independently of `wristemg-dsp` (direct form II
//!   transposed, from the golden filter coefficients), for tests that must not trust the crate
//!   they check.
//! - [`seeded`]: reproducible random numbers (`WRISTEMG_TEST_SEED`).
//! - [`netns`]: tests that keep every packet on this machine, inside a network namespace
//!   with only loopback (the LSL tests of the lsl crate and the CLI).
//! - The data paths of `wristemg_core::testing` ([`data_path`], [`golden_path`],
//!   [`shared_dir`]): the real data is read from `../shared` beside the checkout and never
//!   copied into the repository.
//!
//! Helpers here panic on failure (with the file and the position): they are for tests, where a
//! panic is the failure report.

pub use wristemg_core::testing::{data_path, golden_path, shared_dir};

pub mod data;
pub mod golden;
pub mod myo;
pub mod netns;
pub mod reference;
pub mod seeded;
pub mod tol;

// The check that every file in a crate's tests/ is compiled into some test binary.
#[cfg(test)]
mod test_targets;

pub use golden::{read_csv, read_csv_signals, read_json};
pub use myo::read_myo_dat;
pub use tol::{assert_all_close, assert_close, close_rel, isclose};
