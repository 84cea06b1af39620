//! The cross-data-set transfer scheme (`study --cv transfer`): on simulated data, the
//! shared classes are matched by name, the test subject's calibration part (the first
//! seconds of each static hold) is never tested on, the training side is never tested,
//! and bad pairs of data sets are refused with messages that say why; on real data
//! (three Myo data-set subjects, one pilot participant), the scheme runs and reports what
//! it used.

use std::collections::BTreeSet;
use wristemg_core::{Dataset, Gesture, LabelSource, Meta, Recording, Signals};
use wristemg_pipeline::config::Pipeline;
use wristemg_pipeline::study::calibrated::calibration_split;
use wristemg_pipeline::{
    ChainConfig, ChannelSet, Metric, SchemeName, SchemeSpec, Selection, StudyData, StudyOptions,
    Task, TransferSpec, UserCalibration, merge_for_transfer, run_study,
};
use wristemg_testkit::data::read_dataset;

const CH: usize = 4;

/// Per-channel amplitude of each class (radial deviation and hand open only on one side).
fn pattern(g: Gesture) -> [f64; CH] {
    match g {
        Gesture::Neutral => [1.0, 1.0, 1.0, 1.0],
        Gesture::WristFlexion => [8.0, 2.0, 1.0, 6.0],
        Gesture::WristExtension => [2.0, 9.0, 7.0, 1.0],
        _ => [5.0, 5.0, 5.0, 5.0],
    }
}

struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) as f64 / (1u64 << 31) as f64) - 0.5
    }
}

/// A recording whose sample `i` is of class `label(i)`, with gain `gain`.
#[allow(clippy::too_many_arguments)]
fn recording(
    noise: &mut Noise,
    subject: &str,
    task: &str,
    cycle: Option<u32>,
    format: &str,
    rate: f64,
    n: usize,
    gain: f64,
    label: impl Fn(usize) -> Gesture,
) -> Recording {
    let mut data = Vec::with_capacity(n * CH);
    for i in 0..n {
        let p = pattern(label(i));
        for a in p {
            data.push(gain * a * 20.0 * noise.next());
        }
    }
    let mut r = Recording::new(
        Meta {
            subject: subject.into(),
            task: task.into(),
            cycle,
            format: format.into(),
            ..Meta::default()
        },
        rate,
        Signals::new(CH, data).unwrap(),
    );
    r.labels.gesture = Some((0..n).map(|i| Some(label(i))).collect());
    r.labels.source = LabelSource::Stored;
    r
}

/// Myo-data-set-like: three subjects, three cycles of four gestures, 5 s at 200 Hz.
fn train_side() -> Dataset {
    let mut noise = Noise(7);
    let mut recs = Vec::new();
    for s in ["A", "B", "C"] {
        for cycle in 0..3 {
            for g in [
                Gesture::Neutral,
                Gesture::RadialDeviation,
                Gesture::WristFlexion,
                Gesture::WristExtension,
            ] {
                recs.push(recording(
                    &mut noise,
                    s,
                    g.name(),
                    Some(cycle),
                    "myo-dat",
                    200.0,
                    1000,
                    1.0,
                    |_| g,
                ));
            }
        }
    }
    Dataset {
        recordings: recs,
        ..Dataset::default()
    }
}

/// Pilot-like at `rate`: two participants, 10 s static holds, a 25 s dynamic task in
/// fifths, an MVC recording and a hand-open recording (a class the training lacks).
fn test_side(rate: f64) -> Dataset {
    let mut noise = Noise(99);
    let mut recs = Vec::new();
    let n = (10.0 * rate) as usize;
    for s in ["P1", "P2"] {
        for (task, g) in [
            ("neutral", Gesture::Neutral),
            ("flexion", Gesture::WristFlexion),
            ("extension", Gesture::WristExtension),
            ("handopen", Gesture::HandOpen),
        ] {
            recs.push(recording(
                &mut noise,
                s,
                task,
                None,
                "pilot-csv",
                rate,
                n,
                1.5,
                |_| g,
            ));
        }
        let m = (25.0 * rate) as usize;
        let fifths = [
            Gesture::Neutral,
            Gesture::WristFlexion,
            Gesture::Neutral,
            Gesture::WristExtension,
            Gesture::Neutral,
        ];
        recs.push(recording(
            &mut noise,
            s,
            "dynamic",
            None,
            "pilot-csv",
            rate,
            m,
            1.5,
            |i| fifths[5 * i / m],
        ));
        recs.push(recording(
            &mut noise,
            s,
            "mvcflex",
            None,
            "pilot-csv",
            rate,
            n,
            3.0,
            |_| Gesture::WristFlexion,
        ));
    }
    Dataset {
        recordings: recs,
        ..Dataset::default()
    }
}

fn gr() -> Selection {
    Selection {
        task: Some(Task::Gr),
        ..Selection::default()
    }
}

fn options(cfg: &ChainConfig, spec: &TransferSpec, cal: Option<UserCalibration>) -> StudyOptions {
    let mut scheme = SchemeSpec::new(SchemeName::Transfer, cfg, 0, &[], &[]).unwrap();
    scheme.transfer = Some(spec.clone());
    scheme.calibration = cal;
    StudyOptions {
        task: Task::Gr,
        scheme,
        counts: vec![CH],
        fixed: vec![],
        exhaustive: false,
    }
}

fn instances_of(data: &StudyData, subject: &str) -> Vec<usize> {
    (0..data.instances.len())
        .filter(|&i| &*data.preps[data.instances[i].prep].subject == subject)
        .collect()
}

#[test]
fn classes_are_matched_by_name_and_the_calibration_part_is_never_tested() {
    let cfg = ChainConfig::reference();
    let (merged, spec) =
        merge_for_transfer(train_side(), test_side(100.0), "sim-myo", "sim-pilot").unwrap();
    assert_eq!(
        spec.classes,
        vec![
            Gesture::Neutral,
            Gesture::WristFlexion,
            Gesture::WristExtension
        ]
    );
    assert_eq!(spec.train_only, vec![Gesture::RadialDeviation]);
    assert_eq!(spec.test_only, vec![Gesture::HandOpen]);
    assert_eq!(spec.mvc_left_out, (0, 2));
    assert_eq!(spec.test_subjects, vec!["P1".to_string(), "P2".to_string()]);
    let d = spec.describe();
    for w in [
        "neutral, wrist_flexion, wrist_extension",
        "radial_deviation",
        "hand_open",
    ] {
        assert!(d.contains(w), "{d}");
    }
    // 3 x 9 training recordings of shared classes, 2 x 4 test recordings (no MVC, no hand
    // open).
    assert_eq!(merged.recordings.len(), 27 + 8);
    assert!(merged.recordings.iter().all(|r| r.meta.task != "mvcflex"
        && r.meta.task != "handopen"
        && r.meta.task != "radial_deviation"));
    let data = StudyData::build(&merged, &cfg, &gr()).unwrap();
    let codes: BTreeSet<u8> = data.instances.iter().map(|i| i.class).collect();
    assert_eq!(
        codes,
        spec.classes
            .iter()
            .map(|g| g.code())
            .collect::<BTreeSet<u8>>()
    );
    // Stride 2 on the training side (Myo data-set files), 1 on the test side.
    for (p, &st) in data.preps.iter().zip(&data.strides) {
        assert_eq!(
            st,
            if &*p.subject == "P1" || &*p.subject == "P2" {
                1
            } else {
                2
            }
        );
        assert_eq!(p.rate_hz, 100.0, "both sides at the chain's 100 Hz");
    }

    let seconds = 2.0;
    let window = cfg.features.window;
    let mine = instances_of(&data, "P1");
    let (cal, test) = calibration_split(&data, &mine, seconds).unwrap();
    let task_of = |i: usize| data.preps[data.instances[i].prep].task.to_string();
    let edge = (seconds * 100.0) as usize;
    assert!(!cal.is_empty() && !test.is_empty());
    for &i in &cal {
        let t = task_of(i);
        assert_ne!(t, "dynamic", "the calibration comes from static holds only");
        assert!(
            data.instances[i].pos < edge,
            "calibration window inside the first 2 s"
        );
    }
    let cal_set: BTreeSet<usize> = cal.iter().copied().collect();
    let mut dynamic_tested = 0;
    for &i in &test {
        assert!(!cal_set.contains(&i));
        let pos = data.instances[i].pos;
        if task_of(i) == "dynamic" {
            dynamic_tested += 1;
        } else {
            assert!(
                pos + 1 - window >= edge,
                "test instance at {pos} of {} reads samples of the calibration part",
                task_of(i)
            );
        }
    }
    let dynamic_all = mine.iter().filter(|&&i| task_of(i) == "dynamic").count();
    assert_eq!(dynamic_tested, dynamic_all, "the dynamic task is all test");
    // What is used for neither: the windows straddling the 2 s of each of the 3 holds.
    assert_eq!(mine.len() - cal.len() - test.len(), 3 * (window - 1));
    // A training subject's calibration part comes from its first cycle.
    let a = instances_of(&data, "A");
    let (acal, arest) = calibration_split(&data, &a, seconds).unwrap();
    assert!(acal.iter().all(|&i| {
        data.preps[data.instances[i].prep].cycle == Some(0) && data.instances[i].pos < edge
    }));
    assert!(
        arest
            .iter()
            .all(|&i| data.preps[data.instances[i].prep].cycle != Some(0))
    );

    // The study: only the test side is scored, on exactly the split's test instances.
    for steps in ["none", "rotate,norm"] {
        let uc = UserCalibration::parse(seconds, steps).unwrap();
        let r = run_study(&cfg, &data, &options(&cfg, &spec, Some(uc))).unwrap();
        assert_eq!(r.cv, format!("transfer+cal2s[{steps}]"));
        assert!(r.leakage_free);
        let subjects: Vec<&str> = r.per_subject.iter().map(|s| s.subject.as_str()).collect();
        assert_eq!(subjects, ["P1", "P2"]);
        for s in &r.per_subject {
            let (c, t) =
                calibration_split(&data, &instances_of(&data, &s.subject), seconds).unwrap();
            assert_eq!(s.instances, t.len(), "{steps} {}", s.subject);
            let info = s.calibration.as_ref().expect("calibration info");
            assert_eq!(info["calibration_instances"], c.len(), "{steps}");
            let Metric::Accuracy(acc) = s.by_set[&ChannelSet::TopK(CH)] else {
                panic!("GR gives accuracy")
            };
            assert!(acc > 0.9, "{steps} {}: {acc}", s.subject);
        }
    }
    // Without calibration, every instance of each test subject is tested.
    let r = run_study(&cfg, &data, &options(&cfg, &spec, None)).unwrap();
    assert_eq!(r.cv, "transfer");
    for s in &r.per_subject {
        assert_eq!(s.instances, instances_of(&data, &s.subject).len());
    }
    assert_eq!(r.per_subject.len(), 2);
}

#[test]
fn unmatched_classes_shared_subjects_and_different_rates_are_refused() {
    // Only neutral on the test side: one shared class.
    let mut one = test_side(100.0);
    one.recordings.retain(|r| r.meta.task == "neutral");
    let e = merge_for_transfer(train_side(), one, "sim-myo", "sim-pilot")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sim-pilot holds neutral")
            && e.contains("radial_deviation")
            && e.contains("at least two"),
        "{e}"
    );
    // The test side without gesture labels (MVC recordings only are left out).
    let mut mvc = test_side(100.0);
    mvc.recordings.retain(|r| r.meta.task.starts_with("mvc"));
    let e = merge_for_transfer(train_side(), mvc, "sim-myo", "sim-pilot")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no gesture labels"), "{e}");
    // The same data set on both sides.
    let e = merge_for_transfer(train_side(), train_side(), "x", "y")
        .unwrap_err()
        .to_string();
    assert!(e.contains("subject 'A' is in both"), "{e}");
    // An empty test data set.
    let e = merge_for_transfer(train_side(), Dataset::default(), "x", "empty")
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty has no recordings"), "{e}");
    // The test side at 50 Hz reaches the chain at 50 Hz, the training side at 100 Hz.
    let cfg = ChainConfig::reference();
    let (merged, mut spec) = merge_for_transfer(train_side(), test_side(50.0), "a", "b").unwrap();
    let data = StudyData::build(&merged, &cfg, &gr()).unwrap();
    let e = run_study(&cfg, &data, &options(&cfg, &spec, None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("100 Hz") && e.contains("50 Hz"), "{e}");
    spec.allow_rate_mismatch = true;
    let r = run_study(&cfg, &data, &options(&cfg, &spec, None)).unwrap();
    assert_eq!(r.per_subject.len(), 2, "allowed, it runs");
    // The transfer scheme without its test data set, and a test data set under loso.
    let mut o = options(&cfg, &spec, None);
    o.scheme.transfer = None;
    let e = run_study(&cfg, &data, &o).unwrap_err().to_string();
    assert!(e.contains("test data set"), "{e}");
    let mut o = options(&cfg, &spec, None);
    o.scheme.name = SchemeName::Loso;
    let e = run_study(&cfg, &data, &o).unwrap_err().to_string();
    assert!(e.contains("loso") && e.contains("transfer"), "{e}");
}

/// Real data, kept small: three Myo data-set subjects (every 4th instance) to the pilot's
/// P1, the paper's chain and `best` at 100 Hz, with and without the calibration.
#[test]
fn real_myo_subjects_transfer_to_pilot_p1() {
    let mut train = Dataset::default();
    for s in ["Female1", "Male0", "Male2"] {
        let d = read_dataset(&format!("myo-armband-dataset/PreTrainingDataset/{s}"));
        train.recordings.extend(d.recordings);
    }
    let test = read_dataset("wrist-effort-pilot/P1");
    let (merged, spec) = merge_for_transfer(train, test, "myo", "pilot/P1").unwrap();
    assert_eq!(
        spec.classes,
        vec![
            Gesture::Neutral,
            Gesture::WristFlexion,
            Gesture::WristExtension
        ]
    );
    assert_eq!(spec.test_subjects, vec!["P1".to_string()]);
    assert_eq!(spec.mvc_left_out, (0, 2), "P1's mvcflex and mvcext");
    let sel = Selection {
        task: Some(Task::Gr),
        instance_stride: Some(4),
        ..Selection::default()
    };
    let mut best = Pipeline::BEST.config();
    best.preprocess.target_rate_hz = 100.0;
    best.features.window = 40;
    let mut all = Vec::new();
    for (name, cfg, steps) in [
        ("paper", ChainConfig::reference(), "rotate,norm"),
        ("best@100", best, "norm,adapt=0.5"),
    ] {
        let data = StudyData::build(&merged, &cfg, &sel).unwrap();
        let mut accs = Vec::new();
        for cal in [None, Some(UserCalibration::parse(2.0, steps).unwrap())] {
            let r = run_study(&cfg, &data, &options(&cfg, &spec, cal.clone())).unwrap();
            assert_eq!(r.per_subject.len(), 1);
            assert_eq!(r.per_subject[0].subject, "P1");
            let Metric::Accuracy(a) = r.mean_by_k[&CH] else {
                panic!("GR gives accuracy")
            };
            accs.push(a);
        }
        eprintln!("{name}: transfer {:.3}, calibrated {:.3}", accs[0], accs[1]);
        all.push(accs);
    }
    // Three classes, chance about a third. Measured (4 channels, stride 4): paper 0.835
    // without and 0.890 with the calibration; best at 100 Hz 0.481 without (three Myo
    // subjects are few for its raw-count features) and 0.856 with norm,adapt=0.5: the
    // calibration must lift it.
    assert!(all[0].iter().all(|&a| a > 0.75), "paper {:?}", all[0]);
    assert!(all[1][1] > all[1][0] + 0.1, "best@100 {:?}", all[1]);
}
