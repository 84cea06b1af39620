//! Choosing recordings on the command line (issue 13, "Selection"): `--subjects`,
//! `--sessions` and `--exclude` on the commands that read a data set, errors that name what is
//! unknown and list what exists, `train --channels 1..8`, and `train --cv tasks`.

mod common;

use common::{fails, ok, s};
use serde_json::Value;
use std::collections::BTreeSet;
use wristemg_core::testing::data_path;

/// The subjects and file names `inspect --json` reports, with the selection flags `extra`.
fn inspected(data: &str, extra: &[&str]) -> (BTreeSet<String>, Vec<String>) {
    let path = data_path(data);
    let mut args = vec!["inspect", s(&path), "--json"];
    args.extend_from_slice(extra);
    let v: Value = serde_json::from_str(&ok(&args)).expect("inspect --json is JSON");
    let recs = v["recordings"].as_array().expect("recordings[]");
    let subjects = recs
        .iter()
        .map(|r| r["subject"].as_str().unwrap().to_string())
        .collect();
    let files = recs
        .iter()
        .map(|r| r["path"].as_str().unwrap().to_string())
        .collect();
    (subjects, files)
}

#[test]
fn an_absent_subject_is_named_and_the_existing_ones_listed() {
    let pilot = data_path("wrist-effort-pilot");
    for cmd in [
        vec!["study", "--task", "gr", "--cv", "shuffled5"],
        vec!["train", "--task", "gr", "--out", "/nonexistent/m.json"],
        vec!["inspect"],
    ] {
        let mut args = cmd.clone();
        args.extend([s(&pilot), "--subjects", "P9"]);
        let err = fails(&args);
        assert!(err.contains("'P9'"), "{cmd:?}: the unknown name:\n{err}");
        assert!(
            err.contains("P0, P1, P2, P3, P4, P5"),
            "{cmd:?}: the subjects that exist:\n{err}"
        );
        assert!(!err.contains("no recording with gesture labels"), "{err}");
    }
}

#[test]
fn a_subject_in_the_wrong_case_gets_the_right_case_suggested() {
    let pilot = data_path("wrist-effort-pilot");
    let err = fails(&["study", "--task", "gr", s(&pilot), "--subjects", "P1,p2"]);
    assert!(err.contains("'p2'"), "{err}");
    assert!(err.contains("did you mean 'P2'"), "{err}");
}

#[test]
fn subjects_and_exclude_take_names_and_globs() {
    let (subjects, _) = inspected("wrist-effort-pilot", &["--subjects", "P1,P2"]);
    assert_eq!(subjects, BTreeSet::from(["P1".into(), "P2".into()]));
    let (subjects, _) = inspected("wrist-effort-pilot", &["--exclude", "P[0-3]"]);
    assert_eq!(subjects, BTreeSet::from(["P4".into(), "P5".into()]));
    // A file-name glob leaves out recordings, not subjects.
    let (subjects, files) = inspected(
        "wrist-effort-pilot/P1",
        &["--exclude", "*dynamic*", "--exclude", "*mvc*"],
    );
    assert_eq!(subjects, BTreeSet::from(["P1".into()]));
    assert_eq!(files.len(), 3, "{files:?}");
    assert!(
        files
            .iter()
            .all(|f| !f.contains("dynamic") && !f.contains("mvc"))
    );
}

#[test]
fn sessions_select_and_an_unknown_session_is_listed() {
    let (subjects, files) = inspected(
        "myo-armband-dataset",
        &[
            "--sessions",
            "training0",
            "--subjects",
            "Female*",
            "--exclude",
            "Female[1-9]",
        ],
    );
    assert_eq!(subjects, BTreeSet::from(["Female0".into()]));
    assert_eq!(files.len(), 28, "Female0 has 4 cycles of 7 gestures");
    let myo = data_path("myo-armband-dataset");
    let err = fails(&["inspect", s(&myo), "--sessions", "Training0"]);
    assert!(err.contains("'Training0'"), "{err}");
    assert!(err.contains("did you mean 'training0'"), "{err}");
}

#[test]
fn an_exclusion_that_matches_nothing_is_an_error() {
    let pilot = data_path("wrist-effort-pilot");
    let err = fails(&["inspect", s(&pilot), "--exclude", "P7"]);
    assert!(err.contains("'P7' matches no recording"), "{err}");
    assert!(err.contains("P0, P1"), "{err}");
    let err = fails(&["inspect", s(&pilot), "--exclude", "P[1"]);
    assert!(err.contains("'P[1'") && err.contains("glob"), "{err}");
}

#[test]
fn study_and_train_honour_the_exclusions() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.json");
    let pilot = data_path("wrist-effort-pilot");
    ok(&[
        "train",
        "--task",
        "gr",
        s(&pilot),
        "--subjects",
        "P1,P2",
        "--exclude",
        "*dynamic*",
        "--cv",
        "none",
        "--out",
        s(&model),
    ]);
    let v: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(v["training"]["subjects"], serde_json::json!(["P1", "P2"]));
    assert_eq!(
        v["training"]["tasks"],
        serde_json::json!(["extension", "flexion", "neutral"])
    );
    let out = ok(&[
        "study",
        "--task",
        "gr",
        s(&pilot),
        "--exclude",
        "P[0-3]",
        "--cv",
        "shuffled5",
        "--channels",
        "1",
    ]);
    assert!(out.contains(": 2 subjects,"), "{out}");
}

#[test]
fn train_takes_a_channel_range_like_study() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    ok(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--channels",
        "1..3,7",
        "--cv",
        "none",
        "--out",
        s(&model),
    ]);
    let v: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    // The model file keeps its own (0-based) field; 1..3,7 are channels 0, 1, 2 and 6.
    assert_eq!(v["fitted"]["channels"], serde_json::json!([0, 1, 2, 6]));
    let err = fails(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--channels",
        "0..3",
        "--out",
        s(&model),
    ]);
    assert!(
        err.contains("--channels") && err.contains("from 1"),
        "{err}"
    );
    let err = fails(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--channels",
        "1..x",
        "--out",
        s(&model),
    ]);
    assert!(err.contains("'x' is not a channel number"), "{err}");
}

#[test]
fn train_cross_validates_on_held_out_tasks() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    ok(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "tasks",
        "--train-tasks",
        "neutral,flexion,extension",
        "--test-tasks",
        "dynamic",
        "--out",
        s(&model),
    ]);
    let v: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    // The model trains on the static holds only; its cross-validation tests on `dynamic`.
    assert_eq!(
        v["training"]["tasks"],
        serde_json::json!(["extension", "flexion", "neutral"])
    );
    assert_eq!(v["cv"]["cv"], "tasks");
    let acc = v["cv"]["mean"].as_f64().expect("cv accuracy, a fraction");
    assert!(acc > 0.5 && acc <= 1.0, "{acc}");
}

#[test]
fn an_error_with_a_cause_says_it_once() {
    // A test task no recording has leaves the folds without test instances.
    let p1 = data_path("wrist-effort-pilot/P1");
    let err = fails(&[
        "study",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "tasks",
        "--train-tasks",
        "neutral",
        "--test-tasks",
        "nosuch",
        "--channels",
        "1",
    ]);
    assert_eq!(err.matches("both must be non-empty").count(), 1, "{err}");
}
