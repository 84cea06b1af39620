//! The three exact KNN searches side by side (the grid behind `KDTREE_MAX_DIMS`: 3000 and
//! 20 000 training points in 3 to 30 dimensions), and one cross-validation fold at the study's
//! scale (about 6000 training and 1500 test instances). Data: Gaussian clusters, six classes,
//! from a fixed seed (`tests/common`). Run: `cargo bench -p wristemg-learn --bench knn`.
//!
//! - `knn_query/<algorithm>/n<points>_d<dims>`: one query (`predict_into` with a reused scratch), the
//!   queries cycling through 1500 points drawn with a slightly wider spread than training;
//! - `knn_stream/<algorithm>/n<points>_d<dims>_s<step>`: one query of a stream of consecutive
//!   queries (a random walk through the training clusters with Gaussian steps of `step` per
//!   coordinate and a jump to another training row every 200 queries, as consecutive EMG
//!   windows give), with one scratch carried through the stream (the warm start);
//! - `knn_screen_kernel/<kernel>/n<points>_d<dims>`: one query of the screen with each block
//!   loop this CPU runs (`Portable`, `PortableI16` and `PortableDot16`, and `Avx2Fma`,
//!   `Avx2FmaI16` and `Avx2Dot16` on x86-64 CPUs with AVX2 and FMA);
//! - `knn_fit/<algorithm>/n<points>_d<dims>`: building the index;
//! - `fold/d<dims>`: standardise, PCA (95 % variance), fit and predict the whole test set on
//!   one thread; `fold_batch/d<dims>`: the same prediction by `predict_batch` (rayon).

#[path = "../tests/common/mod.rs"]
mod common;

use common::{clusters, rng, walk};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_learn::{Knn, KnnAlgorithm, KnnParams, Matrix, Pca, ScreenKernel, Standardiser};

const ALGORITHMS: [KnnAlgorithm; 3] = [
    KnnAlgorithm::Brute,
    KnnAlgorithm::KdTree,
    KnnAlgorithm::Screen,
];

fn params(algorithm: KnnAlgorithm) -> KnnParams {
    KnnParams { k: 10, algorithm }
}

fn bench_searches(c: &mut Criterion) {
    let mut r = rng(5);
    let mut query = c.benchmark_group("knn_query");
    query.throughput(Throughput::Elements(1));
    let mut sets = Vec::new();
    for (n, d) in [3000usize, 20_000]
        .into_iter()
        .flat_map(|n| [3usize, 5, 8, 12, 30].map(|d| (n, d)))
    {
        let (x, y) = clusters(&mut r, n, d, 6, 1.0);
        let (q, _) = clusters(&mut r, 1500, d, 6, 1.2);
        let id = format!("n{n}_d{d}");
        for alg in ALGORITHMS {
            let knn = Knn::fit(&x, &y, params(alg)).unwrap();
            let mut s = knn.scratch();
            let mut i = 0usize;
            query.bench_function(BenchmarkId::new(format!("{alg:?}"), &id), |b| {
                b.iter(|| {
                    let row = q.row(i % q.rows);
                    i += 1;
                    black_box(knn.predict_into(black_box(row), &mut s).class)
                })
            });
        }
        sets.push((id, x, y));
    }
    query.finish();
    let mut stream = c.benchmark_group("knn_stream");
    stream.throughput(Throughput::Elements(1));
    for (n, d) in [(3000usize, 14usize), (28_000, 35)] {
        let (x, y) = clusters(&mut r, n, d, 6, 1.0);
        for step in [0.02f64, 0.2] {
            let q = walk(&mut r, &x, 2000, step, 200);
            for alg in [KnnAlgorithm::KdTree, KnnAlgorithm::Screen] {
                let knn = Knn::fit(&x, &y, params(alg)).unwrap();
                let mut s = knn.scratch();
                let mut i = 0usize;
                let id = format!("n{n}_d{d}_s{step}");
                stream.bench_function(BenchmarkId::new(format!("{alg:?}"), id), |b| {
                    b.iter(|| {
                        let row = q.row(i % q.rows);
                        i += 1;
                        black_box(knn.predict_into(black_box(row), &mut s).class)
                    })
                });
            }
        }
    }
    stream.finish();
    // The screen's block loops on the same data (the AVX2/FMA ones only where the CPU
    // has it): queries drawn like `knn_query`'s, at the pilot's and the simulated subject's
    // shapes.
    let mut kernels = c.benchmark_group("knn_screen_kernel");
    kernels.throughput(Throughput::Elements(1));
    for (n, d) in [(3000usize, 14usize), (28_000, 35)] {
        let (x, y) = clusters(&mut r, n, d, 6, 1.0);
        let (q, _) = clusters(&mut r, 1500, d, 6, 1.2);
        for kernel in ScreenKernel::ALL {
            let mut knn = Knn::fit(&x, &y, params(KnnAlgorithm::Screen)).unwrap();
            if !knn.set_screen_kernel(kernel) {
                continue;
            }
            let mut s = knn.scratch();
            let mut i = 0usize;
            let id = format!("n{n}_d{d}");
            kernels.bench_function(BenchmarkId::new(format!("{kernel:?}"), id), |b| {
                b.iter(|| {
                    let row = q.row(i % q.rows);
                    i += 1;
                    black_box(knn.predict_into(black_box(row), &mut s).class)
                })
            });
        }
    }
    kernels.finish();
    let mut fit = c.benchmark_group("knn_fit");
    fit.sample_size(20);
    for (id, x, y) in &sets {
        for alg in ALGORITHMS {
            fit.bench_function(BenchmarkId::new(format!("{alg:?}"), id), |b| {
                b.iter(|| black_box(Knn::fit(x, y, params(alg)).unwrap()))
            });
        }
    }
    fit.finish();
}

/// A fold's preprocessing: the standardiser and the PCA fitted on `x`, applied to both.
fn standardise_and_project(x: &Matrix, q: &Matrix) -> (Matrix, Matrix) {
    let (mut x, mut q) = (x.clone(), q.clone());
    let s = Standardiser::fit(&x).unwrap();
    s.transform(&mut x);
    s.transform(&mut q);
    let pca = Pca::fit(&x, 0.95).unwrap();
    (pca.transform(&x), pca.transform(&q))
}

fn bench_fold(c: &mut Criterion) {
    let mut r = rng(9);
    let mut g = c.benchmark_group("fold");
    g.sample_size(10);
    for d in [3usize, 10, 20, 30] {
        let (x, y) = clusters(&mut r, 6000, d, 6, 1.0);
        let (q, _) = clusters(&mut r, 1500, d, 6, 1.0);
        g.bench_function(BenchmarkId::new("serial", format!("d{d}")), |b| {
            b.iter(|| {
                let (z, zq) = standardise_and_project(&x, &q);
                let knn = Knn::fit(&z, &y, KnnParams::default()).unwrap();
                let mut sc = knn.scratch();
                let n: usize = zq
                    .iter_rows()
                    .map(|row| knn.predict_into(row, &mut sc).class as usize)
                    .sum();
                black_box(n)
            })
        });
        // The prediction alone, serial against rayon's batch, on the fold's PCA scores.
        let (z, zq) = standardise_and_project(&x, &q);
        let knn = Knn::fit(&z, &y, KnnParams::default()).unwrap();
        g.bench_function(BenchmarkId::new("predict_serial", format!("d{d}")), |b| {
            let mut sc = knn.scratch();
            b.iter(|| {
                zq.iter_rows()
                    .map(|row| knn.predict_into(row, &mut sc).class as usize)
                    .sum::<usize>()
            })
        });
        g.bench_function(BenchmarkId::new("predict_batch", format!("d{d}")), |b| {
            b.iter(|| black_box(knn.predict_batch(&zq)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_searches, bench_fold);
criterion_main!(benches);
