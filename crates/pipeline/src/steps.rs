//! The fitted steps that the channel study ([`crate::study`]) and model training
//! ([`crate::train()`]) both run on a [`StudyData`]: the mRMR channel ranking and the feature
//! matrix of a set of instances.
//!
//! Both take each subject's normalisation constants (`scales`, one per channel of the
//! recordings, keyed by subject id) and divide the envelopes by them with
//! [`wristemg_dsp::Normaliser`], the one implementation of the normalisation step. With a
//! rest level (`preprocess.rest_percentile` above 0, the force pipelines) each subject's
//! vector holds the scales of every channel followed by the rest levels of every channel
//! (2 x channels values, as [`StudyData::scales`] gives them), and the rest level is
//! subtracted before the division.

use crate::chain::FeatureStage;
use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::{PipelineError, try_reserve};
use crate::model::Task;
use std::collections::BTreeMap;
use wristemg_dsp::Normaliser;
use wristemg_learn::{Matrix, MrmrParams, MrmrRanking, MrmrTarget, mrmr};

/// One subject's normalisation of the selected channels: the rest levels to subtract
/// (empty: none), then the division.
#[derive(Debug, Clone)]
pub(crate) struct SubjectNorm {
    /// The division.
    pub norm: Normaliser,
    /// The rest levels, one per selected channel, or empty.
    pub offsets: Vec<f64>,
}

impl SubjectNorm {
    /// `out[c] = (input[c] - offset[c]) / scale[c]` (no offset when there are none).
    pub fn process_frame(&self, input: &[f64], out: &mut [f64]) {
        self.norm.process_frame(input, out);
        if !self.offsets.is_empty() {
            for ((o, &x), (&off, &s)) in out
                .iter_mut()
                .zip(input)
                .zip(self.offsets.iter().zip(self.norm.scales()))
            {
                *o = (x - off) / s;
            }
        }
    }
}

/// The normalisation of `subject` restricted to `channels` (in their order), or of every
/// channel with `channels = None`; with `rest`, the vector also holds the rest levels
/// (module docs). Only the constants used are checked (positive, finite): a caller may
/// leave the others unset.
pub(crate) fn normaliser_of(
    scales: &BTreeMap<String, Vec<f64>>,
    subject: &str,
    channels: Option<&[usize]>,
    rest: bool,
) -> Result<SubjectNorm, PipelineError> {
    let all = scales.get(subject).ok_or_else(|| {
        PipelineError::Data(format!("no normalisation constants for subject {subject}"))
    })?;
    let c = if rest { all.len() / 2 } else { all.len() };
    if rest && all.len() % 2 != 0 {
        return Err(PipelineError::Data(format!(
            "subject {subject} has {} normalisation values, expected a scale and a rest level              per channel",
            all.len()
        )));
    }
    let every: Vec<usize> = (0..c).collect();
    let chans = channels.unwrap_or(&every);
    if let Some(&ch) = chans.iter().find(|&&ch| ch >= c) {
        return Err(PipelineError::Data(format!(
            "subject {subject} has {c} normalisation constants, channel {} was asked for",
            ch + 1
        )));
    }
    let picked: Vec<f64> = chans.iter().map(|&ch| all[ch]).collect();
    let offsets: Vec<f64> = if rest {
        chans.iter().map(|&ch| all[c + ch]).collect()
    } else {
        Vec::new()
    };
    let norm = Normaliser::from_scales(picked)
        .map_err(|e| PipelineError::dsp(format!("subject {subject}'s normalisation"), e))?;
    Ok(SubjectNorm { norm, offsets })
}

/// [`normaliser_of`] for every subject of `scales`.
pub(crate) fn normalisers<'a>(
    scales: &'a BTreeMap<String, Vec<f64>>,
    channels: Option<&[usize]>,
    rest: bool,
) -> Result<BTreeMap<&'a str, SubjectNorm>, PipelineError> {
    scales
        .keys()
        .map(|s| Ok((s.as_str(), normaliser_of(scales, s, channels, rest)?)))
        .collect()
}

/// Whether the settings subtract a rest level (the layout of the `scales` vectors).
pub(crate) fn has_rest(cfg: &ChainConfig) -> bool {
    cfg.preprocess.rest_percentile > 0.0
}

/// The normaliser of `subject` in a map built by [`normalisers`].
pub(crate) fn lookup<'a>(
    norms: &'a BTreeMap<&str, SubjectNorm>,
    subject: &str,
) -> Result<&'a SubjectNorm, PipelineError> {
    norms.get(subject).ok_or_else(|| {
        PipelineError::Data(format!("no normalisation constants for subject {subject}"))
    })
}

/// The normalised envelopes at the given instances (rows) for mRMR; with `rectify` (the
/// raw-signal pipelines) their absolute values, so that the ranking sees amplitude rather
/// than the sign of one sample.
fn mrmr_rows(
    data: &StudyData,
    idx: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
    rectify: bool,
    rest: bool,
) -> Result<Matrix, PipelineError> {
    let c = data.channels;
    let norms = normalisers(scales, Some(&(0..c).collect::<Vec<_>>()), rest)?;
    let mut m = Vec::new();
    try_reserve(&mut m, idx.len().saturating_mul(c), || {
        format!("the mRMR matrix ({} instances x {c} channels)", idx.len())
    })?;
    let mut row = vec![0.0; c];
    for &i in idx {
        let inst = &data.instances[i];
        let p = &data.preps[inst.prep];
        let n = lookup(&norms, &p.subject)?;
        n.process_frame(p.envelope.row(inst.pos), &mut row);
        if rectify {
            row.iter_mut().for_each(|v| *v = v.abs());
        }
        m.extend_from_slice(&row);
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
    let rectify = cfg.preprocess.signal == crate::config::Signal::Raw;
    let x = mrmr_rows(data, idx, scales, rectify, has_rest(cfg))?;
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
    let norms = normalisers(scales, Some(channels), has_rest(cfg))?;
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
        let sel = lookup(&norms, &p.subject)?;
        let mut stage = FeatureStage::with_offsets(
            &cfg.features,
            sel.norm.scales().to_vec(),
            sel.offsets.clone(),
        )?;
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
