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
    mutual_information_of(a, b)
}

/// [`mutual_information`] for codes of any unsigned width (the ranking keeps its channels'
/// codes in 16 bits: a quarter of its memory on a whole data set's instances).
fn mutual_information_of<A: Copy + Into<u32>, B: Copy + Into<u32>>(a: &[A], b: &[B]) -> f64 {
    assert_eq!(a.len(), b.len(), "mutual_information: lengths differ");
    let n = a.len();
    if n == 0 {
        return 0.0;
    }
    let na = a
        .iter()
        .map(|&m| m.into())
        .max()
        .map_or(0, |m| m as usize + 1);
    let nb = b
        .iter()
        .map(|&m| m.into())
        .max()
        .map_or(0, |m| m as usize + 1);
    let mut joint = vec![0u64; na * nb];
    let mut ca = vec![0u64; na];
    let mut cb = vec![0u64; nb];
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x.into() as usize, y.into() as usize);
        joint[x * nb + y] += 1;
        ca[x] += 1;
        cb[y] += 1;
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
/// Errors: no rows, no columns, a target length differing from the rows, bins outside 2
/// to 65536, or non-finite values.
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
    mrmr_columns(
        x.rows,
        x.cols,
        &mut |j, out| {
            for (o, r) in out.iter_mut().zip(x.iter_rows()) {
                *o = r[j];
            }
        },
        target,
        params,
    )
}

/// [`mrmr`] on `rows x cols` values handed out a column at a time: `column(j, out)` writes
/// column `j` into `out` (`rows` long). The same ranking as [`mrmr`] on the matrix of those
/// columns, and the same errors (a non-finite value is named by its first occurrence in row
/// order), without the matrix: a study ranks a whole data set's channels this way
/// (docs/PERFORMANCE.md, "Peak memory of a study").
pub fn mrmr_columns(
    rows: usize,
    cols: usize,
    column: &mut dyn FnMut(usize, &mut [f64]),
    target: MrmrTarget<'_>,
    params: &MrmrParams,
) -> Result<MrmrRanking, LearnError> {
    // At most 2^16 bins: the codes are kept in 16 bits (and a joint histogram of more
    // bins than that would take tens of gigabytes).
    if !(2..=1 << 16).contains(&params.bins) {
        return Err(LearnError::InvalidParam {
            name: "bins",
            value: params.bins.to_string(),
            expected: "2 to 65536",
        });
    }
    if rows == 0 {
        return Err(LearnError::TooFew {
            what: "mrmr",
            needed: 1,
            got: 0,
        });
    }
    if cols == 0 {
        return Err(LearnError::Shape {
            what: "mrmr channels",
            expected: 1,
            got: 0,
        });
    }
    let (codes, bad) = column_codes(rows, cols, column, params.bins);
    rank_codes(rows, &codes, bad, target, params)
}

/// Each column's equal-frequency codes, and the first non-finite value in row order
/// (row, column), if any.
fn column_codes(
    rows: usize,
    cols: usize,
    column: &mut dyn FnMut(usize, &mut [f64]),
    bins: usize,
) -> (Vec<Vec<u16>>, Option<(usize, usize)>) {
    let mut col = vec![0.0; rows];
    let mut bad: Option<(usize, usize)> = None;
    let codes = (0..cols)
        .map(|j| {
            column(j, &mut col);
            if let Some(r) = col.iter().position(|v| !v.is_finite())
                && bad.is_none_or(|(br, _)| r < br)
            {
                bad = Some((r, j));
            }
            // Codes are below `bins`, at most 2^16 (checked by the caller).
            equal_frequency_bins(&col, bins)
                .into_iter()
                .map(|c| c as u16)
                .collect()
        })
        .collect();
    (codes, bad)
}

/// The ranking from the channels' codes ([`mrmr_columns`] past its checks of the shape).
fn rank_codes(
    rows: usize,
    codes: &[Vec<u16>],
    bad: Option<(usize, usize)>,
    target: MrmrTarget<'_>,
    params: &MrmrParams,
) -> Result<MrmrRanking, LearnError> {
    if let Some((row, col)) = bad {
        return Err(LearnError::NonFinite {
            what: "mrmr channels",
            row,
            col,
        });
    }
    let y: Vec<u32> = match target {
        MrmrTarget::Classes(c) => {
            if c.len() != rows {
                return Err(LearnError::Shape {
                    what: "mrmr target",
                    expected: rows,
                    got: c.len(),
                });
            }
            c.iter().map(|&v| v as u32).collect()
        }
        MrmrTarget::Continuous(v) => {
            if v.len() != rows {
                return Err(LearnError::Shape {
                    what: "mrmr target",
                    expected: rows,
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
    let d = codes.len();
    let relevance: Vec<f64> = codes.iter().map(|c| mutual_information_of(c, &y)).collect();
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
                red_sum[j] += mutual_information_of(&codes[j], &codes[last]);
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
