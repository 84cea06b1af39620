//! Linear discriminant analysis with shrinkage of the pooled covariance.
//!
//! Written here rather than taken from a crate: the Rust crate registry's LDA is part of
//! larger frameworks (ndarray-based, no serde of the fitted model in a stable shape, no
//! allocation-free single-row prediction), while the whole method is a class-mean pass, one
//! covariance and one Cholesky solve with nalgebra, which the crate already uses for the PCA.

use crate::{LearnError, Matrix};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// LDA hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LdaParams {
    /// Shrinkage `g` in [0, 1]: the covariance used is `(1 - g) S + g (tr S / p) I`, with
    /// `S` the pooled within-class covariance. 0 is plain LDA; a little shrinkage keeps the
    /// solve well-conditioned when features are nearly collinear.
    pub shrinkage: f64,
}

impl Default for LdaParams {
    fn default() -> Self {
        Self { shrinkage: 0.01 }
    }
}

/// One LDA answer: the class with the largest discriminant and its posterior share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LdaPrediction {
    /// The class code.
    pub class: u8,
    /// Its posterior probability under the model's Gaussian assumption, in (0, 1].
    pub share: f64,
}

/// A fitted linear discriminant: for class `c`, `score_c(x) = w_c . x + b_c`, with
/// `w_c = Sigma^-1 mu_c` and `b_c = -mu_c . w_c / 2 + ln(prior_c)`; the prediction is the
/// class of the largest score.
///
/// ```
/// use wristemg_learn::{Lda, LdaParams, Matrix};
/// let x = Matrix::from_rows(&[[0.0, 0.1], [0.2, 0.0], [3.0, 3.1], [3.2, 2.9]]).unwrap();
/// let lda = Lda::fit(&x, &[1, 1, 4, 4], LdaParams::default()).unwrap();
/// assert_eq!(lda.predict_one(&[2.8, 3.0]).unwrap().class, 4);
/// assert_eq!(lda.predict_one(&[0.1, 0.2]).unwrap().class, 1);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lda {
    dims: usize,
    classes: Vec<u8>,
    /// `classes.len() x dims`, row-major.
    weights: Vec<f64>,
    bias: Vec<f64>,
}

impl Lda {
    /// Fits on rows `x` with class codes `y`. Errors: fewer than two rows, `y` of another
    /// length, non-finite values, a shrinkage outside [0, 1], or a covariance that stays
    /// singular (all features constant with shrinkage 0).
    pub fn fit(x: &Matrix, y: &[u8], params: LdaParams) -> Result<Self, LearnError> {
        Ok(Self::fit_with_stats(x, y, params)?.0)
    }

    /// [`Lda::fit`], also returning the class means, counts and shrunk pooled covariance it
    /// was built from ([`LdaStats`]), which [`LdaStats::adapted`] re-uses to move the class
    /// means towards a new user's without refitting. The discriminant is the same as
    /// [`Lda::fit`]'s, number for number.
    pub fn fit_with_stats(
        x: &Matrix,
        y: &[u8],
        params: LdaParams,
    ) -> Result<(Self, LdaStats), LearnError> {
        if !(0.0..=1.0).contains(&params.shrinkage) {
            return Err(LearnError::InvalidParam {
                name: "shrinkage",
                value: params.shrinkage.to_string(),
                expected: "a fraction in [0, 1]",
            });
        }
        if x.rows < 2 {
            return Err(LearnError::TooFew {
                what: "lda",
                needed: 2,
                got: x.rows,
            });
        }
        if y.len() != x.rows {
            return Err(LearnError::Shape {
                what: "lda labels",
                expected: x.rows,
                got: y.len(),
            });
        }
        x.check_finite("lda input")?;
        let p = x.cols;
        let mut classes = y.to_vec();
        classes.sort_unstable();
        classes.dedup();
        let nc = classes.len();
        let mut counts = vec![0usize; nc];
        let mut means = vec![0.0; nc * p];
        let slot = |c: u8| classes.binary_search(&c).unwrap_or(0);
        for (r, &c) in x.iter_rows().zip(y) {
            let j = slot(c);
            counts[j] += 1;
            for (m, v) in means[j * p..(j + 1) * p].iter_mut().zip(r) {
                *m += v;
            }
        }
        for (j, &n) in counts.iter().enumerate() {
            means[j * p..(j + 1) * p]
                .iter_mut()
                .for_each(|m| *m /= n as f64);
        }
        // The pooled within-class covariance.
        let dof = if x.rows > nc { x.rows - nc } else { x.rows } as f64;
        let rows = x.iter_rows().zip(y).map(|(r, &c)| {
            let j = slot(c);
            (r, &means[j * p..(j + 1) * p])
        });
        let s = DMatrix::from_row_slice(p, p, &crate::pca::centred_scatter(p, rows, dof));
        let g = params.shrinkage;
        let mu = s.trace() / p as f64;
        let target = if mu > 0.0 { mu } else { 1.0 };
        let mut sigma = s * (1.0 - g);
        for a in 0..p {
            sigma[(a, a)] += g * target;
        }
        let stats = LdaStats {
            dims: p,
            classes,
            counts,
            means,
            covariance: sigma.transpose().as_slice().to_vec(),
        };
        let lda = stats.discriminant(sigma, &stats.means)?;
        Ok((lda, stats))
    }

    /// Input dimension.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The class codes, increasing.
    pub fn classes(&self) -> &[u8] {
        &self.classes
    }

    /// Checks a stored model: distinct increasing classes, weights `classes x dims` and one
    /// bias per class, every number finite.
    pub fn check(&self) -> Result<(), LearnError> {
        let bad = |field: &str, reason: String| LearnError::Invalid {
            field: field.into(),
            reason,
        };
        check_dims_and_classes(self.dims, &self.classes)?;
        let nc = self.classes.len();
        if self.weights.len() != nc.saturating_mul(self.dims) {
            return Err(bad(
                "weights",
                format!(
                    "{} values for {nc} classes x {} dimensions",
                    self.weights.len(),
                    self.dims
                ),
            ));
        }
        if self.bias.len() != nc {
            return Err(bad(
                "bias",
                format!("{} values for {nc} classes", self.bias.len()),
            ));
        }
        if let Some(i) = self.weights.iter().position(|v| !v.is_finite()) {
            return Err(bad(&format!("weights[{i}]"), "not a finite number".into()));
        }
        if let Some(i) = self.bias.iter().position(|v| !v.is_finite()) {
            return Err(bad(&format!("bias[{i}]"), "not a finite number".into()));
        }
        Ok(())
    }

    fn score(&self, j: usize, x: &[f64]) -> f64 {
        let w = &self.weights[j * self.dims..(j + 1) * self.dims];
        w.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() + self.bias[j]
    }

    /// The class of one row and its posterior share. `None` for a row of the wrong length
    /// or with a non-finite value (or a non-finite score). Allocates nothing.
    pub fn predict_one(&self, x: &[f64]) -> Option<LdaPrediction> {
        if x.len() != self.dims || !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        let (mut best, mut top) = (0, f64::NEG_INFINITY);
        for j in 0..self.classes.len() {
            let s = self.score(j, x);
            if !s.is_finite() {
                return None;
            }
            if s > top {
                top = s;
                best = j;
            }
        }
        // Softmax of the scores, shifted by the largest for range; recomputing the scores
        // is cheaper than a scratch buffer for a handful of classes.
        let z: f64 = (0..self.classes.len())
            .map(|j| (self.score(j, x) - top).exp())
            .sum();
        Some(LdaPrediction {
            class: self.classes[best],
            share: 1.0 / z,
        })
    }

    /// The class of each row (`None` where [`Lda::predict_one`] gives none).
    pub fn predict_batch(&self, x: &Matrix) -> Vec<Option<u8>> {
        x.iter_rows()
            .map(|r| self.predict_one(r).map(|p| p.class))
            .collect()
    }
}

/// What an [`Lda`] was fitted from: its classes, their training counts and means, and the
/// shrunk pooled within-class covariance. Kept beside a model that a per-user calibration
/// may adapt ([`LdaStats::adapted`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LdaStats {
    dims: usize,
    classes: Vec<u8>,
    counts: Vec<usize>,
    /// `classes.len() x dims`, row-major.
    means: Vec<f64>,
    /// `dims x dims`, row-major (symmetric).
    covariance: Vec<f64>,
}

impl LdaStats {
    /// Input dimension.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The class codes, increasing.
    pub fn classes(&self) -> &[u8] {
        &self.classes
    }

    /// The training mean of class `classes()[j]`.
    pub fn mean(&self, j: usize) -> &[f64] {
        &self.means[j * self.dims..(j + 1) * self.dims]
    }

    /// Checks stored statistics: shapes, finite numbers, positive counts.
    pub fn check(&self) -> Result<(), LearnError> {
        let bad = |field: &str, reason: String| LearnError::Invalid {
            field: field.into(),
            reason,
        };
        check_dims_and_classes(self.dims, &self.classes)?;
        let nc = self.classes.len();
        if self.counts.len() != nc {
            return Err(bad(
                "counts",
                format!("{} values for {nc} classes", self.counts.len()),
            ));
        }
        if let Some(i) = self.counts.iter().position(|&n| n == 0) {
            return Err(bad(&format!("counts[{i}]"), "0 training rows".into()));
        }
        if self.means.len() != nc.saturating_mul(self.dims) {
            return Err(bad(
                "means",
                format!(
                    "{} values for {nc} classes x {} dimensions",
                    self.means.len(),
                    self.dims
                ),
            ));
        }
        if self.covariance.len() != self.dims.saturating_mul(self.dims) {
            return Err(bad(
                "covariance",
                format!(
                    "{} values for {} x {} dimensions",
                    self.covariance.len(),
                    self.dims,
                    self.dims
                ),
            ));
        }
        if let Some(i) = self.means.iter().position(|v| !v.is_finite()) {
            return Err(bad(&format!("means[{i}]"), "not a finite number".into()));
        }
        if let Some(i) = self.covariance.iter().position(|v| !v.is_finite()) {
            return Err(bad(
                &format!("covariance[{i}]"),
                "not a finite number".into(),
            ));
        }
        Ok(())
    }

    /// The discriminant with class means `means` (`classes x dims`), the stored covariance
    /// and the stored priors.
    fn discriminant(&self, sigma: DMatrix<f64>, means: &[f64]) -> Result<Lda, LearnError> {
        let p = self.dims;
        let nc = self.classes.len();
        let chol = sigma.cholesky().ok_or_else(|| LearnError::Invalid {
            field: "covariance".into(),
            reason: "the pooled within-class covariance is singular: use a shrinkage above 0"
                .into(),
        })?;
        let mut weights = vec![0.0; nc * p];
        let mut bias = vec![0.0; nc];
        let n: usize = self.counts.iter().sum();
        let n = n as f64;
        for j in 0..nc {
            let m = nalgebra::DVector::from_column_slice(&means[j * p..(j + 1) * p]);
            let w = chol.solve(&m);
            weights[j * p..(j + 1) * p].copy_from_slice(w.as_slice());
            bias[j] = -0.5 * m.dot(&w) + (self.counts[j] as f64 / n).ln();
        }
        let lda = Lda {
            dims: p,
            classes: self.classes.clone(),
            weights,
            bias,
        };
        lda.check()?;
        Ok(lda)
    }

    /// The discriminant with each class mean moved towards a new user's:
    /// `(1 - weight) * trained + weight * user` for the classes `user` gives (class code,
    /// mean of the user's rows of that class); the other classes, the covariance and the
    /// priors stay as trained. `weight` 0 gives the trained discriminant. Errors: a weight
    /// outside [0, 1], a class the model does not know, a mean of another length or with
    /// a non-finite value.
    pub fn adapted(&self, user: &[(u8, Vec<f64>)], weight: f64) -> Result<Lda, LearnError> {
        if !(0.0..=1.0).contains(&weight) {
            return Err(LearnError::InvalidParam {
                name: "adaptation weight",
                value: weight.to_string(),
                expected: "a fraction in [0, 1]",
            });
        }
        self.check()?;
        let p = self.dims;
        let mut means = self.means.clone();
        for (c, m) in user {
            let Ok(j) = self.classes.binary_search(c) else {
                return Err(LearnError::Invalid {
                    field: "class".into(),
                    reason: format!("class {c} is not one of the model's {:?}", self.classes),
                });
            };
            if m.len() != p || !m.iter().all(|v| v.is_finite()) {
                return Err(LearnError::Invalid {
                    field: format!("user mean of class {c}"),
                    reason: format!("expected {p} finite values, got {}", m.len()),
                });
            }
            for (t, &u) in means[j * p..(j + 1) * p].iter_mut().zip(m) {
                *t = (1.0 - weight) * *t + weight * u;
            }
        }
        let sigma = DMatrix::from_row_slice(p, p, &self.covariance);
        self.discriminant(sigma, &means)
    }
}

/// The checks a stored LDA and its statistics share: at least one dimension, and a
/// non-empty list of distinct class codes in increasing order.
fn check_dims_and_classes(dims: usize, classes: &[u8]) -> Result<(), LearnError> {
    let bad = |field: &str, reason: &str| LearnError::Invalid {
        field: field.into(),
        reason: reason.into(),
    };
    if dims == 0 {
        return Err(bad("dims", "0 dimensions"));
    }
    if classes.is_empty() || classes.windows(2).any(|w| w[0] >= w[1]) {
        return Err(bad(
            "classes",
            "expected a non-empty list of distinct class codes in increasing order",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two Gaussian-like clouds with a shared, strongly correlated covariance: LDA (which
    /// whitens by the pooled covariance) separates them where the nearest class mean in
    /// plain Euclidean distance does not.
    #[test]
    fn uses_the_pooled_covariance() {
        let mut rows = Vec::new();
        let mut y = Vec::new();
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for i in 0..400 {
            let t = 4.0 * rnd();
            let e = 0.2 * rnd();
            // Long axis along (1, 1); classes differ by 0.6 along (1, -1).
            let off = if i % 2 == 0 { 0.3 } else { -0.3 };
            rows.push([t + e + off, t - e - off]);
            y.push(if i % 2 == 0 { 2 } else { 5 });
        }
        let x = Matrix::from_rows(&rows).unwrap();
        let lda = Lda::fit(&x, &y, LdaParams { shrinkage: 0.0 }).unwrap();
        let right = lda
            .predict_batch(&x)
            .iter()
            .zip(&y)
            .filter(|(p, t)| **p == Some(**t))
            .count();
        assert!(right >= 396, "{right} of 400");
        // A point far along the long axis but on class 2's side stays class 2.
        let p = lda.predict_one(&[1.8 + 0.3, 1.8 - 0.3]).unwrap();
        assert_eq!(p.class, 2);
        assert!(p.share > 0.5 && p.share <= 1.0);
    }

    #[test]
    fn refuses_bad_input_and_bad_rows() {
        let x = Matrix::from_rows(&[[0.0], [1.0], [2.0]]).unwrap();
        assert!(Lda::fit(&x, &[0, 1], LdaParams::default()).is_err());
        assert!(Lda::fit(&x, &[0, 1, 1], LdaParams { shrinkage: 1.5 }).is_err());
        let flat = Matrix::from_rows(&[[1.0], [1.0]]).unwrap();
        assert!(Lda::fit(&flat, &[0, 1], LdaParams { shrinkage: 0.0 }).is_err());
        let lda = Lda::fit(&x, &[0, 1, 1], LdaParams::default()).unwrap();
        assert!(lda.predict_one(&[f64::NAN]).is_none());
        assert!(lda.predict_one(&[1.0, 2.0]).is_none());
        let mut broken = lda.clone();
        broken.bias.pop();
        assert!(broken.check().is_err());
    }

    #[test]
    fn stats_rebuild_the_same_discriminant_and_adapt_the_means() {
        let x = Matrix::from_rows(&[[0.0, 0.1], [0.2, 0.0], [0.1, 0.3], [3.0, 3.1], [3.2, 2.9]])
            .unwrap();
        let y = [1, 1, 1, 4, 4];
        let plain = Lda::fit(&x, &y, LdaParams::default()).unwrap();
        let (lda, stats) = Lda::fit_with_stats(&x, &y, LdaParams::default()).unwrap();
        assert_eq!(plain, lda);
        assert_eq!(stats.adapted(&[], 0.5).unwrap(), lda);
        assert_eq!(stats.adapted(&[(4, vec![9.0, 9.0])], 0.0).unwrap(), lda);
        // A user whose class 4 sits at (1.2, 1.2): trained, (1.4, 1.4) is class 4 only
        // just; moved fully to the user's mean, a point at (1.0, 1.0) becomes class 4.
        assert_eq!(lda.predict_one(&[1.0, 1.0]).unwrap().class, 1);
        let moved = stats.adapted(&[(4, vec![1.2, 1.2])], 1.0).unwrap();
        assert_eq!(moved.predict_one(&[1.0, 1.0]).unwrap().class, 4);
        assert!(stats.adapted(&[(2, vec![0.0, 0.0])], 0.5).is_err());
        assert!(stats.adapted(&[(4, vec![0.0])], 0.5).is_err());
        assert!(stats.adapted(&[(4, vec![0.0, 0.0])], 1.5).is_err());
        let mut broken = stats.clone();
        broken.covariance.pop();
        assert!(broken.check().is_err());
    }
}
