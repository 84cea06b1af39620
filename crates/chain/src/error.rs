//! The chain crate's one error type.

use wristemg_dsp::DspError;
use wristemg_features::FeatureError;
use wristemg_learn::LearnError;

/// Everything that can go wrong while checking settings, fitting, reading or writing a model
/// file, or building an [`OnlineChain`](crate::OnlineChain). Each variant says where: the
/// setting's field path, the model file and field, the recording, or the chain's step.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ChainError {
    /// A setting is out of range.
    #[error("invalid setting {name} = {value}: expected {expected}")]
    Setting {
        /// The setting, as a field path of [`ChainConfig`](crate::ChainConfig)
        /// (`features.window`), or `task`.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// A model file could not be read, written or understood.
    #[error("model file {path}: {}{reason}", field_prefix(field))]
    ModelFile {
        /// The file.
        path: String,
        /// The field at fault, as a path from the top of the file (`fitted.scales[2]`), when
        /// one is.
        field: Option<String>,
        /// What was wrong.
        reason: String,
    },
    /// A model (loaded or freshly built) fails its consistency checks
    /// ([`Model::check`](crate::Model::check)).
    #[error("{model}: field {field}: {reason}")]
    Model {
        /// How the model is named in messages: its file, or "the model".
        model: String,
        /// The field at fault.
        field: String,
        /// What was wrong.
        reason: String,
    },
    /// A recording or input stream does not match the model (channel count, rate, unit).
    #[error("recording {path} does not match the model: {reason}")]
    Mismatch {
        /// The recording (`input` for a stream).
        path: String,
        /// What differs.
        reason: String,
    },
    /// A signal-processing step refused its settings.
    #[error("{context}: {source}")]
    Dsp {
        /// The model and step.
        context: String,
        /// The cause.
        source: DspError,
    },
    /// A learning step refused its input or settings.
    #[error("{context}: {source}")]
    Learn {
        /// The step.
        context: String,
        /// The cause.
        source: LearnError,
    },
    /// Feature extraction refused its settings.
    #[error("features: {0}")]
    Features(#[from] FeatureError),
}

fn field_prefix(field: &Option<String>) -> String {
    field
        .as_deref()
        .map_or_else(String::new, |f| format!("field {f}: "))
}

impl ChainError {
    /// A dsp error with its context.
    pub fn dsp(context: impl Into<String>, source: DspError) -> Self {
        ChainError::Dsp {
            context: context.into(),
            source,
        }
    }

    /// A learn error with its context.
    pub fn learn(context: impl Into<String>, source: LearnError) -> Self {
        ChainError::Learn {
            context: context.into(),
            source,
        }
    }
}
