//! The paper's channel study: metric against the number of mRMR-ranked channels, under a
//! cross-validation scheme, per subject and on average.
//!
//! For each fold, every fitted step sees the training part only: the normalisation constants
//! (unless they come from separate MVC recordings), the mRMR ranking, the standardiser, the
//! PCA and the model. Windows are causal and computed on each recording's whole stream, so a
//! test instance's window may reach back into training samples of the same recording (which
//! the `blocked` scheme's purge gap prevents), but never forward.
//!
//! Modules, in the order the study runs them: [`scheme`] (which folds), [`cache`] (window
//! features once per instance), `folds` (fit and predict in every fold), `aggregate`
//! (metrics per subject and their mean), [`results`] (what is reported). The steps that
//! training shares (ranking, feature matrices) are in [`crate::steps`].

mod aggregate;
pub mod cache;
pub mod calibrated;
mod folds;
pub mod results;
pub mod scheme;
pub mod transfer;

pub use cache::{FeatureCache, STREAM_ABOVE};
pub use calibrated::{AdaptWeight, UserCalibration};
pub use results::{
    BestSubset, ChannelList, ChannelSet, ChannelSetParseError, Confusion, DataSummary, Metric,
    RankingOut, StudyResult, SubjectResult,
};
pub use scheme::{SchemeName, SchemeSpec};
pub use transfer::{TransferSpec, merge_for_transfer};

use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::PipelineError;
use crate::model::Task;
use crate::steps::rank;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Study settings.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    /// GR or FE.
    pub task: Task,
    /// The scheme.
    pub scheme: SchemeSpec,
    /// Channel counts for the top-k sets.
    pub counts: Vec<usize>,
    /// Fixed channel sets (0-based), e.g. the paper's {2,5,8} = [1, 4, 7].
    pub fixed: Vec<Vec<usize>>,
    /// Also evaluate every channel subset.
    pub exhaustive: bool,
}

/// The channel sets of `opts` (every count and fixed set was checked against the data's
/// channels by `run_study_with_cache`).
fn sets_for(opts: &StudyOptions) -> Vec<ChannelSet> {
    let mut v: Vec<ChannelSet> = opts.counts.iter().map(|&k| ChannelSet::TopK(k)).collect();
    for f in &opts.fixed {
        v.push(ChannelSet::Fixed(ChannelList(f.clone())));
    }
    v
}

/// Told how far a long computation has got, e.g. to draw a progress bar. The library only
/// counts steps; drawing (and deciding whether to draw) is the caller's. Calls may come from
/// several threads at once.
pub trait Progress: Sync {
    /// The computation named `what` has `total` steps; called once, before any
    /// [`Progress::advance`].
    fn begin(&self, what: &str, total: u64);
    /// `steps` more steps are done.
    fn advance(&self, steps: u64);
}

/// A [`Progress`] that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
}

/// Runs the study under one scheme.
pub fn run_study(
    cfg: &ChainConfig,
    data: &StudyData,
    opts: &StudyOptions,
) -> Result<StudyResult, PipelineError> {
    run_study_with_progress(cfg, data, opts, &NoProgress)
}

/// [`run_study`], reporting one step per model fitted and evaluated (each fold times each
/// channel set, and each subset with `exhaustive`) to `progress`.
pub fn run_study_with_progress(
    cfg: &ChainConfig,
    data: &StudyData,
    opts: &StudyOptions,
    progress: &dyn Progress,
) -> Result<StudyResult, PipelineError> {
    cfg.validate()?;
    let cache = FeatureCache::build(cfg, data)?;
    run_study_with_cache(cfg, data, &cache, opts, progress)
}

/// [`run_study_with_progress`] on features already computed by [`FeatureCache::build`] with
/// the same `cfg` and `data`, so that several schemes over one data set compute them once
/// (`wristemg study --cv shuffled5,blocked5`). The cache holds the unnormalised features of
/// every instance, which no scheme changes, so the result is the one
/// [`run_study_with_progress`] gives.
pub fn run_study_with_cache(
    cfg: &ChainConfig,
    data: &StudyData,
    cache: &FeatureCache,
    opts: &StudyOptions,
    progress: &dyn Progress,
) -> Result<StudyResult, PipelineError> {
    cfg.validate()?;
    if !cache.fits(cfg, data) {
        return Err(PipelineError::Data(format!(
            "the feature cache was built for other settings or another data set ({} values, \
             {} instances x {} channels here)",
            cache.len(),
            data.instances.len(),
            data.channels
        )));
    }
    // A count above the data's channels, or a fixed set naming one past them, is a mistake
    // to report, not a row to leave out of the table.
    if let Some(&k) = opts.counts.iter().find(|&&k| k == 0 || k > data.channels) {
        return Err(PipelineError::Setting {
            name: "channels",
            value: k.to_string(),
            expected: format!(
                "channel counts 1 to {} (the recordings' channels)",
                data.channels
            ),
        });
    }
    if let Some(f) = opts
        .fixed
        .iter()
        .find(|f| f.is_empty() || f.iter().any(|&c| c >= data.channels))
    {
        return Err(PipelineError::Setting {
            name: "fixed",
            value: ChannelList(f.clone()).to_string(),
            expected: format!(
                "a non-empty set of channels 1 to {} (the recordings' channels)",
                data.channels
            ),
        });
    }
    if opts.scheme.calibration.is_some()
        && !matches!(opts.scheme.name, SchemeName::Loso | SchemeName::Transfer)
    {
        return Err(PipelineError::Setting {
            name: "calibration",
            value: opts.scheme.name.to_string(),
            expected: "the loso or transfer scheme (a per-user calibration needs a new user)"
                .into(),
        });
    }
    match (&opts.scheme.transfer, opts.scheme.name) {
        (None, SchemeName::Transfer) => {
            return Err(PipelineError::Setting {
                name: "cross-validation scheme",
                value: "transfer".into(),
                expected: "a test data set beside the training one (merge_for_transfer)".into(),
            });
        }
        (Some(_), n) if n != SchemeName::Transfer => {
            return Err(PipelineError::Setting {
                name: "cross-validation scheme",
                value: n.to_string(),
                expected: "transfer, the only scheme that takes a test data set".into(),
            });
        }
        (Some(t), _) => {
            if opts.task != Task::Gr {
                return Err(PipelineError::Setting {
                    name: "task",
                    value: opts.task.name().into(),
                    expected: "gesture recognition (the transfer scheme matches gesture \
                               classes)"
                        .into(),
                });
            }
            transfer::check_rates(t, data)?;
        }
        (None, _) => {}
    }
    let units: Vec<Vec<usize>> = if opts.scheme.per_subject {
        data.subjects()
            .iter()
            .map(|s| {
                (0..data.instances.len())
                    .filter(|&i| &*data.preps[data.instances[i].prep].subject == s)
                    .collect()
            })
            .collect()
    } else {
        vec![(0..data.instances.len()).collect()]
    };
    let sets = sets_for(opts);
    let per_fold = sets.len() as u64
        + if opts.exhaustive {
            (1u64 << data.channels.min(16)) - 1
        } else {
            0
        };
    let mut folds_total = 0u64;
    for u in &units {
        folds_total += folds::unit_folds(opts, data, u)?.len() as u64;
    }
    progress.begin(
        &format!("study, {}", opts.scheme.name),
        folds_total * per_fold,
    );
    let results: Vec<Vec<SubjectResult>> = units
        .par_iter()
        .map(|u| {
            let preds = folds::evaluate_unit(cfg, opts, data, cache, u, &sets, progress)?;
            aggregate::score_unit(cfg, opts.task, data, u, &preds, &sets)
        })
        .collect::<Result<_, _>>()?;
    let per_subject: Vec<SubjectResult> = results.into_iter().flatten().collect();
    if per_subject.is_empty() {
        return Err(PipelineError::Data(
            "no subject could be evaluated under this scheme".into(),
        ));
    }
    let (mean_by_k, fixed, pca) = aggregate::mean_over_subjects(&per_subject, &sets);
    // Pooled ranking, each subject normalised by its own constants (for `transfer`, of
    // the training side only, whose ranking the folds use).
    let all: Vec<usize> = match &opts.scheme.transfer {
        Some(t) => (0..data.instances.len())
            .filter(|&i| !transfer::on_test_side(t, data, i))
            .collect(),
        None => (0..data.instances.len()).collect(),
    };
    let mut scales = BTreeMap::new();
    let mut norm = "";
    for s in data.subjects() {
        if let Some(t) = &opts.scheme.transfer
            && t.test_subjects.contains(&s)
        {
            continue;
        }
        let (sc, src) = data.scales(cfg, &s, &all)?;
        norm = src;
        scales.insert(s, sc);
    }
    let ranking = RankingOut::from(&rank(cfg, opts.task, data, &all, &scales)?);
    Ok(StudyResult {
        task: opts.task.name().into(),
        cv: opts.scheme.label(),
        leakage_free: opts.scheme.leakage_free(),
        envelope: cfg.preprocess.filter.name().into(),
        mean_by_k,
        fixed,
        pca_components: pca,
        per_subject,
        ranking,
        data: DataSummary {
            subjects: data.subjects().len(),
            recordings: data.preps.len(),
            instances: data.instances.len(),
            stride: data.stride,
            normalisation: norm.into(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Selection;
    use crate::steps::features;
    use wristemg_core::{Dataset, Gesture, LabelSource, Meta, Recording, Signals};

    fn toy_dataset() -> Dataset {
        // Two subjects, two recordings each, 3 channels of deterministic pseudo-EMG whose
        // amplitude depends on the gesture.
        let mut recs = Vec::new();
        let mut state = 12345u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        for subj in ["A", "B"] {
            for (t, g) in [("rest", Gesture::Neutral), ("flex", Gesture::WristFlexion)] {
                let n = 300;
                let amp = if g == Gesture::Neutral {
                    [2.0, 3.0, 1.0]
                } else {
                    [20.0, 5.0, 12.0]
                };
                let data: Vec<f64> = (0..n * 3).map(|i| amp[i % 3] * noise()).collect();
                let mut r = Recording::new(
                    Meta {
                        subject: subj.into(),
                        task: t.into(),
                        ..Meta::default()
                    },
                    100.0,
                    Signals::new(3, data).unwrap(),
                );
                r.label_all(g, LabelSource::Stored);
                recs.push(r);
            }
        }
        Dataset {
            recordings: recs,
            ..Dataset::default()
        }
    }

    /// The toy data set prepared for GR.
    pub(crate) fn toy_gr_data(cfg: &ChainConfig) -> StudyData {
        let gr = Selection {
            task: Some(Task::Gr),
            ..Selection::default()
        };
        StudyData::build(&toy_dataset(), cfg, &gr).unwrap()
    }

    #[test]
    fn cached_features_equal_direct_features() {
        let cfg = ChainConfig::reference();
        let data = toy_gr_data(&cfg);
        let cache = FeatureCache::build(&cfg, &data).unwrap();
        let mut scales = BTreeMap::new();
        scales.insert("A".to_string(), vec![3.0, 0.5, 7.0]);
        scales.insert("B".to_string(), vec![1.5, 2.5, 0.25]);
        let idx: Vec<usize> = (0..data.instances.len()).step_by(7).collect();
        for chans in [vec![0], vec![2, 0], vec![1, 2, 0]] {
            let a = cache.rows(&data, &idx, &chans, &scales).unwrap();
            let b = features(&cfg, &data, &idx, &chans, &scales).unwrap();
            assert_eq!((a.rows, a.cols), (b.rows, b.cols));
            for (x, y) in a.data.iter().zip(&b.data) {
                assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1e-12) + 1e-12,
                    "{x} vs {y}"
                );
            }
        }
    }

    #[test]
    fn study_separates_toy_gestures() {
        let cfg = ChainConfig::reference();
        let data = toy_gr_data(&cfg);
        let scheme = SchemeSpec::parse("blocked5", &cfg, 0, &[], &[]).unwrap();
        let r = run_study(
            &cfg,
            &data,
            &StudyOptions {
                task: Task::Gr,
                scheme,
                counts: vec![1, 3],
                fixed: vec![],
                exhaustive: false,
            },
        )
        .unwrap();
        let Metric::Accuracy(a) = r.mean_by_k[&3] else {
            panic!("GR gives accuracy")
        };
        assert!(a > 0.95, "accuracy {a}");
        assert_eq!(r.per_subject.len(), 2);
        assert_eq!(r.ranking.order.len(), 3);
    }

    /// A channel count the data cannot have is an error naming it, not a row silently left
    /// out of the table (the toy data has 3 channels).
    #[test]
    fn a_count_of_zero_or_past_the_channels_is_refused() {
        let cfg = ChainConfig::reference();
        let data = toy_gr_data(&cfg);
        for (counts, bad) in [(vec![1, 4], "4"), (vec![0, 2], "0"), (vec![9], "9")] {
            let scheme = SchemeSpec::parse("blocked5", &cfg, 0, &[], &[]).unwrap();
            let opts = StudyOptions {
                task: Task::Gr,
                scheme,
                counts,
                fixed: vec![],
                exhaustive: false,
            };
            match run_study(&cfg, &data, &opts) {
                Err(PipelineError::Setting {
                    name,
                    value,
                    expected,
                }) => {
                    assert_eq!((name, value.as_str()), ("channels", bad));
                    assert!(expected.contains("1 to 3"), "{expected}");
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    /// The fits of a unit run in parallel and their predictions are merged in a fixed order:
    /// one worker thread or several give the same result, to the last byte, for a single
    /// unit (`loso`), per-subject units (`blocked5`) and the exhaustive search.
    #[test]
    fn a_study_is_the_same_on_one_thread_and_on_several() {
        let cfg = ChainConfig::reference();
        let data = toy_gr_data(&cfg);
        let cache = FeatureCache::build(&cfg, &data).unwrap();
        let run = |threads: usize, cv: &str| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let scheme = SchemeSpec::parse(cv, &cfg, 0, &[], &[]).unwrap();
            let opts = StudyOptions {
                task: Task::Gr,
                scheme,
                counts: vec![1, 2, 3],
                fixed: vec![vec![0, 2]],
                exhaustive: true,
            };
            let r = pool
                .install(|| run_study_with_cache(&cfg, &data, &cache, &opts, &NoProgress))
                .unwrap();
            serde_json::to_string(&r).unwrap()
        };
        for cv in ["loso", "blocked5"] {
            let one = run(1, cv);
            assert!(
                one.contains("best_subsets"),
                "{cv}: no exhaustive result in {one}"
            );
            assert_eq!(one, run(3, cv), "{cv}: 1 thread against 3");
        }
    }
}
