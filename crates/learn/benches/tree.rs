//! Regression-tree fitting at the study's scales (default parameters; Gaussian inputs with a
//! target of `50 |x0| + 10 x1 + noise`, fixed seed). Run:
//! `cargo bench -p wristemg-learn --bench tree`.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{normal, rng};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_learn::{Matrix, RegressionTree, TreeParams};

fn bench_fit(c: &mut Criterion) {
    let mut r = rng(1);
    let mut g = c.benchmark_group("tree_fit");
    g.sample_size(10);
    for (n, d) in [
        (10_000usize, 10usize),
        (50_000, 10),
        (50_000, 30),
        (110_000, 20),
    ] {
        let x = Matrix::new(n, d, (0..n * d).map(|_| normal(&mut r)).collect()).unwrap();
        let y: Vec<f64> = x
            .iter_rows()
            .map(|row| row[0].abs() * 50.0 + row[1] * 10.0 + normal(&mut r))
            .collect();
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}_d{d}")), |b| {
            b.iter(|| black_box(RegressionTree::fit(&x, &y, TreeParams::default()).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_fit);
criterion_main!(benches);
