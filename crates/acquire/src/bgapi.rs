//! The BGAPI v1 ("Bluetooth Smart" stack) packet codec the BLED112 dongle speaks over its
//! USB CDC serial port (devices.md §2).
//!
//! A packet is a 4-byte header and a payload (devices.md §2.2): byte 0 holds the message type
//! (bit 7: 0 command/response, 1 event), the technology (bits 6..3, 0 for Bluetooth Smart)
//! and the payload length's high 3 bits; byte 1 the length's low 8 bits (so at most 2047);
//! byte 2 the class, byte 3 the command or event id. There is no checksum.
//!
//! [`Framer`] turns a byte stream into packets: it reassembles packets split across reads,
//! splits reads that hold several, and checks every header before it buffers the payload
//! (the technology bits, the class, and the length of every message of the Myo flow whose
//! length is known: devices.md §2.3). A bad header is an [`AcquireError::Protocol`] naming its
//! bytes; the framer then drops the first byte and looks for the next header, so one
//! corrupted packet costs one error, not the stream.
//!
//! Written by hand: no maintained Rust crate implements BGAPI v1 (the bglib sources of
//! devices.md are Python, C and C#), and the Myo flow needs only the dozen messages below.

use crate::AcquireError;
use std::collections::VecDeque;
use std::fmt;

/// Header bytes of every packet.
pub const HEADER_LEN: usize = 4;
/// The largest payload the 11-bit length field can give (devices.md §2.2).
pub const MAX_PAYLOAD: usize = 0x7FF;

/// Class ids of BGAPI v1 (devices.md §2.3 uses 0, 3, 4 and 6; the others exist on the
/// BLED112 and are passed through).
pub mod class {
    /// System.
    pub const SYSTEM: u8 = 0;
    /// Connection.
    pub const CONNECTION: u8 = 3;
    /// Attribute client (GATT client).
    pub const ATTCLIENT: u8 = 4;
    /// GAP.
    pub const GAP: u8 = 6;
    /// The highest class id of the BLE stack (9: DFU).
    pub const MAX: u8 = 9;
}

/// Which way a byte stream flows: the length table of a command differs from that of its
/// response, and both share byte 0 = 0x00.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Host to dongle: commands.
    ToDongle,
    /// Dongle to host: responses and events.
    FromDongle,
}

/// Command/response or event (byte 0, bit 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A command (host to dongle) or its response (dongle to host).
    Command,
    /// An event (dongle to host).
    Event,
}

/// One BGAPI packet.
#[derive(Clone, PartialEq, Eq)]
pub struct Packet {
    /// Command/response or event.
    pub kind: Kind,
    /// Class id.
    pub class: u8,
    /// Command or event id.
    pub id: u8,
    /// The payload (at most [`MAX_PAYLOAD`] bytes).
    pub payload: Vec<u8>,
}

impl fmt::Debug for Packet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({},{}) [{}]",
            match self.kind {
                Kind::Command => "cmd/rsp",
                Kind::Event => "evt",
            },
            self.class,
            self.id,
            hex(&self.payload)
        )
    }
}

/// Bytes as `00 1a ff` (for error messages).
pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 3);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        s.push_str(&format!("{b:02x}"));
    }
    s
}

impl Packet {
    /// A command (or, from a simulator, a response).
    pub fn command(class: u8, id: u8, payload: Vec<u8>) -> Self {
        Packet {
            kind: Kind::Command,
            class,
            id,
            payload,
        }
    }

    /// An event.
    pub fn event(class: u8, id: u8, payload: Vec<u8>) -> Self {
        Packet {
            kind: Kind::Event,
            class,
            id,
            payload,
        }
    }

    /// The packet's bytes.
    ///
    /// # Panics
    /// If the payload is longer than [`MAX_PAYLOAD`] (the builders here never make one).
    pub fn encode(&self) -> Vec<u8> {
        assert!(self.payload.len() <= MAX_PAYLOAD, "BGAPI payload too long");
        let len = self.payload.len();
        let b0 = match self.kind {
            Kind::Command => 0x00,
            Kind::Event => 0x80,
        } | ((len >> 8) as u8 & 0x07);
        let mut out = Vec::with_capacity(HEADER_LEN + len);
        out.extend_from_slice(&[b0, (len & 0xFF) as u8, self.class, self.id]);
        out.extend_from_slice(&self.payload);
        out
    }

    /// True for this kind, class and id.
    pub fn is(&self, kind: Kind, class: u8, id: u8) -> bool {
        self.kind == kind && self.class == class && self.id == id
    }

    /// The u16 at payload offset `at`, if the payload is long enough.
    pub fn u16_at(&self, at: usize) -> Option<u16> {
        Some(u16::from_le_bytes([
            *self.payload.get(at)?,
            *self.payload.get(at + 1)?,
        ]))
    }
}

/// The payload layout of a message: `fixed` bytes, then (if `array`) a uint8array whose
/// length byte is at offset `fixed` (devices.md §2.2 "uint8array").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Bytes before the array (or all of them).
    pub fixed: usize,
    /// Whether a uint8array follows.
    pub array: bool,
}

const fn fixed(n: usize) -> Option<Layout> {
    Some(Layout {
        fixed: n,
        array: false,
    })
}

const fn with_array(n: usize) -> Option<Layout> {
    Some(Layout {
        fixed: n,
        array: true,
    })
}

/// The layout of a known message (devices.md §2.3), or `None` for a message this codec does
/// not know (the framer rejects those).
pub fn layout(dir: Direction, kind: Kind, class: u8, id: u8) -> Option<Layout> {
    use Direction::*;
    use Kind::*;
    match (dir, kind, class, id) {
        // Host to dongle.
        (ToDongle, Event, _, _) => None,
        (ToDongle, Command, 0, 0) => fixed(1), // system_reset
        (ToDongle, Command, 0, 1) => fixed(0), // system_hello
        (ToDongle, Command, 0, 8) => fixed(0), // system_get_info
        (ToDongle, Command, 3, 0) => fixed(1), // connection_disconnect
        (ToDongle, Command, 3, 7) => fixed(1), // connection_get_status
        (ToDongle, Command, 4, 1) => with_array(5), // read_by_group_type
        (ToDongle, Command, 4, 3) => fixed(5), // find_information
        (ToDongle, Command, 4, 4) => fixed(3), // read_by_handle
        (ToDongle, Command, 4, 5 | 6) => with_array(3), // attribute_write, write_command
        (ToDongle, Command, 4, 7) => fixed(1), // indicate_confirm
        (ToDongle, Command, 6, 1) => fixed(2), // gap_set_mode
        (ToDongle, Command, 6, 2) => fixed(1), // gap_discover
        (ToDongle, Command, 6, 3) => fixed(15), // gap_connect_direct
        (ToDongle, Command, 6, 4) => fixed(0), // gap_end_procedure
        (ToDongle, Command, 6, 7) => fixed(5), // gap_set_scan_parameters
        // Dongle to host: responses.
        (FromDongle, Command, 0, 1) => fixed(0),
        (FromDongle, Command, 0, 8) => fixed(12),
        (FromDongle, Command, 3, 0) => fixed(3),
        (FromDongle, Command, 3, 7) => fixed(1),
        (FromDongle, Command, 4, 1 | 3 | 4 | 5 | 6) => fixed(3),
        (FromDongle, Command, 4, 7) => fixed(2),
        (FromDongle, Command, 6, 1 | 2 | 4 | 7) => fixed(2),
        (FromDongle, Command, 6, 3) => fixed(3),
        // Dongle to host: events.
        (FromDongle, Event, 0, 0) => fixed(12), // system_boot
        (FromDongle, Event, 3, 0) => fixed(16), // connection_status
        (FromDongle, Event, 3, 4) => fixed(3),  // connection_disconnected
        (FromDongle, Event, 4, 1) => fixed(5),  // procedure_completed
        (FromDongle, Event, 4, 2) => with_array(5), // group_found
        (FromDongle, Event, 4, 4) => with_array(3), // find_information_found
        (FromDongle, Event, 4, 5) => with_array(4), // attribute_value
        (FromDongle, Event, 6, 0) => with_array(10), // gap_scan_response
        // Other events of the stack that a dongle may send unasked (layouts from bglib's
        // bleapi.xml as devices.md §2.3 cites it; not used by the Myo flow).
        (FromDongle, Event, 0, 1) => with_array(0), // system_debug
        (FromDongle, Event, 0, 2 | 3) => fixed(2),  // endpoint watermarks
        (FromDongle, Event, 0, 4) => fixed(4),      // script_failure
        (FromDongle, Event, 0, 5) => fixed(0),      // no_license_key
        (FromDongle, Event, 0, 6) => fixed(2),      // protocol_error
        (FromDongle, Event, 3, 1) => fixed(6),      // connection_version_ind
        (FromDongle, Event, 3, 2) => with_array(1), // connection_feature_ind
        (FromDongle, Event, 4, 0) => fixed(3),      // attclient_indicated
        (FromDongle, Event, 4, 3) => with_array(6), // attclient_attribute_found
        (FromDongle, Event, 4, 6) => with_array(1), // attclient_read_multiple_response
        (FromDongle, Event, 5, 1) => fixed(3),      // sm_bonding_fail
        (FromDongle, Event, 5, 4) => fixed(4),      // sm_bond_status
        (FromDongle, Event, 6, 1) => fixed(2),      // gap_mode_changed
        (FromDongle, Event, 7, 0) => fixed(7),      // hardware_io_port_status
        (FromDongle, Event, 7, 1) => fixed(1),      // hardware_soft_timer
        (FromDongle, Event, 7, 2) => fixed(3),      // hardware_adc_result
        _ => None,
    }
}

/// The name of a known message, for errors and logs.
pub fn name(kind: Kind, class: u8, id: u8) -> &'static str {
    match (kind, class, id) {
        (Kind::Command, 0, 0) => "system_reset",
        (Kind::Command, 0, 1) => "system_hello",
        (Kind::Command, 0, 8) => "system_get_info",
        (Kind::Command, 3, 0) => "connection_disconnect",
        (Kind::Command, 3, 7) => "connection_get_status",
        (Kind::Command, 4, 1) => "attclient_read_by_group_type",
        (Kind::Command, 4, 3) => "attclient_find_information",
        (Kind::Command, 4, 4) => "attclient_read_by_handle",
        (Kind::Command, 4, 5) => "attclient_attribute_write",
        (Kind::Command, 4, 6) => "attclient_write_command",
        (Kind::Command, 4, 7) => "attclient_indicate_confirm",
        (Kind::Command, 6, 1) => "gap_set_mode",
        (Kind::Command, 6, 2) => "gap_discover",
        (Kind::Command, 6, 3) => "gap_connect_direct",
        (Kind::Command, 6, 4) => "gap_end_procedure",
        (Kind::Command, 6, 7) => "gap_set_scan_parameters",
        (Kind::Event, 0, 0) => "system_boot",
        (Kind::Event, 3, 0) => "connection_status",
        (Kind::Event, 3, 4) => "connection_disconnected",
        (Kind::Event, 4, 1) => "attclient_procedure_completed",
        (Kind::Event, 4, 2) => "attclient_group_found",
        (Kind::Event, 4, 4) => "attclient_find_information_found",
        (Kind::Event, 4, 5) => "attclient_attribute_value",
        (Kind::Event, 6, 0) => "gap_scan_response",
        _ => "unknown message",
    }
}

/// What a BGAPI result or reason code means (devices.md §2.4).
pub fn error_meaning(code: u16) -> &'static str {
    match code {
        0x0000 => "success",
        0x0180 => "invalid parameter",
        0x0181 => "device in wrong state",
        0x0182 => "out of memory",
        0x0183 => "feature not implemented",
        0x0184 => "command not recognised",
        0x0185 => "timeout",
        0x0186 => "not connected (bad connection handle)",
        0x0187 => "flow control",
        0x0188 => "user attribute",
        0x0189 => "invalid licence key",
        0x0208 => "link supervision timeout (the armband went out of range or off)",
        0x0213 => "remote user terminated the connection",
        0x0216 => "connection terminated by the local host",
        0x023E => "connection failed to be established",
        0x0401 => "ATT: invalid handle",
        0x0402 => "ATT: read not permitted",
        0x0403 => "ATT: write not permitted",
        0x040A => "ATT: attribute not found",
        0x040D => "ATT: invalid attribute value length",
        0x0200..=0x02FF => "Bluetooth (HCI) error",
        0x0400..=0x04FF => "ATT error",
        _ => "unknown error code",
    }
}

/// Checks a header (devices.md §2.2): the technology bits, the class, and the length of
/// known messages. Returns the kind and the payload length.
pub fn check_header(dir: Direction, h: [u8; HEADER_LEN]) -> Result<(Kind, usize), String> {
    let kind = if h[0] & 0x80 != 0 {
        Kind::Event
    } else {
        Kind::Command
    };
    let tech = (h[0] >> 3) & 0x0F;
    if tech != 0 {
        return Err(format!(
            "header {}: technology {tech} in byte 0 (expected 0, Bluetooth Smart)",
            hex(&h)
        ));
    }
    if dir == Direction::ToDongle && kind == Kind::Event {
        return Err(format!(
            "header {}: an event (byte 0 bit 7) sent to the dongle",
            hex(&h)
        ));
    }
    let len = ((h[0] as usize & 0x07) << 8) | h[1] as usize;
    if h[2] > class::MAX {
        return Err(format!(
            "header {}: unknown class {} (byte 2; BGAPI classes are 0..={})",
            hex(&h),
            h[2],
            class::MAX
        ));
    }
    // Without a checksum, the length table is what tells a header from data: a message
    // this codec does not know is rejected rather than trusted with up to 2047 bytes.
    let Some(l) = layout(dir, kind, h[2], h[3]) else {
        return Err(format!(
            "header {}: unknown {} ({},{}) for this direction",
            hex(&h),
            match kind {
                Kind::Command if dir == Direction::ToDongle => "command",
                Kind::Command => "response",
                Kind::Event => "event",
            },
            h[2],
            h[3]
        ));
    };
    let ok = if l.array {
        len > l.fixed
    } else {
        len == l.fixed
    };
    if !ok {
        return Err(format!(
            "header {}: {} ({},{}) with a {len}-byte payload (expected {}{} bytes)",
            hex(&h),
            name(kind, h[2], h[3]),
            h[2],
            h[3],
            if l.array { "more than " } else { "" },
            l.fixed
        ));
    }
    Ok((kind, len))
}

/// Checks a whole packet's uint8array length against its payload length.
fn check_array(dir: Direction, p: &Packet) -> Result<(), String> {
    if let Some(l) = layout(dir, p.kind, p.class, p.id)
        && l.array
    {
        let n = p.payload[l.fixed] as usize;
        if l.fixed + 1 + n != p.payload.len() {
            return Err(format!(
                "{} ({},{}): array length {n} at payload byte {} but {} bytes follow it \
                 (payload {})",
                name(p.kind, p.class, p.id),
                p.class,
                p.id,
                l.fixed,
                p.payload.len() - l.fixed - 1,
                hex(&p.payload[..p.payload.len().min(32)])
            ));
        }
    }
    Ok(())
}

/// Reassembles packets from a byte stream (see the module docs).
#[derive(Debug)]
pub struct Framer {
    dir: Direction,
    buf: VecDeque<u8>,
    what: String,
    errors: u64,
    skipped: u64,
    skipping: bool,
}

/// The most bytes a [`Framer`] holds: two whole maximal packets. A reader that pushes more
/// before taking packets out is told so (it would otherwise grow without bound).
pub const MAX_BUFFER: usize = 2 * (HEADER_LEN + MAX_PAYLOAD);

impl Framer {
    /// A framer for one direction; `what` names the port in errors.
    pub fn new(dir: Direction, what: impl Into<String>) -> Self {
        Framer {
            dir,
            buf: VecDeque::with_capacity(MAX_BUFFER),
            what: what.into(),
            errors: 0,
            skipped: 0,
            skipping: false,
        }
    }

    /// Bytes read from the port. Fails, without taking them, if the buffer would exceed
    /// [`MAX_BUFFER`] (take the packets out with [`Framer::next_packet`] between reads).
    pub fn push(&mut self, bytes: &[u8]) -> Result<(), AcquireError> {
        if self.buf.len() + bytes.len() > MAX_BUFFER {
            return Err(AcquireError::Protocol {
                what: self.what.clone(),
                detail: format!(
                    "{} bytes buffered and {} more read: more than the {MAX_BUFFER} bytes of \
                     two whole packets (the reader does not take packets out)",
                    self.buf.len(),
                    bytes.len()
                ),
            });
        }
        self.buf.extend(bytes);
        Ok(())
    }

    /// Bytes waiting (a partial packet).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// Bad packets seen so far: each run of unusable bytes counts once, however many bytes
    /// it took to find the next good header.
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// Bytes skipped while looking for a good header.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// Drops everything buffered (after a reconnect).
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// The next whole packet: `Ok(None)` if more bytes are needed, `Err` for a bad header or
    /// array. After a bad header the framer skips byte by byte to the next plausible header;
    /// the error is returned once per such run, the skipped bytes are counted.
    pub fn next_packet(&mut self) -> Result<Option<Packet>, AcquireError> {
        let (h, kind, len) = loop {
            if self.buf.len() < HEADER_LEN {
                return Ok(None);
            }
            let h = [self.buf[0], self.buf[1], self.buf[2], self.buf[3]];
            match check_header(self.dir, h) {
                Ok((kind, len)) => break (h, kind, len),
                Err(detail) => {
                    self.buf.pop_front();
                    self.skipped += 1;
                    if !self.skipping {
                        self.skipping = true;
                        self.errors += 1;
                        return Err(AcquireError::Protocol {
                            what: self.what.clone(),
                            detail: format!("{detail}; skipping to the next header"),
                        });
                    }
                }
            }
        };
        if self.buf.len() < HEADER_LEN + len {
            return Ok(None);
        }
        self.buf.drain(..HEADER_LEN);
        // `len` is at most MAX_PAYLOAD (11 bits) and the bytes are already buffered.
        let payload: Vec<u8> = self.buf.drain(..len).collect();
        let p = Packet {
            kind,
            class: h[2],
            id: h[3],
            payload,
        };
        if let Err(detail) = check_array(self.dir, &p) {
            // The header was plausible but the array disagrees: the packet is dropped
            // whole (its length field was consistent with a known layout).
            self.errors += 1;
            self.skipping = false;
            return Err(AcquireError::Protocol {
                what: self.what.clone(),
                detail,
            });
        }
        self.skipping = false;
        Ok(Some(p))
    }
}

/// A Bluetooth device address, stored least-significant byte first as on the wire
/// (devices.md §2.2 "bd_addr"); shown most-significant first (`66:55:44:33:22:11`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BdAddr(pub [u8; 6]);

impl fmt::Display for BdAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = self.0;
        write!(
            f,
            "{:02X}:{:02X}:{:02X}:{:02X}:{:02X}:{:02X}",
            b[5], b[4], b[3], b[2], b[1], b[0]
        )
    }
}

impl std::str::FromStr for BdAddr {
    type Err = String;
    /// `66:55:44:33:22:11` (most-significant byte first, as displayed).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parts: Vec<&str> = s.split(':').collect();
        if parts.len() != 6 {
            return Err(format!(
                "'{s}': expected a Bluetooth address like 66:55:44:33:22:11"
            ));
        }
        let mut b = [0u8; 6];
        for (i, p) in parts.iter().enumerate() {
            b[5 - i] = u8::from_str_radix(p, 16)
                .map_err(|_| format!("'{s}': part {} ('{p}') is not a hex byte", i + 1))?;
        }
        Ok(BdAddr(b))
    }
}

/// Builders of the commands the Myo flow sends (devices.md §2.3, worked bytes in §2.6).
pub mod cmd {
    use super::{BdAddr, Packet};

    /// `system_hello` (0,1).
    pub fn hello() -> Packet {
        Packet::command(0, 1, vec![])
    }

    /// `connection_disconnect` (3,0).
    pub fn disconnect(conn: u8) -> Packet {
        Packet::command(3, 0, vec![conn])
    }

    /// `gap_discover` (6,2); mode 1 is generic discovery.
    pub fn discover(mode: u8) -> Packet {
        Packet::command(6, 2, vec![mode])
    }

    /// `gap_end_procedure` (6,4).
    pub fn end_procedure() -> Packet {
        Packet::command(6, 4, vec![])
    }

    /// `gap_connect_direct` (6,3): intervals in 1.25 ms steps, timeout in 10 ms steps.
    pub fn connect_direct(
        addr: BdAddr,
        addr_type: u8,
        interval_min: u16,
        interval_max: u16,
        timeout: u16,
        latency: u16,
    ) -> Packet {
        let mut p = Vec::with_capacity(15);
        p.extend_from_slice(&addr.0);
        p.push(addr_type);
        for v in [interval_min, interval_max, timeout, latency] {
            p.extend_from_slice(&v.to_le_bytes());
        }
        Packet::command(6, 3, p)
    }

    /// `attclient_read_by_handle` (4,4).
    pub fn read_by_handle(conn: u8, handle: u16) -> Packet {
        let h = handle.to_le_bytes();
        Packet::command(4, 4, vec![conn, h[0], h[1]])
    }

    /// `attclient_attribute_write` (4,5), a write request acknowledged by a
    /// `procedure_completed` event.
    ///
    /// # Panics
    /// If `data` is longer than 255 bytes (a uint8array).
    pub fn attribute_write(conn: u8, handle: u16, data: &[u8]) -> Packet {
        let n = u8::try_from(data.len()).expect("a uint8array holds at most 255 bytes");
        let h = handle.to_le_bytes();
        let mut p = Vec::with_capacity(4 + data.len());
        p.extend_from_slice(&[conn, h[0], h[1], n]);
        p.extend_from_slice(data);
        Packet::command(4, 5, p)
    }
}

/// The events of the Myo flow, decoded (devices.md §2.3).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// `gap_scan_response` (6,0).
    ScanResponse {
        /// Signal strength, dBm.
        rssi: i8,
        /// 0 connectable advertisement, 4 scan response.
        packet_type: u8,
        /// The advertiser.
        sender: BdAddr,
        /// 0 public, 1 random.
        address_type: u8,
        /// 0xFF: not bonded.
        bond: u8,
        /// The advertising data.
        data: Vec<u8>,
    },
    /// `connection_status` (3,0).
    ConnectionStatus {
        /// Connection handle.
        conn: u8,
        /// Bit 0 connected, 1 encrypted, 2 completed, 3 parameters changed.
        flags: u8,
        /// The peer.
        address: BdAddr,
        /// Connection interval, 1.25 ms steps.
        interval: u16,
        /// Supervision timeout, 10 ms steps.
        timeout: u16,
    },
    /// `connection_disconnected` (3,4).
    Disconnected {
        /// Connection handle.
        conn: u8,
        /// Why (an error code, [`error_meaning`]).
        reason: u16,
    },
    /// `attclient_procedure_completed` (4,1).
    ProcedureCompleted {
        /// Connection handle.
        conn: u8,
        /// Result code.
        result: u16,
        /// The characteristic handle.
        handle: u16,
    },
    /// `attclient_attribute_value` (4,5).
    AttributeValue {
        /// Connection handle.
        conn: u8,
        /// The attribute handle.
        handle: u16,
        /// 0 read, 1 notify, 2 indicate, ...
        value_type: u8,
        /// The value.
        value: Vec<u8>,
    },
    /// `system_boot` (0,0): the dongle was reset.
    Boot,
    /// Any other event.
    Other {
        /// Class id.
        class: u8,
        /// Event id.
        id: u8,
    },
}

impl Event {
    /// Decodes an event packet checked by a [`Framer`] (lengths already valid). `None` if
    /// the packet is not an event.
    pub fn decode(p: &Packet) -> Option<Event> {
        if p.kind != Kind::Event {
            return None;
        }
        let b = &p.payload;
        let addr = |at: usize| {
            let mut a = [0u8; 6];
            a.copy_from_slice(&b[at..at + 6]);
            BdAddr(a)
        };
        let u16_at = |at: usize| u16::from_le_bytes([b[at], b[at + 1]]);
        // Lengths: see `layout`, which the framer enforced; re-checked here for packets
        // built by hand.
        let l = layout(Direction::FromDongle, p.kind, p.class, p.id);
        if let Some(l) = l {
            let ok = if l.array {
                b.len() > l.fixed && b.len() == l.fixed + 1 + b[l.fixed] as usize
            } else {
                b.len() == l.fixed
            };
            if !ok {
                return Some(Event::Other {
                    class: p.class,
                    id: p.id,
                });
            }
        }
        Some(match (p.class, p.id) {
            (6, 0) => Event::ScanResponse {
                rssi: b[0] as i8,
                packet_type: b[1],
                sender: addr(2),
                address_type: b[8],
                bond: b[9],
                data: b[11..].to_vec(),
            },
            (3, 0) => Event::ConnectionStatus {
                conn: b[0],
                flags: b[1],
                address: addr(2),
                interval: u16_at(9),
                timeout: u16_at(11),
            },
            (3, 4) => Event::Disconnected {
                conn: b[0],
                reason: u16_at(1),
            },
            (4, 1) => Event::ProcedureCompleted {
                conn: b[0],
                result: u16_at(1),
                handle: u16_at(3),
            },
            (4, 5) => Event::AttributeValue {
                conn: b[0],
                handle: u16_at(1),
                value_type: b[3],
                value: b[5..].to_vec(),
            },
            (0, 0) => Event::Boot,
            (class, id) => Event::Other { class, id },
        })
    }
}

/// Builders of the responses and events a dongle sends (for the simulator and tests).
pub mod rsp {
    use super::{BdAddr, Packet};

    /// A response whose payload is one result code.
    pub fn result(class: u8, id: u8, code: u16) -> Packet {
        Packet::command(class, id, code.to_le_bytes().to_vec())
    }

    /// A response `connection u8, result u16` (attclient commands, disconnect).
    pub fn conn_result(class: u8, id: u8, conn: u8, code: u16) -> Packet {
        let c = code.to_le_bytes();
        Packet::command(class, id, vec![conn, c[0], c[1]])
    }

    /// The `gap_connect_direct` response: result, connection handle.
    pub fn connect_direct(code: u16, conn: u8) -> Packet {
        let c = code.to_le_bytes();
        Packet::command(6, 3, vec![c[0], c[1], conn])
    }

    /// `gap_scan_response` event.
    pub fn scan_response(rssi: i8, sender: BdAddr, data: &[u8]) -> Packet {
        let mut p = Vec::with_capacity(11 + data.len());
        p.extend_from_slice(&[rssi as u8, 0]);
        p.extend_from_slice(&sender.0);
        p.extend_from_slice(&[0, 0xFF, data.len() as u8]);
        p.extend_from_slice(data);
        Packet::event(6, 0, p)
    }

    /// `connection_status` event of a fresh link (flags 0x05, bond 0xFF; devices.md §5.1).
    pub fn connection_status(conn: u8, addr: BdAddr, interval: u16, timeout: u16) -> Packet {
        let mut p = Vec::with_capacity(16);
        p.extend_from_slice(&[conn, 0x05]);
        p.extend_from_slice(&addr.0);
        p.push(0);
        p.extend_from_slice(&interval.to_le_bytes());
        p.extend_from_slice(&timeout.to_le_bytes());
        p.extend_from_slice(&[0, 0, 0xFF]);
        Packet::event(3, 0, p)
    }

    /// `connection_disconnected` event.
    pub fn disconnected(conn: u8, reason: u16) -> Packet {
        let r = reason.to_le_bytes();
        Packet::event(3, 4, vec![conn, r[0], r[1]])
    }

    /// `attclient_procedure_completed` event.
    pub fn procedure_completed(conn: u8, result: u16, handle: u16) -> Packet {
        let r = result.to_le_bytes();
        let h = handle.to_le_bytes();
        Packet::event(4, 1, vec![conn, r[0], r[1], h[0], h[1]])
    }

    /// `attclient_attribute_value` event (`value_type` 0 read, 1 notify).
    pub fn attribute_value(conn: u8, handle: u16, value_type: u8, value: &[u8]) -> Packet {
        let h = handle.to_le_bytes();
        let mut p = Vec::with_capacity(5 + value.len());
        p.extend_from_slice(&[conn, h[0], h[1], value_type, value.len() as u8]);
        p.extend_from_slice(value);
        Packet::event(4, 5, p)
    }
}
