//! The Myo armband data set's raw files (read here so tests need not depend on `wristemg-io`).

use std::path::{Path, PathBuf};
use wristemg_core::Signals;

/// A Myo data-set `.dat`: little-endian int16, 8 channels interleaved, in Myo counts.
///
/// # Panics
/// Naming the file when it cannot be read or is not a whole number of 8-channel samples.
pub fn read_myo_dat(path: &Path) -> Signals {
    let bytes =
        std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    assert_eq!(
        bytes.len() % 16,
        0,
        "{}: {} bytes, not whole 8-channel samples",
        path.display(),
        bytes.len()
    );
    let data = bytes
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]) as f64)
        .collect();
    Signals::new(8, data).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `classe_<i>.dat` of the first training session of the Myo data set's Male0 (cycle `i / 7`,
/// class `i % 7`), the recordings the golden files were computed from.
pub fn myo_male0_dat(i: usize) -> PathBuf {
    crate::data_path(&format!(
        "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_{i}.dat"
    ))
}
