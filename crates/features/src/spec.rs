//! What to compute: [`FeatureSpec`].

use crate::FeatureError;
use serde::{Deserialize, Serialize};

/// The largest AR order supported (the Levinson-Durbin recursion works in fixed-size stack
/// arrays so that [`crate::FeatureExtractor::features`] needs no scratch memory).
pub const MAX_AR_ORDER: usize = 32;

/// Names of the spatial features, in column order.
pub const SPATIAL_NAMES: [&str; 4] = ["S_MEAN", "S_STD", "S_MAX", "S_MIN"];

/// The denominator of the per-channel VAR (and so STD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Variance {
    /// Divide by `N` (numpy's `ddof=0`).
    Population,
    /// Divide by `N - 1` (numpy's `ddof=1`, MATLAB's `var`): what the golden vectors use.
    #[default]
    Sample,
}

/// A per-channel time-domain feature (paper Table I).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum ChannelFeature {
    /// Mean absolute value.
    Mav,
    /// Root mean square.
    Rms,
    /// Variance (denominator chosen by [`FeatureSpec::variance`]).
    Var,
    /// Standard deviation, the square root of VAR.
    Std,
    /// Maximum.
    Max,
    /// Minimum.
    Min,
    /// Waveform length (sum of absolute first differences inside the window).
    Wl,
    /// Autoregressive coefficients `AR1..ARp` (p = [`FeatureSpec::ar_order`]).
    Ar,
    /// Zero crossings (Hudgins): sign changes between neighbours whose step is at least
    /// [`FeatureSpec::threshold`].
    Zc,
    /// Slope sign changes (Hudgins): inner samples where the slope turns, with both steps'
    /// product at least the threshold squared.
    Ssc,
    /// Willison amplitude: steps between neighbours of at least the threshold.
    Wamp,
    /// L-scale, the second L-moment: half the mean absolute difference over all pairs.
    Lscale,
    /// Maximum fractal length: log10 of the root of the summed squared steps.
    Mfl,
    /// Mean square root: the mean of sqrt(|x|).
    Msr,
    /// Mean (signed): the window's level, for an envelope from which a rest level was
    /// subtracted (where MAV would fold the values below rest upwards).
    Mean,
}

impl ChannelFeature {
    /// Every feature in the paper's (and the golden file's) order.
    pub const ALL: [ChannelFeature; 8] = [
        ChannelFeature::Mav,
        ChannelFeature::Rms,
        ChannelFeature::Var,
        ChannelFeature::Std,
        ChannelFeature::Max,
        ChannelFeature::Min,
        ChannelFeature::Wl,
        ChannelFeature::Ar,
    ];

    /// The raw-signal time-domain features added beyond the paper's set (Hudgins' counts,
    /// WAMP and the LS4 members L-scale, MFL, MSR), in this order.
    pub const RAW_TD: [ChannelFeature; 6] = [
        ChannelFeature::Zc,
        ChannelFeature::Ssc,
        ChannelFeature::Wamp,
        ChannelFeature::Lscale,
        ChannelFeature::Mfl,
        ChannelFeature::Msr,
    ];

    /// The column-name stem (`MAV`, ..., `AR`).
    pub fn name(self) -> &'static str {
        match self {
            ChannelFeature::Mav => "MAV",
            ChannelFeature::Rms => "RMS",
            ChannelFeature::Var => "VAR",
            ChannelFeature::Std => "STD",
            ChannelFeature::Max => "MAX",
            ChannelFeature::Min => "MIN",
            ChannelFeature::Wl => "WL",
            ChannelFeature::Ar => "AR",
            ChannelFeature::Zc => "ZC",
            ChannelFeature::Ssc => "SSC",
            ChannelFeature::Wamp => "WAMP",
            ChannelFeature::Lscale => "LS",
            ChannelFeature::Mfl => "MFL",
            ChannelFeature::Msr => "MSR",
            ChannelFeature::Mean => "MEAN",
        }
    }

    /// How the feature changes when the signal is multiplied by `s > 0`: `Some(e)` when it
    /// is multiplied by `s^e` (MAV, RMS, STD, MAX, MIN, WL, LS, MEAN: 1; VAR: 2; AR: 0), `None`
    /// when it is not a power of the scale (the thresholded counts ZC, SSC, WAMP, and MFL,
    /// MSR), so that rescaling cached values is not allowed.
    pub fn scale_exponent(self) -> Option<i32> {
        match self {
            ChannelFeature::Var => Some(2),
            ChannelFeature::Ar => Some(0),
            ChannelFeature::Mav
            | ChannelFeature::Rms
            | ChannelFeature::Std
            | ChannelFeature::Max
            | ChannelFeature::Min
            | ChannelFeature::Wl
            | ChannelFeature::Lscale
            | ChannelFeature::Mean => Some(1),
            ChannelFeature::Zc
            | ChannelFeature::Ssc
            | ChannelFeature::Wamp
            | ChannelFeature::Mfl
            | ChannelFeature::Msr => None,
        }
    }
}

/// Which features to compute, over which window.
///
/// ```
/// use wristemg_features::{ChannelFeature, FeatureSpec};
/// let spec = FeatureSpec {
///     window: 10,
///     ar_order: 2,
///     per_channel: vec![ChannelFeature::Rms, ChannelFeature::Ar],
///     spatial: false,
///     ..FeatureSpec::paper()
/// };
/// assert_eq!(spec.len(2), 6);
/// assert_eq!(spec.names(&[0, 7]), ["ch1_RMS", "ch1_AR1", "ch1_AR2", "ch8_RMS", "ch8_AR1", "ch8_AR2"]);
/// assert!(FeatureSpec { window: 0, ..FeatureSpec::paper() }.check().is_err());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureSpec {
    /// Window length `N` in samples (20 in the golden vectors: 0.2 s at 100 Hz).
    pub window: usize,
    /// AR model order `p` (used when `per_channel` contains [`ChannelFeature::Ar`]).
    pub ar_order: usize,
    /// Per-channel features, in column order.
    pub per_channel: Vec<ChannelFeature>,
    /// Whether to append the four spatial features.
    pub spatial: bool,
    /// The denominator of the per-channel VAR and STD (the spatial std is always the
    /// population one, as in the golden vectors).
    pub variance: Variance,
    /// The dead zone of ZC, SSC and WAMP, in the input's units (0 counts every change).
    #[serde(default)]
    pub threshold: f64,
}

impl Default for FeatureSpec {
    fn default() -> Self {
        Self::paper()
    }
}

impl FeatureSpec {
    /// The paper's set (Table I) with the golden vectors' settings: N = 20, AR order 4,
    /// all per-channel features, spatial features on, sample variance (`N - 1`).
    pub fn paper() -> Self {
        Self {
            window: 20,
            ar_order: 4,
            per_channel: ChannelFeature::ALL.to_vec(),
            spatial: true,
            variance: Variance::Sample,
            threshold: 0.0,
        }
    }

    /// Validates: window >= 1 (>= 2 for a sample variance); with AR, `1 <= ar_order <= MAX_AR_ORDER` and
    /// `ar_order < window`; no feature listed twice; at least one feature in total.
    pub fn check(&self) -> Result<(), FeatureError> {
        let bad = |name, value: String, expected: String| {
            Err(FeatureError::InvalidSpec {
                name,
                value,
                expected,
            })
        };
        if self.window == 0 {
            return bad("window", "0".into(), "at least 1 sample".into());
        }
        let uses_var = self.per_channel.contains(&ChannelFeature::Var)
            || self.per_channel.contains(&ChannelFeature::Std);
        if self.window == 1 && uses_var && self.variance == Variance::Sample {
            return bad(
                "window",
                "1".into(),
                "at least 2 samples for a sample variance (or Variance::Population)".into(),
            );
        }
        if self.per_channel.contains(&ChannelFeature::Ar)
            && (self.ar_order == 0 || self.ar_order > MAX_AR_ORDER || self.ar_order >= self.window)
        {
            return bad(
                "ar_order",
                self.ar_order.to_string(),
                format!(
                    "1..={MAX_AR_ORDER} and below the window length {}",
                    self.window
                ),
            );
        }
        if !(self.threshold >= 0.0 && self.threshold.is_finite()) {
            return bad(
                "threshold",
                self.threshold.to_string(),
                "a finite value, 0 or more".into(),
            );
        }
        for (i, f) in self.per_channel.iter().enumerate() {
            if self.per_channel[..i].contains(f) {
                return bad(
                    "per_channel",
                    format!("{:?}", self.per_channel),
                    format!("each feature at most once ({} repeats)", f.name()),
                );
            }
        }
        if self.per_channel.is_empty() && !self.spatial {
            return bad(
                "per_channel",
                "[]".into(),
                "at least one feature (or spatial = true)".into(),
            );
        }
        Ok(())
    }

    /// Number of values per channel (AR counts `ar_order`).
    pub fn per_channel_len(&self) -> usize {
        self.per_channel
            .iter()
            .map(|f| match f {
                ChannelFeature::Ar => self.ar_order,
                _ => 1,
            })
            .sum()
    }

    /// Length of the feature vector for `k` channels.
    pub fn len(&self, k: usize) -> usize {
        k * self.per_channel_len() + if self.spatial { SPATIAL_NAMES.len() } else { 0 }
    }

    /// True when the vector for `k` channels would be empty.
    pub fn is_empty(&self, k: usize) -> bool {
        self.len(k) == 0
    }

    /// Column names for the channels given (0-based indices, printed 1-based: `ch6_MAV` for
    /// index 5), in the order of the extractor's frames.
    pub fn names(&self, channels: &[usize]) -> Vec<String> {
        let mut v = Vec::with_capacity(self.len(channels.len()));
        for &c in channels {
            for f in &self.per_channel {
                match f {
                    ChannelFeature::Ar => {
                        v.extend((1..=self.ar_order).map(|i| format!("ch{}_AR{i}", c + 1)))
                    }
                    _ => v.push(format!("ch{}_{}", c + 1, f.name())),
                }
            }
        }
        if self.spatial {
            v.extend(SPATIAL_NAMES.iter().map(|s| s.to_string()));
        }
        v
    }
}
