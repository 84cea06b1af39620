//! `wristemg run --view [ADDR]`: a live web page of the controller, served while the run goes.
//!
//! The engine publishes every record, with the model's EMG envelopes, into a
//! [`SnapshotSlot`] (a sequence lock of atomics: the engine never waits on it). This module's
//! one thread serves `GET /` (one self-contained page, `view.html`: inline CSS and script, no
//! network) and `GET /events`, Server-Sent Events: every [`PERIOD`] the thread reads the slot
//! and sends the latest snapshot as one JSON object (fields in FORMATS.md) to every client.
//!
//! Why by hand on `std::net` rather than an HTTP crate: the view needs three routes, GET only,
//! no keep-alive, and above all full control over how a client may hold the thread up. Here
//! every socket is non-blocking and each client has a bounded backlog: a browser that stops
//! reading is dropped once [`MAX_BACKLOG`] bytes wait for it, a request head must arrive
//! within [`REQUEST_WAIT`] and fit in [`MAX_REQUEST`] bytes, and at most [`MAX_CLIENTS`]
//! connections are open. A crate such as `tiny_http` brings its own thread pool and
//! blocking writes; what it would save here (request parsing) is a dozen lines.
//!
//! Nothing here can slow the control loop: the engine only stores into the slot, and this
//! thread is the slot's only reader. At the end of the run [`ViewServer::finish`] sends the
//! final record (the `end` or fault record) as an `end` event, closes every client and waits
//! a bounded time for the thread.

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use wristemg_stream::{OutputLine, Snapshot, SnapshotSlot};

/// The page, inlined into the binary.
const PAGE: &str = include_str!("view.html");

/// The address of `--view` given without one.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8787";

/// Time between two events: 40 a second, twice the 20 the page must show, so a loaded
/// machine that lets the thread oversleep still stays above it.
pub const PERIOD: Duration = Duration::from_millis(25);
/// How often the thread looks at its sockets between events.
const POLL: Duration = Duration::from_millis(5);
/// Open connections at most (a new one beyond is answered 503 and closed).
pub const MAX_CLIENTS: usize = 8;
/// Bytes waiting for one client at most (about 3 s of events): a client that does not read
/// them is dropped.
pub const MAX_BACKLOG: usize = 64 * 1024;
/// The largest request head accepted, bytes.
pub const MAX_REQUEST: usize = 8 * 1024;
/// How long a client may take to send its request head.
pub const REQUEST_WAIT: Duration = Duration::from_secs(5);
/// How long [`ViewServer::finish`] lets the final event reach the clients.
const FINAL_FLUSH: Duration = Duration::from_millis(300);
/// How long [`ViewServer::finish`] waits for the thread before leaving it behind.
const JOIN_WAIT: Duration = Duration::from_secs(1);

/// Parses the address of `--view`: `HOST:PORT` with an IP address, or `PORT` alone (on
/// 127.0.0.1). A non-loopback address is refused unless `any_address` (`--view-any-address`).
pub fn parse_addr(s: &str, any_address: bool) -> Result<SocketAddr> {
    let addr: SocketAddr = match s.parse::<u16>() {
        Ok(port) => SocketAddr::from(([127, 0, 0, 1], port)),
        Err(_) => s.parse().map_err(|_| {
            anyhow::anyhow!("--view {s}: expected IP:PORT (127.0.0.1:8787, [::1]:0) or a port")
        })?,
    };
    if !addr.ip().is_loopback() && !any_address {
        bail!(
            "--view {s}: {} is not a loopback address; the page shows the controller's live \
             state to anyone who can reach it. Add --view-any-address to serve it beyond this \
             machine",
            addr.ip()
        );
    }
    Ok(addr)
}

/// One SSE event: the sinks' record fields, then the view's own.
#[derive(Serialize)]
struct ViewEvent<'a> {
    #[serde(flatten)]
    line: OutputLine,
    /// The envelope per input channel (raw EMG units), `null` for a channel the model does
    /// not use.
    envelopes: &'a [Option<f64>],
    /// Records the engine has published so far.
    published: u64,
    /// Milliseconds since the view started, when this event was sent.
    sent_ms: f64,
}

fn event_json(s: &Snapshot, published: u64, sent_ms: f64) -> String {
    let n = usize::from(s.channels).min(s.envelopes.len());
    let ev = ViewEvent {
        line: s.record.line(),
        envelopes: &s.envelopes[..n],
        published,
        sent_ms,
    };
    // Serialising plain fields into a String cannot fail.
    serde_json::to_string(&ev).unwrap_or_else(|_| "{}".into())
}

enum Phase {
    /// Waiting for the request head.
    Request(Vec<u8>),
    /// Receiving events.
    Events,
    /// Answered; close once the answer is out.
    Closing,
}

struct Client {
    stream: TcpStream,
    phase: Phase,
    out: Vec<u8>,
    since: Instant,
}

impl Client {
    /// Writes what it can without waiting; false when the client is gone.
    fn flush(&mut self) -> bool {
        while !self.out.is_empty() {
            match self.stream.write(&self.out) {
                Ok(0) => return false,
                Ok(n) => {
                    self.out.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => return false,
            }
        }
        true
    }

    fn respond(&mut self, status: &str, kind: &str, body: &str) {
        self.out.extend_from_slice(
            format!(
                "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\n\
                 Cache-Control: no-store\r\nConnection: close\r\n\r\n{body}",
                body.len()
            )
            .as_bytes(),
        );
        self.phase = Phase::Closing;
    }

    /// Reads the request head if it is complete and answers it; false to drop the client.
    fn read_request(&mut self) -> bool {
        let Phase::Request(buf) = &mut self.phase else {
            // Anything a client sends after its request is read and ignored.
            let mut sink = [0u8; 512];
            return !matches!(self.stream.read(&mut sink), Ok(0));
        };
        let mut chunk = [0u8; 1024];
        loop {
            match self.stream.read(&mut chunk) {
                Ok(0) => return false,
                Ok(n) => {
                    buf.extend_from_slice(&chunk[..n]);
                    if buf.len() > MAX_REQUEST {
                        self.respond("431 Request Header Fields Too Large", "text/plain", "");
                        return true;
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(_) => return false,
            }
        }
        let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") else {
            if self.since.elapsed() > REQUEST_WAIT {
                self.respond("408 Request Timeout", "text/plain", "");
            }
            return true;
        };
        let head = String::from_utf8_lossy(&buf[..end]).into_owned();
        let mut words = head.lines().next().unwrap_or("").split_whitespace();
        let (method, target) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
        let path = target.split('?').next().unwrap_or("");
        match (method, path) {
            ("GET", "/" | "/index.html") => {
                self.respond("200 OK", "text/html; charset=utf-8", PAGE);
            }
            ("GET", "/events") => {
                self.out.extend_from_slice(
                    b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\n\
                      Cache-Control: no-store\r\nConnection: close\r\n\r\nretry: 1000\n\n",
                );
                self.phase = Phase::Events;
            }
            // Browsers ask for an icon; "none" without a 404 in their console.
            ("GET", "/favicon.ico") => {
                self.out
                    .extend_from_slice(b"HTTP/1.1 204 No Content\r\nConnection: close\r\n\r\n");
                self.phase = Phase::Closing;
            }
            ("GET", _) => self.respond("404 Not Found", "text/plain", "not found\n"),
            _ => self.respond("405 Method Not Allowed", "text/plain", "GET only\n"),
        }
        true
    }
}

/// The view's thread and how to end it.
#[derive(Debug)]
pub struct ViewServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl ViewServer {
    /// Binds `addr` (checked by [`parse_addr`]) and starts the thread serving `slot`.
    pub fn start(addr: SocketAddr, slot: Arc<SnapshotSlot>) -> Result<Self> {
        let listener =
            TcpListener::bind(addr).with_context(|| format!("--view: cannot listen on {addr}"))?;
        listener
            .set_nonblocking(true)
            .context("--view: setting the listener non-blocking")?;
        let addr = listener.local_addr().context("--view: the bound address")?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread_stop = stop.clone();
        let handle = std::thread::Builder::new()
            .name("wristemg-view".into())
            .spawn(move || serve(listener, slot, thread_stop))
            .context("--view: spawning the view thread")?;
        Ok(Self {
            addr,
            stop,
            handle: Some(handle),
        })
    }

    /// The address actually bound (the port chosen for `:0`).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sends the final snapshot to every client as an `end` event, closes them, and waits a
    /// bounded time for the thread (left behind, never waited for, beyond that).
    pub fn finish(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let deadline = Instant::now() + JOIN_WAIT;
            while !h.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if h.is_finished() {
                let _ = h.join();
            } else {
                eprintln!("wristemg run: the view thread did not end within {JOIN_WAIT:?}");
            }
        }
    }
}

impl Drop for ViewServer {
    fn drop(&mut self) {
        // An early return (an error before `finish`) still ends the thread.
        self.stop.store(true, Ordering::Relaxed);
    }
}

fn accept(listener: &TcpListener, clients: &mut Vec<Client>) {
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                if stream.set_nonblocking(true).is_err() {
                    continue;
                }
                let _ = stream.set_nodelay(true);
                let mut c = Client {
                    stream,
                    phase: Phase::Request(Vec::new()),
                    out: Vec::new(),
                    since: Instant::now(),
                };
                if clients.len() >= MAX_CLIENTS {
                    c.respond(
                        "503 Service Unavailable",
                        "text/plain",
                        "too many viewers\n",
                    );
                    // One try; a client that cannot take 150 bytes now is not waited for.
                    c.flush();
                    let _ = c.stream.shutdown(std::net::Shutdown::Both);
                    continue;
                }
                clients.push(c);
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => return,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            // A connection that failed before it was accepted (reset): nothing to serve.
            Err(_) => return,
        }
    }
}

/// Queues an SSE message for every event client, dropping those too far behind.
fn broadcast(clients: &mut Vec<Client>, msg: &str) {
    clients.retain_mut(|c| {
        if !matches!(c.phase, Phase::Events) {
            return true;
        }
        if c.out.len() + msg.len() > MAX_BACKLOG {
            return false;
        }
        c.out.extend_from_slice(msg.as_bytes());
        true
    });
}

/// Reads, answers and writes without waiting; drops the clients that are gone or done.
fn service(clients: &mut Vec<Client>) {
    clients.retain_mut(|c| {
        if !c.read_request() || !c.flush() {
            return false;
        }
        !(matches!(c.phase, Phase::Closing) && c.out.is_empty())
    });
}

fn serve(listener: TcpListener, slot: Arc<SnapshotSlot>, stop: Arc<AtomicBool>) {
    let start = Instant::now();
    let ms = || start.elapsed().as_secs_f64() * 1e3;
    let mut clients: Vec<Client> = Vec::with_capacity(MAX_CLIENTS);
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        accept(&listener, &mut clients);
        service(&mut clients);
        let now = Instant::now();
        if now >= next {
            // A deadline timer: the rate holds on average; after a long stall it restarts
            // rather than sending a burst.
            next += PERIOD;
            if next < now {
                next = now + PERIOD;
            }
            if let Some(s) = slot.read() {
                let msg = format!("data: {}\n\n", event_json(&s, slot.published(), ms()));
                broadcast(&mut clients, &msg);
                service(&mut clients);
            }
        }
        std::thread::sleep(POLL.min(next.saturating_duration_since(Instant::now())));
    }
    // The run is over: the final record (end or fault) to everyone, then close.
    if let Some(s) = slot.read() {
        let msg = format!(
            "event: end\ndata: {}\n\n",
            event_json(&s, slot.published(), ms())
        );
        broadcast(&mut clients, &msg);
    }
    let deadline = Instant::now() + FINAL_FLUSH;
    while Instant::now() < deadline && clients.iter().any(|c| !c.out.is_empty()) {
        clients.retain_mut(|c| c.flush());
        std::thread::sleep(Duration::from_millis(2));
    }
    for c in &clients {
        let _ = c.stream.shutdown(std::net::Shutdown::Both);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Connects to `addr`, sends `GET path` and returns the socket and the status line.
    fn get(addr: SocketAddr, path: &str) -> (TcpStream, String) {
        let mut s = TcpStream::connect(addr).expect("connecting to the view");
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut head = Vec::new();
        let mut b = [0u8; 1];
        while !head.ends_with(b"\r\n") {
            match s.read(&mut b) {
                Ok(1) => head.push(b[0]),
                _ => break,
            }
        }
        (s, String::from_utf8_lossy(&head).trim_end().to_string())
    }

    #[test]
    fn a_ninth_viewer_is_turned_away_and_a_freed_place_is_given_again() {
        let slot = Arc::new(SnapshotSlot::new());
        let view = ViewServer::start("127.0.0.1:0".parse().unwrap(), slot).unwrap();
        let mut viewers: Vec<TcpStream> = (0..MAX_CLIENTS)
            .map(|i| {
                let (s, status) = get(view.addr(), "/events");
                assert_eq!(status, "HTTP/1.1 200 OK", "viewer {i}");
                s
            })
            .collect();
        let (_, status) = get(view.addr(), "/events");
        assert_eq!(status, "HTTP/1.1 503 Service Unavailable");
        // One viewer leaves: its place is freed once the server sees the closed socket.
        drop(viewers.pop());
        let deadline = Instant::now() + Duration::from_secs(5);
        let status = loop {
            let (s, status) = get(view.addr(), "/events");
            if status.contains("200") || Instant::now() > deadline {
                viewers.push(s);
                break status;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_eq!(status, "HTTP/1.1 200 OK");
        view.finish();
    }

    #[test]
    fn a_viewer_whose_backlog_would_pass_the_limit_is_dropped_and_the_others_kept() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let client = |out: Vec<u8>, phase: Phase| {
            let _peer = TcpStream::connect(addr).unwrap();
            let (stream, _) = listener.accept().unwrap();
            Client {
                stream,
                phase,
                out,
                since: Instant::now(),
            }
        };
        let msg = "data: {}\n\n";
        let mut clients = vec![
            // Behind by all but a few bytes of the limit: this message would pass it.
            client(vec![b'x'; MAX_BACKLOG - msg.len() + 1], Phase::Events),
            // Exactly at the limit with this message: kept.
            client(vec![b'x'; MAX_BACKLOG - msg.len()], Phase::Events),
            client(Vec::new(), Phase::Events),
            // Still sending its request: gets no events, is not dropped.
            client(vec![b'x'; MAX_BACKLOG], Phase::Request(Vec::new())),
        ];
        broadcast(&mut clients, msg);
        let backlogs: Vec<usize> = clients.iter().map(|c| c.out.len()).collect();
        assert_eq!(backlogs, [MAX_BACKLOG, msg.len(), MAX_BACKLOG]);
    }

    #[test]
    fn addresses_are_loopback_unless_opted_in() {
        assert_eq!(
            parse_addr("127.0.0.1:0", false).unwrap(),
            "127.0.0.1:0".parse().unwrap()
        );
        assert_eq!(
            parse_addr("9000", false).unwrap(),
            "127.0.0.1:9000".parse().unwrap()
        );
        assert!(parse_addr("[::1]:80", false).is_ok());
        let e = parse_addr("0.0.0.0:8787", false).unwrap_err().to_string();
        assert!(
            e.contains("not a loopback") && e.contains("--view-any-address"),
            "{e}"
        );
        assert!(parse_addr("0.0.0.0:8787", true).is_ok());
        let e = parse_addr("localhost:80", false).unwrap_err().to_string();
        assert!(e.contains("expected IP:PORT"), "{e}");
    }
}
