//! The `wristemg` binary end to end: the acceptance checks of the issue (inspect on the three
//! real data sets, simulate twice into identical files, help texts), bad input (non-zero exit,
//! the file named, no panic), and a train + predict round trip.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use wristemg_core::testing::data_path;

fn wristemg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wristemg"))
        .args(args)
        .output()
        .expect("running wristemg")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs and asserts success; returns stdout.
fn ok(args: &[&str]) -> String {
    let o = wristemg(args);
    assert!(
        o.status.success(),
        "wristemg {args:?} failed ({}):\n{}",
        o.status,
        stderr(&o)
    );
    stdout(&o)
}

/// Runs and asserts a clean failure: exit code 1, an error message, no panic. Returns stderr.
fn fails(args: &[&str]) -> String {
    let o = wristemg(args);
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "wristemg {args:?} should fail with 1:\n{err}"
    );
    assert!(
        !err.contains("panicked"),
        "wristemg {args:?} panicked:\n{err}"
    );
    assert!(err.contains("error"), "no error message:\n{err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn inspect_json(path: &Path) -> Value {
    let out = ok(&["inspect", s(path), "--json"]);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("inspect --json output: {e}\n{out}"))
}

fn recordings(v: &Value) -> &Vec<Value> {
    v["recordings"].as_array().expect("recordings array")
}

fn tasks_by_subject(v: &Value) -> BTreeMap<String, BTreeSet<String>> {
    let mut m: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for r in recordings(v) {
        m.entry(r["subject"].as_str().unwrap().into())
            .or_default()
            .insert(r["task"].as_str().unwrap().into());
    }
    m
}

#[test]
fn inspect_pilot_json() {
    let v = inspect_json(&data_path("wrist-effort-pilot"));
    assert_eq!(v["format"], "pilot-csv");
    let subjects: Vec<&str> = v["subjects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect();
    assert_eq!(subjects, ["P0", "P1", "P2", "P3", "P4", "P5"]);
    assert_eq!(v["n_recordings"], 36);
    let want: BTreeSet<String> = [
        "dynamic",
        "extension",
        "flexion",
        "mvcext",
        "mvcflex",
        "neutral",
    ]
    .map(String::from)
    .into();
    let by = tasks_by_subject(&v);
    assert_eq!(by.len(), 6);
    for (subject, tasks) in &by {
        assert_eq!(tasks, &want, "{subject}");
    }
    // The logger's sample-and-hold rows and its uneven rate (README: about 22 %, 90-100 Hz).
    let total = v["repeated_rows"].as_f64().unwrap();
    assert!((0.18..0.26).contains(&total), "repeated rows {total}");
    for r in recordings(&v) {
        let rep = r["repeated_rows"].as_f64().expect("repeated_rows");
        let rate = r["effective_rate_hz"].as_f64().expect("effective_rate_hz");
        assert!((0.15..0.30).contains(&rep), "{}: repeated {rep}", r["path"]);
        assert!((85.0..=100.0).contains(&rate), "{}: rate {rate}", r["path"]);
        assert_eq!(r["channels"], 8);
    }
}

#[test]
fn inspect_myo_dataset_json() {
    let v = inspect_json(&data_path("myo-armband-dataset"));
    assert_eq!(v["format"], "myo-dat");
    assert_eq!(v["subjects"].as_array().unwrap().len(), 22);
    assert_eq!(v["n_recordings"], 22 * 28);
    let mut per: BTreeMap<&str, usize> = BTreeMap::new();
    for r in recordings(&v) {
        *per.entry(r["subject"].as_str().unwrap()).or_default() += 1;
        assert_eq!(r["rate_hz"], 200.0);
    }
    assert!(per.values().all(|&n| n == 28), "{per:?}");
    let gestures = [
        "neutral",
        "radial_deviation",
        "wrist_flexion",
        "ulnar_deviation",
        "wrist_extension",
        "hand_close",
        "hand_open",
    ];
    for (subject, tasks) in tasks_by_subject(&v) {
        assert_eq!(tasks.len(), 7, "{subject}: {tasks:?}");
        assert!(gestures.iter().all(|g| tasks.contains(*g)), "{subject}");
    }
    let labels = v["label_counts"].as_object().unwrap();
    assert_eq!(labels.len(), 7, "{labels:?}");
    // 4 cycles of each gesture per subject.
    let cycles: BTreeSet<u64> = recordings(&v)
        .iter()
        .map(|r| r["cycle"].as_u64().unwrap())
        .collect();
    assert_eq!(cycles, [0, 1, 2, 3].into());
}

#[test]
fn inspect_grip_force_json() {
    let v = inspect_json(&data_path("grip-force"));
    assert_eq!(v["format"], "mat");
    assert_eq!(v["n_recordings"], 8);
    for r in recordings(&v) {
        assert_eq!(r["has_force"], true, "{}", r["path"]);
        assert_eq!(r["channels"], 8);
    }
}

#[test]
fn inspect_table_names_the_subjects() {
    let out = ok(&["inspect", s(&data_path("wrist-effort-pilot/P1"))]);
    assert!(out.contains("P1") && out.contains("mvcflex"), "{out}");
}

/// Every file under `dir` (relative path -> bytes).
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn simulate_twice_gives_identical_files_that_inspect_reads() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let da = a.path().join("sim-out");
    let db = b.path().join("sim-out");
    let out = ok(&["simulate", "--out", s(&da), "--seed", "7"]);
    assert!(out.contains("wrote"), "{out}");
    ok(&["simulate", "--out", s(&db), "--seed", "7"]);
    let fa = files(&da);
    let fb = files(&db);
    assert!(!fa.is_empty());
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "file names"
    );
    for (name, bytes) in &fa {
        assert!(
            bytes == &fb[name],
            "{} differs between runs",
            name.display()
        );
    }
    let v = inspect_json(&da);
    assert_eq!(v["format"], "wemg");
    assert_eq!(v["n_recordings"].as_u64().unwrap() as usize, fa.len());
    // Six subjects by default, each on both hands.
    assert_eq!(
        v["subjects"].as_array().unwrap().len(),
        6,
        "{}",
        v["subjects"]
    );
    assert_eq!(v["hands"].as_array().unwrap().len(), 2, "{}", v["hands"]);
    // A different seed gives different signals.
    let c = tempfile::tempdir().unwrap();
    ok(&["simulate", "--out", s(c.path()), "--seed", "8"]);
    let fc = files(c.path());
    assert_eq!(fc.len(), fa.len());
    assert!(fa.iter().any(|(k, v)| &fc[k] != v), "seed 8 == seed 7");
}

#[test]
fn help_for_every_subcommand() {
    let top = ok(&["--help"]);
    let subs = ["inspect", "simulate", "demo", "study", "train", "predict"];
    for sub in subs {
        assert!(top.contains(sub), "--help does not list {sub}:\n{top}");
        let h = ok(&[sub, "--help"]);
        assert!(h.contains("Usage"), "{sub} --help:\n{h}");
    }
    assert!(ok(&["--version"]).contains("wristemg"));
    // A usage error is exit code 2 (clap), not a panic.
    let o = wristemg(&["inspect"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!stderr(&o).contains("panicked"));
    let o = wristemg(&["no-such-command"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn inspect_empty_folder_fails_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let empty = d.path().join("empty-folder");
    std::fs::create_dir(&empty).unwrap();
    let err = fails(&["inspect", s(&empty)]);
    assert!(err.contains("empty-folder"), "{err}");
    let err = fails(&["inspect", s(&d.path().join("does-not-exist"))]);
    assert!(err.contains("does-not-exist"), "{err}");
}

#[test]
fn inspect_truncated_dat_fails_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let session = d.path().join("Male0").join("training0");
    std::fs::create_dir_all(&session).unwrap();
    let real = std::fs::read(data_path(
        "myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_0.dat",
    ))
    .unwrap();
    // Cut mid-frame: 100 frames of 16 bytes and 5 bytes of the next.
    let f = session.join("classe_0.dat");
    std::fs::write(&f, &real[..100 * 16 + 5]).unwrap();
    let err = fails(&["inspect", s(d.path())]);
    assert!(err.contains("classe_0.dat"), "{err}");
    let err = fails(&["inspect", s(&f), "--json"]);
    assert!(err.contains("classe_0.dat"), "{err}");
    // An empty .dat too.
    std::fs::write(&f, b"").unwrap();
    let err = fails(&["inspect", s(&f)]);
    assert!(
        err.contains("classe_0.dat") && err.contains("empty"),
        "{err}"
    );
}

/// The first `lines` lines of P1's neutral log.
fn pilot_head(lines: usize) -> Vec<String> {
    let dir = data_path("wrist-effort-pilot/P1");
    let f = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("neutral"))
        .expect("P1 neutral log");
    std::fs::read_to_string(f)
        .unwrap()
        .lines()
        .take(lines)
        .map(String::from)
        .collect()
}

#[test]
fn inspect_csv_with_a_non_numeric_field_fails_cleanly() {
    let mut lines = pilot_head(60);
    // Line 31 of the file (1 header + 30 rows): its third field (myo_emg1) becomes text.
    let mut fields: Vec<String> = lines[30].split(',').map(String::from).collect();
    fields[2] = "abc".into();
    lines[30] = fields.join(",");
    let d = tempfile::tempdir().unwrap();
    let f = d
        .path()
        .join("dm_log_2022-11-07_22%3A47%3A03_p9_neutral.dat.csv");
    std::fs::write(&f, lines.join("\n") + "\n").unwrap();
    let err = fails(&["inspect", s(&f)]);
    assert!(err.contains("p9_neutral.dat.csv"), "{err}");
    assert!(
        err.contains("31") || err.contains("abc"),
        "names the line or value: {err}"
    );
    // The intact head reads.
    let good = d.path().join("good");
    std::fs::create_dir(&good).unwrap();
    let lines = pilot_head(60);
    std::fs::write(
        good.join("dm_log_2022-11-07_22%3A47%3A03_p9_neutral.dat.csv"),
        lines.join("\n") + "\n",
    )
    .unwrap();
    let v = inspect_json(&good);
    assert_eq!(v["n_recordings"], 1);
}

#[test]
fn study_fe_on_the_pilot_is_a_clear_error() {
    let err = fails(&[
        "study",
        s(&data_path("wrist-effort-pilot/P1")),
        "--task",
        "fe",
    ]);
    assert!(err.contains("force"), "{err}");
    // An unknown choice is a usage error (exit 2) that lists the accepted values, for
    // --task and --format alike.
    for (flag, value) in [("--task", "xyz"), ("--format", "xlsx")] {
        let o = wristemg(&[
            "study",
            s(&data_path("wrist-effort-pilot/P1")),
            "--task",
            if flag == "--task" { value } else { "gr" },
            "--format",
            if flag == "--format" {
                value
            } else {
                "pilot-csv"
            },
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {err}");
        assert!(
            err.contains(value) && err.contains("possible values"),
            "{err}"
        );
    }
}

#[test]
fn study_gr_on_one_pilot_subject() {
    let d = tempfile::tempdir().unwrap();
    let json = d.path().join("study.json");
    let out = ok(&[
        "study",
        s(&data_path("wrist-effort-pilot/P1")),
        "--task",
        "gr",
        "--cv",
        "blocked5",
        "--channels",
        "3",
        "--fixed",
        "",
        "--json",
        s(&json),
    ]);
    assert!(out.contains("blocked5"), "{out}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["cv"], "blocked5");
    assert_eq!(v["leakage_free"], true);
    let a = v["mean_by_k"]["3"].as_f64().unwrap();
    // P1 blocked5 k=3 measured 93.4 % (pipeline study tests pin it).
    assert!((0.92..0.95).contains(&a), "accuracy {a}");
}

/// `--low-memory` reads the 8-channel folds' rows from the feature cache in blocks (their
/// matrices are over 1 MiB on P1): the same tables and JSON, to the byte.
#[test]
fn study_with_low_memory_prints_the_same_study() {
    let d = tempfile::tempdir().unwrap();
    let p1 = data_path("wrist-effort-pilot/P1");
    let run = |extra: &[&str], name: &str| {
        let json = d.path().join(name);
        let mut args = vec![
            "study",
            s(&p1),
            "--task",
            "gr",
            "--cv",
            "shuffled5,blocked5",
            "--channels",
            "1,8",
            "--json",
            s(&json),
        ];
        args.extend_from_slice(extra);
        let out = ok(&args);
        (out, std::fs::read(&json).unwrap())
    };
    let (out, json) = run(&[], "copy.json");
    let (out_low, json_low) = run(&["--low-memory"], "blocks.json");
    assert!(out.contains("blocked5"), "{out}");
    assert_eq!(out_low, out);
    assert_eq!(json_low, json);
}

/// The error of a `blocked5` GR study of pilot P1 (8 channels) with these `--channels` and
/// `--fixed` values.
fn p1_study_error(channels: &str, fixed: &str) -> String {
    let p1 = data_path("wrist-effort-pilot/P1");
    fails(&[
        "study",
        s(&p1),
        "--task",
        "gr",
        "--cv",
        "blocked5",
        "--channels",
        channels,
        "--fixed",
        fixed,
        "-q",
    ])
}

#[test]
fn study_refuses_a_fixed_set_past_the_recordings_channels() {
    // The pilot's Myo has 8 channels: {2,5,9} used to vanish from the table without a word.
    for sets in ["2,5,9", "2,5,8;9"] {
        let err = p1_study_error("1", sets);
        assert!(
            err.contains("fixed") && err.contains("channels 1 to 8"),
            "{sets}: {err}"
        );
        let bad = if sets == "2,5,9" { "{2,5,9}" } else { "{9}" };
        assert!(err.contains(bad), "{sets}: {err}");
    }
}

#[test]
fn study_refuses_a_channel_count_past_the_recordings_channels() {
    // 8 channels: a count of 9 used to be left out of the table without a word.
    for counts in ["9", "1..9", "3,9"] {
        let err = p1_study_error(counts, "");
        assert!(
            err.contains(&format!("--channels {counts}"))
                && err.contains("a count of 9 channels")
                && err.contains("the recordings have 8"),
            "{counts}: {err}"
        );
    }
}

#[test]
fn study_plot_draws_the_study_it_reports() {
    // Two pilot subjects, top 1..3 channels: the figure's mean line must follow the JSON's
    // mean accuracies (higher accuracy = higher on the page, equal steps = equal heights).
    let d = tempfile::tempdir().unwrap();
    let (json, svg) = (d.path().join("study.json"), d.path().join("fig4.svg"));
    let data = data_path("wrist-effort-pilot");
    let out = ok(&[
        "study",
        s(&data),
        "--subjects",
        "P1,P2",
        "--task",
        "gr",
        "--cv",
        "blocked5",
        "--channels",
        "1..3",
        "--json",
        s(&json),
        "--plot",
        s(&svg),
    ]);
    assert!(
        out.contains("1 panels: blocked5 (leakage-free), accuracy (%)"),
        "{out}"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let acc: Vec<f64> = ["1", "2", "3"]
        .iter()
        .map(|k| v["mean_by_k"][k].as_f64().unwrap())
        .collect();
    let text = std::fs::read_to_string(&svg).unwrap();
    for label in ["P1", "P2", "mean", "channels {2,5,8}, mean", "channels"] {
        assert!(text.contains(label), "{label} missing from the figure");
    }
    // The mean line: the one 3-px polyline with three points.
    let mean: Vec<Vec<(f64, f64)>> = text
        .split("<polyline")
        .filter(|e| e.contains("stroke-width=\"3\""))
        .map(|e| {
            e.split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .filter(|p: &Vec<(f64, f64)>| p.len() == 3)
        .collect();
    assert_eq!(mean.len(), 1, "{mean:?}");
    let y: Vec<f64> = mean[0].iter().map(|p| p.1).collect();
    // Pixel y is affine in accuracy with a negative slope: check it with the three points.
    let slope = (y[2] - y[0]) / (acc[2] - acc[0]);
    assert!(slope < 0.0, "y {y:?} for accuracies {acc:?}");
    let predicted = y[0] + slope * (acc[1] - acc[0]);
    assert!(
        (predicted - y[1]).abs() <= 1.5,
        "y {y:?} for accuracies {acc:?}"
    );
}

#[test]
fn train_then_predict_on_p1() {
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("p1-model.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    let out = ok(&[
        "train",
        s(&p1),
        "--task",
        "gr",
        "--out",
        s(&model),
        "--cv",
        "none",
    ]);
    assert!(out.contains("wrote"), "{out}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(m["format"], "wristemg-model");
    assert_eq!(m["version"], 5);
    assert_eq!(m["fitted"]["channels"].as_array().unwrap().len(), 3);

    let rec = std::fs::read_dir(&p1)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("dynamic"))
        .unwrap();
    let csv = d.path().join("pred.csv");
    let o = wristemg(&["predict", s(&model), s(&rec), "--out", s(&csv)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("agreement"), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("sample,t_s,gesture,share,force,force_raw,force_measured,label")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() > 2000, "{} rows", rows.len());
    // The first output is at the first full window (N = 20).
    assert_eq!(rows[0][0], "19");
    let gestures: BTreeSet<&str> = rows.iter().map(|r| r[2]).collect();
    assert!(
        gestures.is_subset(&["neutral", "wrist_flexion", "wrist_extension"].into()),
        "{gestures:?}"
    );
    // Same model, same recording, stdout: the same CSV.
    let again = ok(&["predict", s(&model), s(&rec)]);
    assert_eq!(again, text);

    // The figure: the same model twice (`--also`), each panel titled with the agreement
    // that `--out` reports for the CSV.
    let svg = d.path().join("fig5.svg");
    let o = wristemg(&[
        "predict",
        s(&model),
        s(&rec),
        "--out",
        s(&csv),
        "--plot",
        s(&svg),
        "--also",
        s(&model),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let agree = err
        .split("agreement with the recording's labels: ")
        .nth(1)
        .and_then(|t| t.split('%').next())
        .unwrap_or_else(|| panic!("{err}"));
    let panel = format!("p1-model (3 channels): {agree}% agreement with the labels");
    assert_eq!(err.matches(&panel).count(), 2, "{err}");
    let figure = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(figure.matches(&panel).count(), 2);
    // A missing --also model fails cleanly, naming the file.
    let fe_err = fails(&[
        "predict",
        s(&model),
        s(&rec),
        "--plot",
        s(&svg),
        "--also",
        s(&d.path().join("none.json")),
    ]);
    assert!(fe_err.contains("none.json"), "{fe_err}");

    // A model file of another version fails cleanly, naming the file.
    let broken = d.path().join("broken.json");
    std::fs::write(&broken, "{\"format\": \"wristemg-model\", \"version\": 9}").unwrap();
    let err = fails(&["predict", s(&broken), s(&rec)]);
    assert!(
        err.contains("broken.json") && err.contains("version 9"),
        "{err}"
    );
}

/// `predict --labels onset` reads the recording through the same library path as `study`
/// and `train`: the `label` column holds the onset-detection labels (before, the flag was
/// ignored and the protocol's equal fifths came out), the predictions themselves do not
/// depend on the labels.
#[test]
fn predict_labels_onset_relabels_the_recording() {
    use wristemg_pipeline::{ChainConfig, LabelChoice, ReadSpec};
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("m.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    ok(&[
        "train",
        s(&p1),
        "--task",
        "gr",
        "--train-tasks",
        "neutral,flexion,extension",
        "--cv",
        "none",
        "--out",
        s(&model),
    ]);
    let rec = std::fs::read_dir(&p1)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("dynamic"))
        .unwrap();
    let rows = |labels: &str| -> Vec<Vec<String>> {
        let text = ok(&["predict", s(&model), s(&rec), "--labels", labels]);
        text.lines()
            .skip(1)
            .map(|l| l.split(',').map(String::from).collect())
            .collect()
    };
    let protocol = rows("protocol");
    let onset = rows("onset");
    assert_eq!(protocol.len(), onset.len());
    // Same predictions (sample, time, gesture, share) either way.
    for (a, b) in protocol.iter().zip(&onset) {
        assert_eq!(a[..4], b[..4]);
    }
    // The label column is the library's onset labelling of the recording...
    let pre = ChainConfig::reference().preprocess;
    let relabelled = ReadSpec {
        labels: LabelChoice::Onset,
        ..ReadSpec::default()
    }
    .read_recording(&rec, &pre)
    .unwrap();
    assert_eq!(
        relabelled.labels.source,
        wristemg_core::LabelSource::Onset,
        "P1's dynamic file fits the protocol's two segments"
    );
    for r in &onset {
        let i: usize = r[0].parse().unwrap();
        let want = relabelled.gesture_at(i).map_or("", |g| g.name());
        assert_eq!(r[7], want, "sample {i}");
    }
    // ... which differs from the protocol timing on some samples.
    let differ = protocol
        .iter()
        .zip(&onset)
        .filter(|(a, b)| a[7] != b[7])
        .count();
    assert!(
        differ > 0,
        "onset labels equal the protocol labels everywhere"
    );
}

/// Without the `lsl` feature, every LSL flag fails at once with the rebuild command.
#[cfg(not(feature = "lsl"))]
#[test]
fn lsl_flags_without_the_feature_name_the_rebuild_command() {
    let rebuild = "cargo build --release --features lsl";
    for args in [
        &["run", "--gr-model", "none.json", "--source", "lsl:MyoEMG"][..],
        &["run", "--gr-model", "none.json", "--source", "lsl:type=EMG"][..],
        &[
            "run",
            "--gr-model",
            "none.json",
            "--source",
            "sim",
            "--lsl-out",
        ][..],
        &[
            "record",
            "--protocol",
            "pilot",
            "--subject",
            "S1",
            "--hand",
            "right",
            "--out",
            "/nonexistent/x",
            "--simulate",
            "--lsl",
            "r",
        ][..],
    ] {
        let err = fails(args);
        assert!(err.contains(rebuild), "{args:?}: {err}");
        assert!(err.contains("Lab Streaming Layer"), "{args:?}: {err}");
    }
    // A malformed spec is refused by the argument parser (exit code 2), feature or not.
    let o = wristemg(&["run", "--gr-model", "m.json", "--source", "lsl:it's"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("lsl:type=TYPE"), "{}", stderr(&o));
}
