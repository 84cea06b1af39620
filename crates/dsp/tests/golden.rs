//! The chain against the golden vectors of an independent NumPy/SciPy implementation
//! (`shared/golden`, see its README) on the real recordings.

mod common;

use common::{find_file, read_pilot_emg};
use wristemg_core::Signals;
use wristemg_dsp::*;
use wristemg_testkit::myo::myo_male0_dat;
use wristemg_testkit::{
    assert_all_close, data_path, golden_path, isclose, read_csv_signals as read_csv, read_myo_dat,
};

fn myo_male0(i: usize) -> Signals {
    read_myo_dat(&myo_male0_dat(i))
}

fn paper_envelope(x: &Signals) -> Signals {
    let sos = butterworth_lowpass(4, 5.0, 100.0).unwrap();
    envelope(&sos, x).unwrap()
}

#[test]
fn butterworth_matches_scipy_sections() {
    let text = std::fs::read_to_string(golden_path("butter.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    let fs = j["fs"].as_f64().unwrap();
    for (key, order, fc) in [("envelope_sos", 4, 5.0), ("output_sos", 2, 1.0)] {
        let want: Vec<f64> = j[key]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let got: Vec<f64> = butterworth_lowpass(order, fc, fs)
            .unwrap()
            .rows()
            .into_iter()
            .flatten()
            .collect();
        assert_all_close(key, &got, &want, 6, 1e-12, 1e-15);
    }
}

#[test]
fn decimator_matches_raw100() {
    let raw = myo_male0(2);
    let (_, want) = read_csv(&golden_path("myo_male0_classe2_raw100.csv"));
    let got = decimate(&raw, 2).unwrap();
    assert_eq!(got.len(), raw.len().div_ceil(2));
    assert_eq!(got, want);
}

#[test]
fn envelope_matches_golden() {
    let x = decimate(&myo_male0(2), 2).unwrap();
    let (_, want) = read_csv(&golden_path("myo_male0_classe2_envelope.csv"));
    let got = paper_envelope(&x);
    assert_eq!(got.len(), want.len());
    // 10 significant digits in the file: rtol 1e-9, and an atol for values printed as 0.
    assert_all_close("envelope", &got.data, &want.data, 8, 1e-9, 1e-12);
}

/// Scales from the down-sampled envelopes of Male0's files `i` for `i div 7` in 0..=2
/// (cycles 0-2), keeping the gestures `keep` says.
fn myo_scales(keep: impl Fn(usize) -> bool) -> Vec<f64> {
    let envs: Vec<Signals> = (0..21)
        .filter(|i| keep(i % 7))
        .map(|i| paper_envelope(&decimate(&myo_male0(i), 2).unwrap()))
        .collect();
    let refs: Vec<&Signals> = envs.iter().collect();
    Normaliser::from_calibration(&refs, 95.0)
        .unwrap()
        .scales()
        .to_vec()
}

/// The golden scales come from all seven gestures of cycles 0-2 (files classe_0..classe_20):
/// with only classes 0-5 (the paper's gestures) channel 1 would be 33.98, not 33.12.
#[test]
fn myo_scale_matches_golden_with_all_seven_gestures() {
    let (_, want) = read_csv(&golden_path("myo_male0_scale.csv"));
    let seven = myo_scales(|_| true);
    assert_all_close("scale (classes 0-6)", &seven, &want.data, 8, 1e-9, 0.0);
    let six = myo_scales(|g| g <= 5);
    assert!(
        !isclose(six[0], want.data[0], 1e-3, 0.0),
        "classes 0-5 should not reproduce the golden scale"
    );
}

#[test]
fn pilot_mvc_scale_matches_golden() {
    let dir = data_path("wrist-effort-pilot/P1");
    let flex = read_pilot_emg(&find_file(&dir, "mvcflex"));
    let ext = read_pilot_emg(&find_file(&dir, "mvcext"));
    let ef = paper_envelope(&flex);
    let ee = paper_envelope(&ext);
    let (_, want) = read_csv(&golden_path("pilot_p1_mvc_scale.csv"));
    let got = Normaliser::from_calibration(&[&ef, &ee], 95.0).unwrap();
    assert_all_close("pilot scale", got.scales(), &want.data, 8, 1e-9, 0.0);
}

#[test]
fn onsets_of_pilot_p1_dynamic_are_flexion_then_extension() {
    let dir = data_path("wrist-effort-pilot/P1");
    let emg = read_pilot_emg(&find_file(&dir, "dynamic"));
    let env = paper_envelope(&emg);
    let seg = detect_active_segments(&env, &OnsetParams::default()).unwrap();
    eprintln!("{} samples, segments {seg:?}", env.len());
    assert_eq!(seg.len(), 2, "segments: {seg:?}");
    // Protocol: neutral, flexion, neutral, extension, neutral (fifths of the file, roughly).
    let n = env.len();
    let mid = |s: &Segment| (s.start + s.end) as f64 / 2.0 / n as f64;
    assert!((0.2..0.45).contains(&mid(&seg[0])), "{seg:?}");
    assert!((0.55..0.85).contains(&mid(&seg[1])), "{seg:?}");
    // Flexion works the flexor channels (5-8, 1-based), extension the extensors (1-3).
    let mean = |s: &Segment, c: usize| {
        (s.start..s.end).map(|t| env.row(t)[c]).sum::<f64>() / s.len() as f64
    };
    let flex_side = |s: &Segment| mean(s, 5) + mean(s, 6);
    let ext_side = |s: &Segment| mean(s, 1) + mean(s, 2);
    assert!(
        flex_side(&seg[0]) > ext_side(&seg[0]),
        "first segment is not flexion"
    );
    assert!(
        ext_side(&seg[1]) > flex_side(&seg[1]),
        "second segment is not extension"
    );
}
