//! The learning stages other than the KNN search (benches/knn.rs) and tree fitting
//! (benches/tree.rs): PCA fit and transform, mRMR channel ranking, the standardiser and the
//! tree's single-row prediction, parameterised by training size and dimension. Data: Gaussian
//! clusters from a fixed seed (`tests/common`). Run:
//! `cargo bench -p wristemg-learn --bench components`.
//!
//! `pca_against_gemm/<step>/n<rows>_d<dims>`: the PCA's own kernels against nalgebra's matrix
//! product (its blocked `gemm`, from the matrixmultiply crate), the way the pipeline would
//! have to call it (a column-major, centred copy of the row-major data first):
//! - `transform_rows`: every row through `Pca::transform_row_into`, the per-sample chain's
//!   projection, on one thread; `transform_gemm`: centred copy times the components;
//! - `fit`: `Pca::fit` (its scatter tiles and the eigen-decomposition); `fit_gemm`: centred
//!   copy, its transpose, `XᵀX / (n - 1)` by the product, then nalgebra's symmetric
//!   eigen-decomposition (the one `Pca::fit` uses).
//!
//! Run it on one thread (`RAYON_NUM_THREADS=1`, as the study's folds each run on one): the
//! product does not use threads. The setup prints how many projected values the two ways
//! give differently (the product sums in another order and fuses multiply-adds).

#[path = "../tests/common/mod.rs"]
mod common;

use common::{clusters, normal, rng};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;
use wristemg_learn::{
    Matrix, MrmrParams, MrmrTarget, Pca, RegressionTree, Standardiser, TreeParams, mrmr,
};

fn bench_pca(c: &mut Criterion) {
    let mut r = rng(21);
    let mut fit = c.benchmark_group("pca_fit");
    fit.sample_size(10);
    // The chain's GR feature widths: 37 for 3 channels, 92 for 8.
    for (n, d) in [
        (5_000usize, 37usize),
        (30_000, 37),
        (30_000, 92),
        (110_000, 92),
    ] {
        let (x, _) = clusters(&mut r, n, d, 6, 1.0);
        fit.bench_function(BenchmarkId::from_parameter(format!("n{n}_d{d}")), |b| {
            b.iter(|| black_box(Pca::fit(&x, 0.95).unwrap().n_components()))
        });
    }
    fit.finish();
    let mut tr = c.benchmark_group("pca_transform_row");
    tr.throughput(Throughput::Elements(1));
    for d in [37usize, 92] {
        let (x, _) = clusters(&mut r, 5_000, d, 6, 1.0);
        let pca = Pca::fit(&x, 0.95).unwrap();
        let mut out = vec![0.0; pca.n_components()];
        let mut i = 0usize;
        tr.bench_function(BenchmarkId::from_parameter(format!("d{d}")), |b| {
            b.iter(|| {
                pca.transform_row_into(black_box(x.row(i % x.rows)), &mut out);
                i += 1;
                black_box(out[0])
            })
        });
    }
    tr.finish();
}

fn bench_pca_against_gemm(c: &mut Criterion) {
    use nalgebra::{DMatrix, SymmetricEigen};
    let mut r = rng(25);
    let mut g = c.benchmark_group("pca_against_gemm");
    g.sample_size(10);
    for (n, d) in [(5_000usize, 37usize), (30_000, 92), (110_000, 92)] {
        let (x, _) = clusters(&mut r, n, d, 6, 1.0);
        let pca = Pca::fit(&x, 0.95).unwrap();
        let k = pca.n_components();
        let id = format!("n{n}_d{d}");
        let rows = || {
            let mut out = vec![0.0; n * k];
            for (o, row) in out.chunks_exact_mut(k).zip(x.iter_rows()) {
                pca.transform_row_into(row, o);
            }
            out
        };
        let centred = |mean: &[f64]| {
            let mut xc = DMatrix::from_row_slice(n, d, &x.data);
            for (j, m) in mean.iter().enumerate() {
                xc.column_mut(j).add_scalar_mut(-m);
            }
            xc
        };
        let w = DMatrix::from_row_slice(d, k, &pca.components().data);
        let gemm = || centred(pca.mean()) * &w;
        // How far apart the two projections are (printed, not timed).
        let (a, p) = (rows(), gemm());
        let (mut differ, mut worst) = (0usize, 0.0f64);
        for i in 0..n {
            for j in 0..k {
                let (u, v) = (a[i * k + j], p[(i, j)]);
                if u != v {
                    differ += 1;
                    worst = worst.max((u - v).abs() / u.abs().max(v.abs()));
                }
            }
        }
        eprintln!(
            "pca_against_gemm {id}: {k} components; {differ} of {} projected values differ \
             (largest relative difference {worst:.1e})",
            n * k
        );
        g.bench_function(BenchmarkId::new("transform_rows", &id), |b| {
            b.iter(|| black_box(rows()))
        });
        g.bench_function(BenchmarkId::new("transform_gemm", &id), |b| {
            b.iter(|| black_box(gemm()))
        });
        g.bench_function(BenchmarkId::new("fit", &id), |b| {
            b.iter(|| black_box(Pca::fit(&x, 0.95).unwrap().n_components()))
        });
        let means: Vec<f64> = (0..d)
            .map(|j| x.iter_rows().map(|row| row[j]).sum::<f64>() / n as f64)
            .collect();
        g.bench_function(BenchmarkId::new("fit_gemm", &id), |b| {
            b.iter(|| {
                let xc = centred(&means);
                // `transpose()` then the product: nalgebra's `tr_mul` does not go through
                // the blocked `gemm` (measured slower still).
                let cov = (xc.transpose() * &xc) / (n as f64 - 1.0);
                black_box(SymmetricEigen::new(cov).eigenvalues[0])
            })
        });
    }
    g.finish();
}

fn bench_standardiser(c: &mut Criterion) {
    let mut r = rng(22);
    let mut g = c.benchmark_group("standardiser_fit");
    g.sample_size(10);
    for (n, d) in [(30_000usize, 37usize), (110_000, 92)] {
        let (x, _) = clusters(&mut r, n, d, 6, 1.0);
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}_d{d}")), |b| {
            b.iter(|| black_box(Standardiser::fit(&x).unwrap()))
        });
    }
    g.finish();
}

fn bench_mrmr(c: &mut Criterion) {
    let mut r = rng(23);
    let mut g = c.benchmark_group("mrmr");
    g.sample_size(10);
    for (n, ch) in [(20_000usize, 8usize), (100_000, 8)] {
        let (x, y) = clusters(&mut r, n, ch, 6, 1.5);
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}_ch{ch}")), |b| {
            b.iter(|| black_box(mrmr(&x, MrmrTarget::Classes(&y), &MrmrParams::default()).unwrap()))
        });
    }
    g.finish();
}

fn bench_tree_predict(c: &mut Criterion) {
    let mut r = rng(24);
    let mut g = c.benchmark_group("tree_predict_one");
    g.throughput(Throughput::Elements(1));
    for (n, d) in [(10_000usize, 15usize), (50_000, 35)] {
        let x = Matrix::new(n, d, (0..n * d).map(|_| normal(&mut r)).collect()).unwrap();
        let y: Vec<f64> = x
            .iter_rows()
            .map(|row| row[0].abs() * 50.0 + row[1] * 10.0 + normal(&mut r))
            .collect();
        let tree = RegressionTree::fit(&x, &y, TreeParams::default()).unwrap();
        let mut i = 0usize;
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}_d{d}")), |b| {
            b.iter(|| {
                let v = tree.predict_one(black_box(x.row(i % x.rows)));
                i += 1;
                black_box(v)
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    targets = bench_pca, bench_pca_against_gemm, bench_standardiser, bench_mrmr, bench_tree_predict
}
criterion_main!(benches);
