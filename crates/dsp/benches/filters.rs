//! The per-sample filters of the chain: the envelope (rectify, then the causal Butterworth
//! low-pass as second-order sections) per frame, by channel count and filter order, and the
//! normaliser. Input: a fixed pseudo-random frame sequence (no I/O in the timed loop). Run:
//! `cargo bench -p wristemg-dsp --bench filters`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_dsp::{Envelope, Normaliser};

/// `frames x channels` values in [-128, 127] from a small linear congruential generator
/// (the benches need varied, reproducible input, not statistical quality).
fn frames(n: usize, channels: usize) -> Vec<f64> {
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    (0..n * channels)
        .map(|_| {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            ((s >> 56) as i64 - 128) as f64
        })
        .collect()
}

fn bench_envelope(c: &mut Criterion) {
    let mut g = c.benchmark_group("envelope_frame");
    g.throughput(Throughput::Elements(1));
    for channels in [3usize, 8] {
        for order in [2usize, 4] {
            let input = frames(4096, channels);
            let mut env = Envelope::butterworth(order, 5.0, 100.0, channels).unwrap();
            let mut out = vec![0.0; channels];
            let mut i = 0usize;
            g.bench_function(
                BenchmarkId::new(format!("order{order}"), format!("ch{channels}")),
                |b| {
                    b.iter(|| {
                        let f = &input[(i % 4096) * channels..(i % 4096 + 1) * channels];
                        i += 1;
                        env.process_frame(black_box(f), &mut out);
                        black_box(out[0])
                    })
                },
            );
        }
    }
    g.finish();
}

fn bench_normaliser(c: &mut Criterion) {
    let mut g = c.benchmark_group("normalise_frame");
    g.throughput(Throughput::Elements(1));
    for channels in [3usize, 8] {
        let input = frames(4096, channels);
        let norm = Normaliser::from_scales(vec![37.0; channels]).unwrap();
        let mut out = vec![0.0; channels];
        let mut i = 0usize;
        g.bench_function(BenchmarkId::from_parameter(format!("ch{channels}")), |b| {
            b.iter(|| {
                let f = &input[(i % 4096) * channels..(i % 4096 + 1) * channels];
                i += 1;
                norm.process_frame(black_box(f), &mut out);
                black_box(out[0])
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(300))
        .measurement_time(std::time::Duration::from_secs(1));
    targets = bench_envelope, bench_normaliser
}
criterion_main!(benches);
