//! A small dense row-major matrix: one row per instance, one column per feature.

use crate::LearnError;
use serde::{Deserialize, Serialize};

/// A dense row-major matrix of `f64`: element `(r, c)` is `data[r * cols + c]`.
///
/// Rows are instances and columns are features throughout this crate.
///
/// Deserialising checks the shape: `data` must hold exactly `rows * cols` values (a stored
/// matrix shorter or longer than its stated size is refused, nothing is indexed past it).
///
/// ```
/// use wristemg_learn::Matrix;
/// let m = Matrix::from_rows(&[[1.0, 2.0], [3.0, 4.0]]).unwrap();
/// assert_eq!(m.row(1), &[3.0, 4.0]);
/// assert_eq!(m.column(0), vec![1.0, 3.0]);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(try_from = "MatrixParts")]
pub struct Matrix {
    /// Number of rows (instances).
    pub rows: usize,
    /// Number of columns (features).
    pub cols: usize,
    /// The values, row-major.
    pub data: Vec<f64>,
}

/// [`Matrix`] as stored, before its shape is checked.
#[derive(Deserialize)]
pub(crate) struct MatrixParts {
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) data: Vec<f64>,
}

impl TryFrom<MatrixParts> for Matrix {
    type Error = String;
    fn try_from(f: MatrixParts) -> Result<Self, String> {
        match f.rows.checked_mul(f.cols) {
            Some(n) if n == f.data.len() => Ok(Self {
                rows: f.rows,
                cols: f.cols,
                data: f.data,
            }),
            _ => Err(format!(
                "matrix of {} rows x {} columns holds {} values (data is not rows x cols long)",
                f.rows,
                f.cols,
                f.data.len()
            )),
        }
    }
}

impl Matrix {
    /// Builds from a flat row-major buffer of `rows * cols` values.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// assert!(Matrix::new(2, 2, vec![0.0; 3]).is_err());
    /// ```
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Self, LearnError> {
        let expected = rows.checked_mul(cols).ok_or(LearnError::Shape {
            what: "matrix",
            expected: usize::MAX,
            got: data.len(),
        })?;
        if data.len() != expected {
            return Err(LearnError::Shape {
                what: "matrix",
                expected,
                got: data.len(),
            });
        }
        Ok(Self { rows, cols, data })
    }

    /// A `rows x cols` matrix of zeros.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// assert_eq!(Matrix::zeros(2, 3).data.len(), 6);
    /// ```
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// [`Matrix::zeros`], or [`LearnError::OutOfMemory`] naming `what` (a closure, called only
    /// on failure) when the buffer cannot be allocated, instead of aborting the process.
    ///
    /// ```
    /// # use wristemg_learn::{LearnError, Matrix};
    /// assert_eq!(Matrix::try_zeros(2, 3, || "x".into()).unwrap(), Matrix::zeros(2, 3));
    /// let e = Matrix::try_zeros(usize::MAX / 4, 4, || "a huge matrix".into()).unwrap_err();
    /// assert!(matches!(e, LearnError::OutOfMemory { .. }), "{e}");
    /// ```
    pub fn try_zeros(
        rows: usize,
        cols: usize,
        what: impl FnOnce() -> String,
    ) -> Result<Self, LearnError> {
        let n = rows.checked_mul(cols);
        let mut data = Vec::new();
        let reserved = match n {
            Some(n) => wristemg_core::alloc::fallible(|| data.try_reserve_exact(n)).is_ok(),
            None => false,
        };
        if !reserved {
            return Err(LearnError::OutOfMemory {
                what: format!("{} ({rows} x {cols})", what()),
                bytes: rows as u128 * cols as u128 * std::mem::size_of::<f64>() as u128,
            });
        }
        data.resize(rows * cols, 0.0);
        Ok(Self { rows, cols, data })
    }

    /// Builds from rows of equal length. Zero rows give a `0 x 0` matrix.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// assert!(Matrix::from_rows(&[vec![1.0], vec![1.0, 2.0]]).is_err());
    /// ```
    pub fn from_rows<R: AsRef<[f64]>>(rows: &[R]) -> Result<Self, LearnError> {
        let cols = rows.first().map_or(0, |r| r.as_ref().len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            let r = r.as_ref();
            if r.len() != cols {
                return Err(LearnError::Shape {
                    what: "matrix row",
                    expected: cols,
                    got: r.len(),
                });
            }
            data.extend_from_slice(r);
        }
        Ok(Self {
            rows: rows.len(),
            cols,
            data,
        })
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= rows`.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::new(2, 1, vec![5.0, 6.0]).unwrap();
    /// assert_eq!(m.row(0), &[5.0]);
    /// ```
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row `i`, mutable.
    ///
    /// # Panics
    /// If `i >= rows`.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let mut m = Matrix::zeros(1, 2);
    /// m.row_mut(0)[1] = 3.0;
    /// assert_eq!(m.data, vec![0.0, 3.0]);
    /// ```
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Iterates over the rows.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::new(3, 1, vec![1.0, 2.0, 3.0]).unwrap();
    /// assert_eq!(m.iter_rows().count(), 3);
    /// ```
    pub fn iter_rows(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        (0..self.rows).map(move |i| self.row(i))
    }

    /// Column `j` copied into a vector.
    ///
    /// # Panics
    /// If `j >= cols`.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::from_rows(&[[1.0, 2.0], [3.0, 4.0]]).unwrap();
    /// assert_eq!(m.column(1), vec![2.0, 4.0]);
    /// ```
    pub fn column(&self, j: usize) -> Vec<f64> {
        assert!(
            j < self.cols,
            "column {j} out of range ({} columns)",
            self.cols
        );
        (0..self.rows)
            .map(|i| self.data[i * self.cols + j])
            .collect()
    }

    /// The listed rows, in the order given (e.g. one fold's training instances).
    ///
    /// # Panics
    /// If an index is out of range.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::new(3, 1, vec![1.0, 2.0, 3.0]).unwrap();
    /// assert_eq!(m.select_rows(&[2, 0]).data, vec![3.0, 1.0]);
    /// ```
    pub fn select_rows(&self, idx: &[usize]) -> Matrix {
        let mut data = Vec::with_capacity(idx.len() * self.cols);
        for &i in idx {
            data.extend_from_slice(self.row(i));
        }
        Matrix {
            rows: idx.len(),
            cols: self.cols,
            data,
        }
    }

    /// The listed columns, in the order given (e.g. the features of selected channels).
    ///
    /// # Panics
    /// If an index is out of range.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::from_rows(&[[1.0, 2.0, 3.0]]).unwrap();
    /// assert_eq!(m.select_cols(&[2, 0]).data, vec![3.0, 1.0]);
    /// ```
    pub fn select_cols(&self, idx: &[usize]) -> Matrix {
        let mut data = Vec::with_capacity(idx.len() * self.rows);
        for r in self.iter_rows() {
            data.extend(idx.iter().map(|&j| r[j]));
        }
        Matrix {
            rows: self.rows,
            cols: idx.len(),
            data,
        }
    }

    /// Checks that every value is finite; the error names the first offending element.
    ///
    /// ```
    /// # use wristemg_learn::Matrix;
    /// let m = Matrix::new(1, 2, vec![1.0, f64::NAN]).unwrap();
    /// assert!(m.check_finite("x").is_err());
    /// ```
    pub fn check_finite(&self, what: &'static str) -> Result<(), LearnError> {
        match self.data.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(p) => Err(LearnError::NonFinite {
                what,
                row: p / self.cols.max(1),
                col: p % self.cols.max(1),
            }),
        }
    }
}
