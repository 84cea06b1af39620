//! Ridge regression on a linear or quadratic expansion of the inputs.
//!
//! Why a hand-written ridge rather than a crate: it is a few lines on top of the nalgebra
//! Cholesky the crate already uses for the PCA, it must predict one row without allocating
//! (the quadratic terms are formed on the fly), and its fitted state must be checkable field
//! by field when a model file is read. A squared-error fit with an L2 penalty on the weights
//! (not the intercept) has the closed form `(X'X + alpha I) w = X'y` on centred columns.
//!
//! With `degree = 2` the inputs are expanded to `x_i` and every product `x_i x_j` with
//! `i <= j` (the explicit feature map of a degree-2 polynomial kernel), which lets a linear
//! fit bend: the force's relation to EMG amplitude is not a straight line.

use crate::{LearnError, Matrix};
use serde::{Deserialize, Serialize};

/// Largest input dimension accepted (the quadratic expansion has `d (d + 3) / 2` terms).
pub const RIDGE_MAX_DIMS: usize = 256;

/// Fit settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgeParams {
    /// L2 penalty on the weights, `>= 0` and finite.
    pub alpha: f64,
    /// 1 (linear) or 2 (linear and quadratic terms).
    pub degree: usize,
}

impl Default for RidgeParams {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            degree: 2,
        }
    }
}

/// A fitted ridge regressor.
///
/// ```
/// use wristemg_learn::{Matrix, Ridge, RidgeParams};
/// let x = Matrix::from_rows(&[[0.0], [1.0], [2.0], [3.0], [4.0]]).unwrap();
/// let y: Vec<f64> = (0..5).map(|i| 1.0 + 2.0 * (i * i) as f64).collect();
/// let r = Ridge::fit(&x, &y, RidgeParams { alpha: 0.0, degree: 2 }).unwrap();
/// assert!((r.predict_one(&[5.0]) - 51.0).abs() < 1e-6);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ridge {
    dims: usize,
    degree: usize,
    /// Mean of each expanded term over the training rows.
    mean: Vec<f64>,
    /// Weight of each expanded term (applied to the centred term).
    weights: Vec<f64>,
    /// The training target's mean.
    intercept: f64,
}

/// Number of expanded terms for `d` inputs.
fn terms(d: usize, degree: usize) -> usize {
    if degree == 2 { d + d * (d + 1) / 2 } else { d }
}

/// Calls `f(k, value)` for each expanded term of `x`, in order.
#[inline]
fn expand(x: &[f64], degree: usize, mut f: impl FnMut(usize, f64)) {
    let d = x.len();
    for (i, &v) in x.iter().enumerate() {
        f(i, v);
    }
    if degree == 2 {
        let mut k = d;
        for i in 0..d {
            for j in i..d {
                f(k, x[i] * x[j]);
                k += 1;
            }
        }
    }
}

impl Ridge {
    /// Fits on rows of `x` against `y`. Errors: fewer than 2 rows, a length mismatch,
    /// non-finite values, `alpha` negative or not finite, `degree` not 1 or 2, more than
    /// [`RIDGE_MAX_DIMS`] columns, or a singular system (only possible with `alpha = 0`).
    pub fn fit(x: &Matrix, y: &[f64], params: RidgeParams) -> Result<Self, LearnError> {
        if !(params.alpha >= 0.0 && params.alpha.is_finite()) {
            return Err(LearnError::InvalidParam {
                name: "alpha",
                value: params.alpha.to_string(),
                expected: "a finite penalty, 0 or more",
            });
        }
        if !(1..=2).contains(&params.degree) {
            return Err(LearnError::InvalidParam {
                name: "degree",
                value: params.degree.to_string(),
                expected: "1 (linear) or 2 (quadratic)",
            });
        }
        if x.cols == 0 || x.cols > RIDGE_MAX_DIMS {
            return Err(LearnError::InvalidParam {
                name: "dims",
                value: x.cols.to_string(),
                expected: "1 to 256 input columns",
            });
        }
        if y.len() != x.rows {
            return Err(LearnError::Shape {
                what: "ridge targets",
                expected: x.rows,
                got: y.len(),
            });
        }
        if x.rows < 2 {
            return Err(LearnError::TooFew {
                what: "ridge regression",
                needed: 2,
                got: x.rows,
            });
        }
        x.check_finite("ridge inputs")?;
        if let Some(i) = y.iter().position(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite {
                what: "ridge targets",
                row: i,
                col: 0,
            });
        }
        let p = terms(x.cols, params.degree);
        let n = x.rows as f64;
        let mut mean = vec![0.0; p];
        for r in x.iter_rows() {
            expand(r, params.degree, |k, v| mean[k] += v);
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let ybar = y.iter().sum::<f64>() / n;
        // Normal equations on the centred terms, accumulated a row at a time.
        let mut a = nalgebra::DMatrix::<f64>::zeros(p, p);
        let mut b = nalgebra::DVector::<f64>::zeros(p);
        let mut z = vec![0.0; p];
        for (r, &t) in x.iter_rows().zip(y) {
            expand(r, params.degree, |k, v| z[k] = v - mean[k]);
            let dy = t - ybar;
            for i in 0..p {
                b[i] += z[i] * dy;
                for j in i..p {
                    a[(i, j)] += z[i] * z[j];
                }
            }
        }
        for i in 0..p {
            a[(i, i)] += params.alpha;
            for j in 0..i {
                a[(i, j)] = a[(j, i)];
            }
        }
        let chol = a.cholesky().ok_or_else(|| {
            LearnError::invalid(
                "weights",
                "the normal equations are singular (constant or collinear inputs with no \
                 penalty): use alpha > 0",
            )
        })?;
        let w = chol.solve(&b);
        let r = Self {
            dims: x.cols,
            degree: params.degree,
            mean,
            weights: w.iter().copied().collect(),
            intercept: ybar,
        };
        r.check()?;
        Ok(r)
    }

    /// Input dimension.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// 1 (linear) or 2 (quadratic).
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// Checks a stored regressor: `dims` 1 to [`RIDGE_MAX_DIMS`], `degree` 1 or 2, `mean`
    /// and `weights` one value per expanded term, every number finite. The error names the
    /// field.
    pub fn check(&self) -> Result<(), LearnError> {
        if !(1..=RIDGE_MAX_DIMS).contains(&self.dims) {
            return Err(LearnError::invalid(
                "dims",
                format!("{} dimensions, expected 1 to {RIDGE_MAX_DIMS}", self.dims),
            ));
        }
        if !(1..=2).contains(&self.degree) {
            return Err(LearnError::invalid(
                "degree",
                format!("{}, expected 1 (linear) or 2 (quadratic)", self.degree),
            ));
        }
        let p = terms(self.dims, self.degree);
        for (name, v) in [("mean", &self.mean), ("weights", &self.weights)] {
            if v.len() != p {
                return Err(LearnError::invalid(
                    name,
                    format!(
                        "{} values, but {} dimensions of degree {} give {p} terms",
                        v.len(),
                        self.dims,
                        self.degree
                    ),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(LearnError::invalid(
                    format!("{name}[{i}]"),
                    "not a finite number",
                ));
            }
        }
        if !self.intercept.is_finite() {
            return Err(LearnError::invalid("intercept", "not a finite number"));
        }
        Ok(())
    }

    /// Predicts one row (no allocation). A row of the wrong length gives NaN.
    pub fn predict_one(&self, x: &[f64]) -> f64 {
        if x.len() != self.dims {
            return f64::NAN;
        }
        let mut s = self.intercept;
        expand(x, self.degree, |k, v| {
            s += self.weights[k] * (v - self.mean[k])
        });
        s
    }

    /// Predicts every row.
    pub fn predict(&self, x: &Matrix) -> Vec<f64> {
        x.iter_rows().map(|r| self.predict_one(r)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data() -> (Matrix, Vec<f64>) {
        // y = 0.5 + 2 a - b + 0.25 a b, on a grid.
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for i in 0..7 {
            for j in 0..5 {
                let (a, b) = (i as f64 * 0.5, j as f64 - 2.0);
                rows.push([a, b]);
                y.push(0.5 + 2.0 * a - b + 0.25 * a * b);
            }
        }
        (Matrix::from_rows(&rows).unwrap(), y)
    }

    #[test]
    fn quadratic_fit_recovers_a_quadratic_and_linear_does_not() {
        let (x, y) = data();
        let q = Ridge::fit(
            &x,
            &y,
            RidgeParams {
                alpha: 0.0,
                degree: 2,
            },
        )
        .unwrap();
        for (r, t) in x.iter_rows().zip(&y) {
            assert!((q.predict_one(r) - t).abs() < 1e-9);
        }
        let l = Ridge::fit(
            &x,
            &y,
            RidgeParams {
                alpha: 0.0,
                degree: 1,
            },
        )
        .unwrap();
        let worst = x
            .iter_rows()
            .zip(&y)
            .map(|(r, t)| (l.predict_one(r) - t).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.1, "a line cannot fit the product term ({worst})");
        assert_eq!(q.predict(&x).len(), x.rows);
        assert!(q.predict_one(&[1.0]).is_nan());
    }

    #[test]
    fn the_penalty_shrinks_the_weights() {
        let (x, y) = data();
        let norm = |alpha| {
            let r = Ridge::fit(&x, &y, RidgeParams { alpha, degree: 1 }).unwrap();
            r.weights.iter().map(|w| w * w).sum::<f64>()
        };
        assert!(norm(1000.0) < 0.5 * norm(0.0));
    }

    #[test]
    fn bad_settings_and_inputs_are_refused() {
        let (x, y) = data();
        for p in [
            RidgeParams {
                alpha: -1.0,
                degree: 1,
            },
            RidgeParams {
                alpha: f64::NAN,
                degree: 1,
            },
            RidgeParams {
                alpha: 1.0,
                degree: 3,
            },
        ] {
            assert!(Ridge::fit(&x, &y, p).is_err(), "{p:?}");
        }
        assert!(Ridge::fit(&x, &y[1..], RidgeParams::default()).is_err());
        let mut bad = y.clone();
        bad[3] = f64::INFINITY;
        assert!(Ridge::fit(&x, &bad, RidgeParams::default()).is_err());
        // A constant column with no penalty: singular.
        let c = Matrix::from_rows(&[[1.0], [1.0], [1.0]]).unwrap();
        let e = Ridge::fit(
            &c,
            &[1.0, 2.0, 3.0],
            RidgeParams {
                alpha: 0.0,
                degree: 1,
            },
        );
        assert!(e.is_err());
    }

    #[test]
    fn check_names_the_corrupted_field() {
        let (x, y) = data();
        let r = Ridge::fit(&x, &y, RidgeParams::default()).unwrap();
        r.check().unwrap();
        let field = |m: Ridge| match m.check() {
            Err(LearnError::Invalid { field, .. }) => field,
            other => panic!("expected a refusal, got {other:?}"),
        };
        let mut m = r.clone();
        m.weights.pop();
        assert_eq!(field(m), "weights");
        let mut m = r.clone();
        m.mean[2] = f64::NAN;
        assert_eq!(field(m), "mean[2]");
        let mut m = r.clone();
        m.degree = 0;
        assert_eq!(field(m), "degree");
        let mut m = r.clone();
        m.dims = 0;
        assert_eq!(field(m), "dims");
        let mut m = r.clone();
        m.intercept = f64::INFINITY;
        assert_eq!(field(m), "intercept");
        let mut m = r;
        m.dims = 3;
        assert_eq!(field(m), "mean");
    }
}
