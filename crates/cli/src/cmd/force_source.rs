//! The measured force of `wristemg run --force godirect:DEVICE`: a Go Direct hand dynamometer
//! read next to the armband, its samples put on the armband's timeline, so that `force_meas`
//! in the run's records is the dynamometer's force at each EMG sample.
//!
//! - One clock: the dynamometer and the armband share the session's [`AcqClock`]; the force
//!   samples get times from their frame order ([`ForceTrack`], the recorder's alignment), and
//!   the force at an EMG sample time is interpolated between its two neighbours. When the
//!   newest force sample is older than the EMG sample (the next frame is still on its way) the
//!   newest value is held: the live path never waits for the dynamometer.
//! - Read on a thread of its own and taken from the source's loop without waiting, so the
//!   armband is never kept waiting either.
//! - The safety rule of the issue: a device disconnect is a fault. A read error (the cable
//!   pulled: the hidraw node answers ENODEV), a disconnect event, or silence longer than
//!   [`ForceInput::silence_limit_s`] ends the stream as a disconnect, and the engine latches a
//!   fault with zero torque, even though the force is only measured, not a model input: an
//!   experiment that logs force needs it, and a rig whose cable came loose needs a person to
//!   look at it.

use anyhow::{Context, Result};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;
use wristemg_acquire::godirect::{GoDirect, GoDirectOptions, Hidraw};
use wristemg_acquire::{AcqClock, Device, DeviceEvent, ForceBatch};
use wristemg_record::align::{ForceAt, ForceTrack};

/// Frames held between the reader thread and the source (2.5 s at 10 ms a frame); the source
/// drains them every few ms.
const FRAMES: usize = 256;

/// How long the reader thread waits on the device before it looks at the stop flag again.
const WAIT: Duration = Duration::from_millis(50);

/// A dynamometer streaming force for a live source.
///
/// The device is read on its own thread, blocked on the driver, so each frame is stamped on
/// the clock the moment it arrives (a frame stamped only when the source next looked would be
/// late by up to a poll interval, and the force timeline would lag by as much).
pub struct ForceInput {
    rx: mpsc::Receiver<Result<ForceBatch, String>>,
    stop: Arc<AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
    name: String,
    clock: AcqClock,
    track: ForceTrack,
    /// Clock time of the newest force frame (or of the start).
    last_frame_s: f64,
    silence_s: f64,
}

impl std::fmt::Debug for ForceInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ForceInput")
            .field("name", &self.name)
            .field("silence_s", &self.silence_s)
            .finish_non_exhaustive()
    }
}

/// The reader thread: forwards force frames until the device fails or `stop` is set, then
/// stops the device.
fn read_frames(
    mut dev: Box<dyn Device>,
    tx: mpsc::SyncSender<Result<ForceBatch, String>>,
    stop: Arc<AtomicBool>,
) {
    while !stop.load(Ordering::Relaxed) {
        let msg = match dev.next_event(WAIT) {
            Ok(Some(DeviceEvent::Force(b))) => Ok(b),
            Ok(Some(DeviceEvent::Disconnected { reason, .. })) => Err(reason),
            Ok(Some(_)) | Ok(None) => continue,
            Err(e) => Err(e.to_string()),
        };
        let end = msg.is_err();
        match tx.try_send(msg) {
            // A full queue means the source stopped draining: it is ending anyway.
            Ok(()) | Err(mpsc::TrySendError::Full(_)) => {}
            Err(mpsc::TrySendError::Disconnected(_)) => break,
        }
        if end {
            break;
        }
    }
    let _ = dev.stop();
}

impl ForceInput {
    /// Opens the Go Direct dynamometer on a hidraw node, sets its period and starts it.
    pub fn godirect(path: &Path, period_ms: u32, clock: AcqClock) -> Result<Self> {
        anyhow::ensure!(
            (1..=1000).contains(&period_ms),
            "--force-period-ms {period_ms}: expected 1..=1000 ms"
        );
        let t = Hidraw::open(path)?;
        let d = GoDirect::open(t, clock, GoDirectOptions::default())
            .with_context(|| format!("opening the Go Direct dynamometer on {}", path.display()))?;
        Self::started(d, period_ms, clock)
    }

    /// A Go Direct driver (over any transport) set to `period_ms` and started.
    pub fn started<T: wristemg_acquire::godirect::ReportTransport + 'static>(
        mut d: GoDirect<T>,
        period_ms: u32,
        clock: AcqClock,
    ) -> Result<Self> {
        d.set_period_us(period_ms * 1000)?;
        d.start()?;
        let period_s = f64::from(period_ms) * 1e-3;
        Ok(Self::new(Box::new(d), clock, period_s))
    }

    /// A started force device on the session's clock, sampling every `period_s`; it is read
    /// on a thread of its own from now on.
    pub fn new(dev: Box<dyn Device>, clock: AcqClock, period_s: f64) -> Self {
        let name = dev.id().name.clone();
        let (tx, rx) = mpsc::sync_channel(FRAMES);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let reader = std::thread::Builder::new()
            .name("force reader".into())
            .spawn(move || read_frames(dev, tx, flag))
            .ok();
        ForceInput {
            rx,
            stop,
            reader,
            name,
            clock,
            track: ForceTrack::new(),
            last_frame_s: clock.now_s(),
            silence_s: Self::silence_limit_s(period_s),
        }
    }

    /// How long the dynamometer may send nothing before it counts as lost: ten periods, and
    /// never less than 0.5 s (USB scheduling can hold frames back a little).
    pub fn silence_limit_s(period_s: f64) -> f64 {
        (10.0 * period_s).max(0.5)
    }

    /// The device's name, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Takes what the dynamometer sent, without waiting. `Err` says why it is lost.
    pub fn poll(&mut self) -> Result<(), String> {
        loop {
            match self.rx.try_recv() {
                Ok(Ok(b)) => {
                    self.last_frame_s = b.arrival_s;
                    self.track.push(&b);
                }
                Ok(Err(why)) => return Err(why),
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    return Err("the force reader thread ended".into());
                }
            }
        }
        let quiet = self.clock.now_s() - self.last_frame_s;
        if quiet > self.silence_s {
            return Err(format!(
                "no force measurement for {quiet:.2} s (more than {:.2} s)",
                self.silence_s
            ));
        }
        Ok(())
    }

    /// The force at an EMG sample time, N: interpolated, or the newest value while the next
    /// frame is due, or the first before the first; `None` before any force arrived.
    pub fn at(&mut self, t_s: f64) -> Option<f64> {
        let v = match self.track.at(t_s) {
            ForceAt::Value(v) | ForceAt::BeforeFirst(v) => Some(v),
            ForceAt::Pending(v) => v,
        };
        self.track.prune(t_s);
        v
    }

    /// Tells the reader thread to stop the dynamometer and end (best effort: the device may be
    /// gone). Does not wait for it: a fault must reach the engine at once, and a silent device
    /// can take the driver's command timeout to refuse STOP.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.reader.take();
    }
}

impl Drop for ForceInput {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::myo_source::MyoSource;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    use wristemg_acquire::sim::bled112::{SimBled112, SimConfig};
    use wristemg_acquire::sim::godirect::{GdxFaults, SimGoDirect};
    use wristemg_control::{Controller, ControllerConfig};
    use wristemg_core::Hand;
    use wristemg_stream::spec::MyoPort;
    use wristemg_stream::testing::{CollectSink, MockModel};
    use wristemg_stream::{
        Engine, EngineConfig, Event, OutputRecord, RunOptions, SampleModel, StopReason, run_threads,
    };

    /// A strong, steady contraction on pod 1 (the mock model's wrist flexion), as the armband
    /// streams it: `n` samples of 8 int8 counts.
    fn flexion(n: usize) -> Vec<[i8; 8]> {
        (0..n)
            .map(|k| {
                let s = if k % 2 == 0 { 70 } else { -70 };
                [s, 4, -4, 3, -3, 2, -2, 1]
            })
            .collect()
    }

    fn run(faults: GdxFaults, seconds: usize) -> (Vec<OutputRecord>, wristemg_stream::RunReport) {
        let sim = SimBled112::start(SimConfig {
            repeat: true,
            ..SimConfig::new(flexion(200 * seconds))
        })
        .unwrap();
        let port = MyoPort {
            port: sim.path().to_string(),
            hand: Hand::Right,
        };
        let mut myo = MyoSource::connect(&[port]).unwrap();
        let clock = myo.clock();
        // A grip ramp f(t) = 100 t N on the session clock.
        let gdx = SimGoDirect::with_force(clock, Box::new(|t| 100.0 * t)).with_faults(faults);
        let d = GoDirect::open(gdx, clock, GoDirectOptions::default()).unwrap();
        myo = myo.with_force(ForceInput::started(d, 10, clock).unwrap());
        let ctl = Controller::new(ControllerConfig {
            sample_rate_hz: 200.0,
            ..ControllerConfig::default()
        })
        .unwrap();
        let model = |w| Some(Box::new(MockModel::new(8, w)) as Box<dyn SampleModel>);
        let ecfg = EngineConfig {
            channels: Some(8),
            auto_enable: true,
            ..EngineConfig::default()
        };
        let engine = Engine::new(ecfg, ctl, model(20), model(20)).unwrap();
        let sink = CollectSink::default();
        let records = sink.records.clone();
        let opts = RunOptions {
            input_capacity: 1024,
            output_capacity: 1024,
            enable: false,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let (report, _) =
            run_threads(engine, Box::new(myo), vec![Box::new(sink)], opts, stop).unwrap();
        sim.stop();
        let recs = records.lock().unwrap().clone();
        (recs, report)
    }

    #[test]
    fn a_dynamometer_unplugged_mid_run_ends_in_zero_torque_and_a_latched_fault() {
        let (recs, report) = run(
            GdxFaults {
                unplug_after_s: Some(1.5),
                ..GdxFaults::default()
            },
            10,
        );
        assert_eq!(report.stop, StopReason::Disconnected);
        let err = report.source_error.clone().unwrap_or_default();
        assert!(
            err.contains("GDX-HD") && err.contains("disconnected"),
            "{err}"
        );
        let samples: Vec<&OutputRecord> =
            recs.iter().filter(|r| r.event == Event::Sample).collect();
        // About 1.5 s of armband samples ran, with the measured force on them.
        assert!(
            (200..=400).contains(&samples.len()),
            "{} samples",
            samples.len()
        );
        assert!(
            samples.iter().any(|r| r.command.torque_nm != 0.0),
            "the controller never commanded torque, so the fault would prove nothing"
        );
        // force_meas is the dynamometer's 100 t N at the sample's time on the shared clock,
        // within 50 ms: a frame held while the next is due (10 ms), and the arrival latency of
        // the first notification and of the first force frame, which anchor the two
        // timelines (a few ms, more on a loaded machine).
        let with_force: Vec<&&OutputRecord> =
            samples.iter().filter(|r| r.force_meas.is_some()).collect();
        assert!(
            with_force.len() + 10 >= samples.len(),
            "{}",
            with_force.len()
        );
        for r in &with_force[5..] {
            let f = r.force_meas.unwrap();
            let want = 100.0 * r.t_s;
            assert!(
                (f - want).abs() <= 100.0 * 0.05,
                "force {f} N at t {} s, expected about {want}",
                r.t_s
            );
        }
        let last = recs.last().unwrap();
        assert_eq!(last.event, Event::Disconnected, "{last:?}");
        assert_eq!(last.command.torque_nm, 0.0);
        assert_eq!(last.command.state.name(), "fault");
    }

    #[test]
    fn a_dynamometer_that_goes_silent_is_lost_too() {
        let (recs, report) = run(
            GdxFaults {
                silent_after_s: Some(1.0),
                ..GdxFaults::default()
            },
            10,
        );
        assert_eq!(report.stop, StopReason::Disconnected);
        let err = report.source_error.clone().unwrap_or_default();
        assert!(err.contains("no force measurement for"), "{err}");
        let last = recs.last().unwrap();
        assert_eq!(
            (last.event, last.command.torque_nm),
            (Event::Disconnected, 0.0)
        );
        assert_eq!(last.command.state.name(), "fault");
    }

    #[test]
    fn the_silence_limit_is_ten_periods_but_at_least_half_a_second() {
        assert_eq!(ForceInput::silence_limit_s(0.01), 0.5);
        assert_eq!(ForceInput::silence_limit_s(0.2), 2.0);
    }
}
