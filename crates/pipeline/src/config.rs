//! Settings of the whole chain, with the reference preset.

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

impl ChainConfig {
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
