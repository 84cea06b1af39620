//! Percentiles and per-channel amplitude normalisation.

use crate::{DspError, FrameStage};
use wristemg_core::Signals;

/// The `q`-th percentile (0..=100) of `values`, linear interpolation between order statistics
/// (numpy's default `method='linear'`): with the values sorted, the virtual index is
/// `(n - 1) q / 100` and the result interpolates its two neighbours.
///
/// Errors: no values, a non-finite value, `q` outside `0..=100`. Allocates a copy.
/// ```
/// use wristemg_dsp::percentile;
/// assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 50.0).unwrap(), 2.5);
/// assert!((percentile(&[0.0, 10.0], 95.0).unwrap() - 9.5).abs() < 1e-12);
/// ```
pub fn percentile(values: &[f64], q: f64) -> Result<f64, DspError> {
    let mut v = values.to_vec();
    percentile_in_place(&mut v, q)
}

/// [`percentile`] on a buffer it may reorder (no allocation).
pub fn percentile_in_place(values: &mut [f64], q: f64) -> Result<f64, DspError> {
    if !(0.0..=100.0).contains(&q) {
        return Err(DspError::InvalidParameter {
            name: "percentile",
            value: q.to_string(),
            expected: "a percentile in 0..=100",
        });
    }
    if values.is_empty() {
        return Err(DspError::TooShort {
            what: "percentile",
            len: 0,
            needed: 0,
        });
    }
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(DspError::NonFinite {
            what: "percentile input",
            index: i,
            value: *v,
        });
    }
    let n = values.len();
    let h = (n - 1) as f64 * (q / 100.0);
    let lo = (h.floor() as usize).min(n - 1);
    let t = h - lo as f64;
    // The two order statistics by selection, not a full sort (linear time; the sort was
    // the serial part of `train` that read the normalisation constants): the `lo`-th
    // smallest in `total_cmp`'s order, then the smallest of what lies above it, which is the
    // `lo + 1`-th. The same two values a sort would give.
    let (_, &mut a, above) = values.select_nth_unstable_by(lo, f64::total_cmp);
    let b = above.iter().copied().min_by(f64::total_cmp).unwrap_or(a);
    let d = b - a;
    // numpy's _lerp: from the nearer end, so that t = 1 gives b exactly.
    Ok(if t >= 0.5 {
        b - d * (1.0 - t)
    } else {
        a + d * t
    })
}

/// Per-channel amplitude normalisation: `out[c] = input[c] / scale[c]`.
///
/// The paper (section 3.1) normalises each channel "to the 95th percentile of Maximum
/// Voluntary Contraction"; [`Normaliser::from_calibration`] computes those scales from the
/// envelopes of calibration recordings (the pilot's `mvcflex` + `mvcext`, or cycles 0-2 of a
/// Myo data-set session). Scales are validated once; `process_frame` cannot fail.
/// ```
/// use wristemg_dsp::Normaliser;
/// let n = Normaliser::from_scales(vec![2.0, 4.0]).unwrap();
/// let mut out = [0.0; 2];
/// n.process_frame(&[1.0, 1.0], &mut out);
/// assert_eq!(out, [0.5, 0.25]);
/// assert!(Normaliser::from_scales(vec![1.0, 0.0]).is_err());
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normaliser {
    scales: Vec<f64>,
}

impl Normaliser {
    /// From explicit scales, one per channel. Errors: no channels, or a scale that is zero,
    /// negative or not finite ([`DspError::BadScale`] names the channel).
    pub fn from_scales(scales: Vec<f64>) -> Result<Self, DspError> {
        if scales.is_empty() {
            return Err(DspError::InvalidParameter {
                name: "scales",
                value: "[]".into(),
                expected: "one scale per channel (at least one)",
            });
        }
        for (c, &s) in scales.iter().enumerate() {
            if !(s.is_finite() && s > 0.0) {
                return Err(DspError::BadScale {
                    channel: c,
                    value: s,
                });
            }
        }
        Ok(Self { scales })
    }

    /// Scales = the `q`-th percentile of each channel over the concatenation of `envelopes`
    /// (all with the same channel count). `q = 95` in the paper.
    pub fn from_calibration(envelopes: &[&Signals], q: f64) -> Result<Self, DspError> {
        let first = envelopes.first().ok_or(DspError::TooShort {
            what: "calibration recordings",
            len: 0,
            needed: 0,
        })?;
        let k = first.channels;
        for e in envelopes {
            if e.channels != k {
                return Err(DspError::ChannelMismatch {
                    what: "calibration envelopes",
                    expected: k,
                    got: e.channels,
                });
            }
        }
        let total: usize = envelopes.iter().map(|e| e.len()).sum();
        let mut buf = Vec::with_capacity(total);
        let mut scales = Vec::with_capacity(k);
        for c in 0..k {
            buf.clear();
            for e in envelopes {
                buf.extend(e.channel(c));
            }
            scales.push(percentile_in_place(&mut buf, q)?);
        }
        Self::from_scales(scales)
    }

    /// The scales, one per channel.
    pub fn scales(&self) -> &[f64] {
        &self.scales
    }

    /// The channel count.
    pub fn channels(&self) -> usize {
        self.scales.len()
    }

    /// One frame: `out[c] = input[c] / scale[c]`.
    ///
    /// # Panics
    /// If `input` or `out` is shorter than `channels()`.
    #[inline]
    pub fn process_frame(&self, input: &[f64], out: &mut [f64]) {
        debug_assert_eq!(input.len(), self.channels());
        for c in 0..self.scales.len() {
            // Divide rather than multiply by a stored inverse, so results match a plain
            // `x / scale` computed elsewhere bit for bit.
            out[c] = input[c] / self.scales[c];
        }
    }

    /// Batch helper through [`Normaliser::process_frame`] (the loop is
    /// [`FrameStage::process_signals`]'s).
    pub fn process_signals(&self, input: &Signals) -> Result<Signals, DspError> {
        // The stage keeps no state: a copy of the scales (one number per channel) lets the
        // shared-reference method run the trait's loop.
        FrameStage::process_signals(&mut self.clone(), input)
    }

    /// Keeps only the listed channels' scales, in the order given (to follow a channel
    /// selection). Errors when an index is out of range.
    pub fn select(&self, channels: &[usize]) -> Result<Self, DspError> {
        let mut s = Vec::with_capacity(channels.len());
        for &c in channels {
            s.push(*self.scales.get(c).ok_or(DspError::InvalidParameter {
                name: "channel",
                value: c.to_string(),
                expected: "a channel index below the normaliser's channel count",
            })?);
        }
        Self::from_scales(s)
    }
}

crate::stage::frame_stage_from_inherent!(Normaliser, "Normaliser::process_signals");
