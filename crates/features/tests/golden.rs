//! Window features against the golden vectors of an independent NumPy implementation, from
//! the real Myo recording through this project's own dsp chain.

use std::path::Path;
use wristemg_core::Signals;
use wristemg_core::testing::{data_path, golden_path};
use wristemg_dsp::{Normaliser, butterworth_lowpass, decimate, envelope};
use wristemg_features::{FeatureSpec, batch_features};

fn isclose(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= atol + rtol * b.abs()
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut rdr = csv::Reader::from_path(path)
        .unwrap_or_else(|e| panic!("cannot open {}: {e}", path.display()));
    let header = rdr.headers().unwrap().iter().map(String::from).collect();
    let rows = rdr
        .records()
        .map(|r| {
            r.unwrap()
                .iter()
                .map(|f| f.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (header, rows)
}

/// Raw Myo `.dat`: little-endian int16, 8 channels interleaved (read directly so this test does
/// not depend on wristemg-io).
fn read_myo_dat(path: &Path) -> Signals {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let data = bytes
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]) as f64)
        .collect();
    Signals::new(8, data).unwrap()
}

#[test]
fn top3_features_of_classe2_match_golden() {
    let raw = read_myo_dat(&data_path(
        "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat",
    ));
    let env = envelope(
        &butterworth_lowpass(4, 5.0, 100.0).unwrap(),
        &decimate(&raw, 2).unwrap(),
    )
    .unwrap();
    let (_, scale) = read_csv(&golden_path("myo_male0_scale.csv"));
    let norm = Normaliser::from_scales(scale[0].clone()).unwrap();
    let z = norm.process_signals(&env).unwrap();
    let channels = [5, 0, 2];
    let spec = FeatureSpec::paper();
    let got = batch_features(&spec, &z.select(&channels)).unwrap();

    let (header, want) = read_csv(&golden_path("myo_male0_classe2_features_top3.csv"));
    assert_eq!(spec.names(&channels), header);
    assert_eq!(got.first_sample, 19);
    assert_eq!(got.len(), want.len());
    assert_eq!(got.len(), z.len() - 19);
    let mut worst = (0.0f64, 0, 0);
    for (i, w) in want.iter().enumerate() {
        for (j, (g, w)) in got.row(i).iter().zip(w).enumerate() {
            // 10 significant digits in the file; AR coefficients also amplify rounding.
            assert!(
                isclose(*g, *w, 1e-8, 1e-10),
                "row {i} ({}) column {}: got {g:.12e}, want {w:.12e}",
                i + 19,
                header[j]
            );
            let rel = (g - w).abs() / w.abs().max(1e-300);
            if rel > worst.0 {
                worst = (rel, i, j);
            }
        }
    }
    eprintln!(
        "worst relative difference {:.2e} at row {} column {}",
        worst.0, worst.1, header[worst.2]
    );
}
