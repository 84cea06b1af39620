//! Figures as PNG (pixels checked against the numbers drawn) and figures that print: text
//! size at the design width, titles and legends clear of the canvas edge and the data, one
//! y range per compared row, decoded file names.

use resvg::tiny_skia::Pixmap;
use resvg::usvg;
use std::path::{Path, PathBuf};
use wristemg_pipeline::StudyResult;
use wristemg_report::layout::PT_MM;
use wristemg_report::{FigureSummary, ImageFormat, ReportError, channel_figure, output};

fn result(cv: &str, leakage_free: bool, mean: [f64; 3], subj: &[(&str, [f64; 3])]) -> StudyResult {
    let ranking =
        r#"{"order": [2, 1, 3], "scores": [0.3, 0.5, 0.2], "relevance": [0.1, 0.2, 0.05]}"#;
    let by = |v: [f64; 3]| format!(r#"{{"1": {}, "2": {}, "3": {}}}"#, v[0], v[1], v[2]);
    let subjects: Vec<String> = subj
        .iter()
        .map(|(name, v)| {
            format!(
                r#"{{"subject": "{name}", "instances": 100, "ranking": {ranking}, "by_set": {}, "pca_components": {{}}}}"#,
                by(*v)
            )
        })
        .collect();
    let json = format!(
        r#"{{"task": "gr", "cv": "{cv}", "leakage_free": {leakage_free}, "envelope": "causal",
            "mean_by_k": {}, "fixed": {{"{{2,5,8}}": 0.8}}, "pca_components": {{}},
            "per_subject": [{}], "ranking": {ranking},
            "data": {{"subjects": 2, "recordings": 4, "instances": 200, "stride": 1, "normalisation": "mvc"}}}}"#,
        by(mean),
        subjects.join(",")
    );
    serde_json::from_str(&json).unwrap()
}

fn two_schemes() -> Vec<StudyResult> {
    vec![
        result(
            "shuffled5",
            false,
            [0.5, 0.7, 0.9],
            &[("P1", [0.4, 0.6, 0.95]), ("P2", [0.6, 0.8, 0.85])],
        ),
        result(
            "blocked5",
            true,
            [0.3, 0.6, 0.7],
            &[("P1", [0.3, 0.6, 0.7])],
        ),
    ]
}

fn dir() -> PathBuf {
    tempfile::tempdir().unwrap().keep()
}

/// Rows (PNG px) of the pure black pixels in PNG column `x` between rows `y0..y1`.
fn black_rows(png: &Pixmap, x: u32, y0: u32, y1: u32) -> Vec<u32> {
    (y0..y1)
        .filter(|&y| {
            let p = png.pixel(x, y).unwrap();
            p.red() == 0 && p.green() == 0 && p.blue() == 0 && p.alpha() == 255
        })
        .collect()
}

fn centre(rows: &[u32]) -> f64 {
    assert!(!rows.is_empty(), "no black pixel in the column");
    rows.iter().map(|&r| f64::from(r)).sum::<f64>() / rows.len() as f64
}

#[test]
fn png_mean_line_sits_at_the_studys_numbers() {
    let path = dir().join("fig4.png");
    let results = two_schemes();
    let fig = channel_figure(&results, &path).unwrap();
    assert_eq!(fig.format, ImageFormat::Png);
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"), "not a PNG");
    let png = Pixmap::decode_png(&bytes).unwrap();
    let s = f64::from(output::PNG_SCALE);
    assert_eq!(f64::from(png.width()), (fig.size.0 * s).round());
    for (panel, res) in fig.panels.iter().zip(&results) {
        let a = panel.plot_area;
        let (y0, y1) = ((a.y * s) as u32, (a.bottom() * s) as u32);
        let means: Vec<f64> = res.mean_by_k.values().map(|m| m.headline()).collect();
        // At each k the mean's dot is centred on the value's row.
        for (k, v) in means.iter().enumerate() {
            let (x, y) = panel.to_px((k + 1) as f64, *v);
            let got = centre(&black_rows(&png, (x * s) as u32, y0, y1)) / s;
            assert!(
                (got - y).abs() < 1.5,
                "{} k={}: row {got} vs {y}",
                res.cv,
                k + 1
            );
        }
        // Half way between k=1 and k=2 the line is at the mean of the two values.
        let mid = (means[0] + means[1]) / 2.0;
        let (x, y) = panel.to_px(1.5, mid);
        let got = centre(&black_rows(&png, (x * s) as u32, y0, y1)) / s;
        assert!((got - y).abs() < 1.5, "{} k=1.5: row {got} vs {y}", res.cv);
    }
}

#[test]
fn an_unknown_extension_is_refused_naming_it_and_the_accepted_ones() {
    let d = dir();
    for name in ["fig.pdf", "fig"] {
        let path = d.join(name);
        let e = channel_figure(&two_schemes(), &path).unwrap_err();
        assert!(matches!(e, ReportError::Format { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains(name), "{msg}");
        assert!(msg.contains(".svg") && msg.contains(".png"), "{msg}");
        assert!(!path.exists(), "nothing is written");
    }
    let msg = channel_figure(&two_schemes(), &d.join("fig.pdf"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains(".pdf"), "{msg}");
    assert_eq!(
        ImageFormat::from_path(Path::new("a.PNG")).unwrap(),
        ImageFormat::Png
    );
}

/// Every text node's box, canvas coordinates, with the bundled font.
fn text_boxes(svg: &str) -> Vec<(String, usvg::Rect)> {
    fn walk(g: &usvg::Group, out: &mut Vec<(String, usvg::Rect)>) {
        for n in g.children() {
            match n {
                usvg::Node::Group(g) => walk(g, out),
                usvg::Node::Text(t) => {
                    let text: String = t.chunks().iter().map(|c| c.text().to_string()).collect();
                    out.push((text, t.abs_bounding_box()));
                }
                _ => {}
            }
        }
    }
    let tree = output::parse_svg(svg).unwrap();
    let mut out = Vec::new();
    walk(tree.root(), &mut out);
    out
}

fn check_print(fig: &FigureSummary, svg: &str) {
    let (w, h) = (fig.size.0 as f32, fig.size.1 as f32);
    let boxes = text_boxes(svg);
    assert!(!boxes.is_empty());
    for (text, b) in &boxes {
        assert!(
            b.left() >= 0.0 && b.top() >= 0.0 && b.right() <= w && b.bottom() <= h,
            "{text:?} at {b:?} leaves the {w}x{h} canvas"
        );
    }
    // Title lines are inside the title box, which no panel overlaps.
    for line in &fig.title {
        let (_, b) = boxes.iter().find(|(t, _)| t == line).expect("title drawn");
        let tb = fig.title_box;
        assert!(
            f64::from(b.left()) >= tb.x && f64::from(b.right()) <= tb.right(),
            "{line}"
        );
    }
    // Every text, printed at the design width, is at least 8 pt tall (font size).
    let mm_per_px = fig.print_width_mm / fig.size.0;
    for size in svg.split("font-size=\"").skip(1) {
        let px: f64 = size.split('"').next().unwrap().parse().unwrap();
        assert!(
            px * mm_per_px >= 8.0 * PT_MM - 1e-9,
            "{px} px is below 8 pt"
        );
    }
    // The legend band lies outside every plot area.
    let legend = fig.legend_box.expect("a legend");
    for p in &fig.panels {
        assert!(
            legend.disjoint(&p.plot_area),
            "{legend:?} over {:?}",
            p.plot_area
        );
        assert!(fig.title_box.disjoint(&p.plot_area));
    }
}

#[test]
fn a_single_scheme_figure_fits_a_column_with_its_title_wrapped() {
    let path = dir().join("loco.svg");
    let fig = channel_figure(&two_schemes()[1..], &path).unwrap();
    assert_eq!(fig.print_width_mm, 85.0);
    assert!(
        fig.title.len() >= 2,
        "the long title is wrapped: {:?}",
        fig.title
    );
    check_print(&fig, &std::fs::read_to_string(&path).unwrap());
}

#[test]
fn panels_compared_side_by_side_share_one_y_range_and_the_legend_is_outside_them() {
    let path = dir().join("two.svg");
    let results = two_schemes();
    let fig = channel_figure(&results, &path).unwrap();
    assert_eq!(fig.print_width_mm, 180.0);
    // blocked5 goes down to 30%, shuffled5 only to 40%: both panels start at 20.
    assert_eq!(fig.panels[0].y_range, fig.panels[1].y_range);
    assert_eq!(fig.panels[0].y_range, (20.0, 100.0));
    check_print(&fig, &std::fs::read_to_string(&path).unwrap());
    // Every data point drawn lies inside its panel's plot area, so outside the legend.
    for (p, r) in fig.panels.iter().zip(&results) {
        for s in &r.per_subject {
            for (set, m) in &s.by_set {
                let (x, y) = p.to_px(set.top_k().unwrap() as f64, m.headline());
                let a = p.plot_area;
                assert!(x > a.x && x < a.right() && y > a.y && y < a.bottom());
            }
        }
    }
}

#[test]
fn file_names_in_titles_are_percent_decoded() {
    let p = Path::new("/data/P1/dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv");
    assert_eq!(
        wristemg_report::display_name(p),
        "dm_log_2022-11-07_22:48:42_p1_dynamic.dat.csv"
    );
    // Not valid UTF-8 once decoded: kept as written.
    assert_eq!(
        wristemg_report::display_name(Path::new("a%FF.csv")),
        "a%FF.csv"
    );
}
