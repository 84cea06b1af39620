//! What the study reports: metrics keyed by channel set, per subject and on average.
//!
//! Keys are typed ([`ChannelSet`], [`ChannelList`], channel counts); in JSON they appear as
//! their labels (`"3"` for the top 3 channels, `"{2,5,8}"` for a fixed set, 1-based).

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;
use wristemg_learn::{ConfusionMatrix, MrmrRanking};

/// A fixed list of channels, 0-based in code, shown 1-based in braces (`{2,5,8}`).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ChannelList(pub Vec<usize>);

impl ChannelList {
    /// The channels, 0-based.
    pub fn channels(&self) -> &[usize] {
        &self.0
    }

    /// How many channels.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True for no channel.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl fmt::Display for ChannelList {
    /// Honours width and alignment (`{:>8}`), as a string label would.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let inner: Vec<String> = self.0.iter().map(|c| (c + 1).to_string()).collect();
        f.pad(&format!("{{{}}}", inner.join(",")))
    }
}

/// Why a channel-set label could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{label}' is not a channel set: expected a count like 3 or a 1-based list like {{2,5,8}}")]
pub struct ChannelSetParseError {
    /// The label.
    pub label: String,
}

impl FromStr for ChannelList {
    type Err = ChannelSetParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ChannelSetParseError { label: s.into() };
        let inner = s
            .trim()
            .strip_prefix('{')
            .and_then(|r| r.strip_suffix('}'))
            .ok_or_else(bad)?;
        inner
            .split(',')
            .filter(|c| !c.trim().is_empty())
            .map(|c| match c.trim().parse::<usize>() {
                Ok(n) if n >= 1 => Ok(n - 1),
                _ => Err(bad()),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(ChannelList)
    }
}

/// A channel set evaluated by the study.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ChannelSet {
    /// The top k of each fold's mRMR ranking.
    TopK(usize),
    /// A fixed set.
    Fixed(ChannelList),
}

impl ChannelSet {
    /// `3` or `{2,5,8}` (1-based), as in the JSON keys.
    pub fn label(&self) -> String {
        self.to_string()
    }

    /// The k of a top-k set.
    pub fn top_k(&self) -> Option<usize> {
        match self {
            ChannelSet::TopK(k) => Some(*k),
            ChannelSet::Fixed(_) => None,
        }
    }
}

impl fmt::Display for ChannelSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ChannelSet::TopK(k) => f.pad(&k.to_string()),
            ChannelSet::Fixed(c) => c.fmt(f),
        }
    }
}

impl FromStr for ChannelSet {
    type Err = ChannelSetParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().starts_with('{') {
            return s.parse().map(ChannelSet::Fixed);
        }
        match s.trim().parse::<usize>() {
            Ok(k) if k >= 1 => Ok(ChannelSet::TopK(k)),
            _ => Err(ChannelSetParseError { label: s.into() }),
        }
    }
}

macro_rules! serde_as_label {
    ($t:ty) => {
        impl Serialize for $t {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.collect_str(self)
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let s = String::deserialize(d)?;
                s.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}
serde_as_label!(ChannelSet);
serde_as_label!(ChannelList);

/// A metric value: accuracy for GR, an error triple for FE.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Metric {
    /// GR accuracy in [0, 1].
    Accuracy(f64),
    /// FE errors.
    Force {
        /// Root-mean-square error, in units of the 95th-percentile force.
        rmse: f64,
        /// Median absolute percentage error, %.
        mdape: f64,
        /// Coefficient of determination.
        r2: f64,
    },
}

impl Metric {
    /// The mean of metrics of one kind (`None` for none).
    pub(crate) fn mean(ms: &[Metric]) -> Option<Metric> {
        if ms.is_empty() {
            return None;
        }
        let n = ms.len() as f64;
        Some(match ms[0] {
            Metric::Accuracy(_) => Metric::Accuracy(
                ms.iter()
                    .map(|m| {
                        if let Metric::Accuracy(a) = m {
                            *a
                        } else {
                            f64::NAN
                        }
                    })
                    .sum::<f64>()
                    / n,
            ),
            Metric::Force { .. } => {
                let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
                for m in ms {
                    if let Metric::Force { rmse, mdape, r2 } = m {
                        a += rmse;
                        b += mdape;
                        c += r2;
                    }
                }
                Metric::Force {
                    rmse: a / n,
                    mdape: b / n,
                    r2: c / n,
                }
            }
        })
    }

    /// True when `self` is better than `other` (higher accuracy, lower RMSE); false for
    /// metrics of two kinds.
    pub(crate) fn better_than(&self, other: &Metric) -> bool {
        match (self, other) {
            (Metric::Accuracy(x), Metric::Accuracy(y)) => x > y,
            (Metric::Force { rmse: x, .. }, Metric::Force { rmse: y, .. }) => x < y,
            _ => false,
        }
    }

    /// The headline number: accuracy in % for GR, MdAPE in % for FE.
    pub fn headline(&self) -> f64 {
        match self {
            Metric::Accuracy(a) => 100.0 * a,
            Metric::Force { mdape, .. } => *mdape,
        }
    }
}

/// A ranking in 1-based channel numbers.
///
/// `order` lists channels best first; `scores` and `relevance` are indexed by channel
/// (`scores[0]` is channel 1's), not by rank; `scores_in_order` repeats the scores in
/// `order`'s order (`scores_in_order[0]` is the best channel's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankingOut {
    /// Channels, best first, 1-based.
    pub order: Vec<usize>,
    /// Normalised mRMR score of channel 1..K, in channel order (sums to 1).
    pub scores: Vec<f64>,
    /// Relevance (mutual information with the target, nats) of channel 1..K, in channel
    /// order.
    pub relevance: Vec<f64>,
    /// The scores in `order`'s order: `scores_in_order[i]` is the score of `order[i]`.
    #[serde(default)]
    pub scores_in_order: Vec<f64>,
}

impl From<&MrmrRanking> for RankingOut {
    fn from(r: &MrmrRanking) -> Self {
        Self {
            order: r.order.iter().map(|c| c + 1).collect(),
            scores: r.scores.clone(),
            relevance: r.relevance.clone(),
            scores_in_order: r
                .order
                .iter()
                .map(|&c| r.scores.get(c).copied().unwrap_or(f64::NAN))
                .collect(),
        }
    }
}

/// One subject's (or, for `loso`, one left-out subject's) result.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SubjectResult {
    /// Subject id.
    pub subject: String,
    /// Test instances evaluated.
    pub instances: usize,
    /// mRMR ranking on all the subject's instances (descriptive; each fold ranks on its
    /// training part).
    pub ranking: RankingOut,
    /// Metric by channel set (JSON keys `"1"`..`"8"`, `"{2,5,8}"`).
    pub by_set: BTreeMap<ChannelSet, Metric>,
    /// GR: balanced accuracy by channel set.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub balanced_by_set: BTreeMap<ChannelSet, f64>,
    /// GR: confusion matrix and per-class recall by channel set.
    #[serde(skip_serializing_if = "BTreeMap::is_empty", default)]
    pub confusion_by_set: BTreeMap<ChannelSet, Confusion>,
    /// Mean PCA components kept by channel set.
    pub pca_components: BTreeMap<ChannelSet, f64>,
    /// Exhaustive search: the best subset of each size and its metric (with `exhaustive`).
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub best_subsets: Vec<BestSubset>,
    /// Calibrated `loso`: what the subject's calibration found (channel shift, and by
    /// channel set the adaptation weight), absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub calibration: Option<serde_json::Value>,
}

/// A confusion matrix with gesture names (GR).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confusion {
    /// Class names labelling rows (true) and columns (predicted).
    pub classes: Vec<String>,
    /// Counts, one row per true class.
    pub counts: Vec<Vec<u64>>,
    /// Recall of each class (null when the class has no true instance).
    pub recall: Vec<Option<f64>>,
}

impl From<&ConfusionMatrix> for Confusion {
    fn from(c: &ConfusionMatrix) -> Self {
        let m = c.classes.len();
        Self {
            classes: c
                .classes
                .iter()
                .map(|&k| {
                    wristemg_core::Gesture::from_code(k)
                        .map_or_else(|| k.to_string(), |g| g.name().to_string())
                })
                .collect(),
            counts: (0..m)
                .map(|i| (0..m).map(|j| c.count(i, j)).collect())
                .collect(),
            recall: c.recall(),
        }
    }
}

/// The best channel subset of one size.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BestSubset {
    /// Subset size.
    pub k: usize,
    /// Channels, 1-based.
    pub channels: Vec<usize>,
    /// Its metric.
    pub metric: Metric,
}

/// The study's result under one scheme.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyResult {
    /// `gr` or `fe`.
    pub task: String,
    /// Scheme name.
    pub cv: String,
    /// Whether the scheme keeps test windows apart from training windows in time.
    pub leakage_free: bool,
    /// Envelope filter mode.
    pub envelope: String,
    /// Mean over subjects of the metric by top-k channel count (JSON keys `"1"`..`"8"`): GR
    /// accuracy in [0, 1]; FE `{rmse, mdape, r2}`.
    pub mean_by_k: BTreeMap<usize, Metric>,
    /// Mean over subjects for each fixed channel set (JSON key like `"{2,5,8}"`, 1-based).
    pub fixed: BTreeMap<ChannelList, Metric>,
    /// Mean PCA components by channel set.
    pub pca_components: BTreeMap<ChannelSet, f64>,
    /// Per subject.
    pub per_subject: Vec<SubjectResult>,
    /// mRMR ranking pooled over all subjects' instances.
    pub ranking: RankingOut,
    /// Subjects, recordings and instances used.
    pub data: DataSummary,
}

/// What the study ran on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DataSummary {
    /// Subjects.
    pub subjects: usize,
    /// Recordings that gave instances.
    pub recordings: usize,
    /// Instances.
    pub instances: usize,
    /// Instance stride.
    pub stride: usize,
    /// Where the normalisation constants came from.
    pub normalisation: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_set_keys_read_back_and_order_top_k_by_count() {
        let sets = [
            ChannelSet::TopK(2),
            ChannelSet::TopK(10),
            ChannelSet::Fixed(ChannelList(vec![1, 4, 7])),
        ];
        let labels: Vec<String> = sets.iter().map(ChannelSet::label).collect();
        assert_eq!(labels, ["2", "10", "{2,5,8}"]);
        assert_eq!(format!("[{:>8}]", sets[2]), "[ {2,5,8}]");
        for (s, l) in sets.iter().zip(&labels) {
            assert_eq!(&l.parse::<ChannelSet>().unwrap(), s);
        }
        let mut m = BTreeMap::new();
        for (i, s) in sets.iter().rev().enumerate() {
            m.insert(s.clone(), i);
        }
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(json, r#"{"2":2,"10":1,"{2,5,8}":0}"#);
        let back: BTreeMap<ChannelSet, usize> = serde_json::from_str(&json).unwrap();
        assert_eq!(back, m);
        for bad in ["0", "{0}", "x", "{2,5"] {
            assert!(bad.parse::<ChannelSet>().is_err(), "{bad}");
        }
    }
}
