//! A model adapted to a new wearer by a short calibration, on real Myo data-set subjects:
//! the real-time chain with the calibration applied gives the classes of the offline
//! adapted prediction, the calibration file round-trips, and an armband rotated by a few
//! electrodes is found and undone.

use std::sync::OnceLock;
use wristemg_chain::calibration::{CALIBRATION_FORMAT, CALIBRATION_VERSION, Calibration};
use wristemg_core::{Dataset, Recording, Signals};
use wristemg_pipeline::adapt::{predict_adapted, train_adaptable, user_adaptation};
use wristemg_pipeline::config::Pipeline;
use wristemg_pipeline::{
    Model, ModelHead, NoProgress, OnlineChain, Selection, Task, TrainOptions, UserCalibration,
};
use wristemg_testkit::data::read_dataset;

fn subjects(names: &[&str]) -> Dataset {
    let mut all: Option<Dataset> = None;
    for n in names {
        let d = read_dataset(&format!("myo-armband-dataset/PreTrainingDataset/{n}"));
        match &mut all {
            None => all = Some(d),
            Some(a) => a.recordings.extend(d.recordings),
        }
    }
    all.expect("at least one subject")
}

/// Trained on three subjects (every 8th instance, for speed), all four steps, a fixed
/// weight (the inner choice is the study's, and slow).
fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        let ds = subjects(&["Female1", "Female2", "Male2"]);
        train_adaptable(
            &Pipeline::BEST.config(),
            &ds,
            &Selection {
                instance_stride: Some(8),
                ..Selection::default()
            },
            &TrainOptions {
                task: Task::Gr,
                channels: Some((0..8).collect()),
                top: 3,
                cv: None,
                data_path: "test".into(),
            },
            &UserCalibration::parse(2.0, "align,norm,adapt=0.5").unwrap(),
            &NoProgress,
        )
        .unwrap()
    })
}

fn user() -> &'static Dataset {
    static D: OnceLock<Dataset> = OnceLock::new();
    D.get_or_init(|| subjects(&["Male0"]))
}

fn cycle(ds: &Dataset, c: u32) -> Dataset {
    Dataset {
        recordings: ds
            .recordings
            .iter()
            .filter(|r| r.meta.cycle == Some(c))
            .cloned()
            .collect(),
        ..ds.clone()
    }
}

/// The wearer's channel `(c + by) mod 8` carries the original channel `c`.
fn rotated(ds: &Dataset, by: usize) -> Dataset {
    let mut out = ds.clone();
    for r in &mut out.recordings {
        let n = r.channels();
        let mut data = vec![0.0; r.emg.data.len()];
        for (i, row) in r.emg.rows().enumerate() {
            for (c, &v) in row.iter().enumerate() {
                data[i * n + (c + by) % n] = v;
            }
        }
        r.emg = Signals::new(n, data).unwrap();
    }
    out
}

fn calibration(model: &Model, cal: &Dataset, dir: &std::path::Path) -> (Model, Calibration) {
    let ua = user_adaptation(model, cal, None).unwrap();
    let c = Calibration {
        format: CALIBRATION_FORMAT.into(),
        version: CALIBRATION_VERSION,
        subject: "Male0".into(),
        emg_unit: model.emg_unit,
        preprocess: model.config.preprocess.clone(),
        scales: vec![1.0; model.input_channels],
        sources: vec![],
        adaptation: Some(ua),
        rest: None,
    };
    let path = dir.join(format!(
        "cal{}.json",
        c.adaptation.as_ref().unwrap().channel_shift
    ));
    c.save(&path).unwrap();
    let (back, sha) = Calibration::load(&path).unwrap();
    assert_eq!(back, c, "the calibration file round-trips");
    let mut m = model.clone();
    back.apply(&mut m, &path.display().to_string(), &sha)
        .unwrap();
    (m, back)
}

/// (sample, class) of the real-time chain over a recording.
fn online(model: &Model, rec: &Recording) -> Vec<(usize, u8)> {
    let mut chain = OnlineChain::new(model.clone(), rec.rate_hz, rec.channels()).unwrap();
    let mut out = Vec::new();
    for (i, frame) in rec.emg.rows().enumerate() {
        let e = chain.push(frame);
        assert!(e.fault.is_none(), "sample {i}: {:?}", e.fault);
        if e.ready {
            out.push((i, e.class.unwrap()));
        }
    }
    out
}

#[test]
fn adapted_chain_equals_the_offline_adapted_prediction() {
    let model = model();
    let a = model
        .fitted
        .adaptation
        .as_ref()
        .expect("an adaptable model");
    assert!(a.inner_standardiser.is_some() && a.lda.is_some());
    assert_eq!(a.profile.len(), a.profile_classes.len() * 8);
    assert_eq!(a.weight, 0.5);
    let dir = tempfile::tempdir().unwrap();
    // The model file carries the adaptation and loads back identical.
    let mpath = dir.path().join("model.json");
    model.save(&mpath).unwrap();
    let loaded = Model::load(&mpath).unwrap();
    assert_eq!(loaded.checksum(), model.checksum());
    assert_eq!(loaded.fitted.adaptation, model.fitted.adaptation);

    let (calibrated, cal) = calibration(model, &cycle(user(), 0), dir.path());
    let ua = cal.adaptation.as_ref().unwrap();
    assert_eq!(ua.class_means.len(), 6, "one mean per calibrated gesture");
    let applied = calibrated.calibration.as_ref().unwrap();
    let aa = applied
        .adaptation
        .as_ref()
        .expect("the model says what it carries");
    assert_eq!(aa.channel_shift, ua.channel_shift);
    assert!(aa.restandardised);
    assert_eq!(aa.adapted_classes, vec![0, 1, 2, 3, 4, 5]);
    assert_ne!(calibrated.checksum(), model.checksum());
    // And the calibrated model survives its own file.
    let cpath = dir.path().join("calibrated.json");
    calibrated.save(&cpath).unwrap();
    let calibrated = Model::load(&cpath).unwrap();
    match (&calibrated.fitted.head, &model.fitted.head) {
        (ModelHead::Lda { lda: x }, ModelHead::Lda { lda: y }) => assert_ne!(x, y),
        _ => panic!("LDA heads"),
    }

    let test = cycle(user(), 1);
    let mut right = 0;
    let mut total = 0;
    for (ri, rec) in test
        .recordings
        .iter()
        .enumerate()
        .filter(|(_, r)| r.meta.task == "wrist_extension" || r.meta.task == "radial_deviation")
    {
        let live = online(&calibrated, rec);
        let one = Dataset {
            recordings: vec![rec.clone()],
            ..test.clone()
        };
        let off: Vec<(usize, u8)> = predict_adapted(model, ua, &one)
            .unwrap()
            .into_iter()
            .map(|(r, pos, c)| {
                assert_eq!(r, 0);
                (pos, c)
            })
            .collect();
        assert_eq!(live.len(), rec.len() - 79, "{}", rec.meta.task);
        assert_eq!(live, off, "{} (recording {ri})", rec.meta.task);
        let code = rec.gesture_at(0).unwrap().code();
        right += live.iter().filter(|(_, c)| *c == code).count();
        total += live.len();
    }
    eprintln!("Male0 cycle 1, calibrated: {right}/{total} windows right");
    assert!(total > 0);
}

#[test]
fn a_rotated_armband_is_found_and_undone() {
    let model = model();
    let dir = tempfile::tempdir().unwrap();
    let (plain, cal) = calibration(model, &cycle(user(), 0), dir.path());
    let s0 = cal.adaptation.as_ref().unwrap().channel_shift;
    for by in [3, 6] {
        let (turned, cal_t) = calibration(model, &rotated(&cycle(user(), 0), by), dir.path());
        let ua = cal_t.adaptation.as_ref().unwrap();
        assert_eq!(ua.channel_shift, (s0 + by) % 8, "rotated by {by}");
        // The same numbers reach the model: the calibration and the classes are the
        // unrotated wearer's.
        let ua0 = cal.adaptation.as_ref().unwrap();
        assert_eq!(ua.feature_mean, ua0.feature_mean);
        assert_eq!(ua.class_means, ua0.class_means);
        let rec = &cycle(user(), 2).recordings[2];
        let rec_t = &rotated(&cycle(user(), 2), by).recordings[2];
        assert_eq!(
            online(&turned, rec_t),
            online(&plain, rec),
            "rotated by {by}"
        );
    }
}

#[test]
fn a_model_without_adaptation_is_refused_by_name() {
    let ds = subjects(&["Female1"]);
    let m = wristemg_pipeline::train(
        &Pipeline::BEST.config(),
        &ds,
        &Selection {
            instance_stride: Some(16),
            ..Selection::default()
        },
        &TrainOptions {
            task: Task::Gr,
            channels: Some(vec![0, 1, 2]),
            top: 3,
            cv: None,
            data_path: "test".into(),
        },
    )
    .unwrap();
    let e = user_adaptation(&m, &cycle(user(), 0), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("without a calibration"), "{e}");
    // A calibration computed for one model does not apply to another.
    let dir = tempfile::tempdir().unwrap();
    let (_, cal) = calibration(model(), &cycle(user(), 0), dir.path());
    let mut other = model().clone();
    other.training.data = "another".into();
    let other = Model::new(
        other.task,
        other.config.clone(),
        other.input_channels,
        other.input_rate_hz,
        other.emg_unit,
        other.fitted.clone(),
        other.training.clone(),
        other.cv.clone(),
    );
    let e = cal.apply(&mut other.clone(), "c.json", "x").unwrap_err();
    assert!(e.contains("checksum"), "{e}");
    let e = cal.apply(&mut m.clone(), "c.json", "x").unwrap_err();
    assert!(e.contains("carries none"), "{e}");
}
