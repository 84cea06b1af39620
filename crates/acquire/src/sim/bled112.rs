//! A simulated BLED112 dongle with a Myo Armband behind it, on a pseudo-terminal
//! (devices.md §5.1): test support, and the device behind `wristemg record --simulate`.
//!
//! [`SimBled112::start`] opens a pty pair, keeps the master end, and serves the host on a
//! thread of its own until [`SimBled112::stop`] (a stop flag; every read and write is
//! bounded, so the thread notices within about 10 ms). The host opens [`SimBled112::path`]
//! like a real `/dev/ttyACM*`.
//!
//! Behaviour (devices.md §5.1): every command gets exactly one response first (same class and
//! id), then its events. `end_procedure` answers 0x0181 when idle; `disconnect` of the live
//! link answers 0 then a disconnected event (0x0216), of any other handle 0x0186; `discover`
//! sends a non-Myo advertisement, then the Myo's every 50 ms; `connect_direct` answers
//! handle 0 and, 20 ms later, a connection_status; reads of 0x0017, 0x0003, 0x0015 and 0x0011
//! answer their values, other handles a procedure_completed with 0x0401; writes store CCCDs
//! (bit 0 set = on, as the real device accepts `01 10`, devices.md §1.5) and parse Myo commands
//! (set_mode, sleep mode, vibrate, deep sleep). While connected with EMG mode 2 or 3 and the
//! EMG CCCDs on, it sends one EMG notification per tick (every 10 ms, or as fast as the pty
//! takes them), rotating 0x2B -> 0x2E -> 0x31 -> 0x34, two samples each from
//! [`SimConfig::emg`]; with IMU mode 1 or 3 and its CCCD on, an IMU notification every
//! second tick with fixed values (quaternion 16384,0,0,0; accel 0,0,2048; gyro 16,-32,48).
//!
//! Fault knobs are in [`Faults`].

use crate::bgapi::{self, BdAddr, Direction, Framer, Kind, Packet, rsp};
use crate::myo::gatt;
use serialport::{SerialPort, TTYPort};
use std::collections::HashMap;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Faults the simulator can inject (devices.md §5.1 item 9).
#[derive(Debug, Clone, Default)]
pub struct Faults {
    /// Before the first response, send events left over from an "old session": an EMG
    /// notification, a procedure_completed and a disconnected event for handle 1.
    pub stray_events: bool,
    /// Write every packet in three pieces with short pauses between them.
    pub split_writes: bool,
    /// Hold packets back and write them several at once (at least 4 per write, or what
    /// has accumulated after 30 ms).
    pub merge_writes: bool,
    /// Leave out every Nth EMG notification (1-based count of notifications made); their
    /// samples are lost.
    pub drop_every: Option<u64>,
    /// Corrupt these EMG notifications (0-based index of notifications made): the class
    /// byte of the header becomes 0x5A, so the host must skip the packet.
    pub corrupt: Vec<u64>,
    /// Answer nothing for this long after the first command arrives (a slow start).
    pub slow_start: Option<Duration>,
    /// Never answer anything (a dongle that hangs).
    pub mute: bool,
    /// After this many EMG notifications, drop the link once (connection_disconnected with
    /// reason 0x0208, link supervision timeout), as an armband out of range.
    pub disconnect_after: Option<u64>,
    /// After this many EMG notifications, close the pty (the dongle is unplugged).
    pub unplug_after: Option<u64>,
    /// Never send connection_status after connect_direct (an armband that is not there).
    pub never_connect: bool,
    /// Send these IMU notifications (0-based index of IMU notifications made) with 19
    /// bytes instead of 20 (a malformed payload the host must count and skip).
    pub bad_imu: Vec<u64>,
}

/// What the simulated dongle and armband are.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The EMG samples to stream, in order (two per notification), raw int8 counts.
    pub emg: Vec<[i8; 8]>,
    /// Start again from the first sample after the last one; otherwise the armband stays
    /// connected and sends no more EMG.
    pub repeat: bool,
    /// Time between EMG notifications (10 ms = 200 samples/s); `None`: as fast as the pty
    /// takes them.
    pub interval: Option<Duration>,
    /// The armband's address.
    pub address: BdAddr,
    /// Firmware major, minor, patch, hardware revision (major 0 = legacy firmware).
    pub firmware: [u16; 4],
    /// Battery level, percent.
    pub battery: u8,
    /// The advertised name.
    pub name: String,
    /// Injected faults.
    pub faults: Faults,
}

impl SimConfig {
    /// Real time (100 notifications/s) over `emg`, address 66:55:44:33:22:11 (devices.md
    /// §2.6), firmware 1.5.1970 hardware 2, battery 87 %, no faults.
    pub fn new(emg: Vec<[i8; 8]>) -> Self {
        SimConfig {
            emg,
            repeat: false,
            interval: Some(Duration::from_millis(10)),
            address: BdAddr([0x11, 0x22, 0x33, 0x44, 0x55, 0x66]),
            firmware: [1, 5, 1970, 2],
            battery: 87,
            name: "Test Myo".into(),
            faults: Faults::default(),
        }
    }
}

/// What the simulator did, for tests to compare with what the host saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Commands received.
    pub commands: u64,
    /// EMG notifications made (sent, dropped or corrupted).
    pub emg_made: u64,
    /// EMG notifications sent intact.
    pub emg_sent: u64,
    /// Indices (0-based, of notifications made) of those dropped.
    pub dropped: Vec<u64>,
    /// Indices of those corrupted.
    pub corrupted: Vec<u64>,
    /// IMU notifications sent.
    pub imu_sent: u64,
    /// Successful connections.
    pub connects: u64,
    /// Vibrate commands with their kind.
    pub vibrations: Vec<u8>,
    /// Link drops the simulator made (fault knob or deep sleep).
    pub link_drops: u64,
    /// True once the pty was closed by the unplug knob.
    pub unplugged: bool,
    /// Bad packets from the host.
    pub bad_from_host: u64,
}

/// A running simulator (module docs).
pub struct SimBled112 {
    path: String,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<SimStats>>,
    join: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for SimBled112 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimBled112")
            .field("path", &self.path)
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

impl SimBled112 {
    /// Opens a pty pair and starts serving on a new thread.
    pub fn start(cfg: SimConfig) -> io::Result<Self> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let path = serialport::SerialPort::name(&slave)
            .ok_or_else(|| io::Error::other("the pty has no slave path"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(SimStats::default()));
        let mut sim = Sim::new(cfg, master, slave, stats.clone(), stop.clone());
        let join = std::thread::Builder::new()
            .name("sim-bled112".into())
            .spawn(move || sim.run())?;
        Ok(SimBled112 {
            path,
            stop,
            stats,
            join: Some(join),
        })
    }

    /// The pty path the host opens (like `/dev/ttyACM0`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// What it did so far.
    pub fn stats(&self) -> SimStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops the thread and returns what it did.
    pub fn stop(mut self) -> SimStats {
        self.halt();
        self.stats()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

impl Drop for SimBled112 {
    fn drop(&mut self) {
        self.halt();
    }
}

struct Sim {
    cfg: SimConfig,
    master: Option<TTYPort>,
    /// Kept open so the pty does not hang up while the host has it closed.
    _slave: Option<TTYPort>,
    framer: Framer,
    stats: Arc<Mutex<SimStats>>,
    stop: Arc<AtomicBool>,
    out: Vec<Vec<u8>>,
    out_since: Option<Instant>,
    answered: bool,
    first_cmd: Option<Instant>,
    scanning: bool,
    next_advert: Instant,
    connected: bool,
    status_due: Option<Instant>,
    cccd: HashMap<u16, u16>,
    emg_mode: u8,
    imu_mode: u8,
    /// IMU notifications made so far (for [`Faults::bad_imu`]).
    imu_made: u64,
    next_tick: Instant,
    tick: u64,
    cursor: usize,
    dropped_link: bool,
}

impl Sim {
    fn new(
        cfg: SimConfig,
        master: TTYPort,
        slave: TTYPort,
        stats: Arc<Mutex<SimStats>>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        let now = Instant::now();
        Sim {
            cfg,
            master: Some(master),
            _slave: Some(slave),
            framer: Framer::new(Direction::ToDongle, "the simulated dongle"),
            stats,
            stop,
            out: Vec::new(),
            out_since: None,
            answered: false,
            first_cmd: None,
            scanning: false,
            next_advert: now,
            connected: false,
            status_due: None,
            cccd: HashMap::new(),
            emg_mode: 0,
            imu_mode: 0,
            imu_made: 0,
            next_tick: now,
            tick: 0,
            cursor: 0,
            dropped_link: false,
        }
    }

    fn stat(&self, f: impl FnOnce(&mut SimStats)) {
        if let Ok(mut s) = self.stats.lock() {
            f(&mut s);
        }
    }

    fn run(&mut self) {
        let mut buf = [0u8; 1024];
        while !self.stop.load(Ordering::Relaxed) {
            if self.master.is_none() {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            let now = Instant::now();
            let wait = if self.streaming() {
                match self.cfg.interval {
                    Some(_) => self.next_tick.saturating_duration_since(now),
                    None => Duration::ZERO,
                }
            } else {
                Duration::from_millis(5)
            }
            .min(Duration::from_millis(5));
            let Some(master) = self.master.as_mut() else {
                continue;
            };
            let _ =
                serialport::SerialPort::set_timeout(master, wait.max(Duration::from_micros(200)));
            match master.read(&mut buf) {
                Ok(n) if n > 0 => {
                    let _ = self.framer.push(&buf[..n]);
                }
                _ => {}
            }
            loop {
                match self.framer.next_packet() {
                    Ok(Some(p)) => {
                        if self.first_cmd.is_none() {
                            self.first_cmd = Some(Instant::now());
                        }
                        self.stat(|s| s.commands += 1);
                        self.queue_command(p);
                    }
                    Ok(None) => break,
                    Err(_) => self.stat(|s| s.bad_from_host += 1),
                }
            }
            self.timers();
            self.flush(false);
        }
    }

    /// Commands waiting for the slow start or a mute dongle are held in `held`.
    fn queue_command(&mut self, p: Packet) {
        if self.cfg.faults.mute {
            return;
        }
        if let (Some(d), Some(t0)) = (self.cfg.faults.slow_start, self.first_cmd) {
            let left = d.saturating_sub(t0.elapsed());
            if !left.is_zero() {
                std::thread::sleep(left);
            }
        }
        if !self.answered {
            self.answered = true;
            if self.cfg.faults.stray_events {
                self.send(rsp::attribute_value(0, gatt::EMG[2], 1, &[7; 16]));
                self.send(rsp::procedure_completed(0, 0, gatt::EMG_CCCD[0]));
                self.send(rsp::disconnected(1, 0x0208));
            }
        }
        self.handle(p);
    }

    fn send(&mut self, p: Packet) {
        if self.out.is_empty() {
            self.out_since = Some(Instant::now());
        }
        self.out.push(p.encode());
    }

    fn handle(&mut self, p: Packet) {
        let b = p.payload.clone();
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        match (p.class, p.id) {
            (0, 1) => self.send(Packet::command(0, 1, vec![])),
            (6, 4) => {
                let code = if self.scanning { 0 } else { 0x0181 };
                self.scanning = false;
                self.send(rsp::result(6, 4, code));
            }
            (3, 0) => {
                if b[0] == 0 && self.connected {
                    self.send(rsp::conn_result(3, 0, 0, 0));
                    self.drop_link(0x0216);
                } else {
                    self.send(rsp::conn_result(3, 0, b[0], 0x0186));
                }
            }
            (6, 2) => {
                self.send(rsp::result(6, 2, 0));
                self.scanning = true;
                // A non-Myo advertisement first, to test the filter.
                let other = [0x02, 0x01, 0x06, 0x03, 0x03, 0x0F, 0x18];
                self.send(rsp::scan_response(-70, BdAddr([1, 2, 3, 4, 5, 6]), &other));
                self.next_advert = Instant::now() + Duration::from_millis(20);
            }
            (6, 3) => {
                self.send(rsp::connect_direct(0, 0));
                let mut a = [0u8; 6];
                a.copy_from_slice(&b[..6]);
                if BdAddr(a) == self.cfg.address && !self.cfg.faults.never_connect {
                    self.status_due = Some(Instant::now() + Duration::from_millis(20));
                }
            }
            (4, 4) => {
                self.send(rsp::conn_result(4, 4, b[0], 0));
                let h = u16_at(1);
                let fw = self.cfg.firmware;
                let value: Option<Vec<u8>> = match h {
                    gatt::FIRMWARE => Some(fw.iter().flat_map(|v| v.to_le_bytes()).collect()),
                    gatt::DEVICE_NAME => Some(self.cfg.name.as_bytes().to_vec()),
                    gatt::MYO_INFO => {
                        let mut v = vec![0u8; 20];
                        v[..6].copy_from_slice(&self.cfg.address.0);
                        v[13] = 1; // sku black
                        Some(v)
                    }
                    gatt::BATTERY => Some(vec![self.cfg.battery]),
                    _ => None,
                };
                match value {
                    Some(v) if self.connected => self.send(rsp::attribute_value(0, h, 0, &v)),
                    Some(_) => self.send(rsp::procedure_completed(b[0], 0x0186, h)),
                    None => self.send(rsp::procedure_completed(b[0], 0x0401, h)),
                }
            }
            (4, 5) | (4, 6) => {
                self.send(rsp::conn_result(4, p.id, b[0], 0));
                let h = u16_at(1);
                let data = &b[4..];
                let mut result = 0;
                if gatt::CCCDS.contains(&h) && data.len() == 2 {
                    self.cccd.insert(h, u16::from_le_bytes([data[0], data[1]]));
                } else if h == gatt::COMMAND && data.len() >= 2 {
                    if data[1] as usize != data.len() - 2 {
                        result = 0x040D;
                    } else {
                        match data[0] {
                            gatt::command::SET_MODE if data.len() == 5 => {
                                self.emg_mode = data[2];
                                self.imu_mode = data[3];
                            }
                            gatt::command::VIBRATE => {
                                let k = data[2];
                                self.stat(|s| s.vibrations.push(k));
                            }
                            gatt::command::DEEP_SLEEP => {
                                self.drop_link(0x0213);
                            }
                            _ => {}
                        }
                    }
                } else {
                    result = 0x0401;
                }
                if p.id == 5 {
                    self.send(rsp::procedure_completed(b[0], result, h));
                }
            }
            (class, id) => {
                // Known to the framer but not served here: a plain "not implemented".
                let _ = bgapi::name(Kind::Command, class, id);
                self.send(rsp::result(class, id, 0x0183));
            }
        }
    }

    fn drop_link(&mut self, reason: u16) {
        if self.connected {
            self.connected = false;
            self.cccd.clear();
            self.emg_mode = 0;
            self.imu_mode = 0;
            self.send(rsp::disconnected(0, reason));
            self.stat(|s| s.link_drops += 1);
        }
    }

    fn streaming(&self) -> bool {
        self.connected
            && matches!(self.emg_mode, 2 | 3)
            && gatt::EMG_CCCD
                .iter()
                .all(|h| self.cccd.get(h).is_some_and(|v| v & 1 == 1))
    }

    fn timers(&mut self) {
        let now = Instant::now();
        if self.scanning && now >= self.next_advert {
            // devices.md §2.6's scan response: flags AD, then the control service UUID.
            let mut data = vec![0x02, 0x01, 0x06, 0x11, 0x06];
            data.extend_from_slice(&gatt::CONTROL_SERVICE_UUID);
            self.send(rsp::scan_response(-60, self.cfg.address, &data));
            self.next_advert = now + Duration::from_millis(50);
        }
        if let Some(t) = self.status_due
            && now >= t
        {
            self.status_due = None;
            self.connected = true;
            self.send(rsp::connection_status(0, self.cfg.address, 6, 64));
            self.stat(|s| s.connects += 1);
            self.next_tick = now;
        }
        if !self.streaming() {
            return;
        }
        match self.cfg.interval {
            Some(iv) => {
                if now < self.next_tick {
                    return;
                }
                self.next_tick += iv;
                // After a long stall (a stopped host), do not burst to catch up.
                if self.next_tick + iv * 10 < now {
                    self.next_tick = now + iv;
                }
            }
            None => {
                // As fast as possible, but never far ahead of the host.
                if self.out.len() > 8 {
                    return;
                }
            }
        }
        self.emg_tick();
    }

    fn emg_tick(&mut self) {
        let f = self.cfg.faults.clone();
        if let Some(n) = f.unplug_after
            && self.tick >= n
        {
            self.flush(true);
            // The unplug comes after the host has read what was sent: closing the master
            // hangs the pty up, and a hangup discards whatever still waits in the slave's
            // input queue, so on a busy machine (the host's reading thread not yet scheduled)
            // the last notifications would vanish at random. Bounded, in case no one reads.
            if let Some(slave) = &self._slave {
                let until = Instant::now() + Duration::from_secs(2);
                while slave.bytes_to_read().is_ok_and(|n| n > 0) && Instant::now() < until {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            self.master = None;
            self._slave = None;
            self.stat(|s| s.unplugged = true);
            return;
        }
        if let Some(n) = f.disconnect_after
            && self.tick >= n
            && !self.dropped_link
        {
            self.dropped_link = true;
            self.drop_link(0x0208);
            return;
        }
        if self.cursor + 2 > self.cfg.emg.len() {
            if self.cfg.repeat && self.cfg.emg.len() >= 2 {
                self.cursor = 0;
            } else {
                return;
            }
        }
        let idx = self.tick;
        let mut value = [0u8; 16];
        for (k, s) in self.cfg.emg[self.cursor..self.cursor + 2]
            .iter()
            .enumerate()
        {
            for (c, &x) in s.iter().enumerate() {
                value[8 * k + c] = x as u8;
            }
        }
        self.cursor += 2;
        let handle = gatt::EMG[(idx % 4) as usize];
        self.tick += 1;
        if self.imu_mode & 1 == 1
            && self.cccd.get(&gatt::IMU_CCCD).is_some_and(|v| v & 1 == 1)
            && idx % 2 == 0
        {
            let vals: [i16; 10] = [16384, 0, 0, 0, 0, 0, 2048, 16, -32, 48];
            let mut v: Vec<u8> = vals.iter().flat_map(|x| x.to_le_bytes()).collect();
            if f.bad_imu.contains(&self.imu_made) {
                v.pop();
            }
            self.imu_made += 1;
            self.send(rsp::attribute_value(0, gatt::IMU, 1, &v));
            self.stat(|s| s.imu_sent += 1);
        }
        self.stat(|s| s.emg_made += 1);
        if f.drop_every.is_some_and(|n| n > 0 && (idx + 1) % n == 0) {
            self.stat(|s| s.dropped.push(idx));
            return;
        }
        let mut bytes = rsp::attribute_value(0, handle, 1, &value).encode();
        if f.corrupt.contains(&idx) {
            bytes[2] = 0x5A;
            self.stat(|s| s.corrupted.push(idx));
        } else {
            self.stat(|s| s.emg_sent += 1);
        }
        if self.out.is_empty() {
            self.out_since = Some(Instant::now());
        }
        self.out.push(bytes);
    }

    /// Writes the queued packets (merged or split per the fault knobs).
    fn flush(&mut self, force: bool) {
        if self.out.is_empty() {
            return;
        }
        if self.cfg.faults.merge_writes
            && !force
            && self.out.len() < 4
            && self
                .out_since
                .is_some_and(|t| t.elapsed() < Duration::from_millis(30))
        {
            return;
        }
        let packets = std::mem::take(&mut self.out);
        self.out_since = None;
        let Some(master) = self.master.as_mut() else {
            return;
        };
        let _ = serialport::SerialPort::set_timeout(master, Duration::from_millis(100));
        let stop = &self.stop;
        let mut write = |bytes: &[u8]| -> bool {
            let mut off = 0;
            while off < bytes.len() {
                if stop.load(Ordering::Relaxed) {
                    return false;
                }
                match master.write(&bytes[off..]) {
                    Ok(n) => off += n,
                    Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                    Err(_) => return false,
                }
            }
            true
        };
        if self.cfg.faults.merge_writes {
            let all: Vec<u8> = packets.concat();
            write(&all);
        } else if self.cfg.faults.split_writes {
            for p in &packets {
                let cut1 = 1.min(p.len());
                let cut2 = 5.min(p.len());
                for piece in [&p[..cut1], &p[cut1..cut2], &p[cut2..]] {
                    if !piece.is_empty() {
                        if !write(piece) {
                            return;
                        }
                        std::thread::sleep(Duration::from_micros(300));
                    }
                }
            }
        } else {
            for p in &packets {
                if !write(p) {
                    return;
                }
            }
        }
    }
}

/// A recording's EMG as the Myo's int8 counts, for [`SimConfig::emg`]: it must have 8
/// channels in Myo counts (devices.md §1.5) with whole values in -128..=127.
pub fn emg_counts(rec: &wristemg_core::Recording) -> Result<Vec<[i8; 8]>, String> {
    if rec.emg.channels != 8 {
        return Err(format!(
            "{}: {} EMG channels, a Myo has 8",
            rec.meta.source.display(),
            rec.emg.channels
        ));
    }
    if rec.meta.emg_unit != wristemg_core::EmgUnit::MyoCounts {
        return Err(format!(
            "{}: its EMG is in {}, the simulated Myo sends counts",
            rec.meta.source.display(),
            rec.meta.emg_unit
        ));
    }
    let mut out = Vec::with_capacity(rec.emg.data.len() / 8);
    for (i, row) in rec.emg.data.chunks_exact(8).enumerate() {
        let mut s = [0i8; 8];
        for (c, (&v, d)) in row.iter().zip(s.iter_mut()).enumerate() {
            if v.fract() != 0.0 || !(-128.0..=127.0).contains(&v) {
                return Err(format!(
                    "{}: sample {i} channel {}: {v} is not an int8 count",
                    rec.meta.source.display(),
                    c + 1
                ));
            }
            *d = v as i8;
        }
        out.push(s);
    }
    Ok(out)
}
