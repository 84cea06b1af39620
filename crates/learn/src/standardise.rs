//! Per-column standardisation: `(x - mean) / std`.

use crate::blocks::{RowBlocks, column_means, for_each_block};
use crate::{LearnError, Matrix};
use serde::{Deserialize, Serialize};

/// Column means and population standard deviations, fitted on training data.
///
/// The scale of a column is its population standard deviation (divide by `n`, as
/// scikit-learn's `StandardScaler`). A column whose standard deviation is below
/// `10 * f64::EPSILON * max(1, |mean|)` (constant up to rounding) gets scale 1, so it is
/// only centred: dividing by a zero or round-off std would blow noise up to order one.
///
/// Not for: robust scaling (outliers move the mean and std) or data with missing values.
///
/// ```
/// use wristemg_learn::{Matrix, Standardiser};
/// let mut x = Matrix::from_rows(&[[1.0, 5.0], [3.0, 5.0]]).unwrap();
/// let s = Standardiser::fit(&x).unwrap();
/// s.transform(&mut x);
/// assert_eq!(x.data, vec![-1.0, 0.0, 1.0, 0.0]);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    mean: Vec<f64>,
    scale: Vec<f64>,
}

impl Standardiser {
    /// Fits the column means and scales. Needs at least one row and finite values.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// assert!(Standardiser::fit(&Matrix::zeros(0, 2)).is_err());
    /// ```
    pub fn fit(x: &Matrix) -> Result<Self, LearnError> {
        Self::fit_blocks(&mut &*x)
    }

    /// [`Standardiser::fit`] on rows read a block at a time ([`RowBlocks`]: a study reads
    /// its folds' training rows from its feature cache this way), equal to it bit for bit:
    /// the same sums in the same row order.
    pub fn fit_blocks(src: &mut dyn RowBlocks) -> Result<Self, LearnError> {
        let (rows, cols) = (src.rows(), src.cols());
        if rows == 0 {
            return Err(LearnError::TooFew {
                what: "standardiser",
                needed: 1,
                got: 0,
            });
        }
        let n = rows as f64;
        let mean = column_means(src, "standardiser input")?;
        // Two passes (mean, then squared deviations) for accuracy on large offsets.
        let mut var = vec![0.0; cols];
        for_each_block(src, |_, b| {
            for r in b.chunks_exact(cols) {
                for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
                    let d = v - m;
                    *s += d * d;
                }
            }
            Ok(())
        })?;
        let scale = var
            .iter()
            .zip(&mean)
            .map(|(s, m)| {
                let sd = (s / n).sqrt();
                if sd <= 10.0 * f64::EPSILON * m.abs().max(1.0) {
                    1.0
                } else {
                    sd
                }
            })
            .collect();
        Ok(Self { mean, scale })
    }

    /// A standardiser from its means and scales, checked as [`Standardiser::check`] does.
    pub fn from_parts(mean: Vec<f64>, scale: Vec<f64>) -> Result<Self, LearnError> {
        let s = Self { mean, scale };
        s.check()?;
        Ok(s)
    }

    /// One standardiser doing `first` then `then`: `((x - m1) / s1 - m2) / s2` is
    /// `(x - (m1 + s1 m2)) / (s1 s2)`, equal up to rounding. Used to put a new user's own
    /// feature statistics in front of a model trained on per-subject standardised
    /// features. Errors: different dimensions.
    ///
    /// ```
    /// # use wristemg_learn::Standardiser;
    /// let a = Standardiser::from_parts(vec![1.0], vec![2.0]).unwrap();
    /// let b = Standardiser::from_parts(vec![0.5], vec![4.0]).unwrap();
    /// let ab = Standardiser::composed(&a, &b).unwrap();
    /// let (mut x, mut y) = ([7.0], [7.0]);
    /// a.transform_row(&mut x);
    /// b.transform_row(&mut x);
    /// ab.transform_row(&mut y);
    /// assert!((x[0] - y[0]).abs() < 1e-12);
    /// ```
    pub fn composed(first: &Standardiser, then: &Standardiser) -> Result<Self, LearnError> {
        if first.dims() != then.dims() {
            return Err(LearnError::Shape {
                what: "composed standardiser",
                expected: first.dims(),
                got: then.dims(),
            });
        }
        let mean = first
            .mean
            .iter()
            .zip(&first.scale)
            .zip(&then.mean)
            .map(|((m1, s1), m2)| m1 + s1 * m2)
            .collect();
        let scale = first
            .scale
            .iter()
            .zip(&then.scale)
            .map(|(s1, s2)| s1 * s2)
            .collect();
        Self::from_parts(mean, scale)
    }

    /// Number of columns.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let s = Standardiser::fit(&Matrix::zeros(2, 3)).unwrap();
    /// assert_eq!(s.dims(), 3);
    /// ```
    pub fn dims(&self) -> usize {
        self.mean.len()
    }

    /// The fitted column means.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let s = Standardiser::fit(&Matrix::new(2, 1, vec![1.0, 3.0]).unwrap()).unwrap();
    /// assert_eq!(s.mean(), &[2.0]);
    /// ```
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The fitted scales (population std, or 1 for constant columns).
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let s = Standardiser::fit(&Matrix::new(2, 1, vec![1.0, 3.0]).unwrap()).unwrap();
    /// assert_eq!(s.scale(), &[1.0]);
    /// ```
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// Checks a stored standardiser: as many means as scales, every value finite, every scale
    /// positive. The error names the field (`mean[3]`, `scale[0]`).
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let s = Standardiser::fit(&Matrix::new(2, 1, vec![1.0, 3.0]).unwrap()).unwrap();
    /// assert!(s.check().is_ok());
    /// ```
    pub fn check(&self) -> Result<(), LearnError> {
        if self.mean.len() != self.scale.len() {
            return Err(LearnError::invalid(
                "scale",
                format!(
                    "{} scales for {} means (one of each per feature)",
                    self.scale.len(),
                    self.mean.len()
                ),
            ));
        }
        if self.mean.is_empty() {
            return Err(LearnError::invalid("mean", "no features"));
        }
        crate::error::check_finite_slice("mean", &self.mean)?;
        crate::error::check_finite_slice("scale", &self.scale)?;
        if let Some(i) = self.scale.iter().position(|&v| v <= 0.0) {
            return Err(LearnError::invalid(
                format!("scale[{i}]"),
                format!("{} is not a positive scale", self.scale[i]),
            ));
        }
        Ok(())
    }

    /// Standardises one row in place; does not allocate (the real-time path). Never panics:
    /// values past [`dims`](Self::dims) are left as they are, non-finite values stay
    /// non-finite.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let s = Standardiser::fit(&Matrix::new(2, 1, vec![0.0, 4.0]).unwrap()).unwrap();
    /// let mut r = [4.0];
    /// s.transform_row(&mut r);
    /// assert_eq!(r, [1.0]);
    /// ```
    pub fn transform_row(&self, row: &mut [f64]) {
        for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
            *v = (*v - m) / s;
        }
    }

    /// Standardises every row in place.
    ///
    /// # Panics
    /// If `x.cols != self.dims()`.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Standardiser};
    /// let mut x = Matrix::new(2, 1, vec![0.0, 4.0]).unwrap();
    /// Standardiser::fit(&x).unwrap().transform(&mut x);
    /// assert_eq!(x.data, vec![-1.0, 1.0]);
    /// ```
    pub fn transform(&self, x: &mut Matrix) {
        assert_eq!(
            x.cols,
            self.dims(),
            "standardiser: column count differs from fit"
        );
        for r in x.data.chunks_exact_mut(self.dims().max(1)) {
            self.transform_row(r);
        }
    }
}
