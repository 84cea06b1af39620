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
    refused_with(&[(model_flag, model)], &[cal], cal, rec, field);
}

/// [`refused`] with several models and calibration files; the message names `named`.
fn refused_with(models: &[(&str, &Path)], cals: &[&Path], named: &Path, rec: &Path, field: &str) {
    let src = format!("replay:{}", s(rec));
    let mut args = vec!["run"];
    for (flag, m) in models {
        args.extend([*flag, s(m)]);
    }
    for c in cals {
        args.extend(["--calibration", s(c)]);
    }
    args.extend(["--source", &src, "--speed", "max", "--enable"]);
    let e = fails(&args);
    assert!(e.contains(s(named)), "names the file: {e}");
    assert!(e.contains(field), "names {field}: {e}");
    let o = wristemg(&args);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        !String::from_utf8_lossy(&o.stdout).contains("torque_nm"),
        "no record written"
    );
}

/// The sample records and the log of `wristemg run --gr-model gr --fe-model fe` with the
/// calibration files `cals` in that order, replaying `rec` as fast as possible.
fn run_both(gr: &Path, fe: &Path, cals: &[&Path], rec: &Path) -> (Vec<Value>, String) {
    let mut args = vec!["run", "--gr-model", s(gr), "--fe-model", s(fe)];
    for c in cals {
        args.extend(["--calibration", s(c)]);
    }
    let src = format!("replay:{}", s(rec));
    args.extend(["--source", &src, "--speed", "max", "-q"]);
    let o = wristemg(&args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    let records = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| r["event"] == "sample")
        .collect();
    (records, stderr(&o))
}

/// Writes the JSON of `src` edited by `edit` to `dir/name`.
fn edited(src: &Path, dir: &Path, name: &str, edit: impl Fn(&mut Value)) -> PathBuf {
    let mut v: Value = serde_json::from_slice(&std::fs::read(src).unwrap()).unwrap();
    edit(&mut v);
    let p = dir.join(name);
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

/// `best` GR (LDA) on Myo Female1 and Male2, made for a calibration (`--calibration-s 2`,
/// rotate, norm, adapt 0.5), every 8th instance, 8 channels, into `out`.
fn train_gr_best(out: &Path) {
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
        s(out),
    ]);
}

/// `best` FE (rest_mvc_ridge) on these grip-force volunteers, 8 channels, into `out`.
fn train_fe_best(subjects: &str, out: &Path) {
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
}

#[test]
fn gr_train_with_calibration_then_calibrate_a_held_out_subject_then_run_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = d.join("gr.json");
    train_gr_best(&model);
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
    let model = d.join("fe.json");
    train_fe_best("v1,v2,v4", &model);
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
    train_fe_best("v1,v2", &other);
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

/// One run, two calibrated models: a GR model trained with `--calibration-s` on the Myo data
/// set and a force model (`best`, rest levels) on the grip-force data set, both Myo
/// armbands (8 channels, raw Myo counts, 200 Hz), so one replay feeds both. Each file goes to
/// the model whose checksum it names, whatever the order: the gestures equal those of the
/// run calibrated with the GR file alone, the force estimates those of the run with the
/// force file alone. Then the refusals of several files.
#[test]
fn a_gr_and_an_fe_model_each_with_its_own_calibration_in_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (gr, fe) = (d.join("gr.json"), d.join("fe.json"));
    train_gr_best(&gr);
    train_fe_best("v1,v2,v4", &fe);
    let (gr_cal, fe_cal) = (d.join("male0.json"), d.join("v3.json"));
    let mut args = vec!["calibrate", "--model", s(&gr), "--out", s(&gr_cal)];
    let cal_recs: Vec<PathBuf> = (0..6).map(|i| myo("Male0", i)).collect();
    args.extend(cal_recs.iter().map(|p| s(p)));
    ok(&args);
    ok(&[
        "calibrate",
        "--model",
        s(&fe),
        "--calibration-s",
        "30",
        "--out",
        s(&fe_cal),
        s(&grip("v3")),
    ]);

    let rec = myo("Male0", 11);
    let (none, _) = run_both(&gr, &fe, &[], &rec);
    let (gr_only, log_g) = run_both(&gr, &fe, &[&gr_cal], &rec);
    let (fe_only, log_f) = run_both(&gr, &fe, &[&fe_cal], &rec);
    let (both, log) = run_both(&gr, &fe, &[&gr_cal, &fe_cal], &rec);
    let (swapped, _) = run_both(&gr, &fe, &[&fe_cal, &gr_cal], &rec);
    // The single-model runs with their own file.
    let gr_alone = run("--gr-model", &gr, Some(&gr_cal), &rec);
    let fe_alone = run("--fe-model", &fe, Some(&fe_cal), &rec);

    let applied = |log: &str, cal: &Path, task: &str| {
        log.lines().any(|l| {
            l.contains(&format!("calibration {}", s(cal)))
                && l.contains(&format!("applied to the {task} model"))
        })
    };
    assert!(
        applied(&log, &gr_cal, "gr") && applied(&log, &fe_cal, "fe"),
        "{log}"
    );
    assert!(
        !applied(&log, &gr_cal, "fe") && !applied(&log, &fe_cal, "gr"),
        "{log}"
    );
    assert!(applied(&log_g, &gr_cal, "gr"), "{log_g}");
    assert!(
        log_g.contains("no calibration file is for the fe model"),
        "{log_g}"
    );
    assert!(applied(&log_f, &fe_cal, "fe"), "{log_f}");
    assert!(
        log_f.contains("no calibration file is for the gr model"),
        "{log_f}"
    );

    let n = none.len();
    assert!(n > 500, "{n} records");
    for rs in [&gr_only, &fe_only, &both, &swapped, &gr_alone, &fe_alone] {
        assert_eq!(rs.len(), n);
    }
    let field = |rs: &[Value], k: &str| -> Vec<Value> { rs.iter().map(|r| r[k].clone()).collect() };
    let differs = |a: &[Value], b: &[Value], k: &str| {
        field(a, k)
            .iter()
            .zip(field(b, k))
            .filter(|(x, y)| match (x.as_f64(), y.as_f64()) {
                (Some(x), Some(y)) => (x - y).abs() > 1e-9,
                _ => **x != *y,
            })
            .count()
    };
    // Each file changes its own model's output ...
    let vote_changed = differs(&none, &gr_only, "vote_share");
    let force_changed = differs(&none, &fe_only, "force_est");
    assert!(vote_changed > 0, "the GR calibration changed no vote share");
    assert!(
        force_changed > n / 2,
        "{force_changed} of {n} force estimates changed"
    );
    // ... and only its own.
    assert_eq!(field(&fe_only, "gesture"), field(&none, "gesture"));
    assert_eq!(field(&fe_only, "vote_share"), field(&none, "vote_share"));
    assert_eq!(field(&gr_only, "force_est"), field(&none, "force_est"));
    // With both files: the GR output of the GR-calibrated runs, the force of the
    // FE-calibrated ones, in either order.
    for rs in [&both, &swapped] {
        for k in ["gesture", "vote_share"] {
            assert_eq!(field(rs, k), field(&gr_only, k), "{k}");
            assert_eq!(field(rs, k), field(&gr_alone, k), "{k}");
        }
        assert_eq!(field(rs, "force_est"), field(&fe_only, "force_est"));
        assert_eq!(field(rs, "force_est"), field(&fe_alone, "force_est"));
    }
    println!(
        "Male0 classe_11, {n} samples, GR (Myo, Female1+Male2) + FE (grip-force v1,v2,v4): \
         the GR file changed {vote_changed} vote shares, the force file {force_changed} force \
         estimates; both files: each model's output equals its single-file run"
    );

    // Refusals, each naming the file, exit 1, no record.
    let (g, f) = (("--gr-model", gr.as_path()), ("--fe-model", fe.as_path()));
    let other = edited(&gr_cal, d, "other-model.json", |v| {
        v["adaptation"]["model_checksum"] = "ab".repeat(32).into()
    });
    refused_with(
        &[g, f],
        &[&other, &fe_cal],
        &other,
        &rec,
        "fits no given model",
    );
    refused_with(&[f], &[&gr_cal], &gr_cal, &rec, "fits no given model");
    let again = edited(&fe_cal, d, "v3-again.json", |v| v["subject"] = "v3b".into());
    refused_with(
        &[g, f],
        &[&fe_cal, &again],
        &again,
        &rec,
        "both for the fe model",
    );
    let plain = edited(&gr_cal, d, "plain.json", |v| {
        v.as_object_mut().unwrap().remove("adaptation");
    });
    refused_with(&[g], &[&plain, &gr_cal], &plain, &rec, "ambiguous");
    // A file of constants only beside the force model's goes to the model left, the GR one
    // (its constants are the GR model's own, all 1: the raw-signal pipeline), whichever
    // flag comes first.
    let (mixed, log_m) = run_both(&gr, &fe, &[&plain, &fe_cal], &rec);
    assert!(
        applied(&log_m, &plain, "gr") && applied(&log_m, &fe_cal, "fe"),
        "{log_m}"
    );
    assert!(!applied(&log_m, &plain, "fe"), "{log_m}");
    assert_eq!(field(&mixed, "force_est"), field(&fe_only, "force_est"));
    assert_eq!(field(&mixed, "vote_share"), field(&none, "vote_share"));
    refused_with(
        &[g, f],
        &[&gr_cal, &fe_cal, &plain],
        &plain,
        &rec,
        "at most one per model",
    );
}
