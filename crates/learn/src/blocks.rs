//! Feature rows handed out a block at a time, so a fit can read its training set from where
//! it is kept (a study's feature cache) without a matrix of its own.
//!
//! Why: a study fold's training matrix (and, beside it, its PCA projection) was what put a
//! study's peak memory over the bound: the cache already holds every instance's
//! features, and the matrix was a rescaled copy of a part of it (docs/PERFORMANCE.md,
//! "Peak memory of a study"). [`Standardiser::fit_blocks`](crate::Standardiser::fit_blocks),
//! [`Pca::fit_blocks`](crate::Pca::fit_blocks) and
//! [`Pca::transform_blocks`](crate::Pca::transform_blocks) read a [`RowBlocks`] in row order,
//! as their matrix forms read the matrix (those are the same code over one block), so both
//! give the same numbers bit for bit.

use crate::{LearnError, Matrix, Standardiser};

/// A sequence of feature rows of one width, read in order a block of rows at a time.
pub trait RowBlocks {
    /// Number of rows.
    fn rows(&self) -> usize;
    /// Values per row.
    fn cols(&self) -> usize;
    /// The rows from `start` on, row-major: as many as the source hands out at once, at
    /// least one when `start < rows()` and `cols() > 0`. Borrowed from the source or
    /// written into its own scratch.
    fn block(&mut self, start: usize) -> &[f64];
}

/// A matrix is one block (no copy).
impl RowBlocks for &Matrix {
    fn rows(&self) -> usize {
        self.rows
    }

    fn cols(&self) -> usize {
        self.cols
    }

    fn block(&mut self, start: usize) -> &[f64] {
        &self.data[(start * self.cols).min(self.data.len())..]
    }
}

/// Calls `f(first row, rows)` for every block of `src` in order. A source without columns
/// has nothing to visit. Errors: what `f` returns, or a source that hands out a partial
/// row or nothing before its end (a bug in the source, reported rather than looped on).
pub fn for_each_block(
    src: &mut dyn RowBlocks,
    mut f: impl FnMut(usize, &[f64]) -> Result<(), LearnError>,
) -> Result<(), LearnError> {
    let (rows, cols) = (src.rows(), src.cols());
    if cols == 0 {
        return Ok(());
    }
    let mut start = 0;
    while start < rows {
        let b = src.block(start);
        let n = (b.len() / cols).min(rows - start);
        if n == 0 || b.len() < n * cols {
            return Err(LearnError::Shape {
                what: "row block",
                expected: cols,
                got: b.len(),
            });
        }
        f(start, &b[..n * cols])?;
        start += n;
    }
    Ok(())
}

/// The column means of `src` (sums in row order, then divided by the row count), after
/// checking every value is finite (the error named `what`): the first pass of both the
/// standardiser's fit and the PCA's. `src` has at least one row.
pub(crate) fn column_means(
    src: &mut dyn RowBlocks,
    what: &'static str,
) -> Result<Vec<f64>, LearnError> {
    let (n, cols) = (src.rows() as f64, src.cols());
    let mut mean = vec![0.0; cols];
    for_each_block(src, |start, b| {
        check_finite_block(b, cols, start, what)?;
        for r in b.chunks_exact(cols) {
            for (m, v) in mean.iter_mut().zip(r) {
                *m += v;
            }
        }
        Ok(())
    })?;
    mean.iter_mut().for_each(|m| *m /= n);
    Ok(mean)
}

/// The first non-finite value of a block whose first row is `start`, as the error
/// [`Matrix::check_finite`] gives for the same value of a whole matrix.
pub(crate) fn check_finite_block(
    block: &[f64],
    cols: usize,
    start: usize,
    what: &'static str,
) -> Result<(), LearnError> {
    match block.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(p) => Err(LearnError::NonFinite {
            what,
            row: start + p / cols.max(1),
            col: p % cols.max(1),
        }),
    }
}

/// Rows per block of [`Standardised`]: small enough that its scratch stays a fraction of
/// a study fold's matrix (256 rows of 92 features is 188 kB), large enough that the
/// per-block work is amortised.
pub const STANDARDISED_BLOCK: usize = 256;

/// The rows of another source standardised on the way out
/// ([`Standardiser::transform_row`], the same operation as standardising a matrix in place).
pub struct Standardised<'a> {
    inner: &'a mut dyn RowBlocks,
    st: &'a Standardiser,
    scratch: Vec<f64>,
}

impl std::fmt::Debug for Standardised<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Standardised")
            .field("rows", &self.inner.rows())
            .field("cols", &self.inner.cols())
            .field(
                "block_rows",
                &(self.scratch.len() / self.inner.cols().max(1)),
            )
            .finish()
    }
}

impl<'a> Standardised<'a> {
    /// Standardises `inner` with `st`. Errors: a standardiser of another width, or no
    /// memory for the block scratch.
    pub fn new(inner: &'a mut dyn RowBlocks, st: &'a Standardiser) -> Result<Self, LearnError> {
        let cols = inner.cols();
        if st.dims() != cols {
            return Err(LearnError::Shape {
                what: "standardiser columns",
                expected: cols,
                got: st.dims(),
            });
        }
        let rows = STANDARDISED_BLOCK.min(inner.rows());
        let scratch = Matrix::try_zeros(rows, cols, || "a block of standardised rows".into())?.data;
        Ok(Self { inner, st, scratch })
    }
}

impl RowBlocks for Standardised<'_> {
    fn rows(&self) -> usize {
        self.inner.rows()
    }

    fn cols(&self) -> usize {
        self.inner.cols()
    }

    fn block(&mut self, start: usize) -> &[f64] {
        let cols = self.inner.cols().max(1);
        let b = self.inner.block(start);
        let n = (b.len() / cols).min(self.scratch.len() / cols);
        let out = &mut self.scratch[..n * cols];
        out.copy_from_slice(&b[..n * cols]);
        for r in out.chunks_exact_mut(cols) {
            self.st.transform_row(r);
        }
        out
    }
}
