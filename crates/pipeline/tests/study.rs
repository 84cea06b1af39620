//! The channel study on subsets of the real data: accuracies against the reference table,
//! FE on grip-force recordings, the `tasks` scheme, determinism, and the leakage rules
//! (no window spans a train/test boundary under `blocked`; normalisation constants and the
//! mRMR ranking see the training part only).
//!
//! Reference (the table, pilot P0-P5, 3 postures, mean over 6 subjects, mRMR top-k):
//! shuffled5 k=1 85.8, k=3 96.6; blocked5 k=1 75.9, k=3 91.4. The full
//! `wristemg study --task gr wrist-effort-pilot` run gave 85.4/96.6 and 75.9/91.4 when these
//! tests were written; here only P1 and P2 run, and their per-subject numbers measured then
//! are pinned with a tolerance a real regression would break.

use std::collections::BTreeMap;
use std::sync::OnceLock;
use wristemg_core::Dataset;
use wristemg_learn::{CvScheme, Fold};
use wristemg_pipeline::steps::{features, rank};
use wristemg_pipeline::{
    ChainConfig, ChannelSet, Metric, NormSource, SchemeSpec, Selection, StudyData, StudyOptions,
    StudyResult, Task, run_study,
};
use wristemg_testkit::data::read_dataset;

/// P1 and P2 of the pilot (read once per test binary).
fn pilot12() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| {
        let mut a = read_dataset("wrist-effort-pilot/P1");
        let b = read_dataset("wrist-effort-pilot/P2");
        a.recordings.extend(b.recordings);
        a
    })
}

fn gr_selection() -> Selection {
    Selection {
        task: Some(Task::Gr),
        ..Selection::default()
    }
}

fn pilot12_gr() -> &'static StudyData {
    static D: OnceLock<StudyData> = OnceLock::new();
    D.get_or_init(|| {
        StudyData::build(pilot12(), &ChainConfig::reference(), &gr_selection()).unwrap()
    })
}

fn scheme(name: &str, cfg: &ChainConfig) -> SchemeSpec {
    SchemeSpec::parse(name, cfg, 0, &[], &[]).unwrap()
}

fn gr_study(cfg: &ChainConfig, data: &StudyData, cv: &str) -> StudyResult {
    let opts = StudyOptions {
        task: Task::Gr,
        scheme: scheme(cv, cfg),
        counts: vec![1, 3],
        fixed: vec![],
        exhaustive: false,
    };
    run_study(cfg, data, &opts).unwrap()
}

fn acc(m: &Metric) -> f64 {
    match m {
        Metric::Accuracy(a) => 100.0 * a,
        other => panic!("accuracy expected, got {other:?}"),
    }
}

fn per_subject(r: &StudyResult) -> BTreeMap<(String, String), f64> {
    let mut out = BTreeMap::new();
    for s in &r.per_subject {
        for (k, m) in &s.by_set {
            out.insert((s.subject.clone(), k.label()), acc(m));
        }
    }
    out
}

/// The GR study of P1+P2 under `cv` with top-1 and top-3, computed once per test binary.
fn pilot12_result(cv: &'static str) -> &'static StudyResult {
    static SH: OnceLock<StudyResult> = OnceLock::new();
    static BL: OnceLock<StudyResult> = OnceLock::new();
    let cell = match cv {
        "shuffled5" => &SH,
        "blocked5" => &BL,
        _ => unreachable!(),
    };
    cell.get_or_init(|| gr_study(&ChainConfig::reference(), pilot12_gr(), cv))
}

/// Per-subject accuracy (%) of P1 and P2 measured with the full six-subject run (each
/// subject's folds, constants and ranking are its own, so a subset gives the same numbers):
/// (scheme, subject, k, accuracy).
const PINNED: [(&str, &str, &str, f64); 8] = [
    ("shuffled5", "P1", "1", 92.68),
    ("shuffled5", "P1", "3", 96.78),
    ("shuffled5", "P2", "1", 91.83),
    ("shuffled5", "P2", "3", 97.77),
    ("blocked5", "P1", "1", 88.72),
    ("blocked5", "P1", "3", 93.42),
    ("blocked5", "P2", "1", 87.85),
    ("blocked5", "P2", "3", 93.90),
];

#[test]
fn pilot_p1_p2_gr_accuracies_match_the_reference_run() {
    let data = pilot12_gr();
    assert_eq!(data.subjects(), vec!["P1", "P2"]);
    // The MVC files normalise; the other four tasks give instances.
    assert_eq!(data.mvc.values().map(Vec::len).sum::<usize>(), 4);
    assert_eq!(data.preps.len(), 8);
    assert_eq!(data.stride, 1);
    for cv in ["shuffled5", "blocked5"] {
        let r = pilot12_result(cv);
        assert_eq!(r.cv, cv);
        assert_eq!(r.data.normalisation, "mvc recordings");
        assert_eq!(r.leakage_free, cv == "blocked5");
        let ps = per_subject(r);
        eprintln!("{cv}: mean {:?}, per subject {ps:?}", r.mean_by_k);
        for &(scheme, subject, k, want) in PINNED.iter().filter(|p| p.0 == cv) {
            let got = ps[&(subject.to_string(), k.to_string())];
            assert!(
                (got - want).abs() <= 1.0,
                "{scheme} {subject} k={k}: {got:.2} %, pinned {want:.2} %"
            );
        }
        // Three channels beat one for both subjects.
        for s in ["P1", "P2"] {
            assert!(ps[&(s.into(), "3".into())] > ps[&(s.into(), "1".into())] + 2.0);
        }
        // The mean is the mean of the two subjects.
        for k in ["1", "3"] {
            let mean = (ps[&("P1".into(), k.into())] + ps[&("P2".into(), k.into())]) / 2.0;
            assert!((acc(&r.mean_by_k[&k.parse::<usize>().unwrap()]) - mean).abs() < 1e-9);
        }
    }
    // Shuffled folds leak neighbouring windows: optimistic against blocked, as in the
    // reference table (85.8 vs 75.9 at k=1).
    let sh = per_subject(pilot12_result("shuffled5"));
    let bl = per_subject(pilot12_result("blocked5"));
    for (key, b) in &bl {
        assert!(sh[key] > *b, "{key:?}: shuffled {} <= blocked {b}", sh[key]);
    }
}

#[test]
fn study_is_deterministic() {
    let cfg = ChainConfig::reference();
    let again = gr_study(&cfg, pilot12_gr(), "shuffled5");
    let first = pilot12_result("shuffled5");
    assert_eq!(
        serde_json::to_string(first).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
    // The seed does reach the folds.
    let info = &pilot12_gr().info(0..pilot12_gr().instances.len());
    let f0 = scheme("shuffled5", &cfg).scheme.folds(info).unwrap();
    let f1 = SchemeSpec::parse("shuffled5", &cfg, 1, &[], &[])
        .unwrap()
        .scheme
        .folds(info)
        .unwrap();
    assert_eq!(f0, scheme("shuffled5", &cfg).scheme.folds(info).unwrap());
    assert_ne!(f0, f1);
}

#[test]
fn grip_force_fe() {
    let cfg = ChainConfig::reference();
    let mut ds = read_dataset("grip-force/recording_force_v1.mat");
    ds.recordings
        .extend(read_dataset("grip-force/recording_force_v5.mat").recordings);
    let sel = Selection {
        task: Some(Task::Fe),
        ..Selection::default()
    };
    let data = StudyData::build(&ds, &cfg, &sel).unwrap();
    assert_eq!(data.subjects(), vec!["v1", "v5"]);
    assert_eq!(data.rate_hz, 200.0);
    // Normalised force: minimum 0, 95th percentile 1, per recording.
    for p in 0..data.preps.len() {
        let mut f: Vec<f64> = data
            .instances
            .iter()
            .filter(|i| i.prep == p)
            .map(|i| i.force)
            .collect();
        let min = f.iter().copied().fold(f64::INFINITY, f64::min);
        let p95 = wristemg_dsp::percentile_in_place(&mut f, 95.0).unwrap();
        assert!((0.0..0.05).contains(&min), "recording {p}: min {min}");
        assert!((p95 - 1.0).abs() < 0.05, "recording {p}: p95 {p95}");
    }
    let run = |cv: &str| {
        let opts = StudyOptions {
            task: Task::Fe,
            scheme: scheme(cv, &cfg),
            counts: vec![1, 3],
            fixed: vec![],
            exhaustive: false,
        };
        run_study(&cfg, &data, &opts).unwrap()
    };
    let fe = |r: &StudyResult, s: &str, k: &str| -> (f64, f64, f64) {
        let sub = r.per_subject.iter().find(|x| x.subject == s).unwrap();
        match sub.by_set[&k.parse::<ChannelSet>().unwrap()] {
            Metric::Force { rmse, mdape, r2 } => (rmse, mdape, r2),
            m => panic!("force metric expected, got {m:?}"),
        }
    };
    let blocked = run("blocked5");
    let shuffled = run("shuffled5");
    assert_eq!(blocked.task, "fe");
    // Pinned (measured when written): blocked5 k=3 RMSE v1 0.154, v5 0.182; R^2 0.81 / 0.71.
    for (s, rmse_want, r2_min) in [("v1", 0.154, 0.75), ("v5", 0.182, 0.65)] {
        let (rmse, mdape, r2) = fe(&blocked, s, "3");
        eprintln!("FE blocked5 {s} k=3: rmse {rmse:.4} mdape {mdape:.2} r2 {r2:.3}");
        assert!((rmse - rmse_want).abs() < 0.02, "{s}: rmse {rmse}");
        assert!(r2 > r2_min, "{s}: r2 {r2}");
        assert!(mdape.is_finite() && mdape > 0.0);
        // Shuffled folds interpolate between neighbouring windows: lower error.
        let (rs, _, _) = fe(&shuffled, s, "3");
        assert!(rs < rmse, "{s}: shuffled rmse {rs} >= blocked {rmse}");
    }
}

#[test]
fn fe_without_force_is_a_clear_error() {
    let sel = Selection {
        task: Some(Task::Fe),
        ..Selection::default()
    };
    let err = StudyData::build(pilot12(), &ChainConfig::reference(), &sel)
        .unwrap_err()
        .to_string();
    assert!(err.contains("force"), "{err}");
}

#[test]
fn tasks_scheme_static_to_dynamic() {
    let cfg = ChainConfig::reference();
    let train: Vec<String> = ["neutral", "flexion", "extension"]
        .map(String::from)
        .to_vec();
    let test = vec!["dynamic".to_string()];
    let sel = Selection {
        task: Some(Task::Gr),
        tasks: Some(train.iter().chain(&test).cloned().collect()),
        ..Selection::default()
    };
    let data = StudyData::build(pilot12(), &cfg, &sel).unwrap();
    let spec = SchemeSpec::parse("tasks", &cfg, 0, &train, &test).unwrap();
    assert!(spec.leakage_free());
    // One fold per subject: every static instance trains, every dynamic instance tests.
    let folds = spec
        .scheme
        .folds(&data.info(0..data.instances.len()))
        .unwrap();
    assert_eq!(folds.len(), 1);
    assert!(
        folds[0]
            .train
            .iter()
            .all(|&i| *data.preps[data.instances[i].prep].task != *"dynamic")
    );
    assert!(
        folds[0]
            .test
            .iter()
            .all(|&i| *data.preps[data.instances[i].prep].task == *"dynamic")
    );
    assert_eq!(
        folds[0].train.len() + folds[0].test.len(),
        data.instances.len()
    );
    let opts = StudyOptions {
        task: Task::Gr,
        scheme: spec,
        counts: vec![1, 3],
        fixed: vec![],
        exhaustive: false,
    };
    let r = run_study(&cfg, &data, &opts).unwrap();
    let ps = per_subject(&r);
    eprintln!("tasks: {ps:?}");
    let dynamic = |s: &str| {
        data.instances
            .iter()
            .filter(|i| {
                let p = &data.preps[i.prep];
                &*p.subject == s && &*p.task == "dynamic"
            })
            .count()
    };
    for s in &r.per_subject {
        assert_eq!(
            s.instances,
            dynamic(&s.subject),
            "{}: tested = dynamic",
            s.subject
        );
    }
    // Pinned (measured when written): k=3 P1 87.9, P2 90.5; k=1 P1 48.0, P2 83.7. The
    // dynamic labels are the protocol's fifths, so transitions count as errors.
    for (s, k, want) in [
        ("P1", "3", 87.88),
        ("P2", "3", 90.55),
        ("P1", "1", 48.01),
        ("P2", "1", 83.66),
    ] {
        let got = ps[&(s.to_string(), k.to_string())];
        assert!(
            (got - want).abs() <= 1.5,
            "tasks {s} k={k}: {got:.2}, pinned {want}"
        );
    }
}

/// Smallest |p - q| over training positions p and test positions q of one recording, over
/// all folds and recordings; `None` when no recording has both.
fn closest_train_test(data: &StudyData, folds: &[Fold]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for f in folds {
        let mut test_pos: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for &i in &f.test {
            test_pos
                .entry(data.instances[i].prep)
                .or_default()
                .push(data.instances[i].pos);
        }
        for &i in &f.train {
            let Some(qs) = test_pos.get(&data.instances[i].prep) else {
                continue;
            };
            let p = data.instances[i].pos;
            let d = qs.iter().map(|&q| p.abs_diff(q)).min().unwrap();
            best = Some(best.map_or(d, |b: usize| b.min(d)));
        }
    }
    best
}

#[test]
fn blocked_folds_never_share_a_window_between_train_and_test() {
    let cfg = ChainConfig::reference();
    let data = pilot12_gr();
    let n = cfg.features.window;
    let blocked = scheme("blocked5", &cfg);
    assert_eq!(
        blocked.scheme,
        CvScheme::Blocked {
            k: 5,
            purge: n + 50
        }
    );
    let folds = blocked
        .scheme
        .folds(&data.info(0..data.instances.len()))
        .unwrap();
    assert_eq!(folds.len(), 5);
    // Every instance is tested exactly once.
    let mut tested = vec![0u32; data.instances.len()];
    for f in &folds {
        f.test.iter().for_each(|&i| tested[i] += 1);
    }
    assert!(tested.iter().all(|&t| t == 1));
    // Windows [p-N+1, p] and [q-N+1, q] of one recording overlap iff |p - q| <= N - 1.
    let gap = closest_train_test(data, &folds).expect("train and test share recordings");
    eprintln!("blocked5: closest train/test instances are {gap} samples apart (N = {n})");
    assert!(
        gap > n - 1,
        "a training window overlaps a test window ({gap} apart)"
    );
    assert!(gap > n + 50, "the purge gap is N + 50 ({gap} apart)");
    // The check bites: shuffled folds put neighbouring samples on both sides.
    let sh = scheme("shuffled5", &cfg)
        .scheme
        .folds(&data.info(0..data.instances.len()))
        .unwrap();
    assert_eq!(closest_train_test(data, &sh), Some(1));

    // And the training feature rows do not change when every test-instance sample is
    // perturbed (they would if any training window reached into the test block).
    let scales: BTreeMap<String, Vec<f64>> = data
        .subjects()
        .into_iter()
        .map(|s| {
            let sc = data.scales(&cfg, &s, &[]).unwrap().0;
            (s, sc)
        })
        .collect();
    let channels = [5, 1, 6];
    for (name, f, must_change) in [("blocked", &folds[2], false), ("shuffled", &sh[2], true)] {
        let before = features(&cfg, data, &f.train, &channels, &scales).unwrap();
        let perturbed = perturb_rows(data, &f.test, 10.0);
        let after = features(&cfg, &perturbed, &f.train, &channels, &scales).unwrap();
        assert_eq!(
            before.data != after.data,
            must_change,
            "{name}: training features {} by test samples",
            if must_change {
                "unaffected"
            } else {
                "affected"
            }
        );
    }
}

/// A copy of `data` with the envelope rows at the given instances multiplied by `factor`.
fn perturb_rows(data: &StudyData, idx: &[usize], factor: f64) -> StudyData {
    let mut d = data.clone();
    let c = d.channels;
    for &i in idx {
        let inst = &d.instances[i];
        let (p, pos) = (inst.prep, inst.pos);
        for v in &mut d.preps[p].envelope.data[pos * c..(pos + 1) * c] {
            *v *= factor;
        }
    }
    d
}

#[test]
fn scales_and_ranking_come_from_the_training_part_only() {
    // Normalisation from the training part (not the MVC files), on the four posture tasks.
    let mut cfg = ChainConfig::reference();
    cfg.preprocess.norm_source = NormSource::Train;
    let sel = Selection {
        task: Some(Task::Gr),
        subjects: Some(vec!["P1".into()]),
        tasks: Some(
            ["neutral", "flexion", "extension", "dynamic"]
                .map(String::from)
                .to_vec(),
        ),
        ..Selection::default()
    };
    let data = StudyData::build(pilot12(), &cfg, &sel).unwrap();
    assert!(data.mvc.is_empty());
    let folds = scheme("blocked5", &cfg)
        .scheme
        .folds(&data.info(0..data.instances.len()))
        .unwrap();
    for (j, f) in folds.iter().enumerate() {
        let (scales, src) = data.scales(&cfg, "P1", &f.train).unwrap();
        assert_eq!(src, "training data");
        let map: BTreeMap<String, Vec<f64>> = [("P1".to_string(), scales.clone())].into();
        let ranking = rank(&cfg, Task::Gr, &data, &f.train, &map).unwrap();

        // Test samples 100 times larger: nothing fitted on the fold may move.
        let big = perturb_rows(&data, &f.test, 100.0);
        let (scales2, _) = big.scales(&cfg, "P1", &f.train).unwrap();
        assert_eq!(scales, scales2, "fold {j}: scales depend on test samples");
        let map2: BTreeMap<String, Vec<f64>> = [("P1".to_string(), scales2)].into();
        let ranking2 = rank(&cfg, Task::Gr, &big, &f.train, &map2).unwrap();
        assert_eq!(ranking, ranking2, "fold {j}: mRMR depends on test samples");

        // The check bites: the same change on the training samples moves the scales.
        let big_train = perturb_rows(&data, &f.train, 100.0);
        let (scales3, _) = big_train.scales(&cfg, "P1", &f.train).unwrap();
        assert_ne!(scales, scales3);
    }
    // With no training instance of the subject (its `loso` fold), all its instances are
    // used, as a new user's own calibration would be.
    let (own, src) = data.scales(&cfg, "P1", &[]).unwrap();
    assert_eq!(src, "the subject's own data (left out)");
    let all: Vec<usize> = (0..data.instances.len()).collect();
    assert_eq!(own, data.scales(&cfg, "P1", &all).unwrap().0);
}
