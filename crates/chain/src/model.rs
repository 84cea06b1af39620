//! Fitted models and the model file.
//!
//! A model file is JSON: `{"format": "wristemg-model", "version": 5, ...}` holding the whole
//! pipeline: the settings, the input's channel count, rate and EMG unit, the channels used
//! (0-based), the normalisation constants, the standardiser, the PCA, and the KNN's training
//! set or the tree, a summary of the training data and its cross-validated metrics, and last
//! a `checksum`.
//!
//! # What loading checks
//! [`Model::load`] refuses, with a message naming the file and the field, any file that
//! the engine could not run safely:
//! - shapes end to end: the feature specification's length for the channels used equals
//!   the standardiser's dimension and the PCA's input dimension; the PCA's components equal
//!   the KNN's or the tree's dimension; the KNN's training matrix is `rows x cols` long;
//! - the tree is acyclic with every index in range (children after their parent, one parent
//!   each) and every split feature below its dimension;
//! - every number is finite, every scale (normalisation constant, standardiser) positive,
//!   every setting in its range ([`ChainConfig::validate`]), the channels distinct and below
//!   the input's count;
//! - the KNN's labels are in the model's class list and `k` is at most the training size;
//! - the `checksum`: SHA-256 (lower-case hex) of the model's canonical serialisation, the
//!   compact JSON `serde_json` writes for every field but `checksum`, in the order of
//!   [`Model`]'s fields ([`Model::content_checksum`]). [`Model::save`] writes that JSON with
//!   `,"checksum":"<hex>"` added last, so a file ends with that fixed-length trailer and
//!   loading hashes the file's own bytes before it (plus the closing `}`): any changed byte
//!   anywhere, a corruption or a hand edit (even one that reformats or renames an ignored
//!   key), is refused. The structural checks run first, so an inconsistent file names the
//!   field at fault; a consistent but altered one names `checksum`.
//!
//! The file is over 600 lines on purpose: the model's types, the checks that loading runs
//! on them and the checksum that covers their serialisation change together.
//!
//! Loading is streamed: the file is parsed straight from a buffered reader (no text copy, no
//! JSON tree), and hashed 8 KB at a time.
//!
//! # Versions
//! Versions 4 and 5 load; they differ only in how a KNN's training set is written (decimal
//! numbers in 4, base64 rows in 5: [`MODEL_VERSION`]), and each must use its own form. A
//! model keeps its file's version and form, so a version 4 file read and saved again is the
//! same bytes with the same checksum; new models are version 5. Versions 2 and 3 (written before the model kept its EMG unit and a
//! checksum) are refused with a message asking to retrain: their unit cannot be known, and
//! a model applied to data of another unit predicts nonsense without a warning.

use crate::config::{ChainConfig, Classifier, Regressor};
use crate::error::ChainError;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use wristemg_core::EmgUnit;
use wristemg_learn::{
    Knn, KnnParams, Lda, LdaParams, LdaStats, Matrix, Pca, RegressionTree, Ridge, RidgeParams,
    RowBlocks, Standardised, Standardiser, TrainForm, TreeParams,
};

/// The model file's format tag.
pub const MODEL_FORMAT: &str = "wristemg-model";
/// The model file's version, written by [`Model::save`].
///
/// - Version 1 files came from earlier builds.
/// - Version 2: the head is externally tagged; the KNN also stored its search index.
/// - Version 3: the KNN stores only its parameters, training set and labels; the index is
///   rebuilt on loading.
/// - Version 4: adds `emg_unit` (the unit of the training EMG, hence the device's range) and
///   `checksum` (SHA-256 of the content). Older versions are refused: retrain them.
/// - Version 5: a KNN's training set (`fitted.head.gr.knn.train.data`) is one base64 string
///   per row, of the row's little-endian `f64` bytes ([`wristemg_learn::packed`]), instead
///   of one decimal number per value: the same values bit for bit, in a file about half the
///   size, written and read several times faster. Nothing else changed: version 4 files
///   still load, and are written back (by a calibration) in version 4.
pub const MODEL_VERSION: u32 = 5;

/// The oldest version [`Model::load`] reads (see the module docs).
pub const MODEL_VERSION_OLDEST: u32 = 4;

/// The form of a KNN's training set in a file of `version`.
fn train_form_of(version: u32) -> TrainForm {
    if version >= 5 {
        TrainForm::Packed
    } else {
        TrainForm::Decimal
    }
}

/// Largest input channel count a model may declare.
pub const MAX_INPUT_CHANNELS: usize = 256;

/// Gesture recognition or force estimation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Gesture recognition (KNN).
    Gr,
    /// Force estimation (regression tree).
    Fe,
}

impl Task {
    /// `gr` or `fe`.
    pub fn name(self) -> &'static str {
        match self {
            Task::Gr => "gr",
            Task::Fe => "fe",
        }
    }
}

impl std::str::FromStr for Task {
    type Err = ChainError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "gr" => Ok(Task::Gr),
            "fe" => Ok(Task::Fe),
            _ => Err(ChainError::Setting {
                name: "task",
                value: s.into(),
                expected: "gr (gesture recognition) or fe (force estimation)".into(),
            }),
        }
    }
}

/// The model's last stage.
///
/// Serialised externally tagged (`{"gr": {...}}` / `{"fe": {...}}`): an internally tagged
/// enum makes serde buffer the whole variant (about 32 bytes per number) before it can pick
/// it, which took a 20 MB KNN model to 87 MB of resident memory on loading.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelHead {
    /// KNN on the PCA scores.
    Gr {
        /// The classifier (holds its training set).
        knn: Knn,
        /// The class codes it was trained on.
        classes: Vec<u8>,
    },
    /// Regression tree on the PCA scores; output in units of the training force's 95th
    /// percentile above its minimum.
    Fe {
        /// The tree.
        tree: RegressionTree,
    },
    /// LDA on the PCA scores (GR, the raw-signal pipelines); its class list is the
    /// model's.
    Lda {
        /// The discriminant.
        lda: Lda,
    },
    /// Ridge regression on the PCA scores (FE, the rest/MVC pipelines); output in the
    /// tree's units.
    Ridge {
        /// The regressor.
        ridge: Ridge,
    },
}

/// Everything fitted on the training data.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Fitted {
    /// Channels used, 0-based, in the order the features use them.
    pub channels: Vec<usize>,
    /// Normalisation constant of each used channel (envelope units).
    pub scales: Vec<f64>,
    /// Rest level of each used channel (envelope units), subtracted before dividing by
    /// `scales`, for settings with a `preprocess.rest_percentile`; empty (and absent from
    /// the file) otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub offsets: Vec<f64>,
    /// Feature standardiser.
    pub standardiser: Standardiser,
    /// PCA.
    pub pca: Pca,
    /// The classifier or regressor.
    pub head: ModelHead,
    /// What a per-user calibration adapts (models trained with `--calibration-s`); absent
    /// otherwise, and then not written (older files and their checksums are unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<Adaptation>,
}

/// The parts of a model that a short per-user calibration adapts
/// ([`crate::calibration::Calibration::apply`]), written by training with a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Adaptation {
    /// Seconds of each calibration recording the model was tuned for.
    pub seconds: f64,
    /// The gesture classes of the reference activity profile, increasing; empty without
    /// rotation correction.
    pub profile_classes: Vec<u8>,
    /// Reference activity profile: per class of `profile_classes`, the mean |x| of each
    /// input channel (training subjects' profiles, each scaled by its own mean, averaged),
    /// `profile_classes.len() x input_channels`, row-major.
    pub profile: Vec<f64>,
    /// With per-subject re-normalisation: the standardiser the model applies after the
    /// subject's own feature statistics. `fitted.standardiser` holds it composed with the
    /// training subjects' mean statistics (for use without a calibration); a calibration
    /// composes it with the user's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_standardiser: Option<Standardiser>,
    /// With class-mean adaptation: the LDA's class means, counts and covariance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lda: Option<LdaStats>,
    /// Weight of the user's class means, chosen on the training subjects, in [0, 1].
    pub weight: f64,
}

impl Adaptation {
    /// Checks the parts against each other and the model (`n_features` features before
    /// the PCA, `components` after, `classes` the head's). `Err((field, reason))` with the
    /// field below `fitted.adaptation`.
    pub fn check(
        &self,
        input_channels: usize,
        n_features: usize,
        components: usize,
        classes: Option<&[u8]>,
    ) -> Result<(), (String, String)> {
        let f = |name: &str| format!("fitted.adaptation.{name}");
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err((
                f("seconds"),
                format!("{} is not a positive number of seconds", self.seconds),
            ));
        }
        if !(0.0..=1.0).contains(&self.weight) {
            return Err((
                f("weight"),
                format!("{} is not a fraction in [0, 1]", self.weight),
            ));
        }
        if self.profile_classes.windows(2).any(|w| w[0] >= w[1]) {
            return Err((
                f("profile_classes"),
                "expected distinct class codes in increasing order".into(),
            ));
        }
        if self.profile.len() != self.profile_classes.len().saturating_mul(input_channels) {
            return Err((
                f("profile"),
                format!(
                    "{} values for {} classes x {input_channels} channels",
                    self.profile.len(),
                    self.profile_classes.len()
                ),
            ));
        }
        if let Some(i) = self
            .profile
            .iter()
            .position(|v| !(v.is_finite() && *v >= 0.0))
        {
            return Err((
                f(&format!("profile[{i}]")),
                "not a finite non-negative number".into(),
            ));
        }
        if let Some(st) = &self.inner_standardiser {
            st.check()
                .map_err(|e| (f("inner_standardiser"), e.to_string()))?;
            if st.dims() != n_features {
                return Err((
                    f("inner_standardiser"),
                    format!("{} features, the model has {n_features}", st.dims()),
                ));
            }
        }
        if let Some(l) = &self.lda {
            l.check().map_err(|e| (f("lda"), e.to_string()))?;
            if l.dims() != components {
                return Err((
                    f("lda"),
                    format!("{} dimensions, the PCA gives {components}", l.dims()),
                ));
            }
            match classes {
                Some(c) if c == l.classes() => {}
                _ => {
                    return Err((
                        f("lda"),
                        "its classes are not the model's LDA classes".into(),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Fitted {
    /// Fits standardiser, PCA and head on a feature matrix (rows = instances).
    pub fn fit(
        cfg: &ChainConfig,
        channels: Vec<usize>,
        scales: Vec<f64>,
        x: Matrix,
        target: Target<'_>,
    ) -> Result<Self, ChainError> {
        Ok(Self::fit_with_stats(cfg, channels, scales, x, target)?.0)
    }

    /// [`Fitted::fit`], also returning, for an LDA head, the statistics it was fitted from
    /// ([`LdaStats`], in the PCA space), which a per-user calibration adapts. The fitted
    /// steps are the same as [`Fitted::fit`]'s.
    pub fn fit_with_stats(
        cfg: &ChainConfig,
        channels: Vec<usize>,
        scales: Vec<f64>,
        mut x: Matrix,
        target: Target<'_>,
    ) -> Result<(Self, Option<LdaStats>), ChainError> {
        let standardiser =
            Standardiser::fit(&x).map_err(|e| ChainError::learn("standardiser", e))?;
        standardiser.transform(&mut x);
        let pca = Pca::fit(&x, cfg.model.pca_variance).map_err(|e| ChainError::learn("pca", e))?;
        // Projected in the standardised features' own buffer: they are not needed past the
        // projection, and holding both was a fit's peak (docs/PERFORMANCE.md).
        let p = pca
            .transform_owned(x, || "the PCA projection of the training set".into())
            .map_err(|e| ChainError::learn("pca", e))?;
        let (head, stats) = Self::fit_head(cfg, p, target)?;
        Ok((
            Self::from_steps(channels, scales, standardiser, pca, head),
            stats,
        ))
    }

    /// The fitted steps, without rest levels or an adaptation.
    fn from_steps(
        channels: Vec<usize>,
        scales: Vec<f64>,
        standardiser: Standardiser,
        pca: Pca,
        head: ModelHead,
    ) -> Self {
        Self {
            channels,
            scales,
            offsets: Vec::new(),
            standardiser,
            pca,
            head,
            adaptation: None,
        }
    }

    /// [`Fitted::fit`] on training rows read a block at a time ([`RowBlocks`]; a study
    /// reads its folds' rows from its feature cache this way, without a training matrix):
    /// the same steps with the same numbers, the rows standardised on the way into the PCA
    /// ([`Standardised`]) instead of in place.
    pub fn fit_blocks(
        cfg: &ChainConfig,
        channels: Vec<usize>,
        scales: Vec<f64>,
        src: &mut dyn RowBlocks,
        target: Target<'_>,
    ) -> Result<Self, ChainError> {
        let standardiser =
            Standardiser::fit_blocks(src).map_err(|e| ChainError::learn("standardiser", e))?;
        let mut z =
            Standardised::new(src, &standardiser).map_err(|e| ChainError::learn("pca", e))?;
        let pca = Pca::fit_blocks(&mut z, cfg.model.pca_variance)
            .map_err(|e| ChainError::learn("pca", e))?;
        let p = pca
            .transform_blocks(&mut z, || "the PCA projection of the training set".into())
            .map_err(|e| ChainError::learn("pca", e))?;
        drop(z);
        let (head, _) = Self::fit_head(cfg, p, target)?;
        Ok(Self::from_steps(channels, scales, standardiser, pca, head))
    }

    /// The classifier or regressor on the PCA scores `p`, and for an LDA head the
    /// statistics it was fitted from.
    fn fit_head(
        cfg: &ChainConfig,
        p: Matrix,
        target: Target<'_>,
    ) -> Result<(ModelHead, Option<LdaStats>), ChainError> {
        let mut stats = None;
        let head = match target {
            Target::Classes(y) if cfg.model.classifier == Classifier::Lda => {
                let (lda, st) = Lda::fit_with_stats(
                    &p,
                    y,
                    LdaParams {
                        shrinkage: cfg.model.lda_shrinkage,
                    },
                )
                .map_err(|e| ChainError::learn("lda", e))?;
                stats = Some(st);
                ModelHead::Lda { lda }
            }
            Target::Classes(y) => {
                // The projection moves into the classifier (`Knn::fit` would copy it).
                let knn = Knn::fit_owned(
                    p,
                    y.to_vec(),
                    KnnParams {
                        k: cfg.model.knn_k,
                        ..KnnParams::default()
                    },
                )
                .map_err(|e| ChainError::learn("knn", e))?;
                let mut classes = y.to_vec();
                classes.sort_unstable();
                classes.dedup();
                ModelHead::Gr { knn, classes }
            }
            Target::Values(y) if cfg.model.regressor == Regressor::Ridge => {
                let ridge = Ridge::fit(
                    &p,
                    y,
                    RidgeParams {
                        alpha: cfg.model.ridge_alpha,
                        degree: cfg.model.ridge_degree,
                    },
                )
                .map_err(|e| ChainError::learn("ridge regression", e))?;
                ModelHead::Ridge { ridge }
            }
            Target::Values(y) => {
                let tree = RegressionTree::fit(
                    &p,
                    y,
                    TreeParams {
                        min_samples_leaf: cfg.model.tree_min_leaf,
                        ..TreeParams::default()
                    },
                )
                .map_err(|e| ChainError::learn("regression tree", e))?;
                ModelHead::Fe { tree }
            }
        };
        Ok((head, stats))
    }

    /// Checks the fitted steps against each other and the settings (module docs, "What
    /// loading checks"). `Err((field, reason))` names the field as a path below `fitted`.
    pub fn check(
        &self,
        cfg: &ChainConfig,
        task: Task,
        input_channels: usize,
    ) -> Result<(), (String, String)> {
        let learn = |prefix: &str, e: wristemg_learn::LearnError| match e {
            wristemg_learn::LearnError::Invalid { field, reason } => {
                (format!("fitted.{prefix}.{field}"), reason)
            }
            other => (format!("fitted.{prefix}"), other.to_string()),
        };
        let k = self.channels.len();
        if k == 0 {
            return Err(("fitted.channels".into(), "no channel".into()));
        }
        for (i, &c) in self.channels.iter().enumerate() {
            if c >= input_channels {
                return Err((
                    format!("fitted.channels[{i}]"),
                    format!(
                        "uses channel {} but declares {input_channels} input channels",
                        c + 1
                    ),
                ));
            }
            if self.channels[..i].contains(&c) {
                return Err((
                    format!("fitted.channels[{i}]"),
                    format!("channel {} is listed twice", c + 1),
                ));
            }
        }
        if self.scales.len() != k {
            return Err((
                "fitted.scales".into(),
                format!(
                    "{} normalisation constants for {k} channels: channels and normalisation \
                     constants do not match",
                    self.scales.len()
                ),
            ));
        }
        if let Some(i) = self
            .scales
            .iter()
            .position(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err((
                format!("fitted.scales[{i}]"),
                format!(
                    "normalisation constant {} is not a positive finite number",
                    self.scales[i]
                ),
            ));
        }
        let rest = cfg.preprocess.rest_percentile > 0.0;
        if rest && self.offsets.len() != k {
            return Err((
                "fitted.offsets".into(),
                format!(
                    "{} rest levels for {k} channels: the settings subtract a rest level \
                     (preprocess.rest_percentile {}), one per channel",
                    self.offsets.len(),
                    cfg.preprocess.rest_percentile
                ),
            ));
        }
        if !rest && !self.offsets.is_empty() {
            return Err((
                "fitted.offsets".into(),
                "rest levels given, but the settings subtract none (preprocess.rest_percentile \
                 is 0)"
                    .into(),
            ));
        }
        if let Some(i) = self.offsets.iter().position(|o| !o.is_finite()) {
            return Err((
                format!("fitted.offsets[{i}]"),
                format!("rest level {} is not a finite number", self.offsets[i]),
            ));
        }
        self.standardiser
            .check()
            .map_err(|e| learn("standardiser", e))?;
        let n_features = crate::online::feature_spec(&cfg.features).len(k);
        if self.standardiser.dims() != n_features {
            return Err((
                "fitted.standardiser.mean".into(),
                format!(
                    "{} features, but the feature specification gives {n_features} for {k} \
                     channels",
                    self.standardiser.dims()
                ),
            ));
        }
        self.pca.check().map_err(|e| learn("pca", e))?;
        if self.pca.dims() != n_features {
            return Err((
                "fitted.pca.mean".into(),
                format!(
                    "{} input dimensions, but the standardiser gives {n_features}",
                    self.pca.dims()
                ),
            ));
        }
        let comps = self.pca.n_components();
        match (&self.head, task) {
            (ModelHead::Gr { knn, classes }, Task::Gr) => {
                if knn.dims() != comps {
                    return Err((
                        "fitted.head.gr.knn.dims".into(),
                        format!(
                            "{} dimensions, but the PCA gives {comps} components",
                            knn.dims()
                        ),
                    ));
                }
                if classes.is_empty() || classes.windows(2).any(|w| w[0] >= w[1]) {
                    return Err((
                        "fitted.head.gr.classes".into(),
                        "expected a non-empty list of distinct class codes in increasing order"
                            .into(),
                    ));
                }
                if let Some(i) = knn
                    .labels()
                    .iter()
                    .position(|l| classes.binary_search(l).is_err())
                {
                    return Err((
                        format!("fitted.head.gr.knn.labels[{i}]"),
                        format!(
                            "class {} is not in the model's class list {classes:?}",
                            knn.labels()[i]
                        ),
                    ));
                }
                if knn.k() > knn.n_train() {
                    return Err((
                        "fitted.head.gr.knn.k".into(),
                        format!(
                            "{} neighbours, but {} training instances",
                            knn.k(),
                            knn.n_train()
                        ),
                    ));
                }
            }
            (ModelHead::Lda { lda }, Task::Gr) => {
                lda.check().map_err(|e| learn("head.lda.lda", e))?;
                if lda.dims() != comps {
                    return Err((
                        "fitted.head.lda.lda.dims".into(),
                        format!(
                            "{} dimensions, but the PCA gives {comps} components",
                            lda.dims()
                        ),
                    ));
                }
            }
            (ModelHead::Fe { tree }, Task::Fe) => {
                if cfg.model.regressor != Regressor::Tree {
                    return Err((
                        "fitted.head".into(),
                        "a regression tree, but the settings name another regressor \
                         (model.regressor)"
                            .into(),
                    ));
                }
                tree.check().map_err(|e| learn("head.fe.tree", e))?;
                if tree.dims() != comps {
                    return Err((
                        "fitted.head.fe.tree.dims".into(),
                        format!(
                            "{} dimensions, but the PCA gives {comps} components",
                            tree.dims()
                        ),
                    ));
                }
            }
            (ModelHead::Ridge { ridge }, Task::Fe) => {
                if cfg.model.regressor != Regressor::Ridge {
                    return Err((
                        "fitted.head".into(),
                        "a ridge regressor, but the settings name the tree (model.regressor)"
                            .into(),
                    ));
                }
                ridge.check().map_err(|e| learn("head.ridge.ridge", e))?;
                if ridge.dims() != comps {
                    return Err((
                        "fitted.head.ridge.ridge.dims".into(),
                        format!(
                            "{} dimensions, but the PCA gives {comps} components",
                            ridge.dims()
                        ),
                    ));
                }
                if ridge.degree() != cfg.model.ridge_degree {
                    return Err((
                        "fitted.head.ridge.ridge.degree".into(),
                        format!(
                            "{}, but the settings say {} (model.ridge_degree)",
                            ridge.degree(),
                            cfg.model.ridge_degree
                        ),
                    ));
                }
            }
            (_, t) => {
                return Err((
                    "fitted.head".into(),
                    format!("the head does not match the task '{}'", t.name()),
                ));
            }
        }
        if let Some(a) = &self.adaptation {
            let classes = match &self.head {
                ModelHead::Lda { lda } => Some(lda.classes()),
                _ => None,
            };
            a.check(input_channels, n_features, comps, classes)?;
        }
        Ok(())
    }

    /// Standardises and projects one feature row into `out` (PCA scores).
    pub fn project(&self, features: &[f64], out: &mut Vec<f64>) {
        let mut z = features.to_vec();
        self.standardiser.transform_row(&mut z);
        out.resize(self.pca.n_components(), 0.0);
        self.pca.transform_row_into(&z, out);
    }
}

/// The training target.
#[derive(Debug, Clone, Copy)]
pub enum Target<'a> {
    /// Class codes (GR).
    Classes(&'a [u8]),
    /// Normalised force (FE).
    Values(&'a [f64]),
}

/// A summary of the data a model was trained on.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TrainingSummary {
    /// The data set's path.
    pub data: String,
    /// Subjects used.
    pub subjects: Vec<String>,
    /// Tasks used.
    pub tasks: Vec<String>,
    /// Recordings used.
    pub recordings: usize,
    /// Training instances.
    pub instances: usize,
    /// Instances per class (GR).
    pub class_counts: std::collections::BTreeMap<String, usize>,
    /// PCA components kept.
    pub pca_components: usize,
    /// How the channels were chosen (`given`, `mrmr top 3`).
    pub channel_choice: String,
    /// Where the normalisation constants came from.
    pub normalisation: String,
}

/// A whole trained pipeline.
///
/// `Serialize` writes the `checksum` held ([`Model::checksum`]: read and verified by
/// [`Model::load`], else computed once when first asked for or by [`Model::save`]);
/// [`Model::save`] recomputes it, so write files with `save`.
#[derive(Debug, Clone, Deserialize)]
pub struct Model {
    /// Format tag, [`MODEL_FORMAT`].
    pub format: String,
    /// Format version, [`MODEL_VERSION`].
    pub version: u32,
    /// GR or FE.
    pub task: Task,
    /// The settings the model was trained with.
    pub config: ChainConfig,
    /// Channels of the recordings it takes.
    pub input_channels: usize,
    /// Nominal rate of the training recordings, Hz.
    pub input_rate_hz: f64,
    /// The unit of the training recordings' EMG ([`EmgUnit::full_scale`] gives the device's
    /// range). A recording of another unit is refused by [`Model::check_recording`].
    pub emg_unit: EmgUnit,
    /// The fitted steps.
    pub fitted: Fitted,
    /// The training data.
    pub training: TrainingSummary,
    /// Cross-validated metrics of the same settings on the same data (a study result), if
    /// computed.
    pub cv: Option<serde_json::Value>,
    /// The calibration applied to the normalisation constants after training
    /// (`wristemg run --calibration`), if any. Absent in files without one (so version-4
    /// files and their checksums are unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::calibration::Applied>,
    /// SHA-256 (hex) of the canonical serialisation of every other field (module docs),
    /// once known. Computed lazily: the serialisation it hashes is the whole training set
    /// of a KNN (tens of MB of JSON at 100k instances), and training followed by `save`
    /// would otherwise write it three times (measured: two thirds of the time of writing
    /// a model went to the two extra passes).
    #[serde(default, deserialize_with = "held_checksum")]
    checksum: std::sync::OnceLock<String>,
    /// The file this model was loaded from (not stored).
    #[serde(skip)]
    source: Option<PathBuf>,
}

/// The stored fields of a [`Model`], borrowed, in its field order: the canonical
/// serialisation that the checksum covers (without `checksum`), and what `save` writes (with).
#[derive(Serialize)]
struct Stored<'a> {
    format: &'a str,
    version: u32,
    task: Task,
    config: &'a ChainConfig,
    input_channels: usize,
    input_rate_hz: f64,
    emg_unit: EmgUnit,
    fitted: &'a Fitted,
    training: &'a TrainingSummary,
    cv: &'a Option<serde_json::Value>,
    #[serde(skip_serializing_if = "no_calibration")]
    calibration: &'a Option<crate::calibration::Applied>,
    #[serde(skip_serializing_if = "Option::is_none")]
    checksum: Option<&'a str>,
}

fn held_checksum<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<std::sync::OnceLock<String>, D::Error> {
    Ok(std::sync::OnceLock::from(String::deserialize(d)?))
}

impl Serialize for Model {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.stored(Some(self.checksum())).serialize(s)
    }
}

fn no_calibration(c: &&Option<crate::calibration::Applied>) -> bool {
    c.is_none()
}

/// The bytes a saved file ends with around its checksum: `,"checksum":"` + 64 hex + `"}`.
const TRAILER_HEAD: &[u8] = b",\"checksum\":\"";
const TRAILER_LEN: usize = TRAILER_HEAD.len() + 64 + 2;

/// Checks a saved file's bytes against its checksum: the file must end with the trailer
/// `,"checksum":"<64 hex>"}` and the SHA-256 of everything before it, plus the closing `}`,
/// must equal the hex (that is the canonical serialisation [`Model::save`] wrote). Streamed
/// (8 KB at a time). Any changed byte, anywhere, fails.
fn verify_checksum(path: &Path) -> Result<(), String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let len = f.metadata().map_err(|e| e.to_string())?.len();
    let Some(body) = len.checked_sub(TRAILER_LEN as u64) else {
        return Err("missing (the file is too short to end with its checksum)".into());
    };
    let mut trailer = [0u8; TRAILER_LEN];
    f.seek(SeekFrom::Start(body)).map_err(|e| e.to_string())?;
    f.read_exact(&mut trailer).map_err(|e| e.to_string())?;
    let hex = &trailer[TRAILER_HEAD.len()..TRAILER_HEAD.len() + 64];
    if !trailer.starts_with(TRAILER_HEAD)
        || !trailer.ends_with(b"\"}")
        || !hex
            .iter()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(b))
    {
        return Err(
            "missing or not last: a saved model ends with ,\"checksum\":\"<64 hex digits>\"} \
             (the file was not written by wristemg train, or was edited)"
                .into(),
        );
    }
    f.seek(SeekFrom::Start(0)).map_err(|e| e.to_string())?;
    let mut h = HashWriter(Sha256::new());
    let copied = std::io::copy(&mut (&mut f).take(body), &mut h).map_err(|e| e.to_string())?;
    if copied != body {
        return Err("the file changed while it was read".into());
    }
    h.0.update(b"}");
    let sum: String = h.0.finalize().iter().map(|b| format!("{b:02x}")).collect();
    if sum.as_bytes() != hex {
        return Err(format!(
            "the content's SHA-256 is {sum}, the file says {}: the file was changed after it \
             was saved (corrupted, or edited by hand); restore it or retrain the model",
            String::from_utf8_lossy(hex)
        ));
    }
    Ok(())
}

/// The `format` and `version` of a model file.
#[derive(Default)]
struct Header {
    format: String,
    version: u64,
}

/// Reads a model file's `format` and `version` (either absent: empty, 0), stopping as soon as
/// both are known: [`Model::save`] writes them first, so the rest of the file (the training
/// set, tens of MB) is not scanned twice (measured: a fifth of the time of loading a version
/// 5 KNN model went to reading past them). A file that is not a JSON object, or not one up
/// to where both are known, is an error.
fn read_header<R: std::io::Read>(r: R) -> Result<Header, serde_json::Error> {
    use serde::de::{DeserializeSeed, Error, IgnoredAny, MapAccess, Visitor};
    /// Fills the header; ends the parse with an error once both fields are read (serde_json
    /// would otherwise insist on reading the object to its end).
    struct Seed<'a>(&'a mut Header, &'a mut bool);
    impl<'de> DeserializeSeed<'de> for Seed<'_> {
        type Value = ();
        fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_map(self)
        }
    }
    impl<'de> Visitor<'de> for Seed<'_> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
            let (mut format, mut version) = (false, false);
            while let Some(key) = map.next_key::<std::borrow::Cow<'de, str>>()? {
                match &*key {
                    "format" => {
                        self.0.format = map.next_value()?;
                        format = true;
                    }
                    "version" => {
                        self.0.version = map.next_value()?;
                        version = true;
                    }
                    _ => {
                        map.next_value::<IgnoredAny>()?;
                    }
                }
                if format && version {
                    *self.1 = true;
                    return Err(A::Error::custom("(header read)"));
                }
            }
            Ok(())
        }
    }
    let mut h = Header::default();
    let mut done = false;
    let mut de = serde_json::Deserializer::from_reader(r);
    match Seed(&mut h, &mut done).deserialize(&mut de) {
        Ok(()) => Ok(h),
        Err(_) if done => Ok(h),
        Err(e) => Err(e),
    }
}

/// `io::Write` into a SHA-256 hasher (streamed hashing of the serialisation).
struct HashWriter(Sha256);

/// `io::Write` that hashes every byte and passes all but the last one written on to `out`:
/// [`Model::save`] serialises the content once, hashing it as it goes, and replaces the
/// closing `}` it holds back with the checksum trailer.
struct HashTee<W> {
    hash: Sha256,
    out: W,
    held: Option<u8>,
}

impl<W: std::io::Write> std::io::Write for HashTee<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let Some((&last, head)) = buf.split_last() else {
            return Ok(0);
        };
        self.hash.update(buf);
        if let Some(b) = self.held {
            self.out.write_all(&[b])?;
        }
        self.out.write_all(head)?;
        self.held = Some(last);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

impl std::io::Write for HashWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.update(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Model {
    /// A model from its parts (the checksum is computed when first asked for, or by
    /// [`Model::save`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        task: Task,
        config: ChainConfig,
        input_channels: usize,
        input_rate_hz: f64,
        emg_unit: EmgUnit,
        fitted: Fitted,
        training: TrainingSummary,
        cv: Option<serde_json::Value>,
    ) -> Self {
        Self {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            task,
            config,
            input_channels,
            input_rate_hz,
            emg_unit,
            fitted,
            training,
            cv,
            calibration: None,
            checksum: std::sync::OnceLock::new(),
            source: None,
        }
    }

    fn stored<'a>(&'a self, checksum: Option<&'a str>) -> Stored<'a> {
        Stored {
            format: &self.format,
            version: self.version,
            task: self.task,
            config: &self.config,
            input_channels: self.input_channels,
            input_rate_hz: self.input_rate_hz,
            emg_unit: self.emg_unit,
            fitted: &self.fitted,
            training: &self.training,
            cv: &self.cv,
            calibration: &self.calibration,
            checksum,
        }
    }

    /// SHA-256 (lower-case hex) of the canonical serialisation of the model's content
    /// (module docs), streamed into the hasher.
    pub fn content_checksum(&self) -> String {
        let mut h = HashWriter(Sha256::new());
        // Writing into the hasher cannot fail; serialising these types cannot either (map
        // keys are strings).
        if serde_json::to_writer(&mut h, &self.stored(None)).is_err() {
            return String::new();
        }
        h.0.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Recomputes the checksum held after the content changed (e.g. a calibration applied).
    pub(crate) fn refresh_checksum(&mut self) {
        self.checksum = std::sync::OnceLock::from(self.content_checksum());
    }

    /// The checksum held: as read and verified by [`Model::load`], or else computed from the
    /// content the first time it is asked for (or by [`Model::save`]) and kept.
    pub fn checksum(&self) -> &str {
        self.checksum.get_or_init(|| self.content_checksum())
    }

    /// The file the model was loaded from, if it was.
    pub fn source(&self) -> Option<&Path> {
        self.source.as_deref()
    }

    /// How to name the model in messages: its file, or "the model" when not from a file.
    pub fn name(&self) -> String {
        self.source.as_ref().map_or_else(
            || "the model".into(),
            |p| format!("the model {}", p.display()),
        )
    }

    /// Checks everything but the checksum (module docs); `Err((field, reason))`.
    pub fn check(&self) -> Result<(), (String, String)> {
        if self.format != MODEL_FORMAT {
            return Err((
                "format".into(),
                format!("'{}', expected '{MODEL_FORMAT}'", self.format),
            ));
        }
        if !(1..=MAX_INPUT_CHANNELS).contains(&self.input_channels) {
            return Err((
                "input_channels".into(),
                format!(
                    "{} input channels (expected 1 to {MAX_INPUT_CHANNELS})",
                    self.input_channels
                ),
            ));
        }
        if !(self.input_rate_hz > 0.0 && self.input_rate_hz <= crate::config::MAX_RATE_HZ) {
            return Err((
                "input_rate_hz".into(),
                format!("{} Hz (expected a rate in (0, 1e6])", self.input_rate_hz),
            ));
        }
        if let Err(ChainError::Setting {
            name,
            value,
            expected,
        }) = self.config.validate()
        {
            return Err((
                format!("config.{name}"),
                format!("{value}: expected {expected}"),
            ));
        }
        if let ModelHead::Gr { knn, .. } = &self.fitted.head {
            let want = train_form_of(self.version);
            if knn.train_form() != want {
                let name = |f: TrainForm| match f {
                    TrainForm::Decimal => "decimal numbers",
                    TrainForm::Packed => "base64 rows",
                };
                return Err((
                    "fitted.head.gr.knn.train.data".into(),
                    format!(
                        "{}, but a version {} file stores the training set as {}",
                        name(knn.train_form()),
                        self.version,
                        name(want)
                    ),
                ));
            }
        }
        self.fitted
            .check(&self.config, self.task, self.input_channels)
    }

    /// Writes the model as JSON, with a freshly computed checksum.
    pub fn save(&self, path: &Path) -> Result<(), ChainError> {
        let err = |reason: String| ChainError::ModelFile {
            path: path.display().to_string(),
            field: None,
            reason,
        };
        use std::io::Write;
        let f = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
        // One pass: the canonical serialisation (without `checksum`) is hashed as it is
        // written; its closing `}` is held back and the trailer written in its place.
        let mut w = HashTee {
            hash: Sha256::new(),
            out: std::io::BufWriter::new(f),
            held: None,
        };
        serde_json::to_writer(&mut w, &self.stored(None)).map_err(|e| err(e.to_string()))?;
        if w.held != Some(b'}') {
            return Err(err("the serialisation does not end with '}'".into()));
        }
        let sum: String = w
            .hash
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let mut out = w.out;
        out.write_all(TRAILER_HEAD)
            .and_then(|()| out.write_all(sum.as_bytes()))
            .and_then(|()| out.write_all(b"\"}"))
            .and_then(|()| out.flush())
            .map_err(|e| err(e.to_string()))?;
        // A model not yet asked for its checksum now holds the one just written.
        let _ = self.checksum.set(sum);
        Ok(())
    }

    /// Reads a model, checking its format tag and version (see [`MODEL_VERSION`]).
    pub fn load(path: &Path) -> Result<Self, ChainError> {
        let at = |field: Option<String>, reason: String| ChainError::ModelFile {
            path: path.display().to_string(),
            field,
            reason,
        };
        let err = |reason: String| at(None, reason);
        // Two streaming passes: the header first, so that a file of another format or version
        // gets that message rather than a field error; then the model itself, parsed
        // straight from the reader (no text copy, no JSON tree).
        let open = || {
            std::fs::File::open(path)
                .map(std::io::BufReader::new)
                .map_err(|e| err(e.to_string()))
        };
        let h = read_header(open()?).map_err(|e| err(format!("not JSON: {e}")))?;
        if h.format != MODEL_FORMAT {
            return Err(err(format!(
                "format is '{}', expected '{MODEL_FORMAT}'",
                h.format
            )));
        }
        if (2..MODEL_VERSION_OLDEST as u64).contains(&h.version) {
            return Err(err(format!(
                "version {}, written before model files kept their EMG unit and a checksum; \
                 this wristemg reads versions {MODEL_VERSION_OLDEST} to {MODEL_VERSION}: \
                 retrain the model (wristemg train)",
                h.version
            )));
        }
        if !(u64::from(MODEL_VERSION_OLDEST)..=u64::from(MODEL_VERSION)).contains(&h.version) {
            return Err(err(format!(
                "version {}, this wristemg reads versions {MODEL_VERSION_OLDEST} to \
                 {MODEL_VERSION}",
                h.version
            )));
        }
        let mut de = serde_json::Deserializer::from_reader(open()?);
        let mut m: Model = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            if path == "." || path.is_empty() {
                err(inner.to_string())
            } else {
                at(Some(path), inner.to_string())
            }
        })?;
        de.end().map_err(|e| err(format!("after the model: {e}")))?;
        m.check()
            .map_err(|(field, reason)| at(Some(field), reason))?;
        verify_checksum(path).map_err(|reason| at(Some("checksum".into()), reason))?;
        m.source = Some(path.to_path_buf());
        Ok(m)
    }

    /// Checks that a recording can be fed to this model: its channel count, a possible rate,
    /// and its EMG unit (the model's own: no conversion is made here; readers convert what
    /// they know to [`EmgUnit::MyoCounts`]).
    pub fn check_recording(&self, rec: &wristemg_core::Recording) -> Result<(), ChainError> {
        if rec.channels() != self.input_channels {
            return Err(ChainError::Mismatch {
                path: rec.meta.source.display().to_string(),
                reason: format!(
                    "it has {} EMG channels, {} was trained on {}",
                    rec.channels(),
                    self.name(),
                    self.input_channels
                ),
            });
        }
        if !(rec.rate_hz > 0.0 && rec.rate_hz <= crate::config::MAX_RATE_HZ) {
            return Err(ChainError::Mismatch {
                path: rec.meta.source.display().to_string(),
                reason: format!(
                    "its rate is {} Hz, expected a rate in (0, 1e6] Hz",
                    rec.rate_hz
                ),
            });
        }
        if rec.meta.emg_unit != self.emg_unit {
            return Err(ChainError::Mismatch {
                path: rec.meta.source.display().to_string(),
                reason: format!(
                    "its EMG is in unit '{}', {} was trained on EMG in '{}' (a model applied \
                     to another unit predicts nonsense)",
                    rec.meta.emg_unit,
                    self.name(),
                    self.emg_unit
                ),
            });
        }
        Ok(())
    }
}
