//! The words of the text outputs (issue 13, "Words"): "channels" instead of `k=` in the
//! study table, footnotes only when they apply, `train` and `predict` summaries in percent
//! and units, `inspect`'s legend and aligned columns, the mRMR fields explained in the JSON.

mod common;

use common::{ok, s, wristemg};
use serde_json::Value;
use wristemg_core::testing::data_path;

/// True when `text` holds a number with 7 or more decimals (a raw `0.9958651399491094`).
fn has_raw_float(text: &str) -> bool {
    text.split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .any(|w| {
            w.split_once('.')
                .is_some_and(|(a, b)| !a.is_empty() && b.len() >= 7)
        })
}

#[test]
fn the_study_table_says_channels_and_notes_only_what_applies() {
    let p1 = data_path("wrist-effort-pilot/P1");
    let blocked = ok(&[
        "study",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "blocked5",
        "--channels",
        "1..2",
    ]);
    let header = blocked.lines().nth(1).unwrap();
    assert!(
        header.contains("1 ch") && header.contains("2 ch"),
        "{blocked}"
    );
    assert!(!header.contains("k="), "{blocked}");
    assert!(
        blocked.contains("KNN k=10"),
        "the neighbours keep their k: {blocked}"
    );
    assert!(
        !blocked.contains("samples shuffled"),
        "no shuffled scheme:\n{blocked}"
    );
    assert!(!blocked.contains(" *"), "{blocked}");
    assert!(!has_raw_float(&blocked), "{blocked}");
    let shuffled = ok(&[
        "study",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "shuffled5",
        "--channels",
        "1",
    ]);
    assert_eq!(
        shuffled.matches("samples shuffled").count(),
        1,
        "{shuffled}"
    );
}

#[test]
fn the_study_json_explains_the_mrmr_fields() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("s.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    ok(&[
        "study",
        "--task",
        "gr",
        s(&p1),
        "--cv",
        "blocked5",
        "--channels",
        "1",
        "--json",
        s(&json),
    ]);
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for key in [
        "ranking.order",
        "ranking.scores",
        "ranking.relevance",
        "best_subsets",
        "units",
    ] {
        assert!(
            v["notes"][key].as_str().is_some_and(|t| t.len() > 20),
            "notes.{key}"
        );
    }
    let r = &v["ranking"];
    let order: Vec<usize> = serde_json::from_value(r["order"].clone()).unwrap();
    let scores: Vec<f64> = serde_json::from_value(r["scores"].clone()).unwrap();
    let in_order: Vec<f64> = serde_json::from_value(r["scores_in_order"].clone()).unwrap();
    assert_eq!(order.len(), 8);
    for (i, c) in order.iter().enumerate() {
        assert_eq!(in_order[i], scores[c - 1], "rank {i} is channel {c}");
    }
}

#[test]
fn train_and_predict_summaries_are_in_percent() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.json");
    let p1 = data_path("wrist-effort-pilot/P1");
    let out = ok(&[
        "train",
        "--task",
        "gr",
        s(&p1),
        "--channels",
        "2,5,8",
        "--out",
        s(&model),
    ]);
    assert!(out.contains("on channels 2 5 8 (given)"), "{out}");
    assert!(
        out.contains("cross-validated (blocked5): accuracy "),
        "{out}"
    );
    assert!(out.contains(" %"), "{out}");
    assert!(!has_raw_float(&out), "{out}");
    assert!(
        !out.contains('{') && !out.contains('['),
        "no raw JSON or lists:\n{out}"
    );
    let csv = dir.path().join("p.csv");
    let rec = p1.join("dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv");
    let o = wristemg(&["predict", s(&model), s(&rec), "--out", s(&csv)]);
    let err = common::stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains(" s) to ") && err.contains("%"), "{err}");
    assert!(!has_raw_float(&err), "{err}");
}

#[test]
fn inspect_has_a_legend_and_columns_that_stay_aligned() {
    let out = ok(&["inspect", s(&data_path("grip-force"))]);
    let lines: Vec<&str> = out.lines().collect();
    let head = lines
        .iter()
        .position(|l| l.starts_with("subject "))
        .unwrap();
    let col = |l: &str, word: &str| l.find(word).unwrap();
    let session_at = col(lines[head], "session");
    let samples_end = col(lines[head], "samples") + "samples".len();
    let mut rows = 0;
    for l in &lines[head + 1..] {
        if l.is_empty() || l.starts_with('(') {
            break;
        }
        // The hand is `unknown` here: the session and samples columns do not move.
        assert!(l.contains("unknown"), "{l}");
        assert_ne!(l.as_bytes()[session_at - 1], b' ' + 1, "{l}");
        assert_eq!(&l[session_at - 1..session_at], " ", "{l}");
        assert_ne!(&l[session_at..=session_at], " ", "session column in:\n{l}");
        assert_eq!(
            &l[samples_end..=samples_end],
            " ",
            "samples column in:\n{l}"
        );
        rows += 1;
    }
    assert_eq!(rows, 8);
    let legend = lines[head + 1 + rows];
    for word in ["rep:", "eff:", "clip:", "gaps:", "nan:", "dur_s:"] {
        assert!(legend.contains(word), "legend lacks {word}: {legend}");
    }
}
