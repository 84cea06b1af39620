//! `Engine::process_sample` with the mock model (the real-model bench comes with the pipeline).
//! Parameters: channel count (3 = the paper's selected channels 2, 5, 8; 8 = the whole Myo).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_control::{Controller, ControllerConfig};
use wristemg_stream::testing::{MockModel, synthetic};
use wristemg_stream::{Engine, EngineConfig};

fn bench_process_sample(c: &mut Criterion) {
    let mut g = c.benchmark_group("process_sample");
    g.throughput(Throughput::Elements(1));
    for channels in [3usize, 8] {
        let samples = synthetic(4096, channels, 200.0, 200);
        let ctl = Controller::new(ControllerConfig::default()).unwrap();
        let gr = MockModel::new(channels, 40);
        let fe = MockModel::new(channels, 40);
        let mut engine = Engine::new(
            EngineConfig::default(),
            ctl,
            Some(Box::new(gr)),
            Some(Box::new(fe)),
        )
        .unwrap();
        engine.enable().unwrap();
        let mut i = 0usize;
        let mut t_off = 0.0;
        g.bench_with_input(
            BenchmarkId::new("mock_gr_fe", channels),
            &channels,
            |b, _| {
                b.iter(|| {
                    // Keep timestamps increasing across passes so the watchdog stays quiet.
                    let mut s = samples[i % samples.len()];
                    s.t_s += t_off;
                    i += 1;
                    if i % samples.len() == 0 {
                        t_off += samples.len() as f64 / 200.0;
                    }
                    black_box(engine.process_sample(black_box(&s)))
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, bench_process_sample);
criterion_main!(benches);
