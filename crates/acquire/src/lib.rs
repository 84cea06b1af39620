//! Acquisition: the devices of the paper's rig and the one interface the rest of wristemg
//! reads them through.
//!
//! Data flow: a device driver (the Myo Armband through its BLED112 dongle, the Go Direct hand
//! dynamometer, or a simulator of either) yields [`DeviceEvent`]s through the [`Device`] trait.
//! Every event is stamped on arrival with one monotonic [`AcqClock`], so EMG and force from
//! different devices share one timeline. The recorder (`wristemg-record`) and the live
//! sources of `wristemg run` consume devices only through this trait.
//!
//! Protocol facts: `../shared/specs/devices.md` (the Myo's GATT layout, BGAPI, D2PIO).
//!
//! The Myo: [`bgapi`] (the BLED112's packet codec and framer), [`myo`] (the driver,
//! [`myo::MyoDriver`], over a [`myo::Transport`]: the serial port or a pty) and
//! [`sim::bled112`] (a simulated dongle with an armband behind it, on a pty, with fault
//! knobs).

#![forbid(unsafe_code)]

pub mod bgapi;
pub mod godirect;
pub mod myo;
pub mod sim;

use std::fmt;
use std::time::{Duration, Instant};
use wristemg_core::Hand;

/// Samples per second of the Myo's raw EMG stream (devices.md §1.4, `set_mode` emg 0x02/0x03).
pub const MYO_EMG_RATE_HZ: f64 = 200.0;
/// EMG channels (pods) of one Myo Armband.
pub const MYO_CHANNELS: usize = 8;

/// One monotonic clock for every device of a session: arrival times are seconds since the
/// clock was made. Cloning keeps the same origin.
///
/// A clock can run faster than real time ([`AcqClock::scaled`]) for simulated sessions: the
/// simulators produce their samples by this clock, so a whole protocol runs in seconds while
/// every timestamp stays consistent.
#[derive(Debug, Clone, Copy)]
pub struct AcqClock {
    origin: Instant,
    speed: f64,
}

impl AcqClock {
    /// A clock whose zero is now.
    pub fn new() -> Self {
        AcqClock {
            origin: Instant::now(),
            speed: 1.0,
        }
    }

    /// A clock whose zero is now and that advances `speed` seconds per real second (only for
    /// simulated devices; real devices need `speed` 1). A `speed` that is not a positive finite
    /// number is taken as 1.
    pub fn scaled(speed: f64) -> Self {
        AcqClock {
            origin: Instant::now(),
            speed: if speed.is_finite() && speed > 0.0 {
                speed
            } else {
                1.0
            },
        }
    }

    /// Clock seconds per real second (1 for a real-time clock).
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Seconds since the origin.
    pub fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64() * self.speed
    }

    /// The real time that `clock_s` seconds of this clock take.
    pub fn real_duration(&self, clock_s: f64) -> Duration {
        Duration::from_secs_f64((clock_s / self.speed).clamp(0.0, 1e6))
    }
}

impl Default for AcqClock {
    fn default() -> Self {
        Self::new()
    }
}

/// Which device an event came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceId {
    /// Kind of device.
    pub kind: DeviceKind,
    /// The forearm it is worn on (EMG) or [`Hand::Unknown`].
    pub hand: Hand,
    /// A human-readable name (address, serial number, port).
    pub name: String,
}

/// Kinds of device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DeviceKind {
    /// A Myo Armband (through a BLED112 dongle, or simulated).
    Myo,
    /// A Go Direct hand dynamometer (GDX-HD), or simulated.
    GoDirect,
}

impl fmt::Display for DeviceId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            DeviceKind::Myo => "myo",
            DeviceKind::GoDirect => "godirect",
        };
        write!(f, "{kind} {} ({})", self.name, self.hand)
    }
}

/// EMG samples from one armband, in time order. A Myo EMG notification carries two
/// consecutive 8-channel samples (devices.md §1.5).
#[derive(Debug, Clone, PartialEq)]
pub struct EmgBatch {
    /// Arrival time of the notification on the [`AcqClock`], s.
    pub arrival_s: f64,
    /// Which of the armband's EMG characteristics (0..=3) carried it.
    pub characteristic: u8,
    /// The samples, oldest first; raw int8 counts per pod 1..=8.
    pub samples: Vec<[i8; MYO_CHANNELS]>,
}

/// Force samples from a dynamometer, in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceBatch {
    /// Arrival time of the measurement frame on the [`AcqClock`], s.
    pub arrival_s: f64,
    /// The samples, oldest first, in newtons.
    pub newtons: Vec<f32>,
    /// The sampling period the device was set to, s.
    pub period_s: f64,
}

/// Something a device reports.
#[derive(Debug, Clone, PartialEq)]
pub enum DeviceEvent {
    /// EMG samples.
    Emg(EmgBatch),
    /// Force samples.
    Force(ForceBatch),
    /// Battery level, percent.
    Battery(u8),
    /// One IMU notification of a Myo (orientation, acceleration, angular rate; 50 Hz),
    /// scaled per devices.md §1.5.
    Imu(myo::Imu),
    /// The link was lost at this time (s on the [`AcqClock`]); the driver is trying to
    /// reconnect. Samples after a [`DeviceEvent::Reconnected`] start a new segment.
    Disconnected {
        /// When the loss was noticed.
        at_s: f64,
        /// Why, in words.
        reason: String,
    },
    /// The link is back (s on the [`AcqClock`]).
    Reconnected {
        /// When streaming resumed.
        at_s: f64,
    },
}

/// A device the recorder or a live source reads from. Implementations: the Myo driver over a
/// BLED112 dongle, the Go Direct driver, and their simulators.
///
/// Every call returns within its timeout (or a bounded time for calls without one): a driver
/// never waits forever on a device.
pub trait Device: Send {
    /// Who this is.
    fn id(&self) -> &DeviceId;

    /// The next event, waiting at most `timeout`; `Ok(None)` if nothing arrived in time.
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError>;

    /// True when the device sends [`DeviceEvent::Imu`] events (a recording then gets IMU
    /// columns); false by default.
    fn streams_imu(&self) -> bool {
        false
    }

    /// A short vibration as a cue to the wearer (no-op for devices without a motor).
    fn vibrate(&mut self, _kind: Vibration) -> Result<(), AcquireError> {
        Ok(())
    }

    /// Stops streaming and releases the device; safe to call twice.
    fn stop(&mut self) -> Result<(), AcquireError>;
}

/// Vibration lengths of the Myo (devices.md §1.4, `vibrate` command).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vibration {
    /// Short.
    Short,
    /// Medium.
    Medium,
    /// Long.
    Long,
}

/// Errors of the acquisition layer: each says which device or port, and what to check.
#[derive(Debug, thiserror::Error)]
pub enum AcquireError {
    /// The port or device cannot be opened.
    #[error("cannot open {what}: {message}")]
    Open {
        /// The port or device path.
        what: String,
        /// Why, and what to check (permissions, udev rules, another program holding it).
        message: String,
    },
    /// The device did not answer in time.
    #[error("{what} did not answer within {waited_ms} ms while {during}")]
    Timeout {
        /// The device.
        what: String,
        /// What was being waited for.
        during: String,
        /// How long.
        waited_ms: u64,
    },
    /// A packet that does not follow the protocol.
    #[error("{what}: bad packet ({detail})")]
    Protocol {
        /// The device.
        what: String,
        /// What was wrong with it, with its bytes where useful.
        detail: String,
    },
    /// The device reported an error code.
    #[error("{what}: {command} failed with code 0x{code:04x} ({meaning})")]
    Device {
        /// The device.
        what: String,
        /// The command.
        command: String,
        /// The error code.
        code: u16,
        /// What it means.
        meaning: String,
    },
    /// The link was lost and could not be restored.
    #[error("{what}: disconnected ({reason})")]
    Disconnected {
        /// The device.
        what: String,
        /// Why.
        reason: String,
    },
    /// The device works but cannot be used as it is (e.g. the Myo's legacy firmware).
    #[error("{what}: {message}")]
    Unsupported {
        /// The device.
        what: String,
        /// Why, and what to do.
        message: String,
    },
    /// An I/O error on the port.
    #[error("{what}: {source}")]
    Io {
        /// The port.
        what: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}
