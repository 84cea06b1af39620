//! Engine behaviour end to end: safety paths reach the sinks, drops are counted, and the
//! threaded run gives the same records as a synchronous replay.

use std::io::Cursor;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use wristemg_control::{Controller, ControllerConfig, FaultReason, State};
use wristemg_stream::frame::{MAX_FRAME_LEN, SampleEncoding, encode_end, encode_frame};
use wristemg_stream::safety::ManualClock;
use wristemg_stream::source::{FnSource, ReaderSource, ReplaySource, StreamFormat, UdpSource};
use wristemg_stream::testing::{CollectSink, MockModel, mock_engine, relaxed, synthetic};
use wristemg_stream::{
    Engine, EngineConfig, Event, OutputRecord, RunOptions, Sample, StopReason, run_threads,
};

fn engine_with(cfg: ControllerConfig, ecfg: EngineConfig) -> Engine {
    mock_engine(cfg, relaxed(ecfg), 3, 20)
}

fn engine() -> Engine {
    engine_with(ControllerConfig::default(), EngineConfig::default())
}

fn opts(enable: bool, input_capacity: usize) -> RunOptions {
    RunOptions {
        input_capacity,
        output_capacity: 100_000,
        enable,
    }
}

fn run(
    e: Engine,
    src: Box<dyn wristemg_stream::source::Source>,
    enable: bool,
) -> (Vec<OutputRecord>, wristemg_stream::RunReport) {
    run_cap(e, src, enable, 64)
}

fn run_cap(
    e: Engine,
    src: Box<dyn wristemg_stream::source::Source>,
    enable: bool,
    cap: usize,
) -> (Vec<OutputRecord>, wristemg_stream::RunReport) {
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let (rep, _) = run_threads(e, src, vec![Box::new(sink)], opts(enable, cap), stop).unwrap();
    let v = recs.lock().unwrap().clone();
    (v, rep)
}

#[test]
fn threaded_replay_equals_synchronous_replay() {
    let samples = synthetic(6000, 3, 200.0, 250);
    let mut sync = engine();
    sync.enable().unwrap();
    let expect: Vec<OutputRecord> = samples.iter().map(|s| sync.process_sample(s)).collect();
    assert!(expect.iter().any(|r| r.command.torque_nm > 0.0));
    assert!(expect.iter().any(|r| r.command.torque_nm < 0.0));

    let threaded = engine();
    let (got, rep) = run(threaded, Box::new(ReplaySource::new(samples, None)), true);
    assert_eq!(rep.stop, StopReason::End);
    assert_eq!(rep.samples, 6000);
    assert_eq!(rep.sink_drops, vec![0]);
    assert_eq!(rep.source.dropped, 0);
    assert_eq!(got.len(), 6001, "every sample plus the end record");
    for (i, (a, b)) in expect.iter().zip(&got).enumerate() {
        let strip = |r: &OutputRecord| OutputRecord {
            latency_ns: 0,
            ..*r
        };
        assert_eq!(strip(a), strip(b), "record {i}");
    }
    let end = got.last().unwrap();
    assert_eq!(end.event, Event::End);
    assert_eq!(end.command.state, State::Disabled);
    assert_eq!(end.command.torque_nm, 0.0);
    assert!(rep.latency.count == 6000 && rep.latency.max_us > 0.0);
}

#[test]
fn slow_sink_counts_drops_instead_of_stalling() {
    let samples = synthetic(400, 3, 200.0, 100);
    let e = engine();
    let sink = CollectSink {
        delay: Some(Duration::from_millis(2)),
        ..CollectSink::default()
    };
    let recs = sink.records.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let o = RunOptions {
        input_capacity: 1024,
        output_capacity: 8,
        enable: false,
    };
    let t0 = std::time::Instant::now();
    let (rep, _) = run_threads(
        e,
        Box::new(ReplaySource::new(samples, None)),
        vec![Box::new(sink)],
        o,
        stop,
    )
    .unwrap();
    assert_eq!(rep.samples, 400, "the engine processed every sample");
    let written = recs.lock().unwrap().len() as u64;
    assert!(rep.sink_drops[0] > 300, "drops: {:?}", rep.sink_drops);
    assert_eq!(written + rep.sink_drops[0], 401);
    // 400 records at 2 ms each would take 0.8 s if the engine waited for the sink.
    assert!(
        t0.elapsed() < Duration::from_millis(600),
        "{:?}",
        t0.elapsed()
    );
}

/// Waits (sleeping 1 ms at a time, at most 10 s) until `cond` holds; the caller's assertions
/// report what did not happen if it never does.
fn wait_until(cond: impl Fn() -> bool) {
    let t0 = std::time::Instant::now();
    while !cond() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn stalled_source_trips_the_watchdog_and_reaches_the_sink() {
    // The engine runs on a manual clock that only the source moves. Before its 60th sample
    // the source waits (in real time, bounded) until the 59 samples before it have reached
    // the sink, moves the clock 300 ms on (the stall, well past the 50 ms watchdog), and
    // waits until the stall record has reached the sink before it goes on.
    let cfg = ControllerConfig {
        watchdog_ms: 50.0,
        ..ControllerConfig::default()
    };
    let clock = Arc::new(ManualClock::new());
    let e = Engine::with_clock(
        relaxed(EngineConfig::default()),
        Controller::new(cfg).unwrap(),
        Some(Box::new(MockModel::new(3, 20))),
        Some(Box::new(MockModel::new(3, 20))),
        clock.clone(),
    )
    .unwrap();
    let sink = CollectSink::default();
    let recs = sink.records.clone();
    let seen = recs.clone();
    let is_stall = |r: &OutputRecord| matches!(r.event, Event::Watchdog | Event::Safety);
    let mut it = synthetic(100, 3, 200.0, 50).into_iter();
    let mut n = 0;
    let src = FnSource::new(
        move || {
            n += 1;
            if n == 60 {
                wait_until(|| seen.lock().unwrap().len() >= 59);
                clock.advance(Duration::from_millis(300)); // the stall
                wait_until(|| seen.lock().unwrap().iter().any(is_stall));
            }
            it.next()
        },
        None,
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (rep, _) =
        run_threads(e, Box::new(src), vec![Box::new(sink)], opts(true, 64), stop).unwrap();
    let recs = recs.lock().unwrap().clone();
    // The stall is reported by the monitor (a zero-torque record on its own queue) and once by
    // the engine when it picks the latched fault up (or by the engine's own watchdog if its
    // idle tick sees it first): one or two records, all zero torque.
    let wd: Vec<_> = recs.iter().filter(|r| is_stall(r)).collect();
    assert!((1..=2).contains(&wd.len()), "stall reports: {wd:?}");
    for r in &wd {
        assert_eq!(r.command.state, State::Fault(FaultReason::Stalled), "{r:?}");
        assert_eq!(r.command.torque_nm, 0.0);
        assert_eq!(r.seq, 58, "stamped with the last sample before the stall");
    }
    // It comes right after the 59 samples before the stall, and everything after it stays
    // faulted with zero torque.
    let pos = recs.iter().position(is_stall).unwrap();
    assert_eq!(pos, 59, "the stall record follows the 59 samples before it");
    assert_eq!(
        rep.samples, 100,
        "the samples after the stall are still processed"
    );
    assert!(
        recs[pos..]
            .iter()
            .all(|r| r.command.torque_nm == 0.0 && r.command.state.fault().is_some())
    );
    assert_eq!(rep.final_state, State::Fault(FaultReason::Stalled));
}

#[test]
fn disconnect_faults_and_reaches_the_sink() {
    // A CSV stream that breaks on line 40: the source reports a disconnect.
    let mut text = String::from("t,e1,e2,e3\n");
    for s in synthetic(38, 3, 200.0, 10) {
        text += &format!("{},{},{},{}\n", s.t_s, s.emg[0], s.emg[1], s.emg[2]);
    }
    text += "0.2,1,2,oops\n";
    let src = ReaderSource::new(
        Cursor::new(text),
        StreamFormat::Csv { channels: 3 },
        "test.csv",
        None,
    );
    let e = engine();
    let (recs, rep) = run(e, Box::new(src), true);
    assert_eq!(rep.stop, StopReason::Disconnected);
    assert_eq!(rep.samples, 38);
    let err = rep.source_error.unwrap();
    assert!(
        err.contains("test.csv line 40") && err.contains("oops"),
        "{err}"
    );
    let last = recs.last().unwrap();
    assert_eq!(last.event, Event::Disconnected);
    assert_eq!(last.command.state, State::Fault(FaultReason::Disconnected));
    assert_eq!(last.command.torque_nm, 0.0);
}

fn active_engine_after(samples: &[Sample]) -> Engine {
    let mut e = engine();
    e.enable().unwrap();
    for s in samples {
        e.process_sample(s);
    }
    assert_eq!(e.controller().state(), State::Active);
    e
}

#[test]
fn nan_input_faults_with_zero_torque() {
    let samples = synthetic(400, 3, 200.0, 100);
    let mut e = active_engine_after(&samples[..350]);
    assert!(
        e.controller().last_command().torque_nm != 0.0,
        "torque before the fault"
    );
    let mut bad = samples[350];
    bad.emg[1] = f64::NAN;
    let r = e.process_sample(&bad);
    assert_eq!(r.command.state, State::Fault(FaultReason::NonFinite));
    assert_eq!(r.command.torque_nm, 0.0);
    // Latched: healthy samples do not clear it.
    for s in &samples[351..] {
        let r = e.process_sample(s);
        assert_eq!(r.command.state, State::Fault(FaultReason::NonFinite));
        assert_eq!(r.command.torque_nm, 0.0);
    }
    // Infinity too, via a fresh engine.
    let mut e = active_engine_after(&samples[..350]);
    bad.emg[1] = f64::INFINITY;
    assert_eq!(
        e.process_sample(&bad).command.state,
        State::Fault(FaultReason::NonFinite)
    );
    // Reset, then enable again.
    e.reset();
    assert_eq!(e.controller().state(), State::Disabled);
    e.enable().unwrap();
    assert_eq!(e.process_sample(&samples[352]).command.state, State::Active);
}

#[test]
fn channel_mismatch_faults() {
    let samples = synthetic(100, 3, 200.0, 100);
    let mut e = active_engine_after(&samples[..50]);
    let four = Sample::new(samples[50].t_s, 50, &[1.0, 2.0, 3.0, 4.0], None).unwrap();
    let r = e.process_sample(&four);
    assert_eq!(r.command.state, State::Fault(FaultReason::ChannelMismatch));
    assert_eq!(r.command.torque_nm, 0.0);
    // And models disagreeing at construction is a set-up error.
    let ctl = Controller::new(ControllerConfig::default()).unwrap();
    let err = Engine::new(
        EngineConfig::default(),
        ctl,
        Some(Box::new(MockModel::new(3, 5))),
        Some(Box::new(MockModel::new(8, 5))),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("FE model takes 8 channels"),
        "{err}"
    );
}

#[test]
fn csv_line_with_other_channel_count_faults_the_controller() {
    let text = "0.000,1,2,3\n0.005,1,2,3\n0.010,1,2,3,4,5\n";
    let src = ReaderSource::new(
        Cursor::new(text.to_string()),
        StreamFormat::Csv { channels: 3 },
        "x",
        None,
    );
    let e = engine();
    let (recs, rep) = run(e, Box::new(src), true);
    // 3 EMG + force = 5 fields is fine; 5 values + t = 6 fields is a 5-channel sample.
    assert_eq!(rep.samples, 3);
    assert_eq!(
        recs[2].command.state,
        State::Fault(FaultReason::ChannelMismatch)
    );
}

#[test]
fn clipped_emg_faults_after_the_configured_run() {
    let ecfg = EngineConfig {
        clip_consecutive: 3,
        ..EngineConfig::default()
    };
    let mut e = engine_with(ControllerConfig::default(), ecfg);
    e.enable().unwrap();
    let clip = |i: u64| Sample::new(i as f64 * 0.005, i, &[127.0, 0.0, -3.0], None).unwrap();
    let ok = |i: u64| Sample::new(i as f64 * 0.005, i, &[12.0, 0.0, -3.0], None).unwrap();
    assert_eq!(e.process_sample(&clip(0)).command.state, State::Active);
    assert_eq!(e.process_sample(&clip(1)).command.state, State::Active);
    assert_eq!(
        e.process_sample(&ok(2)).command.state,
        State::Active,
        "the run restarts"
    );
    e.process_sample(&clip(3));
    e.process_sample(&clip(4));
    let r = e.process_sample(&clip(5));
    assert_eq!(r.command.state, State::Fault(FaultReason::Saturated));
    assert_eq!(r.command.torque_nm, 0.0);
    let neg = Sample::new(1.0, 9, &[-128.0, 0.0, 0.0], None).unwrap();
    let mut e = engine();
    e.enable().unwrap();
    assert_eq!(
        e.process_sample(&neg).command.state,
        State::Fault(FaultReason::Saturated)
    );
}

#[test]
fn binary_stream_and_udp_sources_deliver_frames() {
    let samples = synthetic(300, 3, 200.0, 100);
    let mut bytes = Vec::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for s in &samples {
        let n = encode_frame(s, SampleEncoding::I16, &mut buf);
        bytes.extend_from_slice(&buf[..n]);
    }
    let n = encode_end(300, &mut buf);
    bytes.extend_from_slice(&buf[..n]);
    let e = engine();
    // A reader source drops on a full queue like a live device: give it room for all.
    let src = ReaderSource::new(
        Cursor::new(bytes.clone()),
        StreamFormat::Binary,
        "bin",
        None,
    );
    let (recs, rep) = run_cap(e, Box::new(src), false, 1024);
    assert_eq!(rep.stop, StopReason::End);
    assert_eq!(rep.samples, 300);
    // With a small queue the reader drops, and says how many.
    let e2 = engine();
    let src = ReaderSource::new(Cursor::new(bytes), StreamFormat::Binary, "bin", None);
    let (_, rep2) = run_cap(e2, Box::new(src), false, 4);
    assert_eq!(rep2.samples + rep2.source.dropped, 300);
    let mut sync = engine();
    for (s, r) in samples.iter().zip(&recs) {
        let expect = sync.process_sample(s);
        assert_eq!(expect.gesture, r.gesture);
        assert_eq!(expect.force_est, r.force_est);
        assert_eq!(expect.seq, r.seq);
    }

    // UDP on the loopback interface: one frame per datagram, a garbage datagram, an end frame.
    let udp = UdpSource::bind("127.0.0.1:0", None).unwrap();
    let addr = udp.local_addr().unwrap();
    let sender = std::thread::spawn(move || {
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; MAX_FRAME_LEN];
        std::thread::sleep(Duration::from_millis(50));
        for s in &samples[..50] {
            let n = encode_frame(s, SampleEncoding::F32, &mut buf);
            sock.send_to(&buf[..n], addr).unwrap();
            std::thread::sleep(Duration::from_micros(300));
        }
        sock.send_to(b"garbage", addr).unwrap();
        let n = encode_end(50, &mut buf);
        std::thread::sleep(Duration::from_millis(20));
        sock.send_to(&buf[..n], addr).unwrap();
    });
    let e = engine();
    let (recs, rep) = run(e, Box::new(udp), false);
    sender.join().unwrap();
    assert_eq!(rep.stop, StopReason::End);
    assert_eq!(rep.source.bad, 1);
    assert!(
        rep.samples >= 45,
        "loopback UDP lost too much: {}",
        rep.samples
    );
    assert!(
        recs.iter()
            .filter(|r| r.event == Event::Sample)
            .all(|r| r.seq < 50)
    );
}

#[test]
fn json_and_csv_sinks_write_every_field() {
    use wristemg_stream::sink::{CsvSink, JsonLinesSink, RecordSink};
    let samples = synthetic(60, 3, 200.0, 30);
    let mut e = engine();
    e.enable().unwrap();
    let recs: Vec<_> = samples.iter().map(|s| e.process_sample(s)).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.csv");
    let mut csv = CsvSink::create(&path).unwrap();
    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl std::io::Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let out = Shared::default();
    let mut json = JsonLinesSink::new(out.clone());
    for r in &recs {
        csv.write(r).unwrap();
        json.write(r).unwrap();
    }
    csv.flush().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 61);
    assert_eq!(lines[0], wristemg_stream::CSV_HEADER);
    let cols = lines[0].split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == cols));
    let last: Vec<&str> = lines[60].split(',').collect();
    assert_eq!(last[0], "sample");
    assert_eq!(last[1], "59");
    assert_eq!(last[12], "active");

    let jtext = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    let jl: Vec<serde_json::Value> = jtext
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(jl.len(), 60);
    let v = &jl[59];
    for key in [
        "event",
        "seq",
        "t_s",
        "gesture",
        "vote_share",
        "force_est",
        "force_meas",
        "cmd_gesture",
        "cmd_vote_share",
        "dof",
        "direction",
        "torque_nm",
        "state",
        "fault",
        "latency_ns",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["seq"], 59);
    assert_eq!(v["state"], "active");
    assert!((v["t_s"].as_f64().unwrap() - 59.0 / 200.0).abs() < 1e-12);
    assert_eq!(v["torque_nm"].as_f64().unwrap(), recs[59].command.torque_nm);
}

#[test]
fn udp_sink_sends_json_datagrams() {
    use wristemg_stream::sink::{RecordSink, UdpSink};
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut sink = UdpSink::connect(&rx.local_addr().unwrap().to_string()).unwrap();
    let mut e = engine();
    let r = e.process_sample(&synthetic(1, 3, 200.0, 10)[0]);
    sink.write(&r).unwrap();
    let mut buf = [0u8; 2048];
    let n = rx.recv(&mut buf).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
    assert_eq!(v["event"], "sample");
    assert_eq!(v["state"], "disabled");
}

#[test]
fn paced_replay_takes_real_time() {
    let samples = synthetic(40, 3, 200.0, 10); // 0.2 s of data
    let e = engine();
    let t0 = std::time::Instant::now();
    let (_, rep) = run(e, Box::new(ReplaySource::new(samples, Some(1.0))), false);
    let dt = t0.elapsed();
    assert_eq!(rep.samples, 40);
    assert!(dt >= Duration::from_millis(190), "{dt:?}");
}
