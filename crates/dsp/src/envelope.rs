//! Rectification and the linear envelope (|x| followed by a causal low-pass).

use crate::{DspError, FrameStage, Sos, SosFilter, butterworth_lowpass};
use wristemg_core::Signals;

/// Full-wave rectification, the first step of the paper's pre-treatment (section 3.1:
/// "signals are rectified by converting data to absolute values").
/// ```
/// assert_eq!(wristemg_dsp::rectify(-3.0), 3.0);
/// ```
#[inline]
pub fn rectify(x: f64) -> f64 {
    x.abs()
}

/// Rectifies a frame into a caller buffer: `out[c] = |input[c]|`.
///
/// # Panics
/// If the slices differ in length.
#[inline]
pub fn rectify_frame(input: &[f64], out: &mut [f64]) {
    assert_eq!(
        input.len(),
        out.len(),
        "rectify_frame: slices differ in length"
    );
    for (x, y) in input.iter().zip(out.iter_mut()) {
        *y = x.abs();
    }
}

/// The linear envelope per channel: `|x|`, then a low-pass cascade run causally from a zero
/// state. Frame in, frame out; nothing allocates after construction.
///
/// The paper (section 3.1) uses a 5 Hz low-pass; [`Envelope::butterworth`] builds the 4th-order
/// Butterworth the golden vectors use (order, cut-off and rate are the caller's choice).
/// ```
/// use wristemg_dsp::Envelope;
/// let mut env = Envelope::butterworth(4, 5.0, 100.0, 2).unwrap();
/// let mut out = [0.0; 2];
/// for _ in 0..500 { env.process_frame(&[-2.0, 3.0], &mut out); }
/// assert!((out[0] - 2.0).abs() < 1e-9 && (out[1] - 3.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    filter: SosFilter,
}

impl Envelope {
    /// An envelope stage with the given low-pass for `channels` channels.
    pub fn new(sos: Sos, channels: usize) -> Result<Self, DspError> {
        Ok(Self {
            filter: SosFilter::new(sos, channels)?,
        })
    }

    /// An envelope stage with a Butterworth low-pass (see [`butterworth_lowpass`]).
    pub fn butterworth(
        order: usize,
        cutoff_hz: f64,
        fs_hz: f64,
        channels: usize,
    ) -> Result<Self, DspError> {
        Self::new(butterworth_lowpass(order, cutoff_hz, fs_hz)?, channels)
    }

    /// The channel count.
    pub fn channels(&self) -> usize {
        self.filter.channels()
    }

    /// The low-pass coefficients.
    pub fn sos(&self) -> &Sos {
        self.filter.sos()
    }

    /// Back to the zero state.
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// One sample of channel 0.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        self.filter.process(x.abs())
    }

    /// One frame: `out[c]` = envelope of channel `c` after `input[c]`.
    ///
    /// # Panics
    /// If `input` or `out` is shorter than `channels()`.
    #[inline]
    pub fn process_frame(&mut self, input: &[f64], out: &mut [f64]) {
        debug_assert_eq!(input.len(), self.channels());
        for c in 0..self.channels() {
            out[c] = self.filter.process_channel(c, input[c].abs());
        }
    }

    /// Batch helper: the envelope of a whole signal through [`Envelope::process_frame`],
    /// continuing from the current state (call [`Envelope::reset`] between recordings). The
    /// loop is [`FrameStage::process_signals`]'s.
    pub fn process_signals(&mut self, input: &Signals) -> Result<Signals, DspError> {
        FrameStage::process_signals(self, input)
    }
}

crate::stage::frame_stage_from_inherent!(Envelope, "Envelope::process_signals");

/// The envelope of one recording from a zero state (a fresh [`Envelope`] per call).
pub fn envelope(sos: &Sos, input: &Signals) -> Result<Signals, DspError> {
    Envelope::new(sos.clone(), input.channels)?.process_signals(input)
}
