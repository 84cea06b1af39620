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

/// What the window features are computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    /// The rectified, low-passed envelope (the paper's chain; default).
    #[default]
    Envelope,
    /// The raw EMG as the device sends it (after the down-sampling, if any): for the
    /// time-domain features that need the signal's zero crossings and slopes.
    Raw,
}

impl Signal {
    fn is_default(&self) -> bool {
        *self == Signal::default()
    }
}

/// The per-channel feature set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FeatureSet {
    /// The paper's Table I: MAV, RMS, VAR, STD, MAX, MIN, WL, AR, plus the four spatial
    /// features (default).
    #[default]
    Paper,
    /// Hudgins' set: MAV, ZC, SSC, WL.
    Td,
    /// Hudgins' set plus the AR coefficients.
    TdAr,
    /// LS4 (Phinyomark et al.'s set for 200 Hz armbands): L-scale, MFL, MSR, WAMP.
    Ls4,
    /// LS4 plus Hudgins' set and AR: MAV, ZC, SSC, WL, AR, LS, MFL, MSR, WAMP.
    Ls4TdAr,
    /// The window mean of the calibrated envelope only (the force pipelines: one amplitude
    /// level per channel, its relation to force left to the regressor).
    Level,
}

impl FeatureSet {
    fn is_default(&self) -> bool {
        *self == FeatureSet::default()
    }

    /// The per-channel features, in column order, and whether the spatial features follow.
    pub fn features(self) -> (Vec<wristemg_features::ChannelFeature>, bool) {
        use wristemg_features::ChannelFeature as F;
        match self {
            FeatureSet::Paper => (F::ALL.to_vec(), true),
            FeatureSet::Td => (vec![F::Mav, F::Zc, F::Ssc, F::Wl], false),
            FeatureSet::TdAr => (vec![F::Mav, F::Zc, F::Ssc, F::Wl, F::Ar], false),
            FeatureSet::Ls4 => (vec![F::Lscale, F::Mfl, F::Msr, F::Wamp], false),
            FeatureSet::Ls4TdAr => (
                vec![
                    F::Mav,
                    F::Zc,
                    F::Ssc,
                    F::Wl,
                    F::Ar,
                    F::Lscale,
                    F::Mfl,
                    F::Msr,
                    F::Wamp,
                ],
                false,
            ),
            FeatureSet::Level => (vec![F::Mean], false),
        }
    }
}

/// The gesture classifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Classifier {
    /// K nearest neighbours on the PCA scores (the paper's; default).
    #[default]
    Knn,
    /// Linear discriminant analysis with shrinkage on the PCA scores.
    Lda,
}

impl Classifier {
    fn is_default(&self) -> bool {
        *self == Classifier::default()
    }
}

/// The force regressor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Regressor {
    /// The paper's regression tree on the PCA scores (default).
    #[default]
    Tree,
    /// Ridge regression on the PCA scores, linear or with their quadratic terms
    /// (`model.ridge_degree`).
    Ridge,
}

impl Regressor {
    fn is_default(&self) -> bool {
        *self == Regressor::default()
    }
}

/// A named set of chain settings (`--pipeline NAME`). The name is recorded in the settings;
/// the settings themselves are in the other fields, so a model file is self-describing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Pipeline {
    /// The paper's chain: envelope, window features, standardise, PCA, KNN or tree (default).
    #[default]
    Paper,
    /// Raw signal, Hudgins' features (MAV, ZC, SSC, WL), LDA.
    TdLda,
    /// Raw signal, Hudgins' features and AR coefficients, LDA.
    TdArLda,
    /// Raw signal, LS4 (L-scale, MFL, MSR, WAMP), LDA.
    Ls4Lda,
    /// Raw signal, LS4 with Hudgins' features and AR, LDA.
    Ls4TdArLda,
    /// Force estimation: the paper's envelope calibrated per subject between its rest level
    /// (5th percentile) and its 95th percentile, the window mean per channel, quadratic
    /// ridge regression.
    RestMvcRidge,
    /// As [`Pipeline::RestMvcRidge`] with a linear ridge (no quadratic terms).
    RestMvcLinear,
}

impl Pipeline {
    /// Every pipeline, in the order `--help` lists them.
    pub const ALL: [Pipeline; 7] = [
        Pipeline::Paper,
        Pipeline::TdLda,
        Pipeline::TdArLda,
        Pipeline::Ls4Lda,
        Pipeline::Ls4TdArLda,
        Pipeline::RestMvcRidge,
        Pipeline::RestMvcLinear,
    ];

    /// The project's best pipeline for gesture recognition (docs/PIPELINES.md has the
    /// measurements behind the choice); `--pipeline best` selects it for `--task gr`.
    pub const BEST: Pipeline = Pipeline::Ls4TdArLda;

    /// The project's best pipeline for force estimation (docs/PIPELINES.md, "Force
    /// estimation"); `--pipeline best` selects it for `--task fe`.
    pub const BEST_FE: Pipeline = Pipeline::RestMvcRidge;

    /// The best pipeline for a task ([`Pipeline::BEST`] or [`Pipeline::BEST_FE`]).
    pub fn best_for(task: crate::model::Task) -> Pipeline {
        match task {
            crate::model::Task::Gr => Self::BEST,
            crate::model::Task::Fe => Self::BEST_FE,
        }
    }

    fn is_default(&self) -> bool {
        *self == Pipeline::default()
    }

    /// The name used on the command line and in the settings (`paper`, `td_ar_lda`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Pipeline::Paper => "paper",
            Pipeline::TdLda => "td_lda",
            Pipeline::TdArLda => "td_ar_lda",
            Pipeline::Ls4Lda => "ls4_lda",
            Pipeline::Ls4TdArLda => "ls4_td_ar_lda",
            Pipeline::RestMvcRidge => "rest_mvc_ridge",
            Pipeline::RestMvcLinear => "rest_mvc_linear",
        }
    }

    /// Parses a name (`-` and `_` alike, any case); `best` gives [`Pipeline::BEST`].
    pub fn parse(s: &str) -> Option<Self> {
        let n = s.to_ascii_lowercase().replace('-', "_");
        if n == "best" {
            return Some(Self::BEST);
        }
        Self::ALL.into_iter().find(|p| p.name() == n)
    }

    /// The pipeline's settings: the reference settings with the pipeline's signal, features
    /// and classifier. The raw-signal pipelines run at 200 Hz (the armband's rate) on the
    /// un-normalised signal (counts), with a 400 ms window (80 samples) and a 1-count dead
    /// zone (docs/PIPELINES.md has the measurements behind these).
    pub fn config(self) -> ChainConfig {
        let mut c = ChainConfig::reference();
        c.pipeline = self;
        let set = match self {
            Pipeline::Paper => return c,
            Pipeline::RestMvcRidge | Pipeline::RestMvcLinear => {
                // The paper's envelope and window; each subject's envelope is mapped from its
                // rest level (5th percentile) to its 95th percentile (training data, or a
                // new wearer's calibration), so that 0 is rest and 1 the calibration's high
                // level whatever the skin and the armband's fit.
                c.preprocess.norm_source = NormSource::Train;
                c.preprocess.rest_percentile = 5.0;
                c.features.set = FeatureSet::Level;
                c.model.pca_variance = 1.0;
                c.model.regressor = Regressor::Ridge;
                c.model.ridge_degree = if self == Pipeline::RestMvcRidge { 2 } else { 1 };
                return c;
            }
            Pipeline::TdLda => FeatureSet::Td,
            Pipeline::TdArLda => FeatureSet::TdAr,
            Pipeline::Ls4Lda => FeatureSet::Ls4,
            Pipeline::Ls4TdArLda => FeatureSet::Ls4TdAr,
        };
        c.preprocess.signal = Signal::Raw;
        c.preprocess.target_rate_hz = 200.0;
        c.preprocess.norm_source = NormSource::None;
        c.features.set = set;
        c.features.window = 80;
        c.features.threshold = 1.0;
        c.model.classifier = Classifier::Lda;
        c.model.pca_variance = 1.0;
        c
    }
}

impl std::fmt::Display for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn default_shrinkage() -> f64 {
    wristemg_learn::LdaParams::default().shrinkage
}

fn is_default_shrinkage(v: &f64) -> bool {
    *v == default_shrinkage()
}

fn default_ridge_alpha() -> f64 {
    wristemg_learn::RidgeParams::default().alpha
}

fn is_default_ridge_alpha(v: &f64) -> bool {
    *v == default_ridge_alpha()
}

fn default_ridge_degree() -> usize {
    wristemg_learn::RidgeParams::default().degree
}

fn is_default_ridge_degree(v: &usize) -> bool {
    *v == default_ridge_degree()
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
    /// What the features are computed on (absent in files from before the pipelines:
    /// the envelope).
    #[serde(default, skip_serializing_if = "Signal::is_default")]
    pub signal: Signal,
    /// Percentile of the calibration envelopes taken as each channel's rest level, which
    /// is subtracted before dividing by the distance from it to `norm_percentile` (the
    /// force pipelines); 0 (absent in older files) means no rest level: divide only.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rest_percentile: f64,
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
            signal: Signal::Envelope,
            rest_percentile: 0.0,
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
    /// The per-channel feature set (absent in older files: the paper's).
    #[serde(default, skip_serializing_if = "FeatureSet::is_default")]
    pub set: FeatureSet,
    /// Dead zone of ZC, SSC and WAMP, in the units of the normalised signal (counts for
    /// the raw-signal pipelines, which do not normalise); absent means 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub threshold: f64,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            window: 20,
            ar_order: 4,
            set: FeatureSet::Paper,
            threshold: 0.0,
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
    /// The gesture classifier (absent in older files: KNN).
    #[serde(default, skip_serializing_if = "Classifier::is_default")]
    pub classifier: Classifier,
    /// LDA covariance shrinkage, a fraction in [0, 1].
    #[serde(
        default = "default_shrinkage",
        skip_serializing_if = "is_default_shrinkage"
    )]
    pub lda_shrinkage: f64,
    /// The force regressor (absent in older files: the tree).
    #[serde(default, skip_serializing_if = "Regressor::is_default")]
    pub regressor: Regressor,
    /// Ridge penalty on the weights (standardised PCA scores), 0 or more.
    #[serde(
        default = "default_ridge_alpha",
        skip_serializing_if = "is_default_ridge_alpha"
    )]
    pub ridge_alpha: f64,
    /// Ridge expansion: 1 (linear) or 2 (with the quadratic terms).
    #[serde(
        default = "default_ridge_degree",
        skip_serializing_if = "is_default_ridge_degree"
    )]
    pub ridge_degree: usize,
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
            classifier: Classifier::Knn,
            lda_shrinkage: default_shrinkage(),
            regressor: Regressor::Tree,
            ridge_alpha: default_ridge_alpha(),
            ridge_degree: default_ridge_degree(),
        }
    }
}

/// Every setting of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ChainConfig {
    /// The named pipeline these settings started from (absent in files from before the
    /// pipelines, and for `paper`).
    #[serde(default, skip_serializing_if = "Pipeline::is_default")]
    pub pipeline: Pipeline,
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
        if !(p.rest_percentile >= 0.0 && p.rest_percentile < p.norm_percentile) {
            return Err(bad(
                "preprocess.rest_percentile",
                p.rest_percentile,
                "0 (no rest level) or a percentile below preprocess.norm_percentile",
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
        if !(f.threshold >= 0.0 && f.threshold.is_finite()) {
            return Err(bad(
                "features.threshold",
                f.threshold,
                "a finite dead zone, 0 or more",
            ));
        }
        let m = &self.model;
        if !(0.0..=1.0).contains(&m.lda_shrinkage) {
            return Err(bad(
                "model.lda_shrinkage",
                m.lda_shrinkage,
                "a fraction in [0, 1]",
            ));
        }
        if !(m.ridge_alpha >= 0.0 && m.ridge_alpha.is_finite()) {
            return Err(bad(
                "model.ridge_alpha",
                m.ridge_alpha,
                "a finite penalty, 0 or more",
            ));
        }
        if !(1..=2).contains(&m.ridge_degree) {
            return Err(bad(
                "model.ridge_degree",
                m.ridge_degree,
                "1 (linear) or 2 (quadratic)",
            ));
        }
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
