//! [`UdpSource`]: binary frames over UDP, loopback senders (and allowed networks) only.

use super::{Feed, Source};
use crate::StreamError;
use crate::frame::{Frame, decode_frame};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

/// Receives one binary frame per datagram on a bound UDP socket.
///
/// Only datagrams from allowed senders count: by default the loopback addresses
/// (127.0.0.0/8, ::1), otherwise the networks given to [`UdpSource::allow`]. Anything else
/// is counted ([`SourceCounts::rejected`](super::SourceCounts::rejected)) and ignored, so that no other host can feed
/// samples or end the run with an end frame. Malformed datagrams from allowed senders are
/// counted ([`SourceCounts::bad`](super::SourceCounts::bad)) and skipped: UDP is lossy by nature and one bad packet
/// should not stop the stream. An end frame ends it normally; with `idle_timeout`, no
/// datagram for that long ends it with a disconnect.
pub struct UdpSource {
    socket: UdpSocket,
    idle_timeout: Option<Duration>,
    allowed: Vec<ipnet::IpNet>,
}

/// Whether `ip` is a loopback address (also as an IPv4-mapped IPv6 address).
fn is_loopback(ip: std::net::IpAddr) -> bool {
    match ip {
        std::net::IpAddr::V4(v4) => v4.is_loopback(),
        std::net::IpAddr::V6(v6) => {
            v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
        }
    }
}

impl UdpSource {
    /// Binds `addr` (e.g. `127.0.0.1:9000`), accepting loopback senders only.
    pub fn bind(addr: &str, idle_timeout: Option<Duration>) -> Result<Self, StreamError> {
        let socket =
            UdpSocket::bind(addr).map_err(|e| StreamError::io(format!("binding udp {addr}"), e))?;
        Self::from_socket(socket, idle_timeout)
    }

    /// Uses an already bound socket (loopback senders only).
    pub fn from_socket(
        socket: UdpSocket,
        idle_timeout: Option<Duration>,
    ) -> Result<Self, StreamError> {
        // A short receive timeout lets the thread notice stop requests.
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .map_err(|e| StreamError::io("setting the udp read timeout", e))?;
        Ok(Self {
            socket,
            idle_timeout,
            allowed: Vec::new(),
        })
    }

    /// Also accepts senders in these networks (an address is a /32 or /128 network).
    pub fn allow(mut self, nets: impl IntoIterator<Item = ipnet::IpNet>) -> Self {
        self.allowed.extend(nets);
        self
    }

    /// Whether a datagram from `ip` counts: loopback, or inside an allowed network.
    pub fn accepts(&self, ip: std::net::IpAddr) -> bool {
        let ip = match ip {
            std::net::IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, std::net::IpAddr::V4),
            v4 => v4,
        };
        is_loopback(ip) || self.allowed.iter().any(|n| n.contains(&ip))
    }

    /// The bound address.
    pub fn local_addr(&self) -> Result<std::net::SocketAddr, StreamError> {
        self.socket
            .local_addr()
            .map_err(|e| StreamError::io("udp local address", e))
    }
}

impl Source for UdpSource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let mut buf = [0u8; 2048];
        let mut last = Instant::now();
        loop {
            if feed.stopped() {
                return Ok(());
            }
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => {
                    if !self.accepts(from.ip()) {
                        feed.count_rejected();
                        continue;
                    }
                    last = Instant::now();
                    match decode_frame(&buf[..n]) {
                        Ok((Frame::End, _)) => return Ok(()),
                        Ok((Frame::Sample(s), used)) if used == n => {
                            feed.push(s);
                        }
                        _ => feed.count_bad(),
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    let idle = self.idle_timeout.filter(|&idle| last.elapsed() > idle);
                    if let Some(idle) = idle {
                        return Err(StreamError::io(
                            "udp source",
                            std::io::Error::new(
                                std::io::ErrorKind::TimedOut,
                                format!("no datagram for {idle:?}"),
                            ),
                        ));
                    }
                }
                Err(e) => return Err(StreamError::io("receiving udp", e)),
            }
        }
    }
}

impl std::fmt::Debug for UdpSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UdpSource")
            .field("local", &self.socket.local_addr().ok())
            .field("allowed", &self.allowed)
            .finish_non_exhaustive()
    }
}
