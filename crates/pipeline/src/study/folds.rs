//! Fold evaluation: for each fold of one unit (a subject's instances, or everything for
//! `loso`), fit every step on the training part and predict the test part, for every
//! channel set (and every subset with `exhaustive`).

use super::StudyOptions;
use super::cache::{FeatureCache, FoldRows};
use super::results::ChannelSet;
use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::PipelineError;
use crate::model::{Fitted, ModelHead, Target, Task};
use crate::steps::rank;
use std::collections::BTreeMap;
use wristemg_learn::{Fold, Standardised};

/// Class and value predictions (instance, prediction) of one channel set, pooled over folds.
#[derive(Debug, Clone, Default)]
pub(crate) struct SetPreds {
    /// GR: (instance, class code).
    pub class: Vec<(usize, u8)>,
    /// FE: (instance, force).
    pub value: Vec<(usize, f64)>,
}

impl SetPreds {
    fn extend(&mut self, fp: &FoldPred) {
        self.class
            .extend(fp.test.iter().copied().zip(fp.class.iter().copied()));
        self.value
            .extend(fp.test.iter().copied().zip(fp.value.iter().copied()));
    }

    /// The predictions of one subject's instances.
    pub fn of_subject(&self, data: &StudyData, subject: &str) -> SetPreds {
        let mine = |i: usize| &*data.preps[data.instances[i].prep].subject == subject;
        SetPreds {
            class: self
                .class
                .iter()
                .copied()
                .filter(|&(i, _)| mine(i))
                .collect(),
            value: self
                .value
                .iter()
                .copied()
                .filter(|&(i, _)| mine(i))
                .collect(),
        }
    }

    /// True when no prediction is held.
    pub fn is_empty(&self) -> bool {
        self.class.is_empty() && self.value.is_empty()
    }
}

/// Everything one unit's folds predicted.
#[derive(Debug, Default)]
pub(crate) struct UnitPreds {
    /// The subjects of the unit, sorted.
    pub subjects: Vec<String>,
    /// Out-of-fold predictions by channel set.
    pub by_set: BTreeMap<ChannelSet, SetPreds>,
    /// PCA components kept in each fold, by channel set.
    pub components: BTreeMap<ChannelSet, Vec<usize>>,
    /// Exhaustive search: out-of-fold predictions by channel subset (0-based).
    pub subsets: BTreeMap<Vec<usize>, SetPreds>,
    /// Calibrated `loso`: what each held-out subject's calibration found.
    pub calibration: BTreeMap<String, serde_json::Value>,
}

impl UnitPreds {
    /// Adds one fold's predictions of `set` (after the folds before it).
    fn add(&mut self, set: &ChannelSet, fp: &FoldPred) {
        self.components
            .entry(set.clone())
            .or_default()
            .push(fp.components);
        self.by_set.entry(set.clone()).or_default().extend(fp);
    }
}

/// Out-of-fold predictions of one channel set in one fold.
struct FoldPred {
    test: Vec<usize>,
    class: Vec<u8>,
    value: Vec<f64>,
    components: usize,
}

/// Fits one channel set on a fold's training part (then [`predict_fold`] predicts its test
/// part). Training rows whose matrix would take more than `stream_above` bytes are read
/// from the cache a block at a time ([`FeatureCache::streaming_folds_above`]); the fit is
/// the same either way.
#[allow(clippy::too_many_arguments)]
fn fit_fold(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    cache: &FeatureCache,
    fold: &Fold,
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
    stream_above: usize,
) -> Result<Fitted, PipelineError> {
    // With `study --low-memory`, large training sets are read from the cache a block at a
    // time (no training matrix); by default every fold copies its rows into a matrix.
    let xtr = cache
        .fold_rows(data, &fold.train, channels, scales)?
        .materialised_up_to(stream_above)?;
    let target_c: Vec<u8>;
    let target_v: Vec<f64>;
    let target = match task {
        Task::Gr => {
            target_c = fold
                .train
                .iter()
                .map(|&i| data.instances[i].class)
                .collect();
            Target::Classes(&target_c)
        }
        Task::Fe => {
            target_v = fold
                .train
                .iter()
                .map(|&i| data.instances[i].force)
                .collect();
            Target::Values(&target_v)
        }
    };
    let (used, ones) = (channels.to_vec(), vec![1.0; channels.len()]);
    let fitted = match xtr {
        // Standardised and projected in place.
        FoldRows::Matrix(m) => Fitted::fit(cfg, used, ones, m, target)?,
        mut rows => Fitted::fit_blocks(cfg, used, ones, &mut rows, target)?,
    };
    Ok(fitted)
}

/// A fold's test part through the steps [`fit_fold`] fitted.
fn predict_fold(
    data: &StudyData,
    cache: &FeatureCache,
    fold: &Fold,
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
    fitted: &Fitted,
) -> Result<FoldPred, PipelineError> {
    // The test part's rows once the fit is done, read from the cache as the training rows
    // were, standardised and projected a block at a time.
    let mut x = cache
        .fold_rows(data, &fold.test, channels, scales)?
        .materialised_up_to(0)?;
    let mut z = Standardised::new(&mut x, &fitted.standardiser)
        .map_err(|e| PipelineError::learn("standardiser", e))?;
    let p = fitted
        .pca
        .transform_blocks(&mut z, || "the PCA projection of a fold's test part".into())
        .map_err(|e| PipelineError::learn("pca", e))?;
    drop(z);
    drop(x);
    let mut out = FoldPred {
        test: fold.test.clone(),
        class: Vec::new(),
        value: Vec::new(),
        components: fitted.pca.n_components(),
    };
    match &fitted.head {
        ModelHead::Gr { knn, .. } => {
            out.class = knn.predict_batch(&p).into_iter().map(|q| q.class).collect();
        }
        ModelHead::Lda { lda } => {
            out.class = lda
                .predict_batch(&p)
                .into_iter()
                .enumerate()
                .map(|(i, c)| {
                    c.ok_or_else(|| {
                        PipelineError::Data(format!(
                            "the LDA gave no class for test instance {} (a non-finite feature \
                             or score)",
                            fold.test[i]
                        ))
                    })
                })
                .collect::<Result<_, _>>()?;
        }
        ModelHead::Fe { tree } => out.value = tree.predict(&p),
        ModelHead::Ridge { ridge } => out.value = ridge.predict(&p),
    }
    Ok(out)
}

/// The folds of one unit, in the data's instance numbering.
pub(crate) fn unit_folds(
    opts: &StudyOptions,
    data: &StudyData,
    unit: &[usize],
) -> Result<Vec<Fold>, PipelineError> {
    if let Some(t) = &opts.scheme.transfer {
        return super::transfer::transfer_folds(t, data, unit);
    }
    let info = data.info(unit.iter().copied());
    let local = opts
        .scheme
        .scheme
        .folds(&info)
        .map_err(|e| PipelineError::learn(format!("cv {}", opts.scheme.name), e))?;
    Ok(local
        .into_iter()
        .map(|f| Fold {
            train: f.train.iter().map(|&i| unit[i]).collect(),
            test: f.test.iter().map(|&i| unit[i]).collect(),
        })
        .collect())
}

/// Fits run in parallel before their predictions are merged (see [`evaluate_unit`]).
const PARALLEL_FITS: usize = 64;

/// Runs every fold of one unit. In each fold the normalisation constants of each subject
/// and the mRMR ranking come from the training part only.
pub(crate) fn evaluate_unit(
    cfg: &ChainConfig,
    opts: &StudyOptions,
    data: &StudyData,
    cache: &FeatureCache,
    unit: &[usize],
    sets: &[ChannelSet],
    progress: &dyn super::Progress,
) -> Result<UnitPreds, PipelineError> {
    let folds = unit_folds(opts, data, unit)?;
    let mut subjects: Vec<String> = unit
        .iter()
        .map(|&i| data.preps[data.instances[i].prep].subject.to_string())
        .collect();
    subjects.sort();
    subjects.dedup();
    let mut out = UnitPreds {
        subjects,
        ..UnitPreds::default()
    };
    if let Some(uc) = &opts.scheme.calibration {
        evaluate_calibrated(cfg, opts, data, cache, &folds, sets, uc, &mut out, progress)?;
        return Ok(out);
    }
    // Every (fold, channel set) fit is independent, so they run in parallel, not only the
    // units: a study with one unit (`loso`) or with units of unequal size (the grip-force
    // volunteers) kept one core idle otherwise. The results are merged in the sequential
    // order (fold by fold, then the sets, then the subsets), so the output is the same
    // whatever the thread count.
    use rayon::prelude::*;
    // Per fold: each subject's normalisation constants, and the mRMR channel order.
    type FoldSetup = (BTreeMap<String, Vec<f64>>, Vec<usize>);
    let per_fold: Vec<FoldSetup> = folds
        .par_iter()
        .map(|fold| -> Result<_, PipelineError> {
            let mut scales = BTreeMap::new();
            for s in &out.subjects {
                scales.insert(s.clone(), data.scales(cfg, s, &fold.train)?.0);
            }
            let ranking = rank(cfg, opts.task, data, &fold.train, &scales)?;
            Ok((scales, ranking.order))
        })
        .collect::<Result<_, _>>()?;
    // (fold, channels, the set it stands for: `None` for an exhaustive subset).
    let mut tasks: Vec<(usize, Vec<usize>, Option<&ChannelSet>)> = Vec::new();
    for (f, (_, order)) in per_fold.iter().enumerate() {
        for set in sets {
            let channels: Vec<usize> = match set {
                ChannelSet::TopK(k) => order[..*k].to_vec(),
                ChannelSet::Fixed(c) => c.channels().to_vec(),
            };
            tasks.push((f, channels, Some(set)));
        }
        if opts.exhaustive {
            let c = data.channels.min(16);
            for mask in 1u32..(1 << c) {
                tasks.push((f, (0..c).filter(|b| mask >> b & 1 == 1).collect(), None));
            }
        }
    }
    // In chunks, so that the predictions waiting to be merged stay a few folds' worth even
    // for an exhaustive search (255 subsets per fold on 8 channels).
    for chunk in tasks.chunks(PARALLEL_FITS) {
        let fps: Vec<FoldPred> = chunk
            .par_iter()
            .map(|(f, channels, _)| {
                let (fold, scales) = (&folds[*f], &per_fold[*f].0);
                let fitted = fit_fold(
                    cfg,
                    opts.task,
                    data,
                    cache,
                    fold,
                    channels,
                    scales,
                    cache.stream_above(),
                )?;
                let fp = predict_fold(data, cache, fold, channels, scales, &fitted)?;
                progress.advance(1);
                Ok(fp)
            })
            .collect::<Result<_, PipelineError>>()?;
        for ((_, channels, set), fp) in chunk.iter().zip(fps) {
            match set {
                Some(set) => out.add(set, &fp),
                None => out.subsets.entry(channels.clone()).or_default().extend(&fp),
            }
        }
    }
    Ok(out)
}

/// The calibrated `loso` folds ([`super::calibrated`]), in parallel: each held-out
/// subject's normalisation constants come from its calibration part only, and only its
/// test part is predicted.
#[allow(clippy::too_many_arguments)]
fn evaluate_calibrated(
    cfg: &ChainConfig,
    opts: &StudyOptions,
    data: &StudyData,
    cache: &FeatureCache,
    folds: &[Fold],
    sets: &[ChannelSet],
    uc: &super::calibrated::UserCalibration,
    out: &mut UnitPreds,
    progress: &dyn super::Progress,
) -> Result<(), PipelineError> {
    use rayon::prelude::*;
    type FoldOut = (String, serde_json::Value, Vec<(ChannelSet, FoldPred)>);
    let subjects = out.subjects.clone();
    let done: Vec<FoldOut> = folds
        .par_iter()
        .map(|fold| -> Result<FoldOut, PipelineError> {
            let fc = super::calibrated::prepare_fold(data, uc, &fold.train, &fold.test)?;
            let mut scales = BTreeMap::new();
            for s in &subjects {
                let from = if *s == fc.subject {
                    &fc.cal
                } else {
                    &fold.train
                };
                scales.insert(s.clone(), data.scales(cfg, s, from)?.0);
            }
            let ranking = rank(cfg, opts.task, data, &fold.train, &scales)?;
            let mut preds = Vec::new();
            let mut weights = serde_json::Map::new();
            for set in sets {
                let channels: Vec<usize> = match set {
                    ChannelSet::TopK(k) => ranking.order[..*k].to_vec(),
                    ChannelSet::Fixed(c) => c.channels().to_vec(),
                };
                let (class, components, w) = super::calibrated::fit_predict(
                    cfg,
                    data,
                    cache,
                    uc,
                    &fc,
                    &fold.train,
                    &channels,
                    &scales,
                )?;
                weights.insert(set.to_string(), w.into());
                preds.push((
                    set.clone(),
                    FoldPred {
                        test: fc.test.clone(),
                        value: Vec::new(),
                        class,
                        components,
                    },
                ));
                progress.advance(1);
            }
            let info = serde_json::json!({
                "seconds": uc.seconds,
                "calibration_instances": fc.cal.len(),
                "shift": fc.shifts.get(&fc.subject).copied().unwrap_or(0),
                "adaptation_weight": weights,
            });
            Ok((fc.subject, info, preds))
        })
        .collect::<Result<_, _>>()?;
    for (subject, info, preds) in done {
        for (set, fp) in preds {
            out.add(&set, &fp);
        }
        out.calibration.insert(subject, info);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::SchemeSpec;
    use crate::study::tests::toy_gr_data;

    /// A fold fitted on training rows read from the cache a block at a time predicts what
    /// the same fold fitted on their matrix predicts, to the last bit, with the same PCA.
    #[test]
    fn a_fold_fitted_from_the_cache_in_blocks_equals_one_fitted_on_its_matrix() {
        let cfg = ChainConfig::reference();
        let data = toy_gr_data(&cfg);
        let cache = FeatureCache::build(&cfg, &data).unwrap();
        let scheme = SchemeSpec::parse("shuffled5", &cfg, 0, &[], &[]).unwrap();
        let opts = StudyOptions {
            task: Task::Gr,
            scheme,
            counts: vec![1],
            fixed: vec![],
            exhaustive: false,
        };
        let unit: Vec<usize> = (0..data.instances.len()).collect();
        let folds = unit_folds(&opts, &data, &unit).unwrap();
        let mut scales = BTreeMap::new();
        for s in data.subjects() {
            let sc = data.scales(&cfg, &s, &folds[0].train).unwrap().0;
            scales.insert(s, sc);
        }
        let mut checked = 0;
        for fold in &folds[..2] {
            // More than one block of rows (256), so block boundaries are crossed.
            assert!(fold.train.len() > 600, "{} training rows", fold.train.len());
            for channels in [vec![0], vec![2, 0], vec![1, 2, 0]] {
                let fit = |above| {
                    let f = fit_fold(
                        &cfg,
                        Task::Gr,
                        &data,
                        &cache,
                        fold,
                        &channels,
                        &scales,
                        above,
                    )
                    .unwrap();
                    let p = predict_fold(&data, &cache, fold, &channels, &scales, &f).unwrap();
                    // The fitted steps to the last bit (JSON writes the shortest decimal that
                    // reads back to the same double), and the predictions.
                    (serde_json::to_string(&f).unwrap(), p)
                };
                let ((fb, blocks), (fm, matrix)) = (fit(0), fit(usize::MAX));
                assert_eq!(fb, fm, "channels {channels:?}");
                assert_eq!(blocks.class, matrix.class, "channels {channels:?}");
                assert_eq!(blocks.components, matrix.components);
                assert_eq!(blocks.test, matrix.test);
                assert!(!blocks.class.is_empty());
                checked += 1;
            }
        }
        assert_eq!(checked, 6);
    }
}
