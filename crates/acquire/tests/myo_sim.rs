//! The Myo driver through the simulated BLED112 (a pty), on a real recording's EMG: Male0's
//! wrist-flexion file of the Myo data set (200 Hz, int8 counts). One test per fault knob;
//! every test is bounded (the driver's waits have timeouts, and the loops here have
//! deadlines).

use std::time::{Duration, Instant};
use wristemg_acquire::bgapi::BdAddr;
use wristemg_acquire::myo::{Imu, MyoConfig, MyoDriver};
use wristemg_acquire::sim::bled112::{Faults, SimBled112, SimConfig, emg_counts};
use wristemg_acquire::{AcquireError, Device, DeviceEvent, Vibration};
use wristemg_core::Hand;
use wristemg_core::testing::data_path;

/// Male0, class 2 (wrist flexion), cycle 0: 5 s at 200 Hz.
fn recording() -> Vec<[i8; 8]> {
    let path = data_path("myo-armband-dataset/PreTrainingDataset/Male0/training0/classe_2.dat");
    let rec = wristemg_io::read_recording(&path, &Default::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let emg = emg_counts(&rec).unwrap();
    assert!(emg.len() >= 900, "{} samples", emg.len());
    emg
}

fn fast(emg: Vec<[i8; 8]>, faults: Faults) -> SimConfig {
    SimConfig {
        interval: None,
        faults,
        ..SimConfig::new(emg)
    }
}

fn quick_cfg() -> MyoConfig {
    MyoConfig {
        hand: Hand::Right,
        step_timeout: Duration::from_millis(500),
        scan_timeout: Duration::from_secs(2),
        reconnect_tries: 2,
        reconnect_pause: Duration::from_millis(50),
        ..MyoConfig::default()
    }
}

/// Where two sample sequences part: their lengths and the first index that differs, for a
/// failure message that tells lost samples from reordered or altered ones.
fn parting(got: &[[i8; 8]], want: &[[i8; 8]]) -> String {
    let first = got.iter().zip(want).position(|(a, b)| a != b);
    // Whether what follows the difference is the expected stream shifted: by +n, n samples
    // were lost there; by -n, n were repeated.
    let shift = first.and_then(|i| {
        (-8i64..=8).filter(|&n| n != 0).find(|&n| {
            let j = i as i64 + n;
            j >= 0 && {
                let j = j as usize;
                let len = got
                    .len()
                    .saturating_sub(i)
                    .min(want.len().saturating_sub(j))
                    .min(20);
                len > 0 && got[i..i + len] == want[j..j + len]
            }
        })
    });
    format!(
        "got {} samples, expected {}; first difference at {first:?}; the rest matches the \
         expected stream shifted by {shift:?}",
        got.len(),
        want.len()
    )
}

/// What a run gave: the samples in order, and the other events.
#[derive(Default)]
struct Got {
    samples: Vec<[i8; 8]>,
    arrivals: Vec<f64>,
    events: Vec<DeviceEvent>,
    /// When each of `events` was read.
    events_at: Vec<Instant>,
    imu: Vec<Imu>,
    error: Option<AcquireError>,
    /// When the error was read.
    error_at: Option<Instant>,
}

/// Reads events until `want` samples arrived, an error, or `limit` passed.
fn collect(d: &mut MyoDriver, want: usize, limit: Duration) -> Got {
    let mut g = Got::default();
    let end = Instant::now() + limit;
    while g.samples.len() < want && Instant::now() < end {
        match d.next_event(Duration::from_millis(100)) {
            Ok(Some(DeviceEvent::Emg(b))) => {
                assert_eq!(b.samples.len(), 2, "two samples per notification");
                g.arrivals.push(b.arrival_s);
                g.samples.extend(b.samples);
            }
            Ok(Some(DeviceEvent::Imu(i))) => g.imu.push(i),
            Ok(Some(e)) => {
                g.events.push(e);
                g.events_at.push(Instant::now());
            }
            Ok(None) => {}
            Err(e) => {
                g.error = Some(e);
                g.error_at = Some(Instant::now());
                break;
            }
        }
    }
    g
}

#[test]
fn driver_records_exactly_the_recordings_samples_in_order() {
    let emg = recording();
    let sim = SimBled112::start(fast(emg.clone(), Faults::default())).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    assert_eq!(
        d.firmware().unwrap().to_string(),
        "1.5.1970 (hardware rev 2)"
    );
    assert_eq!(
        d.address(),
        Some(BdAddr([0x11, 0x22, 0x33, 0x44, 0x55, 0x66]))
    );
    assert_eq!(d.name(), Some("Test Myo"));
    assert_eq!(d.id().hand, Hand::Right);
    let want = emg.len() / 2 * 2;
    let g = collect(&mut d, want, Duration::from_secs(20));
    assert!(g.error.is_none(), "{:?}", g.error);
    assert_eq!(g.samples.len(), want);
    assert!(
        g.samples == emg[..want],
        "the samples differ from the recording"
    );
    assert!(
        g.events.contains(&DeviceEvent::Battery(87)),
        "{:?}",
        g.events
    );
    assert!(
        g.arrivals.windows(2).all(|w| w[0] <= w[1]),
        "arrival stamps in order"
    );
    let st = d.stats();
    assert_eq!(st.emg_notifications as usize, want / 2);
    assert_eq!(
        (st.suspected_lost, st.bad_packets, st.disconnects),
        (0, 0, 0)
    );
    // IMU: every second notification, scaled per devices.md §1.5.
    assert!(st.imu_notifications >= (want / 4) as u64 - 2, "{st:?}");
    let imu = d.last_imu().unwrap();
    assert_eq!(imu.quat, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(imu.accel_g, [0.0, 0.0, 1.0]);
    assert_eq!(imu.gyro_dps, [1.0, -2.0, 3.0]);
    // Each one reached the consumer as an event, with the same values.
    assert_eq!(g.imu.len() as u64, st.imu_notifications);
    assert_eq!(st.bad_imu, 0);
    for i in &g.imu {
        assert_eq!(
            (i.quat, i.accel_g, i.gyro_dps),
            (imu.quat, imu.accel_g, imu.gyro_dps)
        );
    }
    assert!(g.imu.windows(2).all(|w| w[0].arrival_s <= w[1].arrival_s));
    d.vibrate(Vibration::Medium).unwrap();
    d.stop().unwrap();
    d.stop().unwrap();
    let s = sim.stop();
    assert_eq!(s.vibrations, vec![2]);
    assert_eq!(s.connects, 1);
}

#[test]
fn real_time_streaming_runs_at_200_samples_per_second() {
    let sim = SimBled112::start(SimConfig::new(recording())).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 300, Duration::from_secs(5));
    assert_eq!(g.samples.len(), 300);
    // 150 notifications, 10 ms apart: 1.49 s from the first to the last (a loaded
    // machine may add scheduling delays, never make it faster).
    let span = g.arrivals.last().unwrap() - g.arrivals[0];
    assert!((1.40..2.5).contains(&span), "span {span} s");
}

#[test]
fn stray_events_before_the_responses_are_skipped_and_counted() {
    let emg = recording();
    let faults = Faults {
        stray_events: true,
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 400, Duration::from_secs(10));
    assert!(
        g.samples == emg[..400],
        "stray EMG of the old session leaked in: {} {:?}",
        parting(&g.samples, &emg[..400]),
        g.error
    );
    // The old session's EMG, procedure_completed and disconnected(1) are stray; so are the
    // advertisement of the other device and the disconnect responses are not.
    assert!(d.stats().stray >= 3, "{:?}", d.stats());
}

#[test]
fn split_and_merged_writes_give_the_same_samples() {
    let emg = recording();
    for faults in [
        Faults {
            split_writes: true,
            ..Faults::default()
        },
        Faults {
            merge_writes: true,
            ..Faults::default()
        },
    ] {
        let sim = SimBled112::start(fast(emg.clone(), faults.clone())).unwrap();
        let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
        let g = collect(&mut d, 400, Duration::from_secs(15));
        assert!(
            g.samples == emg[..400],
            "{faults:?}: {} {:?}",
            parting(&g.samples, &emg[..400]),
            g.error
        );
        assert_eq!(d.stats().bad_packets, 0, "{faults:?}");
    }
}

#[test]
fn dropped_notifications_are_missing_samples_and_counted() {
    let emg = recording();
    let faults = Faults {
        drop_every: Some(7),
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    // 140 notifications made, every 7th dropped: 120 arrive.
    let g = collect(&mut d, 240, Duration::from_secs(10));
    let expected: Vec<[i8; 8]> = emg[..280]
        .chunks(2)
        .enumerate()
        .filter(|(i, _)| (i + 1) % 7 != 0)
        .flat_map(|(_, c)| c.iter().copied())
        .collect();
    assert!(
        g.samples == expected,
        "the samples are not the recording less the dropped ones: {} {:?}",
        parting(&g.samples, &expected),
        g.error
    );
    // Every drop shows as a gap in the characteristic rotation: the driver has seen up to
    // notification 138, after 19 drops (the 20th, 139, is not yet noticed).
    assert_eq!(d.stats().suspected_lost, 19);
    // The simulator dropped the same 19 before notification 138. (Whether it has already
    // come to the 20th, 139, when it is stopped depends on the scheduler: not asserted.)
    let s = sim.stop();
    assert_eq!(s.dropped.iter().take_while(|&&i| i < 138).count(), 19);
}

#[test]
fn a_corrupted_packet_is_skipped_and_counted_and_the_stream_goes_on() {
    let emg = recording();
    let faults = Faults {
        corrupt: vec![10, 55],
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 196, Duration::from_secs(10));
    let expected: Vec<[i8; 8]> = emg[..200]
        .chunks(2)
        .enumerate()
        .filter(|(i, _)| *i != 10 && *i != 55)
        .flat_map(|(_, c)| c.iter().copied())
        .collect();
    assert!(g.samples == expected);
    let st = d.stats();
    assert_eq!(st.bad_packets, 2, "{st:?}");
    assert_eq!(st.suspected_lost, 2, "{st:?}");
}

#[test]
fn a_slow_start_within_the_step_timeout_still_connects() {
    let faults = Faults {
        slow_start: Some(Duration::from_millis(300)),
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(recording(), faults)).unwrap();
    let t0 = Instant::now();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    assert!(t0.elapsed() >= Duration::from_millis(300));
    assert_eq!(
        collect(&mut d, 20, Duration::from_secs(5)).samples.len(),
        20
    );
}

#[test]
fn a_slow_start_beyond_the_step_timeout_times_out_naming_the_step() {
    let faults = Faults {
        slow_start: Some(Duration::from_millis(1500)),
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(recording(), faults)).unwrap();
    let t0 = Instant::now();
    let e = MyoDriver::open(sim.path(), quick_cfg()).unwrap_err();
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    match &e {
        AcquireError::Timeout {
            what,
            during,
            waited_ms,
        } => {
            assert!(what.contains(sim.path()), "{e}");
            assert!(during.contains("gap_end_procedure"), "{e}");
            assert_eq!(*waited_ms, 500);
        }
        _ => panic!("{e}"),
    }
}

#[test]
fn a_dongle_that_never_answers_times_out_naming_the_port_and_the_step() {
    let faults = Faults {
        mute: true,
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(recording(), faults)).unwrap();
    let t0 = Instant::now();
    let e = MyoDriver::open(sim.path(), quick_cfg())
        .unwrap_err()
        .to_string();
    assert!(t0.elapsed() < Duration::from_secs(2));
    assert!(
        e.contains(sim.path()) && e.contains("ending any GAP procedure"),
        "{e}"
    );
    assert!(e.contains("did not answer within 500 ms"), "{e}");
}

#[test]
fn an_armband_that_never_connects_times_out_at_the_connection_step() {
    let faults = Faults {
        never_connect: true,
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(recording(), faults)).unwrap();
    let e = MyoDriver::open(sim.path(), quick_cfg())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("waiting for connection_status") && e.contains("66:55:44:33:22:11"),
        "{e}"
    );
}

#[test]
fn legacy_firmware_is_refused_with_a_clear_message() {
    let mut cfg = fast(recording(), Faults::default());
    cfg.firmware = [0, 9, 1, 1];
    let sim = SimBled112::start(cfg).unwrap();
    let e = MyoDriver::open(sim.path(), quick_cfg()).unwrap_err();
    assert!(matches!(e, AcquireError::Unsupported { .. }), "{e}");
    let e = e.to_string();
    assert!(
        e.contains("legacy") && e.contains("0.9.1") && e.contains("1.0 or later"),
        "{e}"
    );
}

#[test]
fn a_dropped_link_is_a_disconnect_then_a_reconnect_with_the_gap_marked() {
    let emg = recording();
    let faults = Faults {
        disconnect_after: Some(50),
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 300, Duration::from_secs(15));
    assert!(g.error.is_none(), "{:?}", g.error);
    // Before the drop: the first 100 samples; after the reconnect the stream goes on from
    // where the armband was (nothing is sent while the link is down).
    assert!(g.samples == emg[..300], "samples across the reconnect");
    let kinds: Vec<&DeviceEvent> = g
        .events
        .iter()
        .filter(|e| !matches!(e, DeviceEvent::Battery(_) | DeviceEvent::Imu(_)))
        .collect();
    assert_eq!(kinds.len(), 2, "{kinds:?}");
    let (DeviceEvent::Disconnected { at_s, reason }, DeviceEvent::Reconnected { at_s: back }) =
        (kinds[0], kinds[1])
    else {
        panic!("{kinds:?}");
    };
    assert!(
        reason.contains("0x0208") && reason.contains("link supervision"),
        "{reason}"
    );
    assert!(back > at_s);
    // The gap lies between the 50th and the 51st notification's arrival.
    assert!(g.arrivals[49] <= *at_s && g.arrivals[50] >= *back);
    let st = d.stats();
    assert_eq!((st.disconnects, st.reconnects), (1, 1));
    assert_eq!(sim.stop().connects, 2);
}

#[test]
fn an_unplugged_dongle_is_a_disconnect_then_a_bounded_failure() {
    let emg = recording();
    let faults = Faults {
        unplug_after: Some(30),
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 1000, Duration::from_secs(15));
    assert!(
        g.samples == emg[..60],
        "{} {:?}",
        parting(&g.samples, &emg[..60]),
        g.events
    );
    // Bounded: with the port gone each attempt fails at the reopen, so the two attempts cost
    // one 50 ms pause. Timed from the disconnect (not from the open, which also streams the
    // first 60 samples and waits on a loaded machine's scheduler), with a wide margin.
    let (Some(lost_at), Some(failed_at)) = (g.events_at.last(), g.error_at) else {
        panic!(
            "a disconnect and then an error: {:?} {:?}",
            g.events, g.error
        );
    };
    let took = failed_at.duration_since(*lost_at);
    assert!(
        took < Duration::from_secs(3),
        "{took:?} from the disconnect to the failure"
    );
    assert!(
        matches!(g.events.last(), Some(DeviceEvent::Disconnected { reason, .. }) if reason.contains("port closed")),
        "{:?}",
        g.events
    );
    let e = g.error.expect("an error after the tries").to_string();
    assert!(e.contains("not back after 2 reconnection attempts"), "{e}");
    assert!(sim.stats().unplugged);
}

#[test]
fn a_given_address_skips_the_scan_and_a_missing_port_says_what_to_check() {
    let sim = SimBled112::start(fast(recording(), Faults::default())).unwrap();
    let cfg = MyoConfig {
        address: Some("66:55:44:33:22:11".parse().unwrap()),
        ..quick_cfg()
    };
    let mut d = MyoDriver::open(sim.path(), cfg).unwrap();
    assert_eq!(
        collect(&mut d, 10, Duration::from_secs(5)).samples.len(),
        10
    );

    let e = MyoDriver::open("/dev/wristemg-no-such-port", quick_cfg())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/dev/wristemg-no-such-port") && e.contains("plugged in"),
        "{e}"
    );
    // Not a serial port at all.
    let e = MyoDriver::open("/dev/null", quick_cfg())
        .unwrap_err()
        .to_string();
    assert!(e.contains("/dev/null") && e.contains("serial port"), "{e}");
}

#[test]
fn a_zero_timeout_still_takes_what_has_arrived() {
    let sim = SimBled112::start(fast(recording(), Faults::default())).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let mut n = 0;
    let end = Instant::now() + Duration::from_secs(5);
    while n < 20 && Instant::now() < end {
        if let Some(DeviceEvent::Emg(_)) = d.next_event(Duration::ZERO).unwrap() {
            n += 1;
        }
    }
    assert_eq!(n, 20);
}

#[test]
fn malformed_imu_notifications_are_counted_and_skipped_not_fatal() {
    let emg = recording();
    let faults = Faults {
        bad_imu: vec![0, 3, 10],
        ..Faults::default()
    };
    let sim = SimBled112::start(fast(emg.clone(), faults)).unwrap();
    let mut d = MyoDriver::open(sim.path(), quick_cfg()).unwrap();
    let g = collect(&mut d, 200, Duration::from_secs(15));
    assert!(g.error.is_none(), "{:?}", g.error);
    assert!(g.samples == emg[..200], "the EMG is untouched");
    let st = d.stats();
    assert_eq!(st.bad_imu, 3, "{st:?}");
    assert!(st.bad_packets >= 3, "{st:?}");
    assert_eq!(g.imu.len() as u64, st.imu_notifications);
    d.stop().unwrap();
    let s = sim.stop();
    // Every IMU notification sent is either delivered or counted as malformed, except the
    // last ones, still in flight when the driver stopped reading. The simulator sends one
    // IMU notification with every second EMG one, so those in flight are at most half the
    // EMG notifications sent and not read (rounded up), plus one (a busy machine lets the simulator run
    // further ahead of the reader than a fixed allowance).
    assert!(
        st.imu_notifications + st.bad_imu <= s.imu_sent,
        "{s:?} {st:?}"
    );
    assert!(s.imu_sent <= s.emg_sent.div_ceil(2), "{s:?}");
    let emg_in_flight = s.emg_sent - st.emg_notifications;
    assert!(
        st.imu_notifications + st.bad_imu + emg_in_flight.div_ceil(2) + 1 >= s.imu_sent,
        "{s:?} {st:?}"
    );
}
