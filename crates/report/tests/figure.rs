//! The channel figure against hand-made study results whose values are known.

use wristemg_pipeline::StudyResult;
use wristemg_report::{ReportError, channel_figure};

fn result(
    task: &str,
    cv: &str,
    leakage_free: bool,
    mean: &str,
    fixed: &str,
    subj: &[(&str, &str)],
) -> StudyResult {
    let ranking =
        r#"{"order": [2, 1, 3], "scores": [0.3, 0.5, 0.2], "relevance": [0.1, 0.2, 0.05]}"#;
    let subjects: Vec<String> = subj
        .iter()
        .map(|(name, by_set)| {
            format!(
                r#"{{"subject": "{name}", "instances": 100, "ranking": {ranking}, "by_set": {by_set}, "pca_components": {{}}}}"#
            )
        })
        .collect();
    let json = format!(
        r#"{{"task": "{task}", "cv": "{cv}", "leakage_free": {leakage_free}, "envelope": "causal",
            "mean_by_k": {mean}, "fixed": {fixed}, "pca_components": {{}},
            "per_subject": [{}], "ranking": {ranking},
            "data": {{"subjects": 2, "recordings": 4, "instances": 200, "stride": 1, "normalisation": "mvc"}}}}"#,
        subjects.join(",")
    );
    serde_json::from_str(&json).unwrap()
}

/// `points="x,y x,y "` of every polyline drawn with the given stroke width, except the
/// legend's samples (two points on one horizontal line).
fn polylines(svg: &str, width: &str) -> Vec<Vec<(f64, f64)>> {
    svg.split("<polyline")
        .skip(1)
        .filter(|e| e.contains(&format!("stroke-width=\"{width}\"")))
        .map(|e| {
            let pts = e
                .split("points=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            pts.split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect::<Vec<(f64, f64)>>()
        })
        .filter(|pts| !(pts.len() == 2 && pts[0].1 == pts[1].1))
        .collect()
}

#[test]
fn gr_figure_draws_each_subject_the_mean_and_the_fixed_sets() {
    let dir = tempfile_dir();
    let path = dir.join("fig4.svg");
    let results = [
        result(
            "gr",
            "shuffled5",
            false,
            r#"{"1": 0.5, "2": 0.7, "3": 0.9}"#,
            r#"{"{2,5,8}": 0.8}"#,
            &[
                ("P1", r#"{"1": 0.4, "2": 0.6, "3": 0.95}"#),
                ("P2", r#"{"1": 0.6, "2": 0.8, "3": 0.85}"#),
            ],
        ),
        result(
            "gr",
            "blocked5",
            true,
            r#"{"1": 0.3, "2": 0.6, "3": 0.7}"#,
            r#"{}"#,
            &[("P1", r#"{"1": 0.3, "2": 0.6, "3": 0.7}"#)],
        ),
    ];
    let summary = channel_figure(&results, &path).unwrap();
    assert_eq!(summary.panels.len(), 2);
    assert_eq!(summary.panels[0].lines, ["P1", "P2", "mean"]);
    assert_eq!(summary.panels[0].markers, ["{2,5,8}"]);
    assert!(summary.panels[0].title.contains("optimistic"));
    assert_eq!(summary.panels[1].lines, ["P1", "mean"]);
    assert!(summary.panels[1].markers.is_empty());

    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
    for label in [
        "P1",
        "P2",
        "mean",
        "channels {2,5,8}, mean",
        "shuffled5",
        "blocked5",
        "accuracy (%)",
    ] {
        assert!(svg.contains(label), "label {label} missing");
    }
    // The two mean lines (3 px), 3 points each, left to right; higher accuracy is higher
    // on the page (smaller y), and the y steps are proportional to the accuracy steps.
    let means = polylines(&svg, "3");
    assert_eq!(means.len(), 2);
    for m in &means {
        assert_eq!(m.len(), 3);
        assert!(m[0].0 < m[1].0 && m[1].0 < m[2].0);
    }
    let m = &means[0];
    assert!(m[0].1 > m[1].1 && m[1].1 > m[2].1, "{m:?}");
    let ratio = (m[0].1 - m[1].1) / (m[1].1 - m[2].1);
    assert!(
        (ratio - 1.0).abs() < 0.05,
        "0.5->0.7 and 0.7->0.9 are equal steps: {ratio}"
    );
}

#[test]
fn fe_figure_has_mdape_and_rmse_rows() {
    let dir = tempfile_dir();
    let path = dir.join("fe.svg");
    let f = |r: f64, m: f64| format!(r#"{{"rmse": {r}, "mdape": {m}, "r2": 0.9}}"#);
    let mean = format!(r#"{{"1": {}, "2": {}}}"#, f(0.12, 22.0), f(0.06, 9.0));
    let by = format!(r#"{{"1": {}, "2": {}}}"#, f(0.1, 20.0), f(0.05, 8.0));
    let results = [result("fe", "blocked5", true, &mean, "{}", &[("v1", &by)])];
    let summary = channel_figure(&results, &path).unwrap();
    let metrics: Vec<&str> = summary.panels.iter().map(|p| p.metric).collect();
    assert_eq!(metrics.len(), 2);
    assert!(metrics[0].starts_with("MdAPE") && metrics[1].starts_with("RMSE"));
    // Error falls with more channels: the mean line goes down the page... i.e. y grows.
    let means = polylines(&std::fs::read_to_string(&path).unwrap(), "3");
    assert_eq!(means.len(), 2);
    for m in &means {
        assert!(m[0].1 < m[1].1, "{m:?}");
    }
}

#[test]
fn bad_requests_are_errors_naming_the_problem() {
    let dir = tempfile_dir();
    let path = dir.join("x.svg");
    assert!(matches!(
        channel_figure(&[], &path),
        Err(ReportError::Empty { .. })
    ));
    let gr = result("gr", "shuffled5", false, r#"{"1": 0.5}"#, "{}", &[]);
    let fe = result(
        "fe",
        "shuffled5",
        false,
        r#"{"1": {"rmse": 0.1, "mdape": 5.0, "r2": 0.5}}"#,
        "{}",
        &[],
    );
    let e = channel_figure(&[gr.clone(), fe], &path).unwrap_err();
    assert!(e.to_string().contains("two tasks"), "{e}");
    let e = channel_figure(&[gr], &dir.join("no/such/dir/x.svg")).unwrap_err();
    assert!(matches!(e, ReportError::Draw { .. }), "{e:?}");
    assert!(e.to_string().contains("no/such/dir/x.svg"), "{e}");
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = tempfile::tempdir().unwrap();
    // Kept for the test's lifetime: the OS temp dir is cleaned elsewhere.
    d.keep()
}

fn row(
    i: usize,
    gesture: Option<&str>,
    label: Option<&str>,
    force: Option<f64>,
    measured: Option<f64>,
) -> wristemg_pipeline::PredictionRow {
    wristemg_pipeline::PredictionRow {
        sample: i,
        t_s: i as f64 * 0.01,
        gesture: gesture.map(String::from),
        share: gesture.map(|_| 1.0),
        force,
        force_raw: force,
        force_measured: measured,
        label: label.map(String::from),
    }
}

#[test]
fn gr_timecourse_has_a_panel_per_model_with_its_agreement() {
    use wristemg_report::{Run, timecourse_figure};
    let path = tempfile_dir().join("fig5.svg");
    // 3 of 4 labelled rows agree for the first model, 4 of 4 for the second; the unlabelled
    // row does not count.
    let a = [
        row(0, Some("neutral"), Some("neutral"), None, None),
        row(1, Some("wrist_flexion"), Some("neutral"), None, None),
        row(2, Some("wrist_flexion"), Some("wrist_flexion"), None, None),
        row(3, Some("wrist_flexion"), Some("wrist_flexion"), None, None),
        row(4, Some("neutral"), None, None, None),
    ];
    let mut b = a.clone();
    b[1].gesture = Some("neutral".into());
    let runs = [
        Run {
            name: "8 channels".into(),
            rows: &a,
        },
        Run {
            name: "3 channels".into(),
            rows: &b,
        },
    ];
    let fig = timecourse_figure(&runs, "P1 dynamic", &path).unwrap();
    let titles: Vec<&str> = fig.panels.iter().map(|p| p.title.as_str()).collect();
    assert_eq!(
        titles,
        [
            "8 channels: 75.0% agreement with the labels",
            "3 channels: 100.0% agreement with the labels"
        ]
    );
    let svg = std::fs::read_to_string(&path).unwrap();
    // Only the gestures that occur are on the axis, in code order.
    assert!(svg.contains("neutral") && svg.contains("wrist flexion"));
    assert!(!svg.contains("wrist extension"));
    // Five predicted dots per panel, each model its own marker (circles, then squares) so
    // they stay apart in grey, and one legend sample each.
    assert_eq!(svg.matches("<circle").count(), 5 + 1, "model 1: circles");
    assert_eq!(svg.matches("<polygon").count(), 5 + 1, "model 2: squares");
}

#[test]
fn fe_timecourse_reports_each_models_rmse_and_refuses_mixed_runs() {
    use wristemg_report::{Run, timecourse_figure};
    let path = tempfile_dir().join("fig6.svg");
    let a: Vec<_> = (0..4)
        .map(|i| {
            row(
                i,
                None,
                None,
                Some(0.5),
                Some(0.5 + if i % 2 == 0 { 0.1 } else { -0.1 }),
            )
        })
        .collect();
    let b: Vec<_> = (0..4)
        .map(|i| {
            row(
                i,
                None,
                None,
                Some(0.5 + if i % 2 == 0 { 0.1 } else { -0.1 }),
                a[i].force_measured,
            )
        })
        .collect();
    let runs = [
        Run {
            name: "fe8".into(),
            rows: &a,
        },
        Run {
            name: "fe (3 channels)".into(),
            rows: &b,
        },
    ];
    let fig = timecourse_figure(&runs, "v2", &path).unwrap();
    assert_eq!(fig.panels.len(), 1);
    assert_eq!(
        fig.panels[0].lines,
        [
            "measured",
            "fe8 (RMSE 0.100)",
            "fe (3 channels, RMSE 0.000)"
        ]
    );
    let gr = [row(0, Some("neutral"), None, None, None)];
    let mixed = [
        Run {
            name: "fe".into(),
            rows: &a,
        },
        Run {
            name: "gr".into(),
            rows: &gr,
        },
    ];
    let e = timecourse_figure(&mixed, "x", &path).unwrap_err();
    assert!(e.to_string().contains("mixed"), "{e}");
    assert!(timecourse_figure(&[], "x", &path).is_err());
}

#[test]
fn a_single_subject_is_drawn_once_under_its_name_not_hidden_under_the_mean() {
    let dir = tempfile_dir();
    let path = dir.join("one.svg");
    let results = [result(
        "gr",
        "blocked5",
        true,
        r#"{"1": 0.3, "2": 0.6, "3": 0.7}"#,
        r#"{"{2,5,8}": 0.65}"#,
        &[("P1", r#"{"1": 0.3, "2": 0.6, "3": 0.7}"#)],
    )];
    let summary = channel_figure(&results, &path).unwrap();
    assert_eq!(summary.panels[0].lines, ["P1"]);
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(
        !svg.contains("mean of subjects"),
        "no mean with one subject"
    );
    assert!(svg.contains("channels {2,5,8}") && !svg.contains("{2,5,8}, mean"));
    // One data line in all (the thick one), not a thin subject line under a thick mean.
    assert_eq!(polylines(&svg, "3").len(), 1);
    assert_eq!(polylines(&svg, "2").len(), 0, "no thin subject line");
}
