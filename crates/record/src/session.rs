//! The guided recording session: devices in, labelled crash-safe files out.
//!
//! [`Session::run`] fixes the protocol's schedule on the session clock, reads every device on
//! its own thread (each `next_event` waits at most 100 ms), puts the EMG of each armband on
//! its timeline ([`EmgTimeline`]), adds the force resampled at each EMG sample time
//! ([`ForceTrack`]) and, for an armband that streams its IMU, the latest IMU reading at or
//! before the sample's time, labels each sample with the protocol step its time falls in, and
//! writes it to the file of its task and forearm ([`IncrementalWriter`], synced every second). The
//! [`Guide`] shows the participant what to do; with `vibrate` each step's cue buzzes the
//! armbands. The devices are plain `Box<dyn Device>`: simulators and drivers are alike here.

use crate::align::{EmgTimeline, ForceAt, ForceTrack, TimedEmg};
use crate::guide::{Guide, View};
use crate::protocol::{Protocol, Step};
use crate::writer::{IncrementalWriter, WriteError};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use wristemg_acquire::myo::Imu;
use wristemg_acquire::sim::emg::{Cue, Participant};
use wristemg_acquire::{
    AcqClock, AcquireError, Device, DeviceEvent, MYO_CHANNELS, MYO_EMG_RATE_HZ, Vibration,
};
use wristemg_core::{EmgUnit, Hand, LabelSource, Meta, Quirk, Recording, Signals};
use wristemg_io::wemg;

/// Settings of a session.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// Subject id (file names and `Meta::subject`).
    pub subject: String,
    /// The protocol.
    pub protocol: Protocol,
    /// Output folder (must exist).
    pub out_dir: PathBuf,
    /// Buzz the armbands at each step's cue.
    pub vibrate: bool,
    /// Session time before the first step, s (devices settle).
    pub lead_in_s: f64,
    /// A device silent this long (session clock, s) ends the session with an error.
    pub silence_s: f64,
    /// How long an EMG sample waits for the force around its time, s (then the last force
    /// value is held, counted in a `force_held` quirk).
    pub force_wait_s: f64,
}

impl SessionConfig {
    /// Defaults for a protocol: 1 s lead-in, 5 s silence limit, 0.5 s force wait.
    pub fn new(subject: &str, protocol: Protocol, out_dir: &Path) -> Self {
        SessionConfig {
            subject: subject.to_string(),
            protocol,
            out_dir: out_dir.to_path_buf(),
            vibrate: false,
            lead_in_s: 1.0,
            silence_s: 5.0,
            force_wait_s: 0.5,
        }
    }
}

/// Errors of a session. Files already written stay on disk, closed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A device failed.
    #[error(transparent)]
    Device(#[from] AcquireError),
    /// A file could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The setup is wrong.
    #[error("{0}")]
    Setup(String),
}

/// One file written.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The file.
    pub path: PathBuf,
    /// The forearm.
    pub hand: Hand,
    /// The task.
    pub task: String,
    /// Rows.
    pub rows: usize,
}

struct Slot {
    start: f64,
    end: f64,
    task: usize,
    step: usize,
}

/// The protocol on the session clock.
struct Schedule {
    slots: Vec<Slot>,
}

impl Schedule {
    fn new(p: &Protocol, t0: f64) -> Self {
        let mut t = t0;
        let mut slots = Vec::new();
        for (ti, task) in p.tasks.iter().enumerate() {
            for (si, s) in task.steps.iter().enumerate() {
                slots.push(Slot {
                    start: t,
                    end: t + s.duration_s,
                    task: ti,
                    step: si,
                });
                t += s.duration_s;
            }
        }
        Schedule { slots }
    }
    fn end(&self) -> f64 {
        self.slots.last().map_or(0.0, |s| s.end)
    }
    fn at(&self, t: f64) -> Option<usize> {
        let i = self.slots.partition_point(|s| s.start <= t);
        (i > 0 && t < self.slots[i - 1].end).then(|| i - 1)
    }
    fn task_start(&self, task: usize) -> f64 {
        self.slots
            .iter()
            .find(|s| s.task == task)
            .map_or(0.0, |s| s.start)
    }
}

/// An open task file of one forearm.
struct Open {
    task: usize,
    start: f64,
    w: IncrementalWriter,
    held: usize,
    /// Rows written before the armband's first IMU reading (IMU columns zero).
    imu_missing: usize,
    /// Rows whose IMU reading was older than [`IMU_STALE_S`].
    imu_stale: usize,
}

/// An IMU reading older than this at a row's time (s, session clock) makes the row count as
/// stale: 5 periods of the Myo's 50 Hz IMU stream (devices.md §1.5).
pub const IMU_STALE_S: f64 = 0.1;

/// Most IMU readings kept waiting for their rows; older ones are taken as passed.
const IMU_QUEUE: usize = 4096;

/// The IMU readings of an armband that streams them, and the one its rows hold.
#[derive(Default)]
struct ImuTrack {
    pending: VecDeque<(f64, [f64; IMU_COLUMNS])>,
    now: Option<(f64, [f64; IMU_COLUMNS])>,
}

impl ImuTrack {
    fn push(&mut self, t_s: f64, v: [f64; IMU_COLUMNS]) {
        if self.pending.len() >= IMU_QUEUE {
            self.now = self.pending.pop_front();
        }
        self.pending.push_back((t_s, v));
    }

    /// The latest reading at or before `t_s` (and how old it is then).
    fn at(&mut self, t_s: f64) -> Option<(f64, [f64; IMU_COLUMNS])> {
        while self.pending.front().is_some_and(|&(t, _)| t <= t_s) {
            self.now = self.pending.pop_front();
        }
        self.now.map(|(t, v)| (t_s - t, v))
    }
}

/// IMU columns of a recording.
const IMU_COLUMNS: usize = Imu::COLUMNS.len();

struct Arm {
    hand: Hand,
    device: usize,
    imu: Option<ImuTrack>,
    timeline: EmgTimeline,
    queue: VecDeque<TimedEmg>,
    open: Option<Open>,
    level: [f64; MYO_CHANNELS],
    last_t: f64,
    newest_t: f64,
}

/// Something that sees every row as it is recorded (`wristemg record --lsl`: an outlet
/// republishing the recording). It runs on the session's thread: [`RowTap::row`] must
/// return at once (queue or drop and count, never wait).
pub trait RowTap: Send {
    /// One recorded row: the forearm, its time on the session clock (s), the 8 EMG values
    /// (Myo counts) and the force resampled at that time, if there is a dynamometer.
    fn row(&mut self, hand: Hand, t_s: f64, emg: &[f64], force: Option<f64>);
}

/// Real time the session waits after the protocol's end for the last samples.
const GRACE: Duration = Duration::from_secs(1);

/// A guided recording session.
pub struct Session {
    cfg: SessionConfig,
    clock: AcqClock,
    emg: Vec<Box<dyn Device>>,
    force: Option<Box<dyn Device>>,
    participant: Option<Participant>,
    tap: Option<Box<dyn RowTap>>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("cfg", &self.cfg)
            .field(
                "emg",
                &self
                    .emg
                    .iter()
                    .map(|d| d.id().to_string())
                    .collect::<Vec<_>>(),
            )
            .field("force", &self.force.as_ref().map(|d| d.id().to_string()))
            .finish_non_exhaustive()
    }
}

enum Msg {
    Event(usize, DeviceEvent),
    Failed(usize, AcquireError),
}

fn cue_of(s: &Step) -> Cue {
    Cue {
        gesture: s.gesture.unwrap_or(wristemg_core::Gesture::Neutral),
        effort: s.effort,
        force_n: s.force_n.unwrap_or(0.0),
    }
}

impl Session {
    /// A session over armbands (each tagged with its forearm by its [`wristemg_acquire::DeviceId`])
    /// and an optional dynamometer, all stamped by `clock`.
    pub fn new(
        cfg: SessionConfig,
        clock: AcqClock,
        emg: Vec<Box<dyn Device>>,
        force: Option<Box<dyn Device>>,
    ) -> Result<Self, SessionError> {
        if emg.is_empty() {
            return Err(SessionError::Setup("no EMG device".into()));
        }
        let sub = &cfg.subject;
        if sub.is_empty()
            || sub.len() > 64
            || !sub
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(SessionError::Setup(format!(
                "subject id '{sub}': expected 1..=64 characters of A-Z, a-z, 0-9, _ and - (it is \
                 part of the file names)"
            )));
        }
        if !cfg.out_dir.is_dir() {
            return Err(SessionError::Setup(format!(
                "output folder {} does not exist (create it first)",
                cfg.out_dir.display()
            )));
        }
        let mut hands: Vec<Hand> = emg.iter().map(|d| d.id().hand).collect();
        hands.sort();
        hands.dedup();
        if hands.len() != emg.len() {
            return Err(SessionError::Setup(
                "two armbands on the same forearm: tag each with its own hand".into(),
            ));
        }
        Ok(Session {
            cfg,
            clock,
            emg,
            force,
            participant: None,
            tap: None,
        })
    }

    /// A tap that sees every row recorded, in order, per forearm.
    pub fn with_tap(mut self, tap: Box<dyn RowTap>) -> Self {
        self.tap = Some(tap);
        self
    }

    /// A simulated participant to cue with the protocol's plan (for the simulators).
    pub fn with_participant(mut self, p: Participant) -> Self {
        self.participant = Some(p);
        self
    }

    fn header(&self, hand: Hand, task: &str, device_names: &str, imu: bool) -> wemg::Header {
        let meta = Meta {
            subject: self.cfg.subject.clone(),
            hand,
            session: self.cfg.protocol.name.clone(),
            task: task.to_string(),
            cycle: None,
            source: PathBuf::new(),
            format: "wemg".into(),
            emg_unit: EmgUnit::MyoCounts,
            extra: [
                ("devices".to_string(), device_names.to_string()),
                ("protocol".to_string(), self.cfg.protocol.name.clone()),
                (
                    "emg_stored_unit".to_string(),
                    "Myo counts (raw int8 notifications)".to_string(),
                ),
                (
                    "start_unix_s".to_string(),
                    std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|d| format!("{:.3}", d.as_secs_f64()))
                        .unwrap_or_default(),
                ),
            ]
            .into_iter()
            .collect(),
        };
        let mut rec = Recording::new(
            meta,
            MYO_EMG_RATE_HZ,
            Signals::new(MYO_CHANNELS, vec![])
                .unwrap_or_else(|_| unreachable!("8 channels, no rows")),
        );
        rec.time_s = Some(Vec::new());
        if self.force.is_some() {
            rec.force = vec![wristemg_core::ForceChannel {
                name: "force".into(),
                unit: "N".into(),
                values: Vec::new(),
            }];
        }
        if imu {
            rec.imu = Some(wristemg_core::Imu {
                names: Imu::COLUMNS.iter().map(|c| c.to_string()).collect(),
                signals: Signals::new(IMU_COLUMNS, vec![])
                    .unwrap_or_else(|_| unreachable!("10 columns, no rows")),
            });
            rec.meta.extra.insert(
                "imu".to_string(),
                format!(
                    "each row holds the armband's latest IMU reading (50 Hz) at or before its \
                     time; quaternion (unit), acceleration (g), angular rate (deg/s); zeros \
                     before the first reading (quirk imu_missing), readings older than {} s \
                     counted (quirk imu_stale)",
                    IMU_STALE_S
                ),
            );
        }
        rec.labels.gesture = Some(Vec::new());
        rec.labels.phase = Some(Vec::new());
        rec.labels.source = LabelSource::ProtocolTiming;
        wemg::header_of(&rec)
    }

    /// Runs the whole protocol. Returns the files written (every one closed with its end line,
    /// also when a device fails: then the error comes after closing them).
    pub fn run(mut self, guide: &mut dyn Guide) -> Result<Vec<Written>, SessionError> {
        let t0 = self.clock.now_s() + self.cfg.lead_in_s;
        let schedule = Schedule::new(&self.cfg.protocol, t0);
        let steps: Vec<&Step> = self
            .cfg
            .protocol
            .tasks
            .iter()
            .flat_map(|t| t.steps.iter())
            .collect();
        if let Some(p) = &self.participant {
            p.set_plan(
                schedule
                    .slots
                    .iter()
                    .zip(&steps)
                    .map(|(s, st)| (s.start, cue_of(st)))
                    .collect(),
            );
        }
        let names: Vec<String> = self
            .emg
            .iter()
            .chain(self.force.iter())
            .map(|d| d.id().to_string())
            .collect();
        let device_names = names.join("; ");
        let mut arms: Vec<Arm> = self
            .emg
            .iter()
            .enumerate()
            .map(|(i, d)| Arm {
                hand: d.id().hand,
                device: i,
                imu: d.streams_imu().then(ImuTrack::default),
                // Lateness in real time: a simulated session's clock runs `speed` times
                // faster, and a hiccup of the machine must not read as lost notifications.
                timeline: EmgTimeline::default()
                    .with_late_limit(crate::align::LATE_LIMIT_S * self.clock.speed()),
                queue: VecDeque::new(),
                open: None,
                level: [0.0; MYO_CHANNELS],
                last_t: f64::NEG_INFINITY,
                newest_t: f64::NEG_INFINITY,
            })
            .collect();
        let headers: Vec<Vec<wemg::Header>> = arms
            .iter()
            .map(|a| {
                self.cfg
                    .protocol
                    .tasks
                    .iter()
                    .map(|t| self.header(a.hand, &t.name, &device_names, a.imu.is_some()))
                    .collect()
            })
            .collect();
        // One reader thread per device.
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel::<Msg>();
        let mut vib_tx = Vec::new();
        let mut threads = Vec::new();
        let n_emg = self.emg.len();
        let mut devices: Vec<Box<dyn Device>> = std::mem::take(&mut self.emg);
        let has_force = self.force.is_some();
        devices.extend(self.force.take());
        for (i, mut d) in devices.into_iter().enumerate() {
            let tx = tx.clone();
            let stop = stop.clone();
            let (vtx, vrx) = mpsc::channel::<Vibration>();
            vib_tx.push(vtx);
            threads.push(std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    while let Ok(v) = vrx.try_recv() {
                        if let Err(e) = d.vibrate(v) {
                            let _ = tx.send(Msg::Failed(i, e));
                        }
                    }
                    match d.next_event(Duration::from_millis(100)) {
                        Ok(Some(e)) => {
                            if tx.send(Msg::Event(i, e)).is_err() {
                                break;
                            }
                        }
                        Ok(None) => {}
                        Err(e) => {
                            let _ = tx.send(Msg::Failed(i, e));
                            break;
                        }
                    }
                }
                let _ = d.stop();
            }));
        }
        drop(tx);
        let force_dev = has_force.then_some(n_emg);
        let mut force = ForceTrack::new();
        let mut last_force = None;
        let mut last_seen = vec![self.clock.now_s(); names.len()];
        let mut link_down = vec![false; names.len()];
        let mut written = Vec::new();
        let mut shown_slot: Option<usize> = None;
        let mut last_refresh = Instant::now();
        let end = schedule.end();
        let mut failure: Option<SessionError> = None;
        let mut batch = Vec::new();
        let mut ended: Option<Instant> = None;
        loop {
            // Everything that arrived, then the rows: a backlog is handled in one go.
            let mut msgs = Vec::new();
            match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(m) => {
                    msgs.push(Ok(m));
                    msgs.extend(rx.try_iter().map(Ok));
                }
                Err(e) => msgs.push(Err(e)),
            }
            for m in msgs {
                match m {
                    Ok(Msg::Event(d, e)) => {
                        last_seen[d] = self.clock.now_s();
                        match e {
                            DeviceEvent::Emg(b) => {
                                if let Some(a) = arms.iter_mut().find(|a| a.device == d) {
                                    batch.clear();
                                    a.timeline.push(&b, &mut batch);
                                    for s in &batch {
                                        for (c, l) in a.level.iter_mut().enumerate() {
                                            // Mean |x| over about 0.2 s (40 samples).
                                            *l += ((s.emg[c] as f64).abs() - *l) / 40.0;
                                        }
                                    }
                                    if let Some(l) = batch.last() {
                                        a.newest_t = l.t_s;
                                    }
                                    a.queue.extend(batch.drain(..));
                                }
                            }
                            DeviceEvent::Force(b) => {
                                force.push(&b);
                                last_force = b.newtons.last().map(|&v| v as f64);
                            }
                            DeviceEvent::Imu(i) => {
                                if let Some(t) = arms
                                    .iter_mut()
                                    .find(|a| a.device == d)
                                    .and_then(|a| a.imu.as_mut())
                                {
                                    t.push(i.arrival_s, i.values());
                                }
                            }
                            DeviceEvent::Battery(p) => {
                                guide.note(&format!("{}: battery {p} %", names[d]));
                            }
                            DeviceEvent::Disconnected { at_s, reason } => {
                                link_down[d] = true;
                                guide.note(&format!(
                                    "{}: link lost ({reason}), reconnecting",
                                    names[d]
                                ));
                                if let Some(a) = arms.iter_mut().find(|a| a.device == d) {
                                    a.timeline.disconnected(at_s);
                                }
                            }
                            DeviceEvent::Reconnected { .. } => {
                                link_down[d] = false;
                                guide.note(&format!("{}: link back", names[d]));
                            }
                        }
                    }
                    Ok(Msg::Failed(d, e)) => {
                        guide.note(&format!("{}: {e}", names[d]));
                        failure = Some(e.into());
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => {
                        failure.get_or_insert(SessionError::Setup("every device stopped".into()));
                    }
                }
            }
            let now = self.clock.now_s();
            // A silent device (not one that announced a disconnect and is reconnecting).
            if failure.is_none() {
                for (d, &seen) in last_seen.iter().enumerate() {
                    let limit = if link_down[d] {
                        6.0 * self.cfg.silence_s
                    } else {
                        self.cfg.silence_s
                    };
                    if now - seen > limit {
                        failure = Some(SessionError::Device(AcquireError::Timeout {
                            what: names[d].clone(),
                            during: "streaming (no data)".into(),
                            waited_ms: (limit / self.clock.speed() * 1000.0) as u64,
                        }));
                    }
                }
            }
            // The step on screen and its cue.
            let slot = schedule.at(now);
            if slot != shown_slot {
                if let Some(i) = slot {
                    if self.cfg.vibrate {
                        if let Some(v) = steps[i].cue {
                            for tx in &vib_tx[..n_emg] {
                                let _ = tx.send(v);
                            }
                        }
                    }
                    guide.step(&self.view(&schedule, &steps, i, now, &arms, last_force));
                }
                shown_slot = slot;
            }
            if last_refresh.elapsed() >= Duration::from_millis(100) {
                last_refresh = Instant::now();
                if let Some(i) = slot {
                    guide.refresh(&self.view(&schedule, &steps, i, now, &arms, last_force));
                }
            }
            // Rows: each EMG sample once the force around it is known.
            for a in arms.iter_mut() {
                while let Some(&s) = a.queue.front() {
                    let f = match force_dev {
                        None => None,
                        Some(_) => match force.at(s.t_s) {
                            ForceAt::Value(v) | ForceAt::BeforeFirst(v) => Some((v, false)),
                            // Wait for the force around this sample while the EMG stream is less
                            // than force_wait_s ahead of it (not by the clock: a backlog of
                            // events must not count as waiting).
                            ForceAt::Pending(last)
                                if a.newest_t - s.t_s > self.cfg.force_wait_s
                                    || failure.is_some()
                                    || ended.is_some_and(|e: Instant| e.elapsed() > GRACE) =>
                            {
                                Some((last.unwrap_or(0.0), true))
                            }
                            ForceAt::Pending(_) => break,
                        },
                    };
                    a.queue.pop_front();
                    a.last_t = s.t_s;
                    let Some(i) = schedule.at(s.t_s) else {
                        continue;
                    };
                    let slot = &schedule.slots[i];
                    if a.open.as_ref().is_none_or(|o| o.task != slot.task) {
                        if let Some(o) = a.open.take() {
                            written.push(close(
                                o,
                                a.hand,
                                &self.cfg.protocol,
                                &mut a.timeline,
                                guide,
                            )?);
                        }
                        let stem = format!(
                            "{}_{}_{}",
                            self.cfg.subject,
                            a.hand.name(),
                            self.cfg.protocol.tasks[slot.task].name
                        );
                        let w = IncrementalWriter::create(
                            &self.cfg.out_dir,
                            &stem,
                            &headers[a.device][slot.task],
                        )?;
                        if w.was_renamed() {
                            guide.note(&format!(
                                "{stem}.wemg exists already (never overwritten): writing {} \
                                 instead",
                                w.path().display()
                            ));
                        }
                        a.open = Some(Open {
                            task: slot.task,
                            start: schedule.task_start(slot.task),
                            w,
                            held: 0,
                            imu_missing: 0,
                            imu_stale: 0,
                        });
                    }
                    let Some(o) = a.open.as_mut() else {
                        continue;
                    };
                    let mut row = [0.0f64; 2 + MYO_CHANNELS + IMU_COLUMNS];
                    row[0] = s.t_s - o.start;
                    for c in 0..MYO_CHANNELS {
                        row[1 + c] = s.emg[c] as f64;
                    }
                    let mut n = if let Some((v, held)) = f {
                        row[1 + MYO_CHANNELS] = v;
                        o.held += held as usize;
                        2 + MYO_CHANNELS
                    } else {
                        1 + MYO_CHANNELS
                    };
                    if let Some(track) = a.imu.as_mut() {
                        match track.at(s.t_s) {
                            Some((age, v)) => {
                                o.imu_stale += (age > IMU_STALE_S) as usize;
                                row[n..n + IMU_COLUMNS].copy_from_slice(&v);
                            }
                            None => o.imu_missing += 1,
                        }
                        n += IMU_COLUMNS;
                    }
                    for q in a.timeline.take_gaps() {
                        o.w.add_quirk(q);
                    }
                    let st = steps[i];
                    o.w.push(&row[..n], st.gesture, st.phase)?;
                    if let Some(t) = self.tap.as_mut() {
                        t.row(a.hand, s.t_s, &row[1..1 + MYO_CHANNELS], f.map(|(v, _)| v));
                    }
                }
                if let Some(o) = a.open.as_mut() {
                    o.w.tick()?;
                }
                if let Some(t) = a.queue.front().map(|s| s.t_s) {
                    force.prune(t - 1.0);
                }
            }
            if now >= end && ended.is_none() {
                ended = Some(Instant::now());
            }
            // Done when every armband's samples have passed the end, or a grace period later.
            let done = ended
                .is_some_and(|e| arms.iter().all(|a| a.last_t >= end) || e.elapsed() > 2 * GRACE);
            if done || failure.is_some() {
                break;
            }
        }
        stop.store(true, Ordering::Relaxed);
        for a in arms.iter_mut() {
            if let Some(o) = a.open.take() {
                written.push(close(
                    o,
                    a.hand,
                    &self.cfg.protocol,
                    &mut a.timeline,
                    guide,
                )?);
            }
        }
        for t in threads {
            let _ = t.join();
        }
        match failure {
            Some(e) => Err(e),
            None => Ok(written),
        }
    }

    fn view(
        &self,
        sch: &Schedule,
        steps: &[&Step],
        i: usize,
        now: f64,
        arms: &[Arm],
        force: Option<f64>,
    ) -> View {
        let s = &sch.slots[i];
        let task = &self.cfg.protocol.tasks[s.task];
        View {
            task: (s.task + 1, self.cfg.protocol.tasks.len()),
            task_name: task.name.clone(),
            step: (s.step + 1, task.steps.len()),
            instruction: steps[i].instruction.clone(),
            duration_s: steps[i].duration_s,
            remaining_s: s.end - now,
            next: steps
                .get(i + 1)
                .map_or_else(|| "the end".to_string(), |n| n.instruction.clone()),
            started_s: s.start,
            levels: arms.iter().map(|a| (a.hand, a.level)).collect(),
            force: force.map(|f| (f, steps[i].force_n)),
        }
    }
}

fn close(
    mut o: Open,
    hand: Hand,
    p: &Protocol,
    timeline: &mut EmgTimeline,
    guide: &mut dyn Guide,
) -> Result<Written, WriteError> {
    for q in timeline.take_gaps() {
        o.w.add_quirk(q);
    }
    if o.held > 0 {
        o.w.add_quirk(Quirk {
            kind: "force_held".into(),
            detail: format!(
                "{} samples without a force measurement around them: the last force value \
                 was held (0 N before the first)",
                o.held
            ),
        });
    }
    if o.imu_missing > 0 {
        o.w.add_quirk(Quirk {
            kind: "imu_missing".into(),
            detail: format!(
                "{} samples before the armband's first IMU reading: their IMU columns are zero",
                o.imu_missing
            ),
        });
    }
    if o.imu_stale > 0 {
        o.w.add_quirk(Quirk {
            kind: "imu_stale".into(),
            detail: format!(
                "{} samples hold an IMU reading older than {IMU_STALE_S} s (IMU notifications \
                 lost or late)",
                o.imu_stale
            ),
        });
    }
    let (path, rows) = o.w.finish()?;
    guide.note(&format!("wrote {} ({rows} samples)", path.display()));
    Ok(Written {
        path,
        hand,
        task: p.tasks[o.task].name.clone(),
        rows,
    })
}
