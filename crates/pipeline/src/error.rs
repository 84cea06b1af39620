//! The pipeline crate's one error type.

use wristemg_chain::ChainError;
use wristemg_core::CoreError;
use wristemg_dsp::DspError;
use wristemg_learn::LearnError;

/// Everything that can go wrong while preparing data, fitting, evaluating or loading a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A signal-processing step refused its input or settings.
    #[error("{context}: {source}")]
    Dsp {
        /// The recording or step.
        context: String,
        /// The cause.
        source: DspError,
    },
    /// A learning step refused its input or settings.
    #[error("{context}: {source}")]
    Learn {
        /// The subject, fold or step.
        context: String,
        /// The cause.
        source: LearnError,
    },
    /// The recording model refused a value.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// Feature extraction refused its settings.
    #[error("features: {0}")]
    Features(String),
    /// The data does not fit the request (no force for FE, no labels for GR, ...).
    #[error("{0}")]
    Data(String),
    /// A setting is out of range.
    #[error("invalid setting {name} = {value}: expected {expected}")]
    Setting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// A model file could not be read, written or understood.
    #[error("model file {path}: {reason}")]
    ModelFile {
        /// The file.
        path: String,
        /// What was wrong.
        reason: String,
    },
    /// A large allocation failed (e.g. under an address-space limit).
    #[error(
        "out of memory: could not allocate {:.1} MB for {what} (free memory, raise the limit, \
         or select fewer recordings, channels or instances)",
        *bytes as f64 / 1e6
    )]
    OutOfMemory {
        /// What was being allocated.
        what: String,
        /// Its size, bytes.
        bytes: u128,
    },
    /// A selection names something the data set does not hold (a subject, a session), or a
    /// pattern that is not a glob or matches nothing. `field` is the [`crate::Selection`]
    /// field (`subjects`, `sessions`, `exclude`; the command line's flags of the same names).
    #[error("{field}: {reason}")]
    Selection {
        /// The selection field.
        field: &'static str,
        /// What is unknown, and what exists.
        reason: String,
    },
    /// A recording does not match the model (channel count, rate).
    #[error("recording {path} does not match the model: {reason}")]
    Mismatch {
        /// The recording.
        path: String,
        /// What differs.
        reason: String,
    },
}

impl PipelineError {
    /// A dsp error with its context.
    pub fn dsp(context: impl Into<String>, source: DspError) -> Self {
        PipelineError::Dsp {
            context: context.into(),
            source,
        }
    }

    /// A learn error with its context; a learn step's [`LearnError::OutOfMemory`] becomes
    /// [`PipelineError::OutOfMemory`] (what and how big).
    pub fn learn(context: impl Into<String>, source: LearnError) -> Self {
        match source {
            LearnError::OutOfMemory { what, bytes } => PipelineError::OutOfMemory { what, bytes },
            source => PipelineError::Learn {
                context: context.into(),
                source,
            },
        }
    }
}

/// The chain's errors keep their meaning here: a setting stays [`PipelineError::Setting`], a
/// model file [`PipelineError::ModelFile`] (its field, if any, leads the reason as
/// `field <path>: ...`, so the message is the chain's own), a mismatch
/// [`PipelineError::Mismatch`], and so on; an inconsistent model is [`PipelineError::Data`].
impl From<ChainError> for PipelineError {
    fn from(e: ChainError) -> Self {
        match e {
            ChainError::Setting {
                name,
                value,
                expected,
            } => PipelineError::Setting {
                name,
                value,
                expected,
            },
            ChainError::ModelFile {
                path,
                field,
                reason,
            } => PipelineError::ModelFile {
                path,
                reason: match field {
                    Some(f) => format!("field {f}: {reason}"),
                    None => reason,
                },
            },
            ChainError::Mismatch { path, reason } => PipelineError::Mismatch { path, reason },
            ChainError::Dsp { context, source } => PipelineError::Dsp { context, source },
            ChainError::Learn { context, source } => PipelineError::learn(context, source),
            ChainError::Features(e) => PipelineError::Features(e.to_string()),
            // `Model` and any later variant: the chain's message, whole.
            other => PipelineError::Data(other.to_string()),
        }
    }
}

/// Reserves room for `additional` more elements in `v`, or an [`PipelineError::OutOfMemory`]
/// saying what was being allocated (instead of aborting the process).
pub(crate) fn try_reserve<T>(
    v: &mut Vec<T>,
    additional: usize,
    what: impl FnOnce() -> String,
) -> Result<(), PipelineError> {
    wristemg_core::alloc::fallible(|| v.try_reserve_exact(additional)).map_err(|_| {
        PipelineError::OutOfMemory {
            what: what(),
            bytes: additional as u128 * std::mem::size_of::<T>() as u128,
        }
    })
}

/// A vector of `n` copies of `value`, allocated with [`try_reserve`].
pub(crate) fn try_filled<T: Clone>(
    n: usize,
    value: T,
    what: impl FnOnce() -> String,
) -> Result<Vec<T>, PipelineError> {
    let mut v = Vec::new();
    try_reserve(&mut v, n, what)?;
    v.resize(n, value);
    Ok(v)
}
