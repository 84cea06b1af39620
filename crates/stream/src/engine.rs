//! The engine: per-sample checks, models, controller, output; and its run loop.

use crate::safety::{
    Clock, MonotonicClock, Safety, SafetyConfig, TimeCheck, TimeCounts, TimeLimits,
};
use crate::snapshot::{Snapshot, SnapshotSlot};
use crate::source::SourceCounts;
use crate::{
    Event, LatencyStats, LatencySummary, MAX_CHANNELS, ModelOutput, OutputRecord, Sample,
    SampleModel, SinkMsg, SourceMsg, StreamError,
};
use rtrb::{Consumer, Producer};
use std::sync::Arc;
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
    /// The largest |EMG| the device can produce (raw units; 128 for the Myo's int8 counts,
    /// from the model's EMG unit). A value beyond it is a [`FaultReason::OutOfRange`] fault
    /// and never reaches a model. `None`: no such check (unknown unit).
    pub input_limit: Option<f64>,
    /// A force estimate outside `[0, force_limit]` (fractions of MVC) is a
    /// [`FaultReason::ModelFault`]: no trained model produces it (default 10).
    pub force_limit: f64,
    /// The timestamp check ([`TimeCheck`]).
    pub time_limits: TimeLimits,
    /// The safety monitor's deadlines; the watchdog is taken from the controller's
    /// `watchdog_ms` when the engine is built.
    pub safety: SafetyConfig,
    /// Back-pressure instead of drops on the sink queues (for offline replays: every record
    /// reaches every sink; the time spent waiting is not counted by the watchdog).
    pub lossless: bool,
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            channels: None,
            clip_level: 127.0,
            clip_consecutive: 1,
            idle_sleep: Duration::from_micros(100),
            auto_enable: false,
            input_limit: None,
            force_limit: 10.0,
            time_limits: TimeLimits::default(),
            safety: SafetyConfig::default(),
            lossless: false,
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
    /// A sink failed, closed or blocked: records could no longer be delivered.
    SinkFailed,
    /// The engine missed its compute deadline and did not come back within the grace period
    /// ([`SafetyConfig::hang_grace`]); the monitor ended the run without it.
    EngineHung,
    /// The engine panicked (a bug in a model or the controller): zero torque was sent and
    /// the engine dropped.
    EngineFailed,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// Samples processed.
    pub samples: u64,
    /// Records dropped per sink (full queue).
    pub sink_drops: Vec<u64>,
    /// The source's counters (from [`run_threads`](crate::run_threads); zero from [`Engine::run`]).
    pub source: SourceCounts,
    /// How the run ended.
    pub stop: StopReason,
    /// The controller state at the end.
    pub final_state: State,
    /// Latency of `process_sample` over the run.
    pub latency: LatencySummary,
    /// The source thread's error, if it failed.
    pub source_error: Option<String>,
    /// Records written per sink, or the sink's error (from [`run_threads`](crate::run_threads)).
    pub sink_results: Vec<Result<u64, String>>,
    /// The fault latched by the safety layer (monitor or engine), if any.
    pub safety_fault: Option<FaultReason>,
    /// Timestamp and sequence anomalies seen.
    pub time: TimeCounts,
}

/// The real-time engine. See the crate docs for the contract.
pub struct Engine {
    cfg: EngineConfig,
    channels: usize,
    gr: Option<Box<dyn SampleModel>>,
    fe: Option<Box<dyn SampleModel>>,
    gr_est: ModelOutput,
    fe_est: ModelOutput,
    controller: Controller,
    clip_run: u32,
    latency: LatencyStats,
    safety: Arc<Safety>,
    time: TimeCheck,
    /// Clock time spent waiting on back-pressure, ns: taken off the controller's clock.
    paused_ns: u64,
    last_seq: u64,
    last_t_s: f64,
    /// [`EngineConfig::auto_enable`] has not fired yet.
    auto_armed: bool,
    /// Where every record is published for a live view ([`Engine::attach_view`]).
    view: Option<Arc<SnapshotSlot>>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("channels", &self.channels)
            .field("state", &self.controller.state())
            .field("safety_fault", &self.safety.latched())
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// Checks that the models agree on the channel count and builds the engine on the
    /// system's monotonic clock. All buffers are allocated here.
    pub fn new(
        cfg: EngineConfig,
        controller: Controller,
        gr: Option<Box<dyn SampleModel>>,
        fe: Option<Box<dyn SampleModel>>,
    ) -> Result<Self, StreamError> {
        Self::with_clock(cfg, controller, gr, fe, Arc::new(MonotonicClock::new()))
    }

    /// [`Engine::new`] on a given clock (a [`crate::safety::ManualClock`] in tests).
    pub fn with_clock(
        cfg: EngineConfig,
        controller: Controller,
        gr: Option<Box<dyn SampleModel>>,
        fe: Option<Box<dyn SampleModel>>,
        clock: Arc<dyn Clock>,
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
        if cfg.input_limit.is_some_and(|l| !(l.is_finite() && l > 0.0)) {
            return Err(StreamError::Setup(format!(
                "input_limit {:?}: expected a finite limit > 0",
                cfg.input_limit
            )));
        }
        if !(cfg.force_limit.is_finite() && cfg.force_limit > 0.0) {
            return Err(StreamError::Setup(format!(
                "force_limit {}: expected a finite limit > 0",
                cfg.force_limit
            )));
        }
        let mut scfg = cfg.safety;
        let wd = controller.config().watchdog_ms;
        scfg.watchdog = Duration::try_from_secs_f64(wd / 1000.0).map_err(|_| {
            StreamError::Setup(format!("watchdog_ms {wd}: expected a positive duration"))
        })?;
        scfg.validate().map_err(StreamError::Setup)?;
        let safety = Arc::new(Safety::new(clock, scfg));
        Ok(Self {
            channels,
            gr,
            fe,
            gr_est: ModelOutput::default(),
            fe_est: ModelOutput::default(),
            controller,
            clip_run: 0,
            latency: LatencyStats::default(),
            time: TimeCheck::new(cfg.time_limits),
            safety,
            paused_ns: 0,
            last_seq: 0,
            last_t_s: 0.0,
            auto_armed: cfg.auto_enable,
            view: None,
            cfg,
        })
    }

    /// Publishes every record the run loop sends to its sinks, with the model's envelopes,
    /// into `slot` for a live view to read ([`crate::snapshot`]): a few stores per record,
    /// no allocation, and nothing a reader does can make the engine wait.
    pub fn attach_view(&mut self, slot: Arc<SnapshotSlot>) {
        self.view = Some(slot);
    }

    /// The slot given to [`Engine::attach_view`], if any.
    pub fn view(&self) -> Option<&Arc<SnapshotSlot>> {
        self.view.as_ref()
    }

    /// Stores `rec` and the envelopes (the GR model's, else the FE model's) in the view slot.
    fn publish(&self, rec: &OutputRecord) {
        let Some(slot) = &self.view else {
            return;
        };
        let mut envelopes = [None; MAX_CHANNELS];
        let models = self.gr.iter().chain(self.fe.iter());
        if let Some((chans, vals)) = models.map(|m| m.envelope()).find(|(c, _)| !c.is_empty()) {
            for (&c, &v) in chans.iter().zip(vals) {
                if let Some(e) = envelopes.get_mut(c) {
                    *e = Some(v);
                }
            }
        }
        slot.publish(&Snapshot {
            record: *rec,
            envelopes,
            channels: self.channels as u8,
        });
    }

    /// The safety state shared with the monitor and the sinks.
    pub fn safety(&self) -> &Arc<Safety> {
        &self.safety
    }

    /// Timestamp and sequence anomalies counted so far.
    pub fn time_counts(&self) -> TimeCounts {
        self.time.counts()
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

    /// The controller's clock now, s: the safety clock (monotonic, never the samples' own
    /// timestamps) less the time spent waiting on back-pressure.
    pub fn now_s(&self) -> f64 {
        self.safety.now_ns().saturating_sub(self.paused_ns) as f64 * 1e-9
    }

    /// Enables the controller (arming its watchdog now). Refused while a fault is latched,
    /// by the controller or by the safety layer.
    pub fn enable(&mut self) -> Result<(), StreamError> {
        if let Some(r) = self.safety.latched() {
            self.controller.fault(r);
        }
        self.controller.enable(self.now_s())?;
        self.safety.input(self.safety.now_ns());
        self.safety
            .set_active(self.controller.state() == State::Active);
        Ok(())
    }

    /// Leaves a fault for `Disabled`: resets the controller, the safety latch, the
    /// clipping and timestamp checks, and the models' history (a fault may have left them
    /// poisoned, e.g. an envelope filter full of infinities).
    pub fn reset(&mut self) {
        self.controller.reset();
        self.clip_run = 0;
        self.time.reset();
        self.gr_est = ModelOutput::default();
        self.fe_est = ModelOutput::default();
        if let Some(m) = self.gr.as_mut() {
            m.reset();
        }
        if let Some(m) = self.fe.as_mut() {
            m.reset();
        }
        self.safety.clear();
        self.safety.set_active(false);
    }

    /// Latches a fault in the controller and the safety layer: zero torque at once.
    fn fault(&mut self, reason: FaultReason) -> Command {
        self.safety.latch(reason);
        let cmd = self.controller.fault(reason);
        self.safety.set_active(false);
        cmd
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
    /// exactly this, so a replay without threads gives the same records. Never allocates,
    /// never panics (a model's bad output is a fault, not an index).
    ///
    /// Checks, before any model runs: channel count, finiteness, the device's range
    /// ([`EngineConfig::input_limit`]), clipping, timestamps ([`TimeCheck`]); a sample that
    /// fails the first three never reaches a model. After the models: their own fault flag,
    /// vote share in `[0, 1]`, force finite and in `[0, force_limit]`. And a fault latched
    /// by the safety monitor meanwhile.
    pub fn process_sample(&mut self, s: &Sample) -> OutputRecord {
        let now_ns = self.safety.now_ns();
        self.safety.input(now_ns);
        self.safety.begin(now_ns);
        let start = Instant::now();
        self.last_seq = s.seq;
        self.last_t_s = s.t_s;
        if let Some(r) = self.safety.latched()
            && self.controller.state().fault().is_none()
        {
            self.controller.fault(r);
        }

        let n = s.channels as usize;
        let mismatch = n != self.channels || n > MAX_CHANNELS;
        let emg = &s.emg[..n.min(MAX_CHANNELS)];
        let non_finite = !s.t_s.is_finite() || emg.iter().any(|x| !x.is_finite());
        let out_of_range = self
            .cfg
            .input_limit
            .is_some_and(|l| emg.iter().any(|x| x.abs() > l));
        let clipped = emg.iter().any(|x| x.abs() >= self.cfg.clip_level);
        self.clip_run = if clipped {
            self.clip_run.saturating_add(1)
        } else {
            0
        };
        let bad_time = self.time.push(s.t_s, s.seq);
        let health = EmgHealth {
            non_finite,
            saturated: self.clip_run >= self.cfg.clip_consecutive,
            channel_mismatch: mismatch,
        };

        // Wrong-sized, non-finite or impossible input is kept away from the models: the
        // first would break their indexing, the others would poison their running sums and
        // filters for a whole window.
        let feed = !mismatch && !non_finite && !out_of_range;
        if feed {
            if let Some(m) = self.gr.as_mut() {
                m.process(emg, &mut self.gr_est);
            }
            if let Some(m) = self.fe.as_mut() {
                m.process(emg, &mut self.fe_est);
            }
        }
        let bad_output = |e: &ModelOutput, limit: f64| {
            e.fault
                || !(0.0..=1.0).contains(&e.vote_share)
                || e.force.is_some_and(|f| !(0.0..=limit).contains(&f))
        };
        let model_fault = feed
            && (self.gr.is_some() && bad_output(&self.gr_est, self.cfg.force_limit)
                || self.fe.is_some() && bad_output(&self.fe_est, self.cfg.force_limit));
        // The most fundamental first: the controller keeps the first reason it latches.
        // An impossible value outranks clipping: it says the data is not the device's.
        let input_fault = if mismatch {
            Some(FaultReason::ChannelMismatch)
        } else if non_finite {
            Some(FaultReason::NonFinite)
        } else if out_of_range {
            Some(FaultReason::OutOfRange)
        } else {
            health.fault()
        };
        if let Some(r) = input_fault {
            self.fault(r);
        }
        if bad_time {
            self.fault(FaultReason::BadTimestamps);
        }
        if model_fault {
            self.fault(FaultReason::ModelFault);
        }
        let usable = feed && !model_fault;
        let gr = self
            .gr
            .as_ref()
            .map(|_| self.gr_est)
            .filter(|e| e.ready && usable);
        let fe = self
            .fe
            .as_ref()
            .map(|_| self.fe_est)
            .filter(|e| e.ready && usable);
        let now_s = self.now_s();
        if self.auto_armed
            && health.is_ok()
            && usable
            && !bad_time
            && self.gr.is_none() == gr.is_none()
            && self.fe.is_none() == fe.is_none()
            && self.controller.state() == State::Disabled
            && self.safety.latched().is_none()
        {
            self.auto_armed = false;
            // Cannot fail from Disabled; the state check above rules out a latched fault.
            let _ = self.controller.enable(now_s);
        }
        let force = fe.and_then(|e| e.force).or(gr.and_then(|e| e.force));
        let input = ControlInput {
            gesture: gr.and_then(|e| e.gesture),
            vote_share: gr.map_or(0.0, |e| e.vote_share),
            force,
            health,
        };
        let command = self.controller.step(&input, now_s);
        let latency_ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.latency.record(latency_ns);
        self.safety
            .end(command.state == State::Active, s.t_s, s.seq);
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
            t_s: self.last_t_s,
            gesture: None,
            vote_share: 0.0,
            force_est: None,
            force_meas: None,
            command,
            latency_ns: 0,
        }
    }

    /// Runs until the source ends or disconnects, a sink fails, or `stop` is raised: pops
    /// samples, processes them, pushes a record to every sink queue (a full queue counts a
    /// drop, or with [`EngineConfig::lossless`] is waited for), and between samples runs
    /// the watchdog and picks up faults latched by the safety monitor (each reported once, as
    /// an [`Event::Watchdog`] or [`Event::Safety`] record). At the end the controller is
    /// disabled (end of stream, stop) or faulted (disconnect, sink failure), a last record
    /// says so, and every sink gets [`SinkMsg::End`].
    pub fn run(
        &mut self,
        input: &mut Consumer<SourceMsg>,
        sinks: &mut [Producer<SinkMsg>],
        stop: &AtomicBool,
    ) -> RunReport {
        let mut drops = vec![0u64; sinks.len()];
        let mut samples = 0u64;
        self.latency.clear();
        self.safety
            .set_active(self.controller.state() == State::Active);
        let stop_reason = loop {
            if stop.load(Ordering::Relaxed) {
                self.controller.disable();
                self.safety.set_active(false);
                break StopReason::Stopped;
            }
            if self.safety.latched() == Some(FaultReason::SinkFailed) {
                let cmd = self.fault(FaultReason::SinkFailed);
                let rec = self.event(Event::Safety, cmd);
                self.push_all(sinks, &mut drops, rec);
                break StopReason::SinkFailed;
            }
            match input.pop() {
                Ok(SourceMsg::Sample(s)) => {
                    let rec = self.process_sample(&s);
                    samples += 1;
                    self.push_all(sinks, &mut drops, rec);
                }
                Ok(SourceMsg::End) => {
                    self.controller.disable();
                    self.safety.set_active(false);
                    let rec = self.event(Event::End, self.controller.last_command());
                    self.push_all(sinks, &mut drops, rec);
                    break StopReason::End;
                }
                Ok(SourceMsg::Disconnected) => {
                    let cmd = self.fault(FaultReason::Disconnected);
                    let rec = self.event(Event::Disconnected, cmd);
                    self.push_all(sinks, &mut drops, rec);
                    break StopReason::Disconnected;
                }
                Err(_) => {
                    if input.is_abandoned() {
                        // The source may have pushed its final message between the pop above
                        // and its exit: read what is queued before calling it a disconnect
                        // (seen under qemu: a stream that ended was reported as disconnected).
                        if !input.is_empty() {
                            continue;
                        }
                        // The source thread vanished without a final message.
                        let cmd = self.fault(FaultReason::Disconnected);
                        let rec = self.event(Event::Disconnected, cmd);
                        self.push_all(sinks, &mut drops, rec);
                        break StopReason::Disconnected;
                    }
                    let before = self.controller.state();
                    if let Some(r) = self.safety.latched()
                        && before.fault().is_none()
                    {
                        let cmd = self.fault(r);
                        let rec = self.event(Event::Safety, cmd);
                        self.push_all(sinks, &mut drops, rec);
                        continue;
                    }
                    let cmd = self.controller.tick(self.now_s());
                    if cmd.state != before {
                        self.safety.latch(FaultReason::Stalled);
                        self.safety.set_active(false);
                        let rec = self.event(Event::Watchdog, cmd);
                        self.push_all(sinks, &mut drops, rec);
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
            safety_fault: self.safety.latched(),
            time: self.time.counts(),
        }
    }

    /// Pushes a record to every sink queue. A full queue is a counted drop, or with
    /// [`EngineConfig::lossless`] a wait (back-pressure, not counted by the watchdog). A
    /// queue whose sink thread has gone latches [`FaultReason::SinkFailed`].
    fn push_all(&mut self, sinks: &mut [Producer<SinkMsg>], drops: &mut [u64], rec: OutputRecord) {
        self.publish(&rec);
        for (p, d) in sinks.iter_mut().zip(drops.iter_mut()) {
            if p.is_abandoned() {
                self.safety.latch(FaultReason::SinkFailed);
                *d += 1;
                continue;
            }
            let mut msg = SinkMsg::Record(rec);
            let mut waited: Option<u64> = None;
            loop {
                match p.push(msg) {
                    Ok(()) => break,
                    Err(rtrb::PushError::Full(m)) => {
                        let give_up = !self.cfg.lossless
                            || p.is_abandoned()
                            || self.safety.latched() == Some(FaultReason::SinkFailed);
                        if give_up {
                            *d += 1;
                            break;
                        }
                        if waited.is_none() {
                            waited = Some(self.safety.now_ns());
                            self.safety.set_blocked(true);
                        }
                        msg = m;
                        std::thread::sleep(Duration::from_micros(50));
                    }
                }
            }
            if let Some(t0) = waited {
                self.paused_ns = self
                    .paused_ns
                    .saturating_add(self.safety.now_ns().saturating_sub(t0));
                self.safety.set_blocked(false);
            }
        }
    }
}
