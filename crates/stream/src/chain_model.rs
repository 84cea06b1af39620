//! [`ChainModel`]: a trained pipeline model ([`wristemg_chain::Model`]) run by the engine.
//!
//! The adapter wraps the pipeline's [`OnlineChain`] (pick channels -> down-sample -> envelope
//! -> window features -> standardise -> PCA -> KNN or regression tree -> causal 1 Hz
//! low-pass for force) behind [`SampleModel`]. It adds three conventions, all chosen so that the
//! controller sees one well-defined input per raw sample:
//!
//! - **Down-sampling: hold.** The chain runs at the model's rate (100 Hz); with a 200 Hz
//!   source it keeps every second sample and returns `kept = false` for the others. On such a
//!   sample the adapter writes the *last* estimate again, and the engine still steps the
//!   controller. The controller therefore runs at the source rate, which keeps its per-sample
//!   health checks (NaN, clipping, channel count), its watchdog and its slew limit
//!   (`slew_rate_nm_per_s / sample_rate_hz` per step) on the raw sample clock; the price is
//!   that each 100 Hz prediction fills two of the M vote slots (a vote window of M samples
//!   spans M / 200 s of input either way).
//! - **Not ready = no command.** Until the feature window is full (and after
//!   [`ChainModel::reset`]) the estimate has `ready = false`; the engine then gives the
//!   controller no gesture and no force, which it treats as a rejection (no movement, zero
//!   torque).
//! - **Force units.** An FE model's output is in units of the training force's 95th
//!   percentile above its minimum (the pipeline's convention). The controller wants a
//!   fraction of MVC. The adapter reports `max(0, output * force_scale)`: with the default
//!   `force_scale = 1` the training recordings' 95th-percentile force is taken as MVC, which
//!   is what it approximates when the training task spans the subject's range up to a maximal
//!   effort (the grip-force protocol's "highest force" squeeze, the simulator's step-force task
//!   up to the subject's maximum). Set the scale to `p95 / MVC` when the two are known to
//!   differ. The negative part is clipped because a force below the relaxed level cannot drive
//!   the exoskeleton backwards; the causal low-pass can undershoot zero after a release.
//!
//! Nothing here allocates after [`ChainModel::new`]; the chain's `OnlineChain::push` is
//! allocation-free (tested with real models in `tests/chain.rs`).

use crate::{MAX_CHANNELS, ModelOutput, SampleModel, StreamError};
use std::path::Path;
use wristemg_chain::{Model, OnlineChain, Task};
use wristemg_core::Gesture;

/// Reads a model file: [`Model::load`] (format tag, version and channel checks), with its
/// error as a [`StreamError`]. `Model::load` parses the file as a stream, so an 8-channel KNN
/// model of 28 256 points x 35 dimensions (a 20 MB file) loads near its own size in memory.
pub fn load_model(path: &Path) -> Result<Model, StreamError> {
    Model::load(path).map_err(|e| StreamError::Model {
        path: path.display().to_string(),
        reason: match e {
            wristemg_chain::ChainError::ModelFile {
                field: Some(field),
                reason,
                ..
            } => format!("field {field}: {reason}"),
            wristemg_chain::ChainError::ModelFile { reason, .. } => reason,
            other => other.to_string(),
        },
    })
}

/// A trained GR or FE model as a [`SampleModel`]. See the module docs for its conventions.
pub struct ChainModel {
    chain: OnlineChain,
    task: Task,
    channels: usize,
    force_scale: f64,
    current: ModelOutput,
    last: wristemg_chain::Estimate,
}

impl std::fmt::Debug for ChainModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChainModel")
            .field("task", &self.task)
            .field("channels", &self.channels)
            .field("force_scale", &self.force_scale)
            .finish_non_exhaustive()
    }
}

impl ChainModel {
    /// Builds the chain for a source at `input_rate_hz` (Hz) delivering the model's own
    /// channel count ([`Model::input_channels`]). A source with another count is caught per
    /// sample by the engine (a `channel_mismatch` fault), not here.
    pub fn new(model: Model, input_rate_hz: f64) -> Result<Self, StreamError> {
        if !(input_rate_hz.is_finite() && input_rate_hz > 0.0) {
            return Err(StreamError::Setup(format!(
                "input rate {input_rate_hz} Hz: expected a positive rate"
            )));
        }
        let channels = model.input_channels;
        if channels == 0 || channels > MAX_CHANNELS {
            return Err(StreamError::Channels {
                what: format!("{} model", model.task.name()),
                channels,
            });
        }
        let task = model.task;
        let chain = OnlineChain::new(model, input_rate_hz, channels)
            .map_err(|e| StreamError::Setup(format!("{} model: {e}", task.name())))?;
        Ok(Self {
            chain,
            task,
            channels,
            force_scale: 1.0,
            current: ModelOutput::default(),
            last: wristemg_chain::Estimate::default(),
        })
    }

    /// Sets the factor from the model's force unit (training 95th percentile) to a fraction
    /// of MVC (default 1; see the module docs). Must be finite and > 0.
    pub fn with_force_scale(mut self, force_scale: f64) -> Result<Self, StreamError> {
        if !(force_scale.is_finite() && force_scale > 0.0) {
            return Err(StreamError::Setup(format!(
                "force scale {force_scale}: expected a finite factor > 0"
            )));
        }
        self.force_scale = force_scale;
        Ok(self)
    }

    /// The largest |EMG| the model's input can have (the full scale of the EMG unit it was
    /// trained on: 128 for Myo counts), or `None` for an unknown unit.
    pub fn input_limit(&self) -> Option<f64> {
        self.chain.model().emg_unit.full_scale()
    }

    /// GR or FE.
    pub fn task(&self) -> Task {
        self.task
    }

    /// The factor from model force units to a fraction of MVC.
    pub fn force_scale(&self) -> f64 {
        self.force_scale
    }

    /// The wrapped chain (its model, its last features).
    pub fn chain(&self) -> &OnlineChain {
        &self.chain
    }

    /// The features of the last full window (the chain's, before standardising).
    pub fn features(&self) -> &[f64] {
        self.chain.features()
    }

    /// The chain's raw output for the last sample it kept (pipeline units).
    pub fn last_chain_estimate(&self) -> &wristemg_chain::Estimate {
        &self.last
    }

    /// Forgets all history: the next estimates are not ready until the window refills.
    pub fn reset(&mut self) {
        self.chain.reset();
        self.current = ModelOutput::default();
        self.last = wristemg_chain::Estimate::default();
    }

    /// Maps the chain's output to the engine's [`ModelOutput`].
    fn map(&self, e: &wristemg_chain::Estimate) -> ModelOutput {
        if e.fault.is_some() {
            // A stage produced something unusable: no gesture, no force, and the engine
            // latches a model fault.
            return ModelOutput {
                ready: true,
                fault: true,
                ..ModelOutput::default()
            };
        }
        if !e.ready {
            return ModelOutput::default();
        }
        let gesture = e.class.and_then(Gesture::from_code);
        ModelOutput {
            gesture,
            vote_share: if gesture.is_some() { e.share } else { 0.0 },
            // `max` would turn a NaN into 0; keep it so that the controller faults on it.
            force: e.force.map(|f| {
                let v = f * self.force_scale;
                if v < 0.0 { 0.0 } else { v }
            }),
            ready: true,
            fault: false,
        }
    }
}

impl SampleModel for ChainModel {
    fn channels(&self) -> usize {
        self.channels
    }

    fn process(&mut self, emg: &[f64], out: &mut ModelOutput) {
        debug_assert_eq!(emg.len(), self.channels);
        let e = self.chain.push(emg);
        if e.kept || e.fault.is_some() {
            self.last = e;
            self.current = self.map(&e);
        }
        // A dropped sample repeats the last estimate (hold; see the module docs).
        *out = self.current;
    }

    fn reset(&mut self) {
        ChainModel::reset(self);
    }

    fn envelope(&self) -> (&[usize], &[f64]) {
        (&self.chain.model().fitted.channels, self.chain.envelope())
    }
}
