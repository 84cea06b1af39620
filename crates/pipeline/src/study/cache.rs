//! The study's feature cache: window features computed once per instance, rescaled for each
//! fold's normalisation constants.

use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::{PipelineError, try_filled};
use crate::steps::{SubjectNorm, features, has_rest, lookup, normalisers};
use std::collections::BTreeMap;
use wristemg_features::{ChannelFeature, SPATIAL_NAMES, spatial_features};
use wristemg_learn::{Matrix, RowBlocks};

/// Per-channel window features of every instance, computed once on the unnormalised
/// envelope, then rescaled for each fold's normalisation constants.
///
/// Why: the study refits the normalisation in every fold, and recomputing the window features
/// of every channel set in every fold was a third of the study's time (measured with `perf`
/// on the simulated cohort). The per-channel features are homogeneous in the scale (MAV, RMS,
/// STD, MAX, MIN and WL scale with it, VAR with its square, the AR coefficients not at all),
/// so multiplying the cached values by the inverse scale (or its square) gives the features
/// of the normalised envelope up to rounding (checked against [`features`] in the tests).
/// The spatial features mix channels and are recomputed from the envelope at the instance,
/// normalised by [`wristemg_dsp::Normaliser`], with the features crate's own code. Training a model
/// ([`crate::train()`]) always uses [`features`], the shared streaming path.
#[derive(Debug, Clone)]
pub struct FeatureCache {
    /// The settings, for features that cannot be rescaled (see [`FeatureCache::rows`]).
    cfg: ChainConfig,
    /// Whether every per-channel feature is a power of the scale.
    homogeneous: bool,
    per_channel: usize,
    channels: usize,
    /// Scale exponent of each per-channel column.
    exps: Vec<i32>,
    spatial: bool,
    data: Vec<f64>,
    /// A fold's training rows are read from the cache a block at a time when their matrix
    /// would take more than this many bytes ([`FeatureCache::streaming_folds_above`]).
    stream_above: usize,
}

impl FeatureCache {
    /// Computes the per-channel features of every instance of `data`.
    pub fn build(cfg: &ChainConfig, data: &StudyData) -> Result<Self, PipelineError> {
        let spec = crate::chain::feature_spec(&cfg.features);
        let c = data.channels;
        let all: Vec<usize> = (0..data.instances.len()).collect();
        // Unit scales (and zero rest levels where the settings have them).
        let mut unit = vec![1.0; c];
        if has_rest(cfg) {
            unit.extend(std::iter::repeat_n(0.0, c));
        }
        let ones: BTreeMap<String, Vec<f64>> = data
            .subjects()
            .into_iter()
            .map(|s| (s, unit.clone()))
            .collect();
        let chans: Vec<usize> = (0..c).collect();
        let m = features(cfg, data, &all, &chans, &ones)?;
        let pcl = spec.per_channel_len();
        let mut exps = Vec::with_capacity(pcl);
        let mut homogeneous = true;
        for f in &spec.per_channel {
            let e = f.scale_exponent();
            homogeneous &= e.is_some();
            let reps = if *f == ChannelFeature::Ar {
                spec.ar_order
            } else {
                1
            };
            exps.extend(std::iter::repeat_n(e.unwrap_or(1), reps));
        }
        debug_assert_eq!(exps.len(), pcl);
        // The per-channel columns of each row moved to the front of the matrix's own buffer
        // (row r's go to r * c * pcl, never past where they were), which is then cut: a copy
        // into a new buffer would hold the whole matrix and the cache at once, the study's
        // largest peak (docs/PERFORMANCE.md, "Peak memory of a study").
        let (rows, cols) = (m.rows, m.cols);
        let keep = c * pcl;
        if keep > cols {
            return Err(PipelineError::Data(format!(
                "the feature cache: {keep} per-channel features per instance, the feature \
                 matrix has {cols} columns"
            )));
        }
        let mut d = m.data;
        for r in 1..rows {
            d.copy_within(r * cols..r * cols + keep, r * keep);
        }
        d.truncate(rows * keep);
        d.shrink_to_fit();
        Ok(Self {
            cfg: cfg.clone(),
            homogeneous,
            per_channel: pcl,
            channels: c,
            exps,
            spatial: spec.spatial,
            data: d,
            stream_above: usize::MAX,
        })
    }

    /// This cache with the study's folds reading their training rows from it a block at a
    /// time whenever their matrix would take more than `bytes` (`study --low-memory`:
    /// [`STREAM_ABOVE`]); by default they copy them into a matrix. The results are the same
    /// either way. Streaming keeps a study's peak memory down (the pilot study's under its
    /// bound on one thread) and costs time: each of a fit's five passes reads the fold's
    /// rows from the cache again (docs/PERFORMANCE.md, thirteenth round).
    pub fn streaming_folds_above(mut self, bytes: usize) -> Self {
        self.stream_above = bytes;
        self
    }

    /// The threshold set by [`FeatureCache::streaming_folds_above`].
    pub(crate) fn stream_above(&self) -> usize {
        self.stream_above
    }

    /// Whether this cache was built by [`FeatureCache::build`] for `cfg` and `data`: the same
    /// settings, the same channel count and one row per instance of `data`.
    pub fn fits(&self, cfg: &ChainConfig, data: &StudyData) -> bool {
        self.cfg == *cfg
            && self.channels == data.channels
            && self.data.len() == data.instances.len() * data.channels * self.per_channel
    }

    /// Number of cached values (instances x channels x per-channel features).
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when no value is cached (a data set without instances).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The feature rows of the given instances on `channels` with each subject's scales.
    /// Features that are not a power of the scale (the thresholded counts, MFL, MSR) are
    /// computed afresh by [`features`] unless every scale used is 1.
    pub fn rows(
        &self,
        data: &StudyData,
        idx: &[usize],
        channels: &[usize],
        scales: &BTreeMap<String, Vec<f64>>,
    ) -> Result<Matrix, PipelineError> {
        self.fold_rows(data, idx, channels, scales)?.into_matrix()
    }

    /// The rows [`FeatureCache::rows`] gives, as a [`RowBlocks`] source: read from the
    /// cache a block at a time when the features rescale (no matrix of the fold's rows is
    /// held: a study's peak memory, docs/PERFORMANCE.md), or that matrix when they do not.
    pub(crate) fn fold_rows<'a>(
        &'a self,
        data: &StudyData,
        idx: &'a [usize],
        channels: &'a [usize],
        scales: &BTreeMap<String, Vec<f64>>,
    ) -> Result<FoldRows<'a>, PipelineError> {
        // A rest level makes the features affine, not a power, in the constants.
        if has_rest(&self.cfg) {
            return features(&self.cfg, data, idx, channels, scales).map(FoldRows::Matrix);
        }
        if !self.homogeneous {
            let unit = scales
                .values()
                .all(|v| channels.iter().all(|&c| v.get(c) == Some(&1.0)));
            if !unit {
                return features(&self.cfg, data, idx, channels, scales).map(FoldRows::Matrix);
            }
        }
        let k = channels.len();
        let pcl = self.per_channel;
        let kp = k * pcl;
        // Each subject's constants for the selected channels, in their order.
        let selected: BTreeMap<&str, SubjectNorm> = normalisers(scales, Some(channels), false)?;
        let n_spatial = if self.spatial { SPATIAL_NAMES.len() } else { 0 };
        let cols = kp + n_spatial;
        let what = |part: &str| format!("{part} of a fold's rows ({} instances)", idx.len());
        let mut subject_of = try_filled(idx.len(), 0u32, || what("the subjects"))?;
        let mut spatial = try_filled(idx.len().saturating_mul(n_spatial), 0.0, || {
            what("the spatial features")
        })?;
        // Per subject met, the two factors of each per-channel column (below).
        let mut factors: Vec<f64> = Vec::new();
        let mut seen: BTreeMap<&str, u32> = BTreeMap::new();
        let mut raw = vec![0.0; k];
        let mut last = vec![0.0; k];
        // The instances of one recording come in runs: its subject's constants are looked up
        // once per run, not per row.
        let mut held: Option<(usize, u32, &SubjectNorm)> = None;
        for (r, &i) in idx.iter().enumerate() {
            let inst = &data.instances[i];
            let p = &data.preps[inst.prep];
            let (t, norm) = match held {
                Some((prep, t, n)) if prep == inst.prep => (t, n),
                _ => {
                    let n = lookup(&selected, &p.subject)?;
                    let t = match seen.get(&*p.subject) {
                        Some(&t) => t,
                        None => {
                            let t = seen.len() as u32;
                            seen.insert(&p.subject, t);
                            // A column of scale exponent `e` is `v * f1 * f2`: `v` for 0,
                            // `v * inv` for 1, `v * inv * inv` otherwise, with `inv = 1 / s`
                            // (multiplying by 1.0 changes no value).
                            let mut f1 = Vec::with_capacity(kp);
                            let mut f2 = Vec::with_capacity(kp);
                            for &s in n.norm.scales() {
                                let inv = 1.0 / s;
                                for &e in &self.exps {
                                    f1.push(if e == 0 { 1.0 } else { inv });
                                    f2.push(if e == 0 || e == 1 { 1.0 } else { inv });
                                }
                            }
                            factors.extend(f1);
                            factors.extend(f2);
                            t
                        }
                    };
                    held = Some((inst.prep, t, n));
                    (t, n)
                }
            };
            subject_of[r] = t;
            if self.spatial {
                let env = p.envelope.row(inst.pos);
                for (x, &c) in raw.iter_mut().zip(channels) {
                    *x = env[c];
                }
                norm.process_frame(&raw, &mut last);
                // The spatial features of the normalised frame, as a window of one sample
                // per channel would give them (no allocation per row).
                spatial_features(&last, &mut spatial[r * n_spatial..(r + 1) * n_spatial]);
            }
        }
        Ok(FoldRows::Cached(CachedRows {
            cache: self,
            idx,
            channels,
            cols,
            subject_of,
            factors,
            spatial,
            scratch: Vec::new(),
        }))
    }
}

/// With `study --low-memory`, a fold's training rows are read from the feature cache a
/// block at a time when their matrix would take more than this, and copied into a matrix
/// otherwise ([`FeatureCache::streaming_folds_above`]; measured in docs/PERFORMANCE.md).
pub const STREAM_ABOVE: usize = 1 << 20;

/// Rows per block of [`CachedRows`] (a fold's 8-channel pilot rows: 256 x 92 features is
/// 188 kB of scratch, against 3.6 MB for the whole matrix).
const ROW_BLOCK: usize = 256;

/// A fold's feature rows ([`FeatureCache::fold_rows`]).
pub(crate) enum FoldRows<'a> {
    /// Read from the cache, rescaled as they are read.
    Cached(CachedRows<'a>),
    /// Computed afresh (the features that do not rescale).
    Matrix(Matrix),
}

impl FoldRows<'_> {
    /// The rows as a matrix (written now, for rows read from the cache).
    pub(crate) fn into_matrix(self) -> Result<Matrix, PipelineError> {
        match self {
            FoldRows::Matrix(m) => Ok(m),
            FoldRows::Cached(c) => {
                let (rows, cols) = (c.idx.len(), c.cols);
                let mut out = try_filled(rows.saturating_mul(cols), 0.0, || {
                    format!("a fold's feature matrix ({rows} instances x {cols} features)")
                })?;
                c.write_rows(0, &mut out);
                Matrix::new(rows, cols, out).map_err(|e| PipelineError::learn("features", e))
            }
        }
    }

    /// Rows read from the cache stay a block source when their matrix would take more
    /// than `bytes`, and become that matrix otherwise: a fit reads its rows five times
    /// (two passes for the standardiser, two for the PCA, one for the projection), and a
    /// small matrix read from a core's own cache costs less than five reads of the feature
    /// cache, while a large one is what a study's peak memory is made of
    /// ([`STREAM_ABOVE`]).
    pub(crate) fn materialised_up_to(self, bytes: usize) -> Result<Self, PipelineError> {
        match self {
            FoldRows::Cached(mut c) => {
                let (rows, cols) = (c.idx.len(), c.cols);
                if rows
                    .saturating_mul(cols)
                    .saturating_mul(std::mem::size_of::<f64>())
                    <= bytes
                {
                    return FoldRows::Cached(c).into_matrix().map(FoldRows::Matrix);
                }
                c.scratch = try_filled(ROW_BLOCK.min(rows).saturating_mul(cols), 0.0, || {
                    format!("a block of a fold's rows ({ROW_BLOCK} x {cols} features)")
                })?;
                Ok(FoldRows::Cached(c))
            }
            m => Ok(m),
        }
    }
}

/// A fold's rows read from the cache: the per-channel features times each subject's
/// factors, then the spatial features computed once when the source was made.
pub(crate) struct CachedRows<'a> {
    cache: &'a FeatureCache,
    idx: &'a [usize],
    channels: &'a [usize],
    cols: usize,
    /// Each row's subject, as an index into `factors`.
    subject_of: Vec<u32>,
    /// Per subject, two factors per per-channel column (`2 x channels x per_channel`).
    factors: Vec<f64>,
    /// Each row's spatial features, or empty.
    spatial: Vec<f64>,
    scratch: Vec<f64>,
}

impl CachedRows<'_> {
    /// Writes the rows from `start` on into `out` (whole rows, as many as fit).
    fn write_rows(&self, start: usize, out: &mut [f64]) {
        let c = self.cache;
        let pcl = c.per_channel;
        let kp = self.channels.len() * pcl;
        let ns = self.cols - kp;
        for (r, row) in (start..self.idx.len()).zip(out.chunks_exact_mut(self.cols)) {
            let t = self.subject_of[r] as usize;
            let f1 = &self.factors[2 * t * kp..(2 * t + 1) * kp];
            let f2 = &self.factors[(2 * t + 1) * kp..(2 * t + 2) * kp];
            let base = self.idx[r] * c.channels * pcl;
            for (j, &ch) in self.channels.iter().enumerate() {
                let src = &c.data[base + ch * pcl..base + (ch + 1) * pcl];
                let cols = j * pcl..(j + 1) * pcl;
                for (((o, &v), &a), &b) in row[cols.clone()]
                    .iter_mut()
                    .zip(src)
                    .zip(&f1[cols.clone()])
                    .zip(&f2[cols])
                {
                    *o = v * a * b;
                }
            }
            row[kp..].copy_from_slice(&self.spatial[r * ns..(r + 1) * ns]);
        }
    }
}

impl RowBlocks for FoldRows<'_> {
    fn rows(&self) -> usize {
        match self {
            FoldRows::Cached(c) => c.idx.len(),
            FoldRows::Matrix(m) => m.rows,
        }
    }

    fn cols(&self) -> usize {
        match self {
            FoldRows::Cached(c) => c.cols,
            FoldRows::Matrix(m) => m.cols,
        }
    }

    fn block(&mut self, start: usize) -> &[f64] {
        match self {
            FoldRows::Cached(c) => {
                let n = (c.scratch.len() / c.cols.max(1)).min(c.idx.len().saturating_sub(start));
                let mut scratch = std::mem::take(&mut c.scratch);
                c.write_rows(start, &mut scratch[..n * c.cols]);
                c.scratch = scratch;
                &c.scratch[..n * c.cols]
            }
            FoldRows::Matrix(m) => &m.data[(start * m.cols).min(m.data.len())..],
        }
    }
}
