//! This crate's integration tests as one test binary: each file below is a module here
//! (`#[path]`, so the files stay where they are) and a test's name is `FILE::NAME`, e.g.
//! `cargo test -p wristemg-pipeline --test all calibrated::`.
//! One binary links the dependencies once, where a binary per file linked them again for
//! every file. A new file in tests/ goes here or into Cargo.toml as a `[[test]]` of its own
//! (the crate sets `autotests = false`); the testkit test `every_test_file_is_built` fails
//! when a file is in neither.
//!
//! Test binaries of their own (Cargo.toml):
//! - `out_of_memory.rs`: installs a global allocator that refuses chosen sizes, which would
//!   apply to every test of this binary.

#[path = "calibrated.rs"]
mod calibrated;
#[path = "calibrated_force.rs"]
mod calibrated_force;
#[path = "chain.rs"]
mod chain;
#[path = "fuzz_regressions.rs"]
mod fuzz_regressions;
#[path = "golden.rs"]
mod golden;
#[path = "safety.rs"]
mod safety;
#[path = "study.rs"]
mod study;
#[path = "transfer.rs"]
mod transfer;
