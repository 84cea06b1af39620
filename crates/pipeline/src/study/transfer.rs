//! Cross-data-set transfer: train on every subject of one data set, test each subject of
//! another (e.g. the Myo data set's 22 subjects, then each pilot participant).
//!
//! The two data sets are merged into one before the study ([`merge_for_transfer`]), which
//! keeps only the gesture classes both of them hold. Classes are matched by the gesture's
//! name (`neutral`, `wrist_flexion`, `wrist_extension`, ...), the name each reader gives its
//! own labels (the Myo data set's file index mod 7, the pilot logger's task names and
//! protocol timing), never by a number stored in a file. Recordings of MVC tasks are left
//! out on both sides, so that both are normalised by the same rule (the Myo data set has no
//! MVC recording). Each fold trains on every subject of the training side and tests one
//! subject of the test side (`transfer_folds`); with a calibration
//! ([`super::calibrated`]) the test subject's calibration part is taken out of its test.

use crate::dataset::StudyData;
use crate::error::PipelineError;
use std::collections::BTreeSet;
use wristemg_core::{Dataset, Gesture};
use wristemg_learn::Fold;

/// What the transfer scheme trains and tests on.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferSpec {
    /// The training data set (as given, for messages).
    pub train_name: String,
    /// The test data set.
    pub test_name: String,
    /// The test side's subjects, sorted.
    pub test_subjects: Vec<String>,
    /// The shared classes, in code order.
    pub classes: Vec<Gesture>,
    /// Classes of the training side that the test side lacks (left out).
    pub train_only: Vec<Gesture>,
    /// Classes of the test side that the training side lacks (left out).
    pub test_only: Vec<Gesture>,
    /// MVC recordings left out, (training side, test side).
    pub mvc_left_out: (usize, usize),
    /// Run even when the two sides reach the chain at different rates (to measure the
    /// mismatch); refused otherwise.
    pub allow_rate_mismatch: bool,
}

/// Relative difference of the two sides' chain rates above which the scheme is refused.
pub const RATE_TOLERANCE: f64 = 0.1;

impl TransferSpec {
    /// One line for the study's output: the two sides and the classes used.
    pub fn describe(&self) -> String {
        let names = |v: &[Gesture]| {
            if v.is_empty() {
                "none".to_string()
            } else {
                v.iter().map(|g| g.name()).collect::<Vec<_>>().join(", ")
            }
        };
        format!(
            "transfer: trained on every subject of {}, tested on each subject of {} ({}); \
             classes (matched by name): {}; left out of training: {}; left out of the test: \
             {}; MVC recordings left out: {} (training side), {} (test side)",
            self.train_name,
            self.test_name,
            self.test_subjects.join(", "),
            names(&self.classes),
            names(&self.train_only),
            names(&self.test_only),
            self.mvc_left_out.0,
            self.mvc_left_out.1
        )
    }
}

fn is_mvc(task: &str) -> bool {
    task.to_ascii_lowercase().starts_with("mvc")
}

/// The gesture names a data set's labels hold (MVC recordings excluded), in code order.
fn classes_of(ds: &Dataset) -> Vec<Gesture> {
    let mut names: BTreeSet<&'static str> = BTreeSet::new();
    for r in ds.recordings.iter().filter(|r| !is_mvc(&r.meta.task)) {
        for g in r.labels.gesture.iter().flatten().flatten() {
            names.insert(g.name());
        }
    }
    Gesture::ALL
        .iter()
        .copied()
        .filter(|g| names.contains(g.name()))
        .collect()
}

/// Merges a training and a test data set for the transfer scheme: MVC recordings left
/// out, labels outside the shared classes cleared, recordings left without a label
/// dropped. Errors name the side: an empty data set, a different channel count, a subject
/// name both sides use, fewer than two shared classes.
pub fn merge_for_transfer(
    train: Dataset,
    test: Dataset,
    train_name: &str,
    test_name: &str,
) -> Result<(Dataset, TransferSpec), PipelineError> {
    for (ds, name, side) in [(&train, train_name, "training"), (&test, test_name, "test")] {
        if ds.recordings.is_empty() {
            return Err(PipelineError::Data(format!(
                "transfer: the {side} data set {name} has no recordings"
            )));
        }
    }
    let (ctr, cte) = (
        train.recordings[0].channels(),
        test.recordings[0].channels(),
    );
    if ctr != cte {
        return Err(PipelineError::Data(format!(
            "transfer: the training data set {train_name} has {ctr} channels ({}), the test \
             data set {test_name} has {cte} ({}); both need the same armband channels",
            train.recordings[0].meta.source.display(),
            test.recordings[0].meta.source.display()
        )));
    }
    let subjects = |ds: &Dataset| -> BTreeSet<String> {
        ds.recordings
            .iter()
            .map(|r| r.meta.subject.clone())
            .collect()
    };
    let (str_, ste) = (subjects(&train), subjects(&test));
    if let Some(s) = str_.intersection(&ste).next() {
        return Err(PipelineError::Data(format!(
            "transfer: subject '{s}' is in both the training data set {train_name} and the \
             test data set {test_name}; the test must be other people (give two different \
             data sets)"
        )));
    }
    let (ktr, kte) = (classes_of(&train), classes_of(&test));
    let list = |v: &[Gesture]| {
        if v.is_empty() {
            "no gesture labels".to_string()
        } else {
            v.iter().map(|g| g.name()).collect::<Vec<_>>().join(", ")
        }
    };
    let shared: Vec<Gesture> = ktr
        .iter()
        .copied()
        .filter(|g| kte.iter().any(|h| h.name() == g.name()))
        .collect();
    if shared.len() < 2 {
        return Err(PipelineError::Data(format!(
            "transfer: the training data set {train_name} holds {} and the test data set \
             {test_name} holds {}: at least two gesture classes of the same name are needed \
             on both sides",
            list(&ktr),
            list(&kte)
        )));
    }
    let keep = |g: &Gesture| shared.iter().any(|s| s.name() == g.name());
    let mut mvc = (0, 0);
    let mut out = Dataset {
        format: format!("{} + {}", train.format, test.format),
        root: train.root.clone(),
        recordings: Vec::new(),
        quirks: train.quirks.into_iter().chain(test.quirks).collect(),
    };
    for (ds, count) in [
        (train.recordings, &mut mvc.0),
        (test.recordings, &mut mvc.1),
    ] {
        for mut r in ds {
            if is_mvc(&r.meta.task) {
                *count += 1;
                continue;
            }
            let Some(g) = r.labels.gesture.as_mut() else {
                continue;
            };
            for v in g.iter_mut() {
                if v.is_some_and(|x| !keep(&x)) {
                    *v = None;
                }
            }
            if g.iter().any(Option::is_some) {
                out.recordings.push(r);
            }
        }
    }
    let spec = TransferSpec {
        train_name: train_name.into(),
        test_name: test_name.into(),
        test_subjects: ste.into_iter().collect(),
        train_only: ktr.iter().copied().filter(|g| !keep(g)).collect(),
        test_only: kte.iter().copied().filter(|g| !keep(g)).collect(),
        classes: shared,
        mvc_left_out: mvc,
        allow_rate_mismatch: false,
    };
    Ok((out, spec))
}

/// Whether instance `i` belongs to the test side.
pub fn on_test_side(spec: &TransferSpec, data: &StudyData, i: usize) -> bool {
    let s = &*data.preps[data.instances[i].prep].subject;
    spec.test_subjects
        .binary_search_by(|t| t.as_str().cmp(s))
        .is_ok()
}

/// One fold per test subject present in `unit`: train on every training-side instance of
/// `unit`, test that subject's instances.
pub(crate) fn transfer_folds(
    spec: &TransferSpec,
    data: &StudyData,
    unit: &[usize],
) -> Result<Vec<Fold>, PipelineError> {
    let train: Vec<usize> = unit
        .iter()
        .copied()
        .filter(|&i| !on_test_side(spec, data, i))
        .collect();
    if train.is_empty() {
        return Err(PipelineError::Data(format!(
            "transfer: the selection leaves no instance of the training data set {}",
            spec.train_name
        )));
    }
    let mut folds = Vec::new();
    for t in &spec.test_subjects {
        let test: Vec<usize> = unit
            .iter()
            .copied()
            .filter(|&i| &*data.preps[data.instances[i].prep].subject == t.as_str())
            .collect();
        if !test.is_empty() {
            folds.push(Fold {
                train: train.clone(),
                test,
            });
        }
    }
    if folds.is_empty() {
        return Err(PipelineError::Data(format!(
            "transfer: the selection leaves no instance of the test data set {}",
            spec.test_name
        )));
    }
    Ok(folds)
}

/// Refuses (unless allowed) a transfer whose two sides reach the features at different
/// rates: the windows would span different times and the raw-signal features (zero
/// crossings, slope changes) would count different things.
pub fn check_rates(spec: &TransferSpec, data: &StudyData) -> Result<(), PipelineError> {
    let mut rates = [Vec::new(), Vec::new()];
    for (pi, p) in data.preps.iter().enumerate() {
        let test = spec
            .test_subjects
            .binary_search_by(|t| t.as_str().cmp(&p.subject))
            .is_ok();
        rates[usize::from(test)].push((pi, p.rate_hz));
    }
    let (Some(&(a, ra)), Some(&(b, rb))) = (rates[0].first(), rates[1].first()) else {
        return Ok(());
    };
    for side in &rates {
        for &(_, r) in side {
            let (_, r0) = side[0];
            if (r - r0).abs() > RATE_TOLERANCE * r0 {
                return Err(PipelineError::Data(format!(
                    "transfer: one data set's recordings reach the chain at {r0} Hz and {r} Hz"
                )));
            }
        }
    }
    if (ra - rb).abs() > RATE_TOLERANCE * ra && !spec.allow_rate_mismatch {
        return Err(PipelineError::Data(format!(
            "transfer: the training data set reaches the chain at {ra} Hz ({}), the test data \
             set at {rb} Hz ({}); the feature windows would span different times. Bring both \
             to one rate (the chain's target rate, e.g. 100 Hz: the Myo data set is then \
             decimated 200 -> 100 Hz)",
            data.preps[a].subject, data.preps[b].subject
        )));
    }
    Ok(())
}
