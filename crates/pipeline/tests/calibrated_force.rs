//! The force pipeline (`rest_mvc_ridge`, `best` for FE) with a new wearer's calibration, on
//! real grip-force recordings: the model is trained on three volunteers, volunteer v3's
//! first recording gives its rest levels and distances, and the real-time chain with that
//! calibration applied gives, on v3's second recording, the estimates the offline path of
//! the study computes with the same constants.

use std::sync::OnceLock;
use wristemg_chain::calibration::{
    CALIBRATION_FORMAT, CALIBRATION_VERSION, Calibration, RestLevels,
};
use wristemg_core::{Dataset, Recording};
use wristemg_pipeline::adapt::{WearerConstants, predict_with_constants, wearer_constants};
use wristemg_pipeline::config::Pipeline;
use wristemg_pipeline::{Model, ModelHead, OnlineChain, Selection, Task, TrainOptions};
use wristemg_testkit::data::read_dataset;

fn grip() -> &'static Dataset {
    static D: OnceLock<Dataset> = OnceLock::new();
    D.get_or_init(|| read_dataset("grip-force"))
}

/// The recording of `subject`, session `session`.
fn recording(subject: &str, session: &str) -> Recording {
    grip()
        .recordings
        .iter()
        .find(|r| r.meta.subject == subject && r.meta.session == session)
        .unwrap_or_else(|| panic!("grip-force {subject} session {session}"))
        .clone()
}

/// `best` FE on v1, v2 and v4 with these channels (0-based).
fn train_on(channels: Option<Vec<usize>>) -> Model {
    wristemg_pipeline::train(
        &Pipeline::BEST_FE.config(),
        grip(),
        &Selection {
            task: Some(Task::Fe),
            subjects: Some(vec!["v1".into(), "v2".into(), "v4".into()]),
            ..Selection::default()
        },
        &TrainOptions {
            task: Task::Fe,
            channels,
            top: 3,
            cv: None,
            data_path: "test".into(),
        },
    )
    .unwrap()
}

fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| train_on(Some((0..8).collect())))
}

/// v3's constants from the first 30 s of its first recording.
fn constants() -> WearerConstants {
    wearer_constants(
        &model().config.preprocess,
        &[recording("v3", "1")],
        Some(30.0),
    )
    .unwrap()
}

fn calibration_file(wc: &WearerConstants, dir: &std::path::Path) -> (Calibration, String, String) {
    let m = model();
    let c = Calibration {
        format: CALIBRATION_FORMAT.into(),
        version: CALIBRATION_VERSION,
        subject: "v3".into(),
        emg_unit: m.emg_unit,
        preprocess: m.config.preprocess.clone(),
        scales: wc.scales.clone(),
        sources: vec!["recording_force_v3.mat".into()],
        adaptation: None,
        rest: Some(RestLevels {
            model_checksum: m.checksum().to_string(),
            seconds: Some(30.0),
            levels: wc.rest.clone().unwrap(),
        }),
    };
    let path = dir.join("v3.json");
    c.save(&path).unwrap();
    let (back, sha) = Calibration::load(&path).unwrap();
    assert_eq!(back, c, "the calibration file round-trips");
    (back, sha, path.display().to_string())
}

/// (input sample, estimate before the low-pass) of the real-time chain.
fn online(model: &Model, rec: &Recording) -> Vec<(usize, f64)> {
    let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, rec.channels()).unwrap();
    let mut out = Vec::new();
    for (i, frame) in rec.emg.rows().enumerate() {
        let e = chain.push(frame);
        assert!(e.fault.is_none(), "sample {i}: {:?}", e.fault);
        if e.ready {
            out.push((i, e.force_raw.expect("an FE estimate")));
        }
    }
    out
}

#[test]
fn calibrated_force_chain_equals_the_offline_prediction_with_the_wearers_constants() {
    let m = model();
    assert!(matches!(m.fitted.head, ModelHead::Ridge { .. }));
    assert_eq!(m.fitted.offsets.len(), 8);
    let wc = constants();
    let rest = wc
        .rest
        .as_ref()
        .expect("rest levels for a rest-level pipeline");
    assert_eq!((wc.scales.len(), rest.len()), (8, 8));
    for (c, (s, r)) in wc.scales.iter().zip(rest).enumerate() {
        assert!(*s > 0.0 && r.is_finite(), "channel {}: {s} {r}", c + 1);
    }
    // v3's levels are its own, not the training subjects'.
    assert_ne!(rest, &m.fitted.offsets);

    let dir = tempfile::tempdir().unwrap();
    let (cal, sha, file) = calibration_file(&wc, dir.path());
    let mut calibrated = m.clone();
    cal.apply(&mut calibrated, &file, &sha).unwrap();
    assert_eq!(calibrated.fitted.scales, wc.scales);
    assert_eq!(&calibrated.fitted.offsets, rest);
    let applied = calibrated.calibration.as_ref().unwrap();
    assert_eq!(applied.trained_offsets, m.fitted.offsets);
    assert_eq!(applied.trained_scales, m.fitted.scales);
    assert_ne!(calibrated.checksum(), m.checksum());
    // The calibrated model survives its own file.
    let cpath = dir.path().join("calibrated.json");
    calibrated.save(&cpath).unwrap();
    let calibrated = Model::load(&cpath).unwrap();
    assert_eq!(&calibrated.fitted.offsets, rest);

    // v3's later recording, streamed and offline.
    let later = recording("v3", "2");
    let live = online(&calibrated, &later);
    let one = Dataset {
        recordings: vec![later.clone()],
        ..grip().clone()
    };
    let off = predict_with_constants(m, &wc, &one).unwrap();
    // The chain runs at 100 Hz: it keeps the even input samples, so the offline sample `pos`
    // is input sample 2 pos.
    assert_eq!(later.rate_hz, 200.0);
    let at: std::collections::BTreeMap<usize, f64> = live.iter().copied().collect();
    assert!(off.len() > 10_000, "{} offline estimates", off.len());
    for &(r, pos, f) in &off {
        assert_eq!(r, 0);
        let g = at[&(2 * pos)];
        assert!(
            (f - g).abs() <= 1e-9 * f.abs().max(1.0),
            "sample {pos}: offline {f}, streamed {g}"
        );
    }
    assert_eq!(
        live.len(),
        off.len(),
        "one estimate per chain sample, both ways"
    );
    // And the calibration changes what the model says.
    let plain = online(m, &later);
    let changed = plain
        .iter()
        .zip(&live)
        .filter(|(a, b)| (a.1 - b.1).abs() > 1e-6)
        .count();
    assert!(
        changed > live.len() / 2,
        "{changed} of {} changed",
        live.len()
    );
}

#[test]
fn a_force_calibration_for_another_model_or_without_rest_levels_is_refused() {
    let wc = constants();
    let dir = tempfile::tempdir().unwrap();
    let (cal, sha, file) = calibration_file(&wc, dir.path());
    // Another model: the same settings and data, another channel set.
    let other = train_on(Some(vec![1, 3, 6]));
    let mut o = other.clone();
    let e = cal.apply(&mut o, &file, &sha).unwrap_err();
    assert!(
        e.contains("field 'rest.model_checksum'") && e.contains(&file),
        "{e}"
    );
    assert_eq!(o.fitted.offsets, other.fitted.offsets, "left unchanged");
    // A file without rest levels (an older file) for a force model.
    let mut old = cal.clone();
    old.rest = None;
    let e = old.apply(&mut model().clone(), &file, &sha).unwrap_err();
    assert!(e.contains("field 'rest' missing"), "{e}");
    // A model calibrated once is calibrated from the trained model, not again.
    let mut once = model().clone();
    cal.apply(&mut once, &file, &sha).unwrap();
    let e = cal.apply(&mut once, &file, &sha).unwrap_err();
    assert!(e.contains("carries a calibration already"), "{e}");
    // The paper's chain subtracts no rest level.
    let mut paper_cal = cal.clone();
    paper_cal.preprocess = Pipeline::Paper.config().preprocess;
    let mut paper = model().clone();
    paper.config.preprocess = paper_cal.preprocess.clone();
    let e = paper_cal.apply(&mut paper, &file, &sha).unwrap_err();
    assert!(e.contains("subtracts none"), "{e}");
}
