//! The readers on the real data sets in `shared/data` (these tests fail if the data is missing).

use std::collections::BTreeMap;
use wristemg_core::testing::data_path;
use wristemg_core::{EmgUnit, Gesture, Hand, LabelSource, Phase};
use wristemg_io::{ReadOptions, inspect, read_path};

#[test]
fn pilot_six_subjects_six_tasks() {
    let root = data_path("wrist-effort-pilot");
    let ds = read_path(&root, &ReadOptions::default()).unwrap();
    assert_eq!(ds.format, "pilot-csv");
    assert_eq!(ds.recordings.len(), 36);
    assert_eq!(ds.subjects(), vec!["P0", "P1", "P2", "P3", "P4", "P5"]);
    let mut per_subject: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for r in &ds.recordings {
        per_subject
            .entry(&r.meta.subject)
            .or_default()
            .push(&r.meta.task);
        assert_eq!(r.meta.hand, Hand::Right);
        assert_eq!(r.channels(), 8);
        assert_eq!(r.imu.as_ref().unwrap().names.len(), 10);
        assert!(r.meta.extra["start_time"].starts_with("2022-11-07T"));
        assert_eq!(r.labels.source, LabelSource::ProtocolTiming);
        r.validate().unwrap();
    }
    for tasks in per_subject.values() {
        // sorted by task within a subject
        assert_eq!(
            tasks,
            &[
                "dynamic",
                "extension",
                "flexion",
                "mvcext",
                "mvcflex",
                "neutral"
            ]
        );
    }
    // The line count of each file minus header and final empty row.
    let p1 = ds
        .recordings
        .iter()
        .find(|r| r.meta.subject == "P1" && r.meta.task == "mvcflex")
        .unwrap();
    assert_eq!(p1.len(), 1625 - 2);
    assert_eq!(p1.emg.row(0), &[-8.0, 3.0, 4.0, 4.0, 3.0, 2.0, 7.0, 1.0]);
    assert_eq!(p1.time_s.as_ref().unwrap()[0], 0.00171781);
    let last = p1.len() - 1;
    assert_eq!(p1.time_s.as_ref().unwrap()[last], 17.93305397);
    // thirds: rest / hold / relax
    let n = p1.len();
    let ph = p1.labels.phase.as_ref().unwrap();
    assert_eq!(ph[n / 3 - 1], Some(Phase::Rest));
    assert_eq!(ph[n / 3], Some(Phase::Hold));
    assert_eq!(p1.gesture_at(n / 2), Some(Gesture::WristFlexion));
    assert_eq!(ph[n - 1], Some(Phase::Relax));

    let s = inspect::summarize(&ds);
    assert_eq!(s.n_recordings, 36);
    assert_eq!(s.tasks.len(), 6);
    eprintln!("pilot repeated rows overall {:.4}", s.repeated_rows);
    assert!(
        (0.17..0.27).contains(&s.repeated_rows),
        "{}",
        s.repeated_rows
    );
    for r in &s.recordings {
        assert!(
            (85.0..=105.0).contains(&r.effective_rate_hz),
            "{} {}",
            r.path,
            r.effective_rate_hz
        );
        assert!(r.repeated_rows > 0.0 && r.repeated_rows < 0.6);
        assert_eq!(r.rate_hz, 100.0);
        assert!(r.clipped < 0.01);
    }
    let effs: Vec<f64> = s.recordings.iter().map(|r| r.effective_rate_hz).collect();
    eprintln!(
        "pilot effective rates {:.1}..{:.1}",
        effs.iter().cloned().fold(f64::INFINITY, f64::min),
        effs.iter().cloned().fold(0.0, f64::max)
    );
    eprintln!("{s}");
}

#[test]
fn pilot_drop_repeated() {
    let root = data_path("wrist-effort-pilot/P1");
    let all = read_path(&root, &ReadOptions::default()).unwrap();
    let opts = ReadOptions {
        drop_repeated: true,
        ..ReadOptions::default()
    };
    let dropped = read_path(&root, &opts).unwrap();
    let s = inspect::summarize(&dropped);
    assert_eq!(s.repeated_rows, 0.0);
    for (a, b) in all.recordings.iter().zip(&dropped.recordings) {
        assert!(b.len() < a.len());
        assert!(b.quirks.iter().any(|q| q.kind == "dropped_repeated_rows"));
        assert_eq!(b.time_s.as_ref().unwrap().len(), b.len());
        b.validate().unwrap();
    }
}

#[test]
fn myo_dataset_616_recordings() {
    let root = data_path("myo-armband-dataset");
    let t = std::time::Instant::now();
    let ds = read_path(&root, &ReadOptions::default()).unwrap();
    eprintln!("myo read in {:?}", t.elapsed());
    assert_eq!(ds.format, "myo-dat");
    assert_eq!(ds.subjects().len(), 22);
    assert_eq!(ds.recordings.len(), 616);
    for subject in ds.subjects() {
        let rs: Vec<_> = ds.of_subject(&subject).collect();
        assert_eq!(rs.len(), 28, "{subject}");
        let mut per_gesture: BTreeMap<String, Vec<u32>> = BTreeMap::new();
        for r in &rs {
            per_gesture
                .entry(r.meta.task.clone())
                .or_default()
                .push(r.meta.cycle.unwrap());
            assert_eq!(r.meta.session, "training0");
            assert_eq!(r.rate_hz, 200.0);
            assert!(r.meta.extra.contains_key("sex"));
            assert!(r.len() > 500);
            let g = r.gesture_at(0).unwrap();
            assert_eq!(g.name(), r.meta.task);
            assert_eq!(r.labels.source, LabelSource::FileName);
        }
        assert_eq!(per_gesture.len(), 7);
        for cycles in per_gesture.values() {
            assert_eq!(cycles, &[0, 1, 2, 3]);
        }
    }
    // Male1's experiment.csv has an empty Age row: tolerated and reported.
    let with_age = ds
        .recordings
        .iter()
        .filter(|r| r.meta.extra.contains_key("age"))
        .count();
    assert_eq!(with_age, 21 * 28);
    let male1 = ds.of_subject("Male1").next().unwrap();
    assert!(
        male1
            .quirks
            .iter()
            .any(|q| q.kind == "odd_metadata_row" && q.detail.contains("Age"))
    );
    let male0: Vec<_> = ds.of_subject("Male0").collect();
    assert_eq!(male0[0].meta.extra["sex"], "M");
    assert_eq!(male0[0].meta.extra["age"], "23");
    assert_eq!(male0[0].meta.extra["circumference"], "18");
    // classe_0.dat of Male0 is 15936 bytes = 996 samples
    let c0 = male0
        .iter()
        .find(|r| r.meta.extra["class_index"] == "0")
        .unwrap();
    assert_eq!(c0.len(), 15936 / 16);
    let s = inspect::summarize(&ds);
    assert_eq!(s.label_counts.len(), 7);
    let maxclip = s.recordings.iter().map(|r| r.clipped).fold(0.0, f64::max);
    eprintln!("myo max clipping {maxclip:.4}");
    assert!(maxclip > 0.0 && maxclip < 0.2);
    // many recordings: the table has one line per subject
    let text = s.to_string();
    eprintln!("{text}");
    assert!(
        text.lines()
            .filter(|l| l.starts_with("Male") || l.starts_with("Female"))
            .count()
            >= 22
    );
    assert!(text.contains("total: 616 recordings"));
}

#[test]
fn grip_force_eight_files_all_with_force() {
    let root = data_path("grip-force");
    let ds = read_path(&root, &ReadOptions::default()).unwrap();
    assert_eq!(ds.format, "mat");
    assert_eq!(ds.recordings.len(), 8);
    assert!(ds.quirks.iter().all(|q| q.kind != "duplicate_file"));
    let mut skipped = 0;
    for r in &ds.recordings {
        assert_eq!(r.channels(), 8, "{}", r.meta.source.display());
        assert_eq!(r.force.len(), 1);
        assert_eq!(r.force[0].values.len(), r.len());
        assert_eq!(r.meta.task, "grip");
        assert_eq!(r.rate_hz, 200.0);
        let fractional =
            ["v1", "v3", "v4"].contains(&r.meta.subject.as_str()) && r.meta.session == "1";
        // Every file comes out in Myo counts; those stored as fractions were scaled by 128.
        assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
        assert_eq!(
            r.meta.extra["emg_conversion"] != "none",
            fractional,
            "{}",
            r.meta.source.display()
        );
        assert_eq!(
            r.force[0].unit,
            if fractional { "fraction" } else { "counts" }
        );
        skipped += r
            .quirks
            .iter()
            .filter(|q| q.kind == "skipped_element")
            .count();
        eprintln!(
            "{} {} {} {:?}",
            r.meta.subject,
            r.meta.session,
            r.len(),
            r.quirks
        );
    }
    assert!(
        skipped >= 5,
        "the class objects of v1, v2, v3, v4, v6 are reported"
    );
    let v32 = ds
        .recordings
        .iter()
        .find(|r| r.meta.subject == "v3" && r.meta.session == "2")
        .unwrap();
    assert_eq!(v32.len(), 20900);
    assert_eq!(v32.emg.row(0)[0], -13.0);
    let v1 = ds
        .recordings
        .iter()
        .find(|r| r.meta.subject == "v1")
        .unwrap();
    assert_eq!(v1.len(), 8803);
    // MATLAB is column-major: the first values stored are channel 1's first samples.
    // Stored as -0.0390625 = -5/128 of full scale: -5 Myo counts.
    assert_eq!(&v1.emg.channel_vec(0)[..2], &[0.0, -5.0]);
    assert_eq!(v1.emg.row(0)[0], 0.0);
    assert!(v1.quirks.iter().any(|q| q.detail.contains("datalogs")));
    let s = inspect::summarize(&ds);
    assert!(s.recordings.iter().all(|r| r.has_force));
}
