//! Second-order sections: coefficients ([`Sos`]), a streaming multichannel cascade
//! ([`SosFilter`]) and the offline zero-phase [`filtfilt`].

use crate::{DspError, FrameStage};
use serde::{Deserialize, Serialize};
use wristemg_core::Signals;

/// One biquad: `H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`.
///
/// `a0` is normalised to 1 when the section is built, so it is not stored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Section {
    /// Numerator `b0, b1, b2`.
    pub b: [f64; 3],
    /// Denominator `a1, a2` (with `a0 = 1`).
    pub a: [f64; 2],
}

/// A cascade of second-order sections: the filter's configuration, without any state.
///
/// Rows follow scipy's `sos` layout `[b0, b1, b2, a0, a1, a2]`, applied first row first.
/// ```
/// use wristemg_dsp::Sos;
/// let sos = Sos::from_rows(&[[0.5, 0.5, 0.0, 1.0, 0.0, 0.0]]).unwrap();
/// assert_eq!(sos.len(), 1);
/// assert!((sos.gain_at(0.0, 100.0) - 1.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sos {
    sections: Vec<Section>,
}

impl Sos {
    /// Builds from scipy-style rows `[b0, b1, b2, a0, a1, a2]`; each row is divided by its `a0`.
    ///
    /// Errors: no rows, a non-finite coefficient, or `a0 == 0`.
    pub fn from_rows(rows: &[[f64; 6]]) -> Result<Self, DspError> {
        if rows.is_empty() {
            return Err(DspError::InvalidParameter {
                name: "sections",
                value: "0".into(),
                expected: "at least one second-order section",
            });
        }
        let mut sections = Vec::with_capacity(rows.len());
        for (i, r) in rows.iter().enumerate() {
            if r.iter().any(|v| !v.is_finite()) {
                return Err(DspError::BadSection {
                    section: i,
                    problem: "a coefficient is not finite",
                });
            }
            let a0 = r[3];
            if a0 == 0.0 {
                return Err(DspError::BadSection {
                    section: i,
                    problem: "a0 is zero",
                });
            }
            sections.push(Section {
                b: [r[0] / a0, r[1] / a0, r[2] / a0],
                a: [r[4] / a0, r[5] / a0],
            });
        }
        Ok(Self { sections })
    }

    /// The sections, first applied first.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    /// The number of sections.
    pub fn len(&self) -> usize {
        self.sections.len()
    }

    /// Always false: a cascade has at least one section.
    pub fn is_empty(&self) -> bool {
        self.sections.is_empty()
    }

    /// The rows in scipy's layout `[b0, b1, b2, 1, a1, a2]`.
    pub fn rows(&self) -> Vec<[f64; 6]> {
        self.sections
            .iter()
            .map(|s| [s.b[0], s.b[1], s.b[2], 1.0, s.a[0], s.a[1]])
            .collect()
    }

    /// The magnitude of the frequency response `|H(e^{j 2 pi f / fs})|` at `f_hz`.
    pub fn gain_at(&self, f_hz: f64, fs_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / fs_hz;
        // z^-1 = e^{-jw}, z^-2 = e^{-2jw}
        let (c1, s1) = (w.cos(), -w.sin());
        let (c2, s2) = ((2.0 * w).cos(), -(2.0 * w).sin());
        let mut g = 1.0;
        for s in &self.sections {
            let nr = s.b[0] + s.b[1] * c1 + s.b[2] * c2;
            let ni = s.b[1] * s1 + s.b[2] * s2;
            let dr = 1.0 + s.a[0] * c1 + s.a[1] * c2;
            let di = s.a[0] * s1 + s.a[1] * s2;
            g *= (nr.hypot(ni)) / (dr.hypot(di));
        }
        g
    }

    /// [`Sos::gain_at`] in decibels (`20 log10`).
    pub fn gain_db(&self, f_hz: f64, fs_hz: f64) -> f64 {
        20.0 * self.gain_at(f_hz, fs_hz).log10()
    }

    /// The steady-state states (`scipy.signal.sosfilt_zi`): the state each section holds after
    /// a unit step has settled. Used for the initial conditions of [`filtfilt`].
    pub fn step_states(&self) -> Vec<[f64; 2]> {
        let mut scale = 1.0;
        let mut zi = Vec::with_capacity(self.len());
        for s in &self.sections {
            // DC gain of this section; for a constant input u the DF2T states settle at
            // z0 = (G - b0) u and z1 = (b2 - a2 G) u.
            let g = (s.b[0] + s.b[1] + s.b[2]) / (1.0 + s.a[0] + s.a[1]);
            zi.push([(g - s.b[0]) * scale, (s.b[2] - s.a[1] * g) * scale]);
            scale *= g;
        }
        zi
    }
}

/// A streaming cascade filter with one independent state per channel.
///
/// Direct Form II transposed per section, zero initial state, like `scipy.signal.sosfilt`.
/// The coefficients are shared by all channels and kept apart from the state, so
/// [`SosFilter::reset`] clears history without touching the configuration. Nothing allocates
/// after [`SosFilter::new`].
/// ```
/// use wristemg_dsp::{butterworth_lowpass, SosFilter};
/// let sos = butterworth_lowpass(2, 1.0, 100.0).unwrap();
/// let mut f = SosFilter::new(sos, 1).unwrap();
/// let mut y = 0.0;
/// for _ in 0..2000 { y = f.process(1.0); }
/// assert!((y - 1.0).abs() < 1e-9); // unit DC gain
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct SosFilter {
    sos: Sos,
    channels: usize,
    /// `state[c * sections + s]` = the two DF2T delays of section `s` on channel `c`.
    state: Vec<[f64; 2]>,
}

impl SosFilter {
    /// A filter for `channels` channels, from zero state. Errors when `channels == 0`.
    pub fn new(sos: Sos, channels: usize) -> Result<Self, DspError> {
        if channels == 0 {
            return Err(DspError::InvalidParameter {
                name: "channels",
                value: "0".into(),
                expected: "at least 1",
            });
        }
        let state = vec![[0.0; 2]; channels * sos.len()];
        Ok(Self {
            sos,
            channels,
            state,
        })
    }

    /// The coefficients.
    pub fn sos(&self) -> &Sos {
        &self.sos
    }

    /// The channel count.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Clears every channel's state (back to zero, as at construction).
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|s| *s = [0.0; 2]);
    }

    /// Sets the states of channel `c` (e.g. from [`Sos::step_states`] scaled by a first value).
    ///
    /// # Panics
    /// If `c >= channels()` or `states.len() != sos().len()`.
    pub fn set_state(&mut self, c: usize, states: &[[f64; 2]]) {
        let n = self.sos.len();
        self.state[c * n..(c + 1) * n].copy_from_slice(states);
    }

    /// Filters one sample of channel 0 (the single-channel case).
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        self.process_channel(0, x)
    }

    /// Filters one sample of channel `c`.
    ///
    /// # Panics
    /// If `c >= channels()` (checked by a `debug_assert` and the slice bounds).
    #[inline]
    pub fn process_channel(&mut self, c: usize, x: f64) -> f64 {
        debug_assert!(c < self.channels);
        let n = self.sos.sections.len();
        let state = &mut self.state[c * n..(c + 1) * n];
        let mut v = x;
        for (s, z) in self.sos.sections.iter().zip(state.iter_mut()) {
            let y = s.b[0] * v + z[0];
            z[0] = s.b[1] * v - s.a[0] * y + z[1];
            z[1] = s.b[2] * v - s.a[1] * y;
            v = y;
        }
        v
    }

    /// Filters one multichannel frame: `out[c]` is channel `c`'s output for `input[c]`.
    ///
    /// # Panics
    /// If `input` or `out` is shorter than `channels()`.
    #[inline]
    pub fn process_frame(&mut self, input: &[f64], out: &mut [f64]) {
        debug_assert_eq!(input.len(), self.channels);
        debug_assert_eq!(out.len(), self.channels);
        for c in 0..self.channels {
            out[c] = self.process_channel(c, input[c]);
        }
    }

    /// Filters a block of channel-0 samples (`ys[i]` from `xs[i]`), continuing the state.
    ///
    /// # Panics
    /// If the slices differ in length.
    pub fn process_block(&mut self, xs: &[f64], ys: &mut [f64]) {
        assert_eq!(xs.len(), ys.len(), "process_block: slices differ in length");
        for (x, y) in xs.iter().zip(ys.iter_mut()) {
            *y = self.process(*x);
        }
    }

    /// Batch helper: filters a whole multichannel signal through [`SosFilter::process_frame`],
    /// continuing from the current state (the loop is [`FrameStage::process_signals`]'s).
    pub fn filter_signals(&mut self, input: &Signals) -> Result<Signals, DspError> {
        FrameStage::process_signals(self, input)
    }
}

crate::stage::frame_stage_from_inherent!(SosFilter, "SosFilter::filter_signals");

/// The padding length [`filtfilt`] uses: scipy's default for `sosfiltfilt`,
/// `3 * (2 * sections + 1 - min(#(b2 == 0), #(a2 == 0)))`.
pub fn filtfilt_padlen(sos: &Sos) -> usize {
    let zb = sos.sections.iter().filter(|s| s.b[2] == 0.0).count();
    let za = sos.sections.iter().filter(|s| s.a[1] == 0.0).count();
    3 * (2 * sos.len() + 1 - zb.min(za))
}

/// Offline zero-phase filtering (forward, then backward), like `scipy.signal.sosfiltfilt` with
/// its defaults. **For offline analysis only**: it needs the whole signal and is not causal, so
/// the real-time chain must not use it.
///
/// Padding: odd extension by [`filtfilt_padlen`] samples at each end (`2 x[0] - x[k]` before,
/// `2 x[n-1] - x[n-1-k]` after); each pass starts from the steady state of a step
/// ([`Sos::step_states`]) scaled by the pass's first value, so a constant signal comes out
/// unchanged. The padding is removed from the result.
///
/// Errors: the signal must be longer than the padding; values must be finite.
/// ```
/// use wristemg_dsp::{butterworth_lowpass, filtfilt};
/// let sos = butterworth_lowpass(4, 5.0, 100.0).unwrap();
/// let y = filtfilt(&sos, &[2.0; 50]).unwrap();
/// assert!(y.iter().all(|v| (v - 2.0).abs() < 1e-9));
/// ```
pub fn filtfilt(sos: &Sos, x: &[f64]) -> Result<Vec<f64>, DspError> {
    let pad = filtfilt_padlen(sos);
    let n = x.len();
    if n <= pad {
        return Err(DspError::TooShort {
            what: "filtfilt",
            len: n,
            needed: pad,
        });
    }
    if let Some((i, v)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(DspError::NonFinite {
            what: "filtfilt input",
            index: i,
            value: *v,
        });
    }
    let mut ext = Vec::with_capacity(n + 2 * pad);
    ext.extend((1..=pad).rev().map(|k| 2.0 * x[0] - x[k]));
    ext.extend_from_slice(x);
    ext.extend((1..=pad).map(|k| 2.0 * x[n - 1] - x[n - 1 - k]));

    let zi = sos.step_states();
    let mut f = SosFilter::new(sos.clone(), 1)?;
    let run = |f: &mut SosFilter, v: &mut [f64]| {
        let x0 = v[0];
        let init: Vec<[f64; 2]> = zi.iter().map(|z| [z[0] * x0, z[1] * x0]).collect();
        f.set_state(0, &init);
        for s in v.iter_mut() {
            *s = f.process(*s);
        }
    };
    run(&mut f, &mut ext);
    ext.reverse();
    run(&mut f, &mut ext);
    ext.reverse();
    Ok(ext[pad..pad + n].to_vec())
}

/// [`filtfilt`] applied to every channel of a signal (offline only).
pub fn filtfilt_signals(sos: &Sos, input: &Signals) -> Result<Signals, DspError> {
    let k = input.channels;
    let mut data = vec![0.0; input.data.len()];
    for c in 0..k {
        let y = filtfilt(sos, &input.channel_vec(c))?;
        for (i, v) in y.into_iter().enumerate() {
            data[i * k + c] = v;
        }
    }
    Ok(Signals::new(k, data)?)
}
