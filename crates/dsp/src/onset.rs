//! Onset detection: active segments of a multichannel envelope, for labelling protocol
//! recordings (the pilot's `dynamic` and `mvc*` files) better than equal fifths or thirds.
//!
//! # Method
//! 1. **Activity.** Each channel of the envelope is divided by its own `active_percentile`
//!    (default 95th) over the recording, so that every channel counts about equally whatever
//!    its gain, and the channels are summed: `a[t] = sum_c env[t][c] / p95_c`. Summing makes
//!    the detector indifferent to *which* muscles work (flexion and extension use different
//!    channels).
//! 2. **Levels.** The rest level `r` is the `rest_percentile` (default 10th) of `a` and the
//!    active level `h` its `active_percentile`; both are robust to a few spikes.
//!    If `h < min_contrast * r` the recording shows no clear activity and no segment is
//!    returned (e.g. a participant who barely moved).
//! 3. **Hysteresis.** A segment starts at the first sample with `a >= r + on_fraction (h - r)`
//!    and ends at the first later sample with `a < r + off_fraction (h - r)`
//!    (`off_fraction <= on_fraction`), so noise near one threshold cannot chatter.
//! 4. **Clean-up.** Segments separated by fewer than `min_gap_samples` are merged, then
//!    segments shorter than `min_active_samples` are dropped.
//!
//! The envelope is causal (it lags the EMG by the low-pass's group delay, about 0.1 s for the
//! 4th-order 5 Hz Butterworth at 100 Hz), so boundaries are late by about that much; this is an
//! offline helper and makes no attempt to undo the lag.

use crate::{DspError, percentile_in_place};
use wristemg_core::Signals;

/// A half-open range of sample indices `start..end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    /// First sample of the segment.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
}

impl Segment {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// True for an empty segment.
    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }
}

/// Parameters of [`detect_active_segments`] (see the module docs for their meaning).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OnsetParams {
    /// Percentile of the activity taken as the rest level (default 10).
    pub rest_percentile: f64,
    /// Percentile used for the per-channel scale and the active level (default 95).
    pub active_percentile: f64,
    /// Start threshold as a fraction of the way from rest to active (default 0.5).
    pub on_fraction: f64,
    /// End threshold, same unit, at most `on_fraction` (default 0.3).
    pub off_fraction: f64,
    /// Segments shorter than this are dropped (default 100 samples, 1 s at 100 Hz).
    pub min_active_samples: usize,
    /// Gaps shorter than this are closed (default 50 samples, 0.5 s at 100 Hz).
    pub min_gap_samples: usize,
    /// Minimum ratio active level / rest level for any segment to be reported (default 2).
    pub min_contrast: f64,
}

impl Default for OnsetParams {
    fn default() -> Self {
        Self {
            rest_percentile: 10.0,
            active_percentile: 95.0,
            on_fraction: 0.5,
            off_fraction: 0.3,
            min_active_samples: 100,
            min_gap_samples: 50,
            min_contrast: 2.0,
        }
    }
}

impl OnsetParams {
    /// Checks the parameters (percentiles ordered in 0..=100, `0 <= off <= on <= 1`,
    /// a finite contrast >= 1).
    pub fn check(&self) -> Result<(), DspError> {
        let bad = |name, value: f64, expected| {
            Err(DspError::InvalidParameter {
                name,
                value: value.to_string(),
                expected,
            })
        };
        if !(0.0..=100.0).contains(&self.active_percentile) {
            return bad("active_percentile", self.active_percentile, "0..=100");
        }
        if !(0.0..=100.0).contains(&self.rest_percentile)
            || self.rest_percentile >= self.active_percentile
        {
            return bad(
                "rest_percentile",
                self.rest_percentile,
                "0..=100 and below active_percentile",
            );
        }
        if !(0.0..=1.0).contains(&self.on_fraction) {
            return bad("on_fraction", self.on_fraction, "0..=1");
        }
        if !(0.0..=1.0).contains(&self.off_fraction) || self.off_fraction > self.on_fraction {
            return bad(
                "off_fraction",
                self.off_fraction,
                "0..=1 and at most on_fraction",
            );
        }
        if !(self.min_contrast.is_finite() && self.min_contrast >= 1.0) {
            return bad("min_contrast", self.min_contrast, "a finite ratio >= 1");
        }
        Ok(())
    }
}

/// The summed self-normalised activity `a[t]` of step 1 (one value per sample).
///
/// A channel that is silent over the whole recording (percentile 0) contributes nothing.
pub fn activity(envelope: &Signals, active_percentile: f64) -> Result<Vec<f64>, DspError> {
    let n = envelope.len();
    if n == 0 {
        return Err(DspError::TooShort {
            what: "onset detection",
            len: 0,
            needed: 0,
        });
    }
    let mut a = vec![0.0; n];
    let mut buf = Vec::with_capacity(n);
    for c in 0..envelope.channels {
        buf.clear();
        buf.extend(envelope.channel(c));
        let s = percentile_in_place(&mut buf, active_percentile)?;
        if s > 0.0 {
            for (ai, x) in a.iter_mut().zip(envelope.channel(c)) {
                *ai += x / s;
            }
        }
    }
    Ok(a)
}

/// Finds the active segments of a multichannel envelope (method in the module docs).
/// Segments are returned in time order, disjoint, as half-open sample ranges.
/// ```
/// use wristemg_core::Signals;
/// use wristemg_dsp::{detect_active_segments, OnsetParams, Segment};
/// // 2 s rest, 2 s active, 2 s rest at 100 Hz, one channel.
/// let x: Vec<f64> = (0..600).map(|i| if (200..400).contains(&i) { 5.0 } else { 0.1 }).collect();
/// let env = Signals::new(1, x).unwrap();
/// let seg = detect_active_segments(&env, &OnsetParams::default()).unwrap();
/// assert_eq!(seg, vec![Segment { start: 200, end: 400 }]);
/// ```
pub fn detect_active_segments(
    envelope: &Signals,
    params: &OnsetParams,
) -> Result<Vec<Segment>, DspError> {
    params.check()?;
    let a = activity(envelope, params.active_percentile)?;
    let mut sorted = a.clone();
    let rest = percentile_in_place(&mut sorted, params.rest_percentile)?;
    let high = percentile_in_place(&mut sorted, params.active_percentile)?;
    if high <= 0.0 || high < params.min_contrast * rest {
        return Ok(Vec::new());
    }
    let on = rest + params.on_fraction * (high - rest);
    let off = rest + params.off_fraction * (high - rest);

    let mut raw = Vec::new();
    let mut start: Option<usize> = None;
    for (t, &v) in a.iter().enumerate() {
        match start {
            None if v >= on => start = Some(t),
            Some(s) if v < off => {
                raw.push(Segment { start: s, end: t });
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        raw.push(Segment {
            start: s,
            end: a.len(),
        });
    }

    let mut merged: Vec<Segment> = Vec::with_capacity(raw.len());
    for s in raw {
        match merged.last_mut() {
            Some(last) if s.start - last.end < params.min_gap_samples => last.end = s.end,
            _ => merged.push(s),
        }
    }
    merged.retain(|s| s.len() >= params.min_active_samples);
    Ok(merged)
}
