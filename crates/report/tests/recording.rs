//! The figure of one real recording (`inspect --plot`): panels, decoded title, labels drawn
//! where the recording has them (checked in the PNG's pixels), text inside the canvas.

use resvg::tiny_skia::Pixmap;
use wristemg_core::testing::data_path;
use wristemg_pipeline::ChainConfig;
use wristemg_report::{output, palette, recording_figure};

fn read(rel: &str) -> wristemg_core::Recording {
    wristemg_io::read_recording(&data_path(rel), &wristemg_io::ReadOptions::default()).unwrap()
}

#[test]
fn a_pilot_dynamic_recording_shows_emg_envelope_and_its_labels_where_they_are() {
    let rec = read("wrist-effort-pilot/P1/dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.png");
    let cfg = ChainConfig::reference();
    let fig = recording_figure(&rec, &cfg.preprocess, &path).unwrap();
    let titles: Vec<&str> = fig.panels.iter().map(|p| p.title.as_str()).collect();
    assert_eq!(
        titles,
        ["raw EMG", "envelope", "labels"],
        "no force in the pilot"
    );
    assert!(
        fig.title.join(" ").contains("22:48:42_p1_dynamic"),
        "{:?}",
        fig.title
    );
    assert_eq!(fig.panels[0].lines.len(), 8, "eight channels");

    // In the labels panel the green step line is at each sample's gesture level.
    let png = Pixmap::decode_png(&std::fs::read(&path).unwrap()).unwrap();
    let s = f64::from(output::PNG_SCALE);
    let labels = &fig.panels[2];
    let names = &labels.lines;
    let g = rec
        .labels
        .gesture
        .as_ref()
        .expect("dynamic files are labelled");
    let t = rec.time_s.as_ref().expect("pilot rows are timestamped");
    let green = palette::BLUISH_GREEN;
    let mut checked = 0;
    for i in (0..rec.len()).step_by(rec.len() / 12) {
        let Some(gesture) = g[i] else { continue };
        // Skip samples near a label change (the vertical step is there).
        if (i.saturating_sub(30)..(i + 30).min(rec.len())).any(|j| g[j] != g[i]) {
            continue;
        }
        let level = names
            .iter()
            .position(|n| *n == gesture.name().replace('_', " "))
            .unwrap() as f64;
        let (x, y) = labels.to_px(t[i], level);
        let a = labels.plot_area;
        let rows: Vec<u32> = ((a.y * s) as u32..(a.bottom() * s) as u32)
            .filter(|&r| {
                let p = png.pixel((x * s) as u32, r).unwrap();
                (p.red(), p.green(), p.blue()) == (green.0, green.1, green.2)
            })
            .collect();
        assert!(!rows.is_empty(), "no label line at t={}", t[i]);
        let mid = rows.iter().map(|&r| f64::from(r)).sum::<f64>() / rows.len() as f64 / s;
        assert!((mid - y).abs() < 2.0, "t={}: row {mid}, expected {y}", t[i]);
        checked += 1;
    }
    assert!(checked >= 6, "{checked} samples checked");
}

#[test]
fn a_grip_force_recording_adds_the_force_with_its_unit() {
    let rec = read("grip-force/recording_force_v5.mat");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.svg");
    let fig = recording_figure(&rec, &ChainConfig::reference().preprocess, &path).unwrap();
    let titles: Vec<&str> = fig.panels.iter().map(|p| p.title.as_str()).collect();
    assert_eq!(titles, ["raw EMG", "envelope", "force", "labels"]);
    let svg = std::fs::read_to_string(&path).unwrap();
    let f = &rec.force[0];
    assert!(
        svg.contains(&format!("{} ({})", f.name, f.unit)),
        "force axis names its unit"
    );
    assert!(svg.contains("Quirks:"));
    for q in &rec.quirks {
        assert!(svg.contains(&q.kind), "quirk {} listed", q.kind);
    }
    // Every text inside the canvas.
    let tree = output::parse_svg(&svg).unwrap();
    let b = tree.root().abs_bounding_box().unwrap();
    let size = (fig.size.0 as f32, fig.size.1 as f32);
    assert!(b.left() >= 0.0 && b.top() >= 0.0, "{b:?}");
    assert!(b.right() <= size.0 && b.bottom() <= size.1, "{b:?}");
}
