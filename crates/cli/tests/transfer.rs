//! `study --cv transfer --test-data DIR` (train on one data set, test each subject of
//! another): bad pairs of data sets and flags fail with messages that say what is wrong.

mod common;

use common::{fails, ok, s};
use wristemg_core::testing::data_path;

fn myo_subject() -> String {
    s(&data_path("myo-armband-dataset/PreTrainingDataset/Female1")).to_string()
}

/// A folder holding links to the given files of pilot participant P1 (by task).
fn p1_tasks(dir: &std::path::Path, tasks: &[&str]) -> std::path::PathBuf {
    let p1 = data_path("wrist-effort-pilot/P1");
    let out = dir.join("P1");
    std::fs::create_dir_all(&out).unwrap();
    for e in std::fs::read_dir(&p1).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if tasks
            .iter()
            .any(|t| name.ends_with(&format!("_{t}.dat.csv")))
        {
            std::os::unix::fs::symlink(e.path(), out.join(&name)).unwrap();
        }
    }
    out
}

fn study(extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["study", "--task", "gr"]
        .iter()
        .map(|x| x.to_string())
        .collect();
    a.push(myo_subject());
    a.extend(["--channels", "3", "--fixed", "", "-q"].map(String::from));
    a.extend(extra.iter().map(|x| x.to_string()));
    a
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn transfer_flags_and_data_sets_that_do_not_fit_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p1 = s(&data_path("wrist-effort-pilot/P1")).to_string();
    // The scheme without its test data set, and a test data set under another scheme.
    let e = fails(&refs(&study(&["--cv", "transfer"])));
    assert!(e.contains("--cv transfer needs --test-data"), "{e}");
    let e = fails(&refs(&study(&["--cv", "loso", "--test-data", &p1])));
    assert!(
        e.contains("--test-data") && e.contains("not --cv loso"),
        "{e}"
    );
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer,loso",
        "--test-data",
        &p1,
    ])));
    assert!(e.contains("transfer runs alone"), "{e}");
    // A folder that does not exist.
    let missing = d.path().join("no-such-folder");
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer",
        "--test-data",
        s(&missing),
    ])));
    assert!(
        e.contains("--test-data") && e.contains("no-such-folder"),
        "{e}"
    );
    // The same data set on both sides.
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer",
        "--test-data",
        &myo_subject(),
    ])));
    assert!(e.contains("subject 'Female1' is in both"), "{e}");
    // Only the neutral hold: one class shared.
    let neutral = p1_tasks(&d.path().join("n"), &["neutral"]);
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer",
        "--test-data",
        s(&neutral),
    ])));
    assert!(
        e.contains("holds neutral:") && e.contains("at least two gesture classes"),
        "{e}"
    );
    // Only MVC recordings, which the scheme leaves out: no gesture label left.
    let mvc = p1_tasks(&d.path().join("m"), &["mvcflex", "mvcext"]);
    let e = fails(&refs(&study(&["--cv", "transfer", "--test-data", s(&mvc)])));
    assert!(e.contains("no gesture labels"), "{e}");
    // The raw-signal pipeline at its 200 Hz against the pilot's 100 Hz logs.
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer",
        "--test-data",
        &p1,
        "--pipeline",
        "best",
    ])));
    assert!(
        e.contains("200 Hz") && e.contains("100 Hz") && e.contains("--target-rate-hz"),
        "{e}"
    );
    let model = d.path().join("m.json");
    let e = fails(&[
        "train",
        "--task",
        "gr",
        &myo_subject(),
        "--cv",
        "transfer",
        "--out",
        s(&model),
    ]);
    assert!(e.contains("wristemg study --cv transfer"), "{e}");
    assert!(!model.exists());
    let e = fails(&refs(&study(&["--cv", "blocked5", "--calibration-s", "2"])));
    assert!(e.contains("--cv loso or transfer"), "{e}");
    let e = fails(&refs(&study(&[
        "--cv",
        "transfer",
        "--test-data",
        &p1,
        "--target-rate-hz",
        "0",
    ])));
    assert!(e.contains("--target-rate-hz 0"), "{e}");
}

#[test]
fn transfer_from_one_myo_subject_to_p1_names_its_classes() {
    let p1 = s(&data_path("wrist-effort-pilot/P1")).to_string();
    let d = tempfile::tempdir().unwrap();
    let json = d.path().join("t.json");
    let out = ok(&refs(&study(&[
        "--json",
        s(&json),
        "--cv",
        "transfer",
        "--test-data",
        &p1,
        "--calibration-s",
        "2",
        "--calibration-steps",
        "norm",
    ])));
    assert!(
        out.contains("classes (matched by name): neutral, wrist_flexion, wrist_extension"),
        "{out}"
    );
    assert!(
        out.contains("MVC recordings left out: 0 (training side), 2 (test side)"),
        "{out}"
    );
    assert!(out.contains("transfer+cal2s[norm] accuracy %"), "{out}");
    assert!(
        out.contains("training side 100 Hz") && out.contains("test side 100 Hz"),
        "{out}"
    );
    assert!(out.contains("calibration transfer+cal2s[norm] P1"), "{out}");
    // P1 is the only subject scored: Female1 trains only.
    let per: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.starts_with("per subject"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .collect();
    assert_eq!(per.len(), 1, "{out}");
    assert!(per[0].trim_start().starts_with("P1"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["cv"], "transfer+cal2s[norm]");
    assert_eq!(
        v["transfer"]["classes"],
        serde_json::json!(["neutral", "wrist_flexion", "wrist_extension"])
    );
    assert_eq!(v["transfer"]["test_subjects"], serde_json::json!(["P1"]));
    assert_eq!(v["per_subject"].as_array().unwrap().len(), 1);
}
