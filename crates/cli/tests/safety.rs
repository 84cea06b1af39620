//! Bad input to `train`, `study` and `predict`: out-of-range command-line values, a tampered
//! model file and an address-space limit end in a clear error (exit 1, the value, file or
//! allocation named), never an abort or a panic.

use std::path::Path;
use std::process::{Command, Output};
use wristemg_core::testing::data_path;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_wristemg")
}

fn wristemg(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("running wristemg")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// Asserts a clean failure (exit 1, no panic, no abort); returns stderr.
fn fails(o: &Output, what: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{what} should exit 1 ({}):\n{err}",
        o.status
    );
    assert!(!err.contains("panicked"), "{what} panicked:\n{err}");
    assert!(
        !err.contains("memory allocation of"),
        "{what} aborted:\n{err}"
    );
    err
}

#[test]
fn out_of_range_chain_settings_are_clear_errors() {
    let p1 = data_path("wrist-effort-pilot/P1");
    let cases: &[(&[&str], &str)] = &[
        (
            &["--mrmr-bins", "1000000000"],
            "--mrmr-bins 1000000000: expected 2 to 1024",
        ),
        (
            &["--window", "100000000000"],
            "--window 100000000000: expected 2 to 10000",
        ),
        (&["--window", "3"], "--window"),
        (&["--knn-k", "0"], "--knn-k 0: expected 1 to 100000"),
        (&["--min-leaf", "0"], "--min-leaf 0"),
        (&["--cutoff-hz", "0"], "--cutoff-hz 0"),
        (&["--cutoff-hz", "80"], "--cutoff-hz 80"),
        (&["--pca-variance", "1.5"], "--pca-variance 1.5"),
        (&["--mdape-threshold", "NaN"], "--mdape-threshold NaN"),
    ];
    for (extra, want) in cases {
        for cmd in ["study", "train"] {
            let mut args = vec![cmd, s(&p1), "--task", "gr"];
            if cmd == "train" {
                args.extend(["--out", "/nonexistent/never-written.json"]);
            }
            args.extend_from_slice(extra);
            let err = fails(&wristemg(&args), &format!("{cmd} {extra:?}"));
            assert!(
                err.contains(want),
                "{cmd} {extra:?}: expected '{want}' in:\n{err}"
            );
        }
    }
    // A channel-count range that would allocate a billion entries.
    let err = fails(
        &wristemg(&[
            "study",
            s(&p1),
            "--task",
            "gr",
            "--channels",
            "1..1000000000",
        ]),
        "study --channels",
    );
    assert!(err.contains("counts are 1 to 256"), "{err}");
}

#[test]
fn predict_with_a_tampered_model_names_the_file_and_field() {
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("fe.json");
    let grip = data_path("grip-force/recording_force_v5.mat");
    let o = wristemg(&[
        "train",
        s(&grip),
        "--task",
        "fe",
        "--out",
        s(&model),
        "--cv",
        "none",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    // A cyclic tree used to freeze `predict` (and the engine) for ever.
    v["fitted"]["head"]["fe"]["tree"]["nodes"][0]["right"] = 0.into();
    let bad = d.path().join("cyclic.json");
    std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
    let err = fails(&wristemg(&["predict", s(&bad), s(&grip)]), "predict");
    assert!(
        err.contains("cyclic.json")
            && err.contains("fitted.head.fe.tree")
            && err.contains("nodes[0].right")
            && err.contains("loop"),
        "{err}"
    );
    // One changed digit somewhere: the checksum.
    let mut text = std::fs::read(&model).unwrap();
    let pos = text
        .windows(15)
        .position(|w| w == b"\"input_rate_hz\"")
        .unwrap()
        + 16;
    text[pos] = if text[pos] == b'1' { b'2' } else { b'1' };
    let edited = d.path().join("edited.json");
    std::fs::write(&edited, &text).unwrap();
    let err = fails(&wristemg(&["predict", s(&edited), s(&grip)]), "predict");
    assert!(
        err.contains("edited.json") && err.contains("field checksum"),
        "{err}"
    );
}

#[test]
fn a_study_under_an_address_space_limit_says_it_ran_out_of_memory() {
    // 160 MB of address space: the Myo data set's study needs more (its feature matrix alone
    // is about 93 MB; the study peaks near 180 MB resident). It used to abort with SIGABRT
    // ("memory allocation of ... failed"); now the large allocations are fallible. (At 256
    // MB, this test's limit until the study's peak memory came down, the study now runs.)
    let myo = data_path("myo-armband-dataset");
    let script = format!(
        "ulimit -v 163840 && exec '{}' study '{}' --task gr --cv shuffled5",
        bin(),
        s(&myo)
    );
    let o = Command::new("sh")
        .args(["-c", &script])
        .output()
        .expect("running sh");
    let err = fails(&o, "study under ulimit -v");
    assert!(
        err.contains("out of memory") && err.contains("could not allocate"),
        "{err}"
    );
}

#[test]
fn a_study_under_any_address_space_limit_ends_in_its_table_or_an_out_of_memory_error() {
    // Limits from where the worker threads cannot start to where the whole study fits, 2 MB
    // apart: each one stops the study at a different point (the threads' stacks, the
    // recordings, the feature matrix, the cache, a fold's matrices, a small buffer once the
    // large ones fit). Every run must end with the table (exit 0) or with an out-of-memory
    // message (exit 1), never a signal (an allocation failure used to abort with SIGABRT once
    // the large ones were fallible) nor a panic (rayon's, when its threads could not start).
    use std::os::unix::process::ExitStatusExt;
    let p1 = data_path("wrist-effort-pilot/P1");
    let (mut ran, mut refused) = (0, 0);
    for mb in (14..=44).step_by(2) {
        let script = format!(
            "ulimit -v {} && exec '{}' study '{}' --task gr --cv shuffled5 --channels 1,3 \
             --fixed '' --quiet",
            mb * 1024,
            bin(),
            s(&p1)
        );
        let o = Command::new("sh")
            .args(["-c", &script])
            .output()
            .expect("running sh");
        let err = String::from_utf8_lossy(&o.stderr);
        match o.status.code() {
            Some(0) => {
                ran += 1;
                assert!(
                    String::from_utf8_lossy(&o.stdout).contains("shuffled5 accuracy %"),
                    "{mb} MB: no table"
                );
            }
            Some(1) => {
                refused += 1;
                assert!(
                    err.contains("out of memory") && err.lines().count() == 1,
                    "{mb} MB: {err}"
                );
            }
            // The dynamic loader's own failure to map the C library, before the program
            // runs (at the lowest limits on some machines): nothing of the program's to check.
            Some(127) if err.contains("error while loading shared libraries") => {}
            code => panic!(
                "{mb} MB: exit code {code:?}, signal {:?}: {err}",
                o.status.signal()
            ),
        }
    }
    assert!(ran >= 1 && refused >= 1, "ran {ran}, refused {refused}");
}

#[test]
fn a_tampered_lda_model_is_refused_by_predict_and_run_before_any_record() {
    // The `best` pipeline's head is a shrinkage LDA: its weights, bias and class list are
    // read from the model file and must agree with each other and with the PCA before the
    // engine starts.
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("best.json");
    let o = wristemg_testkit::data::p1_gr_train(Path::new(bin()), &model)
        .args(["--pipeline", "best", "--channels", "3"])
        .output()
        .expect("running wristemg train");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dynamic = wristemg_testkit::data::p1_recording("dynamic");
    let replay = format!("replay:{}", s(&dynamic));
    let run = |m: &Path| {
        Command::new(bin())
            .args(["run", "--gr-model", s(m), "--source", &replay])
            .args(["--speed", "max", "--enable"])
            .output()
            .expect("running wristemg run")
    };
    // The untouched model runs: one record per sample of the 2,560-sample recording.
    let good = run(&model);
    assert!(
        good.status.success(),
        "{}",
        String::from_utf8_lossy(&good.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&good.stdout).lines().count(), 2561);

    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert!(
        original["fitted"]["head"]["lda"]["lda"]["weights"].is_array(),
        "the best pipeline's model has no LDA head: {}",
        original["fitted"]["head"]
    );
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit, &str); 3] = [
        (
            "short-weights",
            |l| {
                l["weights"].as_array_mut().unwrap().pop();
            },
            "weights",
        ),
        ("wrong-dims", |l| l["dims"] = 1000.into(), "weights"),
        (
            "repeated-class",
            |l| {
                let first = l["classes"][0].clone();
                l["classes"][1] = first;
            },
            "classes",
        ),
    ];
    for (name, edit, field) in cases {
        let mut v = original.clone();
        edit(&mut v["fitted"]["head"]["lda"]["lda"]);
        let bad = d.path().join(format!("{name}.json"));
        std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
        let want = format!("fitted.head.lda.lda.{field}");
        let err = fails(&wristemg(&["predict", s(&bad), s(&dynamic)]), name);
        assert!(
            err.contains(&format!("{name}.json")) && err.contains(&want),
            "{err}"
        );
        let o = run(&bad);
        let err = fails(&o, name);
        assert!(
            err.contains(&format!("{name}.json")) && err.contains(&want),
            "{err}"
        );
        assert!(
            o.stdout.is_empty(),
            "{name}: run wrote records with a refused model"
        );
    }
}

#[test]
fn a_gr_model_with_a_tampered_training_row_is_refused_by_predict_and_run_naming_the_row() {
    // Version 5 stores a KNN's training set as one base64 string per row: a row that is not
    // base64, or that holds another number of values, is refused at that row.
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("gr.json");
    let o = wristemg_testkit::data::p1_gr_train(Path::new(bin()), &model)
        .args(["--channels", "3"])
        .output()
        .expect("running wristemg train");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dynamic = wristemg_testkit::data::p1_recording("dynamic");
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(original["version"], 5);
    let row = original["fitted"]["head"]["gr"]["knn"]["train"]["data"][7]
        .as_str()
        .expect("a base64 row")
        .to_string();
    let cases: [(&str, String, &str); 2] = [
        (
            "bad-char",
            format!("!{}", &row[1..]),
            "character 0 ('!') is not base64",
        ),
        ("short-row", row[..row.len() - 12].to_string(), "base64 row"),
    ];
    for (name, text, want) in cases {
        let mut v = original.clone();
        v["fitted"]["head"]["gr"]["knn"]["train"]["data"][7] = text.into();
        let bad = d.path().join(format!("{name}.json"));
        std::fs::write(&bad, serde_json::to_string(&v).unwrap()).unwrap();
        let err = fails(&wristemg(&["predict", s(&bad), s(&dynamic)]), name);
        assert!(
            err.contains(&format!("{name}.json"))
                && err.contains("fitted.head.gr.knn.train.data[7]")
                && err.contains(want),
            "{err}"
        );
        let replay = format!("replay:{}", s(&dynamic));
        let o = Command::new(bin())
            .args(["run", "--gr-model", s(&bad), "--source", &replay])
            .args(["--speed", "max", "--enable"])
            .output()
            .expect("running wristemg run");
        let err = fails(&o, name);
        assert!(
            err.contains("fitted.head.gr.knn.train.data[7]") && o.stdout.is_empty(),
            "{err}"
        );
    }
}
