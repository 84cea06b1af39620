//! Down-sampling by keeping every `factor`-th sample.

use crate::DspError;
use wristemg_core::{Recording, Signals};

/// Streaming down-sampler: says, for each incoming sample, whether it is kept.
///
/// Samples `0, factor, 2 factor, ...` are kept (the first sample always is), which is how the
/// golden vectors take the 200 Hz Myo stream to 100 Hz (factor 2). No anti-alias filter is
/// applied: the paper's acquisition system simply keeps every second sample, and the envelope
/// low-pass comes after rectification anyway.
/// ```
/// use wristemg_dsp::Decimator;
/// let mut d = Decimator::new(2).unwrap();
/// let kept: Vec<bool> = (0..5).map(|_| d.keep()).collect();
/// assert_eq!(kept, [true, false, true, false, true]);
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decimator {
    factor: usize,
    phase: usize,
}

impl Decimator {
    /// A decimator by `factor` (1 keeps everything). Errors when `factor == 0`.
    pub fn new(factor: usize) -> Result<Self, DspError> {
        if factor == 0 {
            return Err(DspError::InvalidParameter {
                name: "factor",
                value: "0".into(),
                expected: "a decimation factor of at least 1",
            });
        }
        Ok(Self { factor, phase: 0 })
    }

    /// The factor.
    pub fn factor(&self) -> usize {
        self.factor
    }

    /// Call once per input sample: true when this sample is kept.
    #[inline]
    pub fn keep(&mut self) -> bool {
        let k = self.phase == 0;
        self.phase += 1;
        if self.phase == self.factor {
            self.phase = 0;
        }
        k
    }

    /// The next sample is treated as index 0 again.
    pub fn reset(&mut self) {
        self.phase = 0;
    }
}

/// Batch helper: keeps samples `0, factor, 2 factor, ...` of a signal (via [`Decimator::keep`]).
pub fn decimate(input: &Signals, factor: usize) -> Result<Signals, DspError> {
    let mut d = Decimator::new(factor)?;
    let mut data = Vec::with_capacity(input.data.len() / factor + input.channels);
    for row in input.rows() {
        if d.keep() {
            data.extend_from_slice(row);
        }
    }
    Ok(Signals::new(input.channels, data)?)
}

fn keep_every<T: Clone>(v: &[T], factor: usize) -> Vec<T> {
    v.iter().step_by(factor).cloned().collect()
}

/// Down-samples a whole recording: EMG, timestamps, force, IMU and labels keep the same
/// samples, and `rate_hz` is divided by `factor`. Metadata and quirks are carried over.
pub fn decimate_recording(rec: &Recording, factor: usize) -> Result<Recording, DspError> {
    let mut out = rec.clone();
    out.emg = decimate(&rec.emg, factor)?;
    out.rate_hz = rec.rate_hz / factor as f64;
    out.time_s = rec.time_s.as_ref().map(|t| keep_every(t, factor));
    for f in out.force.iter_mut() {
        f.values = keep_every(&f.values, factor);
    }
    if let Some(imu) = out.imu.as_mut() {
        imu.signals = decimate(&imu.signals, factor)?;
    }
    out.labels.gesture = rec.labels.gesture.as_ref().map(|g| keep_every(g, factor));
    out.labels.phase = rec.labels.phase.as_ref().map(|p| keep_every(p, factor));
    Ok(out)
}
