//! The per-sample chain against the offline path: `OnlineChain` over raw frames gives the
//! features `steps::features` computes on prepared envelopes, and the predictions the fitted
//! steps give in batch; `predict_recording` is that chain; model files round-trip and refuse
//! what they cannot run.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;
use wristemg_core::{Dataset, Meta, Recording, Signals};
use wristemg_learn::Matrix;
use wristemg_pipeline::model::{MODEL_FORMAT, MODEL_VERSION, MODEL_VERSION_OLDEST};
use wristemg_pipeline::steps::features;
use wristemg_pipeline::{
    ChainConfig, ChainError, Model, ModelHead, OnlineChain, PipelineError, Selection, StudyData,
    Task, TrainOptions, predict_recording, train,
};
use wristemg_testkit::data::read_dataset;

fn only(ds: &Dataset, pred: impl Fn(&Recording) -> bool) -> Dataset {
    Dataset {
        recordings: ds.recordings.iter().filter(|r| pred(r)).cloned().collect(),
        ..ds.clone()
    }
}

fn opts(task: Task, channels: Option<Vec<usize>>) -> TrainOptions {
    TrainOptions {
        task,
        channels,
        top: 3,
        cv: None,
        data_path: "test".into(),
    }
}

fn pilot_p1() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| read_dataset("wrist-effort-pilot/P1"))
}

/// A GR model on P1 (MVC-normalised, mRMR top 3), trained once.
fn p1_model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        let sel = Selection::default();
        train(
            &ChainConfig::reference(),
            pilot_p1(),
            &sel,
            &opts(Task::Gr, None),
        )
        .unwrap()
    })
}

fn p1_recording(task: &str) -> Recording {
    pilot_p1()
        .recordings
        .iter()
        .find(|r| r.meta.task == task)
        .unwrap_or_else(|| panic!("P1 has no {task}"))
        .clone()
}

/// Runs the chain over every frame; returns (raw sample index, features, estimate) of each
/// ready output.
fn run_chain(
    model: &Model,
    rec: &Recording,
) -> Vec<(usize, Vec<f64>, wristemg_pipeline::Estimate)> {
    let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, rec.channels()).unwrap();
    let mut out = Vec::new();
    for (i, frame) in rec.emg.rows().enumerate() {
        let e = chain.push(frame);
        if e.ready {
            assert!(e.kept);
            out.push((i, chain.features().to_vec(), e));
        }
    }
    out
}

/// Offline feature rows standardised and projected by the model, in one batch.
fn batch_scores(model: &Model, mut features: Matrix) -> Matrix {
    model.fitted.standardiser.transform(&mut features);
    model.fitted.pca.transform(&features)
}

/// The GR model's batch classes of offline feature rows.
fn batch_classes(model: &Model, features: Matrix) -> Vec<u8> {
    let ModelHead::Gr { knn, .. } = &model.fitted.head else {
        panic!("GR head")
    };
    let p = batch_scores(model, features);
    knn.predict_batch(&p).iter().map(|q| q.class).collect()
}

/// The offline feature rows of every instance of `rec` (one per sample at the chain's rate
/// from index N-1), with the model's channels and scales.
fn offline_features(model: &Model, rec: &Recording, task: Task) -> (StudyData, Matrix) {
    let ds = Dataset {
        recordings: vec![rec.clone()],
        ..Dataset::default()
    };
    let sel = Selection {
        task: Some(task),
        instance_stride: Some(1),
        all_gestures: true,
        ..Selection::default()
    };
    let cfg = &model.config;
    let data = StudyData::build(&ds, cfg, &sel).unwrap();
    // steps::features takes per-subject scales over all channels; only the used ones matter.
    let mut full = vec![f64::NAN; model.input_channels];
    for (&c, &s) in model.fitted.channels.iter().zip(&model.fitted.scales) {
        full[c] = s;
    }
    // With rest levels, they follow the scales of every channel (StudyData::scales).
    if !model.fitted.offsets.is_empty() {
        let n = model.input_channels;
        full.resize(2 * n, f64::NAN);
        for (&c, &o) in model.fitted.channels.iter().zip(&model.fitted.offsets) {
            full[n + c] = o;
        }
    }
    let scales: BTreeMap<String, Vec<f64>> = [(rec.meta.subject.clone(), full)].into();
    let idx: Vec<usize> = (0..data.instances.len()).collect();
    let m = features(cfg, &data, &idx, &model.fitted.channels, &scales).unwrap();
    (data, m)
}

fn assert_features_equal(
    what: &str,
    online: &[(usize, Vec<f64>, wristemg_pipeline::Estimate)],
    offline: &Matrix,
    factor: usize,
    data: &StudyData,
) {
    assert_eq!(online.len(), offline.rows, "{what}: instance counts");
    let mut worst = 0.0f64;
    for (j, (i, f, _)) in online.iter().enumerate() {
        assert_eq!(
            i / factor,
            data.instances[j].pos,
            "{what}: instance {j} position"
        );
        assert_eq!(i % factor, 0, "{what}: kept samples are 0, n, 2n, ...");
        for (a, b) in f.iter().zip(offline.row(j)) {
            let d = (a - b).abs() / b.abs().max(1.0);
            worst = worst.max(d);
            assert!(d <= 1e-12, "{what}: row {j}: online {a}, offline {b}");
        }
    }
    eprintln!(
        "{what}: {} rows, worst difference {worst:.1e}",
        online.len()
    );
}

#[test]
fn online_features_equal_offline_features_pilot() {
    let model = p1_model();
    assert_eq!(model.fitted.channels.len(), 3);
    let rec = p1_recording("dynamic");
    let online = run_chain(model, &rec);
    let (data, off) = offline_features(model, &rec, Task::Gr);
    assert_features_equal("pilot P1 dynamic", &online, &off, 1, &data);
}

#[test]
fn online_features_equal_offline_features_myo_200hz() {
    // 200 Hz input: the chain keeps every 2nd sample, as prepare does.
    let ds = read_dataset("myo-armband-dataset/PreTrainingDataset/Male0");
    let train_set = only(&ds, |r| r.meta.cycle.is_some_and(|c| c <= 2));
    let model = train(
        &ChainConfig::reference(),
        &train_set,
        &Selection::default(),
        &opts(Task::Gr, Some(vec![5, 0, 2])),
    )
    .unwrap();
    assert_eq!(model.input_rate_hz, 200.0);
    let rec = ds
        .recordings
        .iter()
        .find(|r| r.meta.cycle == Some(3) && r.meta.task == "wrist_flexion")
        .unwrap()
        .clone();
    let online = run_chain(&model, &rec);
    let (data, off) = offline_features(&model, &rec, Task::Gr);
    assert_features_equal("Male0 classe_23", &online, &off, 2, &data);
    // And the on-line classes are the batch classes of the same rows.
    let batch = batch_classes(&model, off);
    let live: Vec<u8> = online.iter().map(|o| o.2.class.unwrap()).collect();
    assert_eq!(batch, live);
    let correct = live.iter().filter(|&&c| c == 2).count();
    eprintln!(
        "Male0 cycle 3 wrist flexion: {correct}/{} classified as flexion",
        live.len()
    );
}

#[test]
fn predict_recording_is_the_online_chain() {
    let model = p1_model();
    let rec = p1_recording("dynamic");
    let rows = predict_recording(model, &rec).unwrap();
    let manual = run_chain(model, &rec);
    assert_eq!(rows.len(), manual.len());
    assert_eq!(rows.len(), rec.len() - (model.config.features.window - 1));
    for (r, (i, _, e)) in rows.iter().zip(&manual) {
        assert_eq!(r.sample, *i);
        let name = wristemg_core::Gesture::from_code(e.class.unwrap())
            .unwrap()
            .name();
        assert_eq!(r.gesture.as_deref(), Some(name));
        assert_eq!(r.share, Some(e.share));
        assert!(e.share > 0.0 && e.share <= 1.0);
        assert_eq!(r.force, None);
        assert_eq!(r.t_s, rec.time_s.as_ref().unwrap()[*i]);
        assert_eq!(r.label.as_deref(), rec.gesture_at(*i).map(|g| g.name()));
    }
    // Same offline batch classes as on-line ones (standardise -> PCA -> KNN).
    let (_, off) = offline_features(model, &rec, Task::Gr);
    let batch = batch_classes(model, off);
    let live: Vec<u8> = manual.iter().map(|m| m.2.class.unwrap()).collect();
    assert_eq!(batch, live);
    let agree = rows
        .iter()
        .filter(|r| r.label.is_some() && r.label == r.gesture)
        .count();
    eprintln!(
        "P1 dynamic vs its fifths labels: {agree}/{} agree",
        rows.len()
    );
}

#[test]
fn reset_forgets_history() {
    let model = p1_model();
    let rec = p1_recording("flexion");
    let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, rec.channels()).unwrap();
    let first: Vec<_> = rec.emg.rows().map(|f| chain.push(f)).collect();
    chain.reset();
    let second: Vec<_> = rec.emg.rows().map(|f| chain.push(f)).collect();
    assert_eq!(first, second);
}

#[test]
fn fe_chain_matches_the_tree_and_the_causal_output_filter() {
    let ds = read_dataset("grip-force/recording_force_v5.mat");
    let cfg = ChainConfig::reference();
    let model = train(&cfg, &ds, &Selection::default(), &opts(Task::Fe, None)).unwrap();
    assert_eq!(model.task, Task::Fe);
    let rec = ds.recordings[0].clone();
    let online = run_chain(&model, &rec);
    let (data, off) = offline_features(&model, &rec, Task::Fe);
    assert_features_equal("grip v5", &online, &off, 2, &data);
    let p = batch_scores(&model, off);
    let ModelHead::Fe { tree } = &model.fitted.head else {
        panic!("FE head")
    };
    let batch = tree.predict(&p);
    let raw: Vec<f64> = online.iter().map(|o| o.2.force_raw.unwrap()).collect();
    assert_eq!(batch, raw);
    // The on-line output: a causal 1 Hz order-2 Butterworth at 100 Hz over the raw output.
    let sos = wristemg_dsp::butterworth_lowpass(2, 1.0, 100.0).unwrap();
    let mut f = wristemg_dsp::SosFilter::new(sos, 1).unwrap();
    for (o, &r) in online.iter().zip(&raw) {
        let want = f.process(r);
        let got = o.2.force.unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1.0),
            "{got} vs {want}"
        );
    }
    // In-sample, the tree follows the force it was trained on.
    let truth: Vec<f64> = data.instances.iter().map(|i| i.force).collect();
    let r2 = wristemg_learn::r2(&truth, &raw).unwrap();
    eprintln!("grip v5 in-sample R^2 of the raw tree output: {r2:.3}");
    assert!(r2 > 0.8);
    // predict_recording reports the same numbers.
    let rows = predict_recording(&model, &rec).unwrap();
    assert_eq!(rows.len(), online.len());
    for (r, o) in rows.iter().zip(&online) {
        assert_eq!(
            (r.force, r.force_raw, r.gesture.as_ref()),
            (o.2.force, o.2.force_raw, None)
        );
    }
    // Its measured force is the training target of the same window, to the bit.
    assert_eq!(truth.len(), rows.len());
    for (r, t) in rows.iter().zip(&truth) {
        assert_eq!(r.force_measured, Some(*t), "sample {}", r.sample);
    }
}

#[test]
fn model_file_round_trip_gives_identical_predictions() {
    let model = p1_model();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p1.json");
    model.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back.format, MODEL_FORMAT);
    assert_eq!(back.version, MODEL_VERSION);
    assert_eq!(back.fitted.channels, model.fitted.channels);
    assert_eq!(back.fitted.scales, model.fitted.scales);
    assert_eq!(back.config, model.config);
    // Saving the loaded model gives the same bytes (floats round-trip exactly).
    let again = dir.path().join("again.json");
    back.save(&again).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        std::fs::read(&again).unwrap()
    );
    let rec = p1_recording("extension");
    assert_eq!(
        predict_recording(model, &rec).unwrap(),
        predict_recording(&back, &rec).unwrap()
    );
}

#[test]
fn version_2_and_3_files_are_refused_with_a_retrain_message() {
    // Their EMG unit cannot be known: loading them would let a model meet data of another
    // unit without a word.
    let model = p1_model();
    let dir = tempfile::tempdir().unwrap();
    for old in [2, 3] {
        let mut v = serde_json::to_value(model).unwrap();
        v["version"] = old.into();
        let p = dir.path().join(format!("v{old}.json"));
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
        let msg = Model::load(&p).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("v{old}.json"))
                && msg.contains(&format!("version {old}"))
                && msg.contains("retrain"),
            "{msg}"
        );
    }
}

/// Writes the model's JSON with one edit and loads it.
fn load_edited(model: &Model, dir: &Path, edit: impl Fn(&mut serde_json::Value)) -> String {
    let mut v = serde_json::to_value(model).unwrap();
    edit(&mut v);
    let p = dir.join("edited.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let err = Model::load(&p).unwrap_err();
    assert!(matches!(err, ChainError::ModelFile { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("edited.json"),
        "the error names the file: {msg}"
    );
    msg
}

#[test]
fn load_refuses_other_versions_formats_and_broken_files() {
    let model = p1_model();
    let dir = tempfile::tempdir().unwrap();
    for other in [MODEL_VERSION + 1, MODEL_VERSION_OLDEST - 1] {
        let msg = load_edited(model, dir.path(), |v| v["version"] = other.into());
        assert!(msg.contains(&format!("version {other}")), "{msg}");
    }
    let msg = load_edited(model, dir.path(), |v| v["format"] = "other-model".into());
    assert!(
        msg.contains("other-model") && msg.contains(MODEL_FORMAT),
        "{msg}"
    );
    let msg = load_edited(model, dir.path(), |v| {
        v.as_object_mut().unwrap().remove("format");
    });
    assert!(msg.contains("format"), "{msg}");
    // A used channel beyond the declared input.
    let msg = load_edited(model, dir.path(), |v| v["input_channels"] = 2.into());
    assert!(msg.contains("input channels"), "{msg}");
    // Scales and channels out of step.
    let msg = load_edited(model, dir.path(), |v| {
        v["fitted"]["scales"].as_array_mut().unwrap().pop();
    });
    assert!(msg.contains("normalisation constants"), "{msg}");
    // Not JSON; a missing file.
    let p = dir.path().join("garbage.json");
    std::fs::write(&p, "{\"format\": \"wristemg-model\", ").unwrap();
    let msg = Model::load(&p).unwrap_err().to_string();
    assert!(
        msg.contains("garbage.json") && msg.contains("not JSON"),
        "{msg}"
    );
    let msg = Model::load(&dir.path().join("missing.json"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("missing.json"), "{msg}");
}

#[test]
fn model_file_errors_keep_the_field_apart_and_convert_unchanged() {
    let model = p1_model();
    let dir = tempfile::tempdir().unwrap();
    let mut v = serde_json::to_value(model).unwrap();
    v["fitted"]["scales"].as_array_mut().unwrap().pop();
    let p = dir.path().join("short-scales.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let err = Model::load(&p).unwrap_err();
    let msg = err.to_string();
    match &err {
        ChainError::ModelFile {
            path,
            field,
            reason,
        } => {
            assert!(path.ends_with("short-scales.json"), "{path}");
            assert_eq!(field.as_deref(), Some("fitted.scales"));
            assert!(reason.contains("normalisation constants"), "{reason}");
            assert!(
                !reason.contains("field"),
                "the field is not repeated: {reason}"
            );
        }
        other => panic!("expected a model-file error, got {other:?}"),
    }
    assert!(msg.contains("field fitted.scales: "), "{msg}");
    // The pipeline's error says the same thing in the same words.
    let as_pipeline = PipelineError::from(err);
    assert!(
        matches!(as_pipeline, PipelineError::ModelFile { .. }),
        "{as_pipeline:?}"
    );
    assert_eq!(as_pipeline.to_string(), msg);
    // A setting out of range names its field path, in both types.
    let mut cfg = ChainConfig::reference();
    cfg.features.window = 1;
    let err = cfg.validate().unwrap_err();
    assert!(
        matches!(
            err,
            ChainError::Setting {
                name: "features.window",
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert_eq!(PipelineError::from(err).to_string(), msg);
}

#[test]
fn recordings_with_another_channel_count_are_refused() {
    let model = p1_model();
    let meta = Meta {
        subject: "X".into(),
        source: "four-channels.csv".into(),
        ..Meta::default()
    };
    let rec = Recording::new(meta, 100.0, Signals::new(4, vec![1.0; 4 * 100]).unwrap());
    let err = model.check_recording(&rec).unwrap_err();
    assert!(matches!(err, ChainError::Mismatch { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("four-channels.csv") && msg.contains("4 EMG channels") && msg.contains('8'),
        "{msg}"
    );
    let msg = predict_recording(model, &rec).unwrap_err().to_string();
    assert!(msg.contains("four-channels.csv"), "{msg}");
    let msg = OnlineChain::new(model.clone(), 100.0, 4)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("8 channels") && msg.contains("4"), "{msg}");
    // The right count passes.
    assert!(model.check_recording(&p1_recording("neutral")).is_ok());
}

#[test]
fn non_finite_input_is_an_error_naming_the_sample() {
    let model = p1_model();
    let mut rec = p1_recording("neutral");
    let c = rec.channels();
    rec.emg.data[37 * c + 2] = f64::NAN;
    let msg = predict_recording(model, &rec).unwrap_err().to_string();
    assert!(
        msg.contains("sample 37") && msg.contains("channel 3"),
        "{msg}"
    );
}

/// One edit of a model file's JSON.
type Edit = dyn Fn(&mut serde_json::Value);

/// Loads the model's JSON with one edit; the field the refusal names.
fn refused_field(model: &Model, dir: &Path, edit: impl Fn(&mut serde_json::Value)) -> String {
    let mut v = serde_json::to_value(model).unwrap();
    edit(&mut v);
    let p = dir.join("edited.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    match Model::load(&p).unwrap_err() {
        ChainError::ModelFile {
            path,
            field,
            reason,
            ..
        } => {
            assert!(path.ends_with("edited.json"), "{path}");
            assert!(!reason.is_empty());
            field.unwrap_or_default()
        }
        other => panic!("expected a model-file error, got {other:?}"),
    }
}

/// The force pipeline (`best` for FE): the per-sample chain gives the ridge's batch
/// predictions, the file round-trips, the paper's files carry none of the new fields, and
/// every new field is checked on loading (the refusal names it).
#[test]
fn fe_ridge_pipeline_chain_file_and_refusals() {
    let ds = read_dataset("grip-force/recording_force_v5.mat");
    let cfg = wristemg_pipeline::config::Pipeline::BEST_FE.config();
    assert_eq!(cfg.pipeline.name(), "rest_mvc_ridge");
    let model = train(&cfg, &ds, &Selection::default(), &opts(Task::Fe, None)).unwrap();
    let ModelHead::Ridge { ridge } = &model.fitted.head else {
        panic!("the ridge head")
    };
    assert_eq!(ridge.degree(), 2);
    assert_eq!(model.fitted.offsets.len(), 3);
    let rec = ds.recordings[0].clone();
    let online = run_chain(&model, &rec);
    let (data, off) = offline_features(&model, &rec, Task::Fe);
    assert_features_equal("grip v5 ridge", &online, &off, 2, &data);
    let batch = ridge.predict(&batch_scores(&model, off));
    let raw: Vec<f64> = online.iter().map(|o| o.2.force_raw.unwrap()).collect();
    assert_eq!(batch, raw);
    let truth: Vec<f64> = data.instances.iter().map(|i| i.force).collect();
    let r2 = wristemg_learn::r2(&truth, &raw).unwrap();
    assert!(r2 > 0.5, "in-sample R^2 {r2}");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ridge.json");
    model.save(&path).unwrap();
    let back = Model::load(&path).unwrap();
    assert_eq!(back.config, model.config);
    assert_eq!(back.fitted.offsets, model.fitted.offsets);
    assert_eq!(
        predict_recording(&model, &rec).unwrap(),
        predict_recording(&back, &rec).unwrap()
    );
    let text = std::fs::read_to_string(&path).unwrap();
    for key in [
        "\"offsets\"",
        "\"rest_percentile\"",
        "\"regressor\"",
        "\"ridge\"",
    ] {
        assert!(text.contains(key), "{key} written for the ridge pipeline");
    }
    // The paper's model files do not change: none of the new keys.
    let paper = dir.path().join("paper.json");
    p1_model().save(&paper).unwrap();
    let text = std::fs::read_to_string(&paper).unwrap();
    for key in [
        "offsets",
        "rest_percentile",
        "regressor",
        "ridge_alpha",
        "ridge_degree",
        "\"MEAN\"",
    ] {
        assert!(!text.contains(key), "{key} in a paper model file");
    }

    let d = dir.path();
    let cases: Vec<(&str, Box<Edit>)> = vec![
        (
            "fitted.offsets",
            Box::new(|v| {
                v["fitted"]["offsets"].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "fitted.offsets",
            Box::new(|v| {
                v["fitted"].as_object_mut().unwrap().remove("offsets");
            }),
        ),
        (
            "fitted.offsets[1]",
            Box::new(|v| v["fitted"]["offsets"][1] = "high".into()),
        ),
        (
            "fitted.head.ridge.ridge.weights",
            Box::new(|v| {
                v["fitted"]["head"]["ridge"]["ridge"]["weights"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
        ),
        (
            "fitted.head.ridge.ridge.degree",
            Box::new(|v| v["fitted"]["head"]["ridge"]["ridge"]["degree"] = 3.into()),
        ),
        (
            "fitted.head.ridge.ridge.dims",
            Box::new(|v| v["fitted"]["head"]["ridge"]["ridge"]["dims"] = 0.into()),
        ),
        (
            "fitted.head.ridge.ridge.degree",
            Box::new(|v| v["config"]["model"]["ridge_degree"] = 1.into()),
        ),
        (
            "config.model.ridge_degree",
            Box::new(|v| v["config"]["model"]["ridge_degree"] = 5.into()),
        ),
        (
            "config.model.ridge_alpha",
            Box::new(|v| v["config"]["model"]["ridge_alpha"] = (-1.0).into()),
        ),
        (
            "config.model.regressor",
            Box::new(|v| v["config"]["model"]["regressor"] = "forest".into()),
        ),
        (
            "fitted.head",
            Box::new(|v| {
                v["config"]["model"]
                    .as_object_mut()
                    .unwrap()
                    .remove("regressor");
            }),
        ),
        (
            "config.preprocess.rest_percentile",
            Box::new(|v| v["config"]["preprocess"]["rest_percentile"] = 99.0.into()),
        ),
        (
            "fitted.offsets",
            Box::new(|v| {
                v["config"]["preprocess"]
                    .as_object_mut()
                    .unwrap()
                    .remove("rest_percentile");
            }),
        ),
        (
            "config.features.set",
            Box::new(|v| v["config"]["features"]["set"] = "loudness".into()),
        ),
    ];
    for (want, edit) in &cases {
        assert_eq!(&refused_field(&model, d, edit), want);
    }
}

/// A version 4 GR model file written by the build before version 5 (`wristemg train --task gr`
/// on one simulated subject, `--channels 1,2,3 --instance-stride 200`; 150 training points
/// in 12 PCA dimensions, the training set as decimal numbers).
fn v4_fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/model_v4_gr.json")
}

#[test]
fn a_version_4_file_loads_as_before_and_is_written_back_byte_for_byte() {
    let path = v4_fixture();
    let bytes = std::fs::read(&path).unwrap();
    let m = Model::load(&path).unwrap();
    assert_eq!(m.version, 4);
    let ModelHead::Gr { knn, .. } = &m.fitted.head else {
        panic!("a GR model")
    };
    assert_eq!(knn.train_form(), wristemg_learn::TrainForm::Decimal);
    assert_eq!(knn.n_train(), 150);
    // Its checksum is the file's, and the canonical serialisation of what was read.
    let text = std::str::from_utf8(&bytes).unwrap();
    assert!(text.ends_with(&format!(",\"checksum\":\"{}\"}}", m.checksum())));
    assert_eq!(m.content_checksum(), m.checksum());
    let dir = tempfile::tempdir().unwrap();
    let again = dir.path().join("again.json");
    m.save(&again).unwrap();
    assert!(std::fs::read(&again).unwrap() == bytes, "the same bytes");
}

#[test]
fn version_5_holds_the_same_training_set_bit_for_bit_and_predicts_the_same() {
    let m4 = Model::load(&v4_fixture()).unwrap();
    let mut m5 = m4.clone();
    m5.version = MODEL_VERSION;
    if let ModelHead::Gr { knn, .. } = &mut m5.fitted.head {
        knn.set_train_form(wristemg_learn::TrainForm::Packed);
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("v5.json");
    m5.save(&p).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.starts_with("{\"format\":\"wristemg-model\",\"version\":5,"));
    assert!(text.len() < std::fs::metadata(v4_fixture()).unwrap().len() as usize);
    let back = Model::load(&p).unwrap();
    let (ModelHead::Gr { knn: a, .. }, ModelHead::Gr { knn: b, .. }) =
        (&m4.fitted.head, &back.fitted.head)
    else {
        panic!("GR models")
    };
    assert_eq!(b.train_form(), wristemg_learn::TrainForm::Packed);
    // Every value, bit for bit: the JSON of the decimal form of both is the same text.
    let mut a4 = a.clone();
    let mut b4 = b.clone();
    a4.set_train_form(wristemg_learn::TrainForm::Decimal);
    b4.set_train_form(wristemg_learn::TrainForm::Decimal);
    assert_eq!(
        serde_json::to_string(&a4).unwrap(),
        serde_json::to_string(&b4).unwrap()
    );
    // The same predictions on a fresh simulated recording (another seed than the fixture's).
    let sim = wristemg_sim::SimConfig {
        subjects: 1,
        seed: 11,
        ..wristemg_sim::SimConfig::default()
    };
    for task in [
        wristemg_sim::Task::PROTOCOL[0],
        wristemg_sim::Task::PROTOCOL[2],
    ] {
        let rec =
            wristemg_sim::simulate_recording(&sim, 0, wristemg_core::Hand::Right, task).unwrap();
        let p4 = predict_recording(&m4, &rec).unwrap();
        let p5 = predict_recording(&back, &rec).unwrap();
        assert!(!p4.is_empty());
        assert_eq!(p4, p5);
    }
}
