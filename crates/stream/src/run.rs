//! [`run_threads`]: the engine on a thread of its own, its source and sinks on theirs, and the
//! safety monitor ([`crate::safety`]) on the calling thread.

use crate::engine::{Engine, RunReport, StopReason};
use crate::safety::{Safety, SinkWatch, TimeCounts};
use crate::sink::{RecordSink, spawn_sink};
use crate::snapshot::{Snapshot, SnapshotSlot};
use crate::source::{Source, SourceCounts, spawn_source};
use crate::{Event, LatencySummary, OutputRecord, SinkMsg, StreamError};
use rtrb::RingBuffer;
use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Once};
use std::time::{Duration, Instant};
use wristemg_control::{Command, FaultReason, State};

/// Queue sizes for [`run_threads`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    /// Source -> engine queue capacity, samples.
    pub input_capacity: usize,
    /// Engine -> sink queue capacity, records (per sink).
    pub output_capacity: usize,
    /// Enable the controller when the run starts.
    pub enable: bool,
}

impl Default for RunOptions {
    /// 1024-slot queues (5 s at 200 Hz), controller left disabled.
    fn default() -> Self {
        Self {
            input_capacity: 1024,
            output_capacity: 1024,
            enable: false,
        }
    }
}

/// The zero-torque record the safety layer sends itself for `reason`, stamped with the last
/// processed sample.
pub(crate) fn safety_record(safety: &Safety, reason: FaultReason) -> OutputRecord {
    let (t_s, seq) = safety.last_sample();
    OutputRecord {
        event: Event::Safety,
        seq,
        t_s,
        gesture: None,
        vote_share: 0.0,
        force_est: None,
        force_meas: None,
        command: Command::idle(State::Fault(reason)),
        latency_ns: 0,
    }
}

/// Shows a record the engine did not send itself (its thread failed or hung) in the view.
fn publish(view: Option<&SnapshotSlot>, rec: &OutputRecord) {
    if let Some(v) = view {
        v.publish(&Snapshot {
            record: *rec,
            envelopes: [None; crate::MAX_CHANNELS],
            channels: 0,
        });
    }
}

thread_local! {
    /// The engine thread's safety state, for the panic hook below.
    static ENGINE_SAFETY: RefCell<Option<Arc<Safety>>> = const { RefCell::new(None) };
}

static PANIC_LATCH: Once = Once::new();

/// Installs, once per process, a panic hook that latches `model_fault` when the panicking
/// thread is an engine thread, then runs the hook that was there before (which prints the
/// message and perhaps a backtrace). The latch has to come first: printing a backtrace can
/// take longer than the compute deadline, and the monitor would otherwise latch `overrun`
/// for what is a model bug (seen in `faults.rs::a_panicking_model_ends_the_run_with_zero_torque`).
/// Other threads' panics pass straight to the previous hook.
fn install_panic_latch() {
    PANIC_LATCH.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let _ = ENGINE_SAFETY.try_with(|s| {
                if let Ok(s) = s.try_borrow()
                    && let Some(s) = s.as_ref()
                {
                    s.latch(FaultReason::ModelFault);
                }
            });
            prev(info);
        }));
    });
}

/// How long [`run_threads`] waits for a source or sink thread to finish at the end of a run.
/// A thread still blocked then (a read from a terminal that never comes, a write to a
/// stalled pipe) is left behind and reported, rather than hanging the run's end.
pub const JOIN_WAIT: Duration = Duration::from_secs(2);

/// The largest queue [`run_threads`] accepts, slots (about 87 minutes at 200 Hz; each slot
/// holds one sample or record, about 130 bytes).
pub const MAX_QUEUE: usize = 1 << 20;

/// Spawns the source and sink threads and the engine's own thread, and runs the safety
/// monitor on the calling thread until the engine returns (the source ended or
/// disconnected, a sink failed, `stop` was raised) or hangs.
///
/// The monitor ([`crate::safety`]) polls every [`SafetyConfig::poll`](crate::safety::SafetyConfig::poll): a compute overrun,
/// a stalled source while active, or a failed or blocked sink latches a fault and sends a
/// zero-torque [`Event::Safety`] record to every sink on a queue of its own. If the engine
/// does not come back from an overrun within [`SafetyConfig::hang_grace`](crate::safety::SafetyConfig::hang_grace), the monitor ends
/// the sinks and the source itself and returns [`StopReason::EngineHung`] with no engine (its
/// thread cannot be stopped from outside; the process should exit). Otherwise the engine is
/// returned for inspection or another run.
pub fn run_threads(
    mut engine: Engine,
    source: Box<dyn Source>,
    sinks: Vec<Box<dyn RecordSink>>,
    opts: RunOptions,
    stop: Arc<AtomicBool>,
) -> Result<(RunReport, Option<Engine>), StreamError> {
    for (name, cap) in [
        ("input queue", opts.input_capacity),
        ("output queue", opts.output_capacity),
    ] {
        if !(1..=MAX_QUEUE).contains(&cap) {
            return Err(StreamError::Setup(format!(
                "{name} of {cap} slots: expected 1..={MAX_QUEUE}"
            )));
        }
    }
    let safety = engine.safety().clone();
    let (prod, mut cons) = RingBuffer::new(opts.input_capacity);
    let mut producers = Vec::with_capacity(sinks.len());
    let mut monitors = Vec::with_capacity(sinks.len());
    let mut watches = Vec::with_capacity(sinks.len());
    let mut handles = Vec::with_capacity(sinks.len());
    for s in sinks {
        let (p, c) = RingBuffer::new(opts.output_capacity);
        let (mp, mc) = RingBuffer::new(8);
        let watch = Arc::new(SinkWatch::default());
        producers.push(p);
        monitors.push(mp);
        handles.push(spawn_sink(s, c, mc, watch.clone(), safety.clone())?);
        watches.push(watch);
    }
    if opts.enable {
        engine.enable()?;
    }
    let src = spawn_source(source, prod)?;
    let view = engine.view().cloned();
    let engine_view = view.clone();
    let engine_stop = stop.clone();
    install_panic_latch();
    crate::oom::install();
    let eng = std::thread::Builder::new()
        .name("wristemg-engine".into())
        .spawn(move || {
            let safety = engine.safety().clone();
            ENGINE_SAFETY.with(|s| *s.borrow_mut() = Some(safety.clone()));
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                engine.run(&mut cons, &mut producers, &engine_stop)
            }));
            match run {
                Ok(report) => (Ok(report), Some(engine), cons, producers),
                Err(_) => {
                    // A bug in a model or the controller: nothing computed may reach the
                    // actuator. Latch, send zero torque and the end through the engine's own
                    // queues (still alive here), and drop the engine, whose state is unknown.
                    safety.latch(FaultReason::ModelFault);
                    let rec = safety_record(&safety, FaultReason::ModelFault);
                    publish(engine_view.as_deref(), &rec);
                    for p in producers.iter_mut() {
                        for msg in [SinkMsg::Record(rec), SinkMsg::End] {
                            let t0 = Instant::now();
                            let mut m = msg;
                            while let Err(rtrb::PushError::Full(back)) = p.push(m) {
                                if p.is_abandoned() || t0.elapsed() > Duration::from_secs(1) {
                                    break;
                                }
                                m = back;
                                std::thread::sleep(Duration::from_micros(200));
                            }
                        }
                    }
                    (Err(()), None, cons, producers)
                }
            }
        })
        .map_err(|e| StreamError::io("spawning the engine thread", e))?;

    let cfg = *safety.config();
    let mut hung = false;
    while !eng.is_finished() {
        if let Some(r) = safety.check(&watches)
            && safety.latch(r)
        {
            let rec = safety_record(&safety, r);
            for m in monitors.iter_mut() {
                let _ = m.push(SinkMsg::Record(rec));
            }
        }
        if safety.latched() == Some(FaultReason::Overrun)
            && safety.busy_for() > cfg.deadline + cfg.hang_grace
        {
            hung = true;
            break;
        }
        std::thread::sleep(cfg.poll);
    }
    if hung {
        // The engine thread is stuck inside a sample. End everything else without it.
        stop.store(true, Ordering::Relaxed);
        publish(
            view.as_deref(),
            &safety_record(&safety, FaultReason::Overrun),
        );
        for m in monitors.iter_mut() {
            let _ = m.push(SinkMsg::End);
        }
        src.stop();
        let (counts, res) = src.join_within(JOIN_WAIT);
        let sink_results = handles
            .into_iter()
            .map(|h| h.join_within(JOIN_WAIT).map_err(|e| e.to_string()))
            .collect();
        let report = RunReport {
            samples: safety.processed(),
            sink_drops: vec![0; watches.len()],
            source: counts,
            stop: StopReason::EngineHung,
            final_state: State::Fault(FaultReason::Overrun),
            latency: LatencySummary::default(),
            source_error: res.err().map(|e| e.to_string()),
            sink_results,
            safety_fault: safety.latched(),
            time: TimeCounts::default(),
        };
        return Ok((report, None));
    }
    let (report, engine, cons, producers) =
        eng.join().map_err(|_| StreamError::Panicked("engine"))?;
    let mut report = report.unwrap_or_else(|()| RunReport {
        samples: safety.processed(),
        sink_drops: vec![0; watches.len()],
        source: SourceCounts::default(),
        stop: StopReason::EngineFailed,
        final_state: State::Fault(FaultReason::ModelFault),
        latency: LatencySummary::default(),
        source_error: None,
        sink_results: Vec::new(),
        safety_fault: safety.latched(),
        time: TimeCounts::default(),
    });
    // The engine has sent its own end to every sink, after its last record; the monitor's
    // queues only close (an end on them would cut the records still queued).
    drop(monitors);
    src.stop();
    drop(cons);
    let (counts, res) = src.join_within(JOIN_WAIT);
    report.source = counts;
    report.source_error = res.err().map(|e| e.to_string());
    drop(producers);
    report.sink_results = handles
        .into_iter()
        .map(|h| h.join_within(JOIN_WAIT).map_err(|e| e.to_string()))
        .collect();
    report.safety_fault = safety.latched();
    Ok((report, engine))
}
