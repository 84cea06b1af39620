//! The paper's offline chain end to end, and the one per-sample chain that training,
//! prediction and the real-time engine share.
//!
//! Data flow (Pitzalis et al., sections 3-4):
//!
//! ```text
//! path -> ReadSpec (reader, then protocol or onset labels) -> Dataset
//!   -> prepare (keep every 2nd sample to 100 Hz, |x|, 5 Hz Butterworth) -> StudyData
//!   -> per fold: normalisation constants (95th percentile of MVC or training envelopes)
//!   -> mRMR channel ranking -> FeatureStage (window features) -> Fitted (standardise, PCA 95 %,
//!      KNN k = 10 | regression tree min leaf 10) -> metrics (accuracy | RMSE, MdAPE after a
//!      1 Hz low-pass)
//! Model (a Fitted plus settings) -> OnlineChain::push(raw frame) -> Estimate
//! ```
//!
//! Principal types: [`ReadSpec`] (how every command reads recordings), [`StudyData`]
//! (module `dataset`), [`steps`] (ranking and features shared by study and training),
//! [`run_study`] / [`StudyResult`] (keyed by [`ChannelSet`]), [`train()`] and
//! [`predict_recording`]. The per-sample chain they build on lives in `wristemg-chain` and is
//! re-exported here under its former paths ([`chain`], [`config`], [`model`] and the crate
//! root): [`ChainConfig`] (every setting; [`ChainConfig::reference`] is the reference
//! implementation's), [`Model`] (the model file), [`OnlineChain`] (per-sample,
//! allocation-free), [`ChainError`] (converted into [`PipelineError`]).
//!
//! # Conventions
//! - Channels are 0-based in code and 1-based in [`StudyResult`] rankings and labels.
//! - The chain runs at 100 Hz; positions of instances are sample indices at that rate.
//! - An instance is stamped at its window's last sample (a causal window).
//! - GR classes are the Myo data set's codes ([`wristemg_core::Gesture::code`]).
//! - FE targets and outputs are in units of the training force's 95th percentile above its
//!   minimum (0 = no force, 1 = the 95th percentile).
//!
//! # Example: train, save, load, and run the per-sample chain
//!
//! Models trained on a simulated subject (the same path as `wristemg train`), one written to
//! a model file and read back, then one of that subject's recordings pushed through the
//! chain a raw sample at a time, as the real-time engine does:
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use wristemg_pipeline::{Model, OnlineChain, Task, sim_models};
//! let (gr, _fe, recordings) = sim_models(3, 7)?;
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("gr.json");
//! gr.save(&path)?;
//! let model = Model::load(&path)?; // format, version, every shape and the checksum checked
//! assert_eq!(model.task, Task::Gr);
//! let rec = &recordings[0];
//! let mut chain = OnlineChain::new(model, rec.rate_hz, rec.channels())?;
//! let mut predictions = 0;
//! for frame in rec.emg.rows() {
//!     let e = chain.push(frame); // allocates nothing
//!     assert!(e.fault.is_none());
//!     if e.ready && e.kept {
//!         assert!(e.class.is_some() && e.share > 0.0);
//!         predictions += 1;
//!     }
//! }
//! // 200 Hz in, 100 Hz chain: one prediction per kept sample once the window is full.
//! assert!(predictions > rec.len() / 2 - 20);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

pub mod adapt;
pub mod chain;
pub mod config;
pub mod dataset;
mod error;
pub mod labels;
pub mod model;
pub mod prepare;
pub mod read;
pub mod simulated;
pub mod steps;
pub mod study;
pub mod train;

pub use dataset::{Selection, StudyData};
pub use error::PipelineError;
pub use read::{LabelChoice, ReadError, ReadSpec};
pub use simulated::sim_models;
pub use study::{
    ChannelList, ChannelSet, FeatureCache, Metric, NoProgress, Progress, SchemeName, SchemeSpec,
    StudyOptions, StudyResult, TransferSpec, UserCalibration, merge_for_transfer, run_study,
    run_study_with_cache, run_study_with_progress,
};
pub use train::{PredictionRow, TrainOptions, predict_recording, train, train_with_progress};
pub use wristemg_chain::{
    ChainConfig, ChainError, ChainFault, Estimate, FeatureConfig, FeatureStage, FilterMode, Fitted,
    Model, ModelConfig, ModelHead, NormSource, OnlineChain, PreprocessConfig, SCORE_LIMIT, Task,
    TrainingSummary,
};

/// Starts rayon's global pool of worker threads (over which studies and fits share out their
/// work) unless it is running already. Starting a thread maps its stack, which can fail under
/// an address-space limit; the first parallel call would then panic inside rayon. Called first,
/// the failure is this error instead (`out of memory: could not start ...`).
pub fn start_worker_threads() -> Result<(), PipelineError> {
    match rayon::ThreadPoolBuilder::new().build_global() {
        Err(e) if std::error::Error::source(&e).is_some() => Err(PipelineError::Data(format!(
            "out of memory: could not start the worker threads ({e}; free memory, raise the \
             limit, or set RAYON_NUM_THREADS to fewer threads)"
        ))),
        // Ok, or the pool was started already.
        _ => Ok(()),
    }
}
