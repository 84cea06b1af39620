//! Window features of the wristemg chain (paper section 3.3, Table I), streaming-first.
//!
//! Principal types:
//! - [`FeatureSpec`]: which features, the window length `N` and the AR order; it knows the
//!   feature vector's length for `K` channels ([`FeatureSpec::len`]) and its column names
//!   ([`FeatureSpec::names`]).
//! - [`FeatureExtractor`]: a causal sliding window over `K` channels in a ring buffer allocated
//!   once; [`FeatureExtractor::push`] takes one frame, [`FeatureExtractor::features`] writes
//!   the feature vector of the window ending at the latest sample into a caller buffer.
//! - [`batch_features`] / [`FeatureMatrix`]: one row per sample from index `N - 1` of a
//!   recording, computed by the same per-sample code.
//!
//! Data flow: normalised envelope (`wristemg-dsp`), channels already selected (e.g. the mRMR
//! top three) -> `FeatureExtractor` -> feature vector -> standardisation / PCA / model
//! (`wristemg-learn`).
//!
//! ```
//! use wristemg_features::{FeatureExtractor, FeatureSpec};
//! let spec = FeatureSpec::paper(); // N = 20, MAV..AR4 per channel, 4 spatial features
//! let mut fx = FeatureExtractor::new(spec.clone(), 3).unwrap();
//! let mut out = vec![0.0; spec.len(3)];
//! let mut ready = false;
//! for t in 0..25 {
//!     let x = t as f64 * 0.1;
//!     ready = fx.push(&[x, 2.0 * x, 0.5]);
//! }
//! assert!(ready);
//! fx.features(&mut out);
//! assert_eq!(spec.names(&[5, 0, 2])[0], "ch6_MAV");
//! assert_eq!(out.len(), 3 * 11 + 4);
//! ```
//!
//! # Conventions
//! - A feature vector is stamped at the window's **last** sample: the row for sample `t` uses
//!   samples `t - N + 1 ..= t` (causal, no look-ahead); the first row is at `t = N - 1`.
//! - Column order: for each channel in the order given, the per-channel features in
//!   [`FeatureSpec::per_channel`] order (AR expands to `AR1..ARp`), then the spatial features
//!   `S_MEAN, S_STD, S_MAX, S_MIN`. Names use 1-based channels (`ch6_MAV` is channel index 5).
//! - Definitions (window `x_0..x_{N-1}`): MAV = mean |x|; RMS = sqrt(mean x^2);
//!   VAR = sum (x - mean)^2 / (N - 1), the **sample** variance ([`Variance::Sample`], the
//!   default; [`Variance::Population`] divides by N); STD = sqrt(VAR); MAX, MIN;
//!   WL = sum of |x_i - x_{i-1}| over the N - 1 differences inside the window.
//! - AR1..ARp: Yule-Walker with the window mean removed and the **biased** autocorrelation
//!   `r_k = (1/N) sum_{i=0}^{N-1-k} y_i y_{i+k}`, `y = x - mean`, solved by Levinson-Durbin;
//!   the sign convention is `y_t = sum_k AR_k y_{t-k} + e_t`. This is the variant that
//!   reproduces the golden vectors (the unbiased `1/(N-k)` form and the non-centred form do
//!   not). A window with zero variance gives AR = 0; if the recursion meets a zero prediction
//!   error (a perfectly predictable window) the remaining coefficients are 0.
//! - About VAR: the golden README and the brief say "population", but the golden numbers
//!   are the `N - 1` form (row 0 of `myo_male0_classe2_features_top3.csv`: ch6 VAR
//!   0.08917890851 = 20/19 x the population value 0.08471996309; STD is its square root).
//!   The spatial std, by contrast, is the population one in the same file, and so here.
//! - Spatial features are taken across the `K` channels at the latest sample: mean,
//!   population std, max, min. With `K = 1` they are **kept** (the column count stays
//!   `K * per_channel + 4`): `S_STD` is then identically 0 and the other three equal the
//!   sample, so standardise with a zero-variance guard downstream, or set
//!   [`FeatureSpec::spatial`] to `false`.
//! - Values are `f64` in the units of the input (dimensionless for a normalised envelope).
//! - This crate is not a general-purpose statistics library: features are computed directly
//!   from the window each time (O(N K p) per call, about a microsecond for the paper's sizes),
//!   which keeps streaming, batch and per-window recomputation bit-identical.
#![deny(missing_docs)]

mod extractor;
mod spec;

pub use extractor::{
    FeatureExtractor, FeatureMatrix, batch_features, spatial_features, window_features,
};
pub use spec::{ChannelFeature, FeatureSpec, MAX_AR_ORDER, SPATIAL_NAMES, Variance};

/// Errors of this crate: bad feature specifications and mismatched input shapes.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum FeatureError {
    /// A specification parameter outside its range.
    #[error("invalid feature spec: {name} = {value}: expected {expected}")]
    InvalidSpec {
        /// The parameter.
        name: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// Input with a different channel count than the extractor was built for.
    #[error("{what}: expected {expected} channels, got {got}")]
    ChannelMismatch {
        /// The operation.
        what: &'static str,
        /// The extractor's channel count.
        expected: usize,
        /// The input's.
        got: usize,
    },
    /// A channel-name list whose length differs from the channel count.
    #[error("{what}: {got} channel labels for {expected} channels")]
    LabelMismatch {
        /// The operation.
        what: &'static str,
        /// Channel count.
        expected: usize,
        /// Labels given.
        got: usize,
    },
    /// A problem building a core type.
    #[error(transparent)]
    Core(#[from] wristemg_core::CoreError),
}
