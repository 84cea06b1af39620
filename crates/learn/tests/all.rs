//! This crate's integration tests as one test binary: each file below is a module here
//! (`#[path]`, so the files stay where they are) and a test's name is `FILE::NAME`, e.g.
//! `cargo test -p wristemg-learn --test all cv::`.
//! One binary links the dependencies once, where a binary per file linked them again for
//! every file. A new file in tests/ goes here or into Cargo.toml as a `[[test]]` of its own
//! (the crate sets `autotests = false`); the testkit test `every_test_file_is_built` fails
//! when a file is in neither.

// Each file keeps its own `mod common;` (a copy of tests/common per file, as when every file
// was a binary of its own), so that the files stay unchanged.
#![allow(clippy::duplicate_mod)]

#[path = "cv.rs"]
mod cv;
#[path = "fuzz_regressions.rs"]
mod fuzz_regressions;
#[path = "knn.rs"]
mod knn;
#[path = "metrics_mrmr.rs"]
mod metrics_mrmr;
#[path = "mrmr_golden.rs"]
mod mrmr_golden;
#[path = "pca.rs"]
mod pca;
#[path = "total.rs"]
mod total;
#[path = "tree.rs"]
mod tree;
