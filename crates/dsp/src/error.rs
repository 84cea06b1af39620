//! The crate's one error type.

use wristemg_core::CoreError;

/// Everything that can go wrong when building or running a stage of the signal chain.
///
/// Errors are raised once, when a stage is built or a batch helper is called with data of the
/// wrong shape; the per-sample `process` paths cannot fail.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum DspError {
    /// A parameter outside its valid range (order 0, factor 0, negative rate, ...).
    #[error("invalid {name} = {value}: expected {expected}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The value given, as text.
        value: String,
        /// What would have been accepted.
        expected: &'static str,
    },
    /// A cut-off frequency at or above the Nyquist frequency (or not above 0).
    #[error("cut-off {cutoff_hz} Hz must lie strictly between 0 and the Nyquist frequency {} Hz (fs {fs_hz} Hz)", fs_hz / 2.0)]
    CutoffOutOfRange {
        /// The cut-off asked for, Hz.
        cutoff_hz: f64,
        /// The sampling rate, Hz.
        fs_hz: f64,
    },
    /// Input with a channel count different from the one the stage was built for.
    #[error("{what}: expected {expected} channels, got {got}")]
    ChannelMismatch {
        /// The stage or input.
        what: &'static str,
        /// The channel count the stage was built for.
        expected: usize,
        /// The channel count given.
        got: usize,
    },
    /// A normalisation scale that is zero, negative or not finite.
    #[error(
        "normalisation scale of channel {channel} (0-based) is {value}: a positive finite value is needed (a silent or broken channel in the calibration data?)"
    )]
    BadScale {
        /// The channel, 0-based.
        channel: usize,
        /// The offending scale.
        value: f64,
    },
    /// A NaN or infinite value where finite numbers are required.
    #[error("{what}: value {value} at index {index} is not finite")]
    NonFinite {
        /// What was being read.
        what: &'static str,
        /// The element's index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Too few samples for the operation.
    #[error("{what}: {len} samples given, more than {needed} needed")]
    TooShort {
        /// The operation.
        what: &'static str,
        /// Samples given.
        len: usize,
        /// The minimum (exclusive).
        needed: usize,
    },
    /// A malformed second-order-section row.
    #[error("second-order section {section}: {problem}")]
    BadSection {
        /// The section's index.
        section: usize,
        /// What is wrong.
        problem: &'static str,
    },
    /// A problem building a core type.
    #[error(transparent)]
    Core(#[from] CoreError),
}
