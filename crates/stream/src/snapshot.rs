//! The engine's latest state for a live view: a [`SnapshotSlot`] the engine writes after
//! every record and any other thread reads, without either ever waiting on the other.
//!
//! **Design.** A sequence lock over a fixed array of [`AtomicU64`] words (the workspace
//! forbids unsafe code, so the data are atomics rather than a plain struct behind a raw
//! pointer). The writer makes the version odd, stores the words, and makes it even again; a
//! reader copies the words between two reads of the version and keeps the copy only if the
//! version was even and unchanged. The writer never waits: if the version is odd when it
//! starts (another writer is inside, which only happens when a hung engine thread comes back
//! while the run's clean-up writes), it skips this publication. A reader retries a bounded
//! number of times and otherwise reports nothing new; it cannot slow the writer, whatever it
//! does. Publishing is a few dozen relaxed stores: no allocation, no lock, no system call.
//!
//! An `rtrb` queue that drops when full would also be safe, but it hands the reader a backlog
//! where a view wants only the latest value, and a reader that stops draining would leave it
//! looking at old records; the slot always holds the newest.

use crate::{Event, MAX_CHANNELS, OutputRecord};
use std::sync::atomic::{AtomicU64, Ordering, fence};
use wristemg_control::{Command, Direction, Dof, FaultReason, State};
use wristemg_core::Gesture;

/// What the view shows of one moment of the run: the record the sinks got, and the model's
/// live EMG envelopes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// The record (sample, watchdog, end, disconnect or safety event).
    pub record: OutputRecord,
    /// The envelope per input channel (raw EMG units, after rectification and the envelope
    /// low-pass); `None` for a channel the model does not use, or with no model that has one.
    pub envelopes: [Option<f64>; MAX_CHANNELS],
    /// The engine's channel count: `envelopes[..channels]` are meaningful.
    pub channels: u8,
}

/// Words in the slot: event, seq, t_s, gesture, vote_share, force_est, force_meas, cmd
/// gesture, cmd vote share, dof, direction, torque, state, latency, channels, then one per
/// envelope.
const FIXED: usize = 15;
const WORDS: usize = FIXED + MAX_CHANNELS;

/// How many times [`SnapshotSlot::read`] retries a copy torn by a concurrent write.
const READ_TRIES: usize = 64;

/// A NaN with a payload no computation produces: "none" in an `Option<f64>` word.
const NONE_BITS: u64 = 0x7ff8_dead_beef_0001;

fn opt_f64(v: Option<f64>) -> u64 {
    // A NaN estimate is kept distinct from "none" (the engine faults on it).
    match v {
        Some(x) if x.to_bits() == NONE_BITS => f64::NAN.to_bits(),
        Some(x) => x.to_bits(),
        None => NONE_BITS,
    }
}

fn f64_opt(w: u64) -> Option<f64> {
    (w != NONE_BITS).then(|| f64::from_bits(w))
}

fn code<T: Copy + PartialEq>(all: &[T], v: Option<T>) -> u64 {
    v.and_then(|v| all.iter().position(|&a| a == v))
        .map_or(0, |i| i as u64 + 1)
}

fn from_code<T: Copy>(all: &[T], w: u64) -> Option<T> {
    let i = usize::try_from(w).ok()?.checked_sub(1)?;
    all.get(i).copied()
}

const EVENTS: [Event; 5] = [
    Event::Sample,
    Event::Watchdog,
    Event::End,
    Event::Disconnected,
    Event::Safety,
];

const DIRECTIONS: [Direction; 2] = [Direction::Positive, Direction::Negative];

fn state_code(s: State) -> u64 {
    match s {
        State::Disabled => 0,
        State::Active => 1,
        State::Fault(r) => 1 + u64::from(r.code()),
    }
}

fn code_state(w: u64) -> Option<State> {
    match w {
        0 => Some(State::Disabled),
        1 => Some(State::Active),
        _ => FaultReason::from_code(u8::try_from(w - 1).ok()?).map(State::Fault),
    }
}

impl Snapshot {
    fn encode(&self, w: &mut [u64; WORDS]) {
        let r = &self.record;
        let c = &r.command;
        w[0] = code(&EVENTS, Some(r.event));
        w[1] = r.seq;
        w[2] = r.t_s.to_bits();
        w[3] = code(&Gesture::ALL, r.gesture);
        w[4] = r.vote_share.to_bits();
        w[5] = opt_f64(r.force_est);
        w[6] = opt_f64(r.force_meas);
        w[7] = code(&Gesture::ALL, c.gesture);
        w[8] = c.vote_share.to_bits();
        w[9] = code(&Dof::ALL, c.dof);
        w[10] = code(&DIRECTIONS, c.direction);
        w[11] = c.torque_nm.to_bits();
        w[12] = state_code(c.state);
        w[13] = r.latency_ns;
        w[14] = u64::from(self.channels);
        for (d, e) in w[FIXED..].iter_mut().zip(&self.envelopes) {
            *d = opt_f64(*e);
        }
    }

    /// `None` for words no encoding produces (cannot happen for a consistent copy).
    fn decode(w: &[u64; WORDS]) -> Option<Self> {
        let mut envelopes = [None; MAX_CHANNELS];
        for (e, &x) in envelopes.iter_mut().zip(&w[FIXED..]) {
            *e = f64_opt(x);
        }
        Some(Self {
            record: OutputRecord {
                event: from_code(&EVENTS, w[0])?,
                seq: w[1],
                t_s: f64::from_bits(w[2]),
                gesture: from_code(&Gesture::ALL, w[3]),
                vote_share: f64::from_bits(w[4]),
                force_est: f64_opt(w[5]),
                force_meas: f64_opt(w[6]),
                command: Command {
                    gesture: from_code(&Gesture::ALL, w[7]),
                    vote_share: f64::from_bits(w[8]),
                    dof: from_code(&Dof::ALL, w[9]),
                    direction: from_code(&DIRECTIONS, w[10]),
                    torque_nm: f64::from_bits(w[11]),
                    state: code_state(w[12])?,
                },
                latency_ns: w[13],
            },
            envelopes,
            channels: u8::try_from(w[14]).ok()?,
        })
    }
}

/// The latest [`Snapshot`], shared between the engine (writer) and a view (readers). See the
/// module docs for why neither side can block the other.
#[derive(Debug)]
pub struct SnapshotSlot {
    /// Even: stable; odd: a write is in progress. Counts up by 2 per publication.
    version: AtomicU64,
    words: [AtomicU64; WORDS],
}

impl Default for SnapshotSlot {
    fn default() -> Self {
        Self {
            version: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

impl SnapshotSlot {
    /// An empty slot (nothing published yet).
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores `s` as the latest snapshot. Never waits, never allocates; skipped (false) only
    /// while another write is in progress.
    pub fn publish(&self, s: &Snapshot) -> bool {
        let v = self.version.load(Ordering::Relaxed);
        if v % 2 == 1
            || self
                .version
                .compare_exchange(v, v + 1, Ordering::Relaxed, Ordering::Relaxed)
                .is_err()
        {
            return false;
        }
        // The odd version must be visible before any new word.
        fence(Ordering::Release);
        let mut w = [0u64; WORDS];
        s.encode(&mut w);
        for (a, x) in self.words.iter().zip(w) {
            a.store(x, Ordering::Relaxed);
        }
        self.version.store(v + 2, Ordering::Release);
        true
    }

    /// How many snapshots were published so far.
    pub fn published(&self) -> u64 {
        self.version.load(Ordering::Acquire) / 2
    }

    /// The latest snapshot, or `None` if nothing was published yet or every try was torn by
    /// a concurrent write (the next read will do).
    pub fn read(&self) -> Option<Snapshot> {
        for _ in 0..READ_TRIES {
            let v1 = self.version.load(Ordering::Acquire);
            if v1 == 0 {
                return None;
            }
            if v1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut w = [0u64; WORDS];
            for (x, a) in w.iter_mut().zip(&self.words) {
                *x = a.load(Ordering::Relaxed);
            }
            // The words must be read before the version is checked again.
            fence(Ordering::Acquire);
            if self.version.load(Ordering::Relaxed) == v1 {
                return Snapshot::decode(&w);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn snap(seq: u64, fault: Option<FaultReason>) -> Snapshot {
        let mut envelopes = [None; MAX_CHANNELS];
        envelopes[1] = Some(seq as f64 * 0.5);
        envelopes[2] = Some(-0.0);
        Snapshot {
            record: OutputRecord {
                event: if fault.is_some() {
                    Event::Safety
                } else {
                    Event::Sample
                },
                seq,
                t_s: seq as f64 / 200.0,
                gesture: Gesture::from_code((seq % 7) as u8),
                vote_share: 0.75,
                force_est: if seq % 2 == 0 { Some(0.3) } else { None },
                force_meas: Some(f64::NAN),
                command: Command {
                    gesture: Some(Gesture::WristFlexion),
                    vote_share: 0.9,
                    dof: Some(Dof::FlexionExtension),
                    direction: Some(Direction::Negative),
                    torque_nm: seq as f64 * 1e-3,
                    state: fault.map_or(State::Active, State::Fault),
                },
                latency_ns: 1234,
            },
            envelopes,
            channels: 3,
        }
    }

    #[test]
    fn a_snapshot_reads_back_as_published() {
        let slot = SnapshotSlot::new();
        assert!(slot.read().is_none());
        for (seq, f) in [(4, None), (5, Some(FaultReason::SinkFailed))] {
            let s = snap(seq, f);
            assert!(slot.publish(&s));
            let got = slot.read().unwrap();
            // NaN != NaN: compare the measured force apart.
            assert!(got.record.force_meas.unwrap().is_nan());
            let mut want = s;
            want.record.force_meas = None;
            let mut got2 = got;
            got2.record.force_meas = None;
            assert_eq!(got2, want);
        }
        assert_eq!(slot.published(), 2);
    }

    #[test]
    fn concurrent_reads_see_whole_snapshots() {
        let slot = Arc::new(SnapshotSlot::new());
        let w = slot.clone();
        let writer = std::thread::spawn(move || {
            for seq in 1..200_000u64 {
                w.publish(&snap(seq, None));
            }
        });
        let mut seen = 0;
        while !writer.is_finished() {
            if let Some(s) = slot.read() {
                // Every word belongs to the same publication.
                let seq = s.record.seq;
                assert_eq!(s.record.t_s, seq as f64 / 200.0);
                assert_eq!(s.record.command.torque_nm, seq as f64 * 1e-3);
                assert_eq!(s.envelopes[1], Some(seq as f64 * 0.5));
                assert_eq!(s.record.force_est.is_some(), seq % 2 == 0);
                seen += 1;
            }
        }
        writer.join().unwrap();
        assert!(seen > 0);
        assert_eq!(slot.read().unwrap().record.seq, 199_999);
    }
}
