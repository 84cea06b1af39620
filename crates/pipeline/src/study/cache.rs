//! The study's feature cache: window features computed once per instance, rescaled for each
//! fold's normalisation constants.

use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::{PipelineError, try_filled};
use crate::steps::{SubjectNorm, features, has_rest, lookup, normalisers};
use std::collections::BTreeMap;
use wristemg_features::{ChannelFeature, SPATIAL_NAMES, spatial_features};
use wristemg_learn::Matrix;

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
        })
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
        // A rest level makes the features affine, not a power, in the constants.
        if has_rest(&self.cfg) {
            return features(&self.cfg, data, idx, channels, scales);
        }
        if !self.homogeneous {
            let unit = scales
                .values()
                .all(|v| channels.iter().all(|&c| v.get(c) == Some(&1.0)));
            if !unit {
                return features(&self.cfg, data, idx, channels, scales);
            }
        }
        let k = channels.len();
        let pcl = self.per_channel;
        // Each subject's constants for the selected channels, in their order.
        let selected: BTreeMap<&str, SubjectNorm> = normalisers(scales, Some(channels), false)?;
        let cols = k * pcl + if self.spatial { SPATIAL_NAMES.len() } else { 0 };
        let mut out = try_filled(idx.len().saturating_mul(cols), 0.0, || {
            format!(
                "a fold's feature matrix ({} instances x {cols} features)",
                idx.len()
            )
        })?;
        let mut raw = vec![0.0; k];
        let mut last = vec![0.0; k];
        // The instances of one recording come in runs: its subject's constants are looked up
        // once per run, not per row.
        let mut held: Option<(usize, &SubjectNorm)> = None;
        for (row, &i) in out.chunks_exact_mut(cols).zip(idx) {
            let inst = &data.instances[i];
            let p = &data.preps[inst.prep];
            let norm = match held {
                Some((prep, n)) if prep == inst.prep => n,
                _ => {
                    let n = lookup(&selected, &p.subject)?;
                    held = Some((inst.prep, n));
                    n
                }
            };
            let base = i * self.channels * pcl;
            for (j, (&c, &s)) in channels.iter().zip(norm.norm.scales()).enumerate() {
                let src = &self.data[base + c * pcl..base + (c + 1) * pcl];
                let inv = 1.0 / s;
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
                for (r, &c) in raw.iter_mut().zip(channels) {
                    *r = env[c];
                }
                norm.process_frame(&raw, &mut last);
                // The spatial features of the normalised frame, as a window of one sample
                // per channel would give them (no allocation per row).
                spatial_features(&last, &mut row[k * pcl..]);
            }
        }
        Matrix::new(idx.len(), cols, out).map_err(|e| PipelineError::learn("features", e))
    }
}
