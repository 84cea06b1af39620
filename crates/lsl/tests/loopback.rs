//! LSL outlets and the inlet source, end to end through liblsl, with every packet kept on this
//! machine: each test re-runs itself inside a network namespace of its own that has only a
//! loopback interface (`unshare --net`, or `unshare -rn` without root), with an LSL
//! configuration that resolves on 127.0.0.1 only (IPv6 off, known peer 127.0.0.1, machine
//! scope, TTL 0). Built with the `lsl` feature only (`.ci/lsl`).
#![cfg(feature = "lsl")]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wristemg_control::{Controller, ControllerConfig};
use wristemg_lsl::{LslError, LslOutlet, LslSource, OutletWorker, StreamDesc, loopback_config};
use wristemg_stream::testing::{CollectSink, MockModel};
use wristemg_stream::{Engine, EngineConfig, Event, RunOptions, SampleModel, run_threads};
use wristemg_testkit::netns;

/// Runs `body` in a network namespace of its own with only `lo` and the loopback-only LSL
/// configuration (session id of this test).
fn isolated(name: &str, body: impl FnOnce()) {
    netns::isolated(
        name,
        &loopback_config(&format!("wristemg-test-{name}")),
        body,
    );
}

use netns::assert_only_loopback;

fn emg_outlet(source_id: &str) -> OutletWorker {
    let desc = StreamDesc::myo_emg(source_id, "right");
    OutletWorker::spawn(&desc.name.clone(), 4096, move || LslOutlet::new(&desc)).unwrap()
}

fn engine() -> Engine {
    let ctl = Controller::new(ControllerConfig {
        sample_rate_hz: 200.0,
        ..ControllerConfig::default()
    })
    .unwrap();
    let model = || Some(Box::new(MockModel::new(8, 20)) as Box<dyn SampleModel>);
    let ecfg = EngineConfig {
        channels: Some(8),
        auto_enable: true,
        ..EngineConfig::default()
    };
    Engine::new(ecfg, ctl, model(), model()).unwrap()
}

/// A flexion on pod 1 as the Myo streams it (the mock model's wrist flexion).
fn flexion(k: usize) -> [f64; 8] {
    let s = if k % 2 == 0 { 70.0 } else { -70.0 };
    [s, 4.0, -4.0, 3.0, -3.0, (k % 7) as f64, -2.0, 1.0]
}

#[test]
fn emg_from_an_outlet_reaches_the_engine_through_the_inlet_and_a_stall_faults() {
    isolated(
        "emg_from_an_outlet_reaches_the_engine_through_the_inlet_and_a_stall_faults",
        || {
            assert_only_loopback();
            let mut out = emg_outlet("66:55:44:33:22:11");
            let src = LslSource::resolve("EMG", 5.0).unwrap();
            let s = src.stream();
            assert_eq!(
                (s.name.as_str(), s.channels, s.rate_hz),
                ("MyoEMG-right", 8, 200.0)
            );
            assert_eq!(s.source_id, "66:55:44:33:22:11");
            // The same stream by its name.
            assert_eq!(LslSource::resolve("MyoEMG-right", 5.0).unwrap().stream(), s);

            let sink = CollectSink::default();
            let records = sink.records.clone();
            let stop = Arc::new(AtomicBool::new(false));
            let stop2 = stop.clone();
            let run = std::thread::spawn(move || {
                run_threads(
                    engine(),
                    Box::new(src),
                    vec![Box::new(sink)],
                    RunOptions::default(),
                    stop2,
                )
                .map(|(r, _)| r)
            });
            // EMG in real time until the inlet is connected (LSL delivers to an inlet what is
            // pushed after it connected, not before), then 2 s more, then silence with the
            // outlet still there.
            let t0 = Instant::now();
            let n = 400;
            let mut k = 0;
            let mut connected_at = None;
            while connected_at.is_none_or(|c| k < c + n) {
                let due = Duration::from_secs_f64(k as f64 / 200.0);
                if let Some(w) = due.checked_sub(t0.elapsed()) {
                    std::thread::sleep(w);
                }
                assert!(out.push(k as f64 / 200.0, &flexion(k)));
                k += 1;
                if connected_at.is_none() {
                    assert!(
                        t0.elapsed() < Duration::from_secs(20),
                        "the inlet did not connect within 20 s"
                    );
                    if records
                        .lock()
                        .unwrap()
                        .iter()
                        .any(|r| r.event == Event::Sample)
                    {
                        connected_at = Some(k);
                    }
                }
            }
            let fault_at = loop {
                assert!(
                    t0.elapsed() < Duration::from_secs(30),
                    "no stalled fault within 30 s"
                );
                let recs = records.lock().unwrap();
                if let Some(i) = recs.iter().position(|r| {
                    r.command
                        .state
                        .fault()
                        .is_some_and(|f| f.name() == "stalled")
                }) {
                    break i;
                }
                drop(recs);
                std::thread::sleep(Duration::from_millis(50));
            };
            stop.store(true, Ordering::Relaxed);
            let report = run.join().unwrap().unwrap();
            let recs = records.lock().unwrap();
            let samples: Vec<_> = recs.iter().filter(|r| r.event == Event::Sample).collect();
            // Every sample pushed once the inlet was connected arrives, in order, 5 ms apart.
            assert!(
                samples.len() >= n,
                "{} samples, {n} pushed after connection",
                samples.len()
            );
            for w in samples.windows(2) {
                assert_eq!(w[1].seq, w[0].seq + 1);
                assert!((w[1].t_s - w[0].t_s - 0.005).abs() < 1e-6, "{:?}", w);
            }
            assert!(
                recs[..fault_at].iter().any(|r| r.command.torque_nm != 0.0),
                "the controller commanded torque before the stall"
            );
            let f = &recs[fault_at];
            assert_eq!(f.command.torque_nm, 0.0);
            assert!(report.samples >= samples.len() as u64);
            drop(recs);
            assert_eq!(out.dropped(), 0);
            out.close().unwrap();
        },
    );
}

#[test]
fn a_stream_that_is_not_there_is_a_clear_error_within_the_timeout() {
    isolated(
        "a_stream_that_is_not_there_is_a_clear_error_within_the_timeout",
        || {
            assert_only_loopback();
            let t = Instant::now();
            let e = LslSource::resolve("NoSuchType", 1.0).unwrap_err();
            assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
            assert!(matches!(e, LslError::NotFound { .. }), "{e}");
            assert!(e.to_string().contains("'NoSuchType'"), "{e}");
            // A force stream is found, and refused as an EMG source only for what it is not.
            let desc = StreamDesc::force("151000C1", 100.0);
            let mut f = OutletWorker::spawn("force", 64, move || LslOutlet::new(&desc)).unwrap();
            f.push(0.0, &[12.5]);
            let s = LslSource::resolve("Force", 5.0).unwrap();
            assert_eq!((s.stream().channels, s.stream().rate_hz), (1, 100.0));
            let irregular = StreamDesc {
                rate_hz: 0.0,
                name: "Irregular".into(),
                kind: "Markers".into(),
                ..StreamDesc::force("x", 0.0)
            };
            let _m = OutletWorker::spawn("m", 8, move || LslOutlet::new(&irregular)).unwrap();
            let e = LslSource::resolve("Irregular", 5.0).unwrap_err();
            assert!(e.to_string().contains("irregular"), "{e}");
            f.close().unwrap();
        },
    );
}
