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
use rayon::prelude::*;
use std::collections::BTreeMap;
use wristemg_dsp::Normaliser;
use wristemg_learn::{Matrix, MrmrParams, MrmrRanking, MrmrTarget, mrmr_columns};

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
            "subject {subject} has {} normalisation values, expected a scale and a rest level per channel",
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

/// Ranks the channels by mRMR on the given instances: on the normalised envelopes at the
/// instances, and with `rectify` (the raw-signal pipelines) their absolute values, so that
/// the ranking sees amplitude rather than the sign of one sample.
///
/// The values are handed to the ranking a channel at a time ([`mrmr_columns`]): a matrix
/// of every instance's channels, with the codes beside it, was a study's peak memory when
/// it ranked a whole data set (docs/PERFORMANCE.md). Each column is taken from the frames
/// normalised whole, as the per-sample chain normalises them.
pub fn rank(
    cfg: &ChainConfig,
    task: Task,
    data: &StudyData,
    idx: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<MrmrRanking, PipelineError> {
    let rectify = cfg.preprocess.signal == crate::config::Signal::Raw;
    let c = data.channels;
    let norms = normalisers(scales, Some(&(0..c).collect::<Vec<_>>()), has_rest(cfg))?;
    // Each run of instances of one recording with its subject's normalisation, looked up
    // once (the column closure cannot fail).
    let mut runs: Vec<(usize, &SubjectNorm)> = Vec::new();
    for (r, &i) in idx.iter().enumerate() {
        let prep = data.instances[i].prep;
        if r == 0 || data.instances[idx[r - 1]].prep != prep {
            runs.push((r, lookup(&norms, &data.preps[prep].subject)?));
        }
    }
    let mut frame = vec![0.0; c];
    let mut column = |j: usize, out: &mut [f64]| {
        for (k, &(start, n)) in runs.iter().enumerate() {
            let end = runs.get(k + 1).map_or(idx.len(), |r| r.0);
            for (o, &i) in out[start..end].iter_mut().zip(&idx[start..end]) {
                let inst = &data.instances[i];
                n.process_frame(data.preps[inst.prep].envelope.row(inst.pos), &mut frame);
                *o = if rectify { frame[j].abs() } else { frame[j] };
            }
        }
    };
    let params = MrmrParams {
        bins: cfg.model.mrmr_bins,
        criterion: cfg.model.mrmr_criterion,
    };
    let r = match task {
        Task::Gr => {
            let y: Vec<u8> = idx.iter().map(|&i| data.instances[i].class).collect();
            mrmr_columns(idx.len(), c, &mut column, MrmrTarget::Classes(&y), &params)
        }
        Task::Fe => {
            let y: Vec<f64> = idx.iter().map(|&i| data.instances[i].force).collect();
            mrmr_columns(
                idx.len(),
                c,
                &mut column,
                MrmrTarget::Continuous(&y),
                &params,
            )
        }
    };
    r.map_err(|e| PipelineError::learn("mrmr", e))
}

/// Features of the given instances (sorted by recording, then position) on `channels`,
/// each recording's envelope divided by its subject's scales. Runs the shared
/// [`FeatureStage`] over each involved recording's whole stream.
///
/// The recordings run in parallel (rayon), each into its own rows of the matrix; every row
/// is computed exactly as on one thread, so the matrix does not depend on the thread count.
pub fn features(
    cfg: &ChainConfig,
    data: &StudyData,
    idx: &[usize],
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<Matrix, PipelineError> {
    let norms = normalisers(scales, Some(channels), has_rest(cfg))?;
    let mut rows: Vec<f64> = Vec::new();
    let width = crate::chain::feature_spec(&cfg.features).len(channels.len());
    try_reserve(&mut rows, idx.len().saturating_mul(width), || {
        format!(
            "the feature matrix ({} instances x {width} features)",
            idx.len()
        )
    })?;
    if idx.is_empty() {
        return Matrix::new(0, 0, rows).map_err(|e| PipelineError::learn("features", e));
    }
    rows.resize(idx.len() * width, 0.0);
    // Runs of instances of one recording at non-decreasing positions: one stream each.
    let mut runs: Vec<&[usize]> = Vec::new();
    let mut rest = idx;
    while !rest.is_empty() {
        let first = &data.instances[rest[0]];
        let len = 1 + rest
            .windows(2)
            .take_while(|w| {
                let (a, b) = (&data.instances[w[0]], &data.instances[w[1]]);
                b.prep == first.prep && b.pos >= a.pos
            })
            .count();
        let (run, tail) = rest.split_at(len);
        runs.push(run);
        rest = tail;
    }
    let mut outs: Vec<(&[usize], &mut [f64])> = Vec::with_capacity(runs.len());
    let mut free = &mut rows[..];
    for run in runs {
        let (head, tail) = free.split_at_mut(run.len() * width);
        outs.push((run, head));
        free = tail;
    }
    let done: Vec<Result<(), PipelineError>> = outs
        .into_par_iter()
        .map(|(run, out)| stream_features(cfg, data, run, channels, &norms, width, out))
        .collect();
    done.into_iter().collect::<Result<(), _>>()?;
    Matrix::new(idx.len(), width, rows).map_err(|e| PipelineError::learn("features", e))
}

/// The features of one run of [`features`]: instances of one recording at non-decreasing
/// positions, written row by row into `out` (`run.len() x width`).
fn stream_features(
    cfg: &ChainConfig,
    data: &StudyData,
    run: &[usize],
    channels: &[usize],
    norms: &BTreeMap<&str, SubjectNorm>,
    width: usize,
    out: &mut [f64],
) -> Result<(), PipelineError> {
    let prep_i = data.instances[run[0]].prep;
    let p = &data.preps[prep_i];
    let sel = lookup(norms, &p.subject)?;
    let mut stage = FeatureStage::with_offsets(
        &cfg.features,
        sel.norm.scales().to_vec(),
        sel.offsets.clone(),
    )?;
    if stage.len() != width {
        return Err(PipelineError::Data(format!(
            "{} features per instance, the specification has {width}",
            stage.len()
        )));
    }
    let mut frame = vec![0.0; channels.len()];
    let mut rows = out.chunks_exact_mut(width.max(1));
    let mut next = 0;
    for pos in 0..p.len() {
        if next >= run.len() {
            break;
        }
        let row = p.envelope.row(pos);
        for (f, &c) in frame.iter_mut().zip(channels) {
            *f = row[c];
        }
        let full = stage.push(&frame);
        while next < run.len() && data.instances[run[next]].pos == pos {
            if !full {
                return Err(PipelineError::Data(format!(
                    "instance at sample {pos} precedes a full window"
                )));
            }
            if let Some(r) = rows.next() {
                r.copy_from_slice(stage.features());
            }
            next += 1;
        }
    }
    if next < run.len() {
        return Err(PipelineError::Data("instances out of order".into()));
    }
    Ok(())
}
