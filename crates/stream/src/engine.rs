//! The engine: per-sample checks, models, controller, output; and its run loop.

use crate::sink::{RecordSink, spawn_sink};
use crate::source::{Source, SourceCounts, spawn_source};
use crate::{
    Estimate, Event, LatencyStats, LatencySummary, MAX_CHANNELS, OutputRecord, Sample, SampleModel,
    SinkMsg, SourceMsg, StreamError,
};
use rtrb::{Consumer, Producer, RingBuffer};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wristemg_control::{Command, ControlInput, Controller, EmgHealth, FaultReason, State};

/// Engine settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// EMG channels expected per sample. `None`: taken from the models (at least one model is
    /// then required).
    pub channels: Option<usize>,
    /// A value with `|x| >= clip_level` is clipped (raw units; the Myo's int8 range ends at
    /// 127).
    pub clip_level: f64,
    /// Consecutive samples with a clipped value before the controller faults as saturated
    /// (>= 1; 1 = the first clipped sample).
    pub clip_consecutive: u32,
    /// How long the run loop sleeps when its input queue is empty (bounded wait; the watchdog
    /// runs between sleeps, so this bounds its resolution too).
    pub idle_sleep: Duration,
    /// Enable the controller by itself once, at the first sample for which every model's
    /// estimate is ready (its window has filled). Arming on a ready estimate, not at start-up,
    /// means a stream that starts late (stdin, UDP) does not trip the watchdog before its
    /// first sample, and the first command is based on a full window. It fires at most once
    /// per engine: after a fault, [`Engine::reset`] and an explicit [`Engine::enable`] are
    /// needed, as the controller's safety rules say.
    pub auto_enable: bool,
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            channels: None,
            clip_level: 127.0,
            clip_consecutive: 1,
            idle_sleep: Duration::from_micros(100),
            auto_enable: false,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The source sent [`SourceMsg::End`].
    End,
    /// The source sent [`SourceMsg::Disconnected`] or vanished.
    Disconnected,
    /// The stop flag was raised.
    Stopped,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// Samples processed.
    pub samples: u64,
    /// Records dropped per sink (full queue).
    pub sink_drops: Vec<u64>,
    /// The source's counters (from [`run_threads`]; zero from [`Engine::run`]).
    pub source: SourceCounts,
    /// How the run ended.
    pub stop: StopReason,
    /// The controller state at the end.
    pub final_state: State,
    /// Latency of `process_sample` over the run.
    pub latency: LatencySummary,
    /// The source thread's error, if it failed.
    pub source_error: Option<String>,
    /// Records written per sink, or the sink's error (from [`run_threads`]).
    pub sink_results: Vec<Result<u64, String>>,
}

/// The real-time engine. See the crate docs for the contract.
pub struct Engine {
    cfg: EngineConfig,
    channels: usize,
    gr: Option<Box<dyn SampleModel>>,
    fe: Option<Box<dyn SampleModel>>,
    gr_est: Estimate,
    fe_est: Estimate,
    controller: Controller,
    clip_run: u32,
    latency: LatencyStats,
    /// The controller's clock: a time on it and the instant it was read, for extrapolating
    /// between samples.
    clock: (f64, Instant),
    last_seq: u64,
    /// [`EngineConfig::auto_enable`] has not fired yet.
    auto_armed: bool,
}

impl Engine {
    /// Checks that the models agree on the channel count and builds the engine. All buffers
    /// are allocated here.
    pub fn new(
        cfg: EngineConfig,
        controller: Controller,
        gr: Option<Box<dyn SampleModel>>,
        fe: Option<Box<dyn SampleModel>>,
    ) -> Result<Self, StreamError> {
        let mut channels = cfg.channels;
        for (name, m) in [("GR", &gr), ("FE", &fe)] {
            if let Some(m) = m {
                match channels {
                    None => channels = Some(m.channels()),
                    Some(c) if c != m.channels() => {
                        return Err(StreamError::Setup(format!(
                            "the {name} model takes {} channels, expected {c}",
                            m.channels()
                        )));
                    }
                    _ => {}
                }
            }
        }
        let channels = channels.ok_or_else(|| {
            StreamError::Setup("no model and no channel count: cannot check samples".into())
        })?;
        if channels == 0 || channels > MAX_CHANNELS {
            return Err(StreamError::Channels {
                what: "engine".into(),
                channels,
            });
        }
        if cfg.clip_consecutive == 0 || cfg.clip_level.is_nan() || cfg.clip_level <= 0.0 {
            return Err(StreamError::Setup(format!(
                "clip_level must be > 0 (got {}) and clip_consecutive >= 1 (got {})",
                cfg.clip_level, cfg.clip_consecutive
            )));
        }
        Ok(Self {
            channels,
            gr,
            fe,
            gr_est: Estimate::default(),
            fe_est: Estimate::default(),
            controller,
            clip_run: 0,
            latency: LatencyStats::default(),
            clock: (0.0, Instant::now()),
            last_seq: 0,
            auto_armed: cfg.auto_enable,
            cfg,
        })
    }

    /// The channel count samples must have.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The controller, for enabling, resetting or reconfiguring.
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// The controller's clock now: the last sample's timestamp plus the wall time since it
    /// was processed.
    pub fn now_s(&self) -> f64 {
        self.clock.0 + self.clock.1.elapsed().as_secs_f64()
    }

    /// Enables the controller (arming its watchdog at [`Engine::now_s`]).
    pub fn enable(&mut self) -> Result<(), StreamError> {
        let now = self.now_s();
        self.clock = (now, Instant::now());
        self.controller.enable(now)?;
        Ok(())
    }

    /// Resets the controller (leaves a fault, to `Disabled`) and the clipping counter.
    pub fn reset(&mut self) {
        self.controller.reset();
        self.clip_run = 0;
    }

    /// The latency histogram of `process_sample`.
    pub fn latency(&self) -> &LatencyStats {
        &self.latency
    }

    /// The latency histogram, e.g. to clear it after a warm-up.
    pub fn latency_mut(&mut self) -> &mut LatencyStats {
        &mut self.latency
    }

    /// Processes one sample synchronously: checks, models, controller. The run loop uses
    /// exactly this, so a replay without threads gives the same records. Never allocates.
    pub fn process_sample(&mut self, s: &Sample) -> OutputRecord {
        let start = Instant::now();
        self.clock = (s.t_s, start);
        self.last_seq = s.seq;

        let n = s.channels as usize;
        let mismatch = n != self.channels || n > MAX_CHANNELS;
        let emg = &s.emg[..n.min(MAX_CHANNELS)];
        let non_finite = !s.t_s.is_finite() || emg.iter().any(|x| !x.is_finite());
        let clipped = emg.iter().any(|x| x.abs() >= self.cfg.clip_level);
        self.clip_run = if clipped {
            self.clip_run.saturating_add(1)
        } else {
            0
        };
        let health = EmgHealth {
            non_finite,
            saturated: self.clip_run >= self.cfg.clip_consecutive,
            channel_mismatch: mismatch,
        };

        // Wrong-sized or non-finite input is kept away from the models: the first would break
        // their indexing, the second would poison their running sums for a whole window.
        if !mismatch && !non_finite {
            if let Some(m) = self.gr.as_mut() {
                m.process(emg, &mut self.gr_est);
            }
            if let Some(m) = self.fe.as_mut() {
                m.process(emg, &mut self.fe_est);
            }
        }
        let gr = self.gr.as_ref().map(|_| self.gr_est).filter(|e| e.ready);
        let fe = self.fe.as_ref().map(|_| self.fe_est).filter(|e| e.ready);
        if self.auto_armed
            && health.is_ok()
            && self.gr.is_none() == gr.is_none()
            && self.fe.is_none() == fe.is_none()
            && self.controller.state() == State::Disabled
        {
            self.auto_armed = false;
            // Cannot fail from Disabled; the state check above rules out a latched fault.
            let _ = self.controller.enable(s.t_s);
        }
        let force = fe.and_then(|e| e.force).or(gr.and_then(|e| e.force));
        let input = ControlInput {
            gesture: gr.and_then(|e| e.gesture),
            vote_share: gr.map_or(0.0, |e| e.vote_share),
            force,
            health,
        };
        let command = self.controller.step(&input, s.t_s);
        let latency_ns = start.elapsed().as_nanos().min(u64::MAX as u128) as u64;
        self.latency.record(latency_ns);
        OutputRecord {
            event: Event::Sample,
            seq: s.seq,
            t_s: s.t_s,
            gesture: input.gesture,
            vote_share: input.vote_share,
            force_est: force,
            force_meas: s.force,
            command,
            latency_ns,
        }
    }

    fn event(&self, event: Event, command: Command) -> OutputRecord {
        OutputRecord {
            event,
            seq: self.last_seq,
            t_s: self.now_s(),
            gesture: None,
            vote_share: 0.0,
            force_est: None,
            force_meas: None,
            command,
            latency_ns: 0,
        }
    }

    /// Runs until the source ends or disconnects, or `stop` is raised: pops samples, processes
    /// them, pushes a record to every sink queue (a full queue counts a drop), and between
    /// samples runs the watchdog (a trip is reported once, as an [`Event::Watchdog`] record).
    /// At the end, the controller is disabled (end of stream) or faulted (disconnect), a last
    /// record says so, and every sink gets [`SinkMsg::End`].
    pub fn run(
        &mut self,
        input: &mut Consumer<SourceMsg>,
        sinks: &mut [Producer<SinkMsg>],
        stop: &AtomicBool,
    ) -> RunReport {
        let mut drops = vec![0u64; sinks.len()];
        let mut samples = 0u64;
        self.latency.clear();
        let stop_reason = loop {
            if stop.load(Ordering::Relaxed) {
                self.controller.disable();
                break StopReason::Stopped;
            }
            match input.pop() {
                Ok(SourceMsg::Sample(s)) => {
                    let rec = self.process_sample(&s);
                    samples += 1;
                    push_all(sinks, &mut drops, rec);
                }
                Ok(SourceMsg::End) => {
                    self.controller.disable();
                    let rec = self.event(Event::End, self.controller.last_command());
                    push_all(sinks, &mut drops, rec);
                    break StopReason::End;
                }
                Ok(SourceMsg::Disconnected) => {
                    let cmd = self.controller.fault(FaultReason::Disconnected);
                    let rec = self.event(Event::Disconnected, cmd);
                    push_all(sinks, &mut drops, rec);
                    break StopReason::Disconnected;
                }
                Err(_) => {
                    if input.is_abandoned() {
                        // The source thread vanished without a final message.
                        let cmd = self.controller.fault(FaultReason::Disconnected);
                        let rec = self.event(Event::Disconnected, cmd);
                        push_all(sinks, &mut drops, rec);
                        break StopReason::Disconnected;
                    }
                    let before = self.controller.state();
                    let cmd = self.controller.tick(self.now_s());
                    if cmd.state != before {
                        let rec = self.event(Event::Watchdog, cmd);
                        push_all(sinks, &mut drops, rec);
                    }
                    std::thread::sleep(self.cfg.idle_sleep);
                }
            }
        };
        // The end message is worth a short wait (the run is over, nothing is real-time now).
        for p in sinks.iter_mut() {
            let mut msg = SinkMsg::End;
            let deadline = Instant::now() + Duration::from_secs(5);
            while let Err(rtrb::PushError::Full(m)) = p.push(msg) {
                if p.is_abandoned() || Instant::now() > deadline {
                    break;
                }
                msg = m;
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        RunReport {
            samples,
            sink_drops: drops,
            source: SourceCounts::default(),
            stop: stop_reason,
            final_state: self.controller.state(),
            latency: self.latency.summary(),
            source_error: None,
            sink_results: Vec::new(),
        }
    }
}

fn push_all(sinks: &mut [Producer<SinkMsg>], drops: &mut [u64], rec: OutputRecord) {
    for (p, d) in sinks.iter_mut().zip(drops.iter_mut()) {
        if p.push(SinkMsg::Record(rec)).is_err() {
            *d += 1;
        }
    }
}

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

/// Spawns the source and sink threads, runs the engine on the calling thread until the source
/// ends, disconnects or `stop` is raised, then joins the threads.
pub fn run_threads(
    engine: &mut Engine,
    source: Box<dyn Source>,
    sinks: Vec<Box<dyn RecordSink>>,
    opts: RunOptions,
    stop: &AtomicBool,
) -> Result<RunReport, StreamError> {
    let (prod, mut cons) = RingBuffer::new(opts.input_capacity.max(1));
    let mut producers = Vec::with_capacity(sinks.len());
    let mut handles = Vec::with_capacity(sinks.len());
    for s in sinks {
        let (p, c) = RingBuffer::new(opts.output_capacity.max(1));
        producers.push(p);
        handles.push(spawn_sink(s, c)?);
    }
    if opts.enable {
        engine.enable()?;
    }
    let src = spawn_source(source, prod)?;
    let mut report = engine.run(&mut cons, &mut producers, stop);
    src.stop();
    drop(cons);
    let (counts, res) = src.join();
    report.source = counts;
    report.source_error = res.err().map(|e| e.to_string());
    drop(producers);
    report.sink_results = handles
        .into_iter()
        .map(|h| h.join().map_err(|e| e.to_string()))
        .collect();
    Ok(report)
}
