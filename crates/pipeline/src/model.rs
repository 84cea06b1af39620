//! Fitted models and the model file.
//!
//! A model file is JSON: `{"format": "wristemg-model", "version": 2, ...}` holding the whole
//! pipeline: the settings, the input's channel count and rate, the channels used (0-based),
//! the normalisation constants, the standardiser, the PCA, and the KNN's training set or the
//! tree, plus a summary of the training data and its cross-validated metrics.

use crate::config::ChainConfig;
use crate::error::PipelineError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use wristemg_learn::{Knn, KnnParams, Matrix, Pca, RegressionTree, Standardiser, TreeParams};

/// The model file's format tag.
pub const MODEL_FORMAT: &str = "wristemg-model";
/// The model file's version, written by [`Model::save`].
///
/// - Version 1 files came from earlier builds and are refused.
/// - Version 2: the head is externally tagged; the KNN also stored its search index.
/// - Version 3: the KNN stores only its parameters, training set and labels; the index is
///   rebuilt on loading. Version 2 files still load (their stored index is ignored).
pub const MODEL_VERSION: u32 = 3;

/// The oldest version [`Model::load`] reads.
pub const MODEL_VERSION_OLDEST: u32 = 2;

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
    type Err = PipelineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "gr" => Ok(Task::Gr),
            "fe" => Ok(Task::Fe),
            _ => Err(PipelineError::Setting {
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
}

/// Everything fitted on the training data.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Fitted {
    /// Channels used, 0-based, in the order the features use them.
    pub channels: Vec<usize>,
    /// Normalisation constant of each used channel (envelope units).
    pub scales: Vec<f64>,
    /// Feature standardiser.
    pub standardiser: Standardiser,
    /// PCA.
    pub pca: Pca,
    /// The classifier or regressor.
    pub head: ModelHead,
}

impl Fitted {
    /// Fits standardiser, PCA and head on a feature matrix (rows = instances).
    pub fn fit(
        cfg: &ChainConfig,
        channels: Vec<usize>,
        scales: Vec<f64>,
        mut x: Matrix,
        target: Target<'_>,
    ) -> Result<Self, PipelineError> {
        let standardiser =
            Standardiser::fit(&x).map_err(|e| PipelineError::learn("standardiser", e))?;
        standardiser.transform(&mut x);
        let pca =
            Pca::fit(&x, cfg.model.pca_variance).map_err(|e| PipelineError::learn("pca", e))?;
        let p = pca.transform(&x);
        let head = match target {
            Target::Classes(y) => {
                let knn = Knn::fit(
                    &p,
                    y,
                    KnnParams {
                        k: cfg.model.knn_k,
                        ..KnnParams::default()
                    },
                )
                .map_err(|e| PipelineError::learn("knn", e))?;
                let mut classes = y.to_vec();
                classes.sort_unstable();
                classes.dedup();
                ModelHead::Gr { knn, classes }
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
                .map_err(|e| PipelineError::learn("regression tree", e))?;
                ModelHead::Fe { tree }
            }
        };
        Ok(Self {
            channels,
            scales,
            standardiser,
            pca,
            head,
        })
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
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// The fitted steps.
    pub fitted: Fitted,
    /// The training data.
    pub training: TrainingSummary,
    /// Cross-validated metrics of the same settings on the same data (a study result), if
    /// computed.
    pub cv: Option<serde_json::Value>,
}

impl Model {
    /// Writes the model as JSON.
    pub fn save(&self, path: &Path) -> Result<(), PipelineError> {
        let err = |reason: String| PipelineError::ModelFile {
            path: path.display().to_string(),
            reason,
        };
        let f = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
        let mut w = std::io::BufWriter::new(f);
        serde_json::to_writer(&mut w, self).map_err(|e| err(e.to_string()))?;
        use std::io::Write;
        w.flush().map_err(|e| err(e.to_string()))
    }

    /// Reads a model, checking its format tag and version (see [`MODEL_VERSION`]).
    pub fn load(path: &Path) -> Result<Self, PipelineError> {
        let err = |reason: String| PipelineError::ModelFile {
            path: path.display().to_string(),
            reason,
        };
        // Two streaming passes: the header first, so that a file of another format or version
        // gets that message rather than a field error; then the model itself, parsed
        // straight from the reader (no text copy, no JSON tree).
        let open = || {
            std::fs::File::open(path)
                .map(std::io::BufReader::new)
                .map_err(|e| err(e.to_string()))
        };
        #[derive(Deserialize)]
        struct Header {
            #[serde(default)]
            format: String,
            #[serde(default)]
            version: u64,
        }
        let h: Header =
            serde_json::from_reader(open()?).map_err(|e| err(format!("not JSON: {e}")))?;
        if h.format != MODEL_FORMAT {
            return Err(err(format!(
                "format is '{}', expected '{MODEL_FORMAT}'",
                h.format
            )));
        }
        if !(u64::from(MODEL_VERSION_OLDEST)..=u64::from(MODEL_VERSION)).contains(&h.version) {
            return Err(err(format!(
                "version {}, this wristemg reads versions {MODEL_VERSION_OLDEST} to {MODEL_VERSION}",
                h.version
            )));
        }
        let mut m: Model = serde_json::from_reader(open()?).map_err(|e| err(e.to_string()))?;
        // In memory it is a current model: saving it writes the current version.
        m.version = MODEL_VERSION;
        if m.fitted.channels.len() != m.fitted.scales.len() || m.fitted.channels.is_empty() {
            return Err(err(
                "channels and normalisation constants do not match".into()
            ));
        }
        if let Some(&c) = m.fitted.channels.iter().find(|&&c| c >= m.input_channels) {
            return Err(err(format!(
                "uses channel {} but declares {} input channels",
                c + 1,
                m.input_channels
            )));
        }
        Ok(m)
    }

    /// Checks that a recording can be fed to this model.
    pub fn check_recording(&self, rec: &wristemg_core::Recording) -> Result<(), PipelineError> {
        if rec.channels() != self.input_channels {
            return Err(PipelineError::Mismatch {
                path: rec.meta.source.display().to_string(),
                reason: format!(
                    "it has {} EMG channels, the model was trained on {}",
                    rec.channels(),
                    self.input_channels
                ),
            });
        }
        Ok(())
    }
}
