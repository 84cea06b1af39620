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
    // 256 MB of address space: the Myo data set's study needs more. It used to abort with
    // SIGABRT ("memory allocation of ... failed"); now the large allocations are fallible.
    let myo = data_path("myo-armband-dataset");
    let script = format!(
        "ulimit -v 262144 && exec '{}' study '{}' --task gr --cv shuffled5",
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
