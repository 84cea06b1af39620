//! `FeatureExtractor::push` + `features` per sample at the paper's settings (N = 20, AR4,
//! spatial features), for the mRMR top 3 channels and for all 8 of the Myo. One criterion
//! iteration is one sample. Run: `cargo bench -p wristemg-features --bench extractor`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_features::{FeatureExtractor, FeatureSpec};

fn bench_push_and_features(c: &mut Criterion) {
    let mut g = c.benchmark_group("push_features");
    g.throughput(Throughput::Elements(1));
    let spec = FeatureSpec::paper();
    for channels in [3usize, 8] {
        let mut fx = FeatureExtractor::new(spec.clone(), channels).unwrap();
        let mut out = vec![0.0; spec.len(channels)];
        let mut frame = vec![0.0; channels];
        let mut i = 0u64;
        g.bench_with_input(BenchmarkId::from_parameter(channels), &channels, |b, _| {
            b.iter(|| {
                // Envelope-like, positive, changing every sample.
                let v = (i as f64 * 0.37).sin().abs();
                for (c, f) in frame.iter_mut().enumerate() {
                    *f = v * (1.0 + c as f64 * 0.25);
                }
                i += 1;
                fx.push(black_box(&frame));
                fx.features(&mut out);
                black_box(out[7])
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_push_and_features);
criterion_main!(benches);
