//! Each kind of bad input gets a precise error (or, when the data is still usable, a quirk).

use std::path::{Path, PathBuf};
use wristemg_io::{Format, IoError, ReadOptions, read_path, read_recording};

const PILOT_HEADER: &str = "TimeStamp,myo_emg0,myo_emg1,myo_emg2,myo_emg3,myo_emg4,myo_emg5,myo_emg6,myo_emg7,myo_avg,myo_quatw,myo_quatx,myo_quaty,myo_quatz,myo_accx,myo_accy,myo_accz,myo_gyrox,myo_gyroy,myo_gyroz,dummy,dummy,myo_max,myo_reset,";

fn pilot_row(t: f64, emg: [i32; 8]) -> String {
    let e: Vec<String> = emg.iter().map(|v| format!("{v}.00000000")).collect();
    format!(
        "{t:.8},{},0.00000000,-0.38,-0.19,-0.34,-0.83,0.06,0.72,0.65,-2.06,0.31,-0.18,1163152290320780141015376251060224.00000000,1163152290320780141015376251060224.00000000,0.00000000, ,",
        e.join(",")
    )
}

fn pilot_file(rows: &[String], final_empty: bool) -> String {
    let mut s = format!("{PILOT_HEADER}\n");
    for r in rows {
        s.push_str(r);
        s.push('\n');
    }
    if final_empty {
        s.push_str(&",".repeat(24));
        s.push('\n');
    }
    s
}

fn put(dir: &Path, rel: &str, content: &[u8]) -> PathBuf {
    let p = dir.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, content).unwrap();
    p
}

const NAME: &str = "P3/dm_log_2022-11-07_23%3A20%3A38_p3_dynamic.dat.csv";

fn rows(n: usize) -> Vec<String> {
    (0..n)
        .map(|i| pilot_row(i as f64 * 0.011, [i as i32 / 2, 1, 2, 3, 4, 5, 6, 7]))
        .collect()
}

#[test]
fn a_good_small_pilot_file_reads() {
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), NAME, pilot_file(&rows(10), true).as_bytes());
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.len(), 10);
    assert_eq!(r.meta.subject, "P3");
    assert_eq!(r.meta.task, "dynamic");
    assert_eq!(r.meta.format, "pilot-csv");
    // rows (0,1), (2,3), ... share the EMG: 5 repeated of 10
    let q = r.quirks.iter().find(|q| q.kind == "repeated_rows").unwrap();
    assert!(q.detail.contains("5 of 10"), "{}", q.detail);
    assert!(!r.quirks.iter().any(|q| q.kind == "no_final_empty_row"));
    // fifths by sample index: boundaries 2, 4, 6, 8
    let g = r.labels.gesture.as_ref().unwrap();
    assert_eq!(g[1], Some(wristemg_core::Gesture::Neutral));
    assert_eq!(g[2], Some(wristemg_core::Gesture::WristFlexion));
    assert_eq!(g[6], Some(wristemg_core::Gesture::WristExtension));
    assert_eq!(g[8], Some(wristemg_core::Gesture::Neutral));
    // the irregular name listed in the data README, outside a P<n> folder
    let p = put(
        dir.path(),
        "extra/dm_log_2022-11-07_00%3A00%3A44.dat_p6_dynamic.csv",
        pilot_file(&rows(5), true).as_bytes(),
    );
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(
        (r.meta.subject.as_str(), r.meta.task.as_str()),
        ("P6", "dynamic")
    );
    assert_eq!(r.meta.extra["start_time"], "2022-11-07T00:00:44");
}

#[test]
fn pilot_csv_cut_mid_row() {
    let dir = tempfile::tempdir().unwrap();
    let full = pilot_file(&rows(10), false);
    let cut = &full[..full.len() - 150];
    let p = put(dir.path(), NAME, cut.as_bytes());
    match read_recording(&p, &ReadOptions::default()) {
        Err(IoError::ColumnCount { line, expected, .. }) => {
            assert_eq!(line, 11);
            assert_eq!(expected, 25);
        }
        other => panic!("{other:?}"),
    }
    // cut at a row boundary: still readable, but the missing final row is reported
    let p = put(dir.path(), NAME, full.as_bytes());
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert!(r.quirks.iter().any(|q| q.kind == "no_final_empty_row"));
}

#[test]
fn pilot_inconsistent_column_count_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = rows(6);
    r[3].push_str("extra,");
    let p = put(dir.path(), NAME, pilot_file(&r, true).as_bytes());
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            IoError::ColumnCount {
                line: 5,
                got: 26,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("line 5"), "{e}");
}

#[test]
fn pilot_non_numeric_field_names_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = rows(6);
    r[0] = r[0].replacen("1.00000000", "abc", 1);
    let p = put(dir.path(), NAME, pilot_file(&r, true).as_bytes());
    match read_recording(&p, &ReadOptions::default()) {
        Err(IoError::NotNumeric {
            line,
            column,
            value,
            ..
        }) => {
            assert_eq!(
                (line, column.as_str(), value.as_str()),
                (2, "myo_emg1", "abc")
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn pilot_nan_and_infinity_are_refused_by_default_and_never_altered() {
    let dir = tempfile::tempdir().unwrap();
    for bad in ["NaN", "inf", "-infinity"] {
        let mut r = rows(6);
        r[4] = r[4].replacen("5.00000000", bad, 1);
        let p = put(dir.path(), NAME, pilot_file(&r, true).as_bytes());
        match read_recording(&p, &ReadOptions::default()) {
            Err(IoError::NonFinite { line, column, .. }) => {
                assert_eq!((line, column.as_str()), (6, "myo_emg5"), "{bad}");
            }
            other => panic!("{bad}: {other:?}"),
        }
        let opts = ReadOptions {
            allow_non_finite: true,
            ..ReadOptions::default()
        };
        let rec = read_recording(&p, &opts).unwrap();
        assert_eq!(rec.len(), 6);
        assert!(!rec.emg.row(4)[5].is_finite());
        assert!(rec.quirks.iter().any(|q| q.kind == "nan"));
        let s = wristemg_io::inspect::summarize(&wristemg_core::Dataset {
            recordings: vec![rec],
            ..Default::default()
        });
        assert_eq!(s.recordings[0].nan, 1);
    }
}

#[test]
fn empty_files_of_every_format() {
    let dir = tempfile::tempdir().unwrap();
    for (name, fmt) in [
        (NAME, None),
        ("x/training0/classe_3.dat", None),
        ("a.mat", None),
        ("g.csv", Some(Format::GenericCsv)),
        ("r.wemg", None),
    ] {
        let p = put(dir.path(), name, b"");
        let opts = ReadOptions {
            format: fmt,
            ..ReadOptions::default()
        };
        let e = read_recording(&p, &opts).unwrap_err();
        assert!(matches!(e, IoError::Empty { .. }), "{name}: {e}");
        assert!(e.to_string().contains("empty"), "{e}");
    }
    // a header and nothing else
    let p = put(dir.path(), NAME, format!("{PILOT_HEADER}\n").as_bytes());
    assert!(matches!(
        read_recording(&p, &ReadOptions::default()),
        Err(IoError::Empty { .. })
    ));
}

#[test]
fn myo_dat_odd_byte_count_names_file_and_size() {
    let dir = tempfile::tempdir().unwrap();
    let p = put(
        dir.path(),
        "Male0/training0/classe_9.dat",
        &[1u8; 16 * 5 + 3],
    );
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::RaggedBinary { bytes: 83, .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("classe_9.dat") && msg.contains("83 bytes"),
        "{msg}"
    );
    // and a good one: class 9 = gesture 2 (wrist flexion), cycle 1
    let mut b = Vec::new();
    for v in [-1i16, 2, -3, 4, -5, 6, -7, 8, 127, -128, 0, 0, 0, 0, 0, 1] {
        b.extend(v.to_le_bytes());
    }
    let p = put(dir.path(), "Male0/training0/classe_9.dat", &b);
    put(dir.path(), "Male0/experiment.csv", b"Sex,M,,\nAge,23,,\n");
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.len(), 2);
    assert_eq!(r.emg.row(1), &[127.0, -128.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(r.meta.task, "wrist_flexion");
    assert_eq!(r.meta.cycle, Some(1));
    assert_eq!(
        (r.meta.subject.as_str(), r.meta.session.as_str()),
        ("Male0", "training0")
    );
    assert_eq!(r.meta.extra["sex"], "M");
}

#[test]
fn channel_count_differing_between_files_names_both() {
    let dir = tempfile::tempdir().unwrap();
    put(dir.path(), "a.csv", b"time,emg1,emg2\n0,1,2\n0.005,3,4\n");
    put(
        dir.path(),
        "b.csv",
        b"time,emg1,emg2,emg3\n0,1,2,3\n0.005,3,4,5\n",
    );
    let e = read_path(dir.path(), &ReadOptions::default()).unwrap_err();
    match &e {
        IoError::ChannelMismatch {
            first,
            first_channels,
            second,
            second_channels,
        } => {
            assert!(first.ends_with("a.csv") && second.ends_with("b.csv"));
            assert_eq!((*first_channels, *second_channels), (2, 3));
        }
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("a.csv") && e.to_string().contains("b.csv"));
}

#[test]
fn folder_without_recordings_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    put(dir.path(), "README.md", b"# nothing here\n");
    put(dir.path(), "sub/notes.txt", b"hello\n");
    put(dir.path(), "sub/experiment.csv", b"Sex,M,,\n");
    let e = read_path(dir.path(), &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::NoRecordings { .. }), "{e}");
    assert!(e.to_string().contains("3 files"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        read_path(empty.path(), &ReadOptions::default()),
        Err(IoError::NoRecordings { .. })
    ));
}

#[test]
fn unknown_single_file_and_format_names() {
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), "notes.txt", b"hello");
    assert!(matches!(
        read_recording(&p, &ReadOptions::default()),
        Err(IoError::UnknownFormat { .. })
    ));
    assert!(matches!(
        "mp3".parse::<Format>(),
        Err(IoError::UnknownFormatName { .. })
    ));
    let e = read_recording(&dir.path().join("missing.csv"), &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::Io { .. }));
    assert!(e.to_string().contains("missing.csv"));
}

#[test]
fn empty_row_in_the_middle_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = rows(4);
    r.insert(2, ",".repeat(24));
    let p = put(dir.path(), NAME, pilot_file(&r, true).as_bytes());
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::Syntax { line: 4, .. }), "{e}");
}

#[test]
fn ignored_files_and_mixed_formats_are_quirks() {
    let dir = tempfile::tempdir().unwrap();
    put(dir.path(), "a.csv", b"time,emg1\n0,1\n0.005,3\n");
    put(dir.path(), "README.md", b"x");
    let one = read_recording(&dir.path().join("a.csv"), &ReadOptions::default()).unwrap();
    wristemg_io::wemg::write(&dir.path().join("b.wemg"), &one).unwrap();
    let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
    assert!(
        ds.quirks
            .iter()
            .any(|q| q.kind == "ignored_files" && q.detail.contains("README.md"))
    );
    assert_eq!(ds.format, "generic-csv+wemg");
    assert!(ds.quirks.iter().any(|q| q.kind == "mixed_formats"));
    // through the data-set reader a .wemg names its own file and keeps the origin
    let w = ds
        .recordings
        .iter()
        .find(|r| r.meta.format == "wemg")
        .unwrap();
    assert!(w.meta.source.ends_with("b.wemg"));
    assert_eq!(w.meta.extra["origin_format"], "generic-csv");
    assert!(w.meta.extra["origin_source"].ends_with("a.csv"));
}
