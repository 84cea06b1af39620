//! mRMR against the golden ranking of the Myo data set's Male0 (cycles 0-2, classes 0-5).
//!
//! The envelopes are computed here by a small test-only reference (not the dsp crate):
//! every 2nd raw sample, |x|, the 4th-order Butterworth from `butter.json` run causally from
//! zero state (direct form II transposed), divided by the golden scale.
// Index loops mirror the matrix formulas being checked.
#![allow(clippy::needless_range_loop)]

use wristemg_core::testing::{data_path, golden_path};
use wristemg_learn::{Matrix, MrmrCriterion, MrmrParams, MrmrTarget, mrmr};

const N: usize = 20;

fn read_sos() -> Vec<[f64; 6]> {
    let p = golden_path("butter.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["envelope_sos"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let r: Vec<f64> = r
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            [r[0], r[1], r[2], r[3], r[4], r[5]]
        })
        .collect()
}

fn read_scale() -> Vec<f64> {
    let p = golden_path("myo_male0_scale.csv");
    let mut rd = csv::Reader::from_path(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let rec = rd.records().next().unwrap().unwrap();
    rec.iter().map(|s| s.parse().unwrap()).collect()
}

/// Envelope of one channel's 100 Hz samples.
fn envelope(x: &[f64], sos: &[[f64; 6]]) -> Vec<f64> {
    let mut y: Vec<f64> = x.iter().map(|v| v.abs()).collect();
    for s in sos {
        let (b0, b1, b2, a1, a2) = (
            s[0] / s[3],
            s[1] / s[3],
            s[2] / s[3],
            s[4] / s[3],
            s[5] / s[3],
        );
        let (mut z1, mut z2) = (0.0, 0.0);
        for v in y.iter_mut() {
            let xin = *v;
            let out = b0 * xin + z1;
            z1 = b1 * xin - a1 * out + z2;
            z2 = b2 * xin - a2 * out;
            *v = out;
        }
    }
    y
}

fn golden_instances() -> (Matrix, Vec<u8>) {
    let sos = read_sos();
    let scale = read_scale();
    let mut rows: Vec<[f64; 8]> = Vec::new();
    let mut labels = Vec::new();
    for i in 0..28 {
        if i / 7 > 2 || i % 7 > 5 {
            continue;
        }
        let p = data_path(&format!(
            "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_{i}.dat"
        ));
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let raw: Vec<i16> = bytes
            .chunks_exact(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
        let n200 = raw.len() / 8;
        let chans: Vec<Vec<f64>> = (0..8)
            .map(|c| {
                let x100: Vec<f64> = (0..n200)
                    .step_by(2)
                    .map(|t| raw[t * 8 + c] as f64)
                    .collect();
                envelope(&x100, &sos)
                    .into_iter()
                    .map(|v| v / scale[c])
                    .collect()
            })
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
    let p = golden_path("myo_male0_mrmr.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn envelope_reference_matches_golden_classe2() {
    // Guards the test-only reference itself against the golden envelope of classe_2.
    let p = golden_path("myo_male0_classe2_envelope.csv");
    let mut rd = csv::Reader::from_path(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let want: Vec<Vec<f64>> = rd
        .records()
        .map(|r| r.unwrap().iter().map(|s| s.parse().unwrap()).collect())
        .collect();
    let bytes = std::fs::read(data_path(
        "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat",
    ))
    .unwrap();
    let raw: Vec<i16> = bytes
        .chunks_exact(2)
        .map(|b| i16::from_le_bytes([b[0], b[1]]))
        .collect();
    let sos = read_sos();
    for c in 0..8 {
        let x: Vec<f64> = (0..raw.len() / 8)
            .step_by(2)
            .map(|t| raw[t * 8 + c] as f64)
            .collect();
        let e = envelope(&x, &sos);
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
