//! Readers for the golden files (`shared/golden`, see its README).

use std::path::Path;
use wristemg_core::Signals;

/// A CSV with a header row and numeric fields: the header and the rows. Fields may carry
/// surrounding spaces. Every row must have the header's field count.
///
/// # Panics
/// Naming the file and the 1-based data row (and field) when the file cannot be read, a row
/// has the wrong field count, or a field is not a number.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut rdr = csv::Reader::from_path(path)
        .unwrap_or_else(|e| panic!("cannot open {}: {e}", path.display()));
    let header: Vec<String> = rdr
        .headers()
        .unwrap_or_else(|e| panic!("{}: header: {e}", path.display()))
        .iter()
        .map(String::from)
        .collect();
    let mut rows = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.unwrap_or_else(|e| panic!("{} row {}: {e}", path.display(), i + 1));
        let row = rec
            .iter()
            .enumerate()
            .map(|(j, f)| {
                f.trim().parse::<f64>().unwrap_or_else(|e| {
                    panic!(
                        "{} row {} field {}: '{f}' is not a number: {e}",
                        path.display(),
                        i + 1,
                        j + 1
                    )
                })
            })
            .collect();
        rows.push(row);
    }
    (header, rows)
}

/// [`read_csv`] as [`Signals`]: one channel per column, sample-major.
pub fn read_csv_signals(path: &Path) -> (Vec<String>, Signals) {
    let (header, rows) = read_csv(path);
    let k = header.len();
    let s = Signals::new(k, rows.concat())
        .unwrap_or_else(|e| panic!("{}: {k} columns: {e}", path.display()));
    (header, s)
}

/// A JSON file.
///
/// # Panics
/// Naming the file when it cannot be read or parsed.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A JSON array of numbers.
///
/// # Panics
/// When `v` is not an array of numbers (naming the element).
pub fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("expected an array of numbers, got {v}"))
        .iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_f64()
                .unwrap_or_else(|| panic!("element {i}: expected a number, got {x}"))
        })
        .collect()
}

/// The second-order sections `key` (`envelope_sos` or `output_sos`) of `butter.json`, rows in
/// scipy's layout `[b0, b1, b2, a0, a1, a2]`.
///
/// # Panics
/// When the file or the key is missing or a row does not have six numbers.
pub fn butter_sos(key: &str) -> Vec<[f64; 6]> {
    let v = read_json(&crate::golden_path("butter.json"));
    let rows = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("butter.json: no array '{key}'"));
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            let r = floats(r);
            r.as_slice()
                .try_into()
                .unwrap_or_else(|_| panic!("butter.json {key}[{i}]: {} values, not 6", r.len()))
        })
        .collect()
}

/// The golden normalisation scales of the Myo data set's Male0 (`myo_male0_scale.csv`), one
/// per channel.
pub fn myo_male0_scale() -> Vec<f64> {
    let p = crate::golden_path("myo_male0_scale.csv");
    let (_, mut rows) = read_csv(&p);
    assert_eq!(rows.len(), 1, "{}: expected one row", p.display());
    rows.remove(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
        let p =
            std::env::temp_dir().join(format!("wristemg-testkit-{}-{name}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn reads_header_and_rows() {
        let p = temp_file("ok.csv", "a,b\n1, 2.5\n-3,4e2\n");
        let (h, rows) = read_csv(&p);
        assert_eq!(h, ["a", "b"]);
        assert_eq!(rows, vec![vec![1.0, 2.5], vec![-3.0, 400.0]]);
        let (_, s) = read_csv_signals(&p);
        assert_eq!(
            (s.channels, s.data.clone()),
            (2, vec![1.0, 2.5, -3.0, 400.0])
        );
        std::fs::remove_file(p).unwrap();
    }

    /// The panic message of `read_csv` on a file holding `text`.
    fn read_csv_panic(name: &str, text: &str) -> String {
        let p = temp_file(name, text);
        let err = std::panic::catch_unwind(|| read_csv(&p)).unwrap_err();
        std::fs::remove_file(p).unwrap();
        err.downcast_ref::<String>().unwrap().clone()
    }

    #[test]
    fn a_bad_field_names_row_and_field() {
        let msg = read_csv_panic("bad.csv", "a,b\n1,2\n3,x\n");
        assert!(
            msg.contains("row 2 field 2") && msg.contains("'x'"),
            "{msg}"
        );
    }

    #[test]
    fn a_short_row_names_the_row() {
        let msg = read_csv_panic("short.csv", "a,b\n1,2\n3\n");
        assert!(msg.contains("row 2"), "{msg}");
    }
}
