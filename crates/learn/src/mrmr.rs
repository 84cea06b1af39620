//! Minimum-redundancy maximum-relevance ranking of channels (Peng, Long & Ding 2005).

use crate::{LearnError, Matrix};
use serde::{Deserialize, Serialize};

/// How relevance and redundancy combine at each step (Peng et al. 2005, eq. 8-9 and the
/// MIQ variant of Ding & Peng 2005).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum MrmrCriterion {
    /// Mutual information quotient: relevance / mean redundancy.
    #[default]
    Miq,
    /// Mutual information difference: relevance - mean redundancy.
    Mid,
}

/// mRMR settings.
///
/// ```
/// use wristemg_learn::{MrmrParams, MrmrCriterion};
/// let p = MrmrParams::default();
/// assert_eq!((p.bins, p.criterion), (32, MrmrCriterion::Miq));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MrmrParams {
    /// Equal-frequency bins per channel (and for a continuous target).
    pub bins: usize,
    /// The selection criterion.
    pub criterion: MrmrCriterion,
}

impl Default for MrmrParams {
    fn default() -> Self {
        Self {
            bins: 32,
            criterion: MrmrCriterion::Miq,
        }
    }
}

/// What the channels are ranked against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MrmrTarget<'a> {
    /// Class codes (gesture recognition), used as they are.
    Classes(&'a [u8]),
    /// A continuous target (force estimation), discretised like the channels.
    Continuous(&'a [f64]),
}

/// The result of [`mrmr`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MrmrRanking {
    /// Channels (columns), best first.
    pub order: Vec<usize>,
    /// Normalised score of each channel, indexed by channel; sums to 1.
    pub scores: Vec<f64>,
    /// `I(x_j; y)` in nats, indexed by channel.
    pub relevance: Vec<f64>,
    /// The criterion value at the step each channel was picked (relevance for the first
    /// pick), indexed by channel, before normalisation.
    pub criterion_values: Vec<f64>,
}

/// Floor on the mean redundancy in the MIQ quotient, so a channel independent of every
/// picked one gets a large finite score instead of infinity.
pub const MIQ_REDUNDANCY_FLOOR: f64 = 1e-12;

/// Equal-frequency discretisation into `bins` codes `0..bins`.
///
/// The rule reproduces NumPy: edges are `numpy.quantile(x, linspace(0, 1, bins + 1))`
/// (linear interpolation between order statistics, NumPy's two-sided `lerp`), and the code
/// of a value is the number of inner edges `<= value` (`numpy.digitize(x, edges[1:-1])`).
/// Repeated edges (heavy ties) are kept; they leave some codes empty, which does not change
/// any mutual information. A value equal to an edge goes to the upper bin, so a value tied
/// across several edges shares a bin with the values above it up to the next distinct edge
/// (NumPy's behaviour; it matters only for data with large runs of equal values, such as
/// clipped or quantised signals).
///
/// ```
/// use wristemg_learn::equal_frequency_bins;
/// assert_eq!(equal_frequency_bins(&[4.0, 1.0, 3.0, 2.0], 2), vec![1, 0, 1, 0]);
/// ```
pub fn equal_frequency_bins(values: &[f64], bins: usize) -> Vec<u32> {
    let n = values.len();
    if n == 0 || bins <= 1 {
        return vec![0; n];
    }
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    let inner: Vec<f64> = (1..bins)
        .map(|k| {
            let h = (n - 1) as f64 * (k as f64 / bins as f64);
            let lo = (h.floor() as usize).min(n - 1);
            let hi = (lo + 1).min(n - 1);
            let t = h - lo as f64;
            let (a, b) = (s[lo], s[hi]);
            let diff = b - a;
            if t >= 0.5 {
                b - diff * (1.0 - t)
            } else {
                a + diff * t
            }
        })
        .collect();
    values
        .iter()
        .map(|v| inner.partition_point(|e| e <= v) as u32)
        .collect()
}

/// Plug-in mutual information (nats) between two code sequences of equal length.
///
/// `I = Σ p(a,b) ln(p(a,b) / (p(a) p(b)))` over the joint histogram.
///
/// # Panics
/// If the lengths differ.
///
/// ```
/// use wristemg_learn::mutual_information;
/// let a = [0, 0, 1, 1];
/// assert!((mutual_information(&a, &a) - 2f64.ln()).abs() < 1e-12);
/// assert!(mutual_information(&a, &[0, 1, 0, 1]).abs() < 1e-12);
/// ```
pub fn mutual_information(a: &[u32], b: &[u32]) -> f64 {
    assert_eq!(a.len(), b.len(), "mutual_information: lengths differ");
    let n = a.len();
    if n == 0 {
        return 0.0;
    }
    let na = a.iter().max().map_or(0, |m| *m as usize + 1);
    let nb = b.iter().max().map_or(0, |m| *m as usize + 1);
    let mut joint = vec![0u64; na * nb];
    let mut ca = vec![0u64; na];
    let mut cb = vec![0u64; nb];
    for (&x, &y) in a.iter().zip(b) {
        joint[x as usize * nb + y as usize] += 1;
        ca[x as usize] += 1;
        cb[y as usize] += 1;
    }
    let nf = n as f64;
    let mut mi = 0.0;
    for i in 0..na {
        for j in 0..nb {
            let c = joint[i * nb + j];
            if c > 0 {
                let c = c as f64;
                mi += c / nf * (c * nf / (ca[i] as f64 * cb[j] as f64)).ln();
            }
        }
    }
    mi.max(0.0)
}

/// Ranks the columns of `x` (channels; rows are instances) by mRMR.
///
/// Relevance of channel `j` is `I(x_j; y)` on the discretised values; the first pick is the
/// most relevant channel; each later pick maximises the criterion over the channels left,
/// with redundancy = mean `I(x_j; x_s)` over the channels `s` already picked. Ties go to
/// the lower channel index. The score of a channel is the criterion value at the step it
/// was picked (its relevance for the first pick), and scores are divided by their sum.
/// With [`MrmrCriterion::Mid`] a criterion value can be negative; the division by the sum
/// is kept as is (the sum is the sum of the signed values).
///
/// Errors: no rows, no columns, a target length differing from the rows, fewer than 2
/// bins, or non-finite values.
///
/// ```
/// use wristemg_learn::{mrmr, Matrix, MrmrParams, MrmrTarget};
/// // Column 1 copies the class, column 0 is half informative, column 2 duplicates column 1.
/// let x = Matrix::from_rows(&[[0.0, 0.0, 0.0], [0.0, 1.0, 1.0], [1.0, 2.0, 2.0], [1.0, 3.0, 3.0]]).unwrap();
/// let r = mrmr(&x, MrmrTarget::Classes(&[0, 1, 2, 3]), &MrmrParams { bins: 4, ..MrmrParams::default() }).unwrap();
/// assert_eq!(r.order[0], 1);
/// assert!((r.scores.iter().sum::<f64>() - 1.0).abs() < 1e-12);
/// ```
pub fn mrmr(
    x: &Matrix,
    target: MrmrTarget<'_>,
    params: &MrmrParams,
) -> Result<MrmrRanking, LearnError> {
    if params.bins < 2 {
        return Err(LearnError::InvalidParam {
            name: "bins",
            value: params.bins.to_string(),
            expected: "at least 2",
        });
    }
    if x.rows == 0 {
        return Err(LearnError::TooFew {
            what: "mrmr",
            needed: 1,
            got: 0,
        });
    }
    if x.cols == 0 {
        return Err(LearnError::Shape {
            what: "mrmr channels",
            expected: 1,
            got: 0,
        });
    }
    x.check_finite("mrmr channels")?;
    let y: Vec<u32> = match target {
        MrmrTarget::Classes(c) => {
            if c.len() != x.rows {
                return Err(LearnError::Shape {
                    what: "mrmr target",
                    expected: x.rows,
                    got: c.len(),
                });
            }
            c.iter().map(|&v| v as u32).collect()
        }
        MrmrTarget::Continuous(v) => {
            if v.len() != x.rows {
                return Err(LearnError::Shape {
                    what: "mrmr target",
                    expected: x.rows,
                    got: v.len(),
                });
            }
            if let Some(p) = v.iter().position(|t| !t.is_finite()) {
                return Err(LearnError::NonFinite {
                    what: "mrmr target",
                    row: p,
                    col: 0,
                });
            }
            equal_frequency_bins(v, params.bins)
        }
    };
    let d = x.cols;
    let codes: Vec<Vec<u32>> = (0..d)
        .map(|j| equal_frequency_bins(&x.column(j), params.bins))
        .collect();
    let relevance: Vec<f64> = codes.iter().map(|c| mutual_information(c, &y)).collect();
    let mut picked: Vec<usize> = Vec::with_capacity(d);
    let mut criterion_values = vec![0.0; d];
    // Sum of redundancy with the picked channels, per channel.
    let mut red_sum = vec![0.0; d];
    let mut first = 0;
    for j in 1..d {
        if relevance[j] > relevance[first] {
            first = j;
        }
    }
    picked.push(first);
    criterion_values[first] = relevance[first];
    while picked.len() < d {
        let last = *picked.last().expect("at least one pick");
        for j in 0..d {
            if !picked.contains(&j) {
                red_sum[j] += mutual_information(&codes[j], &codes[last]);
            }
        }
        let m = picked.len() as f64;
        let mut best: Option<(usize, f64)> = None;
        for j in (0..d).filter(|j| !picked.contains(j)) {
            let red = red_sum[j] / m;
            let v = match params.criterion {
                MrmrCriterion::Miq => relevance[j] / red.max(MIQ_REDUNDANCY_FLOOR),
                MrmrCriterion::Mid => relevance[j] - red,
            };
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((j, v));
            }
        }
        let (j, v) = best.expect("a channel is left");
        picked.push(j);
        criterion_values[j] = v;
    }
    let total: f64 = criterion_values.iter().sum();
    let scores = criterion_values
        .iter()
        .map(|v| {
            if total != 0.0 {
                v / total
            } else {
                1.0 / d as f64
            }
        })
        .collect();
    Ok(MrmrRanking {
        order: picked,
        scores,
        relevance,
        criterion_values,
    })
}
