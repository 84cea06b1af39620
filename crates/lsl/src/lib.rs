//! Lab Streaming Layer for wristemg: EMG and force outlets, and an inlet as a source of the
//! real-time engine.
//!
//! The LSL parts link liblsl through the `lsl` crate and need the cargo feature `lsl` (off by
//! default: liblsl builds from source with cmake and a C++ compiler; see the README, "Lab
//! Streaming Layer"). Without the feature this crate holds what needs no liblsl: the stream
//! descriptions ([`StreamDesc`], devices.md §4.1), the outlet's thread and bounded queue
//! ([`OutletWorker`], over any [`FrameSink`]) and the loopback-only configuration used by the
//! tests ([`loopback_config`]).
//!
//! # Design
//! - liblsl's handles are not `Send`: each outlet lives on a thread of its own, created there
//!   and fed through a bounded lock-free queue of fixed-size frames. [`OutletWorker::push`]
//!   never waits and never allocates: a full queue drops the frame and counts it.
//! - Samples are pushed with explicit timestamps. A frame carries the sender's time (s, any
//!   monotonic clock: the acquisition clock of `record`, the source clock of `run`); the
//!   outlet maps it onto LSL's `local_clock` with one offset taken at its first frame, so the
//!   spacing of the timestamps is the spacing of the sample times (not of their arrival).
//! - The inlet (`LslSource`, feature `lsl`) resolves a stream by type or name with a
//!   timeout, then reads it on the engine's source thread; a stream that stops sending is
//!   first the engine's business (its watchdog latches a `stalled` fault, zero torque), and
//!   after a longer silence limit, when one is set, an error of the source that ends the run.

#![deny(missing_docs)]

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

#[cfg(feature = "lsl")]
mod live;
#[cfg(feature = "lsl")]
pub use live::{LslOutlet, LslSource, MAX_PULL, ResolvedStream, pull_samples, resolve};

/// The most channels one frame carries (the Myo's 8 pods).
pub const MAX_FRAME_CHANNELS: usize = 8;

/// Everything that can go wrong with an outlet, an inlet or a resolution.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LslError {
    /// A liblsl call failed.
    #[error("LSL: {what} failed ({detail})")]
    Lsl {
        /// What was being done (e.g. "creating the EMG outlet").
        what: String,
        /// liblsl's error.
        detail: String,
    },
    /// No stream matched within the timeout.
    #[error(
        "LSL: no stream with type or name '{query}' found within {waited_s} s (is its outlet \
         running, on this machine or one that LSL can reach? check lsl_api.cfg / LSLAPICFG)"
    )]
    NotFound {
        /// The type or name looked for.
        query: String,
        /// How long the resolution waited.
        waited_s: f64,
    },
    /// A stream that cannot be used as asked (channel count, rate, format).
    #[error("LSL stream '{stream}': {message}")]
    Unusable {
        /// The stream's name.
        stream: String,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A description or argument that does not make sense.
    #[error("LSL: {0}")]
    Invalid(String),
    /// The outlet's thread could not start or ended.
    #[error("LSL outlet '{stream}': {message}")]
    Outlet {
        /// The stream's name.
        stream: String,
        /// What happened.
        message: String,
    },
}

/// A stream's value type, as wristemg publishes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueFormat {
    /// `int8`: the Myo's raw counts, lossless.
    Int8,
    /// `float32`: force in newtons, or EMG of unknown unit.
    Float32,
}

impl ValueFormat {
    /// The LSL name of the format.
    pub fn name(self) -> &'static str {
        match self {
            ValueFormat::Int8 => "int8",
            ValueFormat::Float32 => "float32",
        }
    }
}

/// One channel's metadata (`desc/channels/channel`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelDesc {
    /// `label`, e.g. `EMG1`.
    pub label: String,
    /// `unit`, e.g. `counts`, `N`.
    pub unit: String,
    /// `type`, e.g. `EMG`, `Force`.
    pub kind: String,
}

/// What an outlet publishes: the core fields of an LSL stream info and its `desc` metadata
/// (devices.md §4.1).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamDesc {
    /// `name`.
    pub name: String,
    /// `type`: `EMG` or `Force`.
    pub kind: String,
    /// `nominal_srate`, Hz.
    pub rate_hz: f64,
    /// `channel_format`.
    pub format: ValueFormat,
    /// `source_id`: stable across restarts (the device's address or serial), so that inlets
    /// recover after a reconnection.
    pub source_id: String,
    /// One entry per channel, in order.
    pub channels: Vec<ChannelDesc>,
    /// `desc/acquisition/manufacturer`.
    pub manufacturer: String,
    /// `desc/acquisition/model`.
    pub model: String,
    /// `desc/acquisition/hand` (`left`, `right` or empty).
    pub hand: String,
    /// `desc/filtering`, free text (the Myo's EMG mode).
    pub filtering: String,
}

impl StreamDesc {
    /// The Myo's raw EMG: type `EMG`, 8 channels `EMG1..EMG8` in pod order, 200 Hz, int8
    /// counts; `source_id` should be the armband's address.
    pub fn myo_emg(source_id: &str, hand: &str) -> Self {
        StreamDesc {
            name: if hand.is_empty() {
                "MyoEMG".into()
            } else {
                format!("MyoEMG-{hand}")
            },
            kind: "EMG".into(),
            rate_hz: 200.0,
            format: ValueFormat::Int8,
            source_id: source_id.into(),
            channels: (1..=8)
                .map(|k| ChannelDesc {
                    label: format!("EMG{k}"),
                    unit: "counts".into(),
                    kind: "EMG".into(),
                })
                .collect(),
            manufacturer: "Thalmic Labs".into(),
            model: "Myo".into(),
            hand: hand.into(),
            filtering: "raw EMG mode 0x03 (unfiltered, 200 Hz)".into(),
        }
    }

    /// A hand dynamometer's grip force: type `Force`, 1 channel in newtons, at `rate_hz`.
    pub fn force(source_id: &str, rate_hz: f64) -> Self {
        StreamDesc {
            name: "GripForce".into(),
            kind: "Force".into(),
            rate_hz,
            format: ValueFormat::Float32,
            source_id: source_id.into(),
            channels: vec![ChannelDesc {
                label: "grip".into(),
                unit: "N".into(),
                kind: "Force".into(),
            }],
            manufacturer: "Vernier".into(),
            model: "Go Direct Hand Dynamometer (GDX-HD)".into(),
            hand: String::new(),
            filtering: String::new(),
        }
    }

    /// Checks what liblsl would refuse or what a frame cannot carry.
    pub fn check(&self) -> Result<(), LslError> {
        if self.name.is_empty() || self.name.contains('\0') || self.source_id.contains('\0') {
            return Err(LslError::Invalid(format!(
                "stream name '{}' / source_id: expected non-empty text without NUL",
                self.name
            )));
        }
        if self.channels.is_empty() || self.channels.len() > MAX_FRAME_CHANNELS {
            return Err(LslError::Invalid(format!(
                "stream '{}': {} channels (expected 1..={MAX_FRAME_CHANNELS})",
                self.name,
                self.channels.len()
            )));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz >= 0.0) {
            return Err(LslError::Invalid(format!(
                "stream '{}': rate {} Hz (expected a finite rate >= 0, 0 for irregular)",
                self.name, self.rate_hz
            )));
        }
        Ok(())
    }
}

/// The `lsl_api.cfg` that keeps LSL on this machine: IPv6 off, resolution only on the
/// machine scope (127.0.0.1), the loopback address as the only known peer and listen address,
/// a multicast TTL of 0, and a session id of its own (so that only outlets started with the
/// same configuration are seen). Point the `LSLAPICFG` environment variable at a file with
/// this text before the first LSL call; the tests do, inside a network namespace of their own.
pub fn loopback_config(session_id: &str) -> String {
    format!(
        "[ports]\nIPv6 = disable\n\n\
         [multicast]\nResolveScope = machine\nListenAddress = 127.0.0.1\n\
         MachineAddresses = {{127.0.0.1}}\nAddressesOverride = {{127.0.0.1}}\nTTLOverride = 0\n\n\
         [lab]\nKnownPeers = {{127.0.0.1}}\nSessionID = {session_id}\n"
    )
}

/// One sample on its way to an outlet: fixed size, so queueing it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The sample's time on the sender's clock, s.
    pub t_s: f64,
    /// Values in use.
    pub n: u8,
    /// The values (the first `n`).
    pub values: [f64; MAX_FRAME_CHANNELS],
}

impl Frame {
    /// A frame of the first up to [`MAX_FRAME_CHANNELS`] values.
    pub fn new(t_s: f64, values: &[f64]) -> Self {
        let n = values.len().min(MAX_FRAME_CHANNELS);
        let mut v = [0.0; MAX_FRAME_CHANNELS];
        v[..n].copy_from_slice(&values[..n]);
        Frame {
            t_s,
            n: n as u8,
            values: v,
        }
    }

    /// The values in use.
    pub fn values(&self) -> &[f64] {
        &self.values[..self.n as usize]
    }
}

/// Where an outlet thread sends its frames: an LSL outlet (`LslOutlet`, feature `lsl`), or
/// anything else (the tests use a vector).
pub trait FrameSink {
    /// Sends one frame.
    fn send(&mut self, frame: &Frame) -> Result<(), LslError>;
}

/// How often the outlet thread looks for new frames when its queue is empty.
const IDLE: Duration = Duration::from_millis(2);
/// How long closing an outlet waits for its thread to send what is queued.
const CLOSE_WAIT: Duration = Duration::from_secs(2);

/// An outlet on a thread of its own, fed through a bounded queue (see the crate docs).
#[derive(Debug)]
pub struct OutletWorker {
    name: String,
    prod: rtrb::Producer<Frame>,
    dropped: u64,
    failed: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<(), LslError>>>,
}

impl OutletWorker {
    /// Starts a thread that makes its sink with `make` (on that thread: liblsl's handles must
    /// stay on the thread that made them) and sends it every frame pushed, in order. Returns
    /// once the sink exists, or with the error that `make` gave.
    pub fn spawn<S, F>(name: &str, capacity: usize, make: F) -> Result<Self, LslError>
    where
        S: FrameSink,
        F: FnOnce() -> Result<S, LslError> + Send + 'static,
    {
        if capacity == 0 || capacity > 1 << 20 {
            return Err(LslError::Invalid(format!(
                "outlet '{name}': queue capacity {capacity} (expected 1..=1048576)"
            )));
        }
        let (prod, mut cons) = rtrb::RingBuffer::<Frame>::new(capacity);
        let stop = Arc::new(AtomicBool::new(false));
        let failed = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), LslError>>(1);
        let (s2, f2, n2) = (stop.clone(), failed.clone(), sent.clone());
        let thread = std::thread::Builder::new()
            .name(format!("lsl outlet {name}"))
            .spawn(move || -> Result<(), LslError> {
                let mut sink = match make() {
                    Ok(s) => {
                        let _ = ready_tx.send(Ok(()));
                        s
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return Ok(());
                    }
                };
                loop {
                    // Drain first, so that frames pushed before a stop still go out.
                    let mut any = false;
                    while let Ok(f) = cons.pop() {
                        any = true;
                        if let Err(e) = sink.send(&f) {
                            f2.store(true, Ordering::Relaxed);
                            return Err(e);
                        }
                        n2.fetch_add(1, Ordering::Relaxed);
                    }
                    if s2.load(Ordering::Relaxed) && cons.is_empty() {
                        return Ok(());
                    }
                    if !any {
                        std::thread::sleep(IDLE);
                    }
                }
            })
            .map_err(|e| LslError::Outlet {
                stream: name.into(),
                message: format!("cannot start its thread: {e}"),
            })?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(OutletWorker {
                name: name.into(),
                prod,
                dropped: 0,
                failed,
                sent,
                stop,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => Err(LslError::Outlet {
                stream: name.into(),
                message: "its thread ended before the outlet was made".into(),
            }),
        }
    }

    /// Queues one sample (time on the sender's clock, values); never waits. Returns false
    /// when the queue was full (the frame is dropped and counted) or the outlet failed.
    pub fn push(&mut self, t_s: f64, values: &[f64]) -> bool {
        if self.failed.load(Ordering::Relaxed) {
            self.dropped += 1;
            return false;
        }
        match self.prod.push(Frame::new(t_s, values)) {
            Ok(()) => true,
            Err(_) => {
                self.dropped += 1;
                false
            }
        }
    }

    /// Frames dropped so far (full queue or failed outlet).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Frames sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Sends what is queued, stops the thread and returns its outcome.
    pub fn close(mut self) -> Result<(), LslError> {
        self.finish()
    }

    /// [`OutletWorker::close`], with the final counts: (frames sent, frames dropped, the
    /// thread's outcome).
    pub fn close_counted(mut self) -> (u64, u64, Result<(), LslError>) {
        let r = self.finish();
        (self.sent(), self.dropped, r)
    }

    fn finish(&mut self) -> Result<(), LslError> {
        self.stop.store(true, Ordering::Relaxed);
        let Some(h) = self.thread.take() else {
            return Ok(());
        };
        // Bounded: an outlet stuck inside liblsl must not hold up the end of a run (the
        // source thread closes its outlets before it reports the end to the engine). A
        // thread still busy at the deadline is left behind and reported.
        let deadline = std::time::Instant::now() + CLOSE_WAIT;
        while !h.is_finished() && std::time::Instant::now() < deadline {
            std::thread::sleep(IDLE);
        }
        if !h.is_finished() {
            return Err(LslError::Outlet {
                stream: self.name.clone(),
                message: format!(
                    "its thread did not finish sending within {CLOSE_WAIT:?}; left behind"
                ),
            });
        }
        h.join().unwrap_or_else(|_| {
            Err(LslError::Outlet {
                stream: self.name.clone(),
                message: "its thread panicked".into(),
            })
        })
    }
}

impl Drop for OutletWorker {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[derive(Default, Clone)]
    struct VecSink(Arc<Mutex<Vec<Frame>>>);

    impl FrameSink for VecSink {
        fn send(&mut self, f: &Frame) -> Result<(), LslError> {
            self.0.lock().unwrap().push(*f);
            Ok(())
        }
    }

    #[test]
    fn frames_reach_the_sink_in_order_and_close_flushes_them() {
        let sink = VecSink::default();
        let got = sink.0.clone();
        let mut w = OutletWorker::spawn("t", 4096, move || Ok(sink)).unwrap();
        for k in 0..1000 {
            assert!(w.push(k as f64 * 0.005, &[k as f64, -(k as f64)]));
        }
        let (sent, dropped, r) = w.close_counted();
        r.unwrap();
        assert_eq!((sent, dropped), (1000, 0));
        let v = got.lock().unwrap();
        assert_eq!(v.len(), 1000);
        for (k, f) in v.iter().enumerate() {
            assert_eq!(f.values(), &[k as f64, -(k as f64)]);
            assert_eq!(f.t_s, k as f64 * 0.005);
        }
    }

    struct Slow;
    impl FrameSink for Slow {
        fn send(&mut self, _: &Frame) -> Result<(), LslError> {
            std::thread::sleep(Duration::from_millis(50));
            Ok(())
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_waiting() {
        let mut w = OutletWorker::spawn("slow", 4, || Ok(Slow)).unwrap();
        let t = std::time::Instant::now();
        let accepted = (0..100).filter(|&k| w.push(k as f64, &[1.0])).count();
        assert!(t.elapsed() < Duration::from_millis(40), "push waited");
        assert!(accepted <= 6, "{accepted}");
        assert_eq!(w.dropped(), 100 - accepted as u64);
    }

    /// A sink that blocks in `send` until its sender is dropped.
    struct Stuck(std::sync::mpsc::Receiver<()>);
    impl FrameSink for Stuck {
        fn send(&mut self, _: &Frame) -> Result<(), LslError> {
            let _ = self.0.recv();
            Err(LslError::Invalid("released".into()))
        }
    }

    #[test]
    fn closing_a_stuck_outlet_returns_within_its_bound_with_an_error() {
        let (release, rx) = std::sync::mpsc::channel::<()>();
        let mut w = OutletWorker::spawn("stuck", 8, move || Ok(Stuck(rx))).unwrap();
        w.push(0.0, &[1.0]);
        let t = std::time::Instant::now();
        let (sent, _, r) = w.close_counted();
        let waited = t.elapsed();
        assert!(waited >= CLOSE_WAIT, "{waited:?}");
        assert!(waited < CLOSE_WAIT + Duration::from_secs(3), "{waited:?}");
        assert_eq!(sent, 0);
        let e = r.unwrap_err().to_string();
        assert!(e.contains("stuck") && e.contains("left behind"), "{e}");
        drop(release);
    }

    struct Failing;
    impl FrameSink for Failing {
        fn send(&mut self, _: &Frame) -> Result<(), LslError> {
            Err(LslError::Invalid("gone".into()))
        }
    }

    #[test]
    fn errors_of_make_and_send_are_reported() {
        let e = OutletWorker::spawn("m", 8, || -> Result<VecSink, LslError> {
            Err(LslError::Invalid("no outlet".into()))
        })
        .unwrap_err();
        assert!(e.to_string().contains("no outlet"), "{e}");
        let mut w = OutletWorker::spawn("f", 8, || Ok(Failing)).unwrap();
        w.push(0.0, &[1.0]);
        let e = w.close().unwrap_err();
        assert!(e.to_string().contains("gone"), "{e}");
        // The counts at the close: nothing sent by a failing sink.
        let mut w = OutletWorker::spawn("f2", 8, || Ok(Failing)).unwrap();
        w.push(0.0, &[1.0]);
        let (sent, _, r) = w.close_counted();
        assert_eq!(sent, 0);
        assert!(r.is_err());
        assert!(OutletWorker::spawn("z", 0, || Ok(Slow)).is_err());
    }

    #[test]
    fn descriptions_follow_the_conventions() {
        let d = StreamDesc::myo_emg("66:55:44:33:22:11", "right");
        d.check().unwrap();
        assert_eq!(
            (d.kind.as_str(), d.rate_hz, d.channels.len()),
            ("EMG", 200.0, 8)
        );
        assert_eq!(d.channels[7].label, "EMG8");
        let f = StreamDesc::force("151000C1", 100.0);
        f.check().unwrap();
        assert_eq!(
            (f.kind.as_str(), f.channels[0].unit.as_str()),
            ("Force", "N")
        );
        let mut bad = d.clone();
        bad.channels.clear();
        assert!(bad.check().unwrap_err().to_string().contains("0 channels"));
        let cfg = loopback_config("s1");
        assert!(cfg.contains("IPv6 = disable") && cfg.contains("KnownPeers = {127.0.0.1}"));
        assert!(cfg.contains("ResolveScope = machine") && cfg.contains("SessionID = s1"));
    }
}
