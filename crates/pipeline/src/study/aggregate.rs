//! From pooled out-of-fold predictions to metrics: per subject, then the mean over subjects.

use super::folds::{SetPreds, UnitPreds};
use super::results::{BestSubset, ChannelSet, Confusion, Metric, RankingOut, SubjectResult};
use crate::config::{ChainConfig, FilterMode};
use crate::dataset::StudyData;
use crate::error::PipelineError;
use crate::model::Task;
use crate::steps::rank;
use std::collections::BTreeMap;
use wristemg_dsp::{SosFilter, butterworth_lowpass, filtfilt};
use wristemg_learn::{ConfusionMatrix, accuracy, balanced_accuracy, mdape, r2, rmse};

/// Low-passes FE predictions per recording in time order (zero phase or causal, as set),
/// as the paper filters the regressor's output at 1 Hz.
fn filter_force(
    cfg: &ChainConfig,
    data: &StudyData,
    preds: &mut [(usize, f64)],
) -> Result<(), PipelineError> {
    if cfg.model.force_cutoff_hz <= 0.0 {
        return Ok(());
    }
    preds.sort_by_key(|&(i, _)| (data.instances[i].prep, data.instances[i].pos));
    let mut a = 0;
    while a < preds.len() {
        let prep = data.instances[preds[a].0].prep;
        let mut b = a;
        while b < preds.len() && data.instances[preds[b].0].prep == prep {
            b += 1;
        }
        let fs = data.preps[prep].rate_hz / data.strides[prep] as f64;
        let sos = butterworth_lowpass(cfg.model.force_order, cfg.model.force_cutoff_hz, fs)
            .map_err(|e| PipelineError::dsp("force output filter", e))?;
        let y: Vec<f64> = preds[a..b].iter().map(|p| p.1).collect();
        let f = match cfg.model.force_filter {
            FilterMode::ZeroPhase if y.len() > wristemg_dsp::filtfilt_padlen(&sos) => {
                filtfilt(&sos, &y).map_err(|e| PipelineError::dsp("force output filter", e))?
            }
            _ => {
                let mut filt = SosFilter::new(sos, 1)
                    .map_err(|e| PipelineError::dsp("force output filter", e))?;
                y.iter().map(|&v| filt.process(v)).collect()
            }
        };
        for (p, v) in preds[a..b].iter_mut().zip(f) {
            p.1 = v;
        }
        a = b;
    }
    Ok(())
}

/// The metric of one subject's predictions (FE predictions are low-passed first), and for
/// GR the balanced accuracy and the confusion matrix.
fn metric_of(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    preds: &mut SetPreds,
) -> Result<(Metric, Option<(f64, Confusion)>), PipelineError> {
    match task {
        Task::Gr => {
            let t: Vec<u8> = preds
                .class
                .iter()
                .map(|&(i, _)| data.instances[i].class)
                .collect();
            let p: Vec<u8> = preds.class.iter().map(|&(_, c)| c).collect();
            let acc = accuracy(&t, &p).map_err(|e| PipelineError::learn("accuracy", e))?;
            let bal = balanced_accuracy(&t, &p).map_err(|e| PipelineError::learn("accuracy", e))?;
            let cm =
                ConfusionMatrix::new(&t, &p).map_err(|e| PipelineError::learn("confusion", e))?;
            Ok((Metric::Accuracy(acc), Some((bal, Confusion::from(&cm)))))
        }
        Task::Fe => {
            filter_force(cfg, data, &mut preds.value)?;
            let t: Vec<f64> = preds
                .value
                .iter()
                .map(|&(i, _)| data.instances[i].force)
                .collect();
            let p: Vec<f64> = preds.value.iter().map(|&(_, v)| v).collect();
            let e = |e| PipelineError::learn("force metrics", e);
            Ok((
                Metric::Force {
                    rmse: rmse(&t, &p).map_err(e)?,
                    mdape: mdape(&t, &p, cfg.model.mdape_threshold).map_err(e)?,
                    r2: r2(&t, &p).map_err(e)?,
                },
                None,
            ))
        }
    }
}

/// The best subset of each size among the exhaustive search's predictions of one subject.
fn best_subsets(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    subsets: &BTreeMap<Vec<usize>, SetPreds>,
    subject: &str,
) -> Result<Vec<BestSubset>, PipelineError> {
    let mut best: Vec<BestSubset> = Vec::new();
    for (channels, preds) in subsets {
        let mut mine = preds.of_subject(data, subject);
        if mine.is_empty() {
            continue;
        }
        let (m, _) = metric_of(cfg, task, data, &mut mine)?;
        let k = channels.len();
        let one_based = || channels.iter().map(|c| c + 1).collect();
        match best.iter_mut().find(|b| b.k == k) {
            Some(b) if m.better_than(&b.metric) => {
                b.channels = one_based();
                b.metric = m;
            }
            Some(_) => {}
            None => best.push(BestSubset {
                k,
                channels: one_based(),
                metric: m,
            }),
        }
    }
    best.sort_by_key(|b| b.k);
    Ok(best)
}

/// Splits one unit's pooled predictions by subject and scores each; a subject with no
/// tested instance gives no result.
pub(crate) fn score_unit(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    unit: &[usize],
    preds: &UnitPreds,
    sets: &[ChannelSet],
) -> Result<Vec<SubjectResult>, PipelineError> {
    let subject_of = |i: usize| &*data.preps[data.instances[i].prep].subject;
    let mut out = Vec::new();
    for s in &preds.subjects {
        // A subject with no tested instance (a training subject of `transfer`) is skipped
        // before its ranking is computed.
        if !preds.by_set.values().any(|p| {
            p.class
                .iter()
                .map(|c| c.0)
                .chain(p.value.iter().map(|v| v.0))
                .any(|i| subject_of(i) == s)
        }) {
            continue;
        }
        let mine: Vec<usize> = unit
            .iter()
            .copied()
            .filter(|&i| subject_of(i) == s)
            .collect();
        let mut scales = BTreeMap::new();
        scales.insert(s.clone(), data.scales(cfg, s, &mine)?.0);
        let ranking = RankingOut::from(&rank(cfg, task, data, &mine, &scales)?);
        let mut by_set = BTreeMap::new();
        let mut balanced = BTreeMap::new();
        let mut confusion = BTreeMap::new();
        let mut pca = BTreeMap::new();
        let mut tested = 0;
        for set in sets {
            let mut sp = preds
                .by_set
                .get(set)
                .map(|p| p.of_subject(data, s))
                .unwrap_or_default();
            if sp.is_empty() {
                continue;
            }
            tested = sp.class.len().max(sp.value.len());
            let (m, bal) = metric_of(cfg, task, data, &mut sp)?;
            by_set.insert(set.clone(), m);
            if let Some((b, c)) = bal {
                balanced.insert(set.clone(), b);
                confusion.insert(set.clone(), c);
            }
            let c = &preds.components[set];
            pca.insert(set.clone(), c.iter().sum::<usize>() as f64 / c.len() as f64);
        }
        let best_subsets = best_subsets(cfg, task, data, &preds.subsets, s)?;
        if by_set.is_empty() {
            continue;
        }
        out.push(SubjectResult {
            subject: s.clone(),
            instances: tested,
            ranking,
            by_set,
            balanced_by_set: balanced,
            confusion_by_set: confusion,
            pca_components: pca,
            best_subsets,
            calibration: preds.calibration.get(s.as_str()).cloned(),
        });
    }
    Ok(out)
}

/// The mean over subjects of each set's metric and PCA components. Top-k sets go to the
/// first map (by k), fixed sets to the second.
pub(crate) type Means = (
    BTreeMap<usize, Metric>,
    BTreeMap<super::results::ChannelList, Metric>,
    BTreeMap<ChannelSet, f64>,
);

/// See [`Means`].
pub(crate) fn mean_over_subjects(per_subject: &[SubjectResult], sets: &[ChannelSet]) -> Means {
    let mut mean_by_k = BTreeMap::new();
    let mut fixed = BTreeMap::new();
    let mut pca = BTreeMap::new();
    for set in sets {
        let ms: Vec<Metric> = per_subject
            .iter()
            .filter_map(|s| s.by_set.get(set).copied())
            .collect();
        let Some(m) = Metric::mean(&ms) else { continue };
        match set {
            ChannelSet::TopK(k) => mean_by_k.insert(*k, m),
            ChannelSet::Fixed(c) => fixed.insert(c.clone(), m),
        };
        let cs: Vec<f64> = per_subject
            .iter()
            .filter_map(|s| s.pca_components.get(set).copied())
            .collect();
        pca.insert(set.clone(), cs.iter().sum::<f64>() / cs.len().max(1) as f64);
    }
    (mean_by_k, fixed, pca)
}
