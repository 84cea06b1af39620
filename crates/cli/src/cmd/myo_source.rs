//! The `myo:` source of `wristemg run`: Myo Armbands through their BLED112 dongles
//! ([`wristemg_acquire::myo::MyoDriver`]) as a [`Source`] of the real-time engine.
//!
//! Lives here, not in `wristemg-stream`, because the engine crate must not depend on the
//! serial-port stack (`.ci/run` checks its dependency tree).
//!
//! Conventions:
//! - Rate: the Myo's 200 Hz raw EMG (devices.md §1.4); a model trained at 100 Hz is fed the
//!   200 Hz stream like a 200 Hz replay ([`wristemg_stream::ChainModel`] decimates).
//! - Time: each notification carries 2 samples (devices.md §1.5). The samples are stamped on
//!   a nominal 200 Hz clock anchored at the first notification's arrival (arrival times of
//!   notifications read together are equal, and would make timestamps repeat); a
//!   notification missing from the characteristic rotation advances `seq` by its 2 samples,
//!   so the engine counts them as lost.
//! - Values: raw int8 counts, channels in pod order 1..8.
//! - The first armband listed drives the engine; the others are kept connected and
//!   watched. A disconnect of any armband (a link drop or an unplugged dongle) ends the
//!   stream as a disconnect: the engine latches a fault with zero torque (the driver's own
//!   reconnection is not waited for, since a latched fault stays latched).
//! - Measured force (`--force godirect:DEVICE`): a dynamometer on the same clock
//!   ([`ForceInput`]), polled in the same loop; each sample carries the force at its time, and
//!   losing the dynamometer ends the stream as a disconnect, like losing an armband.

use super::force_source::ForceInput;
use std::time::Duration;
use wristemg_acquire::myo::{MyoConfig, MyoDriver};
use wristemg_acquire::{Device, DeviceEvent, MYO_EMG_RATE_HZ};
use wristemg_stream::source::{Feed, Source};
use wristemg_stream::spec::MyoPort;
use wristemg_stream::{Sample, StreamError};

/// The armbands of a `myo:` spec, connected.
#[derive(Debug)]
pub struct MyoSource {
    drivers: Vec<MyoDriver>,
    names: Vec<String>,
    clock: wristemg_acquire::AcqClock,
    force: Option<ForceInput>,
}

/// How long one wait on the driving armband lasts before the others are served and the stop
/// flag is checked again.
const POLL: Duration = Duration::from_millis(20);

impl MyoSource {
    /// Connects to every armband (each through its own dongle), in the order given.
    pub fn connect(ports: &[MyoPort]) -> anyhow::Result<Self> {
        anyhow::ensure!(!ports.is_empty(), "myo: no armband given");
        let clock = wristemg_acquire::AcqClock::new();
        let mut drivers = Vec::with_capacity(ports.len());
        let mut names = Vec::with_capacity(ports.len());
        for p in ports {
            let d = MyoDriver::open(&p.port, MyoConfig::worn(p.hand, clock))
                .map_err(|e| anyhow::anyhow!("myo armband on {}: {e}", p.port))?;
            names.push(d.id().to_string());
            drivers.push(d);
        }
        Ok(MyoSource {
            drivers,
            names,
            clock,
            force: None,
        })
    }

    /// The session's clock (the armbands' arrival times; a force device must share it).
    pub fn clock(&self) -> wristemg_acquire::AcqClock {
        self.clock
    }

    /// With a dynamometer's measured force on every sample (see [`ForceInput`]).
    pub fn with_force(mut self, force: ForceInput) -> Self {
        self.force = Some(force);
        self
    }

    /// One line per armband: address, firmware, hand; and the dynamometer.
    pub fn describe(&self) -> String {
        let force = self
            .force
            .as_ref()
            .map(|f| format!("; measured force from {}", f.name()))
            .unwrap_or_default();
        self.drivers
            .iter()
            .map(|d| {
                format!(
                    "{} firmware {}",
                    d.id(),
                    d.firmware().map_or("?".to_string(), |f| f.to_string())
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
            + &force
    }

    fn stop_all(&mut self) {
        for d in &mut self.drivers {
            let _ = d.stop();
        }
        if let Some(f) = self.force.as_mut() {
            f.stop();
        }
    }

    fn force_lost(&mut self, why: String) -> StreamError {
        let name = self
            .force
            .as_ref()
            .map_or_else(String::new, |f| f.name().to_string());
        self.stop_all();
        StreamError::Io {
            what: format!("the dynamometer {name} disconnected"),
            source: std::io::Error::new(std::io::ErrorKind::ConnectionAborted, why),
        }
    }

    fn lost(&mut self, i: usize, why: String) -> StreamError {
        self.stop_all();
        StreamError::Io {
            what: format!("{} disconnected", self.names[i]),
            source: std::io::Error::new(std::io::ErrorKind::ConnectionAborted, why),
        }
    }
}

impl Source for MyoSource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let period = 1.0 / MYO_EMG_RATE_HZ;
        let mut seq = 0u64;
        let mut t0: Option<f64> = None;
        let mut lost_seen = 0u64;
        loop {
            if feed.stopped() {
                self.stop_all();
                return Ok(());
            }
            // The watched armbands: drain what they sent, notice a disconnect.
            for i in 1..self.drivers.len() {
                loop {
                    match self.drivers[i].next_event(Duration::ZERO) {
                        Ok(Some(DeviceEvent::Disconnected { reason, .. })) => {
                            return Err(self.lost(i, reason));
                        }
                        Ok(Some(_)) => continue,
                        Ok(None) => break,
                        Err(e) => return Err(self.lost(i, e.to_string())),
                    }
                }
            }
            if let Some(f) = self.force.as_mut()
                && let Err(why) = f.poll()
            {
                return Err(self.force_lost(why));
            }
            match self.drivers[0].next_event(POLL) {
                Ok(Some(DeviceEvent::Emg(b))) => {
                    let lost = self.drivers[0].stats().suspected_lost;
                    seq += 2 * (lost - lost_seen);
                    lost_seen = lost;
                    let n = b.samples.len() as f64;
                    let origin = *t0.get_or_insert(b.arrival_s - (n - 1.0) * period);
                    for s in &b.samples {
                        let mut v = [0.0f64; 8];
                        for (d, &x) in v.iter_mut().zip(s) {
                            *d = f64::from(x);
                        }
                        let t = origin + seq as f64 * period;
                        let force = self.force.as_mut().and_then(|f| f.at(t));
                        let sample = Sample::new(t, seq, &v, force)?;
                        feed.push(sample);
                        seq += 1;
                    }
                }
                Ok(Some(DeviceEvent::Disconnected { reason, .. })) => {
                    return Err(self.lost(0, reason));
                }
                Ok(Some(_)) | Ok(None) => {}
                Err(e) => return Err(self.lost(0, e.to_string())),
            }
        }
    }
}
