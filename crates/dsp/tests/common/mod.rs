//! Shared helpers for the integration tests: tolerances and plain readers for the real data
//! (kept here so that these tests do not depend on wristemg-io).
#![allow(dead_code)]

use std::path::Path;
use wristemg_core::Signals;

/// numpy-style `isclose`: `|a - b| <= atol + rtol * |b|`.
pub fn isclose(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

/// Asserts every pair is close, reporting the first offender with its position.
pub fn assert_all_close(what: &str, got: &[f64], want: &[f64], width: usize, rtol: f64, atol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            isclose(*g, *w, rtol, atol),
            "{what}: row {} column {}: got {g:.12e}, want {w:.12e}",
            i / width,
            i % width
        );
    }
}

/// A CSV with a header row and numeric fields: (header, sample-major values).
pub fn read_csv(path: &Path) -> (Vec<String>, Signals) {
    let mut rdr = csv::Reader::from_path(path)
        .unwrap_or_else(|e| panic!("cannot open {}: {e}", path.display()));
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    let mut data = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.unwrap_or_else(|e| panic!("{} row {i}: {e}", path.display()));
        for f in rec.iter() {
            data.push(f.parse::<f64>().unwrap_or_else(|e| {
                panic!("{} row {i}: '{f}' is not a number: {e}", path.display())
            }));
        }
    }
    let k = header.len();
    (header, Signals::new(k, data).unwrap())
}

/// A Myo data-set `.dat`: little-endian int16, 8 channels interleaved.
pub fn read_myo_dat(path: &Path) -> Signals {
    let bytes =
        std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    assert_eq!(
        bytes.len() % 16,
        0,
        "{}: not whole 8-channel samples",
        path.display()
    );
    let data = bytes
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]) as f64)
        .collect();
    Signals::new(8, data).unwrap()
}

/// A pilot log CSV: header first, `myo_emg0..7` in columns 2..9 (1-based), a final empty row.
pub fn read_pilot_emg(path: &Path) -> Signals {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(
        header[1],
        "myo_emg0",
        "{}: unexpected header",
        path.display()
    );
    assert_eq!(
        header[8],
        "myo_emg7",
        "{}: unexpected header",
        path.display()
    );
    let mut data = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.iter().all(|s| s.trim().is_empty()) {
            continue; // the final row of empty fields
        }
        for s in &f[1..9] {
            data.push(
                s.trim()
                    .parse::<f64>()
                    .unwrap_or_else(|e| panic!("{} line {}: '{s}': {e}", path.display(), i + 2)),
            );
        }
    }
    Signals::new(8, data).unwrap()
}

/// The one file in `dir` whose name contains `needle`.
pub fn find_file(dir: &Path, needle: &str) -> std::path::PathBuf {
    let mut hits: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().contains(needle))
        .collect();
    assert_eq!(
        hits.len(),
        1,
        "{}: files matching '{needle}': {hits:?}",
        dir.display()
    );
    hits.pop().unwrap()
}
