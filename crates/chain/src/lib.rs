//! The per-sample chain: what a trained model is and how it runs, one raw sample at a time.
//!
//! This crate holds everything the real-time engine needs from training and nothing it does
//! not: the chain's settings ([`ChainConfig`], [`ChainConfig::reference`] and
//! [`ChainConfig::validate`]), the model file ([`Model`]: a [`Fitted`] with its settings,
//! [`Task`], [`ModelHead`], [`TrainingSummary`]; [`Model::save`], [`Model::load`],
//! [`Model::check`] and the SHA-256 checksum), the per-sample chain ([`OnlineChain`],
//! [`FeatureStage`], [`Estimate`], [`ChainFault`]), the down-sampling factor
//! ([`decimation_factor`]), and one error type, [`ChainError`], whose variants name the
//! setting, the file and field, or the recording at fault.
//!
//! The offline side (`wristemg-pipeline`: study, `train`, `predict`) builds on it, and so does
//! the engine (`wristemg-stream`), which therefore needs no study code, no thread pool, no
//! file readers and no simulator. The crates below it are the stages themselves: `dsp`
//! (decimator, envelope, filters), `features` (window features) and `learn` (standardiser,
//! PCA, KNN, regression tree), `learn` without its `parallel` feature.
//!
//! # Data flow
//!
//! ```text
//! training (wristemg-pipeline) -> Fitted::fit -> Model::new -> Model::save -> file.json
//! file.json -> Model::load (format, version, shapes, ranges, checksum) -> Model
//! Model -> OnlineChain::new(model, input rate, input channels)
//! raw frame (all channels) -> OnlineChain::push:
//!   pick channels -> keep every n-th sample (decimation_factor) -> |x|, Butterworth envelope
//!   -> FeatureStage (divide by the channel's scale, sliding window features)
//!   -> standardise -> PCA -> KNN (GR) | regression tree -> causal force low-pass (FE)
//!   -> Estimate (class and vote share, or force; or the stage that failed its check)
//! ```
//!
//! Training runs the same [`FeatureStage`] over envelopes from the same filters, so offline
//! features and on-line features are the same numbers (the pipeline's and the stream's tests
//! compare them).
//!
//! # The `push` contract
//! [`OnlineChain::new`] allocates every buffer the chain will use (the selected channels, the
//! envelope state, the feature window, the standardised and PCA vectors, the KNN's search
//! scratch, the force filter). After that [`OnlineChain::push`] allocates nothing, takes no
//! lock, does no I/O and never panics, so it can run on a real-time thread; the engine's
//! allocation-counting test (`wristemg-stream`, `tests/alloc_chain.rs`) holds it to that with
//! real models. Every stage's output is checked, and a failed check is reported in
//! [`Estimate::fault`] rather than passed on (see [`online`]).
//!
//! # Conventions
//! - Channels are 0-based in code and 1-based in messages.
//! - The chain runs at [`PreprocessConfig::target_rate_hz`] (100 Hz by default); inputs at an
//!   integer multiple of it are down-sampled by keeping every n-th sample from index 0.
//! - GR classes are the Myo data set's codes ([`wristemg_core::Gesture::code`]).
//! - FE outputs are in units of the training force's 95th percentile above its minimum.
#![deny(missing_docs)]

pub mod calibration;
pub mod config;
mod error;
pub mod model;
pub mod online;

pub use config::{
    ChainConfig, Classifier, FeatureConfig, FeatureSet, FilterMode, ModelConfig, NormSource,
    Pipeline, PreprocessConfig, Regressor, Signal, decimation_factor,
};
pub use error::ChainError;
pub use model::{Adaptation, Fitted, Model, ModelHead, Target, Task, TrainingSummary};
pub use online::{ChainFault, Estimate, FeatureStage, OnlineChain, SCORE_LIMIT, feature_spec};
