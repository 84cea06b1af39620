//! `wristemg report` and `study --report` end to end on real data, with the page opened in
//! headless Chromium from disk: every image decodes, nothing is fetched, no console error;
//! `inspect --plot` on a real recording; bad extensions refused.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use wristemg_core::testing::data_path;

fn wristemg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wristemg"))
        .args(args)
        .output()
        .expect("running wristemg")
}

fn ok(args: &[&str]) -> String {
    let o = wristemg(args);
    assert!(
        o.status.success(),
        "wristemg {args:?} failed ({}):\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A small real study: two pilot subjects, blocked5, top 1..3 channels.
fn study(dir: &Path) -> PathBuf {
    let json = dir.join("study.json");
    ok(&[
        "study",
        s(&data_path("wrist-effort-pilot")),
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
    ]);
    json
}

/// Runs headless Chromium on the page with any host name resolving nowhere; returns
/// (stdout, stderr).
fn run_chromium(bin: &Path, extra: &[&str], page: &Path) -> (String, String) {
    let url = format!("file://{}", page.display());
    let mut args = vec![
        "--host-resolver-rules=MAP * ~NOTFOUND",
        "--virtual-time-budget=5000",
    ];
    args.extend_from_slice(extra);
    common::headless_chromium(bin, &args, &url)
}

#[test]
fn the_report_of_a_real_study_loads_in_chromium_with_every_figure_and_no_network() {
    let Some(bin) = common::chromium_or_skip() else {
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let json = study(d.path());
    let out = d.path().join("report");
    let o = wristemg(&["report", s(&json), "--out", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing refers outside the page.
    for bad in ["http://", "https://", "src=\"/", "href=", "@import", "url("] {
        assert!(!html.contains(bad), "the page refers to {bad}");
    }
    let imgs = html.matches("<img ").count();
    assert!(imgs >= 3, "Figure 4, mRMR, confusion: {imgs} images");
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        imgs,
        "every image inlined"
    );
    for name in ["fig4", "mrmr", "confusion_blocked5"] {
        for ext in ["svg", "png"] {
            let f = out.join(format!("{name}.{ext}"));
            assert!(
                f.metadata().unwrap().len() > 1000,
                "{} missing",
                f.display()
            );
        }
    }
    for text in [
        "blocked5",
        "PCA components",
        "Settings",
        "envelope_cutoff_hz",
    ] {
        assert!(html.contains(text), "{text} missing from the page");
    }

    // Loaded in the browser: the page's script records what decoded and what was fetched.
    let (dom, log) = run_chromium(&bin, &["--dump-dom"], &page);
    let attr = |name: &str| {
        dom.split(&format!("{name}=\""))
            .nth(1)
            .and_then(|r| r.split('"').next())
            .unwrap_or_else(|| panic!("{name} not recorded; stderr:\n{log}"))
            .to_string()
    };
    assert_eq!(attr("data-checked"), "yes");
    assert_eq!(attr("data-images"), imgs.to_string());
    assert_eq!(attr("data-images-ok"), imgs.to_string(), "a broken image");
    assert_eq!(attr("data-fetched"), "0", "the page fetched something");
    let console: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Uncaught"))
        .collect();
    assert!(console.is_empty(), "console messages: {console:?}");

    // A screenshot of the page, which is not blank.
    let shot = d.path().join("shot.png");
    let arg = format!("--screenshot={}", shot.display());
    run_chromium(&bin, &[&arg, "--window-size=1200,2400"], &page);
    let png = resvg::tiny_skia::Pixmap::decode_png(&std::fs::read(&shot).unwrap()).unwrap();
    assert_eq!((png.width(), png.height()), (1200, 2400));
    let dark = png
        .pixels()
        .iter()
        .filter(|p| p.red() < 100 && p.green() < 100 && p.blue() < 100)
        .count();
    assert!(dark > 5000, "the screenshot is blank ({dark} dark pixels)");
}

#[test]
fn study_report_writes_the_same_page_and_a_bad_extension_is_refused_before_the_study() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("r");
    ok(&[
        "study",
        s(&data_path("wrist-effort-pilot/P1")),
        "--task",
        "gr",
        "--cv",
        "loco",
        "--channels",
        "2",
        "--report",
        s(&out),
    ]);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("loco") && html.contains("Confusion matrices"));
    assert!(out.join("confusion_loco.png").exists() && out.join("fig4.svg").exists());
    let o = wristemg(&[
        "study",
        s(&data_path("wrist-effort-pilot/P1")),
        "--task",
        "gr",
        "--plot",
        s(&d.path().join("fig.pdf")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("fig.pdf") && err.contains(".pdf"), "{err}");
    assert!(err.contains(".svg") && err.contains(".png"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn inspect_plot_draws_a_real_recording_as_png() {
    let d = tempfile::tempdir().unwrap();
    let png = d.path().join("rec.png");
    let rec = data_path("wrist-effort-pilot/P1/dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv");
    let o = wristemg(&["inspect", s(&rec), "--plot", s(&png)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = resvg::tiny_skia::Pixmap::decode_png(&std::fs::read(&png).unwrap()).unwrap();
    // Page wide (180 mm at 6 px/mm), PNG at twice that.
    assert_eq!(img.width(), 2160);
    let blue = img
        .pixels()
        .iter()
        .filter(|p| (p.red(), p.green(), p.blue()) == (0, 114, 178))
        .count();
    assert!(blue > 10_000, "EMG and envelope lines drawn: {blue} px");
    // A folder holds many recordings: refused, naming the count.
    let o = wristemg(&[
        "inspect",
        s(&data_path("wrist-effort-pilot/P1")),
        "--plot",
        s(&png),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("expected one recording file"), "{err}");
}
