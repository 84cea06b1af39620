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
    /// The same double ring with the channels side by side, [`LANES`] at a time: group `g`
    /// owns `lanes[g * 2N .. (g + 1) * 2N]`, channel `g * LANES + l` in lane `l` (lanes past
    /// the last channel stay 0). [`window_sums`] reads it.
    lanes: Vec<[f64; LANES]>,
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
            lanes: vec![[0.0; LANES]; 2 * n * k.div_ceil(LANES)],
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
        self.lanes.iter_mut().for_each(|v| *v = [0.0; LANES]);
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
            let group = (c / LANES) * 2 * n;
            self.lanes[group + self.pos][c % LANES] = x;
            self.lanes[group + self.pos + n][c % LANES] = x;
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
        let (per_channel, spatial) = out.split_at_mut(self.k * m);
        let n = self.spec.window;
        features_in_lanes(
            &self.spec,
            per_channel,
            |g| &self.lanes[g * 2 * n + self.pos..g * 2 * n + self.pos + n],
            |c| self.window(c),
        );
        if self.spec.spatial {
            spatial_features(&self.last, spatial);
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
    for w in windows {
        assert_eq!(w.len(), spec.window, "window_features: window length");
    }
    let side_by_side: Vec<Vec<[f64; LANES]>> = windows
        .chunks(LANES)
        .map(|group| {
            (0..spec.window)
                .map(|i| std::array::from_fn(|l| group.get(l).map_or(0.0, |w| w[i])))
                .collect()
        })
        .collect();
    features_in_lanes(
        spec,
        &mut out[..windows.len() * m],
        |g| &side_by_side[g],
        |c| windows[c],
    );
    if spec.spatial {
        let last: Vec<f64> = windows.iter().map(|w| w[w.len() - 1]).collect();
        spatial_features(&last, &mut out[windows.len() * m..]);
    }
}

/// Sum of squared deviations from `m` (two-pass: the mean is subtracted first, for accuracy).
fn sum_sq_dev(x: &[f64], m: f64) -> f64 {
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>()
}

/// Channels whose windows are summed side by side ([`window_sums`]).
const LANES: usize = 4;

/// Every channel's per-channel features into `out` (`spec.per_channel_len()` values per
/// channel, channel after channel), [`LANES`] channels at a time: `group(g)` is the window of
/// channels `g * LANES ..` side by side (a lane per channel), `window(c)` channel `c`'s alone.
fn features_in_lanes<'w>(
    spec: &FeatureSpec,
    out: &mut [f64],
    group: impl Fn(usize) -> &'w [[f64; LANES]],
    window: impl Fn(usize) -> &'w [f64],
) {
    let m = spec.per_channel_len();
    if m == 0 {
        return;
    }
    for (g, outs) in out.chunks_mut(LANES * m).enumerate() {
        let mut x: [&[f64]; LANES] = [&[]; LANES];
        let mut o: [&mut [f64]; LANES] = Default::default();
        let lanes = outs.len() / m;
        for (l, out) in outs.chunks_exact_mut(m).enumerate() {
            x[l] = window(g * LANES + l);
            o[l] = out;
        }
        channel_features(spec, group(g), &x[..lanes], &mut o[..lanes]);
    }
}

/// The per-channel features of up to [`LANES`] channels at once: `lanes` holds their
/// windows side by side (sample `i` of channel `l` at `lanes[i][l]`), `x[l]` channel `l`'s
/// window alone (for the features summed one window at a time), and its features go to
/// `out[l]`. Lanes past `x.len()` are summed too and dropped. Every channel's features are
/// those of its window alone: the lanes share instructions, not values.
///
/// On x86-64 CPUs with AVX2 the same code runs compiled for AVX2 (module `avx2`: the four
/// lanes in one register instead of two SSE2 halves; the same operations in each lane, so
/// the same bits).
fn channel_features(
    spec: &FeatureSpec,
    lanes: &[[f64; LANES]],
    x: &[&[f64]],
    out: &mut [&mut [f64]],
) {
    #[cfg(target_arch = "x86_64")]
    avx2::channel_features(spec, lanes, x, out);
    #[cfg(not(target_arch = "x86_64"))]
    channel_features_body(spec, lanes, x, out);
}

/// [`channel_features`] compiled a second time for AVX2 (x86-64).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{FeatureSpec, LANES};

    #[target_feature(enable = "avx2")]
    fn channel_features_avx2(
        spec: &FeatureSpec,
        lanes: &[[f64; LANES]],
        x: &[&[f64]],
        out: &mut [&mut [f64]],
    ) {
        super::channel_features_body(spec, lanes, x, out);
    }

    /// The AVX2 copy of [`super::channel_features_body`] when the CPU has AVX2, else the
    /// baseline one.
    #[allow(unsafe_code)]
    pub(super) fn channel_features(
        spec: &FeatureSpec,
        lanes: &[[f64; LANES]],
        x: &[&[f64]],
        out: &mut [&mut [f64]],
    ) {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the function's only precondition is a CPU with AVX2, which std's
            // CPUID test has just confirmed; every memory access in it is a bounds-checked
            // slice access.
            unsafe { channel_features_avx2(spec, lanes, x, out) }
        } else {
            super::channel_features_body(spec, lanes, x, out);
        }
    }
}

/// [`channel_features`] in the instructions of whichever function it is inlined into.
#[inline(always)]
fn channel_features_body(
    spec: &FeatureSpec,
    lanes: &[[f64; LANES]],
    x: &[&[f64]],
    out: &mut [&mut [f64]],
) {
    debug_assert!(x.len() <= LANES && x.len() == out.len());
    let ar_order = spec
        .per_channel
        .contains(&ChannelFeature::Ar)
        .then_some(spec.ar_order);
    let mut w = window_sums(lanes, ar_order);
    let n = lanes.len() as f64;
    let mut ar = [[0.0; LANES]; MAX_AR_ORDER];
    if ar_order.is_some() {
        w.lags[0] = w.ssd;
        yule_walker(n, &mut w.lags, &mut ar[..spec.ar_order]);
    }
    let denom = match spec.variance {
        Variance::Population => n,
        Variance::Sample => n - 1.0,
    };
    for (l, (x, out)) in x.iter().zip(out.iter_mut()).enumerate() {
        let m = w.sum[l] / n;
        let var = w.ssd[l] / denom;
        let mut o = 0;
        for f in &spec.per_channel {
            match f {
                ChannelFeature::Mav => out[o] = w.sum_abs[l] / n,
                ChannelFeature::Rms => out[o] = (w.sum_sq[l] / n).sqrt(),
                ChannelFeature::Var => out[o] = var,
                ChannelFeature::Std => out[o] = var.sqrt(),
                ChannelFeature::Max => out[o] = w.max[l],
                ChannelFeature::Min => out[o] = w.min[l],
                ChannelFeature::Wl => out[o] = w.wl[l],
                ChannelFeature::Ar => {
                    for (k, v) in out[o..o + spec.ar_order].iter_mut().enumerate() {
                        *v = ar[k][l];
                    }
                    o += spec.ar_order;
                    continue;
                }
                ChannelFeature::Mean => out[o] = m,
                _ => out[o] = counted_alone(*f, x, spec.threshold),
            }
            o += 1;
        }
    }
}

/// The features counted one window at a time (ZC, SSC, WAMP, L-scale, MFL, MSR) of window
/// `x`; 0 for the others, which [`channel_features`] sums in lanes.
fn counted_alone(f: ChannelFeature, x: &[f64], threshold: f64) -> f64 {
    match f {
        ChannelFeature::Zc => zero_crossings(x, threshold),
        ChannelFeature::Ssc => slope_sign_changes(x, threshold),
        ChannelFeature::Wamp => x
            .windows(2)
            .filter(|w| (w[1] - w[0]).abs() >= threshold)
            .count() as f64,
        ChannelFeature::Lscale => l_scale(x),
        ChannelFeature::Mfl => {
            let ss: f64 = x.windows(2).map(|w| (w[1] - w[0]) * (w[1] - w[0])).sum();
            // A flat window has no length: its log is clamped at 1e-12 (not -inf).
            ss.sqrt().max(1e-12).log10()
        }
        ChannelFeature::Msr => x.iter().map(|v| v.abs().sqrt()).sum::<f64>() / x.len() as f64,
        _ => 0.0,
    }
}

/// The sums behind the plain statistics and the AR estimate of [`LANES`] windows, lane `l`
/// of each from window `l` alone.
struct WindowSums {
    sum: [f64; LANES],
    sum_abs: [f64; LANES],
    sum_sq: [f64; LANES],
    max: [f64; LANES],
    min: [f64; LANES],
    wl: [f64; LANES],
    /// [`sum_sq_dev`] about the window's mean.
    ssd: [f64; LANES],
    /// `lags[k]`: [`lag_sums`]'s `r[k]` for `k` in `1..=p` (unset without AR).
    lags: [[f64; LANES]; MAX_AR_ORDER + 1],
}

/// One window's sums in each lane, summed side by side: the additions of lane `l` are
/// exactly those of a pass over window `l` alone, in the same order and from the same start
/// (0 for the plain sums, -0.0 where `Iterator::sum` starts), so the features are the same
/// bits as one window at a time, but the four chains of additions overlap. Measured: the
/// features were a fifth of the 3-channel chain's time per sample and of `train`'s, in
/// chains of dependent additions one window after another.
#[inline(always)]
fn window_sums(x: &[[f64; LANES]], ar: Option<usize>) -> WindowSums {
    let n = x.len();
    let mut w = WindowSums {
        sum: [0.0; LANES],
        sum_abs: [0.0; LANES],
        sum_sq: [0.0; LANES],
        max: [f64::NEG_INFINITY; LANES],
        min: [f64::INFINITY; LANES],
        wl: [0.0; LANES],
        ssd: [-0.0; LANES],
        lags: [[-0.0; LANES]; MAX_AR_ORDER + 1],
    };
    let mut prev = x[0];
    for v in x {
        for l in 0..LANES {
            let v = v[l];
            w.sum[l] += v;
            w.sum_abs[l] += v.abs();
            w.sum_sq[l] += v * v;
            w.max[l] = w.max[l].max(v);
            w.min[l] = w.min[l].min(v);
            w.wl[l] += (v - prev[l]).abs();
            prev[l] = v;
        }
    }
    let m: [f64; LANES] = std::array::from_fn(|l| w.sum[l] / n as f64);
    for v in x {
        for l in 0..LANES {
            let d = v[l] - m[l];
            w.ssd[l] += d * d;
        }
    }
    if let Some(p) = ar {
        lag_sums(x, m, p, &mut w.lags);
    }
    w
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

/// Yule-Walker AR coefficients (mean removed, biased autocorrelation, Levinson-Durbin) of
/// each lane's window, `out.len()` = the order (coefficient `k + 1` of lane `l` at
/// `out[k][l]`). Conventions in the crate docs. `r` holds each window's sums: `r[0]` its
/// [`sum_sq_dev`] about the mean, `r[k]` for `k` in `1..=p` [`lag_sums`]'s; `n` is the
/// window's length. The lanes go through the recursion side by side, each with the
/// operations a window alone would take, in the same order; a lane whose window is constant
/// (or broken) gives zeros, and one that becomes perfectly predictable at some order keeps
/// what is solved by then and zeros past it, as one window alone would.
#[inline(always)]
fn yule_walker(n: f64, r: &mut [[f64; LANES]; MAX_AR_ORDER + 1], out: &mut [[f64; LANES]]) {
    match out.len() {
        1..=7 => levinson::<8>(n, r, out),
        _ => levinson::<{ MAX_AR_ORDER + 1 }>(n, r, out),
    }
}

/// [`yule_walker`] with recursion arrays of `S` entries (`S > out.len()`): the usual orders
/// get small ones.
#[inline(always)]
fn levinson<const S: usize>(
    n: f64,
    r: &mut [[f64; LANES]; MAX_AR_ORDER + 1],
    out: &mut [[f64; LANES]],
) {
    let p = out.len();
    debug_assert!(p < S && p <= MAX_AR_ORDER && (p as f64) < n);
    for rk in r.iter_mut().take(p + 1) {
        for v in rk.iter_mut() {
            *v /= n;
        }
    }
    out.iter_mut().for_each(|v| *v = [0.0; LANES]);
    // Lanes still solving; a constant (or broken) window has no dynamics to model.
    let mut live: [bool; LANES] = std::array::from_fn(|l| r[0][l] > 0.0 && r[0][l].is_finite());
    if !live.iter().any(|&v| v) {
        return;
    }
    let mut a = [[0.0; LANES]; S]; // a[1..=order]
    let mut prev = [[0.0; LANES]; S];
    let mut err = r[0];
    for order in 1..=p {
        let mut acc = r[order];
        for j in 1..order {
            for l in 0..LANES {
                acc[l] -= a[j][l] * r[order - j][l];
            }
        }
        let kappa: [f64; LANES] = std::array::from_fn(|l| acc[l] / err[l]);
        prev[..order].copy_from_slice(&a[..order]);
        a[order] = kappa;
        for j in 1..order {
            for l in 0..LANES {
                a[j][l] = prev[j][l] - kappa[l] * prev[order - j][l];
            }
        }
        for l in 0..LANES {
            err[l] *= 1.0 - kappa[l] * kappa[l];
        }
        for l in 0..LANES {
            if live[l] && err[l] <= 0.0 {
                // Perfectly predictable at this order: keep what is solved, zero the rest.
                for (o, c) in out[..order].iter_mut().zip(&a[1..=order]) {
                    o[l] = c[l];
                }
                live[l] = false;
            }
        }
    }
    for l in (0..LANES).filter(|&l| live[l]) {
        for (o, c) in out.iter_mut().zip(&a[1..=p]) {
            o[l] = c[l];
        }
    }
}

/// `r[k][l]` for `k` in `1..=p`: the sum over `i` of `(x[i] - m) * (x[i + k] - m)` for
/// window `x = x[l]` and its mean `m = m[l]`, added in ascending `i` from -0.0 (as
/// `Iterator::sum` adds). The lags are summed side by side in one pass over the window,
/// which gives each the same additions in the same order as a pass per lag, but lets the
/// processor overlap the lags' addition chains (one pass per lag waited on one chain at a
/// time: the AR estimate was most of a window's features). The common orders have a copy
/// with the lag count fixed, so the accumulators stay in registers. The windows of the lanes
/// go side by side too ([`window_sums`]).
#[inline(always)]
fn lag_sums(
    x: &[[f64; LANES]],
    m: [f64; LANES],
    p: usize,
    r: &mut [[f64; LANES]; MAX_AR_ORDER + 1],
) {
    match p {
        1 => lag_sums_fixed::<1>(x, m, r),
        2 => lag_sums_fixed::<2>(x, m, r),
        3 => lag_sums_fixed::<3>(x, m, r),
        4 => lag_sums_fixed::<4>(x, m, r),
        5 => lag_sums_fixed::<5>(x, m, r),
        6 => lag_sums_fixed::<6>(x, m, r),
        _ => {
            for (k, rk) in r.iter_mut().enumerate().take(p + 1).skip(1) {
                for l in 0..LANES {
                    rk[l] = x[..x.len() - k]
                        .iter()
                        .zip(&x[k..])
                        .map(|(a, b)| (a[l] - m[l]) * (b[l] - m[l]))
                        .sum();
                }
            }
        }
    }
}

#[inline(always)]
fn lag_sums_fixed<const P: usize>(
    x: &[[f64; LANES]],
    m: [f64; LANES],
    r: &mut [[f64; LANES]; MAX_AR_ORDER + 1],
) {
    let n = x.len();
    let mut acc = [[-0.0f64; LANES]; P];
    // Every lag has a partner for `i < n - P`; past that, lag `k + 1` only while
    // `i + k + 1 < n`.
    let full = n.saturating_sub(P);
    for i in 0..full {
        let ahead = &x[i + 1..i + 1 + P];
        for l in 0..LANES {
            let a = x[i][l] - m[l];
            for (s, b) in acc.iter_mut().zip(ahead) {
                s[l] += a * (b[l] - m[l]);
            }
        }
    }
    for i in full..n {
        for l in 0..LANES {
            let a = x[i][l] - m[l];
            for (s, b) in acc.iter_mut().zip(&x[i + 1..]) {
                s[l] += a * (b[l] - m[l]);
            }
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
    use super::{LANES, MAX_AR_ORDER, lag_sums};
    use crate::{ChannelFeature, FeatureSpec, Variance};

    /// The per-channel features one window at a time, as the extractor computed them before the
    /// windows went side by side in lanes (kept here as the oracle of
    /// `features_in_lanes_equal_one_window_at_a_time_bit_for_bit`).
    mod one_window {
        use super::super::{
            ChannelFeature, FeatureSpec, MAX_AR_ORDER, Variance, counted_alone, sum_sq_dev,
        };

        pub(super) fn channel_features(spec: &FeatureSpec, x: &[f64], out: &mut [f64]) {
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
                    ChannelFeature::Mean => out[o] = m,
                    // Counted one window at a time in the extractor too.
                    _ => out[o] = counted_alone(*f, x, spec.threshold),
                }
                o += 1;
            }
        }

        fn yule_walker(x: &[f64], m: f64, ssd: f64, out: &mut [f64]) {
            let p = out.len();
            debug_assert!(p <= MAX_AR_ORDER && p < x.len());
            let n = x.len();
            let mut r = [0.0; MAX_AR_ORDER + 1];
            // One pass per lag: the same sums, bit for bit, as the extractor's side-by-side
            // lags (`side_by_side_lag_sums_equal_one_pass_per_lag_bit_for_bit`).
            r[1..=p].copy_from_slice(&super::lag_by_lag(x, m, p));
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
    }

    /// Every per-channel feature of four windows side by side (the AVX2 copy on a CPU with
    /// AVX2, the baseline one too) against each window alone, bit for bit: random windows
    /// with exact zeros of both signs, repeated values, infinities and NaNs, constant
    /// windows, alternating ones and subnormal ones (where the recursion stops early), AR
    /// orders 1 to 9, window lengths 2 to 45, 1 to 4 lanes (any NaN for a NaN).
    #[test]
    fn features_in_lanes_equal_one_window_at_a_time_bit_for_bit() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        // Every feature: the paper's, the raw-signal ones and the mean.
        let mut all: Vec<ChannelFeature> = ChannelFeature::ALL.to_vec();
        all.extend(ChannelFeature::RAW_TD);
        all.push(ChannelFeature::Mean);
        let mut checked = 0;
        // Cases whose AR estimate stopped early (the last coefficient zero, an earlier one
        // not): the subnormal windows make some.
        let mut stopped = 0;
        for case in 0..6000 {
            let ar_order = if case >= 4000 { 9 } else { 1 + case % 9 };
            let window = ar_order + 1 + (next() % 36) as usize;
            let spec = FeatureSpec {
                window,
                ar_order,
                per_channel: all.clone(),
                spatial: false,
                variance: if case % 2 == 0 {
                    Variance::Sample
                } else {
                    Variance::Population
                },
                threshold: 0.01,
            };
            let kind = if case >= 4000 { 5 } else { next() % 6 };
            let k = 1 + (next() % 4) as usize;
            let windows: Vec<Vec<f64>> = (0..k)
                .map(|c| {
                    (0..window)
                        .map(|i| match (kind, next() % 16) {
                            // A constant window, and one that alternates exactly.
                            (0, _) => 2.5,
                            (1, _) => {
                                if (i + c) % 2 == 0 {
                                    1.0
                                } else {
                                    -1.0
                                }
                            }
                            // Products in the subnormal range, where the recursion can
                            // round to a perfectly predictable window (err <= 0).
                            (5, _) => [-3.0, -1.0, 0.0, 1.0, 2.0][(next() % 5) as usize] * 3e-162,
                            (2, 0) => f64::NAN,
                            (2, 1) => f64::INFINITY,
                            (2, 2) => f64::NEG_INFINITY,
                            (_, 3) => 0.0,
                            (_, 4) => -0.0,
                            (_, 5) => 0.5,
                            _ => (next() % 2_000_000) as f64 / 1e3 - 1e3,
                        })
                        .collect()
                })
                .collect();
            let m = spec.per_channel_len();
            let lanes: Vec<[f64; LANES]> = (0..window)
                .map(|i| std::array::from_fn(|l| windows.get(l).map_or(0.0, |w| w[i])))
                .collect();
            let x: Vec<&[f64]> = windows.iter().map(|w| w.as_slice()).collect();
            let mut got = vec![f64::NAN; k * m];
            let mut base = vec![f64::NAN; k * m];
            {
                let mut o: Vec<&mut [f64]> = got.chunks_exact_mut(m).collect();
                super::channel_features(&spec, &lanes, &x, &mut o);
                let mut o: Vec<&mut [f64]> = base.chunks_exact_mut(m).collect();
                super::channel_features_body(&spec, &lanes, &x, &mut o);
            }
            for (c, w) in windows.iter().enumerate() {
                let mut want = vec![f64::NAN; m];
                one_window::channel_features(&spec, w, &mut want);
                let ar = &want[7..7 + ar_order];
                if ar[ar_order - 1] == 0.0 && ar.iter().any(|&v| v != 0.0) {
                    stopped += 1;
                }
                for (j, v) in want.iter().enumerate() {
                    for (what, g) in [("dispatch", &got), ("baseline", &base)] {
                        // A NaN is a NaN: which one an operation on NaNs returns (its sign
                        // and payload) depends on the order of its operands, which Rust
                        // leaves to the compiler.
                        let g = g[c * m + j];
                        assert!(
                            g.to_bits() == v.to_bits() || (g.is_nan() && v.is_nan()),
                            "{what}: channel {c} of {k}, feature {j}: {g} against {v}, \
                             window {w:?}"
                        );
                    }
                }
                checked += 1;
            }
        }
        assert!(checked > 12000, "{checked}");
        assert!(stopped > 0, "no window stopped the recursion early");
    }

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
                // The window in lane `case % LANES`, beside other windows of its length.
                let lane = case % LANES;
                let others: Vec<f64> = x.iter().map(|v| v * 3.0 - 1.0).collect();
                let lanes: Vec<[f64; LANES]> = (0..n)
                    .map(|i| std::array::from_fn(|l| if l == lane { x[i] } else { others[i] }))
                    .collect();
                let mut means = [0.25; LANES];
                means[lane] = m;
                let mut r = [[f64::NAN; LANES]; MAX_AR_ORDER + 1];
                lag_sums(&lanes, means, p, &mut r);
                let want = lag_by_lag(&x, m, p);
                for (k, w) in want.iter().enumerate() {
                    assert_eq!(
                        r[k + 1][lane].to_bits(),
                        w.to_bits(),
                        "lag {} of order {p}, window {x:?}, mean {m}",
                        k + 1
                    );
                }
                let want = lag_by_lag(&others, 0.25, p);
                let other = (lane + 1) % LANES;
                for (k, w) in want.iter().enumerate() {
                    assert_eq!(r[k + 1][other].to_bits(), w.to_bits());
                }
                checked += 1;
            }
        }
        assert_eq!(checked, 9000);
        // Every product a negative zero: the sum's sign shows where it starts (-0.0).
        let x = [0.0, -0.0, 0.0, -0.0, 0.0];
        for p in 1..=4 {
            let mut r = [[f64::NAN; LANES]; MAX_AR_ORDER + 1];
            let lanes: Vec<[f64; LANES]> = x.iter().map(|&v| [v; LANES]).collect();
            lag_sums(&lanes, [0.0; LANES], p, &mut r);
            let want = lag_by_lag(&x, 0.0, p);
            for k in 0..p {
                assert_eq!(
                    r[k + 1][0].to_bits(),
                    want[k].to_bits(),
                    "order {p} lag {}",
                    k + 1
                );
            }
        }
    }
}
