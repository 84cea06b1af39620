//! The Myo Armband through its BLED112 dongle: GATT facts ([`gatt`]) and the driver
//! ([`MyoDriver`], a [`Device`]).
//!
//! The driver follows devices.md §2.5 over any [`Transport`] (the dongle's serial port, or a
//! pty to the simulator in [`crate::sim::bled112`]):
//!
//! 1. `gap_end_procedure`, then `connection_disconnect` 0, 1, 2 (the dongle keeps its state
//!    between host sessions, devices.md §2.1; the results are ignored);
//! 2. unless an address is given, `gap_discover(1)` until a scan response advertises the Myo
//!    control service (devices.md §1.6), then `gap_end_procedure`;
//! 3. `gap_connect_direct(addr, public, 6, 6, 64, 0)` and a wait for `connection_status`;
//! 4. read the firmware version (0x0017; major 0 is legacy firmware and refused), the name
//!    (0x0003) and the battery level (0x0011);
//! 5. enable the IMU and the four EMG notifications (CCCDs `01 00`), `set_mode` raw EMG
//!    (0x03, 200 Hz int8) with the IMU, never sleep (`09 01 01`) and battery notifications;
//!    every write waits for its `procedure_completed`;
//! 6. stream: each EMG notification carries 2 samples and is stamped with the [`AcqClock`]
//!    when it arrives.
//!
//! Every wait has a timeout ([`MyoConfig::step_timeout`], [`MyoConfig::scan_timeout`]); a
//! dongle that does not answer gives [`AcquireError::Timeout`] naming the port and the step.
//! Events that arrive while a response is awaited (left over from an old session, or
//! streaming data) are set aside or counted, never mistaken for the response. A disconnect
//! event or a closed port while streaming gives [`DeviceEvent::Disconnected`], then up to
//! [`MyoConfig::reconnect_tries`] attempts (each bounded) and [`DeviceEvent::Reconnected`] or
//! an error.

use crate::bgapi::{self, BdAddr, Direction, Event, Framer, Kind, Packet, cmd};
use crate::{
    AcqClock, AcquireError, Device, DeviceEvent, DeviceId, DeviceKind, EmgBatch, MYO_CHANNELS,
    Vibration,
};
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};
use wristemg_core::Hand;

/// GATT facts of the Myo (devices.md §1).
pub mod gatt {
    /// The Myo control service UUID d5060001-a904-deb9-4748-2c7f4a124842 in the
    /// little-endian byte order of BGAPI (devices.md §1.1).
    pub const CONTROL_SERVICE_UUID: [u8; 16] = [
        0x42, 0x48, 0x12, 0x4A, 0x7F, 0x2C, 0x48, 0x47, 0xB9, 0xDE, 0x04, 0xA9, 0x01, 0x00, 0x06,
        0xD5,
    ];
    /// Device name (0x2A00) value handle.
    pub const DEVICE_NAME: u16 = 0x0003;
    /// Battery level value handle.
    pub const BATTERY: u16 = 0x0011;
    /// Battery level CCCD.
    pub const BATTERY_CCCD: u16 = 0x0012;
    /// MyoInfo value handle.
    pub const MYO_INFO: u16 = 0x0015;
    /// Firmware version value handle.
    pub const FIRMWARE: u16 = 0x0017;
    /// Command characteristic (every Myo command is written here).
    pub const COMMAND: u16 = 0x0019;
    /// IMU data value handle.
    pub const IMU: u16 = 0x001C;
    /// IMU data CCCD.
    pub const IMU_CCCD: u16 = 0x001D;
    /// Classifier event value handle.
    pub const CLASSIFIER: u16 = 0x0023;
    /// FV (filtered EMG) data value handle.
    pub const FV: u16 = 0x0027;
    /// The four EmgData characteristics' value handles, EmgData0..3.
    pub const EMG: [u16; 4] = [0x002B, 0x002E, 0x0031, 0x0034];
    /// Their CCCDs.
    pub const EMG_CCCD: [u16; 4] = [0x002C, 0x002F, 0x0032, 0x0035];
    /// Every CCCD handle of the table in devices.md §1.2.
    pub const CCCDS: [u16; 10] = [0x12, 0x1D, 0x20, 0x24, 0x28, 0x2C, 0x2F, 0x32, 0x35, 0x39];
    /// Bytes of one EMG notification: 2 samples x 8 channels, int8 (devices.md §1.5).
    pub const EMG_VALUE_LEN: usize = 16;
    /// Bytes of one IMU notification: ten int16 (devices.md §1.5).
    pub const IMU_VALUE_LEN: usize = 20;

    /// Myo command ids (devices.md §1.4).
    pub mod command {
        /// set_mode (emg, imu, classifier).
        pub const SET_MODE: u8 = 0x01;
        /// vibrate (1 short, 2 medium, 3 long).
        pub const VIBRATE: u8 = 0x03;
        /// deep_sleep.
        pub const DEEP_SLEEP: u8 = 0x04;
        /// set_sleep_mode (0 normal, 1 never sleep).
        pub const SET_SLEEP_MODE: u8 = 0x09;
    }

    /// The index 0..=3 of an EmgData value handle.
    pub fn emg_index(handle: u16) -> Option<u8> {
        EMG.iter().position(|&h| h == handle).map(|i| i as u8)
    }

    /// True if scan-response data advertises the Myo: it ends with AD type 0x06 and the
    /// control service UUID (devices.md §1.6).
    pub fn advertises_myo(data: &[u8]) -> bool {
        data.len() >= 17
            && data[data.len() - 17] == 0x06
            && data[data.len() - 16..] == CONTROL_SERVICE_UUID
    }
}

/// EMG streaming modes of `set_mode` (devices.md §1.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmgMode {
    /// 0x03: unfiltered int8 at 200 Hz (the classifier is off).
    Raw,
    /// 0x02: int8 at 200 Hz with powerline interference removed.
    Filtered,
}

impl EmgMode {
    /// The `set_mode` byte.
    pub fn byte(self) -> u8 {
        match self {
            EmgMode::Raw => 0x03,
            EmgMode::Filtered => 0x02,
        }
    }
}

/// The firmware version characteristic (devices.md §1.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Firmware {
    /// Major (0 is the legacy firmware the driver refuses).
    pub major: u16,
    /// Minor.
    pub minor: u16,
    /// Patch.
    pub patch: u16,
    /// Hardware revision: 1 REV-C, 2 REV-D.
    pub hardware_rev: u16,
}

impl Firmware {
    /// From the 8-byte value; `None` for another length.
    pub fn decode(v: &[u8]) -> Option<Self> {
        if v.len() != 8 {
            return None;
        }
        let u = |i: usize| u16::from_le_bytes([v[2 * i], v[2 * i + 1]]);
        Some(Firmware {
            major: u(0),
            minor: u(1),
            patch: u(2),
            hardware_rev: u(3),
        })
    }
}

impl std::fmt::Display for Firmware {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{} (hardware rev {})",
            self.major, self.minor, self.patch, self.hardware_rev
        )
    }
}

/// One IMU notification, scaled (devices.md §1.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imu {
    /// Orientation quaternion w, x, y, z (unit).
    pub quat: [f64; 4],
    /// Acceleration x, y, z, g.
    pub accel_g: [f64; 3],
    /// Angular rate x, y, z, deg/s.
    pub gyro_dps: [f64; 3],
    /// Arrival time on the [`AcqClock`], s.
    pub arrival_s: f64,
}

impl Imu {
    /// Column names of [`Imu::values`] in a recording (the names the pilot logger's reader
    /// gives its IMU columns too).
    pub const COLUMNS: [&'static str; 10] = [
        "quat_w", "quat_x", "quat_y", "quat_z", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y",
        "gyro_z",
    ];

    /// Quaternion w, x, y, z, acceleration x, y, z (g), angular rate x, y, z (deg/s), in the
    /// order of [`Imu::COLUMNS`].
    pub fn values(&self) -> [f64; 10] {
        let [qw, qx, qy, qz] = self.quat;
        let [ax, ay, az] = self.accel_g;
        let [gx, gy, gz] = self.gyro_dps;
        [qw, qx, qy, qz, ax, ay, az, gx, gy, gz]
    }

    /// From the 20-byte value; `None` for another length.
    pub fn decode(v: &[u8], arrival_s: f64) -> Option<Self> {
        if v.len() != gatt::IMU_VALUE_LEN {
            return None;
        }
        let i = |k: usize| i16::from_le_bytes([v[2 * k], v[2 * k + 1]]) as f64;
        Some(Imu {
            quat: [
                i(0) / 16384.0,
                i(1) / 16384.0,
                i(2) / 16384.0,
                i(3) / 16384.0,
            ],
            accel_g: [i(4) / 2048.0, i(5) / 2048.0, i(6) / 2048.0],
            gyro_dps: [i(7) / 16.0, i(8) / 16.0, i(9) / 16.0],
            arrival_s,
        })
    }
}

/// A byte stream to the dongle with a settable read timeout: the dongle's serial port, or a
/// pty in tests. A read that times out returns [`io::ErrorKind::TimedOut`] (or
/// `WouldBlock`); `Ok(0)` or any other error means the port is gone.
pub trait Transport: Read + Write + Send {
    /// Sets how long one read may wait.
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
}

impl Transport for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        serialport::SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }
}

/// Opens a BLED112's serial port (8N1, no flow control; the baud rate is ignored by USB CDC,
/// devices.md §2.1). Modem-control lines are set best-effort (they fail on a pty). Errors
/// say what to check.
pub fn open_port(path: &str) -> Result<serialport::TTYPort, AcquireError> {
    let port = serialport::new(path, 115_200)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(Duration::from_millis(100))
        .open_native()
        .map_err(|e| open_error(path, &e))?;
    let mut port = port;
    // devices.md §2.1: DTR as pyserial's dsrdtr sets it; not a typewriter on a pty, ignored.
    let _ = serialport::SerialPort::write_data_terminal_ready(&mut port, true);
    Ok(port)
}

fn open_error(path: &str, e: &serialport::Error) -> AcquireError {
    let text = e.to_string();
    let lower = text.to_ascii_lowercase();
    let hint = if matches!(e.kind(), serialport::ErrorKind::NoDevice)
        || lower.contains("no such file")
        || lower.contains("not found")
    {
        "no such port: is the BLED112 plugged in? It shows up as /dev/ttyACM* (USB 2458:0001); \
         give its path, e.g. myo:/dev/ttyACM0"
    } else if matches!(
        e.kind(),
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied)
    ) || lower.contains("permission")
    {
        "permission denied: add your user to the dialout group (sudo usermod -aG dialout $USER, \
         then log in again) or install a udev rule giving access to USB 2458:0001"
    } else if lower.contains("busy")
        || lower.contains("would block")
        || lower.contains("temporarily unavailable")
    {
        "the port is held by another program (a second wristemg, a serial monitor, \
         ModemManager): find it with `lsof` and close it"
    } else if lower.contains("inappropriate ioctl") || lower.contains("not a typewriter") {
        "not a serial port: give the BLED112's /dev/ttyACM* path"
    } else {
        "check the path, that the BLED112 is plugged in, the dialout group and the udev rule, \
         and that no other program holds the port"
    };
    AcquireError::Open {
        what: path.to_string(),
        message: format!("{text}; {hint}"),
    }
}

/// Settings of a [`MyoDriver`].
#[derive(Debug, Clone)]
pub struct MyoConfig {
    /// The forearm the armband is worn on (tags the [`DeviceId`]).
    pub hand: Hand,
    /// Connect to this armband; `None` scans for the first Myo advertising.
    pub address: Option<BdAddr>,
    /// EMG mode (raw by default).
    pub emg_mode: EmgMode,
    /// Also stream the IMU (50 Hz).
    pub imu: bool,
    /// The longest wait for one response or event of the set-up.
    pub step_timeout: Duration,
    /// The longest wait for a Myo's advertisement.
    pub scan_timeout: Duration,
    /// Reconnection attempts after a lost link before giving up.
    pub reconnect_tries: u32,
    /// Pause between two reconnection attempts.
    pub reconnect_pause: Duration,
    /// The session clock the samples are stamped with.
    pub clock: AcqClock,
}

impl Default for MyoConfig {
    /// Raw EMG with the IMU, 2 s per step, 10 s to find the Myo, 3 reconnection tries 0.5 s
    /// apart, a fresh clock.
    fn default() -> Self {
        MyoConfig {
            hand: Hand::Unknown,
            address: None,
            emg_mode: EmgMode::Raw,
            imu: true,
            step_timeout: Duration::from_secs(2),
            scan_timeout: Duration::from_secs(10),
            reconnect_tries: 3,
            reconnect_pause: Duration::from_millis(500),
            clock: AcqClock::new(),
        }
    }
}

impl MyoConfig {
    /// The defaults for an armband worn on `hand`, stamped with a session's `clock` (what the
    /// command line's `record --myo` and `run --source myo:` both open).
    pub fn worn(hand: Hand, clock: AcqClock) -> Self {
        MyoConfig {
            hand,
            clock,
            ..MyoConfig::default()
        }
    }
}

/// What the driver counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MyoStats {
    /// EMG notifications delivered.
    pub emg_notifications: u64,
    /// EMG samples delivered (2 per notification).
    pub emg_samples: u64,
    /// IMU notifications received and delivered as [`DeviceEvent::Imu`].
    pub imu_notifications: u64,
    /// IMU notifications whose value was not the 20 bytes of devices.md §1.5, skipped (also
    /// counted in `bad_packets`).
    pub bad_imu: u64,
    /// EMG notifications missing from the 0x2B -> 0x2E -> 0x31 -> 0x34 rotation (devices.md
    /// §5.1; a run of 4 or more in a row cannot be seen).
    pub suspected_lost: u64,
    /// Bad packets (headers, arrays, value lengths) skipped.
    pub bad_packets: u64,
    /// Bytes skipped to find the next good header.
    pub skipped_bytes: u64,
    /// Events that came while a response was awaited and were not for it (old sessions,
    /// unrelated events), dropped.
    pub stray: u64,
    /// Links lost while streaming.
    pub disconnects: u64,
    /// Links restored.
    pub reconnects: u64,
}

/// The link's state.
#[derive(Debug)]
enum Link {
    Streaming,
    /// Lost; `left` reconnection attempts remain; `why` for the final error.
    Lost {
        left: u32,
        why: String,
    },
    Stopped,
    Failed(String),
}

/// What one wait on the wire gave.
enum Wire {
    Packet(Packet, f64),
    Timeout,
    Gone(String),
}

/// A factory for the transport, to reopen a port that vanished (a re-enumerated dongle).
pub type Reopen = Box<dyn FnMut() -> Result<Box<dyn Transport>, AcquireError> + Send>;

/// The Myo driver (module docs).
pub struct MyoDriver {
    port: String,
    io: Option<Box<dyn Transport>>,
    reopen: Option<Reopen>,
    framer: Framer,
    cfg: MyoConfig,
    id: DeviceId,
    conn: u8,
    addr: Option<BdAddr>,
    firmware: Option<Firmware>,
    name: Option<String>,
    pending: VecDeque<DeviceEvent>,
    link: Link,
    stats: MyoStats,
    last_imu: Option<Imu>,
    last_char: Option<u8>,
    /// Notifications count as data (from `set_mode` on); before, they are an old
    /// session's leftovers.
    accept_stream: bool,
    /// When the last `set_mode` was sent: streaming (re)started then.
    stream_since: f64,
    buf: Vec<u8>,
}

impl std::fmt::Debug for MyoDriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MyoDriver")
            .field("port", &self.port)
            .field("id", &self.id)
            .field("addr", &self.addr)
            .field("firmware", &self.firmware)
            .field("link", &self.link)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Bytes read from the port at once.
const READ_CHUNK: usize = 4096;
/// The longest single read; longer waits are several reads (so a deadline is kept closely).
const READ_SLICE: Duration = Duration::from_millis(50);

impl MyoDriver {
    /// Opens the dongle's serial port at `path` and connects (module docs); the port is
    /// reopened on reconnection if it vanished.
    pub fn open(path: &str, cfg: MyoConfig) -> Result<Self, AcquireError> {
        let io: Box<dyn Transport> = Box::new(open_port(path)?);
        let p = path.to_string();
        let reopen: Reopen =
            Box::new(move || open_port(&p).map(|t| Box::new(t) as Box<dyn Transport>));
        Self::connect(io, path, Some(reopen), cfg)
    }

    /// Connects over a ready transport; `port` names it in errors, `reopen` (if any) makes a
    /// new one after the old one closed.
    pub fn connect(
        io: Box<dyn Transport>,
        port: &str,
        reopen: Option<Reopen>,
        cfg: MyoConfig,
    ) -> Result<Self, AcquireError> {
        let mut d = MyoDriver {
            port: port.to_string(),
            io: Some(io),
            reopen,
            framer: Framer::new(Direction::FromDongle, port),
            id: DeviceId {
                kind: DeviceKind::Myo,
                hand: cfg.hand,
                name: port.to_string(),
            },
            addr: cfg.address,
            cfg,
            conn: 0,
            firmware: None,
            name: None,
            pending: VecDeque::new(),
            link: Link::Streaming,
            stats: MyoStats::default(),
            last_imu: None,
            last_char: None,
            accept_stream: false,
            stream_since: 0.0,
            buf: vec![0; READ_CHUNK],
        };
        d.setup()?;
        Ok(d)
    }

    /// The armband's firmware version.
    pub fn firmware(&self) -> Option<Firmware> {
        self.firmware
    }

    /// The armband's address.
    pub fn address(&self) -> Option<BdAddr> {
        self.addr
    }

    /// The armband's advertised name (characteristic 0x0003), if it could be read.
    pub fn name(&self) -> Option<&str> {
        self.name.as_deref()
    }

    /// The counters so far.
    pub fn stats(&self) -> MyoStats {
        MyoStats {
            bad_packets: self.stats.bad_packets,
            skipped_bytes: self.framer.skipped_bytes(),
            ..self.stats
        }
    }

    /// The latest IMU notification.
    pub fn last_imu(&self) -> Option<Imu> {
        self.last_imu
    }

    fn timeout_err(&self, step: &str, waited: Duration) -> AcquireError {
        AcquireError::Timeout {
            what: format!("the BLED112 on {}", self.port),
            during: step.to_string(),
            waited_ms: waited.as_millis() as u64,
        }
    }

    fn write(&mut self, p: &Packet, step: &str) -> Result<(), Wire> {
        let Some(io) = self.io.as_mut() else {
            return Err(Wire::Gone("the port is closed".into()));
        };
        let bytes = p.encode();
        match io.write_all(&bytes).and_then(|()| io.flush()) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Err(Wire::Timeout),
            Err(e) => Err(Wire::Gone(format!("writing {step}: {e}"))),
        }
    }

    /// The next packet before `deadline`. The port is read at least once, so a zero
    /// timeout still takes what has arrived.
    fn read_packet(&mut self, deadline: Instant) -> Wire {
        let mut read_once = false;
        loop {
            match self.framer.next_packet() {
                Ok(Some(p)) => return Wire::Packet(p, self.cfg.clock.now_s()),
                Ok(None) => {}
                Err(_) => {
                    self.stats.bad_packets += 1;
                    continue;
                }
            }
            let now = Instant::now();
            if now >= deadline && read_once {
                return Wire::Timeout;
            }
            read_once = true;
            let Some(io) = self.io.as_mut() else {
                return Wire::Gone("the port is closed".into());
            };
            let slice = (deadline - now)
                .min(READ_SLICE)
                .max(Duration::from_millis(1));
            if let Err(e) = io.set_read_timeout(slice) {
                return Wire::Gone(format!("setting the read timeout: {e}"));
            }
            match io.read(&mut self.buf) {
                Ok(0) => return Wire::Gone("end of file (unplugged?)".into()),
                Ok(n) => {
                    if self.framer.push(&self.buf[..n]).is_err() {
                        // Cannot happen while packets are taken out after every read; if
                        // it did, the buffered bytes are useless.
                        self.framer.clear();
                        self.stats.bad_packets += 1;
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Wire::Gone(format!("reading: {e}")),
            }
        }
    }

    /// Handles an event that is not what a wait is for: streaming data becomes pending
    /// events while streaming, anything else is counted as stray. Returns true for the
    /// loss of our link.
    fn background(&mut self, ev: Event, t: f64, during_setup: bool) -> bool {
        match ev {
            Event::Disconnected { conn, .. } if !during_setup && conn == self.conn => true,
            Event::AttributeValue { handle, value, .. } if self.accept_stream => {
                if let Some(e) = self.on_value(handle, &value, t) {
                    self.pending.push_back(e);
                }
                false
            }
            _ => {
                self.stats.stray += 1;
                false
            }
        }
    }

    /// Waits for the response to `p` (same class and id), sending `p` first.
    fn command(&mut self, p: Packet, step: &str, setup: bool) -> Result<Packet, Wire> {
        self.write(&p, step)?;
        let deadline = Instant::now() + self.cfg.step_timeout;
        loop {
            match self.read_packet(deadline) {
                Wire::Packet(r, t) => {
                    if r.kind == Kind::Command {
                        if r.class == p.class && r.id == p.id {
                            return Ok(r);
                        }
                        self.stats.stray += 1;
                    } else if let Some(ev) = Event::decode(&r)
                        && self.background(ev, t, setup)
                    {
                        return Err(Wire::Gone("the armband disconnected".into()));
                    }
                }
                other => return Err(other),
            }
        }
    }

    /// Waits for an event `pick` accepts.
    fn wait_for<T>(
        &mut self,
        timeout: Duration,
        setup: bool,
        mut pick: impl FnMut(&Event) -> Option<T>,
    ) -> Result<T, Wire> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.read_packet(deadline) {
                Wire::Packet(r, t) => {
                    if r.kind == Kind::Command {
                        self.stats.stray += 1;
                        continue;
                    }
                    let Some(ev) = Event::decode(&r) else {
                        continue;
                    };
                    if let Some(v) = pick(&ev) {
                        return Ok(v);
                    }
                    if self.background(ev, t, setup) {
                        return Err(Wire::Gone("the armband disconnected".into()));
                    }
                }
                other => return Err(other),
            }
        }
    }

    fn wire_err(&self, w: Wire, step: &str, waited: Duration) -> AcquireError {
        match w {
            Wire::Timeout => self.timeout_err(step, waited),
            Wire::Gone(why) => AcquireError::Disconnected {
                what: format!("the BLED112 on {}", self.port),
                reason: format!("{why} while {step}"),
            },
            Wire::Packet(..) => unreachable!("a packet is not an error"),
        }
    }

    /// A command whose response's u16 at `at` must be 0.
    fn checked(&mut self, p: Packet, at: usize, step: &str) -> Result<Packet, AcquireError> {
        let command = bgapi::name(Kind::Command, p.class, p.id);
        let r = self
            .command(p, step, true)
            .map_err(|w| self.wire_err(w, step, self.cfg.step_timeout))?;
        let code = r.u16_at(at).unwrap_or(0xFFFF);
        if code != 0 {
            return Err(AcquireError::Device {
                what: format!("the BLED112 on {}", self.port),
                command: format!("{command} ({step})"),
                code,
                meaning: bgapi::error_meaning(code).into(),
            });
        }
        Ok(r)
    }

    fn device_err(&self, command: &str, code: u16) -> AcquireError {
        AcquireError::Device {
            what: format!("the Myo on {}", self.port),
            command: command.to_string(),
            code,
            meaning: bgapi::error_meaning(code).into(),
        }
    }

    /// Reads one attribute (devices.md §2.5: the value event, or a procedure_completed with
    /// the error).
    fn read_attr(&mut self, handle: u16, step: &str) -> Result<Vec<u8>, AcquireError> {
        let conn = self.conn;
        self.checked(cmd::read_by_handle(conn, handle), 1, step)?;
        let got = self
            .wait_for(self.cfg.step_timeout, true, |ev| match ev {
                Event::AttributeValue {
                    conn: c,
                    handle: h,
                    value_type: 0,
                    value,
                } if *c == conn && *h == handle => Some(Ok(value.clone())),
                Event::ProcedureCompleted {
                    conn: c,
                    result,
                    handle: h,
                } if *c == conn && *h == handle && *result != 0 => Some(Err(*result)),
                _ => None,
            })
            .map_err(|w| self.wire_err(w, step, self.cfg.step_timeout))?;
        got.map_err(|code| self.device_err(&format!("reading handle 0x{handle:04x}"), code))
    }

    /// Writes one attribute and waits for its procedure_completed.
    fn write_attr(
        &mut self,
        handle: u16,
        data: &[u8],
        step: &str,
        setup: bool,
    ) -> Result<(), AcquireError> {
        let conn = self.conn;
        let r = self
            .command(cmd::attribute_write(conn, handle, data), step, setup)
            .map_err(|w| self.wire_err(w, step, self.cfg.step_timeout))?;
        let code = r.u16_at(1).unwrap_or(0xFFFF);
        if code != 0 {
            return Err(self.device_err(&format!("writing handle 0x{handle:04x} ({step})"), code));
        }
        let result = self
            .wait_for(self.cfg.step_timeout, setup, |ev| match ev {
                Event::ProcedureCompleted {
                    conn: c,
                    result,
                    handle: h,
                } if *c == conn && *h == handle => Some(*result),
                _ => None,
            })
            .map_err(|w| self.wire_err(w, step, self.cfg.step_timeout))?;
        if result != 0 {
            return Err(self.device_err(&format!("writing handle 0x{handle:04x} ({step})"), result));
        }
        Ok(())
    }

    fn scan(&mut self) -> Result<BdAddr, AcquireError> {
        self.checked(
            cmd::discover(1),
            0,
            "starting discovery (gap_discover generic)",
        )?;
        let step = "scanning for a Myo (an advertisement of the Myo control service)";
        let addr = self
            .wait_for(self.cfg.scan_timeout, true, |ev| match ev {
                Event::ScanResponse { sender, data, .. } if gatt::advertises_myo(data) => {
                    Some(*sender)
                }
                _ => None,
            })
            .map_err(|w| self.wire_err(w, step, self.cfg.scan_timeout))?;
        self.command(
            cmd::end_procedure(),
            "ending discovery (gap_end_procedure)",
            true,
        )
        .map_err(|w| {
            self.wire_err(
                w,
                "ending discovery (gap_end_procedure)",
                self.cfg.step_timeout,
            )
        })?;
        Ok(addr)
    }

    /// The whole connection sequence (module docs).
    fn setup(&mut self) -> Result<(), AcquireError> {
        self.framer.clear();
        self.last_char = None;
        self.accept_stream = false;
        let t = self.cfg.step_timeout;
        let step = "ending any GAP procedure (gap_end_procedure)";
        self.command(cmd::end_procedure(), step, true)
            .map_err(|w| self.wire_err(w, step, t))?;
        for c in 0..3u8 {
            let step = format!("dropping connection {c} of an old session (connection_disconnect)");
            self.command(cmd::disconnect(c), &step, true)
                .map_err(|w| self.wire_err(w, &step, t))?;
        }
        let addr = match self.addr {
            Some(a) => a,
            None => self.scan()?,
        };
        self.addr = Some(addr);
        self.id.name = format!("{addr} on {}", self.port);
        let step = format!("connecting to {addr} (gap_connect_direct)");
        // devices.md §2.3: interval 6 x 1.25 ms, supervision timeout 64 x 10 ms, latency 0.
        let r = self.checked(cmd::connect_direct(addr, 0, 6, 6, 64, 0), 0, &step)?;
        self.conn = *r.payload.last().unwrap_or(&0);
        let conn = self.conn;
        let step = format!("connecting to {addr} (waiting for connection_status)");
        self.wait_for(t, true, |ev| match ev {
            Event::ConnectionStatus { conn: c, flags, .. }
                if *c == conn && flags & 0x05 == 0x05 =>
            {
                Some(())
            }
            _ => None,
        })
        .map_err(|w| self.wire_err(w, &step, t))?;

        let v = self.read_attr(gatt::FIRMWARE, "reading the firmware version (0x0017)")?;
        let fw = Firmware::decode(&v).ok_or_else(|| AcquireError::Protocol {
            what: format!("the Myo on {}", self.port),
            detail: format!(
                "firmware version (handle 0x0017) of {} bytes [{}], expected 8",
                v.len(),
                bgapi::hex(&v)
            ),
        })?;
        if fw.major == 0 {
            return Err(AcquireError::Unsupported {
                what: format!("the Myo {addr} on {}", self.port),
                message: format!(
                    "firmware {fw} is the legacy 0.x firmware; update the armband to firmware \
                     1.0 or later (Myo Connect's firmware update) and try again"
                ),
            });
        }
        self.firmware = Some(fw);
        self.name = self
            .read_attr(gatt::DEVICE_NAME, "reading the device name (0x0003)")
            .ok()
            .map(|v| String::from_utf8_lossy(&v).into_owned());
        let b = self.read_attr(gatt::BATTERY, "reading the battery level (0x0011)")?;
        if let [pct] = b[..] {
            self.pending.push_back(DeviceEvent::Battery(pct));
        }
        if self.cfg.imu {
            self.write_attr(gatt::IMU_CCCD, &[1, 0], "enabling IMU notifications", true)?;
        }
        for (i, h) in gatt::EMG_CCCD.iter().enumerate() {
            self.write_attr(
                *h,
                &[1, 0],
                &format!("enabling EmgData{i} notifications"),
                true,
            )?;
        }
        let mode = [
            gatt::command::SET_MODE,
            3,
            self.cfg.emg_mode.byte(),
            u8::from(self.cfg.imu),
            0,
        ];
        // The armband streams as soon as it takes this command.
        self.accept_stream = true;
        self.stream_since = self.cfg.clock.now_s();
        self.write_attr(
            gatt::COMMAND,
            &mode,
            "setting the EMG mode (set_mode)",
            true,
        )?;
        self.write_attr(
            gatt::COMMAND,
            &[gatt::command::SET_SLEEP_MODE, 1, 1],
            "setting never-sleep (set_sleep_mode)",
            true,
        )?;
        self.write_attr(
            gatt::BATTERY_CCCD,
            &[1, 0],
            "enabling battery notifications",
            true,
        )?;
        self.link = Link::Streaming;
        Ok(())
    }

    /// A notification's value, as an event (EMG, IMU, battery); malformed values are counted
    /// and skipped.
    fn on_value(&mut self, handle: u16, value: &[u8], t: f64) -> Option<DeviceEvent> {
        if let Some(ch) = gatt::emg_index(handle) {
            if value.len() != gatt::EMG_VALUE_LEN {
                self.stats.bad_packets += 1;
                return None;
            }
            if let Some(last) = self.last_char {
                let expected = (last + 1) % 4;
                self.stats.suspected_lost += u64::from((ch + 4 - expected) % 4);
            }
            self.last_char = Some(ch);
            let mut samples = Vec::with_capacity(2);
            for s in value.chunks_exact(MYO_CHANNELS) {
                let mut a = [0i8; MYO_CHANNELS];
                for (d, &b) in a.iter_mut().zip(s) {
                    *d = b as i8;
                }
                samples.push(a);
            }
            self.stats.emg_notifications += 1;
            self.stats.emg_samples += samples.len() as u64;
            return Some(DeviceEvent::Emg(EmgBatch {
                arrival_s: t,
                characteristic: ch,
                samples,
            }));
        }
        match handle {
            gatt::IMU => match Imu::decode(value, t) {
                Some(imu) => {
                    self.stats.imu_notifications += 1;
                    self.last_imu = Some(imu);
                    Some(DeviceEvent::Imu(imu))
                }
                None => {
                    self.stats.bad_imu += 1;
                    self.stats.bad_packets += 1;
                    None
                }
            },
            gatt::BATTERY => match value {
                [pct] => Some(DeviceEvent::Battery(*pct)),
                _ => {
                    self.stats.bad_packets += 1;
                    None
                }
            },
            _ => None,
        }
    }

    fn lose(&mut self, why: String) -> DeviceEvent {
        self.stats.disconnects += 1;
        self.link = Link::Lost {
            left: self.cfg.reconnect_tries,
            why: why.clone(),
        };
        self.last_char = None;
        DeviceEvent::Disconnected {
            at_s: self.cfg.clock.now_s(),
            reason: why,
        }
    }

    /// One reconnection attempt (bounded by the set-up's step timeouts).
    fn reconnect(&mut self) -> Result<Option<DeviceEvent>, AcquireError> {
        let Link::Lost { left, why } = &mut self.link else {
            return Ok(None);
        };
        if *left == 0 {
            let msg = format!(
                "lost ({why}) and not back after {} reconnection attempts",
                self.cfg.reconnect_tries
            );
            self.link = Link::Failed(msg.clone());
            return Err(AcquireError::Disconnected {
                what: self.id.to_string(),
                reason: msg,
            });
        }
        *left -= 1;
        let first = *left + 1 == self.cfg.reconnect_tries;
        if !first {
            std::thread::sleep(self.cfg.reconnect_pause);
        }
        if self.io.is_none() {
            let Some(reopen) = self.reopen.as_mut() else {
                let msg = format!("lost ({why}); the port cannot be reopened");
                self.link = Link::Failed(msg.clone());
                return Err(AcquireError::Disconnected {
                    what: self.id.to_string(),
                    reason: msg,
                });
            };
            match reopen() {
                Ok(io) => self.io = Some(io),
                Err(e) => {
                    if let Link::Lost { why, .. } = &mut self.link {
                        *why = format!("{why}; reopening: {e}");
                    }
                    return Ok(None);
                }
            }
        }
        match self.setup() {
            Ok(()) => {
                self.stats.reconnects += 1;
                // Stamped when the armband was told to stream again, so that every sample
                // after the gap arrives after this time.
                Ok(Some(DeviceEvent::Reconnected {
                    at_s: self.stream_since,
                }))
            }
            Err(e) => {
                if let AcquireError::Disconnected { .. } = e {
                    self.io = None;
                }
                if let AcquireError::Unsupported { .. } = e {
                    self.link = Link::Failed(e.to_string());
                    return Err(e);
                }
                self.link = match std::mem::replace(&mut self.link, Link::Streaming) {
                    Link::Lost { left, why } => Link::Lost {
                        left,
                        why: format!("{why}; reconnecting: {e}"),
                    },
                    other => other,
                };
                Ok(None)
            }
        }
    }
}

impl Device for MyoDriver {
    fn id(&self) -> &DeviceId {
        &self.id
    }

    fn streams_imu(&self) -> bool {
        self.cfg.imu
    }

    /// The next event. While the link is lost, each call makes one reconnection attempt,
    /// which may take longer than `timeout` (bounded by the set-up's step timeouts).
    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError> {
        if let Some(e) = self.pending.pop_front() {
            return Ok(Some(e));
        }
        match &self.link {
            Link::Streaming => {}
            Link::Lost { .. } => return self.reconnect(),
            Link::Stopped => {
                return Err(AcquireError::Disconnected {
                    what: self.id.to_string(),
                    reason: "stopped".into(),
                });
            }
            Link::Failed(msg) => {
                return Err(AcquireError::Disconnected {
                    what: self.id.to_string(),
                    reason: msg.clone(),
                });
            }
        }
        let deadline = Instant::now() + timeout;
        loop {
            match self.read_packet(deadline) {
                Wire::Timeout => return Ok(None),
                Wire::Gone(why) => {
                    self.io = None;
                    return Ok(Some(self.lose(format!("the port closed: {why}"))));
                }
                Wire::Packet(p, t) => {
                    let Some(ev) = Event::decode(&p) else {
                        self.stats.stray += 1;
                        continue;
                    };
                    match ev {
                        Event::AttributeValue { handle, value, .. } => {
                            if let Some(e) = self.on_value(handle, &value, t) {
                                return Ok(Some(e));
                            }
                        }
                        Event::Disconnected { conn, reason } if conn == self.conn => {
                            return Ok(Some(self.lose(format!(
                                "connection_disconnected, reason 0x{reason:04x} ({})",
                                bgapi::error_meaning(reason)
                            ))));
                        }
                        _ => self.stats.stray += 1,
                    }
                }
            }
        }
    }

    fn vibrate(&mut self, kind: Vibration) -> Result<(), AcquireError> {
        if !matches!(self.link, Link::Streaming) {
            return Ok(());
        }
        let k = match kind {
            Vibration::Short => 1,
            Vibration::Medium => 2,
            Vibration::Long => 3,
        };
        match self.write_attr(
            gatt::COMMAND,
            &[gatt::command::VIBRATE, 1, k],
            "vibrating",
            false,
        ) {
            Err(AcquireError::Disconnected { reason, .. }) => {
                let e = self.lose(reason);
                self.pending.push_back(e);
                Ok(())
            }
            other => other,
        }
    }

    fn stop(&mut self) -> Result<(), AcquireError> {
        if matches!(self.link, Link::Stopped) {
            return Ok(());
        }
        let was_streaming = matches!(self.link, Link::Streaming);
        self.link = Link::Stopped;
        if was_streaming && self.io.is_some() {
            // Best effort: a dongle that is gone cannot be told; the wait is bounded.
            let _ = self.command(
                cmd::disconnect(self.conn),
                "disconnecting (connection_disconnect)",
                false,
            );
        }
        self.pending.clear();
        Ok(())
    }
}

impl Drop for MyoDriver {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

#[cfg(test)]
mod imu_codec_tests {
    use super::*;

    /// devices.md §2.6: an IMU notification is `80 19 04 05 00 1C 00 01 14` + 20 bytes of ten
    /// little-endian int16 (§1.5: quaternion w,x,y,z / 16384, accelerometer x,y,z / 2048 g,
    /// gyroscope x,y,z / 16 deg/s).
    #[test]
    fn an_imu_notification_decodes_with_the_spec_scales() {
        let mut bytes = vec![0x80, 0x19, 0x04, 0x05, 0x00, 0x1C, 0x00, 0x01, 0x14];
        bytes.extend([
            0x00, 0x20, // w = 8192 -> 0.5
            0x00, 0xE0, // x = -8192 -> -0.5
            0x00, 0x40, // y = 16384 -> 1.0
            0x00, 0x00, // z = 0
            0x00, 0x08, // ax = 2048 -> 1 g
            0x00, 0xF0, // ay = -4096 -> -2 g
            0x00, 0x01, // az = 256 -> 0.125 g
            0x10, 0x00, // gx = 16 -> 1 deg/s
            0xE0, 0xFF, // gy = -32 -> -2 deg/s
            0xFF, 0x7F, // gz = 32767 -> 2047.9375 deg/s
        ]);
        let mut f = Framer::new(Direction::FromDongle, "test");
        f.push(&bytes).unwrap();
        let p = f.next_packet().unwrap().expect("one packet");
        let Some(Event::AttributeValue {
            handle,
            value_type,
            value,
            ..
        }) = Event::decode(&p)
        else {
            panic!("not an attribute value: {p:?}");
        };
        assert_eq!((handle, value_type), (gatt::IMU, 1));
        let imu = Imu::decode(&value, 2.5).unwrap();
        assert_eq!(imu.quat, [0.5, -0.5, 1.0, 0.0]);
        assert_eq!(imu.accel_g, [1.0, -2.0, 0.125]);
        assert_eq!(imu.gyro_dps, [1.0, -2.0, 2047.9375]);
        assert_eq!(imu.arrival_s, 2.5);
    }

    #[test]
    fn an_imu_value_of_another_length_is_refused() {
        for n in [0, 1, 19, 21, 40] {
            assert!(Imu::decode(&vec![0u8; n], 0.0).is_none(), "{n} bytes");
        }
        // The extremes of int16 stay finite and in the documented ranges.
        let v: Vec<u8> = [i16::MIN; 10]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let imu = Imu::decode(&v, 0.0).unwrap();
        assert_eq!(imu.quat[0], -2.0);
        assert_eq!(imu.accel_g[0], -16.0);
        assert_eq!(imu.gyro_dps[0], -2048.0);
    }
}
