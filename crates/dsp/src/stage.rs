//! The per-sample stage interface shared by the chain's stages.

use crate::DspError;
use wristemg_core::Signals;

/// A stage that maps one frame (one sample of every channel) to one frame of the same width,
/// without allocating: [`crate::Envelope`], [`crate::Normaliser`] and [`crate::SosFilter`].
///
/// The batch method [`FrameStage::process_signals`] is written once here, as a loop over
/// [`FrameStage::process_frame`], so the offline path and the real-time path of every stage
/// are the same code and give the same numbers.
/// ```
/// use wristemg_core::Signals;
/// use wristemg_dsp::{Envelope, FrameStage, Normaliser};
/// let x = Signals::new(2, vec![1.0, -2.0, 3.0, -4.0]).unwrap();
/// let mut norm = Normaliser::from_scales(vec![2.0, 4.0]).unwrap();
/// assert_eq!(FrameStage::process_signals(&mut norm, &x).unwrap().data, [0.5, -0.5, 1.5, -1.0]);
/// let mut env = Envelope::butterworth(2, 5.0, 100.0, 2).unwrap();
/// assert_eq!(env.process_signals(&x).unwrap().len(), 2);
/// ```
pub trait FrameStage {
    /// What a channel-count error names (the stage's batch method, for example
    /// `"Envelope::process_signals"`).
    const NAME: &'static str;

    /// The channel count the stage was built for (the width of its frames).
    fn channels(&self) -> usize;

    /// One frame: `out[c]` from `input[c]` (and the stage's state).
    ///
    /// # Panics
    /// If `input` or `out` is shorter than [`FrameStage::channels`].
    fn process_frame(&mut self, input: &[f64], out: &mut [f64]);

    /// A whole signal, frame by frame through [`FrameStage::process_frame`], continuing from
    /// the current state. Errors when `input` has another channel count than the stage.
    fn process_signals(&mut self, input: &Signals) -> Result<Signals, DspError> {
        let k = self.channels();
        if input.channels != k {
            return Err(DspError::ChannelMismatch {
                what: Self::NAME,
                expected: k,
                got: input.channels,
            });
        }
        let mut data = vec![0.0; input.data.len()];
        for (x, y) in input.data.chunks_exact(k).zip(data.chunks_exact_mut(k)) {
            self.process_frame(x, y);
        }
        Ok(Signals::new(k, data)?)
    }
}

/// `impl FrameStage for $ty` from the type's inherent `channels` and `process_frame` (the
/// stages keep those inherent so that callers need not import the trait).
macro_rules! frame_stage_from_inherent {
    ($ty:ty, $name:literal) => {
        impl $crate::FrameStage for $ty {
            const NAME: &'static str = $name;

            fn channels(&self) -> usize {
                <$ty>::channels(self)
            }

            #[inline]
            fn process_frame(&mut self, input: &[f64], out: &mut [f64]) {
                <$ty>::process_frame(self, input, out)
            }
        }
    };
}
pub(crate) use frame_stage_from_inherent;
