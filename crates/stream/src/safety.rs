//! The safety layer: checks that do not trust the computation they guard.
//!
//! The engine thread runs the models and the controller. Everything that must hold even when
//! that thread is stuck lives here, in state shared through atomics with a separate monitor
//! (the thread that calls [`crate::run_threads`]):
//!
//! - **Its own clock.** Every deadline is measured on a [`Clock`] (monotonic; a
//!   [`ManualClock`] in tests), from the moment the engine *received* a sample, never from the
//!   samples' own timestamps: a source that stamps its samples 1e300 s and then goes silent
//!   still trips the watchdog.
//! - **The watchdog** ([`FaultReason::Stalled`]): while the controller is active, no sample
//!   received for longer than the controller's `watchdog_ms` (back-pressure waits of a
//!   lossless replay excepted).
//! - **The compute deadline** ([`FaultReason::Overrun`]): one sample's processing (models and
//!   controller) taking longer than [`SafetyConfig::deadline`]. A looping or blocked model
//!   never returns, so this is detected here, not by the engine.
//! - **The sinks** ([`FaultReason::SinkFailed`]): a sink whose write fails (a closed stdout,
//!   a full disk) or blocks for longer than [`SafetyConfig::sink_timeout`].
//!
//! A fault found here is *latched* in [`Safety`] (first reason wins). From then on every sink
//! thread rewrites what it writes to zero torque and the fault state (the gate in
//! [`crate::sink`]), whatever the engine computes, and the monitor itself sends one
//! zero-torque [`crate::Event::Safety`] record to every sink, so the actuator link sees zero
//! torque within one poll period ([`SafetyConfig::poll`], 1 ms) of the deadline even if the
//! engine never runs again. The engine sees the latch at its next step and faults its
//! controller too; only [`crate::Engine::reset`] clears it.
//!
//! The per-sample input checks that the engine makes before any model runs (non-finite,
//! out of the device's range, timestamps) are here too: [`TimeCheck`].
//!
//! Nothing here allocates after construction.

use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use wristemg_control::FaultReason;

/// A monotonic clock in nanoseconds from an arbitrary origin.
pub trait Clock: Send + Sync + fmt::Debug {
    /// Nanoseconds since the clock's origin; never decreases.
    fn now_ns(&self) -> u64;
}

/// The system's monotonic clock ([`Instant`]), from the moment it was made.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicClock {
    epoch: Instant,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// A clock that moves only when told to: for tests of the watchdog and deadlines without
/// sleeping.
#[derive(Debug, Default)]
pub struct ManualClock {
    ns: AtomicU64,
}

impl ManualClock {
    /// A clock at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward by `d`.
    pub fn advance(&self, d: Duration) {
        let add = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        let _ = self
            .ns
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |v| {
                Some(v.saturating_add(add))
            });
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.ns.load(Ordering::SeqCst)
    }
}

/// Deadlines of the safety monitor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyConfig {
    /// No sample received for this long while active: [`FaultReason::Stalled`]. The engine
    /// sets it from the controller's `watchdog_ms`.
    pub watchdog: Duration,
    /// One sample's processing longer than this: [`FaultReason::Overrun`]. Default 100 ms,
    /// the controller's default watchdog: a computation may take as long as the source may
    /// stay silent. The measured p99 is under 0.1 ms (README), but a loaded 2-core machine
    /// was seen to preempt the engine thread for 32 ms in a debug build, and a false overrun
    /// stops the exoskeleton; tighten it (`wristemg run --deadline-ms`) on a dedicated
    /// controller.
    pub deadline: Duration,
    /// A sink write blocked for longer than this: [`FaultReason::SinkFailed`]. Default 1 s.
    pub sink_timeout: Duration,
    /// How often the monitor looks. Default 1 ms: a fault is latched, and zero torque sent,
    /// within about that much of its deadline (well inside one 5 ms sample period).
    pub poll: Duration,
    /// After an overrun, how long the monitor waits for the engine to come back before it
    /// gives up on it and ends the run ([`crate::StopReason::EngineHung`]). Default 1 s.
    pub hang_grace: Duration,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            watchdog: Duration::from_millis(100),
            deadline: Duration::from_millis(100),
            sink_timeout: Duration::from_secs(1),
            poll: Duration::from_millis(1),
            hang_grace: Duration::from_secs(1),
        }
    }
}

impl SafetyConfig {
    /// Checks that every duration is non-zero and the poll is shorter than the deadlines.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            ("watchdog", self.watchdog),
            ("deadline", self.deadline),
            ("sink_timeout", self.sink_timeout),
            ("poll", self.poll),
            ("hang_grace", self.hang_grace),
        ];
        if let Some((name, _)) = all.iter().find(|(_, d)| d.is_zero()) {
            return Err(format!("safety {name} must be > 0"));
        }
        if self.poll > self.deadline || self.poll > self.watchdog {
            return Err(format!(
                "safety poll {:?} must not exceed the deadline {:?} or the watchdog {:?}",
                self.poll, self.deadline, self.watchdog
            ));
        }
        Ok(())
    }
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// What a sink thread tells the monitor.
#[derive(Debug, Default)]
pub struct SinkWatch {
    /// 0 = idle; otherwise 1 + the clock time its current write started.
    busy_since: AtomicU64,
    failed: AtomicBool,
    written: AtomicU64,
}

impl SinkWatch {
    pub(crate) fn begin(&self, now_ns: u64) {
        self.busy_since
            .store(now_ns.saturating_add(1), Ordering::SeqCst);
    }

    pub(crate) fn end(&self) {
        self.busy_since.store(0, Ordering::SeqCst);
        self.written.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn fail(&self) {
        self.failed.store(true, Ordering::SeqCst);
        self.busy_since.store(0, Ordering::SeqCst);
    }

    /// True once a write failed.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::SeqCst)
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }
}

/// State shared by the engine, the sink threads and the monitor. See the module docs.
#[derive(Debug)]
pub struct Safety {
    clock: std::sync::Arc<dyn Clock>,
    cfg: SafetyConfig,
    latch: AtomicU8,
    /// When the latch was set (clock ns), for reporting.
    latched_at: AtomicU64,
    active: AtomicBool,
    last_input_ns: AtomicU64,
    /// 0 = not processing; otherwise 1 + the clock time processing started.
    busy_since: AtomicU64,
    /// The engine is waiting for room in a sink queue (lossless replay back-pressure).
    blocked: AtomicBool,
    /// The last processed sample's `t_s` and `seq`, for the monitor's records.
    last_t_bits: AtomicU64,
    last_seq: AtomicU64,
    processed: AtomicU64,
}

impl Safety {
    /// Shared state on `clock` with the given deadlines.
    pub fn new(clock: std::sync::Arc<dyn Clock>, cfg: SafetyConfig) -> Self {
        let now = clock.now_ns();
        Self {
            clock,
            cfg,
            latch: AtomicU8::new(0),
            latched_at: AtomicU64::new(0),
            active: AtomicBool::new(false),
            last_input_ns: AtomicU64::new(now),
            busy_since: AtomicU64::new(0),
            blocked: AtomicBool::new(false),
            last_t_bits: AtomicU64::new(0f64.to_bits()),
            last_seq: AtomicU64::new(0),
            processed: AtomicU64::new(0),
        }
    }

    /// The deadlines.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// The clock's time now, ns.
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// The clock.
    pub fn clock(&self) -> &std::sync::Arc<dyn Clock> {
        &self.clock
    }

    /// The latched fault, if any.
    pub fn latched(&self) -> Option<FaultReason> {
        FaultReason::from_code(self.latch.load(Ordering::SeqCst))
    }

    /// Latches `reason` unless a fault is already latched; true if this call latched it.
    pub fn latch(&self, reason: FaultReason) -> bool {
        let first = self
            .latch
            .compare_exchange(0, reason.code(), Ordering::SeqCst, Ordering::SeqCst)
            .is_ok();
        if first {
            self.latched_at.store(self.clock.now_ns(), Ordering::SeqCst);
        }
        first
    }

    /// Clock time at which the current fault was latched (meaningless without one).
    pub fn latched_at_ns(&self) -> u64 {
        self.latched_at.load(Ordering::SeqCst)
    }

    /// Clears the latch (only [`crate::Engine::reset`] calls this) and restarts the
    /// watchdog from now.
    pub(crate) fn clear(&self) {
        self.latch.store(0, Ordering::SeqCst);
        self.last_input_ns
            .store(self.clock.now_ns(), Ordering::SeqCst);
    }

    /// The engine received a sample at `now_ns`.
    pub(crate) fn input(&self, now_ns: u64) {
        self.last_input_ns.store(now_ns, Ordering::SeqCst);
    }

    /// The engine starts processing a sample.
    pub(crate) fn begin(&self, now_ns: u64) {
        self.busy_since
            .store(now_ns.saturating_add(1), Ordering::SeqCst);
    }

    /// The engine finished a sample: whether the controller is now active, and the sample.
    pub(crate) fn end(&self, active: bool, t_s: f64, seq: u64) {
        self.active.store(active, Ordering::SeqCst);
        self.last_t_bits.store(t_s.to_bits(), Ordering::Relaxed);
        self.last_seq.store(seq, Ordering::Relaxed);
        self.processed.fetch_add(1, Ordering::Relaxed);
        self.busy_since.store(0, Ordering::SeqCst);
    }

    /// Samples the engine has finished processing.
    pub fn processed(&self) -> u64 {
        self.processed.load(Ordering::Relaxed)
    }

    /// The controller's state changed outside a sample (enable, disable, fault).
    pub(crate) fn set_active(&self, active: bool) {
        self.active.store(active, Ordering::SeqCst);
    }

    /// The engine starts or stops waiting on back-pressure. Leaving the wait restarts the
    /// watchdog: the wait was the sink's doing, not the source's.
    pub(crate) fn set_blocked(&self, blocked: bool) {
        if !blocked {
            self.last_input_ns
                .store(self.clock.now_ns(), Ordering::SeqCst);
        }
        self.blocked.store(blocked, Ordering::SeqCst);
    }

    /// True while the engine is inside one sample's processing.
    pub fn busy(&self) -> bool {
        self.busy_since.load(Ordering::SeqCst) != 0
    }

    /// How long the current sample has been processing (zero when idle).
    pub fn busy_for(&self) -> Duration {
        let b = self.busy_since.load(Ordering::SeqCst);
        if b == 0 {
            return Duration::ZERO;
        }
        Duration::from_nanos(self.clock.now_ns().saturating_sub(b - 1))
    }

    /// The last processed sample's timestamp and sequence number.
    pub fn last_sample(&self) -> (f64, u64) {
        (
            f64::from_bits(self.last_t_bits.load(Ordering::Relaxed)),
            self.last_seq.load(Ordering::Relaxed),
        )
    }

    /// What the monitor would latch now, most urgent first: a compute overrun, a failed or
    /// blocked sink, a stalled source (only while active and not in back-pressure). Pure:
    /// latches nothing.
    pub fn check(&self, sinks: &[std::sync::Arc<SinkWatch>]) -> Option<FaultReason> {
        let now = self.clock.now_ns();
        let busy = self.busy_since.load(Ordering::SeqCst);
        if busy != 0 && now.saturating_sub(busy - 1) > ns(self.cfg.deadline) {
            return Some(FaultReason::Overrun);
        }
        for s in sinks {
            if s.failed() {
                return Some(FaultReason::SinkFailed);
            }
            let b = s.busy_since.load(Ordering::SeqCst);
            if b != 0 && now.saturating_sub(b - 1) > ns(self.cfg.sink_timeout) {
                return Some(FaultReason::SinkFailed);
            }
        }
        let active = self.active.load(Ordering::SeqCst);
        let blocked = self.blocked.load(Ordering::SeqCst);
        let last = self.last_input_ns.load(Ordering::SeqCst);
        if active && !blocked && busy == 0 && now.saturating_sub(last) > ns(self.cfg.watchdog) {
            return Some(FaultReason::Stalled);
        }
        None
    }
}

/// Limits of the per-sample timestamp check ([`TimeCheck`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeLimits {
    /// A timestamp beyond this magnitude, s, is absurd (default 1e10 s, about year 2286 as
    /// Unix time).
    pub max_abs_s: f64,
    /// A forward step larger than this, s, is a jump (default 1 s: 200 samples at 200 Hz).
    pub max_step_s: f64,
    /// Anomalies among the last [`TimeCheck::WINDOW`] samples that latch
    /// [`FaultReason::BadTimestamps`] (default 8).
    pub max_anomalies: u32,
}

impl Default for TimeLimits {
    fn default() -> Self {
        Self {
            max_abs_s: 1e10,
            max_step_s: 1.0,
            max_anomalies: 8,
        }
    }
}

/// Counts of timestamp anomalies over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimeCounts {
    /// A timestamp equal to the previous one (frozen clock, duplicated sample).
    pub frozen: u64,
    /// A timestamp before the previous one.
    pub backwards: u64,
    /// A forward step beyond [`TimeLimits::max_step_s`].
    pub jumps: u64,
    /// Beyond [`TimeLimits::max_abs_s`] (or not finite).
    pub absurd: u64,
    /// A sequence number not after the previous one (reordered or duplicated datagrams).
    pub reordered: u64,
    /// Samples missing by the sequence numbers (a forward gap in `seq`).
    pub lost: u64,
}

/// Per-sample check of timestamps and sequence numbers: each anomaly is counted, and more
/// than [`TimeLimits::max_anomalies`] among the last [`TimeCheck::WINDOW`] samples is a
/// fault. Lost samples (gaps in `seq`) are counted but are no anomaly: a live source drops.
#[derive(Debug, Clone)]
pub struct TimeCheck {
    limits: TimeLimits,
    last_t: Option<f64>,
    last_seq: Option<u64>,
    /// Bit i set: the sample i steps back was anomalous.
    history: u64,
    counts: TimeCounts,
}

impl TimeCheck {
    /// The number of recent samples the anomaly threshold looks at.
    pub const WINDOW: u32 = 64;

    /// A check with the given limits.
    pub fn new(limits: TimeLimits) -> Self {
        Self {
            limits,
            last_t: None,
            last_seq: None,
            history: 0,
            counts: TimeCounts::default(),
        }
    }

    /// Forgets the previous sample and the recent anomalies (counts are kept).
    pub fn reset(&mut self) {
        self.last_t = None;
        self.last_seq = None;
        self.history = 0;
    }

    /// The counts so far.
    pub fn counts(&self) -> TimeCounts {
        self.counts
    }

    /// Checks one sample; true when the recent anomalies exceed the limit.
    pub fn push(&mut self, t_s: f64, seq: u64) -> bool {
        let mut anomaly = false;
        if !(t_s.is_finite() && t_s.abs() <= self.limits.max_abs_s) {
            self.counts.absurd += 1;
            anomaly = true;
        } else if let Some(prev) = self.last_t {
            let dt = t_s - prev;
            if dt == 0.0 {
                self.counts.frozen += 1;
                anomaly = true;
            } else if dt < 0.0 {
                self.counts.backwards += 1;
                anomaly = true;
            } else if dt > self.limits.max_step_s {
                self.counts.jumps += 1;
                anomaly = true;
            }
        }
        if let Some(prev) = self.last_seq {
            if seq <= prev {
                self.counts.reordered += 1;
                anomaly = true;
            } else {
                self.counts.lost += seq - prev - 1;
            }
        }
        if t_s.is_finite() && t_s.abs() <= self.limits.max_abs_s {
            self.last_t = Some(t_s);
        }
        self.last_seq = Some(self.last_seq.map_or(seq, |p| p.max(seq)));
        self.history = (self.history << 1) | u64::from(anomaly);
        self.history.count_ones() > self.limits.max_anomalies
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn safety() -> (Arc<ManualClock>, Safety) {
        let clock = Arc::new(ManualClock::new());
        let s = Safety::new(clock.clone(), SafetyConfig::default());
        (clock, s)
    }

    #[test]
    fn watchdog_counts_from_arrival_only_while_active() {
        let (clock, s) = safety();
        clock.advance(Duration::from_secs(10));
        assert_eq!(s.check(&[]), None, "inactive: no watchdog");
        s.input(clock.now_ns());
        s.set_active(true);
        clock.advance(Duration::from_millis(100));
        assert_eq!(s.check(&[]), None, "exactly the period is not late");
        clock.advance(Duration::from_millis(1));
        assert_eq!(s.check(&[]), Some(FaultReason::Stalled));
        s.set_blocked(true);
        assert_eq!(s.check(&[]), None, "back-pressure is not a stall");
        clock.advance(Duration::from_secs(5));
        s.set_blocked(false);
        assert_eq!(
            s.check(&[]),
            None,
            "leaving back-pressure restarts the watchdog"
        );
    }

    #[test]
    fn overrun_and_sinks() {
        let (clock, s) = safety();
        s.begin(clock.now_ns());
        clock.advance(s.config().deadline);
        assert_eq!(s.check(&[]), None);
        clock.advance(Duration::from_micros(1));
        assert_eq!(s.check(&[]), Some(FaultReason::Overrun));
        s.end(false, 0.0, 0);
        assert_eq!(s.check(&[]), None);
        let w = Arc::new(SinkWatch::default());
        w.begin(clock.now_ns());
        clock.advance(Duration::from_millis(1001));
        assert_eq!(
            s.check(std::slice::from_ref(&w)),
            Some(FaultReason::SinkFailed)
        );
        w.end();
        assert_eq!(s.check(std::slice::from_ref(&w)), None);
        w.fail();
        assert_eq!(s.check(&[w]), Some(FaultReason::SinkFailed));
    }

    #[test]
    fn latch_keeps_the_first_reason_until_cleared() {
        let (_c, s) = safety();
        assert!(s.latch(FaultReason::Overrun));
        assert!(!s.latch(FaultReason::Stalled));
        assert_eq!(s.latched(), Some(FaultReason::Overrun));
        s.clear();
        assert_eq!(s.latched(), None);
    }

    #[test]
    fn codes_round_trip() {
        for r in FaultReason::ALL {
            assert_eq!(FaultReason::from_code(r.code()), Some(r));
        }
        assert_eq!(FaultReason::from_code(0), None);
        assert_eq!(FaultReason::from_code(200), None);
    }

    #[test]
    fn time_check_counts_and_trips() {
        let mut c = TimeCheck::new(TimeLimits::default());
        for i in 0..100 {
            assert!(!c.push(i as f64 * 0.005, i));
        }
        assert_eq!(c.counts(), TimeCounts::default());
        // A few isolated anomalies are counted but do not trip.
        assert!(!c.push(0.495, 100)); // frozen
        assert!(!c.push(0.4, 101)); // backwards
        assert!(!c.push(5.0, 101)); // jump + reordered
        let k = c.counts();
        assert_eq!((k.frozen, k.backwards, k.jumps, k.reordered), (1, 1, 1, 1));
        // A frozen clock trips after more than 8 in 64.
        let mut tripped_at = None;
        for i in 0..20 {
            if c.push(5.0, 102 + i) {
                tripped_at = Some(i);
                break;
            }
        }
        assert_eq!(tripped_at, Some(5), "3 earlier + 6 frozen = 9 > 8");
        let mut d = TimeCheck::new(TimeLimits::default());
        assert!(!d.push(1e300, 0));
        assert_eq!(d.counts().absurd, 1);
        assert!(!d.push(0.0, 5));
        assert_eq!(d.counts().lost, 4);
    }
}
