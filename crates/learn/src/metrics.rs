//! Classification and regression metrics.

use crate::LearnError;
use serde::{Deserialize, Serialize};

fn same_len(what: &'static str, a: usize, b: usize) -> Result<(), LearnError> {
    if a != b {
        return Err(LearnError::Shape {
            what,
            expected: a,
            got: b,
        });
    }
    if a == 0 {
        return Err(LearnError::TooFew {
            what,
            needed: 1,
            got: 0,
        });
    }
    Ok(())
}

/// Fraction of predictions equal to the truth.
///
/// ```
/// use wristemg_learn::accuracy;
/// assert_eq!(accuracy(&[0, 1, 1, 2], &[0, 1, 2, 2]).unwrap(), 0.75);
/// ```
pub fn accuracy(truth: &[u8], pred: &[u8]) -> Result<f64, LearnError> {
    same_len("accuracy predictions", truth.len(), pred.len())?;
    let hit = truth.iter().zip(pred).filter(|(a, b)| a == b).count();
    Ok(hit as f64 / truth.len() as f64)
}

/// Mean per-class recall over the classes present in `truth` (scikit-learn's
/// `balanced_accuracy_score`).
///
/// ```
/// use wristemg_learn::balanced_accuracy;
/// // class 0: 2/2, class 1: 0/1 -> 0.5
/// assert_eq!(balanced_accuracy(&[0, 0, 1], &[0, 0, 0]).unwrap(), 0.5);
/// ```
pub fn balanced_accuracy(truth: &[u8], pred: &[u8]) -> Result<f64, LearnError> {
    Ok(ConfusionMatrix::new(truth, pred)?.balanced_accuracy())
}

/// A confusion matrix: rows are true classes, columns predicted classes, both in the order
/// of `classes`.
///
/// ```
/// use wristemg_learn::ConfusionMatrix;
/// let c = ConfusionMatrix::new(&[0, 0, 2], &[0, 2, 2]).unwrap();
/// assert_eq!(c.classes, vec![0, 2]);
/// assert_eq!(c.count(0, 1), 1); // a true 0 predicted as 2
/// assert_eq!(c.recall(), vec![Some(0.5), Some(1.0)]);
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfusionMatrix {
    /// The class codes labelling rows and columns, ascending.
    pub classes: Vec<u8>,
    /// Counts, row-major `classes.len() x classes.len()`.
    pub counts: Vec<u64>,
}

impl ConfusionMatrix {
    /// Builds with the classes found in either sequence.
    pub fn new(truth: &[u8], pred: &[u8]) -> Result<Self, LearnError> {
        let mut classes: Vec<u8> = truth.iter().chain(pred).copied().collect();
        classes.sort_unstable();
        classes.dedup();
        Self::with_classes(truth, pred, &classes)
    }

    /// Builds with a given class list (e.g. all six gestures even if one never occurs).
    /// Errors if a label is not in the list.
    ///
    /// ```
    /// # use wristemg_learn::ConfusionMatrix;
    /// assert!(ConfusionMatrix::with_classes(&[0, 3], &[0, 0], &[0, 1]).is_err());
    /// let c = ConfusionMatrix::with_classes(&[1], &[1], &[0, 1]).unwrap();
    /// assert_eq!(c.recall(), vec![None, Some(1.0)]);
    /// ```
    pub fn with_classes(truth: &[u8], pred: &[u8], classes: &[u8]) -> Result<Self, LearnError> {
        same_len("confusion predictions", truth.len(), pred.len())?;
        let mut lut = [usize::MAX; 256];
        for (i, &c) in classes.iter().enumerate() {
            lut[c as usize] = i;
        }
        let m = classes.len();
        let mut counts = vec![0u64; m * m];
        for (row, (&t, &p)) in truth.iter().zip(pred).enumerate() {
            let (a, b) = (lut[t as usize], lut[p as usize]);
            if a == usize::MAX || b == usize::MAX {
                return Err(LearnError::InvalidParam {
                    name: "class label",
                    value: format!("{} at instance {row}", if a == usize::MAX { t } else { p }),
                    expected: "a code in the class list",
                });
            }
            counts[a * m + b] += 1;
        }
        Ok(Self {
            classes: classes.to_vec(),
            counts,
        })
    }

    /// Count of instances of true class index `i` predicted as class index `j`
    /// (indices into `classes`).
    pub fn count(&self, i: usize, j: usize) -> u64 {
        self.counts[i * self.classes.len() + j]
    }

    /// Recall per class (`None` for a class with no true instances).
    pub fn recall(&self) -> Vec<Option<f64>> {
        let m = self.classes.len();
        (0..m)
            .map(|i| {
                let row: u64 = self.counts[i * m..(i + 1) * m].iter().sum();
                (row > 0).then(|| self.count(i, i) as f64 / row as f64)
            })
            .collect()
    }

    /// Mean recall over classes with true instances.
    pub fn balanced_accuracy(&self) -> f64 {
        let r: Vec<f64> = self.recall().into_iter().flatten().collect();
        r.iter().sum::<f64>() / r.len().max(1) as f64
    }

    /// Trace over total.
    pub fn accuracy(&self) -> f64 {
        let m = self.classes.len();
        let total: u64 = self.counts.iter().sum();
        let diag: u64 = (0..m).map(|i| self.count(i, i)).sum();
        diag as f64 / total.max(1) as f64
    }
}

/// Root-mean-square error.
///
/// ```
/// use wristemg_learn::rmse;
/// assert_eq!(rmse(&[0.0, 0.0], &[3.0, -3.0]).unwrap(), 3.0);
/// ```
pub fn rmse(truth: &[f64], pred: &[f64]) -> Result<f64, LearnError> {
    same_len("rmse predictions", truth.len(), pred.len())?;
    let s: f64 = truth.iter().zip(pred).map(|(t, p)| (p - t) * (p - t)).sum();
    Ok((s / truth.len() as f64).sqrt())
}

/// Which samples enter the MdAPE.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MdapeThreshold {
    /// True value `> min + fraction * (max - min)` of the true values (default 0.05): drops
    /// the near-rest samples, whose percentage error is unbounded as the truth nears zero.
    RangeFraction(f64),
    /// True value `> t`.
    Absolute(f64),
}

impl Default for MdapeThreshold {
    fn default() -> Self {
        MdapeThreshold::RangeFraction(0.05)
    }
}

/// Median absolute percentage error, `median(|pred - true| / |true|) * 100`, over the
/// samples selected by `threshold` (and with a non-zero truth). The median of an even
/// count is the mean of the two middle values (NumPy).
///
/// Errors if no sample qualifies.
///
/// ```
/// use wristemg_learn::{mdape, MdapeThreshold};
/// let t = [0.0, 10.0, 20.0, 40.0];
/// let p = [5.0, 11.0, 18.0, 40.0];
/// // 0.0 is at the minimum and is dropped; errors 10%, 10%, 0% -> median 10%.
/// assert!((mdape(&t, &p, MdapeThreshold::default()).unwrap() - 10.0).abs() < 1e-12);
/// ```
pub fn mdape(truth: &[f64], pred: &[f64], threshold: MdapeThreshold) -> Result<f64, LearnError> {
    same_len("mdape predictions", truth.len(), pred.len())?;
    let cut = match threshold {
        MdapeThreshold::RangeFraction(f) => {
            let lo = truth.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = truth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            lo + f * (hi - lo)
        }
        MdapeThreshold::Absolute(t) => t,
    };
    let mut e: Vec<f64> = truth
        .iter()
        .zip(pred)
        .filter(|(t, _)| **t > cut && **t != 0.0)
        .map(|(t, p)| (p - t).abs() / t.abs() * 100.0)
        .collect();
    if e.is_empty() {
        return Err(LearnError::TooFew {
            what: "mdape samples above the threshold",
            needed: 1,
            got: 0,
        });
    }
    e.sort_by(f64::total_cmp);
    let m = e.len();
    Ok(if m % 2 == 1 {
        e[m / 2]
    } else {
        (e[m / 2 - 1] + e[m / 2]) / 2.0
    })
}

/// Coefficient of determination `1 - SS_res / SS_tot`. A constant truth gives 1 for a
/// perfect prediction and 0 otherwise (scikit-learn's convention).
///
/// ```
/// use wristemg_learn::r2;
/// assert_eq!(r2(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]).unwrap(), 1.0);
/// assert_eq!(r2(&[1.0, 2.0, 3.0], &[2.0, 2.0, 2.0]).unwrap(), 0.0);
/// ```
pub fn r2(truth: &[f64], pred: &[f64]) -> Result<f64, LearnError> {
    same_len("r2 predictions", truth.len(), pred.len())?;
    let mean = truth.iter().sum::<f64>() / truth.len() as f64;
    let ss_tot: f64 = truth.iter().map(|t| (t - mean) * (t - mean)).sum();
    let ss_res: f64 = truth.iter().zip(pred).map(|(t, p)| (t - p) * (t - p)).sum();
    Ok(if ss_tot == 0.0 {
        if ss_res == 0.0 { 1.0 } else { 0.0 }
    } else {
        1.0 - ss_res / ss_tot
    })
}
