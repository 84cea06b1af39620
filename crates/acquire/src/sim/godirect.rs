//! A simulated Go Direct hand dynamometer (GDX-HD) behind the same [`ReportTransport`] as the
//! real one, in-process, built as devices.md §5.2 describes: it parses command frames out of
//! output reports, answers with replies of the exact lengths of §3.3, and after START sends a
//! NORMAL_REAL32 measurement frame (§3.4) every period, batching samples at fast periods.
//!
//! The force comes from a function of the [`AcqClock`] time (by default a deterministic rest
//! then grip ramp to 300 N, §5.2; the recorder passes its simulated [`Participant`]).
//! [`GdxFaults`] injects the edge cases §5.2 lists: a garbled frame, silence, slow replies, a
//! wrong-length reply and a measurement between a command and its reply.
//!
//! [`Participant`]: super::emg::Participant

use crate::godirect::{
    MEASUREMENT_BYTE, REPORT_LEN, ReportTransport, checksum, cmd, frame_to_reports, reply_len,
};
use crate::{AcqClock, AcquireError};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Fault knobs.
#[derive(Debug, Clone, Default)]
pub struct GdxFaults {
    /// The measurement frame with this index (0 = first) goes out with a wrong length byte.
    pub garble_frame: Option<u64>,
    /// The measurement frame with this index carries an unknown type byte (0x42).
    pub unknown_type_frame: Option<u64>,
    /// No measurement frames after this clock time (s) (the device goes silent).
    pub silent_after_s: Option<f64>,
    /// Commands are never answered.
    pub mute: bool,
    /// Every reply is held back this long (real time).
    pub slow_reply: Option<Duration>,
    /// GET_STATUS replies with one byte too few.
    pub short_status: bool,
    /// While streaming, one measurement frame goes out before each command's reply.
    pub measurement_before_reply: bool,
    /// From this clock time (s) on the device is gone, as an unplugged USB cable: every read
    /// and write fails the way a removed hidraw node does (ENODEV).
    pub unplug_after_s: Option<f64>,
}

/// The default force: 0.5 N for 2 s, a ramp to 300 N over 1 s, then 300 N.
pub fn default_force(t_s: f64) -> f64 {
    if t_s < 2.0 {
        0.5
    } else {
        0.5 + 299.5 * ((t_s - 2.0) / 1.0).min(1.0)
    }
}

type ForceFn = Box<dyn FnMut(f64) -> f64 + Send>;

/// The simulated GDX-HD, as a [`ReportTransport`].
pub struct SimGoDirect {
    name: String,
    clock: AcqClock,
    force: ForceFn,
    faults: GdxFaults,
    inbox: Vec<u8>,
    out: VecDeque<(Instant, [u8; REPORT_LEN])>,
    status_bits: u8,
    dev_counter: u8,
    period_us: u64,
    /// Clock time of START and the number of samples sent since.
    streaming: Option<(f64, u64)>,
    frames_sent: u64,
    disconnected: bool,
}

impl std::fmt::Debug for SimGoDirect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimGoDirect")
            .field("name", &self.name)
            .field("faults", &self.faults)
            .field("period_us", &self.period_us)
            .field("streaming", &self.streaming)
            .finish_non_exhaustive()
    }
}

fn put_text(buf: &mut [u8], s: &str) {
    let b = s.as_bytes();
    let n = b.len().min(buf.len());
    buf[..n].copy_from_slice(&b[..n]);
}

impl SimGoDirect {
    /// A simulated dynamometer with the default force.
    pub fn new(clock: AcqClock) -> Self {
        Self::with_force(clock, Box::new(default_force))
    }

    /// A simulated dynamometer whose force at clock time `t` is `force(t)` N.
    pub fn with_force(clock: AcqClock, force: Box<dyn FnMut(f64) -> f64 + Send>) -> Self {
        SimGoDirect {
            name: "simulated GDX-HD".into(),
            clock,
            force,
            faults: GdxFaults::default(),
            inbox: Vec::new(),
            out: VecDeque::new(),
            status_bits: 0,
            dev_counter: 0,
            period_us: 10_000,
            streaming: None,
            frames_sent: 0,
            disconnected: false,
        }
    }

    /// With fault knobs.
    pub fn with_faults(mut self, faults: GdxFaults) -> Self {
        self.faults = faults;
        self
    }

    /// The removed-device error, once [`GdxFaults::unplug_after_s`] has passed.
    fn unplugged(&self) -> Result<(), AcquireError> {
        match self.faults.unplug_after_s {
            Some(at) if self.clock.now_s() >= at => Err(AcquireError::Io {
                what: self.name.clone(),
                source: std::io::Error::from_raw_os_error(19),
            }),
            _ => Ok(()),
        }
    }

    /// True once a DISCONNECT was received.
    pub fn is_disconnected(&self) -> bool {
        self.disconnected
    }

    fn send_frame(&mut self, frame: &[u8], delay: Duration) {
        let at = Instant::now() + delay;
        for r in frame_to_reports(frame) {
            self.out.push_back((at, r));
        }
    }

    fn reply(&mut self, command: u8, counter: u8, payload: &[u8]) {
        if self.faults.mute {
            return;
        }
        if self.faults.measurement_before_reply && self.streaming.is_some() {
            self.send_measurement(1);
        }
        self.dev_counter = self.dev_counter.wrapping_add(1);
        let mut f = vec![0x5Au8, 0, self.dev_counter, 0, command, counter];
        f.extend_from_slice(payload);
        f[1] = f.len() as u8;
        f[3] = checksum(&f);
        let delay = self.faults.slow_reply.unwrap_or_default();
        self.send_frame(&f, delay);
    }

    fn handle_command(&mut self, f: &[u8]) {
        if f[0] != 0x58 || checksum(f) != f[3] {
            // §5.2: an unrecognised frame sets status bit 0x01 and is ignored.
            self.status_bits |= 0x01;
            return;
        }
        let (command, counter, params) = (f[4], f[2], &f[5..]);
        match command {
            cmd::INIT => {
                self.streaming = None;
                self.status_bits = 0;
                self.reply(command, counter, &[0]);
            }
            cmd::GET_STATUS => {
                let mut p = vec![self.status_bits, 0, 1, 2, 7, 0, 1, 0, 3, 0, 80, 0];
                if self.faults.short_status {
                    p.pop();
                }
                self.reply(command, counter, &p);
            }
            cmd::GET_DEVICE_INFO => {
                let mut p = vec![0u8; reply_len::DEVICE_INFO - 6];
                put_text(&mut p[0..16], "GDX-HD");
                put_text(&mut p[16..32], "151000C1");
                put_text(&mut p[32..64], "GDX-HD 151000C1");
                put_text(&mut p[88..152], "Go Direct Hand Dynamometer");
                self.reply(command, counter, &p);
            }
            cmd::GET_SENSOR_INFO => {
                let n = params.first().copied().unwrap_or(0);
                let mut p = vec![0u8; reply_len::SENSOR_INFO - 6];
                p[0] = n;
                if (1..=7).contains(&n) {
                    p[2..6].copy_from_slice(&(1000 + n as u32).to_le_bytes());
                    let (desc, units) = match n {
                        1 => ("Force", "N"),
                        2..=4 => ("Acceleration", "m/s²"),
                        _ => ("Angular velocity", "rad/s"),
                    };
                    put_text(&mut p[8..68], desc);
                    put_text(&mut p[68..100], units);
                    p[108..116].copy_from_slice(&(-100f64).to_le_bytes());
                    p[116..124].copy_from_slice(&850f64.to_le_bytes());
                    p[124..128].copy_from_slice(&1000u32.to_le_bytes());
                    p[128..136].copy_from_slice(&100_000_000u64.to_le_bytes());
                    p[136..140].copy_from_slice(&10_000u32.to_le_bytes());
                    p[140..144].copy_from_slice(&1000u32.to_le_bytes());
                }
                self.reply(command, counter, &p);
            }
            cmd::GET_SENSOR_AVAILABLE_MASK => self.reply(command, counter, &0xFEu32.to_le_bytes()),
            cmd::GET_DEFAULT_SENSORS_MASK => self.reply(command, counter, &0x02u32.to_le_bytes()),
            cmd::SET_MEASUREMENT_PERIOD => {
                if params.len() >= 10 {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&params[2..10]);
                    self.period_us = u64::from_le_bytes(b).max(1000);
                }
                self.reply(command, counter, &[0]);
            }
            cmd::START_MEASUREMENTS => {
                self.reply(command, counter, &[0]);
                self.streaming = Some((self.clock.now_s(), 0));
            }
            cmd::STOP_MEASUREMENTS => {
                self.streaming = None;
                self.reply(command, counter, &[0]);
            }
            cmd::DISCONNECT => {
                self.streaming = None;
                self.disconnected = true;
                self.reply(command, counter, &[0]);
            }
            _ => {
                self.status_bits |= 0x01;
                self.reply(command, counter, &[0x01]);
            }
        }
    }

    /// Samples per frame: about one frame per 10 ms at fast periods, 1..=5 (§5.2).
    fn batch(&self) -> u64 {
        (10_000 / self.period_us.max(1)).clamp(1, 5)
    }

    fn send_measurement(&mut self, n: u64) {
        let Some((t0, sent)) = self.streaming else {
            return;
        };
        let period = self.period_us as f64 * 1e-6;
        let mut f = vec![MEASUREMENT_BYTE, 0, 0, 0, 0x06, 0x02, 0x00, n as u8, 0];
        for i in 0..n {
            let t = t0 + (sent + i) as f64 * period;
            f.extend_from_slice(&((self.force)(t) as f32).to_le_bytes());
        }
        f[1] = f.len() as u8;
        if self.faults.garble_frame == Some(self.frames_sent) {
            f[1] = f[1].wrapping_sub(4);
        }
        if self.faults.unknown_type_frame == Some(self.frames_sent) {
            f[4] = 0x42;
        }
        f[3] = checksum(&f);
        self.frames_sent += 1;
        self.streaming = Some((t0, sent + n));
        if f[1] as usize != f.len() {
            // A garbled length: only the claimed bytes make sense to a host; send them.
            let claimed = f[1] as usize;
            f.truncate(claimed.max(5));
            f[1] = claimed as u8;
        }
        self.send_frame(&f, Duration::ZERO);
    }

    /// The clock time at which the next measurement frame is due, if streaming.
    fn next_due(&self) -> Option<f64> {
        let (t0, sent) = self.streaming?;
        let t = t0 + (sent + self.batch()) as f64 * self.period_us as f64 * 1e-6;
        match self.faults.silent_after_s {
            Some(s) if t > s => None,
            _ => Some(t),
        }
    }
}

impl ReportTransport for SimGoDirect {
    fn name(&self) -> &str {
        &self.name
    }

    fn write_report(&mut self, report: &[u8; REPORT_LEN]) -> Result<(), AcquireError> {
        self.unplugged()?;
        let n = (report[0] as usize).min(REPORT_LEN - 1);
        self.inbox.extend_from_slice(&report[1..=n]);
        while self.inbox.len() >= 2 {
            let len = self.inbox[1] as usize;
            if len < 5 {
                self.status_bits |= 0x01;
                self.inbox.clear();
                break;
            }
            if self.inbox.len() < len {
                break;
            }
            let f: Vec<u8> = self.inbox.drain(..len).collect();
            self.handle_command(&f);
        }
        Ok(())
    }

    fn read_report(&mut self, timeout: Duration) -> Result<Option<[u8; REPORT_LEN]>, AcquireError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.unplugged()?;
            if let Some(&(at, r)) = self.out.front() {
                if Instant::now() >= at {
                    self.out.pop_front();
                    return Ok(Some(r));
                }
            }
            if let Some(due) = self.next_due() {
                if self.clock.now_s() >= due {
                    let b = self.batch();
                    self.send_measurement(b);
                    continue;
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let mut wake = deadline;
            if let Some(&(at, _)) = self.out.front() {
                wake = wake.min(at);
            }
            if let Some(due) = self.next_due() {
                wake = wake.min(now + self.clock.real_duration(due - self.clock.now_s()));
            }
            std::thread::sleep(
                wake.saturating_duration_since(now)
                    .max(Duration::from_micros(200)),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::godirect::{GoDirect, GoDirectOptions};
    use crate::{Device, DeviceEvent};

    fn open(faults: GdxFaults) -> Result<GoDirect<SimGoDirect>, AcquireError> {
        let clock = AcqClock::scaled(10.0);
        let opts = GoDirectOptions {
            command_timeout: Duration::from_millis(300),
            ..Default::default()
        };
        GoDirect::open(SimGoDirect::new(clock).with_faults(faults), clock, opts)
    }

    #[test]
    fn open_reads_info_and_streams_force_in_newtons() {
        let mut d = open(GdxFaults::default()).unwrap();
        assert_eq!(d.device_info().unwrap().name, "GDX-HD 151000C1");
        assert_eq!(
            d.device_info().unwrap().description,
            "Go Direct Hand Dynamometer"
        );
        let s = d.force_sensor().unwrap();
        assert_eq!((s.description.as_str(), s.units.as_str()), ("Force", "N"));
        assert_eq!(d.status().unwrap().battery_percent, 80);
        assert!(matches!(
            d.next_event(Duration::ZERO).unwrap(),
            Some(DeviceEvent::Battery(80))
        ));
        d.set_period_us(5000).unwrap();
        d.start().unwrap();
        let mut values = Vec::new();
        while values.len() < 1000 {
            let b = d.read_force(Duration::from_secs(2)).unwrap();
            assert_eq!(b.period_s, 0.005);
            // 5 ms period: two samples per frame (about one frame per 10 ms).
            assert_eq!(b.newtons.len(), 2);
            values.extend(b.newtons);
        }
        // 1000 samples at 5 ms = 5 s: rest 0.5 N for 2 s (400 samples), ramp, then 300 N.
        assert_eq!(values[0], 0.5);
        assert_eq!(values[399], 0.5);
        assert_eq!(values[999], 300.0);
        assert!(values.windows(2).all(|w| w[1] >= w[0]));
        d.stop().unwrap();
        d.stop().unwrap();
    }

    #[test]
    fn measurements_between_command_and_reply_are_kept() {
        let mut d = open(GdxFaults {
            measurement_before_reply: true,
            ..Default::default()
        })
        .unwrap();
        d.start().unwrap();
        // The status reply comes after a measurement frame, which must not be lost.
        let st = d.get_status().unwrap();
        assert_eq!(st.battery_percent, 80);
        let mut got_force = false;
        for _ in 0..3 {
            if let Some(DeviceEvent::Force(b)) = d.next_event(Duration::ZERO).unwrap() {
                assert_eq!(b.newtons, vec![0.5]);
                got_force = true;
                break;
            }
        }
        assert!(got_force);
    }

    #[test]
    fn faults_give_clear_errors_and_never_hang() {
        let e = open(GdxFaults {
            short_status: true,
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("GET_STATUS is 17 bytes, expected exactly 18"),
            "{e}"
        );

        let t = Instant::now();
        let e = open(GdxFaults {
            mute: true,
            ..Default::default()
        })
        .unwrap_err();
        assert!(matches!(e, AcquireError::Timeout { .. }), "{e}");
        assert!(t.elapsed() < Duration::from_secs(2));

        let e = open(GdxFaults {
            slow_reply: Some(Duration::from_millis(600)),
            ..Default::default()
        })
        .unwrap_err();
        assert!(
            e.to_string().contains("did not answer within 300 ms"),
            "{e}"
        );

        let mut d = open(GdxFaults {
            garble_frame: Some(2),
            ..Default::default()
        })
        .unwrap();
        d.start().unwrap();
        let mut result = Ok(());
        for _ in 0..10 {
            if let Err(e) = d.read_force(Duration::from_secs(1)) {
                result = Err(e);
                break;
            }
        }
        let e = result.unwrap_err().to_string();
        assert!(
            e.contains("bad packet") && e.contains("expected 13 bytes"),
            "{e}"
        );

        let mut d = open(GdxFaults {
            unknown_type_frame: Some(0),
            ..Default::default()
        })
        .unwrap();
        d.start().unwrap();
        let e = d
            .read_force(Duration::from_secs(1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("measurement type) is 0x42"), "{e}");

        let mut d = open(GdxFaults {
            silent_after_s: Some(0.0),
            ..Default::default()
        })
        .unwrap();
        d.start().unwrap();
        let _ = d.next_event(Duration::ZERO);
        let t = Instant::now();
        let e = d.read_force(Duration::from_millis(500)).unwrap_err();
        assert!(matches!(e, AcquireError::Timeout { .. }), "{e}");
        assert!(t.elapsed() < Duration::from_secs(2));
    }

    #[test]
    fn an_unplugged_dynamometer_fails_reads_as_a_removed_hidraw_node() {
        let clock = AcqClock::new();
        let sim = SimGoDirect::new(clock).with_faults(GdxFaults {
            unplug_after_s: Some(0.3),
            ..Default::default()
        });
        let mut d = GoDirect::open(sim, clock, GoDirectOptions::default()).unwrap();
        d.set_period_us(10_000).unwrap();
        d.start().unwrap();
        let mut forces = 0;
        let e = loop {
            match d.next_event(Duration::from_millis(50)) {
                Ok(Some(DeviceEvent::Force(b))) => forces += b.newtons.len(),
                Ok(_) => {}
                Err(e) => break e,
            }
            assert!(clock.now_s() < 5.0, "no error after the unplug");
        };
        assert!(forces >= 20, "it streamed before the unplug: {forces}");
        assert!(clock.now_s() >= 0.3);
        let AcquireError::Io { source, .. } = &e else {
            panic!("{e}")
        };
        assert_eq!(source.raw_os_error(), Some(19), "{e}");
    }
}
