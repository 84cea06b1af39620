//! Settings of the whole chain, with the reference preset, and the down-sampling factor they
//! imply for an input rate.

use serde::{Deserialize, Serialize};
use wristemg_learn::{MdapeThreshold, MrmrCriterion};

/// How the envelope's low-pass runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FilterMode {
    /// Causal, from a zero state: what the real-time controller can reach (default).
    #[default]
    Causal,
    /// Forward-backward (zero phase): offline only, looks into the future.
    ZeroPhase,
}

impl FilterMode {
    /// Name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FilterMode::Causal => "causal",
            FilterMode::ZeroPhase => "zero_phase",
        }
    }
}

/// Where the per-channel normalisation constants (95th percentile) come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NormSource {
    /// The subject's MVC recordings (tasks starting with `mvc`) when it has any, else the
    /// training part (default).
    #[default]
    Auto,
    /// The subject's MVC recordings; an error when a subject has none.
    Mvc,
    /// The training part of each fold only.
    Train,
    /// Each recording by itself (as the reference does for the grip-force set).
    Recording,
    /// No normalisation (scale 1).
    None,
}

/// Pre-processing (paper section 3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreprocessConfig {
    /// The rate the chain runs at, Hz (the paper's system runs at 100 Hz). Inputs at an
    /// integer multiple of it are down-sampled by keeping every n-th sample from index 0.
    pub target_rate_hz: f64,
    /// Envelope low-pass cut-off, Hz (paper: 5 Hz).
    pub envelope_cutoff_hz: f64,
    /// Envelope low-pass order (Butterworth).
    pub envelope_order: usize,
    /// Causal or zero-phase envelope.
    pub filter: FilterMode,
    /// Percentile of the calibration envelopes each channel is divided by (paper: 95).
    pub norm_percentile: f64,
    /// Where the normalisation constants come from.
    pub norm_source: NormSource,
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self {
            target_rate_hz: 100.0,
            envelope_cutoff_hz: 5.0,
            envelope_order: 4,
            filter: FilterMode::Causal,
            norm_percentile: 95.0,
            norm_source: NormSource::Auto,
        }
    }
}

/// Feature expansion (paper section 3.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureConfig {
    /// Causal window length in samples at the chain's rate (default 20 = 0.2 s at 100 Hz).
    pub window: usize,
    /// Auto-regressive order (default 4).
    pub ar_order: usize,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            window: 20,
            ar_order: 4,
        }
    }
}

/// Model settings (paper section 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Explained variance kept by the PCA (paper: 0.95).
    pub pca_variance: f64,
    /// KNN neighbours (paper: 10).
    pub knn_k: usize,
    /// Regression tree minimum leaf size (paper: 10).
    pub tree_min_leaf: usize,
    /// Low-pass on the force estimate, Hz (paper: 1 Hz).
    pub force_cutoff_hz: f64,
    /// Order of the force estimate's low-pass.
    pub force_order: usize,
    /// Offline the force estimate's low-pass runs forward-backward (zero phase) by default;
    /// the real-time engine always runs it causally.
    pub force_filter: FilterMode,
    /// mRMR bins (equal frequency).
    pub mrmr_bins: usize,
    /// mRMR criterion.
    pub mrmr_criterion: MrmrCriterion,
    /// Which samples enter the MdAPE.
    pub mdape_threshold: MdapeThreshold,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            pca_variance: 0.95,
            knn_k: 10,
            tree_min_leaf: 10,
            force_cutoff_hz: 1.0,
            force_order: 2,
            force_filter: FilterMode::ZeroPhase,
            mrmr_bins: 32,
            mrmr_criterion: MrmrCriterion::Miq,
            mdape_threshold: MdapeThreshold::RangeFraction(0.05),
        }
    }
}

/// Every setting of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ChainConfig {
    /// Pre-processing.
    pub preprocess: PreprocessConfig,
    /// Features.
    pub features: FeatureConfig,
    /// Models.
    pub model: ModelConfig,
}

/// Largest feature window, samples at the chain's rate (100 s at 100 Hz).
pub const MAX_WINDOW: usize = 10_000;
/// Largest AR order of the features.
pub const MAX_AR_ORDER: usize = 64;
/// Largest mRMR bin count (the joint histograms are `bins x bins`).
pub const MAX_MRMR_BINS: usize = 1024;
/// Largest order of the envelope and force low-pass filters.
pub const MAX_FILTER_ORDER: usize = 16;
/// Largest KNN k and regression-tree minimum leaf.
pub const MAX_K: usize = 100_000;
/// Largest rate, Hz, of the chain and of a model's input.
pub const MAX_RATE_HZ: f64 = 1e6;

impl ChainConfig {
    /// Checks every setting against its documented range: `target_rate_hz` in (0, 1e6],
    /// `envelope_cutoff_hz` positive and finite, `envelope_order` and `force_order` 1 to
    /// [`MAX_FILTER_ORDER`], `norm_percentile` in (0, 100], `window` 2 to [`MAX_WINDOW`],
    /// `ar_order` 1 to [`MAX_AR_ORDER`] and below the window, `pca_variance` in (0, 1],
    /// `knn_k` and `tree_min_leaf` 1 to [`MAX_K`], `force_cutoff_hz` finite and not negative,
    /// `mrmr_bins` 2 to [`MAX_MRMR_BINS`]. The error names the setting (as a field path:
    /// `features.window`).
    pub fn validate(&self) -> Result<(), crate::ChainError> {
        fn bad(name: &'static str, value: impl ToString, expected: &str) -> crate::ChainError {
            crate::ChainError::Setting {
                name,
                value: value.to_string(),
                expected: expected.into(),
            }
        }
        let p = &self.preprocess;
        if !(p.target_rate_hz > 0.0 && p.target_rate_hz <= MAX_RATE_HZ) {
            return Err(bad(
                "preprocess.target_rate_hz",
                p.target_rate_hz,
                "a rate in (0, 1e6] Hz",
            ));
        }
        if !(p.envelope_cutoff_hz > 0.0 && p.envelope_cutoff_hz.is_finite()) {
            return Err(bad(
                "preprocess.envelope_cutoff_hz",
                p.envelope_cutoff_hz,
                "a positive frequency, Hz",
            ));
        }
        if !(1..=MAX_FILTER_ORDER).contains(&p.envelope_order) {
            return Err(bad(
                "preprocess.envelope_order",
                p.envelope_order,
                &format!("1 to {MAX_FILTER_ORDER}"),
            ));
        }
        if !(p.norm_percentile > 0.0 && p.norm_percentile <= 100.0) {
            return Err(bad(
                "preprocess.norm_percentile",
                p.norm_percentile,
                "a percentile in (0, 100]",
            ));
        }
        let f = &self.features;
        if !(2..=MAX_WINDOW).contains(&f.window) {
            return Err(bad(
                "features.window",
                f.window,
                &format!("2 to {MAX_WINDOW} samples"),
            ));
        }
        if !(1..=MAX_AR_ORDER).contains(&f.ar_order) || f.ar_order >= f.window {
            return Err(bad(
                "features.ar_order",
                f.ar_order,
                &format!("1 to {MAX_AR_ORDER} and below the window"),
            ));
        }
        let m = &self.model;
        if !(m.pca_variance > 0.0 && m.pca_variance <= 1.0) {
            return Err(bad(
                "model.pca_variance",
                m.pca_variance,
                "a fraction in (0, 1]",
            ));
        }
        if !(1..=MAX_K).contains(&m.knn_k) {
            return Err(bad("model.knn_k", m.knn_k, &format!("1 to {MAX_K}")));
        }
        if !(1..=MAX_K).contains(&m.tree_min_leaf) {
            return Err(bad(
                "model.tree_min_leaf",
                m.tree_min_leaf,
                &format!("1 to {MAX_K}"),
            ));
        }
        if !(m.force_cutoff_hz >= 0.0 && m.force_cutoff_hz.is_finite()) {
            return Err(bad(
                "model.force_cutoff_hz",
                m.force_cutoff_hz,
                "0 (off) or a positive frequency, Hz",
            ));
        }
        if !(1..=MAX_FILTER_ORDER).contains(&m.force_order) {
            return Err(bad(
                "model.force_order",
                m.force_order,
                &format!("1 to {MAX_FILTER_ORDER}"),
            ));
        }
        if !(2..=MAX_MRMR_BINS).contains(&m.mrmr_bins) {
            return Err(bad(
                "model.mrmr_bins",
                m.mrmr_bins,
                &format!("2 to {MAX_MRMR_BINS}"),
            ));
        }
        Ok(())
    }

    /// The settings of the independent reference implementation (`../shared/golden/README.md`
    /// and the pipeline issue): causal 4th-order 5 Hz envelope from a zero state, 95th
    /// percentile normalisation (MVC files for the pilot data, the subject's session for the
    /// Myo data set, each recording for the grip-force set), 32-bin MIQ mRMR, N = 20, PCA 95 %,
    /// KNN k = 10, tree min leaf 10, 1 Hz order-2 zero-phase output filter, MdAPE above 5 % of
    /// the range. These are also the defaults.
    pub fn reference() -> Self {
        Self::default()
    }
}

/// The down-sampling factor that takes `rate_hz` to `target_hz`: the nearest integer ratio
/// when the input is at least 1.5 times faster, else 1 (the pilot logs, about 90-100 Hz,
/// stay as logged). The offline preparation and [`OnlineChain`](crate::OnlineChain) both
/// keep every n-th sample from index 0 with this n.
pub fn decimation_factor(rate_hz: f64, target_hz: f64) -> usize {
    if rate_hz >= 1.5 * target_hz {
        (rate_hz / target_hz).round().max(1.0) as usize
    } else {
        1
    }
}
