//! Zero torque on the way out when memory runs out.
//!
//! A failed allocation that nothing handles ends the command-line program
//! ([`wristemg_core::alloc::ReportingAlloc`]: a message and exit code 1). During a run that
//! exit would cut the actuator link mid-stream with the last command, possibly torque, as
//! the actuator's last word. So [`run_threads`](crate::run_threads) installs [`last_words`]
//! as the allocator's hook: it raises a process-wide flag, which every sink thread checks
//! each time round its loop. A sink that sees it latches [`FaultReason::OutOfMemory`] (from
//! then on its gate zeroes whatever the engine sends), writes one zero-torque safety record
//! and flushes, and says so. The hook waits for every running sink, at most [`WAIT`], then
//! lets the exit go ahead, with the count of sinks reached appended to the message.
//!
//! Nothing here allocates: the flag and counts are atomics, and waiting is `sleep`. A sink
//! whose own write fails for lack of memory, or that is blocked in a write, is not counted
//! and costs the wait; the exit then still comes, within [`WAIT`].

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};
use wristemg_control::FaultReason;

/// The longest the exit waits for the sinks.
pub const WAIT: Duration = Duration::from_millis(500);

/// Raised by the hook: every sink writes zero torque now.
static PENDING: AtomicBool = AtomicBool::new(false);
/// Sink threads running, and how many of them have written and flushed the zero-torque record.
static SINKS: AtomicUsize = AtomicUsize::new(0);
static DONE: AtomicUsize = AtomicUsize::new(0);

/// Installs [`last_words`] as the allocator's hook (again is harmless).
pub(crate) fn install() {
    wristemg_core::alloc::set_out_of_memory_hook(last_words);
}

/// Whether memory ran out and the sinks must write zero torque.
pub(crate) fn pending() -> bool {
    PENDING.load(Ordering::SeqCst)
}

/// The reason a sink latches when [`pending`].
pub(crate) const REASON: FaultReason = FaultReason::OutOfMemory;

/// Counts a sink thread as running while it lives.
pub(crate) struct SinkAlive(());

impl SinkAlive {
    pub(crate) fn enter() -> Self {
        SINKS.fetch_add(1, Ordering::SeqCst);
        SinkAlive(())
    }

    /// This sink has written and flushed its zero-torque record (or failed trying).
    pub(crate) fn done(&self) {
        DONE.fetch_add(1, Ordering::SeqCst);
    }
}

impl Drop for SinkAlive {
    fn drop(&mut self) {
        SINKS.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The hook: raises the flag, waits for the running sinks (at most [`WAIT`]) and appends
/// what it reached to the out-of-memory message. Nothing to do when no sink is running.
pub fn last_words(line: &mut dyn std::fmt::Write) {
    let sinks = SINKS.load(Ordering::SeqCst);
    if sinks == 0 {
        return;
    }
    PENDING.store(true, Ordering::SeqCst);
    let t0 = Instant::now();
    while DONE.load(Ordering::SeqCst) < SINKS.load(Ordering::SeqCst).min(sinks)
        && t0.elapsed() < WAIT
    {
        std::thread::sleep(Duration::from_millis(1));
    }
    let done = DONE.load(Ordering::SeqCst).min(sinks);
    let _ = write!(
        line,
        "; the run's controller was faulted ({}) and zero torque was sent to {done} of \
         {sinks} sinks",
        REASON.name()
    );
}
