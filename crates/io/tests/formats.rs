//! The own format round trip (bit-exact, deterministic) and the generic CSV mapping.

use proptest::prelude::*;
use std::path::Path;
use wristemg_core::testing::data_path;
use wristemg_core::{
    ForceChannel, Gesture, Hand, Imu, LabelSource, Labels, Meta, Phase, Quirk, Recording, Signals,
};
use wristemg_io::{
    ColumnMap, IoError, ReadOptions, generic, mat, pilot, read_path, read_recording, wemg,
};

fn roundtrip(rec: &Recording) -> Recording {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.wemg");
    wemg::write(&p, rec).unwrap();
    let first = std::fs::read(&p).unwrap();
    wemg::write(&p, rec).unwrap();
    assert_eq!(
        first,
        std::fs::read(&p).unwrap(),
        "writing is deterministic"
    );
    wemg::read(&p).unwrap()
}

#[test]
fn real_recordings_round_trip_exactly() {
    let opts = ReadOptions::default();
    let pilot = read_recording(
        &data_path("wrist-effort-pilot/P0/dm_log_2022-11-07_22%3A14%3A22_dynamic.dat.csv"),
        &opts,
    )
    .unwrap();
    let myo = read_recording(
        &data_path("myo-armband-dataset/PreTrainingDataset/Male1/training0/classe_11.dat"),
        &opts,
    )
    .unwrap();
    let grip = read_recording(&data_path("grip-force/recording_force_v1.mat"), &opts).unwrap();
    for rec in [pilot, myo, grip] {
        let back = roundtrip(&rec);
        assert_eq!(back, rec, "{}", rec.meta.source.display());
    }
}

#[test]
fn time_none_vs_some_labels_phases_and_odd_floats_survive() {
    let emg = Signals::new(
        3,
        vec![
            0.1,
            -0.0,
            1e-310,
            1e300,
            -2.5e-7,
            123456789.123,
            f64::MIN_POSITIVE,
            f64::MAX,
            1.0 / 3.0,
        ],
    )
    .unwrap();
    let mut meta = Meta {
        subject: "S,1 \"quoted\"".into(),
        hand: Hand::Left,
        session: "s\nnewline".into(),
        task: "step_force".into(),
        cycle: Some(7),
        source: "/tmp/x.csv".into(),
        format: "generic-csv".into(),
        ..Meta::default()
    };
    meta.extra.insert("z".into(), "last".into());
    meta.extra.insert("a".into(), "first".into());
    let mut rec = Recording::new(meta, 199.99999999999997, emg);
    rec.force.push(ForceChannel {
        name: "grip, N".into(),
        unit: "N".into(),
        values: vec![0.0, 40.5, -1e-5],
    });
    rec.force.push(ForceChannel {
        name: "f2".into(),
        unit: "counts".into(),
        values: vec![1.0, 2.0, 3.0],
    });
    rec.imu = Some(Imu {
        names: vec!["acc_x".into()],
        signals: Signals::new(1, vec![0.5, 0.25, 0.125]).unwrap(),
    });
    rec.labels = Labels {
        gesture: Some(vec![
            Some(Gesture::HandClose),
            None,
            Some(Gesture::UlnarDeviation),
        ]),
        phase: Some(vec![Some(Phase::Step(40)), Some(Phase::Relax), None]),
        source: LabelSource::Stored,
    };
    rec.quirks.push(Quirk {
        kind: "gap".into(),
        detail: "one, \"two\"".into(),
    });
    assert_eq!(roundtrip(&rec), rec);
    rec.time_s = Some(vec![0.0, 0.1, 0.30000000000000004]);
    assert_eq!(roundtrip(&rec), rec);
    // labels present but all empty is not the same as no labels
    rec.labels.gesture = Some(vec![None; 3]);
    rec.labels.phase = None;
    assert_eq!(roundtrip(&rec), rec);
    // an empty recording
    let empty = Recording::new(Meta::default(), 200.0, Signals::new(8, vec![]).unwrap());
    assert_eq!(roundtrip(&empty), empty);
}

#[test]
fn non_finite_values_survive_wemg_read_but_not_the_strict_reader() {
    let rec = Recording::new(
        Meta::default(),
        200.0,
        Signals::new(2, vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1.0]).unwrap(),
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("n.wemg");
    wemg::write(&p, &rec).unwrap();
    let back = wemg::read(&p).unwrap();
    assert!(back.emg.data[0].is_nan());
    assert_eq!(&back.emg.data[1..], &rec.emg.data[1..]);
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::NonFinite { line: 4, .. }), "{e}");
}

#[test]
fn wemg_file_is_plain_csv_with_comments() {
    let mut rec = Recording::new(
        Meta::default(),
        100.0,
        Signals::new(2, vec![1.0, 2.0, 3.0, 4.0]).unwrap(),
    );
    rec.label_all(Gesture::WristFlexion, LabelSource::FileName);
    let text = String::from_utf8(wemg::to_bytes(&rec).unwrap()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# wristemg-recording v1");
    assert!(lines[1].starts_with("# meta: {"));
    assert_eq!(lines[2], "time_s,emg1,emg2,gesture,phase");
    assert_eq!(lines[3], "0,1,2,wrist_flexion,");
    assert_eq!(lines[4], "0.01,3,4,wrist_flexion,");
    assert_eq!(lines.len(), 5);
    // ... and the generic reader opens it as well
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("w.csv");
    std::fs::write(&p, &text).unwrap();
    let g = generic::read(&p, &ReadOptions::default()).unwrap();
    assert_eq!(g.emg, rec.emg);
    assert_eq!(g.labels.gesture, rec.labels.gesture);
}

#[test]
fn wemg_damage_is_detected() {
    let rec = Recording::new(
        Meta::default(),
        100.0,
        Signals::new(2, vec![1.0, 2.0, 3.0, 4.0]).unwrap(),
    );
    let text = String::from_utf8(wemg::to_bytes(&rec).unwrap()).unwrap();
    let p = Path::new("d.wemg");
    // cut at a row boundary: the sample count in the metadata catches it
    let cut: String = text.lines().take(4).map(|l| format!("{l}\n")).collect();
    let e = wemg::parse(p, cut.as_bytes(), true).unwrap_err();
    assert!(
        e.to_string()
            .contains("1 data rows, the metadata announces 2"),
        "{e}"
    );
    // cut mid-row
    let e = wemg::parse(p, &text.as_bytes()[..text.len() - 3], true).unwrap_err();
    assert!(matches!(e, IoError::ColumnCount { line: 5, .. }), "{e}");
    // a wrong header
    let bad = text.replace("emg2", "emgX");
    assert!(matches!(
        wemg::parse(p, bad.as_bytes(), true),
        Err(IoError::Syntax { line: 3, .. })
    ));
    let bad = text.replace("# wristemg-recording v1", "# wristemg-recording v9");
    assert!(matches!(
        wemg::parse(p, bad.as_bytes(), true),
        Err(IoError::Syntax { line: 1, .. })
    ));
    let bad = text.replace("\"rate_hz\"", "\"rate\"");
    assert!(matches!(
        wemg::parse(p, bad.as_bytes(), true),
        Err(IoError::Syntax { line: 2, .. })
    ));
}

#[test]
fn generic_csv_mapping_option() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sub1/trial.csv");
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(
        &p,
        "t,a,ch1,ch2,F,gesture,extra\n0,9,1,2,0.5,rest,x\n0.01,9,3,4,0.6,WF,y\n0.02,9,5,6,0.7,,z\n",
    )
    .unwrap();
    // default mapping: ch* are EMG, no force (F is not force*), gesture is the label, t is not time
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.channels(), 2);
    assert!(r.time_s.is_none());
    assert_eq!(r.rate_hz, 200.0);
    assert!(r.quirks.iter().any(|q| q.kind == "assumed_rate"));
    assert_eq!(
        r.labels.gesture.as_ref().unwrap(),
        &vec![Some(Gesture::Neutral), Some(Gesture::WristFlexion), None]
    );
    assert_eq!(
        (r.meta.subject.as_str(), r.meta.task.as_str()),
        ("sub1", "trial")
    );
    // explicit mapping
    let map: ColumnMap = "time=t,emg=a;ch*,force=F,force_unit=N,label=gesture"
        .parse()
        .unwrap();
    let opts = ReadOptions {
        columns: Some(map),
        ..ReadOptions::default()
    };
    let r = read_recording(&p, &opts).unwrap();
    assert_eq!(r.channels(), 3);
    assert_eq!(r.emg.row(1), &[9.0, 3.0, 4.0]);
    assert_eq!(r.time_s.as_ref().unwrap(), &vec![0.0, 0.01, 0.02]);
    assert!((r.rate_hz - 100.0).abs() < 1e-6);
    assert_eq!(r.force[0].name, "F");
    assert_eq!(r.force[0].unit, "N");
    assert_eq!(r.force[0].values, vec![0.5, 0.6, 0.7]);
    assert!(
        r.quirks
            .iter()
            .any(|q| q.kind == "ignored_columns" && q.detail.contains("extra"))
    );
    // mapping errors
    assert!(matches!(
        "emg".parse::<ColumnMap>(),
        Err(IoError::BadOption { .. })
    ));
    assert!(matches!(
        "colour=red".parse::<ColumnMap>(),
        Err(IoError::BadOption { .. })
    ));
    assert!(matches!(
        "rate=-3".parse::<ColumnMap>(),
        Err(IoError::BadOption { .. })
    ));
    let opts = ReadOptions {
        columns: Some("emg=nope".parse().unwrap()),
        ..ReadOptions::default()
    };
    let e = read_recording(&p, &opts).unwrap_err();
    assert!(
        matches!(e, IoError::Missing { .. }) && e.to_string().contains("nope"),
        "{e}"
    );
}

#[test]
fn generic_csv_bad_rows() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.csv");
    std::fs::write(&p, "time,emg1,label\n0,1,rest\n0.005,2,wiggle\n").unwrap();
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::Syntax { line: 3, .. }), "{e}");
    assert!(e.to_string().contains("wiggle"));
    std::fs::write(&p, "time,emg1,label\n0,1,rest\n0.005,x,rest\n").unwrap();
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::NotNumeric { line: 3, .. }), "{e}");
    std::fs::write(&p, "time,emg1,label\n0,1,rest\n0.005,2\n").unwrap();
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            IoError::ColumnCount {
                line: 3,
                expected: 3,
                got: 2,
                ..
            }
        ),
        "{e}"
    );
    std::fs::write(&p, "time,emg1\n0,1\n0.005,nan\n").unwrap();
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::NonFinite { line: 3, .. }), "{e}");
    std::fs::write(&p, "time,emg1\n").unwrap();
    assert!(matches!(
        read_recording(&p, &ReadOptions::default()),
        Err(IoError::Empty { .. })
    ));
}

#[test]
fn recordings_are_sorted_stably() {
    let ds = read_path(
        &data_path("myo-armband-dataset/PreTrainingDataset/Female0"),
        &ReadOptions::default(),
    )
    .unwrap();
    let keys: Vec<_> = ds
        .recordings
        .iter()
        .map(|r| {
            (
                r.meta.subject.clone(),
                r.meta.session.clone(),
                r.meta.task.clone(),
                r.meta.cycle,
            )
        })
        .collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(keys, sorted);
    assert_eq!(ds.recordings.len(), 28);
    let json = serde_json::to_value(wristemg_io::inspect::summarize(&ds)).unwrap();
    for k in [
        "format",
        "root",
        "subjects",
        "n_recordings",
        "recordings",
        "tasks",
        "hands",
        "sessions",
        "label_counts",
        "quirks",
    ] {
        assert!(json.get(k).is_some(), "{k}");
    }
    let r0 = &json["recordings"][0];
    for k in [
        "path",
        "subject",
        "hand",
        "session",
        "task",
        "cycle",
        "samples",
        "channels",
        "duration_s",
        "rate_hz",
        "effective_rate_hz",
        "has_force",
        "force_unit",
        "repeated_rows",
        "clipped",
        "gaps",
        "nan",
        "labels",
        "quirks",
    ] {
        assert!(r0.get(k).is_some(), "{k}");
    }
    assert_eq!(r0["effective_rate_hz"], 200.0);
    assert_eq!(json["n_recordings"], 28);
}

fn arb_recording() -> impl Strategy<Value = Recording> {
    (1usize..4, 0usize..20, any::<bool>(), any::<bool>()).prop_flat_map(
        |(ch, n, with_time, with_labels)| {
            (
                proptest::collection::vec(
                    any::<f64>().prop_filter("finite", |v| v.is_finite()),
                    ch * n,
                ),
                proptest::collection::vec(-1e6f64..1e6, n),
                proptest::collection::vec(proptest::option::of(0u8..7), n),
            )
                .prop_map(move |(data, t, g)| {
                    let mut r =
                        Recording::new(Meta::default(), 200.0, Signals::new(ch, data).unwrap());
                    if with_time {
                        r.time_s = Some(t);
                    }
                    if with_labels {
                        r.labels.gesture = Some(
                            g.into_iter()
                                .map(|c| c.and_then(Gesture::from_code))
                                .collect(),
                        );
                        r.labels.source = LabelSource::Stored;
                    }
                    r
                })
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn wemg_round_trip_is_exact(rec in arb_recording()) {
        let bytes = wemg::to_bytes(&rec).unwrap();
        let back = wemg::parse(Path::new("p.wemg"), &bytes, true).unwrap();
        prop_assert_eq!(back, rec);
    }

    #[test]
    fn parsers_never_panic_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let p = Path::new("fuzz");
        let opts = ReadOptions::default();
        let _ = mat::parse(p, &bytes);
        let _ = pilot::parse(p, &bytes, &opts);
        let _ = generic::parse(p, &bytes, &opts);
        let _ = wemg::parse(p, &bytes, true);
        let _ = wristemg_io::myo::parse(Path::new("classe_1.dat"), &bytes);
    }

    #[test]
    fn mat_parser_never_panics_on_damaged_real_files(
        cut in 0usize..4000, flips in proptest::collection::vec((128usize..4000, any::<u8>()), 0..6)
    ) {
        let mut b = std::fs::read(data_path("grip-force/recording_force_v5.mat")).unwrap();
        b.truncate(cut.max(128).min(b.len()));
        for (i, v) in flips {
            if i < b.len() { b[i] = v; }
        }
        let _ = mat::parse(Path::new("d.mat"), &b);
        let _ = mat::parse_recording(Path::new("d.mat"), &b, &ReadOptions::default());
    }

    #[test]
    fn mat_parser_never_panics_with_a_valid_header(body in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut b = format!("{:<116}", "MATLAB 5.0 MAT-file").into_bytes();
        b.extend([0u8; 8]);
        b.extend([0, 1, b'I', b'M']);
        b.extend(body);
        let _ = mat::parse_recording(Path::new("h.mat"), &b, &ReadOptions::default());
    }
}
