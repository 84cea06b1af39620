//! End to end on real data: `train --calibration-s` (or a force pipeline) on a few subjects,
//! `calibrate --model` on a held-out subject's first seconds, then `run --calibration` on a
//! replay of that subject's later recording. The run's predictions are those of the
//! calibration (they differ from the run without it), and score at least what the offline
//! prediction with the same calibration scores on that replay. The refusals (a calibration
//! computed for another model, a corrupted field) exit non-zero naming the file and the
//! field, before any record.

mod common;

use common::{fails, ok, s, stderr, wristemg};
use serde_json::Value;
use std::path::{Path, PathBuf};
use wristemg_chain::calibration::Calibration;
use wristemg_core::Dataset;
use wristemg_core::testing::data_path;
use wristemg_pipeline::Model;

fn myo(subject: &str, file: usize) -> PathBuf {
    data_path(&format!(
        "myo-armband-dataset/PreTrainingDataset/{subject}/training0/classe_{file}.dat"
    ))
}

fn grip(name: &str) -> PathBuf {
    data_path(&format!("grip-force/recording_force_{name}.mat"))
}

/// The sample records of `wristemg run` (JSON lines on stdout) with `model_flag model`,
/// the calibration if any, replaying `rec` as fast as possible.
fn run(model_flag: &str, model: &Path, cal: Option<&Path>, rec: &Path) -> Vec<Value> {
    let mut args = vec!["run", model_flag, s(model)];
    if let Some(c) = cal {
        args.extend(["--calibration", s(c)]);
    }
    let src = format!("replay:{}", s(rec));
    args.extend(["--source", &src, "--speed", "max", "-q"]);
    let o = wristemg(&args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    if cal.is_some() {
        assert!(
            stderr(&o).contains("applied to the"),
            "the run says which calibration it uses: {}",
            stderr(&o)
        );
    }
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| r["event"] == "sample")
        .collect()
}

/// A run that must be refused before it starts: exit code 1, the message names `file` and
/// `field`, and no record (so no torque) was written.
fn refused(model_flag: &str, model: &Path, cal: &Path, rec: &Path, field: &str) {
    let src = format!("replay:{}", s(rec));
    let args = [
        "run",
        model_flag,
        s(model),
        "--calibration",
        s(cal),
        "--source",
        &src,
        "--speed",
        "max",
        "--enable",
    ];
    let e = fails(&args);
    assert!(e.contains(s(cal)), "names the file: {e}");
    assert!(e.contains(field), "names {field}: {e}");
    let o = wristemg(&args);
    assert!(
        !String::from_utf8_lossy(&o.stdout).contains("torque_nm"),
        "no record written"
    );
}

/// Writes the JSON of `src` edited by `edit` to `dir/name`.
fn edited(src: &Path, dir: &Path, name: &str, edit: impl Fn(&mut Value)) -> PathBuf {
    let mut v: Value = serde_json::from_slice(&std::fs::read(src).unwrap()).unwrap();
    edit(&mut v);
    let p = dir.join(name);
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn gr_train_with_calibration_then_calibrate_a_held_out_subject_then_run_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = d.join("gr.json");
    ok(&[
        "train",
        "--task",
        "gr",
        s(&data_path("myo-armband-dataset")),
        "--subjects",
        "Female1,Male2",
        "--pipeline",
        "best",
        "--channels",
        "1..8",
        "--instance-stride",
        "8",
        "--calibration-s",
        "2",
        "--calibration-steps",
        "rotate,norm,adapt=0.5",
        "--cv",
        "none",
        "--out",
        s(&model),
    ]);
    // Held-out Male0: the first 2 s of its cycle-0 recordings of the six classes.
    let cal = d.join("male0.json");
    let cal_recs: Vec<PathBuf> = (0..6).map(|i| myo("Male0", i)).collect();
    let mut args = vec!["calibrate", "--model", s(&model), "--out", s(&cal)];
    args.extend(cal_recs.iter().map(|p| s(p)));
    let out = ok(&args);
    assert!(out.contains("adaptation: channel shift"), "{out}");

    // The later recordings: cycle 1 (files 7 to 12), one per class, each replayed with and
    // without the calibration, and predicted offline with it.
    let m = Model::load(&model).unwrap();
    let (c, _) = Calibration::load(&cal).unwrap();
    let ua = c.adaptation.as_ref().unwrap();
    let (mut right_plain, mut right_cal, mut right_off, mut total, mut changed) = (0, 0, 0, 0, 0);
    for class in 0..6u8 {
        let later = myo("Male0", 7 + class as usize);
        let name = wristemg_core::Gesture::from_code(class).unwrap().name();
        let plain = run("--gr-model", &model, None, &later);
        let calibrated = run("--gr-model", &model, Some(&cal), &later);
        assert_eq!(plain.len(), calibrated.len());
        let gestures = |rs: &[Value]| -> Vec<String> {
            rs.iter()
                .filter_map(|r| r["gesture"].as_str().map(str::to_string))
                .collect()
        };
        let (gp, gc) = (gestures(&plain), gestures(&calibrated));
        assert_eq!(gp.len(), gc.len());
        changed += gp.iter().zip(&gc).filter(|(a, b)| a != b).count();
        right_plain += gp.iter().filter(|x| *x == name).count();
        right_cal += gc.iter().filter(|x| *x == name).count();
        let rec = wristemg_io::read_recording(&later, &Default::default()).unwrap();
        let ds = Dataset {
            recordings: vec![rec],
            ..Default::default()
        };
        let off = wristemg_pipeline::adapt::predict_adapted(&m, ua, &ds).unwrap();
        assert_eq!(
            off.len(),
            gc.len(),
            "{name}: one prediction per full window, both ways"
        );
        right_off += off.iter().filter(|p| p.2 == class).count();
        total += gc.len();
    }
    let pct = |r: usize| 100.0 * r as f64 / total as f64;
    println!(
        "Male0 cycle 1, six classes, {total} windows: run {:.1} % without the calibration, \
         {:.1} % with it, offline adapted {:.1} %; {changed} predictions changed",
        pct(right_plain),
        pct(right_cal),
        pct(right_off)
    );
    assert!(changed > 0, "the calibration changed no prediction");
    assert!(
        right_cal >= right_off,
        "{right_cal} < {right_off} of {total}"
    );
    let later = myo("Male0", 11);

    // Refusals: a corrupted field, and a calibration of another model.
    refused(
        "--gr-model",
        &model,
        &edited(&cal, d, "bad-weight.json", |v| {
            v["adaptation"]["weight"] = 2.0.into()
        }),
        &later,
        "adaptation.weight",
    );
    refused(
        "--gr-model",
        &model,
        &edited(&cal, d, "bad-mean.json", |v| {
            v["adaptation"]["class_means"][2]["mean"][0] = "x".into()
        }),
        &later,
        "adaptation.class_means[2].mean[0]",
    );
    refused(
        "--gr-model",
        &model,
        &edited(&cal, d, "other-model.json", |v| {
            v["adaptation"]["model_checksum"] = "ab".repeat(32).into()
        }),
        &later,
        "checksum",
    );
}

#[test]
fn fe_rest_mvc_model_then_calibrate_a_held_out_volunteer_then_run_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let train = |subjects: &str, out: &Path| {
        ok(&[
            "train",
            "--task",
            "fe",
            s(&data_path("grip-force")),
            "--subjects",
            subjects,
            "--pipeline",
            "best",
            "--channels",
            "1..8",
            "--cv",
            "none",
            "--out",
            s(out),
        ]);
    };
    let model = d.join("fe.json");
    train("v1,v2,v4", &model);
    // Held-out volunteer v3: the first 30 s of its first recording (rest and squeezes)
    // calibrate, its second recording is the replay.
    let cal = d.join("v3.json");
    let calibrated_model = d.join("fe-v3.json");
    let out = ok(&[
        "calibrate",
        "--model",
        s(&model),
        "--calibration-s",
        "30",
        "--out",
        s(&cal),
        "--model-out",
        s(&calibrated_model),
        s(&grip("v3")),
    ]);
    assert!(
        out.contains("rest levels (5th percentile, first 30 s"),
        "{out}"
    );
    let c: Value = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    let m: Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(c["rest"]["model_checksum"], m["checksum"]);
    assert_eq!(c["rest"]["levels"].as_array().unwrap().len(), 8);

    let later = grip("v3_2");
    let plain = run("--fe-model", &model, None, &later);
    let calibrated = run("--fe-model", &model, Some(&cal), &later);
    assert_eq!(plain.len(), calibrated.len());
    let est =
        |rs: &[Value]| -> Vec<Option<f64>> { rs.iter().map(|r| r["force_est"].as_f64()).collect() };
    let (ep, ec) = (est(&plain), est(&calibrated));
    let changed = ep
        .iter()
        .zip(&ec)
        .filter(|(a, b)| matches!((a, b), (Some(a), Some(b)) if (a - b).abs() > 1e-6))
        .count();
    assert!(changed > ec.len() / 2, "{changed} of {} changed", ec.len());

    // The offline prediction of the calibrated model (`wristemg predict`), with the
    // recording's measured force normalised as the training targets are.
    let csv = d.join("pred.csv");
    ok(&["predict", s(&calibrated_model), s(&later), "--out", s(&csv)]);
    let mut rdr = csv::Reader::from_path(&csv).unwrap();
    let h = rdr.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (si, fi, mi) = (col("sample"), col("force"), col("force_measured"));
    let mut rows = Vec::new();
    for r in rdr.records() {
        let r = r.unwrap();
        rows.push((
            r[si].parse::<usize>().unwrap(),
            r[fi].parse::<f64>().unwrap(),
            r[mi].parse::<f64>().unwrap(),
        ));
    }
    assert!(rows.len() > 10_000, "{} rows", rows.len());
    let rmse = |pairs: &mut dyn Iterator<Item = (f64, f64)>| {
        let (mut s2, mut n) = (0.0, 0usize);
        for (a, b) in pairs {
            s2 += (a - b) * (a - b);
            n += 1;
        }
        (s2 / n as f64).sqrt()
    };
    let offline = rmse(&mut rows.iter().map(|r| (r.1, r.2)));
    let with_cal = rmse(&mut rows.iter().map(|r| (ec[r.0].unwrap(), r.2)));
    let without = rmse(&mut rows.iter().map(|r| (ep[r.0].unwrap(), r.2)));
    println!(
        "v3 second recording, {} samples: RMSE (units of the p95 force) {without:.4} without \
         the calibration, {with_cal:.4} with it, offline {offline:.4}",
        rows.len()
    );
    assert!(with_cal <= offline + 1e-12, "{with_cal} > {offline}");
    // The run reports max(0, estimate) (a force is not negative), the offline rows the
    // estimate itself.
    for &(i, f, _) in &rows {
        let g = ec[i].unwrap();
        assert!(
            (f.max(0.0) - g).abs() <= 1e-9 * f.abs().max(1.0),
            "sample {i}: {f} vs {g}"
        );
    }

    // Refusals: a calibration of another model (trained on other volunteers), and
    // corrupted or missing rest levels.
    let other = d.join("fe-other.json");
    train("v1,v2", &other);
    refused("--fe-model", &other, &cal, &later, "rest.model_checksum");
    let bad = edited(&cal, d, "bad-level.json", |v| {
        v["rest"]["levels"][3] = "low".into()
    });
    refused("--fe-model", &model, &bad, &later, "rest.levels[3]");
    let bad = edited(&cal, d, "no-rest.json", |v| {
        v.as_object_mut().unwrap().remove("rest");
    });
    refused("--fe-model", &model, &bad, &later, "field 'rest'");
    let bad = edited(&cal, d, "short-rest.json", |v| {
        v["rest"]["levels"] = serde_json::json!([1.0, 1.0, 1.0])
    });
    refused("--fe-model", &model, &bad, &later, "rest.levels");
}
