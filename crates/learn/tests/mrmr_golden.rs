//! mRMR against the golden ranking of the Myo data set's Male0 (cycles 0-2, classes 0-5).
//!
//! The envelopes are computed by the test kit's independent reference (not the dsp crate):
//! every 2nd raw sample, |x|, the 4th-order Butterworth from `butter.json` run causally from
//! zero state (direct form II transposed), divided by the golden scale.
// Index loops mirror the matrix formulas being checked.
#![allow(clippy::needless_range_loop)]

use wristemg_learn::{Matrix, MrmrCriterion, MrmrParams, MrmrTarget, mrmr};
use wristemg_testkit::golden::{butter_sos, floats, myo_male0_scale};
use wristemg_testkit::myo::myo_male0_dat;
use wristemg_testkit::reference::envelopes_at_half_rate;
use wristemg_testkit::{golden_path, read_csv, read_json, read_myo_dat};

const N: usize = 20;

fn golden_instances() -> (Matrix, Vec<u8>) {
    let sos = butter_sos("envelope_sos");
    let scale = myo_male0_scale();
    let mut rows: Vec<[f64; 8]> = Vec::new();
    let mut labels = Vec::new();
    for i in 0..28 {
        if i / 7 > 2 || i % 7 > 5 {
            continue;
        }
        let chans: Vec<Vec<f64>> = envelopes_at_half_rate(&read_myo_dat(&myo_male0_dat(i)), &sos)
            .into_iter()
            .zip(&scale)
            .map(|(e, s)| e.into_iter().map(|v| v / s).collect())
            .collect();
        for t in N - 1..chans[0].len() {
            let mut r = [0.0; 8];
            for c in 0..8 {
                r[c] = chans[c][t];
            }
            rows.push(r);
            labels.push((i % 7) as u8);
        }
    }
    (Matrix::from_rows(&rows).unwrap(), labels)
}

fn golden() -> serde_json::Value {
    read_json(&golden_path("myo_male0_mrmr.json"))
}

#[test]
fn envelope_reference_matches_golden_classe2() {
    // Guards the test-only reference itself against the golden envelope of classe_2.
    let (_, want) = read_csv(&golden_path("myo_male0_classe2_envelope.csv"));
    let env = envelopes_at_half_rate(
        &read_myo_dat(&myo_male0_dat(2)),
        &butter_sos("envelope_sos"),
    );
    for (c, e) in env.iter().enumerate() {
        assert_eq!(e.len(), want.len());
        for (t, (a, w)) in e.iter().zip(&want).enumerate() {
            let b = w[c];
            assert!(
                (a - b).abs() <= 1e-8 * b.abs().max(1e-3),
                "ch {c} t {t}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn male0_ranking_matches_golden() {
    let (x, y) = golden_instances();
    let g = golden();
    assert_eq!(x.rows, g["n_instances"].as_u64().unwrap() as usize);
    let params = MrmrParams {
        bins: g["bins"].as_u64().unwrap() as usize,
        criterion: MrmrCriterion::Miq,
    };
    let r = mrmr(&x, MrmrTarget::Classes(&y), &params).unwrap();
    let order: Vec<usize> = g["order_0based"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let rel = floats(&g["relevance_nats_by_channel"]);
    let scores = floats(&g["scores_by_channel"]);
    eprintln!(
        "relevance ours   {:?}\nrelevance golden {:?}",
        r.relevance, rel
    );
    eprintln!("scores ours   {:?}\nscores golden {:?}", r.scores, scores);
    eprintln!("order ours {:?} golden {:?}", r.order, order);
    for c in 0..8 {
        assert!((r.relevance[c] - rel[c]).abs() < 1e-9, "relevance ch {c}");
    }
    assert_eq!(r.order, order);
    for c in 0..8 {
        assert!((r.scores[c] - scores[c]).abs() < 1e-9, "score ch {c}");
    }
}
