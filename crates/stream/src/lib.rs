//! The real-time engine: sources -> models -> controller -> sinks, one sample at a time.
//!
//! **Contract.** Allocation happens only at construction ([`Engine::new`], the queues, the
//! [`LatencyStats`] histogram, the models' own buffers) and once at the start of
//! [`Engine::run`]; [`Engine::process_sample`] and the run loop allocate nothing per sample
//! (tested with a counting global allocator in `tests/alloc.rs`). Nothing in the engine thread
//! blocks: it pops samples from a bounded lock-free SPSC queue ([`rtrb`]), pushes records into
//! one such queue per sink, and counts a drop when a sink's queue is full; when its input queue
//! is empty it sleeps for a bounded [`EngineConfig::idle_sleep`] (100 µs by default) and runs the
//! watchdog. All I/O (reading, parsing, pacing, formatting, writing) happens in the source and
//! sink threads, which may block. Worst-case cost per sample is O(channels) for the checks plus
//! the models' own cost plus O(M) for the controller's vote over M predictions plus one push per
//! sink; with the mock model of `testing` (feature `testing`) that is well under a microsecond
//! (`benches/engine.rs`).
//!
//! Principal types: [`Sample`] (fixed size, `Copy`), [`SampleModel`] and [`ModelOutput`] (what a
//! fitted model does per sample), [`ChainModel`] (a trained `wristemg_chain::Model` as a
//! `SampleModel`; its hold / not-ready / force-unit conventions are in [`chain_model`]),
//! [`Engine`] and [`EngineConfig`], [`OutputRecord`],
//! [`LatencyStats`]; the sources in [`source`] ([`source::ReplaySource`],
//! [`source::ReaderSource`], [`source::UdpSource`], [`source::FnSource`]) and the sinks in
//! [`sink`] ([`sink::JsonLinesSink`], [`sink::CsvSink`], [`sink::UdpSink`]). The binary frame of
//! byte streams and UDP datagrams is in [`frame`] and `PROTOCOL.md`.
//!
//! Data flow:
//! ```text
//! source thread --SourceMsg--> [SPSC] --> Engine::run (engine thread)
//!   check finiteness, clipping, channel count -> GR model, FE model -> Controller::step
//!   --SinkMsg(OutputRecord)--> [SPSC per sink] --> sink thread (JSON lines, CSV, UDP)
//! ```
//! [`run_threads`] wires one source and any number of sinks to an engine, runs the engine on
//! a thread of its own and the safety monitor ([`safety`]) on the calling thread:
//!
//! ```
//! use std::sync::{Arc, atomic::AtomicBool};
//! use wristemg_control::{Controller, ControllerConfig, State};
//! use wristemg_stream::source::ReplaySource;
//! use wristemg_stream::testing::{CollectSink, MockModel, synthetic};
//! use wristemg_stream::{Engine, EngineConfig, Event, RunOptions, StopReason, run_threads};
//!
//! let ctl = Controller::new(ControllerConfig::default()).unwrap();
//! let model = MockModel::new(3, 20);
//! let mut engine = Engine::new(EngineConfig::default(), ctl, Some(Box::new(model)), None).unwrap();
//! engine.enable().unwrap();
//! // Two seconds of a 3-channel, 200 Hz stream, replayed as fast as the engine takes it.
//! let replay = ReplaySource::new(synthetic(400, 3, 200.0, 100), None);
//! let sink = CollectSink::default();
//! let records = sink.records.clone();
//! let stop = Arc::new(AtomicBool::new(false));
//! let (report, engine) =
//!     run_threads(engine, Box::new(replay), vec![Box::new(sink)], RunOptions::default(), stop)
//!         .unwrap();
//! assert_eq!(report.stop, StopReason::End);
//! assert_eq!(report.samples, 400);
//! let records = records.lock().unwrap();
//! assert_eq!(records.len(), 401); // every sample, then the end record
//! assert_eq!(records[400].event, Event::End);
//! assert_eq!(records[400].command.torque_nm, 0.0);
//! assert_eq!(engine.unwrap().controller().state(), State::Disabled);
//! ```
//!
//! # Conventions
//! - Times: `t_s` is the sample's own timestamp in seconds (from the source). The controller
//!   runs on that clock; between samples the engine extrapolates it with the wall clock
//!   (last `t_s` + time since that sample arrived) for the watchdog.
//! - EMG values are raw device units (Myo counts, -128..127); channels are numbered from 0.
//!   A sample is "clipped" when any `|x| >= clip_level` (127 by default).
//! - Force: `force_meas` is whatever the source measured (e.g. newtons); `force_est` is the
//!   model's estimate normalised to MVC (for a [`ChainModel`]: the FE output, in units of the
//!   training force's 95th percentile, times its force scale, default 1; see [`chain_model`]).
//! - Rates: the engine and the controller step once per *source* sample; a model that runs
//!   at a lower rate (the chain's 100 Hz from a 200 Hz source) repeats its last estimate on
//!   the samples it skips.
//! - Latency: nanoseconds from entering to leaving [`Engine::process_sample`], measured with
//!   [`std::time::Instant`].
//!
//! ```
//! use wristemg_control::{Controller, ControllerConfig};
//! use wristemg_stream::{Engine, EngineConfig, Sample, testing::MockModel};
//! let ctl = Controller::new(ControllerConfig::default()).unwrap();
//! let gr = MockModel::new(3, 20);
//! let mut engine = Engine::new(EngineConfig::default(), ctl, Some(Box::new(gr)), None).unwrap();
//! let rec = engine.process_sample(&Sample::new(0.0, 0, &[1.0, 2.0, 3.0], None).unwrap());
//! assert_eq!(rec.command.torque_nm, 0.0); // disabled until enabled
//! ```
#![deny(missing_docs)]
#![deny(missing_debug_implementations)]
#![forbid(unsafe_code)]

pub mod chain_model;
mod engine;
pub mod frame;
mod latency;
pub mod oom;
mod run;
pub mod safety;
pub mod sink;
pub mod snapshot;
pub mod source;
pub mod spec;
#[cfg(feature = "testing")]
pub mod testing;

pub use chain_model::{ChainModel, load_model};
pub use engine::{Engine, EngineConfig, RunReport, StopReason};
pub use ipnet::IpNet;
pub use latency::{LatencyStats, LatencySummary};
pub use run::{JOIN_WAIT, MAX_QUEUE, RunOptions, run_threads};
pub use snapshot::{Snapshot, SnapshotSlot};

use serde::Serialize;
use wristemg_control::{Command, ControlError, FaultReason};
use wristemg_core::Gesture;

/// The most EMG channels a [`Sample`] holds (the Myo Armband has 8).
pub const MAX_CHANNELS: usize = 8;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    /// More channels than a [`Sample`] holds, or none.
    #[error("{what}: {channels} channels, a sample holds 1..={max}", max = MAX_CHANNELS)]
    Channels {
        /// Where.
        what: String,
        /// The count given.
        channels: usize,
    },
    /// A malformed binary frame.
    #[error("bad frame: {message}")]
    Frame {
        /// What is wrong.
        message: String,
    },
    /// A malformed CSV line.
    #[error("{origin} line {line}: {message}")]
    Csv {
        /// The stream (e.g. `stdin`).
        origin: String,
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// A model file that cannot be used.
    #[error("model file {path}: {reason}")]
    Model {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// Inconsistent engine set-up.
    #[error("engine set-up: {0}")]
    Setup(String),
    /// An I/O error in a source or sink thread.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The controller refused (e.g. enable with a latched fault).
    #[error(transparent)]
    Control(#[from] ControlError),
    /// A source or sink thread panicked.
    #[error("{0} thread panicked")]
    Panicked(&'static str),
    /// A source or sink thread was still blocked (in a read or a write) at the end of the run.
    #[error("the {what} thread was still blocked {waited:?} after the run ended (left behind)")]
    Stuck {
        /// `source` or `sink`.
        what: &'static str,
        /// How long it was waited for.
        waited: std::time::Duration,
    },
}

impl StreamError {
    pub(crate) fn io(what: impl Into<String>, source: std::io::Error) -> Self {
        StreamError::Io {
            what: what.into(),
            source,
        }
    }
}

/// Waits at most `wait` for a thread to finish; false if it is still running then.
pub(crate) fn wait_finished<T>(h: &std::thread::JoinHandle<T>, wait: std::time::Duration) -> bool {
    let deadline = std::time::Instant::now() + wait;
    while !h.is_finished() {
        if std::time::Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    true
}

/// At most `max` characters of `s`, with `...` when cut: for echoing input in errors.
pub(crate) fn clip_text(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s.to_string(),
    }
}

/// One multichannel EMG sample: fixed size, `Copy`, no heap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Timestamp, s (the source's clock).
    pub t_s: f64,
    /// Sequence number from the source (gaps show lost samples).
    pub seq: u64,
    /// The EMG values; only the first `channels` are meaningful.
    pub emg: [f64; MAX_CHANNELS],
    /// Number of channels in `emg`.
    pub channels: u8,
    /// A measured force, if the source has one (its own unit).
    pub force: Option<f64>,
}

impl Sample {
    /// Builds a sample from a slice of 1..=8 channel values.
    pub fn new(t_s: f64, seq: u64, emg: &[f64], force: Option<f64>) -> Result<Self, StreamError> {
        if emg.is_empty() || emg.len() > MAX_CHANNELS {
            return Err(StreamError::Channels {
                what: "sample".into(),
                channels: emg.len(),
            });
        }
        let mut e = [0.0; MAX_CHANNELS];
        e[..emg.len()].copy_from_slice(emg);
        Ok(Self {
            t_s,
            seq,
            emg: e,
            channels: emg.len() as u8,
            force,
        })
    }

    /// The meaningful EMG values.
    pub fn emg(&self) -> &[f64] {
        &self.emg[..(self.channels as usize).min(MAX_CHANNELS)]
    }
}

/// What a source sends to the engine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SourceMsg {
    /// A sample.
    Sample(Sample),
    /// The source ended normally (replay finished, end frame, EOF).
    End,
    /// The source failed or lost its device: the controller faults with
    /// [`FaultReason::Disconnected`].
    Disconnected,
}

/// A model's per-sample output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelOutput {
    /// The predicted gesture (GR models); `None` if the model has no prediction.
    pub gesture: Option<Gesture>,
    /// The model's confidence in `gesture`, `[0, 1]` (e.g. KNN neighbour share).
    pub vote_share: f64,
    /// The force estimate normalised to MVC (FE models).
    pub force: Option<f64>,
    /// False until the model's analysis window has filled; outputs are ignored until then.
    pub ready: bool,
    /// The model found its own output unusable (a non-finite or out-of-range feature, PCA
    /// score or prediction): the engine latches [`FaultReason::ModelFault`].
    pub fault: bool,
}

/// A fitted model run one sample at a time.
///
/// Implementations allocate their buffers at construction: `process` is called on the engine
/// thread for every sample and must not allocate, block or panic.
pub trait SampleModel: Send {
    /// The number of raw EMG channels the model expects per sample; a sample with another count
    /// is not given to the model and faults the controller.
    fn channels(&self) -> usize;
    /// Consumes one sample (`emg.len() == self.channels()`) and writes the current estimate.
    fn process(&mut self, emg: &[f64], out: &mut ModelOutput);
    /// Forgets all history (called by [`Engine::reset`] after a fault); the next estimates
    /// are not ready until the model's window refills. The default does nothing (a model
    /// without history).
    fn reset(&mut self) {}
    /// The latest EMG envelope, for a live view ([`snapshot`]): the input channel of each
    /// value (0-based) and the values (raw EMG units). Must not allocate. The default has
    /// none (a model without an envelope stage).
    fn envelope(&self) -> (&[usize], &[f64]) {
        (&[], &[])
    }
}

/// Why an [`OutputRecord`] was emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Event {
    /// A processed sample.
    Sample,
    /// The watchdog fired between samples (no sample within `watchdog_ms`).
    Watchdog,
    /// The source ended; the controller was disabled (zero torque).
    End,
    /// The source disconnected; the controller faulted.
    Disconnected,
    /// The safety layer latched a fault between samples (a compute overrun, a failed sink,
    /// a stall seen by the monitor); zero torque.
    Safety,
}

/// One line of output: what the engine made of a sample (or of its absence).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputRecord {
    /// Why this record exists.
    pub event: Event,
    /// The sample's sequence number (the last sample's for other events).
    pub seq: u64,
    /// The sample's timestamp, s (the extrapolated clock for other events).
    pub t_s: f64,
    /// The GR model's raw prediction for this sample.
    pub gesture: Option<Gesture>,
    /// The GR model's confidence.
    pub vote_share: f64,
    /// The force estimate (normalised to MVC) given to the controller.
    pub force_est: Option<f64>,
    /// The source's measured force, passed through.
    pub force_meas: Option<f64>,
    /// The controller's command and state.
    pub command: Command,
    /// Processing time, ns (0 for non-sample events).
    pub latency_ns: u64,
}

impl OutputRecord {
    /// The flat, serialisable view used by the JSON and CSV sinks (field docs there).
    pub fn line(&self) -> OutputLine {
        OutputLine {
            event: self.event,
            seq: self.seq,
            t_s: self.t_s,
            gesture: self.gesture.map(Gesture::name),
            vote_share: self.vote_share,
            force_est: self.force_est,
            force_meas: self.force_meas,
            cmd_gesture: self.command.gesture.map(Gesture::name),
            cmd_vote_share: self.command.vote_share,
            dof: self.command.dof.map(|d| d.name()),
            direction: self.command.direction.map(|d| d.name()),
            torque_nm: self.command.torque_nm,
            state: self.command.state.name(),
            fault: self.command.state.fault().map(FaultReason::name),
            latency_ns: self.latency_ns,
        }
    }
}

/// The output format of every sink, one object per line (JSON) or row (CSV), fields in this
/// order. `null` (JSON) or an empty cell (CSV) means "none"; non-finite numbers print as
/// `null` in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutputLine {
    /// `sample`, `watchdog`, `end`, `disconnected` or `safety`.
    pub event: Event,
    /// Sample sequence number.
    pub seq: u64,
    /// Sample timestamp, s.
    pub t_s: f64,
    /// Raw GR prediction (snake-case gesture name).
    pub gesture: Option<&'static str>,
    /// GR model confidence, `[0, 1]`.
    pub vote_share: f64,
    /// Force estimate, fraction of MVC.
    pub force_est: Option<f64>,
    /// Measured force, source unit.
    pub force_meas: Option<f64>,
    /// Post-processed gesture (vote, rejection, hysteresis) the command acts on.
    pub cmd_gesture: Option<&'static str>,
    /// Share of the vote window of the voted gesture, `[0, 1]`.
    pub cmd_vote_share: f64,
    /// `flexion_extension`, `radial_ulnar` or `grasp`.
    pub dof: Option<&'static str>,
    /// `positive` or `negative`.
    pub direction: Option<&'static str>,
    /// Signed torque command, N·m.
    pub torque_nm: f64,
    /// `disabled`, `active` or `fault`.
    pub state: &'static str,
    /// Fault reason: `non_finite`, `saturated`, `channel_mismatch`, `stalled`, `disconnected`,
    /// `out_of_range`, `bad_timestamps`, `model_fault`, `overrun`, `sink_failed`,
    /// `out_of_memory`.
    pub fault: Option<&'static str>,
    /// Processing latency, ns.
    pub latency_ns: u64,
}

/// The CSV header matching [`OutputLine`].
pub const CSV_HEADER: &str = "event,seq,t_s,gesture,vote_share,force_est,force_meas,cmd_gesture,\
cmd_vote_share,dof,direction,torque_nm,state,fault,latency_ns";

/// What the engine sends to a sink.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SinkMsg {
    /// A record to write.
    Record(OutputRecord),
    /// No more records: flush and stop.
    End,
}
