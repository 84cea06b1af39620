//! Principal component analysis by eigen-decomposition of the covariance matrix.

use crate::blocks::{RowBlocks, column_means, for_each_block};
use crate::{LearnError, Matrix};
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// A fitted PCA projection keeping the leading components.
///
/// Fitting: centre the columns, form the sample covariance `XᵀX / (n - 1)` (scikit-learn's
/// normalisation), eigen-decompose it with `nalgebra::SymmetricEigen`, sort the eigenpairs by
/// decreasing eigenvalue and keep the fewest leading components whose cumulative explained
/// variance ratio is `>= variance` (scikit-learn uses a strict `>`; the two differ only
/// when a cumulative ratio equals the threshold exactly). Rounding can make tiny eigenvalues
/// negative; they are clamped to 0.
///
/// Sign convention: each component is flipped so that its largest-magnitude loading is
/// positive (the first such loading on ties), which makes the projection deterministic. The
/// sign does not change Euclidean distances, so KNN is unaffected.
///
/// Transform: `(x - mean) · components`. Not for: data with more columns than rows in
/// the thousands (the covariance is `d x d` and dense), or whitening (components are not
/// rescaled).
///
/// ```
/// use wristemg_learn::{Matrix, Pca};
/// // Points on the line y = 2x: one component explains everything.
/// let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 2.0], [2.0, 4.0], [3.0, 6.0]]).unwrap();
/// let p = Pca::fit(&x, 0.95).unwrap();
/// assert_eq!(p.n_components(), 1);
/// assert!((p.explained_variance_ratio()[0] - 1.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pca {
    mean: Vec<f64>,
    /// `dims x n_components`, row-major: column `k` is component `k`.
    components: Matrix,
    explained_variance: Vec<f64>,
    explained_variance_ratio: Vec<f64>,
    all_ratios: Vec<f64>,
}

impl Pca {
    /// Fits on `x` (normally standardised) and keeps components up to the `variance`
    /// cumulative ratio, `0 < variance <= 1`. Needs at least two rows.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0], [1.0]]).unwrap();
    /// assert!(Pca::fit(&x, 0.0).is_err());
    /// assert!(Pca::fit(&Matrix::zeros(1, 2), 0.95).is_err());
    /// ```
    pub fn fit(x: &Matrix, variance: f64) -> Result<Self, LearnError> {
        Self::fit_blocks(&mut &*x, variance)
    }

    /// [`Pca::fit`] on rows read a block at a time (twice: the mean, then the scatter),
    /// equal to it bit for bit: the same sums in the same row order. A study fits its folds
    /// this way from its feature cache, through [`crate::Standardised`].
    pub fn fit_blocks(src: &mut dyn RowBlocks, variance: f64) -> Result<Self, LearnError> {
        if !(variance > 0.0 && variance <= 1.0) {
            return Err(LearnError::InvalidParam {
                name: "variance",
                value: variance.to_string(),
                expected: "a ratio in (0, 1]",
            });
        }
        let (rows, d) = (src.rows(), src.cols());
        if rows < 2 {
            return Err(LearnError::TooFew {
                what: "pca",
                needed: 2,
                got: rows,
            });
        }
        if d == 0 {
            return Err(LearnError::Shape {
                what: "pca columns",
                expected: 1,
                got: 0,
            });
        }
        let n = rows as f64;
        let mean = column_means(src, "pca input")?;
        let mut scatter = Scatter::new(d);
        for_each_block(src, |_, b| {
            for r in b.chunks_exact(d) {
                scatter.push(r, &mean);
            }
            Ok(())
        })?;
        let cov = scatter.finish(n - 1.0);
        let eig = SymmetricEigen::new(DMatrix::from_row_slice(d, d, &cov));
        let mut order: Vec<usize> = (0..d).collect();
        // Descending eigenvalue; index order on exact ties keeps it deterministic.
        order.sort_by(|&a, &b| {
            eig.eigenvalues[b]
                .total_cmp(&eig.eigenvalues[a])
                .then(a.cmp(&b))
        });
        let values: Vec<f64> = order.iter().map(|&k| eig.eigenvalues[k].max(0.0)).collect();
        let total: f64 = values.iter().sum();
        let all_ratios: Vec<f64> = if total > 0.0 {
            values.iter().map(|v| v / total).collect()
        } else {
            // All columns constant: nothing to explain; keep one (zero) component.
            let mut r = vec![0.0; d];
            r[0] = 1.0;
            r
        };
        let mut keep = d;
        let mut cum = 0.0;
        for (k, r) in all_ratios.iter().enumerate() {
            cum += r;
            if cum >= variance {
                keep = k + 1;
                break;
            }
        }
        let mut components = Matrix::zeros(d, keep);
        for (k, &src) in order.iter().take(keep).enumerate() {
            let v = eig.eigenvectors.column(src);
            let mut big = 0usize;
            for i in 1..d {
                if v[i].abs() > v[big].abs() {
                    big = i;
                }
            }
            let sign = if v[big] < 0.0 { -1.0 } else { 1.0 };
            for i in 0..d {
                components.data[i * keep + k] = sign * v[i];
            }
        }
        Ok(Self {
            mean,
            components,
            explained_variance: values[..keep].to_vec(),
            explained_variance_ratio: all_ratios[..keep].to_vec(),
            all_ratios,
        })
    }

    /// Number of retained components (the output dimension).
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]]).unwrap();
    /// assert_eq!(Pca::fit(&x, 1.0).unwrap().n_components(), 2);
    /// ```
    pub fn n_components(&self) -> usize {
        self.components.cols
    }

    /// Input dimension.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0]]).unwrap();
    /// assert_eq!(Pca::fit(&x, 0.9).unwrap().dims(), 2);
    /// ```
    pub fn dims(&self) -> usize {
        self.mean.len()
    }

    /// Explained variance ratio of each retained component, descending.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [2.0, 1.0]]).unwrap();
    /// let r = Pca::fit(&x, 1.0).unwrap().explained_variance_ratio().to_vec();
    /// assert!((r[0] - 0.8).abs() < 1e-12 && (r[1] - 0.2).abs() < 1e-12);
    /// ```
    pub fn explained_variance_ratio(&self) -> &[f64] {
        &self.explained_variance_ratio
    }

    /// Explained variance ratio of every component, retained or not, descending.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0], [2.0, 1.0]]).unwrap();
    /// assert_eq!(Pca::fit(&x, 0.5).unwrap().all_explained_variance_ratio().len(), 2);
    /// ```
    pub fn all_explained_variance_ratio(&self) -> &[f64] {
        &self.all_ratios
    }

    /// Eigenvalues (variances along the components, `n - 1` normalisation) retained.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0], [2.0]]).unwrap();
    /// assert!((Pca::fit(&x, 1.0).unwrap().explained_variance()[0] - 2.0).abs() < 1e-12);
    /// ```
    pub fn explained_variance(&self) -> &[f64] {
        &self.explained_variance
    }

    /// The fitted column means.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0], [2.0]]).unwrap();
    /// assert_eq!(Pca::fit(&x, 1.0).unwrap().mean(), &[1.0]);
    /// ```
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The components as a `dims x n_components` matrix (column `k` = component `k`).
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 1.0]]).unwrap();
    /// let c = Pca::fit(&x, 0.9).unwrap().components().clone();
    /// assert!((c.data[0] - 0.5f64.sqrt()).abs() < 1e-12);
    /// ```
    pub fn components(&self) -> &Matrix {
        &self.components
    }

    /// Checks a stored PCA: `components` is `dims x n_components` with at least one
    /// component, the explained-variance lists have matching lengths, every value is finite.
    /// The error names the field.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 1.0], [1.0, 0.0]]).unwrap();
    /// assert!(Pca::fit(&x, 0.9).unwrap().check().is_ok());
    /// ```
    pub fn check(&self) -> Result<(), LearnError> {
        let (d, k) = (self.components.rows, self.components.cols);
        if self.mean.is_empty() {
            return Err(LearnError::invalid("mean", "no input dimensions"));
        }
        if d != self.mean.len() {
            return Err(LearnError::invalid(
                "components.rows",
                format!("{d} rows for {} input dimensions (mean)", self.mean.len()),
            ));
        }
        if k == 0 || k > d {
            return Err(LearnError::invalid(
                "components.cols",
                format!("{k} components for {d} input dimensions (expected 1 to {d})"),
            ));
        }
        for (name, v, want) in [
            ("explained_variance", &self.explained_variance, k),
            (
                "explained_variance_ratio",
                &self.explained_variance_ratio,
                k,
            ),
            ("all_ratios", &self.all_ratios, d),
        ] {
            if v.len() != want {
                return Err(LearnError::invalid(
                    name,
                    format!("{} values, expected {want}", v.len()),
                ));
            }
            crate::error::check_finite_slice(name, v)?;
        }
        crate::error::check_finite_slice("mean", &self.mean)?;
        crate::error::check_finite_slice("components.data", &self.components.data)?;
        Ok(())
    }

    /// Projects one row into `out` (`n_components()` values); does not allocate. Never
    /// panics: input values past [`dims`](Self::dims) and outputs past `n_components()` are
    /// ignored; a non-finite input gives non-finite scores.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 1.0]]).unwrap();
    /// let p = Pca::fit(&x, 0.9).unwrap();
    /// let mut out = [0.0];
    /// p.transform_row_into(&[1.0, 1.0], &mut out);
    /// assert!((out[0] - 0.5f64.sqrt()).abs() < 1e-12);
    /// ```
    pub fn transform_row_into(&self, x: &[f64], out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        avx2::transform_row(self, x, out);
        #[cfg(not(target_arch = "x86_64"))]
        self.transform_row_body(x, out);
    }

    /// The body of [`Pca::transform_row_into`], inlined into each instruction set's copy.
    #[inline(always)]
    fn transform_row_body(&self, x: &[f64], out: &mut [f64]) {
        let k = self.n_components();
        out.iter_mut().for_each(|o| *o = 0.0);
        if k == 0 {
            return;
        }
        // Input dimensions used: as far as the input, the means and the stored components
        // all reach.
        let dims = x
            .len()
            .min(self.mean.len())
            .min(self.components.data.len() / k);
        let (x, mean) = (&x[..dims], &self.mean[..dims]);
        let comps = &self.components.data[..dims * k];
        // Each score is `sum over d of (x_d - mean_d) * w_dk`, added in dimension order from
        // 0.0 (a multiplication then an addition, no fused multiply-add). The scores are
        // computed in blocks of 16, 8, 4, 2 and 1 held in registers across the dimensions,
        // which does not change any score's sum, only what is kept in registers.
        let kk = out.len().min(k);
        let mut o0 = 0;
        while o0 < kk {
            let left = kk - o0;
            let dst = &mut out[o0..];
            match left {
                16.. => score_block::<16>(x, mean, comps, k, o0, dst),
                8.. => score_block::<8>(x, mean, comps, k, o0, dst),
                4.. => score_block::<4>(x, mean, comps, k, o0, dst),
                2.. => score_block::<2>(x, mean, comps, k, o0, dst),
                _ => score_block::<1>(x, mean, comps, k, o0, dst),
            }
            o0 += match left {
                16.. => 16,
                8.. => 8,
                4.. => 4,
                2.. => 2,
                _ => 1,
            };
        }
    }

    /// Projects every row.
    ///
    /// # Panics
    /// If `x.cols != self.dims()`.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.0], [1.0, 1.0]]).unwrap();
    /// let z = Pca::fit(&x, 0.9).unwrap().transform(&x);
    /// assert_eq!((z.rows, z.cols), (2, 1));
    /// ```
    pub fn transform(&self, x: &Matrix) -> Matrix {
        assert_eq!(x.cols, self.dims(), "pca: column count differs from fit");
        let mut out = Matrix::zeros(x.rows, self.n_components());
        self.project_rows(&x.data, x.cols, &mut out.data);
        out
    }

    /// [`Pca::transform`] in the input's own buffer: each row's scores are written over the
    /// front of the buffer, which is then cut to the scores in place when that frees at
    /// least [`SHRINK_IN_PLACE`] bytes (else the scores are copied to a buffer of their own
    /// and the input's freed, as [`Pca::transform`] would). The same numbers as
    /// [`Pca::transform`] (each row through [`Pca::transform_row_into`]), without holding the
    /// input and its projection at once: the projection of a training set was the largest
    /// allocation of a fit while the standardised features were still held (a study's and a
    /// training's peak memory, docs/PERFORMANCE.md).
    ///
    /// The rows go in chunks: a chunk's scores are computed (in parallel with the `parallel`
    /// feature) into a scratch of the chunk's size, then copied to their place. A row's
    /// scores land at `r * n_components()`, never past where the rows not yet read start
    /// (`n_components() <= dims()`), so no input is overwritten before it is read.
    ///
    /// Errors: a column count that is not [`Pca::dims`]; [`LearnError::OutOfMemory`] naming
    /// `what` (called only then) and the projection's size when the chunk's scratch cannot
    /// be allocated or the buffer cannot be cut down (an allocator refusing the smaller
    /// block), instead of aborting the process.
    ///
    /// ```
    /// # use wristemg_learn::{Matrix, Pca};
    /// let x = Matrix::from_rows(&[[0.0, 0.5], [1.0, 1.0], [2.0, 2.5]]).unwrap();
    /// let p = Pca::fit(&x, 0.9).unwrap();
    /// assert_eq!(p.transform_owned(x.clone(), || "x".into()).unwrap(), p.transform(&x));
    /// ```
    pub fn transform_owned(
        &self,
        mut x: Matrix,
        what: impl FnOnce() -> String,
    ) -> Result<Matrix, LearnError> {
        if x.cols != self.dims() {
            return Err(LearnError::Shape {
                what: "pca input columns",
                expected: self.dims(),
                got: x.cols,
            });
        }
        let (k, d, rows) = (self.n_components(), x.cols, x.rows);
        let oom = |what: String| LearnError::OutOfMemory {
            what: format!("{what} ({rows} x {k})"),
            bytes: rows as u128 * k as u128 * std::mem::size_of::<f64>() as u128,
        };
        const CHUNK: usize = 4096;
        let mut scratch = Vec::new();
        let m = CHUNK.min(x.rows) * k;
        if wristemg_core::alloc::fallible(|| scratch.try_reserve_exact(m)).is_err() {
            return Err(oom(what()));
        }
        scratch.resize(m, 0.0);
        for c0 in (0..x.rows).step_by(CHUNK) {
            let c1 = (c0 + CHUNK).min(x.rows);
            let out = &mut scratch[..(c1 - c0) * k];
            self.project_rows(&x.data[c0 * d..c1 * d], d, out);
            x.data[c0 * k..c1 * k].copy_from_slice(out);
        }
        // Freed before the copy below, which would otherwise hold it too (a study's peak).
        drop(scratch);
        x.data.truncate(x.rows * k);
        let freed = (x.data.capacity() - x.data.len()) * std::mem::size_of::<f64>();
        if freed >= SHRINK_IN_PLACE {
            if !wristemg_core::alloc::try_shrink(&mut x.data) {
                return Err(oom(what()));
            }
            return Matrix::new(x.rows, k, x.data);
        }
        // A smaller cut goes to a buffer of its own, as a copying projection's would.
        let mut data = Vec::new();
        if wristemg_core::alloc::fallible(|| data.try_reserve_exact(x.data.len())).is_err() {
            return Err(oom(what()));
        }
        data.extend_from_slice(&x.data);
        drop(x);
        Matrix::new(rows, k, data)
    }

    /// The projection of every row of `src` into a matrix of its own (`rows x
    /// n_components()`), each row through [`Pca::transform_row_into`] as
    /// [`Pca::transform`] does; `what` names the projection in an out-of-memory error.
    pub fn transform_blocks(
        &self,
        src: &mut dyn RowBlocks,
        what: impl FnOnce() -> String,
    ) -> Result<Matrix, LearnError> {
        let (rows, d, k) = (src.rows(), src.cols(), self.n_components());
        if d != self.dims() {
            return Err(LearnError::Shape {
                what: "pca input columns",
                expected: self.dims(),
                got: d,
            });
        }
        let mut out = Matrix::try_zeros(rows, k, what)?;
        for_each_block(src, |start, b| {
            let n = b.len() / d;
            self.project_rows(b, d, &mut out.data[start * k..(start + n) * k]);
            Ok(())
        })?;
        Ok(out)
    }

    /// Projects the rows of `x` (row-major, `cols` wide) into the rows of `out` (`n_components()`
    /// wide).
    fn project_rows(&self, x: &[f64], cols: usize, out: &mut [f64]) {
        let k = self.n_components();
        // Row by row with `transform_row_into` (the per-sample chain's own projection), so
        // a batch row equals the streamed one bit for bit; with the `parallel` feature the
        // rows are shared out over rayon's threads (same numbers whatever the thread count).
        #[cfg(feature = "parallel")]
        {
            use rayon::prelude::*;
            out.par_chunks_exact_mut(k.max(1))
                .zip(x.par_chunks_exact(cols.max(1)))
                .with_min_len(1024)
                .for_each(|(o, r)| self.transform_row_into(r, o));
        }
        #[cfg(not(feature = "parallel"))]
        for (r, o) in x
            .chunks_exact(cols.max(1))
            .zip(out.chunks_exact_mut(k.max(1)))
        {
            self.transform_row_into(r, o);
        }
    }
}

/// Bytes that [`Pca::transform_owned`] must free for it to cut its buffer down in place;
/// below that the scores are copied to a buffer of their own (and the input's freed), as
/// [`Pca::transform`] would allocate them.
///
/// Why a threshold: giving the end of a block back lets the allocator return pages to the
/// system, and the next fit faults them in again. A study fits small matrices over and over:
/// cut in place, the pilot's `shuffled5` study on one thread took 18 359 -> 127 424 page
/// faults and 3.6 -> 4.0 s (its user time unchanged). Training a deployable model fits once,
/// on matrices of tens to hundreds of MB, where holding the input and its projection at once
/// was the peak.
pub const SHRINK_IN_PLACE: usize = 32 << 20;

/// The scores `o0..o0 + N` of [`Pca::transform_row_into`] into `out[..N]`: for each, the sum
/// over the dimensions, in order from 0.0, of `(x_d - mean_d) * comps[d * k + o]`.
/// `o0 + N <= k`, `out.len() >= N`, `comps.len() == x.len() * k`, `mean.len() == x.len()`.
#[inline(always)]
fn score_block<const N: usize>(
    x: &[f64],
    mean: &[f64],
    comps: &[f64],
    k: usize,
    o0: usize,
    out: &mut [f64],
) {
    let mut acc = [0.0f64; N];
    for ((v, m), row) in x.iter().zip(mean).zip(comps.chunks_exact(k)) {
        let c = v - m;
        for (a, w) in acc.iter_mut().zip(&row[o0..][..N]) {
            *a += c * w;
        }
    }
    out[..N].copy_from_slice(&acc);
}

/// The scatter of rows about their centres, divided by `divisor`: the sum over the rows of
/// `(r - m)(r - m)ᵀ` for each pair (row `r`, centre `m`), as a symmetric `d x d` matrix in
/// row-major order. PCA passes one mean for every row (the sample covariance); LDA passes
/// each row's class mean (the pooled within-class covariance).
///
/// Every element of the upper triangle is the sum, in row order starting from 0, of the
/// products `(r_i - m_i) * (r_j - m_j)` (a multiplication then an addition, no fused
/// multiply-add), then mirrored: the same numbers whatever the blocking and the thread
/// count. The rows are centred into blocks of [`SCATTER_BLOCK`]; each block updates the
/// triangle in 4 x 8 register tiles, one row of tiles per task (rayon with the `parallel`
/// feature). Written here rather than through a BLAS-like kernel (faer, nalgebra's gemm)
/// because those reorder the sum and fuse the multiply-add, which changes the last bits of
/// the covariance, hence of the PCA, hence possibly a KNN tie. Measured (perf, `wristemg
/// train` on 113 428 x 92, 8 channels, one run each under load): 0.35 s of CPU before (one
/// rank-one update of the triangle per row), 0.17 s in the tiles, shared by both cores
/// (docs/PERFORMANCE.md).
pub(crate) fn centred_scatter<'a>(
    d: usize,
    rows: impl Iterator<Item = (&'a [f64], &'a [f64])>,
    divisor: f64,
) -> Vec<f64> {
    let mut s = Scatter::new(d);
    for (r, m) in rows {
        s.push(r, m);
    }
    s.finish(divisor)
}

/// [`centred_scatter`] as an accumulator: rows pushed one at a time (from blocks of a
/// [`RowBlocks`] source, or from a matrix), the triangle updated every [`SCATTER_BLOCK`]
/// rows. The sums are those of [`centred_scatter`] whatever the pushes' grouping.
pub(crate) struct Scatter {
    d: usize,
    /// Row stride of `block`: `d` padded with zeros to whole tiles (8 columns).
    dp: usize,
    cov: Vec<f64>,
    block: Vec<f64>,
    /// Rows waiting in `block`.
    n: usize,
}

impl Scatter {
    pub(crate) fn new(d: usize) -> Self {
        let dp = d.div_ceil(TILE_J) * TILE_J;
        Self {
            d,
            dp,
            cov: vec![0.0; d * d],
            block: vec![0.0; if d == 0 { 0 } else { SCATTER_BLOCK * dp }],
            n: 0,
        }
    }

    /// Adds `(row - mean)(row - mean)ᵀ` (the first `d` values of each).
    pub(crate) fn push(&mut self, row: &[f64], mean: &[f64]) {
        if self.d == 0 {
            return;
        }
        let dst = &mut self.block[self.n * self.dp..(self.n + 1) * self.dp];
        for ((ci, v), m) in dst.iter_mut().zip(row).zip(mean) {
            *ci = v - m;
        }
        self.n += 1;
        if self.n == SCATTER_BLOCK {
            self.flush();
        }
    }

    fn flush(&mut self) {
        let (d, dp) = (self.d, self.dp);
        let block = &self.block[..self.n * dp];
        #[cfg(feature = "parallel")]
        {
            use rayon::prelude::*;
            self.cov
                .par_chunks_mut(TILE_I * d)
                .enumerate()
                .for_each(|(t, out)| scatter_tile_row(d, dp, block, t * TILE_I, out));
        }
        #[cfg(not(feature = "parallel"))]
        self.cov
            .chunks_mut(TILE_I * d)
            .enumerate()
            .for_each(|(t, out)| scatter_tile_row(d, dp, block, t * TILE_I, out));
        self.n = 0;
    }

    /// The symmetric scatter divided by `divisor`, row-major.
    pub(crate) fn finish(mut self, divisor: f64) -> Vec<f64> {
        if self.n > 0 {
            self.flush();
        }
        let d = self.d;
        let cov = &mut self.cov;
        for i in 0..d {
            for j in i..d {
                let v = cov[i * d + j] / divisor;
                cov[i * d + j] = v;
                cov[j * d + i] = v;
            }
        }
        self.cov
    }
}

/// Rows per block of [`centred_scatter`].
const SCATTER_BLOCK: usize = 512;
/// Rows (`i`) and columns (`j`) of a register tile of [`centred_scatter`].
const TILE_I: usize = 4;
const TILE_J: usize = 8;

/// Adds one block's products to the rows `i0..` of the upper triangle held in `out` (up to
/// [`TILE_I`] rows of `d`), columns `j >= i`, in the block's row order.
fn scatter_tile_row(d: usize, dp: usize, block: &[f64], i0: usize, out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    avx2::scatter_tile_row(d, dp, block, i0, out);
    #[cfg(not(target_arch = "x86_64"))]
    scatter_tile_row_body(d, dp, block, i0, out);
}

/// The body of [`scatter_tile_row`], inlined into each instruction set's copy.
#[inline(always)]
fn scatter_tile_row_body(d: usize, dp: usize, block: &[f64], i0: usize, out: &mut [f64]) {
    let ni = out.len() / d;
    let mut j0 = i0 / TILE_J * TILE_J;
    while j0 < d {
        let mut acc = [[0.0f64; TILE_J]; TILE_I];
        for (a, acc_a) in acc.iter_mut().enumerate().take(ni) {
            for (b, v) in acc_a.iter_mut().enumerate() {
                let j = j0 + b;
                if j < d {
                    *v = out[a * d + j];
                }
            }
        }
        // `i0 + TILE_I <= dp` and `j0 + TILE_J <= dp`: `i0` is a multiple of 4 below `d`,
        // `j0` one of 8, and `dp` a multiple of 8 at least `d`.
        for row in block.chunks_exact(dp) {
            let ci = &row[i0..i0 + TILE_I];
            let cj = &row[j0..j0 + TILE_J];
            for (acc_a, &c) in acc.iter_mut().zip(ci) {
                for (v, x) in acc_a.iter_mut().zip(cj) {
                    *v += c * x;
                }
            }
        }
        for (a, acc_a) in acc.iter().enumerate().take(ni) {
            for (b, v) in acc_a.iter().enumerate() {
                let j = j0 + b;
                if j < d && j >= i0 + a {
                    out[a * d + j] = *v;
                }
            }
        }
        j0 += TILE_J;
    }
}

/// The projection and the scatter compiled a second time with AVX2 enabled, chosen at run
/// time on x86-64 CPUs that have it (the release build targets baseline x86-64, whose
/// 128-bit SSE2 registers hold two `f64`; AVX2's hold four).
///
/// The numbers are the same to the last bit: the same source, so the same additions,
/// subtractions and multiplications in the same order, each rounded once by IEEE 754 in
/// either instruction set; `fma` is not enabled and Rust never contracts a multiplication
/// and an addition into one. The tests compare the dispatched results (this copy, on a CPU
/// with AVX2) with plain loops compiled for the baseline
/// (`blocked_scores_equal_the_dimension_by_dimension_sum_bit_for_bit`,
/// `tiled_scatter_equals_the_row_by_row_sum_bit_for_bit`). Measured in docs/PERFORMANCE.md
/// (sixth round).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::Pca;

    /// Whether this CPU runs AVX2 (std's cached CPUID test).
    #[inline]
    pub(super) fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx2")
    }

    #[target_feature(enable = "avx2")]
    fn transform_row_avx2(p: &Pca, x: &[f64], out: &mut [f64]) {
        p.transform_row_body(x, out);
    }

    #[target_feature(enable = "avx2")]
    fn scatter_tile_row_avx2(d: usize, dp: usize, block: &[f64], i0: usize, out: &mut [f64]) {
        super::scatter_tile_row_body(d, dp, block, i0, out);
    }

    /// [`Pca::transform_row_into`]: the AVX2 copy when the CPU has AVX2, else the baseline.
    #[allow(unsafe_code)]
    pub(super) fn transform_row(p: &Pca, x: &[f64], out: &mut [f64]) {
        if available() {
            // SAFETY: the function's only precondition is a CPU with AVX2, which std's
            // CPUID test has just confirmed; every memory access in it is a bounds-checked
            // slice access.
            unsafe { transform_row_avx2(p, x, out) }
        } else {
            p.transform_row_body(x, out);
        }
    }

    /// `scatter_tile_row`: the AVX2 copy when the CPU has AVX2, else the baseline.
    #[allow(unsafe_code)]
    pub(super) fn scatter_tile_row(d: usize, dp: usize, block: &[f64], i0: usize, out: &mut [f64]) {
        if available() {
            // SAFETY: as in `transform_row`: AVX2 confirmed just above, no other
            // precondition.
            unsafe { scatter_tile_row_avx2(d, dp, block, i0, out) }
        } else {
            super::scatter_tile_row_body(d, dp, block, i0, out);
        }
    }
}

#[cfg(test)]
mod transform_tests {
    use super::Pca;
    use crate::Matrix;

    /// The projection as it was written before the score blocks: every score updated once
    /// per input dimension, in dimension order, from 0.0.
    fn by_dimensions(p: &Pca, x: &[f64], out: &mut [f64]) {
        let k = p.n_components();
        out.iter_mut().for_each(|o| *o = 0.0);
        for ((v, m), comp) in x
            .iter()
            .zip(p.mean())
            .zip(p.components().data.chunks_exact(k))
        {
            let c = v - m;
            for (o, w) in out.iter_mut().zip(comp) {
                *o += c * w;
            }
        }
    }

    #[test]
    fn blocked_scores_equal_the_dimension_by_dimension_sum_bit_for_bit() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10f64.powi((s % 5) as i32 - 2)
        };
        // Every block combination up to 40 components (16, 8, 4, 2, 1 and their sums).
        for d in [1usize, 2, 3, 7, 15, 16, 17, 33, 40, 92] {
            let n = d + 30;
            let x = Matrix::new(n, d, (0..n * d).map(|_| next()).collect()).unwrap();
            let p = Pca::fit(&x, 1.0).unwrap();
            let k = p.n_components();
            assert_eq!(k, d, "full variance keeps every component");
            for r in 0..5 {
                let row = x.row(r);
                // An output of exactly k, one shorter, one longer; an input one shorter.
                for (xin, len) in [
                    (row, k),
                    (row, k.saturating_sub(1)),
                    (row, k + 3),
                    (&row[..d - 1], k),
                ] {
                    let mut got = vec![f64::NAN; len];
                    let mut want = vec![f64::NAN; len];
                    p.transform_row_into(xin, &mut got);
                    by_dimensions(&p, xin, &mut want);
                    for (j, (g, w)) in got.iter().zip(&want).enumerate() {
                        assert_eq!(g.to_bits(), w.to_bits(), "d {d} len {len} score {j}");
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod scatter_tests {
    use super::centred_scatter;

    /// The scatter as it was computed before the tiles: one rank-one update of the upper
    /// triangle per row, in row order, then mirrored.
    fn by_rows(d: usize, x: &[f64], mean: &[f64], divisor: f64) -> Vec<f64> {
        let mut cov = vec![0.0; d * d];
        for r in x.chunks_exact(d) {
            let c: Vec<f64> = r.iter().zip(mean).map(|(v, m)| v - m).collect();
            for i in 0..d {
                for j in i..d {
                    cov[i * d + j] += c[i] * c[j];
                }
            }
        }
        for i in 0..d {
            for j in i..d {
                let v = cov[i * d + j] / divisor;
                cov[i * d + j] = v;
                cov[j * d + i] = v;
            }
        }
        cov
    }

    #[test]
    fn tiled_scatter_equals_the_row_by_row_sum_bit_for_bit() {
        // A cheap deterministic generator with values of mixed magnitude, so that a
        // different summation order would show in the last bits.
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 10f64.powi((s % 7) as i32 - 3)
        };
        for (d, n) in [(1, 3), (3, 700), (8, 513), (9, 1025), (37, 1500), (92, 600)] {
            let x: Vec<f64> = (0..d * n).map(|_| next()).collect();
            let mean: Vec<f64> = (0..d).map(|_| next()).collect();
            let rows = x.chunks_exact(d).map(|r| (r, &mean[..]));
            let got = centred_scatter(d, rows, (n - 1) as f64);
            let want = by_rows(d, &x, &mean, (n - 1) as f64);
            assert_eq!(got.len(), want.len());
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.to_bits(),
                    w.to_bits(),
                    "d {d} n {n} element {k}: {g} vs {w}"
                );
            }
        }
    }
}
