//! Every output format read back the way an analysis script would (issue 13, "Tidy
//! outputs"): the CSVs with the csv crate into typed rows of numbers, the JSON documents
//! into typed structs (the study JSON's top level with no field left undocumented). The
//! fields and units are those of FORMATS.md.

mod common;

use common::{ok, s};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use wristemg_core::testing::data_path;

/// A row of the study CSV (FORMATS.md, "study CSV").
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyRow {
    scheme: String,
    leakage_free: bool,
    subject: String,
    set_kind: String,
    n_channels: usize,
    channels: String,
    metric: String,
    value: f64,
    unit: String,
    pca_components: Option<f64>,
    test_instances: usize,
}

/// The study JSON's top level (FORMATS.md, "study JSON").
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // the fields are read by deserialising: their presence and types are the check
struct StudyJson {
    task: String,
    cv: String,
    leakage_free: bool,
    envelope: String,
    mean_by_k: BTreeMap<String, f64>,
    fixed: BTreeMap<String, f64>,
    pca_components: BTreeMap<String, f64>,
    per_subject: Vec<serde_json::Value>,
    ranking: Ranking,
    data: serde_json::Value,
    schemes: Vec<serde_json::Value>,
    notes: BTreeMap<String, String>,
    settings: serde_json::Value,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Ranking {
    order: Vec<usize>,
    scores: Vec<f64>,
    relevance: Vec<f64>,
    scores_in_order: Vec<f64>,
}

/// A row of the predict CSV.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct PredictRow {
    sample: u64,
    t_s: f64,
    gesture: String,
    share: Option<f64>,
    force: Option<f64>,
    force_raw: Option<f64>,
    force_measured: Option<f64>,
    label: String,
}

/// A record of `run` (JSON lines and CSV: the same columns).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct RunRecord {
    event: String,
    seq: u64,
    t_s: f64,
    gesture: Option<String>,
    vote_share: Option<f64>,
    force_est: Option<f64>,
    force_meas: Option<f64>,
    cmd_gesture: Option<String>,
    cmd_vote_share: Option<f64>,
    dof: Option<String>,
    direction: Option<String>,
    torque_nm: f64,
    state: String,
    fault: Option<String>,
    latency_ns: u64,
}

/// The model file's documented fields (more may be added; those listed must be there).
#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct ModelFile {
    format: String,
    version: u32,
    task: String,
    input_channels: usize,
    input_rate_hz: f64,
    emg_unit: String,
    fitted: Fitted,
    training: serde_json::Value,
    cv: Option<serde_json::Value>,
    checksum: String,
}

#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct Fitted {
    channels: Vec<usize>,
    scales: Vec<f64>,
}

/// The inspect JSON's documented fields.
#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct InspectJson {
    format: String,
    subjects: Vec<String>,
    n_recordings: usize,
    total_samples: u64,
    total_duration_s: f64,
    recordings: Vec<InspectRecording>,
}

#[derive(Debug, Deserialize)]
#[allow(dead_code)]
struct InspectRecording {
    path: String,
    subject: String,
    samples: u64,
    channels: usize,
    duration_s: f64,
    rate_hz: f64,
    effective_rate_hz: f64,
    repeated_rows: f64,
    clipped: f64,
}

fn csv_rows<T: for<'de> Deserialize<'de>>(path: &Path) -> Vec<T> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    rd.deserialize()
        .collect::<Result<Vec<T>, _>>()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn study_csv_is_long_and_numeric_and_json_is_documented() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, json) = (dir.path().join("s.csv"), dir.path().join("s.json"));
    let pilot = data_path("wrist-effort-pilot");
    ok(&[
        "study",
        "--task",
        "gr",
        s(&pilot),
        "--subjects",
        "P1,P2",
        "--cv",
        "blocked5",
        "--channels",
        "1..2",
        "--csv",
        s(&csv),
        "--json",
        s(&json),
    ]);
    let rows: Vec<StudyRow> = csv_rows(&csv);
    // 2 subjects x (1 ch, 2 ch, {2,5,8}) x (accuracy, balanced accuracy).
    assert_eq!(rows.len(), 2 * 3 * 2, "{rows:?}");
    for r in &rows {
        assert_eq!(r.scheme, "blocked5");
        assert!(r.leakage_free);
        assert!(["P1", "P2"].contains(&r.subject.as_str()));
        assert!(["accuracy_pct", "balanced_accuracy_pct"].contains(&r.metric.as_str()));
        assert_eq!(r.unit, "%");
        assert!(r.value > 30.0 && r.value <= 100.0, "a percentage: {r:?}");
        let chans: Vec<usize> = r.channels.split(' ').map(|c| c.parse().unwrap()).collect();
        assert_eq!(chans.len(), r.n_channels, "{r:?}");
        assert!(
            chans.iter().all(|&c| (1..=8).contains(&c)),
            "1-based: {r:?}"
        );
        assert!(r.pca_components.is_some_and(|p| p >= 1.0));
        assert!(r.test_instances > 1000);
    }
    let fixed: Vec<&StudyRow> = rows.iter().filter(|r| r.set_kind == "fixed").collect();
    assert_eq!(fixed.len(), 4);
    assert!(fixed.iter().all(|r| r.channels == "2 5 8"));
    let doc: StudyJson = serde_json::from_slice(&std::fs::read(&json).unwrap())
        .unwrap_or_else(|e| panic!("study JSON: {e}"));
    // The CSV and the JSON agree: the JSON's fraction is the CSV's percentage, averaged.
    let csv_mean = rows
        .iter()
        .filter(|r| r.set_kind == "top_k" && r.n_channels == 2 && r.metric == "accuracy_pct")
        .map(|r| r.value)
        .sum::<f64>()
        / 2.0;
    assert!((100.0 * doc.mean_by_k["2"] - csv_mean).abs() < 1e-9);
    assert_eq!(doc.ranking.order.len(), 8);
    assert_eq!(doc.ranking.scores.len(), doc.ranking.relevance.len());
    assert_eq!(doc.ranking.scores_in_order.len(), 8);
}

#[test]
fn predict_csv_model_file_run_records_and_inspect_json_read_back_typed() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    ok(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--channels",
        "2,5,8",
        "--cv",
        "none",
        "--out",
        s(&model),
    ]);
    let m: ModelFile = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(
        (m.format.as_str(), m.task.as_str()),
        ("wristemg-model", "gr")
    );
    assert_eq!(
        m.fitted.channels,
        [1, 4, 7],
        "the model file's channels are 0-based"
    );
    assert_eq!(m.fitted.scales.len(), 3);
    assert_eq!(m.checksum.len(), 64);

    let rec = p1.join("dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv");
    let pred = dir.path().join("p.csv");
    ok(&["predict", s(&model), s(&rec), "--out", s(&pred)]);
    let rows: Vec<PredictRow> = csv_rows(&pred);
    assert!(rows.len() > 2000);
    assert!(rows.windows(2).all(|w| w[1].t_s > w[0].t_s));
    assert!(
        rows.iter()
            .all(|r| r.share.is_some_and(|x| (0.0..=1.0).contains(&x)))
    );

    let run_csv = dir.path().join("run.csv");
    let source = format!("replay:{}", rec.display());
    let sink = format!("csv:{}", run_csv.display());
    let lines = ok(&[
        "run",
        "--gr-model",
        s(&model),
        "--source",
        &source,
        "--speed",
        "max",
        "--sink",
        "stdout",
        "--sink",
        &sink,
    ]);
    let json: Vec<RunRecord> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let csv: Vec<RunRecord> = csv_rows(&run_csv);
    assert_eq!(json.len(), csv.len());
    assert!(json.len() > 2000);
    assert_eq!(json.last().unwrap().event, "end");
    assert!(
        json.iter().all(|r| r.torque_nm == 0.0),
        "not enabled: no torque"
    );

    let v: InspectJson = serde_json::from_str(&ok(&["inspect", s(&p1), "--json"])).unwrap();
    assert_eq!(v.n_recordings, 6);
    assert_eq!(v.recordings.len(), 6);
    assert!(
        v.recordings
            .iter()
            .all(|r| r.channels == 8 && r.rate_hz == 100.0)
    );
}

#[test]
fn exhaustive_best_subsets_are_in_the_csv_and_explained_once() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let p1 = data_path("wrist-effort-pilot/P1");
    // Every 8th instance keeps the 255 subsets x 5 folds quick.
    let out = ok(&[
        "study",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "blocked5",
        "--channels",
        "1",
        "--fixed",
        "",
        "--exhaustive",
        "--instance-stride",
        "8",
        "--csv",
        s(&csv),
    ]);
    assert_eq!(out.matches("chosen on the test folds").count(), 1, "{out}");
    let rows: Vec<StudyRow> = csv_rows(&csv);
    let best: Vec<&StudyRow> = rows
        .iter()
        .filter(|r| r.set_kind == "best_subset")
        .collect();
    assert_eq!(best.len(), 8, "one best subset per size 1..8");
    for (i, r) in best.iter().enumerate() {
        assert_eq!(r.n_channels, i + 1);
        assert_eq!(r.channels.split(' ').count(), i + 1, "{r:?}");
        assert_eq!(r.metric, "accuracy_pct");
        assert!(r.pca_components.is_none());
    }
    assert_eq!(best[7].channels, "1 2 3 4 5 6 7 8");
}

/// The calibration file's documented fields (FORMATS.md), nothing else.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct CalibrationFile {
    format: String,
    version: u32,
    subject: String,
    emg_unit: String,
    preprocess: serde_json::Value,
    scales: Vec<f64>,
    sources: Vec<String>,
    adaptation: Option<serde_json::Value>,
    rest: Option<RestLevelsFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct RestLevelsFile {
    model_checksum: String,
    seconds: Option<f64>,
    levels: Vec<f64>,
}

#[test]
fn calibration_files_read_back_typed_with_and_without_rest_levels() {
    let dir = tempfile::tempdir().unwrap();
    let grip = data_path("grip-force");
    let fe = dir.path().join("fe.json");
    ok(&[
        "train",
        "--task",
        "fe",
        s(&grip),
        "--subjects",
        "v2",
        "--pipeline",
        "best",
        "--channels",
        "1..8",
        "--cv",
        "none",
        "--out",
        s(&fe),
    ]);
    let m: ModelFile = serde_json::from_slice(&std::fs::read(&fe).unwrap()).unwrap();
    let cal = dir.path().join("cal.json");
    ok(&[
        "calibrate",
        "--model",
        s(&fe),
        "--calibration-s",
        "20",
        "--out",
        s(&cal),
        s(&grip.join("recording_force_v6.mat")),
    ]);
    let c: CalibrationFile = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    assert_eq!((c.format.as_str(), c.version), ("wristemg-calibration", 1));
    assert_eq!(
        (c.subject.as_str(), c.emg_unit.as_str()),
        ("v6", "myo_counts")
    );
    assert_eq!(c.preprocess["rest_percentile"], 5.0);
    assert!(c.adaptation.is_none());
    let r = c
        .rest
        .expect("a force model's calibration carries rest levels");
    assert_eq!(r.model_checksum, m.checksum);
    assert_eq!(r.seconds, Some(20.0));
    assert_eq!((r.levels.len(), c.scales.len()), (8, 8));
    assert!(c.scales.iter().all(|&x| x > 0.0));
    assert!(r.levels.iter().all(|&x| x.is_finite() && x >= 0.0));

    // Without a model: the reference pre-processing, neither optional field written.
    let plain = dir.path().join("plain.json");
    ok(&[
        "calibrate",
        "--out",
        s(&plain),
        s(&grip.join("recording_force_v6.mat")),
    ]);
    let text = std::fs::read_to_string(&plain).unwrap();
    assert!(
        !text.contains("\"rest") && !text.contains("adaptation"),
        "{text}"
    );
    let c: CalibrationFile = serde_json::from_str(&text).unwrap();
    assert!(c.rest.is_none() && c.adaptation.is_none());
}
