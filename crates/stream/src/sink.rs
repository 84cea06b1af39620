//! Record sinks. Each runs on its own thread ([`spawn_sink`]) fed by a bounded SPSC queue;
//! the engine counts a drop when that queue is full, so a slow terminal, disk or network never
//! stalls the control loop. Every sink writes the fields of [`crate::OutputLine`].

use crate::safety::{Safety, SinkWatch};
use crate::{CSV_HEADER, OutputRecord, SinkMsg, StreamError};
use rtrb::Consumer;
use std::io::Write;
use std::net::UdpSocket;
use std::path::Path;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use wristemg_control::{Command, State};

/// A destination for output records (runs on a sink thread, may block).
pub trait RecordSink: Send + 'static {
    /// Writes one record.
    fn write(&mut self, r: &OutputRecord) -> Result<(), StreamError>;
    /// Flushes buffered output (called at the end of the stream).
    fn flush(&mut self) -> Result<(), StreamError> {
        Ok(())
    }
}

/// One JSON object per line ([`crate::OutputLine`]) to any writer, e.g. stdout.
pub struct JsonLinesSink<W> {
    w: W,
    buf: Vec<u8>,
}

impl<W: Write + Send + 'static> JsonLinesSink<W> {
    /// Wraps a writer (buffer it yourself if it is unbuffered, e.g. `BufWriter<File>`;
    /// stdout is line-buffered by std).
    pub fn new(w: W) -> Self {
        Self {
            w,
            buf: Vec::with_capacity(512),
        }
    }
}

impl<W: Write + Send + 'static> RecordSink for JsonLinesSink<W> {
    fn write(&mut self, r: &OutputRecord) -> Result<(), StreamError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &r.line())
            .map_err(|e| StreamError::io("formatting a JSON line", std::io::Error::other(e)))?;
        self.buf.push(b'\n');
        self.w
            .write_all(&self.buf)
            .map_err(|e| StreamError::io("writing a JSON line", e))
    }

    fn flush(&mut self) -> Result<(), StreamError> {
        self.w
            .flush()
            .map_err(|e| StreamError::io("flushing JSON lines", e))
    }
}

/// CSV with the [`CSV_HEADER`] columns.
pub struct CsvSink<W> {
    w: W,
    header_done: bool,
    origin: String,
}

impl CsvSink<std::io::BufWriter<std::fs::File>> {
    /// Creates (truncates) a CSV file.
    pub fn create(path: &Path) -> Result<Self, StreamError> {
        let f = std::fs::File::create(path)
            .map_err(|e| StreamError::io(format!("creating {}", path.display()), e))?;
        Ok(Self::new(
            std::io::BufWriter::new(f),
            &path.display().to_string(),
        ))
    }
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

impl<W: Write + Send + 'static> CsvSink<W> {
    /// Wraps a writer; `origin` names it in errors.
    pub fn new(w: W, origin: &str) -> Self {
        Self {
            w,
            header_done: false,
            origin: origin.into(),
        }
    }
}

impl<W: Write + Send + 'static> RecordSink for CsvSink<W> {
    fn write(&mut self, r: &OutputRecord) -> Result<(), StreamError> {
        let map = |e| StreamError::io(format!("writing {}", self.origin), e);
        if !self.header_done {
            writeln!(self.w, "{CSV_HEADER}").map_err(map)?;
            self.header_done = true;
        }
        let l = r.line();
        let ev = match l.event {
            crate::Event::Sample => "sample",
            crate::Event::Watchdog => "watchdog",
            crate::Event::End => "end",
            crate::Event::Disconnected => "disconnected",
            crate::Event::Safety => "safety",
        };
        writeln!(
            self.w,
            "{ev},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            l.seq,
            l.t_s,
            opt(l.gesture),
            l.vote_share,
            opt(l.force_est),
            opt(l.force_meas),
            opt(l.cmd_gesture),
            l.cmd_vote_share,
            opt(l.dof),
            opt(l.direction),
            l.torque_nm,
            l.state,
            opt(l.fault),
            l.latency_ns
        )
        .map_err(map)
    }

    fn flush(&mut self) -> Result<(), StreamError> {
        self.w
            .flush()
            .map_err(|e| StreamError::io(format!("flushing {}", self.origin), e))
    }
}

/// One JSON object ([`crate::OutputLine`], no newline) per UDP datagram.
pub struct UdpSink {
    socket: UdpSocket,
    buf: Vec<u8>,
}

impl UdpSink {
    /// Sends to `target` (`HOST:PORT`) from an ephemeral local port.
    pub fn connect(target: &str) -> Result<Self, StreamError> {
        let bind = if target.starts_with('[') {
            "[::]:0"
        } else {
            "0.0.0.0:0"
        };
        let socket =
            UdpSocket::bind(bind).map_err(|e| StreamError::io("binding the udp sink", e))?;
        socket
            .connect(target)
            .map_err(|e| StreamError::io(format!("udp sink to {target}"), e))?;
        Ok(Self {
            socket,
            buf: Vec::with_capacity(512),
        })
    }
}

impl RecordSink for UdpSink {
    fn write(&mut self, r: &OutputRecord) -> Result<(), StreamError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &r.line())
            .map_err(|e| StreamError::io("formatting a JSON datagram", std::io::Error::other(e)))?;
        match self.socket.send(&self.buf) {
            Ok(_) => Ok(()),
            // Nobody listening yet is not an error for a fire-and-forget monitor stream.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(StreamError::io("sending a udp datagram", e)),
        }
    }
}

/// A running sink thread.
pub struct SinkHandle {
    join: JoinHandle<Result<u64, StreamError>>,
}

impl SinkHandle {
    /// Waits at most `wait` for the sink (a write to a stalled pipe may never return); a
    /// thread still running then is left behind and reported as an error.
    pub fn join_within(self, wait: Duration) -> Result<u64, StreamError> {
        if !crate::wait_finished(&self.join, wait) {
            return Err(StreamError::Stuck {
                what: "sink",
                waited: wait,
            });
        }
        self.join()
    }

    /// Waits for the sink to finish; returns the number of records written.
    pub fn join(self) -> Result<u64, StreamError> {
        self.join
            .join()
            .unwrap_or(Err(StreamError::Panicked("sink")))
    }
}

/// The zero-torque gate every sink applies: once the safety layer has latched a fault, no
/// record leaves with torque or an active state, whatever the engine computed (a record the
/// engine made just before it saw the latch, or one from an engine that never sees it).
pub fn gate(r: &mut OutputRecord, safety: &Safety) {
    if let Some(reason) = safety.latched()
        && (r.command.state.fault().is_none() || r.command.torque_nm != 0.0)
    {
        r.command = Command {
            dof: None,
            direction: None,
            torque_nm: 0.0,
            state: State::Fault(reason),
            ..r.command
        };
    }
}

/// Runs `sink` on a new thread. When memory runs out (module `oom`), it latches that fault
/// and writes one zero-torque record, flushed, before anything still queued. It writes what
/// the safety monitor sends on `monitor` first
/// (those records pre-empt the engine's), then what arrives on `cons` through the
/// zero-torque [`gate`], until [`SinkMsg::End`] on either queue, or until the engine drops its
/// end of `cons`. Each write is timed on `watch` (a write blocked past the safety deadline
/// is a fault); a write error marks `watch` failed and ends the thread, returning the error
/// from [`SinkHandle::join`].
pub fn spawn_sink(
    mut sink: Box<dyn RecordSink>,
    mut cons: Consumer<SinkMsg>,
    mut monitor: Consumer<SinkMsg>,
    watch: Arc<SinkWatch>,
    safety: Arc<Safety>,
) -> Result<SinkHandle, StreamError> {
    let join = std::thread::Builder::new()
        .name("wristemg-sink".into())
        .spawn(move || {
            let alive = crate::oom::SinkAlive::enter();
            let mut zeroed = false;
            let mut written = 0u64;
            let mut write = |sink: &mut Box<dyn RecordSink>, r: &OutputRecord| {
                watch.begin(safety.now_ns());
                match sink.write(r) {
                    Ok(()) => {
                        watch.end();
                        written += 1;
                        Ok(())
                    }
                    Err(e) => {
                        watch.fail();
                        Err(e)
                    }
                }
            };
            'run: loop {
                if !zeroed && crate::oom::pending() {
                    // Memory ran out and the program is about to end (module `oom`): zero
                    // torque out of this sink first, flushed, whatever is queued.
                    zeroed = true;
                    safety.latch(crate::oom::REASON);
                    let rec = crate::run::safety_record(&safety, crate::oom::REASON);
                    let res = write(&mut sink, &rec).and_then(|()| sink.flush());
                    alive.done();
                    res?;
                }
                let mut idle = true;
                while let Ok(m) = monitor.pop() {
                    idle = false;
                    match m {
                        SinkMsg::Record(r) => write(&mut sink, &r)?,
                        SinkMsg::End => break 'run,
                    }
                }
                match cons.pop() {
                    Ok(SinkMsg::Record(mut r)) => {
                        gate(&mut r, &safety);
                        write(&mut sink, &r)?;
                    }
                    Ok(SinkMsg::End) => {
                        while let Ok(SinkMsg::Record(r)) = monitor.pop() {
                            write(&mut sink, &r)?;
                        }
                        break;
                    }
                    Err(_) => {
                        if cons.is_abandoned() {
                            break;
                        }
                        if idle {
                            std::thread::sleep(Duration::from_micros(200));
                        }
                    }
                }
            }
            if let Err(e) = sink.flush() {
                watch.fail();
                return Err(e);
            }
            Ok(written)
        })
        .map_err(|e| StreamError::io("spawning a sink thread", e))?;
    Ok(SinkHandle { join })
}

impl<W> std::fmt::Debug for JsonLinesSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JsonLinesSink").finish_non_exhaustive()
    }
}

impl<W> std::fmt::Debug for CsvSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CsvSink")
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for UdpSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UdpSink")
            .field("peer", &self.socket.peer_addr().ok())
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for SinkHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SinkHandle")
            .field("finished", &self.join.is_finished())
            .finish()
    }
}
