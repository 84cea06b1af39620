//! Safe under bad input: tampered or inconsistent model files are refused naming the file
//! and the field; a model refuses recordings of another EMG unit; the on-line chain reports
//! a fault at the stage that failed (never a panic) and recovers after `reset`.

use serde_json::{Value, json};
use std::path::Path;
use std::sync::OnceLock;
use wristemg_core::{Dataset, EmgUnit, Recording};
use wristemg_pipeline::{
    ChainConfig, ChainError, ChainFault, Model, OnlineChain, Selection, Task, TrainOptions,
    predict_recording, train,
};
use wristemg_testkit::data::read_dataset;

/// An edit of a stored object's JSON.
type Edit = Box<dyn Fn(&mut Value)>;

fn opts(task: Task) -> TrainOptions {
    TrainOptions {
        task,
        channels: None,
        top: 3,
        cv: None,
        data_path: "test".into(),
    }
}

fn pilot_p1() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| read_dataset("wrist-effort-pilot/P1"))
}

fn grip_v5() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| read_dataset("grip-force/recording_force_v5.mat"))
}

fn gr_model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        train(
            &ChainConfig::reference(),
            pilot_p1(),
            &Selection::default(),
            &opts(Task::Gr),
        )
        .unwrap()
    })
}

fn fe_model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        train(
            &ChainConfig::reference(),
            grip_v5(),
            &Selection::default(),
            &opts(Task::Fe),
        )
        .unwrap()
    })
}

fn p1_recording(task: &str) -> Recording {
    pilot_p1()
        .recordings
        .iter()
        .find(|r| r.meta.task == task)
        .unwrap()
        .clone()
}

/// The values of a base64 training row of a model's JSON.
fn decoded(row: &Value) -> Vec<f64> {
    let mut out = Vec::new();
    wristemg_learn::packed::decode_row(row.as_str().expect("a base64 row"), &mut out).unwrap();
    out
}

/// A base64 training row of `values`.
fn encoded(values: &[f64]) -> Value {
    let mut text = String::new();
    wristemg_learn::packed::encode_row(values, &mut text);
    json!(text)
}

/// Writes the model's JSON with one edit to `tampered.json` and loads it; the error message.
fn tampered(model: &Model, dir: &Path, edit: impl Fn(&mut Value)) -> String {
    let mut v = serde_json::to_value(model).unwrap();
    edit(&mut v);
    let p = dir.join("tampered.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let err = Model::load(&p).unwrap_err();
    assert!(matches!(err, ChainError::ModelFile { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("tampered.json"), "names the file: {msg}");
    msg
}

#[test]
fn saved_models_load_and_carry_unit_and_checksum() {
    let dir = tempfile::tempdir().unwrap();
    for model in [gr_model(), fe_model()] {
        let p = dir.path().join("m.json");
        model.save(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("\"version\":5"), "{}", &text[..80]);
        assert!(text.contains("\"emg_unit\":"));
        let back = Model::load(&p).unwrap();
        assert_eq!(back.emg_unit, model.emg_unit);
        assert_eq!(back.source(), Some(p.as_path()));
        // The stored checksum is the canonical serialisation's, recomputed from the parse.
        assert_eq!(back.checksum(), back.content_checksum());
        assert_eq!(back.checksum(), model.checksum());
        assert!(text.ends_with(&format!(",\"checksum\":\"{}\"}}", model.checksum())));
    }
}

#[test]
fn gr_model_files_with_inconsistent_fields_are_refused_naming_the_field() {
    let m = gr_model();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: Vec<(&str, Edit, &[&str])> = vec![
        (
            "feature spec against standardiser",
            Box::new(|v| {
                let s = &mut v["fitted"]["standardiser"];
                s["mean"].as_array_mut().unwrap().pop();
                s["scale"].as_array_mut().unwrap().pop();
            }),
            &["field fitted.standardiser.mean", "feature specification"],
        ),
        (
            "standardiser against pca",
            Box::new(|v| {
                v["fitted"]["pca"]["mean"].as_array_mut().unwrap().pop();
            }),
            &["field fitted.pca.components.rows"],
        ),
        (
            "pca against knn",
            Box::new(|v| {
                let k = &mut v["fitted"]["head"]["gr"]["knn"];
                let (rows, cols) = (
                    k["train"]["rows"].as_u64().unwrap(),
                    k["dims"].as_u64().unwrap(),
                );
                k["dims"] = json!(cols - 1);
                k["train"]["cols"] = json!(cols - 1);
                let data = k["train"]["data"].as_array_mut().unwrap();
                assert_eq!(data.len() as u64, rows);
                for row in data {
                    let mut values = decoded(row);
                    values.pop();
                    *row = encoded(&values);
                }
            }),
            &["field fitted.head.gr.knn.dims", "PCA gives"],
        ),
        (
            "training matrix shorter than its size",
            Box::new(|v| {
                v["fitted"]["head"]["gr"]["knn"]["train"]["data"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            }),
            &["field fitted.head.gr.knn.train", "holds"],
        ),
        (
            "training row with a value missing",
            Box::new(|v| {
                let row = &mut v["fitted"]["head"]["gr"]["knn"]["train"]["data"][3];
                let mut values = decoded(row);
                values.pop();
                *row = encoded(&values);
            }),
            &[
                "field fitted.head.gr.knn.train.data[3]",
                "the first row has",
            ],
        ),
        (
            "training row that is not base64",
            Box::new(|v| {
                let row = &mut v["fitted"]["head"]["gr"]["knn"]["train"]["data"][5];
                let mut text = row.as_str().unwrap().to_string();
                text.replace_range(8..9, "*");
                *row = json!(text);
            }),
            &[
                "field fitted.head.gr.knn.train.data[5]",
                "character 8 ('*') is not base64",
            ],
        ),
        (
            "training row cut short",
            Box::new(|v| {
                let row = &mut v["fitted"]["head"]["gr"]["knn"]["train"]["data"][0];
                let text = row.as_str().unwrap().to_string();
                *row = json!(&text[..text.len() - 4]);
            }),
            &["field fitted.head.gr.knn.train.data[0]", "base64 row"],
        ),
        (
            "a number among the base64 rows",
            Box::new(|v| v["fitted"]["head"]["gr"]["knn"]["train"]["data"][2] = json!(1.5)),
            &[
                "field fitted.head.gr.knn.train.data[2]",
                "one form or the other",
            ],
        ),
        (
            "a non-finite value in a base64 row",
            Box::new(|v| {
                let row = &mut v["fitted"]["head"]["gr"]["knn"]["train"]["data"][1];
                let mut values = decoded(row);
                values[2] = f64::NAN;
                *row = encoded(&values);
            }),
            &[
                "field fitted.head.gr.knn",
                "not a finite number (row 1, column 2)",
            ],
        ),
        (
            "version 5 with the training set in decimals",
            Box::new(|v| {
                let data = &mut v["fitted"]["head"]["gr"]["knn"]["train"]["data"];
                let flat: Vec<f64> = data.as_array().unwrap().iter().flat_map(decoded).collect();
                *data = json!(flat);
            }),
            &[
                "field fitted.head.gr.knn.train.data",
                "a version 5 file stores the training set as base64 rows",
            ],
        ),
        (
            "version 4 with the training set in base64",
            Box::new(|v| v["version"] = json!(4)),
            &[
                "field fitted.head.gr.knn.train.data",
                "a version 4 file stores the training set as decimal numbers",
            ],
        ),
        (
            "zero normalisation constant",
            Box::new(|v| v["fitted"]["scales"][1] = json!(0.0)),
            &["field fitted.scales[1]", "positive"],
        ),
        (
            "zero standardiser scale",
            Box::new(|v| v["fitted"]["standardiser"]["scale"][2] = json!(0.0)),
            &["field fitted.standardiser.scale[2]", "positive"],
        ),
        (
            "label outside the class list",
            Box::new(|v| {
                let c = &mut v["fitted"]["head"]["gr"]["classes"];
                let first = c[0].clone();
                *c = json!([first]);
            }),
            &[
                "field fitted.head.gr.knn.labels[",
                "not in the model's class list",
            ],
        ),
        (
            "k above the training size",
            Box::new(|v| v["fitted"]["head"]["gr"]["knn"]["k"] = json!(10_000_000)),
            &["field fitted.head.gr.knn", "k: 10000000 neighbours"],
        ),
        (
            "a number that is not one (NaN is written as null)",
            Box::new(|v| v["fitted"]["pca"]["mean"][0] = Value::Null),
            &["field fitted.pca.mean[0]", "null"],
        ),
        (
            "channel listed twice",
            Box::new(|v| {
                let c = v["fitted"]["channels"][0].clone();
                v["fitted"]["channels"][1] = c;
            }),
            &["field fitted.channels[1]", "twice"],
        ),
        (
            "setting out of range (a window that would allocate terabytes)",
            Box::new(|v| v["config"]["features"]["window"] = json!(1_000_000_000_000u64)),
            &["field config.features.window"],
        ),
        (
            "absurd input rate",
            Box::new(|v| v["input_rate_hz"] = json!(1e300)),
            &["field input_rate_hz"],
        ),
        (
            "unknown unit",
            Box::new(|v| v["emg_unit"] = json!("volts")),
            &["field emg_unit"],
        ),
        (
            "head of the other task",
            Box::new(|v| v["task"] = json!("fe")),
            &["field fitted.head", "task 'fe'"],
        ),
    ];
    for (what, edit, want) in cases {
        let msg = tampered(m, d, edit);
        for w in want {
            assert!(msg.contains(w), "{what}: expected '{w}' in: {msg}");
        }
    }
}

#[test]
fn fe_model_files_with_a_bad_tree_are_refused_naming_the_node() {
    let m = fe_model();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nodes = |v: &Value| v["fitted"]["head"]["fe"]["tree"]["nodes"].clone();
    let v0 = serde_json::to_value(m).unwrap();
    let n = nodes(&v0).as_array().unwrap().len();
    assert!(n >= 3, "the tree has splits");
    // The root's left child points back to the root: leaf_of used to loop forever.
    let msg = tampered(m, d, |v| {
        v["fitted"]["head"]["fe"]["tree"]["nodes"][0]["left"] = json!(0)
    });
    // Refused while the tree is read (the stored tree is checked as it is parsed), naming
    // the tree and the node.
    let names_node =
        |msg: &str| msg.contains("field fitted.head.fe.tree") && msg.contains("nodes[0]");
    assert!(names_node(&msg) && msg.contains("loop"), "{msg}");
    let msg = tampered(m, d, |v| {
        v["fitted"]["head"]["fe"]["tree"]["nodes"][0]["right"] = json!(n)
    });
    assert!(names_node(&msg), "{msg}");
    let msg = tampered(m, d, |v| {
        v["fitted"]["head"]["fe"]["tree"]["nodes"][0]["feature"] = json!(999)
    });
    assert!(names_node(&msg) && msg.contains("999"), "{msg}");
    let msg = tampered(m, d, |v| {
        v["fitted"]["head"]["fe"]["tree"]["dims"] = json!(1)
    });
    assert!(msg.contains("field fitted.head.fe.tree"), "{msg}");
}

#[test]
fn a_consistent_hand_edit_or_any_flipped_byte_fails_the_checksum() {
    let m = fe_model();
    let dir = tempfile::tempdir().unwrap();
    // A plausible edit every structural check accepts: a leaf value changed.
    let msg = tampered(m, dir.path(), |v| {
        let nodes = v["fitted"]["head"]["fe"]["tree"]["nodes"]
            .as_array_mut()
            .unwrap();
        let last = nodes.last_mut().unwrap();
        last["value"] = json!(last["value"].as_f64().unwrap() + 0.25);
    });
    assert!(msg.contains("field checksum"), "{msg}");
    // The same file re-serialised without an edit (keys reordered) fails the checksum too.
    let msg = tampered(m, dir.path(), |_| {});
    assert!(msg.contains("field checksum"), "{msg}");

    let p = dir.path().join("saved.json");
    m.save(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let flipped = dir.path().join("flipped.json");
    // Positions spread over the file, and every byte of the checksum trailer.
    let n = bytes.len();
    let mut positions: Vec<usize> = (0..400).map(|i| i * n / 400).collect();
    positions.extend(n - 80..n);
    for pos in positions {
        for mask in [0x01u8, 0x20] {
            let mut b = bytes.clone();
            b[pos] ^= mask;
            std::fs::write(&flipped, &b).unwrap();
            match Model::load(&flipped) {
                Ok(_) => panic!(
                    "byte {pos} ('{}' ^ {mask:#x}) flipped and accepted",
                    bytes[pos] as char
                ),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(msg.contains("flipped.json"), "{msg}");
                }
            }
        }
    }
    // A truncated file.
    std::fs::write(&flipped, &bytes[..n - 1]).unwrap();
    assert!(Model::load(&flipped).is_err());
}

#[test]
fn a_model_refuses_recordings_of_another_unit() {
    let m = gr_model();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("gr-model.json");
    m.save(&p).unwrap();
    let loaded = Model::load(&p).unwrap();
    let mut rec = p1_recording("dynamic");
    assert!(loaded.check_recording(&rec).is_ok());
    rec.meta.emg_unit = match m.emg_unit {
        EmgUnit::MyoCounts => EmgUnit::Unknown,
        EmgUnit::Unknown => EmgUnit::MyoCounts,
    };
    let err = loaded.check_recording(&rec).unwrap_err();
    assert!(matches!(err, ChainError::Mismatch { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains(&rec.meta.source.display().to_string())
            && msg.contains("gr-model.json")
            && msg.contains(rec.meta.emg_unit.name())
            && msg.contains(m.emg_unit.name()),
        "{msg}"
    );
    let msg = predict_recording(&loaded, &rec).unwrap_err().to_string();
    assert!(msg.contains("unit"), "{msg}");
}

#[test]
fn training_refuses_recordings_of_mixed_units() {
    let mut ds = pilot_p1().clone();
    ds.recordings[0].meta.emg_unit = EmgUnit::MyoCounts;
    for r in &mut ds.recordings[1..] {
        r.meta.emg_unit = EmgUnit::Unknown;
    }
    let msg = train(
        &ChainConfig::reference(),
        &ds,
        &Selection::default(),
        &opts(Task::Gr),
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("myo_counts") && msg.contains("unknown") && msg.contains("one unit"),
        "{msg}"
    );
    // One unit throughout: the model keeps it.
    for r in &mut ds.recordings {
        r.meta.emg_unit = EmgUnit::MyoCounts;
    }
    let m = train(
        &ChainConfig::reference(),
        &ds,
        &Selection::default(),
        &opts(Task::Gr),
    )
    .unwrap();
    assert_eq!(m.emg_unit, EmgUnit::MyoCounts);
    assert_eq!(m.emg_unit.full_scale(), Some(128.0));
}

/// Runs `frames` through a fresh chain and returns every estimate.
fn run(chain: &mut OnlineChain, rec: &Recording) -> Vec<wristemg_pipeline::Estimate> {
    rec.emg.rows().map(|f| chain.push(f)).collect()
}

#[test]
fn a_huge_finite_sample_is_a_fault_not_a_panic_and_reset_recovers() {
    for (model, rec) in [
        (gr_model(), p1_recording("dynamic")),
        (fe_model(), grip_v5().recordings[0].clone()),
    ] {
        let c = rec.channels();
        let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, c).unwrap();
        let clean = run(&mut chain, &rec);
        assert!(clean.iter().all(|e| e.fault.is_none()));
        assert!(clean.iter().any(|e| e.ready));
        chain.reset();
        // Warm up, then one frame of 1e160 on every channel (finite, but its square is not).
        let frames: Vec<&[f64]> = rec.emg.rows().collect();
        for f in &frames[..300] {
            chain.push(f);
        }
        let huge = vec![1e160; c];
        let mut faults = Vec::new();
        for i in 0..60 {
            let e = if i == 0 {
                chain.push(&huge)
            } else {
                chain.push(frames[300 + i])
            };
            if let Some(f) = e.fault {
                assert_eq!((e.class, e.force, e.force_raw), (None, None, None));
                faults.push(f);
            }
        }
        assert!(
            !faults.is_empty()
                && faults
                    .iter()
                    .all(|f| matches!(f, ChainFault::Features | ChainFault::Scores)),
            "{:?}: {faults:?}",
            model.task
        );
        // After reset, the chain gives exactly what a fresh one gives.
        chain.reset();
        assert_eq!(run(&mut chain, &rec), clean);
    }
}

#[test]
fn bad_raw_frames_are_input_faults_that_change_nothing() {
    let model = gr_model();
    let rec = p1_recording("flexion");
    let c = rec.channels();
    let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, c).unwrap();
    let clean = run(&mut chain, &rec);
    chain.reset();
    let used = model.fitted.channels[0];
    let mut out = Vec::new();
    for (i, f) in rec.emg.rows().enumerate() {
        if i == 500 {
            // A short frame, a NaN and an infinity in a used channel: each refused.
            for bad in [
                f[..used].to_vec(),
                {
                    let mut b = f.to_vec();
                    b[used] = f64::NAN;
                    b
                },
                {
                    let mut b = f.to_vec();
                    b[used] = f64::NEG_INFINITY;
                    b
                },
                vec![],
            ] {
                let e = chain.push(&bad);
                assert_eq!(e.fault, Some(ChainFault::Input));
                assert!(!e.ready && e.class.is_none());
            }
        }
        out.push(chain.push(f));
    }
    // The refused frames did not move the chain's state.
    assert_eq!(out, clean);
}

#[test]
fn predict_names_the_recording_and_sample_of_a_fault() {
    let mut rec = p1_recording("neutral");
    let c = rec.channels();
    for ch in 0..c {
        rec.emg.data[400 * c + ch] = 1e160;
    }
    let msg = predict_recording(gr_model(), &rec).unwrap_err().to_string();
    assert!(
        msg.contains(&rec.meta.source.display().to_string())
            && msg.contains("sample 4")
            && msg.contains("check"),
        "{msg}"
    );
}

#[test]
fn impossible_rates_are_refused_naming_the_recording() {
    for rate in [0.0, -100.0, f64::NAN, f64::INFINITY, 1e300] {
        let mut rec = p1_recording("neutral");
        rec.rate_hz = rate;
        let msg = predict_recording(gr_model(), &rec).unwrap_err().to_string();
        assert!(
            msg.contains(&rec.meta.source.display().to_string()) && msg.contains("rate"),
            "{rate}: {msg}"
        );
    }
}
