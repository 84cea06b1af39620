//! Fold evaluation: for each fold of one unit (a subject's instances, or everything for
//! `loso`), fit every step on the training part and predict the test part, for every
//! channel set (and every subset with `exhaustive`).

use super::StudyOptions;
use super::cache::FeatureCache;
use super::results::ChannelSet;
use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::PipelineError;
use crate::model::{Fitted, ModelHead, Target, Task};
use crate::steps::rank;
use std::collections::BTreeMap;
use wristemg_learn::Fold;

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
}

/// Out-of-fold predictions of one channel set in one fold.
struct FoldPred {
    test: Vec<usize>,
    class: Vec<u8>,
    value: Vec<f64>,
    components: usize,
}

fn fit_predict(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    cache: &FeatureCache,
    fold: &Fold,
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<FoldPred, PipelineError> {
    let xtr = cache.rows(data, &fold.train, channels, scales)?;
    let xte = cache.rows(data, &fold.test, channels, scales)?;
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
    let fitted = Fitted::fit(
        cfg,
        channels.to_vec(),
        vec![1.0; channels.len()],
        xtr,
        target,
    )?;
    let mut x = xte;
    fitted.standardiser.transform(&mut x);
    let p = fitted.pca.transform(&x);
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
    let info: Vec<_> = unit.iter().map(|&i| data.info[i].clone()).collect();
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
    for fold in &folds {
        let mut scales = BTreeMap::new();
        for s in &out.subjects {
            scales.insert(s.clone(), data.scales(cfg, s, &fold.train)?.0);
        }
        let ranking = rank(cfg, opts.task, data, &fold.train, &scales)?;
        for set in sets {
            let channels: Vec<usize> = match set {
                ChannelSet::TopK(k) => ranking.order[..*k].to_vec(),
                ChannelSet::Fixed(c) => c.channels().to_vec(),
            };
            let fp = fit_predict(cfg, opts.task, data, cache, fold, &channels, &scales)?;
            out.components
                .entry(set.clone())
                .or_default()
                .push(fp.components);
            out.by_set.entry(set.clone()).or_default().extend(&fp);
            progress.advance(1);
        }
        if opts.exhaustive {
            let c = data.channels.min(16);
            for mask in 1u32..(1 << c) {
                let channels: Vec<usize> = (0..c).filter(|b| mask >> b & 1 == 1).collect();
                let fp = fit_predict(cfg, opts.task, data, cache, fold, &channels, &scales)?;
                out.subsets.entry(channels).or_default().extend(&fp);
                progress.advance(1);
            }
        }
    }
    Ok(out)
}
