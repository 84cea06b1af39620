//! Window features against the golden vectors of an independent NumPy implementation, from
//! the real Myo recording through this project's own dsp chain.

use wristemg_dsp::{Normaliser, butterworth_lowpass, decimate, envelope};
use wristemg_features::{FeatureSpec, batch_features};
use wristemg_testkit::golden::myo_male0_scale;
use wristemg_testkit::myo::myo_male0_dat;
use wristemg_testkit::{golden_path, isclose, read_csv, read_myo_dat};

#[test]
fn top3_features_of_classe2_match_golden() {
    let raw = read_myo_dat(&myo_male0_dat(2));
    let env = envelope(
        &butterworth_lowpass(4, 5.0, 100.0).unwrap(),
        &decimate(&raw, 2).unwrap(),
    )
    .unwrap();
    let norm = Normaliser::from_scales(myo_male0_scale()).unwrap();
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
