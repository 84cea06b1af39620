//! `Engine::process_sample`: with the mock model, and with real trained models (the whole
//! chain: checks, features, PCA, KNN, regression tree, controller).
//! Parameters: channel count (3 = the paper's set-up, the mRMR top 3; 8 = the whole Myo).
//!
//! The real models are trained in the set-up, outside the timed closure, on one simulated
//! subject (both forearms, 28 256 KNN training points: `wristemg_pipeline::sim_models`, seed 1) and, as
//! a second training-set size, on pilot participant P1's static recordings (3 144 points);
//! the replay is fresh simulated data at 200 Hz (P1's dynamic file at 100 Hz for the pilot
//! models). One criterion iteration is one sample; at 200 Hz every second sample is skipped
//! by the 100 Hz chain, so the mean over iterations is about half the cost of a computed
//! sample. `wristemg bench latency` reports p50/p99/max separately for computed samples.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wristemg_control::{Controller, ControllerConfig};
use wristemg_core::Recording;
use wristemg_pipeline::sim_models;
use wristemg_pipeline::{ChainConfig, Model, Selection, Task, TrainOptions};
use wristemg_stream::testing::{MockModel, chain_engine, synthetic};
use wristemg_stream::{Engine, EngineConfig, Sample};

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

fn samples_of(recs: &[Recording]) -> Vec<Sample> {
    let rate = recs[0].rate_hz;
    let mut out = Vec::new();
    for r in recs {
        for row in r.emg.rows() {
            let i = out.len();
            out.push(Sample::new(i as f64 / rate, i as u64, row, None).unwrap());
        }
    }
    out
}

fn real_engine(gr: &Model, fe: &Model, rate: f64) -> Engine {
    // No clipping faults: a faulted controller would skip its torque path.
    let ecfg = EngineConfig {
        clip_level: f64::INFINITY,
        ..EngineConfig::default()
    };
    let mut e = chain_engine(Some(gr), Some(fe), rate, ecfg);
    e.enable().unwrap();
    e
}

fn pilot_models(channels: usize) -> (Model, Model, Vec<Recording>) {
    use wristemg_core::testing::data_path;
    let dir = data_path("wrist-effort-pilot/P1");
    let ds = wristemg_io::read_path(&dir, &Default::default()).unwrap();
    let sel = Selection {
        tasks: Some(vec!["neutral".into(), "flexion".into(), "extension".into()]),
        ..Selection::default()
    };
    let opts = TrainOptions {
        task: Task::Gr,
        channels: None,
        top: channels,
        cv: None,
        data_path: "P1".into(),
    };
    let gr = wristemg_pipeline::train(&ChainConfig::reference(), &ds, &sel, &opts).unwrap();
    // The pilot data has no force: the FE model is the simulated subject's.
    let (_, fe, _) = sim_models(channels, 1).unwrap();
    let dynamic = ds
        .recordings
        .iter()
        .find(|r| r.meta.task == "dynamic")
        .unwrap()
        .clone();
    (gr, fe, vec![dynamic])
}

fn bench_real_models(c: &mut Criterion) {
    let mut g = c.benchmark_group("process_sample_real");
    g.throughput(Throughput::Elements(1));
    for (name, channels) in [
        ("sim", 3usize),
        ("sim", 8),
        ("pilot_p1", 3),
        ("pilot_p1", 8),
    ] {
        let (gr, fe, recs) = if name == "sim" {
            sim_models(channels, 1).unwrap()
        } else {
            pilot_models(channels)
        };
        let rate = recs[0].rate_hz;
        let samples = samples_of(&recs);
        let span = samples.len() as f64 / rate;
        let mut engine = real_engine(&gr, &fe, rate);
        let mut i = 0usize;
        let mut t_off = 0.0;
        g.bench_with_input(
            BenchmarkId::new(format!("{name}_gr_fe"), channels),
            &channels,
            |b, _| {
                b.iter(|| {
                    let mut s = samples[i % samples.len()];
                    s.t_s += t_off;
                    i += 1;
                    if i % samples.len() == 0 {
                        t_off += span;
                    }
                    black_box(engine.process_sample(black_box(&s)))
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, bench_process_sample, bench_real_models);
criterion_main!(benches);
