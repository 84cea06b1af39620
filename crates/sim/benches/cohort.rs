//! Simulating the default cohort (every subject, both forearms, the whole protocol), on all
//! cores and on one thread. One iteration is one whole cohort. Run:
//! `cargo bench -p wristemg-sim --bench cohort`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_sim::{SimConfig, simulate_cohort, simulate_cohort_threads};

fn bench_cohort(c: &mut Criterion) {
    let cfg = SimConfig::default();
    let mut g = c.benchmark_group("cohort");
    g.sample_size(10);
    g.bench_function("all_cores", |b| {
        b.iter(|| black_box(simulate_cohort(&cfg).unwrap()))
    });
    g.bench_function("one_thread", |b| {
        b.iter(|| black_box(simulate_cohort_threads(&cfg, 1).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_cohort);
criterion_main!(benches);
