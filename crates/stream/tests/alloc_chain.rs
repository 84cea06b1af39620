//! No allocation per sample with the REAL models: a GR model (KNN) trained on pilot P1 and an
//! FE model (regression tree) trained on a simulated subject, both wrapped in `ChainModel`,
//! through `Engine::process_sample`, for P1's whole dynamic recording (after the window has
//! filled) and for a 200 Hz simulated recording (the down-sampling path).
//!
//! The counting allocator (`tests/counting`) counts per thread.

mod common;
mod counting;

use counting::allocs;
use wristemg_control::State;
use wristemg_pipeline::Model;
use wristemg_stream::source::ReplaySource;
use wristemg_stream::testing::chain_engine;
use wristemg_stream::{Engine, EngineConfig, Sample};

fn engine(gr: &Model, fe: &Model, rate: f64) -> Engine {
    let ecfg = EngineConfig {
        clip_consecutive: 10,
        ..EngineConfig::default()
    };
    let mut e = chain_engine(Some(gr), Some(fe), rate, ecfg);
    e.enable().unwrap();
    e
}

/// Allocations while processing `samples[warm..]`, and the samples with torque.
fn count(e: &mut Engine, samples: &[Sample], warm: usize) -> (u64, usize) {
    for s in &samples[..warm] {
        e.process_sample(s);
    }
    let before = allocs();
    let mut torque = 0;
    for s in &samples[warm..] {
        torque += (e.process_sample(s).command.torque_nm != 0.0) as usize;
    }
    (allocs() - before, torque)
}

#[test]
fn real_models_allocate_nothing_per_sample() {
    let gr = common::train_gr_p1(None);
    let fe = common::train_fe_sim(None);
    let rec = common::p1_dynamic();
    let samples = ReplaySource::from_recording(&rec, None)
        .unwrap()
        .samples()
        .to_vec();
    let mut e = engine(&gr, &fe, rec.rate_hz);
    let (n, torque) = count(&mut e, &samples, 50);
    assert_eq!(n, 0, "{n} allocations in {} samples", samples.len() - 50);
    assert!(
        torque > 500,
        "the whole chain ran: torque on {torque} samples"
    );
    assert_eq!(e.controller().state(), State::Active);

    // 200 Hz input (every second sample skipped by the chain), 8-channel models.
    let gr8 = common::train_gr_p1(Some((0..8).collect()));
    let fe8 = common::train_fe_sim(Some((0..8).collect()));
    let sim = common::sim_right(3).remove(0);
    let samples = ReplaySource::from_recording(&sim, None)
        .unwrap()
        .samples()
        .to_vec();
    let mut e = engine(&gr8, &fe8, sim.rate_hz);
    let (n, _) = count(&mut e, &samples, 100);
    assert_eq!(n, 0, "{n} allocations at 200 Hz with 8 channels");

    // The raw-signal LDA pipeline (`best`) at the pilot's rate, 3 and 8 channels.
    let cfg = wristemg_pipeline::config::Pipeline::BEST.config();
    for chans in [None, Some((0..8).collect())] {
        let best = common::train_gr_p1_with(&cfg, chans);
        let mut e = engine(&best, &fe, rec.rate_hz);
        let samples = ReplaySource::from_recording(&rec, None)
            .unwrap()
            .samples()
            .to_vec();
        let (n, torque) = count(&mut e, &samples, 100);
        assert_eq!(n, 0, "{n} allocations with the best pipeline");
        assert!(
            torque > 500,
            "the LDA chain ran: torque on {torque} samples"
        );
    }

    // The force pipeline (`best` for FE: rest levels, quadratic ridge) at 200 Hz.
    let fe_cfg = wristemg_pipeline::config::Pipeline::BEST_FE.config();
    let ridge = common::train_fe_sim_with(&fe_cfg, Some((0..8).collect()));
    assert!(matches!(
        ridge.fitted.head,
        wristemg_pipeline::ModelHead::Ridge { .. }
    ));
    let mut e = engine(&gr8, &ridge, sim.rate_hz);
    let samples = ReplaySource::from_recording(&sim, None)
        .unwrap()
        .samples()
        .to_vec();
    let (n, torque) = count(&mut e, &samples, 100);
    assert_eq!(n, 0, "{n} allocations with the ridge force pipeline");
    assert!(
        torque > 100,
        "the ridge chain ran: torque on {torque} samples"
    );

    // The counter works: a Vec allocates.
    let b = allocs();
    drop(std::hint::black_box(vec![1u8; 10]));
    assert_eq!(allocs() - b, 1);
}
