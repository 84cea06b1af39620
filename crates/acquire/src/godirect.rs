//! The Vernier Go Direct hand dynamometer (GDX-HD) over USB HID: the "D2PIO" frame protocol
//! (devices.md §3).
//!
//! Layers, bottom up:
//! - [`ReportTransport`]: moves 64-byte HID reports. [`Hidraw`] is the Linux `/dev/hidrawN`
//!   implementation (plain reads and writes of reports through `std::fs`); the simulator
//!   (`crate::sim::godirect`) is another.
//! - [`Reassembler`]: input reports carry `[N][up to 63 frame bytes]`; frames longer than 63
//!   bytes span several reports and are put back together by their length byte (§3.1).
//! - [`GoDirect`]: the command/response exchange (INIT, GET_STATUS, GET_DEVICE_INFO,
//!   GET_SENSOR_INFO, SET_MEASUREMENT_PERIOD, START/STOP), with measurement frames that arrive in
//!   the middle of an exchange kept for later (§3.4), and the decoding of every measurement type
//!   into newtons. It implements [`Device`].
//!
//! Every wait has a deadline: a command that gets no reply within
//! [`GoDirectOptions::command_timeout`] is an [`AcquireError::Timeout`]; a frame with a wrong
//! length or an unknown type is an [`AcquireError::Protocol`] carrying its bytes.

use crate::{
    AcqClock, AcquireError, Device, DeviceEvent, DeviceId, DeviceKind, ForceBatch, Vibration,
};
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{Read, Write};
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use wristemg_core::Hand;

/// Size of a Go Direct HID report (devices.md §3.1).
pub const REPORT_LEN: usize = 64;
/// Frame bytes one report can carry after its count byte (§3.1).
pub const REPORT_PAYLOAD: usize = REPORT_LEN - 1;
/// Byte 0 of every command frame (§3.2).
pub const COMMAND_BYTE: u8 = 0x58;
/// Byte 0 of a measurement frame (§3.4).
pub const MEASUREMENT_BYTE: u8 = 0x20;
/// The GDX-HD force sensor's number (§3.6).
pub const FORCE_SENSOR: u8 = 1;

/// Command ids (devices.md §3.3).
#[allow(missing_docs)]
pub mod cmd {
    pub const GET_STATUS: u8 = 0x10;
    pub const START_MEASUREMENTS: u8 = 0x18;
    pub const STOP_MEASUREMENTS: u8 = 0x19;
    pub const INIT: u8 = 0x1A;
    pub const SET_MEASUREMENT_PERIOD: u8 = 0x1B;
    pub const GET_SENSOR_INFO: u8 = 0x50;
    pub const GET_SENSOR_AVAILABLE_MASK: u8 = 0x51;
    pub const DISCONNECT: u8 = 0x54;
    pub const GET_DEVICE_INFO: u8 = 0x55;
    pub const GET_DEFAULT_SENSORS_MASK: u8 = 0x56;
}

/// INIT's fixed parameter bytes (devices.md §3.3).
pub const INIT_PARAMS: [u8; 20] = [
    0xA5, 0x4A, 0x06, 0x49, 0x07, 0x48, 0x08, 0x47, 0x09, 0x46, 0x0A, 0x45, 0x0B, 0x44, 0x0C, 0x43,
    0x0D, 0x42, 0x0E, 0x41,
];

/// Exact reply frame lengths (devices.md §3.3: "Sizes must be exact").
pub mod reply_len {
    /// GET_STATUS.
    pub const STATUS: usize = 18;
    /// GET_DEVICE_INFO.
    pub const DEVICE_INFO: usize = 158;
    /// GET_SENSOR_INFO.
    pub const SENSOR_INFO: usize = 154;
    /// GET_SENSOR_AVAILABLE_MASK and GET_DEFAULT_SENSORS_MASK.
    pub const MASK: usize = 10;
}

/// Moves HID reports to and from a device. Reports are [`REPORT_LEN`] bytes, unnumbered.
pub trait ReportTransport: Send {
    /// The device's name for messages (a path such as `/dev/hidraw3`).
    fn name(&self) -> &str;
    /// Sends one output report: `report` is the 64 bytes `[N][frame bytes][zero padding]`.
    fn write_report(&mut self, report: &[u8; REPORT_LEN]) -> Result<(), AcquireError>;
    /// The next input report, waiting at most `timeout`; `Ok(None)` when none came in time.
    fn read_report(&mut self, timeout: Duration) -> Result<Option<[u8; REPORT_LEN]>, AcquireError>;
}

/// Checksum of a frame: the low 8 bits of the sum of all its bytes but byte 3 (§3.2).
pub fn checksum(frame: &[u8]) -> u8 {
    frame
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 3)
        .fold(0u8, |s, (_, &b)| s.wrapping_add(b))
}

/// Builds a command frame `[0x58][len][counter][checksum][cmd][params]` (§3.2).
pub fn command_frame(counter: u8, command: u8, params: &[u8]) -> Vec<u8> {
    let len = 5 + params.len();
    debug_assert!(len <= u8::MAX as usize, "command frames are short");
    let mut f = Vec::with_capacity(len);
    f.extend_from_slice(&[COMMAND_BYTE, len as u8, counter, 0, command]);
    f.extend_from_slice(params);
    f[3] = checksum(&f);
    f
}

/// Splits a frame into output reports of at most [`REPORT_PAYLOAD`] frame bytes each, every
/// report `[N][bytes][zero padding]` (§3.1).
pub fn frame_to_reports(frame: &[u8]) -> Vec<[u8; REPORT_LEN]> {
    frame
        .chunks(REPORT_PAYLOAD)
        .map(|c| {
            let mut r = [0u8; REPORT_LEN];
            r[0] = c.len() as u8;
            r[1..=c.len()].copy_from_slice(c);
            r
        })
        .collect()
}

/// Bytes as `20 0D 00 ...` for messages (at most 48 bytes shown).
pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::new();
    for (i, b) in bytes.iter().take(48).enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{b:02X}");
    }
    if bytes.len() > 48 {
        let _ = write!(s, " ... ({} bytes)", bytes.len());
    }
    s
}

fn protocol(what: &str, detail: String) -> AcquireError {
    AcquireError::Protocol {
        what: what.to_string(),
        detail,
    }
}

/// Puts frames back together from input reports (§3.1: the host collects report bytes until it
/// has frame byte 1 bytes).
#[derive(Debug, Default)]
pub struct Reassembler {
    buf: Vec<u8>,
}

/// The shortest frame: a header of 5 bytes (0x20/response byte, length, two ignored bytes, the
/// type or command id).
const MIN_FRAME: usize = 5;

impl Reassembler {
    /// An empty reassembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// True when a partial frame is waiting for more reports.
    pub fn is_partial(&self) -> bool {
        !self.buf.is_empty()
    }

    /// Adds one input report and returns the frames it completed. A count byte above 63 or a
    /// frame length below 5 is a protocol error (the buffer is then cleared).
    pub fn push(
        &mut self,
        what: &str,
        report: &[u8; REPORT_LEN],
    ) -> Result<Vec<Vec<u8>>, AcquireError> {
        let n = report[0] as usize;
        if n > REPORT_PAYLOAD {
            self.buf.clear();
            return Err(protocol(
                what,
                format!(
                    "input report byte 0 (frame byte count) is {n}, expected at most \
                     {REPORT_PAYLOAD}; report {}",
                    hex(report)
                ),
            ));
        }
        self.buf.extend_from_slice(&report[1..=n]);
        let mut out = Vec::new();
        while self.buf.len() >= 2 {
            let len = self.buf[1] as usize;
            if len < MIN_FRAME {
                let bad = hex(&self.buf);
                self.buf.clear();
                return Err(protocol(
                    what,
                    format!(
                        "frame byte 1 (total length) is {len}, expected at least {MIN_FRAME}; \
                         bytes {bad}"
                    ),
                ));
            }
            if self.buf.len() < len {
                break;
            }
            out.push(self.buf.drain(..len).collect());
        }
        Ok(out)
    }
}

/// A decoded measurement frame: values of the enabled sensors, sample-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// The measurement type byte (0x06 ... 0x0B).
    pub kind: u8,
    /// Sensor numbers of the columns, ascending.
    pub sensors: Vec<u8>,
    /// `samples x sensors.len()` values, sample-major, in engineering units (§3.4).
    pub values: Vec<f64>,
}

impl Measurement {
    /// The values of one sensor, in time order (empty when it is not in the frame).
    pub fn sensor_values(&self, sensor: u8) -> Vec<f64> {
        let k = self.sensors.len();
        match self.sensors.iter().position(|&s| s == sensor) {
            Some(c) if k > 0 => self.values.iter().skip(c).step_by(k).copied().collect(),
            _ => Vec::new(),
        }
    }
}

fn sensors_of_mask(mask: u32) -> Vec<u8> {
    (0..32u8).filter(|b| mask & (1u32 << b) != 0).collect()
}

/// Decodes a measurement frame (byte 0 = 0x20, §3.4). Returns `Ok(None)` for the informational
/// types 0x0C START_TIME, 0x0D DROPPED and 0x0E PERIOD, which hosts ignore. A wrong length or
/// an unknown type is a protocol error naming the byte and what was expected.
pub fn decode_measurement(what: &str, f: &[u8]) -> Result<Option<Measurement>, AcquireError> {
    let bad = |detail: String| protocol(what, format!("measurement frame {}: {detail}", hex(f)));
    if f.len() < MIN_FRAME || f[0] != MEASUREMENT_BYTE || f[1] as usize != f.len() {
        return Err(bad(format!(
            "expected byte 0 = 0x20 and byte 1 = the frame length {}",
            f.len()
        )));
    }
    let kind = f[4];
    // (mask or sensor, count, offset of the first value, value is float)
    let (sensors, count, start, real) = match kind {
        0x06 | 0x07 => {
            let (mask, count_at, start) = if kind == 0x06 {
                if f.len() < 9 {
                    return Err(bad("NORMAL_REAL32 needs at least 9 bytes".into()));
                }
                (u16::from_le_bytes([f[5], f[6]]) as u32, 7, 9)
            } else {
                if f.len() < 11 {
                    return Err(bad("WIDE_REAL32 needs at least 11 bytes".into()));
                }
                (u32::from_le_bytes([f[5], f[6], f[7], f[8]]), 9, 11)
            };
            (sensors_of_mask(mask), f[count_at] as usize, start, true)
        }
        0x08..=0x0B => {
            if f.len() < 8 {
                return Err(bad(
                    "single-sensor measurements need at least 8 bytes".into()
                ));
            }
            (vec![f[6]], f[7] as usize, 8, kind == 0x08 || kind == 0x0A)
        }
        0x0C..=0x0E => return Ok(None),
        other => {
            return Err(bad(format!(
                "byte 4 (measurement type) is 0x{other:02X}, expected 0x06..=0x0E"
            )));
        }
    };
    let expected = start + 4 * count * sensors.len();
    if f.len() != expected {
        return Err(bad(format!(
            "length {} does not match {count} value(s) x {} sensor(s): expected {expected} bytes",
            f.len(),
            sensors.len()
        )));
    }
    let values = f[start..]
        .chunks_exact(4)
        .map(|c| {
            let b = [c[0], c[1], c[2], c[3]];
            if real {
                f32::from_le_bytes(b) as f64
            } else {
                i32::from_le_bytes(b) as f64
            }
        })
        .collect();
    Ok(Some(Measurement {
        kind,
        sensors,
        values,
    }))
}

/// GET_STATUS reply (§3.3).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// Status bit mask (0x01 command not recognised, 0x02 ignored, 0x04 ADC uncalibrated).
    pub status: u8,
    /// Main firmware version `major.minor.build`.
    pub master_fw: (u8, u8, u16),
    /// Battery level, percent.
    pub battery_percent: u8,
    /// Charger state (0 idle, 1 charging, 2 complete, 3 error).
    pub charger: u8,
}

/// GET_DEVICE_INFO reply (§3.3), the text fields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Order code, e.g. `GDX-HD`.
    pub order_code: String,
    /// Serial number.
    pub serial: String,
    /// Device name, e.g. `GDX-HD 151000C1`.
    pub name: String,
    /// Description.
    pub description: String,
}

/// GET_SENSOR_INFO reply (§3.3), the fields the driver uses.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInfo {
    /// Sensor number.
    pub number: u8,
    /// Sensor id; 0 means no such sensor.
    pub sensor_id: u32,
    /// Description, e.g. `Force`.
    pub description: String,
    /// Units, e.g. `N`.
    pub units: String,
    /// Shortest period, µs.
    pub min_period_us: u32,
    /// Typical period, µs.
    pub typical_period_us: u32,
}

fn text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).trim().to_string()
}

/// Options of the driver.
#[derive(Debug, Clone)]
pub struct GoDirectOptions {
    /// Longest wait for a command's reply.
    pub command_timeout: Duration,
    /// The forearm whose hand grips the dynamometer (for the [`DeviceId`]).
    pub hand: Hand,
}

impl Default for GoDirectOptions {
    fn default() -> Self {
        Self {
            command_timeout: Duration::from_secs(2),
            hand: Hand::Unknown,
        }
    }
}

/// A Go Direct dynamometer driven through a [`ReportTransport`].
pub struct GoDirect<T: ReportTransport> {
    t: T,
    id: DeviceId,
    clock: AcqClock,
    opts: GoDirectOptions,
    counter: u8,
    reasm: Reassembler,
    /// Measurement frames that arrived during a command exchange, with their arrival times.
    pending: VecDeque<DeviceEvent>,
    period_s: f64,
    streaming: bool,
    stopped: bool,
    status: Option<Status>,
    info: Option<DeviceInfo>,
    force: Option<SensorInfo>,
}

impl<T: ReportTransport> std::fmt::Debug for GoDirect<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GoDirect")
            .field("id", &self.id)
            .field("period_s", &self.period_s)
            .field("streaming", &self.streaming)
            .field("info", &self.info)
            .finish_non_exhaustive()
    }
}

impl<T: ReportTransport> GoDirect<T> {
    /// Opens the device as godirect-py does (§3.5): INIT, GET_STATUS, GET_DEVICE_INFO, then
    /// GET_SENSOR_INFO of the force sensor (number 1, §3.6), which must exist.
    pub fn open(t: T, clock: AcqClock, opts: GoDirectOptions) -> Result<Self, AcquireError> {
        let name = t.name().to_string();
        let mut d = GoDirect {
            t,
            id: DeviceId {
                kind: DeviceKind::GoDirect,
                hand: opts.hand,
                name,
            },
            clock,
            opts,
            counter: 0xFF,
            reasm: Reassembler::new(),
            pending: VecDeque::new(),
            period_s: 0.01,
            streaming: false,
            stopped: false,
            status: None,
            info: None,
            force: None,
        };
        d.init()?;
        let st = d.get_status()?;
        d.pending
            .push_back(DeviceEvent::Battery(st.battery_percent));
        d.status = Some(st);
        let info = d.get_device_info()?;
        if !info.name.is_empty() {
            d.id.name = format!("{} ({})", info.name, d.t.name());
        }
        d.info = Some(info);
        let s = d.get_sensor_info(FORCE_SENSOR)?;
        if s.sensor_id == 0 {
            return Err(protocol(
                d.t.name(),
                "GET_SENSOR_INFO(1) reports no sensor 1 (sensor_id 0): expected the GDX-HD \
                 force sensor (devices.md §3.6); is this a hand dynamometer?"
                    .into(),
            ));
        }
        d.force = Some(s);
        Ok(d)
    }

    /// The status read at open.
    pub fn status(&self) -> Option<&Status> {
        self.status.as_ref()
    }

    /// The device information read at open.
    pub fn device_info(&self) -> Option<&DeviceInfo> {
        self.info.as_ref()
    }

    /// The force sensor's information read at open.
    pub fn force_sensor(&self) -> Option<&SensorInfo> {
        self.force.as_ref()
    }

    /// Sends a command and waits for its reply (matched on the echoed command id, byte 4, and
    /// counter, byte 5, as godirect-js does, §3.2). Measurement frames that arrive meanwhile are
    /// decoded and kept for [`Device::next_event`]. Returns the whole reply frame.
    pub fn command(&mut self, command: u8, params: &[u8]) -> Result<Vec<u8>, AcquireError> {
        // Pre-decrement as godirect-py and godirect-js do: INIT goes out with 0xFE (§3.2).
        if command == cmd::INIT {
            self.counter = 0xFF;
        }
        self.counter = self.counter.wrapping_sub(1);
        let counter = self.counter;
        let frame = command_frame(counter, command, params);
        for r in frame_to_reports(&frame) {
            self.t.write_report(&r)?;
        }
        let deadline = Instant::now() + self.opts.command_timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(AcquireError::Timeout {
                    what: self.t.name().to_string(),
                    during: format!(
                        "waiting for the reply to command 0x{command:02X}; check that the \
                         device is a Go Direct sensor and is switched on"
                    ),
                    waited_ms: self.opts.command_timeout.as_millis() as u64,
                });
            }
            let Some(report) = self.t.read_report(deadline - now)? else {
                continue;
            };
            let name = self.t.name().to_string();
            for f in self.reasm.push(&name, &report)? {
                if f[0] == MEASUREMENT_BYTE {
                    self.queue_measurement(&f)?;
                    continue;
                }
                if f.len() < 6 {
                    return Err(protocol(
                        &name,
                        format!(
                            "reply frame {} to command 0x{command:02X}: expected at least 6 \
                             bytes (byte 4 command id, byte 5 counter)",
                            hex(&f)
                        ),
                    ));
                }
                if f[4] == command && f[5] == counter {
                    return Ok(f);
                }
                // A stale reply to an earlier command that timed out: not ours, skipped.
            }
        }
    }

    fn queue_measurement(&mut self, f: &[u8]) -> Result<(), AcquireError> {
        let arrival_s = self.clock.now_s();
        if let Some(m) = decode_measurement(self.t.name(), f)? {
            let newtons: Vec<f32> = m
                .sensor_values(FORCE_SENSOR)
                .into_iter()
                .map(|v| v as f32)
                .collect();
            if !newtons.is_empty() {
                self.pending.push_back(DeviceEvent::Force(ForceBatch {
                    arrival_s,
                    newtons,
                    period_s: self.period_s,
                }));
            }
        }
        Ok(())
    }

    fn expect_len(&self, f: &[u8], command: &str, len: usize) -> Result<(), AcquireError> {
        if f.len() != len {
            return Err(protocol(
                self.t.name(),
                format!(
                    "reply to {command} is {} bytes, expected exactly {len} (devices.md §3.3); \
                     bytes {}",
                    f.len(),
                    hex(f)
                ),
            ));
        }
        Ok(())
    }

    /// INIT (§3.3): resets the device's state and the rolling counter.
    pub fn init(&mut self) -> Result<(), AcquireError> {
        self.command(cmd::INIT, &INIT_PARAMS).map(|_| ())
    }

    /// GET_STATUS (§3.3).
    pub fn get_status(&mut self) -> Result<Status, AcquireError> {
        let f = self.command(cmd::GET_STATUS, &[])?;
        self.expect_len(&f, "GET_STATUS", reply_len::STATUS)?;
        let p = &f[6..];
        Ok(Status {
            status: p[0],
            master_fw: (p[2], p[3], u16::from_le_bytes([p[4], p[5]])),
            battery_percent: p[10],
            charger: p[11],
        })
    }

    /// GET_DEVICE_INFO (§3.3).
    pub fn get_device_info(&mut self) -> Result<DeviceInfo, AcquireError> {
        let f = self.command(cmd::GET_DEVICE_INFO, &[])?;
        self.expect_len(&f, "GET_DEVICE_INFO", reply_len::DEVICE_INFO)?;
        let p = &f[6..];
        // order code [16], serial [16], name [32], 24 bytes of numbers, NV size u32,
        // description [64] (§3.3): 16+16+32+2+2+1+1+1+1+2+1+1+2+6+4 = 88, then 64.
        Ok(DeviceInfo {
            order_code: text(&p[0..16]),
            serial: text(&p[16..32]),
            name: text(&p[32..64]),
            description: text(&p[88..152]),
        })
    }

    /// GET_SENSOR_INFO of sensor `n` (§3.3).
    pub fn get_sensor_info(&mut self, n: u8) -> Result<SensorInfo, AcquireError> {
        let f = self.command(cmd::GET_SENSOR_INFO, &[n])?;
        self.expect_len(&f, "GET_SENSOR_INFO", reply_len::SENSOR_INFO)?;
        let p = &f[6..];
        let u32_at = |i: usize| u32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]]);
        // number, spare, id u32 (2..6), numeric type, sampling mode, description [60] (8..68),
        // units [32] (68..100), uncertainty, min, max f64 (100..124), min period u32 (124),
        // max period u64 (128), typical period u32 (136), granularity u32, exclusion u32.
        Ok(SensorInfo {
            number: p[0],
            sensor_id: u32_at(2),
            description: text(&p[8..68]),
            units: text(&p[68..100]),
            min_period_us: u32_at(124),
            typical_period_us: u32_at(136),
        })
    }

    /// SET_MEASUREMENT_PERIOD in µs (§3.3: `FF`, spare, u64 period). Refuses a period below the
    /// force sensor's minimum.
    pub fn set_period_us(&mut self, period_us: u32) -> Result<(), AcquireError> {
        let min = self.force.as_ref().map_or(1, |s| s.min_period_us.max(1));
        if period_us < min {
            return Err(protocol(
                self.t.name(),
                format!("period {period_us} µs is below the sensor's minimum of {min} µs"),
            ));
        }
        let mut p = vec![0xFF, 0x00];
        p.extend_from_slice(&(period_us as u64).to_le_bytes());
        self.command(cmd::SET_MEASUREMENT_PERIOD, &p)?;
        self.period_s = period_us as f64 * 1e-6;
        Ok(())
    }

    /// START_MEASUREMENTS of the force sensor (§3.3); the reply's payload byte 0 must be 0.
    pub fn start(&mut self) -> Result<(), AcquireError> {
        let mut p = vec![0xFF, 0x01];
        p.extend_from_slice(&(1u32 << FORCE_SENSOR).to_le_bytes());
        p.extend_from_slice(&0i64.to_le_bytes());
        let f = self.command(cmd::START_MEASUREMENTS, &p)?;
        if f.len() < 7 || f[6] != 0 {
            return Err(AcquireError::Device {
                what: self.t.name().to_string(),
                command: "START_MEASUREMENTS".into(),
                code: f.get(6).copied().unwrap_or(0xFF) as u16,
                meaning: "the device refused to start (reply payload byte 0 is not 0)".into(),
            });
        }
        self.streaming = true;
        self.stopped = false;
        Ok(())
    }

    /// STOP_MEASUREMENTS (§3.3).
    pub fn stop_measurements(&mut self) -> Result<(), AcquireError> {
        let mut p = vec![0xFF, 0x00];
        p.extend_from_slice(&u32::MAX.to_le_bytes());
        self.command(cmd::STOP_MEASUREMENTS, &p)?;
        self.streaming = false;
        Ok(())
    }

    /// Waits for the next force batch at most `timeout`, as godirect-py's `read()` (§3.5);
    /// silence is an [`AcquireError::Timeout`].
    pub fn read_force(&mut self, timeout: Duration) -> Result<ForceBatch, AcquireError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next_event(left)? {
                Some(DeviceEvent::Force(b)) => return Ok(b),
                Some(_) => {}
                None if left.is_zero() => {
                    return Err(AcquireError::Timeout {
                        what: self.t.name().to_string(),
                        during: "waiting for a force measurement".into(),
                        waited_ms: timeout.as_millis() as u64,
                    });
                }
                None => {}
            }
        }
    }
}

impl<T: ReportTransport> Device for GoDirect<T> {
    fn id(&self) -> &DeviceId {
        &self.id
    }

    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(e) = self.pending.pop_front() {
                return Ok(Some(e));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(report) = self.t.read_report(left)? else {
                return Ok(None);
            };
            let name = self.t.name().to_string();
            for f in self.reasm.push(&name, &report)? {
                if f[0] == MEASUREMENT_BYTE {
                    self.queue_measurement(&f)?;
                }
                // Other frames outside an exchange are late replies: skipped.
            }
            if self.pending.is_empty() && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn vibrate(&mut self, _kind: Vibration) -> Result<(), AcquireError> {
        Ok(())
    }

    fn stop(&mut self) -> Result<(), AcquireError> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        if self.streaming {
            self.stop_measurements()?;
        }
        self.command(cmd::DISCONNECT, &[]).map(|_| ())
    }
}

/// A Linux `/dev/hidrawN` node as a [`ReportTransport`]: reports are read and written with
/// plain file I/O (no HID library is needed for hidraw). Reads happen on a helper thread that
/// hands reports over a channel, because a `std::fs::File` read cannot time out; the thread
/// ends at the next report or error after the transport is dropped.
#[derive(Debug)]
pub struct Hidraw {
    name: String,
    file: std::fs::File,
    rx: mpsc::Receiver<Result<[u8; REPORT_LEN], std::io::Error>>,
}

impl Hidraw {
    /// Opens a hidraw node for reading and writing. A permission error says to check the udev
    /// rule (devices.md §3.1).
    pub fn open(path: &Path) -> Result<Self, AcquireError> {
        let name = path.display().to_string();
        let open_err = |e: std::io::Error| {
            let hint = match e.kind() {
                std::io::ErrorKind::PermissionDenied => {
                    "permission denied: add a udev rule for VID 08f7 with SUBSYSTEM==\"hidraw\", \
                     MODE=\"0666\" (devices.md §3.1), or run as a user in the device's group"
                }
                std::io::ErrorKind::NotFound => {
                    "no such device: is the dynamometer plugged in? (ls /dev/hidraw*)"
                }
                _ => "check the path and that no other program holds the device",
            };
            AcquireError::Open {
                what: name.clone(),
                message: format!("{e}; {hint}"),
            }
        };
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(open_err)?;
        let mut reader = file.try_clone().map_err(open_err)?;
        let (tx, rx) = mpsc::sync_channel(256);
        std::thread::Builder::new()
            .name(format!("hidraw {name}"))
            .spawn(move || {
                loop {
                    let mut buf = [0u8; REPORT_LEN];
                    let r = reader.read(&mut buf).and_then(|n| {
                        if n == 0 {
                            Err(std::io::Error::new(
                                std::io::ErrorKind::UnexpectedEof,
                                "the device was removed",
                            ))
                        } else {
                            Ok(buf)
                        }
                    });
                    let end = r.is_err();
                    if tx.send(r).is_err() || end {
                        return;
                    }
                }
            })
            .map_err(open_err)?;
        Ok(Hidraw { name, file, rx })
    }
}

impl ReportTransport for Hidraw {
    fn name(&self) -> &str {
        &self.name
    }

    fn write_report(&mut self, report: &[u8; REPORT_LEN]) -> Result<(), AcquireError> {
        // hidraw wants the report number first; Go Direct reports are unnumbered (id 0, §3.1).
        let mut buf = [0u8; REPORT_LEN + 1];
        buf[1..].copy_from_slice(report);
        self.file
            .write_all(&buf)
            .map_err(|source| AcquireError::Io {
                what: self.name.clone(),
                source,
            })
    }

    fn read_report(&mut self, timeout: Duration) -> Result<Option<[u8; REPORT_LEN]>, AcquireError> {
        match self.rx.recv_timeout(timeout) {
            Ok(Ok(r)) => Ok(Some(r)),
            Ok(Err(source)) => Err(AcquireError::Io {
                what: self.name.clone(),
                source,
            }),
            Err(mpsc::RecvTimeoutError::Timeout) => Ok(None),
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(AcquireError::Disconnected {
                what: self.name.clone(),
                reason: "the reader thread ended".into(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// devices.md §3.4's worked bytes: one force value of 123.5 N at counter 0.
    const WORKED: [u8; 13] = [
        0x20, 0x0D, 0x00, 0x6F, 0x06, 0x02, 0x00, 0x01, 0x00, 0x00, 0x00, 0xF7, 0x42,
    ];

    #[test]
    fn worked_measurement_bytes_decode_to_123_5_newtons() {
        let m = decode_measurement("t", &WORKED).unwrap().unwrap();
        assert_eq!(m.sensors, vec![1]);
        assert_eq!(m.sensor_values(FORCE_SENSOR), vec![123.5]);
        // The worked frame's byte 3 is our checksum rule applied to it.
        assert_eq!(checksum(&WORKED), 0x6F);
    }

    #[test]
    fn init_frame_matches_the_cross_checked_bytes() {
        // devices.md §3.2: INIT goes out as `58 19 FE 3F 1A A5 ...`.
        let f = command_frame(0xFE, cmd::INIT, &INIT_PARAMS);
        assert_eq!(&f[..6], &[0x58, 0x19, 0xFE, 0x3F, 0x1A, 0xA5]);
        assert_eq!(f.len(), 0x19);
    }

    #[test]
    fn wrong_length_and_unknown_type_are_protocol_errors() {
        let mut short = WORKED.to_vec();
        short.pop();
        short[1] = 12;
        let e = decode_measurement("dev", &short).unwrap_err().to_string();
        assert!(e.contains("expected 13 bytes"), "{e}");
        let mut unknown = WORKED;
        unknown[4] = 0x42;
        let e = decode_measurement("dev", &unknown).unwrap_err().to_string();
        assert!(e.contains("byte 4 (measurement type) is 0x42"), "{e}");
        assert!(
            decode_measurement("dev", &[0x20, 0x05, 0, 0, 0x0D])
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn other_measurement_types_decode() {
        // 0x07 WIDE_REAL32 with sensors 1 and 2, two samples.
        let mut f = vec![0x20, 0, 0, 0, 0x07, 0x06, 0, 0, 0, 2, 0];
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            f.extend_from_slice(&v.to_le_bytes());
        }
        f[1] = f.len() as u8;
        let m = decode_measurement("t", &f).unwrap().unwrap();
        assert_eq!(m.sensor_values(1), vec![1.0, 3.0]);
        assert_eq!(m.sensor_values(2), vec![2.0, 4.0]);
        // 0x09 single-channel int32.
        let mut g = vec![0x20, 12, 0, 0, 0x09, 0, 1, 1];
        g.extend_from_slice(&(-7i32).to_le_bytes());
        let m = decode_measurement("t", &g).unwrap().unwrap();
        assert_eq!(m.sensor_values(1), vec![-7.0]);
    }

    #[test]
    fn frames_are_reassembled_across_reports() {
        let mut frame = vec![0x00u8, 158, 0, 0, cmd::GET_DEVICE_INFO, 0xFD];
        frame.resize(158, 0x41);
        let reports = frame_to_reports(&frame);
        assert_eq!(reports.len(), 3);
        let mut r = Reassembler::new();
        assert!(r.push("t", &reports[0]).unwrap().is_empty());
        assert!(r.push("t", &reports[1]).unwrap().is_empty());
        assert_eq!(r.push("t", &reports[2]).unwrap(), vec![frame]);
        let mut bad = [0u8; REPORT_LEN];
        bad[0] = 64;
        assert!(
            r.push("t", &bad)
                .unwrap_err()
                .to_string()
                .contains("byte 0")
        );
    }
}
