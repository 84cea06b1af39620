//! A whole guided session against the simulators: the simulated armband (participant following
//! the cues) and the simulated Go Direct through the real Go Direct driver.

use std::sync::{Arc, Mutex};
use std::time::Duration;
use wristemg_acquire::godirect::{GoDirect, GoDirectOptions};
use wristemg_acquire::myo::Imu;
use wristemg_acquire::sim::emg::{EmgFaults, Participant, SimEmg};
use wristemg_acquire::sim::godirect::SimGoDirect;
use wristemg_acquire::{AcqClock, AcquireError, Device, DeviceEvent, DeviceId, MYO_CHANNELS};
use wristemg_core::{Gesture, Hand, Phase};
use wristemg_record::guide::LineGuide;
use wristemg_record::{Protocol, RowTap, Session, SessionConfig};

/// A row as the session's tap saw it: forearm, session time, EMG, force.
type TappedRow = (Hand, f64, Vec<f64>, Option<f64>);

/// Keeps every row the session reports as recorded.
struct RowCopy(Arc<Mutex<Vec<TappedRow>>>);

impl RowTap for RowCopy {
    fn row(&mut self, hand: Hand, t_s: f64, emg: &[f64], force: Option<f64>) {
        self.0
            .lock()
            .unwrap()
            .push((hand, t_s, emg.to_vec(), force));
    }
}

/// Passes events through and keeps a copy of every EMG sample streamed.
struct Tap {
    inner: Box<dyn Device>,
    seen: Arc<Mutex<Vec<[i8; MYO_CHANNELS]>>>,
}

impl Device for Tap {
    fn id(&self) -> &DeviceId {
        self.inner.id()
    }
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError> {
        let e = self.inner.next_event(timeout)?;
        if let Some(DeviceEvent::Emg(b)) = &e {
            self.seen.lock().unwrap().extend(b.samples.iter().copied());
        }
        Ok(e)
    }
    fn stop(&mut self) -> Result<(), AcquireError> {
        self.inner.stop()
    }
}

const PROTOCOL: &str = r#"
name = "test"
[[task]]
name = "grip"
[[task.step]]
instruction = "rest"
duration_s = 1.0
gesture = "neutral"
phase = "rest"
[[task.step]]
instruction = "squeeze to 40 N"
duration_s = 1.5
gesture = "hand_close"
phase = "step40"
effort = 0.3
force_n = 40
[[task]]
name = "flex"
[[task.step]]
instruction = "flex"
duration_s = 1.0
gesture = "wrist_flexion"
phase = "hold"
effort = 1.0
"#;

type Outcome = (
    Vec<wristemg_record::Written>,
    Vec<[i8; 8]>,
    String,
    Vec<TappedRow>,
);

fn run(speed: f64, faults: EmgFaults) -> Outcome {
    let dir = tempfile::tempdir().unwrap().keep();
    let clock = AcqClock::scaled(speed);
    let who = Participant::new();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let emg = Tap {
        inner: Box::new(SimEmg::new(clock, Hand::Right, who.clone(), 7).with_faults(faults)),
        seen: seen.clone(),
    };
    let w2 = who.clone();
    let gdx = SimGoDirect::with_force(clock, Box::new(move |t| w2.force_at(t)));
    let mut gd = GoDirect::open(gdx, clock, GoDirectOptions::default()).unwrap();
    gd.set_period_us(10_000).unwrap();
    gd.start().unwrap();
    let mut cfg = SessionConfig::new("S9", Protocol::from_toml(PROTOCOL).unwrap(), &dir);
    cfg.lead_in_s = 0.5;
    let tapped = Arc::new(Mutex::new(Vec::new()));
    let s = Session::new(cfg, clock, vec![Box::new(emg)], Some(Box::new(gd)))
        .unwrap()
        .with_participant(who)
        .with_tap(Box::new(RowCopy(tapped.clone())));
    let mut out = Vec::new();
    let written = s.run(&mut LineGuide::new(&mut out)).unwrap();
    let streamed = seen.lock().unwrap().clone();
    let tapped = tapped.lock().unwrap().clone();
    (written, streamed, String::from_utf8(out).unwrap(), tapped)
}

#[test]
fn the_files_hold_the_streamed_samples_with_the_protocol_labels_and_the_force() {
    let (written, streamed, log, tapped) = run(5.0, EmgFaults::default());
    assert_eq!(written.len(), 2, "{log}");
    assert!(
        log.contains("task 1/2 grip, step 2/2 (1.5 s): squeeze to 40 N [target 40 N]"),
        "{log}"
    );
    let recs: Vec<_> = written
        .iter()
        .map(|w| wristemg_io::read_recording(&w.path, &Default::default()).unwrap())
        .collect();
    let mut all = Vec::new();
    for (w, r) in written.iter().zip(&recs) {
        assert_eq!(r.len(), w.rows);
        assert!(r.quirks.is_empty(), "{:?}", r.quirks);
        assert!(
            r.imu.is_none(),
            "an armband without an IMU stream gets no IMU columns"
        );
        assert_eq!(r.meta.subject, "S9");
        assert_eq!(r.meta.hand, Hand::Right);
        for i in 0..r.len() {
            all.push(r.emg.row(i).iter().map(|&v| v as i8).collect::<Vec<_>>());
        }
    }
    // 2.5 s and 1.0 s at 200 Hz, give or take the sample at each edge.
    assert!((499..=501).contains(&recs[0].len()), "{}", recs[0].len());
    assert!((199..=201).contains(&recs[1].len()), "{}", recs[1].len());
    assert_eq!(recs[0].meta.task, "grip");
    // The tap saw exactly the rows written (EMG and force), in order, on the session clock.
    let forces: Vec<f64> = recs
        .iter()
        .flat_map(|r| r.primary_force().unwrap().values.clone())
        .collect();
    assert_eq!(tapped.len(), all.len());
    for (k, (hand, _, emg, force)) in tapped.iter().enumerate() {
        assert_eq!(*hand, Hand::Right);
        let as_i8: Vec<i8> = emg.iter().map(|&v| v as i8).collect();
        assert_eq!(as_i8, all[k], "tapped row {k}");
        assert_eq!(*force, Some(forces[k]), "tapped force {k}");
    }
    assert!(
        tapped[..recs[0].len()]
            .windows(2)
            .all(|w| w[1].1 > w[0].1 && (w[1].1 - w[0].1) < 0.0051),
        "tapped times are not the 200 Hz grid"
    );
    // Every row is a streamed sample, in order, none skipped: a contiguous run of the stream.
    let first = streamed
        .iter()
        .position(|s| s[..] == all[0][..])
        .expect("first row streamed");
    for (k, row) in all.iter().enumerate() {
        assert_eq!(&streamed[first + k][..], &row[..], "row {k}");
    }
    // Labels follow the steps by time; force follows the participant to 40 N.
    let r = &recs[0];
    let t = r.time_s.as_ref().unwrap();
    let g = r.labels.gesture.as_ref().unwrap();
    let p = r.labels.phase.as_ref().unwrap();
    let f = &r.primary_force().unwrap().values;
    for i in 0..r.len() {
        if t[i] < 0.99 {
            assert_eq!(
                (g[i], p[i]),
                (Some(Gesture::Neutral), Some(Phase::Rest)),
                "{}",
                t[i]
            );
            assert!(f[i].abs() < 1.0, "rest force {}", f[i]);
        } else if t[i] > 1.01 {
            assert_eq!(
                (g[i], p[i]),
                (Some(Gesture::HandClose), Some(Phase::Step(40)))
            );
        }
        if t[i] > 2.3 {
            assert!((f[i] - 40.0).abs() < 1.0, "force {} at {}", f[i], t[i]);
        }
    }
    // Times are the 200 Hz grid.
    assert!(t.windows(2).all(|w| ((w[1] - w[0]) - 0.005).abs() < 1e-9));
    assert_eq!(
        recs[1].labels.gesture.as_ref().unwrap()[100],
        Some(Gesture::WristFlexion)
    );
    // 100 Hz for the pipeline.
    let d = wristemg_record::align::to_pipeline_rate(r).unwrap();
    assert_eq!(d.len(), r.len().div_ceil(2));
}

#[test]
fn a_disconnect_leaves_a_marked_gap_not_filled_samples() {
    let (written, _, log, _) = run(
        5.0,
        EmgFaults {
            disconnect: Some((1.5, 0.5)),
            ..EmgFaults::default()
        },
    );
    assert!(log.contains("link lost"), "{log}");
    let r = wristemg_io::read_recording(&written[0].path, &Default::default()).unwrap();
    let gap = r
        .quirks
        .iter()
        .find(|q| q.kind == "gap")
        .expect("gap quirk");
    assert!(gap.detail.contains("not filled"), "{}", gap.detail);
    // 0.5 s of the 2.5 s task is missing: about 400 rows, and one jump of about 0.5 s.
    assert!((380..=420).contains(&r.len()), "{}", r.len());
    let t = r.time_s.as_ref().unwrap();
    let jumps = t.windows(2).filter(|w| w[1] - w[0] > 0.1).count();
    assert_eq!(jumps, 1);
}

#[test]
fn notifications_lost_without_a_disconnect_leave_a_marked_gap() {
    // In real time: the lateness limit is in real seconds (0.5 s), so that a machine's
    // hiccup in a faster simulated session does not read as loss.
    let (written, _, log, _) = run(
        1.0,
        EmgFaults {
            silence: Some((1.5, 1.0)),
            ..EmgFaults::default()
        },
    );
    assert!(
        !log.contains("link lost"),
        "no disconnect was announced: {log}"
    );
    let r = wristemg_io::read_recording(&written[0].path, &Default::default()).unwrap();
    let gap = r
        .quirks
        .iter()
        .find(|q| q.kind == "gap")
        .unwrap_or_else(|| panic!("no gap quirk: {:?}", r.quirks));
    assert!(
        gap.detail.contains("without a disconnect"),
        "{}",
        gap.detail
    );
    assert!(gap.detail.contains("not filled"), "{}", gap.detail);
    // 1 s of the 2.5 s task is missing: about 300 rows, and one jump of about 1 s.
    assert!((280..=320).contains(&r.len()), "{}", r.len());
    let t = r.time_s.as_ref().unwrap();
    let jumps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| d > 0.1)
        .collect();
    assert_eq!(jumps.len(), 1, "{jumps:?}");
    assert!((jumps[0] - 1.0).abs() < 0.1, "{jumps:?}");
}

/// An armband that also streams its IMU: readings every 20 ms of the session clock from
/// `from_s` on, none during `pause`, each numbered (acceleration x = number / 4).
struct WithImu {
    inner: Box<dyn Device>,
    clock: AcqClock,
    next_s: f64,
    pause: (f64, f64),
    number: u32,
    queued: Option<DeviceEvent>,
    sent: Arc<Mutex<Vec<SentImu>>>,
}

/// An IMU reading as sent: its time on the session clock and its values.
type SentImu = (f64, [f64; 10]);

impl Device for WithImu {
    fn id(&self) -> &DeviceId {
        self.inner.id()
    }
    fn streams_imu(&self) -> bool {
        true
    }
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError> {
        if let Some(e) = self.queued.take() {
            return Ok(Some(e));
        }
        let e = self.inner.next_event(timeout)?;
        let now = self.clock.now_s();
        if now < self.next_s {
            return Ok(e);
        }
        self.next_s += 0.02;
        if now >= self.pause.0 && now < self.pause.1 {
            return Ok(e);
        }
        self.number += 1;
        let k = self.number as f64;
        let imu = Imu {
            quat: [0.5, 0.5, -0.5, 0.5],
            accel_g: [k / 4.0, 0.0, -1.0],
            gyro_dps: [0.0, 1.5, k],
            arrival_s: now,
        };
        self.sent.lock().unwrap().push((now, imu.values()));
        self.queued = e;
        Ok(Some(DeviceEvent::Imu(imu)))
    }
    fn stop(&mut self) -> Result<(), AcquireError> {
        self.inner.stop()
    }
}

#[test]
fn an_armband_streaming_its_imu_gets_imu_columns_holding_the_latest_reading() {
    let dir = tempfile::tempdir().unwrap();
    let clock = AcqClock::scaled(5.0);
    let who = Participant::new();
    let t = clock.now_s();
    let sent = Arc::new(Mutex::new(Vec::new()));
    let emg = WithImu {
        inner: Box::new(SimEmg::new(clock, Hand::Left, who.clone(), 3)),
        clock,
        // The first reading 0.4 s into the first task (lead-in 0.5 s), then a 0.4 s pause.
        next_s: t + 0.9,
        pause: (t + 1.6, t + 2.0),
        number: 0,
        queued: None,
        sent: sent.clone(),
    };
    let mut cfg = SessionConfig::new("S8", Protocol::from_toml(PROTOCOL).unwrap(), dir.path());
    cfg.lead_in_s = 0.5;
    let tapped = Arc::new(Mutex::new(Vec::new()));
    let s = Session::new(cfg, clock, vec![Box::new(emg)], None)
        .unwrap()
        .with_participant(who)
        .with_tap(Box::new(RowCopy(tapped.clone())));
    let mut log = Vec::new();
    let written = s.run(&mut LineGuide::new(&mut log)).unwrap();
    let sent = sent.lock().unwrap().clone();
    let tapped = tapped.lock().unwrap().clone();
    assert_eq!(written.len(), 2);
    let recs: Vec<_> = written
        .iter()
        .map(|w| wristemg_io::read_recording(&w.path, &Default::default()).unwrap())
        .collect();
    let (mut zeros, mut stale) = (vec![0usize; 2], vec![0usize; 2]);
    let mut k = 0;
    for (f, r) in recs.iter().enumerate() {
        let imu = r.imu.as_ref().expect("IMU columns");
        assert_eq!(imu.names, Imu::COLUMNS.map(String::from).to_vec());
        assert_eq!(imu.signals.len(), r.len());
        assert!(r.meta.extra["imu"].contains("latest IMU reading"));
        for i in 0..r.len() {
            let t_s = tapped[k].1;
            k += 1;
            let row = imu.signals.row(i);
            if row.iter().all(|&v| v == 0.0) {
                // Only before the first reading.
                assert!(sent.is_empty() || t_s < sent[0].0 + 0.02, "zeros at {t_s}");
                zeros[f] += 1;
                continue;
            }
            // A reading that was sent, exactly, from at or before the row's time, and the
            // latest one but possibly the one that arrived in the same 20 ms.
            let n = (row[4] * 4.0) as usize;
            assert!(n >= 1 && n <= sent.len(), "reading {n}");
            let (at, values) = sent[n - 1];
            assert_eq!(row, &values[..], "row {i} of file {f}");
            assert!(at <= t_s, "a reading from {at} held at {t_s}");
            let newer = sent[n..].iter().take_while(|s| s.0 <= t_s - 0.01).count();
            assert_eq!(
                newer, 0,
                "row at {t_s} holds reading {n} but a newer one arrived"
            );
            stale[f] += (t_s - at > wristemg_record::IMU_STALE_S) as usize;
        }
    }
    assert_eq!(k, tapped.len(), "every tapped row is in a file");
    // About 0.4 s of rows before the first reading, about 0.3 s of stale rows in the pause.
    assert!((60..=100).contains(&zeros[0]) && zeros[1] == 0, "{zeros:?}");
    assert!((40..=80).contains(&stale[0]) && stale[1] == 0, "{stale:?}");
    let quirk = |r: &wristemg_core::Recording, kind: &str| {
        r.quirks
            .iter()
            .find(|q| q.kind == kind)
            .map(|q| q.detail.clone())
    };
    let missing = quirk(&recs[0], "imu_missing").expect("imu_missing quirk");
    assert!(
        missing.starts_with(&format!("{} samples", zeros[0])),
        "{missing}"
    );
    let old = quirk(&recs[0], "imu_stale").expect("imu_stale quirk");
    assert!(old.starts_with(&format!("{} samples", stale[0])), "{old}");
    assert!(recs[1].quirks.is_empty(), "{:?}", recs[1].quirks);
}
