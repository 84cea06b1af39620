//! The paper's channel study: metric against the number of mRMR-ranked channels, under a
//! cross-validation scheme, per subject and on average.
//!
//! For each fold, every fitted step sees the training part only: the normalisation constants
//! (unless they come from separate MVC recordings), the mRMR ranking, the standardiser, the
//! PCA and the model. Windows are causal and computed on each recording's whole stream, so a
//! test instance's window may reach back into training samples of the same recording (which
//! the `blocked` scheme's purge gap prevents), but never forward.

use crate::chain::FeatureStage;
use crate::config::{ChainConfig, FilterMode};
use crate::data::StudyData;
use crate::error::{PipelineError, try_filled, try_reserve};
use crate::model::{Fitted, ModelHead, Target, Task};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use wristemg_dsp::{SosFilter, butterworth_lowpass, filtfilt};
use wristemg_features::{ChannelFeature, FeatureSpec, window_features};
use wristemg_learn::{
    ConfusionMatrix, CvScheme, Fold, Matrix, MrmrParams, MrmrRanking, MrmrTarget, accuracy,
    balanced_accuracy, mdape, mrmr, r2, rmse,
};

/// A cross-validation scheme as named on the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeSpec {
    /// The name (`shuffled5`, `blocked5`, `loco`, `sessions`, `loso`, `tasks`).
    pub name: String,
    /// The scheme.
    pub scheme: CvScheme,
    /// Whether folds are formed within each subject (all but `loso`).
    pub per_subject: bool,
}

impl SchemeSpec {
    /// Parses `shuffled<K>`, `blocked<K>`, `loco`, `sessions`, `loso`, `tasks`. The `blocked`
    /// purge gap is N + 50 samples (the reference's); `tasks` takes the train/test task lists.
    pub fn parse(
        s: &str,
        cfg: &ChainConfig,
        seed: u64,
        train_tasks: &[String],
        test_tasks: &[String],
    ) -> Result<Self, PipelineError> {
        let bad = || PipelineError::Setting {
            name: "cv",
            value: s.into(),
            expected: "shuffled<K>, blocked<K>, loco, sessions, loso or tasks".into(),
        };
        let l = s.trim().to_ascii_lowercase();
        let k_of = |rest: &str| -> Result<usize, PipelineError> {
            if rest.is_empty() {
                Ok(5)
            } else {
                rest.parse::<usize>()
                    .map_err(|_| bad())
                    .and_then(|k| if k >= 2 { Ok(k) } else { Err(bad()) })
            }
        };
        let (scheme, per_subject) = if let Some(rest) = l.strip_prefix("shuffled") {
            (
                CvScheme::Shuffled {
                    k: k_of(rest)?,
                    seed,
                },
                true,
            )
        } else if let Some(rest) = l.strip_prefix("blocked") {
            (
                CvScheme::Blocked {
                    k: k_of(rest)?,
                    purge: cfg.features.window + 50,
                },
                true,
            )
        } else {
            match l.as_str() {
                "loco" => (CvScheme::LeaveOneCycleOut, true),
                "sessions" => (CvScheme::Sessions, true),
                "loso" => (CvScheme::LeaveOneSubjectOut, false),
                "tasks" => {
                    if train_tasks.is_empty() || test_tasks.is_empty() {
                        return Err(PipelineError::Setting {
                            name: "cv",
                            value: s.into(),
                            expected: "--train-tasks and --test-tasks with the tasks scheme".into(),
                        });
                    }
                    (
                        CvScheme::Tasks {
                            train: train_tasks.to_vec(),
                            test: test_tasks.to_vec(),
                        },
                        true,
                    )
                }
                _ => return Err(bad()),
            }
        };
        Ok(Self {
            name: l,
            scheme,
            per_subject,
        })
    }

    /// True for the schemes whose test instances never neighbour a training window of the
    /// same recording in time (everything but `shuffled`).
    pub fn leakage_free(&self) -> bool {
        !matches!(self.scheme, CvScheme::Shuffled { .. })
    }
}

/// A channel set evaluated by the study.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum ChannelSet {
    /// The top k of each fold's mRMR ranking.
    TopK(usize),
    /// A fixed set (0-based channels).
    Fixed(Vec<usize>),
}

impl ChannelSet {
    /// `k=3` or `{2,5,8}` (1-based).
    pub fn label(&self) -> String {
        match self {
            ChannelSet::TopK(k) => k.to_string(),
            ChannelSet::Fixed(c) => format!(
                "{{{}}}",
                c.iter()
                    .map(|c| (c + 1).to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            ),
        }
    }
}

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

/// A metric value: accuracy for GR, an error triple for FE.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Metric {
    /// GR accuracy in [0, 1].
    Accuracy(f64),
    /// FE errors.
    Force {
        /// Root-mean-square error, in units of the 95th-percentile force.
        rmse: f64,
        /// Median absolute percentage error, %.
        mdape: f64,
        /// Coefficient of determination.
        r2: f64,
    },
}

impl Metric {
    fn mean(ms: &[Metric]) -> Option<Metric> {
        if ms.is_empty() {
            return None;
        }
        let n = ms.len() as f64;
        Some(match ms[0] {
            Metric::Accuracy(_) => Metric::Accuracy(
                ms.iter()
                    .map(|m| {
                        if let Metric::Accuracy(a) = m {
                            *a
                        } else {
                            f64::NAN
                        }
                    })
                    .sum::<f64>()
                    / n,
            ),
            Metric::Force { .. } => {
                let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
                for m in ms {
                    if let Metric::Force { rmse, mdape, r2 } = m {
                        a += rmse;
                        b += mdape;
                        c += r2;
                    }
                }
                Metric::Force {
                    rmse: a / n,
                    mdape: b / n,
                    r2: c / n,
                }
            }
        })
    }

    /// The headline number: accuracy in % for GR, MdAPE in % for FE.
    pub fn headline(&self) -> f64 {
        match self {
            Metric::Accuracy(a) => 100.0 * a,
            Metric::Force { mdape, .. } => *mdape,
        }
    }
}

/// A ranking in 1-based channel numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankingOut {
    /// Channels, best first, 1-based.
    pub order: Vec<usize>,
    /// Normalised mRMR score of channel 1..K (sums to 1).
    pub scores: Vec<f64>,
    /// Relevance (mutual information with the target, nats) of channel 1..K.
    pub relevance: Vec<f64>,
}

impl From<&MrmrRanking> for RankingOut {
    fn from(r: &MrmrRanking) -> Self {
        Self {
            order: r.order.iter().map(|c| c + 1).collect(),
            scores: r.scores.clone(),
            relevance: r.relevance.clone(),
        }
    }
}

/// One subject's (or, for `loso`, one left-out subject's) result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SubjectResult {
    /// Subject id.
    pub subject: String,
    /// Test instances evaluated.
    pub instances: usize,
    /// mRMR ranking on all the subject's instances (descriptive; each fold ranks on its
    /// training part).
    pub ranking: RankingOut,
    /// Metric by channel set label (`1`..`8`, `{2,5,8}`).
    pub by_set: BTreeMap<String, Metric>,
    /// GR: balanced accuracy by channel set.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub balanced_by_set: BTreeMap<String, f64>,
    /// GR: confusion matrix and per-class recall by channel set.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub confusion_by_set: BTreeMap<String, Confusion>,
    /// Mean PCA components kept by channel set.
    pub pca_components: BTreeMap<String, f64>,
    /// Exhaustive search: the best subset of each size and its metric (with `--exhaustive`).
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub best_subsets: Vec<BestSubset>,
}

/// A confusion matrix with gesture names (GR).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confusion {
    /// Class names labelling rows (true) and columns (predicted).
    pub classes: Vec<String>,
    /// Counts, one row per true class.
    pub counts: Vec<Vec<u64>>,
    /// Recall of each class (null when the class has no true instance).
    pub recall: Vec<Option<f64>>,
}

impl From<&ConfusionMatrix> for Confusion {
    fn from(c: &ConfusionMatrix) -> Self {
        let m = c.classes.len();
        Self {
            classes: c
                .classes
                .iter()
                .map(|&k| {
                    wristemg_core::Gesture::from_code(k)
                        .map_or_else(|| k.to_string(), |g| g.name().to_string())
                })
                .collect(),
            counts: (0..m)
                .map(|i| (0..m).map(|j| c.count(i, j)).collect())
                .collect(),
            recall: c.recall(),
        }
    }
}

/// The best channel subset of one size.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BestSubset {
    /// Subset size.
    pub k: usize,
    /// Channels, 1-based.
    pub channels: Vec<usize>,
    /// Its metric.
    pub metric: Metric,
}

/// The study's result under one scheme.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyResult {
    /// `gr` or `fe`.
    pub task: String,
    /// Scheme name.
    pub cv: String,
    /// Whether the scheme keeps test windows apart from training windows in time.
    pub leakage_free: bool,
    /// Envelope filter mode.
    pub envelope: String,
    /// Mean over subjects of the metric by top-k channel count (`"1"`..`"8"`): GR accuracy in
    /// [0, 1]; FE `{rmse, mdape, r2}`.
    pub mean_by_k: BTreeMap<String, Metric>,
    /// Mean over subjects for each fixed channel set (label like `{2,5,8}`, 1-based).
    pub fixed: BTreeMap<String, Metric>,
    /// Mean PCA components by channel set.
    pub pca_components: BTreeMap<String, f64>,
    /// Per subject.
    pub per_subject: Vec<SubjectResult>,
    /// mRMR ranking pooled over all subjects' instances.
    pub ranking: RankingOut,
    /// Subjects, recordings and instances used.
    pub data: DataSummary,
}

/// What the study ran on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DataSummary {
    /// Subjects.
    pub subjects: usize,
    /// Recordings that gave instances.
    pub recordings: usize,
    /// Instances.
    pub instances: usize,
    /// Instance stride.
    pub stride: usize,
    /// Where the normalisation constants came from.
    pub normalisation: String,
}

fn sets_for(opts: &StudyOptions, channels: usize) -> Vec<ChannelSet> {
    let mut v: Vec<ChannelSet> = opts
        .counts
        .iter()
        .filter(|&&k| k >= 1 && k <= channels)
        .map(|&k| ChannelSet::TopK(k))
        .collect();
    for f in &opts.fixed {
        if f.iter().all(|&c| c < channels) {
            v.push(ChannelSet::Fixed(f.clone()));
        }
    }
    v
}

/// The normalised envelopes at the given instances (rows) for mRMR.
fn mrmr_rows(
    data: &StudyData,
    idx: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<Matrix, PipelineError> {
    let c = data.channels;
    let mut m = Vec::new();
    try_reserve(&mut m, idx.len().saturating_mul(c), || {
        format!("the mRMR matrix ({} instances x {c} channels)", idx.len())
    })?;
    for &i in idx {
        let inst = &data.instances[i];
        let p = &data.preps[inst.prep];
        let s = &scales[&*p.subject];
        m.extend(p.envelope.row(inst.pos).iter().zip(s).map(|(v, s)| v / s));
    }
    Ok(Matrix {
        rows: idx.len(),
        cols: c,
        data: m,
    })
}

/// Ranks the channels by mRMR on the given instances.
pub fn rank(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    idx: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<MrmrRanking, PipelineError> {
    let x = mrmr_rows(data, idx, scales)?;
    let params = MrmrParams {
        bins: cfg.model.mrmr_bins,
        criterion: cfg.model.mrmr_criterion,
    };
    let r = match task {
        Task::Gr => {
            let y: Vec<u8> = idx.iter().map(|&i| data.instances[i].class).collect();
            mrmr(&x, MrmrTarget::Classes(&y), &params)
        }
        Task::Fe => {
            let y: Vec<f64> = idx.iter().map(|&i| data.instances[i].force).collect();
            mrmr(&x, MrmrTarget::Continuous(&y), &params)
        }
    };
    r.map_err(|e| PipelineError::learn("mrmr", e))
}

/// Features of the given instances (sorted by recording, then position) on `channels`,
/// each recording's envelope divided by its subject's scales. Runs the shared
/// [`FeatureStage`] over each involved recording's whole stream.
pub fn features(
    cfg: &ChainConfig,
    data: &StudyData,
    idx: &[usize],
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<Matrix, PipelineError> {
    let k = channels.len();
    let mut rows: Vec<f64> = Vec::new();
    let width = crate::chain::feature_spec(&cfg.features).len(k);
    try_reserve(&mut rows, idx.len().saturating_mul(width), || {
        format!(
            "the feature matrix ({} instances x {width} features)",
            idx.len()
        )
    })?;
    let mut cols = 0;
    let mut frame = vec![0.0; k];
    let mut j = 0;
    while j < idx.len() {
        let prep_i = data.instances[idx[j]].prep;
        let p = &data.preps[prep_i];
        let s = &scales[&*p.subject];
        let sel: Vec<f64> = channels.iter().map(|&c| s[c]).collect();
        let mut stage = FeatureStage::new(&cfg.features, sel)?;
        cols = stage.len();
        let mut next = j;
        for pos in 0..p.len() {
            if next >= idx.len() || data.instances[idx[next]].prep != prep_i {
                break;
            }
            let row = p.envelope.row(pos);
            for (f, &c) in frame.iter_mut().zip(channels) {
                *f = row[c];
            }
            let full = stage.push(&frame);
            while next < idx.len()
                && data.instances[idx[next]].prep == prep_i
                && data.instances[idx[next]].pos == pos
            {
                if !full {
                    return Err(PipelineError::Data(format!(
                        "instance at sample {pos} precedes a full window"
                    )));
                }
                rows.extend_from_slice(stage.features());
                next += 1;
            }
        }
        if next == j {
            return Err(PipelineError::Data("instances out of order".into()));
        }
        j = next;
    }
    Matrix::new(idx.len(), cols, rows).map_err(|e| PipelineError::learn("features", e))
}

/// Per-channel window features of every instance, computed once on the unnormalised
/// envelope, then rescaled for each fold's normalisation constants.
///
/// Why: the study refits the normalisation in every fold, and recomputing the window features
/// of every channel set in every fold was a third of the study's time (measured with `perf`
/// on the simulated cohort). The per-channel features are homogeneous in the scale (MAV, RMS,
/// STD, MAX, MIN and WL scale with it, VAR with its square, the AR coefficients not at all),
/// so dividing the cached values gives the features of the normalised envelope up to
/// rounding (checked against [`features`] in the tests). The spatial features mix channels and
/// are recomputed from the envelope at the instance with the features crate's own code.
/// Training a model ([`crate::train`]) always uses [`features`], the shared streaming path.
#[derive(Debug, Clone)]
pub struct FeatureCache {
    per_channel: usize,
    channels: usize,
    /// Scale exponent of each per-channel column.
    exps: Vec<i32>,
    spatial: bool,
    data: Vec<f64>,
}

impl FeatureCache {
    /// Computes the per-channel features of every instance of `data`.
    pub fn build(cfg: &ChainConfig, data: &StudyData) -> Result<Self, PipelineError> {
        let spec = crate::chain::feature_spec(&cfg.features);
        let c = data.channels;
        let all: Vec<usize> = (0..data.instances.len()).collect();
        let ones: BTreeMap<String, Vec<f64>> = data
            .subjects()
            .into_iter()
            .map(|s| (s, vec![1.0; c]))
            .collect();
        let chans: Vec<usize> = (0..c).collect();
        let m = features(cfg, data, &all, &chans, &ones)?;
        let pcl = spec.per_channel_len();
        let mut exps = Vec::with_capacity(pcl);
        for f in &spec.per_channel {
            match f {
                ChannelFeature::Var => exps.push(2),
                ChannelFeature::Ar => exps.extend(std::iter::repeat_n(0, spec.ar_order)),
                _ => exps.push(1),
            }
        }
        debug_assert_eq!(exps.len(), pcl);
        let mut d = Vec::new();
        try_reserve(&mut d, m.rows.saturating_mul(c * pcl), || {
            format!(
                "the feature cache ({} instances x {} features)",
                m.rows,
                c * pcl
            )
        })?;
        for r in m.iter_rows() {
            d.extend_from_slice(&r[..c * pcl]);
        }
        Ok(Self {
            per_channel: pcl,
            channels: c,
            exps,
            spatial: spec.spatial,
            data: d,
        })
    }

    /// The feature rows of the given instances on `channels` with each subject's scales.
    pub fn rows(
        &self,
        data: &StudyData,
        idx: &[usize],
        channels: &[usize],
        scales: &BTreeMap<String, Vec<f64>>,
    ) -> Result<Matrix, PipelineError> {
        let k = channels.len();
        let pcl = self.per_channel;
        let spatial_spec = FeatureSpec {
            window: 1,
            per_channel: vec![],
            spatial: self.spatial,
            ..FeatureSpec::paper()
        };
        let cols = k * pcl + if self.spatial { spatial_spec.len(k) } else { 0 };
        let mut out = try_filled(idx.len().saturating_mul(cols), 0.0, || {
            format!(
                "a fold's feature matrix ({} instances x {cols} features)",
                idx.len()
            )
        })?;
        let mut last = vec![0.0; k];
        for (row, &i) in out.chunks_exact_mut(cols).zip(idx) {
            let inst = &data.instances[i];
            let p = &data.preps[inst.prep];
            let s = &scales[&*p.subject];
            let base = i * self.channels * pcl;
            for (j, &c) in channels.iter().enumerate() {
                let src = &self.data[base + c * pcl..base + (c + 1) * pcl];
                let inv = 1.0 / s[c];
                for ((o, &v), &e) in row[j * pcl..(j + 1) * pcl]
                    .iter_mut()
                    .zip(src)
                    .zip(&self.exps)
                {
                    *o = match e {
                        0 => v,
                        1 => v * inv,
                        _ => v * inv * inv,
                    };
                }
            }
            if self.spatial {
                let env = p.envelope.row(inst.pos);
                for (l, &c) in last.iter_mut().zip(channels) {
                    *l = env[c] / s[c];
                }
                let windows: Vec<&[f64]> = last.chunks(1).collect();
                window_features(&spatial_spec, &windows, &mut row[k * pcl..]);
            }
        }
        Matrix::new(idx.len(), cols, out).map_err(|e| PipelineError::learn("features", e))
    }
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
        ModelHead::Fe { tree } => out.value = tree.predict(&p),
    }
    Ok(out)
}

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
        let fs = data.preps[prep].rate_hz / data.stride as f64;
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

fn metric_of(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    class_preds: &[(usize, u8)],
    value_preds: &mut [(usize, f64)],
) -> Result<(Metric, Option<(f64, Confusion)>), PipelineError> {
    match task {
        Task::Gr => {
            let t: Vec<u8> = class_preds
                .iter()
                .map(|&(i, _)| data.instances[i].class)
                .collect();
            let p: Vec<u8> = class_preds.iter().map(|&(_, c)| c).collect();
            let acc = accuracy(&t, &p).map_err(|e| PipelineError::learn("accuracy", e))?;
            let bal = balanced_accuracy(&t, &p).map_err(|e| PipelineError::learn("accuracy", e))?;
            let cm =
                ConfusionMatrix::new(&t, &p).map_err(|e| PipelineError::learn("confusion", e))?;
            Ok((Metric::Accuracy(acc), Some((bal, Confusion::from(&cm)))))
        }
        Task::Fe => {
            filter_force(cfg, data, value_preds)?;
            let t: Vec<f64> = value_preds
                .iter()
                .map(|&(i, _)| data.instances[i].force)
                .collect();
            let p: Vec<f64> = value_preds.iter().map(|&(_, v)| v).collect();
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

/// Class and value predictions (instance, prediction) of one channel subset.
type SetPreds = (Vec<(usize, u8)>, Vec<(usize, f64)>);

struct UnitResult {
    subject_results: Vec<SubjectResult>,
}

/// Evaluates one unit (a subject's instances for per-subject schemes, everything for
/// `loso`) and returns one result per subject tested.
fn run_unit(
    cfg: &ChainConfig,
    opts: &StudyOptions,
    data: &StudyData,
    cache: &FeatureCache,
    unit: &[usize],
) -> Result<UnitResult, PipelineError> {
    let info: Vec<_> = unit.iter().map(|&i| data.info[i].clone()).collect();
    let local_folds = opts
        .scheme
        .scheme
        .folds(&info)
        .map_err(|e| PipelineError::learn(format!("cv {}", opts.scheme.name), e))?;
    let folds: Vec<Fold> = local_folds
        .into_iter()
        .map(|f| Fold {
            train: f.train.iter().map(|&i| unit[i]).collect(),
            test: f.test.iter().map(|&i| unit[i]).collect(),
        })
        .collect();
    let subjects: Vec<String> = {
        let mut s: Vec<String> = unit
            .iter()
            .map(|&i| data.preps[data.instances[i].prep].subject.to_string())
            .collect();
        s.sort();
        s.dedup();
        s
    };
    let sets = sets_for(opts, data.channels);
    // Per set: (instance, prediction) pairs across folds; pca components per fold.
    let mut class_preds: BTreeMap<ChannelSet, Vec<(usize, u8)>> = BTreeMap::new();
    let mut value_preds: BTreeMap<ChannelSet, Vec<(usize, f64)>> = BTreeMap::new();
    let mut comps: BTreeMap<ChannelSet, Vec<usize>> = BTreeMap::new();
    let mut subset_scores: BTreeMap<Vec<usize>, SetPreds> = BTreeMap::new();
    for fold in &folds {
        let mut scales = BTreeMap::new();
        for s in &subjects {
            scales.insert(s.clone(), data.scales(cfg, s, &fold.train)?.0);
        }
        let ranking = rank(cfg, opts.task, data, &fold.train, &scales)?;
        for set in &sets {
            let channels: Vec<usize> = match set {
                ChannelSet::TopK(k) => ranking.order[..*k].to_vec(),
                ChannelSet::Fixed(c) => c.clone(),
            };
            let fp = fit_predict(cfg, opts.task, data, cache, fold, &channels, &scales)?;
            comps.entry(set.clone()).or_default().push(fp.components);
            match opts.task {
                Task::Gr => class_preds
                    .entry(set.clone())
                    .or_default()
                    .extend(fp.test.iter().copied().zip(fp.class)),
                Task::Fe => value_preds
                    .entry(set.clone())
                    .or_default()
                    .extend(fp.test.iter().copied().zip(fp.value)),
            }
        }
        if opts.exhaustive {
            let c = data.channels.min(16);
            for mask in 1u32..(1 << c) {
                let channels: Vec<usize> = (0..c).filter(|b| mask >> b & 1 == 1).collect();
                let fp = fit_predict(cfg, opts.task, data, cache, fold, &channels, &scales)?;
                let e = subset_scores.entry(channels).or_default();
                match opts.task {
                    Task::Gr => e.0.extend(fp.test.iter().copied().zip(fp.class)),
                    Task::Fe => e.1.extend(fp.test.iter().copied().zip(fp.value)),
                }
            }
        }
    }
    // Split the pooled predictions by subject and score each.
    let subject_of = |i: usize| &*data.preps[data.instances[i].prep].subject;
    let mut out = Vec::new();
    for s in &subjects {
        let mine: Vec<usize> = unit
            .iter()
            .copied()
            .filter(|&i| subject_of(i) == s)
            .collect();
        let mut scales = BTreeMap::new();
        scales.insert(s.clone(), data.scales(cfg, s, &mine)?.0);
        let ranking = RankingOut::from(&rank(cfg, opts.task, data, &mine, &scales)?);
        let mut by_set = BTreeMap::new();
        let mut balanced = BTreeMap::new();
        let mut confusion = BTreeMap::new();
        let mut pca = BTreeMap::new();
        let mut tested = 0;
        for set in &sets {
            let cp: Vec<(usize, u8)> = class_preds
                .get(set)
                .map(|v| {
                    v.iter()
                        .copied()
                        .filter(|&(i, _)| subject_of(i) == s)
                        .collect()
                })
                .unwrap_or_default();
            let mut vp: Vec<(usize, f64)> = value_preds
                .get(set)
                .map(|v| {
                    v.iter()
                        .copied()
                        .filter(|&(i, _)| subject_of(i) == s)
                        .collect()
                })
                .unwrap_or_default();
            if cp.is_empty() && vp.is_empty() {
                continue;
            }
            tested = cp.len().max(vp.len());
            let (m, bal) = metric_of(cfg, opts.task, data, &cp, &mut vp)?;
            by_set.insert(set.label(), m);
            if let Some((b, c)) = bal {
                balanced.insert(set.label(), b);
                confusion.insert(set.label(), c);
            }
            let c = &comps[set];
            pca.insert(set.label(), c.iter().sum::<usize>() as f64 / c.len() as f64);
        }
        let mut best_subsets: Vec<BestSubset> = Vec::new();
        for (channels, (cp, vp)) in &subset_scores {
            let cp: Vec<(usize, u8)> = cp
                .iter()
                .copied()
                .filter(|&(i, _)| subject_of(i) == s)
                .collect();
            let mut vp: Vec<(usize, f64)> = vp
                .iter()
                .copied()
                .filter(|&(i, _)| subject_of(i) == s)
                .collect();
            if cp.is_empty() && vp.is_empty() {
                continue;
            }
            let (m, _) = metric_of(cfg, opts.task, data, &cp, &mut vp)?;
            let better = |a: &Metric, b: &Metric| match (a, b) {
                (Metric::Accuracy(x), Metric::Accuracy(y)) => x > y,
                (Metric::Force { rmse: x, .. }, Metric::Force { rmse: y, .. }) => x < y,
                _ => false,
            };
            let k = channels.len();
            match best_subsets.iter_mut().find(|b| b.k == k) {
                Some(b) if better(&m, &b.metric) => {
                    b.channels = channels.iter().map(|c| c + 1).collect();
                    b.metric = m;
                }
                Some(_) => {}
                None => best_subsets.push(BestSubset {
                    k,
                    channels: channels.iter().map(|c| c + 1).collect(),
                    metric: m,
                }),
            }
        }
        best_subsets.sort_by_key(|b| b.k);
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
        });
    }
    Ok(UnitResult {
        subject_results: out,
    })
}

/// Runs the study under one scheme.
pub fn run_study(
    cfg: &ChainConfig,
    data: &StudyData,
    opts: &StudyOptions,
) -> Result<StudyResult, PipelineError> {
    cfg.validate()?;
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
    let cache = FeatureCache::build(cfg, data)?;
    let results: Vec<UnitResult> = units
        .par_iter()
        .map(|u| run_unit(cfg, opts, data, &cache, u))
        .collect::<Result<_, _>>()?;
    let per_subject: Vec<SubjectResult> = results
        .into_iter()
        .flat_map(|u| u.subject_results)
        .collect();
    if per_subject.is_empty() {
        return Err(PipelineError::Data(
            "no subject could be evaluated under this scheme".into(),
        ));
    }
    let sets = sets_for(opts, data.channels);
    let mut mean_by_k = BTreeMap::new();
    let mut fixed = BTreeMap::new();
    let mut pca = BTreeMap::new();
    for set in &sets {
        let l = set.label();
        let ms: Vec<Metric> = per_subject
            .iter()
            .filter_map(|s| s.by_set.get(&l).copied())
            .collect();
        let Some(m) = Metric::mean(&ms) else { continue };
        match set {
            ChannelSet::TopK(_) => mean_by_k.insert(l.clone(), m),
            ChannelSet::Fixed(_) => fixed.insert(l.clone(), m),
        };
        let cs: Vec<f64> = per_subject
            .iter()
            .filter_map(|s| s.pca_components.get(&l).copied())
            .collect();
        pca.insert(l, cs.iter().sum::<f64>() / cs.len().max(1) as f64);
    }
    // Pooled ranking, each subject normalised by its own constants.
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let mut scales = BTreeMap::new();
    let mut norm = "";
    for s in data.subjects() {
        let (sc, src) = data.scales(cfg, &s, &all)?;
        norm = src;
        scales.insert(s, sc);
    }
    let ranking = RankingOut::from(&rank(cfg, opts.task, data, &all, &scales)?);
    Ok(StudyResult {
        task: opts.task.name().into(),
        cv: opts.scheme.name.clone(),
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
    use crate::data::Selection;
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
    fn toy_gr_data(cfg: &ChainConfig) -> StudyData {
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
        let Metric::Accuracy(a) = r.mean_by_k["3"] else {
            panic!("GR gives accuracy")
        };
        assert!(a > 0.95, "accuracy {a}");
        assert_eq!(r.per_subject.len(), 2);
        assert_eq!(r.ranking.order.len(), 3);
    }
}
