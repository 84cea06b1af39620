//! Fault injection: every way the input, the models or the sinks can go wrong ends in zero
//! torque at the sample (or monitor poll) that detects it, latched until `reset`, with no
//! panic. Synchronous cases run `Engine::process_sample` on a manual clock; the monitor's
//! cases (stall, overrun, hang, sinks) run the threads of `run_threads`, on a manual clock
//! where the test needs to control time.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use wristemg_control::{Controller, ControllerConfig, FaultReason, State};
use wristemg_stream::safety::{ManualClock, SafetyConfig, TimeLimits};
use wristemg_stream::sink::RecordSink;
use wristemg_stream::source::{FnSource, ReplaySource};
use wristemg_stream::testing::{CollectSink, MockModel, mock_engine, synthetic};
use wristemg_stream::{
    Engine, EngineConfig, Event, ModelOutput, OutputRecord, RunOptions, Sample, SampleModel,
    StopReason, StreamError, run_threads,
};

const RATE: f64 = 200.0;

fn build(ecfg: EngineConfig, clock: Arc<ManualClock>) -> Engine {
    let ctl = Controller::new(ControllerConfig::default()).unwrap();
    Engine::with_clock(
        ecfg,
        ctl,
        Some(Box::new(MockModel::new(3, 20))),
        Some(Box::new(MockModel::new(3, 20))),
        clock,
    )
    .unwrap()
}

/// An enabled engine on a manual clock, fed until it commands torque; returns it, its clock,
/// and the synthetic stream with the index of the next sample to feed.
fn active(ecfg: EngineConfig) -> (Engine, Arc<ManualClock>, Vec<Sample>, usize) {
    let clock = Arc::new(ManualClock::new());
    let mut e = build(ecfg, clock.clone());
    e.enable().unwrap();
    let samples = synthetic(4000, 3, RATE, 100);
    for (i, s) in samples.iter().enumerate() {
        clock.advance(Duration::from_millis(5));
        let r = e.process_sample(s);
        if r.command.torque_nm != 0.0 && i > 150 {
            return (e, clock, samples, i + 1);
        }
    }
    panic!("the mock model never commanded torque");
}

/// Feeds `s` and asserts the record is the fault `reason` with zero torque; then feeds
/// normal samples and asserts the fault stays latched with zero torque; then resets and
/// checks the engine can be enabled and drives again.
fn assert_faults(
    e: &mut Engine,
    clock: &ManualClock,
    bad: &[Sample],
    reason: FaultReason,
    normal: &[Sample],
) {
    let mut first = None;
    for (i, s) in bad.iter().enumerate() {
        clock.advance(Duration::from_millis(5));
        let r = e.process_sample(s);
        if r.command.state.fault().is_some() && first.is_none() {
            first = Some(i);
            assert_eq!(r.command.state, State::Fault(reason), "sample {i}: {r:?}");
            assert_eq!(r.command.torque_nm, 0.0, "zero torque at detection");
            assert_eq!(r.line().fault, Some(reason.name()));
        }
    }
    assert!(first.is_some(), "no fault from the injected samples");
    for s in normal {
        clock.advance(Duration::from_millis(5));
        let r = e.process_sample(s);
        assert_eq!(r.command.state, State::Fault(reason), "latched");
        assert_eq!(r.command.torque_nm, 0.0);
    }
    assert!(e.enable().is_err(), "a latched fault refuses enable");
    e.reset();
    e.enable().unwrap();
    let mut torque = false;
    for s in normal {
        clock.advance(Duration::from_millis(5));
        let r = e.process_sample(s);
        assert!(r.command.state.fault().is_none(), "after reset: {r:?}");
        torque |= r.command.torque_nm != 0.0;
    }
    assert!(torque, "drives again after reset");
}

/// Samples `from..from+n` of `v` renumbered to continue after `after` (seq and time), so
/// that the timestamp check sees a clean continuation.
fn continue_after(v: &[Sample], from: usize, n: usize, after: &Sample) -> Vec<Sample> {
    v[from..from + n]
        .iter()
        .enumerate()
        .map(|(k, s)| Sample {
            seq: after.seq + 1 + k as u64,
            t_s: after.t_s + (k + 1) as f64 / RATE,
            ..*s
        })
        .collect()
}

fn tweak(s: &Sample, f: impl Fn(&mut Sample)) -> Sample {
    let mut c = *s;
    f(&mut c);
    c
}

#[test]
fn nan_and_infinity_fault_as_non_finite() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let (mut e, clock, v, i) = active(EngineConfig::default());
        let inj = [tweak(&v[i], |s| s.emg[1] = bad)];
        let normal = continue_after(&v, i + 1, 400, &inj[0]);
        assert_faults(&mut e, &clock, &inj, FaultReason::NonFinite, &normal);
    }
    // A non-finite timestamp too.
    let (mut e, clock, v, i) = active(EngineConfig::default());
    let inj = [tweak(&v[i], |s| s.t_s = f64::NAN)];
    let normal = continue_after(&v, i + 1, 400, &v[i]);
    assert_faults(&mut e, &clock, &inj, FaultReason::NonFinite, &normal);
}

#[test]
fn huge_finite_values_fault_without_panic() {
    // With the device's range known (Myo counts): out of range, before any model runs.
    let cfg = EngineConfig {
        input_limit: Some(128.0),
        ..EngineConfig::default()
    };
    let (mut e, clock, v, i) = active(cfg);
    let inj = [tweak(&v[i], |s| s.emg[..3].fill(1e160))];
    let normal = continue_after(&v, i + 1, 400, &inj[0]);
    assert_faults(&mut e, &clock, &inj, FaultReason::OutOfRange, &normal);
    // 129 is already impossible for an int8 device.
    let (mut e, clock, v, i) = active(EngineConfig {
        input_limit: Some(128.0),
        ..EngineConfig::default()
    });
    let inj = [tweak(&v[i], |s| s.emg[0] = 129.0)];
    let normal = continue_after(&v, i + 1, 400, &inj[0]);
    assert_faults(&mut e, &clock, &inj, FaultReason::OutOfRange, &normal);

    // Without a known range the values reach the model, whose sums overflow: the engine's
    // output check turns the infinite force into a model fault, not a panic. (No clipping
    // level either: an unknown device.)
    let (mut e, clock, v, i) = active(EngineConfig {
        clip_level: f64::INFINITY,
        ..EngineConfig::default()
    });
    let inj = [tweak(&v[i], |s| s.emg[..3].fill(1e308))];
    let normal = continue_after(&v, i + 1, 400, &inj[0]);
    assert_faults(&mut e, &clock, &inj, FaultReason::ModelFault, &normal);
}

#[test]
fn clipped_runs_fault_after_the_configured_length() {
    let cfg = EngineConfig {
        clip_consecutive: 3,
        ..EngineConfig::default()
    };
    let (mut e, clock, v, i) = active(cfg);
    // Two clipped samples pass.
    for k in 0..2 {
        clock.advance(Duration::from_millis(5));
        let r = e.process_sample(&tweak(&v[i + k], |s| s.emg[2] = 127.0));
        assert_eq!(r.command.state, State::Active);
    }
    let r = e.process_sample(&v[i + 2]);
    assert_eq!(r.command.state, State::Active, "the run restarts");
    let inj: Vec<Sample> = (0..3)
        .map(|k| tweak(&v[i + 3 + k], |s| s.emg[2] = -128.0))
        .collect();
    let normal = continue_after(&v, i + 6, 400, &inj[2]);
    assert_faults(&mut e, &clock, &inj, FaultReason::Saturated, &normal);
}

#[test]
fn bad_timestamps_are_counted_and_fault_past_the_threshold() {
    let limit = TimeLimits::default().max_anomalies as usize;
    type Inject = fn(&Sample, usize) -> Sample;
    let cases: [(&str, Inject); 5] = [
        ("frozen", |s, _| Sample { t_s: 3.0, ..*s }),
        ("backwards", |s, k| Sample {
            t_s: 3.0 - k as f64 * 0.01,
            ..*s
        }),
        ("jumping", |s, k| Sample {
            t_s: 10.0 + k as f64 * 5.0,
            ..*s
        }),
        ("absurd", |s, _| Sample { t_s: 1e17, ..*s }),
        ("duplicated", |s, _| *s),
    ];
    for (name, f) in cases {
        let (mut e, clock, v, i) = active(EngineConfig::default());
        let base = Sample { t_s: 2.995, ..v[i] };
        // Renumber so that only the injected property is wrong (seq keeps increasing
        // except for the duplicates).
        let inj: Vec<Sample> = (0..limit + 1)
            .map(|k| {
                let s = Sample {
                    seq: if name == "duplicated" {
                        base.seq
                    } else {
                        base.seq + k as u64
                    },
                    ..v[i + k]
                };
                f(&Sample { t_s: base.t_s, ..s }, k)
            })
            .collect();
        // Only the anomaly that crosses the threshold faults.
        for (k, s) in inj[..limit].iter().enumerate() {
            clock.advance(Duration::from_millis(5));
            let r = e.process_sample(s);
            assert!(
                r.command.state.fault().is_none(),
                "{name}: anomaly {k} is under the threshold"
            );
        }
        let last = *inj.last().unwrap();
        let after = Sample {
            t_s: 1e6,
            seq: last.seq + 10,
            ..last
        };
        let normal = continue_after(&v, i + limit + 2, 400, &after);
        assert_faults(
            &mut e,
            &clock,
            &inj[limit..],
            FaultReason::BadTimestamps,
            &normal[1..],
        );
        let c = e.time_counts();
        let counted = match name {
            "frozen" => c.frozen,
            "backwards" => c.backwards,
            "jumping" => c.jumps,
            "absurd" => c.absurd,
            _ => c.reordered,
        };
        assert!(counted >= limit as u64, "{name}: {c:?}");
    }
}

#[test]
fn reordered_datagrams_are_counted_and_fault_when_frequent() {
    let (mut e, clock, v, i) = active(EngineConfig::default());
    // Swap neighbours: every second sample arrives with a lower sequence number.
    let mut inj = continue_after(&v, i, 40, &v[i - 1]);
    for pair in inj.chunks_exact_mut(2) {
        let (a, b) = (pair[0].seq, pair[1].seq);
        pair[0].seq = b;
        pair[1].seq = a;
    }
    let normal = continue_after(
        &v,
        i + 40,
        400,
        &Sample {
            seq: inj[39].seq + 1,
            ..inj[39]
        },
    );
    assert_faults(&mut e, &clock, &inj, FaultReason::BadTimestamps, &normal);
    assert!(e.time_counts().reordered >= 9, "{:?}", e.time_counts());
}

#[test]
fn dropped_samples_are_counted_not_faulted() {
    let (mut e, clock, v, i) = active(EngineConfig::default());
    // Every other sample lost (sequence and time both skip).
    for k in (0..400).step_by(2) {
        clock.advance(Duration::from_millis(10));
        let r = e.process_sample(&v[i + k]);
        assert_eq!(r.command.state, State::Active, "sample {k}");
    }
    assert_eq!(e.time_counts().lost, 199);
}

/// A source that pushes `samples`, then waits for `release` and ends.
fn gated_source(samples: Vec<Sample>, release: Arc<AtomicBool>) -> FnSource {
    let mut it = samples.into_iter();
    FnSource::new(
        move || match it.next() {
            Some(s) => Some(s),
            None => {
                while !release.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                None
            }
        },
        None,
    )
}

fn opts() -> RunOptions {
    RunOptions {
        input_capacity: 8192,
        output_capacity: 100_000,
        enable: false,
    }
}

fn records(c: &Arc<Mutex<Vec<OutputRecord>>>) -> Vec<OutputRecord> {
    c.lock().unwrap().clone()
}

fn wait_for(what: &str, cond: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < Duration::from_secs(10), "timed out: {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn a_stalled_source_trips_the_monitor_on_its_own_clock() {
    // Samples stamped with a huge frozen-looking time base, then silence: the stall is
    // measured on the monitor's clock from arrival, never from the samples' timestamps.
    let clock = Arc::new(ManualClock::new());
    let mut e = build(EngineConfig::default(), clock.clone());
    e.enable().unwrap();
    let samples: Vec<Sample> = synthetic(600, 3, RATE, 100)
        .into_iter()
        .map(|s| Sample {
            t_s: 1e9 + s.t_s,
            ..s
        })
        .collect();
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let release = Arc::new(AtomicBool::new(false));
    let src = gated_source(samples, release.clone());
    let stop = Arc::new(AtomicBool::new(false));
    let handle = std::thread::spawn(move || {
        run_threads(e, Box::new(src), vec![Box::new(sink)], opts(), stop).unwrap()
    });
    wait_for("600 records", || recs.lock().unwrap().len() >= 600);
    assert!(records(&recs).iter().any(|r| r.command.torque_nm != 0.0));
    // Just under the watchdog: nothing happens.
    clock.advance(Duration::from_millis(100));
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(records(&recs).len(), 600);
    // Past it: the next poll latches the stall and sends zero torque.
    clock.advance(Duration::from_millis(2));
    wait_for("the stall record", || recs.lock().unwrap().len() > 600);
    let r = records(&recs)[600];
    assert!(matches!(r.event, Event::Safety | Event::Watchdog), "{r:?}");
    assert_eq!(r.command.state, State::Fault(FaultReason::Stalled));
    assert_eq!(r.command.torque_nm, 0.0);
    release.store(true, Ordering::SeqCst);
    let (rep, e) = handle.join().unwrap();
    assert_eq!(rep.stop, StopReason::End);
    assert_eq!(rep.final_state, State::Fault(FaultReason::Stalled));
    assert!(e.unwrap().enable().is_err(), "latched until reset");
}

/// A model that behaves like [`MockModel`] until sample `at`, then sleeps `pause` once (or
/// forever when `pause` is `None`).
struct StuckModel {
    inner: MockModel,
    n: u64,
    at: u64,
    pause: Option<Duration>,
}

impl SampleModel for StuckModel {
    fn channels(&self) -> usize {
        self.inner.channels()
    }

    fn process(&mut self, emg: &[f64], out: &mut ModelOutput) {
        self.n += 1;
        if self.n == self.at {
            match self.pause {
                Some(d) => std::thread::sleep(d),
                // A model that never returns (an endless loop in a corrupted tree walk, say).
                None => loop {
                    std::thread::sleep(Duration::from_millis(50));
                },
            }
        }
        self.inner.process(emg, out);
    }
}

fn stuck_engine(pause: Option<Duration>) -> Engine {
    let ctl = Controller::new(ControllerConfig::default()).unwrap();
    let ecfg = EngineConfig {
        safety: SafetyConfig {
            deadline: Duration::from_millis(40),
            hang_grace: Duration::from_millis(300),
            ..SafetyConfig::default()
        },
        ..EngineConfig::default()
    };
    let model = StuckModel {
        inner: MockModel::new(3, 20),
        n: 0,
        at: 500,
        pause,
    };
    let mut e = Engine::new(ecfg, ctl, Some(Box::new(model)), None).unwrap();
    e.enable().unwrap();
    e
}

#[test]
fn a_slow_model_is_an_overrun_with_zero_torque_at_once() {
    let e = stuck_engine(Some(Duration::from_millis(200)));
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let src = ReplaySource::new(synthetic(1000, 3, RATE, 100), None);
    let stop = Arc::new(AtomicBool::new(false));
    let (rep, e) = run_threads(e, Box::new(src), vec![Box::new(sink)], opts(), stop).unwrap();
    let v = records(&recs);
    // The monitor's record comes while the model is still asleep, i.e. before the record of
    // the slow sample itself (seq 499) and within a few polls of the 40 ms deadline.
    let k = v
        .iter()
        .position(|r| r.event == Event::Safety)
        .expect("a safety record");
    assert_eq!(v[k].command.state, State::Fault(FaultReason::Overrun));
    assert_eq!(v[k].command.torque_nm, 0.0);
    assert!(v[k - 1].seq < 499, "before the slow sample's own record");
    assert!(v[..k].iter().any(|r| r.command.torque_nm != 0.0));
    // Everything after it is zero torque, fault, even the record the engine computed
    // before it saw the latch (the sink's gate).
    assert!(
        v[k..]
            .iter()
            .all(|r| r.command.torque_nm == 0.0 && r.command.state.fault().is_some())
    );
    assert_eq!(
        rep.stop,
        StopReason::End,
        "the engine came back and finished"
    );
    assert_eq!(rep.samples, 1000);
    assert_eq!(rep.safety_fault, Some(FaultReason::Overrun));
    assert!(e.is_some());
}

#[test]
fn a_looping_model_is_abandoned_and_the_run_ends() {
    let e = stuck_engine(None);
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let src = ReplaySource::new(synthetic(1000, 3, RATE, 100), None);
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let (rep, e) = run_threads(e, Box::new(src), vec![Box::new(sink)], opts(), stop).unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "ended: {:?}",
        t0.elapsed()
    );
    assert!(e.is_none(), "the stuck engine is left behind");
    assert_eq!(rep.stop, StopReason::EngineHung);
    assert_eq!(rep.samples, 499);
    let v = records(&recs);
    let last = v.last().unwrap();
    assert_eq!(last.event, Event::Safety);
    assert_eq!(last.command.state, State::Fault(FaultReason::Overrun));
    assert_eq!(last.command.torque_nm, 0.0);
    assert_eq!(v.len(), 500, "499 samples and the monitor's record");
}

/// A sink that fails (or blocks) at record `at`.
struct BadSink {
    n: u64,
    at: u64,
    block: bool,
}

impl RecordSink for BadSink {
    fn write(&mut self, _r: &OutputRecord) -> Result<(), StreamError> {
        self.n += 1;
        if self.n >= self.at {
            if self.block {
                std::thread::sleep(Duration::from_secs(3));
            }
            return Err(StreamError::Io {
                what: "writing to the actuator link".into(),
                source: std::io::Error::new(std::io::ErrorKind::BrokenPipe, "closed"),
            });
        }
        Ok(())
    }
}

fn paced(n: usize) -> FnSource {
    // Real-time-ish pacing so that the run outlasts the sink's failure.
    let mut it = synthetic(n, 3, RATE, 100).into_iter();
    let count = Arc::new(AtomicU64::new(0));
    FnSource::new(
        move || {
            if count.fetch_add(1, Ordering::Relaxed) % 50 == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
            it.next()
        },
        None,
    )
}

#[test]
fn a_failing_or_blocking_sink_ends_the_run_with_zero_torque() {
    for block in [false, true] {
        let ecfg = EngineConfig {
            safety: SafetyConfig {
                sink_timeout: Duration::from_millis(200),
                ..SafetyConfig::default()
            },
            ..EngineConfig::default()
        };
        let mut e = mock_engine(ControllerConfig::default(), ecfg, 3, 20);
        e.enable().unwrap();
        let watch = CollectSink::default();
        let recs = watch.records.clone();
        let bad = BadSink {
            n: 0,
            at: 300,
            block,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let t0 = Instant::now();
        let (rep, _) = run_threads(
            e,
            Box::new(paced(200_000)),
            vec![Box::new(bad), Box::new(watch)],
            opts(),
            stop,
        )
        .unwrap();
        assert!(t0.elapsed() < Duration::from_secs(6), "{:?}", t0.elapsed());
        assert_eq!(rep.stop, StopReason::SinkFailed, "block {block}");
        assert_eq!(rep.final_state, State::Fault(FaultReason::SinkFailed));
        assert!(rep.sink_results[0].is_err());
        assert!(rep.samples < 200_000, "the run ended early");
        let v = records(&recs);
        let k = v
            .iter()
            .position(|r| r.command.state == State::Fault(FaultReason::SinkFailed))
            .expect("the other sink hears of it");
        assert!(v[..k].iter().any(|r| r.command.torque_nm != 0.0));
        assert!(v[k..].iter().all(|r| r.command.torque_nm == 0.0));
    }
}

#[test]
fn bursts_and_long_runs_stay_healthy_and_allocation_free_of_faults() {
    // A burst: 5000 samples at once into a large queue, lossless; then the same stream
    // synchronously: identical records.
    let v = synthetic(5000, 3, RATE, 100);
    let clock = Arc::new(ManualClock::new());
    let mut sync = build(EngineConfig::default(), clock);
    sync.enable().unwrap();
    let expect: Vec<OutputRecord> = v.iter().map(|s| sync.process_sample(s)).collect();
    let mut e = mock_engine(
        ControllerConfig::default(),
        wristemg_stream::testing::relaxed(EngineConfig {
            lossless: true,
            ..EngineConfig::default()
        }),
        3,
        20,
    );
    e.enable().unwrap();
    let sink = CollectSink {
        delay: Some(Duration::from_micros(20)),
        ..CollectSink::default()
    };
    let recs = sink.records.clone();
    let small = RunOptions {
        input_capacity: 16,
        output_capacity: 16,
        enable: false,
    };
    let (rep, _) = run_threads(
        e,
        Box::new(ReplaySource::new(v, None)),
        vec![Box::new(sink)],
        small,
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    assert_eq!(rep.sink_drops, vec![0], "lossless: back-pressure, no drops");
    assert_eq!(rep.safety_fault, None, "waiting on the sink is not a stall");
    let got = records(&recs);
    assert_eq!(got.len(), 5001);
    for (a, b) in expect.iter().zip(&got) {
        assert_eq!(
            OutputRecord {
                latency_ns: 0,
                ..*a
            },
            OutputRecord {
                latency_ns: 0,
                ..*b
            }
        );
    }
}

#[test]
fn udp_accepts_loopback_and_allowed_networks_only() {
    use wristemg_stream::IpNet;
    use wristemg_stream::source::UdpSource;
    let ip = |s: &str| s.parse::<std::net::IpAddr>().unwrap();
    let src = UdpSource::bind("127.0.0.1:0", None).unwrap();
    for ok in ["127.0.0.1", "127.3.2.1", "::1", "::ffff:127.0.0.1"] {
        assert!(src.accepts(ip(ok)), "{ok}");
    }
    for no in [
        "10.0.0.5",
        "192.168.1.20",
        "8.8.8.8",
        "fe80::1",
        "::ffff:10.0.0.5",
    ] {
        assert!(!src.accepts(ip(no)), "{no}");
    }
    let src = src.allow(["10.0.0.0/24".parse::<IpNet>().unwrap()]);
    assert!(src.accepts(ip("10.0.0.5")));
    assert!(src.accepts(ip("::ffff:10.0.0.5")), "IPv4-mapped");
    assert!(!src.accepts(ip("10.0.1.5")));

    // End to end on loopback: a source that allows nobody but loopback still takes
    // loopback frames; the counts say what was rejected (none here).
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = sock.local_addr().unwrap();
    let src = UdpSource::from_socket(sock, Some(Duration::from_millis(300))).unwrap();
    let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        for s in synthetic(100, 3, RATE, 100) {
            let mut buf = [0u8; wristemg_stream::frame::MAX_FRAME_LEN];
            let n = wristemg_stream::frame::encode_frame(
                &s,
                wristemg_stream::frame::SampleEncoding::I16,
                &mut buf,
            );
            tx.send_to(&buf[..n], addr).unwrap();
        }
        let mut buf = [0u8; wristemg_stream::frame::MAX_FRAME_LEN];
        let n = wristemg_stream::frame::encode_end(100, &mut buf);
        tx.send_to(&buf[..n], addr).unwrap();
    });
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let (rep, _) = run_threads(
        build(EngineConfig::default(), Arc::new(ManualClock::new())),
        Box::new(src),
        vec![Box::new(sink)],
        opts(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    sender.join().unwrap();
    assert_eq!(rep.stop, StopReason::End);
    assert_eq!(rep.source.rejected, 0);
    assert_eq!(rep.samples, 100);
    assert_eq!(records(&recs).len(), 101);
}

/// A model that panics at sample `at` (a bug in a model).
struct PanickingModel {
    inner: MockModel,
    n: u64,
    at: u64,
}

impl SampleModel for PanickingModel {
    fn channels(&self) -> usize {
        self.inner.channels()
    }

    fn process(&mut self, emg: &[f64], out: &mut ModelOutput) {
        self.n += 1;
        assert!(self.n != self.at, "injected model bug");
        self.inner.process(emg, out);
    }
}

#[test]
fn a_panicking_model_ends_the_run_with_zero_torque() {
    // Make the panic's report slow, as a backtrace on a loaded machine is: longer than the
    // compute deadline. The previous hook (the default printer, or the engine's latch if an
    // earlier test installed it) runs first, then the wait.
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        prev(info);
        if std::thread::current().name() == Some("wristemg-engine") {
            std::thread::sleep(std::time::Duration::from_millis(300));
        }
    }));
    let ctl = Controller::new(ControllerConfig::default()).unwrap();
    let model = PanickingModel {
        inner: MockModel::new(3, 20),
        n: 0,
        at: 500,
    };
    let mut e = Engine::new(EngineConfig::default(), ctl, Some(Box::new(model)), None).unwrap();
    e.enable().unwrap();
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let src = ReplaySource::new(synthetic(1000, 3, RATE, 100), None);
    let (rep, e) = run_threads(
        e,
        Box::new(src),
        vec![Box::new(sink)],
        opts(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap();
    assert!(e.is_none(), "the engine is dropped after a panic");
    assert_eq!(rep.stop, StopReason::EngineFailed);
    // The engine thread's panic hook latches `model_fault` before the backtrace is printed,
    // so the monitor cannot see the unwinding as an overrun first.
    assert_eq!(rep.safety_fault, Some(FaultReason::ModelFault));
    let v = records(&recs);
    // Every sample before the panic reached the sink (the sink's gate may have zeroed the
    // torque of those still queued when the latch came: that is its job), then the safety
    // record.
    let seqs: Vec<u64> = v[..v.len() - 1].iter().map(|r| r.seq).collect();
    assert_eq!(seqs, (0..499).collect::<Vec<u64>>());
    let last = v.last().unwrap();
    assert_eq!(last.event, Event::Safety);
    assert!(last.command.state.fault().is_some(), "{last:?}");
    assert_eq!(last.command.torque_nm, 0.0);
}
