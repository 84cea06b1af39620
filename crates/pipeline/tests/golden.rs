//! The pipeline's own path (reader -> `prepare` -> `StudyData` -> `rank` -> `FeatureStage` /
//! `features` -> `Fitted`) against the step-by-step vectors of the independent NumPy/SciPy/
//! scikit-learn implementation in `shared/golden` (see its README), on the Myo data set's
//! Male0.
//!
//! The golden settings: 100 Hz by keeping every 2nd sample, causal 4th-order 5 Hz envelope,
//! scales = 95th percentile of the concatenated envelopes of cycles 0-2 (all seven gestures),
//! mRMR on cycles 0-2 / classes 0-5, one instance per sample from index N-1 = 19, top-3
//! channels, standardise -> PCA 95 % -> KNN k = 10; predictions on cycle 3, classes 0-5.

use std::collections::BTreeMap;
use std::sync::OnceLock;
use wristemg_core::Dataset;
use wristemg_learn::Matrix;
use wristemg_pipeline::model::Target;
use wristemg_pipeline::prepare::{Prepared, prepare};
use wristemg_pipeline::steps::{features, rank};
use wristemg_pipeline::{ChainConfig, FeatureStage, Fitted, ModelHead, Selection, StudyData, Task};
use wristemg_testkit::golden::{floats, myo_male0_scale};
use wristemg_testkit::{assert_close, data_path, golden_path, read_csv, read_json};

const SUBJECT: &str = "Male0";
/// The golden top-3 channels (0-based), from `myo_male0_mrmr.json`.
const TOP3: [usize; 3] = [5, 0, 2];

fn male0() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| {
        let p = data_path("myo-armband-dataset/PreTrainingDataset/Male0");
        wristemg_io::read_path(&p, &wristemg_io::ReadOptions::default())
            .unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
    })
}

/// StudyData for GR on Male0 with one instance per sample (the golden's instance rule),
/// classes 0-5.
fn male0_data() -> &'static StudyData {
    static D: OnceLock<StudyData> = OnceLock::new();
    D.get_or_init(|| {
        let sel = Selection {
            task: Some(Task::Gr),
            instance_stride: Some(1),
            ..Selection::default()
        };
        StudyData::build(male0(), &ChainConfig::reference(), &sel).unwrap()
    })
}

fn golden_mrmr() -> serde_json::Value {
    read_json(&golden_path("myo_male0_mrmr.json"))
}

/// The prepared recording of file `classe_<i>.dat`.
fn prepared_file(i: usize) -> Prepared {
    let ds = male0();
    let want = format!("classe_{i}.dat");
    let (idx, rec) = ds
        .recordings
        .iter()
        .enumerate()
        .find(|(_, r)| {
            r.meta
                .source
                .file_name()
                .is_some_and(|n| n == want.as_str())
        })
        .unwrap_or_else(|| panic!("{want} not read"));
    prepare(idx, rec, &ChainConfig::reference().preprocess).unwrap()
}

/// Instance indices of cycles `cycles`, in StudyData order.
fn instances_of_cycles(data: &StudyData, cycles: &[u32]) -> Vec<usize> {
    (0..data.instances.len())
        .filter(|&i| {
            data.preps[data.instances[i].prep]
                .cycle
                .is_some_and(|c| cycles.contains(&c))
        })
        .collect()
}

#[test]
fn reader_sees_28_recordings_of_male0() {
    let ds = male0();
    assert_eq!(ds.recordings.len(), 28);
    assert!(ds.recordings.iter().all(|r| r.meta.subject == SUBJECT));
    assert!(ds.recordings.iter().all(|r| r.rate_hz == 200.0));
}

#[test]
fn prepare_envelope_matches_golden() {
    let p = prepared_file(2);
    let (header, want) = read_csv(&golden_path("myo_male0_classe2_envelope.csv"));
    assert_eq!(header.len(), 8);
    assert_eq!(p.rate_hz, 100.0);
    assert_eq!(p.len(), want.len());
    let want: Vec<f64> = want.into_iter().flatten().collect();
    // 10 significant digits in the file; zeros are printed as 0.
    assert_close("envelope classe_2", &p.envelope.data, &want, 1e-9, 1e-12);
    // Every sample of classe_2 is wrist flexion (code 2), cycle 0.
    assert!(p.gesture.iter().all(|&g| g == Some(2)));
    assert_eq!(p.cycle, Some(0));
}

#[test]
fn normalisation_constants_match_golden() {
    let want = myo_male0_scale();
    // The golden: the 95th percentile of the concatenated whole envelopes of cycles 0-2,
    // all seven gestures (classe_0 .. classe_20).
    let preps: Vec<Prepared> = (0..21).map(prepared_file).collect();
    let mut got = Vec::new();
    for c in 0..8 {
        let mut col: Vec<f64> = preps
            .iter()
            .flat_map(|p| p.envelope.channel(c).collect::<Vec<_>>())
            .collect();
        got.push(wristemg_dsp::percentile_in_place(&mut col, 95.0).unwrap());
    }
    assert_close("scale (whole envelopes)", &got, &want, 1e-9, 0.0);

    // The study's own path: StudyData::scales over the training instances (cycles 0-2, all
    // seven gestures, one instance per sample). It leaves out each recording's first N-1
    // samples (no window yet), so it is close to the golden but not equal.
    let sel = Selection {
        task: Some(Task::Gr),
        all_gestures: true,
        instance_stride: Some(1),
        ..Selection::default()
    };
    let cfg = ChainConfig::reference();
    let data = StudyData::build(male0(), &cfg, &sel).unwrap();
    let train = instances_of_cycles(&data, &[0, 1, 2]);
    let expected: usize = data
        .preps
        .iter()
        .filter(|p| p.cycle.is_some_and(|c| c <= 2))
        .map(|p| p.len() - 19)
        .sum();
    assert_eq!(data.preps.len(), 28);
    assert_eq!(
        train.len(),
        expected,
        "one instance per sample from index N-1"
    );
    let (scales, source) = data.scales(&cfg, SUBJECT, &train).unwrap();
    assert_eq!(source, "training data");
    let worst = scales
        .iter()
        .zip(&want)
        .map(|(g, w)| ((g - w) / w).abs())
        .fold(0.0, f64::max);
    eprintln!("StudyData::scales vs golden scale: worst relative diff {worst:.2e}");
    // Measured: 5.4e-3 at most (channel 5); the windowless first samples are the low ones.
    assert_close("scale (training instances)", &scales, &want, 1e-2, 0.0);
    // And exactly the percentile of the envelope samples from index N-1 on.
    for (c, &s) in scales.iter().enumerate() {
        let mut col: Vec<f64> = preps
            .iter()
            .flat_map(|p| p.envelope.channel(c).skip(19).collect::<Vec<_>>())
            .collect();
        let by_hand = wristemg_dsp::percentile_in_place(&mut col, 95.0).unwrap();
        assert_eq!(s, by_hand, "channel {c}: StudyData::scales vs by hand");
    }
}

#[test]
fn mrmr_ranking_matches_golden() {
    let g = golden_mrmr();
    let order: Vec<usize> = g["order_0based"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let data = male0_data();
    let train = instances_of_cycles(data, &[0, 1, 2]);
    // The golden's instance count: every sample from index N-1, cycles 0-2, classes 0-5.
    assert_eq!(train.len(), g["n_instances"].as_u64().unwrap() as usize);
    let cfg = ChainConfig::reference();
    let scales: BTreeMap<String, Vec<f64>> = [(SUBJECT.to_string(), myo_male0_scale())].into();
    let r = rank(&cfg, Task::Gr, data, &train, &scales).unwrap();
    assert_eq!(r.order, order, "mRMR order (0-based)");
    assert_eq!(r.order[..3], TOP3);
    assert_close(
        "mRMR scores",
        &r.scores,
        &floats(&g["scores_by_channel"]),
        1e-6,
        1e-9,
    );
    assert_close(
        "mRMR relevance",
        &r.relevance,
        &floats(&g["relevance_nats_by_channel"]),
        1e-6,
        1e-9,
    );

    // With the fold's own constants (training instances, classes 0-5) instead of the golden
    // ones, the top 3 is the same: the ranking is robust to how the scale is taken.
    let (own, _) = data.scales(&cfg, SUBJECT, &train).unwrap();
    let own: BTreeMap<String, Vec<f64>> = [(SUBJECT.to_string(), own)].into();
    let r2 = rank(&cfg, Task::Gr, data, &train, &own).unwrap();
    eprintln!(
        "mRMR order with the training instances' own scales: {:?}",
        r2.order
    );
    assert_eq!(r2.order[..3], TOP3);
}

#[test]
fn features_match_golden() {
    let (header, want) = read_csv(&golden_path("myo_male0_classe2_features_top3.csv"));
    assert_eq!(header.len(), 37);
    let cfg = ChainConfig::reference();
    let scale = myo_male0_scale();
    let sel: Vec<f64> = TOP3.iter().map(|&c| scale[c]).collect();

    // FeatureStage directly over the prepared envelope.
    let p = prepared_file(2);
    let mut stage = FeatureStage::new(&cfg.features, sel).unwrap();
    assert_eq!(stage.len(), 37);
    let mut got = Vec::new();
    let mut frame = [0.0; 3];
    for row in p.envelope.rows() {
        for (f, &c) in frame.iter_mut().zip(&TOP3) {
            *f = row[c];
        }
        if stage.push(&frame) {
            got.extend_from_slice(stage.features());
        }
    }
    assert_eq!(got.len(), want.len() * 37);
    let want: Vec<f64> = want.into_iter().flatten().collect();
    // AR coefficients come out of a 4x4 solve: a little more rounding than the moments.
    assert_close("features classe_2 (FeatureStage)", &got, &want, 1e-7, 1e-9);

    // steps::features over the StudyData instances of classe_2 gives the same rows.
    let data = male0_data();
    let prep_i = data
        .preps
        .iter()
        .position(|q| q.index == p.index)
        .expect("classe_2 in the study data");
    let idx: Vec<usize> = (0..data.instances.len())
        .filter(|&i| data.instances[i].prep == prep_i)
        .collect();
    let scales: BTreeMap<String, Vec<f64>> = [(SUBJECT.to_string(), scale)].into();
    let m = features(&cfg, data, &idx, &TOP3, &scales).unwrap();
    assert_eq!((m.rows, m.cols), (p.len() - 19, 37));
    assert_eq!(m.data, got, "steps::features == FeatureStage");
}

#[test]
fn knn_predictions_match_golden() {
    let (_, golden) = read_csv(&golden_path("myo_male0_knn_top3_cycle3.csv"));
    let cfg = ChainConfig::reference();
    let data = male0_data();
    let train = instances_of_cycles(data, &[0, 1, 2]);
    let test = instances_of_cycles(data, &[3]);
    // One instance per sample (stride 1): the golden has exactly the cycle-3 instance count.
    assert_eq!(test.len(), golden.len(), "cycle-3 instances vs golden rows");
    let scale = myo_male0_scale();
    let scales: BTreeMap<String, Vec<f64>> = [(SUBJECT.to_string(), scale.clone())].into();
    let xtr = features(&cfg, data, &train, &TOP3, &scales).unwrap();
    let mut xte = features(&cfg, data, &test, &TOP3, &scales).unwrap();
    let ytr: Vec<u8> = train.iter().map(|&i| data.instances[i].class).collect();
    let used: Vec<f64> = TOP3.iter().map(|&c| scale[c]).collect();
    let fitted = Fitted::fit(&cfg, TOP3.to_vec(), used, xtr, Target::Classes(&ytr)).unwrap();
    fitted.standardiser.transform(&mut xte);
    let p: Matrix = fitted.pca.transform(&xte);
    let ModelHead::Gr { knn, classes } = &fitted.head else {
        panic!("GR head expected")
    };
    assert_eq!(classes, &[0, 1, 2, 3, 4, 5]);
    let pred: Vec<u8> = knn.predict_batch(&p).into_iter().map(|q| q.class).collect();

    // The reader orders recordings by task name; the golden by file index, which for cycle
    // 3 is class order. Reorder ours by (class, position).
    let mut order: Vec<usize> = (0..test.len()).collect();
    order.sort_by_key(|&j| (data.instances[test[j]].class, data.instances[test[j]].pos));
    let pred: Vec<u8> = order.iter().map(|&j| pred[j]).collect();
    let labels: Vec<u8> = order
        .iter()
        .map(|&j| data.instances[test[j]].class)
        .collect();
    let g_label: Vec<u8> = golden.iter().map(|r| r[0] as u8).collect();
    let g_pred: Vec<u8> = golden.iter().map(|r| r[1] as u8).collect();
    assert!(
        labels == g_label,
        "labels differ from the golden's in class order"
    );
    let agree = pred.iter().zip(&g_pred).filter(|(a, b)| a == b).count();
    let acc = pred.iter().zip(&labels).filter(|(a, b)| a == b).count();
    let g_acc = g_pred.iter().zip(&labels).filter(|(a, b)| a == b).count();
    let n = pred.len();
    eprintln!(
        "KNN vs golden: {agree}/{n} agree ({:.3} %); accuracy ours {:.2} %, golden {:.2} %; \
         PCA components {}",
        100.0 * agree as f64 / n as f64,
        100.0 * acc as f64 / n as f64,
        100.0 * g_acc as f64 / n as f64,
        fitted.pca.n_components()
    );
    // Measured: every prediction agrees (2885 of 2885, accuracy 90.29 % for both), so no
    // KNN distance tie is resolved differently; assert exact agreement.
    assert_eq!(
        agree, n,
        "only {agree}/{n} predictions agree with the golden"
    );
    assert_eq!(acc, g_acc);
}
