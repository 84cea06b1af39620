//! `wristemg calibrate` and `wristemg run --calibration` on the real pilot data: constants
//! from another recording of the same subject replace the model's, and the run uses them.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use wristemg_core::testing::data_path;

const BIN: &str = env!("CARGO_BIN_EXE_wristemg");

fn p1(task: &str) -> PathBuf {
    let dir = data_path("wrist-effort-pilot/P1");
    std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(&format!("_{task}.dat.csv")))
        .unwrap()
}

fn gestures(model: &Path, cal: Option<&Path>, rec: &Path) -> (Vec<Value>, String) {
    let mut c = Command::new(BIN);
    c.args(["run", "--gr-model"]).arg(model);
    if let Some(cal) = cal {
        c.arg("--calibration").arg(cal);
    }
    let o = c
        .arg("--source")
        .arg(format!("replay:{}", rec.display()))
        .args(["--speed", "max"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    let g = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| r["event"] == "sample")
        .map(|r| r["gesture"].clone())
        .collect();
    (g, err)
}

/// `wristemg run` of `model` with calibration `cal` on the simulated source.
fn run_on_sim(model: &Path, cal: &Path) -> std::process::Output {
    Command::new(BIN)
        .args(["run", "--gr-model"])
        .arg(model)
        .arg("--calibration")
        .arg(cal)
        .args(["--source", "sim"])
        .output()
        .unwrap()
}

#[test]
fn a_calibration_from_another_recording_replaces_the_constants_and_the_run_uses_them() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("gr.json");
    let o = Command::new(BIN)
        .args(["train", "--task", "gr"])
        .arg(data_path("wrist-effort-pilot/P1"))
        .args(["--channels", "2,5,8", "--out"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    let trained: Vec<f64> = serde_json::from_value(m["fitted"]["scales"].clone()).unwrap();

    // The model's constants come from P1's mvc recordings; calibrate from its dynamic one.
    let cal = dir.path().join("cal.json");
    let o = Command::new(BIN)
        .arg("calibrate")
        .arg(p1("dynamic"))
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&cal)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: Value = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    let scales: Vec<f64> = serde_json::from_value(c["scales"].clone()).unwrap();
    assert_eq!(scales.len(), 8);
    assert_eq!(c["subject"], "P1");
    let used = [scales[1], scales[4], scales[7]];
    for (u, t) in used.iter().zip(&trained) {
        assert!(
            (u / t - 1.0).abs() > 0.05,
            "calibrated {u} vs trained {t}: no change"
        );
    }
    // Never overwritten.
    let o = Command::new(BIN)
        .arg("calibrate")
        .arg(p1("dynamic"))
        .arg("--out")
        .arg(&cal)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists already"));

    let rec = p1("dynamic");
    let (plain, _) = gestures(&model, None, &rec);
    let (calibrated, log) = gestures(&model, Some(&cal), &rec);
    assert!(
        log.contains("calibration") && log.contains("applied to the gr model"),
        "{log}"
    );
    assert!(
        log.contains(&format!("{:?}", used.to_vec())),
        "constants shown: {log}"
    );
    assert_eq!(plain.len(), calibrated.len());
    let changed = plain
        .iter()
        .zip(&calibrated)
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed > 0, "the calibrated run gave the same gestures");
    println!(
        "{changed} of {} gestures changed with the calibration",
        plain.len()
    );

    // A calibration of another channel count is refused, naming the file.
    let mut bad = c.clone();
    bad["scales"] = serde_json::json!([1.0, 2.0]);
    let badp = dir.path().join("bad.json");
    std::fs::write(&badp, bad.to_string()).unwrap();
    let o = run_on_sim(&model, &badp);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.json has 2 channels, the model takes 8"),
        "{e}"
    );

    // A zero or non-finite constant would divide the envelope into infinities: refused
    // before the run starts, naming the element.
    for (value, shown) in [
        (serde_json::json!(0.0), "0"),
        (serde_json::json!(-1.0), "-1"),
    ] {
        let mut bad = c.clone();
        bad["scales"][3] = value;
        std::fs::write(&badp, bad.to_string()).unwrap();
        let o = run_on_sim(&model, &badp);
        assert_eq!(o.status.code(), Some(1));
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("scales[3]")
                && e.contains(&format!("{shown} is not a positive finite number")),
            "{e}"
        );
        assert!(o.stdout.is_empty(), "no record before the refusal");
    }
}

#[test]
fn model_out_writes_the_calibrated_model_which_names_its_calibration_and_runs_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("gr.json");
    let o = Command::new(BIN)
        .args(["train", "--task", "gr"])
        .arg(data_path("wrist-effort-pilot/P1"))
        .args(["--channels", "2,5,8", "--cv", "none", "--out"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trained: Vec<f64> = serde_json::from_value(
        serde_json::from_slice::<Value>(&std::fs::read(&model).unwrap()).unwrap()["fitted"]
            ["scales"]
            .clone(),
    )
    .unwrap();

    let cal = dir.path().join("cal.json");
    let calibrated = dir.path().join("gr-cal.json");
    let calibrate = |cal: &Path, out: &Path| {
        Command::new(BIN)
            .arg("calibrate")
            .arg(p1("dynamic"))
            .arg("--model")
            .arg(&model)
            .arg("--out")
            .arg(cal)
            .arg("--model-out")
            .arg(out)
            .output()
            .unwrap()
    };
    let o = calibrate(&cal, &calibrated);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains("gr-cal.json: the gr model with calibration"),
        "{out}"
    );

    let m: Value = serde_json::from_slice(&std::fs::read(&calibrated).unwrap()).unwrap();
    let c: Value = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    let scales: Vec<f64> = serde_json::from_value(c["scales"].clone()).unwrap();
    let applied = &m["calibration"];
    assert_eq!(applied["file"], cal.display().to_string());
    assert_eq!(applied["subject"], "P1");
    assert_eq!(applied["sha256"].as_str().unwrap().len(), 64);
    let kept: Vec<f64> = serde_json::from_value(applied["trained_scales"].clone()).unwrap();
    assert_eq!(
        kept, trained,
        "the trained constants are kept beside the new ones"
    );
    let now: Vec<f64> = serde_json::from_value(m["fitted"]["scales"].clone()).unwrap();
    assert_eq!(now, vec![scales[1], scales[4], scales[7]]);

    // The written model runs as the trained model with `--calibration` does.
    let rec = p1("dynamic");
    let (from_file, _) = gestures(&calibrated, None, &rec);
    let (from_flag, _) = gestures(&model, Some(&cal), &rec);
    assert!(!from_file.is_empty());
    assert_eq!(from_file, from_flag);

    // Calibrating the calibrated model again still records the constants it was trained
    // with, not the previous wearer's.
    let (_, log) = gestures(&calibrated, Some(&cal), &rec);
    assert!(
        log.contains(&format!("(trained Some({trained:?}))")),
        "{log}"
    );

    // Nothing is overwritten: an existing --model-out is refused before anything is written.
    let cal2 = dir.path().join("cal2.json");
    let o = calibrate(&cal2, &calibrated);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("gr-cal.json exists already") && e.contains("--model-out"),
        "{e}"
    );
    assert!(
        !cal2.exists(),
        "the calibration file was not written either"
    );
}
