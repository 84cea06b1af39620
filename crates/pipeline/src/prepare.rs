//! Per-recording preparation for the offline study: down-sampling, envelope, labels and
//! force at the chain's rate. Done once per recording; every fold reuses it.

use crate::config::{FilterMode, PreprocessConfig, Signal};
use crate::error::PipelineError;
use std::sync::Arc;
use wristemg_core::{Gesture, Recording, Signals};
use wristemg_dsp::{Envelope, butterworth_lowpass, decimate, filtfilt_signals};

pub use wristemg_chain::decimation_factor;

/// One recording ready for feature extraction.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Index of the recording in its data set.
    pub index: usize,
    /// Subject id.
    pub subject: Arc<str>,
    /// Session id.
    pub session: Arc<str>,
    /// Task.
    pub task: Arc<str>,
    /// Cycle, if known.
    pub cycle: Option<u32>,
    /// The rate of `envelope`, Hz.
    pub rate_hz: f64,
    /// The rectified, low-passed EMG (not normalised), all channels, at `rate_hz`; for the
    /// raw-signal pipelines ([`Signal::Raw`]) the down-sampled raw EMG itself.
    pub envelope: Signals,
    /// Gesture class code at each sample (None = unlabelled).
    pub gesture: Vec<Option<u8>>,
    /// The first force channel at each sample, as recorded.
    pub force: Option<Vec<f64>>,
}

impl Prepared {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.envelope.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.envelope.is_empty()
    }
}

/// The zero-phase envelope of `x` (sampled at `rate_hz`): |x|, then the configured
/// Butterworth low-pass (`cfg.envelope_order`, `cfg.envelope_cutoff_hz`) run forward and
/// backward, so that nothing is delayed. Offline only: it looks into the future. Used by
/// [`prepare`] with `FilterMode::ZeroPhase` and by the onset labels
/// ([`crate::labels::relabel_onset`]). `what` names the recording in errors.
pub fn zero_phase_envelope(
    x: &Signals,
    rate_hz: f64,
    cfg: &PreprocessConfig,
    what: &str,
) -> Result<Signals, PipelineError> {
    let sos = butterworth_lowpass(cfg.envelope_order, cfg.envelope_cutoff_hz, rate_hz)
        .map_err(|e| PipelineError::dsp(what, e))?;
    let rect = Signals::new(x.channels, x.data.iter().map(|v| v.abs()).collect())?;
    filtfilt_signals(&sos, &rect).map_err(|e| PipelineError::dsp(what, e))
}

/// Prepares one recording: keeps every n-th sample (and label, force value) to reach the
/// chain's rate, then rectifies and low-passes each channel (causal from a zero state, or
/// forward-backward when asked).
pub fn prepare(
    index: usize,
    rec: &Recording,
    cfg: &PreprocessConfig,
) -> Result<Prepared, PipelineError> {
    let src = rec.meta.source.display().to_string();
    let factor = decimation_factor(rec.rate_hz, cfg.target_rate_hz);
    let x = decimate(&rec.emg, factor).map_err(|e| PipelineError::dsp(&src, e))?;
    let rate = rec.rate_hz / factor as f64;
    let envelope = match (cfg.signal, cfg.filter) {
        // The raw-signal pipelines: the features see the samples as they are.
        (Signal::Raw, _) => x,
        (Signal::Envelope, FilterMode::Causal) => {
            let mut env =
                Envelope::butterworth(cfg.envelope_order, cfg.envelope_cutoff_hz, rate, x.channels)
                    .map_err(|e| PipelineError::dsp(&src, e))?;
            env.process_signals(&x)
                .map_err(|e| PipelineError::dsp(&src, e))?
        }
        (Signal::Envelope, FilterMode::ZeroPhase) => zero_phase_envelope(&x, rate, cfg, &src)?,
    };
    let n = envelope.len();
    let gesture = match &rec.labels.gesture {
        Some(g) => (0..n).map(|i| g[i * factor].map(Gesture::code)).collect(),
        None => vec![None; n],
    };
    let force = rec
        .primary_force()
        .map(|f| (0..n).map(|i| f.values[i * factor]).collect());
    Ok(Prepared {
        index,
        subject: rec.meta.subject.as_str().into(),
        session: rec.meta.session.as_str().into(),
        task: rec.meta.task.as_str().into(),
        cycle: rec.meta.cycle,
        rate_hz: rate,
        envelope,
        gesture,
        force,
    })
}
