//! Plain readers for the pilot recordings, used only by this crate's golden tests (kept here
//! so that these tests do not depend on wristemg-io). Tolerances, golden files and the Myo
//! `.dat` reader come from `wristemg-testkit`.

use std::path::Path;
use wristemg_core::Signals;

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
