//! The signal-processing steps of the wristemg chain (paper section 3.1), streaming-first.
//!
//! Principal types, in the order a sample meets them:
//!
//! ```text
//! raw EMG (Myo counts, 200 Hz)
//!   -> Decimator (keep every 2nd sample: 100 Hz)
//!   -> Envelope  (|x|, then a causal Butterworth low-pass: butterworth_lowpass -> Sos -> SosFilter)
//!   -> Normaliser (divide channel c by its scale, the 95th percentile of calibration envelopes)
//!   -> window features (crate wristemg-features)
//! ```
//!
//! Every stage is an object with a per-sample (or per-frame) `process` that allocates nothing:
//! memory is taken when the stage is built, and parameters are validated then (cut-off at or
//! above Nyquist, order 0, factor 0, a zero scale -> [`DspError`]). The frame-to-frame stages
//! implement [`FrameStage`], whose one batch method over a whole
//! [`Signals`](wristemg_core::Signals) simply loops over the per-sample path, so offline
//! analysis and the real-time engine share one implementation and give identical numbers. Offline-only tools are marked as such: [`filtfilt`] (zero phase, needs
//! the whole signal), [`percentile`], [`detect_active_segments`] (onset detection for labelling
//! protocol recordings).
//!
//! ```
//! use wristemg_core::Signals;
//! use wristemg_dsp::{decimate, Envelope, Normaliser};
//! let raw = Signals::new(2, (0..400).map(|i| ((i * 7) % 11) as f64 - 5.0).collect()).unwrap();
//! let x100 = decimate(&raw, 2).unwrap();                       // 200 -> 100 Hz
//! let env = Envelope::butterworth(4, 5.0, 100.0, 2).unwrap().process_signals(&x100).unwrap();
//! let norm = Normaliser::from_calibration(&[&env], 95.0).unwrap();
//! let z = norm.process_signals(&env).unwrap();
//! assert_eq!(z.len(), 100);
//! ```
//!
//! # Conventions
//! - Samples are `f64` in the input's units (Myo counts); envelopes keep those units,
//!   normalised signals are dimensionless (1.0 = the calibration's 95th percentile).
//! - Frames are one sample of all channels, channels in the recording's order (0-based in
//!   code). Multichannel signals are sample-major, as in `wristemg_core::Signals`.
//! - Frequencies are in Hz and always come with the sampling rate they refer to
//!   (`cutoff_hz`, `fs_hz`).
//! - Filters run causally from a zero state (scipy's `sosfilt` without `zi`): output sample
//!   `i` depends on inputs `0..=i` only. Down-sampling keeps input indices `0, f, 2f, ...`.
//! - Second-order sections use scipy's row layout `[b0, b1, b2, a0, a1, a2]`.
#![deny(missing_docs)]

mod butter;
mod decimate;
mod envelope;
mod error;
mod normalise;
mod onset;
mod sos;
mod stage;

pub use butter::butterworth_lowpass;
pub use decimate::{Decimator, decimate, decimate_recording};
pub use envelope::{Envelope, envelope, rectify, rectify_frame};
pub use error::DspError;
pub use normalise::{Normaliser, percentile, percentile_in_place};
pub use onset::{OnsetParams, Segment, activity, detect_active_segments};
pub use sos::{Section, Sos, SosFilter, filtfilt, filtfilt_padlen, filtfilt_signals};
pub use stage::FrameStage;
