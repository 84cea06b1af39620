//! Real data sets and models the tests of several crates share: reading a folder of
//! `../shared/data`, finding pilot P1's recordings, and the command that trains P1's GR model.

use std::path::{Path, PathBuf};
use std::process::Command;
use wristemg_core::Dataset;
use wristemg_core::testing::data_path;
use wristemg_io::ReadOptions;

/// Reads `rel` below the shared data folder with the default options; panics naming the path.
pub fn read_dataset(rel: &str) -> Dataset {
    let p = data_path(rel);
    wristemg_io::read_path(&p, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
}

/// The first of pilot P1's recordings whose file name contains `task` (e.g. "dynamic").
pub fn p1_recording(task: &str) -> PathBuf {
    let dir = data_path("wrist-effort-pilot/P1");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            e.unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
                .path()
        })
        .collect();
    files.sort();
    files
        .into_iter()
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().contains(task))
        })
        .unwrap_or_else(|| panic!("no P1 recording named like '{task}' in {}", dir.display()))
}

/// `wristemg train` of P1's GR model (8 channels, the neutral, flexion and extension static
/// holds, no cross-validation) into `out`, for the binary `bin`. The caller runs it.
pub fn p1_gr_train(bin: &Path, out: &Path) -> Command {
    let mut c = Command::new(bin);
    c.args(["train", "--task", "gr"])
        .arg(data_path("wrist-effort-pilot"))
        .args([
            "--subjects",
            "P1",
            "--train-tasks",
            "neutral,flexion,extension",
            "--cv",
            "none",
            "--out",
        ])
        .arg(out);
    c
}
