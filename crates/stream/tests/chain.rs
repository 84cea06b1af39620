//! The engine with real trained models ([`ChainModel`]): streaming equals offline, the
//! down-sampling hold, the model loader, and every safety path ending in a fault with zero
//! torque that reaches the sink and needs a reset.

mod common;

use common::{p1_dynamic, sim_right, train_fe_sim, train_gr_p1};
use std::io::Cursor;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use wristemg_control::{FaultReason, State};
use wristemg_core::{Gesture, Recording};
use wristemg_pipeline::{FeatureStage, Model, predict_recording};
use wristemg_stream::source::{FnSource, ReaderSource, ReplaySource, Source, StreamFormat};
use wristemg_stream::testing::{CollectSink, chain_engine};
use wristemg_stream::{
    ChainModel, Engine, EngineConfig, Event, OutputRecord, RunOptions, RunReport, Sample,
    SampleModel, StopReason, run_threads,
};
use wristemg_testkit::close_rel;

fn samples_of(rec: &Recording) -> Vec<Sample> {
    ReplaySource::from_recording(rec, None)
        .unwrap()
        .samples()
        .to_vec()
}

/// Clipping tolerant enough for real pilot data (runs of up to 3 clipped logger rows).
fn tolerant() -> EngineConfig {
    EngineConfig {
        clip_consecutive: 10,
        ..EngineConfig::default()
    }
}

#[test]
fn streaming_equals_offline_gr_on_pilot_dynamic() {
    streaming_equals_offline_gr(&train_gr_p1(None));
}

/// The best raw-signal pipeline (time-domain features on the raw samples, LDA): the same
/// equality, record by record and feature by feature.
#[test]
fn streaming_equals_offline_gr_raw_signal_lda() {
    let cfg = wristemg_pipeline::config::Pipeline::BEST.config();
    let gr = common::train_gr_p1_with(&cfg, None);
    assert!(matches!(
        gr.fitted.head,
        wristemg_pipeline::ModelHead::Lda { .. }
    ));
    streaming_equals_offline_gr(&gr);
}

fn streaming_equals_offline_gr(gr: &Model) {
    let gr = gr.clone();
    let rec = p1_dynamic();
    let offline = predict_recording(&gr, &rec).unwrap();
    assert!(offline.len() > 2000, "{} offline rows", offline.len());

    // Predictions: the engine's records against `wristemg predict`'s rows, every sample.
    let mut e = chain_engine(Some(&gr), None, rec.rate_hz, tolerant());
    let recs: Vec<OutputRecord> = samples_of(&rec)
        .iter()
        .map(|s| e.process_sample(s))
        .collect();
    let mut rows = offline.iter().peekable();
    let mut compared = 0;
    for (i, r) in recs.iter().enumerate() {
        match rows.peek() {
            Some(row) if row.sample == i => {
                let name = r.gesture.map(Gesture::name).map(str::to_string);
                assert_eq!(name, row.gesture, "sample {i}");
                assert!(
                    close_rel(r.vote_share, row.share.unwrap(), 1e-9),
                    "sample {i}: share {} vs {:?}",
                    r.vote_share,
                    row.share
                );
                assert_eq!(r.t_s, row.t_s, "sample {i}");
                compared += 1;
                rows.next();
            }
            // Before the window is full there is no prediction on either side.
            _ => assert_eq!(r.gesture, None, "sample {i} has no offline row"),
        }
    }
    assert_eq!(compared, offline.len());

    // Features: the adapter's window features against the batch path (prepare the whole
    // recording: decimate, rectify, causal envelope; then the feature stage).
    let mut m = ChainModel::new(gr.clone(), rec.rate_hz).unwrap();
    let prep = wristemg_pipeline::prepare::prepare(0, &rec, &gr.config.preprocess).unwrap();
    let mut stage = FeatureStage::new(&gr.config.features, gr.fitted.scales.clone()).unwrap();
    let mut est = wristemg_stream::ModelOutput::default();
    let mut pick = vec![0.0; gr.fitted.channels.len()];
    let mut checked = 0;
    for (i, raw) in rec.emg.rows().enumerate() {
        m.process(raw, &mut est);
        for (p, &c) in pick.iter_mut().zip(&gr.fitted.channels) {
            *p = prep.envelope.row(i)[c];
        }
        let full = stage.push(&pick);
        assert_eq!(full, est.ready, "sample {i}");
        if full {
            for (j, (a, b)) in m.features().iter().zip(stage.features()).enumerate() {
                assert!(
                    close_rel(*a, *b, 1e-9),
                    "sample {i} feature {j}: {a} vs {b}"
                );
            }
            checked += 1;
        }
    }
    assert_eq!(checked, offline.len());
}

#[test]
fn streaming_equals_offline_fe_at_200_hz_with_hold() {
    streaming_equals_offline_fe(&train_fe_sim(None));
}

/// The force pipeline (`best` for FE: envelope calibrated between rest and the 95th
/// percentile, quadratic ridge): the same equality, and the window features of the
/// engine's chain against the batch path with the model's rest levels and scales.
#[test]
fn streaming_equals_offline_fe_rest_mvc_ridge() {
    let cfg = wristemg_pipeline::config::Pipeline::BEST_FE.config();
    let fe = common::train_fe_sim_with(&cfg, None);
    assert!(matches!(
        fe.fitted.head,
        wristemg_pipeline::ModelHead::Ridge { .. }
    ));
    assert_eq!(fe.fitted.offsets.len(), fe.fitted.channels.len());
    streaming_equals_offline_fe(&fe);

    let rec = sim_right(7).pop().unwrap();
    let mut m = ChainModel::new(fe.clone(), rec.rate_hz).unwrap();
    let prep = wristemg_pipeline::prepare::prepare(0, &rec, &fe.config.preprocess).unwrap();
    let mut stage = FeatureStage::with_offsets(
        &fe.config.features,
        fe.fitted.scales.clone(),
        fe.fitted.offsets.clone(),
    )
    .unwrap();
    let mut est = wristemg_stream::ModelOutput::default();
    let mut pick = vec![0.0; fe.fitted.channels.len()];
    let mut checked = 0;
    for (i, raw) in rec.emg.rows().enumerate() {
        m.process(raw, &mut est);
        // The chain runs at 100 Hz: it keeps the even samples of the 200 Hz input.
        if i % 2 != 0 {
            continue;
        }
        for (p, &c) in pick.iter_mut().zip(&fe.fitted.channels) {
            *p = prep.envelope.row(i / 2)[c];
        }
        if stage.push(&pick) {
            for (j, (a, b)) in m.features().iter().zip(stage.features()).enumerate() {
                assert!(
                    close_rel(*a, *b, 1e-9),
                    "sample {i} feature {j}: {a} vs {b}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 1000, "{checked} windows compared");
}

fn streaming_equals_offline_fe(fe: &Model) {
    let fe = fe.clone();
    // Another seed: not the training data.
    let rec = sim_right(7).pop().unwrap();
    assert_eq!(rec.rate_hz, 200.0);
    let offline = predict_recording(&fe, &rec).unwrap();
    let mut e = chain_engine(None, Some(&fe), rec.rate_hz, EngineConfig::default());
    e.enable().unwrap();
    let recs: Vec<OutputRecord> = samples_of(&rec)
        .iter()
        .map(|s| e.process_sample(s))
        .collect();
    let mut rows = offline.iter().peekable();
    let mut held = 0usize;
    for (i, r) in recs.iter().enumerate() {
        match rows.peek() {
            Some(row) if row.sample == i => {
                let want = row.force.unwrap().max(0.0);
                let got = r.force_est.unwrap();
                assert!(close_rel(got, want, 1e-9), "sample {i}: {got} vs {want}");
                rows.next();
            }
            _ if i > 0 && recs[i - 1].force_est.is_some() => {
                // A sample the 100 Hz chain skipped repeats the last estimate.
                assert_eq!(i % 2, 1, "only odd samples are skipped");
                assert_eq!(r.force_est, recs[i - 1].force_est, "sample {i}");
                held += 1;
            }
            _ => assert_eq!(r.force_est, None, "sample {i}: window not full"),
        }
    }
    assert!(rows.next().is_none());
    assert!(
        held > 1000 && held.abs_diff(offline.len()) <= 1,
        "{held} held"
    );
    // The force drives torque somewhere in the step-force task.
    assert!(recs.iter().any(|r| r.force_est.unwrap_or(0.0) > 0.3));
}

#[test]
fn streamed_loader_equals_model_load() {
    let dir = tempfile::tempdir().unwrap();
    for (name, m) in [("gr", train_gr_p1(None)), ("fe", train_fe_sim(None))] {
        let p = dir.path().join(format!("{name}.json"));
        m.save(&p).unwrap();
        let a = serde_json::to_string(&Model::load(&p).unwrap()).unwrap();
        let b = serde_json::to_string(&wristemg_stream::load_model(&p).unwrap()).unwrap();
        assert!(a == b, "{name}: the two loaders disagree");
    }
    // Bad files are errors that name the file.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"format": "something-else", "version": 1}"#).unwrap();
    let e = wristemg_stream::load_model(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.json") && e.contains("something-else"),
        "{e}"
    );
    std::fs::write(&bad, r#"{"format": "wristemg-model", "version": 9}"#).unwrap();
    let e = wristemg_stream::load_model(&bad).unwrap_err().to_string();
    assert!(e.contains("version 9"), "{e}");
}

// ---- safety paths, each through the real engine ----

struct Models {
    gr: Model,
    fe: Model,
    samples: Vec<Sample>,
    rate: f64,
}

fn models() -> Models {
    let rec = p1_dynamic();
    Models {
        gr: train_gr_p1(None),
        fe: train_fe_sim(None),
        samples: samples_of(&rec),
        rate: rec.rate_hz,
    }
}

/// An engine with both models that arms itself at the first ready estimate (`auto_enable`),
/// tolerant of the pilot data's short clipping runs.
fn self_arming(m: &Models) -> Engine {
    chain_engine(
        Some(&m.gr),
        Some(&m.fe),
        m.rate,
        EngineConfig {
            auto_enable: true,
            ..tolerant()
        },
    )
}

/// An enabled engine with both models after `n` samples of P1's dynamic recording (into the
/// flexion, so torque is being commanded).
fn active(m: &Models, n: usize, ecfg: EngineConfig) -> Engine {
    let mut e = chain_engine(Some(&m.gr), Some(&m.fe), m.rate, ecfg);
    e.enable().unwrap();
    for s in &m.samples[..n] {
        e.process_sample(s);
    }
    assert_eq!(e.controller().state(), State::Active);
    e
}

fn assert_latched(e: &mut Engine, m: &Models, from: usize, reason: FaultReason) {
    for s in &m.samples[from..from + 50] {
        let r = e.process_sample(s);
        assert_eq!(r.command.state, State::Fault(reason));
        assert_eq!(r.command.torque_nm, 0.0);
    }
    // Enabling is refused until a reset.
    assert!(e.enable().is_err());
    e.reset();
    assert_eq!(e.controller().state(), State::Disabled);
    e.enable().unwrap();
    let r = e.process_sample(&m.samples[from + 50]);
    assert_eq!(r.command.state, State::Active);
}

fn run_src(e: Engine, src: Box<dyn Source>) -> (Vec<OutputRecord>, RunReport, Engine) {
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let opts = RunOptions {
        input_capacity: 4096,
        output_capacity: 100_000,
        enable: false,
    };
    let (rep, e) = run_threads(e, src, vec![Box::new(sink)], opts, stop).unwrap();
    let v = recs.lock().unwrap().clone();
    (v, rep, e.expect("the engine came back"))
}

#[test]
fn safety_paths_with_real_models() {
    let m = models();
    // Sample 900 is about 10 s in: the flexion.
    let at = 900;
    let torque_before = {
        let e = active(&m, at, tolerant());
        e.controller().last_command().torque_nm
    };
    assert!(
        torque_before != 0.0,
        "torque is commanded before the faults"
    );

    // NaN and infinity.
    for bad_value in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut e = active(&m, at, tolerant());
        let mut bad = m.samples[at];
        bad.emg[5] = bad_value;
        let r = e.process_sample(&bad);
        assert_eq!(r.command.state, State::Fault(FaultReason::NonFinite));
        assert_eq!(r.command.torque_nm, 0.0);
        assert_latched(&mut e, &m, at + 1, FaultReason::NonFinite);
    }

    // Clipped EMG: 10 consecutive clipped samples fault, 9 do not.
    let mut e = active(&m, at, tolerant());
    for (k, s) in m.samples[at..at + 10].iter().enumerate() {
        let mut s = *s;
        s.emg[1] = -128.0;
        let r = e.process_sample(&s);
        let want = if k < 9 {
            State::Active
        } else {
            State::Fault(FaultReason::Saturated)
        };
        assert_eq!(r.command.state, want, "clipped sample {k}");
    }
    assert_eq!(e.controller().last_command().torque_nm, 0.0);
    assert_latched(&mut e, &m, at + 10, FaultReason::Saturated);

    // Channel mismatch: a 3-channel sample into 8-channel models.
    let mut e = active(&m, at, tolerant());
    let s = m.samples[at];
    let three = Sample::new(s.t_s, s.seq, &s.emg[..3], None).unwrap();
    let r = e.process_sample(&three);
    assert_eq!(r.command.state, State::Fault(FaultReason::ChannelMismatch));
    assert_eq!(r.command.torque_nm, 0.0);
    assert_latched(&mut e, &m, at + 1, FaultReason::ChannelMismatch);
}

/// A force head that computes what no trained model gives: weights or leaf values that a
/// corrupted or hand-made model could carry, finite so that loading accepts them. Whether
/// the output is infinite (the chain's output check) or finite but beyond the force limit
/// (the engine's), the first force estimate latches a model fault with zero torque, and no
/// sample before or after it commands torque. The same run with the model as trained does
/// command torque, so the comparison covers the controller.
#[test]
fn absurd_force_heads_fault_at_the_first_estimate_with_zero_torque() {
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let fill = |v: &mut serde_json::Value, x: f64| {
        for e in v.as_array_mut().expect("an array of numbers") {
            *e = serde_json::json!(x);
        }
    };
    let m = models();
    let ridge =
        common::train_fe_sim_with(&wristemg_pipeline::config::Pipeline::BEST_FE.config(), None);
    let cases: Vec<(&str, &Model, Edit)> = vec![
        (
            "ridge whose terms overflow",
            &ridge,
            Box::new(move |v| {
                let r = &mut v["fitted"]["head"]["ridge"]["ridge"];
                fill(&mut r["weights"], f64::MAX);
                // Every centred term is about f64::MAX, times a weight of f64::MAX.
                fill(&mut r["mean"], -f64::MAX);
            }),
        ),
        (
            "ridge with a finite output of 1e6 MVC",
            &ridge,
            Box::new(move |v| {
                let r = &mut v["fitted"]["head"]["ridge"]["ridge"];
                fill(&mut r["weights"], 0.0);
                r["intercept"] = serde_json::json!(1e6);
            }),
        ),
        (
            "tree with every leaf at 1e6 MVC",
            &m.fe,
            Box::new(|v| {
                let nodes = v["fitted"]["head"]["fe"]["tree"]["nodes"]
                    .as_array_mut()
                    .expect("the tree's nodes");
                for n in nodes {
                    n["value"] = serde_json::json!(1e6);
                }
            }),
        ),
    ];
    for (what, model, edit) in cases {
        // The model as trained: when its first force estimate comes, and that the run
        // commands torque.
        let mut e = chain_engine(Some(&m.gr), Some(model), m.rate, tolerant());
        e.enable().unwrap();
        let recs: Vec<OutputRecord> = m.samples[..1500]
            .iter()
            .map(|s| e.process_sample(s))
            .collect();
        let first = recs
            .iter()
            .position(|r| r.force_est.is_some())
            .expect("the trained model estimates a force");
        assert!(
            recs.iter().any(|r| r.command.torque_nm != 0.0),
            "{what}: the trained model never commanded torque"
        );

        let mut v = serde_json::to_value(model).unwrap();
        edit(&mut v);
        let bad: Model = serde_json::from_value(v).unwrap();
        let mut e = chain_engine(Some(&m.gr), Some(&bad), m.rate, tolerant());
        e.enable().unwrap();
        for (i, s) in m.samples[..1500].iter().enumerate() {
            let r = e.process_sample(s);
            assert_eq!(r.command.torque_nm, 0.0, "{what}: sample {i}");
            if i < first {
                assert_ne!(r.command.state, State::Fault(FaultReason::ModelFault));
            } else {
                assert_eq!(
                    r.command.state,
                    State::Fault(FaultReason::ModelFault),
                    "{what}: sample {i} (first estimate at {first})"
                );
            }
        }
        assert!(e.enable().is_err(), "{what}: the fault is latched");
    }
}

#[test]
fn recording_channel_mismatch_faults_on_the_sink_from_the_first_sample() {
    let m = models();
    // A 3-channel recording replayed into the 8-channel models: the run is not refused, every
    // record reports the fault with zero torque.
    let three: Vec<Sample> = m.samples[..300]
        .iter()
        .map(|s| Sample::new(s.t_s, s.seq, &s.emg[..3], None).unwrap())
        .collect();
    let e = self_arming(&m);
    let (recs, rep, _) = run_src(e, Box::new(ReplaySource::new(three, None)));
    assert_eq!(rep.samples, 300);
    let samples: Vec<_> = recs.iter().filter(|r| r.event == Event::Sample).collect();
    assert_eq!(samples.len(), 300);
    for r in samples {
        assert_eq!(r.command.state, State::Fault(FaultReason::ChannelMismatch));
        assert_eq!(r.command.torque_nm, 0.0);
        assert_eq!(r.line().fault, Some("channel_mismatch"));
    }
    assert_eq!(rep.final_state, State::Fault(FaultReason::ChannelMismatch));
}

#[test]
fn stalled_and_disconnected_sources_with_real_models() {
    let m = models();
    // Stalled: the source stops for 400 ms (watchdog 100 ms) in the middle of the flexion.
    let e = self_arming(&m);
    let owned: Vec<Sample> = m.samples[..1100].to_vec(); // moved into the source thread
    let mut it = owned.into_iter();
    let mut n = 0;
    let src = FnSource::new(
        move || {
            n += 1;
            if n == 1000 {
                std::thread::sleep(Duration::from_millis(400));
            }
            it.next()
        },
        None,
    );
    let (recs, rep, mut e) = run_src(e, Box::new(src));
    // The engine's own watchdog (a `watchdog` record) or the safety monitor (a `safety`
    // record), whichever looks first: both measure the same 100 ms on the same clock.
    let wd = recs
        .iter()
        .position(|r| matches!(r.event, Event::Watchdog | Event::Safety))
        .expect("a watchdog record");
    assert_eq!(recs[wd].command.state, State::Fault(FaultReason::Stalled));
    assert!(
        recs[..wd].iter().any(|r| r.command.torque_nm != 0.0),
        "torque before the stall"
    );
    assert!(
        recs[wd..]
            .iter()
            .all(|r| r.command.torque_nm == 0.0 && r.command.state.fault().is_some())
    );
    assert_eq!(recs[wd].line().fault, Some("stalled"));
    assert_eq!(rep.final_state, State::Fault(FaultReason::Stalled));
    assert!(e.enable().is_err(), "a stall needs a reset");

    // Disconnected: a CSV stream cut in the middle of a line.
    let mut text = String::new();
    for s in &m.samples[..950] {
        let v: Vec<String> = s.emg().iter().map(|x| x.to_string()).collect();
        text += &format!("{},{}\n", s.t_s, v.join(","));
    }
    text += "9.9,1,2,3,x";
    let src = ReaderSource::new(
        Cursor::new(text),
        StreamFormat::Csv { channels: 8 },
        "cut.csv",
        None,
    );
    let e = self_arming(&m);
    let (recs, rep, mut e) = run_src(e, Box::new(src));
    assert_eq!(rep.stop, StopReason::Disconnected);
    assert_eq!(rep.samples, 950);
    assert!(recs.iter().any(|r| r.command.torque_nm != 0.0));
    let last = recs.last().unwrap();
    assert_eq!(last.event, Event::Disconnected);
    assert_eq!(last.command.state, State::Fault(FaultReason::Disconnected));
    assert_eq!(last.command.torque_nm, 0.0);
    assert!(rep.source_error.unwrap().contains("cut.csv line 951"));
    assert!(e.enable().is_err(), "a disconnect needs a reset");
}

#[test]
fn auto_enable_arms_once_at_the_first_ready_estimate() {
    let m = models();
    let mut e = self_arming(&m);
    let recs: Vec<OutputRecord> = m.samples[..200]
        .iter()
        .map(|s| e.process_sample(s))
        .collect();
    let first = recs
        .iter()
        .position(|r| r.command.state == State::Active)
        .unwrap();
    // The window is 20 samples at the chain's rate (the pilot's nominal 100 Hz is not
    // down-sampled): sample 19 is the first with a full window.
    assert_eq!(first, 19);
    assert!(recs[..first].iter().all(|r| r.gesture.is_none()));
    // After a fault and a reset it stays disabled (no second automatic enable).
    let mut bad = m.samples[200];
    bad.emg[0] = f64::NAN;
    e.process_sample(&bad);
    e.reset();
    for s in &m.samples[201..400] {
        assert_eq!(e.process_sample(s).command.state, State::Disabled);
    }
}
