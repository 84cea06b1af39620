//! The sliding-window extractor and its batch helper.

use crate::{ChannelFeature, FeatureError, FeatureSpec, MAX_AR_ORDER, Variance};
use wristemg_core::Signals;

/// A causal sliding window of `N` samples over `K` channels, with its features on demand.
///
/// Storage is a per-channel "double ring": every sample is written twice, at `pos` and
/// `pos + N`, so the current window is always one contiguous slice (oldest first) and the
/// features are computed by the same code that [`window_features`] runs on a plain slice.
/// All memory is taken in [`FeatureExtractor::new`]; `push` and `features` allocate nothing.
///
/// ```
/// use wristemg_features::{ChannelFeature, FeatureExtractor, FeatureSpec};
/// let spec = FeatureSpec {
///     window: 3,
///     ar_order: 1,
///     per_channel: vec![ChannelFeature::Mav, ChannelFeature::Wl],
///     ..FeatureSpec::paper()
/// };
/// let mut fx = FeatureExtractor::new(spec, 2).unwrap();
/// assert!(!fx.push(&[1.0, -1.0]));
/// assert!(!fx.push(&[2.0, -1.0]));
/// assert!(fx.push(&[4.0, -1.0]));
/// let mut out = [0.0; 8];
/// fx.features(&mut out);
/// // ch1 MAV, WL; ch2 MAV, WL; S_MEAN, S_STD, S_MAX, S_MIN of the frame [4, -1]
/// assert_eq!(out, [7.0 / 3.0, 3.0, 1.0, 0.0, 1.5, 2.5, 4.0, -1.0]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureExtractor {
    spec: FeatureSpec,
    k: usize,
    /// Channel `c` owns `buf[c * 2N .. (c + 1) * 2N]`.
    buf: Vec<f64>,
    /// Where the next sample goes (0..N).
    pos: usize,
    /// Samples pushed so far, saturating at N.
    filled: usize,
    /// The latest frame (for the spatial features).
    last: Vec<f64>,
}

impl FeatureExtractor {
    /// An extractor for frames of `k` channels. Errors: an invalid spec, `k == 0`.
    pub fn new(spec: FeatureSpec, k: usize) -> Result<Self, FeatureError> {
        spec.check()?;
        if k == 0 {
            return Err(FeatureError::InvalidSpec {
                name: "channels",
                value: "0".into(),
                expected: "at least one channel".into(),
            });
        }
        let n = spec.window;
        Ok(Self {
            spec,
            k,
            buf: vec![0.0; 2 * n * k],
            pos: 0,
            filled: 0,
            last: vec![0.0; k],
        })
    }

    /// The specification.
    pub fn spec(&self) -> &FeatureSpec {
        &self.spec
    }

    /// The channel count `K`.
    pub fn channels(&self) -> usize {
        self.k
    }

    /// Length of the feature vector ([`FeatureSpec::len`] for `K`).
    pub fn len(&self) -> usize {
        self.spec.len(self.k)
    }

    /// True if the feature vector is empty (never, for a valid spec).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True once `N` samples have been pushed.
    pub fn is_ready(&self) -> bool {
        self.filled == self.spec.window
    }

    /// Forgets every sample (as after construction).
    pub fn reset(&mut self) {
        self.buf.iter_mut().for_each(|v| *v = 0.0);
        self.last.iter_mut().for_each(|v| *v = 0.0);
        self.pos = 0;
        self.filled = 0;
    }

    /// Adds one frame (`K` values, channels in the extractor's order). Returns true once the
    /// window is full, i.e. when [`FeatureExtractor::features`] describes `N` real samples.
    ///
    /// # Panics
    /// If `frame.len() < K` (a `debug_assert` checks `== K`).
    #[inline]
    pub fn push(&mut self, frame: &[f64]) -> bool {
        debug_assert_eq!(frame.len(), self.k);
        let n = self.spec.window;
        for (c, &x) in frame[..self.k].iter().enumerate() {
            let base = c * 2 * n;
            self.buf[base + self.pos] = x;
            self.buf[base + self.pos + n] = x;
        }
        self.last.copy_from_slice(&frame[..self.k]);
        self.pos += 1;
        if self.pos == n {
            self.pos = 0;
        }
        if self.filled < n {
            self.filled += 1;
        }
        self.is_ready()
    }

    /// The current window of channel `c`, oldest sample first (missing samples are 0 until
    /// the window is full).
    ///
    /// # Panics
    /// If `c >= K`.
    pub fn window(&self, c: usize) -> &[f64] {
        let n = self.spec.window;
        let start = c * 2 * n + self.pos;
        &self.buf[start..start + n]
    }

    /// Writes the feature vector of the window ending at the latest sample into `out`
    /// (column order in the crate docs). Before the window is full the missing samples count
    /// as zeros; check [`FeatureExtractor::push`]'s result or [`FeatureExtractor::is_ready`].
    ///
    /// # Panics
    /// If `out.len() != self.len()`.
    pub fn features(&self, out: &mut [f64]) {
        assert_eq!(out.len(), self.len(), "features: output buffer length");
        let m = self.spec.per_channel_len();
        for c in 0..self.k {
            channel_features(&self.spec, self.window(c), &mut out[c * m..(c + 1) * m]);
        }
        if self.spec.spatial {
            spatial_features(&self.last, &mut out[self.k * m..]);
        }
    }

    /// Batch helper continuing the stream: pushes every frame of `input` and returns one row
    /// per frame at which the window is full. Splitting a recording into chunks and
    /// concatenating the results gives the same rows as one call.
    pub fn process_signals(&mut self, input: &Signals) -> Result<FeatureMatrix, FeatureError> {
        if input.channels != self.k {
            return Err(FeatureError::ChannelMismatch {
                what: "FeatureExtractor::process_signals",
                expected: self.k,
                got: input.channels,
            });
        }
        let cols = self.len();
        let first_sample = self.spec.window.saturating_sub(self.filled + 1);
        let rows_expected = input.len().saturating_sub(first_sample);
        let mut data = vec![0.0; rows_expected * cols];
        let mut r = 0;
        for frame in input.rows() {
            if self.push(frame) {
                self.features(&mut data[r * cols..(r + 1) * cols]);
                r += 1;
            }
        }
        data.truncate(r * cols);
        Ok(FeatureMatrix {
            cols,
            first_sample,
            data,
        })
    }
}

/// Feature rows of one recording: row `i` is the window ending at input sample
/// `first_sample + i`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureMatrix {
    /// Values per row.
    pub cols: usize,
    /// The input sample the first row is stamped at (`N - 1` for a fresh extractor).
    pub first_sample: usize,
    /// Row-major values.
    pub data: Vec<f64>,
}

impl FeatureMatrix {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.cols).unwrap_or(0)
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= len()`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Iterates over the rows.
    pub fn rows(&self) -> std::slice::ChunksExact<'_, f64> {
        self.data.chunks_exact(self.cols.max(1))
    }
}

/// Features of every sample from index `N - 1` of one recording (fresh extractor, through
/// the same per-sample path as streaming). A recording shorter than `N` gives no rows.
///
/// ```
/// use wristemg_core::Signals;
/// use wristemg_features::{batch_features, FeatureSpec};
/// let x = Signals::new(1, (0..30).map(|i| (i as f64 * 0.3).sin()).collect()).unwrap();
/// let m = batch_features(&FeatureSpec::paper(), &x).unwrap();
/// assert_eq!((m.len(), m.cols, m.first_sample), (11, 15, 19));
/// ```
pub fn batch_features(spec: &FeatureSpec, input: &Signals) -> Result<FeatureMatrix, FeatureError> {
    FeatureExtractor::new(spec.clone(), input.channels)?.process_signals(input)
}

/// Features of explicit windows, one slice per channel (all of length `spec.window`), and the
/// spatial features taken from the windows' last samples. The streaming extractor calls the
/// same per-channel code. Allocates a small vector for the spatial frame: not for the hot
/// path (use [`FeatureExtractor`] there).
///
/// # Panics
/// If a window's length is not `spec.window`, or `out` has the wrong length.
pub fn window_features(spec: &FeatureSpec, windows: &[&[f64]], out: &mut [f64]) {
    assert_eq!(
        out.len(),
        spec.len(windows.len()),
        "window_features: output length"
    );
    let m = spec.per_channel_len();
    for (c, w) in windows.iter().enumerate() {
        assert_eq!(w.len(), spec.window, "window_features: window length");
        channel_features(spec, w, &mut out[c * m..(c + 1) * m]);
    }
    if spec.spatial {
        let last: Vec<f64> = windows.iter().map(|w| w[w.len() - 1]).collect();
        spatial_features(&last, &mut out[windows.len() * m..]);
    }
}

/// Sum of squared deviations from `m` (two-pass: the mean is subtracted first, for accuracy).
fn sum_sq_dev(x: &[f64], m: f64) -> f64 {
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>()
}

fn channel_features(spec: &FeatureSpec, x: &[f64], out: &mut [f64]) {
    let n = x.len() as f64;
    // One pass for the plain statistics, a second (after the mean) for the deviations; the
    // AR estimate takes its own passes. Cheap enough to do from scratch at every sample.
    let (mut sum, mut sum_abs, mut sum_sq, mut wl) = (0.0, 0.0, 0.0, 0.0);
    let (mut max, mut min) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut prev = x[0];
    for &v in x {
        sum += v;
        sum_abs += v.abs();
        sum_sq += v * v;
        max = max.max(v);
        min = min.min(v);
        wl += (v - prev).abs();
        prev = v;
    }
    let m = sum / n;
    let denom = match spec.variance {
        Variance::Population => n,
        Variance::Sample => n - 1.0,
    };
    let ssd = sum_sq_dev(x, m);
    let var = ssd / denom;
    let mut o = 0;
    for f in &spec.per_channel {
        match f {
            ChannelFeature::Mav => out[o] = sum_abs / n,
            ChannelFeature::Rms => out[o] = (sum_sq / n).sqrt(),
            ChannelFeature::Var => out[o] = var,
            ChannelFeature::Std => out[o] = var.sqrt(),
            ChannelFeature::Max => out[o] = max,
            ChannelFeature::Min => out[o] = min,
            ChannelFeature::Wl => out[o] = wl,
            ChannelFeature::Ar => {
                yule_walker(x, m, ssd, &mut out[o..o + spec.ar_order]);
                o += spec.ar_order;
                continue;
            }
            ChannelFeature::Zc => out[o] = zero_crossings(x, spec.threshold),
            ChannelFeature::Ssc => out[o] = slope_sign_changes(x, spec.threshold),
            ChannelFeature::Wamp => {
                out[o] = x
                    .windows(2)
                    .filter(|w| (w[1] - w[0]).abs() >= spec.threshold)
                    .count() as f64
            }
            ChannelFeature::Lscale => out[o] = l_scale(x),
            ChannelFeature::Mfl => {
                let ss: f64 = x.windows(2).map(|w| (w[1] - w[0]) * (w[1] - w[0])).sum();
                // A flat window has no length: its log is clamped at 1e-12 (not -inf).
                out[o] = ss.sqrt().max(1e-12).log10()
            }
            ChannelFeature::Msr => out[o] = x.iter().map(|v| v.abs().sqrt()).sum::<f64>() / n,
            ChannelFeature::Mean => out[o] = m,
        }
        o += 1;
    }
}

/// Zero crossings: neighbours of opposite sign (a zero counts as neither) whose step is at
/// least `thr`, so that noise around zero inside the dead zone is not counted.
fn zero_crossings(x: &[f64], thr: f64) -> f64 {
    x.windows(2)
        .filter(|w| w[0] * w[1] < 0.0 && (w[1] - w[0]).abs() >= thr)
        .count() as f64
}

/// Slope sign changes: inner samples that are a strict local peak or trough, with the
/// product of the steps on both sides at least `thr^2` (the dead zone in the input's unit).
fn slope_sign_changes(x: &[f64], thr: f64) -> f64 {
    x.windows(3)
        .filter(|w| {
            let p = (w[1] - w[0]) * (w[1] - w[2]);
            p > 0.0 && p >= thr * thr
        })
        .count() as f64
}

/// The sample L-scale (second L-moment) as half Gini's mean difference:
/// `sum_{i<j} |x_i - x_j| / (n (n - 1))`. O(n^2) but needs no sorted copy, so it runs on the
/// window in place without scratch memory (a 40-sample window is 780 pairs).
fn l_scale(x: &[f64]) -> f64 {
    let n = x.len();
    if n < 2 {
        return 0.0;
    }
    let mut s = 0.0;
    for (i, &a) in x.iter().enumerate() {
        for &b in &x[i + 1..] {
            s += (a - b).abs();
        }
    }
    s / (n * (n - 1)) as f64
}

/// Yule-Walker AR coefficients (mean removed, biased autocorrelation, Levinson-Durbin),
/// `out.len()` = the order. Conventions in the crate docs. `ssd` is the window's
/// [`sum_sq_dev`] about `m`, the lag-0 sum.
fn yule_walker(x: &[f64], m: f64, ssd: f64, out: &mut [f64]) {
    let p = out.len();
    debug_assert!(p <= MAX_AR_ORDER && p < x.len());
    let n = x.len();
    let mut r = [0.0; MAX_AR_ORDER + 1];
    lag_sums(x, m, p, &mut r);
    r[0] = ssd;
    for rk in r.iter_mut().take(p + 1) {
        *rk /= n as f64;
    }
    out.iter_mut().for_each(|v| *v = 0.0);
    if r[0] <= 0.0 || !r[0].is_finite() {
        return; // constant (or broken) window: no dynamics to model
    }
    let mut a = [0.0; MAX_AR_ORDER + 1]; // a[1..=order]
    let mut prev = [0.0; MAX_AR_ORDER + 1];
    let mut err = r[0];
    for order in 1..=p {
        let mut acc = r[order];
        for j in 1..order {
            acc -= a[j] * r[order - j];
        }
        let kappa = acc / err;
        prev[..order].copy_from_slice(&a[..order]);
        a[order] = kappa;
        for j in 1..order {
            a[j] = prev[j] - kappa * prev[order - j];
        }
        err *= 1.0 - kappa * kappa;
        if err <= 0.0 {
            // Perfectly predictable at this order: keep what is solved, zero the rest.
            out[..order].copy_from_slice(&a[1..=order]);
            return;
        }
    }
    out.copy_from_slice(&a[1..=p]);
}

/// `r[k]` for `k` in `1..=p`: the sum over `i` of `(x[i] - m) * (x[i + k] - m)`, added in
/// ascending `i` from -0.0 (as `Iterator::sum` adds). The lags are summed side by side in one
/// pass over the window, which gives each the same additions in the same order as a pass
/// per lag, but lets the processor overlap the lags' addition chains (one pass per lag waited
/// on one chain at a time: the AR estimate was most of a window's features). The common
/// orders have a copy with the lag count fixed, so the accumulators stay in registers.
fn lag_sums(x: &[f64], m: f64, p: usize, r: &mut [f64; MAX_AR_ORDER + 1]) {
    match p {
        1 => lag_sums_fixed::<1>(x, m, r),
        2 => lag_sums_fixed::<2>(x, m, r),
        3 => lag_sums_fixed::<3>(x, m, r),
        4 => lag_sums_fixed::<4>(x, m, r),
        5 => lag_sums_fixed::<5>(x, m, r),
        6 => lag_sums_fixed::<6>(x, m, r),
        _ => {
            for (k, rk) in r.iter_mut().enumerate().take(p + 1).skip(1) {
                *rk = x[..x.len() - k]
                    .iter()
                    .zip(&x[k..])
                    .map(|(a, b)| (a - m) * (b - m))
                    .sum();
            }
        }
    }
}

#[inline(always)]
fn lag_sums_fixed<const P: usize>(x: &[f64], m: f64, r: &mut [f64; MAX_AR_ORDER + 1]) {
    let n = x.len();
    let mut acc = [-0.0f64; P];
    // Every lag has a partner for `i < n - P`; past that, lag `k + 1` only while
    // `i + k + 1 < n`.
    let full = n.saturating_sub(P);
    for i in 0..full {
        let a = x[i] - m;
        let ahead = &x[i + 1..i + 1 + P];
        for (s, b) in acc.iter_mut().zip(ahead) {
            *s += a * (b - m);
        }
    }
    for i in full..n {
        let a = x[i] - m;
        for (s, b) in acc.iter_mut().zip(&x[i + 1..]) {
            *s += a * (b - m);
        }
    }
    r[1..=P].copy_from_slice(&acc);
}

/// The spatial features ([`SPATIAL_NAMES`](crate::SPATIAL_NAMES): mean, population standard
/// deviation, maximum and minimum across the channels) of one frame into `out[..4]`: what
/// [`window_features`] and [`FeatureExtractor`] append after the per-channel features, from
/// the last sample of each channel's window.
///
/// # Panics
/// If `out` is shorter than 4.
///
/// ```
/// let mut out = [0.0; 4];
/// wristemg_features::spatial_features(&[1.0, 3.0], &mut out);
/// assert_eq!(out, [2.0, 1.0, 3.0, 1.0]);
/// ```
pub fn spatial_features(frame: &[f64], out: &mut [f64]) {
    let m = frame.iter().sum::<f64>() / frame.len() as f64;
    out[0] = m;
    out[1] = (sum_sq_dev(frame, m) / frame.len() as f64).sqrt();
    out[2] = frame.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    out[3] = frame.iter().copied().fold(f64::INFINITY, f64::min);
}

#[cfg(test)]
mod tests {
    use super::{MAX_AR_ORDER, lag_sums};

    /// One pass per lag, as the AR estimate summed before the lags went side by side.
    fn lag_by_lag(x: &[f64], m: f64, p: usize) -> Vec<f64> {
        (1..=p)
            .map(|k| {
                x[..x.len() - k]
                    .iter()
                    .zip(&x[k..])
                    .map(|(a, b)| (a - m) * (b - m))
                    .sum()
            })
            .collect()
    }

    #[test]
    fn side_by_side_lag_sums_equal_one_pass_per_lag_bit_for_bit() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        for case in 0..3000 {
            let p = 1 + case % 9; // the fixed copies (1..=6) and the general loop
            let n = p + 1 + (next() % 40) as usize;
            let x: Vec<f64> = (0..n)
                .map(|_| match next() % 8 {
                    // Exact zeros of both signs and repeated values, beside spread ones.
                    0 => 0.0,
                    1 => -0.0,
                    2 => 0.5,
                    _ => (next() % 2_000_000) as f64 / 1e3 - 1e3,
                })
                .collect();
            // The window's own mean, and means that make some differences exactly zero.
            for m in [x.iter().sum::<f64>() / n as f64, 0.0, 0.5] {
                let mut r = [f64::NAN; MAX_AR_ORDER + 1];
                lag_sums(&x, m, p, &mut r);
                let want = lag_by_lag(&x, m, p);
                for (k, w) in want.iter().enumerate() {
                    assert_eq!(
                        r[k + 1].to_bits(),
                        w.to_bits(),
                        "lag {} of order {p}, window {x:?}, mean {m}",
                        k + 1
                    );
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 9000);
        // Every product a negative zero: the sum's sign shows where it starts (-0.0).
        let x = [0.0, -0.0, 0.0, -0.0, 0.0];
        for p in 1..=4 {
            let mut r = [f64::NAN; MAX_AR_ORDER + 1];
            lag_sums(&x, 0.0, p, &mut r);
            let want = lag_by_lag(&x, 0.0, p);
            for k in 0..p {
                assert_eq!(
                    r[k + 1].to_bits(),
                    want[k].to_bits(),
                    "order {p} lag {}",
                    k + 1
                );
            }
        }
    }
}
